"""Compiled (numba) cable kernels for the compiled integrator path (``ancflex.integrate._compiled``).

The same Green-Lagrange axial energy as :class:`~ancflex.elements.cable.Cable` (pointwise or
element-mean strain), evaluated element by element straight into the global force vector and
the banded iteration matrix, without temporary arrays.  The constant bending part ``K_c`` is
not here: it is one of the constant matrices of the compiled system.

Band storage (used throughout the compiled path): ``Ab[i, bw + j - i] = A[i, j]`` for
``|i - j| <= bw``, shape ``(n, 2 bw + 1)``.

Data of all cable groups of a model, stacked over elements (:func:`cable_arrays`):

* ``dofs`` (nel, 4 dim): global coordinate of element entry ``(a, i)`` at ``a * dim + i``,
* ``Hx`` (nel, ng, 4): shape-function derivatives at the Gauss points,
* ``cw`` (nel, ng) ``EA L w_g``; ``c0`` (nel, ng) ``r0_x . r0_x``; ``wq`` (ng,) the weights,
* ``EAL`` (nel,) ``EA L``; ``mean`` (nel,) 1 for the element-mean strain;
* ``buf``: the element work arrays of :func:`cable_force_tangent` (kept with the data, so
  that a force evaluation allocates nothing; one integrator uses a description at a time).
"""
from __future__ import annotations

import numpy as np
from numba import njit


def cable_arrays(groups, model) -> tuple | None:
    """Stacked kernel data of the cable ``groups`` of ``model`` (see module docstring);
    ``None`` when they cannot be stacked (different quadratures)."""
    d = model.dim
    if not groups:
        return empty_cable_arrays(d)
    ngs = {g.family.quadrature for g in groups}
    if len(ngs) != 1:
        return None
    out = {k: [] for k in ("dofs", "Hx", "cw", "c0", "EAL", "mean")}
    wq = None
    for g in groups:
        fam = g.family
        conn = np.asarray(g.scalar_conn, dtype=np.int64)
        out["dofs"].append((conn[:, :, None] * d + np.arange(d)).reshape(conn.shape[0], 4 * d))
        out["Hx"].append(fam._Hx)
        out["cw"].append(fam._cw)
        out["c0"].append(fam._c0)
        out["EAL"].append(fam.EA * fam.L)
        out["mean"].append(np.full(fam.nel, 1 if fam.mean_axial_strain else 0, dtype=np.int64))
        wq = fam._w
    return (np.ascontiguousarray(np.concatenate(out["dofs"]), dtype=np.int64),
            np.ascontiguousarray(np.concatenate(out["Hx"]), dtype=np.float64),
            np.ascontiguousarray(np.concatenate(out["cw"]), dtype=np.float64),
            np.ascontiguousarray(np.concatenate(out["c0"]), dtype=np.float64),
            np.ascontiguousarray(wq, dtype=np.float64),
            np.ascontiguousarray(np.concatenate(out["EAL"]), dtype=np.float64),
            np.ascontiguousarray(np.concatenate(out["mean"]), dtype=np.int64),
            int(d), np.empty(_buf_size(d)))


def _buf_size(d: int) -> int:
    nd = 4 * d
    return 4 * d + d + 2 * nd + 16 + nd * nd


def empty_cable_arrays(d: int) -> tuple:
    return (np.zeros((0, 4 * d), dtype=np.int64), np.zeros((0, 1, 4)), np.zeros((0, 1)),
            np.zeros((0, 1)), np.zeros(1), np.zeros(0), np.zeros(0, dtype=np.int64), int(d),
            np.empty(_buf_size(d)))


@njit(cache=True, no_cpython_wrapper=True, inline='always')
def _planar_force(e, q, dofs, Hx, cw, c0, ng, F):
    """Force of planar element ``e`` (pointwise strain) in scalars: the same operations in
    the same order as the general loop of :func:`cable_force_tangent` (identical results),
    without its work arrays (this runs twice per Newton iteration)."""
    x0 = q[dofs[e, 0]]
    y0 = q[dofs[e, 1]]
    x1 = q[dofs[e, 2]]
    y1 = q[dofs[e, 3]]
    x2 = q[dofs[e, 4]]
    y2 = q[dofs[e, 5]]
    x3 = q[dofs[e, 6]]
    y3 = q[dofs[e, 7]]
    f0x = f0y = f1x = f1y = f2x = f2y = f3x = f3y = 0.0
    U = 0.0
    for p in range(ng):
        h0, h1, h2, h3 = Hx[e, p, 0], Hx[e, p, 1], Hx[e, p, 2], Hx[e, p, 3]
        rx = h0 * x0 + h1 * x1 + h2 * x2 + h3 * x3
        ry = h0 * y0 + h1 * y1 + h2 * y2 + h3 * y3
        rr = 0.0
        rr += rx * rx
        rr += ry * ry
        eps = 0.5 * (rr - c0[e, p])
        sp_ = cw[e, p] * eps
        U += 0.5 * sp_ * eps
        tx = sp_ * rx
        ty = sp_ * ry
        f0x += h0 * tx
        f1x += h1 * tx
        f2x += h2 * tx
        f3x += h3 * tx
        f0y += h0 * ty
        f1y += h1 * ty
        f2y += h2 * ty
        f3y += h3 * ty
    F[dofs[e, 0]] += f0x
    F[dofs[e, 1]] += f0y
    F[dofs[e, 2]] += f1x
    F[dofs[e, 3]] += f1y
    F[dofs[e, 4]] += f2x
    F[dofs[e, 5]] += f2y
    F[dofs[e, 6]] += f3x
    F[dofs[e, 7]] += f3y
    return U


