"""The seed's second example (its Fig. 4): a body hits a net supported at its four corners.

The net and every assumption (the body's mass, speed, size, the contact law) are those of
``examples/net_impact.toml`` (also built in as ``scenarios/builtin/net_impact.toml``
when the package is installed): case A hits the centre crossing, case B the midpoint of an
edge (``mid_y0``), with the same body and momentum 1.6e2 kg m/s.  The figure shows the net
``after_contact`` seconds (seed: 0.2 s) after the first contact, as the seed's figure does.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..integrate import simulate
from ..io import plots

BUILTIN = Path(__file__).resolve().parents[1] / "scenarios" / "builtin" / "net_impact.toml"


def _run_case(data: dict, target_xy, t_end: float, out: Path, name: str, progress):
    from ..scenarios.dynamics import build_run
    from ..scenarios.loader import parse_scenario
    d = json.loads(json.dumps(data))              # deep copy
    pos = d["rigid_bodies"][0]["position"]
    d["rigid_bodies"][0]["position"] = [float(target_xy[0]), float(target_xy[1]), pos[2]]
    d["dynamics"]["t_end"] = t_end
    run = build_run(parse_scenario(d))
    t0 = time.perf_counter()
    sol = simulate(run.model, run.t_span, run.h, events=run.events, writer=out / f"{name}.h5",
                   progress=progress, metadata={"case": name}, **run.options)
    return run, sol, time.perf_counter() - t0


def _first_contact(run, sol) -> float:
    from ..contact import SphereContact
    c = next(f for f in run.model.extra_forces if isinstance(f, SphereContact))
    for t, q, v in zip(sol.t, sol.q, sol.v):
        if np.any(c.force(t, q, v) != 0.0):
            return float(t)
    return float("nan")


def run(out: str | Path = "out/net", *, config=None, progress=None, log=print,
        scenario: str | Path | None = None, after_contact: float = 0.2) -> dict:
    """Cases A and B; figures, results and ``summary.json`` in ``out``."""
    import tomllib
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = Path(scenario) if scenario else BUILTIN
    data = tomllib.loads(path.read_text())
    size = data["bodies"][0]["size"]
    cases = {"A (centre)": (0.5 * size[0], 0.5 * size[1]), "B (edge midpoint)": (0.5 * size[0], 0.0)}
    gap = data["rigid_bodies"][0]["position"][2] - data["contacts"][0]["radius"]
    v0 = abs(data["initial_velocity"][0]["velocity"][2])
    t_end = gap / v0 * 1.5 + after_contact + 0.002
    summary = {"example": "net", "scenario": str(path), "after_contact_s": after_contact, "cases": {}}
    panels = []
    for label, xy in cases.items():
        key = label.split()[0]
        r, sol, wall = _run_case(data, xy, t_end, out, key, progress)
        tc = _first_contact(r, sol)
        i = int(np.argmin(np.abs(sol.t - (tc + after_contact))))
        m = r.model
        net = m.bodies["net"]
        disp = m.node_positions(sol.q[i], net.nodes) - m.node_positions(sol.q[0], net.nodes)
        ball = m.node_positions(sol.q[i], m.bodies["ball"].nodes)[0]
        summary["cases"][key] = {"target": list(xy), "contact_time_s": tc, "shown_time_s": float(sol.t[i]),
                                 "max_net_deflection_m": float(np.linalg.norm(disp, axis=1).max()),
                                 "ball_position_m": ball.tolist(), "wall_time_s": wall,
                                 "steps": int(sol.stats["n_steps"]), "ndof": int(m.ndof)}
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
        log(f"  case {label}: contact at t = {tc:.4f} s, max net deflection at +{after_contact} s: "
            f"{summary['cases'][key]['max_net_deflection_m']:.3f} m ({wall:.1f} s wall)")
        panels.append((label, m, sol.q[i], data["contacts"][0]["radius"]))
    summary["figure"] = str(_figure(out / "net_after_contact.png", panels, after_contact))
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    log(f"wrote {out}/summary.json, net_after_contact.png, A.h5, B.h5")
    return summary


def _figure(path, panels, after):
    plt = plots._mpl()
    fig = plt.figure(figsize=(6 * len(panels), 5))
    allpts = np.concatenate([np.concatenate([P.reshape(-1, 3) for _, P in plots.body_surfaces(m, q, 6)])
                             for _, m, q, _ in panels])
    for k, (label, m, q, R) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), k + 1, projection="3d")
        plots.draw(ax, m, q, n=8)
        c = m.node_positions(q, m.bodies["ball"].nodes)[0]
        u, v = np.mgrid[0:2 * np.pi:24j, 0:np.pi:12j]
        ax.plot_surface(c[0] + R * np.cos(u) * np.sin(v), c[1] + R * np.sin(u) * np.sin(v),
                        c[2] + R * np.cos(v), color="C3", alpha=0.8)
        plots.set_equal(ax, np.vstack([allpts, c[None] + R, c[None] - R]))
        ax.view_init(25, -60)
        ax.set_title(f"{label}: {after:g} s after contact")
    fig.suptitle("net supported at its 4 corners, hit by a body with momentum 160 kg m/s (seed Fig. 4)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
