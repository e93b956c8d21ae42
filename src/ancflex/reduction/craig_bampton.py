"""Craig-Bampton component mode synthesis that keeps large rotation (seed eqs. 7-9).

The elastic force of an ANCF model splits into a constant part ``K_c (q - q0)`` and the
Green-Lagrange remainder ``Q_nl(q)``.  Craig-Bampton is applied to the constant part only, on
the *scalar* matrices ``k``, ``m`` (``K_c = k ⊗ I_dim``, ``M = m ⊗ I_dim``, node-major
ordering ``dof = scalar * dim + component``).  For every component (a body) the scalar
coordinates are split into boundary ``b`` (every coordinate of the boundary nodes) and interior
``i``:

.. math::

    \\Psi = -k_{ii}^{-1} k_{ib}, \\qquad k_{ii} \\Phi = m_{ii} \\Phi\\, \\Omega^2,\\
    \\Phi^T m_{ii} \\Phi = I, \\qquad
    T_s = \\begin{bmatrix} I & 0 \\\\ \\Psi & V \\end{bmatrix},\\quad V = [\\Phi, W],

where ``W`` are optional enrichment vectors (:mod:`ancflex.reduction.enrichment`), all
``m_ii``-orthonormal to ``Phi`` and to each other.  The basis of the full coordinates is
``T = T_s ⊗ I_dim`` (every scalar vector is copied into each direction, which is how the seed's
2 x 12 + 3 x 3 = 33 coordinates of the falling plate arise), ``q = T e``, ``e = [q_b; xi]`` per
component, and ``T`` is block diagonal over components (bodies left full have identity
blocks).  The reduced equations are

.. math::

    \\bar M \\ddot e + \\bar D \\dot e + T^T (K_c (T e - q_0) + Q_{nl}(T e)) + (C_q T)^T \\lambda
    = T^T Q_{ext}(t, T e, T \\dot e), \\qquad C(T e, t) = 0,

with ``M_bar = T^T M T = (T_s^T m T_s) ⊗ I``.  The nonlinear part is evaluated in full
coordinates and projected (:class:`FullOrderNonlinearForce`); this one object is what a later
reduced-tensor evaluation (``Q_nl`` is cubic in ``q``) replaces.

Why rigid motion is exact: a field that is affine per component has zero constant-part energy,
so ``k [a_b; a_i] = 0`` and ``a_i = -k_ii^{-1} k_ib a_b = Psi a_b``: the static completion of
affine boundary data is the affine field itself.  Since ``T = T_s ⊗ I``, the span is also
invariant under any rotation of all nodal vectors, so a rotated deformed shape stays in it.

References: Craig & Bampton, AIAA J. 6 (1968) 1313-1319; the seed, eqs. 7-9.
"""
from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import AncflexWarning, DimensionError, InputError, SingularSystemError

log = logging.getLogger(__name__)

#: at or below this many interior scalar coordinates the fixed-interface eigenproblem is dense
DENSE_EIG_LIMIT = 1500
#: a scaled LU pivot of ``k_ii`` below this (relative to the largest) means ``k_ii`` is singular
SINGULAR_PIVOT_RTOL = 1e-11
#: reduced matrices are returned dense at or below this many reduced coordinates
DENSE_OUTPUT_LIMIT = 1500
#: the scalar basis ``T_s`` is also kept dense when it has at most this many entries
DENSE_BASIS_LIMIT = 5_000_000
#: a state whose least-squares residual in span(T) exceeds this (relative) is not representable
SPAN_RTOL = 1e-10
#: significance of the non-affine part of the reference shape (relative), see ``_reference_vectors``
REFERENCE_RTOL = 1e-10


class ProjectionWarning(AncflexWarning):
    """A full state (e.g. the initial coordinates) is not in the span of the reduced basis."""


# ------------------------------------------------------------------------------ component data
@dataclass
class ComponentBasis:
    """The Craig-Bampton basis of one component, on scalar coordinates.

    Attributes
    ----------
    name : str
        Body name (``"<free nodes>"`` for nodes that belong to no body).
    reduced : bool
        ``False`` for a component kept in full coordinates (then every coordinate is boundary).
    scalars : ndarray of int
        Scalar coordinates of the component.
    boundary_nodes : ndarray of int
        Global node ids of the boundary.
    boundary, interior : ndarray of int
        Scalar coordinates ``b`` and ``i``.
    Psi : ndarray, shape (n_i, n_b)
        Static constraint modes ``-k_ii^{-1} k_ib``.
    V : ndarray, shape (n_i, n_v)
        ``m_ii``-orthonormal interior vectors: the fixed-interface modes first, then the
        enrichment vectors.
    omega : ndarray
        Fixed-interface natural frequencies [rad/s] of the kept modes (scalar problem).
    labels : list of str
        One label per column of ``V`` (``"mode 1"``, ``"ritz 1"``, ``"md 1"``, ``"pod 1"``,
        ``"reference 1"``).
    columns : ndarray of int
        Columns of ``T_s`` that belong to this component (boundary first, then ``V``).
    """

    name: str
    reduced: bool
    scalars: np.ndarray
    boundary_nodes: np.ndarray
    boundary: np.ndarray
    interior: np.ndarray
    Psi: np.ndarray
    V: np.ndarray
    omega: np.ndarray
    labels: list[str] = field(default_factory=list)
    columns: np.ndarray | None = None

    @property
    def n_modes(self) -> int:
        return int(self.omega.size)

    @property
    def n_scalar_reduced(self) -> int:
        return int(self.boundary.size + self.V.shape[1])


