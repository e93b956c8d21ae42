"""Joints of absolute nodal coordinates: couplings, latches, rigid-body frames and attachments.

All but the rigid-body orthonormality conditions are linear in q (absolute coordinates), so
their Jacobians are constant and Craig-Bampton keeps them exact on boundary coordinates.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from .base import Constraint, CoordinateConstraint


class LinearConstraint(Constraint):
    """``A q - b(t) = 0`` for a constant sparse ``A`` (m, ndof).

    ``b`` is an array or a callable ``b(t) -> (b, b_dot, b_ddot)``.
    """

    def __init__(self, A, b=None, name: str = ""):
        self.A = sp.csr_array(A)
        m = self.A.shape[0]
        if m == 0:
            raise InputError(f"constraint '{name}' has no rows")
        self._b = np.zeros(m) if b is None else b
        self.name = name

    def size(self) -> int:
        return self.A.shape[0]

    def dofs(self) -> np.ndarray:
        return np.unique(self.A.indices)

    def _target(self, t):
        if callable(self._b):
            return self._b(t)
        z = np.zeros(self.size())
        return np.asarray(self._b, dtype=float), z, z

    def residual(self, t, q):
        return self.A @ q - self._target(t)[0]

    def jacobian(self, t, q, ndof):
        if self.A.shape[1] != ndof:
            raise InputError(f"constraint '{self.name}' was built for {self.A.shape[1]} coordinates, "
                             f"the model has {ndof}")
        return self.A

    def time_derivative(self, t, q):
        return -np.asarray(self._target(t)[1], dtype=float)

    def second_time_derivative(self, t, q):
        return -np.asarray(self._target(t)[2], dtype=float)


class Coupling(LinearConstraint):
    """``q[a] - q[b] = q0[a] - q0[b]``: two sets of coordinates move together (node coupling).

    With the default ``offset`` (from the reference) the two nodes keep their reference
    relative position; ``offset=0`` makes them coincide.
    """

    def __init__(self, dofs_a, dofs_b, ndof: int, offset=None, name: str = "coupling"):
        a = np.asarray(dofs_a, dtype=int).ravel()
        b = np.asarray(dofs_b, dtype=int).ravel()
        if a.size != b.size or a.size == 0:
            raise InputError(f"coupling '{name}' needs two equally long, non-empty coordinate lists")
        m = a.size
        A = sp.csr_array((np.r_[np.ones(m), -np.ones(m)], (np.r_[np.arange(m), np.arange(m)], np.r_[a, b])),
                         shape=(m, ndof))
        super().__init__(A, np.zeros(m) if offset is None else offset, name)
        self.pending_offset = offset is None


class Latch(CoordinateConstraint):
    """A lock that is switched on and off during a run (seed: the robot's tip pin and foot).

    While engaged, the latched coordinates are held at the values they had when the latch
    engaged (or at ``position``).  ``engage`` and ``release`` are meant to be called from
    event actions; the integrator then restarts with the new active set (and, for an
    engaging latch, projects the velocities: an inelastic catch).
    """

    def __init__(self, dofs, *, position=None, engaged: bool = False, name: str = "latch"):
        super().__init__(dofs, values=position, name=name)
        self.fixed_position = None if position is None else np.asarray(position, dtype=float)
        self.active = bool(engaged)

    def engage(self, q: np.ndarray) -> None:
        self.values = (q[self._dofs].copy() if self.fixed_position is None
                       else np.broadcast_to(self.fixed_position, self._dofs.shape).copy())
        self.active = True

    def release(self) -> None:
        self.active = False

    def engage_action(self) -> Callable:
        """An event action ``action(t, q, v)`` that engages this latch."""
        def action(t, q, v):
            self.engage(q)
        return action

    def release_action(self) -> Callable:
        def action(t, q, v):
            self.release()
        return action


class RigidFrame(Constraint):
    """Orthonormality of a rigid body's frame ``(e1, e2, e3) = (r_x, r_y, r_z)``:
    ``e_i · e_j - delta_ij = 0`` for ``i <= j`` (6 equations, quadratic in q).

    A rigid body in these natural coordinates has a constant mass matrix, like ANCF.
    """

    linear = False
    _PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))

    def __init__(self, frame_dofs, name: str = "rigid frame"):
        self.E = np.asarray(frame_dofs, dtype=int).reshape(3, 3)   # row k: dofs of e_k
        self.name = name

    def size(self) -> int:
        return 6

    def dofs(self) -> np.ndarray:
        return self.E.ravel()

    def residual(self, t, q):
        e = q[self.E]
        return np.array([e[i] @ e[j] - (1.0 if i == j else 0.0) for i, j in self._PAIRS])

    def jacobian(self, t, q, ndof):
        e = q[self.E]
        rows, cols, vals = [], [], []
        for r, (i, j) in enumerate(self._PAIRS):
            for k in range(3):
                rows += [r, r]
                cols += [self.E[i, k], self.E[j, k]]
                vals += [e[j, k], e[i, k]]
        return sp.csr_array((vals, (rows, cols)), shape=(6, ndof))

    def force_jacobian(self, t, q, lam, ndof):
        rows, cols, vals = [], [], []
        for r, (i, j) in enumerate(self._PAIRS):
            for k in range(3):
                if i == j:
                    rows.append(self.E[i, k])
                    cols.append(self.E[i, k])
                    vals.append(2.0 * lam[r])
                else:
                    rows += [self.E[i, k], self.E[j, k]]
                    cols += [self.E[j, k], self.E[i, k]]
                    vals += [lam[r], lam[r]]
        return sp.csr_array((vals, (rows, cols)), shape=(ndof, ndof))

    def acceleration_term(self, q, v):
        """``(C_q v)_q v`` = ``2 v_i · v_j``: the quadratic velocity term of the acceleration."""
        w = v[self.E]
        return np.array([2.0 * (w[i] @ w[j]) for i, j in self._PAIRS])
