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


# ------------------------------------------------------------- ExactCable (Exudyn's energy)
FORMULATIONS = [(s, c, m) for s in ("green", "engineering") for c in ("linear", "exact")
                for m in (False, True) if (s, c) != ("green", "linear")]
FIDS = [f"{s}-{c}{'-mean' if m else ''}" for s, c, m in FORMULATIONS]


def exact_family(dim, strain, curvature, mean, rng, curved=False):
    if curved:
        X0 = rng.standard_normal((3, 4, dim))
        return Cable(X0, None, MAT, SEC.A, SEC.Iz, strain=strain, curvature=curvature,
                     mean_axial_strain=mean)
    fam = straight_family(dim, mean, rng)
    return Cable(fam.X0, fam.L, MAT, SEC.A, SEC.Iz, strain=strain, curvature=curvature,
                 mean_axial_strain=mean)


def total_force(fam, X):
    """``K_c (q - q0) + Q_nl``: the gradient of the whole elastic energy, per element."""
    return np.einsum("eab,ebi->eai", fam.scalar_stiffness(), X - fam.X0) + fam.nonlinear_force(X)


@pytest.mark.parametrize("strain,curvature,mean", FORMULATIONS, ids=FIDS)
def test_exact_cable_tangent_matches_finite_differences(strain, curvature, mean):
    rng = np.random.default_rng(11)
    for dim, curved in ((2, False), (2, True), (3, False)) + (((3, True),) if curvature == "linear" else ()):
        fam = exact_family(dim, strain, curvature, mean, rng, curved)
        assert type(fam).__name__ == "ExactCable"
        fd_check(fam, fam.X0 + 0.1 * rng.standard_normal(fam.X0.shape))


@pytest.mark.parametrize("strain,curvature,mean", FORMULATIONS, ids=FIDS)
def test_exact_cable_is_rigid_motion_invariant(strain, curvature, mean):
    """The total elastic energy (constant part + remainder) and force vanish under any rigid
    motion, of straight references and, with the exact curvature, of curved planar ones
    (the linear curvature is invariant for straight references only)."""
    rng = np.random.default_rng(12)
    for dim, curved in ((2, False), (3, False)) + (((2, True),) if curvature == "exact" else ()):
        fam = exact_family(dim, strain, curvature, mean, rng, curved)
        R, c = random_rotation(rng, dim), 10 * rng.standard_normal(dim)
        X = rigid(fam.X0, R, c)
        scale = fam.EA.max() + fam.EI.max() / fam.L.min() ** 2
        assert np.abs(total_force(fam, X)).max() <= 1e-9 * scale
        U = fam.constant_energy(X) + fam.nonlinear_energy(X)
        assert np.abs(U).max() <= 1e-9 * scale * fam.L.max()
        # and the constant part alone is what a linear-curvature K_c gives: Q_nl balances it
        if curved and curvature == "exact":
            assert np.abs(fam.constant_energy(X)).max() > 1e-6 * scale * fam.L.max()


@pytest.mark.parametrize("mean", [False, True])
def test_spatial_exact_cable_reduces_to_the_planar_one_in_a_plane(mean):
    """A planar motion of a spatial cable has the planar energy and force: |r_x x r_xx|^2 is
    the square of the planar (signed) cross product."""
    rng = np.random.default_rng(15)
    p2 = exact_family(2, "engineering", "exact", mean, rng)
    X0 = np.concatenate([p2.X0, np.zeros(p2.X0.shape[:2] + (1,))], axis=-1)
    p3 = Cable(X0, p2.L, MAT, SEC.A, SEC.Iz, strain="engineering", curvature="exact",
               mean_axial_strain=mean)
    X2 = p2.X0 + 0.2 * rng.standard_normal(p2.X0.shape)
    X3 = np.concatenate([X2, np.zeros(X2.shape[:2] + (1,))], axis=-1)
    assert np.allclose(p3.nonlinear_energy(X3), p2.nonlinear_energy(X2), rtol=1e-12)
    Q3 = p3.nonlinear_force(X3)
    assert np.allclose(Q3[..., :2], p2.nonlinear_force(X2), rtol=1e-11, atol=1e-9 * np.abs(Q3).max())
    assert np.abs(Q3[..., 2]).max() <= 1e-12 * np.abs(Q3).max()