@njit(cache=True, no_cpython_wrapper=True)
def cable_force_tangent(q, cab, F, Ab, bw, scale, want_k):
    """Add ``Q_nl(q)`` to ``F`` and, when ``want_k``, ``scale * K_t(q)`` to the band ``Ab``;
    returns the axial energy ``U_nl(q)`` (a by-product)."""
    dofs, Hx, cw, c0, wq, EAL, mean, d, buf = cab
    U = 0.0
    nel = dofs.shape[0]
    ng = Hx.shape[1]
    nd = 4 * d
    # the element work arrays live in the description (no allocation per evaluation)
    nk = nd * nd if want_k else 1
    X = buf[:4 * d].reshape((4, d))
    rx = buf[4 * d:5 * d]
    Qe = buf[5 * d:5 * d + nd]
    g = buf[5 * d + nd:5 * d + 2 * nd]
    G = buf[5 * d + 2 * nd:5 * d + 2 * nd + 16].reshape((4, 4))
    Ke = buf[5 * d + 2 * nd + 16:5 * d + 2 * nd + 16 + nk].reshape((nd, nd) if want_k else (1, 1))
    for e in range(nel):
        if d == 2 and not want_k and mean[e] == 0:
            U += _planar_force(e, q, dofs, Hx, cw, c0, ng, F)
            continue
        for a in range(4):
            for i in range(d):
                X[a, i] = q[dofs[e, a * d + i]]
        Qe[:] = 0.0
        if want_k:
            Ke[:, :] = 0.0
        if mean[e] == 0:
            for p in range(ng):
                h0, h1, h2, h3 = Hx[e, p, 0], Hx[e, p, 1], Hx[e, p, 2], Hx[e, p, 3]
                rr = 0.0
                for i in range(d):
                    s_ = h0 * X[0, i] + h1 * X[1, i] + h2 * X[2, i] + h3 * X[3, i]
                    rx[i] = s_
                    rr += s_ * s_
                eps = 0.5 * (rr - c0[e, p])
                sp_ = cw[e, p] * eps
                U += 0.5 * sp_ * eps
                for i in range(d):
                    tq = sp_ * rx[i]
                    Qe[i] += h0 * tq
                    Qe[d + i] += h1 * tq
                    Qe[2 * d + i] += h2 * tq
                    Qe[3 * d + i] += h3 * tq
                if want_k:
                    c = cw[e, p]
                    for a in range(4):
                        ha = Hx[e, p, a]
                        for i in range(d):
                            va = ha * rx[i]
                            for b in range(4):
                                hb = Hx[e, p, b]
                                for j in range(d):
                                    Ke[a * d + i, b * d + j] += c * va * hb * rx[j]
                                Ke[a * d + i, b * d + i] += sp_ * ha * hb
        else:
            em = 0.0
            g[:] = 0.0
            G[:, :] = 0.0
            for p in range(ng):
                rr = 0.0
                for i in range(d):
                    s_ = 0.0
                    for a in range(4):
                        s_ += Hx[e, p, a] * X[a, i]
                    rx[i] = s_
                    rr += s_ * s_
                em += wq[p] * 0.5 * (rr - c0[e, p])
                for a in range(4):
                    for i in range(d):
                        g[a * d + i] += wq[p] * Hx[e, p, a] * rx[i]
                    for b in range(4):
                        G[a, b] += wq[p] * Hx[e, p, a] * Hx[e, p, b]
            c = EAL[e]
            U += 0.5 * c * em * em
            for k in range(nd):
                Qe[k] = c * em * g[k]
            if want_k:
                for k in range(nd):
                    for l_ in range(nd):
                        Ke[k, l_] = c * g[k] * g[l_]
                for a in range(4):
                    for b in range(4):
                        for i in range(d):
                            Ke[a * d + i, b * d + i] += c * em * G[a, b]
        for k in range(nd):
            F[dofs[e, k]] += Qe[k]
        if want_k:
            for k in range(nd):
                gk = dofs[e, k]
                for l_ in range(nd):
                    gl = dofs[e, l_]
                    Ab[gk, bw + gl - gk] += scale * Ke[k, l_]
    return U


@njit(cache=True)
def cable_energy(q, cab):
    """Green-Lagrange axial energy of all stacked cable elements."""
    dofs, Hx, cw, c0, wq, EAL, mean, d = cab[:8]
    nel = dofs.shape[0]
    ng = Hx.shape[1]
    U = 0.0
    for e in range(nel):
        em = 0.0
        for p in range(ng):
            rr = 0.0
            for i in range(d):
                s_ = 0.0
                for a in range(4):
                    s_ += Hx[e, p, a] * q[dofs[e, a * d + i]]
                rr += s_ * s_
            eps = 0.5 * (rr - c0[e, p])
            if mean[e] == 0:
                U += 0.5 * cw[e, p] * eps * eps
            else:
                em += wq[p] * eps
        if mean[e] != 0:
            U += 0.5 * EAL[e] * em * em
    return U
