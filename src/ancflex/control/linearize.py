"""Linearisation of a :class:`~ancflex.control.state_space.ConstrainedPlant` and static
operating points.

Analytic (default): with ``K = -df/dq``, ``D = -df/dv`` from the system's
``force_jacobians`` at ``(q, v)`` of the operating point, ``G = [Z, P_u]`` and
``M_ff = Z^T M Z``,

.. math::

    A = \\begin{bmatrix} 0 & I \\\\ -M_{ff}^{-1} Z^T K G & -M_{ff}^{-1} Z^T D G \\\\
        0 & 0 \\end{bmatrix}, \\qquad
    B = \\begin{bmatrix} 0 \\\\ M_{ff}^{-1} Z^T (B_F - M P_u S_a) \\\\ S_a \\end{bmatrix},
    \\qquad C = [H_q G,\\; H_v G], \\quad D = 0,

(``S_a`` picks the drive accelerations out of ``u``).  ``method="fd"`` differentiates
``plant.rhs`` and ``plant.outputs`` by central differences instead (python-control's
``linearize`` uses forward ones), which also covers forces whose Jacobian the model only
approximates (quadratic drag leaves out the dependence of the normal direction on q).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConvergenceError, InputError
from ..solvers.static import ROUNDOFF
from .state_space import ConstrainedPlant, StateSpace, _dense

#: relative step of the central differences (``h_j = FD_EPS * max(1, |z_j|)``)
FD_EPS = 1e-6
#: Newton tolerance of the static operating point (residual relative to the load scale)
STATIC_RTOL = 1e-10
STATIC_MAXITER = 30
#: halvings of a failing load increment of the static operating point
STATIC_MAX_CUTS = 8
#: the round-off floor of the static residual counts only after an update below this
#: (relative to the coordinates)
FLOOR_STEP = 1e-8


@dataclass
class OperatingPoint:
    """A state and input of a plant (python-control's ``OperatingPoint``, for ancflex).

    Attributes
    ----------
    x : ndarray (nstates,)
    u : ndarray (ninputs,)
    t : float
    q, v : ndarray
        The system coordinates and velocities of ``x``.
    residual : float
        ``|dX/dt|`` of the velocity part (0 for an exact equilibrium), relative to the
        load scale.
    iterations : int
    """

    x: np.ndarray
    u: np.ndarray
    t: float
    q: np.ndarray
    v: np.ndarray
    residual: float = 0.0
    iterations: int = 0


def linearize(plant: ConstrainedPlant, x0=None, u0=None, t: float | None = None, *,
              method: str = "analytic", eps: float = FD_EPS) -> StateSpace:
    """The linear state equation of ``plant`` about ``(x0, u0)`` at time ``t``.

    Parameters
    ----------
    plant : ConstrainedPlant
    x0 : ndarray (nstates,) or OperatingPoint, optional
        Default: the system's initial state (``plant.initial_state()``).  An
        :class:`OperatingPoint` also supplies ``u0`` and ``t``.
    u0 : ndarray (ninputs,), optional
        Default zero.
    t : float, optional
        Default 0 (or the operating point's time).
    method : {"analytic", "fd"}
    eps : float
        Relative step of the central differences (``method="fd"``).

    Returns
    -------
    StateSpace
    """
    if isinstance(x0, OperatingPoint):
        op = x0
        x0 = op.x
        u0 = op.u if u0 is None else u0
        t = op.t if t is None else t
    t = 0.0 if t is None else float(t)
    x0 = plant.initial_state() if x0 is None else np.asarray(x0, dtype=float)
    u0 = plant._u(u0)
    if x0.shape != (plant.nstates,):
        raise InputError(f"x0 must have {plant.nstates} entries, got shape {x0.shape}")
    if method == "analytic":
        A, B = plant._linear_parts(t, x0, u0)
        C, D = plant.output_matrices()
    elif method == "fd":
        A, B, C, D = _finite_differences(plant, t, x0, u0, eps)
    else:
        raise InputError(f"linearize: method must be 'analytic' or 'fd', got {method!r}")
    return StateSpace(A, B, C, D, list(plant.state_labels), list(plant.input_labels),
                      list(plant.output_labels), x0=x0.copy(), u0=u0.copy(),
                      y0=plant.outputs(t, x0, u0), t=t)


def _finite_differences(plant, t, x0, u0, eps):
    """Central differences of ``(rhs, outputs)`` with respect to the state and the input."""
    def columns(z0, at):
        F = np.empty((x0.size, z0.size))
        G = np.empty((plant.outputs(t, x0, u0).size, z0.size))
        for j in range(z0.size):
            h = eps * max(1.0, abs(z0[j]))
            zp, zm = z0.copy(), z0.copy()
            zp[j] += h
            zm[j] -= h
            (xp, up), (xm, um) = at(zp), at(zm)
            F[:, j] = (plant.rhs(t, xp, up) - plant.rhs(t, xm, um)) / (2 * h)
            G[:, j] = (plant.outputs(t, xp, up) - plant.outputs(t, xm, um)) / (2 * h)
        return F, G

    A, C = columns(x0, lambda x: (x, u0))
    B, D = columns(u0, lambda u: (x0, u))
    return A, B, C, D


def find_operating_point(plant: ConstrainedPlant, u0=None, t: float = 0.0, *, x_start=None,
                         n_steps: int = 10, tol: float = STATIC_RTOL,
                         max_iter: int = STATIC_MAXITER, max_cuts: int = STATIC_MAX_CUTS,
                         relax_start: bool = True) -> OperatingPoint:
    """A static equilibrium of ``plant`` under the constant input ``u0`` (forces only).

    Solves ``Z^T (f(t, q, v_p) + B_F u0 - M P_c b_c'') = 0`` for ``x`` with ``x' = 0``, the
    driven coordinates ``s`` held at their start values and zero drive accelerations, by
    Newton's method with the exact tangent ``Z^T K Z`` and load stepping: the external
    forces (``external_force`` of the system, and ``B_F u0``) are scaled from ``1/n_steps``
    to 1, as in :func:`ancflex.solvers.solve_static` (with no inputs and no constraint
    left out the two give the same equilibrium).  A load step whose Newton iteration fails
    (no convergence in ``max_iter``, a NaN, a singular tangent) is cut in half, from the last
    converged state, up to ``max_cuts`` times in a row; an easy step after a cut lets the
    increment grow back.

    Load stepping assumes that the start is the equilibrium at load factor 0 (e.g. the
    unstrained reference).  With ``relax_start`` (default), a start that is not (its residual
    there above ``tol`` times the full load scale, e.g. a straight strip through a clamp that
    holds a slightly stretched tangent) is first relaxed by Newton at load factor 0; a start
    that is one costs one residual evaluation.

    Parameters
    ----------
    u0 : ndarray, optional
        Constant input; drive-acceleration entries must be zero (an accelerating drive has
        no equilibrium).
    x_start : ndarray (nstates,), optional
        Start state (default ``plant.initial_state()`` with zero velocities).
    n_steps : int
        Equal load increments (cut in half on failure).
    max_cuts : int
        Halvings of a failing load increment (consecutive) before the error.
    relax_start : bool
        Solve the equilibrium at load factor 0 first when the start is not one.

    Raises
    ------
    ConvergenceError
        Naming the load factor that failed (and the last converged one) with the Newton
        residual history of the last attempt.
    """
    u0 = plant._u(u0)
    if plant.ns and np.any(plant.S_acc @ u0 != 0.0):
        raise InputError("find_operating_point: drive accelerations must be zero at an equilibrium")
    if int(n_steps) < 1:
        raise InputError(f"n_steps must be >= 1, got {n_steps}")
    if int(max_cuts) < 0:
        raise InputError(f"max_cuts must be >= 0, got {max_cuts}")
    X = plant.initial_state() if x_start is None else np.asarray(x_start, dtype=float).copy()
    npos, nx = plant.npos, plant.nx
    X[npos:] = 0.0
    system = plant.system
    Z = plant.Z
    fu = plant.B_F @ u0

    def parts(X):
        q, v = plant.coordinates(t, X)
        _, _, bdd = plant.prescribed(t)
        return q, v, system.external_force(t, q, v), system.force(t, q, v) - plant._M @ (plant.P_c @ bdd)

    def newton(X, lam, fscale=None):
        """Newton at load factor ``lam`` from ``X``: (X, residual, updates, history)."""
        X = X.copy()
        hist = []
        floor = step = np.inf
        for it in range(max_iter + 1):
            q, v, fext, fin = parts(X)
            r = Z.T @ (fin - (1.0 - lam) * fext + lam * fu)
            if fscale is None:
                fscale = max(np.linalg.norm(Z.T @ (lam * (fext + fu))),
                             np.linalg.norm(Z.T @ system.internal_force(q)), 1e-12)
            res = float(np.linalg.norm(r) / fscale)
            hist.append(res)
            if not np.isfinite(res):
                raise _StepFailed("NaN in the static residual", q, res, it, hist)
            # the load-relative test always; the round-off floor of the stiffest (axial)
            # forces (as in solve_static) only after an update below sqrt(eps) of x, so a
            # soft (bending) direction is not taken as converged early
            if res < tol or (res < floor and step < FLOOR_STEP * max(1.0, np.linalg.norm(X[:nx]))):
                break
            if it == max_iter:
                raise _StepFailed("Newton did not converge", q, res, it, hist)
            K, _ = system.force_jacobians(t, q, v)
            Kq, _ = system.external_jacobians(t, q, v)
            Kt = _dense(K) if Kq is None else _dense(K) + (1.0 - lam) * _dense(Kq)
            Kff = _dense(Z.T @ (Kt @ Z))
            if it == 0:
                floor = ROUNDOFF * float(np.abs(Kff).sum(axis=1).max()) \
                    * max(1.0, float(np.abs(q).max())) / fscale
            try:
                dx = np.linalg.solve(Kff, r)
            except np.linalg.LinAlgError:
                raise _StepFailed("singular tangent Z^T K Z", q, res, it, hist) from None
            X[:nx] += dx
            step = float(np.linalg.norm(dx))
            if step < 1e-13 * max(1.0, np.linalg.norm(X[:nx])):
                return X, res, it + 1, hist
        return X, res, it, hist

    its = 0
    res = 0.0
    if relax_start:
        q, v, fext, fin = parts(X)
        scale = max(np.linalg.norm(Z.T @ (fext + fu)), np.linalg.norm(Z.T @ system.internal_force(q)), 1e-12)
        if np.linalg.norm(Z.T @ (fin - fext)) > tol * scale:
            try:
                X, res, it, _ = newton(X, 0.0, fscale=scale)
            except _StepFailed as exc:
                raise exc.error("load factor 0 (relaxing the start)") from None
            its += it
    lam_done, dlam = 0.0, 1.0 / int(n_steps)
    cuts = 0
    while lam_done < 1.0 - 1e-14:
        lam = min(1.0, lam_done + dlam)
        try:
            X_new, res, it, _ = newton(X, lam)
        except _StepFailed as exc:
            its += exc.iterations
            cuts += 1
            if cuts > int(max_cuts):
                raise exc.error(f"load factor {lam:.4g} (last converged {lam_done:.4g}, "
                                f"increment cut {cuts - 1} times)") from None
            dlam *= 0.5
            continue
        X, lam_done = X_new, lam
        its += it
        cuts = 0
        if it <= 4 and dlam < 1.0 / int(n_steps):     # easy step after a cut: grow again
            dlam = min(2.0 * dlam, 1.0 / int(n_steps))
    q, v = plant.coordinates(t, X)
    return OperatingPoint(X, u0, float(t), q, v, residual=res, iterations=its)


class _StepFailed(Exception):
    """One failed Newton attempt of :func:`find_operating_point` (cut and retried)."""

    def __init__(self, what, q, residual, iterations, history):
        super().__init__(what)
        self.what, self.q, self.residual, self.iterations, self.history = what, q, residual, iterations, history

    def error(self, where: str) -> ConvergenceError:
        h = ", ".join(f"{r:.2e}" for r in self.history[-8:])
        return ConvergenceError(f"operating point: {self.what} (relative residuals of the last "
                                f"Newton iterations: {h}); take more load steps (n_steps) or a "
                                "start nearer the equilibrium (x_start)", where=where, q=self.q,
                                residual=self.residual, iterations=self.iterations)