def test_engineering_strain_in_uniform_stretch():
    """Stretching by lambda: end force EA (lambda - 1) along the cable, energy
    1/2 EA (lambda - 1)^2 L (Green: EA (lambda^2 - 1)/2 * lambda)."""
    rng = np.random.default_rng(13)
    for mean in (False, True):
        fam = exact_family(3, "engineering", "exact", mean, rng)
        lam = 1.3
        X = fam.X0.copy()
        p0 = fam.X0[0, 0]
        X[:, 0::2] = p0 + lam * (fam.X0[:, 0::2] - p0)
        X[:, 1::2] = lam * fam.X0[:, 1::2]
        Q = total_force(fam, X)
        for e in range(fam.nel):
            N = fam.EA[e] * (lam - 1.0) * fam.X0[e, 1]
            assert np.allclose(Q[e, 2], N, rtol=1e-12, atol=0)
            assert np.allclose(Q[e, 0], -N, rtol=1e-12, atol=0)
            assert np.abs(Q[e, 1::2]).max() <= 1e-12 * np.abs(N).max()
        assert np.allclose(fam.nonlinear_energy(X), 0.5 * fam.EA * (lam - 1.0) ** 2 * fam.L,
                           rtol=1e-12)
        assert np.allclose(fam.axial_strain(X), lam - 1.0, rtol=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_exact_curvature_of_an_arc(dim):
    """One element on an arc of curvature kappa (unit tangents at the nodes): the material
    curvature at the bending points converges to kappa at second order in kappa L (Hermite
    interpolation), and the exact bending energy to 1/2 EI kappa^2 L."""
    kappa, errs = 0.8, []
    for L in (0.7, 0.35):
        X0 = np.zeros((1, 4, dim))
        X0[0, 1, 0] = X0[0, 3, 0] = 1.0
        X0[0, 2, 0] = L
        fam = Cable(X0, L, MAT, SEC.A, SEC.Iz, curvature="exact", strain="engineering")
        axial = Cable(X0, L, MAT, SEC.A, SEC.Iz, strain="engineering")   # linear curvature
        X = arc(L, kappa, dim)
        errs.append(np.abs(np.abs(fam.curvature_at_points(X)) / kappa - 1.0).max())
        Ub = fam.constant_energy(X) + fam.nonlinear_energy(X) - axial.nonlinear_energy(X)
        assert np.isclose(Ub[0], 0.5 * MAT.E * SEC.Iz * kappa**2 * L, rtol=1e-3)
    assert errs[0] < 0.02 and errs[0] / errs[1] > 3.5


def test_exact_cable_rolls_up_without_the_compression_floor():
    """An end moment 2 pi EI/L rolls the exact-curvature cable into a closed circle: with
    K = theta' exactly, only the Hermite interpolation of theta is left and the gap converges
    (measured 1.0e-4 at 16 elements, 6.2e-6 at 32), while the linear curvature stops at
    |tip - root| / L = 5.6e-4 and 6.5e-4 (docs/cable.md: its stretch-compression coupling)."""
    from ancflex.mesh.lines import straight_line
    from ancflex.model import Model
    from ancflex.solvers.static import solve_static
    soft = Material(E=1e7, rho=1000.0)
    sec = Section.rectangle(0.01, 0.01)
    gaps = []
    for nel in (16, 32):
        m = Model(2)
        body = m.add_mesh(straight_line([0.0, 0.0], [1.0, 0.0], nel), material=soft,
                          section=sec, strain="engineering", curvature="exact")
        m.fix(body.node_set("start"), ("r", "r_x"))
        tip = int(body.node_set("end")[0])
        m.add_nodal_moment(tip, 2 * np.pi * soft.E * sec.Iz / 1.0)
        res = solve_static(m, n_steps=20)
        gaps.append(np.linalg.norm(m.node_positions(res.q_final, [tip])[0]))
    print(f"\nexact-curvature roll-up |tip - root| / L: 16 el. {gaps[0]:.2e}, 32 el. {gaps[1]:.2e}")
    assert gaps[0] < 2e-4 and gaps[1] < 2e-5


def test_exact_cable_input_errors():
    X0 = np.zeros((1, 4, 2)) + [[0, 0], [1, 0], [1, 0], [1, 0]]
    with pytest.raises(InputError, match="strain"):
        Cable(X0, 1.0, MAT, 1e-4, 1e-9, strain="true")
    with pytest.raises(InputError, match="curvature"):
        Cable(X0, 1.0, MAT, 1e-4, 1e-9, curvature="nonlinear")
    with pytest.raises(InputError, match="bending_quadrature"):
        Cable(X0, 1.0, MAT, 1e-4, 1e-9, bending_quadrature=4)
    # a pre-curved spatial reference has no material frame to measure curvature against
    with pytest.raises(InputError, match="straight reference"):
        Cable(arc(0.5, 1.0, 3), 0.5, MAT, 1e-4, 1e-9, curvature="exact")
    # a subclass of Cable does not silently ignore the options
    class MyCable(Cable):
        pass
    with pytest.raises(InputError, match="ExactCable"):
        MyCable(X0, 1.0, MAT, 1e-4, 1e-9, strain="engineering")
    assert type(Cable(X0, 1.0, MAT, 1e-4, 1e-9)) is Cable


def test_craig_bampton_on_an_exact_cable():
    """The reduction sees only K_c (the linear-curvature part, a Kronecker product): its basis
    keeps rigid motion, the reduced remainder is evaluated in full coordinates (no tensor
    form: Q_nl is not polynomial), and with every mode kept the reduced static solution is
    the full one."""
    from ancflex.mesh.lines import straight_line
    from ancflex.model import Model
    from ancflex.reduction import reduce
    from ancflex.solvers.static import solve_static

    def model():
        m = Model(2)
        body = m.add_mesh(straight_line([0.0, 0.0], [1.2, 0.0], 8), material=Material(E=0.7e6, rho=5540.0),
                          area=0.0018, inertia=1.215e-8, strain="engineering", curvature="exact")
        m.fix(body.node_set("start"), ("r", "r_x"))
        m.add_nodal_force(int(body.node_set("end")[0]), [0.0, -100.0])
        return m, body
    m, body = model()
    red = reduce(m, modes=4)
    # rigid rotation about the root: in the span, no elastic force
    th = 0.9
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    q_rot = (m.reference_coordinates().reshape(-1, 2) @ R.T).ravel()
    assert red.span_residual(q_rot) < 1e-10
    e = red.project(q_rot)
    f = red.internal_force(e)
    assert np.abs(f).max() <= 1e-9 * 0.7e6 * 0.0018
    # the tensor precomputation falls back to the exact full evaluation for this family
    e1 = e + 1e-3 * np.random.default_rng(14).standard_normal(e.size)
    f_full = red.internal_force(e1)
    red.precompute_tensors()
    assert any("ExactCable" in why for _, why in red.nonlinear.fallback)
    assert np.allclose(red.internal_force(e1), f_full, rtol=1e-12, atol=1e-12 * np.abs(f_full).max())
    # every mode kept: the reduced equilibrium is the full one (axial strain up to 16 %)
    full = solve_static(m, n_steps=10)
    m2, _ = model()
    red_all = reduce(m2, modes="all")
    res = solve_static(red_all, n_steps=10)
    q_red = red_all.expand(res.q_final)
    assert np.abs(q_red - full.q_final).max() < 1e-8


PENDULUM = dict(L=1.2, A=0.0018, I=1.215e-8, rho=5540.0, E=0.7e6, g=9.81)


def exudyn_pendulum_tip(nel, h, t_end):
    """Exudyn's ANCFCable2D flexible pendulum (benchmarks/bench_cable_formulations_exudyn.py)."""
    exu = pytest.importorskip("exudyn")
    from exudyn.itemInterface import (
        CoordinateConstraint,
        LoadMassProportional,
        MarkerBodyMass,
        MarkerNodeCoordinate,
        NodePoint2DSlope1,
        NodePointGround,
        ObjectANCFCable2D,
    )
    P = PENDULUM
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    le = P["L"] / nel
    nodes = [mbs.AddNode(NodePoint2DSlope1(referenceCoordinates=[i * le, 0.0, 1.0, 0.0]))
             for i in range(nel + 1)]
    for i in range(nel):
        b = mbs.AddObject(ObjectANCFCable2D(length=le, massPerLength=P["rho"] * P["A"],
                                            bendingStiffness=P["E"] * P["I"],
                                            axialStiffness=P["E"] * P["A"],
                                            nodeNumbers=[nodes[i], nodes[i + 1]]))
        mm = mbs.AddMarker(MarkerBodyMass(bodyNumber=b))
        mbs.AddLoad(LoadMassProportional(markerNumber=mm, loadVector=[0.0, -P["g"], 0.0]))
    ground = mbs.AddNode(NodePointGround(referenceCoordinates=[0.0, 0.0, 0.0]))
    gm = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=ground, coordinate=0))
    for c in range(2):
        mc = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=nodes[0], coordinate=c))
        mbs.AddObject(CoordinateConstraint(markerNumbers=[gm, mc]))
    mbs.Assemble()
    ss = exu.SimulationSettings()
    ti = ss.timeIntegration
    ti.numberOfSteps, ti.endTime = int(round(t_end / h)), t_end
    ti.generalizedAlpha.spectralRadius = 0.8
    ti.newton.relativeTolerance, ti.newton.absoluteTolerance = 1e-8, 1e-10
    ti.verboseMode, ti.adaptiveStep = 0, False
    ss.solution.file.write = False
    ss.parallel.numberOfThreads = 1
    ss.linearSolver.solverType = exu.LinearSolverType.EigenSparse
    assert exu.MainSolverImplicitSecondOrder().SolveSystem(mbs, ss) is not False
    return np.asarray(mbs.GetNodeOutput(nodes[-1], exu.OutputVariableType.Position)[:2])


