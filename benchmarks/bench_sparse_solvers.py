"""Sparse factorisations of the generalized-alpha iteration matrix of a pinned plate.

The matrix is ``A = M + s K`` of the falling plate at the release (``s = beta h^2``,
``h = 1e-3``, ``rho_inf = 1``) with the pinned coordinates eliminated (symmetric positive
definite).  For each mesh it prints, in milliseconds (best of ``--repeat``):

* ``analyse``: the ordering / symbolic factorisation (once per run: the pattern is constant),
* ``numeric``: the numerical factorisation with the analysis re-used (every Newton iteration),
* ``solve``: one right-hand side,
* the relative residual ``|A x - b| / |b|``;

for SuperLU on the saddle-point system ``[[A, C^T], [C, 0]]`` (what ancflex did before), SuperLU
on the eliminated matrix, CHOLMOD through ``cvxopt.cholmod`` (supernodal), cholespy (CHOLMOD
again, no separate numeric step: every factorisation analyses), QDLDL (``qdldl``: ``update``
re-uses the elimination tree) and, when importable, MKL Pardiso (``pypardiso``; it refactors
without re-analysing when the pattern is unchanged).  The ratio column is the per-iteration
cost (``numeric + solve``) of SuperLU on the saddle system over each backend's.

Two more studies:

* ``--pcg``: conjugate gradients on ``A`` preconditioned by the CHOLMOD factor of its
  constant part ``P = M + s K_c`` (what ``sparse_solve='pcg'`` does: the scalar matrix of
  ``P = p (x) I_3`` factorised once, one solve with 3 right-hand sides per iteration):
  factor time, iterations to ``|r| <= 1e-10 |b|``, time per solve against CHOLMOD on ``A``;
* ``--orderings``: fill ``nnz(L)``, numeric factorisation and solve time of CHOLMOD with its
  AMD ordering against user permutations (``cvxopt.cholmod.symbolic(A, p=perm)`` with
  ``options['nmethods'] = 1``; the cvxopt build has no METIS): a geometric nested
  dissection (recursive coordinate bisection of the node positions, separator = the nodes
  of one half next to the other), a graph nested dissection by level sets (no coordinates)
  and reverse Cuthill-McKee, on the scalar matrix ``p`` and on ``A``.  The two nested
  dissections are the library's (:mod:`ancflex.solvers.ordering`; the geometric one is what
  ``ordering='nested_dissection'`` uses).

    python benchmarks/bench_sparse_solvers.py [--sizes 16 32 64] [--repeat 3] [--pcg] [--orderings]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from threadpoolctl import threadpool_limits

from ancflex import Material, Model, rectangular_plate
from ancflex.integrate.newton import SPLU_OPTIONS, saddle_matrix
from ancflex.solvers.ordering import levelset_order, rcb_order


def falling_plate(n: int) -> Model:
    m = Model(3)
    body = m.add_mesh(rectangular_plate(0.3, 0.3, n, n), material=Material(1.0e5, 7810.0, 0.3),
                      thickness=0.01, name="plate")
    m.fix(body.node_set("corner_00"), ("r",))
    m.set_gravity([0.0, 0.0, -9.81])
    m.finalize()
    return m


def best(fn, repeat):
    out, tb = None, np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        tb = min(tb, time.perf_counter() - t0)
    return tb, out


def backends():
    """name -> (analyse(A_lower_csc, A_full_csc) -> state, numeric(state) -> state, solve(state, b))."""
    out = {}

    def lu_an(Al, A):
        return A
    out["SuperLU (eliminated)"] = (lu_an, lambda A: spla.splu(A, **SPLU_OPTIONS),
                                   lambda lu, b: lu.solve(b))
    try:
        import cvxopt
        import cvxopt.cholmod as chm

        def ch_an(Al, A):
            Ac = cvxopt.spmatrix(Al.data, Al.indices, np.repeat(np.arange(Al.shape[0]),
                                                                np.diff(Al.indptr)), Al.shape)
            Ac.V = cvxopt.matrix(Al.data)
            return Ac, chm.symbolic(Ac, uplo="L"), Al.data

        def ch_num(st):
            Ac, F, data = st
            Ac.V = cvxopt.matrix(data)       # what a refactorisation with new values costs
            chm.numeric(Ac, F)
            return F

        def ch_solve(F, b):
            B = cvxopt.matrix(b)
            chm.solve(F, B)
            return np.array(B).ravel()
        out["CHOLMOD (cvxopt)"] = (ch_an, ch_num, ch_solve)
    except ImportError:
        pass
    try:
        import cholespy

        def cs_an(Al, A):
            Au = sp.csr_matrix(A)
            return (Au.shape[0], Au.indptr.astype(np.int32), Au.indices.astype(np.int32), Au.data)

        def cs_num(st):
            n, ip, ix, d = st
            return cholespy.CholeskySolverD(n, ip, ix, d, cholespy.MatrixType.CSR)

        def cs_solve(S, b):
            x = np.zeros_like(b)
            S.solve(np.ascontiguousarray(b), x)
            return x
        out["cholespy (CHOLMOD, no reuse)"] = (cs_an, cs_num, cs_solve)
    except ImportError:
        pass
    try:
        import qdldl

        def qd_an(Al, A):
            Au = sp.csc_matrix(sp.triu(A, format="csc"))
            return qdldl.Solver(Au, upper=True), Au

        def qd_num(st):
            S, Au = st
            S.update(Au, upper=True)
            return S
        out["QDLDL (update)"] = (qd_an, qd_num, lambda S, b: S.solve(b))
    except ImportError:
        pass
    try:
        import pypardiso

        def pa_an(Al, A):
            S = pypardiso.PyPardisoSolver(mtype=2)      # real symmetric positive definite
            Au = sp.csr_matrix(sp.triu(A, format="csr"))
            S.set_phase(11)
            S._call_pardiso(Au, np.zeros(Au.shape[0]))
            return S, Au

        def pa_num(st):
            S, Au = st
            S.set_phase(22)
            S._call_pardiso(Au, np.zeros(Au.shape[0]))
            return st

        def pa_solve(st, b):
            S, Au = st
            S.set_phase(33)
            return S._call_pardiso(Au, b)
        out["MKL Pardiso (pypardiso)"] = (pa_an, pa_num, pa_solve)
    except Exception:
        pass
    return out


def cpu_best(fn, repeat):
    out, tb = None, np.inf
    for _ in range(repeat):
        t0 = time.process_time()
        out = fn()
        tb = min(tb, time.process_time() - t0)
    return tb, out


def orderings(sizes, repeat) -> None:
    import cvxopt
    import cvxopt.cholmod as chm
    from scipy.sparse import csgraph
    print("\nCHOLMOD orderings (CPU ms, best of --repeat): AMD (CHOLMOD's default) against user "
          "permutations")
    print(f"{'mesh':>7} {'matrix':>10} {'n':>6} {'ordering':>24} {'order ms':>9} {'nnz(L)':>10} "
          f"{'numeric':>8} {'solve':>7} {'residual':>9}")
    for n in sizes:
        m = falling_plate(n)
        q, v = m.initial_state()
        s = 0.25 * 1e-3**2
        node = np.repeat(np.arange(m.nscalar // 4), 4)
        Xs = m.q_ref.reshape(-1, 3)[node * 4][:, :2]        # each scalar at its node
        p = (sp.csr_matrix(m.m_scalar) + s * sp.csr_matrix(m.k_scalar)).tocsr()[1:][:, 1:]
        K, _ = m.force_jacobians(0.0, q, v)
        A = (sp.csr_matrix(m.mass()) + s * sp.csr_matrix(K)).tocsr()[3:][:, 3:]
        for label, B, X, nrhs in (("scalar p", p, Xs[1:], 3), ("A", A, np.repeat(Xs, 3, 0)[3:], 1)):
            B = sp.csr_matrix(B)
            L = sp.tril(B, format="coo")
            Bc = cvxopt.spmatrix(L.data, L.row.astype(int), L.col.astype(int), B.shape)
            rhs = np.random.default_rng(0).standard_normal((B.shape[0], nrhs))
            for name in ("AMD", "geometric ND (RCB)", "level-set ND", "reverse Cuthill-McKee"):
                t0 = time.process_time()
                perm = None
                if name.startswith("geometric"):
                    perm = rcb_order(B, X, leaf=32 * nrhs if nrhs > 1 else 96)
                elif name.startswith("level"):
                    perm = levelset_order(B)
                elif name.startswith("reverse"):
                    perm = csgraph.reverse_cuthill_mckee(B, symmetric_mode=True)
                to = time.process_time() - t0
                if perm is None:
                    chm.options.pop("nmethods", None)
                    F = chm.symbolic(Bc, uplo="L")
                else:
                    assert np.array_equal(np.sort(perm), np.arange(B.shape[0]))
                    chm.options["nmethods"] = 1          # use the permutation as given
                    F = chm.symbolic(Bc, p=cvxopt.matrix(perm.astype(int)), uplo="L")
                chm.options.pop("nmethods", None)
                tn, _ = cpu_best(lambda: chm.numeric(Bc, F), repeat)

                def solve():
                    Xm = cvxopt.matrix(np.asfortranarray(rhs))
                    chm.solve(F, Xm)
                    return np.array(Xm)
                ts, x = cpu_best(solve, repeat)
                res = np.linalg.norm(B @ x - rhs) / np.linalg.norm(rhs)
                nnzL = len(chm.getfactor(F).V)        # (converts F: timed before)
                print(f"{n:>3} x {n:<3} {label:>10} {B.shape[0]:6d} {name:>24} {1e3 * to:9.1f} "
                      f"{nnzL:10d} {1e3 * tn:8.2f} {1e3 * ts:7.2f} {res:9.1e}", flush=True)


def pcg_study(sizes, repeat) -> None:
    from ancflex.solvers._sparse import SparseIterationSolver
    print("\nPCG preconditioned by the constant part (CPU ms; iterations to |r| <= 1e-10 |b|)")
    print(f"{'mesh':>7} {'n':>6} {'P factor':>9} {'PCG its':>8} {'PCG solve':>10} {'per it':>7} "
          f"{'CHOLMOD A numeric+solve':>24}")
    for n in sizes:
        m = falling_plate(n)
        q, v = m.initial_state()
        K, _ = m.force_jacobians(0.0, q, v)
        s = 0.25 * 1e-3**2
        M, Kc = sp.csr_matrix(m.mass()), sp.csr_matrix(m.constant_stiffness())
        Cq = m.constraint_jacobian(0.0, q)
        terms = [(M, 1.0), (sp.csr_matrix(K), s)]
        pcg = SparseIterationSolver(method="pcg")
        tp, lin = cpu_best(lambda: SparseIterationSolver(method="pcg").factor(
            terms, Cq, [(M, 1.0), (Kc, s)]), 1)
        lin = pcg.factor(terms, Cq, [(M, 1.0), (Kc, s)])
        b = np.random.default_rng(0).standard_normal(m.ndof + Cq.shape[0])
        b[m.ndof:] = 0.0
        n0 = pcg.n_pcg_iterations
        lin.solve(b)
        its = pcg.n_pcg_iterations - n0
        tsol, _ = cpu_best(lambda: lin.solve(b), repeat)
        direct = SparseIterationSolver(method="direct")
        direct.factor(terms, Cq)
        td, dl = cpu_best(lambda: direct.factor(terms, Cq), repeat)
        tds, _ = cpu_best(lambda: dl.solve(b), repeat)
        print(f"{n:>3} x {n:<3} {m.ndof:6d} {1e3 * tp:9.1f} {its:8d} {1e3 * tsol:10.2f} "
              f"{1e3 * tsol / its:7.2f} {1e3 * (td + tds):24.2f}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[8, 16, 32])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--pcg", action="store_true", help="only the PCG study")
    ap.add_argument("--orderings", action="store_true", help="only the ordering study")
    args = ap.parse_args()
    bk = backends()                  # import first: threadpoolctl limits the loaded libraries
    threadpool_limits(1)
    if args.pcg or args.orderings:
        if args.pcg:
            pcg_study(args.sizes, args.repeat)
        if args.orderings:
            orderings(args.sizes, args.repeat)
        return
    rng = np.random.default_rng(0)
    print("times in ms; ratio = SuperLU saddle (numeric + solve) / backend (numeric + solve)")
    print(f"{'mesh':>7} {'n':>6} {'backend':>30} {'analyse':>9} {'numeric':>9} {'solve':>7} "
          f"{'residual':>9} {'ratio':>6}")
    for n in args.sizes:
        m = falling_plate(n)
        q, v = m.initial_state()
        K, _ = m.force_jacobians(0.0, q, v)
        s = 0.25 * 1e-3**2
        A0 = sp.csr_matrix(m.mass()) + s * sp.csr_matrix(K)
        Cq = m.constraint_jacobian(0.0, q)
        fixed = np.unique(sp.csr_matrix(Cq).indices)
        free = np.setdiff1d(np.arange(m.ndof), fixed)
        A = sp.csc_matrix(A0[free][:, free])
        A.sort_indices()
        Al = sp.csc_matrix(sp.tril(A, format="csc"))
        Al.sort_indices()
        b = rng.standard_normal(A.shape[0])
        S = sp.csc_matrix(saddle_matrix(A0, Cq, "sparse"))
        bs = rng.standard_normal(S.shape[0])
        tn, lu = best(lambda: spla.splu(S, **SPLU_OPTIONS), args.repeat)
        ts, x = best(lambda: lu.solve(bs), args.repeat)
        ref = tn + ts
        res = np.linalg.norm(S @ x - bs) / np.linalg.norm(bs)
        print(f"{n:>3} x {n:<3} {S.shape[0]:6d} {'SuperLU (saddle, before)':>30} {'-':>9} "
              f"{1e3 * tn:9.2f} {1e3 * ts:7.2f} {res:9.1e} {1.0:6.2f}", flush=True)
        for name, (an, num, solve) in bk.items():
            try:
                ta, st = best(lambda: an(Al, A), 1)
                tn, F = best(lambda: num(st), args.repeat)
                ts, x = best(lambda: solve(F, b), args.repeat)
            except Exception as exc:
                print(f"{n:>3} x {n:<3} {A.shape[0]:6d} {name:>30} failed: {exc}")
                continue
            res = np.linalg.norm(A @ x - b) / np.linalg.norm(b)
            print(f"{n:>3} x {n:<3} {A.shape[0]:6d} {name:>30} {1e3 * ta:9.2f} {1e3 * tn:9.2f} "
                  f"{1e3 * ts:7.2f} {res:9.1e} {ref / (tn + ts):6.2f}", flush=True)


if __name__ == "__main__":
    main()
