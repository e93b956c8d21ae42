"""The robot's library parts on their own (floor contact, limited drive, clamp-and-drive unit,
sampled loop, latch rules) and the robot's scenario file (strict keys, errors naming the
key, the same parameters as the documented defaults)."""
from pathlib import Path

import numpy as np
import pytest

from ancflex import Material, Model
from ancflex.constraints.drives import ClampDrive, DriveLimits, LimitedDrive, quintic_turn
from ancflex.constraints.latch_rules import DelayedRelease, FloorCatch, UprightLock
from ancflex.control.sampled import OutputFeedback, SampledLoop, relative_outputs
from ancflex.elements.cable import Section
from ancflex.errors import InputError, ScenarioError
from ancflex.floor_contact import FloorContact
from ancflex.mesh.lines import straight_line

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "flipping_robot.toml"


def _strip(dim=2, n=4, lying=False):
    m = Model(dim=dim)
    end = [0.35] + [0.0] * (dim - 1) if lying else [0.0] * (dim - 1) + [0.35]
    body = m.add_mesh(straight_line([0.0] * dim, end, n), material=Material(E=110e9, rho=8800.0),
                      name="strip", section=Section.rectangle(6e-4, 6e-4) if dim == 3 else Section.rectangle(6e-4, 0.02))
    m.finalize()
    return m, body


# ----------------------------------------------------------------------------- floor contact
@pytest.mark.parametrize("dim", [2, 3])
def test_floor_contact_jacobians_are_finite_differences(dim):
    """df/dq and df/dv equal central differences of the force, in and out of contact."""
    m, body = _strip(dim, lying=True)          # lying on the floor, nodes a little above/below it
    fc = FloorContact(m, body.nodes, floor=0.0, k=2e3, b=5.0, mu=0.5, v_eps=0.01)
    rng = np.random.default_rng(1)
    q = m.reference_coordinates() + 1e-3 * rng.normal(size=m.ndof)
    v = 0.05 * rng.normal(size=m.ndof)
    N = fc.normal_forces(q, v)
    assert 2 <= np.count_nonzero(N) < N.size             # some nodes touch, some do not
    Jq, Jv = fc.jacobians(0.0, q, v)
    eps = 1e-8
    for J, which in ((Jq, "q"), (Jv, "v")):
        fd = np.zeros((m.ndof, m.ndof))
        for j in range(m.ndof):
            e = np.zeros(m.ndof)
            e[j] = eps
            if which == "q":
                fd[:, j] = (fc.force(0, q + e, v) - fc.force(0, q - e, v)) / (2 * eps)
            else:
                fd[:, j] = (fc.force(0, q, v + e) - fc.force(0, q, v - e)) / (2 * eps)
        assert np.allclose(J.toarray(), fd, rtol=1e-5, atol=1e-4 * max(1.0, np.abs(fd).max()))


def test_floor_never_pulls_and_friction_opposes_sliding():
    m, body = _strip()
    fc = FloorContact(m, body.nodes, floor=0.0, k=2e3, b=5.0, mu=0.5, v_eps=0.01)
    q = m.reference_coordinates()
    iy, ix = m.dofs(body.nodes, ("r",), [1]), m.dofs(body.nodes, ("r",), [0])
    q[iy[0]] = -1e-3                                     # the foot node 1 mm into the floor
    v = np.zeros(m.ndof)
    v[ix[0]] = 0.2                                       # sliding to +x
    f = fc.force(0.0, q, v)
    assert f[iy[0]] == pytest.approx(2e3 * 1e-3)         # N = k p at rest normally
    assert f[ix[0]] == pytest.approx(-0.5 * 2.0 * np.tanh(20.0))   # -mu N tanh(v / v_eps)
    assert np.all(f[iy[1:]] == 0.0)                      # nodes above the floor: no force
    v[iy[0]] = 1.0                                       # leaving fast: 1 - b v < 0, no pull
    assert fc.force(0.0, q, v)[iy[0]] == 0.0


def test_floor_contact_errors_name_the_field():
    m, body = _strip()
    with pytest.raises(InputError, match="'mu'"):
        FloorContact(m, body.nodes, floor=0.0, k=1.0, b=0.0, mu=-1.0, v_eps=0.01)
    with pytest.raises(InputError, match="'v_eps'"):
        FloorContact(m, body.nodes, floor=0.0, k=1.0, b=0.0, mu=0.1, v_eps=0.0)


