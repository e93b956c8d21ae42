"""Curved references (issue 11, part 1): rotation-invariant bending of curved 24-DOF beams and
curved plates; the Bathe-Bolourchi 45-degree bend against Castigliano and Simo & Vu-Quoc."""
from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

from ancflex import Material, Model, solve_static
from ancflex.elements.beam3d import Beam3D
from ancflex.elements.cable import Section
from ancflex.elements.plate import Plate
from ancflex.elements.plate_curvature import CurvedPlate
from ancflex.errors import InputError
from ancflex.loads import LoadWarning
from ancflex.mesh import bathe_bolourchi_arc, cylindrical_panel, rectangular_plate, straight_line

from .conftest import random_rotation

BB_MAT = Material(E=1.0e7, rho=1.0, nu=0.0)
BB_SEC = Section.rectangle(1.0, 1.0)
STEEL = Material(E=2.1e11, rho=7.8e3, nu=0.3)
PLATE_MAT = Material(E=1.0e9, rho=1000.0, nu=0.3)


def beam_from_mesh(mesh, mat, sec, **kw):
    blk = mesh.blocks[0]
    X0 = mesh.coords[np.asarray(blk.nodes)].reshape(len(blk.nodes), 8, 3)
    return Beam3D(X0, blk.size, mat, sec, **kw)


def rigid(X, R, c, position_slots):
    Y = X @ R.T
    Y[:, position_slots] += c
    return Y


# --------------------------------------------------------------------------- beam: invariance
def test_rigidly_rotated_arc_stores_no_elastic_energy(rng):
    """The unloaded 45-degree arc turned rigidly: the seed's constant bending matrix stores
    energy (it is invariant only to first order on a curved reference); the projected
    bending energy is zero to round-off, and so is the elastic force."""
    inv = beam_from_mesh(bathe_bolourchi_arc(16), BB_MAT, BB_SEC)
    seed = beam_from_mesh(bathe_bolourchi_arc(16), BB_MAT, BB_SEC, bending="constant")
    assert inv.curved.all() and inv.projected.all() and not seed.projected.any()
    assert np.abs(inv.scalar_stiffness()).max() == 0.0        # no constant bending left
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)
    rotations = [np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), random_rotation(rng)]
    # energy scale: the arc bent by its own curvature change of 10 %
    X1 = inv.X0.copy()
    X1[:, [2, 6]] += 0.01 * rng.standard_normal((inv.nel, 2, 3))
    scale = (inv.nonlinear_energy(X1)).sum()
    for R in rotations:
        X = rigid(inv.X0, R, rng.standard_normal(3), [0, 4])
        U_seed = (seed.constant_energy(X) + seed.nonlinear_energy(X)).sum()
        U_inv = (inv.constant_energy(X) + inv.nonlinear_energy(X)).sum()
        print(f"\nrigid rotation of the arc: seed bending stores {U_seed:.1f}, invariant {U_inv:.1e}")
        assert U_seed > 1.0
        assert abs(U_inv) < 1e-13 * U_seed
        Q, K = inv.nonlinear_force_and_tangent(X)
        assert np.abs(Q).max() < 1e-9 * BB_MAT.E * BB_SEC.Iy / 100.0**2
        assert np.allclose(Q, inv.nonlinear_force(X), rtol=0, atol=1e-12 * np.abs(K).max())
    assert scale > 0


def test_straight_beams_keep_the_constant_matrix():
    """Straight elements keep the seed's ``k`` exactly (per-element decision), and the
    projected energy's Hessian at a straight reference *is* ``k ⊗ I_3``."""
    kw = dict(y_axis=[0.3, 1.0, -0.2])
    auto = Beam3D.straight([0, 0, 0], [1.0, 2.0, 3.0], 4, STEEL, Section.rectangle(0.01, 0.02), **kw)
    const = Beam3D.straight([0, 0, 0], [1.0, 2.0, 3.0], 4, STEEL, Section.rectangle(0.01, 0.02),
                            bending="constant", **kw)
    inv = Beam3D.straight([0, 0, 0], [1.0, 2.0, 3.0], 4, STEEL, Section.rectangle(0.01, 0.02),
                          bending="invariant", **kw)
    assert not auto.curved.any() and not auto.projected.any()
    assert np.array_equal(auto.scalar_stiffness(), const.scalar_stiffness())
    X = auto.X0 + 1e-3 * np.random.default_rng(3).standard_normal(auto.X0.shape)
    assert np.array_equal(auto.nonlinear_force(X), const.nonlinear_force(X))
    _, Kp = inv._proj.force_and_tangent(inv.X0)
    kk = np.einsum("eab,ij->eaibj", const.scalar_stiffness(), np.eye(3))
    assert np.abs(Kp - kk).max() < 1e-12 * np.abs(kk).max()


