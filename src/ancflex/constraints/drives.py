"""Limited drives: a ball-screw carriage with stroke, velocity and acceleration limits, and the
clamp-and-drive unit that carries a node on it.

A :class:`LimitedDrive` is a C1 piecewise-quadratic trajectory ``x(t)``: a sampled controller
(:mod:`ancflex.control.sampled`) commands an acceleration at each sample time and the drive
holds it until the next one (zero-order hold), so position and velocity are continuous and the
acceleration is piecewise constant.  :func:`limited_acceleration` clips a command so that the
limits :class:`DriveLimits` hold exactly, during the sample and afterwards (the carriage can
always still stop inside its stroke by braking at ``a_max``).

A :class:`ClampDrive` is the seed robot's latch unit at one node: a pin latch (position held,
rotation free: a catch) and a clamp whose position follows the drive along one axis while the
other position components and the slope stay locked; optionally a *wrist* turns the locked
slope, rest to rest (2D).  Both are ordinary constraints switched by event actions, so the
integrator restarts consistently when they change (see :mod:`ancflex.integrate.events`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .base import CoordinateConstraint


@dataclass(frozen=True)
class DriveLimits:
    """Limits of a drive: half ``stroke`` about its home position [m], ``v_max`` [m/s],
    ``a_max`` [m/s^2]; all must be positive."""

    stroke: float
    v_max: float
    a_max: float

    def __post_init__(self):
        for name in ("stroke", "v_max", "a_max"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"drive limit '{name}' must be a positive number, got {v!r}")


def limited_acceleration(a: float, x: float, v: float, T: float, *, home: float, stroke: float,
                         v_max: float, a_max: float) -> float:
    """Clip a commanded acceleration, held for ``T``, to the drive's limits.

    Returns the value closest to ``a`` with ``|a| <= a_max``, ``|v + a T| <= v_max`` and such
    that the carriage stays inside ``home +- stroke`` during the sample and can still stop
    inside it afterwards by braking at ``a_max`` (``x1 + v1 |v1| / (2 a_max)``, ``x1, v1`` at
    the end of the sample).  Braking at ``a_max`` always satisfies this when it held before,
    so the carriage never leaves its stroke.
    """
    a = min(max(a, -a_max), a_max)
    a = min(max(a, (-v_max - v) / T), (v_max - v) / T)

    def upper(aa):   # highest point reached: in the sample, or after it braking at a_max
        x1, v1 = x + v * T + 0.5 * aa * T * T, v + aa * T
        if v1 > 0:
            return x1 + v1 * v1 / (2.0 * a_max) - home
        return (x - v * v / (2.0 * aa) if v > 0 else x) - home

    def lower(aa):
        x1, v1 = x + v * T + 0.5 * aa * T * T, v + aa * T
        if v1 < 0:
            return x1 - v1 * v1 / (2.0 * a_max) - home
        return (x - v * v / (2.0 * aa) if v < 0 else x) - home

    if upper(a) > stroke:      # largest a with upper(a) <= stroke (upper increases with a)
        lo_a, hi_a = -a_max, a
        if upper(lo_a) > stroke:
            return -a_max
        for _ in range(60):
            mid = 0.5 * (lo_a + hi_a)
            lo_a, hi_a = (mid, hi_a) if upper(mid) <= stroke else (lo_a, mid)
        a = lo_a
    elif lower(a) < -stroke:   # smallest a with lower(a) >= -stroke
        lo_a, hi_a = a, a_max
        if lower(hi_a) < -stroke:
            return a_max
        for _ in range(60):
            mid = 0.5 * (lo_a + hi_a)
            lo_a, hi_a = (lo_a, mid) if lower(mid) >= -stroke else (mid, hi_a)
        a = hi_a
    return a


class LimitedDrive:
    """A ball-screw carriage: C1 piecewise-quadratic trajectory with held accelerations.

    ``segments`` holds ``(t_k, x_k, v_k, a_k)``: from ``t_k`` on, ``x = x_k + v_k tau + a_k
    tau^2 / 2`` with ``tau = t - t_k`` (until the next segment).  The carriage starts at rest
    at ``home`` at ``t0``.  :meth:`command` holds an acceleration as given;
    :meth:`command_limited` first clips it with :func:`limited_acceleration` (``limits``).
    """

    def __init__(self, name: str, home: float, t0: float = 0.0, limits: DriveLimits | None = None):
        self.name = name
        self.home = float(home)
        self.limits = limits
        self.segments: list[tuple[float, float, float, float]] = [(float(t0), self.home, 0.0, 0.0)]

    @property
    def t0(self) -> float:
        return self.segments[0][0]

    def state(self, t: float) -> tuple[float, float, float]:
        """``(x, v, a)`` at ``t`` on the last segment (``t`` at or after its start)."""
        tk, xk, vk, ak = self.segments[-1]
        tau = t - tk
        return xk + vk * tau + 0.5 * ak * tau * tau, vk + ak * tau, ak

    def command(self, t: float, a: float) -> None:
        """Hold acceleration ``a`` from ``t`` on (continuous position and velocity)."""
        x, v, _ = self.state(t)
        if abs(t - self.segments[-1][0]) < 1e-14:
            self.segments[-1] = (self.segments[-1][0], self.segments[-1][1], self.segments[-1][2], float(a))
        else:
            self.segments.append((float(t), x, v, float(a)))

    def limit(self, t: float, a: float, T: float) -> float:
        """The command ``a`` held for ``T`` from ``t``, clipped to ``limits``."""
        if self.limits is None:
            raise InputError(f"drive '{self.name}' has no limits to enforce")
        x, v, _ = self.state(t)
        L = self.limits
        return limited_acceleration(a, x, v, T, home=self.home, stroke=L.stroke, v_max=L.v_max,
                                    a_max=L.a_max)

    def command_limited(self, t: float, a: float, T: float) -> float:
        """Clip ``a`` (held for ``T``) to the limits, hold it, and return the held value."""
        a = self.limit(t, a, T)
        self.command(t, a)
        return a

    def history(self, t: np.ndarray) -> np.ndarray:
        """``(x, v, a)`` at the times ``t`` (each sample's segment), shape (3, n)."""
        t = np.asarray(t, dtype=float)
        tk = np.array([s[0] for s in self.segments])
        k = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, None)
        seg = np.array(self.segments)[k]
        tau = t - seg[:, 0]
        return np.vstack([seg[:, 1] + seg[:, 2] * tau + 0.5 * seg[:, 3] * tau**2,
                          seg[:, 2] + seg[:, 3] * tau, seg[:, 3]])

    def extremes(self) -> dict:
        """Largest excursion from home, velocity and acceleration over the segments (the
        excursion at segment ends and at the turning points inside them)."""
        seg = np.array(self.segments)
        x = list(seg[:, 1] - self.home)
        for (t0, x0, v0, a0), (t1, *_r) in zip(seg[:-1], seg[1:]):
            if a0 != 0.0 and 0.0 < -v0 / a0 < t1 - t0:
                x.append(x0 - 0.5 * v0 * v0 / a0 - self.home)
        return {"max_abs_excursion_m": float(np.max(np.abs(x))),
                "max_abs_velocity_m_s": float(np.max(np.abs(seg[:, 2]))),
                "max_abs_acceleration_m_s2": float(np.max(np.abs(seg[:, 3])))}


