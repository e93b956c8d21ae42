"""Gradient-deficient ANCF cable elements, planar (8 DOF) and spatial (12 DOF).

Each element has two nodes with coordinates ``r`` and ``r_x``; the position along the
element is the cubic Hermite interpolation ``r(x) = sum_a H_a(x) X_a`` (``_hermite.py``),
``x in [0, L]``, the same scalar functions for every component (``S = H ⊗ I_dim``).

Elastic energy, split as the seed asks (docs/method.md section 2):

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

* ``strain = "engineering"`` (``|r_x| - |r0_x|``) and ``curvature = "exact"`` (the material
  curvature ``(r_x x r_xx) / |r_x|^2``: Exudyn's ANCFCable2D energy, for strongly stretched
  cables) are options; they build an :class:`ExactCable`, which keeps the linear-curvature
  bending as ``K_c`` and puts the rest of its energy into ``Q_nl`` (docs/cable.md, section 6).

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
#: Gauss points of the exact-curvature bending energy (Exudyn's ANCFCable2D: order 5)
DEFAULT_BENDING_QUADRATURE = 3
#: axial strain measures and curvatures of the cable (``Cable(..., strain=, curvature=)``)
STRAINS = ("green", "engineering")
CURVATURES = ("linear", "exact")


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
    strain : ``"green"`` (default) or ``"engineering"``
    curvature : ``"linear"`` (default) or ``"exact"``
    bending_quadrature : int, optional
        The formulation: anything but the default gives an :class:`ExactCable` (see there;
        ``bending_quadrature``, default 3, only with ``curvature="exact"``).

    Examples
    --------
    >>> from ancflex.materials import Material
    >>> c = Cable.straight([0, 0], [1, 0], 4, Material(E=2e11, rho=7850), Section.circle(0.01))
    >>> c.nel, c.ndof, c.scalar_mass().shape
    (4, 8, (4, 4, 4))
    """

    nnodes = 2
    dofnames = ("r", "r_x")
    def __new__(cls, *args, strain: str = "green", curvature: str = "linear", **kw):
        # the formulation options pick the class: the seed's split stays ``Cable`` (a
        # polynomial Q_nl, which the reduced tensors rely on); anything else is an ExactCable
        if cls is Cable and (strain, curvature) != ("green", "linear"):
            cls = ExactCable
        return super().__new__(cls)

    def __init__(self, X0, L, material: Material, area, inertia, *, dim: int | None = None,
                 quadrature: int = DEFAULT_QUADRATURE, mean_axial_strain: bool = False,
                 EI=None, strain: str = "green", curvature: str = "linear",
                 bending_quadrature: int | None = None):
        if strain not in STRAINS:
            raise InputError(f"strain (axial strain measure) must be one of {STRAINS}, got {strain!r}")
        if curvature not in CURVATURES:
            raise InputError(f"curvature must be one of {CURVATURES}, got {curvature!r}")
        if (strain, curvature) != ("green", "linear") and not isinstance(self, ExactCable):
            raise InputError(f"{type(self).__name__} implements strain = 'green' with curvature "
                             "= 'linear' only; derive from ExactCable for the other formulations")
        self.strain, self.curvature = strain, curvature
        if bending_quadrature is not None and curvature == "linear":
            raise InputError("bending_quadrature is only used with curvature = 'exact' (the "
                             "linear curvature is integrated exactly); leave it out")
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
        self.bending_quadrature = _check_quadrature(
            DEFAULT_BENDING_QUADRATURE if bending_quadrature is None else bending_quadrature)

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


