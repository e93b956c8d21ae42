"""Issue 8: wall time of a vector-basis + ECSW reduced falling plate vs the full model, side by side.

The basis (boundary constraint modes of corner_00 + corner_11, 3 Kronecker modes, 27 vector
POD vectors = 60 DOF) and the Gauss-point ECSW sample are trained on two OTHER full runs of the
same mesh (E = 0.08 MPa; tilted +15 deg; h = 1e-3 s over 0-T_train), then the seed's plate is
run full and reduced at the same step h = 2.5e-4 s over 0-T. Printed: wall times (integration
only; setup separately), their ratio, the corner error of the reduced run vs the full one.

Run: ``python benchmarks/bench_reduction_vector.py [--mesh 8] [--T 0.1] [--T-train 0.25]``.
"""
from __future__ import annotations

import argparse
import importlib.util
import sys
import time
import warnings
from pathlib import Path

import numpy as np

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
    a = ap.parse_args(argv)
    n = a.mesh
    t0 = time.perf_counter()
    sets = []
    for cfg in (S.Config(n, E=0.8e5), S.Config(n, tilt_deg=15.0)):
        m, _ = S.build(cfg)
        sets.append(simulate(m, (0.0, a.T_train), 1e-3, rho_inf=S.RHO_INF, progress=False).q)
    print(f"training: 2 full {n}x{n} runs of {a.T_train} s at h = 1e-3 ({time.perf_counter() - t0:.0f} s)")
    model, body = S.build(S.Config(n))
    idx = S.corner_dofs(model, body)
    t1 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        red = reduce_vector(model, boundary=list(S.SEED_BOUNDARY), modes=3,
                            vector=[VectorPOD(sets, n_vectors=27)])
    ec = red.hyper_reduce([s[::4] for s in sets], tol=a.tol, level="point")
    setup = time.perf_counter() - t1
    print(f"reduced: {red.ndof} DOF, {ec.summary()}, setup {setup:.1f} s")
    rows = []
    for label, system, newton in (("full", model, "full"), ("full, modified Newton", model, "modified"),
                                  ("reduced + ECSW", red, "full"),
                                  ("reduced + ECSW, modified Newton", red, "modified")):
        sol = simulate(system, (0.0, a.T), a.h, rho_inf=S.RHO_INF, progress=False, newton=newton)
        P = (sol.q @ red.T[idx].T) if system is red else sol.q[:, idx]
        rows.append((label, system.ndof, sol.stats["wall_time"], P.reshape(-1, 4, 3), sol.stats["n_newton"]))
    ref = rows[0][3]
    best_full = min(r[2] for r in rows[:2])
    print(f"\n{n}x{n} falling plate, 0-{a.T} s, h = {a.h} (one BLAS thread)")
    print(f"{'run':34s} {'DOF':>5s} {'wall [s]':>9s} {'Newton':>7s} {'corner err / 0.3 m':>19s} {'best full / this':>17s}")
    for label, nd, w, P, nn in rows:
        err = float(np.max(np.linalg.norm(P - ref, axis=2))) / S.L
        print(f"{label:34s} {nd:5d} {w:9.2f} {nn:7d} {err:19.2e} {best_full / w:17.1f}")


if __name__ == "__main__":
    main()
