"""Membrane force + tangent of the bicubic ANCF plate: time per element, 2x2 ... 64x64.

For each mesh, in microseconds per element (best of ``--repeat``, 1 BLAS thread):

* ``np kernel``: the numpy kernel (force + 48x48 tangent of every element, 7x7 Gauss points,
  ``Plate.nonlinear_force_and_tangent_native``);
* ``nb kernel``: the compiled kernel (``SymmetricPlateKernel``: numba, the pair symmetries of
  the sum factorisation) into a (nel, 2304) buffer;
* ``np assembled`` / ``nb assembled``: ``Model.internal_force_and_tangent`` (kernel + scatter
  into the global CSR data + ``K_c q``) with ``compiled_kernels`` off / on;
* ``force only``: ``Plate.nonlinear_force`` (numpy; what modified Newton evaluates);

and the ratios numpy / compiled; then the compiled kernel's CPU time (``time.process_time``:
steadier than the wall time on a shared machine) per element for the kernel and the
assembled force + tangent.  Goal (issue 10): force + tangent < 8 us per element at 64 x 64.

    python benchmarks/bench_plate_kernels.py [--repeat 3] [--sizes 2 4 8 16 32 64]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from ancflex import Material, Model, rectangular_plate


def best_of(fn, repeat, clock=time.perf_counter):
    best = np.inf
    for _ in range(repeat):
        t0 = clock()
        fn()
        best = min(best, clock() - t0)
    return best


def build(n, quadrature, compiled):
    m = Model(3)
    m.add_mesh(rectangular_plate(1.0, 1.0, n, n), material=Material(1e5, 7810.0, 0.3),
               thickness=0.01, quadrature=quadrature)
    m.dense_tangent = False
    m.compiled_kernels = compiled
    m.finalize()
    return m


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quadrature", type=int, default=7)
    ap.add_argument("--sizes", type=int, nargs="+", default=[2, 4, 8, 16, 32, 64])
    ap.add_argument("--threads", type=int, default=1,
                    help="BLAS threads (default 1, as the solvers use; 0: library default)")
    args = ap.parse_args()
    from threadpoolctl import threadpool_limits
    if args.threads:
        threadpool_limits(args.threads, user_api="blas")
    from ancflex.elements._plate_compiled import HAVE_NUMBA
    print(f"BLAS threads: {args.threads or 'library default'}; numba: {HAVE_NUMBA}")
    rng = np.random.default_rng(0)
    if HAVE_NUMBA:     # compile (or load from the on-disk cache) outside the timings
        t0 = time.perf_counter()
        m = build(2, args.quadrature, True)
        m.internal_force_and_tangent(m.reference_coordinates())
        print(f"first compiled call (compile or cache load): {time.perf_counter() - t0:.2f} s")
    print(f"{'mesh':>8} {'nel':>6} {'np kernel':>10} {'nb kernel':>10} {'ratio':>6} "
          f"{'np assembled':>13} {'nb assembled':>13} {'ratio':>6} {'force only':>11}")
    for n in args.sizes:
        m0 = build(n, args.quadrature, False)
        q = m0.reference_coordinates() + 1e-3 * rng.standard_normal(m0.ndof)
        g = m0.groups[0]
        X = q.reshape(m0.nscalar, 3)[g.scalar_conn]
        us = 1e6 / g.family.nel
        tk = best_of(lambda: g.family.nonlinear_force_and_tangent_native(X), args.repeat) * us
        ta = best_of(lambda: m0.internal_force_and_tangent(q), args.repeat) * us
        tf = best_of(lambda: g.family.nonlinear_force(X), args.repeat) * us
        line = f"{n:>3} x {n:<3} {g.family.nel:6d} {tk:10.2f}"
        if HAVE_NUMBA:
            m1 = build(n, args.quadrature, True)
            ck = m1.groups[0].compiled
            tck = best_of(lambda: ck.force_and_local_tangent(X), args.repeat) * us
            tca = best_of(lambda: m1.internal_force_and_tangent(q), args.repeat) * us
            cpu_k = best_of(lambda: ck.force_and_local_tangent(X), args.repeat,
                            time.process_time) * us
            cpu_a = best_of(lambda: m1.internal_force_and_tangent(q), args.repeat,
                            time.process_time) * us
            line += (f" {tck:10.2f} {tk / tck:6.2f} {ta:13.2f} {tca:13.2f} {ta / tca:6.2f}"
                     f" {tf:11.2f} | cpu: nb kernel {cpu_k:6.2f}, nb assembled {cpu_a:6.2f}")
        else:
            line += f" {'-':>10} {'-':>6} {ta:13.2f} {'-':>13} {'-':>6} {tf:11.2f}"
        print(line, flush=True)


if __name__ == "__main__":
    main()
