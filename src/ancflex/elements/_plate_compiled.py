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


def _sym4() -> np.ndarray:
    sym4 = np.empty((4, 4), dtype=np.int64)
    k = 0
    for a in range(4):
        for b in range(a, 4):
            sym4[a, b] = sym4[b, a] = k
            k += 1
    return sym4


def _combine_maps() -> tuple[np.ndarray, np.ndarray]:
    """The symmetric kernel's local layout ``o = ((4 ax + bx) 16 + 4 ay + by) 9 + 3 i + j``
    is that of ``Km`` (16, 16, 9: K^xy), so the tangent entry ``o`` is ``Ks[i_s[o]] + Km[o] +
    Km[i_t[o]]``: ``K^xx+yy(a, b) + K^xy(a, b) + K^xy(b, a)^T`` with ``Ks`` (10, 10, 6) over
    the symmetric pairs.  int16 maps (small enough to stay in L1 next to ``Ks``, ``Km``)."""
    sym4 = _sym4()
    sym3 = np.array([[0, 1, 2], [1, 3, 4], [2, 4, 5]])
    i_s = np.empty(2304, dtype=np.int16)
    i_t = np.empty(2304, dtype=np.int16)
    for ax in range(4):
        for bx in range(4):
            for ay in range(4):
                for by in range(4):
                    for i in range(3):
                        for j in range(3):
                            o = ((4 * ax + bx) * 16 + 4 * ay + by) * 9 + 3 * i + j
                            i_s[o] = (sym4[ax, bx] * 10 + sym4[ay, by]) * 6 + sym3[i, j]
                            i_t[o] = ((4 * bx + ax) * 16 + 4 * by + ay) * 9 + 3 * j + i
    return i_s, i_t


def _block_bases() -> np.ndarray:
    """``bases[a, b] = (offset in Ks, offset in Km, offset in Km transposed)`` of the 3 x 3
    block ``(a, b)`` (shape functions node-major) of the element matrix: its entry ``(i, j)``
    is ``Ks[bs + sym3(i, j)] + Km[bm + 3 i + j] + Km[bt + 3 j + i]`` (layouts of
    :func:`_combine_maps`)."""
    from .plate import KIND_SLOPES, NODE_CORNERS
    axy = [(2 * ix + sx, 2 * iy + sy) for ix, iy in NODE_CORNERS for sx, sy in KIND_SLOPES]
    sym4 = _sym4()
    out = np.empty((16, 16, 3), dtype=np.int64)
    for a in range(16):
        ax, ay = axy[a]
        for b in range(16):
            bx, by = axy[b]
            out[a, b] = ((sym4[ax, bx] * 10 + sym4[ay, by]) * 6,
                         ((4 * ax + bx) * 16 + 4 * ay + by) * 9,
                         ((4 * bx + ax) * 16 + 4 * by + ay) * 9)
    return out


def sym_local_to_block_index() -> np.ndarray:
    """For each local entry of the symmetric kernel (layout of :func:`_combine_maps`) its flat
    index in a (16, 16, 3, 3) block."""
    from .plate import KIND_SLOPES, NODE_CORNERS
    A = np.empty((4, 4), dtype=np.int64)
    a = 0
    for ix, iy in NODE_CORNERS:
        for sx, sy in KIND_SLOPES:
            A[2 * ix + sx, 2 * iy + sy] = a
            a += 1
    out = np.empty((16, 16, 9), dtype=np.int64)
    for ax in range(4):
        for bx in range(4):
            for ay in range(4):
                for by in range(4):
                    for ij in range(9):
                        out[4 * ax + bx, 4 * ay + by, ij] = (A[ax, ay] * 16 + A[bx, by]) * 9 + ij
    return out.ravel()


