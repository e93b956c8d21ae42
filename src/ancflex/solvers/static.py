"""Nonlinear static equilibrium: Newton's method with load stepping.

Solves, for load factors ``lambda_k = k / n_steps``,

.. math::

    \\lambda\\, Q_{ext}(t, q) - Q_{int}(q) - C_q^T \\mu = 0, \\qquad C(q, t) = 0,

each step from the previous solution, with the exact tangent
``[[K_int - lambda dQ_ext/dq, C_q^T], [C_q, 0]]``.  Loads are taken at their amplitude at
time ``t`` (default 1) and scaled by ``lambda``; the multipliers ``mu`` are the reaction forces.
A step whose Newton iteration fails is cut in half (up to ``max_cuts`` times) before a
:class:`~ancflex.errors.ConvergenceError` says which load step failed.

Before the first step (each check says what is wrong instead of a late "singular" or
"take more load steps"):

* dependent constraint rows (two simple supports meeting at a plate corner fix it twice) are
  dropped with a :class:`RedundantConstraintWarning` naming them
  (:mod:`ancflex.constraints.dependency`); their reactions are reported as 0 (the split of
  a reaction between repeated constraints is not unique), and if a dropped row is violated
  at a solution (conflicting values) an :class:`~ancflex.errors.InputError` names it;
* a rigid motion that no constraint holds raises :class:`UnsupportedError` ("no support:
  rigid motion is free", naming the body and the motion; :mod:`ancflex.solvers._support`).

Each Newton matrix is equilibrated (symmetric Ruiz scaling ``S A S`` of the saddle matrix,
:func:`equilibrate`) before it is factorised, so the singularity test judges the problem
and not the mix of units of stiffness rows (``E A / h``) and constraint rows (1).

Convergence: the residual relative to the load scale ``max(|lambda Q_ext|, |Q_int|)`` below
``tol``; the round-off floor ``ROUNDOFF |K| |q|`` (above any fixed tolerance for slender,
axially stiff structures) is accepted only after at least one Newton update, so a load
below that floor still moves the structure instead of being taken as converged at once.
"""
from __future__ import annotations

import inspect
import logging
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from .._threads import single_threaded_blas
from ..constraints.dependency import dependent_rows, describe_rows, row_owners, summarize_rows
from ..errors import AncflexWarning, ConvergenceError, InputError, SingularSystemError
from ._linalg import Factorized, saddle_matrix
from ._result import save_result
from ._support import free_rigid_motions

log = logging.getLogger(__name__)


class RedundantConstraintWarning(AncflexWarning):
    """Constraint rows that repeat others were dropped from the static solve."""


class UnsupportedError(ConvergenceError, SingularSystemError):
    """A rigid motion is free: no constraint holds it (the static tangent is singular).

    Raised before any Newton iteration, so it carries no residual; it is both a
    ConvergenceError (the static solve failed) and a SingularSystemError (why)."""

    def __init__(self, message: str, *, where: str = "", q: np.ndarray | None = None):
        self.where, self.q, self.residual, self.iterations = where, q, float("nan"), 0
        Exception.__init__(self, f"{where}: {message}" if where else message)

