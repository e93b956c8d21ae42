"""Element-level tests of the 24-DOF ANCF beam (split and continuum formulations)."""
from __future__ import annotations

import numpy as np
import pytest

from ancflex.elements.beam3d import Beam3D, bending_torsion_weights
from ancflex.elements.cable import Section
from ancflex.errors import DimensionError, InputError
from ancflex.materials import Material

MAT = Material(E=2.1e11, rho=7.8e3, nu=0.3)
SECTIONS = {
    "square": Section.rectangle(0.01, 0.01),
    "rect": Section.rectangle(0.01, 0.02),        # triangle inequality violated: excess
    "strip": Section.rectangle(0.0006, 0.02),     # the flipping robot's kind of section
    "circle": Section.circle(0.01),
}
CASES = [("square", {}), ("rect", {}), ("strip", {}), ("circle", {}),
         ("rect", dict(poisson="coupled", shear_interpolation="hermite")),
         ("square", dict(formulation="continuum", poisson="coupled")),
         ("circle", dict(formulation="continuum"))]
CASE_IDS = ["square", "rect", "strip", "circle", "rect-coupled-hermite", "square-continuum",
            "circle-continuum"]


def random_rotation(rng):
    Q, R = np.linalg.qr(rng.standard_normal((3, 3)))
    Q = Q * np.sign(np.diag(R))
    if np.linalg.det(Q) < 0:
        Q[:, 0] *= -1
    return Q


def straight(sec, kw, rng, nel=3, length=1.0):
    d = rng.standard_normal(3)
    p0 = rng.standard_normal(3)
    return Beam3D.straight(p0, p0 + length * d / np.linalg.norm(d), nel, MAT, SECTIONS[sec],
                           y_axis=rng.standard_normal(3), **kw)


def curved(sec, kw, rng, nel=3):
    """A curved, non-orthonormal reference (nodal frames perturbed)."""
    b = straight(sec, kw, rng, nel)
    X0 = b.X0 + 0.1 * rng.standard_normal(b.X0.shape)
    return Beam3D(X0, b.L, MAT, SECTIONS[sec], **kw)


def rigid(X, R, c):
    Y = X @ R.T
    Y[:, [0, 4]] += c
    return Y


def scale(b):
    """Force scale of a unit strain."""
    return MAT.E * b.section.A


@pytest.mark.parametrize("sec,kw", CASES, ids=CASE_IDS)
def test_rigid_motion_gives_zero_force(sec, kw):
    rng = np.random.default_rng(11)
    for b in (straight(sec, kw, rng), curved(sec, kw, rng)):
        R, c = random_rotation(rng), 10 * rng.standard_normal(3)
        X = rigid(b.X0, R, c)
        Q, K = b.nonlinear_force_and_tangent(X)
        assert np.abs(Q).max() <= 1e-10 * scale(b)
        assert np.abs(b.nonlinear_force(X)).max() <= 1e-10 * scale(b)
        assert np.abs(b.strains(X)).max() <= 1e-12
    b = straight(sec, kw, rng)
    R, c = random_rotation(rng), 10 * rng.standard_normal(3)
    d = rigid(b.X0, R, c) - b.X0
    k = b.scalar_stiffness()
    f = np.einsum("eab,ebi->eai", k, d)
    assert np.abs(f).max() <= 1e-10 * max(np.abs(k).max(), 1e-300) * np.abs(d).max()


