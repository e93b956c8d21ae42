"""numpy vs numba plate membrane kernel (force + 48x48 tangent, 7x7 Gauss points), per element.

For each mesh 2x2 ... 64x64 prints, in microseconds per element:

* ``np kern`` / ``np asm``: the numpy kernel (``Plate.nonlinear_force_and_tangent_native``) and
  ``Model.internal_force_and_tangent`` (kernel + bincount into CSR), 1 BLAS thread;
* ``nb kern``: the numba kernel into a (nel, 2304) buffer;
* ``nb buf``: assembled, buffer + serial numba scatter into the CSR data;
* ``nb fused``: assembled, colored elements adding straight into the CSR data;

for 1 and 2 numba threads, and the ratio ``np asm / best nb asm``.  Assembled times include
everything ``internal_force_and_tangent`` does (K_c q, copies, building the csr_array).  The
first call's time (JIT compile, or load from the numba cache) is printed first; run the script
twice to see the cached second-process time.

    python benchmarks/bench_plate_compiled.py [--repeat 5] [--sizes 2 4 8 16 32 64]

Result (numba 0.68.1, 2 vCPUs shared with other jobs, load ~4): 1 thread, assembled, the
numba kernel is 1.7-2.0x faster than numpy at 16x16 ... 64x64 (~26-32 vs ~49 us/el); 2
threads do not help on that machine; cold compile ~9.5 s, cached ~0.3 s.  Below the ~2x bar
and far from the 5 us goal, so it was not wired into Plate/Model.  The kernel the model now
uses is ``SymmetricPlateKernel`` (same module; pair symmetries, serial, fused scatter):
``benchmarks/bench_plate_kernels.py`` compares it with numpy.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.sparse as sp

from ancflex import Material, Model, rectangular_plate


def best_of(fn, repeat):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def compiled_assembly(m, g, ck, variant):
    """Same result as ``m.internal_force_and_tangent`` with the compiled kernel for group g."""
    block_slot = np.empty(g.csr_map.size, dtype=np.int64)
    block_slot[g.family.native_order()] = g.csr_map
    ck.set_assembly(block_slot, g.scalar_conn)
    assemble = ck.assemble_fused if variant == "fused" else ck.assemble_buffer

    def run(q):
        data = m._Kc_csr_data.copy()
        Q = np.zeros((m.nscalar, 3))
        assemble(q.reshape(m.nscalar, 3)[g.scalar_conn], data, Q)
        K = sp.csr_array((data, m._csr_indices, m._csr_indptr), shape=(m.ndof, m.ndof))
        return m._Kc_mv @ (q - m.q_ref) + Q.ravel(), K
    return run


def build(n, quadrature=7, rng=None):
    m = Model(3)
    m.add_mesh(rectangular_plate(1.0, 1.0, n, n), material=Material(1e5, 7810.0, 0.3),
               thickness=0.01, quadrature=quadrature)
    m.dense_tangent = False           # CSR path for every size (what the benchmark is about)
    m.finalize()
    q = m.reference_coordinates() + 1e-3 * rng.standard_normal(m.ndof)
    return m, q


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--sizes", type=int, nargs="+", default=[2, 4, 8, 16, 32, 64])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="numba threads")
    args = ap.parse_args()
    from threadpoolctl import threadpool_limits
    threadpool_limits(1, user_api="blas")
    t_imp = time.perf_counter()
    import numba
    t_imp = time.perf_counter() - t_imp

    from ancflex.elements._plate_compiled import CompiledPlateKernel
    rng = np.random.default_rng(0)
    # first calls: compile (or load from cache) every kernel
    m, q = build(2, rng=rng)
    g = m.groups[0]
    t0 = time.perf_counter()
    ck = CompiledPlateKernel(g.family)
    ck.force_and_local_tangent(q.reshape(m.nscalar, 3)[g.scalar_conn])
    t1 = time.perf_counter()
    compiled_assembly(m, g, ck, "buffer")(q)
    t2 = time.perf_counter()
    compiled_assembly(m, g, ck, "fused")(q)
    t3 = time.perf_counter()
    print(f"numba {numba.__version__}, {numba.config.NUMBA_NUM_THREADS} threads available; "
          f"import numba {t_imp:.2f} s")
    print(f"first calls (compile or cache load): kernel {t1 - t0:.2f} s, buffer+scatter {t2 - t1:.2f} s, "
          f"fused {t3 - t2:.2f} s")
    # check once against numpy
    Q0, K0 = m.internal_force_and_tangent(q)
    Q1, K1 = compiled_assembly(m, g, ck, "fused")(q)
    print(f"check 2x2: |dQ| {np.abs(Q1 - Q0).max() / np.abs(Q0).max():.1e}, "
          f"|dK| {abs(K1 - K0).max() / abs(K0).max():.1e}")
    hdr = f"{'mesh':>9} {'nel':>5} {'np kern':>8} {'np asm':>8}"
    for th in args.threads:
        hdr += f" | {th}t: {'nb kern':>7} {'nb buf':>7} {'nb fused':>8} {'ratio':>6}"
    print("times in us per element")
    print(hdr)
    for n in args.sizes:
        m, q = build(n, rng=rng)
        g = m.groups[0]
        X = q.reshape(m.nscalar, 3)[g.scalar_conn]
        nel = g.family.nel
        us = 1e6 / nel
        tk = best_of(lambda: g.family.nonlinear_force_and_tangent_native(X), args.repeat) * us
        ta = best_of(lambda: m.internal_force_and_tangent(q), args.repeat) * us
        line = f"{n:>4} x {n:<3} {nel:5d} {tk:8.2f} {ta:8.2f}"
        ck = CompiledPlateKernel(g.family)
        buf = compiled_assembly(m, g, ck, "buffer")
        fus = compiled_assembly(m, g, ck, "fused")
        for th in args.threads:
            numba.set_num_threads(th)
            nk = best_of(lambda: ck.force_and_local_tangent(X), args.repeat) * us
            nb = best_of(lambda: buf(q), args.repeat) * us
            nf = best_of(lambda: fus(q), args.repeat) * us
            line += f" | {th}t: {nk:7.2f} {nb:7.2f} {nf:8.2f} {ta / min(nb, nf):5.1f}x"
        print(line, flush=True)


if __name__ == "__main__":
    main()