def quintic_turn(tau: float, T: float) -> tuple[float, float, float]:
    """Rest-to-rest quintic ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` on ``tau`` in [0, 1] and
    its first two time derivatives for a duration ``T`` (C2: no jump of the acceleration)."""
    tau = min(max(tau, 0.0), 1.0)
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    sd = 30.0 * tau * tau * (1.0 - tau) ** 2 / T
    sdd = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / T**2
    return s, sd, sdd


class ClampDrive:
    """A clamp-and-drive unit at one node of a 2D line body (the seed robot's latch unit).

    * ``pin``: a :class:`~ancflex.constraints.joints.Latch` on the node's position (rotation
      free): the catch of a landing end;
    * ``clamp``: a :class:`CoordinateConstraint` on the position and the slope ``r_x``; the
      position follows the :class:`LimitedDrive` ``carriage`` along ``axis``, the other
      position component and the slope stay where :meth:`clamp_here` locked them (or the
      slope follows a wrist turn, :meth:`start_wrist`).

    Only one of the two is active at a time.  Created inactive.

    Parameters
    ----------
    model : Model
        A 2D model (the wrist turns a planar slope).
    node : int
    name : str
    limits : DriveLimits
        Limits of the carriage created at each :meth:`clamp_here`.
    axis : int
        Position component the carriage drives (default 0: horizontal).
    """

    def __init__(self, model, node: int, name: str, limits: DriveLimits | None = None, axis: int = 0):
        if model.dim != 2:
            raise InputError(f"clamp-drive unit '{name}' needs a 2D model (dim = {model.dim})")
        if axis not in (0, 1):
            raise InputError(f"clamp-drive unit '{name}': axis must be 0 or 1, got {axis!r}")
        self.node = int(node)
        self.name = name
        self.limits = limits
        self.axis = axis
        self.pin = model.add_latch([node], ("r",), name=f"{name} pin")
        self.rdofs = model.dofs([node], ("r",))
        self.gdofs = model.dofs([node], ("r_x",))
        self.carriage: LimitedDrive | None = None
        self._held = 0.0          # the locked position component across the drive axis
        self._g = np.zeros(2)     # the locked slope
        self.clamp = CoordinateConstraint(np.r_[self.rdofs, self.gdofs], motion=self._motion,
                                          name=f"{name} clamp+drive")
        self.clamp.active = False
        model.add_constraint(self.clamp)
        self.wrist = None     # (t0, T, phi0, phi1, |g|): a prescribed turn of the locked tangent

    def _motion(self, t):
        x, v, a = self.carriage.state(t)
        if self.wrist is None:        # the common case, without temporary arrays
            gx, gy = float(self._g[0]), float(self._g[1])
            if self.axis == 0:
                return (np.array([x, self._held, gx, gy]), np.array([v, 0.0, 0.0, 0.0]),
                        np.array([a, 0.0, 0.0, 0.0]))
            return (np.array([self._held, x, gx, gy]), np.array([0.0, v, 0.0, 0.0]),
                    np.array([0.0, a, 0.0, 0.0]))
        g, gd, gdd = self._g, np.zeros(2), np.zeros(2)
        if self.wrist is not None:
            t0, T, p0, p1, mag = self.wrist
            s, sd, sdd = quintic_turn((t - t0) / T, T)
            dp = p1 - p0
            phi, pd, pdd = p0 + dp * s, dp * sd, dp * sdd
            e = np.array([math.cos(phi), math.sin(phi)])
            n = np.array([-math.sin(phi), math.cos(phi)])
            g = mag * e
            gd = mag * pd * n
            gdd = mag * (pdd * n - pd * pd * e)
        r, rd, rdd = np.empty(2), np.zeros(2), np.zeros(2)
        r[self.axis], r[1 - self.axis] = x, self._held
        rd[self.axis], rdd[self.axis] = v, a
        return (np.array([r[0], r[1], g[0], g[1]]), np.array([rd[0], rd[1], gd[0], gd[1]]),
                np.array([rdd[0], rdd[1], gdd[0], gdd[1]]))

    def start_wrist(self, t: float, T: float, lean_deg: float, sgn: float) -> None:
        """Turn the locked tangent from its present direction to ``lean_deg`` from the
        upright (``sgn`` = +1 when the node's ``r_x`` points into the body from this end, -1
        when it points out of it) in ``T``, the short way round."""
        mag = float(np.linalg.norm(self._g))
        p0 = math.atan2(self._g[1], self._g[0])
        lean = math.radians(lean_deg)
        p1 = math.atan2(sgn * math.cos(lean), sgn * math.sin(lean))
        p1 = p0 + (p1 - p0 + math.pi) % (2.0 * math.pi) - math.pi      # the short way round
        self.wrist = (float(t), float(T), p0, p1, mag)

    def finish_wrist(self) -> None:
        t0, T, p0, p1, mag = self.wrist
        self._g = mag * np.array([math.cos(p1), math.sin(p1)])
        self.wrist = None

    def clamp_here(self, t: float, q: np.ndarray) -> LimitedDrive:
        """Lock position and rotation at their current values; a new carriage starts at rest
        there (returned)."""
        self.carriage = LimitedDrive(self.name, float(q[self.rdofs[self.axis]]), t, self.limits)
        self._held = float(q[self.rdofs[1 - self.axis]])
        self._g = q[self.gdofs].copy()
        self.pin.release()
        self.clamp.active = True
        self.wrist = None
        return self.carriage

    def catch(self, q: np.ndarray) -> None:
        """Engage the pin where the node is (rotation free)."""
        self.pin.engage(q)

    def release(self) -> None:
        """Open the pin and the clamp."""
        self.wrist = None
        self.clamp.active = False
        self.pin.release()