@pytest.mark.parametrize("sec,kw", CASES, ids=CASE_IDS)
def test_constant_matrices(sec, kw):
    rng = np.random.default_rng(12)
    b = straight(sec, kw, rng)
    k, m = b.scalar_stiffness(), b.scalar_mass()
    expected_rank = 2 * (b.a > 0) + (b.b > 0) + (b.c > 0)
    for e in range(b.nel):
        assert np.array_equal(k[e], k[e].T) or np.allclose(k[e], k[e].T, rtol=0,
                                                          atol=1e-14 * np.abs(k[e]).max())
        assert np.allclose(m[e], m[e].T, rtol=0, atol=1e-14 * np.abs(m[e]).max())
        lm = np.linalg.eigvalsh(m[e])
        assert lm.min() > 0 and lm.min() > 1e-12 * lm.max()
        if expected_rank:
            lk = np.linalg.eigvalsh(k[e])
            assert lk.min() >= -1e-12 * lk.max()
            assert np.sum(lk > 1e-10 * lk.max()) == expected_rank
        # affine fields per component: r(x,y,z) = al + be x + ga y + de z
        al, be, ga, de = rng.standard_normal(4)
        aff = np.array([al, be, ga, de, al + be * b.L[e], be, ga, de])
        assert np.abs(k[e] @ aff).max() <= 1e-12 * max(np.abs(k[e]).max(), 1e-300)
    # mass: total rho A L, rotary inertia rho I L on r_y, r_z
    one = np.array([1, 0, 0, 0, 1, 0, 0, 0.0])
    s = b.section
    assert np.allclose(one @ m @ one, MAT.rho * s.A * b.L, rtol=1e-13)
    assert np.allclose(b.mass_vector() @ one, MAT.rho * s.A * b.L, rtol=1e-13)
    ey = np.array([0, 0, 1, 0, 0, 0, 1, 0.0])
    assert np.allclose(ey @ m @ ey, MAT.rho * s.Iz * b.L, rtol=1e-13)
    if sec == "square" and not kw:   # the a-block is the Euler-Bernoulli Hermite matrix
        L = b.L[0]
        kh = b.a / L**3 * np.array([[12, 6 * L, -12, 6 * L], [6 * L, 4 * L**2, -6 * L, 2 * L**2],
                                    [-12, -6 * L, 12, -6 * L], [6 * L, 2 * L**2, -6 * L, 4 * L**2]])
        assert np.allclose(k[0][np.ix_([0, 1, 4, 5], [0, 1, 4, 5])], kh, rtol=1e-12)


def test_bending_torsion_weights():
    (a, b, c), ex = bending_torsion_weights(3.0, 4.0, 5.0)
    assert np.allclose([a + c, a + b, b + c], [3, 4, 5]) and ex == (0, 0, 0)
    (a, b, c), ex = bending_torsion_weights(10.0, 1.0, 2.0)        # EIy > EIz + GJ
    assert (a, b, c) == (1.0, 0.0, 2.0) and ex == (7.0, 0.0, 0.0)
    (a, b, c), ex = bending_torsion_weights(1.0, 10.0, 2.0)
    assert (a, b, c) == (1.0, 2.0, 0.0) and ex == (0.0, 7.0, 0.0)
    (a, b, c), ex = bending_torsion_weights(1.0, 2.0, 10.0)
    assert (a, b, c) == (0.0, 2.0, 1.0) and ex == (0.0, 0.0, 7.0)
    # which real sections need the excess term (nu = 0.3): square and circle do not
    assert Beam3D.straight([0, 0, 0], [1, 0, 0], 1, MAT, SECTIONS["square"]).excess == (0, 0, 0)
    assert Beam3D.straight([0, 0, 0], [1, 0, 0], 1, MAT, SECTIONS["circle"]).excess == (0, 0, 0)
    assert Beam3D.straight([0, 0, 0], [1, 0, 0], 1, MAT, SECTIONS["strip"]).excess[0] > 0


@pytest.mark.parametrize("sec,kw", CASES, ids=CASE_IDS)
def test_force_and_tangent_match_finite_differences(sec, kw):
    rng = np.random.default_rng(13)
    b = curved(sec, kw, rng, nel=2)
    X = b.X0 + 0.05 * rng.standard_normal(b.X0.shape)
    Q, K = b.nonlinear_force_and_tangent(X)
    assert np.allclose(Q, b.nonlinear_force(X), rtol=1e-13, atol=1e-13 * np.abs(Q).max())
    h = 1e-7
    Qfd = np.zeros_like(X)
    Kfd = np.zeros_like(K)
    for a in range(8):
        for i in range(3):
            Xp, Xm = X.copy(), X.copy()
            Xp[:, a, i] += h
            Xm[:, a, i] -= h
            Qfd[:, a, i] = (b.nonlinear_energy(Xp) - b.nonlinear_energy(Xm)) / (2 * h)
            Kfd[:, :, :, a, i] = (b.nonlinear_force(Xp) - b.nonlinear_force(Xm)) / (2 * h)
    for e in range(b.nel):
        assert np.abs(Q[e] - Qfd[e]).max() <= 1e-6 * np.abs(Q[e]).max()
        assert np.abs(K[e] - Kfd[e]).max() <= 1e-6 * np.abs(K[e]).max()
        Kf = K[e].reshape(24, 24)
        assert np.allclose(Kf, Kf.T, rtol=0, atol=1e-12 * np.abs(Kf).max())


