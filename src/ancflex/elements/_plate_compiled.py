"""Experimental numba kernel for the plate's membrane force and tangent (issue 2).

One fused pass per element (``prange`` over elements): gradients ``r_x, r_y`` at the
``n x n`` Gauss points, Green-Lagrange strains and membrane forces, the force ``Q`` (16 x 3)
and the 48 x 48 tangent

    K_(ai)(bj) = sum_g sum_(alpha beta) N_(a,alpha) N_(b,beta) H^(alpha beta)_ij(g)

by sum factorisation over the tensor Gauss grid (``y`` sum first, then ``x``), with the
symmetry ``K_ab = K_ba^T`` used for the ``x`` sum (only rows ``ax <= bx`` are computed).
The element tangent lives in the layout ``L[(ax bx), ij, (ay by)]`` (2304 entries).

Two assembly variants, both adding into a CSR ``data`` array through a per-element slot map
``slot[e, k]`` (CSR slot of local entry ``k``):

* ``buffer``: the parallel kernel writes ``(nel, 2304)`` blocks, a serial numba loop scatters;
* ``fused``: elements are colored so that no two elements of a color share a node; each
  color is a ``prange`` whose iterations add straight into ``data`` (no intermediate array).

Import this module only when numba is installed (``HAVE_NUMBA`` says whether it is).

Status: ``_element``/``_kernel_*`` are the first experiment (kept for the benchmark);
:class:`SymmetricPlateKernel` (below) is the adopted kernel: ``Model`` uses it for plate
groups when numba is installed (``Model.compiled_kernels``).  First experiment:  Measured (benchmarks/bench_plate_compiled.py,
numba 0.68.1, 2 shared vCPUs): assembled 1.7-2.0x faster than numpy at 16x16 ... 64x64 on one
thread (~26-32 vs ~49 us/el), no gain from a second thread; below the 2x adoption bar.
"""
from __future__ import annotations

import numpy as np

try:
    from numba import njit, prange
    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised when numba is absent
    HAVE_NUMBA = False

__all__ = ["HAVE_NUMBA", "CompiledPlateKernel", "SymmetricPlateKernel", "element_coloring"]


def element_coloring(conn: np.ndarray) -> list[np.ndarray]:
    """Greedy coloring of elements: no two elements of a color share a scalar coordinate."""
    conn = np.asarray(conn)
    nel = conn.shape[0]
    color = -np.ones(nel, dtype=np.int64)
    used_by_node: dict[int, set] = {}
    for e in range(nel):
        taken = set()
        for s in conn[e]:
            taken |= used_by_node.get(int(s), set())
        c = 0
        while c in taken:
            c += 1
        color[e] = c
        for s in conn[e]:
            used_by_node.setdefault(int(s), set()).add(c)
    return [np.flatnonzero(color == c).astype(np.int64) for c in range(color.max() + 1)] if nel else []


