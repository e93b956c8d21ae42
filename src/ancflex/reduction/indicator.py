"""A posteriori error indicator of a reduced run: how far is it from the full model?

The reduced solution ``e(t)`` satisfies the projected equations exactly, not the full ones. At
the expanded state ``q = T e``, ``v = T de``, ``a = T dde`` the full equations leave the defect

.. math::

    r(t) = f(t, q, v) - M a - C_q(q)^T \\lambda,

(``T^T r = 0`` up to the Newton tolerance, so ``r`` is what the basis cannot hold). The true
error ``eps = q_full - T e`` obeys, linearised about the reduced trajectory,

.. math::

    M \\ddot\\varepsilon + D \\dot\\varepsilon + K(q) \\varepsilon + C_q^T \\mu = r(t),
    \\qquad C_q \\varepsilon = 0,

with ``K = -df/dq``, ``D = -df/dv`` of the full model. :class:`ErrorIndicator` integrates this
with the trapezoidal (average-acceleration Newmark) rule on the check times (every ``every``
accepted steps), starting from the projection error of the initial state, and reports the
largest nodal position error ``max_n |eps_r,n|`` [m] and that divided by the body size
``length`` (the estimate of the relative position error). Each check costs one full residual,
one full tangent and one sparse factorisation (mesh-dependent, but only every ``every`` steps).
By default (``mode="reference"``) ``K``, ``D`` are those of the reference state (constant, one
factorisation); ``mode="linear"`` takes them at the current state (accurate while the error is
small; it explodes once compressed membrane directions have negative stiffness);
``mode="positive"`` / ``"absolute"`` take the current tangent with its negative eigen-directions
(``K phi = w M phi``, ``w < 0``) set to zero / mirrored to ``|w|`` (``absolute`` is the best
uncalibrated mode on the falling plate; one dense eigen-decomposition per check);
``mode="drift"`` drops ``K`` and ``D`` (double integral of ``M^{-1} r``; far too large).

Optionally the estimate is CALIBRATED (:class:`IndicatorCalibration`): a log-linear regression of
the true error on the indicator's features (raw estimate, time integral of the residual norm),
fitted on other runs whose true error is known (ROMES-style). The calibrated estimate is a
statistical model, not a physical estimate; the raw one is always stored beside it.

Why it can work: the error of a reduced model is driven by the defect ``r``; the linearised
error equation turns the defect into a displacement with the model's own inertia and stiffness
(a stiff membrane defect gives a small static error, a soft one accumulates). It neglects the
non-linear growth of large errors, so it is an estimate, not a bound; how well it tracks the
true error on the falling plate is measured in docs/falling_plate_study.md.

Used as an observer of :func:`ancflex.integrate.simulate` (``observers=[ErrorIndicator(red)]``);
``ancflex run`` of a reduced scenario attaches one (``[reduction] indicator*`` keys), prints
its summary and writes it to ``results.h5`` (group ``/reduction/indicator``).
"""
from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import AncflexWarning, InputError


class ReductionErrorWarning(AncflexWarning):
    """The error indicator of a reduced run passed its threshold."""


MODES = ("reference", "linear", "positive", "absolute", "drift")


