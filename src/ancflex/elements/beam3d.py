"""The 24-DOF fully parameterised spatial ANCF beam (Shabana / Dmitrochenko-Yakoub type).

Each of the two nodes carries ``r, r_x, r_y, r_z`` (12 coordinates).  With ``x in [0, L]``
along the axis and ``(y, z)`` centroidal principal coordinates of the cross-section,

.. math::

    r(x, y, z) = r_0(x) + y\\, d_1(x) + z\\, d_2(x),

``r_0`` the cubic Hermite interpolation of the nodal ``r, r_x`` and ``d_1``, ``d_2`` the
linear interpolations of the nodal ``r_y``, ``r_z``; every component uses the same eight
scalar functions ``[H0, H1, y N0, z N0, H2, H3, y N1, z N1]`` (``S = N ⊗ I_3``).

Energy split (derivation in ``docs/beam3d.md``), ``formulation="split"`` (default):

* **constant part** (bending and torsion) from the derivatives of the gradients along the
  axis, ``U_c = 1/2 ∫ (a |Δr_0''|^2 + b |Δd_1'|^2 + c |Δd_2'|^2) dx`` (``Δ`` = minus the
  reference) with ``a + c = E Iy``, ``a + b = E Iz``, ``b + c = G J``.  Its stiffness is
  ``k ⊗ I_3``.  When the three stiffnesses violate the triangle inequality (narrow strips:
  ``E Iy > E Iz + G J``) the weight that would go negative is set to zero, the two soft
  targets stay exact in ``k`` and the *excess* of the stiff one goes to the nonlinear part as
  ``1/2 ∫ Δ (kappa - kappa_0)^2 dx`` with a rigid-invariant curvature (e.g.
  ``kappa_1 = (d_2'·r_0' - r_0''·d_2)/2``).
* **nonlinear part**: the Green-Lagrange strains of the first gradients on the axis,
  ``F = [r_0', d_1, d_2]``, ``E = (F^T F - F_0^T F_0)/2`` (axial ``E_xx``, shear
  ``γ_xy = 2E_xy``, ``γ_xz``, cross-section ``E_yy``, ``E_zz``, ``γ_yz``), times the area.

Curved references (``bending="auto"``, default): an element whose reference frame turns
along it carries the constant-part energy in the nonlinear part instead, written with the
components of ``r_0'', d_1', d_2'`` on the current ``(r_0', d_1, d_2)`` minus their
reference values (``projected_curvature.py``): exact under rigid motion on any reference, and
equal to ``k ⊗ I_3`` to second order on a straight one.  Straight elements keep ``k``.

Locking remedies (both on by default, both switchable so that their effect can be measured):

* ``poisson="decoupled"``: the normal strains are not coupled by Poisson's ratio
  (``nu = 0`` in the normal block, ``G`` keeps the real ``nu``); ``"coupled"`` uses the
  full 3D Hooke law.
* ``shear_interpolation="linear"``: the axial gradient in the shear strains is the linear
  interpolation of the nodal ``r_x`` (same order as ``d_1, d_2``) instead of the Hermite
  ``r_0'``; ``"hermite"`` uses ``r_0'`` (shear locks in bending under a varying moment).
* ``section_strain="nodal"``: the cross-section strains ``E_yy, E_zz, γ_yz`` are the linear
  interpolation of their nodal values (``(|r_y^a|^2 - 1)/2`` etc. at node ``a``) instead of
  the strains of the interpolated directors (``"interpolated"``).  Under a large rotation
  per element the linearly interpolated director shortens between the nodes (by
  ``cos(Δθ/2)``), which the interpolated strain penalises with the axial stiffness ``E A``:
  a cross-section locking that keeps a 16-element beam from rolling up under ``2π EI/L``.

``formulation="continuum"`` is the classical comparison: all elastic energy is the
Green-Lagrange energy of ``r(x, y, z)`` integrated over the section (``k = 0``); it shows
Poisson locking in bending (coupled Hooke) and is not meant for Craig-Bampton reduction.

Quadrature: ``E_xx`` is quartic in ``x`` and its square of degree 8: the default 5-point
Gauss rule is exact for every nonlinear term.  Section rules (continuum only): 3 x 3
Gauss for a rectangle, 3 radial x 6 angular points for a circle; both exact for the degree-4
integrands.
"""
from __future__ import annotations

import numpy as np

