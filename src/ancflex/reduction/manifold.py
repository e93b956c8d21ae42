"""Quadratic manifolds over a vector reduced basis (issue 8, item 3).

A linear vector basis (:class:`~ancflex.reduction.vector.VectorReducedModel`) maps the reduced
coordinates ``e = [e_b; xi]`` (``e_b``: the physical boundary coordinates of the constraint
modes ``T_b``; ``xi``: the elastic coordinates of the interior columns ``T_i``) to
``q = T e``. A quadratic manifold adds a term in the **elastic coordinates only**:

.. math::

    q(e) = T e + W\\, k(\\xi), \\qquad k(\\xi) = (\\xi_a \\xi_b)_{a \\le b}
    \\quad (n_\\xi (n_\\xi + 1) / 2 \\text{ monomials}),

``W`` (full ndof x number of monomials) zero on the boundary coordinates. So the quadratic part
costs no reduced coordinate, and with ``xi = 0`` the manifold is the span of ``T_b``: every
rigid motion of the reference (every affine field, docs/reduction.md section 2) stays exactly
representable, and ``W = 0`` is the linear model. The tangent is

.. math::

    P(e) = \\partial q / \\partial e = T + W\\, \\partial k / \\partial e,

``(dk/dxi)_{p c} = delta_{ac} xi_b + delta_{bc} xi_a`` for monomial ``p = (a, b)``.

Two constructions of ``W``:

* **data-driven** (:func:`fit_quadratic_manifold`, :class:`QuadraticFit`; Geelen, Balzano,
  Wright and Willcox, "Learning physics-based reduced-order models from data using nonlinear
  manifolds", Chaos 34 (2024); Barnett and Farhat, "Quadratic approximation manifold for
  mitigating the Kolmogorov barrier", J. Comput. Phys. 464 (2022)): the training states' linear
  coordinates ``xi_s = T_i^T M (q_s - T_b q_{b,s})`` and their remainders outside the span,
  ``R_s = q_s - T [q_{b,s}; xi_s]`` (``M``-orthogonal to ``T_i``, zero on the boundary), give
  the regularised least-squares problem

  .. math::

      W = \\arg\\min_W \\|R - W K\\|_F^2 + \\gamma \\|W\\|_F^2, \\qquad K = [k(\\xi_1) \\dots k(\\xi_s)],

  solved by the SVD of ``K`` (``W = R V_K diag(s / (s^2 + gamma)) U_K^T``). The solution does
  not depend on a row weighting (``M`` or Euclidean), its columns lie in the span of ``R``, so
  ``T_i^T M W = 0``: the linear coordinates of a state are unchanged by the quadratic part.
  ``gamma = regularization * s_max^2`` (``s_max``: the largest singular value of ``K``).
* **modal derivatives** (:func:`modal_derivative_manifold`; Jain, Tiso, Rutzmoser and Rixen,
  Comput. Struct. 188 (2017); Wu and Tiso, Multibody Syst. Dyn. 36 (2016) with Craig-Bampton):
  ``theta_AB = -K0_ii^{-1} (dK_t/dxi_B) T_i,A`` with ``K0 = K_c + K_t(q_ref)`` and
  ``q = T e + 1/2 sum_AB theta_AB xi_A xi_B`` (so ``W_p = theta_aa / 2`` for ``a = b`` and
  ``theta_ab`` for ``a < b``). ``dK_t`` is the central difference of the full tangent along
  each interior column, exact up to round-off (the Green-Lagrange tangent is quadratic in ``q``).

The best approximation of a full state on the manifold (:meth:`QuadraticManifold.project`)
keeps the boundary coordinates exact (``e_b = q_b``, as the linear projection does) and
minimises ``||q - q(e)||_M`` over ``xi`` by Gauss-Newton from the linear coordinates.

This module measures what such a manifold can hold (``docs/falling_plate_study.md``, part 6).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import DimensionError, InputError, SingularSystemError
from .vector import VectorReducedModel, load_snapshot_sets


# ------------------------------------------------------------------------------ monomials
def quadratic_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(a, b)``, ``a <= b``, of the ``n (n + 1) / 2`` quadratic monomials, in the
    order of :func:`quadratic_features` (row-major upper triangle)."""
    a, b = np.triu_indices(int(n))
    return a, b


