"""Membrane force + tangent of the bicubic ANCF plate: time per element, 2x2 ... 64x64.

Prints, for each mesh, the element kernel time (force + 48x48 tangent of every element, 7x7
Gauss points) and the assembled time (kernel + scatter into the global sparse pattern), per
element.  Goal (issue 2): linear growth, < 5 microseconds per element at 64 x 64.

    python benchmarks/bench_plate_kernels.py [--repeat 3]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from ancflex import Material, Model, rectangular_plate


def best_of(fn, repeat):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quadrature", type=int, default=7)
    ap.add_argument("--threads", type=int, default=1,
                    help="BLAS threads (default 1, as the solvers use; 0: library default)")
    args = ap.parse_args()
    from threadpoolctl import threadpool_limits
    if args.threads:
        threadpool_limits(args.threads, user_api="blas")
    print(f"BLAS threads: {args.threads or 'library default'}")
    rng = np.random.default_rng(0)
    print(f"{'mesh':>8} {'nel':>6} {'kernel us/el':>13} {'assembled us/el':>16} {'force only us/el':>17}")
    for n in (2, 4, 8, 16, 32, 64):
        m = Model(3)
        m.add_mesh(rectangular_plate(1.0, 1.0, n, n), material=Material(1e5, 7810.0, 0.3),
                   thickness=0.01, quadrature=args.quadrature)
        m.finalize()
        q = m.reference_coordinates() + 1e-3 * rng.standard_normal(m.ndof)
        g = m.groups[0]
        X = q.reshape(m.nscalar, 3)[g.scalar_conn]
        nel = g.family.nel
        tk = best_of(lambda: g.family.nonlinear_force_and_tangent(X), args.repeat)
        ta = best_of(lambda: m.internal_force_and_tangent(q), args.repeat)
        tf = best_of(lambda: g.family.nonlinear_force(X), args.repeat)
        print(f"{n:>3} x {n:<3} {nel:6d} {1e6 * tk / nel:13.2f} {1e6 * ta / nel:16.2f} {1e6 * tf / nel:17.2f}")


if __name__ == "__main__":
    main()