if HAVE_NUMBA:

    @njit(cache=True, fastmath=False)
    def _element(e, X, grp, Dx, Dy, W, TY, TX, G0, cv, Qe, L):
        """Force ``Qe`` (16, 3) and tangent ``L`` (16, 144) of element ``e``."""
        t = grp[e]
        n = TY.shape[2]
        ng = n * n
        c11, c12, c22, c33 = cv[0], cv[1], cv[2], cv[3]
        R = np.zeros((2, ng, 3))
        for g in range(ng):
            for a in range(16):
                dx = Dx[t, g, a]
                dy = Dy[t, g, a]
                for i in range(3):
                    R[0, g, i] += dx * X[e, a, i]
                    R[1, g, i] += dy * X[e, a, i]
        # strains, membrane forces, weighted stress-gradient products P and the H tensors
        P = np.empty((2, ng, 3))
        H = np.empty((4, ng, 9))
        for g in range(ng):
            w = W[t, g]
            gxx = R[0, g, 0] * R[0, g, 0] + R[0, g, 1] * R[0, g, 1] + R[0, g, 2] * R[0, g, 2]
            gyy = R[1, g, 0] * R[1, g, 0] + R[1, g, 1] * R[1, g, 1] + R[1, g, 2] * R[1, g, 2]
            gxy = R[0, g, 0] * R[1, g, 0] + R[0, g, 1] * R[1, g, 1] + R[0, g, 2] * R[1, g, 2]
            e1 = 0.5 * (gxx - G0[e, g, 0, 0])
            e2 = 0.5 * (gyy - G0[e, g, 1, 1])
            e3 = gxy - G0[e, g, 0, 1]
            n1 = (c11 * e1 + c12 * e2) * w
            n2 = (c12 * e1 + c22 * e2) * w
            n3 = (c33 * e3) * w
            for i in range(3):
                P[0, g, i] = n1 * R[0, g, i] + n3 * R[1, g, i]
                P[1, g, i] = n3 * R[0, g, i] + n2 * R[1, g, i]
            for i in range(3):
                xi = R[0, g, i] * w
                yi = R[1, g, i] * w
                for j in range(3):
                    xj = R[0, g, j]
                    yj = R[1, g, j]
                    k = 3 * i + j
                    H[0, g, k] = c11 * xi * xj + c33 * yi * yj
                    H[1, g, k] = c12 * xi * yj + c33 * yi * xj
                    H[2, g, k] = c33 * xi * yj + c12 * yi * xj
                    H[3, g, k] = c33 * xi * xj + c22 * yi * yj
            for i in range(3):
                k = 4 * i
                H[0, g, k] += n1
                H[1, g, k] += n3
                H[2, g, k] += n3
                H[3, g, k] += n2
        for a in range(16):
            for i in range(3):
                Qe[a, i] = 0.0
        for g in range(ng):
            for a in range(16):
                dx = Dx[t, g, a]
                dy = Dy[t, g, a]
                for i in range(3):
                    Qe[a, i] += dx * P[0, g, i] + dy * P[1, g, i]
        # y sum: Z[p gx, ij*16 + (ay by)] = sum_gy H[p, gx gy, ij] TY[p, gy, (ay by)]
        Z = np.zeros((4 * n, 144))
        for p in range(4):
            for gx in range(n):
                Zr = Z[p * n + gx]
                for gy in range(n):
                    Hg = H[p, gx * n + gy]
                    ty = TY[t, p, gy]
                    for ij in range(9):
                        h = Hg[ij]
                        o = ij * 16
                        for s in range(16):
                            Zr[o + s] += h * ty[s]
        # x sum for rows ax <= bx: L[(ax bx), :] = sum_(p gx) TX[(ax bx), p gx] Z[p gx, :]
        for ax in range(4):
            for bx in range(ax, 4):
                row = ax * 4 + bx
                Lr = L[row]
                tx = TX[t, row]
                for k in range(144):
                    Lr[k] = 0.0
                for r in range(4 * n):
                    c = tx[r]
                    Zr = Z[r]
                    for k in range(144):
                        Lr[k] += c * Zr[k]
        # mirror: L[(bx ax), (j i), (by ay)] = L[(ax bx), (i j), (ay by)]
        for ax in range(4):
            for bx in range(ax + 1, 4):
                src = ax * 4 + bx
                dst = bx * 4 + ax
                for i in range(3):
                    for j in range(3):
                        for ay in range(4):
                            for by in range(4):
                                L[dst, (3 * j + i) * 16 + by * 4 + ay] = L[src, (3 * i + j) * 16 + ay * 4 + by]

    @njit(cache=True, parallel=True, fastmath=False)
    def _kernel_buffer(X, grp, Dx, Dy, W, TY, TX, G0, cv, Q, K):
        """Parallel: Q (nel, 16, 3), K (nel, 16, 144)."""
        for e in prange(X.shape[0]):
            _element(e, X, grp, Dx, Dy, W, TY, TX, G0, cv, Q[e], K[e])

    @njit(cache=True, fastmath=False)
    def _scatter(K, slot, data, Q, conn, Qg):
        """Serial: data[slot[e, k]] += K[e, k]; Qg[conn[e, a]] += Q[e, a]."""
        nel = K.shape[0]
        for e in range(nel):
            for k in range(K.shape[1]):
                data[slot[e, k]] += K[e, k]
            for a in range(16):
                c = conn[e, a]
                for i in range(3):
                    Qg[c, i] += Q[e, a, i]

    @njit(cache=True, parallel=True, fastmath=False)
    def _kernel_fused(X, grp, Dx, Dy, W, TY, TX, G0, cv, colors, starts, slot, data, conn, Qg):
        """Colored, parallel within a color; adds straight into ``data`` and ``Qg``."""
        for c in range(starts.size - 1):
            lo = starts[c]
            for m in prange(starts[c + 1] - lo):
                e = colors[lo + m]
                Qe = np.empty((16, 3))
                L = np.empty((16, 144))
                _element(e, X, grp, Dx, Dy, W, TY, TX, G0, cv, Qe, L)
                for r in range(16):
                    for k in range(144):
                        data[slot[e, r * 144 + k]] += L[r, k]
                for a in range(16):
                    s = conn[e, a]
                    for i in range(3):
                        Qg[s, i] += Qe[a, i]


