"""Sparse iteration matrices with fixed coordinates eliminated, factorised by Cholesky.

The implicit integrators solve, at every Newton iteration, the saddle-point system

.. math::

    \\begin{bmatrix} A & C_q^T \\\\ C_q & 0 \\end{bmatrix}
    \\begin{bmatrix} \\Delta q \\\\ \\Delta \\mu \\end{bmatrix}
    = \\begin{bmatrix} b_q \\\\ b_c \\end{bmatrix},
    \\qquad A = \\sum_k c_k A_k \\quad (M,\\ s K,\\ s\\,\\gamma/(\\beta h)\\, D, \\dots).

:class:`SparseIterationSolver` keeps what does not change between Newton iterations and time
steps (the sparsity patterns), and per factorisation does only numerical work:

* **Pattern sum.**  The union pattern of the ``A_k`` is computed once; each term is added by
  an index map on its data array (no sparse-matrix additions).
* **Elimination of fixed coordinates.**  A constraint row with one entry (``alpha_i q_j =
  ...``: pins, clamps, supports, latches, drives of single coordinates) fixes ``Delta q_j =
  b_c,i / alpha_i``.  Those coordinates are removed; the remaining ("general") rows stay as a
  smaller saddle system on the free coordinates ``f``:
  ``[[A_ff, G_f^T], [G_f, 0]] [dq_f; dmu_G] = [b_f - A_fF dq_F; b_G - G_F dq_F]``, and the
  eliminated rows' multipliers follow from their equation rows,
  ``alpha_i dmu_i = b_j - (A dq)_j - (G^T dmu_G)_j``.  This is the same solution as the full
  saddle system (an exact rearrangement), without the zero block that forces an indefinite
  LU with pivoting.
* **Symmetric factorisation.**  When no general rows remain and ``A`` is symmetric (checked
  on the values, relative ``SYMMETRY_RTOL``: it is, for example, for ``M + s K`` of elastic
  elements with Rayleigh damping; follower loads, drag and finite-difference constraint
  stiffness are not), ``A_ff`` is factorised by supernodal Cholesky (CHOLMOD through
  ``cvxopt.cholmod``), with the symbolic analysis (fill-reducing ordering, elimination tree)
  done once per pattern and re-used by every numerical factorisation.  A matrix that is not
  positive definite (a Cholesky failure), a non-symmetric one, one with general constraint
  rows or a machine without cvxopt uses SuperLU (``scipy.sparse.linalg.splu``).
* **Fill-reducing ordering** (``ordering``, :mod:`ancflex.solvers.ordering`).  CHOLMOD
  orders by AMD, or, with ``ordering='nested_dissection'`` (or 'auto' from
  ``ND_AUTO_MIN_NDOF`` free coordinates on) and the positions of the coordinates given
  (``positions``, ``system.dof_positions()``), by a geometric nested dissection of the free
  coordinates computed once per fixed set and passed to the symbolic analysis.  The PCG
  preconditioner's scalar factor uses it with an explicit 'nested_dissection' only ('auto'
  keeps AMD there: more fill on the scalar matrix, measured 3 % slower).

* **Preconditioned conjugate gradients on a constant preconditioner** (``method='pcg'``).
  The caller may pass the *constant* part of ``A`` (``constant=[(M, 1), (K_c, s), (D, s
  gamma/(beta h))]``: mass, constant bending stiffness, Rayleigh damping).  It is factorised
  by CHOLMOD once per set of coefficients (once per step size) and fixed set, and every
  solve with the current ``A_ff`` is done by PCG preconditioned with it, so no factorisation
  happens per Newton iteration: the cost is a few sparse products and triangular solves,
  about linear in the size.  For the plate, ``A = P + s K_membrane`` with ``P = M + s K_c``,
  and the eigenvalues of ``P^-1 A`` lie in ``[1, 1 + c^2 h / (4 sqrt(kappa))]`` (``c`` the
  membrane wave speed, ``kappa = D / (rho t)``: at high wave numbers bending dominates),
  independent of the mesh; measured on the falling plate 1.3 at the release and 2.4 when it
  is stretched (``benchmarks/bench_sparse_solvers.py --pcg``).  PCG stops at ``|r| <=
  pcg_rtol |b|``; when it does not converge in ``pcg_maxiter`` iterations, meets a
  non-positive curvature or the preconditioner is not positive definite, that solve (and
  the rest of this factor's) falls back to the direct factorisation of ``A_ff`` above.

The backend was chosen by measurement (``benchmarks/bench_sparse_solvers.py``): on the
falling plate's iteration matrix CHOLMOD's numerical factorisation is 3-6x faster than
SuperLU (16 x 16 ... 32 x 32 plates), QDLDL and cholespy (no numeric-only refactorisation)
are not faster than SuperLU at 32 x 32, and MKL Pardiso (``pypardiso``) is about 1.7x faster
than CHOLMOD numerically but needs the 230 MB MKL runtime, available for x86 only.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import SingularSystemError
from .ordering import ND_LEAF, check_ordering, cholmod_symbolic, rcb_order, resolve_ordering

#: ``A`` counts as symmetric when ``max |A - A^T| <= SYMMETRY_RTOL * max |A|``
SYMMETRY_RTOL = 1e-12
#: Symmetric backends tried in this order (the first importable one is used); ``superlu``
#: is always available.
SYMMETRIC_BACKENDS = ("cholmod", "superlu")
#: Solve methods of :class:`SparseIterationSolver`
METHODS = ("direct", "pcg")
#: Default PCG tolerance (relative residual) and iteration limit
PCG_RTOL = 1e-10
PCG_MAXITER = 100
#: Default weighted stop of PCG: the last update of the increment, weighted like the Newton
#: test (``w = 1 / (atol + rtol |q|)``), is below this (the error left is then about as small:
#: a thousandth of the Newton tolerance)
PCG_WTOL = 1e-3
#: With ``auto_switch``, a PCG solve needing more iterations than this (a poor preconditioner,
#: e.g. a stiff membrane or axial part at a large step) switches the solver to 'direct'
AUTO_SWITCH_ITERATIONS = 40


def check_method(method: str, pcg_rtol: float, pcg_maxiter: int, where: str = "",
                 pcg_wtol: float = PCG_WTOL) -> None:
    """Raise ``InputError`` naming the bad option."""
    from ..errors import InputError
    pre = f"{where}: " if where else ""
    if method not in METHODS:
        raise InputError(f"{pre}sparse_solve must be one of {METHODS} (or 'auto' where "
                         f"allowed), got {method!r}")
    if not (isinstance(pcg_rtol, (int, float)) and 0.0 < float(pcg_rtol) < 1.0):
        raise InputError(f"{pre}pcg_rtol must be a number in (0, 1), got {pcg_rtol!r}")
    if not (isinstance(pcg_maxiter, (int, np.integer)) and int(pcg_maxiter) >= 1):
        raise InputError(f"{pre}pcg_maxiter must be an integer >= 1, got {pcg_maxiter!r}")
    if not (isinstance(pcg_wtol, (int, float)) and 0.0 <= float(pcg_wtol) < 1.0):
        raise InputError(f"{pre}pcg_wtol must be a number in [0, 1) (0: off), got {pcg_wtol!r}")


_NB: list = []


def _numba_kernels():
    """The one-pass helpers (symmetry test, scaled sums) compiled by numba, or ``None``
    without numba; imported on first use (``import ancflex.integrate`` stays numba-free)."""
    if _NB:
        return _NB[0]
    try:
        from numba import njit
    except ImportError:  # pragma: no cover - numba is a dependency; numpy fallback
        _NB.append(None)
        return None

    @njit(cache=True)
    def asymmetry(data, lower, mirror, diag):
        """``(max |A_ij - A_ji|, max |A|)`` over the strict lower triangle and the diagonal
        (a NaN difference gives inf: the matrix then counts as not symmetric)."""
        dmax = 0.0
        amax = 0.0
        for k in range(lower.size):
            a = data[lower[k]]
            d = abs(a - data[mirror[k]])
            if d != d:
                return np.inf, amax
            if d > dmax:
                dmax = d
            if abs(a) > amax:
                amax = abs(a)
        for k in range(diag.size):
            a = abs(data[diag[k]])
            if a > amax:
                amax = a
        return dmax, amax

    @njit(cache=True)
    def scale_into(out, c, x):
        for k in range(x.size):
            out[k] = c * x[k]

    @njit(cache=True)
    def add_scaled(out, c, x):
        for k in range(x.size):
            out[k] += c * x[k]

    @njit(cache=True)
    def add_scaled_at(out, pos, c, x):
        for k in range(x.size):
            out[pos[k]] += c * x[k]

    from types import SimpleNamespace
    _NB.append(SimpleNamespace(asymmetry=asymmetry, scale_into=scale_into,
                               add_scaled=add_scaled, add_scaled_at=add_scaled_at))
    return _NB[0]


def _cholmod():
    """``(cvxopt, cvxopt.cholmod)`` or ``None`` when cvxopt is not installed."""
    try:
        import cvxopt
        import cvxopt.cholmod as chm
    except ImportError:
        return None
    return cvxopt, chm


def symmetric_backend() -> str:
    """The symmetric backend in use: ``'cholmod'`` when cvxopt imports, else ``'superlu'``."""
    for name in SYMMETRIC_BACKENDS:
        if name == "superlu" or (name == "cholmod" and _cholmod() is not None):
            return name
    return "superlu"


def _splu(A, what: str):
    from ..integrate.newton import SPLU_OPTIONS
    try:
        return spla.splu(sp.csc_matrix(A), **SPLU_OPTIONS)
    except RuntimeError as exc:  # "Factor is exactly singular"
        raise SingularSystemError(f"singular {what} ({A.shape[0]} x {A.shape[0]}): {exc}") from exc


def _subset(k: np.ndarray, keys: np.ndarray) -> bool:
    """Sorted ``k`` is contained in sorted ``keys``."""
    if k.size == 0:
        return True
    pos = np.minimum(np.searchsorted(keys, k), keys.size - 1)
    return bool(np.all(keys[pos] == k))


def _keys(indptr: np.ndarray, indices: np.ndarray, ncol: int) -> np.ndarray:
    rows = np.repeat(np.arange(indptr.size - 1, dtype=np.int64), np.diff(indptr))
    return rows * ncol + indices.astype(np.int64)


class _Pattern:
    """The union CSR pattern of the terms of ``A`` and everything derived from it."""

    def __init__(self, mats, n: int):
        tkeys = [_keys(A.indptr, A.indices, n) for A in mats]
        big = max(range(len(mats)), key=lambda i: tkeys[i].size)
        keys = tkeys[big]
        for i, k in enumerate(tkeys):      # usually every term lies in the tangent's pattern
            if i != big and not _subset(k, keys):
                keys = np.sort(np.concatenate([keys, k]))
                keys = keys[np.concatenate([[True], keys[1:] != keys[:-1]])]
        # a structurally symmetric union (explicit zeros added where needed), so that the
        # value symmetry test and the lower triangle are plain index maps
        tk = np.sort((keys % n) * n + keys // n)
        if not (tk.size == keys.size and np.array_equal(tk, keys)):
            keys = np.sort(np.concatenate([keys, tk]))
            keys = keys[np.concatenate([[True], keys[1:] != keys[:-1]])]
        rows = keys // n
        self.n = n
        self.indices = (keys % n).astype(np.int32 if n < 2**31 else np.int64)
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n))])
        self.keys = keys
        self.nnz = keys.size
        self.term_patterns = [(A.indptr.copy(), A.indices.copy()) for A in mats]
        # (the union contains every term: a term of the union's size is the union)
        self.term_maps = [np.arange(keys.size) if k.size == keys.size else np.searchsorted(keys, k)
                          for k in tkeys]
        # a term on the whole union pattern (usually the tangent) is added without indexing
        self.term_full = [pos.size == keys.size for pos in self.term_maps]
        dk = np.arange(n, dtype=np.int64) * (n + 1)
        pos = np.searchsorted(keys, dk)
        pos = np.minimum(pos, keys.size - 1)
        self.diag_pos = np.where(keys[pos] == dk, pos, -1)
        # transpose permutation: data of A^T in A's pattern
        self.tperm = np.searchsorted(keys, (keys % n) * n + keys // n)
        self.struct_symmetric = True
        self.strict_lower = np.flatnonzero(keys // n > keys % n)
        self.mirror_of_lower = self.tperm[self.strict_lower]
        self.diag_present = self.diag_pos[self.diag_pos >= 0]
        self.elim = {}      # fixed-coordinate set (bytes) -> _Elimination

    def matches(self, mats) -> bool:
        if len(mats) != len(self.term_patterns):
            return False
        for A, (ip, ix) in zip(mats, self.term_patterns):
            if A.indices is ix and A.indptr is ip:
                continue
            if not (A.indptr.size == ip.size and A.indices.size == ix.size
                    and np.array_equal(A.indptr, ip) and np.array_equal(A.indices, ix)):
                return False
        return True

    def sum(self, mats, coefs) -> np.ndarray:
        nb = _numba_kernels()
        if nb is not None:                  # one pass per term, no temporaries
            data = np.zeros(self.nnz) if not any(self.term_full) else np.empty(self.nnz)
            first = True
            for i in sorted(range(len(mats)), key=lambda i: not self.term_full[i]):
                x = np.ascontiguousarray(mats[i].data, dtype=float)
                if self.term_full[i]:
                    (nb.scale_into if first else nb.add_scaled)(data, coefs[i], x)
                    first = False
                else:
                    nb.add_scaled_at(data, self.term_maps[i], coefs[i], x)
            return data
        data = None
        for i in sorted(range(len(mats)), key=lambda i: not self.term_full[i]):
            A, c, pos = mats[i], coefs[i], self.term_maps[i]
            if data is None and self.term_full[i]:
                data = c * A.data                   # a fresh array
                continue
            if data is None:
                data = np.zeros(self.nnz)
            if self.term_full[i]:
                data += c * A.data
            else:
                data[pos] += c * A.data
        return data if data is not None else np.zeros(self.nnz)

    def csr(self, data):
        return sp.csr_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))


class _Elimination:
    """Index maps of ``A_ff`` (the free-free block) for one set of fixed coordinates."""

    def __init__(self, P: _Pattern, fixed: np.ndarray):
        n = P.n
        self.fixed = fixed
        free = np.ones(n, dtype=bool)
        free[fixed] = False
        self.free = np.flatnonzero(free)
        newidx = -np.ones(n, dtype=np.int64)
        newidx[self.free] = np.arange(self.free.size)
        r, c = P.keys // n, P.keys % n
        keep = free[r] & free[c]
        # A_ff in CSC order, all entries (SuperLU) and the lower triangle (CHOLMOD)
        fr, fc = newidx[r[keep]], newidx[c[keep]]
        pos = np.flatnonzero(keep)
        if P.struct_symmetric:
            # CSC order of A is the CSR order of A^T: entry (r, c) in CSR order is the CSC
            # entry (c, r), whose value sits at tperm
            self.ff_pos = P.tperm[pos]
            rows_csc, cols_csc = fc, fr
        else:
            order = np.lexsort((fr, fc))              # by column, then row
            self.ff_pos = pos[order]
            rows_csc, cols_csc = fr[order], fc[order]
        self.ff_rows = rows_csc.astype(np.int32)
        nf = self.free.size
        self.ff_colptr = np.concatenate([[0], np.cumsum(np.bincount(cols_csc, minlength=nf))])
        low = rows_csc >= cols_csc
        self.low_pos = self.ff_pos[low]
        self.low_rows = self.ff_rows[low]
        self.low_cols = cols_csc[low].astype(np.int32)
        self.low_colptr = np.concatenate([[0], np.cumsum(np.bincount(self.low_cols, minlength=nf))])
        # rows F of A (for the eliminated multipliers) and columns F (for dq_F != 0)
        keepF_r = ~free[r]
        self.Frow_pos = np.flatnonzero(keepF_r)
        self.Frow_r = np.searchsorted(fixed, r[keepF_r])
        self.Frow_c = c[keepF_r]
        keepF_c = ~free[c]
        self.Fcol_pos = np.flatnonzero(keepF_c)
        self.Fcol_r = r[keepF_c]
        self.Fcol_c = np.searchsorted(fixed, c[keepF_c])
        self.symbolic = None       # CHOLMOD symbolic factor (per pattern, re-used)
        self.cvx_matrix = None
        self.perm = None           # the nested-dissection permutation of the free set
        self.ordering = None       # 'amd' | 'nested_dissection' (the symbolic analysis')

    def nd_permutation(self, positions: np.ndarray) -> np.ndarray:
        """Geometric nested dissection of ``A_ff``'s pattern (computed once)."""
        if self.perm is None:
            G = sp.csc_matrix((np.ones(self.ff_rows.size), self.ff_rows, self.ff_colptr),
                              shape=(self.free.size, self.free.size))
            self.perm = rcb_order(G, positions[self.free], leaf=ND_LEAF)
        return self.perm

    def A_ff(self, data) -> sp.csc_matrix:
        nf = self.free.size
        return sp.csc_matrix((data[self.ff_pos], self.ff_rows, self.ff_colptr), shape=(nf, nf))