class CarriagePinDrive(ClampDrive):
    """A :class:`ClampDrive` whose pin latch rides on the carriage (``carriage_pin=True``).

    The catch (:meth:`catch`) then engages a pin whose position follows a new
    :class:`LimitedDrive` started at rest where the node is caught (rotation free), so the
    unit's carriage can move the caught end along ``axis`` while it is only pinned; the later
    :meth:`clamp_here` locks the rotation and keeps that carriage (its home stays where the
    end was caught, so the stroke is counted from there).  ``t_catch`` is the time the next
    catch's carriage starts (set it before :meth:`catch`; the catch is an event action without
    a time argument).  With ``carriage_pin=False`` it is a plain :class:`ClampDrive`.
    """

    def __init__(self, model, node: int, name: str, limits: DriveLimits | None = None, axis: int = 0,
                 carriage_pin: bool = False):
        super().__init__(model, node, name, limits, axis)
        self.carriage_pin = bool(carriage_pin)
        self.t_catch = 0.0
        self.pin_drive = CoordinateConstraint(self.rdofs, motion=self._pin_motion, name=f"{name} pin+drive")
        self.pin_drive.active = False
        model.add_constraint(self.pin_drive)

    def _pin_motion(self, t):
        x, v, a = self.carriage.state(t)
        r, rd, rdd = np.empty(2), np.zeros(2), np.zeros(2)
        r[self.axis], r[1 - self.axis] = x, self._held
        rd[self.axis], rdd[self.axis] = v, a
        return r, rd, rdd

    def catch(self, q: np.ndarray) -> None:
        if not self.carriage_pin:
            return super().catch(q)
        self.carriage = LimitedDrive(self.name, float(q[self.rdofs[self.axis]]), self.t_catch, self.limits)
        self._held = float(q[self.rdofs[1 - self.axis]])
        self.pin.release()
        self.clamp.active = False
        self.wrist = None
        self.pin_drive.active = True

    def clamp_here(self, t: float, q: np.ndarray) -> LimitedDrive:
        if not self.pin_drive.active:
            return super().clamp_here(t, q)
        self.pin_drive.active = False
        self._g = q[self.gdofs].copy()
        self.clamp.active = True
        self.wrist = None
        return self.carriage

    def release(self) -> None:
        self.pin_drive.active = False
        super().release()