# ----------------------------------------------------------------------------- drives
def test_drive_limits_reject_bad_values():
    with pytest.raises(InputError, match="'a_max'"):
        DriveLimits(0.1, 1.0, 0.0)
    with pytest.raises(InputError, match="no limits"):
        LimitedDrive("x", 0.0).command_limited(0.0, 1.0, 1e-3)


def test_sampled_loop_holds_limits_and_brakes_to_rest():
    """A law that always asks for +inf acceleration: the loop clips it, the carriage never
    leaves its stroke; braking brings it to rest within v_max / a_max plus one sample."""
    L = DriveLimits(0.05, 0.5, 10.0)
    car = LimitedDrive("c", 0.2, limits=L)
    loop = SampledLoop(500.0)
    ts = loop.sample_times(1.0)
    assert ts.size == 500 and ts[0] == pytest.approx(2e-3) and ts[-1] == pytest.approx(1.0)
    for t in ts[:250]:
        loop.apply(t, None, None, car, lambda t, q, v, x, xd: 1e9)
    ex = car.extremes()
    assert ex["max_abs_excursion_m"] <= L.stroke + 1e-12
    assert ex["max_abs_velocity_m_s"] <= L.v_max + 1e-12
    assert ex["max_abs_acceleration_m_s2"] <= L.a_max + 1e-12
    assert ex["max_abs_excursion_m"] > 0.99 * L.stroke           # it did go to the end stop
    for t in ts[250:]:
        loop.brake(t, car)
    x, v, a = car.state(1.0)
    assert v == pytest.approx(0.0, abs=1e-12) and abs(x - car.home) <= L.stroke + 1e-12


def test_output_feedback_law():
    """a = -K (y - y0) with y = [w, x, w_dot, x_dot] read from the tip and the drive."""
    tip = np.array([0, 1])
    law = OutputFeedback(np.array([1.0, 2.0, 3.0, 4.0]), np.array([0.1, 0.0, 0.0, 0.0]), relative_outputs(tip))
    q = np.array([0.5, 0.3])
    v = np.array([0.2, 0.0])
    x, xd = 0.1, 0.05
    y = np.array([0.5 - 0.1 - 0.1, 0.1, 0.2 - 0.05, 0.05])
    assert law(0.0, q, v, x, xd) == pytest.approx(-(y @ [1.0, 2.0, 3.0, 4.0]))


def test_clamp_drive_wrist_turn_is_rest_to_rest():
    """The wrist turns the locked slope the short way to the target lean, keeps its length,
    and its prescribed velocity is the time derivative of its position (finite differences)."""
    m, body = _strip()
    u = ClampDrive(m, int(body.node_set("start")[0]), "A", DriveLimits(0.1, 1.0, 20.0))
    q = m.reference_coordinates()
    lean = np.radians(60.0)
    q[u.gdofs] = [-np.sin(lean), np.cos(lean)]          # leaning 60 degrees back (-x)
    u.clamp_here(0.0, q)
    assert u.clamp.active and not u.pin.active
    u.start_wrist(0.0, 0.3, 0.0, +1.0)
    r0, v0, a0 = u._motion(0.0)
    r1, v1, a1 = u._motion(0.3)
    assert np.allclose(r1[2:], [0.0, 1.0]) and np.allclose(v0, 0) and np.allclose(v1, 0)
    for t in (0.07, 0.15, 0.22):
        r, v, a = u._motion(t)
        assert np.linalg.norm(r[2:]) == pytest.approx(1.0)
        h = 1e-6
        assert np.allclose(v, (u._motion(t + h)[0] - u._motion(t - h)[0]) / (2 * h), atol=1e-6)
        assert np.allclose(a, (u._motion(t + h)[1] - u._motion(t - h)[1]) / (2 * h), atol=1e-4)
    s, sd, sdd = quintic_turn(0.5, 1.0)
    assert (s, sd, sdd) == pytest.approx((0.5, 1.875, 0.0))


# ----------------------------------------------------------------------------- latch rules
def test_floor_catch_arms_only_after_the_end_was_high_and_only_ahead():
    h = {"y": 0.0, "dx": 1.0}
    fired = []
    rule = FloorCatch(lambda t, q, v: h["y"], lambda t, q, v: fired.append(t), arm_height=0.02,
                      side=1, ahead=lambda t, q, v: h["dx"])
    assert rule.g(0, None, None) > 0                     # on the floor but not armed: no catch
    h["y"] = 0.01
    rule.watch(0, None, None)
    assert not rule.armed
    h["y"] = 0.05
    rule.watch(0, None, None)
    assert rule.armed and rule.g(0, None, None) == 0.05
    h["dx"] = -0.3                                       # behind the reference: ignored
    assert rule.g(0, None, None) == 1.0
    ev = rule.event()
    assert ev.direction == -1 and ev.name == "landing"
    ev.action(1.5, None, None)
    assert fired == [1.5] and not rule.armed            # disarmed by the catch
    with pytest.raises(InputError, match="ahead"):
        FloorCatch(lambda *a: 0.0, lambda *a: None, side=1)


