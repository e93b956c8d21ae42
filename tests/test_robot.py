"""The flipping-robot example (seed 3(2)): drive limits, C1 drive, self-excitation, the
located landing and the latch, the energy balance."""

import numpy as np
import pytest

from ancflex.reproduce import EXAMPLES
from ancflex.reproduce.robot import (
    Carriage,
    FlippingRobot,
    energy_balance,
    limited_acceleration,
    simulate_robot,
)


def test_registered():
    assert EXAMPLES["flipping-robot"][0] == "ancflex.reproduce.robot"


def test_limited_acceleration_keeps_every_limit_and_c1():
    """Random commands through the limiter: the carriage never leaves its stroke, velocity and
    acceleration limits hold, and position/velocity are continuous at the sample times."""
    rng = np.random.default_rng(0)
    T, stroke, vmax, amax = 2e-3, 0.1, 1.0, 20.0
    car = Carriage("A", 0.0)
    t = 0.0
    for k in range(5000):
        x, v, _ = car.state(t)
        a = limited_acceleration(rng.normal(0.0, 60.0), x, v, T, home=0.0, stroke=stroke,
                                 v_max=vmax, a_max=amax)
        car.command(t, a)
        t += T
    seg = np.array(car.segments)
    assert np.max(np.abs(seg[:, 3])) <= amax + 1e-12
    assert np.max(np.abs(seg[:, 2])) <= vmax + 1e-12
    # within each segment |x| is maximal at an end or where v = 0: check a fine grid
    tt = np.linspace(0.0, t, 200001)
    x, v, a = car.history(tt)
    assert np.max(np.abs(x)) <= stroke + 1e-12
    assert np.max(np.abs(v)) <= vmax + 1e-12
    # C1: the end of each segment equals the start of the next
    for (t0, x0, v0, a0), (t1, x1, v1, _) in zip(seg[:-1], seg[1:]):
        tau = t1 - t0
        assert abs(x0 + v0 * tau + 0.5 * a0 * tau**2 - x1) < 1e-14
        assert abs(v0 + a0 * tau - v1) < 1e-13
    # the limiter did work: the stroke and the velocity limit were reached
    assert np.max(np.abs(x)) > 0.9 * stroke and np.max(np.abs(v)) > 0.9 * vmax


@pytest.fixture(scope="module")
def short_run():
    """A short, strongly excited run: from rest plus a tip velocity perturbation, high gain, so
    the tip lands within about a second (the example's default gain lands after 4 s)."""
    cfg = FlippingRobot(controller="heuristic", gain=40.0, perturbation=0.05, t_end=1.25,
                        latch_delay=0.1, landing_side=0)
    m, ctl, body, info, sol, rows = simulate_robot(cfg, progress=False)
    return cfg, m, ctl, sol, rows


def test_short_run_succeeds(short_run):
    cfg, m, ctl, sol, rows = short_run
    assert sol.success, sol.message
    assert [e["event"] for e in ctl.log][:2] == ["landing", "release"]


def test_drive_within_limits_and_c1_at_samples(short_run):
    cfg, m, ctl, sol, rows = short_run
    T = 1.0 / cfg.sample_rate
    for car in ctl.carriages:
        seg = np.array(car.segments)
        assert np.max(np.abs(seg[:, 3])) <= cfg.a_max + 1e-9
        tt = np.linspace(seg[0, 0], sol.t[-1], 20001)
        x, v, _ = car.history(tt)
        assert np.max(np.abs(x - car.home)) <= cfg.stroke + 1e-12
        assert np.max(np.abs(v)) <= cfg.v_max + 1e-12
        for (t0, x0, v0, a0), (t1, x1, v1, _) in zip(seg[:-1], seg[1:]):
            assert t1 - t0 <= T * (1 + 1e-9)
            assert abs(x0 + v0 * (t1 - t0) + 0.5 * a0 * (t1 - t0) ** 2 - x1) < 1e-13
            assert abs(v0 + a0 * (t1 - t0) - v1) < 1e-12
    # the clamped foot follows its carriage in the discrete solution
    A = ctl.units[0]
    land = ctl.log[0]["t"]
    car = ctl.carriages[0]
    i = sol.t < land
    x, _, _ = car.history(sol.t[i])
    assert np.max(np.abs(sol.q[i, A.rdofs[0]] - x)) < 1e-12


