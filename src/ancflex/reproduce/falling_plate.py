"""The seed's first example (its Fig. 2): a pinned, extremely soft plate falling under gravity.

Full ANCF model (2 x 2 bicubic plates, 108 coordinates) against the seed's Craig-Bampton model
(boundary: the pinned corner and the opposite corner, 3 fixed-interface modes per direction:
2 x 12 + 3 x 3 = 33 coordinates).  Beside the reduction error the run measures three
differences that belong to the problem, not to the method, so a reader can tell them apart:

* sensitivity: a second full run from an initial state perturbed by ``perturbation`` [m];
* discretisation: the full model on a finer mesh (``fine_mesh``);
* quadrature: the full model with a 5 x 5 instead of the exact 7 x 7 membrane Gauss rule.

Every parameter the seed leaves open is a field of :class:`FallingPlate` with its default
documented there; ``ancflex reproduce falling-plate`` takes them from the built-in scenario
``falling_plate.toml`` (the same file as ``examples/falling_plate.toml``), so the example
and ``ancflex run`` of that file simulate the same plate with the same step.
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .. import Material, Model, rectangular_plate
from ..integrate import simulate
from ..io import plots
from ..reduction import reduce

BUILTIN = Path(__file__).resolve().parents[1] / "scenarios" / "builtin" / "falling_plate.toml"


@dataclass
class FallingPlate:
    """Parameters (seed values where it gives them; ours are marked *assumed*).

    Attributes
    ----------
    size : float
        Side of the square plate [m] (seed: 0.3).
    thickness : float
        [m] (seed: 0.01).
    rho : float
        Density [kg/m^3] (seed: 7.81e3).
    E : float
        Young's modulus [Pa] (seed: 0.1 MPa).
    nu : float
        Poisson's ratio (*assumed* 0.3; the seed gives none).
    g : float
        Gravity [m/s^2] along -Z (seed: 9.81).
    mesh : int
        Elements per side of the full model (seed: 2, i.e. 108 coordinates).
    modes : int
        Fixed-interface modes per direction (seed: 3).
    quadrature : int
        Membrane Gauss points per direction (7: exact, our default).
    t_end : float
        Simulated time [s] (*assumed* 1.0: the seed's figure shows the first second of the fall).
    h : float
        Time step [s] (*assumed* 2.5e-4: free-corner error 5e-5 m at 0.5 s against a 4x finer
        step, see docs/dynamics.md).
    rho_inf : float
        Generalized-alpha spectral radius (*assumed* 1: no numerical damping, energy
        conserving; the pin is a linear constraint, so rho_inf = 1 is stable).
    snapshot_times : list of float
        Times of the snapshots in the figure.
    perturbation : float
        Size of the initial-state perturbation for the sensitivity run [m].
    fine_mesh : int
        Elements per side of the discretisation reference (0 to skip).
    context : bool
        Run the three context runs.
    tensors : bool
        Evaluate the reduced Green-Lagrange force from precomputed exact reduced tensors
        (default; same result to round-off, faster), or in full coordinates and project.
    vector : bool
        Also run a 60-DOF vector basis (issue 8: boundary constraint modes, 3 Kronecker modes,
        27 vector POD vectors) with Gauss-point ECSW, both trained only on two OTHER full runs
        (E x 0.8, tilted 15 deg; h = 1e-3 over 0-``t_end``).
    indicator_every : int
        The error indicator (docs/reduction.md 6.3) checks every this many steps of the reduced
        runs; its estimate is plotted beside the true reduction error (0: off).
    """

    size: float = 0.3
    thickness: float = 0.01
    rho: float = 7.81e3
    E: float = 0.1e6
    nu: float = 0.3
    g: float = 9.81
    mesh: int = 2
    modes: int = 3
    quadrature: int = 7
    t_end: float = 1.0
    h: float = 2.5e-4
    rho_inf: float = 1.0
    snapshot_times: list = field(default_factory=lambda: [0.0, 0.2, 0.4, 0.6, 0.8, 1.0])
    perturbation: float = 1e-6
    fine_mesh: int = 4
    context: bool = True
    tensors: bool = True
    vector: bool = True
    indicator_every: int = 8

    @classmethod
    def from_scenario(cls, path=None, **overrides) -> FallingPlate:
        """Parameters from a falling-plate scenario file (default: the built-in one,
        ``ancflex/scenarios/builtin/falling_plate.toml``, also ``examples/falling_plate.toml``)."""
        import tomllib

        from ..scenarios import load_scenario
        path = Path(path) if path is not None else BUILTIN
        load_scenario(path)                                    # full validation first
        d = tomllib.loads(path.read_text())
        body = d["bodies"][0]
        mat = d["materials"][body["material"]]
        if body.get("type") != "plate" or body["size"][0] != body["size"][1] or body["mesh"][0] != body["mesh"][1]:
            from ..errors import ScenarioError
            raise ScenarioError("bodies[0]", "the falling-plate reproduction needs one square plate "
                                "with a square mesh")
        dyn = d.get("dynamics", {})
        g = d.get("loads", {}).get("gravity", [0.0, 0.0, -9.81])
        kw = {"size": body["size"][0], "thickness": body["thickness"], "rho": mat["rho"], "E": mat["E"],
              "nu": mat.get("nu", 0.3), "g": float(np.linalg.norm(g)), "mesh": body["mesh"][0],
              "quadrature": body.get("quadrature", 7)}
        for key in ("t_end", "h", "rho_inf"):
            if key in dyn:
                kw[key] = dyn[key]
        kw.update(overrides)
        return cls(**kw)

    def model(self, mesh: int | None = None, quadrature: int | None = None, E: float | None = None,
              tilt_deg: float = 0.0):
        m = Model(3)
        th = np.radians(tilt_deg)
        n = mesh or self.mesh
        body = m.add_mesh(rectangular_plate(self.size, self.size, n, n, e1=(np.cos(th), 0.0, np.sin(th))),
                          material=Material(E=E or self.E, rho=self.rho, nu=self.nu), name="plate",
                          thickness=self.thickness, quadrature=quadrature or self.quadrature)
        m.fix(body.node_set("corner_00"), ("r",), name="pin")
        m.set_gravity([0.0, 0.0, -self.g])
        return m, body


def _corners(model, body, Q):
    ids = body.node_set("corners")
    return np.stack([model.node_positions(q, ids) for q in Q])        # (nt, 4, 3)


def run(out: str | Path = "out/falling-plate", *, config: FallingPlate | None = None,
        progress: bool | None = None, log=print) -> dict:
    """Run the example; write figures, results and ``summary.json`` to ``out``."""
    cfg = config or FallingPlate.from_scenario()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary: dict = {"example": "falling-plate", "parameters": asdict(cfg), "runs": {}}

    def save():
        (out / "summary.json").write_text(json.dumps(summary, indent=1))

    def go(name, system, q0=None, observers=()):
        if q0 is not None:
            system.set_initial_coordinates(q0)
        t0 = time.perf_counter()
        sol = simulate(system, (0.0, cfg.t_end), cfg.h, rho_inf=cfg.rho_inf, writer=out / f"{name}.h5",
                       progress=progress, metadata={"run": name}, observers=observers)
        wall = time.perf_counter() - t0
        M = system.mass()
        kinetic = 0.5 * np.einsum("ij,ij->i", sol.v, np.asarray((M @ sol.v.T).T))
        drift = (float(np.max(np.abs(sol.energy - sol.energy[0])))
                 if sol.energy is not None else float("nan"))
        summary["runs"][name] = {"ndof": int(system.ndof), "wall_time_s": wall,
                                 "energy_drift_J": drift,
                                 "energy_drift_over_peak_kinetic": drift / max(float(kinetic.max()),
                                                                               1e-300),
                                 "newton_iterations": int(sol.stats["n_newton"]),
                                 "steps": int(sol.stats["n_steps"]),
                                 "max_constraint_residual": float(np.nanmax(np.abs(sol.constraint_residual)))}
        save()
        log(f"  {name:<12} {system.ndof:5d} DOF  {wall:7.2f} s  {sol.stats['n_newton']} Newton iterations")
        return sol

    log(f"falling plate: {cfg.size} m square, E = {cfg.E:g} Pa, {cfg.mesh}x{cfg.mesh} mesh, "
        f"t = 0..{cfg.t_end} s, h = {cfg.h}")
    full, body = cfg.model()
    s_full = go("full", full)
    red = reduce(full, boundary=["corner_00", "corner_11"], modes=cfg.modes)
    if cfg.tensors:
        red.precompute_tensors()
    from ..reduction.indicator import ErrorIndicator
    ind = [ErrorIndicator(red, every=cfg.indicator_every, length=cfg.size)] if cfg.indicator_every else []
    s_red = go("reduced", red, observers=ind)
    t = s_full.t
    C_full = _corners(full, body, s_full.q)
    C_red = _corners(full, body, red.expand(s_red.q))
    diffs = {"reduction (seed basis)": np.linalg.norm(C_red - C_full, axis=2).max(axis=1) / cfg.size}
    estimates = {}
    if ind:
        estimates[f"indicator estimate, seed basis ({red.ndof} DOF)"] = ind[0]
    if cfg.vector:
        from ..reduction.vector import VectorPOD, reduce_vector
        sets = []
        for E, tilt in ((0.8 * cfg.E, 0.0), (cfg.E, 15.0)):
            mt, _ = cfg.model(E=E, tilt_deg=tilt)
            sets.append(simulate(mt, (0.0, cfg.t_end), max(cfg.h, 1e-3), rho_inf=0.9, progress=False).q)
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            vred = reduce_vector(full, boundary=["corner_00", "corner_11"], modes=3,
                                 vector=[VectorPOD(sets, n_vectors=27)])
        ec = vred.hyper_reduce([x[::4] for x in sets], tol=1e-2, level="point")
        vind = [ErrorIndicator(vred, every=cfg.indicator_every, length=cfg.size)] if cfg.indicator_every else []
        s_vec = go("vector", vred, observers=vind)
        summary["runs"]["vector"]["basis"] = vred.summary() + "; " + ec.summary()
        C_vec = _corners(full, body, vred.expand(s_vec.q))
        diffs[f"reduction (vector basis {vred.ndof} DOF + ECSW, trained on other runs)"] = (
            np.linalg.norm(C_vec - C_full, axis=2).max(axis=1) / cfg.size)
        if vind:
            estimates[f"indicator estimate, vector basis ({vred.ndof} DOF)"] = vind[0]
    summary["indicator"] = {k: {"t": ob.t, "relative_estimate": (np.asarray(ob.estimate) / cfg.size).tolist()}
                            for k, ob in estimates.items()}

    if cfg.context:
        m2, b2 = cfg.model()
        q0 = m2.reference_coordinates().copy()
        rng = np.random.default_rng(0)
        free_dofs = np.setdiff1d(np.arange(m2.ndof), m2.constraint_set[0].dofs())
        dq = rng.standard_normal(free_dofs.size)
        q0[free_dofs] += cfg.perturbation * dq / np.abs(dq).max()
        s_p = go("perturbed", m2, q0)
        diffs[f"full vs full + {cfg.perturbation:g} m perturbation"] = (
            np.linalg.norm(_corners(m2, b2, s_p.q) - C_full, axis=2).max(axis=1) / cfg.size)
        m5, b5 = cfg.model(quadrature=5)
        s_5 = go("gauss5", m5)
        diffs["full, 5x5 vs 7x7 Gauss points"] = (
            np.linalg.norm(_corners(m5, b5, s_5.q) - C_full, axis=2).max(axis=1) / cfg.size)
        if cfg.fine_mesh:
            mf, bf = cfg.model(mesh=cfg.fine_mesh)
            s_f = go(f"mesh{cfg.fine_mesh}", mf)
            diffs[f"full {cfg.mesh}x{cfg.mesh} vs {cfg.fine_mesh}x{cfg.fine_mesh} mesh"] = (
                np.linalg.norm(_corners(mf, bf, s_f.q) - C_full, axis=2).max(axis=1) / cfg.size)

    # ---- figures
    idx = [int(np.argmin(np.abs(t - ts))) for ts in cfg.snapshot_times if ts <= cfg.t_end + 1e-12]
    times = [float(t[i]) for i in idx]
    figs = {}
    figs["snapshots"] = str(plots.snapshot_grid(
        out / "snapshots.png",
        [(f"reduced ({red.ndof} DOF)", full, [red.expand(s_red.q[i]) for i in idx]),
         (f"full ({full.ndof} DOF)", full, [s_full.q[i] for i in idx])],
        times, title="falling plate (seed Fig. 2): pinned at the near corner, released horizontally"))
    figs["corner_trajectories"] = str(_trajectories(out / "corner_trajectories.png", t, C_full,
                                                    C_red, red.ndof, full.ndof,
                                                    _corner_names(body)))
    series = [(k, np.maximum(v, 1e-16)) for k, v in diffs.items()]
    series += [(k, np.maximum(np.interp(t, ob.t, np.asarray(ob.estimate) / cfg.size), 1e-16))
               for k, ob in estimates.items()]
    figs["differences"] = str(plots.time_series(
        out / "differences.png", t, series,
        ylabel="max corner distance / plate size", logy=True, ymin=1e-7,
        title="what differs: the reduction vs the problem's own sensitivities"))
    step = max(1, int(round(0.02 / cfg.h)))
    frames = list(range(0, len(t), step))
    figs["animation"] = str(plots.animate(
        out / "animation.gif",
        [(f"reduced ({red.ndof} DOF)", full, [red.expand(s_red.q[i]) for i in frames]),
         (f"full ({full.ndof} DOF)", full, [s_full.q[i] for i in frames])],
        [float(t[i]) for i in frames], fps=20))
    summary["figures"] = figs
    windows = [T for T in (0.25, 0.5, 1.0) if T < cfg.t_end - 1e-12] + [cfg.t_end]
    summary["difference_over_plate_size"] = {
        k: {f"max_0_{T:g}s": float(v[t <= T + 1e-12].max()) for T in windows} for k, v in diffs.items()}
    summary["speed"] = {"reduced_over_full_wall_time":
                        summary["runs"]["reduced"]["wall_time_s"] / summary["runs"]["full"]["wall_time_s"]}
    save()
    log("largest distance of any corner, in % of the plate size:")
    for k, v in diffs.items():
        log(f"  {k}: " + ", ".join(f"{100 * float(v[t <= T + 1e-12].max()):.3g} % over 0-{T:g} s"
                                   for T in windows))
    for name, r in summary["runs"].items():
        log(f"  energy drift of the {name} run: {r['energy_drift_over_peak_kinetic']:.2g} of its "
            "largest kinetic energy")
    log(f"wrote {out}/summary.json, snapshots.png, corner_trajectories.png, differences.png, animation.gif, *.h5")
    return summary


def _corner_names(body) -> list[str]:
    ids = list(body.node_set("corners"))
    names = {int(body.node_set(f"corner_{ij}")[0]): f"corner_{ij}" for ij in ("00", "10", "01", "11")}
    return [names.get(int(n), f"node {n}") + (" (pinned)" if names.get(int(n)) == "corner_00" else "")
            for n in ids]


def _trajectories(path, t, cf, cr, nr, nf, names):
    """Every corner (the error measure is the largest over all four), full solid, reduced
    dashed, one colour per corner."""
    plt = plots._mpl()
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.5), sharex=True)
    for k, (ax, lab) in enumerate(zip(axes, "XYZ")):
        for c, name in enumerate(names):
            ax.plot(t, cf[:, c, k], color=f"C{c}", lw=1.3, label=name if k == 0 else None)
            ax.plot(t, cr[:, c, k], "--", color=f"C{c}", lw=1.0)
        ax.set_ylabel(f"{lab} [m]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, ncol=2, loc="lower left")
    axes[0].set_title(f"corners: full ({nf} DOF) solid, reduced ({nr} DOF) dashed")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