class ComponentContext:
    """What an enrichment sees while a component's basis is being built.

    Attributes: ``model``, ``dim``, ``name``, ``boundary``, ``interior`` (scalar coordinates),
    ``k_ib``, ``m_ii`` (sparse), ``Psi``, ``V`` (the current interior vectors), ``omega``.
    ``solve_kii(B)`` applies ``k_ii^{-1}``; ``interior_dofs`` are the full coordinates of the
    interior (``scalar * dim + component``).
    """

    def __init__(self, model, name, boundary, interior, k_ii, k_ib, m_ii, solve_kii, Psi, V,
                 omega, labels):
        self.model = model
        self.dim = model.dim
        self.name = name
        self.boundary = boundary
        self.interior = interior
        self.k_ii = k_ii
        self.k_ib = k_ib
        self.m_ii = m_ii
        self.solve_kii = solve_kii
        self.Psi = Psi
        self.V = V
        self.omega = omega
        self.labels = labels

    @property
    def interior_dofs(self) -> np.ndarray:
        d = self.dim
        return (self.interior[:, None] * d + np.arange(d)[None, :]).ravel()

    @property
    def boundary_dofs(self) -> np.ndarray:
        d = self.dim
        return (self.boundary[:, None] * d + np.arange(d)[None, :]).ravel()

    @property
    def n_modes(self) -> int:
        return int(self.omega.size)

    def interior_remainder(self, Q: np.ndarray) -> np.ndarray:
        """``Q_i - Psi Q_b`` for full states ``Q`` (n, ndof): shape (n_i, n * dim).

        The part of each state that the constraint modes do not already give; each state
        contributes ``dim`` scalar columns (one per direction).
        """
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        n, d = Q.shape[0], self.dim
        S = Q.reshape(n, -1, d)
        Sb = S[:, self.boundary, :]                          # (n, n_b, d)
        Si = S[:, self.interior, :]
        R = Si - np.einsum("ib,nbd->nid", self.Psi, Sb)
        return R.transpose(1, 0, 2).reshape(self.interior.size, n * d)

    def add(self, candidates: np.ndarray, label: str, *, rtol: float = 1e-6,
            max_vectors: int | None = None, energy: float | None = None) -> int:
        """Orthonormalise ``candidates`` (n_i, k) against ``V`` and append the significant part.

        The candidates are projected out of the current ``V`` (``m_ii`` inner product, twice);
        the remainder is decomposed by the eigenvalues ``s_k^2`` of its Gram matrix (a POD of
        the candidates) and the directions are kept in decreasing ``s_k`` while ``s_k > rtol *
        max candidate norm``, up to ``max_vectors`` and, with ``energy``, until that fraction of
        the remainder's energy ``sum s_k^2`` is reached.  Returns the number added.
        """
        V, m = self.V, self.m_ii
        C = np.asarray(candidates, dtype=float)
        if C.ndim != 2 or C.shape[0] != self.interior.size:
            raise DimensionError(f"enrichment candidates must have shape ({self.interior.size}, k), "
                                 f"got {C.shape}")
        if C.shape[1] == 0 or self.interior.size == 0:
            return 0
        mC = m @ C
        ref = float(np.sqrt(np.max(np.abs(np.einsum("ik,ik->k", C, mC)))))
        if ref == 0.0:
            return 0
        C = C / ref
        for _ in range(2):
            C = C - V @ (V.T @ (m @ C))
        G = C.T @ (m @ C)
        lam, U = np.linalg.eigh(0.5 * (G + G.T))
        lam, U = lam[::-1], U[:, ::-1]
        keep = lam > rtol**2
        nk = int(np.count_nonzero(keep))
        if energy is not None and nk:
            frac = np.cumsum(lam[:nk]) / max(float(np.sum(np.clip(lam, 0.0, None))), 1e-300)
            nk = min(nk, int(np.searchsorted(frac, energy - 1e-15) + 1))
        if max_vectors is not None:
            nk = min(nk, int(max_vectors))
        if nk == 0:
            return 0
        W = C @ (U[:, :nk] / np.sqrt(lam[:nk]))
        for _ in range(2):                                  # re-orthonormalise (CGS2 + Cholesky QR)
            W = W - V @ (V.T @ (m @ W))
            L = np.linalg.cholesky(0.5 * (W.T @ (m @ W) + (W.T @ (m @ W)).T))
            W = sla.solve_triangular(L, W.T, lower=True).T
        self.V = np.hstack([V, W])
        self.labels.extend(f"{label} {j + 1}" for j in range(nk))
        return nk


