"""Reduced bases adapted during the run from the full model's residual (issue 8, item 3).

A :class:`~ancflex.reduction.vector.VectorReducedModel` is integrated in segments of
``every`` steps. At the end of every segment (state ``q = T e``, ``v = T de``, ``a = T dde``)
the full equations' defect

.. math::

    r = f(t, q, v) - M a - C_q^T \\lambda \\qquad (T^T r = 0)

is evaluated -- the same information the error indicator uses; the judged full run is never
looked at -- and turned into ONE new basis direction ``d`` (``method``):

* ``"residual"``: the filtered static response ``(K_0 + c M)_{ii} d_i = r_i`` (boundary held,
  ``K_0`` the full tangent of the reference state, factorised once; ``c = (2 / time_scale)^2``,
  ``time_scale = None``: the static response ``K_0^{-1} r``);
* ``"newton"`` (hybrid): one full-order Newton iteration of the generalized-alpha step that
  produced the state: ``[A, C_q^T; C_q, 0] [dq; dmu] = [s r; -C]``, ``A = M + s (gamma /
  (beta h)) D + s K(q)`` (the current full tangent), ``d = dq``. With ``correct="state"`` the
  state itself is corrected as by that Newton iteration (``q += dq``, ``v += gamma/(beta h) dq``,
  the accelerations alike, ``lambda += dmu / s``); ``correct="position"``: ``q += dq`` only;
* ``"indicator"``: the error vector ``eps`` of an :class:`~ancflex.reduction.indicator.ErrorIndicator`
  that runs along (``indicator_mode``), i.e. the estimate of ``q_full - T e``; with
  ``correct="state"`` the state is moved by that estimate (``q += eps``, ``v += deps``) and the
  indicator's error state restarts at zero; ``correct="position"``: ``q += eps`` only (the
  indicator keeps its velocity error).

``d`` is reduced to its interior remainder (zero on the boundary), ``M``-orthogonalised
against the current interior columns (twice) and normalised; it is kept only when its part
outside ``span(T)`` is significant (``rtol`` of its own norm). The boundary constraint modes
and the Kronecker modes are never touched, so every rigid motion stays exact. To stay at
``max_dof`` coordinates, the droppable columns (vector POD and earlier adaptive directions;
never the one just added) with the least **energy over the last segment** are removed:
``E_j = sum_k (dxi_j(t_k)^2 + K0_jj xi_j(t_k)^2)`` over the segment's states (twice the
kinetic plus the reference-stiffness potential energy of that coordinate alone; ``K0_jj`` the
diagonal of ``T^T K_0 T``); ``drop="adaptive"`` keeps the training POD and drops earlier
adaptive directions only. A state correction can be guarded (``energy_tol``: scaled down or
rejected when it changes the full model's total energy; ``stable_only``: applied only while
the full tangent is positive definite).

State transfer at a basis change (:func:`transfer`): every quantity (positions, velocities,
accelerations, the generalized-alpha pseudo-acceleration) is mapped by the projection of the
new basis, ``e_b' = q_b`` (boundary exact), ``xi' = T_i'^T M (x - T_b' x_b)``. When vectors are
only ADDED, the old span lies in the new one and the transfer is exact (the new coordinates
are zero, the full state unchanged). When columns are REMOVED, positions are the ``M``-closest
state of the new span and the momentum along every new interior column is exact,
``T_i'^T M T' de' = T_i'^T M v``; what is lost is reported (``position_residual``,
``velocity_residual``, ``kinetic_energy_change``). The multipliers carry over. The integrator
continues from the transferred generalized-alpha state (no consistent restart): with a
complete basis nothing is added and the adaptive run is the full run.

Every adaptation is an :class:`Adaptation` record; ``ancflex run`` writes them to ``results.h5``
under ``/reduction/adaptations`` (scenario key ``[reduction] adapt``, docs/reduction.md 7.6).

Cost: each adaptation costs one full residual (``residual``: plus one solve with the
reference factorisation; ``newton``: plus one full tangent and one sparse factorisation of the
saddle matrix; ``indicator``: what the indicator costs at its checks) and a rebuild of the
reduced matrices (``T^T M T``, ``T^T K_c T``; with ``point_weights`` the point-ECSW arrays of the
new basis at the trained sample).
"""
from __future__ import annotations

import time
import warnings
from dataclasses import asdict, dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import AncflexError, InputError
from ..integrate.base import State
from ..integrate.generalized_alpha import GeneralizedAlpha

