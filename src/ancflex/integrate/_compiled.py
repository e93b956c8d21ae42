"""The compiled path of the generalized-alpha integrator (numba, cached on disk).

The Python integrator (:mod:`ancflex.integrate.generalized_alpha`) pays a few tens of
microseconds of interpreter time per Newton iteration; for small and reduced systems that is
nearly all of the cost.  This module runs the *same algorithm* -- predictor, Bottasso-scaled
Newton iteration, convergence test, modified-Newton refresh rules, divergence checks, the
same tolerances -- in compiled code, on a **compiled description** of the system:

* constant matrices ``M`` and ``K_c`` in band storage (``Ab[i, bw + j - i] = A[i, j]``; a
  dense matrix is a band with ``bw = n - 1``), Rayleigh damping ``D = alpha M + beta K_c``;
* the internal force ``K_c (q - q_ref) - k_shift + Q_nl(q)`` with ``Q_nl`` from compiled
  element kernels (:mod:`ancflex.elements._cable_compiled`) or the reduced cubic tensors
  (:mod:`ancflex.reduction._tensors_compiled`);
* external force ``f_0 + sum_k amp_k(t) F_k`` (gravity, dead loads; amplitudes evaluated in
  Python at the step times);
* coordinate constraints ``q[c_j] = x_j(t)`` (pins, clamps, latches, drives; a drive's
  ``x(t)`` and ``x'(t)`` are evaluated in Python at the step times).  The iteration matrix
  ``[[A, E], [E^T, 0]]`` with selection rows ``E^T`` is solved by eliminating the
  constrained coordinates (``dq_c = -C``, ``A_ff dq_f = -s r_f - A_fc dq_c``, ``dmu = -s r_c
  - (A dq)_c``), with a banded LU of ``A_ff``: the same solution as the saddle-point LU.

:func:`describe` builds the description of a :class:`~ancflex.model.Model` (cable elements,
point masses, gravity, dead loads, Rayleigh damping) or of a
:class:`~ancflex.reduction.craig_bampton.ReducedModel` with precomputed tensors or of a
:class:`~ancflex.reduction.vector.VectorReducedModel` with a Gauss-point ECSW force
(:func:`describe_vector_reduced`, through its ``compiled_description()``), or takes the
system's own ``compiled_description()``; anything else (other element families, follower
loads, drag, contact, general or nonlinear constraints, subclasses) is reported as the reason
why the integrator keeps the Python path.  The constraint part is rebuilt at every restart
(latches change the active set), so one run may switch between the paths.

The integrator uses it in two ways: every step attempt (also the short trial steps of event
location and the steps after a step-size reduction) calls :func:`attempt`, and the driver
:func:`ancflex.integrate.simulate` advances in chunks of ordinary steps with
:func:`run_chunk` (``GeneralizedAlpha.advance``), checking state events and writing output
between chunks.  Both call the same compiled step, so the results do not depend on the
chunking.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numba import njit

from ..elements._cable_compiled import (
    cable_arrays,
    cable_energy,
    cable_force_tangent,
    empty_cable_arrays,
)
from ..reduction._tensors_compiled import (
    empty_tensor_arrays,
    point_arrays,
    tensor_arrays,
    tensor_energy,
    tensor_force_tangent,
)
from ._extra_compiled import empty_extra_arrays, extra_arrays, extra_force, extra_tangent

log = logging.getLogger(__name__)

#: The compiled path is used when the banded LU costs at most this many multiply-adds
#: (``n bw^2``); larger systems keep the Python path (sparse LU).
MAX_BAND_WORK = 2.0e8

# status codes of the compiled Newton iteration
OK, MAXITER, NONFINITE_INC, DIVERGING, NONFINITE_VAL, SINGULAR = 0, 1, 2, 3, 4, 5


# =============================================================================== description
@dataclass
class CompiledSystem:
    """Constant arrays of a system for the compiled path (see the module docstring).

    ``sysd`` is the tuple handed to the compiled code: ``(Mb, Kcb, qref, kshift, f0, Fvar,
    eref, Fpot, ray, Msb, Kcsb)`` (``ray = [alpha, beta, e_ref is q_ref, scalar band width,
    dim(, symmetric iteration matrix: factorised by LDL^T)]``; ``Msb``, ``Kcsb`` the scalar bands of ``M = m ⊗ I``, ``K_c = k ⊗ I``); ``cab`` / ``ten`` the kernel data; ``constraints`` a callable
    returning the active-set description (:class:`CompiledConstraints` or a reason string).
    """

    n: int
    bw: int
    sysd: tuple
    cab: tuple
    ten: tuple
    amplitudes: list            # callables amp_k(t) for the rows of Fvar
    constraints: object         # callable () -> CompiledConstraints | str
    has_energy: bool = True
    name: str = ""


@dataclass
class CompiledConstraints:
    """Active coordinate constraints ``q[cd] = x(t)``: ``targets(t) -> (x, x')``."""

    cd: np.ndarray
    targets: object             # callable t -> (x, xdot), each (m,)
    constant: bool              # targets do not depend on t


def _triplets(A):
    """``(rows, cols, values)`` of a sparse or dense matrix (duplicates possible)."""
    if sp.issparse(A):
        if A.format != "csr":
            A = sp.csr_array(A)
        rows = np.repeat(np.arange(A.shape[0]), np.diff(A.indptr))
        return rows, A.indices, A.data
    A = np.asarray(A, dtype=float)
    i, j = np.nonzero(A)
    return i, j, A[i, j]


def _band_of(A, n: int, bw: int) -> np.ndarray:
    Ab = np.zeros((n, 2 * bw + 1))
    i, j, x = _triplets(A)
    np.add.at(Ab, (i, bw + j - i), x)
    return Ab


def _bandwidth(*mats) -> int:
    bw = 0
    for A in mats:
        if A is None:
            continue
        i, j, _ = _triplets(A)
        if i.size:
            bw = max(bw, int(np.max(np.abs(i - j))))
    return bw


def _coordinate_constraints(model, dof_map=None, jac=None):
    """Constraint description of ``model``'s active set (or a reason string).

    ``dof_map`` maps full coordinates to the system's (reduced) ones; ``jac()`` the system's
    constraint Jacobian, checked to be selection rows."""
    from ..constraints.base import CoordinateConstraint
    act = model.active_constraints()
    parts, consts = [], []
    for c in act:
        if not isinstance(c, CoordinateConstraint):
            return f"constraint '{c.name}' ({type(c).__name__}) is not a coordinate constraint"
        for meth in ("residual", "jacobian", "time_derivative", "_target"):
            if getattr(type(c), meth) is not getattr(CoordinateConstraint, meth):
                return f"constraint '{c.name}' ({type(c).__name__}) overrides {meth}"
        d = c.dofs()
        if dof_map is not None:
            try:
                d = dof_map(d)
            except Exception as exc:  # interior coordinates of a reduced model
                return f"constraint '{c.name}': {exc}"
        parts.append(np.asarray(d, dtype=np.int64))
        consts.append(c)
    cd = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
    if np.unique(cd).size != cd.size:
        return "two active constraints hold the same coordinate"
    if jac is not None and cd.size:
        J = sp.csr_array(jac())
        ok = (J.shape[0] == cd.size and np.all(np.diff(J.indptr) == 1)
              and np.array_equal(J.indices, cd) and np.all(J.data == 1.0))
        if not ok:
            return "the constraint Jacobian is not made of selection rows"
    constant = all(c.motion is None for c in consts)

    def targets(t):
        xs, vs = [], []
        for c in consts:
            x, v, _ = c._target(t)
            xs.append(np.asarray(x, dtype=float).reshape(-1))
            vs.append(np.asarray(v, dtype=float).reshape(-1))
        if not xs:
            return np.zeros(0), np.zeros(0)
        return np.concatenate(xs), np.concatenate(vs)

    return CompiledConstraints(cd, targets, constant)


def _model_parts(model, groups: bool = True, extras: bool = False):
    """Checks shared by full and reduced models: cable groups (when ``groups``; a reduced
    model's tensors cover its groups), dead loads, no extra forces (with ``extras``: only
    those of :mod:`ancflex.integrate._extra_compiled`)."""
    from ..elements.cable import Cable
    from ..elements.rigid import RigidBody
    from ..loads import Load
    cables = []
    for gi, g in enumerate(model.groups if groups else ()):
        t = type(g.family)
        if t is Cable:
            cables.append(g)
        elif t is RigidBody:
            continue
        else:
            return f"element group {gi} ({t.__name__}) has no compiled kernel"
    for ld in model.loads:
        if type(ld) is not Load:
            return f"load '{ld.name}' ({type(ld).__name__}) is not a dead load"
    if model.extra_forces and not extras:
        return f"extra force {type(model.extra_forces[0]).__name__} has no compiled form"
    if model.extra_forces:
        from ._extra_compiled import extra_reason
        why = extra_reason(model)
        if why is not None:
            return why
    return cables


def _describe_model(model) -> CompiledSystem | str:
    from ..model import Model
    if type(model) is not Model:
        return f"{type(model).__name__} is not ancflex.model.Model"
    model.finalize()
    parts = _model_parts(model, extras=True)
    if isinstance(parts, str):
        return parts
    ext = extra_arrays(model)
    if isinstance(ext, str):
        return ext
    cab = cable_arrays(parts, model)
    if cab is None:
        return "cable groups with different quadratures"
    n = model.ndof
    M, Kc = model.mass(), model.constant_stiffness()
    bw = _bandwidth(M, Kc)
    if parts:
        dofs = cab[0]
        bw = max(bw, int(np.max(dofs.max(axis=1) - dofs.min(axis=1))))
    if n * bw * bw > MAX_BAND_WORK:
        return f"bandwidth {bw} too large for the banded LU ({n} coordinates)"
    f0 = np.array(model._gravity_force, dtype=float)
    Fvar = np.array([ld.F for ld in model.loads], dtype=float).reshape(len(model.loads), n)
    Fpot = f0 + Fvar.sum(axis=0)
    a, b = model.rayleigh
    ms, ks = model.m_scalar, model.k_scalar
    bws = _bandwidth(ms, ks)
    sysd = (_band_of(M, n, bw), _band_of(Kc, n, bw), np.array(model.q_ref, dtype=float),
            np.zeros(n), f0, np.ascontiguousarray(Fvar), np.array(model.q_ref, dtype=float),
            Fpot, np.array([float(a), float(b), 1.0, float(bws), float(model.dim)]),
            _band_of(ms, ms.shape[0], bws), _band_of(ks, ks.shape[0], bws), ext)
    return CompiledSystem(n=n, bw=bw, sysd=sysd, cab=cab, ten=empty_tensor_arrays(model.dim),
                          amplitudes=[ld.amplitude for ld in model.loads],
                          constraints=lambda: _coordinate_constraints(model),
                          name=f"model with {n} coordinates, {len(parts)} cable group(s)")


def _describe_reduced(red) -> CompiledSystem | str:
    from ..reduction.craig_bampton import ReducedModel
    from ..reduction.tensors import ReducedTensorForce
    if type(red) is not ReducedModel:
        return f"{type(red).__name__} is not ancflex.reduction.ReducedModel"
    if type(red.nonlinear) is not ReducedTensorForce:
        return ("the reduced model evaluates its nonlinear force in full coordinates "
                "(call precompute_tensors() for the compiled path)")
    model = red.model
    parts = _model_parts(model, groups=False, extras=True)
    if isinstance(parts, str):
        return parts
    ext = extra_arrays(model, T=red.T)     # drag, floor contact at T e, projected
    if isinstance(ext, str):
        return ext
    ten = tensor_arrays(red.nonlinear)
    if ten is None:
        return "reduced tensors with groups evaluated in full coordinates"
    n = red.ndof
    bw = n - 1
    if n * bw * bw > MAX_BAND_WORK:
        return f"{n} reduced coordinates: too many for the dense compiled path"
    M = red.mass()
    Kc = red.constant_stiffness()
    f0 = red.project_vector(model._gravity_force)
    Fvar = np.array([red.project_vector(ld.F) for ld in model.loads],
                    dtype=float).reshape(len(model.loads), n)
    Fpot = f0 + Fvar.sum(axis=0)
    a, b = model.rayleigh
    ms, ks = red.m_scalar_reduced, red.k_scalar_reduced
    bws = ms.shape[0] - 1
    # band LDL^T only for a symmetric iteration matrix: the floor's friction and the drag
    # (its direction depends on the slope) give non-symmetric Jacobians, kept on the band LU
    symmetric = 0.0 if ext[-1].any() else 1.0
    sysd = (_band_of(M, n, bw), _band_of(Kc, n, bw), np.zeros(n), np.array(red._fc0, dtype=float),
            f0, np.ascontiguousarray(Fvar), np.array(red.e_ref, dtype=float), Fpot,
            np.array([float(a), float(b), 0.0, float(bws), float(model.dim), symmetric]),
            _band_of(ms, ms.shape[0], bws), _band_of(ks, ks.shape[0], bws), ext)

    def cons():
        return _coordinate_constraints(model, red.reduced_dofs,
                                       lambda: red.constraint_jacobian(0.0, red.e_ref))

    return CompiledSystem(n=n, bw=bw, sysd=sysd, cab=empty_cable_arrays(model.dim), ten=ten,
                          amplitudes=[ld.amplitude for ld in model.loads], constraints=cons,
                          name=f"reduced model with {n} coordinates")


def describe_vector_reduced(red) -> CompiledSystem | str:
    """Description of a :class:`~ancflex.reduction.vector.VectorReducedModel` whose nonlinear
    force is a Gauss-point ECSW sample (:class:`~ancflex.reduction.ecsw.PointECSWForce`): the
    dense reduced ``M``, ``K_c`` (a full band; the "scalar" bands are the same matrices with
    ``dim = 1``), the projected gravity and dead loads, and the point kernel of
    :mod:`ancflex.reduction._tensors_compiled` (kind 2).  Other nonlinear forces (the full
    projection, element ECSW) keep the Python path."""
    from ..reduction.ecsw import PointECSWForce
    from ..reduction.vector import VectorReducedModel
    if type(red) is not VectorReducedModel:
        return f"{type(red).__name__} is not ancflex.reduction.vector.VectorReducedModel"
    if type(red.nonlinear) is not PointECSWForce:
        return (f"the vector reduced model's nonlinear force ({type(red.nonlinear).__name__}) "
                "has no compiled form (use red.hyper_reduce(snapshots, level='point'))")
    model = red.model
    parts = _model_parts(model, groups=False)
    if isinstance(parts, str):
        return parts
    n = red.ndof
    bw = n - 1
    if n * bw * bw > MAX_BAND_WORK:
        return f"{n} reduced coordinates: too many for the dense compiled path"
    Mb = _band_of(red.mass(), n, bw)
    Kcb = _band_of(red.constant_stiffness(), n, bw)
    f0 = red.project_vector(model._gravity_force)
    Fvar = np.array([red.project_vector(ld.F) for ld in model.loads],
                    dtype=float).reshape(len(model.loads), n)
    Fpot = f0 + Fvar.sum(axis=0)
    a, b = model.rayleigh
    # K_c e - f_c0 written as K_c (e - e_ref) - (f_c0 - K_c e_ref): the elastic energy then
    # comes from the same product (ray[2] = 1), no second matrix-vector product per force
    e_ref = np.array(red.e_ref, dtype=float)
    kshift = np.array(red._fc0, dtype=float) - red.constant_stiffness() @ e_ref
    sysd = (Mb, Kcb, e_ref, kshift, f0, np.ascontiguousarray(Fvar), e_ref.copy(), Fpot,
            np.array([float(a), float(b), 1.0, float(bw), 1.0, 1.0]), Mb, Kcb)

    def cons():
        return _coordinate_constraints(model, red.reduced_dofs,
                                       lambda: red.constraint_jacobian(0.0, red.e_ref))

    return CompiledSystem(n=n, bw=bw, sysd=sysd, cab=empty_cable_arrays(model.dim),
                          ten=point_arrays(red.nonlinear),
                          amplitudes=[ld.amplitude for ld in model.loads], constraints=cons,
                          name=f"vector reduced model with {n} coordinates, "
                               f"{red.nonlinear.n_sampled} ECSW points")


def describe(system) -> CompiledSystem | str:
    """The compiled description of ``system``, or the reason why there is none."""
    fn = getattr(system, "compiled_description", None)
    if fn is not None:
        return _with_extras(fn())
    from ..model import Model
    from ..reduction.craig_bampton import ReducedModel
    if isinstance(system, ReducedModel):
        return _with_extras(_describe_reduced(system))
    if isinstance(system, Model):
        return _describe_model(system)
    return f"{type(system).__name__} offers no compiled description"


def _with_extras(desc):
    """``sysd[11]``: the extra forces (:mod:`ancflex.integrate._extra_compiled`); none when a
    description does not give them."""
    if isinstance(desc, CompiledSystem) and len(desc.sysd) == 11:
        desc.sysd = desc.sysd + (empty_extra_arrays(),)
    return desc


# =============================================================================== band algebra
@njit(cache=True, fastmath={'reassoc', 'contract'}, no_cpython_wrapper=True)
def _band_matvec(Ab, bw, x, y, alpha):
    """``y += alpha * A x``."""
    n = x.size
    for i in range(n):
        s = 0.0
        j0 = max(0, i - bw)
        j1 = min(n, i + bw + 1)
        for j in range(j0, j1):
            s += Ab[i, bw + j - i] * x[j]
        y[i] += alpha * s


@njit(cache=True, fastmath={'reassoc', 'contract'}, no_cpython_wrapper=True)
def _band_dot(Ab, bw, x, z):
    """``z^T A x``."""
    n = x.size
    tot = 0.0
    for i in range(n):
        s = 0.0
        for j in range(max(0, i - bw), min(n, i + bw + 1)):
            s += Ab[i, bw + j - i] * x[j]
        tot += z[i] * s
    return tot


@njit(cache=True, no_cpython_wrapper=True, inline='always')
def _kron_matvec(sysd, which, x, y, alpha):
    """``y += alpha * (S ⊗ I_dim) x`` with ``S`` the scalar band ``sysd[9 + which]`` (0: the
    mass, 1: K_c); half the work of the full band, contiguous inner loop.  (Inlined: only
    the one band is handed to the compiled call, not the whole description tuple, whose
    reference counts cost more than the product itself at a few dozen coordinates.)"""
    ray = sysd[8]
    if which == 0:
        _kron_mv(sysd[9], int(ray[3]), int(ray[4]), x, y, alpha)
    else:
        _kron_mv(sysd[10], int(ray[3]), int(ray[4]), x, y, alpha)


@njit(cache=True, fastmath={'reassoc', 'contract'}, no_cpython_wrapper=True)
def _kron_mv(Sb, bws, d, x, y, alpha):
    """``y += alpha * (S ⊗ I_d) x``, ``S`` in scalar band storage ``Sb`` of width ``bws``."""
    ns = Sb.shape[0]
    if d == 1:                # a dense (vector) reduced matrix: contiguous, vectorised rows
        for s_ in range(ns):
            t0 = max(0, s_ - bws)
            row = Sb[s_, bws + t0 - s_:bws + min(ns, s_ + bws + 1) - s_]
            xs = x[t0:t0 + row.size]
            acc = 0.0
            for t in range(row.size):       # zero-based: no negative-index wraparound test
                acc += row[t] * xs[t]
            y[s_] += alpha * acc
        return
    if d == 2:                # planar cables: both components in one pass over the row
        for s_ in range(ns):
            t0 = max(0, s_ - bws)
            t1 = min(ns, s_ + bws + 1)
            a0 = 0.0
            a1 = 0.0
            for t in range(t0, t1):
                c = Sb[s_, bws + t - s_]
                a0 += c * x[2 * t]
                a1 += c * x[2 * t + 1]
            y[2 * s_] += alpha * a0
            y[2 * s_ + 1] += alpha * a1
        return
    if d == 3:
        for s_ in range(ns):
            t0 = max(0, s_ - bws)
            t1 = min(ns, s_ + bws + 1)
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            for t in range(t0, t1):
                c = Sb[s_, bws + t - s_]
                a0 += c * x[3 * t]
                a1 += c * x[3 * t + 1]
                a2 += c * x[3 * t + 2]
            y[3 * s_] += alpha * a0
            y[3 * s_ + 1] += alpha * a1
            y[3 * s_ + 2] += alpha * a2
        return
    for s_ in range(ns):
        t0 = max(0, s_ - bws)
        t1 = min(ns, s_ + bws + 1)
        for i in range(d):
            acc = 0.0
            for t in range(t0, t1):
                acc += Sb[s_, bws + t - s_] * x[t * d + i]
            y[s_ * d + i] += alpha * acc


@njit(cache=True, no_cpython_wrapper=True, inline='always')
def _kron_dot(sysd, which, x, z):
    """``z^T (S ⊗ I_dim) x`` (inlined, see :func:`_kron_matvec`)."""
    ray = sysd[8]
    if which == 0:
        return _kron_dt(sysd[9], int(ray[3]), int(ray[4]), x, z)
    return _kron_dt(sysd[10], int(ray[3]), int(ray[4]), x, z)


@njit(cache=True, fastmath={'reassoc', 'contract'}, no_cpython_wrapper=True)
def _kron_dt(Sb, bws, d, x, z):
    """``z^T (S ⊗ I_d) x``."""
    ns = Sb.shape[0]
    tot = 0.0
    if d == 1:
        for s_ in range(ns):
            t0 = max(0, s_ - bws)
            row = Sb[s_, bws + t0 - s_:bws + min(ns, s_ + bws + 1) - s_]
            xs = x[t0:t0 + row.size]
            acc = 0.0
            for t in range(row.size):
                acc += row[t] * xs[t]
            tot += z[s_] * acc
        return tot
    if d == 2:
        for s_ in range(ns):
            t0 = max(0, s_ - bws)
            t1 = min(ns, s_ + bws + 1)
            a0 = 0.0
            a1 = 0.0
            for t in range(t0, t1):
                c = Sb[s_, bws + t - s_]
                a0 += c * x[2 * t]
                a1 += c * x[2 * t + 1]
            tot += z[2 * s_] * a0
            tot += z[2 * s_ + 1] * a1
        return tot
    if d == 3:
        for s_ in range(ns):
            t0 = max(0, s_ - bws)
            t1 = min(ns, s_ + bws + 1)
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            for t in range(t0, t1):
                c = Sb[s_, bws + t - s_]
                a0 += c * x[3 * t]
                a1 += c * x[3 * t + 1]
                a2 += c * x[3 * t + 2]
            tot += z[3 * s_] * a0
            tot += z[3 * s_ + 1] * a1
            tot += z[3 * s_ + 2] * a2
        return tot
    for s_ in range(ns):
        t0 = max(0, s_ - bws)
        t1 = min(ns, s_ + bws + 1)
        for i in range(d):
            acc = 0.0
            for t in range(t0, t1):
                acc += Sb[s_, bws + t - s_] * x[t * d + i]
            tot += z[s_ * d + i] * acc
    return tot


@njit(cache=True, no_cpython_wrapper=True)
def _band_lu(L, bw):
    """In-place LU without pivoting of a band matrix; returns ``min|pivot| / max|pivot|``."""
    n = L.shape[0]
    pmin = np.inf
    pmax = 0.0
    for k in range(n):
        piv = L[k, bw]
        ap = abs(piv)
        pmin = min(pmin, ap)
        pmax = max(pmax, ap)
        if piv == 0.0:
            return 0.0
        i1 = min(n, k + bw + 1)
        for i in range(k + 1, i1):
            lik = L[i, bw + k - i]
            if lik == 0.0:
                continue
            lik /= piv
            L[i, bw + k - i] = lik
            for j in range(k + 1, i1):
                L[i, bw + j - i] -= lik * L[k, bw + j - k]
    if n == 0:
        return 1.0
    return pmin / pmax if pmax > 0.0 else 0.0


@njit(cache=True, no_cpython_wrapper=True)
def _band_ldlt(L, bw):
    """:func:`_band_lu` of a symmetric band matrix: the same factors (``U = D L^T``, stored
    as by :func:`_band_lu`, so :func:`_band_solve` applies) from the upper triangle only,
    half the work; returns ``min|pivot| / max|pivot|``.  Used when the description marks
    the iteration matrix symmetric (``ray[5]``: reduced models, symmetrised tangents)."""
    n = L.shape[0]
    w = L.shape[1]
    Lf = L.reshape(n * w)
    pmin = np.inf
    pmax = 0.0
    for k in range(n):
        piv = L[k, bw]
        ap = abs(piv)
        pmin = min(pmin, ap)
        pmax = max(pmax, ap)
        if piv == 0.0:
            return 0.0
        i1 = min(n, k + bw + 1)
        # flat unsigned offsets: no negative-index wraparound tests in the inner loop
        kb = np.uint64(k * w + bw)                 # U[k, k] in Lf
        for i in range(k + 1, i1):
            lik = Lf[kb + np.uint64(i - k)] / piv  # L[i, k] = U[k, i] / U[k, k]
            L[i, bw + k - i] = lik
            if lik == 0.0:
                continue
            ib = np.uint64(i * w + bw)             # U[i, i]: the upper part of row i
            kk = kb + np.uint64(i - k)
            for t in range(np.uint64(i1 - i)):
                Lf[ib + t] -= lik * Lf[kk + t]
    if n == 0:
        return 1.0
    return pmin / pmax if pmax > 0.0 else 0.0


@njit(cache=True, fastmath={'reassoc', 'contract'}, no_cpython_wrapper=True)
def _band_solve_fm(L, bw, b):
    """:func:`_band_solve` with reassociated (vectorised) row sums: used for the dense
    matrices of reduced models only (vector models: ``dim = 1`` in the description;
    symmetric reduced models: ``ray[5]``), so the round-off of every other system stays as
    it was."""
    n = b.size
    for i in range(n):
        k0 = max(0, i - bw)
        row = L[i, bw + k0 - i:bw]
        bk = b[k0:i]
        s = 0.0
        for k in range(row.size):           # zero-based: no negative-index wraparound test
            s += row[k] * bk[k]
        b[i] -= s
    for i in range(n - 1, -1, -1):
        j1 = min(n, i + bw + 1)
        row = L[i, bw + 1:bw + j1 - i]
        bj = b[i + 1:j1]
        s = 0.0
        for j in range(row.size):
            s += row[j] * bj[j]
        b[i] = (b[i] - s) / L[i, bw]


@njit(cache=True, no_cpython_wrapper=True)
def _band_solve(L, bw, b):
    n = b.size
    for i in range(n):
        s = b[i]
        for k in range(max(0, i - bw), i):
            s -= L[i, bw + k - i] * b[k]
        b[i] = s
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, min(n, i + bw + 1)):
            s -= L[i, bw + j - i] * b[j]
        b[i] = s / L[i, bw]


