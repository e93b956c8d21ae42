"""Issues 8 and 10: the vector-basis + Gauss-point ECSW reduced falling plate on the compiled
integrator path against the full model of the same mesh, side by side in one run.

Same basis and training as ``bench_reduction_vector.py`` (boundary constraint modes of
corner_00 + corner_11, 3 Kronecker modes, 27 vector POD vectors = 60 DOF; POD and point ECSW
trained on two OTHER full runs: E = 0.08 MPa and tilted +15 deg, h = 1e-3 s over 0-T_train).
Then the seed's plate is run at the same step h over 0-T:

* full model, modified Newton (its fastest setting: sparse path with the fixed coordinates
  eliminated, CHOLMOD, compiled plate kernel), ``--repeat`` times, the fastest counts;
* reduced + point ECSW, modified Newton, Python integrator (``compiled=False``);
* reduced + point ECSW, modified Newton, compiled integrator (``compiled=True``),
  ``--repeat`` times, the fastest counts, after one short warm-up run that loads the numba cache (compilation is not counted; it is cached on
  disk and paid once per machine).

Printed: integration wall times, Newton iterations, full / reduced ratio (best, median,
spread), the CPU time (process_time) of the repeated runs and its ratio, the load average,
and the largest corner error of each reduced run against the full one (in units of the
plate size).
All in one BLAS thread (threadpoolctl), so the ratio does not depend on the machine's cores.

Run: ``python benchmarks/bench_reduction_vector_compiled.py [--mesh 8] [--T 0.1]
[--T-train 0.25] [--h 2.5e-4] [--tol 1e-2] [--repeat 3]``.
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from ancflex.integrate import simulate
from ancflex.reduction.vector import VectorPOD, reduce_vector

_here = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("study_falling_plate", _here / "study_falling_plate.py")
S = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = S
_spec.loader.exec_module(S)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh", type=int, default=8)
    ap.add_argument("--T", type=float, default=0.1)
    ap.add_argument("--T-train", type=float, default=0.25)
    ap.add_argument("--h", type=float, default=2.5e-4)
    ap.add_argument("--tol", type=float, default=1e-2)
    ap.add_argument("--repeat", type=int, default=3,
                    help="full and compiled reduced runs (the fastest of each counts)")
    a = ap.parse_args(argv)
    n = a.mesh
    load0 = os.getloadavg()[0]
    with threadpool_limits(1):
        t0 = time.perf_counter()
        sets = []
        for cfg in (S.Config(n, E=0.8e5), S.Config(n, tilt_deg=15.0)):
            m, _ = S.build(cfg)
            sets.append(simulate(m, (0.0, a.T_train), 1e-3, rho_inf=S.RHO_INF, progress=False).q)
        print(f"training: 2 full {n}x{n} runs of {a.T_train} s at h = 1e-3 "
              f"({time.perf_counter() - t0:.0f} s)")
        model, body = S.build(S.Config(n))
        idx = S.corner_dofs(model, body)
        t1 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            red = reduce_vector(model, boundary=list(S.SEED_BOUNDARY), modes=3,
                                vector=[VectorPOD(sets, n_vectors=27)])
        ec = red.hyper_reduce([s[::4] for s in sets], tol=a.tol, level="point")
        print(f"reduced: {red.ndof} DOF, {ec.summary()}, setup {time.perf_counter() - t1:.1f} s")
        t2 = time.perf_counter()
        simulate(red, (0.0, 10 * a.h), a.h, rho_inf=S.RHO_INF, progress=False,
                 newton="modified", compiled=True)
        print(f"compiled path warm-up (numba cache load or compile): {time.perf_counter() - t2:.1f} s")

        cpu = {}

        def run(system, compiled):
            c0 = time.process_time()
            sol = simulate(system, (0.0, a.T), a.h, rho_inf=S.RHO_INF, progress=False,
                           newton="modified", compiled=compiled)
            cpu.setdefault((id(system), compiled), []).append(time.process_time() - c0)
            assert sol.stats["compiled"] is (compiled is True), sol.stats["compiled"]
            P = (sol.q @ red.T[idx].T) if system is red else sol.q[:, idx]
            return sol.stats["wall_time"], P.reshape(-1, 4, 3), sol.stats["n_newton"]

        def best_of(system, compiled):
            runs = [run(system, compiled) for _ in range(max(1, a.repeat))]
            walls = [r[0] for r in runs]
            return runs[int(np.argmin(walls))], walls

        full, full_walls = best_of(model, "auto")
        rows = [("full, modified Newton (CHOLMOD)", model.ndof, *full)]
        rows.append(("reduced + point ECSW, Python", red.ndof, *run(red, False)))
        comp, walls = best_of(red, True)
        rows.append(("reduced + point ECSW, compiled", red.ndof, *comp))
        # fixed cost of a run (set-up, start values, output): the same runs over 4 steps
        fixed = []
        for system, compiled in ((model, "auto"), (red, True)):
            fixed.append(min(simulate(system, (0.0, 4 * a.h), a.h, rho_inf=S.RHO_INF,
                                      progress=False, newton="modified",
                                      compiled=compiled).stats["wall_time"]
                             for _ in range(max(1, a.repeat))))
    ref = rows[0][3]
    full_wall = rows[0][2]
    print(f"\n{n}x{n} falling plate, 0-{a.T} s, h = {a.h}, modified Newton, one BLAS thread")
    print(f"{'run':34s} {'DOF':>5s} {'wall [s]':>9s} {'Newton':>7s} {'corner err / 0.3 m':>19s} "
          f"{'full / this':>12s}")
    for label, nd, w, P, nn in rows:
        err = float(np.max(np.linalg.norm(P - ref, axis=2))) / S.L
        print(f"{label:34s} {nd:5d} {w:9.3f} {nn:7d} {err:19.2e} {full_wall / w:12.1f}")
    print(f"full runs: {', '.join(f'{w:.3f}' for w in full_walls)} s; compiled reduced runs: "
          f"{', '.join(f'{w:.3f}' for w in walls)} s (the fastest of each counts)")
    print(f"full / reduced compiled: {full_wall / min(walls):.1f}x (spread "
          f"{min(full_walls) / max(walls):.1f}-{max(full_walls) / min(walls):.1f}x); median "
          f"{np.median(full_walls) / np.median(walls):.1f}x")
    cf, cr = cpu[(id(model), "auto")], cpu[(id(red), True)]
    print(f"CPU time (process_time, whole simulate call): full {', '.join(f'{c:.3f}' for c in cf)} s; "
          f"reduced compiled {', '.join(f'{c:.3f}' for c in cr)} s; best {min(cf) / min(cr):.1f}x, "
          f"median {np.median(cf) / np.median(cr):.1f}x")
    print(f"load average (1 min) at the start / end: {load0:.1f} / {os.getloadavg()[0]:.1f}")
    ff, fr = fixed
    print(f"fixed cost of a 4-step run: full {ff * 1e3:.1f} ms, reduced compiled {fr * 1e3:.1f} ms; "
          f"per step without it: {(full_wall - ff) / (min(walls) - fr):.1f}x")


if __name__ == "__main__":
    main()
