"""Rotation-invariant bending energy for curved (and folded) references.

The seed's bending energy is a constant quadratic form of ``q - q0`` built from the changes
of the gradient derivatives, e.g. ``|r0'' - r0''_ref|^2`` for a beam or
``|r_xx - r_xx,ref|^2`` for a plate.  On a straight beam or a flat plate whose reference is
affine per element this is exactly zero for every rigid motion.  On a curved reference it is
not: a rigid rotation ``R`` changes ``r0''_ref`` into ``R r0''_ref`` and the difference stores
energy (the unloaded 45-degree Bathe-Bolourchi arc turned by 45 degrees stored 1054 units).

Here the same energy is written with the *components* of the gradient derivatives on the
current gradients, minus their reference values:

.. math::

    s_{jk} = g_j \\cdot g_k' - (g_j \\cdot g_k')_{ref}

(for the plate the third direction is ``det(r_x, r_y, ·)``, the component along
``r_x × r_y``).  Dot and triple products of gradients are unchanged by a rigid motion, so the
energy ``U = 1/2 ∫ s^T D s`` is exactly zero for every rigid motion of every reference.  For
an orthonormal reference frame ``sum_j (g_j · v)^2 = |v|^2``, so at a straight or flat
reference its Hessian equals the seed's constant matrix (tested): nothing changes in the
small-strain limit, only the rigid-rotation error of curved references goes away.

:class:`GradientProductEnergy` is the generic batched kernel: strains that are sums of
``coef * (G_j · G_k)`` and ``coef * det(G_j, G_k, G_l)`` of gradient columns
``G_c = sum_a B[c, a] X_a`` at the integration points, an energy ``1/2 sum_p W_p s^T D s``,
its exact gradient and exact Hessian (material part ``A^T W D A`` plus the geometric part of
the second derivatives of the products).  :func:`beam_projected_bending` and
:func:`plate_projected_bending` build it for the 24-DOF beam and the bicubic plate.
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "STRAIGHT_TOL",
    "GradientProductEnergy",
    "beam_projected_bending",
    "plate_projected_bending",
]

#: default tolerance of the per-element straight/flat decision: an element keeps the constant
#: bending matrix when its reference gradient derivatives, times the element size, are below
#: this (radians of frame rotation across the element, for unit gradients)
STRAIGHT_TOL = 1e-8


def _skew(v: np.ndarray) -> np.ndarray:
    S = np.zeros(v.shape + (3,))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


class GradientProductEnergy:
    """``U = 1/2 sum_p W_p s_p^T D s_p`` with strains from dot and triple products.

    Parameters
    ----------
    B : ndarray, shape (nel, npts, ncol, nshape)
        Gradient columns ``G[e, p, c] = sum_a B[e, p, c, a] X[e, a]``.
    W : ndarray, shape (nel, npts)
        Integration weights (including the element measure).
    D : ndarray, shape (nstrain, nstrain)
        Symmetric stiffness of the strains.
    dots : list of (strain, j, k, coef)
        ``s[strain] += coef * G_j · G_k``.
    triples : list of (strain, j, k, l, coef)
        ``s[strain] += coef * det(G_j, G_k, G_l)``.
    X0 : ndarray, shape (nel, nshape, 3)
        Reference: its strains are subtracted, so the reference is stress free.
    """

    def __init__(self, B, W, D, dots, triples, X0):
        self.B = np.ascontiguousarray(B, dtype=float)
        self.W = np.asarray(W, dtype=float)
        self.D = np.asarray(D, dtype=float)
        self.ns = self.D.shape[0]
        self.nel, self.np_, self.nc, self.nsh = self.B.shape
        self.dots = [(int(s), int(j), int(k), float(c)) for s, j, k, c in dots]
        self.triples = [(int(s), int(j), int(k), int(ll), float(c)) for s, j, k, ll, c in triples]
        off = self.D - np.diag(np.diag(self.D))
        self._Ddiag = np.diag(self.D).copy() if not np.any(off) else None
        self.ref = np.zeros((self.nel, self.np_, self.ns))
        self.ref = self.strains(X0)[1]
        # uniform meshes: every element has the same table (outer products cached per pair)
        self._shared = self.nel > 0 and bool(np.all(self.B == self.B[:1]))
        self._outers: dict[tuple[int, int], np.ndarray] = {}

    def _outer(self, a: int, b: int) -> np.ndarray:
        """``B_a B_b^T`` per point of the shared table, shape (np, nshape * nshape)."""
        if (a, b) not in self._outers:
            B = self.B[0]
            self._outers[(a, b)] = (B[:, a, :, None] * B[:, b, None, :]).reshape(self.np_, -1)
        return self._outers[(a, b)]

    def strains(self, X):
        G = self.B @ X[:, None]                                   # (nel, np, nc, 3)
        s = np.zeros(G.shape[:2] + (self.ns,))
        for st, j, k, c in self.dots:
            s[..., st] += c * np.einsum("epi,epi->ep", G[:, :, j], G[:, :, k])
        for st, j, k, ll, c in self.triples:
            s[..., st] += c * np.einsum("epi,epi->ep", G[:, :, j],
                                        np.cross(G[:, :, k], G[:, :, ll]))
        return G, s - self.ref

    def _dstrain(self, G):
        """``ds/dG``, shape (nel, np, ns, nc, 3)."""
        dS = np.zeros(G.shape[:2] + (self.ns, self.nc, 3))
        for st, j, k, c in self.dots:
            dS[:, :, st, j] += c * G[:, :, k]
            dS[:, :, st, k] += c * G[:, :, j]
        for st, j, k, ll, c in self.triples:
            Gj, Gk, Gl = G[:, :, j], G[:, :, k], G[:, :, ll]
            dS[:, :, st, j] += c * np.cross(Gk, Gl)
            dS[:, :, st, k] += c * np.cross(Gl, Gj)
            dS[:, :, st, ll] += c * np.cross(Gj, Gk)
        return dS

    def energy(self, X):
        _, s = self.strains(X)
        return 0.5 * np.einsum("ep,eps,eps->e", self.W, s, s @ self.D)

    def _stress(self, s):
        Ds = s * self._Ddiag if self._Ddiag is not None else s @ self.D
        return Ds * self.W[..., None]                             # (nel, np, ns)

    def force(self, X):
        """``dU/dX``, shape (nel, nshape, 3)."""
        G, s = self.strains(X)
        sig = self._stress(s)
        dG = np.zeros_like(G)                                     # dU/dG per point
        for st, j, k, c in self.dots:
            w = (c * sig[..., st])[..., None]
            dG[:, :, j] += w * G[:, :, k]
            dG[:, :, k] += w * G[:, :, j]
        for st, j, k, ll, c in self.triples:
            w = (c * sig[..., st])[..., None]
            Gj, Gk, Gl = G[:, :, j], G[:, :, k], G[:, :, ll]
            dG[:, :, j] += w * np.cross(Gk, Gl)
            dG[:, :, k] += w * np.cross(Gl, Gj)
            dG[:, :, ll] += w * np.cross(Gj, Gk)
        return np.swapaxes(self.B.reshape(self.nel, -1, self.nsh), 1, 2) @ \
            dG.reshape(self.nel, -1, 3)

    def force_and_tangent(self, X):
        """Force (nel, nshape, 3) and Hessian (nel, nshape, 3, nshape, 3)."""
        G, s = self.strains(X)
        sig = self._stress(s)
        dS = self._dstrain(G)                                     # (nel, np, ns, nc, 3)
        nel, nd = self.nel, self.nsh * 3
        A = np.matmul(np.swapaxes(self.B, -1, -2)[:, :, None], dS)   # ds/dX (nel,np,ns,nsh,3)
        Af = A.reshape(nel, self.np_ * self.ns, nd)
        Q = (sig.reshape(nel, 1, -1) @ Af).reshape(nel, self.nsh, 3)
        Wf = self.W[..., None]
        if self._Ddiag is not None:
            DA = Af * (Wf * self._Ddiag).reshape(nel, -1, 1)
        else:
            # one GEMM over all points (a broadcast matmul of 9 x 9 blocks is far slower)
            A2 = np.moveaxis(A.reshape(nel, self.np_, self.ns, nd), 2, 0).reshape(self.ns, -1)
            DA = np.moveaxis((self.D @ A2).reshape(self.ns, nel, self.np_, nd), 0, 2)
            DA = (DA * Wf[..., None]).reshape(nel, -1, nd)
        K = (np.swapaxes(Af, 1, 2) @ DA).reshape(nel, self.nsh, 3, self.nsh, 3)
        # geometric part: sum_s sig_s d2 s / dG dG mapped by B on both sides; the dot
        # products give a scalar matrix (x I_3), the triple products 3 x 3 blocks
        Hs = np.zeros((nel, self.np_, self.nc, self.nc))
        for st, j, k, c in self.dots:
            w = c * sig[..., st]
            Hs[:, :, j, k] += w
            Hs[:, :, k, j] += w
        Bf = self.B.reshape(nel, -1, self.nsh)
        BH = (Hs @ self.B).reshape(nel, -1, self.nsh)
        ks = np.swapaxes(Bf, 1, 2) @ BH                           # (nel, nsh, nsh)
        K += ks[:, :, None, :, None] * np.eye(3)[None, None, :, None, :]
        if self.triples:
            # d2 det(G_j, G_k, G_l) / dG_a dG_b = -[G_o]x for (a, b, o) cyclic.  Sum the
            # 3 x 3 weights per column pair (a, b) first, then one GEMM per pair of the
            # point-wise outer products B_a B_b^T with the 9 entries; symmetrise once.
            S = {}
            for st, j, k, ll, c in self.triples:
                w = (c * sig[..., st])[..., None, None]
                for a_, b_, o_ in ((j, k, ll), (k, ll, j), (ll, j, k)):
                    S[(a_, b_)] = S.get((a_, b_), 0.0) - w * _skew(G[:, :, o_])
            if self._shared:            # one table for all elements: one GEMM per pair
                Kt = np.zeros((self.nsh * self.nsh, nel * 9))
                for (a_, b_), Sab in S.items():
                    Kt += self._outer(a_, b_).T @ np.moveaxis(Sab, 1, 0).reshape(self.np_, -1)
                Kt = np.moveaxis(Kt.reshape(self.nsh, self.nsh, nel, 3, 3), 2, 0)
            else:
                Kt = np.zeros((nel, self.nsh * self.nsh, 9))
                for (a_, b_), Sab in S.items():
                    O = (self.B[:, :, a_, :, None] * self.B[:, :, b_, None, :]).reshape(
                        nel, self.np_, -1)
                    Kt += np.swapaxes(O, 1, 2) @ Sab.reshape(nel, self.np_, 9)
                Kt = Kt.reshape(nel, self.nsh, self.nsh, 3, 3)
            Kt = Kt + Kt.transpose(0, 2, 1, 4, 3)
            K += Kt.transpose(0, 1, 3, 2, 4)
        return Q, K


# ---------------------------------------------------------------------- beam and plate builders
def beam_projected_bending(B6: np.ndarray, W: np.ndarray, weights, X0: np.ndarray):
    """The beam's ``a |r0''|^2 + b |d1'|^2 + c |d2'|^2`` on the current frame.

    ``B6`` maps to the columns ``(r0', d1, d2, r0'', d1', d2')``; the nine strains are
    ``g_j · h_k - ref`` for ``g = (r0', d1, d2)``, ``h = (r0'', d1', d2')``, weighted by
    ``(a, b, c)[k]``.
    """
    a, b, c = weights
    dots, diag = [], []
    for k, wk in enumerate((a, b, c)):
        for j in range(3):
            dots.append((len(diag), j, 3 + k, 1.0))
            diag.append(wk)
    return GradientProductEnergy(B6, W, np.diag(diag), dots, [], X0)


def plate_projected_bending(B5: np.ndarray, W: np.ndarray, Dplate: float, nu: float,
                            X0: np.ndarray):
    """The plate's Kirchhoff form on the current frame.

    ``B5`` maps to ``(r_x, r_y, r_xx, r_yy, r_xy)``.  For each ``r_ab`` the three components
    ``p_ab = (r_x · r_ab, r_y · r_ab, det(r_x, r_y, r_ab))`` minus their reference values;
    ``U = D/2 ∫ (|Δp_xx|^2 + |Δp_yy|^2 + 2 nu Δp_xx·Δp_yy + 2 (1 - nu) |Δp_xy|^2)``.
    """
    dots, triples = [], []
    for m, col in enumerate((2, 3, 4)):              # r_xx, r_yy, r_xy
        dots.append((3 * m + 0, 0, col, 1.0))
        dots.append((3 * m + 1, 1, col, 1.0))
        triples.append((3 * m + 2, 0, 1, col, 1.0))
    Dm = Dplate * np.array([[1.0, nu, 0.0], [nu, 1.0, 0.0], [0.0, 0.0, 2.0 * (1.0 - nu)]])
    return GradientProductEnergy(B5, W, np.kron(Dm, np.eye(3)), dots, triples, X0)