# =============================================================================== the system
# inlined at the numba level: every call level that passes the description tuples costs
# reference counts of all their arrays (about 0.4 us per call, measured)
@njit(cache=True, no_cpython_wrapper=True, inline='always')
def _internal(q, sysd, cab, ten, bw, F, Ab, scale, want_k, dq):
    """``F = K_c (q - q_ref) - k_shift + Q_nl(q)``; with ``want_k`` add ``scale * (K_c + K_t)``
    to ``Ab``.  Returns the elastic energy ``1/2 d^T K_c d + U_nl(q)``, ``d = q - e_ref``."""
    # indexed access, no full unpacking: every unpacked array costs a reference count pair
    Kcb, qref, kshift, eref, ray = sysd[1], sysd[2], sysd[3], sysd[6], sysd[8]
    n = q.size
    for i in range(n):
        dq[i] = q[i] - qref[i]
    F[:] = 0.0
    _kron_matvec(sysd, 1, dq, F, 1.0)
    if ray[2] != 0.0:              # e_ref = q_ref: reuse K_c d (before k_shift)
        Uc = 0.0
        for i in range(n):
            Uc += dq[i] * F[i]
        Uc *= 0.5
    else:
        for i in range(n):
            dq[i] = q[i] - eref[i]
        Uc = 0.5 * _kron_dot(sysd, 1, dq, dq)
    for i in range(n):
        F[i] -= kshift[i]
    if want_k:
        for i in range(n):
            for k in range(2 * bw + 1):
                Ab[i, k] += scale * Kcb[i, k]
    U = 0.0
    if cab[0].shape[0]:
        U += cable_force_tangent(q, cab, F, Ab, bw, scale, want_k)
    if ten[0].size:
        U += tensor_force_tangent(q, ten, F, Ab, bw, scale, want_k)
    return Uc + U


