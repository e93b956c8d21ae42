"""Bookkeeping shared by every time integrator, the :class:`Solution` and :func:`simulate`.

The design follows ``scipy.integrate.OdeSolver`` and diffrax: an integrator object owns the
state, the status (``'running'``, ``'finished'``, ``'failed'``) and the counters; its public
:meth:`Integrator.step` (here, not in subclasses) takes one accepted step, handling step-size
reduction after Newton failures and the location of events.  A method implements

* ``_init_state(t0, q0, v0) -> State``: consistent start (accelerations, multipliers),
* ``_attempt(state, h) -> State``: one step of length ``h`` from ``state`` without changing
  ``self``'s state (raises :class:`~ancflex.integrate.newton.NewtonFailure`),
* ``_restart(state) -> State``: consistent restart after an event changed the active set,

and declares ``name`` (key for ``simulate(method=...)``) and ``order``.

The integrator sees the system only through the
:class:`~ancflex.system.MechanicalSystem` protocol, plus these optional methods (found with
``getattr``):

* ``energy(q, v) -> float``: recorded at every step;
* ``check_step(t0, q0, v0, t1, q1, v1) -> str | None``: a non-empty reason rejects a converged step,
  which is then halved like one whose Newton iteration failed (contact step control);
* ``constraint_force_jacobian(t, q, lam) -> (ndof, ndof)``: ``d(C_q^T lam)/dq`` (exact
  constraint "geometric stiffness"; otherwise finite differences over the columns of
  ``C_q`` that are not zero, or nothing if the system says ``linear_constraints = True``);
* ``constraint_acceleration_terms(t, q, v) -> (m,)``: ``zeta = (C_q v)_q v + 2 C_qt v +
  C_tt``, so that ``C_q a = -zeta`` is the acceleration-level constraint (otherwise a
  central difference of ``C_q v + C_t`` along ``(q + s v, t + s)``, exact for constraints
  linear in q and t).
"""
from __future__ import annotations

import math
import os
import sys
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import scipy.sparse as sp

from ..errors import AncflexWarning, ConvergenceError, InputError, SingularSystemError
from ..system import MechanicalSystem
from . import newton as _nw
from .events import EventRecord, StateEvent, TimeEvent, locate, project_velocities
from .newton import LinearSolver, NewtonFailure, choose_linear_solver, saddle_matrix, to_dense

#: After a step-size reduction, the step is doubled again (up to the nominal step) after
#: this many consecutive accepted steps.
STEP_GROW_AFTER = 4
#: Default number of halvings allowed below the nominal step (``min_step = h / 2**10``).
DEFAULT_MAX_HALVINGS = 10
#: A step that would leave less than this fraction of ``h`` before a stop time is stretched
#: to land on it (avoids a tiny last step).
STOP_SNAP = 1e-3
#: Relative tolerance on the initial constraint residuals before a warning is issued.
INITIAL_CONSISTENCY_TOL = 1e-8
#: ``simulate`` advances compiled integrators in chunks of about this many doubles per
#: recorded array (at least 16, at most 1000 steps).
CHUNK_DOUBLES = 200_000

STATUS_MESSAGES = {
    0: "The integration reached the end of the time span.",
    1: "A terminal event occurred.",
    2: "Stopped by the callback.",
    -1: "Integration step failed.",
}

_REGISTRY: dict[str, type[Integrator]] = {}


@dataclass
class State:
    """The integrator state after an accepted step (or a trial step).

    ``a`` is the true acceleration ``q''``; method-specific quantities (e.g. the
    generalized-alpha pseudo-acceleration) are in ``extra``.
    """

    t: float
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    lam: np.ndarray
    extra: dict = field(default_factory=dict)
    constraint_residual: float = 0.0           # max |C(q, t)|
    velocity_constraint_residual: float = 0.0  # max |C_q v + C_t|
    n_newton: int = 0                          # Newton iterations of the step
    h: float = 0.0                             # step that produced this state


