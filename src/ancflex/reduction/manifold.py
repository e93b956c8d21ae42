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

import time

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
        self._H = None

    @property
    def H(self) -> np.ndarray:
        """``W`` as a symmetric tensor (full ndof, n_xi, n_xi) with ``q_quad = 1/2 H : xi xi``
        (off-diagonal ``H_ab = H_ba = W_(a,b)``, diagonal ``H_aa = 2 W_(a,a)``), so that
        ``dq_quad/dxi = H xi`` costs ``ndof n_xi^2`` (built on first use)."""
        if self._H is None:
            n = self.n_elastic
            a, b = quadratic_pairs(n)
            H = np.zeros((self.model.ndof, n, n))
            H[:, a, b] = self.W
            H[:, b, a] = self.W
            H[:, np.arange(n), np.arange(n)] *= 2.0
            self._H = H
        return self._H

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
        if self.n_elastic:
            P[:, self.elastic] += self.H @ e[self.elastic]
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


# ------------------------------------------------------------------------------ online: dynamics
class ManifoldSolution:
    """Result of :func:`simulate_manifold`: times ``t`` (k,), reduced states ``e`` (k, n), full
    velocities ``v`` (k, ndof), total energy ``energy`` (k,), Newton iterations per step
    ``iterations``, ``wall`` / ``cpu`` time [s], ``success`` and ``message``."""

    def __init__(self, manifold: QuadraticManifold):
        self.manifold = manifold
        self.t: list[float] | np.ndarray = []
        self.e: list[np.ndarray] | np.ndarray = []
        self.v: list[np.ndarray] | np.ndarray = []
        self.energy: list[float] | np.ndarray = []
        self.iterations: list[int] | np.ndarray = []
        self.success = True
        self.message = ""
        self.wall = 0.0
        self.cpu = 0.0

    def _finish(self):
        for k in ("t", "e", "v", "energy", "iterations"):
            setattr(self, k, np.asarray(getattr(self, k)))

    @property
    def q(self) -> np.ndarray:
        """Full coordinates ``q(e)`` of the stored states."""
        return self.manifold.expand(self.e)


def _fixed_columns(man: QuadraticManifold) -> np.ndarray:
    """Reduced columns held fixed by the model's constraints (fixed boundary coordinates only)."""
    from ..constraints.base import CoordinateConstraint
    lin = man.linear
    cols = []
    for c in man.model.active_constraints():
        if not isinstance(c, CoordinateConstraint) or c.motion is not None:
            raise InputError(f"simulate_manifold: constraint '{c.name}' ({type(c).__name__}) is not "
                             "supported; only fixed coordinates (model.fix) on boundary nodes are")
        r = lin._full_to_reduced[c.dofs()]
        if np.any(r < 0):
            raise InputError(f"simulate_manifold: constraint '{c.name}' fixes coordinates that are not "
                             "boundary coordinates of the basis; add its nodes to the boundary")
        cols.append(r)
    return np.unique(np.concatenate(cols)) if cols else np.zeros(0, dtype=int)


