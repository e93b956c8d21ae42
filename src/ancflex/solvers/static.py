"""Nonlinear static equilibrium: Newton's method with load stepping.

Solves, for load factors ``lambda_k = k / n_steps``,

.. math::

    \\lambda\\, Q_{ext}(t, q) - Q_{int}(q) - C_q^T \\mu = 0, \\qquad C(q, t) = 0,

each step from the previous solution, with the exact tangent
``[[K_int - lambda dQ_ext/dq, C_q^T], [C_q, 0]]``.  Loads are taken at their amplitude at
time ``t`` (default 1) and scaled by ``lambda``; the multipliers ``mu`` are the reaction forces.
A step whose Newton iteration fails is cut in half (up to ``max_cuts`` times) before a
:class:`~ancflex.errors.ConvergenceError` says which load step failed.
"""
from __future__ import annotations

import inspect
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from .._threads import single_threaded_blas
from ..errors import ConvergenceError, InputError, SingularSystemError
from ._linalg import Factorized, saddle_matrix
from ._result import save_result

log = logging.getLogger(__name__)

NEWTON_MAXITER = 25
NEWTON_RTOL = 1e-10
MAX_CUTS = 8
INCREMENT_RTOL = 1e-10
#: residual round-off floor relative to |K| |q| (a few hundred machine epsilons)
ROUNDOFF = 1e-13


@dataclass
class StaticResult:
    """Equilibrium path: ``q[k]`` at ``load_factor[k]``, reactions ``lam[k]``."""

    load_factor: np.ndarray
    q: np.ndarray
    lam: list[np.ndarray]
    iterations: list[int]
    success: bool = True
    message: str = "converged"
    stats: dict = field(default_factory=dict)

    @property
    def q_final(self) -> np.ndarray:
        return self.q[-1]

    def to_dict(self) -> dict:
        return {"load_factor": self.load_factor.tolist(), "iterations": self.iterations,
                "success": self.success, "message": self.message, "q_final": self.q[-1].tolist(),
                "reactions_final": self.lam[-1].tolist() if self.lam else []}

    def save(self, path: str | Path) -> Path:
        """Write ``.json`` (summary, final state) or ``.h5`` (the whole path) by suffix."""
        return save_result(path, self.to_dict(),
                           {"load_factor": self.load_factor, "q": self.q, "iterations": self.iterations},
                           {"success": self.success, "message": self.message})


@single_threaded_blas
def solve_static(system, *, n_steps: int = 10, t: float = 1.0, q_start: np.ndarray | None = None,
                 tol: float = NEWTON_RTOL, max_iter: int = NEWTON_MAXITER,
                 max_cuts: int = MAX_CUTS) -> StaticResult:
    """Static equilibrium of ``system`` under its loads, by Newton with ``n_steps`` load steps.

    Parameters
    ----------
    system : MechanicalSystem
        Needs ``internal_force_and_tangent(q)``, ``external_force(t, q)``,
        ``external_jacobians(t, q)`` and the constraint methods.
    n_steps : int
        Equal load increments (cut in half on failure).
    tol : float
        Newton stops when the residual norm is below ``tol`` times the load scale and the
        increment is below ``tol`` times the coordinate scale.

    Raises
    ------
    ConvergenceError
        When a load step cannot converge even after ``max_cuts`` halvings.
    """
    if int(n_steps) < 1:
        raise InputError(f"n_steps must be >= 1, got {n_steps}")
    q0, _ = system.initial_state()
    q = q0.copy() if q_start is None else np.asarray(q_start, dtype=float).copy()
    m = system.n_constraints()
    mu = np.zeros(m)
    lf, qs, lams, its = [0.0], [q.copy()], [mu.copy()], [0]
    lam_done, dlam = 0.0, 1.0 / int(n_steps)
    cuts = 0
    qscale = max(1.0, float(np.abs(q0).max()))
    while lam_done < 1.0 - 1e-14:
        lam_try = min(1.0, lam_done + dlam)
        try:
            q_new, mu_new, it = _newton(system, q, mu, lam_try, t, tol, max_iter, qscale,
                                        where=f"static load factor {lam_try:.4g}")
        except ConvergenceError:
            cuts += 1
            if cuts > max_cuts:
                raise
            dlam *= 0.5
            log.info("static: cutting the load increment to %.3g", dlam)
            continue
        q, mu, lam_done = q_new, mu_new, lam_try
        if it <= 4 and dlam < 1.0 / int(n_steps):     # easy step after a cut: grow again
            dlam = min(2.0 * dlam, 1.0 / int(n_steps))
        lf.append(lam_done)
        qs.append(q.copy())
        lams.append(mu.copy())
        its.append(it)
    return StaticResult(np.asarray(lf), np.asarray(qs), lams, its,
                        stats={"newton_iterations": int(sum(its)), "cuts": cuts})


def _newton(system, q, mu, lam, t, tol, max_iter, qscale, where):
    """Full Newton on the saddle-point system.

    Converged when the residual, scaled by the load, is below ``tol`` — or below its
    round-off floor ``ROUNDOFF * |K|_inf * |q|_inf``, which for slender, axially stiff
    structures lies above any fixed tolerance — or when the increment is at round-off level.
    """
    q = q.copy()
    mu = mu.copy()
    fscale = None
    res = np.inf
    n = q.size
    kw = {"dense": True} if "dense" in inspect.signature(system.internal_force_and_tangent).parameters else {}
    for it in range(max_iter + 1):
        fint, K = system.internal_force_and_tangent(q, **kw)
        fext = system.external_force(t, q)
        Cq = system.constraint_jacobian(t, q)
        C = system.constraints(t, q)
        r = lam * fext - fint - (Cq.T @ mu if mu.size else 0.0)
        if fscale is None:
            Kabs = abs(K) if sp.issparse(K) else np.abs(K)
            knorm = float(np.asarray(Kabs.sum(axis=1)).max()) if K.shape[0] else 0.0
            floor = ROUNDOFF * knorm * max(qscale, float(np.abs(q).max()))
            fscale = max(np.linalg.norm(lam * fext), np.linalg.norm(fint), floor / tol, 1e-12)
        res = np.linalg.norm(r) / fscale + np.linalg.norm(C) / qscale
        if not np.isfinite(res):
            raise ConvergenceError("NaN or Inf in the residual", where=where, q=q, residual=res,
                                   iterations=it)
        if res < tol:
            return q, mu, it
        if it == max_iter:
            break
        Kq, _ = system.external_jacobians(t, q)
        Kt = K if Kq is None else K - lam * Kq
        try:
            lu = Factorized(saddle_matrix(Kt, Cq), "static tangent")
        except SingularSystemError as exc:
            raise ConvergenceError(str(exc), where=where, q=q, residual=res, iterations=it) from exc
        dx = lu.solve(np.concatenate([r, -C]))
        q += dx[:n]
        mu += dx[n:]
        # the residual cannot fall below round-off of the stiffest (membrane) forces; an
        # increment at round-off level of the coordinates is convergence too
        if np.linalg.norm(dx[:n]) < INCREMENT_RTOL * qscale:
            return q, mu, it + 1
    raise ConvergenceError("Newton did not converge; take more load steps (n_steps)", where=where,
                           q=q, residual=res, iterations=max_iter)