# ------------------------------------------------------------------------------ linear algebra
def _factor_interior(k_ii: sp.csr_array, name: str):
    """Sparse LU of ``k_ii`` with a singularity check on the diagonally scaled matrix."""
    n = k_ii.shape[0]
    fix = ("the boundary nodes do not hold the component's affine (rigid-body) fields, so the "
           "interior can move without constant-part strain energy. Add boundary nodes "
           "(boundary=... or extra_boundary=...): every body, and every part of it that is "
           "connected to the rest only through rotations, needs at least one boundary node")
    diag = k_ii.diagonal()
    if np.any(~(diag > 0.0)):
        j = int(np.flatnonzero(~(diag > 0.0))[0])
        raise SingularSystemError(
            f"component '{name}': the interior stiffness k_ii is singular: interior scalar "
            f"coordinate {j} has no constant-part stiffness (the element family's constant part "
            "does not hold it, e.g. a zero bending/torsion weight of a narrow beam3d section, or "
            "a node without elements). Make that node a boundary node (extra_boundary=...) or use "
            "a family/section whose constant part is positive definite on the interior")
    s = 1.0 / np.sqrt(diag)
    S = sp.diags_array(s)
    A = sp.csc_array(S @ k_ii @ S)
    try:
        lu = spla.splu(A)
    except RuntimeError as exc:
        raise SingularSystemError(f"component '{name}': the interior stiffness k_ii is singular "
                                  f"({exc}); {fix}") from exc
    piv = np.abs(lu.U.diagonal())
    ratio = float(piv.min() / piv.max()) if n else 1.0
    if ratio < SINGULAR_PIVOT_RTOL:
        raise SingularSystemError(f"component '{name}': the interior stiffness k_ii is singular "
                                  f"(scaled pivot ratio {ratio:.1e}); {fix}")

    def solve(B):
        B = np.asarray(B, dtype=float)
        X = lu.solve((B.T * s).T if B.ndim == 2 else B * s)
        return (X.T * s).T if X.ndim == 2 else X * s

    return solve


def _fixed_interface_modes(k_ii, m_ii, solve_kii, n_modes, max_frequency, name):
    """Lowest scalar modes of ``k_ii phi = omega^2 m_ii phi`` (mass normalised, sign fixed)."""
    n = k_ii.shape[0]
    if n == 0:
        return np.zeros(0), np.zeros((0, 0))
    cap = n if n_modes is None else min(int(n_modes), n)
    wmax = None if max_frequency is None else 2.0 * np.pi * float(max_frequency)
    if cap == 0:
        return np.zeros(0), np.zeros((n, 0))
    if n <= DENSE_EIG_LIMIT or cap >= n - 1:
        K, M = k_ii.toarray(), m_ii.toarray()
        if wmax is not None:
            lam, Y = sla.eigh(0.5 * (K + K.T), 0.5 * (M + M.T), subset_by_value=[-np.inf, wmax**2])
            lam, Y = lam[:cap], Y[:, :cap]
        else:
            lam, Y = sla.eigh(0.5 * (K + K.T), 0.5 * (M + M.T), subset_by_index=[0, cap - 1])
    else:
        op = spla.LinearOperator((n, n), matvec=solve_kii, dtype=float)
        k = cap if wmax is None else min(cap, 12)
        while True:
            lam, Y = spla.eigsh(sp.csc_array(k_ii), k=k, M=sp.csc_array(m_ii), sigma=0.0,
                                OPinv=op, which="LM")
            order = np.argsort(lam)
            lam, Y = lam[order], Y[:, order]
            if wmax is None or lam[-1] > wmax**2 or k >= cap:
                break
            k = min(cap, 2 * k)
        if wmax is not None:
            sel = lam <= wmax**2
            lam, Y = lam[sel], Y[:, sel]
    if lam.size and lam[0] <= 0.0:
        raise SingularSystemError(f"component '{name}': a fixed-interface eigenvalue is "
                                  f"{lam[0]:.3e} <= 0; k_ii is not positive definite")
    # mass normalise (again) and fix the sign: the largest entry of each mode is positive
    nrm = np.sqrt(np.einsum("ik,ik->k", Y, m_ii @ Y))
    Y = Y / nrm
    big = np.argmax(np.abs(Y), axis=0)
    Y = Y * np.sign(Y[big, np.arange(Y.shape[1])])
    return np.sqrt(lam), Y


# ------------------------------------------------------------------------------ nonlinear force
class FullOrderNonlinearForce:
    """``T^T Q_nl(T e)`` and ``T^T K_t(T e) T``, evaluated in full coordinates and projected.

    The tangent is projected block-component-wise: with the model's ``dim x dim`` block data
    ``K_ab`` (scalar pattern ``a, b``) and ``T = T_s ⊗ I``,

    .. math::

        (T^T K_t T)_{(c,i),(d,j)} = \\sum_{a,b} T_{s,ac}\\, K_{ab,ij}\\, T_{s,bd},

    i.e. ``dim^2`` products ``T_s^T K^{(ij)} T_s`` of scalar sparse matrices with the (thin)
    scalar basis; no full-size dense matrix is formed.  A reduced-tensor evaluation (``Q_nl``
    is cubic in ``q``) can replace this class: it needs ``force(e, q)`` and
    ``force_and_tangent(e, q)`` only.
    """

    def __init__(self, reduced: ReducedModel):
        self.reduced = reduced
        self.model = reduced.model
        self.n_evaluations = 0

    def force(self, e: np.ndarray, q: np.ndarray) -> np.ndarray:
        self.n_evaluations += 1
        return self.reduced.project_vector(self.model.nonlinear_force(q))

    def force_and_tangent(self, e: np.ndarray, q: np.ndarray):
        self.n_evaluations += 1
        model = self.model
        if hasattr(model, "nonlinear_force_and_tangent") and hasattr(model, "_indices"):
            Q, blocks = model.nonlinear_force_and_tangent(q)
            return self.reduced.project_vector(Q), self.reduced.project_blocks(
                blocks, model._indices, model._indptr)
        # any model: full csr tangent minus the constant part
        f, K = model.internal_force_and_tangent(q)
        Kc = model.constant_stiffness()
        Q = f - Kc @ (q - model.reference_coordinates())
        return self.reduced.project_vector(Q), self.reduced.project_matrix(sp.csr_array(K - Kc))