@njit(cache=True, no_cpython_wrapper=True, inline='always')
def _force(t, q, v, amp, sysd, cab, ten, bw, f, work, dummy, scratch):
    """Total generalized force ``f = f_0 + sum amp_k F_k - f_int(q) - D v``; returns the
    elastic energy at ``q``."""
    f0, Fvar, ray = sysd[4], sysd[5], sysd[8]
    n = q.size
    U = _internal(q, sysd, cab, ten, bw, work, dummy, 0.0, False, scratch)
    for i in range(n):
        f[i] = f0[i] - work[i]
    for k in range(Fvar.shape[0]):
        a = amp[k]
        for i in range(n):
            f[i] += a * Fvar[k, i]
    if ray[0] != 0.0:
        _kron_matvec(sysd, 0, v, f, -ray[0])
    if ray[1] != 0.0:
        _kron_matvec(sysd, 1, v, f, -ray[1])
    extra_force(q, v, sysd[11], f)          # drag, floor contact (_extra_compiled)
    return U


@njit(cache=True)
def energy(q, v, sysd, cab, ten, bw):
    """Kinetic + elastic + potential energy of dead loads (as ``Model.energy``)."""
    Mb, Kcb, qref, kshift, f0, Fvar, eref, Fpot, ray = sysd[:9]
    d = q - eref
    U = 0.5 * _band_dot(Mb, bw, v, v) + 0.5 * _band_dot(Kcb, bw, d, d)
    U += cable_energy(q, cab) + tensor_energy(q, ten)
    # (run_chunk takes the elastic part from the last force evaluation instead)
    for i in range(q.size):
        U -= Fpot[i] * d[i]
    return U


