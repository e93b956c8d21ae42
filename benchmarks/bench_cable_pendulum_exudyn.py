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

What each timer covers (the same work on both sides, model building outside both):

* ancflex: the ``simulate()`` call -- the integrator set-up (compiled description of the
  model, initial accelerations: two solves for the perturbed start, initial consistency
  check), the steps, every step's ``q, v, a, lambda``, residuals and energy recorded in
  memory, the ``Solution`` arrays;
* Exudyn: ``SolveSystem()`` -- ``InitializeSolver`` (checks, initial accelerations,
  allocation), the steps, ``FinalizeSolver``; no solution file and nothing recorded per
  step (so ancflex does a little more).

The codes run interleaved (Exudyn dense, Exudyn sparse, ancflex full, ancflex modified, then
the next repeat), so every code sees the same machine load.  Printed per code: wall time
best / median / max over the repeats and the best CPU time (``time.process_time``, less
disturbed by other processes on a shared machine), Newton iterations and Jacobian
evaluations (Exudyn: ``it.newtonStepsCount``, ``it.newtonJacobiCount``), the tip; per size
the ratio ancflex (modified Newton) / Exudyn's faster solver, best-of-repeats and per repeat
(run i against run i), and the fixed cost of both codes (CPU time of an ancflex run of one
step; Exudyn's ``InitializeSolver`` + ``FinalizeSolver``).  The elements differ (ancflex:
linearised curvature ``r_xx``, constant bending stiffness, Green axial strain; Exudyn:
nonlinear curvature and engineering strain ``|r_x| - 1``), so the tips agree only up to the
discretisation and strain-measure differences.

Run::

    .venv/bin/python benchmarks/bench_cable_pendulum_exudyn.py [--sizes 8 32 128 512] [--repeat 3] [--no-python]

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


def _exudyn_settings(exu, solver: str):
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
    return ss


def exudyn_run(nel: int, solver: str):
    import exudyn as exu
    SC, mbs, nodes = exudyn_pendulum(nel, L=L, A=A, I=I, rho=RHO, E=E, g=G)
    ss = _exudyn_settings(exu, solver)
    sv = exu.MainSolverImplicitSecondOrder()
    t0, c0 = time.perf_counter(), time.process_time()
    ok = sv.SolveSystem(mbs, ss)
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    if ok is False:
        raise RuntimeError(f"Exudyn dynamic solve failed with {nel} elements")
    pos = mbs.GetNodeOutput(nodes[-1], exu.OutputVariableType.Position)
    return dict(t=dt, cpu=cpu, tip=np.asarray(pos[:2]), newton=sv.it.newtonStepsCount,
                jac=sv.it.newtonJacobiCount, solver=solver)


def stats3(x):
    """best, median, max."""
    x = np.sort(np.asarray(x, dtype=float))
    return x[0], float(np.median(x)), x[-1]


