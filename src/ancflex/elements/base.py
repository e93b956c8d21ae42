"""The face every ANCF element family shows to the model.

Conventions (shared by every family)
------------------------------------
* A family object holds ``nel`` elements of one kind and evaluates them all at once
  (vectorised over elements and Gauss points).
* Element coordinates are ordered node-major: node ``n``, coordinate kind ``k`` (one of
  ``dofnames``, e.g. ``r, r_x, r_y, r_xy`` for the plate) and component ``i``; the scalar shape
  index is ``a = n * len(dofnames) + k`` and the element vector is ``q_e[a * dim + i]``.
  The reshaped view ``X = q_e.reshape(nel, nshape, dim)`` is the matrix of nodal vectors, and
  ``r(x) = sum_a N_a(x) X_a``: every component uses the same scalar shape functions
  (``S = N ⊗ I_dim``, seed eq. 2).
* Hence the constant matrices are Kronecker products: ``M_e = m ⊗ I_dim`` and
  ``K_c,e = k ⊗ I_dim``.  Families return only the scalar ``m`` and ``k``.
* Equation of motion: ``M q'' + K_c (q - q0) + Q_nl(q) = Q_ext``.  ``Q_nl`` is the
  Green-Lagrange membrane/axial (and, for the 24-DOF beam, shear and cross-section) force,
  the gradient of ``nonlinear_energy``; its tangent is the exact derivative.  (The
  :class:`~ancflex.elements.cable.ExactCable` puts the whole remainder of its energy beyond
  ``K_c`` there: engineering strain, exact curvature.)
"""
from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class ElementFamily(ABC):
    """Abstract base; do not instantiate.

    Attributes
    ----------
    dim : int
        Spatial dimension, 2 or 3.
    nnodes : int
        Nodes per element.
    dofnames : tuple of str
        Coordinate kinds per node, e.g. ``("r", "r_x")``.
    nel : int
        Number of elements held.
    X0 : ndarray, shape (nel, nshape, dim)
        Reference nodal coordinates (stress free).
    """

    dim: int
    nnodes: int
    dofnames: tuple[str, ...]
    nel: int
    X0: np.ndarray

    @property
    def nshape(self) -> int:
        return self.nnodes * len(self.dofnames)

    @property
    def ndof(self) -> int:
        return self.nshape * self.dim

    @abstractmethod
    def scalar_mass(self) -> np.ndarray:
        """Scalar mass ``m`` of each element, shape (nel, nshape, nshape); ``M_e = m ⊗ I``."""

    @abstractmethod
    def scalar_stiffness(self) -> np.ndarray:
        """Scalar constant stiffness ``k``, shape (nel, nshape, nshape); ``K_c,e = k ⊗ I``."""

    def basis_stiffness(self) -> np.ndarray:
        """Scalar stiffness for building reduced bases (Craig-Bampton), shape like ``k``.

        The seed's linearised bending matrix.  It equals :meth:`scalar_stiffness` unless the
        family moves the bending of curved elements into the nonlinear part (24-DOF beam,
        curved plate: ``bending="auto"``); then ``k`` is zero there and this keeps the
        seed's matrix, a good stiffness to derive modes from."""
        return self.scalar_stiffness()

    @abstractmethod
    def mass_vector(self) -> np.ndarray:
        """``∫ rho A N_a``: shape (nel, nshape); the gravity force is ``mass_vector ⊗ g``."""

    @abstractmethod
    def nonlinear_energy(self, X: np.ndarray) -> np.ndarray:
        """Nonlinear strain energy per element, shape (nel,)."""

    @abstractmethod
    def nonlinear_force(self, X: np.ndarray) -> np.ndarray:
        """``Q_nl = dU_nl/dq`` per element, shape (nel, nshape, dim)."""

    @abstractmethod
    def nonlinear_force_and_tangent(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``Q_nl`` (nel, nshape, dim) and ``K_t = dQ_nl/dq`` (nel, nshape, dim, nshape, dim)."""

    def nonlinear_force_and_tangent_blocks(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``Q_nl`` and ``K_t`` as (dim x dim) blocks, shape (nel, nshape, nshape, dim, dim).

        The layout the assembly scatters; families override it when they can produce it
        without a transpose.
        """
        Q, K = self.nonlinear_force_and_tangent(X)
        return Q, K.transpose(0, 1, 3, 2, 4)

    def constant_energy(self, X: np.ndarray) -> np.ndarray:
        """``1/2 (q - q0)^T K_c (q - q0)`` per element, shape (nel,)."""
        d = X - self.X0
        return 0.5 * np.einsum("eai,eab,ebi->e", d, self.scalar_stiffness(), d)

    def points(self, X: np.ndarray, n: int = 5) -> np.ndarray:
        """Positions at ``n`` (per direction) evenly spaced points, for output and plotting.

        Returns shape (nel, npts, dim).  Families override when they have a natural grid.
        """
        raise NotImplementedError