@njit(cache=True, no_cpython_wrapper=True)
def _build(t1, q, v, s, gv, sysd, cab, ten, bw, cd, free, A, LU, diagA, work, scratch):
    """Iteration matrix ``A = M + s (K_c + K_t) + s gv D`` (band), its LU on the free
    coordinates, and the scaling diagonal; returns the pivot ratio."""
    Mb, Kcb, ray = sysd[0], sysd[1], sysd[8]
    n = q.size
    w = 2 * bw + 1
    cm = 1.0 + s * gv * ray[0]
    ck = s * gv * ray[1]
    for i in range(n):
        for k in range(w):
            A[i, k] = cm * Mb[i, k] + ck * Kcb[i, k]
    _internal(q, sysd, cab, ten, bw, work, A, s, True, scratch)
    extra_tangent(q, v, sysd[11], A, bw, s, s * gv)     # drag, floor contact
    dmax = 0.0
    for i in range(n):
        diagA[i] = abs(A[i, bw])
        dmax = max(dmax, diagA[i])
    for i in range(n):
        if diagA[i] <= 1e-14 * dmax:
            diagA[i] = dmax if dmax > 0.0 else 1.0
    nf = free.size
    for ii in range(nf):
        i = free[ii]
        for k in range(w):
            LU[ii, k] = 0.0
        for jj in range(max(0, ii - bw), min(nf, ii + bw + 1)):
            j = free[jj]
            if abs(j - i) <= bw:
                LU[ii, bw + jj - ii] = A[i, bw + j - i]
    if ray.size > 5 and ray[5] != 0.0:
        return _band_ldlt(LU, bw)
    return _band_lu(LU, bw)


