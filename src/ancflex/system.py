"""The one interface that solvers see.

A solver (static, modal, dynamic) talks to a :class:`MechanicalSystem` only; it never knows
whether the system is a full ANCF model or a Craig-Bampton reduced one, nor which elements it
contains.  The equations are the index-3 DAE (seed eq. 10)

.. math::

    M \\ddot q + C_q^T \\lambda = f(t, q, \\dot q), \\qquad C(q, t) = 0,

with ``f = Q_ext - K_c (q - q0) - Q_nl(q) - (damping)`` the total generalized force and
``K = -df/dq``, ``D = -df/dv`` its (negative) Jacobians.  Constraints are rows of ``C``;
which rows are active may change at events (latches), so ``n_constraints`` is asked for
every time it is needed.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import scipy.sparse as sp

Matrix = np.ndarray | sp.spmatrix | sp.sparray


@runtime_checkable
class MechanicalSystem(Protocol):
    ndof: int

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """``(q0, v0)``: the initial coordinates and velocities."""

    def mass(self) -> Matrix:
        """Constant mass matrix, shape (ndof, ndof)."""

    def force(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Total generalized force ``f(t, q, v)`` (applied minus elastic minus damping)."""

    def force_jacobians(self, t: float, q: np.ndarray, v: np.ndarray) -> tuple[Matrix, Matrix | None]:
        """``(K, D) = (-df/dq, -df/dv)``; ``D`` may be ``None`` when ``f`` does not depend on v."""

    def n_constraints(self) -> int:
        """Number of active constraint equations."""

    def constraints(self, t: float, q: np.ndarray) -> np.ndarray:
        """Residual ``C(q, t)`` of the active constraints, shape (m,)."""

    def constraint_jacobian(self, t: float, q: np.ndarray) -> Matrix:
        """``C_q``, shape (m, ndof)."""

    def constraint_time_derivative(self, t: float, q: np.ndarray) -> np.ndarray:
        """``dC/dt`` at fixed q (non-zero only for drives), shape (m,)."""