def total_energy(b, X):
    return b.constant_energy(X) + b.nonlinear_energy(X)


def one_element(sec, **kw):
    return Beam3D.straight([0, 0, 0], [0.5, 0, 0], 1, MAT, SECTIONS[sec], **kw)


@pytest.mark.parametrize("sec", list(SECTIONS))
def test_uniform_stretch_gives_exact_end_force(sec):
    b = one_element(sec)
    lam = 1.05
    X = b.X0.copy()
    X[:, [0, 4]] *= lam
    X[:, [1, 5]] *= lam
    eps = 0.5 * (lam**2 - 1)
    Q = b.nonlinear_force(X)
    N = MAT.E * b.section.A * eps * X[0, 1]
    assert np.allclose(Q[0, 4], N, rtol=1e-12) and np.allclose(Q[0, 0], -N, rtol=1e-12)
    assert np.abs(Q[0, [1, 2, 3, 5, 6, 7]]).max() <= 1e-12 * np.abs(N).max()
    assert np.isclose(total_energy(b, X)[0], 0.5 * MAT.E * b.section.A * eps**2 * b.L[0],
                      rtol=1e-12)


def arc_state(L, kappa, axis):
    """Constant curvature about the section's y (axis=1) or z (axis=2) axis, frames rigid."""
    s = np.array([0.0, L])
    th = kappa * s
    bend = 2 if axis == 1 else 1      # direction into which the axis bends
    X = np.zeros((1, 8, 3))
    for n in range(2):
        t = np.zeros(3)
        t[0], t[bend] = np.cos(th[n]), np.sin(th[n])
        p = np.zeros(3)
        p[0], p[bend] = np.sin(th[n]) / kappa, (1 - np.cos(th[n])) / kappa
        nb = np.zeros(3)
        nb[0], nb[bend] = -np.sin(th[n]), np.cos(th[n])
        other = np.zeros(3)
        other[axis] = 1.0
        ry, rz = (other, nb) if axis == 1 else (nb, other)
        X[0, 4 * n:4 * n + 4] = [p, t, ry, rz]
    return X


@pytest.mark.parametrize("sec", list(SECTIONS))
@pytest.mark.parametrize("axis", [1, 2])
def test_constant_curvature_bending_energy(sec, axis):
    L, kappa = 0.5, 1e-3
    b = one_element(sec)
    EI = MAT.E * (b.section.Iy if axis == 1 else b.section.Iz)
    U = total_energy(b, arc_state(L, kappa, axis))[0]
    # O((kappa L)^2) from interpolating the arc; the strip's axial terms add O(A L^2 / I ...)
    assert np.isclose(U, 0.5 * EI * kappa**2 * L, rtol=1e-4), (U, 0.5 * EI * kappa**2 * L)


@pytest.mark.parametrize("sec", list(SECTIONS))
def test_uniform_twist_torsion_energy(sec):
    # small twist: the linearly interpolated frame shortens by (tau L)^2 / 8 mid-element,
    # which stores cross-section strain energy of relative order (EA / GJ) (tau L)^2 L^2 / 64
    L, tau = 0.5, 1e-4
    b = one_element(sec)
    X = b.X0.copy()
    for n, x in enumerate((0.0, L)):
        c, s = np.cos(tau * x), np.sin(tau * x)
        X[0, 4 * n + 2] = [0, c, s]
        X[0, 4 * n + 3] = [0, -s, c]
    GJ = MAT.G * b.section.J
    assert np.isclose(total_energy(b, X)[0], 0.5 * GJ * tau**2 * L, rtol=1e-5)