NEWTON_MAXITER = 25
NEWTON_RTOL = 1e-10
MAX_CUTS = 8
INCREMENT_RTOL = 1e-10
#: residual round-off floor relative to |K| |q| (a few hundred machine epsilons)
ROUNDOFF = 1e-13
#: sweeps of the Ruiz equilibration of the Newton matrix
EQUILIBRATION_SWEEPS = 10
#: a dropped (dependent) constraint row violated by more than this times the coordinate
#: scale at a solution conflicts with the rows kept
CONFLICT_RTOL = 1e-8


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
    keep, dropped = _independent_constraint_rows(system, t, q, m)
    _check_support(system, t, q, keep if dropped.size else None)
    mu = np.zeros(keep.size)
    lf, qs, lams, its = [0.0], [q.copy()], [np.zeros(m)], [0]
    lam_done, dlam = 0.0, 1.0 / int(n_steps)
    cuts = 0
    qscale = max(1.0, float(np.abs(q0).max()))
    rows = keep if dropped.size else None
    while lam_done < 1.0 - 1e-14:
        lam_try = min(1.0, lam_done + dlam)
        try:
            q_new, mu_new, it = _newton(system, q, mu, lam_try, t, tol, max_iter, qscale,
                                        where=f"static load factor {lam_try:.4g}", rows=rows,
                                        first=lam_done == 0.0)
        except UnsupportedError:
            raise
        except ConvergenceError:
            cuts += 1
            if cuts > max_cuts:
                raise
            dlam *= 0.5
            log.info("static: cutting the load increment to %.3g", dlam)
            continue
        q, mu, lam_done = q_new, mu_new, lam_try
        if dropped.size:
            _check_dropped(system, t, q, dropped, qscale)
        if it <= 4 and dlam < 1.0 / int(n_steps):     # easy step after a cut: grow again
            dlam = min(2.0 * dlam, 1.0 / int(n_steps))
        lf.append(lam_done)
        qs.append(q.copy())
        full_mu = np.zeros(m)
        full_mu[keep] = mu
        lams.append(full_mu)
        its.append(it)
    return StaticResult(np.asarray(lf), np.asarray(qs), lams, its,
                        stats={"newton_iterations": int(sum(its)), "cuts": cuts,
                               "dropped_constraint_rows": dropped.tolist()})


def _independent_constraint_rows(system, t, q, m):
    """Rows kept and rows dropped as dependent on others (with a warning naming them)."""
    if m == 0:
        return np.arange(0), np.zeros(0, dtype=int)
    dep = dependent_rows(system.constraint_jacobian(t, q))
    if dep is None or dep.size == 0:
        return np.arange(m), np.zeros(0, dtype=int)
    owners = row_owners(system.active_constraints())
    msg = (f"static: {dep.size} constraint row(s) repeat earlier ones and are dropped (their "
           f"reactions are reported as 0): {summarize_rows(dep, owners)}. Typical cause: "
           "supports that meet at a node (plate corners) fix it twice")
    log.info(msg)                         # the warning says it (no second copy on stderr)
    # stacklevel: warn <- this <- solve_static <- BLAS-thread wrapper <- the caller
    warnings.warn(msg, RedundantConstraintWarning, stacklevel=4)
    return np.setdiff1d(np.arange(m), dep), dep


def _check_support(system, t, q, rows) -> None:
    free = free_rigid_motions(system, t, q, rows=rows)
    if free:
        lines = "; ".join(f"({i + 1}) {f}" for i, f in enumerate(free[:4]))
        raise UnsupportedError(
            f"no support: rigid motion is free, so the static tangent is singular whatever the "
            f"load: {lines}. Add a pin, clamp or support ([[constraints]] in a scenario, "
            "Model.fix in Python) that holds it", where="static, before the first load step", q=q)


def _check_dropped(system, t, q, dropped, qscale) -> None:
    C = system.constraints(t, q)[dropped]
    bad = np.flatnonzero(np.abs(C) > CONFLICT_RTOL * qscale)
    if bad.size:
        owners = row_owners(system.active_constraints())
        raise InputError(f"conflicting constraints: {describe_rows(dropped[bad], owners)} "
                         f"repeat other rows but prescribe other values (violated by up to "
                         f"{np.abs(C[bad]).max():.3g}); give the node one value")


def equilibrate(A, sweeps: int = EQUILIBRATION_SWEEPS) -> np.ndarray:
    """Symmetric Ruiz scaling ``s``: every row and column of ``diag(s) A diag(s)`` has its
    largest entry near 1 (Ruiz 2001); keeps a symmetric saddle matrix symmetric."""
    n = A.shape[0]
    s = np.ones(n)
    if sp.issparse(A):
        C = sp.csr_array(A)
        C.sum_duplicates()
        vals, cols = np.abs(C.data), C.indices
        nonempty = np.flatnonzero(np.diff(C.indptr) > 0)
        starts = C.indptr[nonempty]
    else:
        absA = np.abs(A)
    for _ in range(sweeps):
        r = np.zeros(n)
        if sp.issparse(A):
            if vals.size:
                r[nonempty] = np.maximum.reduceat(vals * s[cols], starts) * s[nonempty]
        else:
            r = (absA * s[None, :]).max(axis=1) * s
        r[~(r > 0)] = 1.0
        s /= np.sqrt(r)
    return s


