"""Element-level tests of the ANCF cable families (planar/spatial, pointwise/mean strain)."""
from __future__ import annotations

import numpy as np
import pytest

from ancflex.elements.cable import Cable, Section, cable2d, cable3d
from ancflex.errors import DimensionError, InputError
from ancflex.materials import Material

MAT = Material(E=2.0e9, rho=7.8e3, nu=0.3)
SEC = Section.circle(0.02)
FAMILIES = [(2, False), (2, True), (3, False), (3, True)]
IDS = ["planar", "planar-mean", "spatial", "spatial-mean"]


def random_rotation(rng, dim):
    Q, R = np.linalg.qr(rng.standard_normal((dim, dim)))
    Q = Q * np.sign(np.diag(R))
    if np.linalg.det(Q) < 0:
        Q[:, 0] *= -1
    return Q


def straight_family(dim, mean, rng, nel=3):
    """Straight elements of different lengths, in a random direction."""
    t = rng.standard_normal(dim)
    t /= np.linalg.norm(t)
    L = np.array([0.3, 0.5, 0.8])[:nel]
    s = np.concatenate([[0.0], np.cumsum(L)])
    p0 = rng.standard_normal(dim)
    X0 = np.stack([np.stack([p0 + s[e] * t, t, p0 + s[e + 1] * t, t]) for e in range(nel)])
    return Cable(X0, L, MAT, SEC.A, SEC.Iz, dim=dim, mean_axial_strain=mean)


def curved_family(dim, mean, rng, nel=3):
    """Arbitrary (curved, non-unit gradient) reference elements."""
    X0 = rng.standard_normal((nel, 4, dim))
    return Cable(X0, None, MAT, SEC.A, SEC.Iz, mean_axial_strain=mean)


def rigid(X, R, c):
    Y = X @ R.T
    Y[:, 0::2] += c  # positions r (shape index 0 and 2); gradients only rotate
    return Y


@pytest.mark.parametrize("dim,mean", FAMILIES, ids=IDS)
def test_rigid_motion_gives_zero_force(dim, mean):
    rng = np.random.default_rng(1)
    for fam in (straight_family(dim, mean, rng), curved_family(dim, mean, rng)):
        R, c = random_rotation(rng, dim), 10 * rng.standard_normal(dim)
        X = rigid(fam.X0, R, c)
        # a unit strain gives forces of order EA: the force must vanish relative to that
        Q = fam.nonlinear_force(X)
        assert np.abs(Q).max() <= 1e-10 * fam.EA.max()
        Q2, _ = fam.nonlinear_force_and_tangent(X)
        assert np.abs(Q2).max() <= 1e-10 * fam.EA.max()
        assert np.abs(fam.nonlinear_energy(X)).max() <= 1e-20 * fam.EA.max()
    # the linearised-curvature constant part is rigid-invariant for straight references
    fam = straight_family(dim, mean, rng)
    R, c = random_rotation(rng, dim), 10 * rng.standard_normal(dim)
    d = rigid(fam.X0, R, c) - fam.X0
    k = fam.scalar_stiffness()
    f = np.einsum("eab,ebi->eai", k, d)
    assert np.abs(f).max() <= 1e-10 * np.abs(k).max() * np.abs(d).max()
    U = fam.constant_energy(fam.X0 + d)
    assert np.abs(U).max() <= 1e-12 * np.abs(k).max() * np.abs(d).max() ** 2


@pytest.mark.parametrize("dim,mean", FAMILIES, ids=IDS)
def test_constant_matrices(dim, mean):
    rng = np.random.default_rng(2)
    fam = straight_family(dim, mean, rng)
    k, m = fam.scalar_stiffness(), fam.scalar_mass()
    for e in range(fam.nel):
        assert np.allclose(k[e], k[e].T, rtol=0, atol=1e-14 * np.abs(k[e]).max())
        assert np.allclose(m[e], m[e].T, rtol=0, atol=1e-14 * np.abs(m[e]).max())
        lk = np.linalg.eigvalsh(k[e])
        assert lk.min() >= -1e-12 * lk.max()
        assert np.sum(lk > 1e-10 * lk.max()) == 2      # rank 2: null space = affine fields
        lm = np.linalg.eigvalsh(m[e])
        assert lm.min() > 1e-6 * lm.max()              # SPD
        # affine fields per component, r(x) = alpha + beta x, are in the null space
        L = fam.L[e]
        a, b = rng.standard_normal(2)
        aff = np.array([a, b, a + b * L, b])
        assert np.abs(k[e] @ aff).max() <= 1e-12 * np.abs(k[e]).max()
    # total mass and mass vector: integral of rho A
    ones = np.array([1.0, 0.0, 1.0, 0.0])
    tot = MAT.rho * SEC.A * fam.L
    assert np.allclose(np.einsum("a,eab,b->e", ones, m, ones), tot, rtol=1e-13)
    assert np.allclose(fam.mass_vector() @ ones, tot, rtol=1e-13)
    # the element bending stiffness of a cubic Hermite element
    L = fam.L[0]
    kref = SEC.Iz * MAT.E / L**3 * np.array([[12, 6 * L, -12, 6 * L],
                                             [6 * L, 4 * L**2, -6 * L, 2 * L**2],
                                             [-12, -6 * L, 12, -6 * L],
                                             [6 * L, 2 * L**2, -6 * L, 4 * L**2]])
    assert np.allclose(k[0], kref, rtol=1e-12)