@pytest.mark.parametrize("sec", ["square", "circle"])
def test_uniform_shear_energy(sec):
    L, gam = 0.5, 1e-4
    b = one_element(sec)
    X = b.X0.copy()
    X[0, [3, 7]] = [gam, 0, 1]        # r_z tilted towards x: gamma_xz = r_x . r_z = gam
    ks = b.section.shear_factor(MAT.nu)
    # cross-section strain E_zz = gam^2/2 is O(gam^2) relative
    assert np.isclose(total_energy(b, X)[0], 0.5 * ks * MAT.G * b.section.A * gam**2 * L,
                      rtol=1e-6)


# ------------------------------------------------------------------ locking, measured
def cantilever_tip(nel, sec, load_dir, *, free_axial_gradient=False, **kw):
    """Linear static tip displacement (unit tip force along ``load_dir``) of a 1 m
    cantilever; node 0 clamped (all 12 coordinates, or all but r_x's axial component)."""
    b = Beam3D.straight([0, 0, 0], [1.0, 0, 0], nel, MAT, SECTIONS[sec], **kw)
    n = 12 * (nel + 1)
    Ke = np.einsum("eab,ij->eaibj", b.scalar_stiffness(), np.eye(3))
    Ke = Ke + b.nonlinear_force_and_tangent(b.X0)[1]
    K = np.zeros((n, n))
    for e in range(nel):
        K[12 * e:12 * e + 24, 12 * e:12 * e + 24] += Ke[e].reshape(24, 24)
    free = np.r_[[3] if free_axial_gradient else [], np.arange(12, n)].astype(int)
    f = np.zeros(n)
    f[12 * nel + load_dir] = 1.0
    u = np.zeros(n)
    u[free] = np.linalg.solve(K[np.ix_(free, free)], f[free])
    return u[12 * nel + load_dir]


def test_shear_and_poisson_locking_measured():
    """Slender cantilever (L/h = 100) under a tip force: deflection / Euler-Bernoulli.

    Remedy (default: split energy, linear shear gradient, decoupled normal strains):
    converges, from above, to Euler-Bernoulli.  Without the shear remedy the element locks
    (25 % too stiff with one element); the continuum formulation with the coupled Hooke
    law locks by the Poisson factor (1+nu)(1-2nu)/(1-nu) = 0.743 and does not converge to it.
    """
    sec = "square"
    EB = 1.0 / (3 * MAT.E * SECTIONS[sec].Iy)
    rows = {}
    variants = {"remedy": {}, "hermite-shear": dict(shear_interpolation="hermite"),
                "continuum-coupled": dict(formulation="continuum", poisson="coupled"),
                "continuum-decoupled": dict(formulation="continuum")}
    for name, kw in variants.items():
        rows[name] = [cantilever_tip(n, sec, 2, **kw) / EB for n in (1, 2, 4, 8)]
        print(name, " ".join(f"{r:.4f}" for r in rows[name]))
    r = rows["remedy"]
    assert all(x > y for x, y in zip(r, r[1:])) and r[-1] > 1.0
    assert abs(r[-1] - 1) < 3e-3 and abs(r[2] - 1) < 1e-2
    # O(h^2) convergence of the remedy
    rate = np.polyfit(np.log([1, 2, 4, 8]), np.log(np.array(r) - 1), 1)[0]
    assert abs(rate + 2) < 0.1
    assert rows["hermite-shear"][0] < 0.8 and rows["hermite-shear"][-1] < 0.997
    lock = (1 + MAT.nu) * (1 - 2 * MAT.nu) / (1 - MAT.nu)
    assert abs(rows["continuum-coupled"][-1] - lock) < 0.01
    assert rows["continuum-decoupled"][-1] > 0.99
    # the rectangle's in-plane (stiff) bending goes partly through the excess term
    EBz = 1.0 / (3 * MAT.E * SECTIONS["rect"].Iy)
    assert abs(cantilever_tip(8, "rect", 2) / EBz - 1) < 1e-2
    EBy = 1.0 / (3 * MAT.E * SECTIONS["rect"].Iz)
    assert abs(cantilever_tip(2, "rect", 1) / EBy - 1) < 1e-3   # all on r_0'': exact