from ..errors import DimensionError, InputError
from ..materials import Material
from ._hermite import gauss_legendre, hermite
from .base import ElementFamily
from .cable import (
    DEFAULT_QUADRATURE,
    Section,
    _check_lengths,
    _check_material,
    _check_quadrature,
    _check_X0,
    _straight_line,
)
from .projected_curvature import STRAIGHT_TOL, beam_projected_bending

__all__ = ["Beam3D", "Section", "bending_torsion_weights"]

_CONSTANT_QUADRATURE = 4
_HERM = [0, 1, 4, 5]   # shape indices of r0, r0_x, r1, r1_x
_RY = [2, 6]           # r_y at node 0, 1
_RZ = [3, 7]           # r_z at node 0, 1
_RX = [1, 5]           # r_x at node 0, 1 (for the linear shear interpolation)

# Gradient columns evaluated at each integration point.
_C_AX, _C_Y, _C_Z, _C_SH, _C_XX, _C_YX, _C_ZX = range(7)
# Nodal directors weighted by sqrt(N_a) (section_strain="nodal"): |C_Y0|^2 + |C_Y1|^2 is the
# linear interpolation N0 |r_y^0|^2 + N1 |r_y^1|^2 of the nodal values.
_C_Y0, _C_Y1, _C_Z0, _C_Z1 = range(7, 11)


def bending_torsion_weights(EIy: float, EIz: float, GJ: float):
    """Weights ``(a, b, c)`` of ``|r_0''|^2, |d_1'|^2, |d_2'|^2`` and the excess stiffness.

    Solves ``a + c = EIy``, ``a + b = EIz``, ``b + c = GJ``.  If one weight is negative (the
    three violate the triangle inequality) it is set to 0, the two equations containing it
    are kept, and the excess of the third is returned as ``excess = (d1, d2, d3)``: the
    stiffness on ``(kappa_1, kappa_2, tau)`` that the nonlinear part must add.
    """
    a = 0.5 * (EIy + EIz - GJ)
    b = 0.5 * (EIz + GJ - EIy)
    c = 0.5 * (EIy + GJ - EIz)
    excess = [0.0, 0.0, 0.0]
    if b < 0.0:            # EIy > EIz + GJ
        a, b, c = EIz, 0.0, GJ
        excess[0] = EIy - EIz - GJ
    elif c < 0.0:          # EIz > EIy + GJ
        a, b, c = EIy, GJ, 0.0
        excess[1] = EIz - EIy - GJ
    elif a < 0.0:          # GJ > EIy + EIz (only for nu < -1/2)
        a, b, c = 0.0, EIz, EIy
        excess[2] = GJ - EIy - EIz
    return (a, b, c), tuple(excess)


def _section_rule(section: Section):
    """Points ``(y, z)`` and weights (summing to the area) on the cross-section."""
    if section.shape == "rectangle":
        b, h = section.dims
        x, w = gauss_legendre(3)
        y, z = np.meshgrid((x - 0.5) * b, (x - 0.5) * h, indexing="ij")
        return y.ravel(), z.ravel(), (np.outer(w, w) * b * h).ravel()
    if section.shape == "circle":
        R = 0.5 * section.dims[0]
        s, ws = gauss_legendre(3)
        th = 2 * np.pi * np.arange(6) / 6
        rr, tt = np.meshgrid(s * R, th, indexing="ij")
        W = np.outer(ws * s * R * R, np.full(6, 2 * np.pi / 6))
        return (rr * np.cos(tt)).ravel(), (rr * np.sin(tt)).ravel(), W.ravel()
    raise InputError("formulation='continuum' needs a rectangle or circle section "
                     "(Section.rectangle / Section.circle)")


