"""The seed-hardware strategy parts (issue 12, robot item 2): the minimum-time drive profile,
the sine oscillation, the extremum rule, the strategy's scenario table, and the first second
of the seed-hardware example."""
import math
from pathlib import Path

import numpy as np
import pytest

from ancflex.constraints.drives import DriveLimits, LimitedDrive
from ancflex.constraints.latch_rules import ExtremumLock
from ancflex.control.maneuvers import RestToRestProfile, SineOscillation, profile_extremes
from ancflex.control.sampled import SampledLoop
from ancflex.errors import InputError, ScenarioError

ROOT = Path(__file__).resolve().parents[1]
SEED = ROOT / "examples" / "flipping_robot_seed_hardware.toml"


# ----------------------------------------------------------------------------- drive profiles
@pytest.mark.parametrize("d", [0.2, 0.01, -0.15])
def test_rest_to_rest_move_is_the_minimum_time_one(d):
    """One move: the bang-bang duration is the analytic minimum time (triangle 2 sqrt(d/a),
    trapezoid d/v + v/a), it ends at rest at the target, and |v| <= v, |a| <= a on the way."""
    v, a = 1.0, 20.0
    p = RestToRestProfile(0.5, 0.0, [d], v, a, period=2e-3)
    T = 2.0 * math.sqrt(abs(d) / a) if abs(d) < v * v / a else abs(d) / v + v / a
    assert p.t_end - 0.5 == pytest.approx(T, rel=1e-12)
    assert p.reference(p.t_end) == pytest.approx((d, 0.0), abs=1e-15)
    assert p.x_end == pytest.approx(d, abs=1e-14)
    ext = profile_extremes(p, 0.5, p.t_end)
    assert ext["max_abs_v"] <= v + 1e-12 and ext["max_abs_a"] <= a * (1 + 1e-6)
    # the velocity is the derivative of the position (central differences, off the switches)
    tt = np.linspace(0.5, p.t_end, 97)[1:-1]
    hh = 1e-7
    fd = [(p.reference(t + hh)[0] - p.reference(t - hh)[0]) / (2 * hh) for t in tt]
    assert np.allclose(fd, [p.reference(t)[1] for t in tt], atol=1e-6)


def test_profile_tracked_through_the_limiter_reaches_the_waypoints():
    """A swing over the whole stroke (-0.1 -> +0.1 m) at 0.95 of the limits, run through the
    sampled loop and the drive limiter: the drive follows the reference to within a sample's
    worth, the limits hold, and it ends at rest at the last waypoint."""
    lim = DriveLimits(0.1, 1.0, 20.0)
    car = LimitedDrive("A", 0.0, 0.0, lim)
    loop = SampledLoop(500.0)
    p = RestToRestProfile(0.0, 0.0, [-0.1, 0.1], 0.95, 19.0, period=loop.period)
    err = 0.0
    for t in np.arange(0.0, p.t_end + 0.1, loop.period):
        loop.apply(t, None, None, car, p)
        err = max(err, abs(car.state(t)[0] - p.reference(t)[0]))
    ext = car.extremes()
    assert ext["max_abs_excursion_m"] <= 0.1 + 1e-12
    assert ext["max_abs_velocity_m_s"] <= 1.0 + 1e-12 and ext["max_abs_acceleration_m_s2"] <= 20.0 + 1e-12
    assert err < 0.95 * loop.period       # at most one sample behind at the profile's speed
    x, v, _ = car.state(p.t_end + 0.1)
    assert x == pytest.approx(0.1, abs=1e-9) and v == pytest.approx(0.0, abs=1e-9)


def test_sine_reference_and_bad_profiles():
    s = SineOscillation(1.0, 0.05, 0.02, 3.0, period=2e-3)
    assert s.reference(1.0) == pytest.approx((0.05, 0.02 * 2 * math.pi * 3.0))
    assert s.reference(1.0 + 1.0 / 12.0)[0] == pytest.approx(0.07)       # quarter period: the crest
    with pytest.raises(InputError, match="pause"):
        RestToRestProfile(0.0, 0.0, [0.1], 1.0, 20.0, pauses=[0.1, 0.2], period=2e-3)
    with pytest.raises(InputError, match="positive"):
        RestToRestProfile(0.0, 0.0, [0.1], 0.0, 20.0, period=2e-3)