@njit(cache=True, no_cpython_wrapper=True)
def _newton(t0, q0, v0, a0, acc0, lam0, h, reuse, x1, xd1, amp1, sysd, cab, ten, bw, cd,
            free, prm, A, LU, diagA, fac, cnt, ws, wm, out_q, out_v, out_a, out_acc, out_lam,
            info):
    """One Newton iteration of ``GeneralizedAlpha._newton`` (same algorithm and tests).

    ``fac = [valid, h_key, fresh]``, ``cnt = [n_force, n_jac, n_factorizations, n_newton]``,
    ``info = [t1, inc, res, max|r|, k, max|C|, max|C_q v + C_t|, pivot ratio, previous inc,
    elastic energy of the accepted state]``.
    """
    am, af, beta, gamma = prm[0], prm[1], prm[2], prm[3]
    rtol, atol = prm[4], prm[5]
    maxiter = int(prm[6])
    res_only, ref_rate, ref_iter, div_rate = prm[7], prm[8], int(prm[9]), prm[10]
    n = q0.size
    m = cd.size
    t1 = t0 + h
    info[0] = t1
    bh2 = beta * h * h
    ca = (1.0 - am) / (1.0 - af)
    q_t, v_t, a_t, acc, q = ws[0], ws[1], ws[2], ws[3], ws[4]
    f, work, r, dq, Adq, w, v, a = ws[5], ws[6], ws[7], ws[8], ws[9], ws[10], ws[11], ws[12]
    xf = ws[13, :free.size]
    lam, c, dmu = wm[0], wm[1], wm[2]
    for i in range(n):
        q_t[i] = q0[i] + h * v0[i] + h * h * (0.5 - beta) * acc0[i]
        v_t[i] = v0[i] + h * (1.0 - gamma) * acc0[i]
        a_t[i] = (am * acc0[i] - af * a0[i]) / (1.0 - af)
        acc[i] = (a0[i] - am * acc0[i]) / (1.0 - am)
        q[i] = q_t[i] + bh2 * acc[i]
    for j in range(m):
        lam[j] = lam0[j]
    s = bh2 / ca
    gv = gamma / (beta * h)
    if (not reuse) or fac[0] == 0.0 or abs(fac[1] - h) > 1e-9 * h:
        fac[0] = 0.0
    fac[2] = 0.0
    inc = np.inf
    inc_prev = -1.0           # -1: None
    status = OK
    k = 0
    res = np.inf
    while True:
        for i in range(n):
            acc[i] = (q[i] - q_t[i]) / bh2
            v[i] = v_t[i] + (gamma * h) * acc[i]
            a[i] = a_t[i] + ca * acc[i]
        Uel = _force(t1, q, v, amp1, sysd, cab, ten, bw, f, work, A, ws[14])
        info[9] = Uel
        cnt[0] += 1
        for i in range(n):
            r[i] = -f[i]
        _kron_matvec(sysd, 0, a, r, 1.0)
        for j in range(m):
            r[cd[j]] += lam[j]
            c[j] = q[cd[j]] - x1[j]
        rmax = 0.0
        for i in range(n):
            rmax = max(rmax, abs(r[i]))
        info[3] = rmax
        info[4] = k
        finite = True
        for i in range(n):
            if not (math.isfinite(q[i]) and math.isfinite(f[i])):
                finite = False
        for j in range(m):
            if not math.isfinite(c[j]):
                finite = False
        if not finite:
            status = NONFINITE_VAL
            out_v[:] = f
            break
        qmax = 0.0
        for i in range(n):
            w[i] = 1.0 / (atol + rtol * abs(q[i]))
            qmax = max(qmax, abs(q[i]))
        w_min = 1.0 / (atol + rtol * qmax)
        if k > 0 and fac[0] != 0.0:
            r1 = 0.0
            for i in range(n):
                r1 = max(r1, abs(s * r[i] / diagA[i]) * w[i])
            r2 = 0.0
            for j in range(m):
                r2 = max(r2, abs(c[j]) * w_min)     # |C_q,j| = 1 for selection rows
            res = max(r1, r2)
            if res <= 1.0 and (inc <= 1.0 or res <= res_only):
                break
        else:
            res = np.inf
        if k == maxiter:
            status = MAXITER
            break
        rate = inc / inc_prev if inc_prev > 0.0 else 0.0
        refresh = (fac[0] == 0.0 or not reuse
                   or (fac[2] == 0.0 and (rate > ref_rate or k >= ref_iter)))
        if refresh:
            ratio = _build(t1, q, v, s, gv, sysd, cab, ten, bw, cd, free, A, LU, diagA, work,
                           ws[14])
            cnt[1] += 1
            cnt[2] += 1
            info[7] = ratio
            if ratio == 0.0 or ratio <= 1e-14:
                status = SINGULAR
                fac[0] = 0.0
                break
            fac[0] = 1.0
            fac[1] = h
            fac[2] = 1.0
        cnt[3] += 1
        # eliminated saddle-point solve
        for i in range(n):
            dq[i] = 0.0
            Adq[i] = 0.0
        for j in range(m):            # A_fc dq_c: only the held columns
            cj = cd[j]
            dq[cj] = -c[j]
            for i in range(max(0, cj - bw), min(n, cj + bw + 1)):
                Adq[i] += A[i, bw + cj - i] * dq[cj]
        for ii in range(free.size):
            i = free[ii]
            xf[ii] = -s * r[i] - Adq[i]
        if sysd[8][4] == 1.0 or (sysd[8].size > 5 and sysd[8][5] != 0.0):  # reduced models
            _band_solve_fm(LU, bw, xf)
        else:
            _band_solve(LU, bw, xf)
        for ii in range(free.size):
            dq[free[ii]] = xf[ii]
        for j in range(m):            # (A dq)_c: only the held rows
            i = cd[j]
            acc_i = 0.0
            for jj in range(max(0, i - bw), min(n, i + bw + 1)):
                acc_i += A[i, bw + jj - i] * dq[jj]
            dmu[j] = -s * r[i] - acc_i
        fin = True
        for i in range(n):
            if not math.isfinite(dq[i]):
                fin = False
        for j in range(m):
            if not math.isfinite(dmu[j]):
                fin = False
        if not fin:
            status = NONFINITE_INC
            break
        incn = 0.0
        for i in range(n):
            q[i] += dq[i]
            incn = max(incn, abs(dq[i]) * w[i])
        for j in range(m):
            lam[j] += dmu[j] / s
        inc_prev = inc if math.isfinite(inc) else -1.0
        inc = incn
        if inc_prev >= 0.0 and k >= 2 and inc > div_rate * inc_prev:
            status = DIVERGING
            k += 1
            break
        k += 1
    info[1] = inc
    info[2] = res
    info[4] = k
    if inc_prev >= 0.0:
        info[8] = inc_prev
    if status != OK:
        out_q[:] = q
        return status
    cm = 0.0
    cv = 0.0
    for j in range(m):
        cm = max(cm, abs(c[j]))
        cv = max(cv, abs(v[cd[j]] - xd1[j]))
    info[5] = cm
    info[6] = cv
    out_q[:] = q
    out_v[:] = v
    out_a[:] = a
    out_acc[:] = acc
    out_lam[:] = lam
    return OK