def simulate_manifold(manifold: QuadraticManifold, t_span: tuple[float, float], h: float, *,
                      rho_inf: float = 0.9, rtol: float = 1e-9, max_iter: int = 25,
                      store_every: int = 1) -> ManifoldSolution:
    """Galerkin reduced dynamics on the quadratic manifold, time-discrete form.

    The full model's generalized-alpha step (Arnold-Bruels form, the recurrences of
    :mod:`ancflex.integrate.generalized_alpha` with the Chung-Hulbert parameters of
    ``rho_inf``) is kept in full coordinates ``(q, v, a, dv)``, with the new position
    constrained to the manifold, ``q_{n+1} = q(e_{n+1})``, and the full residual
    ``r = M dv_{n+1} + D v_{n+1} + f_int(q_{n+1}) - f_ext`` made orthogonal to the manifold's
    tangent there: ``P(e_{n+1})^T r = 0`` (the free columns of ``P``; boundary coordinates that
    the model fixes are held). Newton on ``e_{n+1}`` with the exact Jacobian
    ``P^T (beta' M + gamma/(beta h) D + K) P + sum_i r_i d^2 q_i / de^2``.

    As ``h -> 0`` the discrete accelerations tend to ``d^2 q(e(t))/dt^2 = P e'' + P' e'``
    (the convective term comes out of the full-coordinate recurrences), so the limit is the
    Galerkin (d'Alembert) equations of the manifold, ``P^T M P e'' + P^T M P' e' + P^T f_int =
    P^T f_ext``: the Euler-Lagrange equations of the constrained Lagrangian, with
    configuration-dependent mass ``P^T M P``, energy-conserving without damping. The discrete
    scheme conserves energy only to its truncation error (second order in ``h``;
    ``rho_inf = 1`` for no numerical dissipation; tested). Start: consistent accelerations on the
    manifold (``a_0 = dv_0``, ``start='consistent'`` of the full integrator).

    Every step evaluates the full internal force and tangent (no hyper-reduction): this is a
    measurement tool for the manifold's accuracy, not a fast solver. Only fixed coordinates
    (``model.fix``) on boundary nodes are supported as constraints; Rayleigh damping and
    gravity / dead loads (their Jacobians when they have one) are.
    """
    from ..integrate.generalized_alpha import chung_hulbert_parameters
    man = manifold
    model = man.model
    t0, t1 = map(float, t_span)
    h = float(h)
    if not (h > 0 and t1 > t0):
        raise InputError(f"simulate_manifold: need h > 0 and t_span[1] > t_span[0], got h={h}, t_span={t_span}")
    am, af, beta, gamma = chung_hulbert_parameters(rho_inf)
    bprime = (1 - am) / ((1 - af) * beta * h * h)
    dense = model.ndof <= 2000                 # dense tangents and products for small models
    M = model.mass().toarray() if dense else model.mass()
    D = model.damping_matrix()
    if D is not None and dense:
        D = D.toarray()
    fixed = _fixed_columns(man)
    free = np.setdiff1d(np.arange(man.ndof), fixed)
    el = man.elastic
    el_in_free = np.searchsorted(free, el)
    ne = man.n_elastic
    H2 = man.H.reshape(model.ndof, ne * ne) if ne else None
    sol = ManifoldSolution(man)
    wall0, cpu0 = time.perf_counter(), time.process_time()

    q0, v0 = model.initial_state()
    e = man.project(q0)
    P = man.tangent(e)
    MP = np.asarray(M @ P)
    A = P.T @ MP
    de = np.zeros(man.ndof)
    de[free] = np.linalg.solve(A[np.ix_(free, free)], MP[:, free].T @ v0)
    q = man.expand(e)

    def forces(t, q, v):
        f_int, K = model.internal_force_and_tangent(q, dense=dense)
        f = model.external_force(t, q, v) - f_int
        Kq, Kv = model.external_jacobians(t, q, v)
        if Kq is not None:
            K = K - (Kq.toarray() if dense and sp.issparse(Kq) else Kq)
        Dt = D if Kv is None else (-Kv if D is None else D - Kv)
        if D is not None:
            f = f - D @ v
        return f, K, Dt

    def convective(e, de):
        xd = de[el]
        return H2 @ np.outer(xd, xd).ravel() if ne else 0.0

    f, _, _ = forces(t0, q, v0)
    c0 = convective(e, de)
    dde = np.zeros(man.ndof)
    dde[free] = np.linalg.solve(A[np.ix_(free, free)], P[:, free].T @ (f - M @ c0))
    dv = P @ dde + c0
    v, a = v0.copy(), dv.copy()

    def store(t, e, v, q, it):
        sol.t.append(t)
        sol.e.append(e.copy())
        sol.v.append(v.copy())
        sol.energy.append(model.energy(q, v))
        sol.iterations.append(it)

    store(t0, e, v, q, 0)
    nsteps = int(round((t1 - t0) / h))
    e_prev = e.copy()
    for n in range(nsteps):
        t = t0 + (n + 1) * h
        e_new = e + (e - e_prev) if n else e.copy()          # linear extrapolation predictor
        ok = False
        for it in range(1, max_iter + 1):
            qn = man.expand(e_new)
            a1 = (qn - q - h * v - h * h * (0.5 - beta) * a) / (beta * h * h)
            v1 = v + h * (1 - gamma) * a + h * gamma * a1
            dv1 = ((1 - am) * a1 + am * a - af * dv) / (1 - af)
            f, K, Dt = forces(t, qn, v1)
            r = M @ dv1 - f
            Pn = man.tangent(e_new)[:, free]
            g = Pn.T @ r
            S = bprime * M + K
            if Dt is not None:
                S = S + (gamma / (beta * h)) * (Dt.toarray() if dense and sp.issparse(Dt) else Dt)
            J = Pn.T @ np.asarray(S @ Pn)
            if man.n_elastic:
                J[np.ix_(el_in_free, el_in_free)] += (r @ H2).reshape(ne, ne)
            step = np.linalg.solve(J, -g)
            if not np.all(np.isfinite(step)):
                break
            e_new[free] += step
            if np.max(np.abs(step)) <= rtol * (1.0 + np.max(np.abs(e_new))):
                ok = True
                break
        if not ok:
            sol.success = False
            sol.message = (f"Newton did not converge at t = {t:.6g} s (step {n + 1}) within "
                           f"{max_iter} iterations")
            break
        qn = man.expand(e_new)
        a1 = (qn - q - h * v - h * h * (0.5 - beta) * a) / (beta * h * h)
        v1 = v + h * (1 - gamma) * a + h * gamma * a1
        dv = ((1 - am) * a1 + am * a - af * dv) / (1 - af)
        e_prev, e, q, v, a = e, e_new, qn, v1, a1
        if (n + 1) % int(store_every) == 0 or n + 1 == nsteps:
            store(t, e, v, q, it)
    sol.wall = time.perf_counter() - wall0
    sol.cpu = time.process_time() - cpu0
    sol._finish()
    return sol
