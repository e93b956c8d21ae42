"""Cable formulations against Exudyn's ANCFCable2D: the strongly stretched flexible pendulum.

Problem (a classic ANCF benchmark): L = 1.2 m, A = 0.0018 m^2, I = 1.215e-8 m^4,
rho = 5540 kg/m^3, E = 0.7 MPa; pinned at x = 0 (position fixed, slope free), released from
rest in the horizontal position under gravity g = 9.81 m/s^2; tip position at t = 1 s.
Both codes: the same nodes, generalized-alpha (rho_inf = 0.8), h = 1e-3 s, Newton relative
tolerance 1e-8, absolute 1e-10 (see bench_cable_pendulum_exudyn.py for the solver settings).

ancflex is run with the four cable formulations (``strain`` x ``curvature``):

* ``green/linear``     the seed's split (default): Green strain, linearised curvature r_xx;
* ``eng/linear``       engineering strain |r_x| - |r0_x|, linearised curvature;
* ``green/exact``      Green strain, material curvature (r_x x r_xx)/|r_x|^2;
* ``eng/exact``        Exudyn's ANCFCable2D energy.

Printed per mesh: the tip difference to Exudyn [mm], the largest nodal stretch
``max |r_x| - 1`` over the run (the strain level), and the wall time of the time loop.
``--stiffness`` repeats the 16-element case with E scaled (strain level from 30 % down to
0.03 %) to show when the formulations agree: that table is docs/cable.md section 6.

Run::

    .venv/bin/python benchmarks/bench_cable_formulations_exudyn.py [--sizes 8 16 64]
        [--t-end 1.0] [--h 1e-3] [--stiffness]

(needs the ``bench`` extra: ``pip install -e .[bench]`` installs ``exudyn``)
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from _exudyn_cable import exudyn_pendulum  # benchmarks/: the shared Exudyn model

from ancflex import Material, Model
from ancflex.integrate import simulate
from ancflex.mesh.lines import straight_line

L, A, I, RHO, E, G = 1.2, 0.0018, 1.215e-8, 5540.0, 0.7e6, 9.81
RHO_INF, RTOL, ATOL = 0.8, 1e-8, 1e-10
FORMULATIONS = {"green/linear": {}, "eng/linear": {"strain": "engineering"},
                "green/exact": {"curvature": "exact"},
                "eng/exact": {"strain": "engineering", "curvature": "exact"}}


def ancflex_run(nel: int, h: float, t_end: float, E: float = E, **params):
    m = Model(2)
    body = m.add_mesh(straight_line([0.0, 0.0], [L, 0.0], nel), material=Material(E=E, rho=RHO),
                      area=A, inertia=I, **params)
    m.fix(body.node_set("start"), ("r",))
    m.set_gravity([0.0, -G])
    m.finalize()
    tip = int(body.node_set("end")[0])
    t0 = time.perf_counter()
    sol = simulate(m, (0.0, t_end), h, rho_inf=RHO_INF, newton="full", rtol=RTOL, atol=ATOL,
                   progress=False, blas_threads=1)
    dt = time.perf_counter() - t0
    grads = m.dofs(body.nodes, ("r_x",))
    rx = np.asarray(sol.q)[:, grads].reshape(len(sol.q), -1, 2)
    stretch = float(np.abs(np.linalg.norm(rx, axis=-1) - 1.0).max())
    return m.node_positions(sol.q[-1], [tip])[0], stretch, dt


def exudyn_run(nel: int, h: float, t_end: float, E: float = E):
    import exudyn as exu
    SC, mbs, nodes = exudyn_pendulum(nel, L=L, A=A, I=I, rho=RHO, E=E, g=G)
    ss = exu.SimulationSettings()
    ti = ss.timeIntegration
    ti.numberOfSteps = int(round(t_end / h))
    ti.endTime = t_end
    ti.generalizedAlpha.spectralRadius = RHO_INF
    ti.newton.relativeTolerance = RTOL
    ti.newton.absoluteTolerance = ATOL
    ti.verboseMode = 0
    ti.adaptiveStep = False
    ss.solution.file.write = False
    ss.parallel.numberOfThreads = 1
    ss.show.computationTime = False
    ss.show.statistics = False
    ss.linearSolver.solverType = exu.LinearSolverType.EigenSparse
    sv = exu.MainSolverImplicitSecondOrder()
    t0 = time.perf_counter()
    if sv.SolveSystem(mbs, ss) is False:
        raise RuntimeError(f"Exudyn dynamic solve failed with {nel} elements")
    dt = time.perf_counter() - t0
    return np.asarray(mbs.GetNodeOutput(nodes[-1], exu.OutputVariableType.Position)[:2]), dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[8, 16, 64])
    ap.add_argument("--t-end", type=float, default=1.0)
    ap.add_argument("--h", type=float, default=1e-3)
    ap.add_argument("--stiffness", action="store_true",
                    help="also the strain-level table (16 elements, E scaled)")
    args = ap.parse_args()
    import exudyn
    print(f"flexible pendulum, t = {args.t_end:g} s, h = {args.h:g} s, rho_inf = {RHO_INF}; "
          f"Exudyn {exudyn.__version__} ANCFCable2D")
    hdr = f"{'nel':>4} | {'formulation':<13} {'|tip - Exudyn| [mm]':>20} {'max |r_x|-1':>12} {'t [s]':>7}"
    print(hdr)
    print("-" * len(hdr))
    for nel in args.sizes:
        tip_ex, t_ex = exudyn_run(nel, args.h, args.t_end)
        for name, params in FORMULATIONS.items():
            tip, stretch, dt = ancflex_run(nel, args.h, args.t_end, **params)
            print(f"{nel:4d} | {name:<13} {1e3 * np.linalg.norm(tip - tip_ex):20.3e} "
                  f"{stretch:12.3e} {dt:7.2f}")
        print(f"{nel:4d} | {'Exudyn':<13} {'tip (%.6f, %.6f)' % tuple(tip_ex):>20} {'':12} {t_ex:7.2f}")
    if args.stiffness:
        nel = 16
        print(f"\nstrain level: {nel} elements, E scaled; tip difference to Exudyn [mm] and "
              "relative to the tip's distance from the pin")
        hdr = (f"{'E [MPa]':>8} {'max |r_x|-1':>12} | " +
               " | ".join(f"{n:>13}" for n in FORMULATIONS))
        print(hdr)
        print("-" * len(hdr))
        for fac in (1.0, 10.0, 100.0, 1000.0):
            tip_ex, _ = exudyn_run(nel, args.h, args.t_end, E=E * fac)
            cols, level = [], None
            for name, params in FORMULATIONS.items():
                tip, stretch, _ = ancflex_run(nel, args.h, args.t_end, E=E * fac, **params)
                level = stretch if name == "eng/exact" else level
                d = np.linalg.norm(tip - tip_ex)
                cols.append(f"{1e3 * d:6.2f} {d / np.linalg.norm(tip_ex):6.1e}")
            print(f"{E * fac / 1e6:8.1f} {level:12.3e} | " + " | ".join(f"{c:>13}" for c in cols))


if __name__ == "__main__":
    main()
