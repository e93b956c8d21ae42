"""The seed's second example (its Fig. 4): a body hits a net supported at its four corners.

The net and every assumption (the body's mass, speed, size, the contact law) are those of
``examples/net_impact.toml`` (also built in as ``scenarios/builtin/net_impact.toml``
when the package is installed): case A hits the centre crossing, case B the midpoint of an
edge (``mid_y0``), with the same body and momentum 1.6e2 kg m/s.  The figure shows the net
``after_contact`` seconds (seed: 0.2 s) after the first contact, as the seed's figure does.

Each case is run with the scenario's contact law and, with ``laws=True``, case B also with
the other tangential laws of :data:`LAWS` (frictionless, Coulomb friction, stuck), so that one
sees what decides it (case A is symmetric: the body does not slip, every law gives the same
run).  Reported per run (``summary.json``, ``<case>_<law>.csv``): the hit point's
deflection (the material point of the net that was hit first, not the largest nodal
displacement), the contact state over time and the contact loss, the body's momentum, the
outcome (caught, slid off past the edge, fell through a mesh) and the energy balance
``E(t) + D(t) = E(0)`` (``E`` kinetic + strain + gravity + contact potential, ``D`` the
energy dissipated by the contact and by Rayleigh damping); see ``docs/net.md``.
"""
from __future__ import annotations

import json
import time
import warnings
from pathlib import Path

import numpy as np

from ..errors import AncflexWarning
from ..integrate import simulate
from ..io import plots

BUILTIN = Path(__file__).resolve().parents[1] / "scenarios" / "builtin" / "net_impact.toml"

#: Tangential contact laws compared (overrides of the scenario's ``[[contacts]]`` table).
#: "stuck": Coulomb friction so large (mu = 10, regularised below 0.1 m/s) that the body
#: cannot slide on the cable.
LAWS: dict[str, dict] = {"frictionless": {"friction": 0.0},
                         "friction mu=0.3": {"friction": 0.3},
                         "stuck mu=10": {"friction": 10.0}}

CSV_COLUMNS = ("t", "n_contacts", "normal_force_N", "penetration_m", "hit_x", "hit_y", "hit_z",
               "ball_x", "ball_y", "ball_z", "px", "py", "pz", "net_lowest_z", "energy_J",
               "dissipated_J")


def _run_case(data: dict, target_xy, t_end: float, out: Path, name: str, progress, law=None):
    from ..scenarios.dynamics import build_run
    from ..scenarios.loader import parse_scenario
    d = json.loads(json.dumps(data))              # deep copy
    pos = d["rigid_bodies"][0]["position"]
    d["rigid_bodies"][0]["position"] = [float(target_xy[0]), float(target_xy[1]), pos[2]]
    d["dynamics"]["t_end"] = t_end
    if law:
        d["contacts"][0].update(law)
    run = build_run(parse_scenario(d))
    t0 = time.perf_counter()
    sol = simulate(run.model, run.t_span, run.h, events=run.events, writer=out / f"{name}.h5",
                   progress=progress, metadata={"case": name}, **run.options)
    return run, sol, time.perf_counter() - t0


def _contact(model):
    from ..contact import SphereCableContact, SphereContact
    return next(f for f in model.extra_forces if isinstance(f, (SphereCableContact, SphereContact)))


def _first_contact(run, sol) -> float:
    c = _contact(run.model)
    for t, q, v in zip(sol.t, sol.q, sol.v):
        if np.any(c.force(t, q, v) != 0.0):
            return float(t)
    return float("nan")