@dataclass
class Solution:
    """Result of :func:`simulate` (or of :func:`ancflex.io.results.read_results`).

    Attributes
    ----------
    t : ndarray, shape (n,)
        Times of the recorded (accepted) steps, the initial time first.  At an event the
        post-event state is recorded (the jump is in ``events``).
    q, v, a : ndarray, shape (n, ndof)
        Coordinates, velocities, accelerations.
    lam : ndarray, shape (n, m_max)
        Constraint multipliers (sign: ``M q'' + C_q^T lam = f``), padded with NaN when the
        active set has fewer than ``m_max`` rows; ``n_active[i]`` is the row count at step i.
    n_active : ndarray of int, shape (n,)
    constraint_residual, velocity_constraint_residual : ndarray, shape (n,)
        ``max |C|`` and ``max |C_q v + C_t|`` per step (drift monitoring).
    energy : ndarray, shape (n,) or None
        ``system.energy(q, v)`` per step when the system has that method.
    h : ndarray, shape (n,)
        Step length that led to each state (0 for the first).
    events : list of EventRecord
    status : int
        0 end reached, 1 terminal event, 2 stopped by callback, -1 failed.
    message : str
    success : bool
        ``status >= 0``.
    stats : dict
        Counters (``n_steps``, ``n_newton``, ``n_jac``, ``n_factorizations``, ``n_rejected``,
        ``n_force``, ``n_events``, ``n_event_trials``), ``max_constraint_residual``,
        ``min_step_used``, ``wall_time``.
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    lam: np.ndarray
    n_active: np.ndarray
    constraint_residual: np.ndarray
    velocity_constraint_residual: np.ndarray
    energy: np.ndarray | None
    h: np.ndarray
    events: list
    status: int
    message: str
    success: bool
    stats: dict

    def multipliers(self, i: int) -> np.ndarray:
        """The active multipliers of step ``i`` (without the NaN padding)."""
        return self.lam[i, : self.n_active[i]]


def _pad(rows: list[np.ndarray], width: int) -> np.ndarray:
    out = np.full((len(rows), width), np.nan)
    for i, r in enumerate(rows):
        out[i, : r.size] = r
    return out


class Integrator:
    """Base class of the implicit integrators of ``M q'' + C_q^T lam = f``, ``C = 0``.

    Not instantiated directly; see :class:`~ancflex.integrate.GeneralizedAlpha`.

    Parameters
    ----------
    system : MechanicalSystem
    t0, t_bound : float
        Start and end time (``t_bound > t0``).
    h : float
        Nominal (constant) step.  The step is halved after a failed Newton iteration (down to
        ``min_step``) and doubled back after ``STEP_GROW_AFTER`` good steps (generalized-alpha
        with ``regrow_check=True``: only when its local error estimate allows it); there is no
        other local error control.  Steps are shortened to land exactly on ``t_bound`` and on
        time events.
    events : sequence of StateEvent / TimeEvent
    min_step : float, optional
        Smallest step allowed after halvings; default ``h / 2**DEFAULT_MAX_HALVINGS``.
        ``min_step = h`` forbids step reduction.
    newton : {'full', 'modified'}
        Full Newton (new tangent and factorisation every iteration) or modified Newton
        (factorisation re-used across iterations and steps, refreshed when convergence is
        slow, the step changes or the active set changes).
    rtol, atol : float
        Newton tolerances: converged when the increment and the scaled residual, weighted by
        ``1 / (atol + rtol |q|)``, are both <= 1 (see ``GeneralizedAlpha``).
    maxiter : int
        Newton iterations per attempt.
    linear_solver : {'auto', 'dense', 'sparse'}
    constraint_hessian : {'auto', 'fd', 'none'}
        How ``d(C_q^T lam)/dq`` enters the iteration matrix: 'auto' = the system's
        ``constraint_force_jacobian`` if present, nothing if ``system.linear_constraints``
        is true, finite differences otherwise; 'fd' forces finite differences; 'none'
        leaves it out (Newton then converges linearly for nonlinear constraints).
    """

    name: ClassVar[str] = ""
    order: ClassVar[int] = 0

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        if cls.name:
            _REGISTRY[cls.name] = cls

    def __init__(self, system: MechanicalSystem, t0: float, t_bound: float, h: float, *,
                 events: Sequence = (), min_step: float | None = None,
                 newton: str = "full", rtol: float = _nw.NEWTON_RTOL,
                 atol: float = _nw.NEWTON_ATOL, maxiter: int = _nw.NEWTON_MAXITER,
                 linear_solver: str = "auto", constraint_hessian: str = "auto"):
        if not isinstance(system, MechanicalSystem):
            raise InputError("system does not implement the MechanicalSystem protocol "
                             "(see ancflex.system)")
        t0, t_bound, h = float(t0), float(t_bound), float(h)
        if not (math.isfinite(t0) and math.isfinite(t_bound) and t_bound > t0):
            raise InputError(f"t_span must be finite with t_end > t0, got ({t0}, {t_bound})")
        if not (h > 0 and math.isfinite(h)):
            raise InputError(f"h must be positive, got {h}")
        if min_step is None:
            min_step = h / 2**DEFAULT_MAX_HALVINGS
        if not (0 < min_step <= h):
            raise InputError(f"min_step must be in (0, h], got {min_step}")
        if newton not in ("full", "modified"):
            raise InputError(f"newton must be 'full' or 'modified', got {newton!r}")
        if not (rtol >= 0 and atol >= 0 and rtol + atol > 0):
            raise InputError(f"rtol, atol must be >= 0 and not both 0, got {rtol}, {atol}")
        if int(maxiter) < 1:
            raise InputError(f"maxiter must be >= 1, got {maxiter}")
        if constraint_hessian not in ("auto", "fd", "none"):
            raise InputError("constraint_hessian must be 'auto', 'fd' or 'none', "
                             f"got {constraint_hessian!r}")
        self.state_events: list[tuple[int, StateEvent]] = []
        self.time_events: list[tuple[int, TimeEvent]] = []
        for i, ev in enumerate(events):
            if isinstance(ev, StateEvent):
                self.state_events.append((i, ev))
            elif isinstance(ev, TimeEvent):
                self.time_events.append((i, ev))
            else:
                raise InputError(f"events[{i}] is not a StateEvent or TimeEvent: {ev!r}")
        self.time_events.sort(key=lambda ie: ie[1].time)
        self._next_time_event = 0
        while (self._next_time_event < len(self.time_events)
               and self.time_events[self._next_time_event][1].time < t0):
            self._next_time_event += 1

        self.system = system
        self.t0, self.t_bound = t0, t_bound
        self.h_nominal = h
        self.h = h
        self.min_step = float(min_step)
        self.newton = newton
        self.rtol, self.atol, self.maxiter = float(rtol), float(atol), int(maxiter)
        self.constraint_hessian = constraint_hessian
        self.linear_solver_option = linear_solver
        self.ndof = int(system.ndof)

        self.M = system.mass()
        if self.M.shape != (self.ndof, self.ndof):
            raise InputError(f"mass() has shape {self.M.shape}, expected ({self.ndof}, {self.ndof})")
        self.linear_solver = choose_linear_solver(linear_solver, self.ndof, self.M)
        if self.linear_solver == "sparse":
            self.M = sp.csr_matrix(self.M)
        else:
            self.M = to_dense(self.M)
        self._mass_lu = None   # factored on first use: a constrained model may have coordinates
                               # without mass (unused gradients held by constraints)

        self.status = "running"
        self.message = ""
        self.failure: NewtonFailure | None = None
        self.terminated_by_event = False
        self.n_steps = 0
        self.n_newton = 0
        self.n_jac = 0
        self.n_factorizations = 0
        self.n_rejected = 0
        self.n_force = 0
        self.n_event_trials = 0
        self.events_fired: list[EventRecord] = []
        self._n_good = 0
        self.min_step_used = h
        self._grid_t0, self._grid_k = t0, 0

        q0, v0 = system.initial_state()
        q0 = np.array(q0, dtype=float).reshape(-1)
        v0 = np.array(v0, dtype=float).reshape(-1)
        if q0.size != self.ndof or v0.size != self.ndof:
            raise InputError(f"initial_state() sizes {q0.size}, {v0.size} differ from ndof "
                             f"{self.ndof}")
        self._check_initial_consistency(t0, q0, v0)
        self.state = self._init_state(t0, q0, v0)
        self._g_last = [float(ev.g(t0, self.state.q, self.state.v)) for _, ev in self.state_events]

    # ----------------------------------------------------------------- public interface
    @property
    def _mass_solver(self) -> LinearSolver:
        if self._mass_lu is None:
            self._mass_lu = LinearSolver(self.M, self.linear_solver, what="mass matrix")
        return self._mass_lu

    @property
    def t(self) -> float:
        return self.state.t

    @property
    def q(self) -> np.ndarray:
        return self.state.q

    @property
    def v(self) -> np.ndarray:
        return self.state.v

    @property
    def a(self) -> np.ndarray:
        return self.state.a

    @property
    def lam(self) -> np.ndarray:
        return self.state.lam

    @property
    def stats(self) -> dict:
        return dict(n_steps=self.n_steps, n_newton=self.n_newton, n_jac=self.n_jac,
                    n_factorizations=self.n_factorizations, n_rejected=self.n_rejected,
                    n_force=self.n_force, n_events=len(self.events_fired),
                    n_event_trials=self.n_event_trials, min_step_used=self.min_step_used)

    def step(self) -> str | None:
        """Take one accepted step (possibly shortened to an event or stop time).

        Returns ``None`` on success, the failure message otherwise (then
        ``status == 'failed'``).  Stepping a finished or failed integrator raises
        ``RuntimeError``.  Events fired in the step are appended to ``events_fired``.
        """
        if self.status != "running":
            raise RuntimeError("attempt to step on a finished or failed integrator")
        st = self.state
        t_stop, time_event = self.t_bound, None
        if self._next_time_event < len(self.time_events):
            te = self.time_events[self._next_time_event]
            if te[1].time <= self.t_bound:
                t_stop, time_event = te[1].time, te
        remaining = t_stop - st.t
        h = self.h
        landing = h >= remaining * (1.0 - 1e-12) or remaining - h < STOP_SNAP * h
        if landing:
            h = remaining
        check = getattr(self.system, "check_step", None)
        while True:
            try:
                new = self._attempt(st, h)
                why = None if check is None else check(st.t, st.q, st.v, new.t, new.q, new.v)
                if why:    # the system rejects the step (e.g. contact penetration too deep)
                    raise NewtonFailure(why, t=new.t, q=new.q)
                break
            except NewtonFailure as exc:
                self.n_rejected += 1
                if 0.5 * h < self.min_step * (1.0 - 1e-12):
                    self.failure = exc
                    self.status = "failed"
                    self.message = (f"step from t={st.t:.9g} failed with h={h:.3g} (no further "
                                    f"reduction: min_step={self.min_step:.3g}): {exc.message}")
                    return self.message
                h *= 0.5
                self.h = min(self.h, h)
                self._n_good = 0
                landing = False
        uniform = not landing and h == self.h_nominal
        if landing:
            new.t = t_stop
        elif uniform:
            # on a uniform stretch the time is t_anchor + k h, not a running sum (which
            # drifts to 0.49999999999997 where 0.5 is meant)
            new.t = self._grid_t0 + (self._grid_k + 1) * h
        self.min_step_used = min(self.min_step_used, h)

        # state events: locate the earliest crossing within the step
        fired: list[tuple[int, StateEvent, float]] = []
        if self.state_events:
            g_new = [float(ev.g(new.t, new.q, new.v)) for _, ev in self.state_events]
            crossed = [k for k, (_, ev) in enumerate(self.state_events)
                       if ev.crossed(self._g_last[k], g_new[k])]
            if crossed:
                try:
                    new, h, g_new, fired = self._locate_events(st, h, new, g_new, crossed)
                except NewtonFailure as exc:     # a failure like any other: data, not a crash
                    self.failure = exc
                    self.status = "failed"
                    self.message = exc.message
                    return self.message
                landing = False  # the stop time was not reached
        self._accept(new, h)
        if uniform and not fired:
            self._grid_k += 1
        else:
            self._grid_t0, self._grid_k = self.state.t, 0

        # events: apply actions, then restart consistently
        records = []
        for k, ev, gval in fired:
            records.append(self._fire(ev, self.state_events[k][0], "state", gval))
        if landing and time_event is not None:
            self._next_time_event += 1
            records.append(self._fire(time_event[1], time_event[0], "time", float("nan")))
        if records:
            self.state = self._restart(self.state)
            self._g_last = [float(ev.g(self.state.t, self.state.q, self.state.v))
                            for _, ev in self.state_events]
        elif self.state_events:
            self._g_last = g_new
        if any(r.terminal for r in records):
            self.status = "finished"
            self.terminated_by_event = True
            self.message = STATUS_MESSAGES[1]
        elif self.t_bound - self.state.t <= 1e-12 * max(1.0, abs(self.t_bound)):
            self.status = "finished"
            self.message = STATUS_MESSAGES[0]
        return None

    # ----------------------------------------------------------------- internals
    def _accept(self, new: State, h: float) -> None:
        new.h = h
        old = self.state
        self.state = new
        self.n_steps += 1
        if self.h < self.h_nominal:
            self._n_good += 1
            if self._n_good >= STEP_GROW_AFTER:
                if self._may_grow(old, new, h):
                    self.h = min(2.0 * self.h, self.h_nominal)
                self._n_good = 0

    def _may_grow(self, old: State, new: State, h: float) -> bool:
        """May the step be doubled after the accepted step ``old -> new`` of length ``h``?
        (Methods with an error estimate override this; default: yes.)"""
        return True

    def _locate_events(self, st: State, h: float, new: State, g_new, crossed):
        """Re-step from ``st`` to find the earliest crossing of the ``crossed`` events."""
        best = None
        for k in crossed:
            ev = self.state_events[k][1]

            def phi(tau, ev=ev):
                self.n_event_trials += 1
                trial = self._attempt(st, tau)
                return float(ev.g(trial.t, trial.q, trial.v)), trial

            try:
                tau, trial, _ = locate(phi, h, self._g_last[k], g_new[k], new, ev.tol)
            except NewtonFailure as exc:  # a shorter step than an accepted one failed
                exc.message = (f"locating event '{ev.name or k}' in the step from t={st.t:.9g} "
                               f"failed: {exc.message}")
                raise
            if best is None or tau < best[0]:
                best = (tau, trial)
        tau, trial = best
        g_at = [float(ev.g(trial.t, trial.q, trial.v)) for _, ev in self.state_events]
        fired = [(k, self.state_events[k][1], g_at[k]) for k in crossed
                 if self.state_events[k][1].crossed(self._g_last[k], g_at[k])]
        return trial, tau, g_at, fired

    def _fire(self, ev, index: int, kind: str, gval: float) -> EventRecord:
        st = self.state
        n_before = self.system.n_constraints()
        v_minus = st.v.copy()
        v = st.v
        if ev.action is not None:
            out = ev.action(st.t, st.q, st.v.copy())
            if out is not None:
                v = np.array(out, dtype=float).reshape(-1)
                if v.size != self.ndof:
                    raise InputError(f"event {ev.name or index!r}: action returned velocities "
                                     f"of size {v.size}, expected {self.ndof}")
        Lam = np.zeros(self.system.n_constraints())
        if ev.project:
            v, Lam = project_velocities(self.system, st.t, st.q, v, self.M, self.linear_solver)
        st.v = v
        dv = v - v_minus
        rec = EventRecord(name=ev.name or f"event{index}", kind=kind, index=index, t=st.t,
                          g=gval, n_constraints_before=n_before,
                          n_constraints_after=self.system.n_constraints(),
                          velocity_jump=dv, impulse=np.asarray(self.M @ dv).reshape(-1),
                          multiplier_impulse=Lam, terminal=bool(ev.terminal))
        self.events_fired.append(rec)
        return rec

    def _check_initial_consistency(self, t, q, v):
        m = self.system.n_constraints()
        if m == 0:
            return
        c = np.asarray(self.system.constraints(t, q), dtype=float)
        Cq = self.system.constraint_jacobian(t, q)
        cv = np.asarray(Cq @ v).reshape(-1) + np.asarray(
            self.system.constraint_time_derivative(t, q), dtype=float)
        scale = 1.0 + float(np.max(np.abs(q)))
        if np.max(np.abs(c)) > INITIAL_CONSISTENCY_TOL * scale:
            warnings.warn(f"initial coordinates violate the constraints: max|C| = "
                          f"{np.max(np.abs(c)):.3e}; the first step will jump", AncflexWarning,
                          stacklevel=3)
        vscale = 1.0 + float(np.max(np.abs(v)))
        if np.max(np.abs(cv)) > INITIAL_CONSISTENCY_TOL * vscale:
            warnings.warn(f"initial velocities violate the velocity constraints: "
                          f"max|C_q v + C_t| = {np.max(np.abs(cv)):.3e}", AncflexWarning,
                          stacklevel=3)

    # ---- constraint helpers shared by methods
    def constraint_acceleration_terms(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``zeta = (C_q v)_q v + 2 C_qt v + C_tt`` so that ``C_q a + zeta = 0``.

        Uses ``system.constraint_acceleration_terms`` when present; otherwise the central
        difference ``(Cdot(e) - Cdot(-e)) / (2 e)`` of ``Cdot(s) = C_q(q + s v, t + s) v +
        C_t(q + s v, t + s)``, with ``e = eps**(1/3) * min(1, (1 + |q|) / |v|)``; exact (zero
        truncation error) for constraints linear in q and t.
        """
        fn = getattr(self.system, "constraint_acceleration_terms", None)
        if fn is not None:
            return np.asarray(fn(t, q, v), dtype=float).reshape(-1)
        sysm = self.system
        vmax = float(np.max(np.abs(v))) if v.size else 0.0
        e = np.finfo(float).eps ** (1.0 / 3.0) * min(
            1.0, (1.0 + float(np.max(np.abs(q)))) / vmax if vmax > 0 else 1.0)

        def cdot(s):
            qs = q + s * v
            return (np.asarray(sysm.constraint_jacobian(t + s, qs) @ v).reshape(-1)
                    + np.asarray(sysm.constraint_time_derivative(t + s, qs), dtype=float))

        return (cdot(e) - cdot(-e)) / (2.0 * e)

    def consistent_accelerations(self, t: float, q: np.ndarray, v: np.ndarray):
        """Solve ``[M C_q^T; C_q 0] [a; lam] = [f; -zeta]`` for the accelerations and
        multipliers at a given ``(t, q, v)``."""
        f = np.asarray(self.system.force(t, q, v), dtype=float).reshape(-1)
        self.n_force += 1
        m = self.system.n_constraints()
        if m == 0:
            return np.asarray(self._mass_solver.solve(f)).reshape(-1), np.zeros(0)
        Cq = self.system.constraint_jacobian(t, q)
        zeta = self.constraint_acceleration_terms(t, q, v)
        try:
            if self.linear_solver == "sparse" and getattr(self, "eliminate_fixed", False):
                # fixed coordinates eliminated, Cholesky of M on the rest (ancflex.solvers._sparse)
                if getattr(self, "_accel_solver", None) is None:
                    from ..solvers._sparse import SparseIterationSolver
                    self._accel_solver = SparseIterationSolver(
                        "acceleration system [M C_q^T; C_q 0]")
                lin = self._accel_solver.factor([(self.M, 1.0)], Cq)
            else:
                lin = LinearSolver(saddle_matrix(self.M, Cq, self.linear_solver),
                                   self.linear_solver, what="acceleration system [M C_q^T; C_q 0]")
        except SingularSystemError as exc:
            raise self._explain_singular(exc, Cq) from exc
        sol = lin.solve(np.concatenate([f, -zeta]))
        return sol[: self.ndof].copy(), sol[self.ndof:].copy()

    def _explain_singular(self, exc: Exception, Cq) -> Exception:
        """A singular saddle system is most often a constraint set with dependent rows (two
        supports fixing one coordinate): name them, and the fix."""
        from ..constraints.dependency import dependent_rows, describe_rows, row_owners
        dep = dependent_rows(Cq)
        if dep is None or dep.size == 0:
            return exc
        active = getattr(self.system, "active_constraints", None)
        owners = row_owners(active()) if callable(active) else []
        where = describe_rows(dep, owners) if owners else f"rows {dep[:6].tolist()}"
        return SingularSystemError(
            f"{exc}: {dep.size} constraint rows repeat others ({where}), e.g. two supports "
            "fixing the same coordinate at a shared corner; a time integration needs "
            "independent constraints: make the node sets disjoint (the static solver drops such "
            "rows by itself)")

    def method_metadata(self) -> dict:
        """Method parameters stored in the results file (override)."""
        return {}

    # ---- to implement
    def _init_state(self, t0, q0, v0) -> State:  # pragma: no cover - abstract
        raise NotImplementedError

    def _attempt(self, state: State, h: float) -> State:  # pragma: no cover - abstract
        raise NotImplementedError

    def _restart(self, state: State) -> State:  # pragma: no cover - abstract
        raise NotImplementedError