METHODS = ("residual", "newton", "indicator")


class AdaptiveBasis:
    """Settings of a basis adapted during the run (see the module docstring).

    Parameters
    ----------
    every : int
        Steps between adaptations.
    max_dof : int
        Largest number of reduced coordinates; above it the least-energetic droppable columns
        go. Must hold the boundary and Kronecker columns plus one.
    method : ``"residual"`` | ``"newton"`` | ``"indicator"``
    time_scale : float, optional
        ``"residual"`` only: filter ``(K_0 + (2 / time_scale)^2 M)^{-1} r``; ``None``: static.
    correct : ``"none"`` | ``"position"`` | ``"state"`` (or bool: False = none, True = state)
        ``"newton"``/``"indicator"``: also correct the state (hybrid step): the positions only
        (velocities and accelerations projected as in a plain transfer) or the whole state.
    indicator_mode : str
        Stiffness mode of the indicator that ``"indicator"`` runs along (default ``"absolute"``).
    indicator_every : int
        Steps between that indicator's checks (default: ``every``; must divide it).
    rtol : float
        Keep a direction when its part outside ``span(T)`` exceeds ``rtol`` of its norm.
    energy_tol : float, optional
        Energy guard of a state correction: apply the largest of 1, 1/2, 1/4 of it for which
        the full model's total energy changes by at most ``energy_tol`` times the kinetic
        energy (the full and the reduced model both conserve energy up to the integrator's
        dissipation, so a correction that changes it is not the true error), else none (the
        direction is still added). ``None`` (default): no guard.
    stable_only : bool
        Apply a state correction only while the full tangent with the boundary held is
        positive definite (dense Cholesky of ``K_ii``, one full tangent per adaptation): the
        linearised error equation behind the correction is a model of the error only about a
        stable state (docs/falling_plate_study.md 5.3). Default False.
    drop : ``"energy"`` | ``"adaptive"``
        Which columns may go when the basis is full: every vector column (POD and earlier
        adaptive directions, least energy first; default) or earlier adaptive directions only
        (the training POD stays; with no adaptive direction to drop nothing is added).
    """

    def __init__(self, every: int = 40, max_dof: int = 60, method: str = "residual", *,
                 time_scale: float | None = None, correct: bool | str = "none",
                 indicator_mode: str = "absolute", indicator_every: int | None = None,
                 rtol: float = 1e-6, drop: str = "energy", energy_tol: float | None = None,
                 stable_only: bool = False):
        if drop not in ("energy", "adaptive"):
            raise InputError(f"AdaptiveBasis: drop must be 'energy' or 'adaptive', got {drop!r}")
        if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
            raise InputError(f"AdaptiveBasis: every must be a number of steps >= 1, got {every!r}")
        if isinstance(max_dof, bool) or not isinstance(max_dof, (int, np.integer)) or max_dof < 1:
            raise InputError(f"AdaptiveBasis: max_dof must be a count >= 1, got {max_dof!r}")
        if method not in METHODS:
            raise InputError(f"AdaptiveBasis: method must be one of {', '.join(map(repr, METHODS))}, "
                             f"got {method!r}")
        if time_scale is not None and not float(time_scale) > 0:
            raise InputError(f"AdaptiveBasis: time_scale must be positive [s], got {time_scale!r}")
        if time_scale is not None and method != "residual":
            raise InputError("AdaptiveBasis: time_scale applies to method 'residual' only")
        if isinstance(correct, bool):
            correct = "state" if correct else "none"
        if correct not in ("none", "position", "state"):
            raise InputError(f"AdaptiveBasis: correct must be 'none', 'position' or 'state', got "
                             f"{correct!r}")
        if correct != "none" and method == "residual":
            raise InputError("AdaptiveBasis: correct applies to methods 'newton' and 'indicator' "
                             "only (the static residual response is no state correction)")
        from .indicator import MODES
        if indicator_mode not in MODES:
            raise InputError(f"AdaptiveBasis: indicator_mode must be one of {MODES}, got {indicator_mode!r}")
        ie = int(every) if indicator_every is None else indicator_every
        if isinstance(ie, bool) or int(ie) < 1 or int(every) % int(ie):
            raise InputError(f"AdaptiveBasis: indicator_every must be >= 1 and divide every "
                             f"({every}), got {indicator_every!r}")
        if not 0.0 < float(rtol) < 1.0:
            raise InputError(f"AdaptiveBasis: rtol must lie in (0, 1), got {rtol!r}")
        self.every = int(every)
        self.max_dof = int(max_dof)
        self.method = method
        self.time_scale = None if time_scale is None else float(time_scale)
        self.correct = correct
        self.indicator_mode = indicator_mode
        self.indicator_every = int(ie)
        self.rtol = float(rtol)
        self.drop = drop
        if energy_tol is not None and not float(energy_tol) > 0:
            raise InputError(f"AdaptiveBasis: energy_tol must be positive, got {energy_tol!r}")
        if energy_tol is not None and correct == "none":
            raise InputError("AdaptiveBasis: energy_tol guards a state correction; set correct too")
        self.energy_tol = None if energy_tol is None else float(energy_tol)
        if stable_only and correct == "none":
            raise InputError("AdaptiveBasis: stable_only gates a state correction; set correct too")
        self.stable_only = bool(stable_only)

    def describe(self) -> str:
        s = f"adaptive basis: method {self.method}, every {self.every} steps, max {self.max_dof} DOF"
        if self.time_scale is not None:
            s += f", time scale {self.time_scale:g} s"
        if self.method == "indicator":
            s += f", indicator mode {self.indicator_mode} every {self.indicator_every} steps"
        if self.correct != "none":
            s += f", {self.correct} corrected"
        if self.energy_tol is not None:
            s += f" (energy guard {self.energy_tol:g})"
        if self.stable_only:
            s += " (only while the tangent is positive definite)"
        if self.drop != "energy":
            s += ", only adaptive directions dropped"
        return s

    def to_dict(self) -> dict:
        return {"every": self.every, "max_dof": self.max_dof, "method": self.method,
                "time_scale": self.time_scale, "correct": self.correct,
                "indicator_mode": self.indicator_mode, "indicator_every": self.indicator_every,
                "rtol": self.rtol, "drop": self.drop, "energy_tol": self.energy_tol,
                "stable_only": self.stable_only}