def test_self_excitation_grows_the_tip_amplitude(short_run):
    """Peak tip deflection relative to the carriage over successive 0.15 s windows grows."""
    cfg, m, ctl, sol, rows = short_run
    A, B = ctl.units
    land = ctl.log[0]["t"]
    w = sol.q[:, B.rdofs[0]] - sol.q[:, A.rdofs[0]]
    peaks = []
    for t0 in np.arange(0.0, land - 0.15, 0.15):
        sel = (sol.t >= t0) & (sol.t < t0 + 0.15)
        peaks.append(np.max(np.abs(w[sel])))
    assert len(peaks) >= 4
    assert all(b > 0.95 * a for a, b in zip(peaks[:-1], peaks[1:]))   # grows window by window
    # the perturbation alone (a free vibration at 2.8 Hz) has an amplitude of ~ v0 / omega_1
    free = cfg.perturbation / 17.58
    assert peaks[0] > free and peaks[-1] > 50 * free


def test_landing_located_and_latch_holds(short_run):
    cfg, m, ctl, sol, rows = short_run
    A, B = ctl.units
    ev = next(e for e in sol.events if e.name == "landing")
    i = int(np.argmin(np.abs(sol.t - ev.t)))
    assert abs(sol.t[i] - ev.t) < 1e-12
    assert abs(sol.q[i, B.rdofs[1]] - cfg.floor) < 1e-8           # located to ~1e-9 s
    assert sol.q[i - 1, B.rdofs[1]] > cfg.floor                     # the step before: above
    # inelastic catch: the tip's velocity is zero after the event
    assert np.max(np.abs(sol.v[i, B.rdofs])) < 1e-9
    rel = [e for e in ctl.log if e["event"] == "release"][0]["t"]
    assert rel == pytest.approx(ev.t + cfg.latch_delay, abs=1e-8)
    held = (sol.t >= ev.t) & (sol.t < rel)
    assert held.sum() > 50
    pos = sol.q[i, B.rdofs]
    assert np.max(np.abs(sol.q[held][:, B.rdofs] - pos)) < 1e-9
    # after the release B is the clamped, driven foot: on the floor, following its carriage
    car = ctl.carriages[1]
    after = sol.t > rel
    x, _, _ = car.history(sol.t[after])
    assert np.max(np.abs(sol.q[after, B.rdofs[0]] - x)) < 1e-12
    assert np.max(np.abs(sol.q[after, B.rdofs[1]] - pos[1])) < 1e-12


def test_energy_balance(short_run):
    """E(T) - E(0) = drive work + structural + drag/floor + impact jumps, to 2 % of the work
    terms (the rest is the integrator's numerical dissipation and the trapezoidal quadrature
    of the powers with the 1 ms step)."""
    cfg, m, ctl, sol, rows = short_run
    eb = energy_balance(m, sol, rows)
    assert eb["work_constraints_drive"] > 0.1            # the drive pumped energy in
    assert eb["dissipated_structural"] > 0
    assert eb["impact_jumps"] < 0                          # inelastic catch loses energy
    assert abs(eb["residual_relative"]) < 0.02, eb


# ----------------------------------------------------------------------------- the designed law
@pytest.fixture(scope="module")
def design():
    from ancflex.reproduce.robot import build
    cfg = FlippingRobot()
    m, ctl, body, info = build(cfg)
    return cfg, m, ctl, info


def test_linear_model_matches_the_full_model(design):
    """Reduced (14 DOF, 22 states) linear model about the upright equilibrium under gravity:
    first mode = the full plant's to 1e-4; damping ratio = the Rayleigh beta's at that mode."""
    from ancflex.control import find_operating_point, linearize
    from ancflex.reproduce.robot import design_plant
    cfg, m, ctl, info = design
    d = ctl.designs[0]
    assert d.n_reduced == 14 and d.n_states == 22
    A, B = ctl.units
    full = design_plant(m, m, A, B)
    ev = np.linalg.eigvals(linearize(full, find_operating_point(full)).A)
    w1 = ev[ev.imag > 1e-6][np.argmin(np.abs(ev[ev.imag > 1e-6]))]
    assert abs(d.omega1) == pytest.approx(abs(w1), rel=1e-4)
    assert d.f1_Hz == pytest.approx(2.590, abs=2e-3)            # gravity: 2.797 Hz -> 2.590 Hz
    # D = beta K_c: zeta = beta (phi' K_c phi) / (2 omega) ~ zeta_1 * omega_c / omega (gravity)
    assert d.zeta1 == pytest.approx(cfg.damping_ratio * info["f1_model_Hz"] / d.f1_Hz, rel=2e-3)