@njit(cache=True)
def attempt(t0, q0, v0, a0, acc0, lam0, h, modified, x1, xd1, amp1, sysd, cab, ten, bw, cd,
            free, prm, A, LU, diagA, fac, cnt, ws, wm, out_q, out_v, out_a, out_acc, out_lam,
            info):
    """``GeneralizedAlpha._attempt``: modified Newton retries once with fresh tangents when a
    stale factorisation failed."""
    if modified:
        st = _newton(t0, q0, v0, a0, acc0, lam0, h, True, x1, xd1, amp1, sysd, cab, ten, bw,
                     cd, free, prm, A, LU, diagA, fac, cnt, ws, wm, out_q, out_v, out_a,
                     out_acc, out_lam, info)
        if st == OK or st == SINGULAR or fac[2] != 0.0:
            return st
    return _newton(t0, q0, v0, a0, acc0, lam0, h, False, x1, xd1, amp1, sysd, cab, ten, bw,
                   cd, free, prm, A, LU, diagA, fac, cnt, ws, wm, out_q, out_v, out_a, out_acc,
                   out_lam, info)


@njit(cache=True)
def run_chunk(t0, q0, v0, a0, acc0, lam0, h, modified, ts, X, XD, AMP, sysd, cab, ten, bw,
              cd, free, prm, A, LU, diagA, fac, cnt, ws, wm, want_energy, Q, V, AA, ACC, LAM,
              RES, NIT, E, info):
    """Take ``len(ts)`` steps of length ``h`` (``ts[k]`` the end time of step k, computed as
    in the Python driver); stop at the first failed attempt.  Returns ``(steps done, status
    of the failed attempt or OK)``; the rows of ``Q, V, AA, ACC, LAM`` hold the states,
    ``RES`` the constraint residuals, ``NIT`` the Newton iterations, ``E`` the energies."""
    K = ts.size
    for k in range(K):
        # the attempt of step k (attempt() inlined here: one call level less per step)
        if k == 0:
            tk, qk, vk, ak, acck, lamk = t0, q0, v0, a0, acc0, lam0
        else:
            tk, qk, vk, ak, acck, lamk = ts[k - 1], Q[k - 1], V[k - 1], AA[k - 1], ACC[k - 1], \
                LAM[k - 1]
        st = _newton(tk, qk, vk, ak, acck, lamk, h, modified, X[k], XD[k], AMP[k], sysd, cab,
                     ten, bw, cd, free, prm, A, LU, diagA, fac, cnt, ws, wm, Q[k], V[k], AA[k],
                     ACC[k], LAM[k], info)
        if modified and not (st == OK or st == SINGULAR or fac[2] != 0.0):
            st = _newton(tk, qk, vk, ak, acck, lamk, h, False, X[k], XD[k], AMP[k], sysd,
                         cab, ten, bw, cd, free, prm, A, LU, diagA, fac, cnt, ws, wm, Q[k],
                         V[k], AA[k], ACC[k], LAM[k], info)
        if st != OK:
            return k, st
        RES[k, 0] = info[5]
        RES[k, 1] = info[6]
        NIT[k] = int(info[4])
        if want_energy:             # elastic part from the last force evaluation
            Fpot, eref = sysd[7], sysd[6]
            Ek = 0.5 * _kron_dot(sysd, 0, V[k], V[k]) + info[9]
            for i in range(eref.size):
                Ek -= Fpot[i] * (Q[k, i] - eref[i])
            E[k] = Ek
    return K, OK