@dataclass
class Adaptation:
    """One basis change during a run (an event of the results)."""

    t: float
    n_added: int
    n_removed: int
    ndof_before: int
    ndof_after: int
    residual: float               # ||r|| / ||f_ext|| at the expanded state
    direction_outside: float      # M-norm of the direction's part outside span(T) / its M-norm
    correction: float             # max nodal position change of a state correction [m] (0: none)
    position_residual: float      # ||T' e' - q|| / ||q - q_ref|| of the transfer (0 when adding)
    velocity_residual: float      # ||T' de' - v|| / ||v||
    kinetic_energy_change: float  # 1/2 de'^T M' de' - 1/2 v^T M v [J] (after a correction)
    correction_scale: float       # fraction of the correction applied (energy guard; 0: none)
    wall: float                   # wall time of this adaptation [s]


@dataclass
class AdaptiveSolution:
    t: np.ndarray
    q: np.ndarray               # full coordinates
    v: np.ndarray
    ndof: np.ndarray            # reduced coordinates per step
    adaptations: list
    success: bool
    message: str
    wall: float                 # whole run [s]
    adapt_wall: float           # of which in adaptations [s]
    cpu: float
    stats: dict = field(default_factory=dict)
    reduced: object = None      # the final reduced model


class _Continue(GeneralizedAlpha):
    """Generalized-alpha that starts from a given state (t, q, v, a, lambda, acc) instead of a
    consistent start: the continuation of a run across a basis change."""

    name = ""          # not registered

    def __init__(self, system, t0, t_bound, h, *, carry: State | None = None, **options):
        self._carry = carry
        super().__init__(system, t0, t_bound, h, **options)

    def _init_state(self, t0, q0, v0):
        if self._carry is None:
            return super()._init_state(t0, q0, v0)
        st = self._carry
        return State(t=t0, q=st.q.copy(), v=st.v.copy(), a=st.a.copy(), lam=st.lam.copy(),
                     extra={"acc": st.extra["acc"].copy()}, h=st.h,
                     constraint_residual=st.constraint_residual,
                     velocity_constraint_residual=st.velocity_constraint_residual)


# ------------------------------------------------------------------------------ basis algebra
def _column_groups(red):
    """(fixed, droppable) column indices: boundary + Kronecker columns are fixed."""
    nb = red._boundary_reduced
    fixed = [int(j) for j in nb]
    drop = []
    for j in red.interior_columns:
        (fixed if red.labels[j].startswith("kron") else drop).append(int(j))
    return np.asarray(fixed, dtype=int), np.asarray(drop, dtype=int)