def test_designed_poles_are_placed(design):
    """The sampled (ZOH 500 Hz) closed loop has the first pair at +growth_rate and the carriage
    pair at -1.5 +- 1.5i; every other pole is stable."""
    cfg, m, ctl, info = design
    assert_poles_placed(ctl.designs[0], cfg)


def assert_poles_placed(d, cfg):
    """The first pair at +growth_rate, the carriage pair at the carriage poles (1e-7), every
    other pole of the sampled closed loop stable."""
    from ancflex.control.design import closed_loop_poles
    p = closed_loop_poles(d.lin.to_control(), d.K[None, :], dt=1.0 / cfg.sample_rate)
    for t in (complex(cfg.growth_rate, d.omega1.imag), complex(-cfg.carriage_poles[0], cfg.carriage_poles[1])):
        assert np.min(np.abs(p - t)) < 1e-7
    placed = np.r_[d.design.targets, d.design.targets.conj()]
    rest = p[np.min(np.abs(p[:, None] - placed[None, :]), axis=1) > 1e-6]
    assert rest.size == p.size - 4 and np.all(rest.real < 0)


@pytest.mark.parametrize("reduced", [False, True])
def test_nonlinear_growth_rate_is_the_designed_one(reduced):
    """Nonlinear full (DAE, 52 coordinates) and reduced (14) runs under the designed law: the
    tip-deflection envelope grows at the designed rate (1.5 1/s) within 3 % while small."""
    from ancflex.control.design import growth_rate
    cfg = FlippingRobot(t_end=1.2)
    m, ctl, body, info, sol, rows = simulate_robot(cfg, progress=False, energy_terms=False,
                                                   reduced=reduced)
    q = ctl.design_system.expand(sol.q) if reduced else sol.q
    A, B = ctl.units
    w = q[:, B.rdofs[0]] - q[:, A.rdofs[0]]
    r, tp, pk = growth_rate(sol.t, w, 0.2, 1.2, 1.0 / ctl.designs[0].f1_Hz)
    assert r == pytest.approx(cfg.growth_rate, rel=0.03)


# ----------------------------------------------------------------------------- repeated flips
@pytest.fixture(scope="module")
def walking():
    """The default mechanism (wrist turns the new foot upright, designed law redesigned
    there), with a faster designed growth (4 1/s instead of 1.5) so two flips fit in 3.25 s."""
    from ancflex.reproduce.robot import wrist_report
    cfg = FlippingRobot(growth_rate=4.0, t_end=3.25)
    assert cfg.new_foot_lock == "wrist" and cfg.landing_side == 1
    m, ctl, body, info, sol, rows = simulate_robot(cfg, progress=False)
    return cfg, m, ctl, sol, rows, wrist_report(ctl, rows, cfg)


def test_two_located_landings_ahead_of_the_previous_foot(walking):
    cfg, m, ctl, sol, rows, wrist = walking
    assert sol.success, sol.message
    lands = [e for e in ctl.log if e["event"] == "landing"]
    assert len(lands) >= 2, ctl.log
    feet = [0.0]
    for k, e in enumerate(lands):
        unit = next(u for u in ctl.units if u.name == e["unit"])
        # the landing is located: the landing end is on the floor at the event time
        i = int(np.argmin(np.abs(sol.t - e["t"])))
        assert abs(sol.t[i] - e["t"]) < 1e-12
        assert abs(sol.q[i, unit.rdofs[1]] - cfg.floor) < 1e-8
        assert sol.q[i - 1, unit.rdofs[1]] > cfg.floor
        # ahead of the previous foot (where it was released / started), by most of a length
        assert e["tip"][0] - feet[-1] > 0.2, (k, e, feet)
        feet.append(e["tip"][0])
    assert feet[2] > 0.5                     # two flips: more than 0.5 m forward
    # every wrist turn ends upright, rest to rest, at a moderate torque and rate
    ends = [e for e in ctl.log if e["event"] == "wrist"]
    assert ends and all(abs(e["lean_deg"] - cfg.wrist_lean_deg) < 1e-6 for e in ends)
    for turn in wrist["turns"]:
        assert 0.0 < turn["peak_abs_torque_Nm"] < 1.0
        assert turn["peak_rate_rad_s"] < 10.0


