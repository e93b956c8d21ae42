"""Open-loop drive manoeuvres for sampled loops: minimum-time moves and oscillations.

Each law has the form ``a = law(t, q, v, x, x_dot)`` of :mod:`ancflex.control.sampled` (it is
evaluated at a sample time ``t`` and held for one sample period ``T``) and goes through the
drive limiter like any other law, so the drive's limits hold whatever the law asks.  The laws
track a *reference* trajectory ``(x_ref, v_ref)``: the command makes the drive's velocity
reach ``v_ref(t + T)`` at the end of the sample (a dead-beat velocity law) plus a position
correction ``kx (x_ref(t) - x)``, so a reference that respects the limits is followed to
within one sample.

* :class:`RestToRestProfile` -- a chain of minimum-time rest-to-rest moves (bang-bang in
  acceleration, trapezoidal velocity: accelerate at ``a``, cruise at ``v``, brake at ``a``;
  triangular when the move is short) through waypoints, with pauses between them: the
  "swing-over" of a carriage over its whole stroke (``docs/robot.md``);
* :class:`SineOscillation` -- ``x_ref = center + amplitude sin(2 pi f (t - t0))``, ramped in
  from rest (pumping a structure at a chosen frequency).
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..errors import InputError


def _move_segments(d: float, v: float, a: float) -> list[tuple[float, float]]:
    """Minimum-time rest-to-rest move over the signed distance ``d`` with ``|v| <= v``,
    ``|a| <= a``: ``[(duration, acceleration), ...]`` (bang-bang in acceleration)."""
    s = 1.0 if d >= 0 else -1.0
    d = abs(d)
    if d == 0.0:
        return []
    if d >= v * v / a:                       # trapezoid: reaches v
        ta = v / a
        return [(ta, s * a), ((d - v * v / a) / v, 0.0), (ta, -s * a)]
    ta = math.sqrt(d / a)                    # triangle: peak sqrt(d a) < v
    return [(ta, s * a), (ta, -s * a)]


class _Tracking:
    """Dead-beat velocity tracking of ``reference(t) -> (x, v)`` for a sampled law."""

    period: float
    kx: float

    def reference(self, t: float) -> tuple[float, float]:   # pragma: no cover - abstract
        raise NotImplementedError

    def __call__(self, t, q, v, x, xd) -> float:
        xr, _ = self.reference(t)
        _, vr1 = self.reference(t + self.period)
        return (vr1 - xd) / self.period + self.kx * (xr - x)


class RestToRestProfile(_Tracking):
    """Minimum-time rest-to-rest moves of a drive through ``waypoints`` from ``x0`` at ``t0``.

    Parameters
    ----------
    t0, x0 : float
        Start time and position (the drive at rest there).
    waypoints : sequence of float
        Positions to move to, one after the other (absolute, same units as ``x0``).
    v_max, a_max : float
        Velocity and acceleration of the profile (give the drive's limits times a margin
        below 1, so that the tracking law is not clipped by the limiter).
    pauses : sequence of float, optional
        Rest [s] after each move (default 0).
    period : float
        Sample period of the loop the law runs in [s].
    kx : float
        Position correction gain [1/s^2] (default 0: the dead-beat velocity law alone).

    ``reference(t)`` is ``(x, v)`` of the profile; ``t_end`` its end (at rest at the last
    waypoint); ``segments`` the bang-bang pieces ``(t_start, duration, acceleration)``.
    """

    def __init__(self, t0: float, x0: float, waypoints: Sequence[float], v_max: float, a_max: float, *,
                 pauses: Sequence[float] | None = None, period: float, kx: float = 0.0):
        if not (v_max > 0 and a_max > 0 and period > 0):
            raise InputError(f"RestToRestProfile: v_max, a_max and period must be positive, got "
                             f"{v_max!r}, {a_max!r}, {period!r}")
        wp = [float(w) for w in waypoints]
        pauses = [0.0] * len(wp) if pauses is None else [float(p) for p in pauses]
        if len(pauses) != len(wp) or any(p < 0 for p in pauses):
            raise InputError("RestToRestProfile: give one non-negative pause per waypoint")
        self.t0, self.x0, self.period, self.kx = float(t0), float(x0), float(period), float(kx)
        self.v_max, self.a_max = float(v_max), float(a_max)
        segs, t, x = [], self.t0, self.x0
        for w, p in zip(wp, pauses, strict=True):
            for dur, acc in _move_segments(w - x, self.v_max, self.a_max):
                segs.append((t, dur, acc))
                t += dur
            x = w
            if p > 0:
                segs.append((t, p, 0.0))
                t += p
        self.segments = segs
        self.t_end = t
        self.waypoints = wp
        # the state at the start of each segment
        self._start = []
        xs, vs = self.x0, 0.0
        for _, dur, acc in segs:
            self._start.append((xs, vs))
            xs, vs = xs + vs * dur + 0.5 * acc * dur * dur, vs + acc * dur
        self.x_end = xs

    def reference(self, t: float) -> tuple[float, float]:
        if not self.segments or t <= self.t0:
            return self.x0, 0.0
        if t >= self.t_end:
            return self.x_end, 0.0
        k = max(i for i, s in enumerate(self.segments) if s[0] <= t)
        ts, _, acc = self.segments[k]
        xs, vs = self._start[k]
        tau = t - ts
        return xs + vs * tau + 0.5 * acc * tau * tau, vs + acc * tau


class SineOscillation(_Tracking):
    """``x_ref(t) = x0 + r(t) (center - x0 + amplitude sin(2 pi frequency (t - t0)))``
    (``v_ref`` its derivative), tracked dead-beat with the position correction ``kx``.

    ``r`` ramps from 0 to 1 over ``ramp`` seconds (the rest-to-rest quintic; ``ramp = 0``:
    ``r = 1``, a step of the reference the limiter spreads over a few samples), so the drive
    starts at rest at ``x0`` and moves smoothly onto the oscillation about ``center``."""

    def __init__(self, t0: float, center: float, amplitude: float, frequency: float, *, period: float,
                 kx: float = 0.0, x0: float | None = None, ramp: float = 0.0):
        if not (frequency > 0 and period > 0 and ramp >= 0):
            raise InputError(f"SineOscillation: frequency and period must be positive and ramp >= 0, got "
                             f"{frequency!r}, {period!r}, {ramp!r}")
        self.t0, self.center, self.amplitude = float(t0), float(center), float(amplitude)
        self.omega, self.period, self.kx = 2.0 * math.pi * float(frequency), float(period), float(kx)
        self.x0 = self.center if x0 is None else float(x0)
        self.ramp = float(ramp)

    def reference(self, t: float) -> tuple[float, float]:
        from ..constraints.drives import quintic_turn
        tau = t - self.t0
        ph = self.omega * tau
        u = self.center - self.x0 + self.amplitude * math.sin(ph)
        ud = self.amplitude * self.omega * math.cos(ph)
        if self.ramp > 0:
            r, rd, _ = quintic_turn(tau / self.ramp, self.ramp)
        else:
            r, rd = 1.0, 0.0
        return self.x0 + r * u, r * ud + rd * u


def profile_extremes(law: _Tracking, t0: float, t1: float, n: int = 20001) -> dict:
    """Largest ``|x_ref - x_ref(t0)|``, ``|v_ref|`` and finite-difference ``|a_ref|`` of a
    reference on ``[t0, t1]`` (checks a manoeuvre against drive limits before running it)."""
    tt = np.linspace(t0, t1, n)
    xv = np.array([law.reference(t) for t in tt])
    a = np.diff(xv[:, 1]) / np.diff(tt)
    return {"max_abs_dx": float(np.max(np.abs(xv[:, 0] - xv[0, 0]))), "max_abs_v": float(np.max(np.abs(xv[:, 1]))),
            "max_abs_a": float(np.max(np.abs(a))) if a.size else 0.0}
