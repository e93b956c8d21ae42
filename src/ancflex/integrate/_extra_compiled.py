"""Compiled forms of the robot's non-conservative extra forces (numba, cached on disk).

The compiled generalized-alpha path (:mod:`ancflex.integrate._compiled`) evaluates the
``extra_forces`` of a :class:`~ancflex.model.Model` here when every one of them has a compiled
form:

* :class:`~ancflex.drag.QuadraticDrag` on cable elements (planar or spatial): the same
  Gauss points, shape functions and law ``f = -c |v_n| v_n`` (``c = rho_air C_d b / 2``),
  the same exact velocity Jacobian and no position Jacobian (as the Python class);
* :class:`~ancflex.floor_contact.FloorContact`: the Hunt-Crossley penalty with regularised
  Coulomb friction at the nodes, its exact Jacobians in ``q`` and ``v``.

The description is a tuple ``ext`` (:func:`extra_arrays`; :func:`empty_extra_arrays` when
there are none).  For a reduced model ``q = T e`` (``ext[8]`` the dense basis ``T``) the
forces are evaluated at the expanded state and projected, ``T^T f(T e, T de)``, and their
Jacobians ``T^T J T`` -- what :class:`~ancflex.reduction.ReducedModel` does in Python.

:func:`extra_force` adds the force to ``f``; :func:`extra_tangent` adds ``-(s J_q + s_v
J_v)`` to a band matrix (the iteration matrix ``M + s K + s (gamma / beta h) D`` with ``K =
-df/dq``, ``D = -df/dv``).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

_FLAGS = 13        # index of the flag array in ``ext``: [has drag, has floor, reduced]


def empty_extra_arrays() -> tuple:
    """The description of "no extra forces"."""
    z1 = np.zeros(0)
    return (np.zeros((0, 1, 1)), np.zeros((0, 1)), np.zeros((0, 1, 1)),
            np.zeros((0, 1, 1), dtype=np.int64), np.zeros(1), np.zeros(0, dtype=np.int64),
            np.zeros((0, 0), dtype=np.int64), np.zeros(6), np.zeros((0, 0)), z1, z1.copy(),
            z1.copy(), np.zeros((0, 0)), np.zeros(3))


def extra_reason(model) -> str | None:
    """Why the extra forces of ``model`` have no compiled form (``None``: they have one)."""
    from ..drag import QuadraticDrag
    from ..floor_contact import FloorContact
    nd = nf = 0
    for ef in model.extra_forces:
        t = type(ef)
        if t is QuadraticDrag:
            nd += 1
            for N, W, tang, gd, plate in ef.parts:
                if plate or len(tang) != 1 or not np.any(tang[0]):
                    return "drag on plates or 3D beams has no compiled form"
        elif t is FloorContact:
            nf += 1
        else:
            return f"extra force {t.__name__} has no compiled form"
    if nd > 1:
        return "more than one QuadraticDrag (merge them into one) has no compiled form"
    if nf > 1:
        return "more than one FloorContact has no compiled form"
    return None


def extra_arrays(model, T=None) -> tuple | str:
    """The compiled description of ``model.extra_forces`` (or the reason why there is none);
    ``T`` (full x reduced, dense or sparse) for a reduced model's basis."""
    from ..drag import QuadraticDrag
    from ..floor_contact import FloorContact
    why = extra_reason(model)
    if why is not None:
        return why
    ext = list(empty_extra_arrays())
    flags = np.zeros(3)
    for ef in model.extra_forces:
        if type(ef) is QuadraticDrag:
            parts = ef.parts
            if not parts:
                continue
            shapes = {(p[0].shape[1:], p[3].shape[1:]) for p in parts}
            if len(shapes) != 1:
                return "drag parts with different quadratures have no compiled form"
            ext[0] = np.ascontiguousarray(np.concatenate([p[0] for p in parts]), dtype=float)
            ext[1] = np.ascontiguousarray(np.concatenate([p[1] for p in parts]), dtype=float)
            ext[2] = np.ascontiguousarray(np.concatenate([p[2][0] for p in parts]), dtype=float)
            ext[3] = np.ascontiguousarray(np.concatenate([p[3] for p in parts]), dtype=np.int64)
            ext[4] = np.array([float(ef.coef)])
            flags[0] = 1.0
        elif type(ef) is FloorContact:
            ext[5] = np.ascontiguousarray(ef.iy, dtype=np.int64)
            ext[6] = np.ascontiguousarray(np.array(ef.itan, dtype=np.int64).reshape(len(ef.itan), -1))
            ext[7] = np.array([ef.floor, ef.k, ef.b, ef.mu, ef.v_eps, 1.0])
            flags[1] = 1.0
    if T is not None and flags.any():
        import scipy.sparse as sp
        Td = T.toarray() if sp.issparse(T) else np.asarray(T, dtype=float)
        nf = Td.shape[0]
        ext[8] = np.ascontiguousarray(Td, dtype=float)
        ext[9], ext[10], ext[11] = np.zeros(nf), np.zeros(nf), np.zeros(nf)
        ext[12] = np.zeros((nf, 2 * nf - 1))
        flags[2] = 1.0
    ext[_FLAGS] = flags
    return tuple(ext)