@pytest.mark.parametrize("sec", [Section.rectangle(0.01, 0.01), Section.rectangle(0.0006, 0.02)],
                         ids=["square", "strip-excess"])
def test_curved_beam_force_and_tangent_match_finite_differences(sec):
    rng = np.random.default_rng(21)
    b0 = Beam3D.straight([0, 0, 0], [1.0, 0.2, 0.1], 2, STEEL, sec)
    X0 = b0.X0 + 0.1 * rng.standard_normal(b0.X0.shape)        # curved, non-orthonormal
    b = Beam3D(X0, b0.L, STEEL, sec)
    assert b.projected.all()
    X = X0 + 0.05 * rng.standard_normal(X0.shape)
    Q, K = b.nonlinear_force_and_tangent(X)
    h = 1e-7
    for a in range(8):
        for i in range(3):
            Xp, Xm = X.copy(), X.copy()
            Xp[:, a, i] += h
            Xm[:, a, i] -= h
            q_fd = (b.nonlinear_energy(Xp) - b.nonlinear_energy(Xm)) / (2 * h)
            k_fd = (b.nonlinear_force(Xp) - b.nonlinear_force(Xm)) / (2 * h)
            assert np.abs(Q[:, a, i] - q_fd).max() <= 1e-6 * np.abs(Q).max()
            assert np.abs(K[:, :, :, a, i] - k_fd).max() <= 1e-6 * np.abs(K).max()
    Kf = K.reshape(b.nel, 24, 24)
    assert np.allclose(Kf, np.swapaxes(Kf, 1, 2), rtol=0, atol=1e-12 * np.abs(Kf).max())


def test_straightening_an_arc_costs_its_bending_energy():
    """The 45-degree arc (curvature 1/R, in its plane: E Iz) pulled straight with its sections
    kept normal: elastic energy ``E Iz L / (2 R^2)`` (axial strain-free parameterisation)."""
    R, nel = 100.0, 16
    b = beam_from_mesh(bathe_bolourchi_arc(nel), BB_MAT, BB_SEC)
    L = b.L
    s = np.concatenate([[0.0], np.cumsum(L)])
    X = np.zeros_like(b.X0)
    for n in range(2):
        X[:, 4 * n] = np.column_stack([s[n:n + nel], np.zeros(nel), np.zeros(nel)])
        X[:, 4 * n + 1], X[:, 4 * n + 2], X[:, 4 * n + 3] = [1, 0, 0], [0, 1, 0], [0, 0, 1]
    U = (b.constant_energy(X) + b.nonlinear_energy(X)).sum()
    exact = BB_MAT.E * BB_SEC.Iz * L.sum() / (2 * R**2)
    assert U == pytest.approx(exact, rel=1e-3)


# ---------------------------------------------------------------- beam: Bathe-Bolourchi bend
def bb_model(nel, **kw):
    m = Model(3)
    body = m.add_mesh(bathe_bolourchi_arc(nel), material=BB_MAT, section=BB_SEC, **kw)
    m.fix(body.node_set("start"), ("r", "r_x", "r_y", "r_z"))
    return m, int(body.node_set("end")[0])


def castigliano_compliance(R=100.0, EI=BB_MAT.E * BB_SEC.Iy, GJ=BB_MAT.G * BB_SEC.J):
    """Out-of-plane tip compliance of a quarter... 45-degree arc: bending ``P R sin(phi)``,
    torsion ``P R (1 - cos(phi))`` (phi from the tip), shear and axial neglected."""
    th = math.pi / 4
    ib = th / 2 - math.sin(2 * th) / 4
    it = th - 2 * math.sin(th) + th / 2 + math.sin(2 * th) / 4
    return R**3 * (ib / EI + it / GJ)