def analyse(model, sol, size, mass: float) -> dict:
    """Contact history, hit point, momentum, outcome and energy balance of one run.

    ``size`` = the net's ``(Lx, Ly)`` (its supports span ``[0, Lx] x [0, Ly]``), ``mass`` the
    body's.  Returns scalars and the time series of :data:`CSV_COLUMNS` (key ``series``).
    """
    ct = _contact(model)
    reps = [ct.report(q, v) for q, v in zip(sol.q, sol.v)]
    n = np.array([r["n"] for r in reps])
    fn = np.array([r["normal_force"] for r in reps])
    pen = np.array([r["penetration"] for r in reps])
    rate = np.array([ct.dissipation_rate(q, v) for q, v in zip(sol.q, sol.v)])
    D = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(sol.t))])
    E = np.array([model.energy(q, v) for q, v in zip(sol.q, sol.v)])
    ball = sol.q[:, ct.c_dofs]
    p = mass * sol.v[:, ct.c_dofs]
    low = np.array([ct.lowest_point(q) for q in sol.q])
    touched = np.flatnonzero(n > 0)
    i0 = int(touched[0]) if touched.size else None
    if i0 is not None:
        # the hit point: the deepest contact of the first contact step, a material point
        r0 = reps[i0]
        el, xi = int(r0["elements"][0]), float(r0["xi"][0])
        if r0["n"] > 1:
            _, _, _, dvec = ct._contacts(sol.q[i0])
            j = int(np.argmin(np.linalg.norm(dvec, axis=1)))
            el, xi = int(r0["elements"][j]), float(r0["xi"][j])
        hit = np.array([ct.point(q, el, xi) for q in sol.q])
    else:
        el, xi, hit = -1, float("nan"), np.full_like(ball, np.nan)
    out = {"series": np.column_stack([sol.t, n, fn, pen, hit, ball, p, low, E, D])}
    E0 = float(E[0])
    out["energy_initial_J"] = E0
    out["energy_balance_max_rel"] = float(np.max(np.abs(E + D - E0)) / max(abs(E0), 1e-300))
    out["dissipated_by_contact_J"] = float(D[-1])
    out["momentum_initial"] = p[0].tolist()
    out["momentum_final"] = p[-1].tolist()
    out["momentum_retained"] = float(np.linalg.norm(p[-1]) / max(np.linalg.norm(p[0]), 1e-300))
    out["max_penetration_over_radius"] = float(pen.max() / ct.R)
    if i0 is None:
        out.update(contact_time_s=float("nan"), outcome="no contact")
        return out
    after = np.arange(i0, sol.t.size)
    lost = after[n[after] == 0]
    out["contact_time_s"] = float(sol.t[i0])
    out["hit_point"] = {"element": el, "xi": xi, "position_m": hit[0].tolist()}
    dh = hit - hit[0]
    out["hit_point_deflection_max_m"] = float(np.linalg.norm(dh, axis=1).max())
    out["hit_point_deflection_z_final_m"] = float(dh[-1, 2])
    out["contact_loss_s"] = float(sol.t[lost[0]]) if lost.size else None
    out["last_contact_s"] = float(sol.t[touched[-1]])
    out["in_contact_at_end"] = bool(n[-1] > 0)
    out["contact_fraction"] = float(np.mean(n[after] > 0))
    out["peak_normal_force_N"] = float(fn.max())
    below = ball[after, 2] < low[after]
    # below the net's lowest point inside the net's current outline: through a mesh (the
    # step control keeps every penetration below max_penetration R: not through a cable)
    inside = [_inside_outline(model, sol.q[i], ball[i, :2]) for i in after[below]]
    if any(inside):
        out["outcome"] = "fell through a mesh"
    elif below.any():
        out["outcome"] = "slid off past the edge"
    else:
        out["outcome"] = "caught"
    # the contact's impulse on the body: its momentum change less the weight's impulse
    imp = p[-1] - p[0] - mass * np.asarray(model.gravity, dtype=float) * (sol.t[-1] - sol.t[0])
    out["contact_impulse"] = imp.tolist()
    out["contact_impulse_over_initial_momentum"] = float(np.linalg.norm(imp) / max(np.linalg.norm(p[0]), 1e-300))
    out["below_net_lowest_point"] = bool(below.any())
    out["min_height_above_net_lowest_m"] = float((ball[after, 2] - low[after]).min())
    return out


