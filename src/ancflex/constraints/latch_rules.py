"""Reusable latch and release rules: when a latch engages, releases or locks, as state events.

Each rule owns a scalar ``g(t, q, v)`` and builds a located
:class:`~ancflex.integrate.events.StateEvent` whose action calls the user's callback (which
switches latches, clamps, drives).  The rules only decide *when*; what happens is the
callback's.  Used by the flipping robot (:mod:`ancflex.reproduce.robot`); nothing in them is
robot-specific.

* :class:`FloorCatch` -- an end reaching the floor (direction down), armed only after the end
  has been higher than ``arm_height`` (so a just-released foot is not caught where it
  stands), optionally only ahead of / behind a reference point;
* :class:`DelayedRelease` -- fires ``delay`` after it was scheduled (phase 3 -> 4 of the
  seed's robot: "shortly after" the catch);
* :class:`UprightLock` -- a ratchet: fires when an angle (e.g. the lean of a free pin from
  the upright) passes through zero;
* :class:`ExtremumLock` -- fires at a located maximum (or minimum) of a signal that has
  reached a threshold (e.g. lock a free pin at the most upright angle of its swing, or release
  a latch at a chosen phase of a ringing structure), armed for a time window.
"""
from __future__ import annotations

import math
from collections.abc import Callable

from ..errors import InputError
from ..integrate.events import EVENT_TOL, StateEvent

Signal = Callable[..., float]


class FloorCatch:
    """Catch an end when its height above the floor crosses zero downwards.

    Parameters
    ----------
    height : callable ``height(t, q, v) -> float``
        Height of the watched end above the floor.
    on_catch : callable ``on_catch(t, q, v)``
        The action (engage the catch latch, ...).
    enabled : callable ``enabled() -> bool``
        While False the rule does not fire (``g = 1``).
    arm_height : float
        The rule is armed once :meth:`watch` saw the end higher than this (>= 0).
    side : {-1, 0, 1}
        +1: only a catch ahead of the reference (``ahead(t, q, v) > 0``) fires; -1 behind; 0
        either side.
    ahead : callable ``ahead(t, q, v) -> float``, optional
        Signed distance of the end ahead of the reference (needed when ``side != 0``).
    name, tol : the event's name and location tolerance.
    """

    def __init__(self, height: Signal, on_catch: Callable, *, enabled: Callable[[], bool] = lambda: True,
                 arm_height: float = 0.0, side: int = 0, ahead: Signal | None = None,
                 name: str = "landing", tol: float = EVENT_TOL):
        if side not in (-1, 0, 1):
            raise InputError(f"catch side must be -1, 0 or 1, got {side!r}")
        if side != 0 and ahead is None:
            raise InputError("a one-sided catch (side != 0) needs the 'ahead' signal")
        if not arm_height >= 0:
            raise InputError(f"arm_height must be >= 0, got {arm_height!r}")
        self.height, self.on_catch, self.enabled = height, on_catch, enabled
        self.arm_height, self.side, self.ahead = float(arm_height), side, ahead
        self.name, self.tol = name, tol
        self.armed = False

    def watch(self, t, q, v) -> None:
        """Arm the rule if the end is higher than ``arm_height`` (call at the samples)."""
        if self.height(t, q, v) > self.arm_height:
            self.armed = True

    def g(self, t, q, v) -> float:
        if not self.enabled():
            return 1.0
        hgt = self.height(t, q, v)
        if not self.armed:
            return max(hgt, 1e-3)
        if self.side != 0 and self.ahead(t, q, v) * self.side < 0:
            return 1.0
        return hgt

    def action(self, t, q, v):
        self.armed = False
        return self.on_catch(t, q, v)

    def event(self) -> StateEvent:
        return StateEvent(self.g, self.action, direction=-1, name=self.name, tol=self.tol)