def fd_check(fam, X, h=1e-6):
    Q, K = fam.nonlinear_force_and_tangent(X)
    assert np.array_equal(Q, fam.nonlinear_force(X))
    nel, ns, dim = X.shape
    Qfd = np.zeros_like(X)
    Kfd = np.zeros((nel, ns, dim, ns, dim))
    for a in range(ns):
        for i in range(dim):
            Xp, Xm = X.copy(), X.copy()
            Xp[:, a, i] += h
            Xm[:, a, i] -= h
            Qfd[:, a, i] = (fam.nonlinear_energy(Xp) - fam.nonlinear_energy(Xm)) / (2 * h)
            Kfd[:, :, :, a, i] = (fam.nonlinear_force(Xp) - fam.nonlinear_force(Xm)) / (2 * h)
    for e in range(nel):
        assert np.abs(Q[e] - Qfd[e]).max() <= 1e-6 * np.abs(Q[e]).max()
        assert np.abs(K[e] - Kfd[e]).max() <= 1e-6 * np.abs(K[e]).max()
        Kf = K[e].reshape(ns * dim, ns * dim)
        assert np.allclose(Kf, Kf.T, rtol=0, atol=1e-12 * np.abs(Kf).max())


@pytest.mark.parametrize("dim,mean", FAMILIES, ids=IDS)
def test_force_and_tangent_match_finite_differences(dim, mean):
    rng = np.random.default_rng(3)
    for fam in (straight_family(dim, mean, rng), curved_family(dim, mean, rng)):
        X = fam.X0 + 0.1 * rng.standard_normal(fam.X0.shape)
        fd_check(fam, X)


@pytest.mark.parametrize("dim,mean", FAMILIES, ids=IDS)
def test_uniform_stretch_gives_exact_end_force(dim, mean):
    rng = np.random.default_rng(4)
    fam = straight_family(dim, mean, rng)
    lam = 1.07
    X = fam.X0.copy()
    p0 = fam.X0[0, 0]
    X[:, 0::2] = p0 + lam * (fam.X0[:, 0::2] - p0)
    X[:, 1::2] = lam * fam.X0[:, 1::2]
    eps = 0.5 * (lam**2 - 1.0)
    Q = fam.nonlinear_force(X)
    for e in range(fam.nel):
        N = fam.EA[e] * eps * X[e, 1]                 # EA eps r_x
        assert np.allclose(Q[e, 2], N, rtol=1e-12, atol=0)
        assert np.allclose(Q[e, 0], -N, rtol=1e-12, atol=0)
        assert np.abs(Q[e, 1::2]).max() <= 1e-12 * np.abs(N).max()
        assert np.isclose(fam.nonlinear_energy(X)[e], 0.5 * fam.EA[e] * eps**2 * fam.L[e],
                          rtol=1e-12)


def arc(L, kappa, dim):
    """One element on a circular arc of curvature kappa (in the x-y plane), arc length L."""
    def p(s):
        v = np.zeros(dim)
        v[0], v[1] = np.sin(kappa * s) / kappa, (1 - np.cos(kappa * s)) / kappa
        return v

    def t(s):
        v = np.zeros(dim)
        v[0], v[1] = np.cos(kappa * s), np.sin(kappa * s)
        return v
    return np.stack([p(0), t(0), p(L), t(L)])[None]


@pytest.mark.parametrize("dim", [2, 3])
def test_constant_curvature_bending_energy(dim):
    L, kappa = 0.7, 1e-3
    X0 = np.zeros((1, 4, dim))
    X0[0, 1, 0] = X0[0, 3, 0] = 1.0
    X0[0, 2, 0] = L
    fam = Cable(X0, L, MAT, SEC.A, SEC.Iz)
    U = fam.constant_energy(arc(L, kappa, dim))
    # Hermite interpolation of the arc: error of order (kappa L)^2
    assert np.isclose(U[0], 0.5 * MAT.E * SEC.Iz * kappa**2 * L, rtol=1e-6)


