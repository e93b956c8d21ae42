"""The redesign of the robot's law about a new, leaning foot (issue 12): the static equilibrium
of the strip clamped with a leaning, slightly shortened tangent (as the seed-hardware gait
locks it: |r_x| = 1 - 1.4e-4 from the dynamic state, lean 1.7 deg) is found, the designed
closed loop has its placed poles, and the design is mirror-symmetric in the lean; and the
operating-point search relaxes a start that is not the unloaded equilibrium."""
import math

import numpy as np
import pytest

import ancflex
from ancflex.control import ConstrainedPlant, find_operating_point
from ancflex.errors import ConvergenceError
from ancflex.mesh import straight_line
from ancflex.reproduce.robot import FlippingRobot, build, design_controller, straight_through_foot
from ancflex.solvers import solve_static

pytest.importorskip("control")

#: the stretch of the clamped node's tangent when the seed-hardware gait locks a new foot
SHORT = 1.0 - 1.4e-4


@pytest.fixture(scope="module")
def robot():
    cfg = FlippingRobot()
    m, ctl, body, info = build(cfg)
    return cfg, m, ctl


def _design_leaning(robot, lean_deg, stretch=SHORT):
    """Design about foot A clamped at x = 0 with its tangent leaning ``lean_deg`` (+: +X)."""
    cfg, m, ctl = robot
    A, B = ctl.units
    th = math.radians(lean_deg)
    q = m.reference_coordinates().copy()
    q[A.rdofs] = [0.0, cfg.floor]
    q[A.gdofs] = stretch * np.array([math.sin(th), math.cos(th)])
    q = straight_through_foot(m, A, q)
    for u in (A, B):
        u.release()
    A.clamp_here(1.0, q)
    try:
        return design_controller(cfg, ctl.design_system, m, A, B, t=1.0, q=q), q
    finally:                                   # leave the module fixture as build() made it
        A.release()
        A.clamp_here(0.0, m.reference_coordinates())


def test_straight_start_has_unit_tangents_but_the_clamps(robot):
    """The straight start: positions along the clamp's direction at the reference arclength,
    unit tangents on every node, the clamp's own (short) slope kept on the foot."""
    cfg, m, ctl = robot
    A, _ = ctl.units
    q = m.reference_coordinates().copy()
    g = SHORT * np.array([math.sin(0.03), math.cos(0.03)])
    q[A.gdofs] = g
    qs = straight_through_foot(m, A, q)
    nodes = np.arange(len(m.node_kinds))
    r = qs[m.dofs(nodes, ("r",))].reshape(-1, 2)
    t = qs[m.dofs(nodes, ("r_x",))].reshape(-1, 2)
    assert np.allclose(np.diff(r, axis=0) / cfg.length * cfg.elements, g / SHORT, atol=1e-14)
    assert np.allclose(np.linalg.norm(np.delete(t, A.node, axis=0), axis=1), 1.0, atol=1e-15)
    assert np.array_equal(qs[A.gdofs], g)


@pytest.mark.parametrize("lean", [1.7, 5.0])
def test_redesign_about_a_leaning_short_clamp_places_the_poles(robot, lean):
    """The failing redesigns of the seed-hardware gait (a foot leaning 1.7 deg, its tangent
    locked 1.4e-4 short; the same at 5 deg): the equilibrium is found, the sampled closed loop
    has the first bending pair at +growth_rate and the carriage pair at -1.5 +- 1.5i, every
    other pole is stable; the free end leans with the foot (w > 0) by more than the rigid
    lean (gravity bends it further over)."""
    from .test_robot import assert_poles_placed
    cfg = robot[0]
    d, q = _design_leaning(robot, lean)
    assert_poles_placed(d, cfg)
    assert d.y0[0] > cfg.length * math.sin(math.radians(lean))


def test_lean_alone_barely_changes_the_first_mode(robot):
    """With a unit clamped tangent, leaning the foot 1.7 deg changes the first bending
    frequency under gravity by less than 0.1 % (gravity's moment about the foot is small:
    q L^3 / EI = 1.1 against 7.84 for self-weight buckling), as the upright design gives it."""
    up, _ = _design_leaning(robot, 0.0, stretch=1.0)
    lean, _ = _design_leaning(robot, 1.7, stretch=1.0)
    assert lean.f1_Hz == pytest.approx(up.f1_Hz, rel=1e-3)
    assert up.f1_Hz == pytest.approx(robot[2].designs[0].f1_Hz, rel=1e-9)


def test_redesign_is_mirror_symmetric_in_the_lean(robot):
    """Leaning +1.7 and -1.7 deg (mirror images about the vertical through the foot): the same
    gains and open-loop mode, the equilibrium deflection of the free end opposite."""
    dp, _ = _design_leaning(robot, 1.7)
    dm, _ = _design_leaning(robot, -1.7)
    assert np.allclose(dp.K, dm.K, rtol=1e-6)
    assert dp.omega1 == pytest.approx(dm.omega1, rel=1e-8)
    assert dp.y0[0] == pytest.approx(-dm.y0[0], rel=1e-8)


def test_operating_point_relaxes_a_start_that_is_not_the_unloaded_equilibrium():
    """A cantilever under gravity, started from the reference with its axial gradients 1e-3
    short (an internal force of 3e2 N against a 0.36 N weight): relaxed at load factor 0
    first, it reaches the equilibrium found from the reference (and solve_static's, to their
    convergence levels); without the relaxation, and with no cut of the increment, Newton fails and the
    error names the load factor and the residual history."""
    E, rho, b, h, L = 1.1e11, 8.8e3, 0.02, 6e-4, 0.35
    model = ancflex.Model(2)
    body = model.add_mesh(straight_line([0.0, 0.0], [L, 0.0], 6), name="strip",
                          material=ancflex.Material(E=E, rho=rho), area=b * h, inertia=b * h**3 / 12)
    base = int(body.node_set("start")[0])
    model.fix([base], ("r", "r_x"), name="clamp")
    model.set_gravity([0.0, -9.81])
    plant = ConstrainedPlant(model)
    ref = solve_static(model, n_steps=10).q_final
    q = model.reference_coordinates().copy()
    free = np.setdiff1d(np.arange(len(model.node_kinds)), [base])
    q[model.dofs(free, ("r_x",), [0])] *= 1.0 - 1e-3
    X = plant.state(q)
    op = find_operating_point(plant, x_start=X)
    op0 = find_operating_point(plant)
    assert np.linalg.norm(op.q - op0.q) < 1e-12 * np.linalg.norm(ref)
    assert np.linalg.norm(op.q - ref) < 1e-8 * np.linalg.norm(ref)
    with pytest.raises(ConvergenceError, match=r"load factor 0\.1 .*relative residuals"):
        find_operating_point(plant, x_start=X, relax_start=False, max_cuts=0, max_iter=2)
