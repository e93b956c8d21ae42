"""Generalized-alpha method for the index-3 DAE of constrained mechanical systems.

The Arnold-Bruels form (Arnold & Bruels 2007) of the Chung-Hulbert method (Chung & Hulbert
1993): the equations of motion and the constraints are enforced at ``t_{n+1}``,

.. math::

    M \\dot v_{n+1} + C_q^T(q_{n+1}) \\lambda_{n+1} = f(t_{n+1}, q_{n+1}, v_{n+1}),
    \\qquad C(q_{n+1}, t_{n+1}) = 0,

and the pseudo-acceleration ``a`` (not the true acceleration ``\\dot v``) is integrated:

.. math::

    (1-\\alpha_m) a_{n+1} + \\alpha_m a_n &= (1-\\alpha_f) \\dot v_{n+1} + \\alpha_f \\dot v_n,\\\\
    q_{n+1} &= q_n + h v_n + h^2 (1/2 - \\beta) a_n + h^2 \\beta a_{n+1},\\\\
    v_{n+1} &= v_n + h (1 - \\gamma) a_n + h \\gamma a_{n+1}.

Parameters from the spectral radius at infinity ``rho_inf`` in [0, 1] (Chung & Hulbert):

.. math::

    \\alpha_m = \\frac{2\\rho_\\infty - 1}{\\rho_\\infty + 1},\\quad
    \\alpha_f = \\frac{\\rho_\\infty}{\\rho_\\infty + 1},\\quad
    \\gamma = \\tfrac12 + \\alpha_f - \\alpha_m,\\quad
    \\beta = \\tfrac14 (\\gamma + \\tfrac12)^2 .

``rho_inf = 1`` is the (non-dissipative) trapezoidal rule; smaller values damp the high
frequencies (``rho_inf = 0``: asymptotic annihilation).  For the index-3 DAE
``rho_inf = 1`` (``alpha_m = alpha_f = 1/2``) leaves the parasitic root ``-alpha_m/(1 -
alpha_m) = -1`` of the acceleration recurrence undamped: with linear constraints this is
harmless (a pinned linear spring chain conserves energy to 1e-14), with nonlinear ones the
multiplier error grows (a 150-degree pendulum, h = 2e-3: max error 5e-4 in the first second,
2 in the fourth), so a warning is issued; Arnold & Bruels' convergence proof needs ``rho_inf < 1``.  The method is second order in q and
v (and, with the perturbed starting value below, in ``\\dot v`` and ``lambda``).

**Newton iteration.**  Unknowns are ``q_{n+1}`` and ``lam_{n+1}``; ``a``, ``v``, ``\\dot
v`` follow from ``q`` with ``da/dq = 1/(beta h^2)``, ``dv/dq = gamma/(beta h)``, ``d\\dot
v/dq = beta' = (1-alpha_m)/((1-alpha_f) beta h^2)``.  With ``s = 1/beta'`` (the Bottasso
scaling: the dynamic rows are multiplied by ``s`` and the multipliers replaced by ``mu = s
lam``) the iteration matrix is

.. math::

    \\begin{bmatrix} M + s\\,\\tfrac{\\gamma}{\\beta h} D + s (K + K_\\lambda) & C_q^T \\\\
    C_q & 0 \\end{bmatrix}
    \\begin{bmatrix} \\Delta q \\\\ \\Delta \\mu \\end{bmatrix}
    = - \\begin{bmatrix} s\\, r \\\\ C \\end{bmatrix},
    \\qquad r = M \\dot v + C_q^T \\lambda - f,

with ``K = -df/dq``, ``D = -df/dv`` and ``K_lambda = d(C_q^T lam)/dq``.  It tends to
``[[M, C_q^T], [C_q, 0]]`` as ``h -> 0``, so its condition number does not blow up like
``h^-4`` as for the unscaled index-3 matrix.

**Convergence test.**  With weights ``w = 1/(atol + rtol |q|)`` the iteration stops when,
after at least one increment, ``max |dq| w <= 1`` and the scaled residual
``max(|s r_i| / A_ii * w_i, |C_j| / |C_q,j| * w_min) <= 1`` (``A_ii`` the diagonal of the
upper-left block, ``|C_q,j|`` the Euclidean norm of a constraint row, ``w_min`` the weight of
the largest coordinate); the residual is evaluated at the accepted iterate.  The scaled
residual estimates the next increment, so when it is below ``NEWTON_RESIDUAL_ONLY`` (1e-3)
the last increment need not be small (one iteration for a linear system).

**Start.**  The consistent accelerations solve ``[M C_q^T; C_q 0][\\dot v; lam] = [f;
-zeta]`` (see :meth:`~ancflex.integrate.base.Integrator.consistent_accelerations`).  Arnold &
Bruels (2007, sec. 4) show that ``a_0 = \\dot v_0`` leaves an ``O(h)`` error in
``lambda`` and ``\\dot v`` (damped for ``rho_inf < 1``); with ``start='perturbed'`` (default; restarts after events are always consistent)
``a_0 = \\dot v(t_0 + \\Delta_\\alpha h) + O(h^2)``, ``Delta_alpha = alpha_m - alpha_f``,
computed as the consistent acceleration at the Taylor-extrapolated state
``(q_0 + \\tau v_0 + \\tau^2 \\dot v_0 / 2, v_0 + \\tau \\dot v_0)``, ``tau = Delta_alpha
h``.  The same is done at every restart after an event.

References
----------
J. Chung, G. M. Hulbert, "A time integration algorithm for structural dynamics with improved
numerical dissipation: the generalized-alpha method", J. Appl. Mech. 60 (1993) 371-375.

M. Arnold, O. Bruels, "Convergence of the generalized-alpha scheme for constrained
mechanical systems", Multibody Syst. Dyn. 18 (2007) 185-202.

C. L. Bottasso, D. Dopico, L. Trainelli, "On the optimal scaling of index three DAEs in
multibody dynamics", Multibody Syst. Dyn. 19 (2008) 3-20.
"""
from __future__ import annotations