def test_bathe_bolourchi_linear_compliance_matches_castigliano():
    """Seed's constant bending: 4 % too stiff (the rigid rotation of the sections is
    penalised); invariant bending: Castigliano's value (shear adds ~1e-4 here)."""
    exact = castigliano_compliance()
    out = {}
    for bending in ("constant", "auto"):
        m, tip = bb_model(16, bending=bending)
        P = 1e-3
        m.add_nodal_force(tip, [0.0, 0.0, P])
        res = solve_static(m, n_steps=1)
        out[bending] = m.node_positions(res.q_final, [tip])[0][2] / P
    print(f"\ntip compliance: seed {out['constant']:.4f}, invariant {out['auto']:.4f}, "
          f"Castigliano {exact:.4f}")
    assert out["constant"] < 0.97 * exact
    assert out["auto"] == pytest.approx(exact, rel=1e-3)


#: Simo & Vu-Quoc (1986), tip (x along the initial tangent, y to the centre, z along the load)
SIMO_VU_QUOC = {300: (58.84, 22.33, 40.08), 450: (52.32, 18.62, 48.39), 600: (47.23, 15.79, 53.37)}


def kirchhoff_rod_tip(P, R=100.0, EI=BB_MAT.E * BB_SEC.Iy, GJ=BB_MAT.G * BB_SEC.J):
    """Tip of the inextensible, unshearable (Kirchhoff) rod on the 45-degree arc under the
    dead tip force ``P e_z``: ``r' = Λ e1``, ``Λ' = Λ [K]x``, ``K = K0 + C^-1 Λ^T m``,
    ``m(s) = (r(L) - r(s)) x P e_z`` (the force is the same at every section), ``K0 = e3/R``,
    ``C = diag(GJ, EI, EI)``; shooting on the tip position."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import fsolve
    L = R * math.pi / 4
    C, K0, n = np.array([GJ, EI, EI]), np.array([0.0, 0.0, 1.0 / R]), np.array([0.0, 0.0, P])

    def skew(v):
        return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])

    def shoot(rL):
        def f(s, y):
            Lam = y[3:].reshape(3, 3)
            K = K0 + (Lam.T @ np.cross(rL - y[:3], n)) / C
            return np.concatenate([Lam[:, 0], (Lam @ skew(K)).ravel()])
        sol = solve_ivp(f, (0.0, L), np.r_[np.zeros(3), np.eye(3).ravel()], method="DOP853",
                        rtol=1e-10, atol=1e-10)
        return sol.y[:3, -1] - rL
    return fsolve(shoot, [R * math.sin(math.pi / 4), R * (1 - math.cos(math.pi / 4)), 0.0],
                  xtol=1e-11)


@pytest.mark.parametrize("torsion", ["polar", "saint-venant"])
def test_bathe_bolourchi_bend_large_deflection(torsion):
    """16 elements, tip force up to 600 along z.  ``polar``: the benchmark's customary data
    ``GJ = EI`` (``J = Iy + Iz = 1/6``, as in Simo & Vu-Quoc's table and BeamDyn's input):
    within 1 % of Simo & Vu-Quoc's 8-element tip at P = 300, 450 and 600.  Both torsion
    constants: within 0.15 % of the Kirchhoff rod equations solved here (axial and shear
    strains are ~1e-4 and neglected there).  With Saint-Venant's ``J = 0.1406`` (what
    ``Section.rectangle`` computes) the exact rod tip is 1.5 % lower in y than that table."""
    sec = BB_SEC if torsion == "saint-venant" else dataclasses.replace(BB_SEC, J=2 * BB_SEC.Iy)
    m = Model(3)
    body = m.add_mesh(bathe_bolourchi_arc(16), material=BB_MAT, section=sec)
    m.fix(body.node_set("start"), ("r", "r_x", "r_y", "r_z"))
    tip = int(body.node_set("end")[0])
    m.add_nodal_force(tip, [0.0, 0.0, 600.0])
    res = solve_static(m, n_steps=8)
    seen = set()
    for lf, q in zip(res.load_factor, res.q):
        P = int(round(600 * lf))
        if P in SIMO_VU_QUOC:
            seen.add(P)
            x = m.node_positions(q, [tip])[0]
            rod = kirchhoff_rod_tip(float(P), GJ=BB_MAT.G * sec.J)
            ref = np.array(SIMO_VU_QUOC[P])
            print(f"\n{torsion} J, P = {P}: tip ({x[0]:.2f}, {x[1]:.2f}, {x[2]:.2f}), rod "
                  f"({rod[0]:.2f}, {rod[1]:.2f}, {rod[2]:.2f}), Simo & Vu-Quoc {SIMO_VU_QUOC[P]}; "
                  "vs rod " + " ".join(f"{e:+.2%}" for e in x / rod - 1)
                  + ", vs Simo & Vu-Quoc " + " ".join(f"{e:+.2%}" for e in x / ref - 1))
            assert np.all(np.abs(x / rod - 1) < 1.5e-3)
            if torsion == "polar":
                assert np.all(np.abs(x / ref - 1) < 0.01)
            else:
                assert rod[1] / ref[1] - 1 < -0.009
    assert seen == set(SIMO_VU_QUOC)


# ----------------------------------------------------------------------------- curved plates
def panel_model(nx=4, ny=2, **kw):
    m = Model(3)
    m.add_mesh(cylindrical_panel(1.0, 60.0, 0.5, nx, ny), material=PLATE_MAT, thickness=0.01, **kw)
    return m


def rigidly_moved(m, R, c):
    Q = m.reference_coordinates().reshape(m.nscalar, 3) @ R.T
    for n in range(len(m.node_kinds)):
        Q[m.scalar_index(n, "r")] += c
    return Q.ravel()


def test_cylindrical_panel_is_rotation_invariant(rng):
    inv, seed = panel_model(), panel_model(bending="constant")
    fam = inv.groups[0].family
    assert isinstance(fam, CurvedPlate) and fam.curved.all() and fam.projected.all()
    q0 = inv.reference_coordinates()
    fscale = np.abs(inv.internal_force(q0 + 1e-3 * rng.standard_normal(q0.size))).max()
    for _ in range(2):
        q = rigidly_moved(inv, random_rotation(rng), rng.standard_normal(3))
        v = np.zeros_like(q)
        U_seed, U_inv = seed.energies(q, v)["elastic"], inv.energies(q, v)["elastic"]
        assert U_seed > 1e-3 and abs(U_inv) < 1e-12 * U_seed
        assert np.abs(inv.internal_force(q)).max() < 1e-10 * fscale
        f, K = inv.internal_force_and_tangent(q)
        assert np.abs(f).max() < 1e-10 * fscale


def test_curved_plate_tangent_matches_finite_differences(rng):
    m = panel_model(2, 1)
    q0 = m.reference_coordinates()
    q = q0 + 0.02 * rng.standard_normal(q0.size)
    for dense in (True, False):
        f, K = m.internal_force_and_tangent(q, dense=dense)
        K = K.toarray() if hasattr(K, "toarray") else np.asarray(K)
        assert np.allclose(f, m.internal_force(q), rtol=0, atol=1e-12 * np.abs(f).max())
        h = 1e-6
        for j in rng.choice(q.size, 12, replace=False):
            d = np.zeros(q.size)
            d[j] = h
            fd = (m.internal_force(q + d) - m.internal_force(q - d)) / (2 * h)
            assert np.abs(fd - K[:, j]).max() < 1e-6 * np.abs(K).max()
        assert np.allclose(K, K.T, rtol=0, atol=1e-10 * np.abs(K).max())


def test_flat_plates_keep_the_constant_matrix_and_flattening_a_panel_costs_its_bending():
    m = Model(3)
    m.add_mesh(rectangular_plate(1.0, 0.6, 2, 2), material=PLATE_MAT, thickness=0.01)
    fam = m.groups[0].family
    assert type(fam) is Plate                       # flat meshes: the seed's element
    inv = CurvedPlate(fam.X0, fam.size, PLATE_MAT, 0.01, bending="invariant")
    _, Kp = inv._proj.force_and_tangent(fam.X0)
    kk = np.einsum("eab,ij->eaibj", fam.scalar_stiffness(), np.eye(3))
    assert np.abs(Kp - kk).max() < 1e-12 * np.abs(kk).max()
    # a 30-degree panel of radius 1 pressed flat (arc length kept): D / (2 R^2) x area
    R, ang, W = 1.0, 30.0, 0.3
    for nx in (2, 4):
        m = Model(3)
        m.add_mesh(cylindrical_panel(R, ang, W, nx, 1), material=PLATE_MAT, thickness=0.01)
        flat = rectangular_plate(R * math.radians(ang), W, nx, 1).coords.ravel()
        U = m.energies(flat, np.zeros_like(flat))["elastic"]
        D = m.groups[0].family.D
        assert U == pytest.approx(0.5 * D / R**2 * R * math.radians(ang) * W, rel=1e-4)


# ------------------------------------------------------------------- moments through gradients
def test_moment_along_its_gradient_is_rejected_or_warned():
    sec = Section.rectangle(0.01, 0.01)
    m = Model(3)
    m.add_mesh(straight_line([0, 0, 0], [1, 0, 0], 2, family="beam3d"), material=STEEL, section=sec)
    m.add_nodal_moment(2, [1.0, 0.0, 0.0], kind="r_x")          # a torque through r_x alone
    with pytest.raises(InputError, match="does no work"):
        m.finalize()
    m = Model(3)
    m.add_mesh(straight_line([0, 0, 0], [1, 0, 0], 2, family="beam3d"), material=STEEL, section=sec)
    m.add_nodal_moment(2, [1.0, 1.0, 0.0], kind="r_x")          # the torque part is lost
    with pytest.warns(LoadWarning, match="does no work"):
        m.finalize()
    m = Model(3)
    m.add_mesh(straight_line([0, 0, 0], [1, 0, 0], 2, family="beam3d"), material=STEEL, section=sec)
    loads = m.add_section_moment(2, [1.0, 2.0, 3.0])
    for kind in ("r_x", "r_y", "r_z"):                           # the equal split is fine too
        m.add_nodal_moment(2, [0.5, 0.0, 0.0], kind=kind)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m.finalize()
    # the split does the work M . dtheta for any small rotation of the reference triad
    q0 = m.reference_coordinates()
    dth = np.array([0.3, -0.2, 0.5]) * 1e-7
    g = q0.reshape(m.nscalar, 3)
    work = 0.0
    for ld in loads:
        gi = g[ld.dofs // 3][0]
        work += ld.force(0.0, q0)[ld.dofs] @ np.cross(dth, gi)
    assert work == pytest.approx(np.array([1.0, 2.0, 3.0]) @ dth, rel=1e-12)
    with pytest.raises(InputError, match="24-DOF beam"):
        pm = Model(3)
        pm.add_mesh(rectangular_plate(1.0, 1.0, 1, 1), material=PLATE_MAT, thickness=0.01)
        pm.add_section_moment(0, [1.0, 0.0, 0.0])


def test_curved_beam_can_be_reduced():
    """Curved elements carry no constant bending (``k = 0`` there); Craig-Bampton builds its
    basis from the seed's matrix (``ElementFamily.basis_stiffness``), so a curved body still
    reduces; with every interior mode kept the reduced static answer is the full one."""
    from ancflex.mesh import circular_arc
    from ancflex.reduction import reduce
    m = Model(3)
    body = m.add_mesh(circular_arc(4, radius=1.0, family="beam3d"),
                      material=Material(E=1.0e7, rho=1000.0, nu=0.3),
                      section=Section.rectangle(0.01, 0.01))
    m.fix(body.node_set("start"), ("r", "r_x", "r_y", "r_z"))
    tip = int(body.node_set("end")[0])
    m.add_nodal_force(tip, [0.0, 0.0, 1.0])
    m.finalize()
    assert abs(m.k_scalar).sum() == 0.0 and abs(m.k_basis_scalar).sum() > 0.0
    red = reduce(m, modes=12)                  # 3 interior nodes x 4 kinds: the whole space
    full = solve_static(m, n_steps=1).q_final
    qr = red.expand(solve_static(red, n_steps=1).q_final)
    assert np.abs(qr - full).max() < 1e-6 * np.abs(full - m.reference_coordinates()).max()


def test_scenario_section_moment(tmp_path):
    """``kind = "section"`` in ``[[loads.nodal]]``: one table instead of three, the same
    roll-up as the example's equal split (square section: the shares are equal)."""
    import pathlib

    from ancflex.scenarios import build_model, load_scenario
    text = (pathlib.Path(__file__).resolve().parents[1] / "examples" / "beam3d_rollup.toml").read_text()
    head, _, _ = text.partition("[[loads.nodal]]")
    text = head + ('[[loads.nodal]]\nbody = "beam"\nnodes = "end"\nmoment = [0.0, 0.0, 0.0523598776]\n'
                   'kind = "section"\n\n[static]\nn_steps = 20\ntol = 1e-8\n')
    p = tmp_path / "rollup.toml"
    p.write_text(text)
    m = build_model(load_scenario(p))
    assert len(m.loads) == 2                      # r_x and r_y (r_z is along the moment)
    q = solve_static(m, n_steps=20).q_final
    tip = m.bodies["beam"].node_set("end")[0]
    assert np.linalg.norm(m.node_positions(q, [tip])[0]) < 0.01


