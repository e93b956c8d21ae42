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
The quartic data hold ``U4`` (rows: pairs ``a <= b``, columns ``(c, e)``), its transpose
``U4T[e, ((a <= b), c)]`` (the tangent's contraction ``Zh = U4 Y`` as long row combinations)
and ``U4pp`` over the packed pairs of both indices (the stress ``U4 : S`` with ``S``
symmetric, half the work).

A third kind of component (kind 2, :func:`point_arrays`) is the Gauss-point ECSW sample of a
vector basis (:class:`~ancflex.reduction.ecsw.PointECSWForce`): per sampled membrane point
``p`` the gradients ``r_x = A_x,p e``, ``r_y = A_y,p e`` (``A_p``: 2 x dim x n), the strains
``E = [(r_x.r_x)/2, (r_y.r_y)/2, r_x.r_y] - E0_p``, the weighted plane-stress forces
``s = w_p C E``, the force ``sum_p A_p^T g_p`` (``g_x = s_0 r_x + s_2 r_y``, ``g_y = s_2 r_x
+ s_1 r_y``) and the exact tangent ``sum_p w_p J_p^T C J_p + A_p^T (S_p ⊗ I) A_p`` (material
part as ``(L^T J)^T (L^T J)`` with ``C = L L^T``; all points stacked in one BLAS product).
The force is evaluated with the points innermost: the basis columns are split into
Kronecker triples (a scalar field copied to x, y, z, as the boundary constraint modes: two
coefficient rows ``alpha`` per point, shared by the three directions) and the other columns
(six rows ``beta`` per point); the gradients of all points are then a few long row
combinations (eight columns per pass), the forces long dot products with the per-point
coefficients ``g`` (no short per-point loops, no horizontal sums per point).
Layout: ``nrs = n``, ``ms = P``, ``idx = 0..n-1``, ``data = [A (P, 2, dim, n), beta (nv, 2
dim, P), alpha (ns, 2, P)]``, ``pidx = [ns, nv, Kronecker columns (ns, 3), other columns
(nv)]``, ``bvec = [C (9), L (9), (E0_p (3), w_p) per point, the same (4, P) points
innermost]`` (``dim = 3``: plates).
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
            # U4 rows (a <= b), columns (c, e); then the same transposed, U4T[e, ((a <= b), c)]
            # (the tangent's contraction with Y as long row combinations)
            # and U4pp[p, q] = w_q U4[p, (c, e)] over the pairs q = (c <= e) (w_q = 2 off the
            # diagonal: S is symmetric), for the stress U4 : S at half the cost
            U4 = np.asarray(tc.U4, dtype=float)
            iu = np.triu_indices(tc.nr)
            U4pp = U4[:, iu[0] * tc.nr + iu[1]] * np.where(iu[0] == iu[1], 1.0, 2.0)[None, :]
            data.append(np.concatenate([U4.ravel(), U4.reshape(-1, tc.nr).T.ravel(),
                                        U4pp.ravel()]))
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
    from ..errors import InputError
    pts = force.points
    P, _, d, n = pts.A.shape
    if d != 3:
        raise InputError(f"point ECSW kernel: plates are spatial (dim 3), got dim {d}")
    ww = np.asarray(force.w * pts.W, dtype=float)
    per = np.concatenate([pts.E0, ww[:, None]], axis=1)
    bvec = np.concatenate([np.asarray(pts.C, dtype=float).ravel(),
                           np.asarray(pts.Lc, dtype=float).ravel(), per.ravel(), per.T.ravel()])
    A = np.ascontiguousarray(pts.A, dtype=float)
    scols, vcols = _split_columns(A)
    # points innermost ("structure of arrays"): the gradients of all points are long
    # contiguous combinations of rows, the forces long dot products (module docstring)
    beta = np.ascontiguousarray(A[:, :, :, vcols].reshape(P, 2 * d, vcols.size).transpose(2, 1, 0))
    alpha = np.ascontiguousarray(A[:, :, 0, scols[:, 0]].transpose(2, 1, 0))     # (ns, 2, P)
    data = np.concatenate([A.ravel(), beta.ravel(), alpha.ravel()])
    pidx = np.concatenate([[scols.shape[0], vcols.size], scols.ravel(), vcols]).astype(np.int64)
    return (np.array([2], dtype=np.int64), np.array([n], dtype=np.int64),
            np.array([P], dtype=np.int64), np.zeros(1),
            np.arange(n, dtype=np.int64), np.array([0, n], dtype=np.int64),
            data, np.array([0, data.size], dtype=np.int64),
            bvec, np.array([0, bvec.size], dtype=np.int64),
            pidx, np.array([0, pidx.size], dtype=np.int64), int(d))


def _split_columns(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Columns of the point gradients ``A`` (P, 2, 3, n): Kronecker triples (a scalar field
    copied to x, y, z: one direction each, the same coefficients; ``(ns, 3)``, column of
    direction ``i`` in column ``i``) and the other columns (``nv``).  Columns that are zero at
    every sampled point are left out (they get no force)."""
    n = A.shape[3]
    nz = np.any(A != 0.0, axis=(0, 1))                  # (3, n)
    single: dict = {}
    vec = []
    for c in range(n):
        dirs = np.flatnonzero(nz[:, c])
        if dirs.size == 0:
            continue
        if dirs.size == 1:
            i = int(dirs[0])
            single.setdefault(A[:, :, i, c].tobytes(), ([], [], []))[i].append(c)
        else:
            vec.append(c)
    triples = []
    for lists in single.values():
        k = min(len(x) for x in lists)
        triples += [[lists[0][j], lists[1][j], lists[2][j]] for j in range(k)]
        for x in lists:
            vec += x[k:]
    scols = np.array(sorted(triples), dtype=np.int64).reshape(-1, 3)
    return scols, np.array(sorted(vec), dtype=np.int64)


@njit(cache=True, fastmath=_FM, no_cpython_wrapper=True)
def _points_gradients(e, ten, ci, R):
    """``R[(a, i), p]`` = component ``i`` of ``r_x`` (a = 0) / ``r_y`` (a = 1) at every point:
    the Kronecker columns (two coefficient rows, three directions) and the other columns
    (six rows), each as a few long row combinations (8 columns per pass over ``R``)."""
    kinds, nrs, ms, cs, idx, io, data, do, bvec, bo, pidx, po, d = ten
    n, P = nrs[ci], ms[ci]
    i0, d0, p0 = io[ci], do[ci], po[ci]
    ns, nv = pidx[p0], pidx[p0 + 1]
    N = 6 * P
    ob = d0 + P * 6 * n
    oa = ob + nv * N
    bt = data[ob:oa].reshape((nv, N))
    al = data[oa:oa + ns * 2 * P].reshape((ns, 2, P))
    sc = pidx[p0 + 2:p0 + 2 + 3 * ns].reshape((ns, 3))
    vc = pidx[p0 + 2 + 3 * ns:p0 + 2 + 3 * ns + nv]
    Rf = R.reshape(N)
    r0, r1, r2, r3, r4, r5 = R[0], R[1], R[2], R[3], R[4], R[5]
    Rf[:] = 0.0
    z = np.zeros(8)
    s = 0
    while s < ns:                                   # Kronecker columns, two at a time
        ax0, ay0 = al[s, 0], al[s, 1]
        u0, u1, u2 = e[idx[i0 + sc[s, 0]]], e[idx[i0 + sc[s, 1]]], e[idx[i0 + sc[s, 2]]]
        if s + 1 < ns:
            ax1, ay1 = al[s + 1, 0], al[s + 1, 1]
            w0, w1, w2 = (e[idx[i0 + sc[s + 1, 0]]], e[idx[i0 + sc[s + 1, 1]]],
                          e[idx[i0 + sc[s + 1, 2]]])
        else:
            ax1, ay1 = ax0, ay0
            w0 = w1 = w2 = 0.0
        for p in range(P):
            a0, b0, a1, b1 = ax0[p], ay0[p], ax1[p], ay1[p]
            r0[p] += a0 * u0 + a1 * w0
            r1[p] += a0 * u1 + a1 * w1
            r2[p] += a0 * u2 + a1 * w2
            r3[p] += b0 * u0 + b1 * w0
            r4[p] += b0 * u1 + b1 * w1
            r5[p] += b0 * u2 + b1 * w2
        s += 2
    k = 0
    while k < nv:                                   # other columns, up to 8 per pass
        m = min(8, nv - k)
        for j in range(m):
            z[j] = e[idx[i0 + vc[k + j]]]
        z0, z1, z2, z3, z4, z5, z6, z7 = z[0], z[1], z[2], z[3], z[4], z[5], z[6], z[7]
        b0, b1, b2, b3 = bt[k], bt[k + min(1, m - 1)], bt[k + min(2, m - 1)], bt[k + min(3, m - 1)]
        if m == 8:
            b4, b5, b6, b7 = bt[k + 4], bt[k + 5], bt[k + 6], bt[k + 7]
            for j in range(N):
                Rf[j] += (b0[j] * z0 + b1[j] * z1 + b2[j] * z2 + b3[j] * z3
                          + b4[j] * z4 + b5[j] * z5 + b6[j] * z6 + b7[j] * z7)
        elif m >= 4:
            for j in range(N):
                Rf[j] += b0[j] * z0 + b1[j] * z1 + b2[j] * z2 + b3[j] * z3
            m = 4
        elif m >= 2:
            for j in range(N):
                Rf[j] += b0[j] * z0 + b1[j] * z1
            m = 2
        else:
            for j in range(N):
                Rf[j] += b0[j] * z0
        k += m


@njit(cache=True, fastmath=_FM, no_cpython_wrapper=True)
def _points_stress(ten, ci, R, G, S):
    """Strains, weighted plane-stress forces ``S[:, p] = w_p C E_p`` and the gradient
    coefficients ``G[(a, i), p]`` (``g_x = s_0 r_x + s_2 r_y``, ``g_y = s_2 r_x + s_1 r_y``)
    of every point; returns the energy ``sum_p w_p E_p.C E_p / 2``."""
    kinds, nrs, ms, cs, idx, io, data, do, bvec, bo, pidx, po, d = ten
    P = ms[ci]
    b0 = bo[ci]
    o = b0 + 18 + 4 * P                       # E0 and w, points innermost
    E0x, E0y, E0xy, W = (bvec[o:o + P], bvec[o + P:o + 2 * P], bvec[o + 2 * P:o + 3 * P],
                         bvec[o + 3 * P:o + 4 * P])
    c00, c01, c02 = bvec[b0], bvec[b0 + 1], bvec[b0 + 2]
    c10, c11, c12 = bvec[b0 + 3], bvec[b0 + 4], bvec[b0 + 5]
    c20, c21, c22 = bvec[b0 + 6], bvec[b0 + 7], bvec[b0 + 8]
    r0, r1, r2, r3, r4, r5 = R[0], R[1], R[2], R[3], R[4], R[5]
    U = 0.0
    for p in range(P):
        rx0, rx1, rx2, ry0, ry1, ry2 = r0[p], r1[p], r2[p], r3[p], r4[p], r5[p]
        e0 = 0.5 * (rx0 * rx0 + rx1 * rx1 + rx2 * rx2) - E0x[p]
        e1 = 0.5 * (ry0 * ry0 + ry1 * ry1 + ry2 * ry2) - E0y[p]
        e2 = (rx0 * ry0 + rx1 * ry1 + rx2 * ry2) - E0xy[p]
        ww = W[p]
        n0 = c00 * e0 + c01 * e1 + c02 * e2
        n1 = c10 * e0 + c11 * e1 + c12 * e2
        n2 = c20 * e0 + c21 * e1 + c22 * e2
        U += 0.5 * ww * (e0 * n0 + e1 * n1 + e2 * n2)
        s0, s1, s2 = ww * n0, ww * n1, ww * n2
        S[0, p] = s0
        S[1, p] = s1
        S[2, p] = s2
        G[0, p] = s0 * rx0 + s2 * ry0
        G[1, p] = s0 * rx1 + s2 * ry1
        G[2, p] = s0 * rx2 + s2 * ry2
        G[3, p] = s2 * rx0 + s1 * ry0
        G[4, p] = s2 * rx1 + s1 * ry1
        G[5, p] = s2 * rx2 + s1 * ry2
    return U


@njit(cache=True, fastmath=_FM, no_cpython_wrapper=True)
def _points_forces(ten, ci, G, F):
    """``F += sum_p A_p^T g_p``: per column one long dot product with ``G`` (8 columns per
    pass; Kronecker columns two scalars at a time, three directions each)."""
    kinds, nrs, ms, cs, idx, io, data, do, bvec, bo, pidx, po, d = ten
    n, P = nrs[ci], ms[ci]
    i0, d0, p0 = io[ci], do[ci], po[ci]
    ns, nv = pidx[p0], pidx[p0 + 1]
    N = 6 * P
    ob = d0 + P * 6 * n
    oa = ob + nv * N
    bt = data[ob:oa].reshape((nv, N))
    al = data[oa:oa + ns * 2 * P].reshape((ns, 2, P))
    sc = pidx[p0 + 2:p0 + 2 + 3 * ns].reshape((ns, 3))
    vc = pidx[p0 + 2 + 3 * ns:p0 + 2 + 3 * ns + nv]
    Gf = G.reshape(N)
    k = 0
    while k + 8 <= nv:
        b0, b1, b2, b3 = bt[k], bt[k + 1], bt[k + 2], bt[k + 3]
        b4, b5, b6, b7 = bt[k + 4], bt[k + 5], bt[k + 6], bt[k + 7]
        s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = 0.0
        for j in range(N):
            gj = Gf[j]
            s0 += b0[j] * gj
            s1 += b1[j] * gj
            s2 += b2[j] * gj
            s3 += b3[j] * gj
            s4 += b4[j] * gj
            s5 += b5[j] * gj
            s6 += b6[j] * gj
            s7 += b7[j] * gj
        F[idx[i0 + vc[k]]] += s0
        F[idx[i0 + vc[k + 1]]] += s1
        F[idx[i0 + vc[k + 2]]] += s2
        F[idx[i0 + vc[k + 3]]] += s3
        F[idx[i0 + vc[k + 4]]] += s4
        F[idx[i0 + vc[k + 5]]] += s5
        F[idx[i0 + vc[k + 6]]] += s6
        F[idx[i0 + vc[k + 7]]] += s7
        k += 8
    while k + 4 <= nv:
        b0, b1, b2, b3 = bt[k], bt[k + 1], bt[k + 2], bt[k + 3]
        s0 = s1 = s2 = s3 = 0.0
        for j in range(N):
            gj = Gf[j]
            s0 += b0[j] * gj
            s1 += b1[j] * gj
            s2 += b2[j] * gj
            s3 += b3[j] * gj
        F[idx[i0 + vc[k]]] += s0
        F[idx[i0 + vc[k + 1]]] += s1
        F[idx[i0 + vc[k + 2]]] += s2
        F[idx[i0 + vc[k + 3]]] += s3
        k += 4
    while k < nv:
        b0 = bt[k]
        s0 = 0.0
        for j in range(N):
            s0 += b0[j] * Gf[j]
        F[idx[i0 + vc[k]]] += s0
        k += 1
    g0, g1, g2, g3, g4, g5 = G[0], G[1], G[2], G[3], G[4], G[5]
    s = 0
    while s < ns:
        ax, ay = al[s, 0], al[s, 1]
        two = s + 1 < ns
        bx, by = (al[s + 1, 0], al[s + 1, 1]) if two else (ax, ay)
        a0 = a1 = a2 = c0 = c1 = c2 = 0.0
        for p in range(P):
            axp, ayp, bxp, byp = ax[p], ay[p], bx[p], by[p]
            h0, h1, h2, h3, h4, h5 = g0[p], g1[p], g2[p], g3[p], g4[p], g5[p]
            a0 += axp * h0 + ayp * h3
            a1 += axp * h1 + ayp * h4
            a2 += axp * h2 + ayp * h5
            c0 += bxp * h0 + byp * h3
            c1 += bxp * h1 + byp * h4
            c2 += bxp * h2 + byp * h5
        F[idx[i0 + sc[s, 0]]] += a0
        F[idx[i0 + sc[s, 1]]] += a1
        F[idx[i0 + sc[s, 2]]] += a2
        if two:
            F[idx[i0 + sc[s + 1, 0]]] += c0
            F[idx[i0 + sc[s + 1, 1]]] += c1
            F[idx[i0 + sc[s + 1, 2]]] += c2
        s += 2


@njit(cache=True, fastmath=_FM, no_cpython_wrapper=True)
def _points_force_tangent(e, ten, ci, F, Ab, bw, scale, want_k, energy_only):
    """Kind-2 component (Gauss-point ECSW, see the module docstring): add the force to ``F``
    and, when ``want_k``, ``scale`` times the tangent to ``Ab``; returns the energy."""
    kinds, nrs, ms, cs, idx, io, data, do, bvec, bo, pidx, po, d = ten
    n = nrs[ci]
    P = ms[ci]
    i0, d0, b0 = io[ci], do[ci], bo[ci]
    R = np.empty((6, P))
    G = np.empty((6, P))
    S = np.empty((3, P))
    _points_gradients(e, ten, ci, R)
    Uel = _points_stress(ten, ci, R, G, S)
    if energy_only:
        return Uel
    _points_forces(ten, ci, G, F)
    if not want_k:
        return Uel
    # exact tangent sum_p w_p J_p^T C J_p + A_p^T (S_p ⊗ I) A_p as one product U^T V
    nd = 2 * d
    nrow = 3 + nd
    J = np.empty((3, n))
    U = np.empty((P * nrow, n))
    V = np.empty((P * nrow, n))
    for p in range(P):
        base = d0 + p * nd * n
        ww = bvec[b0 + 18 + 4 * p + 3]
        s0, s1, s2 = S[0, p], S[1, p], S[2, p]
        # J rows: dE_0 = r_x.A_x, dE_1 = r_y.A_y, dE_2 = r_y.A_x + r_x.A_y
        J[:, :] = 0.0
        for i in range(d):
            ax = base + i * n
            ay = base + (d + i) * n
            rx, ry = R[i, p], R[d + i, p]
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
        # sig = 1/2 U4 : S over the packed pairs of the symmetric S (U4pp, tensor_arrays)
        wk = np.empty(2 * npk)                  # one allocation: Sp, sig
        Sp = wk[:npk]
        sig = wk[npk:]
        q = 0
        for a in range(nr):
            for b in range(a, nr):
                Sp[q] = S[a * nr + b]
                q += 1
        o = d0 + 2 * npk * nn
        U4pp = data[o:o + npk * npk].reshape((npk, npk))
        for p in range(npk):
            row = U4pp[p]
            acc = 0.0
            for q in range(npk):
                acc += row[q] * Sp[q]
            sig[p] = 0.5 * acc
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
        nn = nr * nr
        wk = np.empty(nr * d + 2 * nn + max(ms[ci], 1))     # one allocation: Y, S, Sig, eps
        Y = wk[:nr * d].reshape((nr, d))
        S = wk[nr * d:nr * d + nn]
        Sig = wk[nr * d + nn:nr * d + 2 * nn].reshape((nr, nr))
        eps = wk[nr * d + 2 * nn:]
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
        npk = nr * (nr + 1) // 2 if kinds[ci] == 0 else 0
        kz = np.zeros(nd * nd + npk * nd)       # one allocation: Km, Zh
        Km = kz[:nd * nd].reshape((nd, nd))
        if kinds[ci] == 0:
            M = npk * nr
            U4T = data[d0 + npk * nn:d0 + 2 * npk * nn].reshape((nr, M))
            # Zh[p, (c, j)] = sum_e Y[e, j] U4[p, c, e] (p: the packed pair a <= b): long
            # row combinations of U4T (other dim: through ZhT[j, (p, c)])
            ZhT = np.zeros((d, M if d != 3 else 0))
            zf = kz[nd * nd:]
            Zh = zf.reshape((npk, nd))          # rows p, columns (c, j)
            e_ = 0
            while d == 3 and e_ < nr:           # spatial: four rows per pass (zero-padded)
                ua, ub, uc, ud = (U4T[e_], U4T[min(e_ + 1, nr - 1)], U4T[min(e_ + 2, nr - 1)],
                                  U4T[min(e_ + 3, nr - 1)])
                ya0, ya1, ya2 = Y[e_, 0], Y[e_, 1], Y[e_, 2]
                yb0 = yb1 = yb2 = yc0 = yc1 = yc2 = yd0 = yd1 = yd2 = 0.0
                if e_ + 1 < nr:
                    yb0, yb1, yb2 = Y[e_ + 1, 0], Y[e_ + 1, 1], Y[e_ + 1, 2]
                if e_ + 2 < nr:
                    yc0, yc1, yc2 = Y[e_ + 2, 0], Y[e_ + 2, 1], Y[e_ + 2, 2]
                if e_ + 3 < nr:
                    yd0, yd1, yd2 = Y[e_ + 3, 0], Y[e_ + 3, 1], Y[e_ + 3, 2]
                for x in range(M):
                    a_, b_, c_, d_ = ua[x], ub[x], uc[x], ud[x]
                    zf[3 * x] += ya0 * a_ + yb0 * b_ + yc0 * c_ + yd0 * d_
                    zf[3 * x + 1] += ya1 * a_ + yb1 * b_ + yc1 * c_ + yd1 * d_
                    zf[3 * x + 2] += ya2 * a_ + yb2 * b_ + yc2 * c_ + yd2 * d_
                e_ += 4
            for e_ in range(nr if d != 3 else 0):
                u = U4T[e_]
                for j in range(d):
                    zj = ZhT[j]
                    y = Y[e_, j]
                    for x in range(M):
                        zj[x] += y * u[x]
            for p in range(npk if d != 3 else 0):
                for c in range(nr):
                    for j in range(d):
                        Zh[p, c * d + j] = ZhT[j, p * nr + c]
            # Km[(a, i), (c, j)] = sum_b Y[b, i] Zh[p(a, b), (c, j)] (other dim: every
            # packed pair p = (a, b) serves row block a (with Y[b]) and b (with Y[a]))
            for a in range(nr if d == 3 else 0):      # spatial: four b per pass
                k0, k1, k2 = Km[3 * a], Km[3 * a + 1], Km[3 * a + 2]
                b = 0
                while b < nr:
                    za = Zh[pidx[p0 + a * nr + b]]
                    zb = Zh[pidx[p0 + a * nr + min(b + 1, nr - 1)]]
                    zc = Zh[pidx[p0 + a * nr + min(b + 2, nr - 1)]]
                    zd = Zh[pidx[p0 + a * nr + min(b + 3, nr - 1)]]
                    ya0, ya1, ya2 = Y[b, 0], Y[b, 1], Y[b, 2]
                    yb0 = yb1 = yb2 = yc0 = yc1 = yc2 = yd0 = yd1 = yd2 = 0.0
                    if b + 1 < nr:
                        yb0, yb1, yb2 = Y[b + 1, 0], Y[b + 1, 1], Y[b + 1, 2]
                    if b + 2 < nr:
                        yc0, yc1, yc2 = Y[b + 2, 0], Y[b + 2, 1], Y[b + 2, 2]
                    if b + 3 < nr:
                        yd0, yd1, yd2 = Y[b + 3, 0], Y[b + 3, 1], Y[b + 3, 2]
                    for x in range(nd):
                        a_, b_, c_, d_ = za[x], zb[x], zc[x], zd[x]
                        k0[x] += ya0 * a_ + yb0 * b_ + yc0 * c_ + yd0 * d_
                        k1[x] += ya1 * a_ + yb1 * b_ + yc1 * c_ + yd1 * d_
                        k2[x] += ya2 * a_ + yb2 * b_ + yc2 * c_ + yd2 * d_
                    b += 4
            for a in range(nr if d != 3 else 0):
                for b in range(a, nr):
                    zr = Zh[pidx[p0 + a * nr + b]]
                    for i in range(d):
                        ra = Km[a * d + i]
                        y = Y[b, i]
                        for x in range(nd):
                            ra[x] += y * zr[x]
                    if b != a:
                        for i in range(d):
                            rb = Km[b * d + i]
                            y = Y[a, i]
                            for x in range(nd):
                                rb[x] += y * zr[x]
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
        # symmetrised into the band: each pair (r, c >= r) once, written to both halves
        hs = 0.5 * scale
        g0 = idx[i0]
        contiguous = bw >= nd - 1
        for r in range(nd):
            if idx[i0 + r] != g0 + r:
                contiguous = False
        if contiguous:                  # one block of coordinates: whole rows of the band
            for r in range(nd):
                Km[r, r] *= scale
                for c in range(r + 1, nd):
                    v = hs * (Km[r, c] + Km[c, r])
                    Km[r, c] = v
                    Km[c, r] = v
            for r in range(nd):
                row = Ab[g0 + r, bw - r:bw - r + nd]
                kr = Km[r]
                for c in range(nd):
                    row[c] += kr[c]
            continue
        for r in range(nd):
            gr = idx[i0 + r]
            for c in range(r, nd):
                v = hs * (Km[r, c] + Km[c, r])
                gc = idx[i0 + c]
                Ab[gr, bw + gc - gr] += v
                if c != r:
                    Ab[gc, bw + gr - gc] += v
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