def fixed_costs(nel: int, solver: str, repeat: int):
    """CPU time of what does not scale with the steps: ancflex ``simulate`` over one step
    (integrator set-up, one step, the Solution) and Exudyn's ``InitializeSolver`` +
    ``FinalizeSolver`` (same settings as :func:`exudyn_run`)."""
    import exudyn as exu
    anc, ex = [], []
    for _ in range(repeat):
        anc.append(ancflex_run(nel, "modified", n_steps=1)["cpu"])
        SC, mbs, nodes = exudyn_pendulum(nel, L=L, A=A, I=I, rho=RHO, E=E, g=G)
        ss = _exudyn_settings(exu, solver)
        ss.timeIntegration.numberOfSteps = 1
        ss.timeIntegration.endTime = H
        sv = exu.MainSolverImplicitSecondOrder()
        c0 = time.process_time()
        sv.InitializeSolver(mbs, ss)
        c1 = time.process_time()
        sv.SolveSteps(mbs, ss)
        c2 = time.process_time()
        sv.FinalizeSolver(mbs, ss)
        ex.append((c1 - c0) + (time.process_time() - c2))
    return min(anc), min(ex)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[8, 32, 128, 512])
    ap.add_argument("--repeat", type=int, default=3,
                    help="timed runs of every code and size, interleaved (default 3)")
    ap.add_argument("--no-python", action="store_true",
                    help="skip the (slow) Python-path reference run")
    args = ap.parse_args()
    import os

    import exudyn
    print(f"cable pendulum, {N_STEPS} steps of {H:g} s, rho_inf = {RHO_INF}, rtol = {RTOL:g}, "
          f"atol = {ATOL:g}; Exudyn {exudyn.__version__}; load average "
          f"{os.getloadavg()[0]:.1f} (2 cores)")
    print("timers: ancflex = the simulate() call (integrator set-up with the initial "
          "accelerations, the steps, every step's state recorded in memory, the Solution); "
          "Exudyn = SolveSystem() (InitializeSolver, the steps, FinalizeSolver; no solution "
          "file, nothing recorded per step); model building is outside both")
    t0 = time.perf_counter()
    ancflex_run(4, "modified", n_steps=3)
    ancflex_run(4, "full", n_steps=3)
    print(f"JIT compile or cache load of the compiled path (first run, not in the timings): "
          f"{time.perf_counter() - t0:.2f} s")
    hdr = (f"{'nel':>4} {'ndof':>5} | {'code':<28} {'wall best/median/max [ms]':>26} "
           f"{'CPU best [ms]':>13} {'Newton':>7} {'Jac':>5} | tip (x, y) [m]")
    print(hdr)
    print("-" * len(hdr))
    summary = []
    for nel in args.sizes:
        solvers = ("dense", "sparse") if nel <= 128 else ("sparse",)
        codes = [(f"Exudyn ({s})", lambda s=s: exudyn_run(nel, s)) for s in solvers]
        codes += [("ancflex full (compiled)", lambda: ancflex_run(nel, "full")),
                  ("ancflex modified (compiled)", lambda: ancflex_run(nel, "modified"))]
        runs = {name: [] for name, _ in codes}
        for _ in range(args.repeat):            # interleaved: every code sees the same load
            for name, fn in codes:
                runs[name].append(fn())
        ref = None
        if not args.no_python:
            ref = ancflex_run(nel, "modified", False)
        # Exudyn's faster solver, per repeat
        ex_names = [n for n in runs if n.startswith("Exudyn")]
        ex_best = min(ex_names, key=lambda n: stats3([r["t"] for r in runs[n]])[1])
        for name, rs in runs.items():
            w = stats3([r["t"] for r in rs])
            c = stats3([r["cpu"] for r in rs])
            r0 = rs[0]
            print(f"{nel:4d} {4 * (nel + 1):5d} | {name:<28} {w[0] * 1e3:8.1f} {w[1] * 1e3:8.1f} "
                  f"{w[2] * 1e3:8.1f} {c[0] * 1e3:13.1f} {r0['newton']:7d} {r0['jac']:5d} | "
                  f"({r0['tip'][0]: .8f}, {r0['tip'][1]: .8f})")
        if ref is not None:
            print(f"{nel:4d} {4 * (nel + 1):5d} | {'ancflex modified (Python)':<28} "
                  f"{ref['t'] * 1e3:8.1f} {'':8} {'':8} {ref['cpu'] * 1e3:13.1f} "
                  f"{ref['newton']:7d} {ref['jac']:5d} | ({ref['tip'][0]: .8f}, "
                  f"{ref['tip'][1]: .8f})")
        anc = runs["ancflex modified (compiled)"]
        exr = runs[ex_best]
        # paired ratios: ancflex run i / Exudyn run i (same moment, same load)
        pw = stats3([a["t"] / e["t"] for a, e in zip(anc, exr)])
        pc = stats3([a["cpu"] / e["cpu"] for a, e in zip(anc, exr)])
        rb = min(a["t"] for a in anc) / min(e["t"] for e in exr)
        rcb = min(a["cpu"] for a in anc) / min(e["cpu"] for e in exr)
        print(f"{'':11}| ratio ancflex modified / {ex_best}: best-of-{args.repeat} wall "
              f"{rb:.2f}, CPU {rcb:.2f}; per repeat wall {pw[0]:.2f} / {pw[1]:.2f} / "
              f"{pw[2]:.2f} (best/median/max), CPU {pc[0]:.2f} / {pc[1]:.2f} / {pc[2]:.2f}")
        fa, fe = fixed_costs(nel, "sparse" if nel > 128 else ex_best.split("(")[1][:-1], 3)
        print(f"{'':11}| fixed cost (CPU, best of 3): ancflex simulate() of 1 step "
              f"{fa * 1e3:.2f} ms, Exudyn Initialize+FinalizeSolver {fe * 1e3:.2f} ms; "
              f"ancflex per step {(min(a['cpu'] for a in anc) - fa) / (N_STEPS - 1) * 1e6:.1f} us")
        dtip_ex = np.linalg.norm(anc[0]["tip"] - exr[0]["tip"])
        msg = f"tip difference ancflex - Exudyn {dtip_ex:.2e} m"
        if ref is not None:
            dtip = max(np.linalg.norm(runs[n][0]["tip"] - ref["tip"])
                       for n in ("ancflex full (compiled)", "ancflex modified (compiled)"))
            msg += f"; compiled - Python path {dtip:.2e} m"
        print(f"{'':11}| {msg}", flush=True)
        summary.append((nel, rb, rcb, pw, pc, os.getloadavg()[0]))
    print("\nsummary (ancflex modified Newton / Exudyn's faster solver; per-repeat paired "
          "ratios best / median / max):")
    print(f"{'nel':>4} | {'wall, best-of':>13} {'CPU, best-of':>12} | {'wall per repeat':>20} | "
          f"{'CPU per repeat':>20} | load")
    for nel, rb, rcb, pw, pc, ld in summary:
        print(f"{nel:4d} | {rb:13.2f} {rcb:12.2f} | {pw[0]:6.2f} {pw[1]:6.2f} {pw[2]:6.2f} | "
              f"{pc[0]:6.2f} {pc[1]:6.2f} {pc[2]:6.2f} | {ld:.1f}")


if __name__ == "__main__":
    main()