import logging
import warnings

import numpy as np
import scipy.sparse as sp

from ..errors import AncflexWarning, InputError
from ..solvers._sparse import PCG_MAXITER, PCG_RTOL, PCG_WTOL, SparseIterationSolver, check_method
from ..solvers.ordering import check_ordering
from . import newton as _nw
from .base import Integrator, State
from .newton import LinearSolver, NewtonFailure, saddle_matrix, to_dense, weighted_max_norm

#: Default spectral radius at infinity (mild high-frequency damping).
DEFAULT_RHO_INF = 0.8
#: With ``regrow_check=True`` (the default), after a step-size reduction the step is doubled back only when
#: the Newmark-type local error estimate of the doubled step, ``8 h^2 |beta - 1/6| |a_{n+1} -
#: a_n|``, is below ``GROW_ATOL + GROW_RTOL |q|`` in every coordinate (issue 12: a step
#: regrown while a released end still rang converged to a spurious solution, docs/robot.md).
GROW_RTOL = 1e-3
GROW_ATOL = 1e-6
#: ``sparse_solve='auto'`` uses PCG with full Newton from this many coordinates on (where it
#: was measured to be faster than a Cholesky factorisation per iteration: 16 x 16 plate, 3468
#: coordinates, 1.4x; 8 x 8, 972, 1.1x; benchmarks/bench_dynamics.py --scaling).  With
#: modified Newton the re-used factorisation is cheaper per iteration than PCG on the meshes
#: measured (up to 64 x 64), so 'auto' stays 'direct' there.
PCG_AUTO_MIN_NDOF = 2000

log = logging.getLogger(__name__)


def chung_hulbert_parameters(rho_inf: float) -> tuple[float, float, float, float]:
    """``(alpha_m, alpha_f, beta, gamma)`` for a spectral radius ``rho_inf`` in [0, 1]."""
    rho = float(rho_inf)
    if not 0.0 <= rho <= 1.0:
        raise InputError(f"rho_inf must be in [0, 1], got {rho_inf!r}")
    alpha_m = (2.0 * rho - 1.0) / (rho + 1.0)
    alpha_f = rho / (rho + 1.0)
    gamma = 0.5 + alpha_f - alpha_m
    beta = 0.25 * (gamma + 0.5) ** 2
    return alpha_m, alpha_f, beta, gamma


