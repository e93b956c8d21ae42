"""Constraint objects.

A constraint contributes ``size()`` rows to ``C(q, t) = 0`` while it is ``active``; the model
stacks the active ones.  Jacobians are sparse ``(m, ndof)`` matrices.  In absolute nodal
coordinates most constraints of this field (pins, clamps, supports, drives, couplings) are
linear in q, which is what makes them cheap and what lets Craig-Bampton keep them exactly on
boundary coordinates.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from ..errors import InputError


class Constraint(ABC):
    """Base class.  Subclasses implement ``size``, ``residual``, ``jacobian``."""

    name: str = ""
    active: bool = True
    linear: bool = True

    @abstractmethod
    def size(self) -> int: ...

    @abstractmethod
    def residual(self, t: float, q: np.ndarray) -> np.ndarray: ...

    @abstractmethod
    def jacobian(self, t: float, q: np.ndarray, ndof: int) -> sp.csr_array: ...

    def time_derivative(self, t: float, q: np.ndarray) -> np.ndarray:
        """``dC/dt`` at fixed q."""
        return np.zeros(self.size())

    def second_time_derivative(self, t: float, q: np.ndarray) -> np.ndarray:
        """``d2C/dt2`` at fixed q (drives)."""
        return np.zeros(self.size())

    def dofs(self) -> np.ndarray:
        """Global coordinates this constraint touches (used to choose reduction boundaries)."""
        return np.empty(0, dtype=int)

    def force_jacobian(self, t: float, q: np.ndarray, lam: np.ndarray, ndof: int):
        """``d(C_q^T lam)/dq`` (None for constraints linear in q)."""
        return


class CoordinateConstraint(Constraint):
    """``q[dofs] = target(t)``: fixes or prescribes selected coordinates.

    Pins, clamps and simple supports are coordinate constraints in absolute nodal coordinates.

    Parameters
    ----------
    dofs : array of int
        Global coordinate indices.
    values : array, optional
        Fixed values (default: set by the model to the reference coordinates).
    motion : callable, optional
        ``motion(t) -> (value, velocity, acceleration)``, each of shape (len(dofs),): a drive.
        When given it replaces ``values``.
    """

    def __init__(self, dofs, values=None, motion: Callable | None = None, name: str = ""):
        self._dofs = np.asarray(dofs, dtype=int).ravel()
        if self._dofs.size == 0:
            raise InputError(f"constraint '{name}' selects no coordinates; check the node set and kinds")
        if np.unique(self._dofs).size != self._dofs.size:
            raise InputError(f"constraint '{name}' selects a coordinate twice")
        self.values = None if values is None else np.broadcast_to(
            np.asarray(values, dtype=float), self._dofs.shape).copy()
        self.motion = motion
        self.name = name

    def size(self) -> int:
        return self._dofs.size

    def dofs(self) -> np.ndarray:
        return self._dofs

    def _target(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.motion is not None:
            x, v, a = self.motion(t)
            return (np.broadcast_to(x, self._dofs.shape), np.broadcast_to(v, self._dofs.shape),
                    np.broadcast_to(a, self._dofs.shape))
        z = np.zeros(self._dofs.size)
        return self.values, z, z

    def residual(self, t: float, q: np.ndarray) -> np.ndarray:
        return q[self._dofs] - self._target(t)[0]

    def jacobian(self, t: float, q: np.ndarray, ndof: int) -> sp.csr_array:
        m = self._dofs.size
        return sp.csr_array((np.ones(m), (np.arange(m), self._dofs)), shape=(m, ndof))

    def time_derivative(self, t: float, q: np.ndarray) -> np.ndarray:
        return -self._target(t)[1]

    def second_time_derivative(self, t: float, q: np.ndarray) -> np.ndarray:
        return -self._target(t)[2]