def new_direction(red, d: np.ndarray):
    """The M-normalised part of ``d`` outside ``span(T)`` (interior remainder; zero on the
    boundary) and the fraction ``||d_out||_M / ||d_rem||_M`` (0 when ``d`` has no interior part)."""
    M = red._M_full
    bc, bd = red._boundary_reduced, red.boundary_full_dofs
    R = np.asarray(d, dtype=float) - red.T[:, bc] @ d[bd]
    R[bd] = 0.0
    n0 = float(np.sqrt(max(R @ (M @ R), 0.0)))
    if n0 == 0.0:
        return None, 0.0
    Ti = red.T[:, red.interior_columns]
    X = R / n0
    for _ in range(2):
        X = X - Ti @ (Ti.T @ (M @ X))
    X[bd] = 0.0
    n1 = float(np.sqrt(max(X @ (M @ X), 0.0)))
    return (X / n1 if n1 > 0 else None), n1


def rebuild(red, T_new: np.ndarray, labels: list[str], point_weights=None):
    """A :class:`VectorReducedModel` of the same model with the basis ``T_new`` (the boundary
    columns first, as in ``red``); its force is the exact projection, or point ECSW with the
    given per-point weights (trained for the original basis), or, when ``red`` has an element
    ECSW force, the same element sample and weights on the new basis."""
    from .ecsw import ECSWForce
    from .vector import VectorReducedModel
    nb = red._boundary_reduced.size
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        new = VectorReducedModel(red.model, T_new, red.boundary_full_dofs, np.arange(nb),
                                 red.components, labels)
    if point_weights is not None:
        from .ecsw import PointECSWForce, _PlatePoints
        new.nonlinear = PointECSWForce(new, _PlatePoints(new), point_weights,
                                       {"method": "point ECSW, weights of the training basis"})
    elif isinstance(red.nonlinear, ECSWForce):
        new.nonlinear = ECSWForce(new, red.nonlinear.weights,
                                  dict(red.nonlinear.info, method="element ECSW, weights of the "
                                       "training basis"))
    return new


def transfer(old, new, st: State) -> tuple[State, dict]:
    """The integrator state ``st`` of ``old`` mapped into ``new`` (projection of ``new``; exact
    when ``span(old) ⊆ span(new)``). Returns the new state and the transfer residuals."""
    q, v = old.expand(st.q), old.expand(st.v)
    e, de = new.project(q), new.project(v)
    a, acc = new.project(old.expand(st.a)), new.project(old.expand(st.extra["acc"]))
    q2, v2 = new.expand(e), new.expand(de)
    dq = np.linalg.norm(q2 - q) / max(np.linalg.norm(q - old.q_ref), 1e-300)
    dv = np.linalg.norm(v2 - v) / max(np.linalg.norm(v), 1e-300)
    M = old._M_full
    ke = 0.5 * float(de @ (new.mass() @ de)) - 0.5 * float(v @ (M @ v))
    out = State(t=st.t, q=e, v=de, a=a, lam=st.lam.copy(), extra={"acc": acc}, h=st.h,
                constraint_residual=st.constraint_residual,
                velocity_constraint_residual=st.velocity_constraint_residual)
    return out, {"position_residual": float(dq), "velocity_residual": float(dv),
                 "kinetic_energy_change": ke}


def train_point_weights(red, E: np.ndarray, tol: float = 1e-2, max_points: int | None = None):
    """Gauss-point ECSW weights (one per membrane Gauss point of the full mesh) trained for the
    basis of ``red`` on reduced states ``E``, as :func:`~ancflex.reduction.ecsw.train_point_ecsw`
    but returning the full weight vector, so it can be reused on adapted bases."""
    from .ecsw import _PlatePoints, greedy_nnls
    pts = _PlatePoints(red)
    blocks = np.stack([pts.contributions(e).T for e in E])
    b = blocks.sum(axis=2)
    scale = np.linalg.norm(b, axis=1)
    scale[scale == 0] = 1.0
    C = (blocks / scale[:, None, None]).reshape(-1, blocks.shape[2])
    w, _ = greedy_nnls(C, (b / scale[:, None]).ravel(), float(tol), max_points)
    return w