class IndicatorCalibration:
    """A calibrated error model (ROMES-style): ``log(true) = c_0 + sum_k c_k log(feature_k)``.

    Fitted by least squares on checks of OTHER runs whose true error is known (reduced vs full
    run of the same scenario), then applied to a new run: ``ErrorIndicator(red, calibration=c)``
    reports (and warns on) the calibrated estimate, the raw one is kept beside it. This is a
    regression, not a physical estimate: it is only as good as the training runs are like the
    judged one (Drohmann and Carlberg, ROMES, SIAM/ASA JUQ 3 (2015), who use a Gaussian process
    on the same kind of features; here a log-linear fit). ``spread`` is the standard deviation
    of the log residual of the fit: ``exp(spread)`` is the typical factor of the fitted points.

    Parameters
    ----------
    coef : sequence of float
        ``c_0, c_1, ...`` (intercept first).
    features : sequence of str
        Names of :meth:`ErrorIndicator.features` used, in the order of ``coef[1:]``.
    spread : float
    """

    def __init__(self, coef, features=("estimate", "residual_integral"), spread: float = 0.0):
        self.features = tuple(features)
        self.coef = np.asarray(coef, dtype=float)
        if self.coef.shape != (len(self.features) + 1,):
            raise InputError(f"IndicatorCalibration: coef needs {len(self.features) + 1} values "
                             f"(intercept + one per feature {self.features}), got {self.coef.size}")
        unknown = [f for f in self.features if f not in ("estimate", "residual_integral", "t")]
        if unknown:
            raise InputError(f"IndicatorCalibration: unknown feature(s) {unknown}; use "
                             "'estimate', 'residual_integral' or 't'")
        self.spread = float(spread)

    @staticmethod
    def _design(feats: dict, names) -> np.ndarray:
        cols = [np.log(np.maximum(np.asarray(feats[k], dtype=float), 1e-12)) for k in names]
        return np.column_stack([np.ones_like(cols[0])] + cols)

    @classmethod
    def fit(cls, runs, features=("estimate", "residual_integral"), min_true: float = 1e-3):
        """Fit on ``runs``: a list of ``(features_dict, true_relative_error)`` pairs (arrays per
        check), using the checks where the true error exceeds ``min_true`` (below it the error
        is round-off and step error, not the basis)."""
        X, y = [], []
        for feats, true in runs:
            true = np.asarray(true, dtype=float)
            ok = np.isfinite(true) & (true > min_true)
            X.append(cls._design(feats, features)[ok])
            y.append(np.log(true[ok]))
        X, y = np.concatenate(X), np.concatenate(y)
        if y.size <= X.shape[1]:
            raise InputError(f"IndicatorCalibration.fit: {y.size} usable checks (true error > "
                             f"{min_true}) for {X.shape[1]} coefficients; give more runs or checks")
        c, *_ = np.linalg.lstsq(X, y, rcond=None)
        return cls(c, features, float(np.std(y - X @ c)))

    def predict(self, feats: dict, margin: float = 0.0) -> np.ndarray:
        """Calibrated relative error estimate at every check of ``feats``, times
        ``exp(margin * spread)`` (``margin = 2``: the upper end of the fitted points' scatter).
        A check where a feature is not positive (the first one: no time, no residual integral
        yet) gets 0: there is nothing to calibrate."""
        X = np.column_stack([np.asarray(feats[k], dtype=float) for k in self.features])
        y = np.exp(self._design(feats, self.features) @ self.coef + margin * self.spread)
        return np.where(np.all(X > 0, axis=1), y, 0.0)

    def describe(self) -> str:
        terms = " + ".join(f"{c:.4g} log({k})" for c, k in zip(self.coef[1:], self.features))
        return f"log(error) = {self.coef[0]:.4g} + {terms} (spread {self.spread:.3g})"

    def to_dict(self) -> dict:
        return {"coef": self.coef.tolist(), "features": list(self.features), "spread": self.spread}

    @classmethod
    def from_dict(cls, d: dict) -> IndicatorCalibration:
        return cls(d["coef"], d.get("features", ("estimate", "residual_integral")), d.get("spread", 0.0))