class _KronFactor:
    """CHOLMOD factor of a constant part ``S = s (x) I_d`` (mass, bending stiffness and
    Rayleigh damping of the ANCF elements act alike on the ``d`` components): the scalar
    matrix ``s`` is factorised (``d`` times smaller, ``d^2`` times cheaper) and a solve is
    one solve with ``d`` right-hand sides.  Used when the fixed coordinates are whole
    scalars (all ``d`` components, as a pin of ``r`` fixes them)."""

    backend = "cholmod"

    @classmethod
    def build(cls, constant, E: _Elimination, d: int = 3, ordering: str = "amd",
              positions: np.ndarray | None = None):
        n = E.free.size + E.fixed.size
        if n % d or (E.fixed.size and (E.fixed.size % d or np.any(
                E.fixed.reshape(-1, d) != E.fixed.reshape(-1, d)[:, :1] + np.arange(d)))):
            return None
        if symmetric_backend() != "cholmod":
            return None
        S = None
        for A, c in constant:
            S = c * sp.csr_matrix(A) if S is None else S + c * sp.csr_matrix(A)
        S = sp.csr_matrix(S)
        S.sum_duplicates()
        coo = S.tocoo()
        if np.any(coo.row % d != coo.col % d):
            return None
        s = sp.csr_matrix(S[0::d, 0::d])
        for k in range(1, d):
            Sk = sp.csr_matrix(S[k::d, k::d])
            if (Sk.nnz != s.nnz or not np.array_equal(Sk.indptr, s.indptr)
                    or not np.array_equal(Sk.indices, s.indices)
                    or not np.array_equal(Sk.data, s.data)):
                return None
        fixed_s = E.fixed[::d] // d
        free_s = np.setdiff1d(np.arange(n // d), fixed_s)
        self = cls()
        self.d = d
        self.free = E.free
        sf = sp.tril(s[free_s][:, free_s], format="coo")
        cvxopt, chm = _cholmod()
        A = cvxopt.spmatrix(sf.data, sf.row.astype(np.int64), sf.col.astype(np.int64),
                            (free_s.size, free_s.size))
        # 'auto' keeps AMD here: on the scalar matrix nested dissection has more fill than AMD
        # (64 x 64 plate: 1.99 M against 1.87 M) and PCG was 3 % slower with it
        self.ordering = ("amd" if ordering == "auto"
                         else resolve_ordering(ordering, E.free.size, positions is not None))
        perm = None
        if self.ordering == "nested_dissection":
            perm = rcb_order(s[free_s][:, free_s], positions[free_s * d], leaf=ND_LEAF)
        try:
            self._F = cholmod_symbolic(chm, A, perm)
            chm.numeric(A, self._F)
        except ArithmeticError:
            return None
        self._cvx, self._chm = cvxopt, chm
        self.nnz_factor = None
        return self

    def _solve_ff(self, b: np.ndarray) -> np.ndarray:
        B = self._cvx.matrix(np.asfortranarray(b.reshape(-1, self.d)))
        self._chm.solve(self._F, B)
        return np.asarray(B).reshape(-1)


class SparseIterationSolver:
    """Builds and factorises ``[[sum c_k A_k, C_q^T], [C_q, 0]]`` with the caching above.

    One instance lives as long as the integrator; :meth:`factor` returns a
    :class:`EliminatedFactor` with ``solve(b) -> x`` for the full saddle right-hand side
    ``b = [b_q; b_c]`` (the same vector and ordering as the saddle-point LU, so the caller
    does not change).
    """

    def __init__(self, what: str = "iteration matrix", *, method: str = "direct",
                 pcg_rtol: float = PCG_RTOL, pcg_maxiter: int = PCG_MAXITER,
                 auto_switch: bool = False, pcg_wtol: float = PCG_WTOL,
                 ordering: str = "auto", positions: np.ndarray | None = None):
        check_method(method, pcg_rtol, pcg_maxiter, pcg_wtol=pcg_wtol)
        #: fill-reducing ordering of the CHOLMOD factorisations ('auto' | 'amd' |
        #: 'nested_dissection', :mod:`ancflex.solvers.ordering`) and the positions (n, dim)
        #: of the coordinates it needs for nested dissection
        self.ordering = check_ordering(ordering)
        self.positions = None if positions is None else np.asarray(positions, dtype=float)
        if self.positions is not None and self.positions.ndim != 2:
            from ..errors import InputError
            raise InputError(f"positions must have shape (ndof, dim), got {self.positions.shape}")
        self.ordering_used: str | None = None  # the last symbolic analysis' ordering
        self.pcg_wtol = float(pcg_wtol)
        self.what = what
        self.method = method
        #: switch to 'direct' for good after a PCG solve needed more than
        #: AUTO_SWITCH_ITERATIONS iterations or failed (``sparse_solve='auto'``)
        self.auto_switch = bool(auto_switch)
        self.switched_to_direct = False
        self.pcg_rtol = float(pcg_rtol)
        self.pcg_maxiter = int(pcg_maxiter)
        self._pattern: _Pattern | None = None
        self.backend_used: str | None = None   # last factorisation's backend (for tests, stats)
        self._pre: dict = {}                   # (coefficients, fixed set) -> factor of the constant part
        self._pre_solver: SparseIterationSolver | None = None
        #: counters: PCG solves and iterations, preconditioner factorisations, solves that
        #: fell back to a direct factorisation
        self.n_pcg_solves = 0
        self.n_pcg_iterations = 0
        self.n_preconditioner_factorizations = 0
        self.n_pcg_fallbacks = 0

    def preconditioner(self, constant, Cq, E: _Elimination):
        """The CHOLMOD factor of the constant part (cached per coefficients and fixed set),
        or ``None`` when it is not positive definite or its free set differs."""
        # (coefficients to 10 digits: a last step shortened by round-off re-uses the factor)
        key = (tuple(float(f"{c:.10e}") for _, c in constant), E.fixed.tobytes())
        pre = self._pre.get(key)
        if pre is None:
            if len(self._pre) > 8:         # step sizes come and go: keep a few
                self._pre.clear()
            self.n_preconditioner_factorizations += 1
            pre = _KronFactor.build(constant, E, ordering=self.ordering,
                                    positions=self.positions)
            if pre is None:
                if self._pre_solver is None:
                    self._pre_solver = SparseIterationSolver(
                        f"constant part of the {self.what}", ordering=self.ordering,
                        positions=self.positions)
                f = self._pre_solver.factor(constant, Cq)
                if (f.backend == "cholmod" and f.E.free.size == E.free.size
                        and np.array_equal(f.E.free, E.free)):
                    pre = f
            self._pre[key] = pre if pre is not None else False
        return pre or None

    def factor(self, terms, Cq, constant=None) -> EliminatedFactor:
        """``terms``: list of ``(sparse matrix, coefficient)``; ``Cq``: constraint Jacobian
        (sparse or ``None``); ``constant``: the constant part of the sum as such a list
        (the PCG preconditioner; used with ``method='pcg'``)."""
        mats, coefs = [], []
        n = None
        for A, c in terms:
            if not (sp.issparse(A) and A.format == "csr"):
                A = sp.csr_matrix(A)
            mats.append(A)
            coefs.append(float(c))
            n = A.shape[0]
        P = self._pattern
        # the patterns of the cached union pattern (canonical when it was built): no
        # canonical-format check (O(nnz), not cached on a new matrix object)
        if P is None or P.n != n or not P.matches(mats):
            for k, A in enumerate(mats):
                if not A.has_canonical_format:
                    A = A.copy()
                    A.sum_duplicates()
                    mats[k] = A
            if P is None or P.n != n or not P.matches(mats):
                P = self._pattern = _Pattern(mats, n)
        data = P.sum(mats, coefs)
        return EliminatedFactor(self, P, data, Cq,
                                constant if self.method == "pcg" else None)


class EliminatedFactor:
    """One factorisation (see :class:`SparseIterationSolver`)."""

    def __init__(self, owner: SparseIterationSolver, P: _Pattern, data: np.ndarray, Cq,
                 constant=None):
        self.owner = owner
        self.n = n = P.n
        self.data = data
        self.P = P
        if Cq is None or Cq.shape[0] == 0:
            m = 0
            Cq = sp.csr_matrix((0, n))
        else:
            Cq = sp.csr_matrix(Cq)
            m = Cq.shape[0]
        self.m = m
        counts = np.diff(Cq.indptr)
        single = np.flatnonzero(counts == 1)
        cols = Cq.indices[Cq.indptr[single]]
        vals = Cq.data[Cq.indptr[single]]
        ok = vals != 0.0
        single, cols, vals = single[ok], cols[ok], vals[ok]
        # a coordinate fixed by two rows is a redundant constraint: keep the second as general
        _, first = np.unique(cols, return_index=True)
        single, cols, vals = single[first], cols[first], vals[first]
        order = np.argsort(cols)
        self.S_rows, self.fixed, self.alpha = single[order], cols[order], vals[order]
        general = np.ones(m, dtype=bool)
        general[self.S_rows] = False
        self.G_rows = np.flatnonzero(general)
        key = self.fixed.tobytes()
        E = P.elim.get(key)
        if E is None:
            E = P.elim[key] = _Elimination(P, self.fixed)
        self.E = E
        G = Cq[self.G_rows] if self.G_rows.size else None
        self.G = G
        if G is not None:
            Gc = sp.csc_matrix(G)
            self.G_f = Gc[:, E.free]
            self.G_F = Gc[:, self.fixed]
        nf = E.free.size
        self.backend = None
        symmetric = G is None and P.struct_symmetric and self._is_symmetric(data)
        if symmetric and constant and nf > 0 and symmetric_backend() == "cholmod":
            pre = owner.preconditioner(constant, Cq, E)     # _KronFactor or EliminatedFactor
            if pre is not None:
                self._pre = pre
                self._A = P.csr(data)
                self.backend = "pcg"
                owner.backend_used = self.backend
                return
        self._factor_direct(data, symmetric)

    def _factor_direct(self, data, symmetric: bool) -> None:
        E, G = self.E, self.G
        nf = E.free.size
        self.backend = None
        if symmetric and symmetric_backend() == "cholmod" and nf > 0:
            self._factor_cholmod(data)
        if self.backend is None:
            Aff = E.A_ff(data)
            if G is not None:
                S = sp.bmat([[Aff, self.G_f.T], [self.G_f, None]], format="csc")
            else:
                S = Aff
            self._lu = _splu(S, self.owner.what) if S.shape[0] else None
            self.backend = "superlu"
        self.owner.backend_used = self.backend

    def _is_symmetric(self, data) -> bool:
        """``max |A_ij - A_ji| <= SYMMETRY_RTOL max |A|`` over the strict lower triangle
        (``max |A|`` taken over the lower triangle and the diagonal: equal to the whole
        matrix's when symmetric, smaller otherwise, so the test errs towards LU)."""
        P = self.P
        if P.strict_lower.size == 0:
            return True
        nb = _numba_kernels()
        if nb is not None:              # one pass, no temporaries
            dmax, amax = nb.asymmetry(data, P.strict_lower, P.mirror_of_lower, P.diag_present)
            return dmax <= SYMMETRY_RTOL * amax
        lo = data[P.strict_lower]
        amax = max(float(np.max(np.abs(lo))),
                   float(np.max(np.abs(data[P.diag_present]))) if P.diag_present.size else 0.0)
        return float(np.max(np.abs(lo - data[P.mirror_of_lower]))) <= SYMMETRY_RTOL * amax

    def _factor_cholmod(self, data) -> None:
        cvxopt, chm = _cholmod()
        E = self.E
        vals = cvxopt.matrix(data[E.low_pos])
        if E.cvx_matrix is None:
            nf = E.free.size
            E.cvx_matrix = cvxopt.spmatrix(vals, cvxopt.matrix(E.low_rows), cvxopt.matrix(E.low_cols),
                                           (nf, nf))
            if len(E.cvx_matrix.V) != E.low_pos.size:     # cvxopt dropped or merged entries
                E.cvx_matrix = None
                return
        A = E.cvx_matrix
        A.V = vals
        try:
            if E.symbolic is None:
                own = self.owner
                pos = own.positions
                if pos is not None and pos.shape[0] != self.n:
                    from ..errors import InputError
                    raise InputError(f"positions has {pos.shape[0]} rows for a matrix of "
                                     f"{self.n} coordinates")
                E.ordering = resolve_ordering(own.ordering, E.free.size, pos is not None)
                perm = E.nd_permutation(pos) if E.ordering == "nested_dissection" else None
                E.symbolic = cholmod_symbolic(chm, A, perm)
                own.ordering_used = E.ordering
            chm.numeric(A, E.symbolic)
        except ArithmeticError:
            # not positive definite (or singular): SuperLU decides; analyse afresh next time
            E.symbolic = None
            return
        self._F = E.symbolic
        self._cvx = cvxopt
        self._chm = chm
        self.backend = "cholmod"

    def diagonal(self) -> np.ndarray:
        pos = self.P.diag_pos
        return np.where(pos >= 0, self.data[np.maximum(pos, 0)], 0.0)

    def _pcg(self, b: np.ndarray, w: np.ndarray | None = None) -> np.ndarray | None:
        """PCG on ``A_ff x = b`` preconditioned by the constant part; ``None`` when it fails
        (no convergence in ``pcg_maxiter`` iterations, non-positive curvature, non-finite).
        Stops at ``|r| <= pcg_rtol |b|`` or, with weights ``w`` (free coordinates), when the
        last update ``max |alpha p| w <= pcg_wtol``."""
        own = self.owner
        wtol = own.pcg_wtol if w is not None else 0.0
        E = self.E
        free = E.free
        full = np.zeros(self.n)
        A, pre = self._A, self._pre
        bnorm = float(np.linalg.norm(b))
        x = np.zeros_like(b)
        if bnorm == 0.0:
            return x
        tol = own.pcg_rtol * bnorm
        r = b.copy()
        z = pre._solve_ff(r)
        p = z.copy()
        rz = float(r @ z)
        own.n_pcg_solves += 1
        for it in range(own.pcg_maxiter):
            full[free] = p
            Ap = (A @ full)[free]
            pAp = float(p @ Ap)
            if not (pAp > 0.0 and rz > 0.0):
                return None
            alpha = rz / pAp
            x += alpha * p
            r -= alpha * Ap
            upd = abs(alpha) * float(np.max(np.abs(p) * w)) if wtol > 0.0 else np.inf
            own.n_pcg_iterations += 1
            rn = float(np.linalg.norm(r))
            if not np.isfinite(rn):
                return None
            if rn <= tol or upd <= wtol:
                if own.auto_switch and it + 1 > AUTO_SWITCH_ITERATIONS:
                    own.method, own.switched_to_direct = "direct", True
                return x
            z = pre._solve_ff(r)
            rz_new = float(r @ z)
            p *= rz_new / rz
            p += z
            rz = rz_new
        return None

    def _solve_ff(self, b: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
        if self.backend == "pcg":
            x = self._pcg(b, w)
            if x is not None:
                return x
            # PCG failed: this factor solves directly from now on
            self.owner.n_pcg_fallbacks += 1
            if self.owner.auto_switch:
                self.owner.method, self.owner.switched_to_direct = "direct", True
            self._factor_direct(self.data, True)
        if self.backend == "cholmod":
            B = self._cvx.matrix(b)
            self._chm.solve(self._F, B)
            return np.array(B).reshape(-1)
        return self._lu.solve(b) if self._lu is not None else b[:0]

    def solve(self, b: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
        """``x = [dq; dmu]`` from ``b = [b_q; b_c]`` (constraint rows in ``C_q`` order).
        ``weights`` (ndof,): the Newton test's weights of ``dq``, for the weighted stop of
        PCG (ignored by the direct factorisations)."""
        n, m, E = self.n, self.m, self.E
        b = np.asarray(b, dtype=float)
        bq, bc = b[:n], b[n:]
        dq = np.empty(n)
        dqF = bc[self.S_rows] / self.alpha
        dq[self.fixed] = dqF
        rhs_f = bq[E.free].copy()
        nzF = bool(np.any(dqF != 0.0))
        if nzF:      # - A_fF dq_F (usually zero: the pins' residuals vanish after one iteration)
            contrib = np.bincount(E.Fcol_r, self.data[E.Fcol_pos] * dqF[E.Fcol_c], minlength=n)
            rhs_f -= contrib[E.free]
        x = np.zeros(n + m)
        if self.G is not None:
            bG = bc[self.G_rows]
            if nzF:
                bG = bG - self.G_F @ dqF
            sol = self._solve_ff(np.concatenate([rhs_f, bG]))
            dq[E.free] = sol[:E.free.size]
            dmuG = sol[E.free.size:]
            x[n + self.G_rows] = dmuG
        else:
            dq[E.free] = self._solve_ff(rhs_f, None if weights is None else weights[E.free])
        x[:n] = dq
        if self.S_rows.size:
            # rows F of the equations: (A dq)_F + alpha dmu_S + (G^T dmu_G)_F = b_F
            AdqF = np.bincount(E.Frow_r, self.data[E.Frow_pos] * dq[E.Frow_c],
                               minlength=self.fixed.size)
            rF = bq[self.fixed] - AdqF
            if self.G is not None:
                rF = rF - self.G_F.T @ dmuG
            x[n + self.S_rows] = rF / self.alpha
        return x