def local_to_block_index() -> np.ndarray:
    """For each local entry ``(ax bx, ij, ay by)`` its flat index in a (16, 16, 3, 3) block."""
    from .plate import KIND_SLOPES, NODE_CORNERS
    A = np.empty((4, 4), dtype=np.int64)       # (ax, ay) -> shape function a (node-major)
    a = 0
    for ix, iy in NODE_CORNERS:
        for sx, sy in KIND_SLOPES:
            A[2 * ix + sx, 2 * iy + sy] = a
            a += 1
    out = np.empty((16, 9, 16), dtype=np.int64)
    for ax in range(4):
        for bx in range(4):
            for ij in range(9):
                for ay in range(4):
                    for by in range(4):
                        out[ax * 4 + bx, ij, ay * 4 + by] = (A[ax, ay] * 16 + A[bx, by]) * 9 + ij
    return out.ravel()


class CompiledPlateKernel:
    """Tables of a :class:`~ancflex.elements.plate.Plate` packed for the numba kernels."""

    def __init__(self, plate):
        if not HAVE_NUMBA:
            raise ImportError("numba is not installed: pip install 'ancflex[fast]'")
        T0 = plate._tables[0]
        n = T0.n
        ng = n * n
        self.nel = plate.nel
        self.grp = np.ascontiguousarray(plate._group, dtype=np.int64)
        nt = len(plate._tables)
        self.Dx = np.empty((nt, ng, 16))
        self.Dy = np.empty((nt, ng, 16))
        self.W = np.empty((nt, ng))
        self.TY = np.empty((nt, 4, n, 16))
        self.TX = np.empty((nt, 16, 4 * n))
        for k, T in enumerate(plate._tables):
            self.Dx[k] = T.Dn2[:ng]
            self.Dy[k] = T.Dn2[ng:]
            self.W[k] = T.W
            self.TY[k] = T.TYt.transpose(0, 2, 1)
            self.TX[k] = T.TXf
        self.G0 = np.ascontiguousarray(plate._G0)
        C = plate.C
        self.cv = np.array([C[0, 0], C[0, 1], C[1, 1], C[2, 2]])
        self.local_index = local_to_block_index()

    # -- element level ---------------------------------------------------------------------
    def force_and_local_tangent(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``Q`` (nel, 16, 3) and the tangent in the local layout (nel, 2304)."""
        X = np.ascontiguousarray(X, dtype=float)
        Q = np.empty((self.nel, 16, 3))
        K = np.empty((self.nel, 16, 144))
        _kernel_buffer(X, self.grp, self.Dx, self.Dy, self.W, self.TY, self.TX, self.G0, self.cv, Q, K)
        return Q, K.reshape(self.nel, 2304)

    def force_and_tangent_blocks(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``Q`` and the tangent as (nel, 16, 16, 3, 3) blocks (for checks; reorders a copy)."""
        Q, K = self.force_and_local_tangent(X)
        B = np.empty((self.nel, 2304))
        B[:, self.local_index] = K
        return Q, B.reshape(self.nel, 16, 16, 3, 3)

    # -- assembly ----------------------------------------------------------------------------
    def slot_map(self, block_slot: np.ndarray) -> np.ndarray:
        """Per-element CSR slots of the local layout from the slots of the (nel, 16, 16, 3, 3)
        block layout."""
        return np.ascontiguousarray(block_slot.reshape(self.nel, 2304)[:, self.local_index], dtype=np.int64)

    def set_assembly(self, block_slot: np.ndarray, conn: np.ndarray) -> None:
        self.slot = self.slot_map(block_slot)
        self.conn = np.ascontiguousarray(conn, dtype=np.int64)
        cols = element_coloring(self.conn)
        self.colors = np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64)
        self.starts = np.cumsum([0] + [c.size for c in cols]).astype(np.int64)

    def assemble_buffer(self, X: np.ndarray, data: np.ndarray, Qg: np.ndarray) -> None:
        """Adds the tangent into ``data`` and the force into ``Qg`` (nscalar, 3): parallel
        element kernel into a (nel, 2304) buffer, then a serial scatter."""
        Q, K = self.force_and_local_tangent(X)
        _scatter(K, self.slot, data, Q, self.conn, Qg)

    def assemble_fused(self, X: np.ndarray, data: np.ndarray, Qg: np.ndarray) -> None:
        """As :meth:`assemble_buffer`, colored, adding straight into ``data`` and ``Qg``."""
        X = np.ascontiguousarray(X, dtype=float)
        _kernel_fused(X, self.grp, self.Dx, self.Dy, self.W, self.TY, self.TX, self.G0, self.cv,
                      self.colors, self.starts, self.slot, data, self.conn, Qg)