def quadratic_features(xi: np.ndarray) -> np.ndarray:
    """``k(xi) = (xi_a xi_b)_{a <= b}`` for ``xi`` of shape ``(..., n)``: shape ``(..., n (n+1)/2)``."""
    xi = np.asarray(xi, dtype=float)
    a, b = quadratic_pairs(xi.shape[-1])
    return xi[..., a] * xi[..., b]


def quadratic_features_jacobian(xi: np.ndarray) -> np.ndarray:
    """``dk/dxi`` of :func:`quadratic_features` at one ``xi`` (n,): shape ``(n (n+1)/2, n)``."""
    xi = np.asarray(xi, dtype=float)
    n = xi.size
    a, b = quadratic_pairs(n)
    p = np.arange(a.size)
    D = np.zeros((a.size, n))
    np.add.at(D, (p, a), xi[b])
    np.add.at(D, (p, b), xi[a])
    return D


# ------------------------------------------------------------------------------ the manifold
class QuadraticManifold:
    """``q(e) = T e + W k(xi)`` over a linear vector basis (see the module docstring).

    Parameters
    ----------
    linear : VectorReducedModel
        The linear model: basis ``T``, boundary columns (``e_b``) and interior columns (``xi``).
    W : array (full ndof, n_xi (n_xi + 1) / 2)
        Coefficients of the quadratic monomials of the elastic coordinates; rows of boundary
        coordinates must be zero (so that rigid motions stay exact).
    label : str
        A name for tables.
    """

    def __init__(self, linear: VectorReducedModel, W: np.ndarray, *, label: str = "quadratic"):
        if not isinstance(linear, VectorReducedModel):
            raise InputError("QuadraticManifold: 'linear' must be a VectorReducedModel (from "
                             "reduce_vector); Kronecker models: build the vector model first")
        self.linear = linear
        self.model = linear.model
        self.T = linear.T
        self.boundary = np.asarray(linear._boundary_reduced, dtype=int)
        self.elastic = np.asarray(linear.interior_columns, dtype=int)
        self.n_elastic = int(self.elastic.size)
        self.n_pairs = self.n_elastic * (self.n_elastic + 1) // 2
        self.ndof = int(linear.ndof)
        W = np.asarray(W, dtype=float)
        if W.shape != (self.model.ndof, self.n_pairs):
            raise DimensionError(f"QuadraticManifold: W must have shape ({self.model.ndof}, "
                                 f"{self.n_pairs}) for {self.n_elastic} elastic coordinates, got {W.shape}")
        bd = linear.boundary_full_dofs
        if bd.size and np.any(W[bd] != 0.0):
            raise InputError("QuadraticManifold: W has non-zero rows on boundary coordinates; "
                             "the quadratic term must act on the interior only (set W[boundary] = 0)")
        self.W = np.ascontiguousarray(W)
        self.label = str(label)
        self.M = linear._M_full
        self._Ti = np.ascontiguousarray(self.T[:, self.elastic])

    # -- maps ----------------------------------------------------------------------------------
    def expand(self, e: np.ndarray) -> np.ndarray:
        """Full coordinates ``q(e) = T e + W k(xi)`` of a state (n,) or trajectory (..., n)."""
        e = np.asarray(e, dtype=float)
        if e.shape[-1] != self.ndof:
            raise DimensionError(f"reduced states must have {self.ndof} entries, got {e.shape}")
        return e @ self.T.T + quadratic_features(e[..., self.elastic]) @ self.W.T

    def tangent(self, e: np.ndarray) -> np.ndarray:
        """``P(e) = dq/de = T + W dk/de`` (full ndof x n)."""
        e = np.asarray(e, dtype=float)
        if e.shape != (self.ndof,):
            raise DimensionError(f"tangent: one reduced state of {self.ndof} entries, got {e.shape}")
        P = self.T.copy()
        P[:, self.elastic] += self.W @ quadratic_features_jacobian(e[self.elastic])
        return P

    def project(self, q: np.ndarray, *, method: str = "optimal", tol: float = 1e-10,
                max_iter: int = 50) -> np.ndarray:
        """Reduced coordinates of full state(s) ``q`` (ndof,) or (k, ndof) on the manifold.

        ``e_b = q_b`` (exact) always. ``method="linear"``: ``xi`` of the linear projection
        (the encoder of Geelen et al.). ``method="optimal"``: ``xi`` minimising
        ``||q - q(e)||_M`` (Gauss-Newton from the linear ``xi``, stopped when the step is below
        ``tol`` times ``max(1, |xi|)``; the best approximation on the manifold).
        """
        if method not in ("optimal", "linear"):
            raise InputError(f"project: method must be 'optimal' or 'linear', got {method!r}")
        q = np.asarray(q, dtype=float)
        E = np.atleast_2d(self.linear.project(q))
        if method == "optimal" and self.n_elastic:
            Q = q.reshape(-1, self.model.ndof)
            for s in range(Q.shape[0]):
                E[s] = self._optimal(Q[s], E[s], tol, max_iter)
        return E[0] if q.ndim == 1 else E.reshape(q.shape[:-1] + (self.ndof,))

    def _optimal(self, q: np.ndarray, e: np.ndarray, tol: float, max_iter: int) -> np.ndarray:
        e = e.copy()
        el = self.elastic
        J = self._objective(q, e)
        for _ in range(max_iter):
            r = q - self.expand(e)
            P = self.tangent(e)[:, el]
            MP = np.asarray(self.M @ P)
            A = P.T @ MP
            g = MP.T @ r
            d = np.linalg.solve(A + 1e-14 * np.trace(A) / max(el.size, 1) * np.eye(el.size), g)
            step = 1.0
            while step > 1e-6:                    # backtracking: never worse than the start
                e_try = e.copy()
                e_try[el] += step * d
                J_try = self._objective(q, e_try)
                if J_try <= J:
                    break
                step *= 0.5
            else:
                break
            e, J = e_try, J_try
            if np.linalg.norm(step * d) <= tol * max(1.0, float(np.linalg.norm(e[el]))):
                break
        return e

    def _objective(self, q, e) -> float:
        r = q - self.expand(e)
        return float(r @ (self.M @ r))

    def summary(self) -> str:
        return (f"quadratic manifold '{self.label}': {self.ndof} reduced coordinates "
                f"({self.boundary.size} boundary, {self.n_elastic} elastic, {self.n_pairs} "
                f"quadratic monomials; |W|_F = {np.linalg.norm(self.W):.3g})")


