"""Fill-reducing orderings for the sparse Cholesky factorisations (CHOLMOD user permutations).

CHOLMOD (through ``cvxopt.cholmod``; that build has no METIS) orders by AMD.  On the plates'
iteration matrices a **geometric nested dissection** does better: recursive coordinate
bisection of the positions of the unknowns (:func:`rcb_order`), split at the median of the
longer extent, the separator being the unknowns of the lower half coupled to the upper half,
parts first and separators last.  Measured (``benchmarks/bench_sparse_solvers.py
--orderings``, falling plate, ``A = M + s K`` with the pin eliminated): 9 % / 16 % less fill
than AMD at 32 x 32 / 64 x 64 and a numerical factorisation 14 % / 30 % faster.

:func:`levelset_order` is a graph nested dissection without coordinates (breadth-first level
structure, the middle level the separator), kept for the comparison: it is worse than AMD on
the plates.

The solver's option (:class:`~ancflex.solvers._sparse.SparseIterationSolver`,
:class:`~ancflex.integrate.generalized_alpha.GeneralizedAlpha`) is ``ordering = 'auto' |
'amd' | 'nested_dissection'``; see :func:`resolve_ordering`.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

#: The values of the ``ordering`` option
ORDERINGS = ("auto", "amd", "nested_dissection")
#: ``ordering='auto'`` uses nested dissection from this many free coordinates on (where it
#: was measured faster than AMD per step: docs/dynamics.md, "Orderings"), else AMD
ND_AUTO_MIN_NDOF = 10000
#: Leaf size of the recursive bisection (unknowns in a part that is not split further;
#: 96 = 32 nodes' worth of 3 components, the best of 32 ... 192 measured at 32 x 32)
ND_LEAF = 96


def check_ordering(ordering, where: str = "") -> str:
    """Return ``ordering`` or raise ``InputError`` naming the option."""
    from ..errors import InputError
    if ordering not in ORDERINGS:
        pre = f"{where}: " if where else ""
        raise InputError(f"{pre}ordering must be one of {ORDERINGS}, got {ordering!r}")
    return ordering


def resolve_ordering(ordering: str, n: int, have_positions: bool) -> str:
    """``'amd'`` or ``'nested_dissection'`` for a matrix of ``n`` free unknowns: 'auto' picks
    nested dissection from ``ND_AUTO_MIN_NDOF`` on when positions are known; without
    positions it is always AMD (an explicit 'nested_dissection' then raises)."""
    from ..errors import InputError
    check_ordering(ordering)
    if ordering == "auto":
        return "nested_dissection" if (have_positions and n >= ND_AUTO_MIN_NDOF) else "amd"
    if ordering == "nested_dissection" and not have_positions:
        raise InputError("ordering='nested_dissection' needs the positions of the coordinates "
                         "(system.dof_positions()); this system has none: use 'amd' or 'auto'")
    return ordering


def rcb_order(G, X: np.ndarray, leaf: int = ND_LEAF) -> np.ndarray:
    """Geometric nested dissection of the symmetric pattern ``G`` (n x n, any sparse format)
    with positions ``X`` (n, dim) of the unknowns: split at the median of the longer extent;
    the separator is the unknowns of the lower half coupled to the upper half; parts first,
    separators last.  Returns the permutation (``perm[k]`` = the unknown eliminated k-th)."""
    G = sp.csr_matrix(G)
    n = G.shape[0]
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[0] != n:
        raise ValueError(f"positions must have shape ({n}, dim), got {X.shape}")
    G = sp.csr_matrix((np.ones(G.nnz), G.indices, G.indptr), shape=G.shape)
    out = []
    hi = np.zeros(n)

    def rec(V):
        if V.size <= leaf:
            out.append(V)
            return
        x = X[V]
        ax = int(np.argmax(x.max(0) - x.min(0)))
        lo = x[:, ax] <= np.median(x[:, ax])
        if lo.all() or not lo.any():
            out.append(V)
            return
        hi[V[~lo]] = 1.0
        touch = (G[V[lo]] @ hi) > 0
        hi[V[~lo]] = 0.0
        rec(V[lo][~touch])
        rec(V[~lo])
        out.append(V[lo][touch])
    rec(np.arange(n))
    return np.concatenate(out) if out else np.zeros(0, dtype=np.int64)


def levelset_order(G, leaf: int = 64) -> np.ndarray:
    """Graph nested dissection without coordinates: the middle level of a breadth-first level
    structure from a pseudo-peripheral node is the separator."""
    from scipy.sparse import csgraph
    G = sp.csr_matrix(G)
    G = sp.csr_matrix((np.ones(G.nnz), G.indices, G.indptr), shape=G.shape)
    out = []

    def rec(V):
        if V.size <= leaf:
            out.append(V)
            return
        sub = G[V][:, V]
        nc, lab = csgraph.connected_components(sub, directed=False)
        if nc > 1:
            for c in range(nc):
                rec(V[lab == c])
            return
        src = 0
        for _ in range(2):
            src = int(np.argmax(csgraph.shortest_path(sub, unweighted=True, indices=src)))
        d = csgraph.shortest_path(sub, unweighted=True, indices=src).astype(int)
        mid = int(np.searchsorted(np.cumsum(np.bincount(d)), V.size / 2))
        if mid == 0 or mid >= d.max():
            out.append(V)
            return
        rec(V[d < mid])
        rec(V[d > mid])
        out.append(V[d == mid])
    rec(np.arange(G.shape[0]))
    return np.concatenate(out)


def cholmod_symbolic(chm, A, perm: np.ndarray | None):
    """``chm.symbolic(A, uplo='L')`` with CHOLMOD's AMD (``perm=None``) or with the given
    permutation used as is (``options['nmethods'] = 1`` for that call only: otherwise CHOLMOD
    also tries AMD and keeps the better)."""
    if perm is None:
        return chm.symbolic(A, uplo="L")
    import cvxopt
    old = chm.options.get("nmethods", None)
    chm.options["nmethods"] = 1
    try:
        return chm.symbolic(A, p=cvxopt.matrix(np.asarray(perm, dtype=np.int64)), uplo="L")
    finally:
        if old is None:
            chm.options.pop("nmethods", None)
        else:
            chm.options["nmethods"] = old