@njit(cache=True, no_cpython_wrapper=True)
def _eval(q, v, ext, f, Ab, bw, s, sgv, want_k):
    """``f += F(q, v)``; with ``want_k`` also ``Ab -= s dF/dq + sgv dF/dv`` (band storage
    ``Ab[i, bw + j - i]``)."""
    flags = ext[_FLAGS]
    if flags[0] != 0.0:
        N, W, Dx, gd, coef = ext[0], ext[1], ext[2], ext[3], ext[4][0]
        ne, ng, na = N.shape[0], N.shape[1], N.shape[2]
        d = gd.shape[2]
        pv = np.empty(d)
        tt = np.empty(d)
        vn = np.empty(d)
        wv = np.empty(d)
        P = np.empty((d, d))
        J = np.empty((d, d))
        for e in range(ne):
            for g in range(ng):
                for i in range(d):
                    a1 = 0.0
                    a2 = 0.0
                    for a in range(na):
                        k = gd[e, a, i]
                        a1 += N[e, g, a] * v[k]
                        a2 += Dx[e, g, a] * q[k]
                    pv[i] = a1
                    tt[i] = a2
                nt = 0.0
                for i in range(d):
                    nt += tt[i] * tt[i]
                nt = math.sqrt(nt)
                for i in range(d):
                    tt[i] /= nt
                for i in range(d):
                    for j in range(d):
                        P[i, j] = (1.0 if i == j else 0.0) - tt[i] * tt[j]
                sn = 0.0
                for i in range(d):
                    acc = 0.0
                    for j in range(d):
                        acc += P[i, j] * pv[j]
                    vn[i] = acc
                    sn += acc * acc
                sn = math.sqrt(sn)
                w = W[e, g]
                for i in range(d):
                    fi = -coef * sn * vn[i] * w
                    for a in range(na):
                        f[gd[e, a, i]] += N[e, g, a] * fi
                if want_k and sgv != 0.0:
                    safe = sn if sn > 0.0 else 1.0
                    for j in range(d):
                        acc = 0.0
                        for k in range(d):
                            acc += vn[k] * P[k, j]
                        wv[j] = acc
                    for i in range(d):
                        for j in range(d):
                            J[i, j] = -coef * w * (sn * P[i, j] + vn[i] * wv[j] / safe)
                    for a in range(na):
                        for i in range(d):
                            r = gd[e, a, i]
                            for b in range(na):
                                nab = N[e, g, a] * N[e, g, b]
                                for j in range(d):
                                    c = gd[e, b, j]
                                    Ab[r, bw + c - r] -= sgv * (nab * J[i, j])
    if flags[1] != 0.0:
        iy, itan, prm = ext[5], ext[6], ext[7]
        floor, kk, bb, mu, veps = prm[0], prm[1], prm[2], prm[3], prm[4]
        for n in range(iy.size):
            y = iy[n]
            p = max(floor - q[y], 0.0)
            fac = max(1.0 - bb * v[y], 0.0)
            Nn = kk * p * fac
            f[y] += Nn
            on = p > 0.0
            dN_dy = -kk * fac if on else 0.0
            dN_dvy = -kk * p * bb if (on and fac > 0.0) else 0.0
            if want_k:
                Ab[y, bw] -= s * dN_dy + sgv * dN_dvy
            for jt in range(itan.shape[0]):
                x = itan[jt, n]
                tj = math.tanh(v[x] / veps)
                f[x] += -mu * Nn * tj
                if want_k:
                    dth = (1.0 - tj * tj) / veps
                    Ab[x, bw + y - x] -= s * (-mu * tj * dN_dy) + sgv * (-mu * tj * dN_dvy)
                    Ab[x, bw] -= sgv * (-mu * Nn * dth)


