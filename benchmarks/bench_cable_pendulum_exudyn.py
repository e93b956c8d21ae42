"""Dynamic cable pendulum: ancflex planar ANCF cable against Exudyn's ANCFCable2D.

Problem (a classic ANCF benchmark): L = 1.2 m, A = 0.0018 m^2, I = 1.215e-8 m^4,
rho = 5540 kg/m^3, E = 0.7 MPa; pinned at x = 0 (position fixed, slope free), released from
rest in the horizontal position under gravity g = 9.81 m/s^2.  1000 steps of h = 1e-4 s
(t = 0.1 s), 8, 32, 128, 512 equal elements, the same nodes in both codes.

Both: generalized-alpha (index 3, rho_inf = 0.8), Newton with relative tolerance 1e-8 and
absolute tolerance 1e-10 (ancflex: weighted increment and residual norms, see
ancflex.integrate.generalized_alpha; Exudyn: its residual norm relative to the initial
residual; the numbers are equal, their meaning differs slightly), one thread each
(Exudyn ``parallel.numberOfThreads = 1``; ancflex ``simulate(blas_threads=1)``).  Exudyn uses
modified Newton by default; ancflex is run with full and with modified Newton on its
compiled path (``ancflex.integrate._compiled``, numba) and with modified Newton on the Python
path (``compiled=False``), whose tip the compiled runs must reproduce (to 1e-8 m; they run
the same algorithm).  The JIT compile time (or the load from numba's on-disk cache) is
measured once by a short warm-up run and printed separately; it is not in the timings.
Exudyn's linear solver: the faster of EXUdense and EigenSparse for each size (both timed).

Printed: wall time of the time loop (model built, not timed; the CPU-time ratio too, which
is less disturbed by other processes on a shared machine; both codes run single-threaded), Newton iterations and
Jacobian evaluations (Exudyn: ``it.newtonStepsCount``, ``it.newtonJacobiCount``), the ratio
ancflex / Exudyn, and the tip positions of both.  The elements differ (ancflex: linearised
curvature ``r_xx``, constant bending stiffness, Green axial strain; Exudyn: nonlinear
curvature and engineering strain ``|r_x| - 1``), so the tips agree only up to the
discretisation and strain-measure differences.

Run::

    .venv/bin/python benchmarks/bench_cable_pendulum_exudyn.py [--sizes 8 32 128 512] [--repeat 2]

(needs the ``bench`` extra: ``pip install -e .[bench]`` installs ``exudyn``)
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from _exudyn_cable import exudyn_pendulum  # benchmarks/: the shared Exudyn model

from ancflex import Material, Model
from ancflex.integrate import simulate

L, A, I, RHO, E, G = 1.2, 0.0018, 1.215e-8, 5540.0, 0.7e6, 9.81
H, N_STEPS, RHO_INF, RTOL, ATOL = 1e-4, 1000, 0.8, 1e-8, 1e-10


def cable_mesh(nel: int):
    try:
        from ancflex.mesh.lines import straight_line
        return straight_line([0.0, 0.0], [L, 0.0], nel)
    except ImportError:
        from ancflex.mesh.base import ElementBlock, Mesh
        x = np.linspace(0.0, L, nel + 1)
        coords = np.zeros((nel + 1, 2, 2))
        coords[:, 0, 0], coords[:, 1, 0] = x, 1.0
        blk = ElementBlock("cable", np.stack([np.arange(nel), np.arange(1, nel + 1)], 1),
                           ("r", "r_x"), np.full(nel, L / nel))
        return Mesh(2, ("r", "r_x"), coords, [blk], {"start": [0], "end": [nel]})


def ancflex_run(nel: int, newton: str, compiled: bool = True, n_steps: int = N_STEPS):
    m = Model(2)
    body = m.add_mesh(cable_mesh(nel), material=Material(E=E, rho=RHO), area=A, inertia=I)
    m.fix(body.node_set("start"), ("r",))
    m.set_gravity([0.0, -G])
    m.finalize()
    tip = int(body.node_set("end")[0])
    t0, c0 = time.perf_counter(), time.process_time()
    sol = simulate(m, (0.0, n_steps * H), H, rho_inf=RHO_INF, newton=newton, rtol=RTOL,
                   atol=ATOL, progress=False, blas_threads=1, compiled=compiled)
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    st = sol.stats
    return dict(t=dt, cpu=cpu, tip=m.node_positions(sol.q[-1], [tip])[0], newton=st["n_newton"],
                jac=st["n_jac"], fact=st["n_factorizations"], steps=st["n_steps"],
                solver=sol.stats.get("linear_solver", ""))


def exudyn_run(nel: int, solver: str):
    import exudyn as exu
    SC, mbs, nodes = exudyn_pendulum(nel, L=L, A=A, I=I, rho=RHO, E=E, g=G)
    ss = exu.SimulationSettings()
    ti = ss.timeIntegration
    ti.numberOfSteps = N_STEPS
    ti.endTime = N_STEPS * H
    ti.generalizedAlpha.spectralRadius = RHO_INF
    ti.newton.relativeTolerance = RTOL
    ti.newton.absoluteTolerance = ATOL
    ti.verboseMode = 0
    ti.adaptiveStep = False
    ss.solution.file.write = False
    ss.parallel.numberOfThreads = 1
    ss.show.computationTime = False
    ss.show.statistics = False
    ss.linearSolver.solverType = (exu.LinearSolverType.EigenSparse if solver == "sparse"
                                  else exu.LinearSolverType.EXUdense)
    sv = exu.MainSolverImplicitSecondOrder()
    t0, c0 = time.perf_counter(), time.process_time()
    ok = sv.SolveSystem(mbs, ss)
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    if ok is False:
        raise RuntimeError(f"Exudyn dynamic solve failed with {nel} elements")
    pos = mbs.GetNodeOutput(nodes[-1], exu.OutputVariableType.Position)
    return dict(t=dt, cpu=cpu, tip=np.asarray(pos[:2]), newton=sv.it.newtonStepsCount,
                jac=sv.it.newtonJacobiCount, solver=solver)


def best(fn, repeat):
    runs = [fn() for _ in range(repeat)]
    out = dict(runs[0])
    out["t"] = min(r["t"] for r in runs)
    out["cpu"] = min(r["cpu"] for r in runs)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[8, 32, 128, 512])
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    import os

    import exudyn
    print(f"cable pendulum, {N_STEPS} steps of {H:g} s, rho_inf = {RHO_INF}, rtol = {RTOL:g}, "
          f"atol = {ATOL:g}; Exudyn {exudyn.__version__}; load average "
          f"{os.getloadavg()[0]:.1f}")
    t0 = time.perf_counter()
    ancflex_run(4, "modified", n_steps=3)
    ancflex_run(4, "full", n_steps=3)
    print(f"JIT compile or cache load of the compiled path (first run, not in the timings): "
          f"{time.perf_counter() - t0:.2f} s")
    hdr = (f"{'nel':>4} {'ndof':>5} | {'code':<24} {'t [s]':>7} {'Newton':>7} {'Jac':>6} | "
           f"{'ratio':>6} | tip (x, y) [m]")
    print(hdr)
    print("-" * len(hdr))
    for nel in args.sizes:
        ex = [best(lambda s=s: exudyn_run(nel, s), args.repeat)
              for s in (("dense", "sparse") if nel <= 128 else ("sparse",))]
        exb = min(ex, key=lambda r: r["t"])
        rows = [("ancflex full (compiled)", best(lambda: ancflex_run(nel, "full"), args.repeat)),
                ("ancflex modified (compiled)",
                 best(lambda: ancflex_run(nel, "modified"), args.repeat)),
                ("ancflex modified (Python)",
                 best(lambda: ancflex_run(nel, "modified", False), 1))]
        rows += [(f"Exudyn ({r['solver']})", r) for r in ex]
        for name, r in rows:
            ratio = f"{r['t'] / exb['t']:6.2f}" if name.startswith("ancflex") else "      "
            print(f"{nel:4d} {4 * (nel + 1):5d} | {name:<24} {r['t']:7.3f} {r['newton']:7d} "
                  f"{r['jac']:6d} | {ratio} | ({r['tip'][0]: .6f}, {r['tip'][1]: .6f})")
        print(f"{'':11}| tip difference ancflex - Exudyn: "
              f"{np.linalg.norm(rows[0][1]['tip'] - exb['tip']):.2e} m; ratio against Exudyn's "
              f"faster solver ({exb['solver']})")
        dtip = max(np.linalg.norm(rows[i][1]["tip"] - rows[2][1]["tip"]) for i in (0, 1))
        excpu = min(r["cpu"] for r in ex)
        print(f"{'':11}| tip difference compiled - Python path: {dtip:.2e} m; best ratio "
              f"{min(rows[0][1]['t'], rows[1][1]['t']) / exb['t']:.2f} (wall), "
              f"{min(rows[0][1]['cpu'], rows[1][1]['cpu']) / excpu:.2f} (CPU time, less "
              "sensitive to the machine's load)", flush=True)


if __name__ == "__main__":
    main()