# ------------------------------------------------------------------------------ the run
class _Adapter:
    """The candidate directions and the bookkeeping of one run."""

    def __init__(self, red, ad: AdaptiveBasis):
        self.ad = ad
        m = self.model = red.model
        self.M = sp.csr_array(m.mass())
        self.n_full_residuals = 0
        self.n_full_factorizations = 0
        self.n_energy_evaluations = 0
        self.n_stability_checks = 0
        mask = np.ones(m.ndof, dtype=bool)
        mask[red.boundary_full_dofs] = False
        self.idof = np.flatnonzero(mask)
        q0, v0 = m.initial_state()
        self._K0 = sp.csr_array(m.force_jacobians(0.0, m.reference_coordinates(), np.zeros_like(v0))[0])
        self._lu = None
        self.indicator = None
        pos = [m.scalar_index(n, "r") for n, kinds in enumerate(m.node_kinds) if "r" in kinds]
        self.pos_dofs = (np.asarray(pos)[:, None] * m.dim + np.arange(m.dim)).ravel()

    def residual(self, red, st: State):
        m = self.model
        q, v, a = red.expand(st.q), red.expand(st.v), red.expand(st.a)
        f = m.force(st.t, q, v)
        r = f - self.M @ a
        Cq = (sp.csr_array(m.constraint_jacobian(st.t, q)) if m.n_constraints()
              else sp.csr_array((0, m.ndof)))
        if Cq.shape[0]:
            r = r - Cq.T @ np.asarray(st.lam, dtype=float)[:Cq.shape[0]]
        self.n_full_residuals += 1
        fref = max(float(np.linalg.norm(m.external_force(st.t, q, v))), 1e-300)
        return r, q, v, Cq, float(np.linalg.norm(r)) / fref

    def stable(self, red, st: State) -> bool:
        """Is the full tangent ``K(q)`` with the boundary held positive definite (no
        compressed, buckling membrane directions)? Dense Cholesky of ``K_ii``."""
        m = self.model
        q, v = red.expand(st.q), red.expand(st.v)
        K, _ = m.force_jacobians(st.t, q, v)
        i = self.idof
        Kii = sp.csr_array(K)[i][:, i].toarray()
        self.n_stability_checks += 1
        try:
            np.linalg.cholesky(0.5 * (Kii + Kii.T))
        except np.linalg.LinAlgError:
            return False
        return True

    def static_response(self, r):
        i = self.idof
        if self._lu is None:
            A = self._K0[i][:, i]
            if self.ad.time_scale is not None:
                A = A + (2.0 / self.ad.time_scale) ** 2 * self.M[i][:, i]
            self._lu = spla.splu(sp.csc_array(A))
            self.n_full_factorizations += 1
        d = np.zeros(self.model.ndof)
        d[i] = self._lu.solve(r[i])
        return d

    def newton_correction(self, integ, r, q, v, Cq, t):
        m = self.model
        am, af, beta, gamma = integ.alpha_m, integ.alpha_f, integ.beta, integ.gamma
        h = integ.state.h or integ.h_nominal
        bh2 = beta * h * h
        ca = (1.0 - am) / (1.0 - af)
        s, gv = bh2 / ca, gamma / (beta * h)
        K, D = m.force_jacobians(t, q, v)
        A = self.M + s * sp.csr_array(K)
        if D is not None:
            A = A + (s * gv) * sp.csr_array(D)
        nc = Cq.shape[0]
        if nc:
            c = np.asarray(m.constraints(t, q), dtype=float).reshape(-1)
            Z = sp.bmat([[A, Cq.T], [Cq, None]], format="csc")
            x = spla.spsolve(Z, np.concatenate([s * r, -c]))
        else:
            x = spla.spsolve(sp.csc_array(A), s * r)
        self.n_full_factorizations += 1
        dq = x[:m.ndof]
        dmu = x[m.ndof:]
        return dq, dict(dv=gv * dq, dacc=dq / bh2, da=ca * dq / bh2, dlam=dmu / s)


def _energy_guard(red, st: State, corr: dict, tol: float) -> float:
    """The largest of 1, 1/2, 1/4 for which the corrected state's total energy (full model) differs
    from the uncorrected one by at most ``tol`` times its kinetic energy; 0: none does."""
    m = red.model
    q, v = red.expand(st.q), red.expand(st.v)
    en = m.energies(q, v)
    ref = tol * max(en["kinetic"], 1e-300)
    for a in (1.0, 0.5, 0.25):
        e1 = m.energy(q + a * corr["dq"], v + a * corr.get("dv", 0.0))
        if abs(e1 - en["total"]) <= ref:
            return a
    return 0.0