# ------------------------------------------------------------------------------ data-driven fit
class QuadraticFit:
    """The regularised least-squares fit of ``W`` on training snapshots, kept factorised so that
    :meth:`manifold` gives the manifold of any regularisation at the cost of one product.

    ``snapshots``: arrays (k, ndof) and/or HDF5 snapshot sets (dataset ``q``), all used;
    ``every`` keeps every ``every``-th state of each set.
    """

    def __init__(self, linear: VectorReducedModel, snapshots, *, every: int = 1):
        sets = load_snapshot_sets(snapshots, linear.model.ndof, every=every)
        if not sets:
            raise InputError("QuadraticFit: no snapshots given")
        Q = np.concatenate(sets)
        self.linear = linear
        E = np.atleast_2d(linear.project(Q))
        el = linear.interior_columns
        self.xi = E[:, el]
        R = (Q - linear.expand(E)).T                        # (ndof, ns), M-orthogonal to T_i
        R[linear.boundary_full_dofs] = 0.0
        K = quadratic_features(self.xi).T                   # (npairs, ns)
        U, s, Vt = np.linalg.svd(K, full_matrices=False)
        self._U, self._s = U, s
        self._RV = R @ Vt.T                                 # (ndof, r)
        self.n_snapshots = Q.shape[0]
        self.residual_norm = float(np.linalg.norm(R))

    def manifold(self, regularization: float, *, label: str | None = None) -> QuadraticManifold:
        """The manifold for ``gamma = regularization * s_max^2`` (``s_max``: largest singular
        value of the feature matrix ``K``); ``regularization > 0``."""
        reg = float(regularization)
        if not reg > 0:
            raise InputError(f"QuadraticFit.manifold: regularization must be > 0, got {regularization!r}")
        s = self._s
        gamma = reg * float(s[0]) ** 2 if s.size else 0.0
        W = (self._RV * (s / (s * s + gamma))) @ self._U.T
        W[self.linear.boundary_full_dofs] = 0.0
        return QuadraticManifold(self.linear, W, label=label or f"data-driven, reg {reg:g}")