# --------------------------------------------------------------------------- driver
class _Recorder:
    """Accepted steps of a run: single steps (``add``) and compiled chunks (``add_block``)
    are kept as blocks of rows and stacked once at the end (:meth:`arrays`), so a chunk of
    steps costs a few array references, not a Python object per row."""

    def __init__(self, energy_fn):
        self.energy_fn = energy_fn
        self.blocks: list[tuple] = []     # (t, q, v, a, lam, c, cv, e, h), rows in order
        self.rows: list[tuple] = []       # single steps not yet stacked into a block

    def add(self, st: State) -> float:
        e = float(self.energy_fn(st.q, st.v)) if self.energy_fn is not None else float("nan")
        self.rows.append((st.t, st.q.copy(), st.v.copy(), st.a.copy(), st.lam.copy(),
                          st.constraint_residual, st.velocity_constraint_residual, e, st.h))
        return e

    def _flush_rows(self) -> None:
        if not self.rows:
            return
        rows, self.rows = self.rows, []
        t, q, v, a, lam, c, cv, e, h = zip(*rows)
        self.blocks.append((np.array(t, dtype=float), np.array(q), np.array(v), np.array(a),
                            list(lam), np.array(c, dtype=float), np.array(cv, dtype=float),
                            np.array(e, dtype=float), np.array(h, dtype=float)))

    def add_block(self, blk) -> np.ndarray:
        """Rows of a compiled chunk (``GeneralizedAlpha.advance``); returns the energies."""
        if blk.energy is not None:
            e = blk.energy
        elif self.energy_fn is not None:
            e = np.array([float(self.energy_fn(q, v)) for q, v in zip(blk.q, blk.v)])
        else:
            e = np.full(len(blk), np.nan)
        self._flush_rows()
        self.blocks.append((np.asarray(blk.t, dtype=float), blk.q, blk.v, blk.a, blk.lam,
                            np.asarray(blk.constraint_residual, dtype=float),
                            np.asarray(blk.velocity_constraint_residual, dtype=float),
                            np.asarray(e, dtype=float), np.full(len(blk), float(blk.h))))
        return e

    def arrays(self) -> dict:
        """The stacked rows: ``t, q, v, a, c, cv, e, h`` and ``lam`` (NaN-padded to the
        widest active set) with ``n_active``."""
        self._flush_rows()
        B = self.blocks
        out = {k: np.concatenate([b[i] for b in B]) if B else np.zeros(0)
               for i, k in ((0, "t"), (5, "c"), (6, "cv"), (7, "e"), (8, "h"))}
        for i, k in ((1, "q"), (2, "v"), (3, "a")):
            out[k] = np.concatenate([b[i] for b in B]) if B else np.zeros((0, 0))
        widths = []
        for b in B:
            lam = b[4]
            widths.append(np.full(len(lam), lam.shape[1], dtype=int) if isinstance(lam, np.ndarray)
                          else np.array([r.size for r in lam], dtype=int))
        n_active = np.concatenate(widths) if widths else np.zeros(0, dtype=int)
        m_max = int(n_active.max()) if n_active.size else 0
        parts = []
        for b in B:
            lam = b[4]
            if isinstance(lam, np.ndarray) and lam.shape[1] == m_max:
                parts.append(lam)
            elif isinstance(lam, np.ndarray):
                parts.append(_pad(list(lam), m_max))
            else:
                parts.append(_pad(lam, m_max))
        out["lam"] = np.concatenate(parts) if parts else np.zeros((0, 0))
        out["n_active"] = n_active
        return out