def _inside_outline(model, q, xy) -> bool:
    """Is the point ``xy`` inside the net's boundary polygon (its edges at ``q``)?"""
    from matplotlib.path import Path as _Path
    net = model.bodies["net"]
    ring = [net.node_set("edge_y0"), net.node_set("edge_x1"), net.node_set("edge_y1")[::-1],
            net.node_set("edge_x0")[::-1]]
    pts = model.node_positions(q, np.concatenate(ring))[:, :2]
    return bool(_Path(pts).contains_point(tuple(xy)))


def run(out: str | Path = "out/net", *, config=None, progress=None, log=print,
        scenario: str | Path | None = None, after_contact: float = 0.2, laws: bool = True) -> dict:
    """Cases A and B (and the laws of :data:`LAWS`); figures, results and ``summary.json``."""
    import tomllib
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = Path(scenario) if scenario else BUILTIN
    data = tomllib.loads(path.read_text())
    size = data["bodies"][0]["size"]
    cases = {"A (centre)": (0.5 * size[0], 0.5 * size[1]), "B (edge midpoint)": (0.5 * size[0], 0.0)}
    gap = data["rigid_bodies"][0]["position"][2] - data["contacts"][0]["radius"]
    v0 = abs(data["initial_velocity"][0]["velocity"][2])
    mass = float(data["rigid_bodies"][0]["mass"])
    t_end = gap / v0 * 1.5 + after_contact + 0.002
    base_mu = float(data["contacts"][0].get("friction", 0.0))
    base = next((k for k, v in LAWS.items() if v["friction"] == base_mu), f"friction mu={base_mu:g}")
    laws_run = {base: None}
    if laws:
        laws_run.update({k: v for k, v in LAWS.items() if k != base})
    summary = {"example": "net", "scenario": str(path), "after_contact_s": after_contact,
               "scenario_law": base, "cases": {}, "laws": {}}
    panels, histories = [], {}
    for label, xy in cases.items():
        key = label.split()[0]
        # A is symmetric: no tangential slip, every law gives the same run (docs/net.md)
        for law, over in (laws_run if key == "B" else {base: None}).items():
            name = key if over is None else f"{key}_{law.split()[0]}"
            r, sol, wall = _run_case(data, xy, t_end, out, name, progress, over)
            m = r.model
            tc = _first_contact(r, sol)
            i = int(np.argmin(np.abs(sol.t - (tc + after_contact))))
            res = analyse(m, sol, size, mass)
            series = res.pop("series")
            np.savetxt(out / f"{name}.csv", series, delimiter=",", header=",".join(CSV_COLUMNS),
                       comments="")
            histories[(label, law)] = series
            net = m.bodies["net"]
            disp = m.node_positions(sol.q[i], net.nodes) - m.node_positions(sol.q[0], net.nodes)
            ball = m.node_positions(sol.q[i], m.bodies["ball"].nodes)[0]
            res.update({"target": list(xy), "law": law, "shown_time_s": float(sol.t[i]),
                        "max_net_deflection_m": float(np.linalg.norm(disp, axis=1).max()),
                        "ball_position_m": ball.tolist(), "wall_time_s": wall,
                        "steps": int(sol.stats["n_steps"]), "rejected_steps": int(sol.stats["n_rejected"]),
                        "min_step_s": float(sol.stats["min_step_used"]), "ndof": int(m.ndof)})
            if over is None:
                summary["cases"][key] = res
                panels.append((label, m, sol.q[i], data["contacts"][0]["radius"], res["outcome"]))
            summary["laws"].setdefault(key, {})[law] = res
            (out / "summary.json").write_text(json.dumps(summary, indent=1))
            loss = res.get("contact_loss_s")
            log(f"  case {label}, {law}: contact at t = {tc:.4f} s, {res['outcome']}; hit point "
                f"deflection max {res.get('hit_point_deflection_max_m', float('nan')):.3f} m, "
                f"contact first lost at {'never' if loss is None else f'{loss:.4f} s'}, the net took "
                f"{100 * res.get('contact_impulse_over_initial_momentum', 0.0):.0f} % of the "
                f"momentum, energy balance "
                f"{res['energy_balance_max_rel']:.1e} ({wall:.1f} s wall)")
            if res["outcome"] != "caught":
                warnings.warn(f"net case {label} ({law}): the body {res['outcome']} (not caught; "
                              "docs/net.md explains what decides it)", AncflexWarning, stacklevel=2)
    summary["figure"] = str(_figure(out / "net_after_contact.png", panels, after_contact))
    summary["history_figure"] = str(_history_figure(out / "net_contact_history.png", histories,
                                                    list(cases), list(laws_run), mass))
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    log(f"wrote {out}/summary.json, net_after_contact.png, net_contact_history.png, *.h5, *.csv")
    return summary