def fit_quadratic_manifold(linear: VectorReducedModel, snapshots, *, regularization: float = 1e-6,
                           every: int = 1) -> QuadraticManifold:
    """Data-driven quadratic manifold (Geelen et al. 2024; Barnett and Farhat 2022) over the
    linear vector basis ``linear``, fitted on ``snapshots`` (see :class:`QuadraticFit`)."""
    return QuadraticFit(linear, snapshots, every=every).manifold(regularization)


# ------------------------------------------------------------------------------ modal derivatives
def modal_derivative_manifold(linear: VectorReducedModel, *, step: float = 1e-2) -> QuadraticManifold:
    """Quadratic manifold of static modal derivatives of the interior columns of ``linear``.

    ``theta_AB = -K0_ii^{-1} (dK_t/dxi_B) T_i,A`` for all pairs ``A <= B`` (``K0 = K_c +
    K_t(q_ref)``, boundary held), ``q = T e + 1/2 sum theta_AB xi_A xi_B``. ``step``: amplitude of
    the central difference as a fraction of the body's extent (exact for any step up to
    round-off: the tangent is quadratic in ``q``).
    """
    model = linear.model
    if not float(step) > 0:
        raise InputError(f"modal_derivative_manifold: step must be positive, got {step!r}")
    q_ref = model.reference_coordinates()
    mask = np.ones(model.ndof, dtype=bool)
    mask[linear.boundary_full_dofs] = False
    I = np.flatnonzero(mask)
    _, K0 = model.internal_force_and_tangent(q_ref)
    try:
        lu = spla.splu(sp.csc_array(sp.csr_array(K0)[I][:, I]))
    except RuntimeError as exc:
        raise SingularSystemError(f"modal_derivative_manifold: the interior tangent is singular ({exc})") from exc
    Ti = linear.T[:, linear.interior_columns]
    n = Ti.shape[1]
    X = q_ref.reshape(-1, model.dim)
    extent = float(np.linalg.norm(X.max(axis=0) - X.min(axis=0))) or 1.0
    a, b = quadratic_pairs(n)
    W = np.zeros((model.ndof, a.size))
    col = {(int(x), int(y)): p for p, (x, y) in enumerate(zip(a, b))}
    for B in range(n):
        h = float(step) * extent / max(np.abs(Ti[:, B]).max(), 1e-300)
        Kp = sp.csr_array(model.internal_force_and_tangent(q_ref + h * Ti[:, B])[1])[I][:, I]
        Km = sp.csr_array(model.internal_force_and_tangent(q_ref - h * Ti[:, B])[1])[I][:, I]
        dK = (Kp - Km) / (2.0 * h)
        theta = lu.solve(-np.asarray(dK @ Ti[I, : B + 1]))          # theta_AB, A <= B
        for A in range(B + 1):
            W[I, col[(A, B)]] = 0.5 * theta[:, A] if A == B else theta[:, A]
    return QuadraticManifold(linear, W, label="modal derivatives")
