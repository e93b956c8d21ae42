"""State and time events: latches that switch on and off during a run.

A **state event** is a scalar function ``g(t, q, v)`` whose zero crossing (in a given
direction) triggers an **action**.  After every accepted step the integrator compares the
signs of ``g`` at the two ends; on a crossing it *locates* the event time by re-stepping from
the last accepted state with shorter steps (Illinois regula falsi on the step length, each
trial being a full implicit step), until the bracket is shorter than ``tol`` (default
:data:`EVENT_TOL` = 1e-9 s).  The step is then taken to the end of the bracket that lies past
the crossing, the action is applied and the integration restarts consistently:

1. ``action(t, q, v)`` may change the system's active constraint set (e.g. switch a latch on)
   and may return new velocities (otherwise ``None``);
2. if ``project=True`` (default), the velocities are projected onto the new velocity
   constraints ``C_q v + C_t = 0`` with the mass-weighted (momentum-consistent) projection of
   an inelastic impact, :func:`project_velocities`:

   .. math::

      v^+ = v^- - M^{-1} C_q^T (C_q M^{-1} C_q^T)^{-1} (C_q v^- + C_t),

   whose generalized impulse ``M (v+ - v-) = -C_q^T Lambda`` is reported (``Lambda`` the
   multiplier impulse, with the sign convention of ``M q'' + C_q^T lam = f``);
3. accelerations and multipliers are recomputed from the new active set.

A **time event** fires at ``t = time`` exactly: the integrator shortens the step to land
on it.

Every fired event is stored as an :class:`EventRecord` in ``Solution.events`` and in the
results file.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .newton import LinearSolver, saddle_matrix

#: Default event location tolerance (seconds): the located event time is within this
#: distance of the zero of ``g`` along the discrete solution.
EVENT_TOL = 1e-9
#: Maximum regula-falsi iterations when locating one event.
EVENT_MAXITER = 100


@dataclass
class StateEvent:
    """A state event ``g(t, q, v) = 0``.

    Parameters
    ----------
    g : callable ``g(t, q, v) -> float``
    action : callable ``action(t, q, v) -> ndarray | None``, optional
        Called at the located event time; may change the system's active constraints and may
        return new velocities.  ``None``: the event is only recorded.
    direction : {-1, 0, 1}
        ``+1`` triggers when ``g`` goes from negative to non-negative, ``-1`` from positive to
        non-positive, ``0`` both.
    terminal : bool
        Stop the integration after the action.
    project : bool
        Project the velocities onto the (new) velocity constraints after the action
        (inelastic impact, see the module docstring).
    tol : float
        Location tolerance on the event time.
    name : str
    """

    g: Callable[[float, np.ndarray, np.ndarray], float]
    action: Callable | None = None
    direction: int = 0
    terminal: bool = False
    project: bool = True
    tol: float = EVENT_TOL
    name: str = ""

    def __post_init__(self):
        if self.direction not in (-1, 0, 1):
            raise ValueError(f"direction must be -1, 0 or 1, got {self.direction!r}")
        if not self.tol > 0:
            raise ValueError(f"tol must be positive, got {self.tol!r}")

    def crossed(self, g0: float, g1: float) -> bool:
        up = g0 < 0.0 <= g1
        down = g0 > 0.0 >= g1
        return (up and self.direction >= 0) or (down and self.direction <= 0)


@dataclass
class TimeEvent:
    """An event at a fixed time ``time`` (the integrator steps exactly onto it).

    ``action``, ``terminal``, ``project`` and ``name`` as for :class:`StateEvent`.
    """

    time: float
    action: Callable | None = None
    terminal: bool = False
    project: bool = True
    name: str = ""


@dataclass
class EventRecord:
    """One fired event.

    Attributes
    ----------
    name : str
    kind : {'state', 'time'}
    index : int
        Position of the event in the list passed to the integrator.
    t : float
        Event time (for a state event: the located time, past the crossing).
    g : float
        Value of ``g`` at ``t`` (state events; NaN for time events).
    n_constraints_before, n_constraints_after : int
    velocity_jump : ndarray, shape (ndof,)
        ``v+ - v-`` (from the action and the projection together).
    impulse : ndarray, shape (ndof,)
        Generalized impulse ``M (v+ - v-)``.
    multiplier_impulse : ndarray, shape (m_after,)
        ``Lambda`` with ``M (v+ - v-) = -C_q^T Lambda`` (projection part; zeros when
        ``project`` is False or nothing was to be projected).
    terminal : bool
        The event stopped the integration.
    """

    name: str
    kind: str
    index: int
    t: float
    g: float = float("nan")
    n_constraints_before: int = 0
    n_constraints_after: int = 0
    velocity_jump: np.ndarray = field(default_factory=lambda: np.zeros(0))
    impulse: np.ndarray = field(default_factory=lambda: np.zeros(0))
    multiplier_impulse: np.ndarray = field(default_factory=lambda: np.zeros(0))
    terminal: bool = False


def project_velocities(system, t: float, q: np.ndarray, v: np.ndarray, M,
                       kind: str = "dense") -> tuple[np.ndarray, np.ndarray]:
    """Mass-weighted projection of ``v`` onto ``C_q v + C_t = 0``.

    Returns ``(v_plus, Lambda)`` with ``M (v_plus - v) = -C_q^T Lambda``; this is the
    velocity after a perfectly inelastic impact on the active constraints, which conserves
    every momentum component that the constraint impulses do not act on.  Solved as the
    saddle-point system ``[M C_q^T; C_q 0] [dv; Lambda] = [0; -(C_q v + C_t)]``, which needs
    no inverse of ``M`` (coordinates without mass but held by constraints are fine).
    """
    m = system.n_constraints()
    if m == 0:
        return v.copy(), np.zeros(0)
    Cq = system.constraint_jacobian(t, q)
    Ct = np.asarray(system.constraint_time_derivative(t, q), dtype=float)
    rhs = np.asarray(Cq @ v).reshape(-1) + Ct
    n = v.size
    sol = LinearSolver(saddle_matrix(M, Cq, kind), kind, what="impact system [M C_q^T; C_q 0]").solve(
        np.concatenate([np.zeros(n), -rhs]))
    return v + sol[:n], sol[n:]


def locate(phi: Callable[[float], tuple[float, object]], tau1: float, g0: float, g1: float,
           payload1, tol: float, maxiter: int = EVENT_MAXITER):
    """Locate the sign change of ``phi`` on ``(0, tau1]`` by the Illinois method.

    ``phi(tau) -> (g, payload)`` is one trial step of length ``tau`` from the last accepted
    state.  ``g0 = g(0)``, ``(g1, payload1) = phi(tau1)``.  Returns ``(tau, g, payload, n)``
    Returns ``(tau, payload, n)``: the end of the final bracket that lies past the crossing
    (``|bracket| <= tol``), its trial payload and the number of trial steps taken.
    """
    lo, hi = 0.0, tau1
    glo, ghi, phi_hi = g0, g1, payload1
    side = 0
    n = 0
    while hi - lo > tol and n < maxiter:
        # regula falsi point, kept away from the bracket ends
        tau = hi - ghi * (hi - lo) / (ghi - glo) if ghi != glo else 0.5 * (lo + hi)
        margin = 0.25 * tol
        tau = min(max(tau, lo + margin), hi - margin)
        g, payload = phi(tau)
        n += 1
        if (g < 0.0) == (glo < 0.0) and g != 0.0:
            # same sign as the lower end: root in (tau, hi]
            lo, glo = tau, g
            if side == -1:
                ghi *= 0.5
            side = -1
        else:
            hi, ghi, phi_hi = tau, g, payload
            if side == 1:
                glo *= 0.5
            side = 1
        if g == 0.0:
            break
    # ghi may have been halved by Illinois: return the true value from the payload's step
    return hi, phi_hi, n
