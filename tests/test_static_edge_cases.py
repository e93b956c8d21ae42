"""Static solver edge cases (issue 11, part 4), each reproduced on the seed's main first:
small loads, stiff well-posed problems, repeated supports, simple supports on node lists,
and bodies without support."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from ancflex import Material, Model, rectangular_plate, solve_static
from ancflex.constraints.dependency import dependent_rows
from ancflex.elements.cable import Section
from ancflex.errors import ConvergenceError, InputError, ScenarioError, SingularSystemError
from ancflex.mesh.lines import straight_line
from ancflex.scenarios.loader import build_model, parse_scenario
from ancflex.solvers.static import RedundantConstraintWarning, UnsupportedError, equilibrate

STEEL = Material(E=2.1e11, rho=7850.0, nu=0.3)


def beam_cantilever(nel, sec, mat, L=1.0):
    m = Model(3)
    body = m.add_mesh(straight_line(np.zeros(3), [L, 0.0, 0.0], nel, family="beam3d"),
                      material=mat, section=sec)
    m.fix(body.node_set("start"), ("r", "r_x", "r_y", "r_z"))
    return m, body, int(body.node_set("end")[0])


def twist(m, q, node):
    ry = q.reshape(m.nscalar, 3)[m.scalar_index(node, "r_y")]
    return math.atan2(ry[2], ry[1])


@pytest.mark.parametrize("frac", [1e-6, 1e-8, 1e-10])
def test_small_tip_torque_is_not_ignored(frac):
    """10 mm steel beam, 16 elements, T = frac GJ/L: phi = T L / GJ (linear range).  On the
    seed's main the round-off floor of the convergence test swallowed T <= 1e-6 GJ/L and
    the unloaded state came back after 0 iterations with success = True."""
    sec = Section.rectangle(0.01, 0.01)
    m, body, tip = beam_cantilever(16, sec, STEEL)
    GJ = STEEL.G * sec.J
    T = frac * GJ
    for kind in ("r_x", "r_y", "r_z"):          # the rigid-section conjugate of a rotation
        m.add_nodal_moment(tip, 0.5 * np.array([T, 0.0, 0.0]), kind=kind)
    res = solve_static(m, n_steps=1)
    assert res.success and res.iterations[-1] >= 1
    assert twist(m, res.q_final, tip) == pytest.approx(T / GJ, rel=1e-6)


def test_stiff_well_posed_beam_is_not_called_singular():
    """0.1 m x 0.1 m steel beam, 4 elements, tip force: the deflection depends on P/E only,
    so it must equal the E = 1 solution with P/E the same.  The seed's main refused the steel
    case as 'singular tangent' (rcond 1.4e-19 of the unscaled saddle matrix)."""
    sec = Section.rectangle(0.1, 0.1)
    tips = []
    for E in (STEEL.E, 1.0):
        m, body, tip = beam_cantilever(4, sec, Material(E=E, rho=7850.0, nu=0.3))
        m.add_nodal_force(tip, [0.0, 0.0, -1e-5 * E])
        res = solve_static(m, n_steps=1)
        tips.append(m.node_positions(res.q_final, [tip])[0])
    assert np.abs(tips[0] - tips[1]).max() <= 1e-9 * np.abs(tips[1]).max()
    assert abs(tips[0][2]) > 1e-6                           # it did deflect


def test_equilibration_balances_rows():
    rng = np.random.default_rng(3)
    K = rng.standard_normal((6, 6))
    K = K @ K.T * 1e10
    A = np.block([[K, np.eye(6)[:2].T], [np.eye(6)[:2], np.zeros((2, 2))]])
    s = equilibrate(A)
    As = s[:, None] * A * s[None, :]
    rmax = np.abs(As).max(axis=1)                 # was 1 (constraint rows) to ~1e11
    assert rmax.max() <= 1.0 + 1e-12 and rmax.min() > 0.9
    assert np.allclose(As, As.T, rtol=0, atol=1e-12)


# ------------------------------------------------------------------- repeated supports
def plate_scenario(supports: str, p: float = 1.0, n: int = 4) -> dict:
    return parse_scenario({
        "materials": {"steel": {"E": 2.0e11, "rho": 7800.0, "nu": 0.3}},
        "bodies": [{"name": "p", "type": "plate", "material": "steel", "size": [1.0, 1.0],
                    "mesh": [n, n], "thickness": 0.01}],
        "constraints": eval(supports),
        "loads": {"pressure": [{"body": "p", "p": p}]},
    })


SSSS = "[{'type': 'simple_support', 'body': 'p', 'nodes': e} for e in ('edge_x0', 'edge_x1', 'edge_y0', 'edge_y1')]"
BOUNDARY = "[{'type': 'simple_support', 'body': 'p', 'nodes': 'boundary'}]"


def navier_center_deflection(p, D, a=1.0, terms=99):
    w = 0.0
    for mm in range(1, terms + 1, 2):
        for nn in range(1, terms + 1, 2):
            w += (16 * p / (math.pi**6 * D * mm * nn * (mm**2 + nn**2) ** 2)
                  * math.sin(mm * math.pi / 2) * math.sin(nn * math.pi / 2)) * a**4
    return w


def center_deflection(m, res):
    c = m.bodies["p"].node_set("center")
    return (m.node_positions(res.q_final, c) - m.node_positions(m.reference_coordinates(), c))[0, 2]


def test_four_simple_support_edges_solve_with_a_warning():
    """Four simple_support edges fix each corner twice: the repeated rows are dropped with a
    warning naming them, and the centre deflection is Navier's (seed's main: 'singular',
    naming a load factor)."""
    m = build_model(plate_scenario(SSSS))
    # edges y = 0 and y = 1 (r and r_x of 5 nodes) repeat the corner positions of x = 0, 1
    with pytest.warns(RedundantConstraintWarning, match=r"12 constraint row\(s\) repeat.*"
                      r"'constraints\[2\]' \(6 of its 30 rows\), 'constraints\[3\]' \(6 of its 30 rows\).*corner"):
        res = solve_static(m, n_steps=1)
    D = 2.0e11 * 0.01**3 / (12 * (1 - 0.3**2))
    w = center_deflection(m, res)
    assert abs(w / navier_center_deflection(1.0, D) - 1.0) < 5e-3    # 4 x 4 mesh
    assert len(res.stats["dropped_constraint_rows"]) == 4 * 3          # 4 corners x 3 components
    assert res.lam[-1].shape == (m.n_constraints(),)


def test_dependent_rows_of_general_constraints():
    """Coupling rows (two entries each) that repeat others, found by the rank-revealing QR."""
    m = Model(2)
    body = m.add_mesh(straight_line([0.0, 0.0], [1.0, 0.0], 2), material=STEEL,
                      section=Section.circle(0.01))
    a, b = body.node_set("start"), body.node_set("end")
    m.fix(a, ("r",))
    m.couple(a, b, ("r_x",))
    m.couple(b, a, ("r_x",))                      # the same equations, negated
    Cq = m.constraint_jacobian(0.0, m.reference_coordinates())
    assert dependent_rows(Cq).tolist() == [4, 5]
    # and a coordinate-selection matrix: duplicates only
    assert dependent_rows(np.eye(4)[[0, 1, 0, 2, 1]]).tolist() == [2, 4]


def test_conflicting_repeated_supports_are_named():
    m = Model(2)
    body = m.add_mesh(straight_line([0.0, 0.0], [1.0, 0.0], 2), material=STEEL,
                      section=Section.circle(0.01))
    end = body.node_set("end")
    m.fix(body.node_set("start"), ("r", "r_x"), name="clamp")
    m.fix(end, ("r",), [1], name="support A")
    c = m.fix(end, ("r",), [1], name="support B")
    c.values = c.values + 1e-3                    # the same coordinate, another value
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RedundantConstraintWarning)
        with pytest.raises(InputError, match="conflicting constraints: 'support B' row 0"):
            solve_static(m, n_steps=1)


# ------------------------------------------------------- simple supports on node lists
def fixed_coordinates(m):
    return np.sort(np.unique(m.constraint_jacobian(0.0, m.reference_coordinates()).indices))


def test_simple_support_on_the_boundary_keeps_the_edge_tangents():
    """nodes = "boundary" fixes what the four edges fix (positions and the tangents along
    the edges; seed's main: positions only, silently), and solves to Navier."""
    m4, mb = build_model(plate_scenario(SSSS)), build_model(plate_scenario(BOUNDARY))
    assert np.array_equal(fixed_coordinates(m4), fixed_coordinates(mb))
    res = solve_static(mb, n_steps=1)           # no repeated rows: no warning
    D = 2.0e11 * 0.01**3 / (12 * (1 - 0.3**2))
    assert abs(center_deflection(mb, res) / navier_center_deflection(1.0, D) - 1.0) < 5e-3


def test_simple_support_on_a_node_list():
    # nodes 0, 1, 2 run along the edge y = 0 (nodes x fastest): r and r_x there, not r_y
    sc = plate_scenario("[{'type': 'simple_support', 'body': 'p', 'nodes': [0, 1, 2]}]")
    m = build_model(sc)
    got = set(fixed_coordinates(m).tolist())
    want = set(m.dofs([0, 1, 2], ("r", "r_x")).tolist())
    assert got == want
    # an isolated node is no edge: rejected, naming the key and the fix
    sc = plate_scenario("[{'type': 'simple_support', 'body': 'p', 'nodes': [0, 1, 12]}]")
    with pytest.raises(ScenarioError, match=r"constraints\[0\]\.nodes.*\[12\].*'pin'"):
        build_model(sc)
    # on a line body a simple support is a pin
    sc = parse_scenario({
        "model": {"dim": 2}, "materials": {"s": {"E": 1e7, "rho": 1e3}},
        "bodies": [{"name": "c", "type": "cable", "material": "s", "length": 1.0,
                    "elements": 2, "area": 1e-4, "inertia": 1e-9}],
        "constraints": [{"type": "simple_support", "body": "c", "nodes": "ends"}]})
    m = build_model(sc)
    assert set(fixed_coordinates(m).tolist()) == set(m.dofs(m.bodies["c"].node_set("ends"), ("r",)).tolist())


# -------------------------------------------------------------------- free rigid motion
def test_free_body_is_reported_as_unsupported():
    """No support at all: the message says so before any load step (seed's main: 'take more
    load steps' after an overflow warning)."""
    m = Model(3)
    b = m.add_mesh(rectangular_plate(1.0, 1.0, 2, 2), material=Material(1e6, 1000.0, 0.3),
                   thickness=0.01, name="plate")
    m.add_nodal_force(int(b.node_set("corner_11")[0]), [0.0, 0.0, -1.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")                # no overflow warning on the way
        with pytest.raises(UnsupportedError, match="no support: rigid motion is free") as exc:
            solve_static(m, n_steps=1)
    msg = str(exc.value)
    assert "body 'plate': 6 free rigid motions: translation in every direction, rotation about every axis" in msg
    assert "before the first load step" in msg
    assert isinstance(exc.value, ConvergenceError) and isinstance(exc.value, SingularSystemError)


def test_partly_held_bodies():
    # a plate on one pin still turns about it: the free rotations are named
    m = Model(3)
    b = m.add_mesh(rectangular_plate(1.0, 1.0, 2, 2), material=Material(1e6, 1000.0, 0.3),
                   thickness=0.01, name="plate")
    m.fix(b.node_set("corner_00"), ("r",))
    m.add_nodal_force(int(b.node_set("corner_11")[0]), [0.0, 0.0, -1.0])
    with pytest.raises(UnsupportedError, match=r"3 free rigid motions: rotation about every axis through \(0, 0, 0\)"):
        solve_static(m, n_steps=1)
    # the same through a Craig-Bampton reduced system (its basis holds rigid motion exactly)
    from ancflex.reduction import reduce
    red = reduce(m, boundary=["corner_00", "corner_11"], modes=3)
    with pytest.raises(UnsupportedError, match=r"3 free rigid motions: rotation about every axis"):
        solve_static(red, n_steps=1)
    # pinned at two corners it still turns about the line through them
    m.fix(b.node_set("corner_11"), ("r",))
    with pytest.raises(UnsupportedError, match=r"1 free rigid motion: rotation about \(1, 1, 0\) through \(.*\)"):
        solve_static(m, n_steps=1)
    # a spatial cable pinned at both ends: its turn about its own axis moves no coordinate,
    # everything else is held: solves
    m = Model(3)
    c = m.add_mesh(straight_line([0, 0, 0], [1.0, 0, 0], 4), material=Material(1e7, 1000.0),
                   section=Section.circle(0.01), name="string")
    m.fix(c.node_set("ends"), ("r",))
    m.add_nodal_force(int(c.node_set("middle")[0]), [0.0, 0.0, -1e-3])
    res = solve_static(m, n_steps=2)
    assert m.node_positions(res.q_final, c.node_set("middle"))[0, 2] < 0
    # a pinned planar cable (a pendulum) is a mechanism in statics
    m = Model(2)
    c = m.add_mesh(straight_line([0, 0], [1.0, 0], 4), material=Material(1e7, 1000.0),
                   section=Section.circle(0.01), name="pendulum")
    m.fix(c.node_set("start"), ("r",))
    m.set_gravity([0.0, -9.81])
    with pytest.raises(UnsupportedError, match=r"body 'pendulum': 1 free rigid motion: rotation through \(0, 0\)"):
        solve_static(m)