def test_moment_added_after_assembly_is_checked_too():
    from ancflex.mesh import straight_line as line
    m = Model(3)
    m.add_mesh(line([0, 0, 0], [1, 0, 0], 2, family="beam3d"), material=STEEL,
               section=Section.rectangle(0.01, 0.01))
    m.finalize()
    m.add_nodal_moment(2, [1.0, 0.0, 0.0], kind="r_x")
    with pytest.raises(InputError, match="does no work"):
        m.external_force(0.0, m.reference_coordinates())


def test_mixed_straight_and_curved_meshes_decide_per_element(rng):
    """A line that runs straight, then bends (and a plate that is flat, then rolls): the
    straight/flat elements keep the constant matrix, the others are projected, and the whole
    body is rigid-motion invariant."""
    from ancflex.mesh import curved_line

    def curve(s):                       # straight for s < 1, then a quarter circle of radius 1
        return (np.array([s, 0.0, 0.0]) if s <= 1.0 else
                np.array([1.0 + math.sin(s - 1.0), 1.0 - math.cos(s - 1.0), 0.0]))

    def deriv(s):
        return (np.array([1.0, 0.0, 0.0]) if s <= 1.0 else
                np.array([math.cos(s - 1.0), math.sin(s - 1.0), 0.0]))
    m = Model(3)
    m.add_mesh(curved_line(curve, np.linspace(0.0, 1.0 + math.pi / 2, 9), derivative=deriv,
                           family="beam3d"), material=STEEL, section=Section.rectangle(0.01, 0.01))
    beam = m.groups[0].family
    ends = np.linspace(0.0, 1.0 + math.pi / 2, 9)[1:]
    assert np.array_equal(beam.projected, ends > 1.0 + 1e-12)
    assert beam.projected.any() and not beam.projected.all()
    # plate: flat for x < 0.4, then a cylinder of radius 0.5
    mesh = rectangular_plate(1.2, 0.3, 6, 1)
    x = mesh.coords[:, 0, 0].copy()
    th = np.clip(x - 0.4, 0.0, None) / 0.5
    mesh.coords[:, 0, 0] = np.where(x <= 0.4, x, 0.4 + 0.5 * np.sin(th))
    mesh.coords[:, 0, 2] = np.where(x <= 0.4, 0.0, 0.5 * (1 - np.cos(th)))
    mesh.coords[:, 1] = np.column_stack([np.cos(th), np.zeros_like(th), np.sin(th)])
    m.add_mesh(mesh, material=PLATE_MAT, thickness=0.01)
    plate = m.groups[1].family
    assert isinstance(plate, CurvedPlate)
    assert np.array_equal(plate.projected, np.arange(6) >= 2)      # element 2 starts at 0.4
    q0 = m.reference_coordinates()
    m.finalize()
    k = m.k_scalar.toarray()
    assert np.abs(k).max() > 0                                  # constant part kept where true
    fscale = np.abs(m.internal_force(q0 + 1e-4 * rng.standard_normal(q0.size))).max()
    q = rigidly_moved(m, random_rotation(rng), rng.standard_normal(3))
    assert np.abs(m.internal_force(q)).max() < 1e-10 * fscale
    # tangent (native plate layout with a subset of projected elements) = finite differences
    q = q0 + 1e-2 * rng.standard_normal(q0.size)
    _, K = m.internal_force_and_tangent(q)
    K = K.toarray() if hasattr(K, "toarray") else np.asarray(K)
    h = 1e-6
    for j in rng.choice(q.size, 10, replace=False):
        d = np.zeros(q.size)
        d[j] = h
        fd = (m.internal_force(q + d) - m.internal_force(q - d)) / (2 * h)
        assert np.abs(fd - K[:, j]).max() < 1e-6 * np.abs(K).max()