_CONTROLLER: list = [None, -1]


def _blas_controller():
    """A ``threadpoolctl.ThreadpoolController``, re-scanned only when modules were imported
    since the last call (the scan of the loaded libraries costs milliseconds, as much as a
    whole small compiled run)."""
    nmod = len(sys.modules)
    if _CONTROLLER[0] is None or _CONTROLLER[1] != nmod:
        from threadpoolctl import ThreadpoolController
        _CONTROLLER[0], _CONTROLLER[1] = ThreadpoolController(), nmod
    return _CONTROLLER[0]


class _PlainProgress:
    """A progress line every :data:`PLAIN_PROGRESS_EVERY` seconds on stderr, for runs whose
    stderr is a log file or a pipe (a tqdm bar there is one endless line, or nothing)."""

    def __init__(self, t0: float, t_end: float):
        self.t0, self.t_end, self.t = t0, t_end, t0
        self.start = self.last = time.monotonic()

    def update(self, dt: float) -> None:
        self.t += dt
        now = time.monotonic()
        if now - self.last >= PLAIN_PROGRESS_EVERY:
            self.last = now
            frac = (self.t - self.t0) / (self.t_end - self.t0)
            el = now - self.start
            left = el * (1.0 - frac) / frac if frac > 0 else float("nan")
            print(f"t = {self.t:.6g} of {self.t_end:.6g} s ({frac:.0%}), {el:.0f} s elapsed, "
                  f"about {left:.0f} s left", file=sys.stderr, flush=True)

    def close(self) -> None:
        pass