class DelayedRelease:
    """Fire ``delay`` seconds after :meth:`schedule` (``g = t - t_release``, upwards)."""

    def __init__(self, delay: float, on_release: Callable, *, name: str = "release", tol: float = EVENT_TOL):
        if not (delay >= 0 and math.isfinite(delay)):
            raise InputError(f"release delay must be >= 0, got {delay!r}")
        self.delay, self.on_release, self.name, self.tol = float(delay), on_release, name, tol
        self.t_release = math.inf

    def schedule(self, t: float) -> None:
        self.t_release = t + self.delay

    @property
    def pending(self) -> bool:
        return math.isfinite(self.t_release)

    def g(self, t, q, v) -> float:
        return t - self.t_release if self.pending else -1.0

    def action(self, t, q, v):
        self.t_release = math.inf
        return self.on_release(t, q, v)

    def event(self) -> StateEvent:
        return StateEvent(self.g, self.action, direction=1, name=self.name, tol=self.tol)


class UprightLock:
    """A ratchet: fires when ``angle(t, q, v)`` [deg] passes through zero (either way) while
    ``enabled()``; the angle is clipped to +-90 so that a pin pointing down does not trigger
    it at the +-180 wrap."""

    def __init__(self, angle: Signal, on_lock: Callable, *, enabled: Callable[[], bool],
                 name: str = "lock", tol: float = EVENT_TOL):
        self.angle, self.on_lock, self.enabled, self.name, self.tol = angle, on_lock, enabled, name, tol

    def g(self, t, q, v) -> float:
        if not self.enabled():
            return 1.0
        ang = self.angle(t, q, v)
        return ang if abs(ang) < 90.0 else math.copysign(90.0, ang)

    def action(self, t, q, v):
        return self.on_lock(t, q, v)

    def event(self) -> StateEvent:
        return StateEvent(self.g, self.action, direction=0, name=self.name, tol=self.tol)


class ExtremumLock:
    """Fire at an extremum of ``signal``: where its ``rate`` crosses zero (downwards for a
    maximum, upwards for a minimum), located like any state event.

    The rule must be :meth:`arm`-ed (from a time on); it becomes *ready* at the first
    :meth:`watch` (call it at the samples) at which it is armed, the signal has reached
    ``threshold`` (``>=`` for a maximum, ``<=`` for a minimum) and is still moving towards
    the extremum; only then is ``g = rate`` (``-rate`` for a minimum), otherwise ``g = 1``.
    So it never fires on the jump of ``g`` at arming, and the extremum it fires at is at
    least the threshold.  Fires once per :meth:`arm`.

    Parameters
    ----------
    signal, rate : callable ``(t, q, v) -> float``
        The watched quantity and its time derivative (any consistent units).
    on_fire : callable ``on_fire(t, q, v)``
    threshold : float
        The least extreme value accepted (default: any).
    kind : {"max", "min"}
    """

    def __init__(self, signal: Signal, rate: Signal, on_fire: Callable, *, threshold: float | None = None,
                 kind: str = "max", name: str = "extremum", tol: float = EVENT_TOL):
        if kind not in ("max", "min"):
            raise InputError(f"extremum kind must be 'max' or 'min', got {kind!r}")
        self.signal, self.rate, self.on_fire = signal, rate, on_fire
        self.sign = 1.0 if kind == "max" else -1.0
        self.threshold = (-math.inf if kind == "max" else math.inf) if threshold is None else float(threshold)
        self.name, self.tol = name, tol
        self.t_from = math.inf
        self.ready = False

    def arm(self, t: float) -> None:
        """Allow the rule to fire from ``t`` on (and not before)."""
        self.t_from = float(t)
        self.ready = False

    def disarm(self) -> None:
        self.t_from = math.inf
        self.ready = False

    @property
    def armed(self) -> bool:
        return math.isfinite(self.t_from)

    def watch(self, t, q, v) -> None:
        if self.armed and not self.ready and t >= self.t_from:
            s = self.sign
            if s * (self.signal(t, q, v) - self.threshold) >= 0 and s * self.rate(t, q, v) > 0:
                self.ready = True

    def g(self, t, q, v) -> float:
        if not self.ready:
            return 1.0
        return self.sign * self.rate(t, q, v)

    def action(self, t, q, v):
        self.disarm()
        return self.on_fire(t, q, v)

    def event(self) -> StateEvent:
        return StateEvent(self.g, self.action, direction=-1, name=self.name, tol=self.tol)