# ------------------------------------------------------------------------- ExactCable
class ExactCable(Cable):
    """The cable with Exudyn's ANCFCable2D energy: engineering strain, exact curvature.

    Built by ``Cable(..., strain="engineering", curvature="exact")`` (either option alone
    too); the constructor arguments are those of :class:`Cable` plus

    strain : ``"green"`` | ``"engineering"``
        ``"green"``: ``eps = 1/2 (r_x . r_x - r0_x . r0_x)`` (the seed's, polynomial);
        ``"engineering"``: ``eps = |r_x| - |r0_x|`` (Exudyn's ``|r'| - 1`` relative to the
        reference, which is then stress free; Gerstmayr & Irschik 2008).  The axial energy is
        ``1/2 int EA eps^2 dx`` either way (or ``1/2 EA L eps_m^2`` with the element mean
        ``eps_m`` when ``mean_axial_strain``).
    curvature : ``"linear"`` | ``"exact"``
        ``"linear"``: ``1/2 int EI |(r - r0)_xx|^2 dx`` (the seed's constant part);
        ``"exact"``: ``1/2 int EI (K - K0)^2 dx`` with the material measure of curvature
        ``K = e3 . (r_x x r_xx) / |r_x|^2`` (planar, signed) and ``K0`` that of the reference;
        spatial: ``1/2 int EI |r_x x r_xx|^2 / |r_x|^4 dx``, for straight references only (a
        gradient-deficient cable has no material frame, so a pre-curved spatial reference has
        no direction to measure its curvature change against; use a planar model).
    bending_quadrature : int
        Gauss points of the exact-curvature energy (a rational integrand: no rule is exact);
        default 3, Exudyn's choice (order 5).

    **Split into K_c and Q_nl.**  The constant part stays the linear-curvature bending
    ``K_c = EI int H_xx^T H_xx dx ⊗ I`` (a Kronecker product, zero on affine fields: what the
    model's assembly and Craig-Bampton's scalar ``k`` need), and everything else is the
    nonlinear remainder

    .. math::

        U_{nl}(q) = U_{axial}(q) + U_{bend}(q) - \tfrac12 (q - q_0)^T K_c (q - q_0),

    so ``K_c (q - q0) + Q_nl(q)`` is the exact gradient of the total energy and rigid-motion
    invariance holds for the total (``U_nl`` alone may be negative).  The tangent at the
    reference of the total is ``K_c + K_t(q0)``, as the reduction's linearised stiffness
    uses it.  ``Q_nl`` is not polynomial: the reduced tensors evaluate it in full coordinates.
    Everything is vectorised over elements and Gauss points; tangents are exact.
    """

    def __init__(self, X0, L, material: Material, area, inertia, **kw):
        super().__init__(X0, L, material, area, inertia, **kw)
        self._a0 = np.sqrt(self._c0)                          # |r0_x| at the axial points
        if self.curvature == "exact":
            xi, w = gauss_legendre(self.bending_quadrature)
            _, self._Hxb, self._Hxxb = hermite(xi, self.L)   # (nel, ngb, 4)
            # B maps the element vector (a, i) to (r_x, r_xx) at each point: (nel, ngb, 2 dim, 4 dim)
            D = np.stack([self._Hxb, self._Hxxb], axis=2)     # (nel, ngb, 2, 4)
            I = np.eye(self.dim)
            self._Bop = (D[:, :, :, None, :, None] * I[None, None, None, :, None, :]).reshape(
                self.nel, -1, 2 * self.dim, 4 * self.dim)
            self._cwb = self.EI[:, None] * self.L[:, None] * w
            a0, b0 = self._Hxb @ self.X0, self._Hxxb @ self.X0
            s0 = np.einsum("egi,egi->eg", a0, a0)
            if self.dim == 2:
                self._K0 = (a0[..., 0] * b0[..., 1] - a0[..., 1] * b0[..., 0]) / s0
            else:
                k0 = np.linalg.norm(np.cross(a0, b0), axis=-1) / s0
                bad = k0 * self.L[:, None] > 1e-9
                if np.any(bad):
                    e = int(np.flatnonzero(bad.any(axis=1))[0])
                    raise InputError(
                        f"curvature = 'exact' on a spatial cable needs a straight reference, "
                        f"element {e} is curved (curvature {k0[e].max():.3g} 1/m): use "
                        "curvature = 'linear' or a planar (dim 2) model")

    # ---- axial part --------------------------------------------------------------------
    def _axial(self, X, tangent: bool):
        """Axial energy, force and (optionally) tangent per element."""
        nel, dim = self.nel, self.dim
        HxT = np.swapaxes(self._Hx, 1, 2)
        I = np.eye(dim)
        rx = self._Hx @ X
        if self.strain == "green":
            eps = 0.5 * (np.einsum("egi,egi->eg", rx, rx) - self._c0)
            if self.mean_axial_strain:
                em = eps @ self._w
                c = self.EA * self.L
                g = HxT @ (self._w[:, None] * rx)
                U, Q = 0.5 * c * em**2, (c * em)[:, None, None] * g
                if not tangent:
                    return U, Q, None
                G = (HxT * self._w) @ self._Hx
                gf = g.reshape(nel, 4 * dim)
                K = (c[:, None, None] * gf[:, :, None] * gf[:, None, :]).reshape(nel, 4, dim, 4, dim)
                K += (c * em)[:, None, None, None, None] * G[:, :, None, :, None] * I[:, None, :]
                return U, Q, K
            s = self._cw * eps
            U, Q = 0.5 * np.einsum("eg,eg->e", self._cw, eps**2), HxT @ (s[..., None] * rx)
            if not tangent:
                return U, Q, None
            V = (self._Hx[..., :, None] * rx[..., None, :]).reshape(nel, -1, 4 * dim)
            K = (np.swapaxes(V, 1, 2) @ (self._cw[..., None] * V)).reshape(nel, 4, dim, 4, dim)
            K += ((HxT * s[:, None, :]) @ self._Hx)[:, :, None, :, None] * I[:, None, :]
            return U, Q, K
        # engineering strain eps = |r_x| - |r0_x|: d eps = t . d r_x, t = r_x / |r_x|,
        # d^2 eps = (I - t t^T) / |r_x|
        n = np.sqrt(np.einsum("egi,egi->eg", rx, rx))
        eps = n - self._a0
        t = rx / n[..., None]
        V = (self._Hx[..., :, None] * t[..., None, :]).reshape(nel, -1, 4 * dim)  # d eps / dX
        if self.mean_axial_strain:
            em = eps @ self._w
            c = self.EA * self.L
            g = HxT @ (self._w[:, None] * t)                               # d eps_m / dX
            U, Q = 0.5 * c * em**2, (c * em)[:, None, None] * g
            if not tangent:
                return U, Q, None
            gf = g.reshape(nel, 4 * dim)
            K = c[:, None, None] * gf[:, :, None] * gf[:, None, :]
            sg = (c * em)[:, None] * self._w / n                           # (nel, ng)
            K -= np.swapaxes(V, 1, 2) @ (sg[..., None] * V)
            K = K.reshape(nel, 4, dim, 4, dim)
            K += ((HxT * sg[:, None, :]) @ self._Hx)[:, :, None, :, None] * I[:, None, :]
            return U, Q, K
        N = self._cw * eps                                                 # EA eps L w_g
        U, Q = 0.5 * np.einsum("eg,eg->e", self._cw, eps**2), HxT @ (N[..., None] * t)
        if not tangent:
            return U, Q, None
        sg = N / n
        K = np.swapaxes(V, 1, 2) @ ((self._cw - sg)[..., None] * V)
        K = K.reshape(nel, 4, dim, 4, dim)
        K += ((HxT * sg[:, None, :]) @ self._Hx)[:, :, None, :, None] * I[:, None, :]
        return U, Q, K

    # ---- bending part --------------------------------------------------------------------
    def _bending_point(self, a, b, tangent: bool):
        """Bending energy density (times ``L w``) and its derivatives with respect to
        ``a = r_x`` and ``b = r_xx`` at every bending point."""
        cw = self._cwb
        s = np.einsum("egi,egi->eg", a, a)
        if self.dim == 2:
            # K = (a x b) / s = a^T P b / s with P = [[0, 1], [-1, 0]]
            Pb = np.stack([b[..., 1], -b[..., 0]], axis=-1)
            PTa = np.stack([-a[..., 1], a[..., 0]], axis=-1)
            K = (a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]) / s
            dK = K - self._K0
            Ka = Pb / s[..., None] - 2.0 * (K / s)[..., None] * a
            Kb = PTa / s[..., None]
            m = cw * dK                                   # bending moment times L w
            u = 0.5 * cw * dK**2
            ga, gb = m[..., None] * Ka, m[..., None] * Kb
            if not tangent:
                return u, ga, gb, None
            s2 = (s * s)[..., None, None]
            aa = a[..., :, None] * a[..., None, :]
            I = np.eye(2)
            P = np.array([[0.0, 1.0], [-1.0, 0.0]])
            Kaa = (-2.0 * (Pb[..., :, None] * a[..., None, :] + a[..., :, None] * Pb[..., None, :]) / s2
                   - 2.0 * (K / s)[..., None, None] * I + 8.0 * (K / s**2)[..., None, None] * aa)
            Kab = P / s[..., None, None] - 2.0 * a[..., :, None] * PTa[..., None, :] / s2
            c = cw[..., None, None]
            mm = m[..., None, None]
            Haa = c * Ka[..., :, None] * Ka[..., None, :] + mm * Kaa
            Hab = c * Ka[..., :, None] * Kb[..., None, :] + mm * Kab
            Hbb = c * Kb[..., :, None] * Kb[..., None, :]
            return u, ga, gb, (Haa, Hab, Hbb)
        # spatial, straight reference: u = 1/2 EI f / s^2, f = |a x b|^2 = s beta - gamma^2
        beta = np.einsum("egi,egi->eg", b, b)
        gam = np.einsum("egi,egi->eg", a, b)
        f = s * beta - gam**2
        fa = 2.0 * beta[..., None] * a - 2.0 * gam[..., None] * b
        fb = 2.0 * s[..., None] * b - 2.0 * gam[..., None] * a
        h = 0.5 * cw
        u = h * f / s**2
        ua = fa / (s**2)[..., None] - 4.0 * (f / s**3)[..., None] * a
        ub = fb / (s**2)[..., None]
        ga, gb = h[..., None] * ua, h[..., None] * ub
        if not tangent:
            return u, ga, gb, None
        I = np.eye(3)
        o = lambda x, y: x[..., :, None] * y[..., None, :]      # outer product per point
        S2, S3, S4 = ((s**k)[..., None, None] for k in (2, 3, 4))
        fS = f[..., None, None]
        uaa = ((2.0 * beta[..., None, None] * I - 2.0 * o(b, b)) / S2
               - 4.0 * (o(fa, a) + o(a, fa)) / S3 - 4.0 * fS * I / S3 + 24.0 * fS * o(a, a) / S4)
        uab = (4.0 * o(a, b) - 2.0 * o(b, a) - 2.0 * gam[..., None, None] * I) / S2 - 4.0 * o(a, fb) / S3
        ubb = (2.0 * s[..., None, None] * I - 2.0 * o(a, a)) / S2
        c = h[..., None, None]
        return u, ga, gb, (c * uaa, c * uab, c * ubb)

    def _bending(self, X, tangent: bool):
        """Exact-curvature bending minus the linear-curvature constant part, per element."""
        Hx, Hxx = self._Hxb, self._Hxxb
        u, ga, gb, Hp = self._bending_point(Hx @ X, Hxx @ X, tangent)
        if self._k is None:
            self.scalar_stiffness()
        d = X - self.X0
        kd = self._k @ d                                      # the constant part's force
        U = u.sum(axis=1) - 0.5 * np.einsum("eai,eai->e", d, kd)
        Q = np.swapaxes(Hx, 1, 2) @ ga + np.swapaxes(Hxx, 1, 2) @ gb - kd
        if not tangent:
            return U, Q, None
        Haa, Hab, Hbb = Hp
        # point Hessian in (r_x, r_xx), then K = sum_g B^T H B (batched small products)
        H = np.concatenate([np.concatenate([Haa, Hab], axis=-1),
                            np.concatenate([np.swapaxes(Hab, -1, -2), Hbb], axis=-1)], axis=-2)
        B = self._Bop
        K = (np.swapaxes(B, -1, -2) @ (H @ B)).sum(axis=1).reshape(self.nel, 4, self.dim, 4, self.dim)
        for i in range(self.dim):                             # minus k ⊗ I, in place
            K[:, :, i, :, i] -= self._k
        return U, Q, K

    def _evaluate(self, X, tangent: bool):
        X = self._check_X(X)
        U, Q, K = self._axial(X, tangent)
        if self.curvature == "exact":
            Ub, Qb, Kb = self._bending(X, tangent)
            U, Q = U + Ub, Q + Qb
            if tangent:
                K = K + Kb
        return U, Q, K

    # ---- ElementFamily ---------------------------------------------------------------
    def axial_strain(self, X) -> np.ndarray:
        """Axial strain (of the chosen measure) at the Gauss points, or its element mean."""
        X = self._check_X(X)
        if self.strain == "green":
            return super().axial_strain(X)
        rx = self._Hx @ X
        eps = np.sqrt(np.einsum("egi,egi->eg", rx, rx)) - self._a0
        return (eps @ self._w)[:, None] if self.mean_axial_strain else eps

    def curvature_at_points(self, X) -> np.ndarray:
        """Material curvature ``K`` (planar: signed; spatial: ``|r_x x r_xx| / |r_x|^2``) at
        the bending points, shape (nel, ngb); only with ``curvature = 'exact'``."""
        if self.curvature != "exact":
            raise InputError("curvature_at_points needs curvature = 'exact'")
        X = self._check_X(X)
        a, b = self._Hxb @ X, self._Hxxb @ X
        s = np.einsum("egi,egi->eg", a, a)
        if self.dim == 2:
            return (a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]) / s
        return np.linalg.norm(np.cross(a, b), axis=-1) / s

    def nonlinear_energy(self, X) -> np.ndarray:
        return self._evaluate(X, False)[0]

    def nonlinear_force(self, X) -> np.ndarray:
        return self._evaluate(X, False)[1]

    def nonlinear_force_and_tangent(self, X) -> tuple[np.ndarray, np.ndarray]:
        _, Q, K = self._evaluate(X, True)
        return Q, K


def cable2d(X0, L, material: Material, area, inertia, **kw) -> Cable:
    """Planar cable (8 DOF per element); ``X0`` shape (nel, 4, 2)."""
    return Cable(X0, L, material, area, inertia, dim=2, **kw)


def cable3d(X0, L, material: Material, area, inertia, **kw) -> Cable:
    """Spatial cable (12 DOF per element); ``X0`` shape (nel, 4, 3)."""
    return Cable(X0, L, material, area, inertia, dim=3, **kw)