def _energy_rank(red, K0, E, dE, cols):
    """Energy of each column of ``cols`` over the segment states (rows of E, dE)."""
    Tc = red.T[:, cols]
    kjj = np.einsum("ij,ij->j", Tc, np.asarray(K0 @ Tc))
    return np.sum(dE[:, cols] ** 2, axis=0) + np.sum(E[:, cols] ** 2, axis=0) * np.maximum(kjj, 0.0)


class _SkipFirst:
    """Observer wrapper: does not see the repeated initial state of a continued segment."""

    def __init__(self, ob):
        self.ob = ob
        self.skip = False

    def __call__(self, integ):
        if self.skip:
            self.skip = False
            return
        self.ob(integ)


class _SegmentWriter:
    """Writer of full coordinates for a run whose basis changes: every segment's reduced states
    are expanded with that segment's basis; the repeated first state of a continued segment and
    the per-segment begin/finish are dropped (the run's own begin/finish are forwarded once)."""

    def __init__(self, inner):
        self.inner = inner
        self.red = None
        self.skip = False

    def begin(self, ndof, *, metadata=None):
        pass

    def append(self, t, q, v, a, lam, **kw):
        if self.skip:
            self.skip = False
            return
        r = self.red
        self.inner.append(t, r.expand(q), r.expand(v), r.expand(a), lam, **kw)

    def add_event(self, rec):
        self.inner.add_event(rec)

    def finish(self, **kw):
        pass