#: seconds between two plain progress lines (stderr not a terminal)
PLAIN_PROGRESS_EVERY = 5.0


def simulate(system: MechanicalSystem, t_span: tuple[float, float], h: float, *,
             method: str | type[Integrator] = "generalized-alpha",
             events: Sequence = (), writer: Any = None, callback=None, observers: Sequence = (),
             progress: bool | None = None, throw: bool = True, blas_threads: int | None = 1,
             metadata: dict | None = None, **options) -> Solution:
    """Integrate a constrained mechanical system over ``t_span`` with nominal step ``h``.

    .. math::

        M \\ddot q + C_q^T \\lambda = f(t, q, \\dot q), \\qquad C(q, t) = 0

    Parameters
    ----------
    system : MechanicalSystem
        Full or reduced model; only the protocol of :mod:`ancflex.system` is used.
    t_span : (t0, t_end)
    h : float
        Nominal step.
    method : str or Integrator subclass
        ``'generalized-alpha'`` (default).
    events : sequence of StateEvent / TimeEvent
    writer : str, os.PathLike or writer object, optional
        A path opens an :class:`ancflex.io.results.ResultsWriter` (HDF5) that is closed at
        the end; an object with ``begin``, ``append``, ``add_event``, ``finish`` is used as
        is (not closed).  Every accepted step is appended as it is taken.
    callback : callable ``callback(integrator) -> bool | None``, optional
        Called after every accepted step; a true return value stops the run (status 2).
    observers : sequence of callables ``ob(integrator)``, optional
        Called at the initial state and after every accepted step (they cannot stop the run);
        ``ob.finish(solution)`` is called at the end when it exists (e.g. the error indicator
        of a reduced model, :mod:`ancflex.reduction.indicator`).
    progress : bool or "plain", optional
        ``True``: a tqdm progress bar; ``"plain"``: a line on stderr every few seconds;
        ``False``: nothing; default: the bar when stderr is a terminal, else plain lines.
    throw : bool
        Raise :class:`~ancflex.errors.ConvergenceError` when a step fails (after the results
        file has been finished).  With ``throw=False`` the failed :class:`Solution` is
        returned (``success=False``).
    blas_threads : int or None
        Limit the BLAS thread pool for the run (``threadpoolctl``); ``None`` leaves it.
    metadata : dict, optional
        Stored as attributes in the results file.
    **options
        Passed to the method (e.g. ``rho_inf``, ``newton``, ``rtol``, ``min_step``); unknown
        keywords raise ``TypeError``.

    Returns
    -------
    Solution
    """
    if isinstance(method, str):
        if method not in _REGISTRY:
            raise InputError(f"unknown method {method!r}; available: {sorted(_REGISTRY)}")
        cls = _REGISTRY[method]
    elif isinstance(method, type) and issubclass(method, Integrator):
        cls = method
    else:
        raise InputError(f"method must be a name or an Integrator subclass, got {method!r}")
    t0, t_end = t_span
    wall0 = time.perf_counter()

    own_writer = False
    if isinstance(writer, (str, os.PathLike)):
        from ..io.results import ResultsWriter
        # a reduced model writes full coordinates (and its own in /reduced)
        reduced = hasattr(system, "expand")
        writer = ResultsWriter(writer, reduced=system if reduced else None,
                               model=None if reduced else system)
        own_writer = True

    limiter = None
    if blas_threads is not None:
        limiter = _blas_controller().limit(limits=int(blas_threads), user_api="blas")
    try:
        integ = cls(system, t0, t_end, h, events=events, **options)
        energy_fn = getattr(system, "energy", None)
        rec = _Recorder(energy_fn)
        if writer is not None:
            meta = {"method": cls.name, "h": float(h), "t0": float(t0), "t_end": float(t_end)}
            meta.update(integ.method_metadata())
            meta.update(metadata or {})
            writer.begin(integ.ndof, metadata=meta)

        def record(st):
            e = rec.add(st)
            if writer is not None:
                writer.append(st.t, st.q, st.v, st.a, st.lam,
                              constraint_residual=st.constraint_residual,
                              velocity_constraint_residual=st.velocity_constraint_residual,
                              energy=e, h=st.h, n_newton=st.n_newton)

        record(integ.state)
        for ob in observers:
            ob(integ)
        bar = None
        if progress is None:        # a bar on a terminal; plain lines in logs and pipes
            progress = True if sys.stderr.isatty() else "plain"
        if progress == "plain":
            bar = _PlainProgress(float(t0), float(t_end))
        elif progress:
            from tqdm import tqdm
            bar = tqdm(total=float(t_end - t0), unit="s", unit_scale=False,
                       bar_format="{l_bar}{bar}| t={n:.4g}/{total:.4g} s [{elapsed}<{remaining}]")
        status = None
        n_fired = 0
        # compiled chunks of ordinary steps (GeneralizedAlpha.advance) when nothing needs
        # to see every step in Python; rows of about CHUNK_DOUBLES doubles per array
        # (observers, like the reduced model's error indicator, see every step)
        advance = (getattr(integ, "advance", None) if callback is None and not observers
                   else None)
        chunk = int(min(1000, max(16, CHUNK_DOUBLES // max(integ.ndof, 1))))
        try:
            while integ.status == "running":
                t_prev = integ.t
                blk = advance(chunk) if advance is not None else None
                if blk is not None:
                    e = rec.add_block(blk)
                    if writer is not None:
                        for i in range(len(blk)):
                            writer.append(blk.t[i], blk.q[i], blk.v[i], blk.a[i], blk.lam[i],
                                          constraint_residual=blk.constraint_residual[i],
                                          velocity_constraint_residual=(
                                              blk.velocity_constraint_residual[i]),
                                          energy=e[i], h=blk.h, n_newton=int(blk.n_newton[i]))
                    if bar is not None:
                        bar.update(integ.t - t_prev)
                    continue
                msg = integ.step()
                if msg is not None:
                    break
                record(integ.state)
                for ob in observers:
                    ob(integ)
                for ev in integ.events_fired[n_fired:]:
                    if writer is not None:
                        writer.add_event(ev)
                n_fired = len(integ.events_fired)
                if bar is not None:
                    bar.update(integ.t - t_prev)
                if callback is not None and callback(integ):
                    status = 2
                    break
        finally:
            if bar is not None:
                bar.close()
        if integ.status == "failed":
            status = -1
        elif status is None:
            status = 1 if integ.terminated_by_event else 0
        message = integ.message if status == -1 else STATUS_MESSAGES[status]
        stats = integ.stats
        R = rec.arrays()
        stats["max_constraint_residual"] = float(np.max(R["c"]))
        stats["max_velocity_constraint_residual"] = float(np.max(R["cv"]))
        stats["wall_time"] = time.perf_counter() - wall0
        energy = R["e"] if energy_fn is not None else None
        solution = Solution(
            t=R["t"], q=R["q"], v=R["v"], a=R["a"], lam=R["lam"], n_active=R["n_active"],
            constraint_residual=R["c"], velocity_constraint_residual=R["cv"],
            energy=energy, h=R["h"], events=list(integ.events_fired), status=status,
            message=message, success=status >= 0, stats=stats)
        for ob in observers:
            if hasattr(ob, "finish"):
                ob.finish(solution)
        if writer is not None:
            writer.finish(status=status, message=message, stats=stats)
    finally:
        if own_writer:
            writer.close()
        if limiter is not None:
            limiter.restore_original_limits()
    if status == -1 and throw:
        f = integ.failure
        raise ConvergenceError(integ.message, where=f"t={f.t:.9g}", q=f.q,
                               residual=f.residual, iterations=f.iterations)
    return solution