def relaxed_axial_energy(fam, X):
    """Minimum of the axial energy over the position of node 1, the nodal gradients held:
    what is left is axial energy that no nodal stretching can remove (axial-bending
    coupling of the element)."""
    from scipy.optimize import minimize

    def fun(p):
        Y = X.copy()
        Y[0, 2] = p
        return fam.nonlinear_energy(Y)[0], fam.nonlinear_force(Y)[0, 2]
    res = minimize(fun, X[0, 2], jac=True, method="BFGS", options=dict(gtol=1e-12 * fam.EA[0]))
    return res.fun


def test_mean_axial_strain_removes_spurious_coupling():
    """Bend one element into an arc (end tangents of a 0.5 rad arc) and let the chord relax:
    with the pointwise strain, the Hermite cubic cannot be inextensible everywhere, so axial
    energy remains that is a measurable fraction of the bending energy (spurious coupling);
    with the mean strain the element relaxes to zero axial energy.  Measured effect."""
    L, kappa = 1.0, 0.5
    X0 = np.array([[[0, 0], [1, 0], [L, 0], [1, 0]]], dtype=float)
    Xa = arc(L, kappa, 2)
    Ub = 0.5 * MAT.E * SEC.Iz * kappa**2 * L
    U_pt = relaxed_axial_energy(Cable(X0, L, MAT, SEC.A, SEC.Iz), Xa)
    U_mean = relaxed_axial_energy(Cable(X0, L, MAT, SEC.A, SEC.Iz, mean_axial_strain=True), Xa)
    print(f"relaxed spurious axial energy / bending energy: pointwise {U_pt / Ub:.3e}, "
          f"mean {U_mean / Ub:.3e}")
    assert U_pt > 1e-4 * Ub
    assert U_mean < 1e-10 * Ub


def test_points_interpolate_nodes():
    rng = np.random.default_rng(5)
    fam = straight_family(3, False, rng)
    X = fam.X0 + 0.01 * rng.standard_normal(fam.X0.shape)
    P = fam.points(X, 7)
    assert P.shape == (3, 7, 3)
    assert np.allclose(P[:, 0], X[:, 0]) and np.allclose(P[:, -1], X[:, 2])


def test_constructors_and_sections():
    c = Cable.straight([0, 0, 0], [0, 0, 2], 4, MAT, SEC)
    assert c.dim == 3 and c.nel == 4 and np.allclose(c.L, 0.5)
    assert np.allclose(c.X0[:, 1], [0, 0, 1])
    assert cable2d(np.zeros((1, 4, 2)) + [[0, 0], [1, 0], [1, 0], [1, 0]], 1.0, MAT, 1, 1).dim == 2
    with pytest.raises(DimensionError, match="dim"):
        cable3d(np.zeros((1, 4, 2)), 1.0, MAT, 1.0, 1.0)
    s = Section.rectangle(0.02, 0.01)
    assert np.isclose(s.Iy, 0.02 * 0.01**3 / 12) and np.isclose(s.Iz, 0.01 * 0.02**3 / 12)
    # Saint-Venant torsion constants, Timoshenko & Goodier table: beta = 0.141 (1:1),
    # 0.229 (2:1), 0.333 (thin); circle exact
    assert np.isclose(Section.rectangle(1, 1).J, 0.1406, rtol=1e-3)
    assert np.isclose(Section.rectangle(2, 1).J, 0.229 * 2, rtol=2e-3)
    assert np.isclose(Section.rectangle(100, 1).J / 100, (1 - 0.630 / 100) / 3, rtol=1e-3)
    assert np.isclose(Section.circle(2.0).J, np.pi / 2)
    with pytest.raises(InputError, match="Iy"):
        Cable.from_section(np.zeros((1, 4, 3)) + 1, None, MAT, s)


@pytest.mark.parametrize("kwargs,match", [
    (dict(area=-1.0), "area"),
    (dict(area=0.0), "area"),
    (dict(inertia=-1e-8), "inertia"),
    (dict(L=0.0), "L"),
    (dict(L=[1.0, 2.0]), "L"),
    (dict(X0=np.zeros((2, 3, 2))), "X0"),
    (dict(X0=np.zeros((2, 4, 4))), "X0"),
    (dict(quadrature=0), "quadrature"),
    (dict(quadrature=2.5), "quadrature"),
    (dict(material="steel"), "material"),
])
def test_invalid_input_names_the_field(kwargs, match):
    args = dict(X0=np.zeros((1, 4, 2)) + [[0, 0], [1, 0], [1, 0], [1, 0]], L=1.0, material=MAT,
                area=1e-4, inertia=1e-9)
    args.update(kwargs)
    with pytest.raises(InputError, match=match):
        Cable(args.pop("X0"), args.pop("L"), args.pop("material"), args.pop("area"),
              args.pop("inertia"), **args)


def test_zero_length_from_coincident_nodes():
    X0 = np.array([[[0, 0], [1, 0], [0, 0], [1, 0]]], dtype=float)
    with pytest.raises(InputError, match="coincident"):
        Cable(X0, None, MAT, 1e-4, 1e-9)