def test_poisson_coupling_locks_axially_at_a_clamped_section():
    """Axial tip force, clamp holding r_y, r_z: decoupled normal strains give EA exactly;
    the coupled Hooke law stiffens the clamped end (the section cannot contract)."""
    u0 = 1.0 / (MAT.E * SECTIONS["square"].A)
    dec = cantilever_tip(1, "square", 0, free_axial_gradient=True)
    cou = cantilever_tip(1, "square", 0, free_axial_gradient=True, poisson="coupled")
    assert np.isclose(dec / u0, 1.0, rtol=1e-9)
    assert cou / u0 < 0.95


# ------------------------------------------------------------------ construction, errors
def test_points_frames_and_constructors():
    b = Beam3D.straight([0, 0, 0], [0, 0, 2.0], 4, MAT, SECTIONS["circle"])
    assert b.nel == 4 and b.ndof == 24 and np.allclose(b.L, 0.5)
    fr = b.X0[0, 1:4]
    assert np.allclose(fr @ fr.T, np.eye(3)) and np.linalg.det(fr) > 0
    P = b.points(b.X0, 3)
    assert P.shape == (4, 3, 3) and np.allclose(P[:, 1, 2], [0.25, 0.75, 1.25, 1.75])
    assert b.frames(b.X0, 3).shape == (4, 3, 2, 3)
    assert Beam3D.from_block(b.X0, b.L, MAT, section=SECTIONS["circle"]).nel == 4


@pytest.mark.parametrize("kwargs,match", [
    (dict(X0=np.zeros((1, 8, 2))), "X0"),
    (dict(X0=np.zeros((1, 4, 3))), "X0"),
    (dict(L=-1.0), "L"),
    (dict(section="round"), "section"),
    (dict(material=None), "material"),
    (dict(formulation="exact"), "formulation"),
    (dict(poisson="none"), "poisson"),
    (dict(shear_interpolation="quadratic"), "shear_interpolation"),
    (dict(formulation="continuum", shear_interpolation="linear"), "shear_interpolation"),
    (dict(quadrature=0), "quadrature"),
])
def test_invalid_input_names_the_field(kwargs, match):
    b = one_element("square")
    args = dict(X0=b.X0, L=b.L, material=MAT, section=SECTIONS["square"])
    args.update(kwargs)
    with pytest.raises(InputError, match=match):
        Beam3D(args.pop("X0"), args.pop("L"), args.pop("material"), args.pop("section"), **args)


def test_section_validation():
    with pytest.raises(InputError, match="b"):
        Section.rectangle(-0.01, 0.01)
    with pytest.raises(InputError, match="diameter"):
        Section.circle(0.0)
    with pytest.raises(InputError, match="A"):
        Section(A=-1, Iy=1, Iz=1, J=1)
    with pytest.raises(DimensionError):
        Beam3D.straight([0, 0], [1, 0], 2, MAT, SECTIONS["square"])


# ------------------------------------------------------------------ model level (issue 11, part 3)
def _cantilever_model(nel, section, mat, clamp_axial=True):
    from ancflex import Model
    from ancflex.mesh import straight_line
    m = Model(3)
    body = m.add_mesh(straight_line([0, 0, 0], [1.0, 0, 0], nel, family="beam3d"), material=mat,
                      section=section)
    root = body.node_set("start")
    if clamp_axial:
        m.fix(root, ("r", "r_x", "r_y", "r_z"))
    else:
        m.fix(root, ("r", "r_y", "r_z"))
        m.fix(root, ("r_x",), [1, 2])
    return m, int(body.node_set("end")[0])


def _tip_twist(m, q, tip, kind):
    g = q.reshape(m.nscalar, 3)[m.scalar_index(tip, kind)]
    return np.arctan2(g[2], g[1]) if kind == "r_y" else np.arctan2(-g[1], g[2])


