"""Flipping with the seed's hardware only: clamp-and-drive units and latches, no wrist.

The phase logic of :class:`~ancflex.reproduce.robot.RobotController` with ``new_foot_lock =
"landing"`` (the new foot's rotation is locked by its clamp, nothing turns it), extended by
the strategies of the seed-hardware search (``docs/robot.md``, ``benchmarks/robot_search.py``),
each a few numbers of :class:`SeedStrategy` (scenario table ``[seed_strategy]``,
``examples/flipping_robot_seed_hardware.toml``):

* **what the old foot's carriage does while both ends are latched** (``latched_law``):
  ``"brake"`` (hold, as before), ``"push"`` (the existing ``latch_rules.latched_push``),
  ``"pump"`` -- velocity feedback on the rotation rate of the caught end
  (:class:`~ancflex.control.sampled.SaturatedVelocityFeedback` with that signal: energy goes
  into the latched arch at its own frequency), or ``"sine"`` -- an open-loop oscillation
  (:class:`~ancflex.control.maneuvers.SineOscillation`) at a chosen frequency;
* **when the old foot is released** (``release_rule``): after ``latch_delay`` (``"delay"``),
  or at a located maximum of the caught end's lean (``"lean_max"``,
  :class:`~ancflex.constraints.latch_rules.ExtremumLock`: the most upright moment of the
  ringing arch), with ``latch_delay`` as the time-out;
* **when the new foot's rotation is locked** (``lock_rule``): at the release (``"release"``,
  the existing ``"landing"``), or -- the pin left free after the release -- at a located
  maximum of its lean (``"lean_max"``), with ``lock_timeout`` as the time-out;
* **a pin that rides on the carriage** (``carriage_pin``,
  :class:`~ancflex.constraints.drives.CarriagePinDrive`): the caught end's own carriage moves
  it ``pin_push`` towards the old foot while both ends are latched (the arch is compressed
  from both sides), and keeps its home where the end was caught when it clamps;
* **an open-loop swing-over of the new carriage** (``swing``): minimum-time rest-to-rest moves
  through waypoints (:class:`~ancflex.control.maneuvers.RestToRestProfile`, bang-bang within
  the drive's limits times ``swing_margin``) starting ``swing_delay`` after the lock, before
  the designed law takes over.

Every drive command still goes through the drive limiter (the limits hold exactly).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

from ..constraints.drives import CarriagePinDrive
from ..constraints.latch_rules import DelayedRelease, ExtremumLock
from ..control.maneuvers import RestToRestProfile, SineOscillation
from ..control.sampled import SaturatedVelocityFeedback
from ..errors import InputError
from .robot import RobotController

_LATCHED = ("brake", "push", "pump", "sine", "span")
_RELEASE = ("delay", "lean_max")
_LOCK = ("release", "lean_max")


@dataclass
class SeedStrategy:
    """The numbers of one seed-hardware strategy (see the module docstring).

    Attributes
    ----------
    latched_law : {"brake", "push", "pump", "sine", "span"}
        What the old foot's carriage does while both ends are latched; ``"span"``: the old
        carriage and (with ``carriage_pin``) the caught end's carriage move towards each other,
        each by half of the way from the span at the landing to ``latched_span`` (each within
        its stroke; PD tracks at ``latch_rules.push_frequency``), whatever the span was.
    latched_span : float
        ``"span"``: the distance [m] between the two latched ends the carriages make.
    pump_gain : float
        ``"pump"``: gain [m/s^2 per rad/s] of ``a = -a_max tanh(pump_gain * phi_dot / a_max)
        - pump_kp (x - c) - pump_kd x_dot``, ``phi_dot`` the rotation rate of the caught end
        (its lean, + towards +X); the sign chooses the phase of the pumping.
    pump_center : float
        ``"pump"`` and ``"sine"``: centre ``c`` of the carriage's motion, in m from its home
        towards the caught end.
    pump_kp, pump_kd : float
        ``"pump"``: centring of the carriage [1/s^2, 1/s].
    sine_amplitude, sine_frequency : float
        ``"sine"``: ``x_ref = c + A sin(2 pi f (t - t_landing))`` [m, Hz] (keep ``c >= A``:
        a carriage that moves away from the caught end stretches the latched arch, whose span
        is already close to the strip's length).
    sine_ramp : float
        ``"sine"``: the motion ramps in from rest at home over this time [s] (quintic).
    sine_kx : float
        ``"sine"``: position correction of the tracking law [1/s^2].
    release_rule : {"delay", "lean_max"}
    release_after : float
        ``"lean_max"``: the release is armed this long after the landing [s].
    release_lean_deg : float
        ``"lean_max"``: the least lean of the caught end [deg] at which a maximum releases.
    lock_rule : {"release", "lean_max"}
    lock_lean_deg : float
        ``"lean_max"``: the least lean [deg] at which a maximum of the free pin's lean locks it.
    lock_after : float
        ``"lean_max"``: the lock rule is armed this long after the release [s] (to skip the
        first whip of the released strip about the pin).
    lock_timeout : float
        ``"lean_max"``: lock anyway this long after the release [s].
    carriage_pin : bool
        The catch latch of each unit rides on its carriage (rotation free): the caught end can
        be moved while it is only pinned.  ``False``: the pin is fixed where it caught.
    pin_push : float
        With ``carriage_pin``: while latched, the caught end's carriage moves this far [m]
        towards the old foot (PD track at ``latch_rules.push_frequency``, damping 0.9).
    swing : tuple of float
        Waypoints of the new carriage after the lock [m from its home, + ahead (+X)]; empty:
        no swing-over, the designed law starts at the lock.
    swing_pauses : tuple of float
        Rest after each waypoint [s] (default none).
    swing_delay : float
        Start of the swing-over after the lock [s].
    swing_margin : float
        The profile uses ``swing_margin`` times the drive's ``v_max`` and ``a_max`` (< 1 so
        the tracking law is not clipped).
    """

    latched_law: str = "brake"
    latched_span: float = 0.1
    pump_gain: float = 0.0
    pump_center: float = 0.0
    pump_kp: float = 40.0
    pump_kd: float = 6.0
    sine_amplitude: float = 0.05
    sine_frequency: float = 3.0
    sine_ramp: float = 0.15
    sine_kx: float = 100.0
    release_rule: str = "delay"
    release_after: float = 0.0
    release_lean_deg: float = -90.0
    lock_rule: str = "release"
    lock_lean_deg: float = -90.0
    lock_after: float = 0.0
    lock_timeout: float = 0.3
    carriage_pin: bool = False
    pin_push: float = 0.0
    swing: tuple = ()
    swing_pauses: tuple = ()
    swing_delay: float = 0.0
    swing_margin: float = 0.95

    def __post_init__(self):
        for name, choices in (("latched_law", _LATCHED), ("release_rule", _RELEASE), ("lock_rule", _LOCK)):
            if getattr(self, name) not in choices:
                raise InputError(f"seed_strategy.{name} must be one of {', '.join(map(repr, choices))}, "
                                 f"got {getattr(self, name)!r}")
        self.swing = tuple(float(w) for w in self.swing)
        self.swing_pauses = tuple(float(p) for p in self.swing_pauses) or (0.0,) * len(self.swing)
        if len(self.swing_pauses) != len(self.swing):
            raise InputError("seed_strategy.swing_pauses: one pause per swing waypoint")
        if not 0 < self.swing_margin <= 1:
            raise InputError(f"seed_strategy.swing_margin must be in (0, 1], got {self.swing_margin!r}")

    @classmethod
    def of(cls, value) -> SeedStrategy:
        """A :class:`SeedStrategy` from itself or a mapping of its fields (unknown keys are an
        error naming them)."""
        if isinstance(value, cls):
            return value
        names = {f.name for f in fields(cls)}
        bad = sorted(set(value) - names)
        if bad:
            raise InputError(f"seed_strategy: unknown key(s) {', '.join(bad)} (allowed: {', '.join(sorted(names))})")
        return cls(**dict(value))


class SeedHardwareController(RobotController):
    """The robot's phase logic with a :class:`SeedStrategy` (``FlippingRobot.seed_strategy``);
    needs ``new_foot_lock = "landing"``.  Phases: ``excite`` -> (landing) ``latched`` ->
    (release) ``pinned`` (only with ``lock_rule = "lean_max"``) -> (lock) ``maneuver`` (only
    with a ``swing``) -> ``excite``."""

    def __init__(self, model, cfg, units, design_system=None):
        if cfg.new_foot_lock != "landing":
            raise InputError("seed_strategy needs latch_rules.new_foot_lock = 'landing' (the seed's "
                             f"hardware has no wrist), got {cfg.new_foot_lock!r}")
        super().__init__(model, cfg, units, design_system=design_system)
        st = self.strategy = SeedStrategy.of(cfg.seed_strategy)
        self.catch.enabled = lambda: self.phase in ("excite", "maneuver") and self.flips < self.cfg.max_flips
        self.release_rule = ExtremumLock(lambda t, q, v: self.lean(q, self.tip_unit),
                                         lambda t, q, v: self.lean_rate(q, v, self.tip_unit), self.release,
                                         threshold=st.release_lean_deg, name="release at lean max")
        self.lock_rule = ExtremumLock(lambda t, q, v: self.lean(q), lambda t, q, v: self.lean_rate(q, v),
                                      self._lock_now, threshold=st.lock_lean_deg, name="lock at lean max")
        self.lock_timer = DelayedRelease(st.lock_timeout, self._lock_now, name="lock timeout")
        self.maneuver = None
        self.latched_law = None
        self._releasing = False

    # -- signals
    def lean_rate(self, q, v, unit=None) -> float:
        """Rotation rate [rad/s] of the strip's tangent at a unit's end (+: towards +X)."""
        u = self.units[self.foot] if unit is None else unit
        sgn = 1.0 if u is self.units[0] else -1.0
        ux, uy = sgn * q[u.gdofs[0]], sgn * q[u.gdofs[1]]
        uxd, uyd = sgn * v[u.gdofs[0]], sgn * v[u.gdofs[1]]
        return float((uy * uxd - ux * uyd) / (ux * ux + uy * uy))

    # -- actions
    def land(self, t, q, v):
        self.start_latched(t, q, v)
        self.tip_unit.t_catch = t
        super().land(t, q, v)
        if self.strategy.carriage_pin:
            self.carriages.append(self.tip_unit.carriage)

    def start_latched(self, t, q, v):
        """The strategy's part of a landing at ``t``: the law of the old carriage while latched
        and the arming of the release rule."""
        st, c = self.strategy, self.cfg
        car = self.units[self.foot].carriage
        side = 1.0 if self._tip_ahead(t, q, v) >= 0 else -1.0
        center = car.home + side * st.pump_center
        if st.latched_law == "pump":
            self.latched_law = SaturatedVelocityFeedback(st.pump_gain, st.pump_kp, st.pump_kd, c.a_max, center,
                                                         lambda t, q, v, xd: self.lean_rate(q, v, self.tip_unit))
        elif st.latched_law == "sine":
            self.latched_law = SineOscillation(t, center, st.sine_amplitude, st.sine_frequency,
                                               period=self.loop.period, kx=st.sine_kx, x0=car.home,
                                               ramp=st.sine_ramp)
        elif st.latched_law == "span":
            tip = self.tip_unit
            span = abs(float(q[tip.rdofs[0]]) - car.state(t)[0])
            d = 0.5 * max(span - st.latched_span, 0.0)
            lim = c.stroke
            x_old = min(max(car.state(t)[0] + side * d, car.home - lim), car.home + lim)
            self.latched_law = _track(x_old, c.push_frequency)
            self._pin_target = float(q[tip.rdofs[0]]) - side * d     # clipped to the stroke by the limiter
        else:
            self.latched_law = None
        if st.release_rule == "lean_max":
            self.release_rule.arm(t + st.release_after)

    def sample(self, t, q, v):
        self.release_rule.watch(t, q, v)
        self.lock_rule.watch(t, q, v)
        if self.phase == "pinned":
            return
        car = self.units[self.foot].carriage
        if self.phase == "latched" and self.strategy.carriage_pin:
            tip = self.tip_unit
            self.loop.apply(t, q, v, tip.carriage, self._pin_push_law(t, q))
        if self.phase == "latched" and self.latched_law is not None:
            self.loop.apply(t, q, v, car, self.latched_law)
            return
        if self.phase == "maneuver":
            self.catch.watch(t, q, v)
            if t < self.maneuver.t_end - 1e-12:
                self.loop.apply(t, q, v, car, self.maneuver)
                return
            self.phase = "excite"
            self.log.append({"event": "swing end", "t": float(t), "foot": self.units[self.foot].name})
        super().sample(t, q, v)

    def _pin_push_law(self, t, q):
        """PD track of ``home - side * pin_push`` for the caught end's carriage (towards the
        old foot)."""
        c = self.cfg
        tip = self.tip_unit
        side = 1.0 if self._tip_ahead(t, q, None) >= 0 else -1.0
        if self.strategy.latched_law == "span":
            return _track(self._pin_target, c.push_frequency)
        return _track(tip.carriage.home - side * self.strategy.pin_push, c.push_frequency)

    def release(self, t, q, v):
        self.releaser.t_release = math.inf
        self.release_rule.disarm()
        self._releasing = True
        try:
            super().release(t, q, v)
        finally:
            self._releasing = False

    def lock(self, t, q, v):
        st = self.strategy
        if self._releasing and st.lock_rule == "lean_max":     # the pin stays free for now
            self.phase = "pinned"
            self.lock_rule.arm(t + st.lock_after)
            self.lock_timer.schedule(t)
            return
        n_before = len(self.carriages)
        super().lock(t, q, v)
        if st.carriage_pin:
            if len(self.carriages) > n_before and self.carriages[-1] is self.carriages[n_before - 1]:
                self.carriages.pop()          # the same carriage: logged once, at the catch
            if self.designs:                  # centre the law on the carriage's home
                self.designs[-1].y0[1] = self.units[self.foot].carriage.home
        if st.swing:
            car = self.units[self.foot].carriage
            c = self.cfg
            self.maneuver = RestToRestProfile(t + st.swing_delay, car.home, [car.home + w for w in st.swing],
                                              st.swing_margin * c.v_max, st.swing_margin * c.a_max,
                                              pauses=st.swing_pauses, period=self.loop.period)
            self.phase = "maneuver"

    def _lock_now(self, t, q, v):
        self.lock_rule.disarm()
        self.lock_timer.t_release = math.inf
        self.lock(t, q, v)

    def events(self, t_end: float) -> list:
        evs = super().events(t_end)
        return evs[:3] + [self.release_rule.event(), self.lock_rule.event(), self.lock_timer.event()] + evs[3:]


def _track(target: float, frequency: float):
    """PD track of a fixed ``target`` (natural frequency ``frequency`` [Hz], damping 0.9)."""
    w = 2.0 * math.pi * frequency
    return lambda t, q, v, x, xd: w * w * (target - x) - 2.0 * 0.9 * w * xd


def make_units(cfg, model, n0: int, n1: int, limits) -> list:
    """The two units of a seed-strategy robot (:class:`CarriagePinDrive`; their pins ride on
    the carriages when ``carriage_pin``)."""
    pin = SeedStrategy.of(cfg.seed_strategy).carriage_pin
    return [CarriagePinDrive(model, n0, "A", limits, carriage_pin=pin),
            CarriagePinDrive(model, n1, "B", limits, carriage_pin=pin)]


def lock_leans(log) -> list[float]:
    """The leans [deg] of the new feet when their rotation was locked (from a controller log)."""
    return [float(e["lean_deg"]) for e in log if e["event"] == "lock"]


__all__ = ["SeedHardwareController", "SeedStrategy", "lock_leans", "make_units"]
