"""Bicubic plates on curved (shell-like) or folded references: rotation-invariant bending.

The seed's plate bending matrix ``K_kappa`` (``elements/plate.py``) is the quadratic form of
``Δr_xx, Δr_yy, Δr_xy`` (changes of the second derivatives).  It is exactly invariant under
rigid motion when the reference is *affine per element* (a flat plate meshed by rectangles:
``r_xx = r_yy = r_xy = 0``), and only to first order otherwise: a rigidly rotated cylindrical
panel stores bending energy.

:class:`CurvedPlate` keeps ``K_kappa`` for the affine elements and, for the others, replaces
it by the same Kirchhoff form of the components of ``r_xx, r_yy, r_xy`` on the current
gradients ``(r_x, r_y, r_x × r_y)`` minus their reference values
(:func:`~ancflex.elements.projected_curvature.plate_projected_bending`), in the nonlinear
part, with its exact tangent.  The membrane kernel of :class:`~ancflex.elements.plate.Plate`
is used unchanged.  ``Plate.from_block`` (hence ``Model.add_mesh``) builds a ``CurvedPlate``
when some element of the mesh is not affine; ``bending="constant"`` keeps the seed's
``K_kappa`` everywhere.

The projected components assume the reference is parameterised with (nearly) unit,
orthogonal gradients ``r_x, r_y`` (as the mesh builders make it), so that the components on
the gradient frame are the physical curvature changes.
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from ._hermite import gauss_legendre
from .plate import DEFAULT_QUADRATURE, Plate, _bicubic
from .projected_curvature import STRAIGHT_TOL, plate_projected_bending

__all__ = ["CurvedPlate", "plate_is_affine"]

_BENDING = ("auto", "constant", "invariant")
#: Gauss points per direction for the projected bending energy: exact for its quadratic part
#: at a flat reference (degree 6, as ``K_kappa``'s 4 x 4 rule) with margin; the curvature
#: terms of a curved reference are not polynomial-exact at any affordable order
BENDING_QUADRATURE = 5


def _columns(size: np.ndarray, n: int):
    """``B`` (nel, n*n, 5, 16) of ``(r_x, r_y, r_xx, r_yy, r_xy)`` and weights (nel, n*n)."""
    x, w = gauss_legendre(n)
    nel = size.shape[0]
    B = np.empty((nel, n * n, 5, 16))
    W = np.empty((nel, n * n))
    sizes, inv = np.unique(np.round(size, 14), axis=0, return_inverse=True)
    inv = inv.ravel()
    for gi, (a, b) in enumerate(sizes):
        f = _bicubic(x, x * 1.0, a, b)
        idx = inv == gi
        B[idx] = np.stack([f["N_x"], f["N_y"], f["N_xx"], f["N_yy"], f["N_xy"]], axis=1)
        W[idx] = (w[:, None] * w[None, :]).ravel() * a * b
    return B, W


def plate_is_affine(X0: np.ndarray, size: np.ndarray, tol: float = STRAIGHT_TOL) -> np.ndarray:
    """Per element: True when the reference is affine (flat, undistorted): the second
    derivatives, times the element size, are below ``tol`` at the 4 x 4 Gauss points."""
    B, _ = _columns(np.asarray(size, dtype=float), 4)
    G = B[:, :, 2:] @ np.asarray(X0, dtype=float)[:, None]            # (nel, 16, 3, 3)
    h = np.max(size, axis=1)
    return np.linalg.norm(G, axis=-1).max(axis=(1, 2)) * h <= tol


class CurvedPlate(Plate):
    """A :class:`~ancflex.elements.plate.Plate` whose non-affine elements bend invariantly.

    Parameters
    ----------
    X0, size, material, thickness, quadrature
        As for :class:`~ancflex.elements.plate.Plate`.
    bending : {"auto", "constant", "invariant"}
        ``"auto"`` (default): the seed's constant ``K_kappa`` on affine elements, the
        projected (invariant) bending energy on the others; ``"constant"``: ``K_kappa``
        everywhere (the seed's); ``"invariant"``: the projected energy everywhere.
    straight_tol : float
        Tolerance of the affine test (:func:`plate_is_affine`), default 1e-8.
    """

    def __init__(self, X0, size, material, thickness, *, quadrature: int = DEFAULT_QUADRATURE,
                 bending: str = "auto", straight_tol: float = STRAIGHT_TOL):
        super().__init__(X0, size, material, thickness, quadrature=quadrature)
        if bending not in _BENDING:
            raise InputError(f"bending must be one of {_BENDING}, got {bending!r}")
        tol = float(straight_tol)
        if not (np.isfinite(tol) and tol >= 0.0):
            raise InputError(f"straight_tol must be a non-negative number, got {straight_tol!r}")
        self.bending, self.straight_tol = bending, tol
        #: per element: True when the reference is not affine (curved, folded or distorted)
        self.curved = ~plate_is_affine(self.X0, self.size, tol)
        sel = {"auto": self.curved, "constant": np.zeros(self.nel, dtype=bool),
               "invariant": np.ones(self.nel, dtype=bool)}[bending]
        #: elements whose bending is in the nonlinear part (zero rows in ``k``)
        self.projected = sel
        self._pidx = np.flatnonzero(sel)
        self._proj = None
        if self._pidx.size:
            B, W = _columns(self.size[self._pidx], BENDING_QUADRATURE)
            self._proj = plate_projected_bending(B, W, self.D, material.nu, self.X0[self._pidx])

    @classmethod
    def from_block(cls, X0, size, material, *, thickness: float,
                   quadrature: int = DEFAULT_QUADRATURE, **kw) -> CurvedPlate:
        return cls(X0, size, material, thickness, quadrature=quadrature, **kw)

    def scalar_stiffness(self) -> np.ndarray:
        k = super().scalar_stiffness().copy()
        k[self._pidx] = 0.0            # their bending is in the nonlinear part
        return k

    def basis_stiffness(self) -> np.ndarray:
        """The seed's ``K_kappa`` on every element, for reduced bases."""
        return super().scalar_stiffness().copy()

    def nonlinear_energy(self, X: np.ndarray) -> np.ndarray:
        U = super().nonlinear_energy(X)
        if self._proj is not None:
            U[self._pidx] += self._proj.energy(np.asarray(X, dtype=float)[self._pidx])
        return U

    def nonlinear_force(self, X: np.ndarray) -> np.ndarray:
        Q = super().nonlinear_force(X)
        if self._proj is not None:
            Q[self._pidx] += self._proj.force(np.asarray(X, dtype=float)[self._pidx])
        return Q

    def _projected_blocks(self, X):
        Qp, Kp = self._proj.force_and_tangent(np.asarray(X, dtype=float)[self._pidx])
        return Qp, Kp.transpose(0, 1, 3, 2, 4)           # (n, 16, 16, 3, 3) blocks

    def nonlinear_force_and_tangent_blocks(self, X: np.ndarray):
        Q, K = super().nonlinear_force_and_tangent_blocks(X)
        if self._proj is not None:
            Qp, Kp = self._projected_blocks(X)
            Q[self._pidx] += Qp
            K[self._pidx] += Kp
        return Q, K

    def nonlinear_force_and_tangent_native(self, X: np.ndarray):
        Q, Kn = super().nonlinear_force_and_tangent_native(X)
        if self._proj is not None:
            Qp, Kp = self._projected_blocks(X)
            Q[self._pidx] += Qp
            Kn[self._native_slots()] += Kp.ravel()
        return Q, Kn

    def _native_slots(self) -> np.ndarray:
        """Indices in the native tangent of the projected elements' block entries (cached)."""
        if getattr(self, "_slots", None) is None:
            order = self.native_order()
            inv = np.empty(order.size, dtype=np.int64)
            inv[order] = np.arange(order.size)
            blk = (self._pidx[:, None] * 2304 + np.arange(2304)[None, :]).ravel()
            self._slots = inv[blk]
        return self._slots
