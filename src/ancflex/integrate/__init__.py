"""Implicit time integration of the index-3 DAE of constrained mechanical systems.

.. math::

    M \\ddot q + C_q^T \\lambda = f(t, q, \\dot q), \\qquad C(q, t) = 0 \\quad
    \\text{(seed eq. 10)}

Workflow::

    from ancflex.integrate import simulate, StateEvent
    sol = simulate(system, (0.0, 1.0), 1e-3, rho_inf=0.8, writer="run.h5")
    sol.t, sol.q, sol.lam, sol.constraint_residual, sol.stats

* :func:`simulate` -- driver returning a :class:`Solution` (``throw=True`` raises
  :class:`~ancflex.errors.ConvergenceError` on failure, after finishing the results file);
* :class:`GeneralizedAlpha` -- the integrator object (``step()``, ``status``, counters),
  usable directly;
* :class:`StateEvent`, :class:`TimeEvent`, :class:`EventRecord` -- latches switching on and
  off (:mod:`ancflex.integrate.events`);
* :func:`chung_hulbert_parameters` -- ``(alpha_m, alpha_f, beta, gamma)`` from ``rho_inf``.

The integrator uses only the :class:`~ancflex.system.MechanicalSystem` protocol, so full and
Craig-Bampton reduced models run through the same code.
"""
from .base import STATUS_MESSAGES, Integrator, Solution, State, simulate
from .events import EVENT_TOL, EventRecord, StateEvent, TimeEvent, project_velocities
from .generalized_alpha import DEFAULT_RHO_INF, GeneralizedAlpha, chung_hulbert_parameters

__all__ = [
    "DEFAULT_RHO_INF",
    "EVENT_TOL",
    "STATUS_MESSAGES",
    "EventRecord",
    "GeneralizedAlpha",
    "Integrator",
    "Solution",
    "State",
    "StateEvent",
    "TimeEvent",
    "chung_hulbert_parameters",
    "project_velocities",
    "simulate",
]