@njit(cache=True, no_cpython_wrapper=True)
def _expand(T, q, v, qf, vf):
    """``qf = T q``, ``vf = T v`` (a reduced model's state in full coordinates)."""
    for a in range(T.shape[0]):
        s1 = 0.0
        s2 = 0.0
        for i in range(T.shape[1]):
            s1 += T[a, i] * q[i]
            s2 += T[a, i] * v[i]
        qf[a] = s1
        vf[a] = s2


@njit(cache=True, no_cpython_wrapper=True)
def extra_force(q, v, ext, f):
    """``f += F(q, v)`` (reduced: ``T^T F(T q, T v)``)."""
    flags = ext[_FLAGS]
    if flags[0] == 0.0 and flags[1] == 0.0:
        return
    if flags[2] == 0.0:
        _eval(q, v, ext, f, ext[12], 0, 0.0, 0.0, False)
        return
    T, qf, vf, ff = ext[8], ext[9], ext[10], ext[11]
    nf, nr = T.shape[0], T.shape[1]
    _expand(T, q, v, qf, vf)
    ff[:] = 0.0
    _eval(qf, vf, ext, ff, ext[12], 0, 0.0, 0.0, False)
    for i in range(nr):
        acc = 0.0
        for a in range(nf):
            acc += T[a, i] * ff[a]
        f[i] += acc


@njit(cache=True, no_cpython_wrapper=True)
def extra_tangent(q, v, ext, Ab, bw, s, sgv):
    """``Ab -= s dF/dq + sgv dF/dv`` (reduced: projected with ``T``)."""
    flags = ext[_FLAGS]
    if flags[0] == 0.0 and flags[1] == 0.0:
        return
    if flags[2] == 0.0:
        dummy = np.empty(q.size)
        _eval(q, v, ext, dummy, Ab, bw, s, sgv, True)
        return
    T, qf, vf, ff, Jb = ext[8], ext[9], ext[10], ext[11], ext[12]
    nf, nr = T.shape[0], T.shape[1]
    _expand(T, q, v, qf, vf)
    Jb[:, :] = 0.0
    bwf = nf - 1
    _eval(qf, vf, ext, ff, Jb, bwf, s, sgv, True)
    # Ab += T^T Jf T (Jb holds -(s Jq + sgv Jv) as a full band)
    Y = np.zeros((nf, nr))
    for a in range(nf):
        for b in range(nf):
            x = Jb[a, bwf + b - a]
            if x != 0.0:
                for j in range(nr):
                    Y[a, j] += x * T[b, j]
    for i in range(nr):
        for j in range(max(0, i - bw), min(nr, i + bw + 1)):
            acc = 0.0
            for a in range(nf):
                acc += T[a, i] * Y[a, j]
            Ab[i, bw + j - i] += acc


@njit(cache=True)
def _force_py(q, v, ext, f):
    extra_force(q, v, ext, f)


class CompiledExtraForces:
    """``sum_k ef_k.force(t, q, v)`` over ``model.extra_forces`` in compiled code (the same
    law as the Python classes, round-off aside), for per-step bookkeeping such as the
    robot's energy balance.  Raises ``ValueError`` when they have no compiled form."""

    def __init__(self, model):
        ext = extra_arrays(model)
        if isinstance(ext, str):
            raise ValueError(ext)
        self.ext = ext
        self.ndof = int(model.ndof)

    def force(self, t, q, v) -> np.ndarray:
        f = np.zeros(self.ndof)
        _force_py(np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(v, dtype=float),
                  self.ext, f)
        return f