if HAVE_NUMBA:

    # reassociation lets LLVM vectorise the sums over Gauss points; no 'nnan'/'ninf', so
    # NaN and inf still propagate to the integrator's finiteness checks
    _FM = {"reassoc", "contract"}

    @njit(cache=True)
    def _workspace(n):
        """Work arrays of :func:`_element_sym` for ``n x n`` Gauss points (allocated once per
        assembly, not per element)."""
        ng = n * n
        return (np.empty((3, ng)), np.empty((3, ng)), np.empty((3, ng)), np.empty((3, ng)),
                np.empty((n, n * 6)), np.empty((n, n * 6)), np.empty((n, n * 9)),
                np.empty((10, n * 6)), np.empty((10, n * 6)), np.empty((16, n * 9)),
                np.empty((n, 60)), np.empty((n, 60)), np.empty((n, 144)))

    @njit(cache=True, fastmath=_FM, inline="always")
    def _acc_rows(out, Z, c, g0, nb, m):
        """``out[:m] += sum_{g in [g0, g0 + nb)} c[g] Z[g, :m]`` for ``nb <= 4``: one load and
        store of ``out`` per up to 4 products (the inner loop is vectorised)."""
        if nb == 4:
            c0, c1, c2, c3 = c[g0], c[g0 + 1], c[g0 + 2], c[g0 + 3]
            Z0, Z1, Z2, Z3 = Z[g0], Z[g0 + 1], Z[g0 + 2], Z[g0 + 3]
            for r in range(m):
                out[r] += c0 * Z0[r] + c1 * Z1[r] + c2 * Z2[r] + c3 * Z3[r]
        elif nb == 3:
            c0, c1, c2 = c[g0], c[g0 + 1], c[g0 + 2]
            Z0, Z1, Z2 = Z[g0], Z[g0 + 1], Z[g0 + 2]
            for r in range(m):
                out[r] += c0 * Z0[r] + c1 * Z1[r] + c2 * Z2[r]
        elif nb == 2:
            c0, c1 = c[g0], c[g0 + 1]
            Z0, Z1 = Z[g0], Z[g0 + 1]
            for r in range(m):
                out[r] += c0 * Z0[r] + c1 * Z1[r]
        else:
            c0 = c[g0]
            Z0 = Z[g0]
            for r in range(m):
                out[r] += c0 * Z0[r]

    @njit(cache=True, fastmath=_FM)
    def _element_sym(e, X, grp, DxT, DyT, W, TYs, TYd, TYm, TXs, TXd, TXm, G0, cv, Qe, Ks, Km,
                     ws):
        """Force ``Qe`` (16, 3) and the tangent parts ``Ks`` (600: K^xx + K^yy over the
        symmetric index pairs, layout (kx, ky, ij)) and ``Km`` (2304: K^xy, (kx, ky, ij)) of
        element ``e``.  Both sums have long contiguous inner loops (vectorised): the y sum
        runs over ``(gx, ij)`` with the y table entry broadcast, its result is transposed,
        and the x sum runs over ``(ky, ij)``."""
        Rx, Ry, Px, Py, Hs, Hd, Hm, Z1s, Z1d, Z1m, Z2s, Z2d, Z2m = ws
        t = grp[e]
        n = TYs.shape[1]
        ng = n * n
        c11, c12, c22, c33 = cv[0], cv[1], cv[2], cv[3]
        for i in range(3):
            for g in range(ng):
                Rx[i, g] = 0.0
                Ry[i, g] = 0.0
        for a in range(16):
            for i in range(3):
                xa = X[e, a, i]
                for g in range(ng):
                    Rx[i, g] += xa * DxT[t, a, g]
                    Ry[i, g] += xa * DyT[t, a, g]
        for g in range(ng):
            gx = g // n
            gy = g - gx * n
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
            o6 = gx * 6
            o9 = gx * 9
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
                    Hm[gy, o9 + 3 * i + j] = c12 * xw * yj + c33 * yw * xj
                    if j >= i:
                        Hs[gy, o6 + s] = c11 * xw * xj + c33 * yw * yj
                        Hd[gy, o6 + s] = c33 * xw * xj + c22 * yw * yj
                        s += 1
            Hs[gy, o6] += n1
            Hs[gy, o6 + 3] += n1
            Hs[gy, o6 + 5] += n1
            Hd[gy, o6] += n2
            Hd[gy, o6 + 3] += n2
            Hd[gy, o6 + 5] += n2
            Hm[gy, o9] += n3
            Hm[gy, o9 + 4] += n3
            Hm[gy, o9 + 8] += n3
        for a in range(16):
            for i in range(3):
                acc = 0.0
                for g in range(ng):
                    acc += DxT[t, a, g] * Px[i, g] + DyT[t, a, g] * Py[i, g]
                Qe[a, i] = acc
        # y sums: Z1*[ky, (gx, ij)] = sum_gy T*[gy, ky] H*[gy, (gx, ij)]
        n6 = n * 6
        n9 = n * 9
        for k in range(10):
            for r in range(n6):
                Z1s[k, r] = 0.0
                Z1d[k, r] = 0.0
        for k in range(16):
            for r in range(n9):
                Z1m[k, r] = 0.0
        # (the Gauss points in blocks of up to 4: 4 products per load and store of Z1)
        for g0 in range(0, n, 4):
            nb = min(4, n - g0)
            for k in range(10):
                _acc_rows(Z1s[k], Hs, TYs[t, :, k], g0, nb, n6)
                _acc_rows(Z1d[k], Hd, TYd[t, :, k], g0, nb, n6)
            for k in range(16):
                _acc_rows(Z1m[k], Hm, TYm[t, :, k], g0, nb, n9)
        # transpose to Z2*[gx, (ky, ij)]
        for gx in range(n):
            for k in range(10):
                for s in range(6):
                    Z2s[gx, 6 * k + s] = Z1s[k, 6 * gx + s]
                    Z2d[gx, 6 * k + s] = Z1d[k, 6 * gx + s]
            for k in range(16):
                for s in range(9):
                    Z2m[gx, 9 * k + s] = Z1m[k, 9 * gx + s]
        # x sums: Ks[kx, (ky, ij)], Km[kx, (ky, ij)]
        for r in range(600):
            Ks[r] = 0.0
        for r in range(2304):
            Km[r] = 0.0
        for g0 in range(0, n, 4):
            nb = min(4, n - g0)
            for kx in range(10):
                _acc_rows(Ks[60 * kx:60 * kx + 60], Z2s, TXs[t, :, kx], g0, nb, 60)
                _acc_rows(Ks[60 * kx:60 * kx + 60], Z2d, TXd[t, :, kx], g0, nb, 60)
            for kx in range(16):
                _acc_rows(Km[144 * kx:144 * kx + 144], Z2m, TXm[t, :, kx], g0, nb, 144)

    @njit(cache=True, fastmath=_FM)
    def _assemble_sym(X, grp, DxT, DyT, W, TYs, TYd, TYm, TXs, TXd, TXm, G0, cv, i_s, i_t,
                      slot, data, conn, Qg):
        """Serial: every element's force into ``Qg`` and tangent into ``data`` at ``slot``."""
        Qe = np.empty((16, 3))
        Ks = np.empty(600)
        Km = np.empty(2304)
        ws = _workspace(TYs.shape[1])
        for e in range(X.shape[0]):
            _element_sym(e, X, grp, DxT, DyT, W, TYs, TYd, TYm, TXs, TXd, TXm, G0, cv, Qe, Ks, Km,
                         ws)
            for o in range(2304):
                data[slot[e, o]] += Ks[i_s[o]] + Km[o] + Km[i_t[o]]
            for a in range(16):
                s = conn[e, a]
                for i in range(3):
                    Qg[s, i] += Qe[a, i]

    @njit(cache=True, fastmath=_FM)
    def _assemble_runs(X, grp, DxT, DyT, W, TYs, TYd, TYm, TXs, TXd, TXm, G0, cv, bases, runs,
                       data, conn, Qg):
        """As :func:`_assemble_sym`, with the slots as runs: ``runs[e, 3 a + i, nb]`` is the
        slot of the entry (row ``3 a + i``, column ``12 nb``) of the element matrix, and the
        12 columns of local node ``nb`` follow it (a node's coordinates are contiguous in a
        CSR or dense row).  Each entry is combined from ``Ks``, ``Km`` by the block offsets
        ``bases`` (:func:`_block_bases`) and added in place: no per-entry index arrays, and
        1/12 of the slot map's memory."""
        Qe = np.empty((16, 3))
        Ks = np.empty(600)
        Km = np.empty(2304)
        ws = _workspace(TYs.shape[1])
        for e in range(X.shape[0]):
            _element_sym(e, X, grp, DxT, DyT, W, TYs, TYd, TYm, TXs, TXd, TXm, G0, cv, Qe, Ks, Km,
                         ws)
            for a in range(16):
                for i in range(3):
                    r = 3 * a + i
                    for nb in range(4):
                        s0 = runs[e, r, nb]
                        for kind in range(4):
                            b = 4 * nb + kind
                            bs = bases[a, b, 0]
                            bm = bases[a, b, 1] + 3 * i
                            bt = bases[a, b, 2] + i
                            o = s0 + 3 * kind
                            if i == 0:
                                data[o] += Ks[bs] + Km[bm] + Km[bt]
                                data[o + 1] += Ks[bs + 1] + Km[bm + 1] + Km[bt + 3]
                                data[o + 2] += Ks[bs + 2] + Km[bm + 2] + Km[bt + 6]
                            elif i == 1:
                                data[o] += Ks[bs + 1] + Km[bm] + Km[bt]
                                data[o + 1] += Ks[bs + 3] + Km[bm + 1] + Km[bt + 3]
                                data[o + 2] += Ks[bs + 4] + Km[bm + 2] + Km[bt + 6]
                            else:
                                data[o] += Ks[bs + 2] + Km[bm] + Km[bt]
                                data[o + 1] += Ks[bs + 4] + Km[bm + 1] + Km[bt + 3]
                                data[o + 2] += Ks[bs + 5] + Km[bm + 2] + Km[bt + 6]
            for a in range(16):
                s = conn[e, a]
                for i in range(3):
                    Qg[s, i] += Qe[a, i]

    @njit(cache=True, fastmath=_FM)
    def _kernel_sym(X, grp, DxT, DyT, W, TYs, TYd, TYm, TXs, TXd, TXm, G0, cv, i_s, i_t, Q, K):
        Ks = np.empty(600)
        Km = np.empty(2304)
        ws = _workspace(TYs.shape[1])
        for e in range(X.shape[0]):
            _element_sym(e, X, grp, DxT, DyT, W, TYs, TYd, TYm, TXs, TXd, TXm, G0, cv, Q[e], Ks, Km,
                         ws)
            for o in range(2304):
                K[e, o] = Ks[i_s[o]] + Km[o] + Km[i_t[o]]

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
        self.bases = _block_bases()
        self.local_index = sym_local_to_block_index()

    def force_and_local_tangent(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X = np.ascontiguousarray(X, dtype=float)
        Q = np.empty((self.nel, 16, 3))
        K = np.empty((self.nel, 2304))
        _kernel_sym(X, self.grp, *self.sym_tables, self.G0, self.cv, *self.maps, Q, K)
        return Q, K

    def slot_map(self, block_slot: np.ndarray) -> np.ndarray:
        """The slots of every element entry in the global data from those of the (nel, 16,
        16, 3, 3) block layout: as runs (nel, 48, 4) when the 12 coordinates of each node
        are contiguous in every row (CSR and dense layouts of a node-major numbering), else
        per entry (nel, 2304) in the kernel's local layout; int32 when the slots fit."""
        S = block_slot.reshape(self.nel, 16, 16, 3, 3).transpose(0, 1, 3, 2, 4).reshape(
            self.nel, 48, 4, 12)
        if S.size and np.array_equal(S, S[..., :1] + np.arange(12)):
            slot = np.ascontiguousarray(S[..., 0])
        else:
            slot = super().slot_map(block_slot)
        return slot.astype(np.int32) if slot.size and slot.max() < 2**31 - 13 else slot

    def set_assembly(self, block_slot: np.ndarray, conn: np.ndarray) -> None:
        self.slot = self.slot_map(block_slot)
        self.conn = np.ascontiguousarray(conn, dtype=np.int64)

    def assemble(self, X: np.ndarray, data: np.ndarray, Qg: np.ndarray,
                 slot: np.ndarray | None = None) -> None:
        """Adds every element's tangent into ``data`` at ``slot`` (default: the one of
        :meth:`set_assembly`; from :meth:`slot_map`: runs (nel, 48, 4) or per entry (nel,
        2304)) and its force into ``Qg`` (nscalar, 3)."""
        X = np.ascontiguousarray(X, dtype=float)
        slot = self.slot if slot is None else slot
        if slot.ndim == 3:          # runs (see slot_map)
            _assemble_runs(X, self.grp, *self.sym_tables, self.G0, self.cv, self.bases,
                           slot, data, self.conn, Qg)
        else:
            _assemble_sym(X, self.grp, *self.sym_tables, self.G0, self.cv, *self.maps,
                          slot, data, self.conn, Qg)

    def add_force(self, X: np.ndarray, Qg: np.ndarray) -> None:
        """Adds every element's membrane force into ``Qg`` (nscalar, 3) (needs
        :meth:`set_assembly` for the connectivity)."""
        X = np.ascontiguousarray(X, dtype=float)
        DxT, DyT, W = self.sym_tables[:3]
        _force_sym(X, self.grp, DxT, DyT, W, self.G0, self.cv, self.conn, Qg)