def simulate_adaptive(red, t_span, h: float, adapt: AdaptiveBasis, *, writer=None,
                      observers=(), point_weights=None, metadata: dict | None = None,
                      **options) -> AdaptiveSolution:
    """Integrate the vector reduced model ``red`` with its basis adapted every ``adapt.every``
    steps (see the module docstring). ``writer``: a full-coordinate writer (e.g.
    ``ResultsWriter(path, model=red.model)``), given expanded states; ``observers`` (e.g. an
    :class:`~ancflex.reduction.indicator.ErrorIndicator`, whose ``red`` is updated at every basis
    change); ``point_weights``: Gauss-point ECSW weights (:func:`train_point_weights`) used for
    every adapted basis (else the force is the exact projection). ``options`` go to the
    generalized-alpha method (``rho_inf``, ``newton``, ...)."""
    from ..integrate import simulate
    if getattr(red, "basis_kind", "") != "vector":
        raise InputError("simulate_adaptive needs a vector reduced model (reduce_vector)")
    if not isinstance(adapt, AdaptiveBasis):
        raise InputError(f"simulate_adaptive: adapt must be an AdaptiveBasis, got {type(adapt).__name__}")
    fixed, _ = _column_groups(red)
    if adapt.max_dof < fixed.size + 1:
        raise InputError(f"AdaptiveBasis: max_dof = {adapt.max_dof} cannot hold the {fixed.size} "
                         "boundary and Kronecker columns plus one adaptive direction")
    if red.ndof > adapt.max_dof:
        raise InputError(f"AdaptiveBasis: the starting basis has {red.ndof} coordinates, more than "
                         f"max_dof = {adapt.max_dof}")
    from .ecsw import PointECSWForce
    if point_weights is None and isinstance(red.nonlinear, PointECSWForce):
        raise InputError("simulate_adaptive: a Gauss-point ECSW force cannot be carried to an "
                         "adapted basis without its weights; pass point_weights= "
                         "(train_point_weights) or use element ECSW / the exact projection")
    options = dict(options)
    options.pop("compiled", None)
    options.pop("method", None)
    for k in ("events", "callback"):
        if k in options:
            raise InputError(f"simulate_adaptive: {k} are not supported with an adaptive basis")
    t0, t_end = t_span
    ada = _Adapter(red, adapt)
    if point_weights is not None:
        red = rebuild(red, red.T, red.labels, point_weights)
    ind = None
    if adapt.method == "indicator":
        from .indicator import ErrorIndicator
        ind = ErrorIndicator(red, every=adapt.indicator_every, threshold=1e9, mode=adapt.indicator_mode)
    obs = [_SkipFirst(o) for o in ([ind] if ind is not None else []) + list(observers)]
    sw = _SegmentWriter(writer) if writer is not None else None
    if writer is not None:
        meta = {"method": "generalized-alpha", "h": float(h), "t0": float(t0), "t_end": float(t_end),
                "reduction_adaptive": adapt.describe()}
        meta.update(metadata or {})
        writer.begin(red.model.ndof, metadata=meta)
    ts, qs, vs, nds, events = [], [], [], [], []
    stats = {"n_steps": 0, "n_newton": 0, "n_jac": 0, "n_factorizations": 0, "n_rejected": 0}
    wall0, cpu0 = time.perf_counter(), time.process_time()
    adapt_wall = 0.0
    carry = None
    first = True
    success, message = True, ""
    t = float(t0)
    ni = 0
    for i in range(len(red.labels)):
        if red.labels[i].startswith("adapt"):
            ni += 1
    while t < t_end - 1e-12 * max(1.0, abs(t_end)):
        state = {"n": 0, "integ": None}

        def cb(integ, state=state):
            state["n"] += 1
            state["integ"] = integ
            return state["n"] >= adapt.every

        for o in obs:
            o.skip = not first
            if hasattr(o.ob, "red"):
                o.ob.red = red
        if sw is not None:
            sw.red, sw.skip = red, not first
        try:
            sol = simulate(red, (t, t_end), h, method=_Continue, carry=carry, callback=cb,
                           observers=obs, writer=sw, progress=False, throw=False, compiled=False,
                           **options)
        except AncflexError as exc:          # e.g. a singular iteration matrix: stop, report
            success, message = False, f"{type(exc).__name__} at t > {t:.6g} s: {exc}"
            break
        s0 = 0 if first else 1
        ts.append(sol.t[s0:])
        qs.append(red.expand(sol.q[s0:]))
        vs.append(red.expand(sol.v[s0:]))
        nds.append(np.full(sol.t.size - s0, red.ndof))
        for k in stats:
            stats[k] += int(sol.stats.get(k, 0))
        first = False
        if not sol.success:
            success, message = False, sol.message
            break
        integ = state["integ"]
        t = float(sol.t[-1])
        if sol.status != 2 or integ is None or t >= t_end - 1e-12 * max(1.0, abs(t_end)):
            break
        # ---- adaptation ------------------------------------------------------------------
        wa = time.perf_counter()
        st = integ.state
        r, q, v, Cq, rel = ada.residual(red, st)
        corr = None
        if adapt.method == "residual":
            d = ada.static_response(r)
        elif adapt.method == "newton":
            d, corr = ada.newton_correction(integ, r, q, v, Cq, st.t)
            corr["dq"] = d
            if adapt.correct == "none":
                corr = None
        else:
            eps, deps = ind._state[1], ind._state[2]
            d = eps
            if adapt.correct != "none":
                corr = dict(dq=eps, dv=deps)
        if corr is not None and adapt.correct == "position":
            corr = {"dq": corr["dq"]}
        col, frac = new_direction(red, d)
        fixed, drop = _column_groups(red)
        if adapt.drop == "adaptive":
            drop = np.asarray([j for j in drop if red.labels[j].startswith("adapt")], dtype=int)
        n_add = 0 if col is None or frac < adapt.rtol else 1
        if n_add and red.ndof + 1 > adapt.max_dof and drop.size == 0:
            n_add = 0                                   # full, and nothing may go
        T_new, labels = red.T, list(red.labels)
        if n_add:
            T_new = np.hstack([red.T, col[:, None]])
            ni += 1
            labels = labels + [f"adapt {ni}"]
        n_remove = max(0, len(labels) - adapt.max_dof)
        removed = np.zeros(0, dtype=int)
        if n_remove:
            E = sol.q[s0:]
            dE = sol.v[s0:]
            en = _energy_rank(red, ada._K0, E, dE, drop)
            removed = drop[np.argsort(en, kind="stable")[:n_remove]]
            keep = np.setdiff1d(np.arange(T_new.shape[1]), removed)
            T_new = T_new[:, keep]
            labels = [labels[j] for j in keep]
        new = red
        if n_add or n_remove:
            new = rebuild(red, T_new, labels, point_weights)
        # state correction (hybrid): applied in full coordinates, then transferred
        cnorm = 0.0
        if corr is not None and adapt.stable_only and not ada.stable(red, st):
            corr = None                                  # linear error model not trusted here
        scale = 1.0 if corr is not None else 0.0
        if corr is not None and adapt.energy_tol is not None:
            scale = _energy_guard(red, st, corr, adapt.energy_tol)
            ada.n_energy_evaluations += 4 if scale == 0.0 else 1 + {1.0: 1, 0.5: 2, 0.25: 3}[scale]
            if scale == 0.0:
                corr = None
            else:
                corr = {k: scale * v for k, v in corr.items()}
        if corr is not None:
            dq = corr["dq"]
            st = State(t=st.t, q=st.q, v=st.v, a=st.a, lam=st.lam.copy(), extra=dict(st.extra), h=st.h)
            qf = red.expand(st.q) + dq
            vf = red.expand(st.v) + corr.get("dv", 0.0)
            af = red.expand(st.a) + corr.get("da", 0.0)
            accf = red.expand(st.extra["acc"]) + corr.get("dacc", 0.0)
            if "dlam" in corr and st.lam.size:
                st.lam = st.lam + corr["dlam"][:st.lam.size]
            cnorm = float(np.max(np.linalg.norm(np.asarray(dq)[ada.pos_dofs].reshape(-1, red.dim),
                                                axis=1)))
            stn = State(t=st.t, q=new.project(qf), v=new.project(vf), a=new.project(af), lam=st.lam,
                        extra={"acc": new.project(accf)}, h=st.h)
            M = ada.M
            info = {"position_residual": float(np.linalg.norm(new.expand(stn.q) - qf)
                                               / max(np.linalg.norm(qf - red.q_ref), 1e-300)),
                    "velocity_residual": float(np.linalg.norm(new.expand(stn.v) - vf)
                                               / max(np.linalg.norm(vf), 1e-300)),
                    "kinetic_energy_change": 0.5 * float(stn.v @ (new.mass() @ stn.v))
                    - 0.5 * float(red.expand(st.v) @ (M @ red.expand(st.v)))}
            st = stn
            if ind is not None:                     # the estimated error has been applied
                t_i, e_i, de_i, dd_i = ind._state
                if adapt.correct == "state":
                    de_i, dd_i = np.zeros_like(de_i), np.zeros_like(dd_i)
                ind._state = (t_i, np.zeros_like(e_i), de_i, dd_i)
        elif new is not red:
            st, info = transfer(red, new, st)
        else:
            info = {"position_residual": 0.0, "velocity_residual": 0.0, "kinetic_energy_change": 0.0}
        carry = st
        dw = time.perf_counter() - wa
        adapt_wall += dw
        events.append(Adaptation(t=float(st.t), n_added=n_add, n_removed=int(removed.size),
                                 ndof_before=red.ndof, ndof_after=new.ndof, residual=rel,
                                 direction_outside=float(frac), correction=cnorm, wall=dw,
                                 correction_scale=scale if corr is not None else 0.0, **info))
        red = new
    stats.update(n_full_residuals=ada.n_full_residuals,
                 n_energy_evaluations=ada.n_energy_evaluations,
                 n_stability_checks=ada.n_stability_checks,
                 n_full_factorizations=ada.n_full_factorizations, n_adaptations=len(events))
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    if writer is not None:
        writer.finish(status=0 if success else -1, message=message or "completed",
                      stats=dict(stats, wall_time=wall))
    for o in observers:
        if hasattr(o, "red"):
            o.red = red
    return AdaptiveSolution(np.concatenate(ts), np.concatenate(qs), np.concatenate(vs),
                            np.concatenate(nds), events, success, message, wall, adapt_wall, cpu,
                            stats, red)


def write_adaptations(path, sol: AdaptiveSolution, adapt: AdaptiveBasis) -> None:
    """Store the adaptation events of ``sol`` in the HDF5 file ``path`` under
    ``/reduction/adaptations`` (one dataset per :class:`Adaptation` field)."""
    import h5py
    with h5py.File(path, "a") as f:
        g = f.require_group("reduction")
        if "adaptations" in g:
            del g["adaptations"]
        ga = g.create_group("adaptations")
        names = [k for k in Adaptation.__dataclass_fields__]
        rows = [asdict(e) for e in sol.adaptations]
        for k in names:
            ga.create_dataset(k, data=np.asarray([r[k] for r in rows], dtype=float))
        for k, v in adapt.to_dict().items():
            ga.attrs[k] = "" if v is None else v
        ga.attrs.update({"n_adaptations": len(rows), "wall": sol.wall, "adapt_wall": sol.adapt_wall,
                         "n_full_residuals": sol.stats.get("n_full_residuals", 0),
                         "final_ndof": int(sol.reduced.ndof) if sol.reduced is not None else 0,
                         "description": "basis adapted during the run from the full residual at "
                         "T e (ancflex.reduction.adaptive); t [s], counts, residual = ||r||/||f_ext||"})