@njit(cache=True)
def consistent(t, q, v, amp, sysd, cab, ten, bw, cd, free, ac, LU, ws, out_a, out_lam):
    """Consistent accelerations and multipliers at ``(t, q, v)`` for coordinate constraints
    (``Integrator.consistent_accelerations``): ``a_c = ac`` (``= -zeta``), ``M_ff a_f = f_f -
    M_fc a_c``, ``lam = f_c - (M a)_c``; ``LU`` a work array (nf, 2 bw + 1).  Returns the
    pivot ratio of ``M_ff`` (0: singular).  (Added by the robot's compiled path.)"""
    n = q.size
    m = cd.size
    f, work, r = ws[5], ws[6], ws[7]
    _force(t, q, v, amp, sysd, cab, ten, bw, f, work, LU, ws[14])
    for i in range(n):
        out_a[i] = 0.0
        r[i] = 0.0
    for j in range(m):
        out_a[cd[j]] = ac[j]
    _kron_matvec(sysd, 0, out_a, r, 1.0)
    Mb = sysd[0]
    nf = free.size
    w = 2 * bw + 1
    xf = ws[13, :nf]
    for ii in range(nf):
        i = free[ii]
        xf[ii] = f[i] - r[i]
        for k in range(w):
            LU[ii, k] = 0.0
        for jj in range(max(0, ii - bw), min(nf, ii + bw + 1)):
            j = free[jj]
            if abs(j - i) <= bw:
                LU[ii, bw + jj - ii] = Mb[i, bw + j - i]
    ratio = _band_lu(LU, bw)
    if ratio == 0.0 or ratio <= 1e-14:
        return ratio
    if sysd[8][4] == 1.0:
        _band_solve_fm(LU, bw, xf)
    else:
        _band_solve(LU, bw, xf)
    for ii in range(nf):
        out_a[free[ii]] = xf[ii]
    for i in range(n):
        r[i] = 0.0
    _kron_matvec(sysd, 0, out_a, r, 1.0)
    for j in range(m):
        out_lam[j] = f[cd[j]] - r[cd[j]]
    return ratio