def test_stretched_pendulum_matches_exudyn_ancfcable2d():
    """The flexible pendulum (chord stretched ~30 %, nodal |r_x| - 1 up to 0.45): with
    Exudyn's energy the tip at t = 1 s agrees with Exudyn's ANCFCable2D (same mesh, same
    generalized-alpha, h = 2e-3 here) to ~1e-4 mm at 8 elements (goal: 1 mm; 16 and 64 in the
    benchmark); the seed's formulation is ~200 mm away."""
    from ancflex.integrate import simulate
    from ancflex.mesh.lines import straight_line
    from ancflex.model import Model
    P, nel, h, t_end = PENDULUM, 8, 2e-3, 1.0      # the benchmark: h = 1e-3
    ref = exudyn_pendulum_tip(nel, h, t_end)
    m = Model(2)
    body = m.add_mesh(straight_line([0.0, 0.0], [P["L"], 0.0], nel),
                      material=Material(E=P["E"], rho=P["rho"]), area=P["A"], inertia=P["I"],
                      strain="engineering", curvature="exact")
    m.fix(body.node_set("start"), ("r",))
    m.set_gravity([0.0, -P["g"]])
    sol = simulate(m, (0.0, t_end), h, rho_inf=0.8, rtol=1e-8, atol=1e-10, progress=False)
    tip = m.node_positions(sol.q[-1], body.node_set("end"))[0]
    print(f"\npendulum tip at 1 s, 8 elements: ancflex {tip}, Exudyn {ref}, "
          f"difference {1e3 * np.linalg.norm(tip - ref):.2e} mm")
    assert np.linalg.norm(tip - ref) < 1e-5          # 0.01 mm; 1 mm is the goal


