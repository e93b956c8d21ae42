"""Python side of the compiled generalized-alpha path: dispatch, chunks, failures.

Kept apart from :mod:`ancflex.integrate._compiled` (the numba code) so that importing the
integrator does not import numba unless the compiled path is tried.  See
:class:`~ancflex.integrate.GeneralizedAlpha` (option ``compiled``) and
:func:`~ancflex.integrate.simulate` (which calls :meth:`GeneralizedAlpha.advance`).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..errors import InputError, SingularSystemError
from .base import STOP_SNAP, State
from .newton import NewtonFailure

log = logging.getLogger("ancflex.integrate")


@dataclass
class Chunk:
    """Accepted steps of one compiled chunk (rows in step order)."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    lam: np.ndarray
    constraint_residual: np.ndarray
    velocity_constraint_residual: np.ndarray
    n_newton: np.ndarray
    energy: np.ndarray | None
    h: float

    def __len__(self) -> int:
        return self.t.size


def setup(integ, required: bool) -> None:
    """Attach the compiled runtime to ``integ`` when the system supports it."""
    try:
        from . import _compiled
    except ImportError as exc:           # numba missing or broken
        reason = f"numba is not available ({exc})"
        desc = reason
    else:
        desc = _compiled.describe(integ.system)
    if isinstance(desc, str):
        integ.compiled_reason = desc
        if required:
            raise InputError(f"compiled=True, but the system has no compiled path: {desc}")
        log.debug("generalized-alpha: Python path (%s)", desc)
        return
    crt = _compiled.CompiledRuntime(desc, integ)
    integ._crt = crt
    if not crt.active:
        integ.compiled_reason = crt.reason
        if required:
            raise InputError(f"compiled=True, but the active constraints have no compiled path: "
                             f"{crt.reason}")
        log.debug("generalized-alpha: Python path for the current active set (%s)", crt.reason)
    else:
        log.debug("generalized-alpha: compiled path (%s, band width %d)", desc.name, desc.bw)


def _active_key(system):
    """Identity of the active constraint set (and of their motions): the compiled constraint
    part is rebuilt only when it changes (a sample event of a controller changes nothing)."""
    act = getattr(system, "active_constraints", None)
    if act is None:
        return None
    return tuple((id(c), id(getattr(c, "motion", None))) for c in act())


def restart(integ) -> None:
    crt = integ._crt
    was = crt.active
    key = _active_key(integ.system)
    if was and key is not None and key == getattr(crt, "_active_key", None):
        crt.fac[0] = 0.0            # as refresh_constraints: refactorise after the restart
        integ._pending_failure = None
        return
    crt.refresh_constraints()
    crt._active_key = key
    integ._pending_failure = None
    if was != crt.active:
        if crt.active:
            log.debug("generalized-alpha: compiled path again at t=%.9g", integ.state.t)
        else:
            log.debug("generalized-alpha: Python path from t=%.9g (%s)", integ.state.t,
                      crt.reason)
        integ.compiled_reason = crt.reason


def _arrays(crt, n, m, K=None):
    shp = (n,) if K is None else (K, n)
    shm = (m,) if K is None else (K, m)
    return (np.empty(shp), np.empty(shp), np.empty(shp), np.empty(shp), np.empty(shm))


def _failure(integ, status, h, q, f):
    """The NewtonFailure (or SingularSystemError) of a failed compiled attempt."""
    from . import _compiled as C
    info = integ._crt.info
    t1, inc, res, rmax, k = info[0], info[1], info[2], info[3], int(info[4])
    if status == C.MAXITER:
        return NewtonFailure(
            f"Newton did not converge in {integ.maxiter} iterations at t={t1:.9g} "
            f"(h={h:.3g}, scaled increment {inc:.3e}, scaled residual {res:.3e})",
            t=t1, residual=rmax, iterations=k, q=q)
    if status == C.NONFINITE_INC:
        return NewtonFailure(f"non-finite Newton increment at t={t1:.9g} (h={h:.3g})",
                             t=t1, iterations=k, q=q)
    if status == C.DIVERGING:
        return NewtonFailure(
            f"Newton diverging at t={t1:.9g} (h={h:.3g}, scaled increment "
            f"{info[8]:.3e} -> {inc:.3e})", t=t1, residual=rmax, iterations=k, q=q)
    if status == C.NONFINITE_VAL:
        bad = ~np.isfinite(q)
        what = "coordinates q"
        if not bad.any():
            bad, what = ~np.isfinite(f), "generalized force f(t, q, v)"
        if not bad.any():
            what = "constraint residual C(q, t)"
        idx = np.flatnonzero(bad)
        return NewtonFailure(
            f"non-finite {what} at t={t1:.9g}, Newton iteration {k}, "
            f"entries {idx[:8].tolist()}{' ...' if idx.size > 8 else ''}",
            t=t1, iterations=k, q=q)
    n = integ._crt.free.size
    raise SingularSystemError(
        f"singular iteration matrix ({n} x {n} after eliminating the held coordinates): pivot "
        f"ratio {info[7]:.1e} (rank-deficient mass matrix?)")