def test_delayed_release_and_upright_lock():
    out = []
    rel = DelayedRelease(0.2, lambda t, q, v: out.append(("rel", t)))
    assert rel.g(5.0, None, None) < 0 and not rel.pending
    rel.schedule(1.0)
    assert rel.g(1.1, None, None) < 0 <= rel.g(1.2, None, None)
    rel.event().action(1.2, None, None)
    assert out == [("rel", 1.2)] and not rel.pending
    ang = {"a": 120.0, "on": True}
    lock = UprightLock(lambda t, q, v: ang["a"], lambda t, q, v: None, enabled=lambda: ang["on"])
    assert lock.g(0, None, None) == 90.0                 # clipped: no crossing at +-180
    ang["a"] = -3.0
    assert lock.g(0, None, None) == -3.0
    ang["on"] = False
    assert lock.g(0, None, None) == 1.0


# ----------------------------------------------------------------------------- the scenario
def test_example_scenario_is_the_documented_default_and_the_builtin_copy():
    from ancflex.reproduce.robot import BUILTIN, FlippingRobot
    assert FlippingRobot.from_scenario(EXAMPLE) == FlippingRobot()
    assert BUILTIN.read_text() == EXAMPLE.read_text()


def _write(tmp_path, old, new):
    text = EXAMPLE.read_text()
    assert old in text, old
    p = tmp_path / "robot.toml"
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize("old,new,key", [
    ("max_flips = 10", "max_flips = 10\nmax_flip = 3", "latch_rules.max_flip"),
    ('new_foot_lock = "wrist"', 'new_foot_lock = "elbow"', "latch_rules.new_foot_lock"),
    ("sample_rate = 500.0", "sample_rate = -5.0", "controller.sample_rate"),
    ("a_max = 20.0", "a_max = 20.0\nv_min = 1.0", "drive_units[0].v_min"),
    ("stroke = 0.1          # m", "stroke = 0.2          # m", "drive_units[1].stroke"),
    ('nodes = "end"', 'nodes = "start"', "drive_units[1].nodes"),
    ('start = "consistent"', 'start = "perturbed"', "dynamics.start"),
    ("friction = 0.5", "friction = -0.5", "floor_contacts[0].friction"),
    ("direction = [0.0, 1.0]", "direction = [1.0, 1.0]", "bodies[0].direction"),
    ("carriage_poles = [1.5, 1.5]", "carriage_poles = [1.5, -1.5]", "controller.carriage_poles"),
    ("time = 0.3", "time = 0.3\nrate = 2.0", "wrist.rate"),
])
def test_scenario_errors_name_the_key(tmp_path, old, new, key):
    from ancflex.reproduce.robot import FlippingRobot
    with pytest.raises(ScenarioError) as exc:
        FlippingRobot.from_scenario(_write(tmp_path, old, new))
    assert exc.value.key == key, str(exc.value)


def test_scenario_maps_onto_the_fields(tmp_path):
    from ancflex.reproduce.robot import FlippingRobot
    p = _write(tmp_path, 'new_foot_lock = "wrist"', 'new_foot_lock = "landing"')
    cfg = FlippingRobot.from_scenario(p, t_end=2.0)
    assert cfg.new_foot_lock == "landing" and cfg.t_end == 2.0 and cfg.a_max == 20.0


def test_run_refuses_the_controlled_scenario():
    from ancflex.scenarios import build_run, load_scenario
    with pytest.raises(ScenarioError, match="reproduce flipping-robot"):
        build_run(load_scenario(EXAMPLE))
    assert build_run(load_scenario(EXAMPLE), controlled_ok=True).model.ndof == 52   # `ancflex check`


def test_floor_contacts_table_builds_a_floor_for_any_scenario(tmp_path):
    """A plain (uncontrolled) scenario with a [[floor_contacts]] entry gets the floor force."""
    from ancflex.scenarios import build_run, load_scenario
    text = EXAMPLE.read_text().split("# clamp-and-drive units")[0]
    p = tmp_path / "floor.toml"
    p.write_text(text)
    run = build_run(load_scenario(p))
    fcs = [f for f in run.model.extra_forces if isinstance(f, FloorContact)]
    assert len(fcs) == 1 and fcs[0].mu == 0.5 and fcs[0].k == 2e3
