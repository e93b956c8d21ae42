"""Cables and 24-DOF beams at model level: frequencies, roll-up, elastica, torsion, invariants.

References are computed here from their equations (Euler-Bernoulli ``beta_n L`` of
docs/method.md section 7; the elastica by ``solve_bvp``; torsion and axial bar frequencies), never
pasted as numbers.
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_bvp

from ancflex import Material, Model, modal_analysis, solve_static
from ancflex.elements.cable import Section
from ancflex.mesh import circular_arc, curved_line, net, straight_line

from .conftest import random_rotation

BETA_L = np.array([1.87510, 4.69409, 7.85476, 10.99554])
STEEL = Material(E=2.1e11, rho=7850.0, nu=0.3)
SOFT = Material(E=1.0e7, rho=1000.0, nu=0.3)


# ------------------------------------------------------------------------------ helpers
def cantilever(dim, nel, mat, section, *, family="cable", L=1.0, clamp_axial=True, **params):
    """A straight cantilever along x, clamped at ``start``: returns (model, body)."""
    m = Model(dim)
    body = m.add_mesh(straight_line(np.zeros(dim), L * np.eye(dim)[0], nel, family=family),
                      material=mat, section=section, **params)
    root = body.node_set("start")
    if family == "cable":
        m.fix(root, ("r", "r_x"))
    elif clamp_axial:
        m.fix(root, ("r", "r_x", "r_y", "r_z"))
    else:
        # fix the direction of r_x, not its length (docs/beam3d.md, section 4)
        m.fix(root, ("r", "r_y", "r_z"))
        m.fix(root, ("r_x",), [1, 2])
    return m, body


def section_moment(m, node, moment):
    """A moment on a 24-DOF beam node: ``M/2`` through each of ``r_x, r_y, r_z``.

    For an orthonormal triad turned by ``dtheta`` (``dg_i = dtheta x g_i``) the forces
    ``Q_i = (M/2) x g_i`` do the work ``sum_i Q_i . dg_i = M . dtheta``: the rigid-section
    conjugate of the rotation, whatever the axis of ``M``.
    """
    for kind in ("r_x", "r_y", "r_z"):
        m.add_nodal_moment(node, 0.5 * np.asarray(moment, dtype=float), kind=kind)


def elastica_tip(k):
    """Tip of the inextensible elastica, unit length, dead tip load ``P`` downwards,
    ``k = P L^2 / EI``: ``theta'' = k cos(theta)``, ``theta(0) = 0``, ``theta'(1) = 0``;
    returns ``(x, y)`` of the tip (``y < 0``)."""
    def f(s, y):
        return np.vstack([y[1], k * np.cos(y[0]), np.cos(y[0]), np.sin(y[0])])

    def bc(a, b):
        return np.array([a[0], b[1], a[2], a[3]])
    s = np.linspace(0.0, 1.0, 41)
    y0 = np.zeros((4, s.size))
    y0[2] = s
    sol = solve_bvp(f, bc, s, y0, tol=1e-10, max_nodes=100000)
    assert sol.success, sol.message
    end = sol.sol(1.0)
    return float(end[2]), float(end[3])


def mode_class(m, phi, section):
    """'axial', 'y', 'z' (dominant displacement component) or 'torsion' (positions at rest)."""
    ph = phi.reshape(m.nscalar, m.dim)
    nodes = range(len(m.node_kinds))
    R = ph[[m.scalar_index(n, "r") for n in nodes]]
    rn = np.sum(R**2)
    if "r_y" in m.node_kinds[0]:
        D = ph[[m.scalar_index(n, k) for n in nodes for k in ("r_y", "r_z")]]
        # compare displacement with section rotation times the radius of gyration
        if rn < 1e-6 * np.sum(D**2) * (section.Iy + section.Iz) / section.A:
            return "torsion"
    return ["axial", "y", "z"][int(np.argmax(np.sum(R**2, axis=0)))]


def rigidly_moved(m, R, c):
    Q = m.reference_coordinates().reshape(m.nscalar, m.dim) @ R.T
    for n in range(len(m.node_kinds)):
        Q[m.scalar_index(n, "r")] += c
    return Q.ravel()


def check_tangent(m, q, rng, ncols=10):
    f, K = m.internal_force_and_tangent(q)
    K = K.toarray()
    h = 1e-6
    for j in rng.choice(m.ndof, ncols, replace=False):
        d = np.zeros(m.ndof)
        d[j] = h
        fd = (m.internal_force(q + d) - m.internal_force(q - d)) / (2 * h)
        assert np.abs(fd - K[:, j]).max() < 1e-6 * np.abs(K).max()
    assert np.allclose(K, K.T, atol=1e-9 * np.abs(K).max())
    return f


# ---------------------------------------------------------------------------- frequencies
@pytest.mark.parametrize("dim", [2, 3])
def test_cable_cantilever_frequencies_converge_to_euler_bernoulli(dim):
    sec = Section.circle(0.01)
    m, _ = cantilever(dim, 16, STEEL, sec)
    res = modal_analysis(m, 12)
    EI, rhoA = STEEL.E * sec.Iz, STEEL.rho * sec.A
    exact = BETA_L**2 * math.sqrt(EI / rhoA)
    bending = [w for w, phi in zip(res.omega, res.modes.T) if mode_class(m, phi, sec) != "axial"]
    if dim == 3:   # every bending frequency twice (isotropic section), mode planes arbitrary
        pairs = np.array(bending[:8]).reshape(4, 2)
        assert np.allclose(pairs[:, 0], pairs[:, 1], rtol=1e-9)
        bending = pairs[:, 0]
    err = np.asarray(bending[:4]) / exact - 1
    print(f"\n{dim}D cable, 16 elements: omega / Euler-Bernoulli - 1 =",
          " ".join(f"{e:+.2e}" for e in err))
    assert np.all(np.abs(err) < 5e-3)


def test_beam3d_bending_torsion_axial_frequencies():
    """Slender rectangle (L/h = 83, aspect 1.2): bending in both planes (4 modes each),
    torsion and axial (3 each) within 2 % with 16 elements."""
    L, sec, mat = 1.0, Section.rectangle(0.01, 0.012), STEEL
    m, _ = cantilever(3, 16, mat, sec, family="beam3d", clamp_axial=False)
    res = modal_analysis(m, 50)
    cls = {"axial": [], "y": [], "z": [], "torsion": []}
    for w, phi in zip(res.omega, res.modes.T):
        cls[mode_class(m, phi, sec)].append(w)
    n = np.arange(1, 4)
    E, G, rho = mat.E, mat.G, mat.rho
    ref = {"y": BETA_L**2 * math.sqrt(E * sec.Iz / (rho * sec.A * L**4)),     # y displacement: EIz
           "z": BETA_L**2 * math.sqrt(E * sec.Iy / (rho * sec.A * L**4)),
           "torsion": (2 * n - 1) * math.pi / (2 * L) * math.sqrt(G * sec.J / (rho * (sec.Iy + sec.Iz))),
           "axial": (2 * n - 1) * math.pi / (2 * L) * math.sqrt(E / rho)}
    print("\n24-DOF beam, 16 elements: omega / reference - 1")
    for name, r in ref.items():
        got = np.asarray(cls[name][:r.size])
        assert got.size == r.size, f"only {got.size} {name} modes among the lowest 50"
        err = got / r - 1
        print(f"  {name:8s}", " ".join(f"{e:+.2e}" for e in err))
        assert np.all(np.abs(err) < 0.02)


# ---------------------------------------------------------------------------------- roll-up
def test_planar_cable_rolls_up_under_end_moment():
    L, sec = 1.0, Section.rectangle(0.01, 0.01)
    m, body = cantilever(2, 16, SOFT, sec)
    tip = int(body.node_set("end")[0])
    m.add_nodal_moment(tip, 2 * math.pi * SOFT.E * sec.Iz / L)
    res = solve_static(m, n_steps=20)
    gap = np.linalg.norm(m.node_positions(res.q_final, [tip])[0])
    print(f"\nplanar cable roll-up, 16 elements: |tip - root| / L = {gap / L:.2e}")
    assert gap < 0.01 * L


def test_beam3d_rolls_up_under_end_moment():
    """``M = 2 pi EI/L`` about z, applied as ``M/2`` on each gradient (``section_moment``)."""
    L, sec = 1.0, Section.rectangle(0.01, 0.01)
    m, body = cantilever(3, 16, SOFT, sec, family="beam3d")
    tip = int(body.node_set("end")[0])
    section_moment(m, tip, [0.0, 0.0, 2 * math.pi * SOFT.E * sec.Iz / L])
    res = solve_static(m, n_steps=20)
    q = res.q_final.reshape(m.nscalar, 3)
    gap = np.linalg.norm(q[m.scalar_index(tip, "r")])
    print(f"\n24-DOF beam roll-up, 16 elements: |tip - root| / L = {gap / L:.2e}")
    assert gap < 0.01 * L
    assert abs(q[m.scalar_index(tip, "r")][2]) < 1e-9 * L          # stays in its plane
    rx = np.array([q[m.scalar_index(n, "r_x")] for n in range(17)])
    turn = np.unwrap(np.arctan2(rx[:, 1], rx[:, 0]))[-1]
    print(f"  tip section turned by {turn / (2 * math.pi):.4f} x 2 pi")
    assert turn == pytest.approx(2 * math.pi, rel=1e-2)


def test_beam3d_roll_up_needs_nodal_section_strain():
    """With the section strains of the interpolated directors (``section_strain=
    "interpolated"``) the chord shortening of the rotating linear director locks: 16 elements
    stop far from the circle."""
    L, sec = 1.0, Section.rectangle(0.01, 0.01)
    m, body = cantilever(3, 16, SOFT, sec, family="beam3d", section_strain="interpolated")
    tip = int(body.node_set("end")[0])
    section_moment(m, tip, [0.0, 0.0, 2 * math.pi * SOFT.E * sec.Iz / L])
    res = solve_static(m, n_steps=20)
    gap = np.linalg.norm(m.node_positions(res.q_final, [tip])[0])
    print(f"\ninterpolated section strain: |tip - root| / L = {gap / L:.3f}")
    assert gap > 0.1 * L


# ------------------------------------------------------------------------------ elastica
def tip_force_error(nel, k, mean, L=1.0):
    sec = Section.rectangle(0.01, 0.01)
    EI = SOFT.E * sec.Iz
    m, body = cantilever(2, nel, SOFT, sec, mean_axial_strain=mean)
    tip = int(body.node_set("end")[0])
    m.add_nodal_force(tip, [0.0, -k * EI / L**2])
    res = solve_static(m, n_steps=10)
    x, y = m.node_positions(res.q_final, [tip])[0]
    xe, ye = elastica_tip(k)
    return math.hypot(x - xe * L, y - ye * L) / math.hypot(xe * L - L, ye * L)


@pytest.mark.parametrize("mean", [False, True], ids=["pointwise", "mean-strain"])
def test_large_deflection_cantilever_converges_to_the_elastica(mean):
    """Error of the tip displacement, relative to its size, for P L^2/EI = 1 .. 10."""
    ks = (1.0, 2.0, 5.0, 10.0)
    errs = {nel: [tip_force_error(nel, k, mean) for k in ks] for nel in (4, 8, 16)}
    print(f"\nelastica, {'mean' if mean else 'pointwise'} axial strain, |u - u_elastica| / |u_elastica|")
    print("  elements " + " ".join(f"k={k:<8g}" for k in ks))
    for nel, row in errs.items():
        print(f"  {nel:8d} " + " ".join(f"{e:.2e}  " for e in row))
    assert max(errs[16]) < 5e-3
    assert max(errs[16]) < max(errs[8]) < max(errs[4])


def test_mean_axial_strain_helps_coarse_bending_meshes():
    """Bending-dominated: the mean axial strain removes the spurious axial-bending coupling,
    so 4 elements are 5-10 times more accurate (docs/cable.md)."""
    for k in (1.0, 10.0):
        point, mean = tip_force_error(4, k, False), tip_force_error(4, k, True)
        assert mean < 0.25 * point


# ------------------------------------------------------------------------------- torsion
def tip_twist(m, q, nodes):
    Q = q.reshape(m.nscalar, 3)
    ang = [math.atan2(Q[m.scalar_index(n, "r_y")][2], Q[m.scalar_index(n, "r_y")][1]) for n in nodes]
    return float(np.unwrap(ang)[-1])


@pytest.mark.parametrize("frac, nel, dims", [(1e-3, 8, (0.01, 0.012)), (1.0, 16, (0.01, 0.012)),
                                             (1.0, 32, (0.01, 0.012)), (1.0, 16, (0.004, 0.012))],
                         ids=["small", "turn-16", "turn-32", "turn-strip"])
def test_end_torque_twists_without_bending(frac, nel, dims):
    """``T = frac * 2 pi GJ / L``.  Small twist: ``phi = T L / GJ``.  A full turn: the tip
    stays on the axis; the linear directors turn by ``Delta`` per element with chord
    ``2 sin(Delta/2)``, so the discrete equilibrium is ``sin(Delta) = T (L/n) / GJ`` (2.8 %
    over-twist with 16 elements, 0.7 % with 32).  The 4 x 12 mm strip carries part of its
    stiff bending in the nonlinear excess term (docs/beam3d.md, section 2)."""
    L, sec = 1.0, Section.rectangle(*dims)
    GJ = SOFT.G * sec.J
    T = frac * 2 * math.pi * GJ / L
    m, body = cantilever(3, nel, SOFT, sec, family="beam3d")
    tip = int(body.node_set("end")[0])
    section_moment(m, tip, [T, 0.0, 0.0])
    res = solve_static(m, n_steps=1 if frac < 0.01 else 16)
    nodes = np.arange(nel + 1)
    phi = tip_twist(m, res.q_final, nodes)
    pos = m.node_positions(res.q_final, [tip])[0]
    print(f"\ntorque {frac:g} x 2 pi GJ/L, {nel} elements: phi / (T L/GJ) = {phi / (T * L / GJ):.5f}, "
          f"tip off axis {np.linalg.norm(pos[1:]):.1e}, tip x - L = {pos[0] - L:.1e}")
    assert np.linalg.norm(pos[1:]) < 1e-9 * L
    if frac < 0.01:
        assert phi == pytest.approx(T * L / GJ, rel=1e-3)
    else:
        assert phi == pytest.approx(nel * math.asin(T * L / nel / GJ), rel=1e-3)
        if nel >= 32:
            assert phi == pytest.approx(T * L / GJ, rel=1e-2)
        assert abs(pos[0] - L) < 1e-3 * L


# ---------------------------------------------------------------------------- invariants
def net_model(epc=1):
    m = Model(3)
    body = m.add_mesh(net(8.0, 6.0, 4, 2, elements_per_cell=epc), material=SOFT,
                      area=25e-6, inertia=25e-6**2 / (4 * math.pi))
    return m, body


def test_net_mesh_shares_crossings_and_is_rigid_invariant(rng):
    m, body = net_model(epc=2)
    assert len(body.node_set("crossings")) == 5 * 3
    assert len(m.groups) == 2
    # every crossing is a node of both an x-cable and a y-cable element
    xs = set(m.groups[0].scalar_conn[:, 0] // 3) | set(m.groups[0].scalar_conn[:, 2] // 3)
    ys = set(m.groups[1].scalar_conn[:, 0] // 3) | set(m.groups[1].scalar_conn[:, 2] // 3)
    cr = {m.scalar_index(int(n), "r") // 3 for n in body.node_set("crossings")}
    assert cr <= xs and cr <= ys
    centre = m.node_positions(m.reference_coordinates(), body.node_set("center"))[0]
    assert np.allclose(centre, [4.0, 3.0, 0.0])
    scale = np.abs(m.internal_force(m.reference_coordinates()
                                    + 1e-3 * rng.standard_normal(m.ndof))).max()
    for _ in range(3):
        q = rigidly_moved(m, random_rotation(rng), rng.standard_normal(3))
        assert np.abs(m.internal_force(q)).max() < 1e-10 * scale
    check_tangent(m, m.reference_coordinates() + 0.05 * rng.standard_normal(m.ndof), rng)


@pytest.mark.parametrize("family, params", [("cable", {}), ("cable", {"mean_axial_strain": True}),
                                            ("beam3d", {}),
                                            ("beam3d", {"section_strain": "interpolated"})],
                         ids=["cable", "cable-mean", "beam3d", "beam3d-interpolated"])
def test_curved_mesh_rigid_motion_and_tangent(family, params, rng):
    """Curved reference (45-degree arc): translations give zero force; a rotation gives zero
    nonlinear (axial, shear, section) force; the constant bending part uses the linearised
    curvature, so for a curved reference it is rotation invariant only to first order
    (cable.py, docs/beam3d.md) - measured here and bounded by kappa_0 * angle."""
    m = Model(3)
    sec = Section.rectangle(0.01, 0.01)
    m.add_mesh(circular_arc(8, radius=1.0, angle=45.0, family=family), material=SOFT, section=sec,
               **params)
    q0 = m.reference_coordinates()
    fscale = np.abs(m.internal_force(q0 + 1e-3 * rng.standard_normal(m.ndof))).max()
    q = rigidly_moved(m, np.eye(3), rng.standard_normal(3))
    assert np.abs(m.internal_force(q)).max() < 1e-10 * fscale
    R = random_rotation(rng)
    q = rigidly_moved(m, R, rng.standard_normal(3))
    assert np.abs(m.nonlinear_force(q)).max() < 1e-10 * fscale
    # the constant part: K_c (R - I) q0, zero on the straight limit
    m2 = Model(3)
    m2.add_mesh(straight_line([0, 0, 0], [1, 0, 0], 8, family=family), material=SOFT,
                section=sec, **params)
    q2 = rigidly_moved(m2, R, np.zeros(3))
    assert np.abs(m2.internal_force(q2)).max() < 1e-10 * fscale
    check_tangent(m, q0 + 0.01 * rng.standard_normal(m.ndof), rng)


def test_curved_line_builder_follows_the_curve():
    """A helix: nodes on the curve, unit tangents, element lengths = arc lengths."""
    a, c = 1.0, 0.5
    mesh = curved_line(lambda s: np.array([a * math.cos(s), a * math.sin(s), c * s]),
                       np.linspace(0.0, 2 * math.pi, 17), family="beam3d")
    L = mesh.blocks[0].size
    assert np.allclose(L, 2 * math.pi / 16 * math.hypot(a, c), rtol=1e-9)
    g = mesh.coords[:, 1:4]
    assert np.allclose(np.einsum("nik,njk->nij", g, g), np.eye(3), atol=1e-9)
    arc = circular_arc(8)
    assert np.allclose(arc.positions()[-1], [100 * math.sin(math.pi / 4),
                                             100 * (1 - math.cos(math.pi / 4)), 0.0])
    assert np.allclose(arc.blocks[0].size, 100 * math.pi / 4 / 8)


# ------------------------------------------------------------------------------ scenarios
EXAMPLES = __import__("pathlib").Path(__file__).resolve().parents[1] / "examples"

CABLE = """
[model]
dim = 2
[materials.soft]
E = 1.0e7
rho = 1000.0
[[bodies]]
name = "c"
type = "cable"
material = "soft"
length = 1.0
elements = 4
section = { shape = "rectangle", b = 0.01, h = 0.01 }
[[constraints]]
type = "clamp"
body = "c"
nodes = "start"
"""


@pytest.mark.parametrize("edit,key,msg", [
    (("elements = 4", "elements = 0"), "bodies[0].elements", ">= 1"),
    (("elements = 4", "elements = 4\nelemnts = 3"), "bodies[0].elemnts", "unknown key"),
    (('shape = "rectangle"', 'shape = "oval"'), "bodies[0].section.shape", "one of"),
    (("b = 0.01, h", "d = 0.01, h"), "bodies[0].section.b", "is required"),
    (("b = 0.01, h = 0.01", "b = 0.01, h = 0.01, d = 0.01"), "bodies[0].section.d", "unknown key"),
    (("length = 1.0", "length = 1.0\narea = 1e-4"), "bodies[0].section", "not both"),
    (('section = { shape = "rectangle", b = 0.01, h = 0.01 }', "area = 1e-4"),
     "bodies[0].inertia", "is required"),
    (('section = { shape = "rectangle", b = 0.01, h = 0.01 }', ""), "bodies[0].section", "is required"),
    (('type = "cable"', 'type = "beam3d"'), "bodies[0].type", "3D model"),
    (("length = 1.0", "length = 1.0\ndirection = [0.0, 0.0]"), "bodies[0].direction", "non-zero"),
])
def test_line_body_keys_are_strict(tmp_path, edit, key, msg):
    from ancflex.errors import ScenarioError
    from ancflex.scenarios import build_model, load_scenario
    p = tmp_path / "s.toml"
    p.write_text(CABLE.replace(*edit))
    with pytest.raises(ScenarioError) as err:
        build_model(load_scenario(p))
    assert err.value.key.startswith(key), err.value.key
    assert msg in str(err.value)


def test_spatial_cable_section_must_be_isotropic(tmp_path):
    from ancflex.errors import ScenarioError
    from ancflex.scenarios import load_scenario
    p = tmp_path / "s.toml"
    p.write_text(CABLE.replace("dim = 2", "dim = 3").replace("h = 0.01", "h = 0.02"))
    with pytest.raises(ScenarioError, match="one bending stiffness"):
        load_scenario(p)


def test_example_cable_cantilever_matches_the_elastica():
    from ancflex.scenarios import build_model, load_scenario
    sc = load_scenario(EXAMPLES / "cable_cantilever.toml")
    m = build_model(sc)
    res = solve_static(m, n_steps=sc.static["n_steps"], tol=sc.static["tol"])
    tip = m.node_positions(res.q_final, m.bodies["cable"].node_set("end"))[0]
    xe, ye = elastica_tip(5.0)
    assert math.hypot(tip[0] - xe, tip[1] - ye) < 1e-3 * math.hypot(xe - 1.0, ye)


def test_example_beam_rollup_and_net_run_through_the_cli():
    from click.testing import CliRunner

    from ancflex.cli import main
    res = CliRunner().invoke(main, ["static", str(EXAMPLES / "beam3d_rollup.toml")])
    assert res.exit_code == 0, res.output
    disp = float(res.output.split("largest displacement ")[1].split()[0])
    assert abs(disp - 1.0) < 0.01          # the tip came back to the root
    res = CliRunner().invoke(main, ["check", str(EXAMPLES / "net.toml")])
    assert res.exit_code == 0, res.output
    assert "225 coordinates" in res.output and "40 elements" in res.output


def test_net_with_subdivided_cells_needs_its_unused_gradients_fixed(tmp_path):
    """``elements_per_cell = 2``: fixing ``unused_r_x/unused_r_y`` makes the model regular;
    the net, pinned along its boundary, then sags under a centre load."""
    from ancflex.scenarios import build_model, load_scenario
    text = (EXAMPLES / "net.toml").read_text().replace("elements_per_cell = 1", "elements_per_cell = 2")
    text = text.replace('nodes = "corners"', 'nodes = "boundary"')
    text += "".join(f'\n[[constraints]]\ntype = "fix"\nbody = "net"\nnodes = "unused_{k}"\n'
                    f'kinds = ["{k}"]\n' for k in ("r_x", "r_y"))
    p = tmp_path / "net2.toml"
    p.write_text(text)
    m = build_model(load_scenario(p))
    res = modal_analysis(m, 4)
    assert res.omega[0] > 0.0                  # no zero-stiffness coordinate left