def attempt(integ, st: State, h: float) -> State:
    """One step attempt in compiled code (``GeneralizedAlpha._attempt``)."""
    from . import _compiled as C
    crt = integ._crt
    d = crt.desc
    cd = crt.cons.cd
    m = cd.size
    t1 = st.t + h
    x1, xd1 = crt.targets(t1)
    amp = crt.amplitudes(t1)
    lam0 = np.ascontiguousarray(st.lam, dtype=float) if st.lam.size == m else np.zeros(m)
    q, v, a, acc, lam = _arrays(crt, d.n, m)
    status = C.attempt(float(st.t), _c(st.q), _c(st.v), _c(st.a), _c(st.extra["acc"]), lam0,
                       float(h), crt.modified, x1, xd1, amp, d.sysd, d.cab, d.ten, d.bw, cd,
                       crt.free, crt.prm, crt.A, crt.LU, crt.diagA, crt.fac, crt.cnt, crt.ws, crt.wm,
                       q, v, a,
                       acc, lam, crt.info)
    crt.take_counters(integ)
    if status != C.OK:
        raise _failure(integ, status, h, q, v)
    new = State(t=t1, q=q, v=v, a=a, lam=lam, extra={"acc": acc}, n_newton=int(crt.info[4]),
                h=h)
    if m:
        new.constraint_residual = float(crt.info[5])
        new.velocity_constraint_residual = float(crt.info[6])
    return new


def _c(x):
    return np.ascontiguousarray(x, dtype=float)


def _run(integ, st, h, ts, X, XD, AMP, want_energy):
    from . import _compiled as C
    crt = integ._crt
    d = crt.desc
    K = ts.size
    m = crt.cons.cd.size
    Q, V, AA, ACC, LAM = _arrays(crt, d.n, m, K)
    RES = np.zeros((K, 2))
    NIT = np.zeros(K, dtype=np.int64)
    E = np.zeros(K)
    m0 = m
    lam0 = np.ascontiguousarray(st.lam, dtype=float) if st.lam.size == m0 else np.zeros(m0)
    done, status = C.run_chunk(float(st.t), _c(st.q), _c(st.v), _c(st.a), _c(st.extra["acc"]),
                               lam0, float(h), crt.modified, ts, X, XD, AMP, d.sysd, d.cab,
                               d.ten, d.bw, crt.cons.cd, crt.free, crt.prm, crt.A, crt.LU,
                               crt.diagA, crt.fac, crt.cnt, crt.ws, crt.wm, want_energy, Q, V,
                               AA, ACC, LAM,
                               RES, NIT, E, crt.info)
    return int(done), int(status), (Q, V, AA, ACC, LAM, RES, NIT, E)