# =============================================================================== runtime state
class CompiledRuntime:
    """Per-integrator state of the compiled path: the description, the active-set part,
    the work arrays and the factorisation (shared by the single-step and chunk calls)."""

    def __init__(self, desc: CompiledSystem, integ):
        self.desc = desc
        n, bw = desc.n, desc.bw
        from . import newton as _nw
        self.prm = np.array([integ.alpha_m, integ.alpha_f, integ.beta, integ.gamma,
                             integ.rtol, integ.atol, float(integ.maxiter),
                             _nw.NEWTON_RESIDUAL_ONLY, _nw.NEWTON_REFRESH_RATE,
                             float(_nw.NEWTON_REFRESH_ITER), _nw.NEWTON_DIVERGENCE_RATE])
        self.modified = integ.newton == "modified"
        self.A = np.zeros((n, 2 * bw + 1))
        self.diagA = np.ones(n)
        self.fac = np.zeros(3)
        self.cnt = np.zeros(4, dtype=np.int64)
        self.info = np.zeros(10)
        self.ws = np.zeros((15, n))
        self.cons: CompiledConstraints | None = None
        self.reason = ""
        self.refresh_constraints()

    def refresh_constraints(self) -> bool:
        """Rebuild the active-set part (after a restart); ``False``: Python path for it."""
        c = self.desc.constraints()
        self.fac[0] = 0.0
        if isinstance(c, str):
            self.cons = None
            self.reason = c
            return False
        self.cons = c
        n = self.desc.n
        mask = np.ones(n, dtype=bool)
        mask[c.cd] = False
        self.free = np.flatnonzero(mask).astype(np.int64)
        self.LU = np.zeros((self.free.size, 2 * self.desc.bw + 1))
        self.wm = np.zeros((3, c.cd.size))
        self.reason = ""
        return True

    @property
    def active(self) -> bool:
        return self.cons is not None

    def amplitudes(self, t: float) -> np.ndarray:
        return np.array([float(a(t)) for a in self.desc.amplitudes])

    def targets(self, t: float):
        x, xd = self.cons.targets(t)
        return np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(xd, dtype=float)

    def take_counters(self, integ) -> None:
        c = self.cnt
        integ.n_force += int(c[0])
        integ.n_jac += int(c[1])
        integ.n_factorizations += int(c[2])
        integ.n_newton += int(c[3])
        c[:] = 0


# =============================================================================== stale caches
def _flush_stale_caches() -> None:
    """numba's on-disk cache of a function is keyed by its own source file only: the cached
    integrator would keep an old copy of a kernel from another file after that file changed.
    Store a stamp of the kernel files next to the cache and flush this module's caches when
    it differs."""
    import hashlib
    import os

    from ..elements import _cable_compiled
    from ..reduction import _tensors_compiled
    from . import _extra_compiled
    try:
        files = [__file__, _cable_compiled.__file__, _tensors_compiled.__file__,
                 _extra_compiled.__file__]
        key = hashlib.sha1(repr([(f, os.stat(f).st_mtime_ns, os.stat(f).st_size)
                                 for f in files]).encode()).hexdigest()
        path = os.path.join(run_chunk._cache._cache_path, "ancflex-kernels.stamp")
        try:
            with open(path) as fh:
                if fh.read() == key:
                    return
        except OSError:
            pass
        for obj in list(globals().values()):
            cache = getattr(obj, "_cache", None)
            if cache is not None and hasattr(obj, "py_func"):
                cache.flush()
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "w") as fh:
            fh.write(key)
    except Exception as exc:     # an unusual cache setup: keep numba's own behaviour
        log.debug("compiled path: could not check the kernel cache stamp (%s)", exc)


_flush_stale_caches()