# --------------------------------------------------------------------------------------------
# Adopted kernel: the pair symmetries of the sum factorisation, serial, fused with the scatter
#
# With N_(a,alpha) = hx^alpha_ax(x) hy^alpha_ay(y) the tangent is K = K^xx + K^yy + K^xy + K^yx,
# K^(alpha beta)_(ai)(bj) = sum_g N_(a,alpha) N_(b,beta) H^(alpha beta)_ij(g).  Three symmetries
# cut the work of the y and x sums from ~93k to ~38k multiply-adds per element:
#
# * H^xx, H^yy are symmetric 3 x 3 (6 entries), and their y and x tables hy_ay hy_by,
#   hx'_ax hx'_bx (xx) and hy'_ay hy'_by, hx_ax hx_bx (yy) are symmetric in (ay, by), (ax, bx):
#   K^xx, K^yy have 10 x 10 x 6 distinct entries;
# * H^yx = (H^xy)^T, so K^yx_(ai)(bj) = K^xy_(bj)(ai): only K^xy is summed.
# --------------------------------------------------------------------------------------------

def _sym_tables(plate):
    """Per element-size group ``t``: transposed shape-derivative tables ``DxT, DyT`` (t, 16,
    ng), weights, y tables (t, gy, 10 | 16) and x tables (t, gx, 10 | 16) of the pairs."""
    from ._hermite import gauss_legendre, hermite
    pairs = [(a, b) for a in range(4) for b in range(a, 4)]
    nt = len(plate._tables)
    n = plate.quadrature
    x, _ = gauss_legendre(n)
    ng = n * n
    DxT = np.empty((nt, 16, ng))
    DyT = np.empty((nt, 16, ng))
    W = np.empty((nt, ng))
    TYs = np.empty((nt, n, 10))
    TYd = np.empty((nt, n, 10))
    TYm = np.empty((nt, n, 16))
    TXs = np.empty((nt, n, 10))
    TXd = np.empty((nt, n, 10))
    TXm = np.empty((nt, n, 16))
    for k, (a, b) in enumerate(plate._sizes):
        T = plate._tables[k]
        DxT[k] = T.Dn2[:ng].T
        DyT[k] = T.Dn2[ng:].T
        W[k] = T.W
        Hx, Hx_x, _ = hermite(x, a)
        Hy, Hy_y, _ = hermite(x, b)
        for s, (p, r) in enumerate(pairs):
            TYs[k, :, s] = Hy[:, p] * Hy[:, r]         # xx: hy hy
            TYd[k, :, s] = Hy_y[:, p] * Hy_y[:, r]     # yy: hy' hy'
            TXs[k, :, s] = Hx_x[:, p] * Hx_x[:, r]     # xx: hx' hx'
            TXd[k, :, s] = Hx[:, p] * Hx[:, r]         # yy: hx hx
        for p in range(4):
            for r in range(4):
                TYm[k, :, 4 * p + r] = Hy[:, p] * Hy_y[:, r]      # xy: hy_ay hy'_by
                TXm[k, :, 4 * p + r] = Hx_x[:, p] * Hx[:, r]      # xy: hx'_ax hx_bx
    return (np.ascontiguousarray(DxT), np.ascontiguousarray(DyT), W,
            TYs, TYd, TYm, TXs, TXd, TXm)