# ------------------------------------------------------------------------------ reduced model
class ReducedModel:
    """A Craig-Bampton reduced ANCF model with the face of :class:`ancflex.model.Model`.

    Made by :func:`reduce`.  Every method of the full model's
    :class:`~ancflex.system.MechanicalSystem` face is here, on reduced coordinates ``e``
    (``q = T e``); :meth:`expand` maps reduced states or trajectories back.

    Attributes
    ----------
    model : Model
        The full model (not modified).
    components : list of ComponentBasis
    T_s : scipy.sparse.csr_array, shape (nscalar, nscalar_reduced)
        The scalar basis; ``T = T_s ⊗ I_dim``.
    T : scipy.sparse.csr_array, shape (model.ndof, ndof)
    nonlinear : FullOrderNonlinearForce
        The projection of the Green-Lagrange force (replaceable).
    """

    def __init__(self, model, components: list[ComponentBasis]):
        model.finalize()
        self.model = model
        self.dim = d = model.dim
        self.components = components
        ns = model.nscalar
        rows, cols, vals = [], [], []
        col = 0
        for c in components:
            nb, nv = c.boundary.size, c.V.shape[1]
            c.columns = np.arange(col, col + nb + nv)
            rows.append(c.boundary)
            cols.append(col + np.arange(nb))
            vals.append(np.ones(nb))
            if c.interior.size:
                blk = np.hstack([c.Psi, c.V])
                ri, ci = np.nonzero(blk)
                rows.append(c.interior[ri])
                cols.append(col + ci)
                vals.append(blk[ri, ci])
            col += nb + nv
        self.nscalar_reduced = col
        self.T_s = sp.csr_array((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                                shape=(ns, col))
        self.T_s.sum_duplicates()
        self.T_s.sort_indices()
        self._Ts = self.T_s.toarray() if ns * col <= DENSE_BASIS_LIMIT else self.T_s
        self.T = sp.csr_array(sp.kron(self.T_s, sp.identity(d, format="csr"), format="csr"))
        self.ndof = col * d
        self.dense = self.ndof <= DENSE_OUTPUT_LIMIT
        # boundary map: full dof -> reduced coordinate (boundary coordinates only)
        bd = [(c.boundary[:, None] * d + np.arange(d)).ravel() for c in components]
        br = [((c.columns[:c.boundary.size])[:, None] * d + np.arange(d)).ravel() for c in components]
        self.boundary_full_dofs = np.concatenate(bd) if bd else np.zeros(0, dtype=int)
        self._boundary_reduced = np.concatenate(br) if br else np.zeros(0, dtype=int)
        self._full_to_reduced = np.full(model.ndof, -1, dtype=int)
        self._full_to_reduced[self.boundary_full_dofs] = self._boundary_reduced
        # constant reduced matrices (scalar, then ⊗ I)
        m_r = self._scalar_project(model.m_scalar)
        k_r = self._scalar_project(model.k_scalar)
        self.m_scalar_reduced, self.k_scalar_reduced = m_r, k_r
        self._M = self._out(np.kron(m_r, np.eye(d)))
        self._Kc = self._out(np.kron(k_r, np.eye(d)))
        self.q_ref = model.reference_coordinates()
        self._fc0 = self.project_vector(model.constant_stiffness() @ self.q_ref)
        self.nonlinear = FullOrderNonlinearForce(self)
        self.e_ref = self.project(self.q_ref)
        res = self.span_residual(self.q_ref)
        if res > SPAN_RTOL:
            warnings.warn(f"the reference configuration is not in the reduced basis (relative "
                          f"residual {res:.1e})", ProjectionWarning, stacklevel=2)
        self._initial = None

    # -- projections ----------------------------------------------------------------------------
    def _out(self, A):
        A = A.toarray() if sp.issparse(A) else np.asarray(A)
        return A if self.dense else sp.csr_array(A)

    def _scalar_project(self, a) -> np.ndarray:
        """``T_s^T a T_s`` for a scalar (nscalar x nscalar) sparse matrix, dense result."""
        Y = a @ self._Ts
        R = self._Ts.T @ Y
        R = R.toarray() if sp.issparse(R) else np.asarray(R)
        return 0.5 * (R + R.T)

    def project_vector(self, f: np.ndarray) -> np.ndarray:
        """``T^T f`` for a full vector ``f`` (ndof,)."""
        F = np.asarray(f, dtype=float).reshape(self.model.nscalar, self.dim)
        return np.asarray(self._Ts.T @ F).ravel()

    def project_blocks(self, blocks: np.ndarray, indices: np.ndarray, indptr: np.ndarray):
        """``T^T K T`` for ``K`` given as BSR block data (nnzb, dim, dim) on a scalar pattern."""
        d, ns, nr = self.dim, self.model.nscalar, self.nscalar_reduced
        out = np.empty((nr, d, nr, d))
        for i in range(d):
            for j in range(d):
                Kij = sp.csr_array((blocks[:, i, j], indices, indptr), shape=(ns, ns))
                R = self._Ts.T @ (Kij @ self._Ts)
                out[:, i, :, j] = R.toarray() if sp.issparse(R) else R
        return self._out(out.reshape(nr * d, nr * d))

    def project_matrix(self, A):
        """``T^T A T`` for any full (ndof x ndof) matrix, sparse or dense; ``None`` passes."""
        if A is None:
            return None
        A = sp.csr_array(A)
        return self._out(self.T.T @ (A @ self.T))

    def expand(self, e: np.ndarray) -> np.ndarray:
        """Full coordinates ``q = T e`` of a reduced state (ndof,) or trajectory (n, ndof)."""
        e = np.asarray(e, dtype=float)
        d, nr = self.dim, self.nscalar_reduced
        if e.shape[-1] != self.ndof:
            raise DimensionError(f"reduced states must have {self.ndof} entries, got {e.shape}")
        E = e.reshape(-1, nr, d)
        n = E.shape[0]
        Q = self._Ts @ E.transpose(1, 0, 2).reshape(nr, n * d)
        Q = np.asarray(Q).reshape(self.model.nscalar, n, d).transpose(1, 0, 2).reshape(n, -1)
        return Q[0] if e.ndim == 1 else Q.reshape(e.shape[:-1] + (self.model.ndof,))

    def project(self, q: np.ndarray) -> np.ndarray:
        """Reduced coordinates of full states (ndof,) or (n, ndof).

        ``e_b = q_b`` (boundary coordinates are physical) and ``xi = V^T m_ii (q_i - Psi q_b)``
        (``m_ii``-orthogonal projection of the interior remainder); exact when ``q`` is in the
        span of ``T``.
        """
        q = np.asarray(q, dtype=float)
        if q.shape[-1] != self.model.ndof:
            raise DimensionError(f"full states must have {self.model.ndof} entries, got {q.shape}")
        Q = q.reshape(-1, self.model.nscalar, self.dim)
        n, d = Q.shape[0], self.dim
        E = np.empty((n, self.nscalar_reduced, d))
        m = self.model.m_scalar
        for c in self.components:
            nb = c.boundary.size
            Qb = Q[:, c.boundary, :]
            E[:, c.columns[:nb], :] = Qb
            if c.V.shape[1]:
                R = Q[:, c.interior, :] - np.einsum("ib,nbd->nid", c.Psi, Qb)
                m_ii = m[c.interior][:, c.interior]
                Rm = (m_ii @ R.transpose(1, 0, 2).reshape(c.interior.size, n * d))
                E[:, c.columns[nb:], :] = (c.V.T @ Rm).reshape(-1, n, d).transpose(1, 0, 2)
        E = E.reshape(n, -1)
        return E[0] if q.ndim == 1 else E.reshape(q.shape[:-1] + (self.ndof,))

    def span_residual(self, q: np.ndarray) -> float:
        """``||T project(q) - q|| / ||q||`` (0 when ``q`` is in the span of ``T``)."""
        q = np.asarray(q, dtype=float)
        return float(np.linalg.norm(self.expand(self.project(q)) - q) / max(np.linalg.norm(q), 1e-300))

    def reduced_dofs(self, full_dofs) -> np.ndarray:
        """Reduced coordinates of boundary coordinates given by their full indices."""
        full_dofs = np.asarray(full_dofs, dtype=int)
        r = self._full_to_reduced[full_dofs]
        if np.any(r < 0):
            bad = full_dofs[r < 0][:5]
            raise InputError(f"coordinates {bad.tolist()} are interior (not boundary) coordinates of "
                             "the reduced model; only boundary coordinates are physical")
        return r

    # -- MechanicalSystem -------------------------------------------------------------------------
    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """``(e0, de0)`` projected from the full model's ``(q0, v0)``; warns when not exact."""
        if self._initial is None:
            q0, v0 = self.model.initial_state()
            e0, de0 = self.project(q0), self.project(v0)
            for what, x, ex in (("initial coordinates", q0, e0), ("initial velocities", v0, de0)):
                nrm = np.linalg.norm(x)
                res = float(np.linalg.norm(self.expand(ex) - x) / nrm) if nrm > 0 else 0.0
                if res > SPAN_RTOL:
                    warnings.warn(f"the {what} are not in the span of the reduced basis (relative "
                                  f"residual {res:.1e}); using their projection. Add them to the "
                                  "basis with enrichment.POD(snapshots=[...]) or add boundary nodes",
                                  ProjectionWarning, stacklevel=2)
            self._initial = (e0, de0)
        return self._initial[0].copy(), self._initial[1].copy()

    def mass(self):
        """``T^T M T = (T_s^T m T_s) ⊗ I``."""
        return self._M

    def constant_stiffness(self):
        """``T^T K_c T``."""
        return self._Kc

    def damping_matrix(self):
        """``T^T D T`` of the model's Rayleigh damping ``D = alpha M + beta K_c``."""
        a, b = self.model.rayleigh
        if a == 0.0 and b == 0.0:
            return None
        return a * self._M + b * self._Kc

    def precompute_tensors(self, **options) -> None:
        """Replace :attr:`nonlinear` by exact precomputed reduced tensors.

        The Green-Lagrange energy is quartic in ``q = T e``, so ``T^T Q_nl(T e)`` is a cubic
        polynomial in ``e``; :class:`~ancflex.reduction.tensors.ReducedTensorForce` stores it
        (options ``method="auto"|"quartic"|"gauss"``, ``max_bytes``, ``check``, ``check_rtol``)
        and evaluates force and tangent at a cost independent of the mesh.  Families without a
        tensor form fall back to the full evaluation per group.  Undo with
        ``red.nonlinear = FullOrderNonlinearForce(red)``.
        """
        from .tensors import ReducedTensorForce
        self.nonlinear = ReducedTensorForce(self, **options)

    def nonlinear_force(self, e: np.ndarray) -> np.ndarray:
        return self.nonlinear.force(e, self.expand(e))

    def internal_force(self, e: np.ndarray) -> np.ndarray:
        """``T^T (K_c (T e - q0) + Q_nl(T e))``."""
        return self._Kc @ e - self._fc0 + self.nonlinear_force(e)

    def internal_force_and_tangent(self, e: np.ndarray):
        Q, K = self.nonlinear.force_and_tangent(e, self.expand(e))
        return self._Kc @ e - self._fc0 + Q, K + self._Kc

    def external_force(self, t: float, e: np.ndarray, de: np.ndarray | None = None) -> np.ndarray:
        q = self.expand(e)
        v = None if de is None else self.expand(de)
        return self.project_vector(self.model.external_force(t, q, v))

    def external_jacobians(self, t: float, e: np.ndarray, de: np.ndarray | None = None):
        q = self.expand(e)
        v = None if de is None else self.expand(de)
        Kq, Kv = self.model.external_jacobians(t, q, v)
        return self.project_matrix(Kq), self.project_matrix(Kv)

    def force(self, t: float, e: np.ndarray, de: np.ndarray) -> np.ndarray:
        f = self.external_force(t, e, de) - self.internal_force(e)
        D = self.damping_matrix()
        if D is not None:
            f = f - D @ de
        return f

    def force_jacobians(self, t: float, e: np.ndarray, de: np.ndarray):
        _, K = self.internal_force_and_tangent(e)
        Kq, Kv = self.external_jacobians(t, e, de)
        if Kq is not None:
            K = K - Kq
        D = self.damping_matrix()
        if Kv is not None:
            D = -Kv if D is None else D - Kv
        return K, D

    def active_constraints(self):
        return self.model.active_constraints()

    @property
    def linear_constraints(self) -> bool:
        """``C(T e)`` is linear in ``e`` exactly when ``C(q)`` is linear in ``q``."""
        lc = getattr(self.model, "linear_constraints", None)
        if lc is not None:
            return bool(lc)
        return all(getattr(c, "linear", False) for c in self.model.active_constraints())

    def n_constraints(self) -> int:
        return self.model.n_constraints()

    def constraints(self, t: float, e: np.ndarray) -> np.ndarray:
        return self.model.constraints(t, self.expand(e))

    def constraint_jacobian(self, t: float, e: np.ndarray) -> sp.csr_array:
        """``C_q T``: on boundary coordinates a coordinate constraint stays a selection row."""
        # linear constraints: C_q is constant per active set, so is C_q T (cache it)
        key = tuple(id(c) for c in self.model.active_constraints())
        cached = getattr(self, "_cqT_cache", None)
        if cached is not None and cached[0] == key:
            return cached[1]
        Cq = sp.csr_array(self.model.constraint_jacobian(t, self.expand(e)))
        J = sp.csr_array(Cq @ self.T)
        J.eliminate_zeros()
        if self.linear_constraints:
            self._cqT_cache = (key, J)
        return J

    def constraint_time_derivative(self, t: float, e: np.ndarray) -> np.ndarray:
        return self.model.constraint_time_derivative(t, self.expand(e))

    def constraint_second_time_derivative(self, t: float, e: np.ndarray) -> np.ndarray:
        return self.model.constraint_second_time_derivative(t, self.expand(e))

    def energy(self, e: np.ndarray, de: np.ndarray) -> float:
        """Total energy of the full model at ``(T e, T de)``.

        With precomputed tensors (and only gravity and dead loads), evaluated in reduced
        coordinates without touching the mesh: ``1/2 de^T M de + 1/2 d^T K_c d + U_nl(e) -
        (T^T F)·d`` with ``d = e - e_ref`` (exact: ``q_ref = T e_ref`` is in the span).
        """
        m = self.model
        fast = (hasattr(self.nonlinear, "energy") and not m.extra_forces
                and all(type(ld).__name__ == "Load" for ld in m.loads))
        if not fast:
            return self.model.energy(self.expand(e), self.expand(de))
        if not hasattr(self, "_dead_load"):
            F = m._gravity_force + sum((ld.F for ld in m.loads), np.zeros(m.ndof))
            self._dead_load = self.project_vector(F)
        d = e - self.e_ref
        return float(0.5 * de @ (self._M @ de) + 0.5 * d @ (self._Kc @ d)
                     + self.nonlinear.energy(e) - self._dead_load @ d)

    def node_positions(self, e: np.ndarray, nodes=None) -> np.ndarray:
        return self.model.node_positions(self.expand(e), nodes)

    def summary(self) -> str:
        """One line per component: boundary nodes, modes, enrichment vectors, reduced size."""
        lines = [f"reduced model: {self.ndof} coordinates (full: {self.model.ndof})"]
        for c in self.components:
            if not c.reduced:
                lines.append(f"  {c.name}: full, {c.boundary.size * self.dim} coordinates")
                continue
            extra = c.V.shape[1] - c.n_modes
            lines.append(f"  {c.name}: {c.boundary_nodes.size} boundary nodes "
                         f"({c.boundary.size * self.dim} coordinates), {c.n_modes} modes x "
                         f"{self.dim} directions, {extra} enrichment vectors x {self.dim}")
        return "\n".join(lines)


# ------------------------------------------------------------------------------ reduce()
_BODY_KEYS = {"boundary", "extra_boundary", "modes", "max_frequency", "enrich"}


def _scalar_to_node(model) -> np.ndarray:
    out = np.empty(model.nscalar, dtype=int)
    for n, kinds in enumerate(model.node_kinds):
        for k in kinds:
            out[model.scalar_index(n, k)] = n
    return out


def _touched_nodes(model, s2n: np.ndarray) -> np.ndarray:
    """Nodes touched by any constraint (active or not: latches switch on later), load or mass."""
    d = model.dim
    dofs = [np.asarray(c.dofs(), dtype=int) for c in model.constraint_set]
    for ld in model.loads:
        ld_dofs = getattr(ld, "dofs", None)
        if ld_dofs is not None and not callable(ld_dofs):
            dofs.append(np.asarray(ld_dofs, dtype=int))
        elif callable(ld_dofs):
            dofs.append(np.asarray(ld_dofs(), dtype=int))
        elif getattr(ld, "F", None) is not None:
            dofs.append(np.flatnonzero(np.asarray(ld.F)))
    nodes = [s2n[np.concatenate(dofs) // d]] if dofs else []
    nodes.append(np.asarray([n for n, _ in model.point_masses], dtype=int))
    return np.unique(np.concatenate(nodes)).astype(int)


def _resolve_nodes(model, body, spec, where: str) -> np.ndarray:
    """Node ids from a node-set name, an array of global node ids, or a list mixing both."""
    if spec is None:
        return np.zeros(0, dtype=int)
    if isinstance(spec, (str, int, np.integer, np.ndarray)):
        items = [spec]
    else:
        items = list(spec)
    out = []
    for it in items:
        if isinstance(it, str):
            if it not in body.node_sets:
                raise InputError(f"{where}: body '{body.name}' has no node set '{it}'; it has: "
                                 f"{', '.join(sorted(body.node_sets))}")
            out.append(body.node_sets[it])
        else:
            out.append(np.atleast_1d(np.asarray(it, dtype=int)))
    ids = np.unique(np.concatenate(out)) if out else np.zeros(0, dtype=int)
    if ids.size and (ids.min() < 0 or ids.max() >= len(model.node_kinds)):
        raise InputError(f"{where}: node id out of range 0..{len(model.node_kinds) - 1}")
    return ids


def _check_modes(modes, where):
    if isinstance(modes, str):
        if modes != "all":
            raise InputError(f"{where}: modes must be a count >= 0 or 'all', got {modes!r}")
        return None
    if isinstance(modes, bool) or int(modes) != modes or int(modes) < 0:
        raise InputError(f"{where}: modes must be a count >= 0 or 'all', got {modes!r}")
    return int(modes)


def _build_component(model, body, s2n, opts, touched) -> ComponentBasis:
    from .enrichment import Enrichment, ReferenceShape
    name = body.name
    where = f"reduce(body '{name}')"
    body_nodes = np.asarray(body.nodes, dtype=int)
    node_set = set(body_nodes.tolist())
    if opts.get("boundary") is None:
        bnodes = np.intersect1d(touched, body_nodes)
    else:
        bnodes = _resolve_nodes(model, body, opts["boundary"], where + " boundary")
        missing = np.setdiff1d(np.intersect1d(touched, body_nodes), bnodes)
        if missing.size:
            warnings.warn(f"{where}: nodes {missing[:8].tolist()} carry constraints, loads or "
                          "point masses but are not boundary nodes; their constraints then act "
                          "on reduced interior coordinates", AncflexWarning, stacklevel=3)
    bnodes = np.union1d(bnodes, _resolve_nodes(model, body, opts.get("extra_boundary"),
                                               where + " extra_boundary")).astype(int)
    outside = [n for n in bnodes.tolist() if n not in node_set]
    if outside:
        raise InputError(f"{where}: boundary nodes {outside[:8]} do not belong to this body")
    if bnodes.size == 0:
        raise InputError(f"{where}: no boundary nodes (no constraint, load or point mass touches "
                         "the body); give boundary= node ids or node-set names")
    scalars = np.flatnonzero(np.isin(s2n, body_nodes))
    isb = np.isin(s2n[scalars], bnodes)
    b, i = scalars[isb], scalars[~isb]
    if bnodes.size > 0.5 * body_nodes.size and i.size:
        log.info("%s: %d of %d nodes are boundary nodes", where, bnodes.size, body_nodes.size)
    # the seed's bending matrix, also where curved elements carry their bending in the
    # nonlinear part (ElementFamily.basis_stiffness; issue 11)
    k, m = getattr(model, "k_basis_scalar", model.k_scalar), model.m_scalar
    k_ii = sp.csr_array(k[i][:, i])
    k_ib = sp.csr_array(k[i][:, b])
    m_ii = sp.csr_array(m[i][:, i])
    if i.size:
        solve = _factor_interior(k_ii, name)
        Psi = -solve(k_ib.toarray())
        res = np.linalg.norm(k_ii @ Psi + k_ib.toarray()) / max(np.linalg.norm(k_ib.toarray()), 1e-300)
        if res > 1e-8:
            raise SingularSystemError(f"component '{name}': the static constraint modes are "
                                      f"inaccurate (residual {res:.1e}); k_ii is near singular, "
                                      "add boundary nodes")
    else:
        solve = lambda B: np.asarray(B) * 0.0
        Psi = np.zeros((0, b.size))
    n_modes = _check_modes(opts.get("modes", 3), where)
    maxf = opts.get("max_frequency")
    if maxf is not None and not float(maxf) > 0:
        raise InputError(f"{where}: max_frequency must be positive [Hz], got {maxf!r}")
    if i.size:
        omega, Phi = _fixed_interface_modes(k_ii, m_ii, solve, n_modes, maxf, name)
    else:
        omega, Phi = np.zeros(0), np.zeros((0, 0))
    labels = [f"mode {j + 1}" for j in range(Phi.shape[1])]
    ctx = ComponentContext(model, name, b, i, k_ii, k_ib, m_ii, solve, Psi,
                           Phi.reshape(i.size, -1), omega, labels)
    enrich = opts.get("enrich") or ()
    if isinstance(enrich, Enrichment):
        enrich = (enrich,)
    for en in (ReferenceShape(), *enrich):
        if not isinstance(en, Enrichment):
            raise InputError(f"{where}: enrich items must be ancflex.reduction.enrichment objects, "
                             f"got {type(en).__name__}")
        if i.size:
            added = en.apply(ctx)
            if added:
                log.info("%s: %s added %d vectors", where, type(en).__name__, added)
    return ComponentBasis(name, True, scalars, bnodes, b, i, Psi, ctx.V, omega, ctx.labels)


def _full_component(name, scalars, s2n) -> ComponentBasis:
    return ComponentBasis(name, False, scalars, np.unique(s2n[scalars]), scalars,
                          np.zeros(0, dtype=int), np.zeros((0, scalars.size)), np.zeros((0, 0)),
                          np.zeros(0), [])


def reduce(model, boundary=None, modes=3, *, max_frequency: float | None = None,
           extra_boundary=None, enrich=(), bodies=None) -> ReducedModel:
    """Craig-Bampton reduction of a model (each body a component with its own boundary).

    Parameters
    ----------
    model : Model
    boundary : str, sequence of int or str, optional
        Boundary nodes: node-set names and/or global node ids.  Default: every node that a
        constraint (active or not, see ``Constraint.dofs``), a load or a point mass touches.
        An explicit boundary replaces the default.
    modes : int or ``"all"``
        Fixed-interface scalar modes kept per component (each gives ``dim`` coordinates).
    max_frequency : float, optional
        Keep only fixed-interface modes below this frequency [Hz] (at most ``modes``).
    extra_boundary : optional
        More boundary nodes added to ``boundary`` (or to the default): an enrichment.
    enrich : sequence of Enrichment
        Basis enrichments (:mod:`ancflex.reduction.enrichment`), applied in order.
    bodies : None, list of str, or dict of str to dict
        ``None``: reduce every body with the options above.  A list: reduce those bodies, keep
        the others in full coordinates.  A dict ``{name: {option: value}}``: reduce those bodies
        with per-body options (``boundary``, ``extra_boundary``, ``modes``, ``max_frequency``,
        ``enrich``; missing ones take the values above); the others stay full.

    Returns
    -------
    ReducedModel

    Examples
    --------
    The seed's falling plate: 2 boundary nodes x 12 + 3 modes x 3 directions.

    >>> import ancflex
    >>> from ancflex.reduction import reduce
    >>> model = ancflex.Model()
    >>> body = model.add_mesh(ancflex.rectangular_plate(0.3, 0.3, 2, 2), name="plate",
    ...                       material=ancflex.Material(E=1e5, rho=7810), thickness=0.01)
    >>> _ = model.fix(body.node_set("corner_00"))
    >>> reduce(model, boundary=["corner_00", "corner_11"], modes=3).ndof
    33
    """
    model.finalize()
    top = {"boundary": boundary, "extra_boundary": extra_boundary, "modes": modes,
           "max_frequency": max_frequency, "enrich": enrich}
    _check_modes(modes, "reduce")
    if bodies is None:
        per = {name: {} for name in model.bodies}
    elif isinstance(bodies, dict):
        per = {}
        for name, o in bodies.items():
            o = {} if o is None else dict(o)
            unknown = set(o) - _BODY_KEYS
            if unknown:
                raise InputError(f"reduce: unknown option(s) {sorted(unknown)} for body '{name}'; "
                                 f"known: {sorted(_BODY_KEYS)}")
            per[name] = o
    else:
        names = [bodies] if isinstance(bodies, str) else list(bodies)
        per = {name: {} for name in names}
    for name in per:
        if name not in model.bodies:
            raise InputError(f"reduce: the model has no body '{name}'; it has: "
                             f"{', '.join(sorted(model.bodies))}")
    if not per:
        raise InputError("reduce: nothing to reduce (the model has no bodies)")
    s2n = _scalar_to_node(model)
    touched = _touched_nodes(model, s2n)
    components = []
    assigned = np.zeros(model.nscalar, dtype=bool)
    for name, body in model.bodies.items():
        scalars = np.flatnonzero(np.isin(s2n, np.asarray(body.nodes, dtype=int)))
        if assigned[scalars].any():
            raise InputError(f"reduce: body '{name}' shares nodes with another body")
        assigned[scalars] = True
        if name in per:
            opts = {**top, **per[name]}
            components.append(_build_component(model, body, s2n, opts, touched))
        else:
            components.append(_full_component(name, scalars, s2n))
    rest = np.flatnonzero(~assigned)
    if rest.size:
        components.append(_full_component("<free nodes>", rest, s2n))
    return ReducedModel(model, components)
