"""Controller design on a linear model: static output feedback with exactly placed poles.

The flipping robot (seed 3(2)) measures a few physical signals (the tip deflection relative to
the carriage, the carriage position, and their rates) and commands one carriage acceleration,
sampled and held (ZOH).  A full-state design (LQR, ``control.place``) would need an observer
for the modal coordinates; instead :func:`place_output_feedback` finds the gains ``K`` of
the law ``u = -K y`` that put *chosen* eigenvalues of the closed loop exactly where the design
wants them, as many eigenvalues (counted with their conjugates) as there are gains:

* continuous: eigenvalues of ``A - B K C`` (``D = 0``);
* sampled (``dt``): the plant discretised with a zero-order hold by python-control
  (``control.c2d(sys, dt, "zoh")``), the closed loop ``A_d - B_d K C_d``, and its
  eigenvalues ``z`` read as continuous-time rates ``log(z) / dt`` (exact for the sampled
  linear system, the 500 Hz DSP included).

The gains are found by Newton's method on ``lambda_j(K) - target_j`` (real and imaginary
parts; finite-difference Jacobian), each targeted eigenvalue followed from the start gains
by nearest-eigenvalue tracking along a homotopy from the start eigenvalues to the targets.
The other eigenvalues are not placed; :class:`OutputFeedbackDesign` reports them (a design is
acceptable only when they stay where they should, e.g. stable).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ConvergenceError, InputError


@dataclass
class OutputFeedbackDesign:
    """Result of :func:`place_output_feedback`.

    Attributes
    ----------
    K : ndarray (m, p)
        Gains of ``u = -K y``.
    targets : ndarray (complex)
        The placed eigenvalues (continuous-time rates, one of each conjugate pair).
    placed : ndarray (complex)
        The closed loop's eigenvalues that were placed (same order).
    poles : ndarray (complex)
        All closed-loop eigenvalues as continuous-time rates (``log(z)/dt`` when sampled),
        sorted by modulus.
    open_loop : ndarray (complex)
        The open loop's eigenvalues (same form).
    dt : float or None
    iterations : int
    error : float
        ``max |placed - targets|``.
    """

    K: np.ndarray
    targets: np.ndarray
    placed: np.ndarray
    poles: np.ndarray
    open_loop: np.ndarray
    dt: float | None
    iterations: int
    error: float
    info: dict = field(default_factory=dict)

    def closed_loop_matrix(self, A, B, C):
        return np.asarray(A) - np.asarray(B) @ self.K @ np.asarray(C)


def _as_rates(ev: np.ndarray, dt: float | None) -> np.ndarray:
    if dt is None:
        return ev
    return np.log(ev.astype(complex)) / dt


def _matrices(sys, dt):
    """(A, B, C) of a python-control system or StateSpace-like record, ZOH-discretised."""
    import control
    if not isinstance(sys, control.StateSpace):
        sys = control.ss(sys.A, sys.B, sys.C, sys.D)
    if np.any(np.asarray(sys.D) != 0):
        raise InputError("place_output_feedback: the plant must have D = 0")
    if dt is not None:
        sys = control.c2d(sys, float(dt), "zoh")
    return np.asarray(sys.A), np.asarray(sys.B), np.asarray(sys.C)


def closed_loop_poles(sys, K, dt: float | None = None) -> np.ndarray:
    """Eigenvalues of the loop ``u = -K y`` around ``sys`` (sampled with ZOH when ``dt``),
    as continuous-time rates, sorted by modulus."""
    A, B, C = _matrices(sys, dt)
    ev = _as_rates(np.linalg.eigvals(A - B @ np.atleast_2d(K) @ C), dt)
    return ev[np.argsort(np.abs(ev))]


def place_output_feedback(sys, targets, K0, *, dt: float | None = None, free=None,
                          homotopy_steps: int = 8, tol: float = 1e-10,
                          max_iter: int = 40) -> OutputFeedbackDesign:
    """Static output-feedback gains ``u = -K y`` that place eigenvalues exactly.

    Parameters
    ----------
    sys : control.StateSpace or StateSpace
        The linear plant (``D = 0``), e.g. ``linearize(plant, op)``.
    targets : sequence of complex
        Eigenvalues to place, as continuous-time rates, one per conjugate pair (a complex
        target fixes two gains, a real one one).  The number of fixed gains must equal the
        number of free gains.
    K0 : array (m, p)
        Start gains.  The targeted eigenvalues are tracked from the start loop's eigenvalues
        nearest to the targets (so start where the pairing is clear).
    dt : float, optional
        Sample period: design the ZOH-sampled loop (``control.c2d``).
    free : boolean array (m, p), optional
        Which gains are free (default all); the others stay at ``K0``.

    Returns
    -------
    OutputFeedbackDesign
    """
    A, B, C = _matrices(sys, dt)
    K0 = np.atleast_2d(np.asarray(K0, dtype=float))
    if K0.shape != (B.shape[1], C.shape[0]):
        raise InputError(f"K0 must have shape {(B.shape[1], C.shape[0])}, got {K0.shape}")
    free = np.ones(K0.shape, dtype=bool) if free is None else np.asarray(free, dtype=bool)
    targets = np.atleast_1d(np.asarray(targets, dtype=complex))
    nfix = int(sum(2 if abs(t.imag) > 0 else 1 for t in targets))
    if nfix != int(free.sum()):
        raise InputError(f"{nfix} real conditions for {int(free.sum())} free gains: they must agree")

    def eig_rates(k):
        K = K0.copy()
        K[free] = k
        return _as_rates(np.linalg.eigvals(A - B @ K @ C), dt)

    def pick(ev, near):
        """The eigenvalues nearest to ``near`` (upper half plane for complex ones)."""
        out = []
        for w in near:
            cand = ev if abs(w.imag) == 0 else ev[ev.imag >= 0]
            out.append(cand[np.argmin(np.abs(cand - w))])
        return np.array(out)

    def residual(k, goal, near):
        lam = pick(eig_rates(k), near)
        r = []
        for li, gi in zip(lam, goal, strict=True):
            r.append(li.real - gi.real)
            if abs(gi.imag) > 0:
                r.append(li.imag - gi.imag)
        return np.array(r), lam

    k = K0[free].astype(float).copy()
    start = pick(eig_rates(k), targets)
    lam = start
    its = 0
    for s in np.linspace(0.0, 1.0, int(homotopy_steps) + 1)[1:]:
        goal = start + s * (targets - start)
        for _ in range(max_iter):
            r, lam_new = residual(k, goal, lam)
            scale = max(1.0, float(np.max(np.abs(goal))))
            if np.max(np.abs(r)) < tol * scale:
                break
            J = np.empty((r.size, k.size))
            for j in range(k.size):
                h = 1e-7 * max(1.0, abs(k[j]))
                kp, km = k.copy(), k.copy()
                kp[j] += h
                km[j] -= h
                J[:, j] = (residual(kp, goal, lam_new)[0] - residual(km, goal, lam_new)[0]) / (2 * h)
            k = k - np.linalg.solve(J, r)
            lam = lam_new
            its += 1
        else:
            raise ConvergenceError("place_output_feedback: Newton did not converge",
                                   where=f"homotopy {s:.2f}", residual=float(np.max(np.abs(r))),
                                   iterations=its)
        lam = pick(eig_rates(k), goal)
    K = K0.copy()
    K[free] = k
    placed = pick(eig_rates(k), targets)
    poles = eig_rates(k)
    poles = poles[np.argsort(np.abs(poles))]
    ol = _as_rates(np.linalg.eigvals(A), dt)
    return OutputFeedbackDesign(K=K, targets=targets, placed=placed, poles=poles,
                                open_loop=ol[np.argsort(np.abs(ol))], dt=dt, iterations=its,
                                error=float(np.max(np.abs(placed - targets))))


def growth_rate(t, y, t0: float, t1: float, period: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Exponential growth rate of an oscillation's envelope between ``t0`` and ``t1``.

    The envelope is the peak ``|y|`` in consecutive windows of one ``period``; the rate is
    the least-squares slope of ``log(peak)`` against the windows' peak times.  Returns
    ``(rate, peak_times, peaks)``.
    """
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    tp, pk = [], []
    for a in np.arange(t0, t1 - period + 1e-12, period):
        sel = (t >= a) & (t < a + period)
        if sel.sum() < 3:
            continue
        i = np.flatnonzero(sel)[np.argmax(np.abs(y[sel]))]
        tp.append(t[i])
        pk.append(abs(y[i]))
    tp, pk = np.array(tp), np.array(pk)
    if tp.size < 2:
        raise InputError("growth_rate: fewer than two periods in the window")
    rate = float(np.polyfit(tp, np.log(pk), 1)[0])
    return rate, tp, pk
