"""Sampled (zero-order-hold) controllers for drives.

A digital controller (the seed's DSP) reads the state at the sample times ``t_k = t0 + k T``
and holds its command until the next sample.  Here the commands are drive accelerations:
:class:`SampledLoop` turns a *law* ``law(t, q, v, x, x_dot) -> a`` into time events
(:class:`~ancflex.integrate.events.TimeEvent`, no velocity projection: nothing jumps) whose
action computes the command, clips it to the drive's limits
(:meth:`ancflex.constraints.drives.LimitedDrive.command_limited`) and holds it.  The
integrator steps exactly onto every sample and restarts there with consistent accelerations,
so the drive's C1 trajectory is followed exactly.

Laws (all of the form ``a = law(t, q, v, x, x_dot)``):

* :class:`OutputFeedback` ``a = -K (y - y0)`` on measured outputs (gains from
  :func:`ancflex.control.design.place_output_feedback` on the ZOH-sampled plant);
* :class:`SaturatedVelocityFeedback` ``a = a_sat * -tanh(gain * w_dot / a_sat) - kp (x - x_home)
  - kd x_dot``, a self-excitation by velocity feedback of a relative coordinate.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..integrate.events import TimeEvent


class SampledLoop:
    """A zero-order-hold loop at ``sample_rate`` [Hz].

    Parameters
    ----------
    sample_rate : float
        Samples per second (> 0).
    t0 : float
        Time of sample 0 (the first event fires at ``t0 + T``; sample 0 is the start).
    """

    def __init__(self, sample_rate: float, t0: float = 0.0):
        if not (isinstance(sample_rate, (int, float)) and sample_rate > 0 and math.isfinite(sample_rate)):
            raise InputError(f"sample_rate must be a positive number, got {sample_rate!r}")
        self.sample_rate = float(sample_rate)
        self.t0 = float(t0)

    @property
    def period(self) -> float:
        return 1.0 / self.sample_rate

    def sample_times(self, t_end: float) -> np.ndarray:
        """``t0 + k T`` for ``k = 1 .. floor((t_end - t0) / T)``."""
        n = int(math.floor((t_end - self.t0) * self.sample_rate + 1e-9))
        T = self.period
        return np.array([self.t0 + k * T for k in range(1, n + 1)])

    def events(self, t_end: float, action: Callable, name: str = "sample") -> list[TimeEvent]:
        """One :class:`TimeEvent` per sample time up to ``t_end`` calling ``action(t, q, v)``
        (no velocity projection)."""
        return [TimeEvent(float(t), action, project=False, name=name) for t in self.sample_times(t_end)]

    def apply(self, t: float, q: np.ndarray, v: np.ndarray, drive, law: Callable) -> float:
        """One sample: ``a = law(t, q, v, x, x_dot)`` at the drive's state, clipped to the
        drive's limits for one period, held; returns the held acceleration."""
        x, xd, _ = drive.state(t)
        return drive.command_limited(t, law(t, q, v, x, xd), self.period)

    def brake(self, t: float, drive) -> float:
        """Bring the drive to rest as fast as its limits allow (and hold it there)."""
        _, xd, _ = drive.state(t)
        return drive.command_limited(t, -xd / self.period, self.period)


@dataclass
class OutputFeedback:
    """``a = -K (y - y0)`` with ``y = output(t, q, v, x, x_dot)`` (a vector of measured
    signals, e.g. ``[w, x, w_dot, x_dot]``)."""

    K: np.ndarray
    y0: np.ndarray
    output: Callable

    def __call__(self, t, q, v, x, xd) -> float:
        y = np.asarray(self.output(t, q, v, x, xd), dtype=float) - self.y0
        return -float(np.asarray(self.K).ravel() @ y)


@dataclass
class SaturatedVelocityFeedback:
    """``a = a_sat * -tanh(gain * w_dot / a_sat) - kp (x - home) - kd x_dot``: a base
    acceleration opposite to the relative velocity ``w_dot`` makes the inertial load do
    positive work on the relative motion (self-excitation at whatever frequency it swings);
    the weak PD term keeps the carriage near ``home``."""

    gain: float
    kp: float
    kd: float
    a_sat: float
    home: float
    w_dot: Callable          # w_dot(t, q, v, x_dot)

    def __call__(self, t, q, v, x, xd) -> float:
        wd = self.w_dot(t, q, v, xd)
        return self.a_sat * -math.tanh(self.gain * wd / self.a_sat) - self.kp * (x - self.home) - self.kd * xd


def relative_outputs(tip_dofs: Sequence[int], axis: int = 0) -> Callable:
    """``y = [w, x, w_dot, x_dot]``: the tip's position component ``axis`` relative to the
    drive, the drive position, and their rates (the robot's four measured signals)."""
    i = int(tip_dofs[axis])

    def output(t, q, v, x, xd):
        return np.array([float(q[i]) - x, x, float(v[i]) - xd, xd])
    return output


class SampleEventFilter:
    """Results-writer proxy that does not store the controller's sample events (they are
    thousands, and carry no jump)."""

    def __init__(self, writer, name: str = "sample"):
        self.w = writer
        self.name = name

    def begin(self, *a, **k):
        return self.w.begin(*a, **k)

    def append(self, *a, **k):
        return self.w.append(*a, **k)

    def add_event(self, rec):
        if rec.name != self.name:
            self.w.add_event(rec)

    def finish(self, *a, **k):
        return self.w.finish(*a, **k)
