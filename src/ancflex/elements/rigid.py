"""Rigid bodies in natural (fully Cartesian) coordinates: one node with ``r, r_x, r_y, r_z``.

A material point at body coordinates ``X`` (from the centre of mass) sits at
``p = r + X_1 e1 + X_2 e2 + X_3 e3`` with ``(e1, e2, e3) = (r_x, r_y, r_z)`` an orthonormal
frame (:class:`~ancflex.constraints.joints.RigidFrame`).  ``p`` is linear in the coordinates,
so the mass matrix is constant, ``M = m_s ⊗ I_3`` with the scalar

.. math::

    m_s = \\begin{bmatrix} m & 0 \\\\ 0 & \\bar J \\end{bmatrix},
    \\qquad \\bar J = \\int \\rho X X^T dV = \\tfrac12 \\operatorname{tr}(I) 1 - I,

``I`` the inertia tensor about the centre of mass in body axes: the same face as an ANCF
element (the seed's constant-mass property), and attachments of flexible nodes to the body
are linear constraints.
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from .base import ElementFamily


class RigidBody(ElementFamily):
    """Rigid bodies, batched: ``nel`` bodies of one node each."""

    nnodes = 1
    dofnames = ("r", "r_x", "r_y", "r_z")

    def __init__(self, X0: np.ndarray, mass: np.ndarray, inertia: np.ndarray, dim: int = 3):
        X0 = np.asarray(X0, dtype=float)
        self.dim = dim
        if dim != 3 or X0.ndim != 3 or X0.shape[1:] != (4, 3):
            raise InputError("rigid bodies are spatial: X0 must have shape (nel, 4, 3)")
        mass = np.atleast_1d(np.asarray(mass, dtype=float))
        inertia = np.asarray(inertia, dtype=float).reshape(-1, 3, 3)
        if np.any(~(mass > 0)):
            raise InputError("rigid body mass must be positive")
        for J in inertia:
            if not np.allclose(J, J.T) or np.linalg.eigvalsh(J)[0] <= 0:
                raise InputError("rigid body inertia must be symmetric positive definite")
            ev = np.linalg.eigvalsh(J)
            if ev[0] + ev[1] <= ev[2] * (1 + 1e-9):
                raise InputError("rigid body inertia must satisfy I1 + I2 > I3 strictly (a body with "
                                 "volume): a flat lamina has a singular mass in natural coordinates")
        self.X0 = X0
        self.nel = X0.shape[0]
        self.mass = mass
        self.inertia = inertia

    @classmethod
    def from_block(cls, X0, size, material, *, mass, inertia):
        return cls(X0, mass, inertia)

    def scalar_mass(self) -> np.ndarray:
        m = np.zeros((self.nel, 4, 4))
        m[:, 0, 0] = self.mass
        tr = np.trace(self.inertia, axis1=1, axis2=2)
        m[:, 1:, 1:] = 0.5 * tr[:, None, None] * np.eye(3) - self.inertia
        return m

    def scalar_stiffness(self) -> np.ndarray:
        return np.zeros((self.nel, 4, 4))

    def mass_vector(self) -> np.ndarray:
        mv = np.zeros((self.nel, 4))
        mv[:, 0] = self.mass
        return mv

    def nonlinear_energy(self, X):
        return np.zeros(self.nel)

    def nonlinear_force(self, X):
        return np.zeros_like(np.asarray(X, dtype=float))

    def nonlinear_force_and_tangent(self, X):
        X = np.asarray(X, dtype=float)
        return np.zeros_like(X), np.zeros((self.nel, 4, 3, 4, 3))

    def points(self, X, n: int = 1):
        return np.asarray(X)[:, :1, :]
