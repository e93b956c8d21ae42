"""Gradient-deficient ANCF cable elements, planar (8 DOF) and spatial (12 DOF).

Each element has two nodes with coordinates ``r`` and ``r_x``; the position along the
element is the cubic Hermite interpolation ``r(x) = sum_a H_a(x) X_a`` (``_hermite.py``),
``x in [0, L]``, the same scalar functions for every component (``S = H ⊗ I_dim``).

Elastic energy, split as the seed asks (METHOD.md section 2):

.. math::

    U = \\underbrace{\\tfrac12 \\int_0^L EI\\, (r - r_0)_{xx} \\cdot (r - r_0)_{xx}\\, dx}_{
        \\text{constant: } \\tfrac12 (q-q_0)^T (k \\otimes I) (q-q_0)}
      + \\underbrace{\\tfrac12 \\int_0^L EA\\, \\varepsilon^2\\, dx}_{U_{nl}(q)},
    \\qquad \\varepsilon = \\tfrac12 (r_x \\cdot r_x - r_{0,x} \\cdot r_{0,x}).

* Bending uses the linearised curvature ``r_xx``, so its stiffness ``k`` is constant; it is
  exactly rigid-motion invariant for straight reference elements (then every rigid motion
  is affine in ``x``), and approximately so for curved ones.
* The axial strain uses the *reference metric*: ``eps`` is measured from ``r0_x . r0_x``,
  so the reference configuration is stress free whatever its parametrisation.  It is the
  Green-Lagrange strain when the reference is parametrised by arc length
  (``|r0_x| = 1``, exact for straight elements); otherwise it differs from it by the factor
  ``|r0_x|^2`` (a documented approximation, of order ``(kappa_0 L)^2`` for curved ones).
* ``mean_axial_strain=True`` replaces ``eps(x)`` by its element mean
  ``eps_m = (1/L) int eps dx`` and the axial energy by ``1/2 EA L eps_m^2`` (the seed group's
  improvement: one averaged strain per element removes the spurious coupling of axial and
  bending strain that the pointwise ``|r_x|^2`` of a bent Hermite cubic produces).

Quadrature: ``r_x`` is quadratic in ``x``, ``eps`` quartic and ``eps^2`` of degree 8, so the
default 5-point Gauss rule (exact to degree 9) integrates the pointwise axial energy exactly;
the mean strain needs degree 4 (3 points).  Mass (degree 6) and bending (degree 2) always use
an exact 4-point rule.  Everything is evaluated for all elements and Gauss points at once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import DimensionError, InputError
from ..materials import Material
from ._hermite import gauss_legendre, hermite
from .base import ElementFamily

#: Default Gauss points for the nonlinear axial energy (exact: integrand degree 8).
DEFAULT_QUADRATURE = 5
#: Gauss points of the constant matrices (exact for the mass, degree 6).
_CONSTANT_QUADRATURE = 4


# ----------------------------------------------------------------------------- sections
def _torsion_constant_rectangle(b: float, h: float, nterms: int = 200) -> float:
    """Saint-Venant torsion constant of a solid ``b x h`` rectangle (series solution).

    With ``t = min(b, h)``, ``w = max(b, h)``:
    ``J = w t^3 / 3 * (1 - 192 t / (pi^5 w) * sum_{n odd} tanh(n pi w / (2 t)) / n^5)``
    (Timoshenko & Goodier, Theory of Elasticity, sec. 109).  200 odd terms: the series
    tail is below 1e-12 relative.
    """
    t, w = min(b, h), max(b, h)
    n = np.arange(1, 2 * nterms, 2, dtype=float)
    s = np.sum(np.tanh(n * math.pi * w / (2.0 * t)) / n**5)
    return w * t**3 / 3.0 * (1.0 - 192.0 * t / (math.pi**5 * w) * s)


@dataclass(frozen=True)
class Section:
    """Cross-section properties (centroidal, principal axes y and z).

    Parameters
    ----------
    A : float
        Area [m^2], > 0.
    Iy : float
        ``∫ z^2 dA`` [m^4]: bending about y (curvature in the x-z plane), > 0.
    Iz : float
        ``∫ y^2 dA`` [m^4]: bending about z (curvature in the x-y plane), > 0.
    J : float
        Saint-Venant torsion constant [m^4], > 0.
    shape : str
        ``"rectangle"``, ``"circle"`` or ``"general"``.
    dims : tuple of float
        ``(b, h)`` for a rectangle (``b`` along y, ``h`` along z), ``(d,)`` for a circle.

    Use :meth:`rectangle` or :meth:`circle` rather than the raw constructor.
    """

    A: float
    Iy: float
    Iz: float
    J: float
    shape: str = "general"
    dims: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        for name in ("A", "Iy", "Iz", "J"):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v <= 0.0:
                raise InputError(f"section.{name} must be a positive number, got {v!r}")
        if self.shape not in ("rectangle", "circle", "general"):
            raise InputError(f"section.shape must be 'rectangle', 'circle' or 'general', "
                             f"got {self.shape!r}")

    @classmethod
    def rectangle(cls, b: float, h: float) -> Section:
        """Solid rectangle, width ``b`` along y and height ``h`` along z."""
        for name, v in (("b (width along y)", b), ("h (height along z)", h)):
            if not math.isfinite(float(v)) or float(v) <= 0.0:
                raise InputError(f"section {name} must be a positive number, got {v!r}")
        b, h = float(b), float(h)
        return cls(A=b * h, Iy=b * h**3 / 12.0, Iz=h * b**3 / 12.0,
                   J=_torsion_constant_rectangle(b, h), shape="rectangle", dims=(b, h))

    @classmethod
    def circle(cls, d: float) -> Section:
        """Solid circle of diameter ``d``; ``J = pi d^4 / 32`` is exact."""
        if not math.isfinite(float(d)) or float(d) <= 0.0:
            raise InputError(f"section d (diameter) must be a positive number, got {d!r}")
        d = float(d)
        I = math.pi * d**4 / 64.0
        return cls(A=math.pi * d**2 / 4.0, Iy=I, Iz=I, J=2.0 * I, shape="circle", dims=(d,))

    def shear_factor(self, nu: float) -> float:
        """Timoshenko shear correction factor after Cowper (1966).

        Rectangle ``10 (1 + nu) / (12 + 11 nu)``, circle ``6 (1 + nu) / (7 + 6 nu)``,
        ``5/6`` for a general section.
        """
        if self.shape == "rectangle":
            return 10.0 * (1.0 + nu) / (12.0 + 11.0 * nu)
        if self.shape == "circle":
            return 6.0 * (1.0 + nu) / (7.0 + 6.0 * nu)
        return 5.0 / 6.0


# ------------------------------------------------------------------------- validation
def _check_material(material: object) -> Material:
    if not isinstance(material, Material):
        raise InputError(f"material must be an ancflex.materials.Material, got "
                         f"{type(material).__name__}")
    return material


def _check_X0(X0: object, nshape: int, dims: tuple[int, ...]) -> np.ndarray:
    X0 = np.asarray(X0, dtype=float)
    if X0.ndim == 2:
        X0 = X0[None]
    if X0.ndim != 3 or X0.shape[1] != nshape or X0.shape[2] not in dims or X0.shape[0] < 1:
        raise DimensionError(f"X0 (reference nodal coordinates) must have shape "
                             f"(nel, {nshape}, dim) with dim in {dims}, got {X0.shape}")
    if not np.all(np.isfinite(X0)):
        raise InputError("X0 (reference nodal coordinates) contains non-finite values")
    return X0


def _check_lengths(L: object, X0: np.ndarray, pos: tuple[int, int]) -> np.ndarray:
    """Element lengths: given (scalar or (nel,)) or, when ``None``, the chord lengths."""
    nel = X0.shape[0]
    if L is None:
        L = np.linalg.norm(X0[:, pos[1]] - X0[:, pos[0]], axis=-1)
    L = np.asarray(L, dtype=float)
    if L.ndim == 0:
        L = np.full(nel, float(L))
    if L.shape != (nel,):
        raise DimensionError(f"L (element lengths) must be a scalar or have shape ({nel},), "
                             f"got {L.shape}")
    bad = ~np.isfinite(L) | (L <= 0.0)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"L (element length) must be positive, element {i} has L = {L[i]!r}"
                         + (" (coincident end nodes)" if L[i] == 0.0 else ""))
    return L


def _check_quadrature(n: object) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or int(n) < 1:
        raise InputError(f"quadrature (number of Gauss points) must be an integer >= 1, got {n!r}")
    return int(n)


def _positive_array(name: str, v: object, nel: int, *, allow_zero: bool = False) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        a = np.full(nel, float(a))
    if a.shape != (nel,):
        raise DimensionError(f"{name} must be a scalar or have shape ({nel},), got {a.shape}")
    bad = ~np.isfinite(a) | ((a < 0.0) if allow_zero else (a <= 0.0))
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        kind = "non-negative" if allow_zero else "positive"
        raise InputError(f"{name} must be {kind}, got {a[i]!r} (element {i})")
    return a


def _straight_line(start, end, nel: int, extra_per_node) -> tuple[np.ndarray, float]:
    """Reference coordinates of ``nel`` equal elements on the segment start -> end."""
    start = np.asarray(start, dtype=float)
    end = np.asarray(end, dtype=float)
    if start.shape != end.shape or start.ndim != 1:
        raise DimensionError(f"start and end must be points of the same dimension, got "
                             f"shapes {start.shape} and {end.shape}")
    if isinstance(nel, bool) or not isinstance(nel, (int, np.integer)) or nel < 1:
        raise InputError(f"nel (number of elements) must be an integer >= 1, got {nel!r}")
    length = float(np.linalg.norm(end - start))
    if length == 0.0:
        raise InputError("start and end coincide: zero length line")
    t = (end - start) / length
    s = np.linspace(0.0, 1.0, nel + 1)
    p = start + s[:, None] * (end - start)
    rows = []
    for e in range(nel):
        node = lambda pt: [pt, t, *extra_per_node(t)]
        rows.append(node(p[e]) + node(p[e + 1]))
    return np.array(rows), length / nel


# ------------------------------------------------------------------------------ Cable
class Cable(ElementFamily):
    """ANCF cable elements (gradient deficient), planar or spatial.

    ``Cable(X0, L, material, area, inertia, *, dim=None, quadrature=5,
    mean_axial_strain=False, EI=None)``

    .. math::

        (m \\otimes I) \\ddot q + (k \\otimes I)(q - q_0) + Q_{nl}(q) = Q_{ext}

    Parameters
    ----------
    X0 : array_like, shape (nel, 4, dim)
        Reference nodal coordinates ``[r^0, r_x^0, r^1, r_x^1]`` of each element (stress free).
        ``dim`` is 2 (8 DOF) or 3 (12 DOF).
    L : float, array_like of shape (nel,), or None
        Element lengths (the range of the parameter ``x``); ``None`` takes the chord length.
    material : Material
        ``E`` and ``rho`` are used (``nu`` is irrelevant for a cable).
    area : float or array_like (nel,)
        Cross-section area ``A`` > 0.
    inertia : float or array_like (nel,)
        Second moment of area ``I`` >= 0 for bending (``EI = E * inertia`` unless ``EI`` is
        given).  The spatial cable has one isotropic bending stiffness.
    dim : int, optional
        2 or 3; checked against ``X0`` when given.
    quadrature : int
        Gauss points for the nonlinear axial energy; default 5 (exact, integrand degree 8).
    mean_axial_strain : bool
        Use one mean axial strain per element (see module docstring).
    EI : float or array_like (nel,), optional
        Bending stiffness overriding ``E * inertia``.

    Examples
    --------
    >>> from ancflex.materials import Material
    >>> c = Cable.straight([0, 0], [1, 0], 4, Material(E=2e11, rho=7850), Section.circle(0.01))
    >>> c.nel, c.ndof, c.scalar_mass().shape
    (4, 8, (4, 4, 4))
    """

    nnodes = 2
    dofnames = ("r", "r_x")

    def __init__(self, X0, L, material: Material, area, inertia, *, dim: int | None = None,
                 quadrature: int = DEFAULT_QUADRATURE, mean_axial_strain: bool = False,
                 EI=None):
        self.material = _check_material(material)
        self.X0 = _check_X0(X0, 4, (2, 3))
        self.nel, _, self.dim = self.X0.shape
        if dim is not None and dim != self.dim:
            raise DimensionError(f"dim={dim!r} does not match X0 of shape {self.X0.shape}")
        self.L = _check_lengths(L, self.X0, (0, 2))
        self.area = _positive_array("area (cross-section area A)", area, self.nel)
        self.inertia = _positive_array("inertia (second moment of area I)", inertia, self.nel,
                                       allow_zero=True)
        self.EA = self.material.E * self.area
        self.EI = (self.material.E * self.inertia if EI is None else
                   _positive_array("EI (bending stiffness)", EI, self.nel, allow_zero=True))
        self.quadrature = _check_quadrature(quadrature)
        self.mean_axial_strain = bool(mean_axial_strain)

        xi, w = gauss_legendre(self.quadrature)
        self._w = w
        _, self._Hx, _ = hermite(xi, self.L)                  # (nel, ng, 4)
        self._cw = self.EA[:, None] * self.L[:, None] * w     # EA L w_g, (nel, ng)
        rx0 = self._Hx @ self.X0
        self._c0 = np.einsum("egi,egi->eg", rx0, rx0)         # r0_x . r0_x at Gauss points
        self._m = None
        self._k = None

    # ---- convenience constructors ----------------------------------------------------
    @classmethod
    def from_section(cls, X0, L, material: Material, section: Section, **kw) -> Cable:
        """Area and bending inertia from a :class:`Section`.

        Planar cables (x-y plane) bend about z and use ``section.Iz``; spatial cables have
        one bending stiffness and need ``Iy == Iz`` (pass ``inertia`` to the constructor
        otherwise).
        """
        dim = np.asarray(X0).shape[-1]
        if dim == 3 and not math.isclose(section.Iy, section.Iz, rel_tol=1e-12):
            raise InputError("a spatial cable has one isotropic bending stiffness, but the "
                             f"section has Iy={section.Iy!r} != Iz={section.Iz!r}; give "
                             "inertia explicitly with Cable(...)")
        return cls(X0, L, material, section.A, section.Iz, **kw)

    @classmethod
    def from_block(cls, X0, size, material: Material, *, section: Section | None = None,
                   area=None, inertia=None, **kw) -> Cable:
        """Build from a mesh block (``ancflex.model.Model.add_mesh``): ``size`` are the
        element lengths; give either ``section=`` or ``area=`` and ``inertia=``."""
        if section is not None:
            if area is not None or inertia is not None:
                raise InputError("cable: give either section= or area=/inertia=, not both")
            return cls.from_section(X0, size, material, section, **kw)
        if area is None or inertia is None:
            raise InputError("cable needs section= (a Section) or both area= and inertia=")
        return cls(X0, size, material, area, inertia, **kw)

    @classmethod
    def straight(cls, start, end, nel: int, material: Material, section: Section,
                 **kw) -> Cable:
        """``nel`` equal elements on the straight segment ``start -> end`` (2D or 3D)."""
        X0, L = _straight_line(start, end, nel, lambda t: [])
        return cls.from_section(X0, L, material, section, **kw)

    # ---- constant matrices ---------------------------------------------------------
    def _constant_shapes(self):
        xi, w = gauss_legendre(_CONSTANT_QUADRATURE)
        H, _, Hxx = hermite(xi, self.L)
        return w, H, Hxx

    def scalar_mass(self) -> np.ndarray:
        """``m = rho A ∫ H^T H dx``, shape (nel, 4, 4)."""
        if self._m is None:
            w, H, _ = self._constant_shapes()
            c = self.material.rho * self.area * self.L
            self._m = c[:, None, None] * np.einsum("g,ega,egb->eab", w, H, H)
        return self._m.copy()

    def scalar_stiffness(self) -> np.ndarray:
        """``k = EI ∫ H_xx^T H_xx dx``, shape (nel, 4, 4)."""
        if self._k is None:
            w, _, Hxx = self._constant_shapes()
            c = self.EI * self.L
            self._k = c[:, None, None] * np.einsum("g,ega,egb->eab", w, Hxx, Hxx)
        return self._k.copy()

    def mass_vector(self) -> np.ndarray:
        """``rho A ∫ H dx``, shape (nel, 4)."""
        w, H, _ = self._constant_shapes()
        return (self.material.rho * self.area * self.L)[:, None] * np.einsum("g,ega->ea", w, H)

    # ---- nonlinear axial part -----------------------------------------------------
    def _check_X(self, X) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        if X.shape != self.X0.shape:
            raise DimensionError(f"X must have shape {self.X0.shape}, got {X.shape}")
        return X

    def _strain(self, X):
        rx = self._Hx @ X                                          # (nel, ng, dim)
        eps = 0.5 * (np.einsum("egi,egi->eg", rx, rx) - self._c0)  # (nel, ng)
        return rx, eps

    def axial_strain(self, X) -> np.ndarray:
        """Axial strain at the Gauss points (nel, ng), or its element mean (nel, 1)."""
        _, eps = self._strain(self._check_X(X))
        if self.mean_axial_strain:
            return (eps @ self._w)[:, None]
        return eps

    def nonlinear_energy(self, X) -> np.ndarray:
        _, eps = self._strain(self._check_X(X))
        if self.mean_axial_strain:
            em = eps @ self._w
            return 0.5 * self.EA * self.L * em**2
        return 0.5 * np.einsum("eg,eg->e", self._cw, eps**2)

    def nonlinear_force(self, X) -> np.ndarray:
        rx, eps = self._strain(self._check_X(X))
        if self.mean_axial_strain:
            em = eps @ self._w
            g = np.swapaxes(self._Hx, 1, 2) @ (self._w[:, None] * rx)   # d eps_m / dX
            return (self.EA * self.L * em)[:, None, None] * g
        s = self._cw * eps
        return np.swapaxes(self._Hx, 1, 2) @ (s[..., None] * rx)

    def nonlinear_force_and_tangent(self, X) -> tuple[np.ndarray, np.ndarray]:
        X = self._check_X(X)
        rx, eps = self._strain(X)
        nel, dim = self.nel, self.dim
        HxT = np.swapaxes(self._Hx, 1, 2)                            # (nel, 4, ng)
        I = np.eye(dim)
        if self.mean_axial_strain:
            em = eps @ self._w
            c = self.EA * self.L
            g = HxT @ (self._w[:, None] * rx)                        # (nel, 4, dim)
            Q = (c * em)[:, None, None] * g
            G = (HxT * self._w) @ self._Hx                           # (nel, 4, 4)
            gf = g.reshape(nel, 4 * dim)
            K = (c[:, None, None] * gf[:, :, None] * gf[:, None, :]).reshape(nel, 4, dim, 4, dim)
            K += (c * em)[:, None, None, None, None] * G[:, :, None, :, None] * I[:, None, :]
            return Q, K
        s = self._cw * eps                                           # (nel, ng)
        Q = HxT @ (s[..., None] * rx)
        V = (self._Hx[..., :, None] * rx[..., None, :]).reshape(nel, -1, 4 * dim)
        K = (np.swapaxes(V, 1, 2) @ (self._cw[..., None] * V)).reshape(nel, 4, dim, 4, dim)
        Kg = (HxT * s[:, None, :]) @ self._Hx                        # (nel, 4, 4)
        K += Kg[:, :, None, :, None] * I[:, None, :]
        return Q, K

    # ---- output ----------------------------------------------------------------------
    def points(self, X, n: int = 5) -> np.ndarray:
        """Positions at ``n`` evenly spaced points of each element, shape (nel, n, dim)."""
        X = self._check_X(X)
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
            raise InputError(f"n (points per element) must be an integer >= 2, got {n!r}")
        H, _, _ = hermite(np.linspace(0.0, 1.0, n), self.L)
        return H @ X


def cable2d(X0, L, material: Material, area, inertia, **kw) -> Cable:
    """Planar cable (8 DOF per element); ``X0`` shape (nel, 4, 2)."""
    return Cable(X0, L, material, area, inertia, dim=2, **kw)


def cable3d(X0, L, material: Material, area, inertia, **kw) -> Cable:
    """Spatial cable (12 DOF per element); ``X0`` shape (nel, 4, 3)."""
    return Cable(X0, L, material, area, inertia, dim=3, **kw)