def _combine_maps() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every local entry ``o = (ax bx) * 144 + (3 i + j) * 16 + (ay by)`` (the layout of
    :func:`local_to_block_index`): its index in ``Ks`` (10, 6, 10) and the two in ``Km``
    (16, 9, 16) whose sum is the tangent: ``K^xx+yy(a, b) + K^xy(a, b) + K^xy(b, a)^T``."""
    sym4 = np.empty((4, 4), dtype=np.int64)
    k = 0
    for a in range(4):
        for b in range(a, 4):
            sym4[a, b] = sym4[b, a] = k
            k += 1
    sym3 = np.array([[0, 1, 2], [1, 3, 4], [2, 4, 5]])
    i_s = np.empty(2304, dtype=np.int64)
    i_m = np.empty(2304, dtype=np.int64)
    i_t = np.empty(2304, dtype=np.int64)
    for ax in range(4):
        for bx in range(4):
            for i in range(3):
                for j in range(3):
                    for ay in range(4):
                        for by in range(4):
                            o = (4 * ax + bx) * 144 + (3 * i + j) * 16 + 4 * ay + by
                            i_s[o] = (sym4[ax, bx] * 6 + sym3[i, j]) * 10 + sym4[ay, by]
                            i_m[o] = ((4 * ax + bx) * 9 + 3 * i + j) * 16 + 4 * ay + by
                            i_t[o] = ((4 * bx + ax) * 9 + 3 * j + i) * 16 + 4 * by + ay
    return i_s, i_m, i_t


if HAVE_NUMBA:

    # reassociation lets LLVM vectorise the sums over Gauss points; no 'nnan'/'ninf', so
    # NaN and inf still propagate to the integrator's finiteness checks
    _FM = {"reassoc", "contract"}

    @njit(cache=True, fastmath=_FM)
    def _element_sym(e, X, grp, DxT, DyT, W, TYs, TYd, TYm, TXs, TXd, TXm, G0, cv, Qe, Ks, Km):
        """Force ``Qe`` (16, 3) and the tangent parts ``Ks`` (600: K^xx + K^yy over the
        symmetric index pairs) and ``Km`` (2304: K^xy) of element ``e``."""
        t = grp[e]
        n = TYs.shape[1]
        ng = n * n
        c11, c12, c22, c33 = cv[0], cv[1], cv[2], cv[3]
        Rx = np.zeros((3, ng))
        Ry = np.zeros((3, ng))
        for a in range(16):
            for i in range(3):
                xa = X[e, a, i]
                for g in range(ng):
                    Rx[i, g] += xa * DxT[t, a, g]
                    Ry[i, g] += xa * DyT[t, a, g]
        Px = np.empty((3, ng))
        Py = np.empty((3, ng))
        Hs = np.empty((ng, 6))      # xx, symmetric: 00 01 02 11 12 22
        Hd = np.empty((ng, 6))      # yy
        Hm = np.empty((ng, 9))      # xy
        for g in range(ng):
            w = W[t, g]
            x0, x1, x2 = Rx[0, g], Rx[1, g], Rx[2, g]
            y0, y1, y2 = Ry[0, g], Ry[1, g], Ry[2, g]
            e1 = 0.5 * (x0 * x0 + x1 * x1 + x2 * x2 - G0[e, g, 0, 0])
            e2 = 0.5 * (y0 * y0 + y1 * y1 + y2 * y2 - G0[e, g, 1, 1])
            e3 = x0 * y0 + x1 * y1 + x2 * y2 - G0[e, g, 0, 1]
            n1 = (c11 * e1 + c12 * e2) * w
            n2 = (c12 * e1 + c22 * e2) * w
            n3 = (c33 * e3) * w
            s = 0
            for i in range(3):
                xi = Rx[i, g]
                yi = Ry[i, g]
                Px[i, g] = n1 * xi + n3 * yi
                Py[i, g] = n3 * xi + n2 * yi
                xw = xi * w
                yw = yi * w
                for j in range(3):
                    xj = Rx[j, g]
                    yj = Ry[j, g]
                    Hm[g, 3 * i + j] = c12 * xw * yj + c33 * yw * xj
                    if j >= i:
                        Hs[g, s] = c11 * xw * xj + c33 * yw * yj
                        Hd[g, s] = c33 * xw * xj + c22 * yw * yj
                        s += 1
            Hs[g, 0] += n1
            Hs[g, 3] += n1
            Hs[g, 5] += n1
            Hd[g, 0] += n2
            Hd[g, 3] += n2
            Hd[g, 5] += n2
            Hm[g, 0] += n3
            Hm[g, 4] += n3
            Hm[g, 8] += n3
        for a in range(16):
            for i in range(3):
                acc = 0.0
                for g in range(ng):
                    acc += DxT[t, a, g] * Px[i, g] + DyT[t, a, g] * Py[i, g]
                Qe[a, i] = acc
        # y sums: Z*[gx, s, k] (s: ij, k: (ay by))
        Zs = np.zeros((n, 60))
        Zd = np.zeros((n, 60))
        Zm = np.zeros((n, 144))
        for gx in range(n):
            for gy in range(n):
                g = gx * n + gy
                for s in range(6):
                    hs = Hs[g, s]
                    hd = Hd[g, s]
                    for k in range(10):
                        Zs[gx, 10 * s + k] += hs * TYs[t, gy, k]
                        Zd[gx, 10 * s + k] += hd * TYd[t, gy, k]
                for s in range(9):
                    hm = Hm[g, s]
                    for k in range(16):
                        Zm[gx, 16 * s + k] += hm * TYm[t, gy, k]
        # x sums: Ks[kx, s, ky], Km[kx, s, ky]
        for r in range(600):
            Ks[r] = 0.0
        for r in range(2304):
            Km[r] = 0.0
        for gx in range(n):
            for kx in range(10):
                cs = TXs[t, gx, kx]
                cd = TXd[t, gx, kx]
                o = 60 * kx
                for r in range(60):
                    Ks[o + r] += cs * Zs[gx, r] + cd * Zd[gx, r]
            for kx in range(16):
                cm = TXm[t, gx, kx]
                o = 144 * kx
                for r in range(144):
                    Km[o + r] += cm * Zm[gx, r]

    @njit(cache=True, fastmath=_FM)
    def _assemble_sym(X, grp, DxT, DyT, W, TYs, TYd, TYm, TXs, TXd, TXm, G0, cv, i_s, i_m, i_t,
                      slot, data, conn, Qg):
        """Serial: every element's force into ``Qg`` and tangent into ``data`` at ``slot``."""
        Qe = np.empty((16, 3))
        Ks = np.empty(600)
        Km = np.empty(2304)
        for e in range(X.shape[0]):
            _element_sym(e, X, grp, DxT, DyT, W, TYs, TYd, TYm, TXs, TXd, TXm, G0, cv, Qe, Ks, Km)
            for o in range(2304):
                data[slot[e, o]] += Ks[i_s[o]] + Km[i_m[o]] + Km[i_t[o]]
            for a in range(16):
                s = conn[e, a]
                for i in range(3):
                    Qg[s, i] += Qe[a, i]

    @njit(cache=True, fastmath=_FM)
    def _kernel_sym(X, grp, DxT, DyT, W, TYs, TYd, TYm, TXs, TXd, TXm, G0, cv, i_s, i_m, i_t,
                    Q, K):
        Ks = np.empty(600)
        Km = np.empty(2304)
        for e in range(X.shape[0]):
            _element_sym(e, X, grp, DxT, DyT, W, TYs, TYd, TYm, TXs, TXd, TXm, G0, cv, Q[e], Ks, Km)
            for o in range(2304):
                K[e, o] = Ks[i_s[o]] + Km[i_m[o]] + Km[i_t[o]]


    @njit(cache=True, fastmath=_FM)
    def _force_sym(X, grp, DxT, DyT, W, G0, cv, conn, Qg):
        """Serial: every element's membrane force ``Q_eps`` into ``Qg`` (nscalar, 3)."""
        ng = DxT.shape[2]
        c11, c12, c22, c33 = cv[0], cv[1], cv[2], cv[3]
        Rx = np.empty((3, ng))
        Ry = np.empty((3, ng))
        Px = np.empty((3, ng))
        Py = np.empty((3, ng))
        for e in range(X.shape[0]):
            t = grp[e]
            Rx[:] = 0.0
            Ry[:] = 0.0
            for a in range(16):
                for i in range(3):
                    xa = X[e, a, i]
                    for g in range(ng):
                        Rx[i, g] += xa * DxT[t, a, g]
                        Ry[i, g] += xa * DyT[t, a, g]
            for g in range(ng):
                w = W[t, g]
                x0, x1, x2 = Rx[0, g], Rx[1, g], Rx[2, g]
                y0, y1, y2 = Ry[0, g], Ry[1, g], Ry[2, g]
                e1 = 0.5 * (x0 * x0 + x1 * x1 + x2 * x2 - G0[e, g, 0, 0])
                e2 = 0.5 * (y0 * y0 + y1 * y1 + y2 * y2 - G0[e, g, 1, 1])
                e3 = x0 * y0 + x1 * y1 + x2 * y2 - G0[e, g, 0, 1]
                n1 = (c11 * e1 + c12 * e2) * w
                n2 = (c12 * e1 + c22 * e2) * w
                n3 = (c33 * e3) * w
                for i in range(3):
                    Px[i, g] = n1 * Rx[i, g] + n3 * Ry[i, g]
                    Py[i, g] = n3 * Rx[i, g] + n2 * Ry[i, g]
            for a in range(16):
                c = conn[e, a]
                for i in range(3):
                    acc = 0.0
                    for g in range(ng):
                        acc += DxT[t, a, g] * Px[i, g] + DyT[t, a, g] * Py[i, g]
                    Qg[c, i] += acc