def _scaled(A, s):
    """``diag(s) A diag(s)`` (dense, or CSC with the pattern of ``A``)."""
    if not sp.issparse(A):
        return s[:, None] * A * s[None, :]
    A = sp.csc_array(A)
    cols = np.repeat(np.arange(A.shape[1]), np.diff(A.indptr))
    return sp.csc_array((A.data * s[A.indices] * s[cols], A.indices, A.indptr), shape=A.shape)


def _newton(system, q, mu, lam, t, tol, max_iter, qscale, where, rows=None, first=False):
    """Full Newton on the saddle-point system (constraint ``rows`` only, when given).

    Converged when the residual, scaled by the load, is below ``tol``; or, after at least one
    update, below its round-off floor ``ROUNDOFF * |K|_inf * |q|_inf`` (which for slender,
    axially stiff structures lies above any fixed tolerance); or when the increment is at
    round-off level.
    """
    q = q.copy()
    mu = mu.copy()
    fload = fscale = floor = None
    res = np.inf
    n = q.size
    scale = None
    kw = {"dense": True} if "dense" in inspect.signature(system.internal_force_and_tangent).parameters else {}
    for it in range(max_iter + 1):
        fint, K = system.internal_force_and_tangent(q, **kw)
        fext = system.external_force(t, q)
        Cq = system.constraint_jacobian(t, q)
        C = system.constraints(t, q)
        if rows is not None:
            Cq, C = sp.csr_array(Cq)[rows], C[rows]
        r = lam * fext - fint - (Cq.T @ mu if mu.size else 0.0)
        if fscale is None:
            Kabs = abs(K) if sp.issparse(K) else np.abs(K)
            knorm = float(np.asarray(Kabs.sum(axis=1)).max()) if K.shape[0] else 0.0
            floor = ROUNDOFF * knorm * max(qscale, float(np.abs(q).max()))
            fload = max(np.linalg.norm(lam * fext), np.linalg.norm(fint))
            fscale = max(fload, floor / tol, 1e-12)
        rn, cn = np.linalg.norm(r), np.linalg.norm(C) / qscale
        res = rn / fscale + cn
        if not np.isfinite(res):
            raise ConvergenceError("NaN or Inf in the residual", where=where, q=q, residual=res,
                                   iterations=it)
        # the load-relative test always; the round-off floor only once Newton has moved q
        if (rn <= tol * fload and cn < tol) or (it > 0 and res < tol):
            return q, mu, it
        if it == max_iter:
            break
        Kq, _ = system.external_jacobians(t, q)
        Kt = K if Kq is None else K - lam * Kq
        A = saddle_matrix(Kt, Cq)
        if scale is None:
            scale = equilibrate(A)
        try:
            lu = Factorized(_scaled(A, scale), "static tangent")
        except SingularSystemError as exc:
            at = where if not (first and it == 0) else "static, at the initial state (before any load)"
            raise ConvergenceError(str(exc), where=at, q=q, residual=res, iterations=it) from exc
        dx = scale * lu.solve(scale * np.concatenate([r, -C]))
        q += dx[:n]
        mu += dx[n:]
        # the residual cannot fall below round-off of the stiffest (membrane) forces; an
        # increment at round-off level of the coordinates is convergence too
        if np.linalg.norm(dx[:n]) < INCREMENT_RTOL * qscale:
            return q, mu, it + 1
    raise ConvergenceError("Newton did not converge; take more load steps (n_steps)", where=where,
                           q=q, residual=res, iterations=max_iter)