# ----------------------------------------------------------------------------- the extremum rule
def test_extremum_lock_fires_only_at_a_maximum_above_the_threshold():
    """phi = -30 cos(t) - 10 sin(3 t): its maxima above -5 are the ones the rule may take; it
    becomes ready only while phi rises past the threshold, so g has no jump through zero at
    arming, and g = dphi/dt changes sign exactly at the maximum."""
    phi = lambda t: -30 * math.cos(t) - 10 * math.sin(3 * t)
    dphi = lambda t: 30 * math.sin(t) - 30 * math.cos(3 * t)
    fired = []
    rule = ExtremumLock(lambda t, q, v: phi(t), lambda t, q, v: dphi(t), lambda t, q, v: fired.append(t),
                        threshold=-5.0)
    assert rule.g(0.0, None, None) == 1.0                      # not armed
    rule.arm(0.0)
    ts = np.arange(0.0, 8.0, 1e-3)
    g_prev, t_fire = None, None
    for t in ts:
        rule.watch(t, None, None)
        g = rule.g(t, None, None)
        if g_prev is not None and g_prev > 0 >= g:
            t_fire = t
            break
        g_prev = g
    assert t_fire is not None
    assert dphi(t_fire - 1e-3) > 0 >= dphi(t_fire)              # a maximum ...
    assert phi(t_fire) >= -5.0                                   # ... above the threshold
    # every earlier maximum was below the threshold
    earlier = [t for t in ts[1:] if t < t_fire - 1e-3 and dphi(t - 1e-3) > 0 >= dphi(t)]
    assert all(phi(t) < -5.0 for t in earlier)
    rule.event().action(t_fire, None, None)
    assert fired == [t_fire] and not rule.armed and rule.g(t_fire + 1, None, None) == 1.0
    with pytest.raises(InputError, match="kind"):
        ExtremumLock(phi, dphi, lambda *a: None, kind="saddle")


# ----------------------------------------------------------------------------- the scenario
def test_seed_hardware_scenario_loads_and_names_bad_keys(tmp_path):
    from ancflex.reproduce.robot import FlippingRobot
    from ancflex.reproduce.robot_seed import SeedStrategy
    cfg = FlippingRobot.from_scenario(SEED)
    assert cfg.new_foot_lock == "landing" and cfg.seed_strategy
    import tomllib
    table = tomllib.loads(SEED.read_text())["seed_strategy"]
    assert SeedStrategy.of(cfg.seed_strategy) == SeedStrategy(**table)     # every key maps onto its field
    text = SEED.read_text()
    for old, new, key in (("\n[seed_strategy]", "\n[seed_strategy]\nwrist_time = 0.3", "seed_strategy.wrist_time"),
                          ("\nlatched_law = ", '\nlatched_law = "kick"\nold_law = ', "seed_strategy.latched_law")):
        p = tmp_path / "bad.toml"
        p.write_text(text.replace(old, new, 1))
        with pytest.raises(ScenarioError) as exc:
            FlippingRobot.from_scenario(p)
        assert exc.value.key == key, str(exc.value)
    with pytest.raises(InputError, match="unknown key"):
        SeedStrategy.of({"latched_law": "pump", "gain": 1.0})


def test_seed_strategy_needs_the_landing_lock():
    from ancflex.reproduce.robot import FlippingRobot, build
    with pytest.raises(InputError, match="new_foot_lock"):
        build(FlippingRobot(new_foot_lock="wrist", seed_strategy={}))


def test_seed_hardware_first_second_runs():
    """The first second of the seed-hardware example: the strategy's controller runs, the
    carriage keeps every limit, and the swing grows from the perturbation (growth 4 1/s: the
    peak tip deflection of the last 0.2 s is many times that of the first 0.2 s)."""
    from ancflex.reproduce.robot import FlippingRobot, simulate_robot
    from ancflex.reproduce.robot_seed import SeedHardwareController
    cfg = FlippingRobot.from_scenario(SEED, t_end=1.0)
    m, ctl, body, info, sol, rows = simulate_robot(cfg, progress=False, energy_terms=False)
    assert isinstance(ctl, SeedHardwareController)
    assert sol.success and sol.t[-1] == pytest.approx(1.0)
    ext = ctl.carriages[0].extremes()
    assert ext["max_abs_excursion_m"] <= cfg.stroke + 1e-12
    assert ext["max_abs_velocity_m_s"] <= cfg.v_max + 1e-12
    assert ext["max_abs_acceleration_m_s2"] <= cfg.a_max + 1e-12
    A, B = ctl.units
    w = np.abs(sol.q[:, B.rdofs[0]] - sol.q[:, A.rdofs[0]])
    early, late = w[sol.t < 0.2].max(), w[sol.t > 0.8].max()
    assert late > 10 * early