def test_torsion_of_a_narrow_rectangle_converges_under_refinement():
    """2:1 rectangle (``E Iy > E Iz + G J``: weight ``b = 0``, so ``r_y`` has no torsional
    stiffness of its own).  A torque applied as ``T/2`` on each gradient twists ``r_y`` at the
    loaded node against the section shear alone, over the node's share ``L_e/2`` of one
    element: a local section distortion whose compliance grows as ``1/L_e`` (the ratio grows
    linearly with the element count).  ``Model.add_section_moment`` shares the torque in
    proportion to the stiffness of each gradient (``b : c``): exact at every refinement."""
    from ancflex import solve_static
    mat = Material(E=1.0e7, rho=1000.0, nu=0.3)
    sec = Section.rectangle(0.01, 0.02)
    GJ = mat.G * sec.J
    T = 1e-3 * 2 * np.pi * GJ
    split, equal = [], []
    for nel in (1, 16, 64, 256):
        for kind_of_load, out in (("split", split), ("equal", equal)):
            m, tip = _cantilever_model(nel, sec, mat)
            if kind_of_load == "split":
                m.add_section_moment(tip, [T, 0.0, 0.0])
            else:
                for kind in ("r_x", "r_y", "r_z"):
                    m.add_nodal_moment(tip, [0.5 * T, 0.0, 0.0], kind=kind)
            q = solve_static(m, n_steps=1).q_final
            out.append(_tip_twist(m, q, tip, "r_y") / (T / GJ))
    print("\nphi / (T L / GJ), 1, 16, 64, 256 elements: section split",
          " ".join(f"{r:.6f}" for r in split), "| equal split", " ".join(f"{r:.6f}" for r in equal))
    assert all(abs(r - 1) < 2e-5 for r in split)
    growth = np.array(equal) - 1
    assert growth[-1] > 5e-3 and growth[-1] / growth[-2] == pytest.approx(4.0, rel=0.05)


def test_bending_modes_and_roll_up_converge_at_rate_two():
    """The remaining bending error is the element's: the linearly interpolated directors
    (and the linear shear gradient) make the 24-DOF beam a rate-2 element, whatever the
    plane (the cubic Hermite cable is rate 4).  Cauchy ratios of the 4th bending mode in both
    planes and of the roll-up gap are about 4 (rate 2); docs/beam3d.md lists 8 ... 64."""
    from ancflex import modal_analysis, solve_static
    BETA4 = 10.99554
    sec = Section.rectangle(0.01, 0.012)
    w4 = {"y": [], "z": []}
    for nel in (8, 16, 32):
        m, _ = _cantilever_model(nel, sec, MAT, clamp_axial=False)
        res = modal_analysis(m, 24)
        for plane, I in (("y", sec.Iz), ("z", sec.Iy)):
            ref = BETA4**2 * np.sqrt(MAT.E * I / (MAT.rho * sec.A))
            ws = []
            for w, phi in zip(res.omega, res.modes.T):
                R = phi.reshape(m.nscalar, 3)[[m.scalar_index(n, "r") for n in range(nel + 1)]]
                amp = np.sum(R**2, axis=0)
                if np.argmax(amp) == (1 if plane == "y" else 2) and amp.sum() > 1e-8 * np.sum(phi**2):
                    ws.append(w)
            w4[plane].append(ws[3] / ref - 1)
    for plane, e in w4.items():
        ratio = (e[0] - e[1]) / (e[1] - e[2])
        print(f"\n4th mode, displacement along {plane}: error 8/16/32 elements",
              " ".join(f"{x:+.2e}" for x in e), f"Cauchy ratio {ratio:.2f}")
        assert ratio > 3.0 and abs(e[2]) < 6e-3
    soft = Material(E=1.0e7, rho=1000.0, nu=0.3)
    sq = Section.rectangle(0.01, 0.01)
    gaps = []
    for nel in (8, 16, 32):
        m, tip = _cantilever_model(nel, sq, soft)
        m.add_section_moment(tip, [0.0, 0.0, 2 * np.pi * soft.E * sq.Iz])
        q = solve_static(m, n_steps=20).q_final
        gaps.append(float(np.linalg.norm(m.node_positions(q, [tip])[0])))
    print("roll-up |tip - root| / L, 8/16/32 elements:", " ".join(f"{g:.2e}" for g in gaps))
    assert gaps[0] / gaps[1] > 3.4 and gaps[1] / gaps[2] > 3.4
