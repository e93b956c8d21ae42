"""Compiled (numba) evaluation of the exact reduced tensors of
:class:`~ancflex.reduction.tensors.ReducedTensorForce`, for the compiled integrator path.

Same formulas as ``tensors._Component`` (see the module docstring of
:mod:`ancflex.reduction.tensors`): with ``Y`` (nr, dim) the component's reduced coordinates
and ``S = Y Y^T``,

* quartic form: ``Sigma = 1/2 U4 : S - b``, ``K_(ai),(cj) = Sigma_ac delta_ij + sum_be
  Y_bi U4_abce Y_ej``, ``U = 1/8 S:U4:S - 1/2 b:S + c``;
* gauss form: ``eps_k = 1/2 <G_k, S> - rho_k``, ``Sigma = sum_k eps_k G_k``,
  ``K = Sigma ⊗ I + sum_k vec(G_k Y) vec(G_k Y)^T``, ``U = 1/2 sum_k eps_k^2``;

force ``F = Sigma Y``, tangent symmetrised as in the NumPy code.  All components are stacked
in flat arrays (:func:`tensor_arrays`), so one compiled function serves any number of them.

A third kind of component (kind 2, :func:`point_arrays`) is the Gauss-point ECSW sample of a
vector basis (:class:`~ancflex.reduction.ecsw.PointECSWForce`): per sampled membrane point
``p`` the gradients ``r_x = A_x,p e``, ``r_y = A_y,p e`` (``A_p``: 2 x dim x n), the strains
``E = [(r_x.r_x)/2, (r_y.r_y)/2, r_x.r_y] - E0_p``, the weighted plane-stress forces
``s = w_p C E``, the force ``sum_p A_p^T g_p`` (``g_x = s_0 r_x + s_2 r_y``, ``g_y = s_2 r_x
+ s_1 r_y``) and the exact tangent ``sum_p w_p J_p^T C J_p + A_p^T (S_p ⊗ I) A_p`` (material
part as ``(L^T J)^T (L^T J)`` with ``C = L L^T``; all points stacked in one BLAS product).
Layout: ``nrs = n``, ``ms = P``, ``idx = 0..n-1``, ``data = [A (P, 2, dim, n), B (P, 2,
dim, m)]`` with ``B[p, a, i, k] = A[p, a, i, cols_i[k]]`` (``cols_i``: the columns with an
``i`` component, padded to a common width ``m`` with zero coefficients), ``pidx = [m,
cols (dim, m)]``, ``bvec = [C (9), L (9), (E0_p (3), w_p) per point]``.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

#: reassociation lets LLVM vectorise the reductions (round-off level changes only); no
#: assumptions about NaN/inf, so the integrator's finiteness checks stay valid
_FM = {"reassoc", "contract"}


def tensor_arrays(force) -> tuple | None:
    """Flat kernel data of a :class:`ReducedTensorForce` (``None`` if it has fallback groups)."""
    if force.fallback:
        return None
    kinds, nrs, ms, cs = [], [], [], []
    idx, data, bvec, pidx = [], [], [], []
    io, do, bo, po = [0], [0], [0], [0]
    for tc in force.components:
        if tc.method == "quartic":
            kinds.append(0)
            data.append(tc.U4.ravel())
            bvec.append(np.asarray(tc.b, dtype=float).ravel())
            ms.append(0)
        elif tc.method == "gauss":
            kinds.append(1)
            data.append(tc.G.ravel())
            bvec.append(np.asarray(tc.rho, dtype=float).ravel())
            ms.append(tc.G.shape[0])
        else:
            return None
        nrs.append(tc.nr)
        cs.append(tc.c)
        idx.append(np.asarray(tc.idx, dtype=np.int64))
        pidx.append(np.asarray(tc.pidx, dtype=np.int64).ravel())
        io.append(io[-1] + idx[-1].size)
        do.append(do[-1] + data[-1].size)
        bo.append(bo[-1] + bvec[-1].size)
        po.append(po[-1] + pidx[-1].size)

    def cat(x, dt):
        return np.ascontiguousarray(np.concatenate(x) if x else np.zeros(0), dtype=dt)

    return (np.asarray(kinds, dtype=np.int64), np.asarray(nrs, dtype=np.int64),
            np.asarray(ms, dtype=np.int64), np.asarray(cs, dtype=np.float64),
            cat(idx, np.int64), np.asarray(io, dtype=np.int64),
            cat(data, np.float64), np.asarray(do, dtype=np.int64),
            cat(bvec, np.float64), np.asarray(bo, dtype=np.int64),
            cat(pidx, np.int64), np.asarray(po, dtype=np.int64), int(force.dim))


def point_arrays(force) -> tuple:
    """Flat kernel data (one kind-2 component) of a :class:`~ancflex.reduction.ecsw.PointECSWForce`."""
    pts = force.points
    P, _, d, n = pts.A.shape
    ww = np.asarray(force.w * pts.W, dtype=float)
    per = np.concatenate([pts.E0, ww[:, None]], axis=1).ravel()
    bvec = np.concatenate([np.asarray(pts.C, dtype=float).ravel(),
                           np.asarray(pts.Lc, dtype=float).ravel(), per])
    A = np.ascontiguousarray(pts.A, dtype=float)
    # per direction i the columns whose field has an i component: Kronecker columns (the
    # constraint modes, T_s ⊗ I) have one direction only, so the gradients and the force
    # are evaluated on the packed blocks A[:, :, i, cols_i] (fewer multiply-adds, less memory)
    cols = [np.flatnonzero(np.any(A[:, :, i, :] != 0.0, axis=(0, 1))) for i in range(d)]
    m = max(c.size for c in cols)
    B = np.zeros((P, 2, d, m))          # padded to a common width with zero coefficients
    cpad = np.zeros((d, m), dtype=np.int64)
    for i, c in enumerate(cols):
        B[:, :, i, :c.size] = A[:, :, i][:, :, c]
        cpad[i, :c.size] = c
    data = np.concatenate([A.ravel(), B.ravel()])
    pidx = np.concatenate([[m], cpad.ravel()]).astype(np.int64)
    return (np.array([2], dtype=np.int64), np.array([n], dtype=np.int64),
            np.array([P], dtype=np.int64), np.zeros(1),
            np.arange(n, dtype=np.int64), np.array([0, n], dtype=np.int64),
            data, np.array([0, data.size], dtype=np.int64),
            bvec, np.array([0, bvec.size], dtype=np.int64),
            pidx, np.array([0, pidx.size], dtype=np.int64), int(d))


@njit(cache=True, fastmath=_FM, no_cpython_wrapper=True)
def _points_force_tangent(e, ten, ci, F, Ab, bw, scale, want_k, energy_only):
    """Kind-2 component (Gauss-point ECSW, see the module docstring): add the force to ``F``
    and, when ``want_k``, ``scale`` times the tangent to ``Ab``; returns the energy."""
    kinds, nrs, ms, cs, idx, io, data, do, bvec, bo, pidx, po, d = ten
    n = nrs[ci]
    P = ms[ci]
    i0, d0, b0 = io[ci], do[ci], bo[ci]
    nd = 2 * d
    x = np.empty(n)
    for k in range(n):
        x[k] = e[idx[i0 + k]]
    # per direction i the packed rows B[p, (a, i), k] = A[p, a, i, cols_i[k]] (layout in
    # point_arrays); gradients and force in one pass over each point's rows (read once)
    p0 = po[ci]
    m = pidx[p0]
    off = d0 + P * nd * n
    B = data[off:off + P * nd * m].reshape((P, nd, m))
    xs = np.empty((d, m))
    for i in range(d):
        for k in range(m):
            xs[i, k] = x[pidx[p0 + 1 + i * m + k]]
    Gd = np.zeros((d, m))
    r = np.empty(nd)
    Ev = np.empty(3)
    nv = np.empty(3)
    J = np.empty((3, n))
    nrow = 3 + nd
    if want_k:
        U = np.empty((P * nrow, n))
        V = np.empty((P * nrow, n))
    else:
        U = np.empty((0, n))
        V = np.empty((0, n))
    Uel = 0.0
    for p in range(P):
        base = d0 + p * nd * n
        for i in range(d):
            sx = 0.0
            sy = 0.0
            for k in range(m):
                sx += B[p, i, k] * xs[i, k]
                sy += B[p, d + i, k] * xs[i, k]
            r[i] = sx
            r[d + i] = sy
        pb = b0 + 18 + 4 * p
        exx = 0.0
        eyy = 0.0
        exy = 0.0
        for i in range(d):
            exx += r[i] * r[i]
            eyy += r[d + i] * r[d + i]
            exy += r[i] * r[d + i]
        Ev[0] = 0.5 * exx - bvec[pb]
        Ev[1] = 0.5 * eyy - bvec[pb + 1]
        Ev[2] = exy - bvec[pb + 2]
        ww = bvec[pb + 3]
        for a in range(3):
            nv[a] = (bvec[b0 + 3 * a] * Ev[0] + bvec[b0 + 3 * a + 1] * Ev[1]
                     + bvec[b0 + 3 * a + 2] * Ev[2])
        Uel += 0.5 * ww * (Ev[0] * nv[0] + Ev[1] * nv[1] + Ev[2] * nv[2])
        if energy_only:
            continue
        s0, s1, s2 = ww * nv[0], ww * nv[1], ww * nv[2]
        for i in range(d):
            gx = s0 * r[i] + s2 * r[d + i]
            gy = s2 * r[i] + s1 * r[d + i]
            for k in range(m):
                Gd[i, k] += gx * B[p, i, k] + gy * B[p, d + i, k]
        if not want_k:
            continue
        # J rows: dE_0 = r_x.A_x, dE_1 = r_y.A_y, dE_2 = r_y.A_x + r_x.A_y
        J[:, :] = 0.0
        for i in range(d):
            ax = base + i * n
            ay = base + (d + i) * n
            rx, ry = r[i], r[d + i]
            for k in range(n):
                J[0, k] += rx * data[ax + k]
                J[1, k] += ry * data[ay + k]
                J[2, k] += ry * data[ax + k] + rx * data[ay + k]
        row = p * nrow
        sq = math.sqrt(ww)
        for s in range(3):          # (L^T J)_s = sum_t L[t, s] J_t
            l0 = bvec[b0 + 9 + s]
            l1 = bvec[b0 + 9 + 3 + s]
            l2 = bvec[b0 + 9 + 6 + s]
            for k in range(n):
                v_ = sq * (l0 * J[0, k] + l1 * J[1, k] + l2 * J[2, k])
                U[row + s, k] = v_
                V[row + s, k] = v_
        for i in range(d):          # initial stress: A_a^T (S A)_a, S = [[s0, s2], [s2, s1]]
            ax = base + i * n
            ay = base + (d + i) * n
            for k in range(n):
                axk = data[ax + k]
                ayk = data[ay + k]
                U[row + 3 + i, k] = axk
                V[row + 3 + i, k] = s0 * axk + s2 * ayk
                U[row + 3 + d + i, k] = ayk
                V[row + 3 + d + i, k] = s2 * axk + s1 * ayk
    if energy_only:
        return Uel
    G = np.zeros(n)
    for i in range(d):
        for k in range(m):
            G[pidx[p0 + 1 + i * m + k]] += Gd[i, k]
    for k in range(n):
        F[idx[i0 + k]] += G[k]
    if want_k:
        K = np.dot(np.ascontiguousarray(U.T), V)
        for a in range(n):
            ga = idx[i0 + a]
            for b in range(n):
                gb = idx[i0 + b]
                Ab[ga, bw + gb - ga] += scale * 0.5 * (K[a, b] + K[b, a])
    return Uel


def empty_tensor_arrays(d: int) -> tuple:
    z = np.zeros(0, dtype=np.int64)
    o = np.zeros(1, dtype=np.int64)
    return (z, z, z, np.zeros(0), z, o, np.zeros(0), o, np.zeros(0), o, z, o, int(d))


@njit(cache=True, fastmath=_FM, no_cpython_wrapper=True)
def _stress(e, ten, ci, Y, S, Sig, eps):
    kinds, nrs, ms, cs, idx, io, data, do, bvec, bo, pidx, po, d = ten
    nr = nrs[ci]
    i0, d0, b0, p0 = io[ci], do[ci], bo[ci], po[ci]
    for a in range(nr):
        for i in range(d):
            Y[a, i] = e[idx[i0 + a * d + i]]
    nn = nr * nr
    for a in range(nr):
        for b in range(nr):
            s_ = 0.0
            for i in range(d):
                s_ += Y[a, i] * Y[b, i]
            S[a * nr + b] = s_
    if kinds[ci] == 0:
        npk = nr * (nr + 1) // 2
        sig = 0.5 * np.dot(data[d0:d0 + npk * nn].reshape((npk, nn)), S)     # BLAS gemv
        for a in range(nr):
            for b in range(nr):
                Sig[a, b] = sig[pidx[p0 + a * nr + b]] - bvec[b0 + a * nr + b]
    else:
        m = ms[ci]
        Sig[:, :] = 0.0
        for k in range(m):
            base = d0 + k * nn
            s_ = 0.0
            for ab in range(nn):
                s_ += data[base + ab] * S[ab]
            ek = 0.5 * s_ - bvec[b0 + k]
            eps[k] = ek
            for a in range(nr):
                for b in range(nr):
                    Sig[a, b] += ek * data[base + a * nr + b]


@njit(cache=True, fastmath=_FM, no_cpython_wrapper=True)
def tensor_force_tangent(e, ten, F, Ab, bw, scale, want_k):
    """Add ``T^T Q_nl(T e)`` to ``F`` and, when ``want_k``, ``scale * T^T K_t T`` to ``Ab``;
    returns ``U_nl(T e)`` (a by-product)."""
    kinds, nrs, ms, cs, idx, io, data, do, bvec, bo, pidx, po, d = ten
    U = 0.0
    for ci in range(kinds.size):
        if kinds[ci] == 2:
            U += _points_force_tangent(e, ten, ci, F, Ab, bw, scale, want_k, False)
            continue
        nr = nrs[ci]
        i0, d0, p0 = io[ci], do[ci], po[ci]
        Y = np.empty((nr, d))
        S = np.empty(nr * nr)
        Sig = np.empty((nr, nr))
        eps = np.empty(max(ms[ci], 1))
        _stress(e, ten, ci, Y, S, Sig, eps)
        U += _energy_of(ten, ci, S, Sig, eps)
        for a in range(nr):
            for i in range(d):
                s_ = 0.0
                for b in range(nr):
                    s_ += Sig[a, b] * Y[b, i]
                F[idx[i0 + a * d + i]] += s_
        if not want_k:
            continue
        nd = nr * d
        Km = np.zeros((nd, nd))
        nn = nr * nr
        if kinds[ci] == 0:
            npk = nr * (nr + 1) // 2
            # Zh[(p, c), j] = sum_e U4[p, c, e] Y[e, j]: one BLAS product
            Zh = np.dot(data[d0:d0 + npk * nn].reshape((npk * nr, nr)), Y)
            # W[b, (a, c, j)] = Zh[(p(a, b), c), j], then Km[(a, i), (c, j)] = sum_b Y[b, i] W
            W = np.empty((nr, nr * nd))
            for a in range(nr):
                for b in range(nr):
                    p = pidx[p0 + a * nr + b]
                    for c in range(nr):
                        for j in range(d):
                            W[b, a * nd + c * d + j] = Zh[p * nr + c, j]
            KmT = np.dot(np.ascontiguousarray(Y.T), W)
            for a in range(nr):
                for i in range(d):
                    for cj in range(nd):
                        Km[a * d + i, cj] = KmT[i, a * nd + cj]
        else:
            GY = np.empty(nd)
            for k in range(ms[ci]):
                base = d0 + k * nn
                for a in range(nr):
                    for i in range(d):
                        s_ = 0.0
                        for b in range(nr):
                            s_ += data[base + a * nr + b] * Y[b, i]
                        GY[a * d + i] = s_
                for r in range(nd):
                    for c in range(nd):
                        Km[r, c] += GY[r] * GY[c]
        for a in range(nr):
            for c in range(nr):
                for i in range(d):
                    Km[a * d + i, c * d + i] += Sig[a, c]
        for r in range(nd):
            gr = idx[i0 + r]
            for c in range(nd):
                gc = idx[i0 + c]
                Ab[gr, bw + gc - gr] += scale * 0.5 * (Km[r, c] + Km[c, r])
    return U


@njit(cache=True, fastmath=_FM, no_cpython_wrapper=True)
def _energy_of(ten, ci, S, Sig, eps):
    kinds, nrs, ms, cs, idx, io, data, do, bvec, bo, pidx, po, d = ten
    nr = nrs[ci]
    b0 = bo[ci]
    if kinds[ci] == 0:
        # U = 1/8 S:U4:S - 1/2 b:S + c with Sigma = 1/2 U4:S - b
        s1 = 0.0
        s2 = 0.0
        for a in range(nr):
            for b in range(nr):
                bab = bvec[b0 + a * nr + b]
                s1 += (Sig[a, b] + bab) * S[a * nr + b]
                s2 += bab * S[a * nr + b]
        return 0.25 * s1 - 0.5 * s2 + cs[ci]
    s1 = 0.0
    for k in range(ms[ci]):
        s1 += eps[k] * eps[k]
    return 0.5 * s1


@njit(cache=True, fastmath=_FM)
def tensor_energy(e, ten):
    """``U_nl(T e)`` summed over the components."""
    kinds, nrs, ms, cs, idx, io, data, do, bvec, bo, pidx, po, d = ten
    U = 0.0
    for ci in range(kinds.size):
        if kinds[ci] == 2:
            U += _points_force_tangent(e, ten, ci, np.empty(0), np.empty((0, 0)), 0, 0.0,
                                       False, True)
            continue
        nr = nrs[ci]
        Y = np.empty((nr, d))
        S = np.empty(nr * nr)
        Sig = np.empty((nr, nr))
        eps = np.empty(max(ms[ci], 1))
        _stress(e, ten, ci, Y, S, Sig, eps)
        U += _energy_of(ten, ci, S, Sig, eps)
    return U