def _figure(path, panels, after):
    plt = plots._mpl()
    fig = plt.figure(figsize=(6 * len(panels), 5))
    allpts = np.concatenate([np.concatenate([P.reshape(-1, 3) for _, P in plots.body_surfaces(m, q, 6)])
                             for _, m, q, _, _ in panels])
    for k, (label, m, q, R, outcome) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), k + 1, projection="3d")
        plots.draw(ax, m, q, n=8)
        c = m.node_positions(q, m.bodies["ball"].nodes)[0]
        u, v = np.mgrid[0:2 * np.pi:24j, 0:np.pi:12j]
        ax.plot_surface(c[0] + R * np.cos(u) * np.sin(v), c[1] + R * np.sin(u) * np.sin(v),
                        c[2] + R * np.cos(v), color="C3", alpha=0.8)
        plots.set_equal(ax, np.vstack([allpts, c[None] + R, c[None] - R]))
        ax.view_init(25, -60)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.set_title(f"({'ab'[k]}) {label}: {after:g} s after contact\nbody {outcome}")
    fig.suptitle("net supported at its 4 corners, hit by a body with momentum 160 kg m/s (seed Fig. 4)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _history_figure(path, histories, cases, laws, mass):
    plt = plots._mpl()
    fig, axes = plt.subplots(len(cases), 3, figsize=(15, 4.2 * len(cases)), squeeze=False)
    col = {"t": 0, "n": 1, "fn": 2, "hz": 6, "bz": 9, "pz": 12, "low": 13}
    letters = iter("abcdefghijkl")
    for r, case in enumerate(cases):
        for j, law in enumerate(laws):
            if (case, law) not in histories:
                continue
            s = histories[(case, law)]
            t = 1e3 * s[:, col["t"]]
            ls = dict(color=f"C{j}", lw=1.3)
            axes[r, 0].plot(t, -s[:, col["pz"]], label=law, **ls)
            axes[r, 1].plot(t, 1e-3 * s[:, col["fn"]], label=law, **ls)
            axes[r, 2].plot(t, s[:, col["bz"]], **ls)
            axes[r, 2].plot(t, s[:, col["hz"]], ls="--", color=f"C{j}", lw=1.0)
            axes[r, 2].plot(t, s[:, col["low"]], ls=":", color=f"C{j}", lw=1.5)
        for style, what in (("-", "body centre"), ("--", "hit point of the net"),
                            (":", "net's lowest point")):
            axes[r, 2].plot([], [], ls=style, color="k", label=what)
        axes[r, 0].set_ylabel("downward momentum of the body [kg m/s]")
        axes[r, 1].set_ylabel("total contact normal force [kN]")
        axes[r, 2].set_ylabel("height z [m]")
        for k, what in enumerate(("body momentum", "contact force (0: no contact)",
                                  "heights")):
            axes[r, k].set_title(f"({next(letters)}) {case}: {what}")
            axes[r, k].set_xlabel("time t [ms]")
            axes[r, k].grid(alpha=0.3)
        axes[r, 0].legend(fontsize=8)
        axes[r, 2].legend(fontsize=8)
    fig.suptitle(f"net impact: contact laws compared (body {mass:g} kg)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
