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
from .state_space import ConstrainedPlant, StateSpace, _dense

#: relative step of the central differences (``h_j = FD_EPS * max(1, |z_j|)``)
FD_EPS = 1e-6
#: Newton tolerance of the static operating point (residual relative to the load scale)
STATIC_RTOL = 1e-10
STATIC_MAXITER = 30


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
                         max_iter: int = STATIC_MAXITER) -> OperatingPoint:
    """A static equilibrium of ``plant`` under the constant input ``u0`` (forces only).

    Solves ``Z^T (f(t, q, v_p) + B_F u0 - M P_c b_c'') = 0`` for ``x`` with ``x' = 0``, the
    driven coordinates ``s`` held at their start values and zero drive accelerations, by
    Newton's method with the exact tangent ``Z^T K Z`` and load stepping: the external
    forces (``external_force`` of the system, and ``B_F u0``) are scaled from ``1/n_steps``
    to 1, as in :func:`ancflex.solvers.solve_static` (with no inputs and no constraint
    left out the two give the same equilibrium).

    Parameters
    ----------
    u0 : ndarray, optional
        Constant input; drive-acceleration entries must be zero (an accelerating drive has
        no equilibrium).
    x_start : ndarray (nstates,), optional
        Start state (default ``plant.initial_state()`` with zero velocities).
    """
    u0 = plant._u(u0)
    if plant.ns and np.any(plant.S_acc @ u0 != 0.0):
        raise InputError("find_operating_point: drive accelerations must be zero at an equilibrium")
    if int(n_steps) < 1:
        raise InputError(f"n_steps must be >= 1, got {n_steps}")
    X = plant.initial_state() if x_start is None else np.asarray(x_start, dtype=float).copy()
    npos, nx = plant.npos, plant.nx
    X[npos:] = 0.0
    system = plant.system
    Z = plant.Z
    fu = plant.B_F @ u0
    its = 0
    res = 0.0
    for k in range(1, int(n_steps) + 1):
        lam = k / int(n_steps)
        fscale = None
        for it in range(max_iter + 1):
            q, v = plant.coordinates(t, X)
            _, _, bdd = plant.prescribed(t)
            fext = system.external_force(t, q, v)
            f = system.force(t, q, v) - (1.0 - lam) * fext + lam * fu - plant._M @ (plant.P_c @ bdd)
            r = Z.T @ f
            if fscale is None:
                fscale = max(np.linalg.norm(Z.T @ (lam * (fext + fu))),
                             np.linalg.norm(Z.T @ system.internal_force(q)), 1e-12)
            res = float(np.linalg.norm(r) / fscale)
            if not np.isfinite(res):
                raise ConvergenceError("NaN in the static residual", where=f"load factor {lam:.3g}",
                                       q=q, residual=res, iterations=it)
            if res < tol:
                break
            if it == max_iter:
                raise ConvergenceError("operating point: Newton did not converge; take more load "
                                       "steps (n_steps)", where=f"load factor {lam:.3g}", q=q,
                                       residual=res, iterations=it)
            K, _ = system.force_jacobians(t, q, v)
            Kq, _ = system.external_jacobians(t, q, v)
            Kt = _dense(K) if Kq is None else _dense(K) + (1.0 - lam) * _dense(Kq)
            Kff = _dense(Z.T @ (Kt @ Z))
            dx = np.linalg.solve(Kff, r)
            X[:nx] += dx
            its += 1
            if np.linalg.norm(dx) < 1e-13 * max(1.0, np.linalg.norm(X[:nx])):
                break
    q, v = plant.coordinates(t, X)
    return OperatingPoint(X, u0, float(t), q, v, residual=res, iterations=its)