def test_cable_formulation_scenario_keys(tmp_path):
    from ancflex.errors import ScenarioError
    from ancflex.scenarios.loader import build_model, parse_scenario

    def scenario(**keys):
        body = {"name": "c", "type": "cable", "material": "s", "length": 1.0, "elements": 2,
                "area": 1e-4, "inertia": 1e-9, **keys}
        return parse_scenario({"model": {"dim": 2}, "materials": {"s": {"E": 1e7, "rho": 1e3}},
                               "bodies": [body]})
    fam = build_model(scenario(strain="engineering", curvature="exact",
                               bending_quadrature=4)).groups[0].family
    assert type(fam).__name__ == "ExactCable" and fam.strain == "engineering"
    assert fam.curvature == "exact" and fam.bending_quadrature == 4
    assert type(build_model(scenario()).groups[0].family) is Cable
    with pytest.raises(ScenarioError, match=r"bodies\[0\]\.strain.*'green', 'engineering'"):
        scenario(strain="true")
    with pytest.raises(ScenarioError, match=r"bodies\[0\]\.curvature"):
        scenario(curvature="nonlinear")
    with pytest.raises(ScenarioError, match=r"bodies\[0\]\.bending_quadrature.*curvature = 'exact'"):
        scenario(bending_quadrature=4)