class GeneralizedAlpha(Integrator):
    """Generalized-alpha integrator (Arnold-Bruels form) for ``M q'' + C_q^T lam = f``,
    ``C(q, t) = 0`` (index 3).

    ``GeneralizedAlpha(system, t0, t_bound, h, *, rho_inf=0.8, start='perturbed',
    **base_options)``; for the base options (events, min_step, newton, rtol, atol, maxiter,
    linear_solver, constraint_hessian) see :class:`~ancflex.integrate.base.Integrator`.
    The equations, the scaling and the convergence test are in the module docstring.

    Parameters
    ----------
    rho_inf : float in [0, 1]
        Spectral radius at infinity.
    start : {'perturbed', 'consistent'}
        Starting value of the pseudo-acceleration (see the module docstring).
    eliminate_fixed : bool
        Sparse path only: eliminate the coordinates fixed by single-entry constraint rows
        instead of carrying their multipliers in the saddle system, and factorise the
        remaining matrix by Cholesky (CHOLMOD) when it is symmetric (see
        :mod:`ancflex.solvers._sparse`); ``False``: SuperLU on the full saddle system.
    regrow_check : bool
        After a step-size reduction, double the step back only when the local error estimate
        of the doubled step allows it (``GROW_RTOL``, ``GROW_ATOL``; see :meth:`_may_grow`).
        Default ``True``.  ``False``: doubled after every ``STEP_GROW_AFTER`` good steps (the
        behaviour before issue 12), which after a hard release (a clamped, bent end let go)
        can accept a step whose Newton iteration converged to a spurious root
        (docs/robot.md, "The spikes after a release").
    compiled : {'auto', True, False}
        Run the Newton iteration in compiled code (:mod:`ancflex.integrate._compiled`, same
        algorithm and tolerances) when the system has a compiled description: 'auto' (default)
        uses it when available and falls back to this Python code otherwise (the reason is
        logged at debug level); ``True`` raises ``InputError`` when it is not available;
        ``False`` always runs the Python code.  :meth:`advance` takes chunks of steps in
        compiled code (used by :func:`~ancflex.integrate.simulate`).
    sparse_solve : {'auto', 'direct', 'pcg'}
        Sparse path with fixed coordinates eliminated only: 'direct' factorises the iteration
        matrix at every refresh (CHOLMOD / SuperLU); 'pcg' solves it by conjugate gradients
        preconditioned with the factor of its constant part ``M + s K_c + s gamma/(beta h)
        D`` (``system.constant_stiffness()``, ``system.damping_matrix()``), factorised once
        per step size, so no factorisation per iteration (falls back to 'direct' for a
        solve that does not converge, and when the matrix is not symmetric); 'auto'
        (default): 'pcg' with full Newton from ``PCG_AUTO_MIN_NDOF`` (2000) coordinates on
        when the system has ``constant_stiffness``, else 'direct'; it switches to 'direct' for the rest of the
        run after a PCG solve that needed more than ``AUTO_SWITCH_ITERATIONS`` (40)
        iterations or failed (a poor preconditioner).  See ``docs/dynamics.md``.
    pcg_rtol, pcg_wtol : float
        PCG stops at ``|r| <= pcg_rtol |b|`` (default ``PCG_RTOL`` = 1e-10), or when its
        last update of the increment, weighted like the Newton test (``1 / (atol + rtol
        |q|)``), is ``<= pcg_wtol`` (default ``PCG_WTOL`` = 1e-3; 0 turns it off): the error
        left in the increment is then about a thousandth of the Newton tolerance, so the
        Newton iterations and the trajectory are those of the direct solve to well within
        the tolerance.
    pcg_maxiter : int
        PCG iterations per solve before the fall-back to the direct factorisation.
    ordering : {'auto', 'amd', 'nested_dissection'}
        Sparse path with fixed coordinates eliminated only: the fill-reducing ordering of the
        CHOLMOD factorisations (the iteration matrix, and the PCG preconditioner).  'amd':
        CHOLMOD's own; 'nested_dissection': a geometric nested dissection (recursive
        coordinate bisection) of the free coordinates by their reference positions
        (``system.dof_positions()``, which full models have and reduced ones do not),
        computed once per set of fixed coordinates (:mod:`ancflex.solvers.ordering`);
        'auto' (default): nested dissection from ``ND_AUTO_MIN_NDOF`` (10000) free
        coordinates on when the system has positions, else AMD (the scalar PCG
        preconditioner keeps AMD with 'auto': measured no faster with nested dissection).
        See ``docs/dynamics.md``, "Orderings".

    Examples
    --------
    >>> integ = GeneralizedAlpha(system, 0.0, 1.0, 1e-3, rho_inf=0.9)   # doctest: +SKIP
    >>> while integ.status == 'running':                               # doctest: +SKIP
    ...     integ.step()
    """

    name = "generalized-alpha"
    order = 2

    def __init__(self, system, t0, t_bound, h, *, rho_inf: float = DEFAULT_RHO_INF,
                 start: str = "perturbed", eliminate_fixed: bool = True,
                 compiled: bool | str = "auto", regrow_check: bool = True,
                 sparse_solve: str = "auto",
                 pcg_rtol: float = PCG_RTOL, pcg_maxiter: int = PCG_MAXITER,
                 pcg_wtol: float = PCG_WTOL, ordering: str = "auto", **options):
        check_method("direct" if sparse_solve == "auto" else sparse_solve, pcg_rtol, pcg_maxiter,
                     pcg_wtol=pcg_wtol)
        self.ordering = check_ordering(ordering)
        dp = getattr(system, "dof_positions", None)
        if ordering == "nested_dissection" and not callable(dp):
            raise InputError("ordering='nested_dissection' needs a system with dof_positions() "
                             "(full models; a reduced model has none): use 'amd' or 'auto'")
        self._dof_positions = dp if callable(dp) else None
        self.sparse_solve_option = sparse_solve
        self.pcg_rtol, self.pcg_maxiter = float(pcg_rtol), int(pcg_maxiter)
        self.pcg_wtol = float(pcg_wtol)
        self.sparse_solve = "direct"
        self.eliminate_fixed = bool(eliminate_fixed)
        self.regrow_check = bool(regrow_check)
        self._sparse_solver = None   # SparseIterationSolver: patterns + symbolic analysis
        self.rho_inf = float(rho_inf)
        self.alpha_m, self.alpha_f, self.beta, self.gamma = chung_hulbert_parameters(rho_inf)
        if start not in ("perturbed", "consistent"):
            raise InputError(f"start must be 'perturbed' or 'consistent', got {start!r}")
        self.start = start
        self._lin = None          # current factorisation
        self._lin_key = None      # (h, m, active-set version) it was built for
        self._active_version = 0  # bumped at every restart (the active set may change)
        self._linear_constraints = None  # finite-difference detection, per active set
        if compiled not in ("auto", True, False):
            raise InputError(f"compiled must be 'auto', True or False, got {compiled!r}")
        self._crt = None          # compiled runtime (ancflex.integrate._compiled)
        self._pending_failure = None
        super().__init__(system, t0, t_bound, h, **options)
        self._setup_sparse_solve(system, sparse_solve)
        self.compiled_reason = ""
        if compiled is not False:
            from . import _compiled_hooks
            _compiled_hooks.setup(self, required=compiled is True)
        if (self.rho_inf == 1.0 and system.n_constraints() > 0
                and not getattr(system, "linear_constraints", False)):
            warnings.warn(
                "rho_inf = 1 does not damp the (-1)^n mode of the accelerations and "
                "multipliers of the index-3 DAE (Arnold & Bruels 2007 need rho_inf < 1); with "
                "nonlinear constraints it was seen to grow without bound (pendulum: lambda "
                "error from 5e-4 to 2 within 4 s).  Use rho_inf <= 0.99 for long runs.", AncflexWarning,
                stacklevel=2)

    def _setup_sparse_solve(self, system, option: str) -> None:
        """Resolve ``sparse_solve`` and keep the constant matrices of the preconditioner."""
        self._Kc = self._Dc = None
        self._pcg_auto = False
        if not (self.linear_solver == "sparse" and self.eliminate_fixed):
            return
        kc = getattr(system, "constant_stiffness", None)
        self._pcg_auto = option == "auto"
        if option == "auto":
            option = ("pcg" if (callable(kc) and self.newton == "full"
                                and self.ndof >= PCG_AUTO_MIN_NDOF) else "direct")
        if option == "pcg":
            if not callable(kc):
                raise InputError("sparse_solve='pcg' needs a system with constant_stiffness() "
                                 "(the preconditioner is its constant part); use 'direct'")
            self._Kc = sp.csr_matrix(kc())
            dm = getattr(system, "damping_matrix", None)
            D = dm() if callable(dm) else None
            self._Dc = sp.csr_matrix(D) if D is not None else None
        self.sparse_solve = option

    def method_metadata(self) -> dict:
        return dict(rho_inf=self.rho_inf, alpha_m=self.alpha_m, alpha_f=self.alpha_f,
                    beta=self.beta, gamma=self.gamma, start=self.start, newton=self.newton,
                    rtol=self.rtol, atol=self.atol, linear_solver=self.linear_solver,
                    sparse_solve=self.sparse_solve, ordering=self.ordering)

    # ------------------------------------------------------------------ start / restart
    def _start_state(self, t, q, v, perturbed: bool | None = None) -> State:
        a, lam = self.consistent_accelerations(t, q, v)
        acc = a
        tau = (self.alpha_m - self.alpha_f) * self.h_nominal
        perturbed = (self.start == "perturbed") if perturbed is None else perturbed
        if perturbed and tau != 0.0:
            acc, _ = self.consistent_accelerations(t + tau, q + tau * v + 0.5 * tau * tau * a,
                                                   v + tau * a)
        st = State(t=t, q=q.copy(), v=v.copy(), a=a, lam=lam, extra={"acc": acc})
        m = self.system.n_constraints()
        if m and self._crt is not None and self._crt.active:
            from . import _compiled_hooks  # the same values from the coordinate targets
            st.constraint_residual, st.velocity_constraint_residual = (
                _compiled_hooks.start_residuals(self, t, q, v))
        elif m:
            st.constraint_residual = float(np.max(np.abs(self.system.constraints(t, q))))
            cv = (np.asarray(self.system.constraint_jacobian(t, q) @ v).reshape(-1)
                  + np.asarray(self.system.constraint_time_derivative(t, q), dtype=float))
            st.velocity_constraint_residual = float(np.max(np.abs(cv)))
        return st

    def _may_grow(self, old: State, new: State, h: float) -> bool:
        """With ``regrow_check``: double the step only when the local error estimate of the doubled step
        (``(2h)^2 |beta - 1/6| |2 (a_{n+1} - a_n)|``, Zienkiewicz-Xie's estimate for
        Newmark-type schemes with the acceleration change doubling with the step) is within
        ``GROW_ATOL + GROW_RTOL |q|``."""
        if not self.regrow_check or old is None or old.a.shape != new.a.shape:
            return True
        e = 8.0 * h * h * abs(self.beta - 1.0 / 6.0) * np.abs(new.a - old.a)
        return bool(np.all(e <= GROW_ATOL + GROW_RTOL * np.abs(new.q)))

    def consistent_accelerations(self, t, q, v):
        """As :meth:`Integrator.consistent_accelerations`, in compiled code when the compiled
        path is active (:func:`ancflex.integrate._compiled_hooks.consistent_accelerations`)."""
        if self._crt is not None and self._crt.active:
            from . import _compiled_hooks
            return _compiled_hooks.consistent_accelerations(self, t, q, v)
        return super().consistent_accelerations(t, q, v)

    def _init_state(self, t0, q0, v0) -> State:
        return self._start_state(t0, q0, v0)

    def _restart(self, state: State) -> State:
        self._active_version += 1
        self._lin = None
        self._linear_constraints = None
        if self._crt is not None:
            from . import _compiled_hooks
            _compiled_hooks.restart(self)
        # after an event the motion is not smooth (a latch, a new drive segment): the
        # perturbed start would extrapolate across the jump; restart consistently
        new = self._start_state(state.t, state.q, state.v, perturbed=False)
        new.h, new.n_newton = state.h, state.n_newton
        return new

    # ------------------------------------------------------------------ one step
    def _attempt(self, st: State, h: float) -> State:
        if self._crt is not None:
            pf = self._pending_failure
            if pf is not None:
                self._pending_failure = None
                if pf[0] is st and pf[1] == h:   # this attempt already failed in a chunk
                    raise pf[2]
            if self._crt.active:
                from . import _compiled_hooks
                return _compiled_hooks.attempt(self, st, h)
        if self.newton == "modified":
            try:
                return self._newton(st, h, reuse=True)
            except NewtonFailure:
                if self._lin_fresh:
                    raise
                # the factorisation was stale: try once more with fresh tangents
                return self._newton(st, h, reuse=False)
        return self._newton(st, h, reuse=False)

    def _constraint_stiffness(self, t, q, lam, Cq):
        """``d(C_q^T lam)/dq`` or ``None`` (see ``constraint_hessian``)."""
        sysm = self.system
        mode = self.constraint_hessian
        if mode == "none":
            return None
        fn = getattr(sysm, "constraint_force_jacobian", None)
        if mode == "auto":
            if fn is not None:
                return fn(t, q, lam)
            if getattr(sysm, "linear_constraints", False) or self._linear_constraints:
                return None
        # finite differences over the coordinates the constraints depend on
        if sp.issparse(Cq):
            cols = np.flatnonzero(sp.csc_matrix(Cq).getnnz(axis=0))
        else:
            cols = np.flatnonzero(np.any(np.asarray(Cq) != 0.0, axis=0))
        base = np.asarray(Cq.T @ lam).reshape(-1)
        rows_i, cols_j, vals = [], [], []
        sq = np.sqrt(np.finfo(float).eps)
        for j in cols:
            dj = sq * max(1.0, abs(q[j]))
            qp = q.copy()
            qp[j] += dj
            col = (np.asarray(sysm.constraint_jacobian(t, qp).T @ lam).reshape(-1) - base) / dj
            nz = np.flatnonzero(col)
            rows_i.append(nz)
            cols_j.append(np.full(nz.size, j))
            vals.append(col[nz])
        n = self.ndof
        if not any(v.size for v in vals):
            if mode == "auto":
                # C_q did not change at all under perturbation: treat the active
                # constraints as linear until the next restart
                self._linear_constraints = True
            return None
        Kl = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows_i),
                                                    np.concatenate(cols_j))), shape=(n, n))
        return Kl

    def _build(self, t1, q, v, lam, Cq, s, gv):
        """Evaluate tangents and factor the scaled iteration matrix."""
        sysm = self.system
        K, D = sysm.force_jacobians(t1, q, v)
        self.n_jac += 1
        sparse = self.linear_solver == "sparse"
        Kl = self._constraint_stiffness(t1, q, lam, Cq) if Cq is not None else None
        if sparse and self.eliminate_fixed:
            # pattern-cached sum, fixed coordinates eliminated, Cholesky when symmetric
            terms = [(self.M, 1.0), (K, s)]
            if D is not None:
                terms.append((D, s * gv))
            if Kl is not None:
                terms.append((Kl, s))
            if self._sparse_solver is None:
                self._sparse_solver = SparseIterationSolver(
                    method=self.sparse_solve, pcg_rtol=self.pcg_rtol, pcg_maxiter=self.pcg_maxiter,
                    auto_switch=self._pcg_auto, pcg_wtol=self.pcg_wtol, ordering=self.ordering,
                    positions=(self._dof_positions() if self._dof_positions is not None
                               and self.ordering != "amd" else None))
            constant = None
            if self.sparse_solve == "pcg":   # the preconditioner: M + s K_c + s gv D_c
                constant = [(self.M, 1.0), (self._Kc, s)]
                if self._Dc is not None:
                    constant.append((self._Dc, s * gv))
            lin = self._sparse_solver.factor(terms, Cq, constant)
            diagA = np.abs(lin.diagonal())
        else:
            conv = sp.csr_matrix if sparse else to_dense
            A = conv(self.M) + s * conv(K)
            if D is not None:
                A = A + (s * gv) * conv(D)
            if Kl is not None:
                A = A + s * conv(Kl)
            diagA = np.abs(A.diagonal() if sparse else np.diag(A)).astype(float)
        dmax = float(diagA.max()) if diagA.size else 1.0
        diagA[diagA <= 1e-14 * dmax] = dmax if dmax > 0 else 1.0
        if Cq is not None:
            rown = (np.sqrt(np.asarray(sp.csr_matrix(Cq).multiply(Cq).sum(axis=1))).reshape(-1)
                    if sp.issparse(Cq) else np.linalg.norm(np.asarray(Cq), axis=1))
            rown[rown == 0.0] = 1.0
        else:
            rown = np.ones(0)
        if sparse and self.eliminate_fixed:
            self._lin = lin
        else:
            S = saddle_matrix(A, Cq, self.linear_solver) if Cq is not None else A
            self._lin = LinearSolver(S, self.linear_solver)
        self.n_factorizations += 1
        self._diagA, self._rown = diagA, rown
        self._lin_fresh = True

    def _newton(self, st: State, h: float, reuse: bool) -> State:
        sysm = self.system
        M = self.M
        am, af, beta, gamma = self.alpha_m, self.alpha_f, self.beta, self.gamma
        n = self.ndof
        t1 = st.t + h
        acc_n = st.extra["acc"]
        bh2 = beta * h * h
        q_t = st.q + h * st.v + h * h * (0.5 - beta) * acc_n
        v_t = st.v + h * (1.0 - gamma) * acc_n
        ca = (1.0 - am) / (1.0 - af)
        a_t = (am * acc_n - af * st.a) / (1.0 - af)
        # predictor: constant true acceleration
        acc = (st.a - am * acc_n) / (1.0 - am)
        q = q_t + bh2 * acc
        m = sysm.n_constraints()
        lam = st.lam.copy() if st.lam.size == m else np.zeros(m)
        s = bh2 / ca
        gv = gamma / (beta * h)
        key = (h, m, self._active_version)
        if not reuse or not self._same_key(key):
            self._lin = None
        self._lin_fresh = False
        inc = np.inf
        inc_prev = None
        for k in range(self.maxiter + 1):
            acc = (q - q_t) / bh2
            v = v_t + (gamma * h) * acc
            a = a_t + ca * acc
            f = np.asarray(sysm.force(t1, q, v), dtype=float).reshape(-1)
            self.n_force += 1
            r = np.asarray(M @ a).reshape(-1) - f
            if m:
                Cq = sysm.constraint_jacobian(t1, q)
                c = np.asarray(sysm.constraints(t1, q), dtype=float).reshape(-1)
                cache = getattr(self, "_cqt", None)
                if cache is None or cache[0] is not Cq:    # constant C_q: transpose once
                    cache = self._cqt = (Cq, Cq.T.tocsr() if sp.issparse(Cq) else np.asarray(Cq).T)
                r += np.asarray(cache[1] @ lam).reshape(-1)
            else:
                Cq, c = None, np.zeros(0)
            self._check_finite(t1, q, f, c, k)
            w = 1.0 / (self.atol + self.rtol * np.abs(q))
            w_min = 1.0 / (self.atol + self.rtol * float(np.max(np.abs(q))))
            if k > 0 and self._lin is not None:
                res = max(weighted_max_norm(s * r / self._diagA, w),
                          weighted_max_norm(c / self._rown, w_min))
                if res <= 1.0 and (inc <= 1.0 or res <= _nw.NEWTON_RESIDUAL_ONLY):
                    break
            else:
                res = np.inf
            if k == self.maxiter:
                raise NewtonFailure(
                    f"Newton did not converge in {self.maxiter} iterations at t={t1:.9g} "
                    f"(h={h:.3g}, scaled increment {inc:.3e}, scaled residual {res:.3e})",
                    t=t1, residual=float(np.max(np.abs(r))) if r.size else 0.0,
                    iterations=k, q=q)
            rate = inc / inc_prev if (inc_prev is not None and inc_prev > 0) else 0.0
            refresh = (self._lin is None or not reuse
                       or (not self._lin_fresh and (rate > _nw.NEWTON_REFRESH_RATE
                                                    or k >= _nw.NEWTON_REFRESH_ITER)))
            if refresh:
                self._build(t1, q, v, lam, Cq, s, gv)
                self._lin_key = key
            self.n_newton += 1
            if self.sparse_solve == "pcg" and self.linear_solver == "sparse":
                x = self._lin.solve(np.concatenate([-s * r, -c]), w)   # weighted PCG stop
            else:
                x = self._lin.solve(np.concatenate([-s * r, -c]))
            dq = x[:n]
            if not np.all(np.isfinite(x)):
                raise NewtonFailure(f"non-finite Newton increment at t={t1:.9g} (h={h:.3g})",
                                    t=t1, iterations=k, q=q)
            q = q + dq
            lam = lam + x[n:] / s
            inc_prev, inc = (inc if np.isfinite(inc) else None), weighted_max_norm(dq, w)
            if (inc_prev is not None and k >= 2 and inc > _nw.NEWTON_DIVERGENCE_RATE * inc_prev):
                raise NewtonFailure(
                    f"Newton diverging at t={t1:.9g} (h={h:.3g}, scaled increment "
                    f"{inc_prev:.3e} -> {inc:.3e})", t=t1,
                    residual=float(np.max(np.abs(r))) if r.size else 0.0, iterations=k + 1,
                    q=q)
        new = State(t=t1, q=q, v=v, a=a, lam=lam, extra={"acc": acc}, n_newton=k, h=h)
        if m:
            new.constraint_residual = float(np.max(np.abs(c)))
            cv = (np.asarray(Cq @ v).reshape(-1)
                  + np.asarray(sysm.constraint_time_derivative(t1, q), dtype=float))
            new.velocity_constraint_residual = float(np.max(np.abs(cv)))
        return new

    def advance(self, max_steps: int):
        """Take up to ``max_steps`` ordinary steps (nominal step, no stop time reached) in
        compiled code; state events are checked after the chunk and a crossing step is left
        to :meth:`step` (which locates the event).  Returns a
        :class:`~ancflex.integrate._compiled_hooks.Chunk` of the accepted steps, or ``None``
        when nothing was done (no compiled path, or the next step is not ordinary): then
        call :meth:`step`."""
        if self._crt is None or not self._crt.active:
            return None
        from . import _compiled_hooks
        return _compiled_hooks.advance(self, max_steps)

    @property
    def stats(self) -> dict:
        out = super().stats
        out["compiled"] = self._crt is not None and self._crt.active
        ss = self._sparse_solver
        if ss is not None and (ss.method == "pcg" or ss.switched_to_direct):
            out.update(n_pcg_solves=ss.n_pcg_solves, n_pcg_iterations=ss.n_pcg_iterations,
                       n_preconditioner_factorizations=ss.n_preconditioner_factorizations,
                       n_pcg_fallbacks=ss.n_pcg_fallbacks,
                       pcg_switched_to_direct=ss.switched_to_direct)
        return out

    def _same_key(self, key) -> bool:
        """The factorisation fits ``key``: same active set, same step up to 1e-9 relative
        (a step shortened by round-off to land on a stop time re-uses it)."""
        old = self._lin_key
        return (old is not None and old[1:] == key[1:]
                and abs(old[0] - key[0]) <= 1e-9 * key[0])

    @staticmethod
    def _check_finite(t1, q, f, c, k):
        for what, x in (("coordinates q", q), ("generalized force f(t, q, v)", f),
                        ("constraint residual C(q, t)", c)):
            bad = ~np.isfinite(x)
            if bad.any():
                idx = np.flatnonzero(bad)
                raise NewtonFailure(
                    f"non-finite {what} at t={t1:.9g}, Newton iteration {k}, "
                    f"entries {idx[:8].tolist()}{' ...' if idx.size > 8 else ''}",
                    t=t1, iterations=k, q=q)