def test_walking_run_keeps_limits_and_energy(walking):
    cfg, m, ctl, sol, rows, wrist = walking
    for car in ctl.carriages:
        seg = np.array(car.segments)
        assert np.max(np.abs(seg[:, 3])) <= cfg.a_max + 1e-9
        tt = np.linspace(seg[0, 0], sol.t[-1], 20001)
        x, v, _ = car.history(tt)
        assert np.max(np.abs(x - car.home)) <= cfg.stroke + 1e-12
        assert np.max(np.abs(v)) <= cfg.v_max + 1e-12
    assert np.max(sol.energy) < 1.0          # no integrator spike (cf. docs/robot.md)
    eb = energy_balance(m, sol, rows)
    assert abs(eb["residual_relative"]) < 0.02, eb


@pytest.fixture(scope="module")
def walking_recorded():
    """The walking run with the step control the reference was recorded with: the step doubled
    back after every 4 good steps (``regrow_check=False``; the default checks a local error
    estimate first since issue 12 and moves this run's first landing by 3e-6 s)."""
    from ancflex.reproduce.robot import wrist_report
    cfg = FlippingRobot(growth_rate=4.0, t_end=3.25)
    m, ctl, body, info, sol, rows = simulate_robot(cfg, progress=False,
                                                   integrator_options={"regrow_check": False})
    return cfg, m, ctl, sol, rows, wrist_report(ctl, rows, cfg)


def test_walking_run_is_the_one_before_the_refactoring(walking_recorded):
    """The robot built from the library parts (constraints/drives, floor_contact,
    control/sampled, constraints/latch_rules) and read from examples/flipping_robot.toml
    reproduces the run of the monolithic robot.py it replaced (commit 6881795, reference in
    tests/data): the same events at the same times (event location 1e-9 s), the same
    landing points, final positions and energy terms to round-off."""
    import json
    from pathlib import Path
    root = Path(__file__).resolve().parent
    ref = json.loads((root / "data" / "robot_walking_reference.json").read_text())
    cfg, m, ctl, sol, rows, wrist = walking_recorded
    assert FlippingRobot.from_scenario(root.parent / "examples" / "flipping_robot.toml",
                                       **ref["config"]) == cfg
    assert [e["event"] for e in ctl.log] == [e["event"] for e in ref["events"]]
    for e, r in zip(ctl.log, ref["events"]):
        assert e["t"] == pytest.approx(r["t"], abs=1e-8)
        for k, val in r.items():
            if isinstance(val, list):            # positions
                assert np.allclose(e[k], val, atol=1e-8), (k, e, r)
            elif isinstance(val, str):           # unit names
                assert e[k] == val, (k, e, r)
            elif k != "t":                       # angles [deg]
                assert e[k] == pytest.approx(val, abs=1e-6), (k, e, r)
    A, B = ctl.units
    assert np.allclose(sol.q[-1, A.rdofs], ref["final_A"], atol=1e-7)
    assert np.allclose(sol.q[-1, B.rdofs], ref["final_B"], atol=1e-7)
    eb = energy_balance(m, sol, rows)
    for k in ("delta_energy", "work_constraints_drive", "dissipated_structural", "work_drag_and_floor",
              "impact_jumps"):
        assert eb[k] == pytest.approx(ref["energy_balance"][k], rel=1e-6, abs=1e-9), k


def test_reduced_robot_beside_the_full_one_while_small(tmp_path):
    """``compare_reduced`` (the ``--compare-reduced`` option): the Craig-Bampton robot in the
    same closed loop.  While the swing is small (first 0.5 s, |w| < 2 cm) the reduced basis
    holds the motion, so the peak tip deflection per 0.1 s equals the full model's to 2 %;
    no landing in either run, and the table says so."""
    from ancflex.reproduce.robot import compare_reduced
    cfg = FlippingRobot(t_end=0.5, growth_rate=4.0)
    m, ctl, body, info, sol, rows = simulate_robot(cfg, progress=False, energy_terms=False)
    table, rctl, rsol = compare_reduced(cfg, ctl, sol, window=0.1, progress=False, log=lambda *a: None)
    assert table["reduced_dof"] == 14 and table["full_dof"] == 52
    assert table["flips_full"] == table["flips_reduced"] == 0 and table["landings"] == []
    ef, er = np.array(table["envelope_full_t_w_h"]), np.array(table["envelope_reduced_t_w_h"])
    assert ef.shape == (5, 3) == er.shape and ef[-1, 1] > 3 * ef[0, 1]          # it grew
    assert np.allclose(er[:, 1], ef[:, 1], rtol=0.02)