def advance(integ, max_steps: int) -> Chunk | None:
    """``GeneralizedAlpha.advance`` (see there)."""
    crt = integ._crt
    if (integ.status != "running" or integ.h != integ.h_nominal
            or integ._pending_failure is not None or max_steps < 1):
        return None
    st = integ.state
    t_stop = integ.t_bound
    if integ._next_time_event < len(integ.time_events):
        te = integ.time_events[integ._next_time_event]
        if te[1].time <= integ.t_bound:
            t_stop = te[1].time
    h = integ.h
    # the ordinary steps of Integrator.step: t_k = t0 + k h (as there), while the step
    # before does not reach the stop time (vectorised: the same floating-point values)
    k0 = integ._grid_k
    ts = integ._grid_t0 + (k0 + np.arange(1, max_steps + 1)) * h
    t_prev = np.empty(max_steps)
    t_prev[0] = st.t
    t_prev[1:] = ts[:-1]
    remaining = t_stop - t_prev
    stop = (h >= remaining * (1.0 - 1e-12)) | (remaining - h < STOP_SNAP * h)
    K = int(np.argmax(stop)) if stop.any() else max_steps
    if K == 0:
        return None
    ts = ts[:K]
    cons = crt.cons
    m = cons.cd.size
    if cons.constant or m == 0:
        x, xd = crt.targets(ts[0])
        X, XD = np.repeat(x[None], K, axis=0), np.repeat(xd[None], K, axis=0)
    else:
        X, XD = np.empty((K, m)), np.empty((K, m))
        for k in range(K):
            X[k], XD[k] = crt.targets(ts[k])
    nl = len(crt.desc.amplitudes)
    AMP = np.empty((K, nl))
    if nl:
        for k in range(K):
            AMP[k] = crt.amplitudes(ts[k])
    want_energy = bool(crt.desc.has_energy and getattr(integ.system, "energy", None) is not None)
    events = integ.state_events
    snap = ((crt.A.copy(), crt.LU.copy(), crt.diagA.copy(), crt.fac.copy())
            if events else None)
    done, status, arrs = _run(integ, st, h, ts, X, XD, AMP, want_energy)
    Q, V = arrs[0], arrs[1]
    keep = done
    g_keep = None
    if events:
        g_last = integ._g_last
        for k in range(done):
            g_new = [float(ev.g(ts[k], Q[k], V[k])) for _, ev in events]
            if any(ev.crossed(g_last[i], g_new[i]) for i, (_, ev) in enumerate(events)):
                keep = k
                break
            g_last = g_new
        g_keep = g_last
    if keep < done:
        # a state event crossed in step `keep`: redo the steps before it from the saved
        # factorisation (same results), leave the crossing step to step()
        crt.A[...], crt.LU[...], crt.diagA[...], crt.fac[...] = snap
        crt.cnt[:] = 0
        if keep == 0:
            return None
        done, status, arrs = _run(integ, st, h, ts[:keep], X[:keep], XD[:keep], AMP[:keep],
                                  want_energy)
        status = 0
    crt.take_counters(integ)
    Q, V, AA, ACC, LAM, RES, NIT, E = arrs
    if status != 0:
        # the attempt of step `done` failed: step() re-raises that failure (no re-attempt)
        fq, fv = Q[done].copy(), V[done].copy()
        exc = None
    if done:
        last = State(t=float(ts[done - 1]), q=Q[done - 1], v=V[done - 1], a=AA[done - 1],
                     lam=LAM[done - 1], extra={"acc": ACC[done - 1]},
                     constraint_residual=float(RES[done - 1, 0]),
                     velocity_constraint_residual=float(RES[done - 1, 1]),
                     n_newton=int(NIT[done - 1]), h=h)
        integ.state = last
        integ.n_steps += done
        integ._grid_k += done
        if events:
            integ._g_last = g_keep
    if status != 0:
        try:
            exc = _failure(integ, status, h, fq, fv)
        except SingularSystemError:
            raise
        integ._pending_failure = (integ.state, h, exc)
    if done == 0:
        return None
    if integ.t_bound - integ.state.t <= 1e-12 * max(1.0, abs(integ.t_bound)):
        integ.status = "finished"
        integ.message = "The integration reached the end of the time span."
    return Chunk(t=ts[:done], q=Q[:done], v=V[:done], a=AA[:done], lam=LAM[:done],
                 constraint_residual=RES[:done, 0], velocity_constraint_residual=RES[:done, 1],
                 n_newton=NIT[:done], energy=E[:done] if want_energy else None, h=h)


def consistent_accelerations(integ, t: float, q: np.ndarray, v: np.ndarray):
    """``Integrator.consistent_accelerations`` in compiled code for the active coordinate
    constraints: ``zeta`` by the same central difference as the Python code (so a prescribed
    motion gives the same value), then ``a_c = -zeta``, ``M_ff a_f = f_f - M_fc a_c``,
    ``lam = f_c - (M a)_c`` -- the solution of ``[M C_q^T; C_q 0] [a; lam] = [f; -zeta]``
    for selection rows."""
    from . import _compiled as C
    crt = integ._crt
    d = crt.desc
    cd = crt.cons.cd
    m = cd.size
    q = _c(q)
    v = _c(v)
    if m:
        vmax = float(np.max(np.abs(v))) if v.size else 0.0
        e = np.finfo(float).eps ** (1.0 / 3.0) * min(
            1.0, (1.0 + float(np.max(np.abs(q)))) / vmax if vmax > 0 else 1.0)
        vc = v[cd]
        zeta = ((vc + -crt.targets(t + e)[1]) - (vc + -crt.targets(t - e)[1])) / (2.0 * e)
        ac = np.ascontiguousarray(-zeta)
    else:
        ac = np.zeros(0)
    a = np.empty(d.n)
    lam = np.empty(m)
    LU = np.empty((crt.free.size, 2 * d.bw + 1))
    ratio = C.consistent(float(t), q, v, crt.amplitudes(t), d.sysd, d.cab, d.ten, d.bw, cd,
                         crt.free, ac, LU, crt.ws, a, lam)
    integ.n_force += 1
    if not ratio > 1e-14:
        raise SingularSystemError(
            f"singular acceleration system [M C_q^T; C_q 0] at t={t:.9g} (mass matrix on the "
            f"{crt.free.size} free coordinates: pivot ratio {ratio:.1e})")
    return a, lam


def start_residuals(integ, t: float, q: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    """``max |C(q, t)|`` and ``max |C_q v + C_t|`` of the active coordinate constraints
    (``q_c - x(t)``, ``v_c + (-x'(t))``: the same floating-point operations as the Python
    code)."""
    cd = integ._crt.cons.cd
    x, xd = integ._crt.targets(t)
    return (float(np.max(np.abs(q[cd] - x))), float(np.max(np.abs(v[cd] + -xd))))