class ErrorIndicator:
    """Observer estimating the position error of a reduced run (see the module docstring).

    Parameters
    ----------
    reduced : ReducedModel or VectorReducedModel
    every : int
        Check every ``every`` accepted steps (and at the first state).
    threshold : float
        Warn (once, :class:`ReductionErrorWarning`) when the relative estimate passes it.
    length : float, optional
        Length scale of the relative error [m]; default: the largest side of the bounding box
        of the reference node positions.
    mode : ``"reference"`` (default), ``"linear"``, ``"positive"``, ``"absolute"`` or ``"drift"``
        The stiffness of the error equation: ``K, D`` of the reference state (constant:
        factorised once per step size; bounded estimates), of the current state (``"linear"``:
        accurate while the error is small, but the compressed, wrinkling membrane has negative
        tangent directions and the linear error then grows without bound), the current tangent
        with its negative eigen-directions set to zero (``"positive"``) or mirrored to ``|w|``
        (``"absolute"``: the best uncalibrated mode on the falling plate; one dense generalised
        eigen-decomposition per check, so meant for up to ~10^3 full DOF), or none
        (``"drift"``).
    calibration : IndicatorCalibration, optional
        A regression of the true error on this indicator's features, fitted on OTHER runs
        (benchmarks/study_indicator.py). When given, the summary reports the calibrated
        estimate and the warning fires on ``calibrated * exp(margin * spread)``; the raw
        estimate is still stored. Without it (default) the estimate is purely physical.
    margin : float
        Number of fitted standard deviations (in log) added for the warning (default 2).
    """

    def __init__(self, reduced, every: int = 10, threshold: float = 0.05,
                 length: float | None = None, mode: str = "reference",
                 calibration: IndicatorCalibration | None = None, margin: float = 2.0):
        if isinstance(every, bool) or int(every) < 1:
            raise InputError(f"ErrorIndicator: every must be a count >= 1, got {every!r}")
        if not float(threshold) > 0:
            raise InputError(f"ErrorIndicator: threshold must be positive, got {threshold!r}")
        if mode not in MODES:
            raise InputError(f"ErrorIndicator: mode must be one of {', '.join(map(repr, MODES))}, "
                             f"got {mode!r}")
        if calibration is not None and not isinstance(calibration, IndicatorCalibration):
            raise InputError("ErrorIndicator: calibration must be an IndicatorCalibration (fit it "
                             f"with IndicatorCalibration.fit on other runs), got {type(calibration).__name__}")
        self.red = reduced
        self.model = m = reduced.model
        self.every = int(every)
        self.threshold = float(threshold)
        self.mode = mode
        self.calibration = calibration
        self.margin = float(margin)
        self.M = sp.csr_array(m.mass())
        pos = []
        for n, kinds in enumerate(m.node_kinds):
            if "r" in kinds:
                s = m.scalar_index(n, "r")
                pos.append(s)
        self.pos_dofs = (np.asarray(pos)[:, None] * m.dim + np.arange(m.dim)).ravel()
        if length is None:
            X = m.reference_coordinates()[self.pos_dofs].reshape(-1, m.dim)
            length = float(np.max(X.max(axis=0) - X.min(axis=0)))
        if not length > 0:
            raise InputError(f"ErrorIndicator: length must be positive, got {length!r}")
        self.length = float(length)
        self._n = 0
        self._state = None
        self.t: list[float] = []
        self.estimate: list[float] = []          # [m]
        self.residual: list[float] = []          # ||r|| / ||f_ext||
        self.calibrated: list[float] = []        # calibrated relative estimate (if calibration)
        self.upper: list[float] = []             # calibrated * exp(margin * spread): warned on
        self.warned_at: float | None = None

    # -- helpers -----------------------------------------------------------------------------
    def _solve(self, A, Cq, rhs, key=None):
        m = Cq.shape[0]
        if key is not None:                     # constant matrix: keep its factorisation
            cached = getattr(self, "_lu", None)
            if cached is None or cached[0] != key:
                Z = (sp.bmat([[sp.csr_array(A), Cq.T], [Cq, None]], format="csc") if m
                     else sp.csc_array(A))
                self._lu = (key, spla.splu(Z))
            x = self._lu[1].solve(np.concatenate([rhs, np.zeros(m)]) if m else rhs)
            return x[:A.shape[0]]
        if m:
            Z = sp.bmat([[sp.csr_array(A), Cq.T], [Cq, None]], format="csc")
            x = spla.spsolve(Z, np.concatenate([rhs, np.zeros(m)]))
            return x[:A.shape[0]]
        return spla.spsolve(sp.csc_array(A), rhs)

    def _positive_part(self, K, absolute: bool = False):
        """``K_+``: the tangent with its negative-stiffness directions removed (mode "positive").

        The symmetric part of ``K`` is split by the generalised eigenproblem ``K phi = w M phi``
        (``Phi^T M Phi = I``), so ``K_s = M Phi diag(w) Phi^T M``; eigenvalues ``w < 0`` (the
        compressed, wrinkling membrane) are set to zero: the error equation keeps the current
        stiffness where it is stable and lets the unstable directions drift with inertia only.
        ``absolute=True`` (mode "absolute") uses ``|w|`` instead: the unstable directions keep
        the magnitude of their stiffness with the sign of a stable one (they oscillate, bounded).
        Dense (one eigen-decomposition per check): meant for meshes up to ~10^3 DOF.
        """
        import scipy.linalg as sla
        Kd = K.toarray() if hasattr(K, "toarray") else np.asarray(K, dtype=float)
        Md = getattr(self, "_Md", None)
        if Md is None:
            Md = self._Md = self.M.toarray()
        w, Phi = sla.eigh(0.5 * (Kd + Kd.T), Md)
        MP = Md @ Phi
        return sp.csr_array((MP * (np.abs(w) if absolute else np.maximum(w, 0.0))) @ MP.T)

    def features(self) -> dict[str, np.ndarray]:
        """Features of the checks so far, for :class:`IndicatorCalibration` (all relative).

        ``estimate``: the uncalibrated relative estimate; ``residual_integral``: the trapezoidal
        time integral of ``||r|| / ||f_ext||`` [s]; ``t``: the check time [s].
        """
        t = np.asarray(self.t, dtype=float)
        r = np.asarray(self.residual, dtype=float)
        ri = np.concatenate([[0.0], np.cumsum(0.5 * np.diff(t) * (r[1:] + r[:-1]))]) if t.size else t
        return {"estimate": np.asarray(self.estimate, dtype=float) / self.length,
                "residual_integral": ri, "t": t}

    def _position_error(self, eps) -> float:
        d = self.model.dim
        return float(np.max(np.linalg.norm(eps[self.pos_dofs].reshape(-1, d), axis=1)))

    def __call__(self, integ) -> None:
        k = self._n
        self._n += 1
        if k % self.every:
            return
        st = integ.state
        self.check(st.t, st.q, st.v, st.a, st.lam)

    def check(self, t: float, e, de, dde, lam) -> float:
        """One check at a reduced state; returns the relative estimate."""
        red, m = self.red, self.model
        q, v, a = red.expand(e), red.expand(de), red.expand(dde)
        Cq = sp.csr_array(m.constraint_jacobian(t, q)) if m.n_constraints() else sp.csr_array((0, m.ndof))
        f = m.force(t, q, v)
        r = f - self.M @ a
        if Cq.shape[0]:
            r = r - Cq.T @ np.asarray(lam, dtype=float)[:Cq.shape[0]]
        fref = max(float(np.linalg.norm(m.external_force(t, q, v))), 1e-300)
        if self._state is None:
            q0, v0 = m.initial_state()
            eps, deps = q0 - q, v0 - v
            dd = self._solve(self.M, Cq, r)
        else:
            t0, eps0, deps0, dd0 = self._state
            h = t - t0
            if h <= 0:
                return self.estimate[-1] / self.length
            if self.mode in ("linear", "reference", "positive", "absolute"):
                if self.mode != "reference":
                    K, D = m.force_jacobians(t, q, v)
                    if self.mode in ("positive", "absolute"):
                        K = self._positive_part(K, absolute=self.mode == "absolute")
                else:                       # the tangent of the reference state, once
                    if getattr(self, "_K0", None) is None:
                        q0, v0 = m.initial_state()
                        self._K0 = m.force_jacobians(t, q0, v0)
                    K, D = self._K0
                K = sp.csr_array(K)
                A = K + (4.0 / h**2) * self.M
                rhs = r + self.M @ (4.0 / h**2 * eps0 + 4.0 / h * deps0 + dd0)
                if D is not None:
                    D = sp.csr_array(D)
                    A = A + (2.0 / h) * D
                    rhs = rhs + D @ (2.0 / h * eps0 + deps0)
                key = (round(h, 15), Cq.shape[0]) if (self.mode == "reference" and m.linear_constraints) else None
                eps = self._solve(A, Cq, rhs, key)
                deps = 2.0 / h * (eps - eps0) - deps0
                dd = 4.0 / h**2 * (eps - eps0) - 4.0 / h * deps0 - dd0
            else:
                dd = self._solve(self.M, Cq, r)
                deps = deps0 + 0.5 * h * (dd0 + dd)
                eps = eps0 + h * deps0 + 0.25 * h**2 * (dd0 + dd)
        self._state = (t, eps, deps, dd)
        est = self._position_error(eps)
        self.t.append(float(t))
        self.estimate.append(est)
        self.residual.append(float(np.linalg.norm(r)) / fref)
        rel = est / self.length
        if self.calibration is not None:
            f = {k: v[-1:] for k, v in self.features().items()}
            self.calibrated.append(float(self.calibration.predict(f)[0]))
            self.upper.append(float(self.calibration.predict(f, self.margin)[0]))
            rel = self.upper[-1]
        if rel > self.threshold and self.warned_at is None:
            self.warned_at = float(t)
            what = (f"{rel:.1%} of the body size (calibrated, upper end of its scatter)"
                    if self.calibration is not None else f"{rel:.1%} of the body size ({est:.3g} m)")
            warnings.warn(f"reduced model: the error indicator estimates a position error of "
                          f"{what} at t = {t:.4g} s, above the "
                          f"threshold {self.threshold:.1%}; enlarge the basis (more modes, POD of "
                          "related runs) or run the full model", ReductionErrorWarning, stacklevel=2)
        return rel

    def finish(self, solution=None) -> None:
        """Called by ``simulate`` at the end (nothing to do: the data are kept as they come)."""

    # -- output ------------------------------------------------------------------------------
    def as_arrays(self) -> dict[str, np.ndarray]:
        out = {"t": np.asarray(self.t), "estimate": np.asarray(self.estimate),
               "relative_estimate": np.asarray(self.estimate) / self.length,
               "residual": np.asarray(self.residual)}
        if self.calibration is not None:
            out["calibrated_estimate"] = np.asarray(self.calibrated)
            out["calibrated_upper"] = np.asarray(self.upper)
        return out

    def _reported(self) -> np.ndarray:
        """The relative estimate the summary and the warning use (calibrated if calibrated)."""
        if self.calibration is not None:
            return np.asarray(self.calibrated)
        return np.asarray(self.estimate) / self.length

    def summary(self) -> str:
        if not self.t:
            return "error indicator: no check made"
        rel = self._reported()
        i = int(np.argmax(rel))
        cal = ", calibrated on other runs" if self.calibration is not None else ""
        if self.calibration is not None:
            cal += f" (warning on x{np.exp(self.margin * self.calibration.spread):.2f})"
        s = (f"error indicator ({self.mode}{cal}, every {self.every} steps, {len(self.t)} checks): "
             f"estimated position error max {rel[i]:.2%} of {self.length:.3g} m at t = "
             f"{self.t[i]:.4g} s, final {rel[-1]:.2%}")
        if self.warned_at is not None:
            s += f"; ABOVE the threshold {self.threshold:.1%} from t = {self.warned_at:.4g} s"
        return s

    def write(self, path) -> None:
        """Store the checks in ``path`` (an HDF5 results file) under ``/reduction/indicator``."""
        import h5py
        with h5py.File(path, "a") as f:
            g = f.require_group("reduction")
            if "indicator" in g:
                del g["indicator"]
            gi = g.create_group("indicator")
            for k, v in self.as_arrays().items():
                gi.create_dataset(k, data=v)
            gi.attrs.update({"every": self.every, "threshold": self.threshold,
                             "length": self.length, "mode": self.mode,
                             "calibration": "" if self.calibration is None else self.calibration.describe(),
                             "margin": self.margin,
                             "warned_at": np.nan if self.warned_at is None else self.warned_at,
                             "description": "estimate: max nodal position error [m] from the "
                             "linearised error equation driven by the full residual at T e"})