class SymmetricPlateKernel(CompiledPlateKernel):
    """The adopted compiled kernel (see the comment above ``_sym_tables``): serial, fused
    with the scatter into the data of the model's tangent."""

    def __init__(self, plate):
        super().__init__(plate)
        self.sym_tables = _sym_tables(plate)
        self.maps = _combine_maps()

    def force_and_local_tangent(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X = np.ascontiguousarray(X, dtype=float)
        Q = np.empty((self.nel, 16, 3))
        K = np.empty((self.nel, 2304))
        _kernel_sym(X, self.grp, *self.sym_tables, self.G0, self.cv, *self.maps, Q, K)
        return Q, K

    def slot_map(self, block_slot: np.ndarray) -> np.ndarray:
        """As :meth:`CompiledPlateKernel.slot_map`, int32 when the slots fit (half the memory
        traffic of the scatter on large meshes)."""
        slot = super().slot_map(block_slot)
        return slot.astype(np.int32) if slot.size and slot.max() < 2**31 - 1 else slot

    def set_assembly(self, block_slot: np.ndarray, conn: np.ndarray) -> None:
        self.slot = self.slot_map(block_slot)
        self.conn = np.ascontiguousarray(conn, dtype=np.int64)

    def assemble(self, X: np.ndarray, data: np.ndarray, Qg: np.ndarray,
                 slot: np.ndarray | None = None) -> None:
        """Adds every element's tangent into ``data`` at ``slot`` (default: the one of
        :meth:`set_assembly`; shape (nel, 2304), from :meth:`slot_map`) and its force into
        ``Qg`` (nscalar, 3)."""
        X = np.ascontiguousarray(X, dtype=float)
        _assemble_sym(X, self.grp, *self.sym_tables, self.G0, self.cv, *self.maps,
                      self.slot if slot is None else slot, data, self.conn, Qg)

    def add_force(self, X: np.ndarray, Qg: np.ndarray) -> None:
        """Adds every element's membrane force into ``Qg`` (nscalar, 3) (needs
        :meth:`set_assembly` for the connectivity)."""
        X = np.ascontiguousarray(X, dtype=float)
        DxT, DyT, W = self.sym_tables[:3]
        _force_sym(X, self.grp, DxT, DyT, W, self.G0, self.cv, self.conn, Qg)