class Beam3D(ElementFamily):
    """Fully parameterised 24-DOF spatial ANCF beams, batched.

    ``Beam3D(X0, L, material, section, *, quadrature=5, formulation="split",
    poisson="decoupled", shear_interpolation="linear", section_strain="nodal")``

    .. math::

        (m \\otimes I_3) \\ddot q + (k \\otimes I_3)(q - q_0) + Q_{nl}(q) = Q_{ext}

    Parameters
    ----------
    X0 : array_like, shape (nel, 8, 3)
        Reference coordinates ``[r, r_x, r_y, r_z]`` of node 0 then node 1 (stress free).
        ``r_y``, ``r_z`` are the cross-section directions of the section's y and z axes.
    L : float, array_like (nel,), or None
        Element lengths (parameter range of ``x``); ``None`` takes the chord length.
    material : Material
        ``E``, ``nu`` (hence ``G``) and ``rho``.
    section : Section
        ``Section.rectangle(b, h)`` (``b`` along y, ``h`` along z) or ``Section.circle(d)``.
    quadrature : int
        Gauss points along the axis for the nonlinear part; default 5 (exact).
    formulation : {"split", "continuum"}
    poisson : {"decoupled", "coupled"}
    shear_interpolation : {"linear", "hermite"}, optional
        Default ``"linear"`` for the split formulation; the continuum formulation needs
        ``"hermite"`` (with ``"linear"`` its transverse nodal positions carry no energy).
    section_strain : {"nodal", "interpolated"}
        Cross-section strains from the nodal directors, linearly interpolated (default), or
        from the interpolated directors (locks under large rotation per element).
    bending : {"auto", "constant", "invariant"}
        Where the bending/torsion energy of each element lives (docs/beam3d.md, section 2b).
        ``"auto"`` (default): straight elements keep the seed's constant ``k``; elements whose
        reference frame turns along them (curved or pre-twisted) get the same energy written
        on the current frame (projections ``g_j · g_k'`` minus their reference values) in the
        nonlinear part, exactly invariant under rigid motion.  ``"constant"``: the seed's
        ``k`` everywhere (first-order invariant on curved references); ``"invariant"``: the
        projected energy everywhere.
    straight_tol : float
        An element is straight when ``L max(|r0''|, |d1'|, |d2'|) <= straight_tol`` in the
        reference (default 1e-8).
    """

    dim = 3
    nnodes = 2
    dofnames = ("r", "r_x", "r_y", "r_z")

    def __init__(self, X0, L, material: Material, section: Section, *,
                 quadrature: int = DEFAULT_QUADRATURE, formulation: str = "split",
                 poisson: str = "decoupled", shear_interpolation: str | None = None,
                 section_strain: str = "nodal", bending: str = "auto",
                 straight_tol: float = STRAIGHT_TOL):
        self.material = _check_material(material)
        if not isinstance(section, Section):
            raise InputError(f"section must be an ancflex.elements.cable.Section, got "
                             f"{type(section).__name__}")
        self.section = section
        self.X0 = _check_X0(X0, 8, (3,))
        self.nel = self.X0.shape[0]
        self.L = _check_lengths(L, self.X0, (0, 4))
        self.quadrature = _check_quadrature(quadrature)
        if shear_interpolation is None:
            shear_interpolation = "linear" if formulation == "split" else "hermite"
        for name, val, allowed in (("formulation", formulation, ("split", "continuum")),
                                   ("poisson", poisson, ("decoupled", "coupled")),
                                   ("shear_interpolation", shear_interpolation,
                                    ("linear", "hermite")),
                                   ("section_strain", section_strain, ("nodal", "interpolated")),
                                   ("bending", bending, ("auto", "constant", "invariant"))):
            if val not in allowed:
                raise InputError(f"{name} must be one of {allowed}, got {val!r}")
        self.formulation, self.poisson = formulation, poisson
        self.shear_interpolation = shear_interpolation
        self.section_strain = section_strain

        E, G, nu = self.material.E, self.material.G, self.material.nu
        self.shear_factor = section.shear_factor(nu)
        if formulation == "split":
            (self.a, self.b, self.c), self.excess = bending_torsion_weights(
                E * section.Iy, E * section.Iz, G * section.J)
        else:
            (self.a, self.b, self.c), self.excess = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        if self.shear_interpolation == "linear" and self.a == 0.0:
            # the linear shear gradient does not see the nodal positions; without the
            # r_0'' term of the constant part the transverse positions would be free
            raise InputError("shear_interpolation='linear' needs the r_0'' bending term: it "
                             "is absent for formulation='continuum' (or when G J > E (Iy + "
                             "Iz)); use shear_interpolation='hermite'")
        self._build_nonlinear()
        self.bending = bending
        self.straight_tol = float(straight_tol)
        if not (np.isfinite(self.straight_tol) and self.straight_tol >= 0.0):
            raise InputError(f"straight_tol must be a non-negative number, got {straight_tol!r}")
        self._build_projected_bending()
        self._m = None
        self._k = None

    # ---- convenience constructors ----------------------------------------------------
    @classmethod
    def from_block(cls, X0, size, material: Material, *, section: Section, **kw) -> Beam3D:
        """Build from a mesh block (``ancflex.model.Model.add_mesh``)."""
        return cls(X0, size, material, section, **kw)

    @classmethod
    def straight(cls, start, end, nel: int, material: Material, section: Section, *,
                 y_axis=None, **kw) -> Beam3D:
        """``nel`` equal elements on ``start -> end``; the section's y axis is ``y_axis``
        projected normal to the line (default: global y, or global z for lines along y)."""
        def frame(t):
            hint = np.asarray(y_axis if y_axis is not None else
                              ([0.0, 1.0, 0.0] if abs(t[1]) < 0.9 else [0.0, 0.0, 1.0]),
                              dtype=float)
            n1 = hint - (hint @ t) * t
            nn = np.linalg.norm(n1)
            if nn < 1e-12 * max(np.linalg.norm(hint), 1e-300):
                raise InputError("y_axis must not be parallel to the beam axis")
            n1 = n1 / nn
            return [n1, np.cross(t, n1)]
        if np.shape(start) != (3,) or np.shape(end) != (3,):
            raise DimensionError(f"Beam3D.straight needs 3D start and end points, got shapes "
                                 f"{np.shape(start)} and {np.shape(end)}")
        X0, L = _straight_line(start, end, nel, frame)
        return cls(X0, L, material, section, **kw)

    # ---- nonlinear tables -----------------------------------------------------------
    def _strain_table(self):
        """Strain definitions ``E_s = sum P_s[j, k] G_j . G_k - ref`` and the stiffness D."""
        E, G, nu = self.material.E, self.material.G, self.material.nu
        ks = self.shear_factor
        sh = _C_SH if self.shear_interpolation == "linear" else _C_AX
        # Voigt order: xx, yy, zz, yz, xz, xy (engineering shear)
        if self.section_strain == "nodal":
            section = [[(0.5, _C_Y0, _C_Y0), (0.5, _C_Y1, _C_Y1)],
                       [(0.5, _C_Z0, _C_Z0), (0.5, _C_Z1, _C_Z1)],
                       [(1.0, _C_Y0, _C_Z0), (1.0, _C_Y1, _C_Z1)]]
        else:
            section = [[(0.5, _C_Y, _C_Y)], [(0.5, _C_Z, _C_Z)], [(1.0, _C_Y, _C_Z)]]
        terms = [[(0.5, _C_AX, _C_AX)], *section, [(1.0, sh, _C_Z)], [(1.0, sh, _C_Y)]]
        if self.poisson == "decoupled":
            Dn = E * np.eye(3)
        else:
            lam = E * nu / ((1 + nu) * (1 - 2 * nu))
            Dn = lam * np.ones((3, 3)) + 2 * G * np.eye(3)
        D = np.zeros((6, 6))
        D[:3, :3] = Dn
        D[3:, 3:] = np.diag([G, ks * G, ks * G])
        if self.formulation == "split":
            D *= self.section.A
            extra = [[(0.5, _C_ZX, _C_AX), (-0.5, _C_XX, _C_Z)],     # kappa_1 (about y)
                     [(0.5, _C_XX, _C_Y), (-0.5, _C_YX, _C_AX)],     # kappa_2 (about z)
                     [(0.5, _C_YX, _C_Z), (-0.5, _C_ZX, _C_Y)]]      # tau
            keep = [i for i in range(3) if self.excess[i] > 0.0]
            terms += [extra[i] for i in keep]
            Dx = np.zeros((6 + len(keep),) * 2)
            Dx[:6, :6] = D
            for j, i in enumerate(keep):
                Dx[6 + j, 6 + j] = self.excess[i]
            D = Dx
        used = sorted({j for t in terms for _, j, k in t} | {k for t in terms for _, j, k in t})
        col = {c: n for n, c in enumerate(used)}
        P = np.zeros((len(terms), len(used), len(used)))
        flat = []                      # (strain, j, k, coef) per term, for the gradients
        for s, t in enumerate(terms):
            for coef, j, k in t:
                P[s, col[j], col[k]] += 0.5 * coef
                P[s, col[k], col[j]] += 0.5 * coef
                flat.append((s, col[j], col[k], coef))
        return used, P, D, flat

    def _build_nonlinear(self):
        used, P, D, flat = self._strain_table()
        ts, self._tj, self._tk, tc = (np.array(v) for v in zip(*flat))
        self._tj, self._tk = self._tj.astype(int), self._tk.astype(int)
        # grad_s = sum_t M[s, t] (B_j G_k^T + B_k G_j^T): strain-from-term matrix
        self._M = np.zeros((P.shape[0], len(flat)))
        self._M[ts.astype(int), np.arange(len(flat))] = tc
        self._Ddiag = np.diag(D).copy() if np.count_nonzero(D - np.diag(np.diag(D))) == 0 \
            else None
        xi, w = gauss_legendre(self.quadrature)
        ng = xi.size
        H, Hx, Hxx = hermite(xi, self.L)                      # (nel, ng, 4)
        N = np.stack([1 - xi, xi], axis=-1)                    # (ng, 2)
        Nx = np.stack([-1.0 / self.L, 1.0 / self.L], axis=-1)  # (nel, 2)
        if self.formulation == "split":
            ys, zs, ws = np.zeros(1), np.zeros(1), np.ones(1)
        else:
            ys, zs, ws = _section_rule(self.section)
        nsec = ys.size
        nel = self.nel
        B = np.zeros((nel, ng, nsec, 11, 8))
        B[..., _C_AX, _HERM] = Hx[:, :, None, :]
        B[..., _C_AX, _RY] = ys[None, None, :, None] * Nx[:, None, None, :]
        B[..., _C_AX, _RZ] = zs[None, None, :, None] * Nx[:, None, None, :]
        B[..., _C_Y, _RY] = N[None, :, None, :]
        B[..., _C_Z, _RZ] = N[None, :, None, :]
        sN = np.sqrt(N)                                        # Gauss points are interior
        B[..., _C_Y0, _RY[0]] = sN[None, :, None, 0]
        B[..., _C_Y1, _RY[1]] = sN[None, :, None, 1]
        B[..., _C_Z0, _RZ[0]] = sN[None, :, None, 0]
        B[..., _C_Z1, _RZ[1]] = sN[None, :, None, 1]
        B[..., _C_SH, _RX] = N[None, :, None, :]
        B[..., _C_SH, _RY] = B[..., _C_AX, _RY]
        B[..., _C_SH, _RZ] = B[..., _C_AX, _RZ]
        B[..., _C_XX, _HERM] = Hxx[:, :, None, :]
        B[..., _C_YX, _RY] = Nx[:, None, None, :]
        B[..., _C_ZX, _RZ] = Nx[:, None, None, :]
        self._B = np.ascontiguousarray(B[..., used, :].reshape(nel, ng * nsec, len(used), 8))
        self._W = (self.L[:, None, None] * w[None, :, None] * ws[None, None, :]).reshape(nel, -1)
        self._P = P
        self._Pf = P.reshape(P.shape[0], -1)
        self._D = D
        self._ref = np.zeros(1)
        self._ref = self._strains(self.X0)[1]

    def _bending_columns(self):
        """``B`` of the columns ``(r0', d1, d2, r0'', d1', d2')`` at the axial Gauss points."""
        xi, w = gauss_legendre(self.quadrature)
        _, Hx, Hxx = hermite(xi, self.L)
        N = np.stack([1 - xi, xi], axis=-1)
        Nx = np.stack([-1.0 / self.L, 1.0 / self.L], axis=-1)
        B = np.zeros((self.nel, xi.size, 6, 8))
        B[:, :, 0, _HERM] = Hx
        B[:, :, 1, _RY] = N
        B[:, :, 2, _RZ] = N
        B[:, :, 3, _HERM] = Hxx
        B[:, :, 4, _RY] = Nx[:, None, :]
        B[:, :, 5, _RZ] = Nx[:, None, :]
        return B, self.L[:, None] * w[None, :]

    def _build_projected_bending(self):
        """Per-element choice of the bending energy (docs/beam3d.md, section 2b).

        An element is *straight* when its reference frame does not turn along it:
        ``L max(|r0''|, |d1'|, |d2'|) <= straight_tol`` at every Gauss point (reference
        gradients of unit length).  Straight elements keep the seed's constant ``k``; the
        others (``bending="auto"``), or all (``"invariant"``), get the same energy on the
        current frame, in the nonlinear part."""
        B, W = self._bending_columns()
        Gd = B[:, :, 3:] @ self.X0[:, None]                       # (nel, ng, 3, 3)
        turn = np.linalg.norm(Gd, axis=-1).max(axis=(1, 2)) * self.L
        #: per element: True when the reference frame turns along it (curved or twisted)
        self.curved = turn > self.straight_tol
        if self.formulation == "continuum" or self.bending == "constant":
            sel = np.zeros(self.nel, dtype=bool)
        elif self.bending == "invariant":
            sel = np.ones(self.nel, dtype=bool)
        else:
            sel = self.curved
        #: elements whose bending is in the nonlinear part (zero rows in ``k``)
        self.projected = sel
        self._pidx = np.flatnonzero(sel)
        self._proj = None
        if self._pidx.size:
            self._proj = beam_projected_bending(B[self._pidx], W[self._pidx],
                                                (self.a, self.b, self.c), self.X0[self._pidx])

    def _strains(self, X):
        G = self._B @ X[:, None]                                      # (nel, np, nc, 3)
        C = G @ np.swapaxes(G, -1, -2)                                # (nel, np, nc, nc)
        Es = C.reshape(*C.shape[:2], -1) @ self._Pf.T - self._ref     # (nel, np, ns)
        return G, Es

    def _check_X(self, X) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        if X.shape != self.X0.shape:
            raise DimensionError(f"X must have shape {self.X0.shape}, got {X.shape}")
        return X

    def strains(self, X) -> np.ndarray:
        """Strains at the integration points, shape (nel, npts, ns); Voigt order ``xx, yy,
        zz, yz, xz, xy`` (engineering shear) then any excess curvature terms."""
        return self._strains(self._check_X(X))[1]

    def nonlinear_energy(self, X) -> np.ndarray:
        X = self._check_X(X)
        _, Es = self._strains(X)
        U = 0.5 * np.einsum("ep,eps,eps->e", self._W, Es, Es @ self._D)
        if self._proj is not None:
            U[self._pidx] += self._proj.energy(X[self._pidx])
        return U

    def _stress_terms(self, X):
        G, Es = self._strains(X)
        S = (Es @ self._D) * self._W[..., None]                       # (nel, np, ns)
        nc = G.shape[2]
        Pb = (S @ self._Pf).reshape(*S.shape[:2], nc, nc)             # sum_s S_s P_s
        return G, Es, S, Pb

    def nonlinear_force(self, X) -> np.ndarray:
        X = self._check_X(X)
        G, _, _, Pb = self._stress_terms(X)
        nel = self.nel
        T = (Pb @ G).reshape(nel, -1, 3)
        Bf = self._B.reshape(nel, -1, 8)
        Q = 2.0 * np.swapaxes(Bf, 1, 2) @ T
        if self._proj is not None:
            Q[self._pidx] += self._proj.force(X[self._pidx])
        return Q

    def nonlinear_force_and_tangent(self, X) -> tuple[np.ndarray, np.ndarray]:
        X = self._check_X(X)
        G, _, _, Pb = self._stress_terms(X)
        nel = self.nel
        B = self._B
        Bf = B.reshape(nel, -1, 8)
        BfT = np.swapaxes(Bf, 1, 2)
        Q = 2.0 * BfT @ (Pb @ G).reshape(nel, -1, 3)
        # geometric part: 2 sum_p B^T Pbar B (x) I_3
        Kg = 2.0 * BfT @ (Pb @ B).reshape(nel, -1, 8)
        # material part: sum_p grad_s^T (W D)_st grad_t, grad_s = 2 B^T P_s G
        Bj, Bk = B[:, :, self._tj, :, None], B[:, :, self._tk, :, None]
        Gj, Gk = G[:, :, self._tj, None, :], G[:, :, self._tk, None, :]
        O = (Bj * Gk + Bk * Gj).reshape(nel, B.shape[1], -1, 24)     # per term
        grad = O if np.array_equal(self._M, np.eye(self._M.shape[0])) else self._M @ O
        if self._Ddiag is not None:
            DG = grad * (self._W[..., None] * self._Ddiag)[..., None]
        else:
            DG = (self._D @ grad) * self._W[..., None, None]
        K = (np.swapaxes(grad.reshape(nel, -1, 24), 1, 2) @ DG.reshape(nel, -1, 24))
        K = K.reshape(nel, 8, 3, 8, 3)
        K += Kg[:, :, None, :, None] * np.eye(3)[:, None, :]
        if self._proj is not None:
            Qp, Kp = self._proj.force_and_tangent(X[self._pidx])
            Q[self._pidx] += Qp
            K[self._pidx] += Kp
        return Q, K

    # ---- constant matrices -----------------------------------------------------------
    def scalar_mass(self) -> np.ndarray:
        """``m = rho ∫ S^T S dV``: ``A ∫H H`` on r, r_x; ``Iz ∫N N`` on r_y (``∫y^2 dA``);
        ``Iy ∫N N`` on r_z (``∫z^2 dA``); centroidal principal axes kill the cross terms."""
        if self._m is None:
            xi, w = gauss_legendre(_CONSTANT_QUADRATURE)
            H, _, _ = hermite(xi, self.L)
            N = np.stack([1 - xi, xi], axis=-1)
            rho, s = self.material.rho, self.section
            m = np.zeros((self.nel, 8, 8))
            m[:, np.ix_(_HERM, _HERM)[0], np.ix_(_HERM, _HERM)[1]] = (
                rho * s.A * self.L[:, None, None] * np.einsum("g,ega,egb->eab", w, H, H))
            NN = np.einsum("g,ga,gb->ab", w, N, N)
            m[:, np.ix_(_RY, _RY)[0], np.ix_(_RY, _RY)[1]] = rho * s.Iz * self.L[:, None, None] * NN
            m[:, np.ix_(_RZ, _RZ)[0], np.ix_(_RZ, _RZ)[1]] = rho * s.Iy * self.L[:, None, None] * NN
            self._m = m
        return self._m.copy()

    def scalar_stiffness(self) -> np.ndarray:
        """``k``: ``a ∫H''H''`` on r, r_x; ``b ∫N'N'`` on r_y; ``c ∫N'N'`` on r_z."""
        if self._k is None:
            xi, w = gauss_legendre(_CONSTANT_QUADRATURE)
            _, _, Hxx = hermite(xi, self.L)
            k = np.zeros((self.nel, 8, 8))
            k[:, np.ix_(_HERM, _HERM)[0], np.ix_(_HERM, _HERM)[1]] = (
                self.a * self.L[:, None, None] * np.einsum("g,ega,egb->eab", w, Hxx, Hxx))
            NxNx = np.array([[1.0, -1.0], [-1.0, 1.0]]) / self.L[:, None, None]
            k[:, np.ix_(_RY, _RY)[0], np.ix_(_RY, _RY)[1]] = self.b * NxNx
            k[:, np.ix_(_RZ, _RZ)[0], np.ix_(_RZ, _RZ)[1]] = self.c * NxNx
            self._k_seed = k.copy()
            k[self._pidx] = 0.0        # their bending is in the nonlinear part
            self._k = k
        return self._k.copy()

    def basis_stiffness(self) -> np.ndarray:
        """The seed's ``k`` on every element (also the curved ones), for reduced bases."""
        self.scalar_stiffness()
        return self._k_seed.copy()

    def mass_vector(self) -> np.ndarray:
        """``rho ∫ S dV``: ``rho A ∫H`` on r, r_x; zero on r_y, r_z (centroidal axes)."""
        xi, w = gauss_legendre(_CONSTANT_QUADRATURE)
        H, _, _ = hermite(xi, self.L)
        out = np.zeros((self.nel, 8))
        out[:, _HERM] = (self.material.rho * self.section.A * self.L)[:, None] * \
            np.einsum("g,ega->ea", w, H)
        return out

    # ---- output ----------------------------------------------------------------------
    def points(self, X, n: int = 5) -> np.ndarray:
        """Centre-line positions at ``n`` evenly spaced points, shape (nel, n, 3)."""
        X = self._check_X(X)
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
            raise InputError(f"n (points per element) must be an integer >= 2, got {n!r}")
        H, _, _ = hermite(np.linspace(0.0, 1.0, n), self.L)
        return H @ X[:, _HERM]

    def frames(self, X, n: int = 5) -> np.ndarray:
        """Interpolated ``(r_y, r_z)`` at the same points, shape (nel, n, 2, 3)."""
        X = self._check_X(X)
        xi = np.linspace(0.0, 1.0, n)
        N = np.stack([1 - xi, xi], axis=-1)
        return np.stack([N @ X[:, _RY], N @ X[:, _RZ]], axis=2)
