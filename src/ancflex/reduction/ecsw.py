"""Energy-conserving sampling and weighting (ECSW) of the Green-Lagrange force.

Farhat, Chapman and Avery, "Structure-preserving, stability, and accuracy properties of the
energy-conserving sampling and weighting method for the hyper reduction of nonlinear finite
element dynamic models", IJNME 102 (2015) 1077-1110.

The reduced Green-Lagrange force is a sum over elements, ``T^T Q_nl(T e) = sum_e T_e^T
Q_e(T_e e)`` (``T_e``: the element's rows of the basis). ECSW keeps a sample ``E`` of elements
with weights ``w_e > 0``,

.. math::

    \\tilde F(e) = \\sum_{e \\in E} w_e\\, T_e^T Q_e(T_e e), \\qquad
    \\tilde K(e) = \\sum_{e \\in E} w_e\\, T_e^T K_e(T_e e)\\, T_e,

chosen by a non-negative least-squares fit of the per-element contributions to the exact
projected force over training snapshots: ``min ||C w - b||`` with ``w >= 0``, stopped as soon
as ``||C w - b|| <= tol ||b||`` (greedy, sparse NNLS: the element with the largest positive
correlation with the residual joins, then ``scipy.optimize.nnls`` on the sample). Each
snapshot's block of rows is scaled by its own force norm. Because ``tilde F`` is the gradient
of ``sum w_e U_e(T_e e)`` with ``w_e >= 0``, the hyper-reduced model stays Lagrangian: energy is
conserved (undamped, rho_inf = 1) and the tangent is symmetric. The online cost is that of the
sampled elements only, independent of the mesh size.

With every element at weight 1 (:meth:`ECSWForce.all_elements`) it is the exact projection.
"""
from __future__ import annotations

import time

import numpy as np
from scipy.optimize import nnls

from ..errors import InputError


def _subset_family(fam, idx: np.ndarray):
    """A family instance on the elements ``idx`` of ``fam`` (None if the family cannot be cut)."""
    from ..elements.plate import Plate
    if type(fam) is Plate:
        return Plate(fam.X0[idx], fam.size[idx], fam.material, fam.h, quadrature=fam.quadrature)
    return None


class _GroupSample:
    """One element group's sample: family on the sampled elements, weights, basis rows."""

    def __init__(self, red, g, idx: np.ndarray, w: np.ndarray):
        d = red.dim
        self.idx = np.asarray(idx, dtype=int)
        self.w = np.asarray(w, dtype=float)
        sub = _subset_family(g.family, self.idx)
        if sub is None:                             # not cuttable: every element, weight 1
            self.idx = np.arange(g.family.nel)
            self.w = np.ones(self.idx.size)
            sub = g.family
        self.family = sub
        conn = g.scalar_conn[self.idx]              # (ns, nsh)
        self.nsh = conn.shape[1]
        dofs = (conn[:, :, None] * d + np.arange(d)).reshape(len(self.idx), -1)
        self.Te = np.ascontiguousarray(red.T[dofs])  # (ns, nsh*d, n)
        self.wTeT = np.ascontiguousarray(self.w[:, None, None] * self.Te.transpose(0, 2, 1))
        n = self.Te.shape[2]
        self._wT_flat = np.ascontiguousarray(self.wTeT.transpose(1, 0, 2).reshape(n, -1))
        self._Te_flat = np.ascontiguousarray(self.Te.reshape(-1, n))
        self.dim = d

    def coords(self, e: np.ndarray) -> np.ndarray:
        return (self._Te_flat @ e).reshape(len(self.idx), self.nsh, self.dim)

    def force(self, e):
        Qe = self.family.nonlinear_force(self.coords(e))
        return self._wT_flat @ Qe.ravel()

    def force_and_tangent(self, e):
        Qe, Ke = self.family.nonlinear_force_and_tangent_blocks(self.coords(e))
        ns, m = len(self.idx), self.nsh * self.dim
        Ke = Ke.transpose(0, 1, 3, 2, 4).reshape(ns, m, m)
        F = self._wT_flat @ Qe.ravel()
        KT = Ke @ self.Te                                   # (ns, m, n)
        K = self._wT_flat @ KT.reshape(ns * m, -1)
        return F, K

    def energy(self, e) -> float:
        return float(self.w @ self.family.nonlinear_energy(self.coords(e)))


class ECSWForce:
    """The hyper-reduced Green-Lagrange force of a vector reduced model (see the module).

    ``weights``: one array per element group of the full model (length ``nel``, zeros for
    elements not sampled). Replaces ``red.nonlinear``; works on reduced coordinates alone.
    """

    needs_full_state = False

    def __init__(self, reduced, weights: list[np.ndarray], info: dict | None = None):
        self.reduced = reduced
        self.model = reduced.model
        if len(weights) != len(self.model.groups):
            raise InputError(f"ECSW: {len(weights)} weight arrays for {len(self.model.groups)} "
                             "element groups")
        self.weights = [np.asarray(w, dtype=float) for w in weights]
        self.groups = []
        for g, w in zip(self.model.groups, self.weights):
            if w.shape != (g.family.nel,) or np.any(w < 0):
                raise InputError("ECSW weights must be non-negative, one per element")
            idx = np.flatnonzero(w > 0)
            if idx.size:
                self.groups.append(_GroupSample(reduced, g, idx, w[idx]))
        self.info = dict(info or {})
        self.n_evaluations = 0

    @classmethod
    def all_elements(cls, reduced) -> ECSWForce:
        """Every element at weight 1: the exact Galerkin projection."""
        return cls(reduced, [np.ones(g.family.nel) for g in reduced.model.groups],
                   {"method": "all elements"})

    @property
    def n_sampled(self) -> int:
        return int(sum(len(gs.idx) for gs in self.groups))

    @property
    def n_elements(self) -> int:
        return int(sum(g.family.nel for g in self.model.groups))

    def force(self, e: np.ndarray, q=None) -> np.ndarray:
        self.n_evaluations += 1
        out = np.zeros(self.reduced.ndof)
        for gs in self.groups:
            out += gs.force(e)
        return out

    def force_and_tangent(self, e: np.ndarray, q=None):
        self.n_evaluations += 1
        n = self.reduced.ndof
        F, K = np.zeros(n), np.zeros((n, n))
        for gs in self.groups:
            f, k = gs.force_and_tangent(e)
            F += f
            K += k
        return F, 0.5 * (K + K.T)

    def energy(self, e: np.ndarray) -> float:
        return float(sum(gs.energy(e) for gs in self.groups))

    def summary(self) -> str:
        s = f"ECSW: {self.n_sampled} of {self.n_elements} elements"
        if "residual" in self.info:
            s += f" (training residual {self.info['residual']:.2e}, tol {self.info['tol']:g})"
        return s


def _element_contributions(red, E: np.ndarray):
    """``C`` (n_snap * n, n_el): per-element reduced force ``T_e^T Q_e(T_e e_s)`` of every
    snapshot, stacked; columns ordered group by group, elements in order."""
    model = red.model
    cols = []
    for g in model.groups:
        gs = _GroupSample(red, g, np.arange(g.family.nel), np.ones(g.family.nel))
        blk = np.empty((E.shape[0], red.ndof, len(gs.idx)))
        for s, e in enumerate(E):
            Qe = gs.family.nonlinear_force(gs.coords(e)).reshape(len(gs.idx), -1)
            blk[s] = np.einsum("enk,ek->ne", gs.wTeT, Qe)
        cols.append(blk)
    C = np.concatenate(cols, axis=2)                   # (n_snap, n, n_el)
    return C


def greedy_nnls(C: np.ndarray, b: np.ndarray, tol: float, max_elements: int | None = None):
    """Sparse non-negative least squares: ``w >= 0`` with few non-zeros and
    ``||C w - b|| <= tol ||b||`` (or ``max_elements`` reached, or no progress possible).

    Greedy: the candidates most positively correlated with the residual join the sample
    (several per pass once it is large), then the NNLS on the sample is solved in its small
    Gram form (``G = C_A^T C_A = L L^T``: ``min ||L^T z - L^{-1} C_A^T b||``, the same minimiser)
    with ``scipy.optimize.nnls``; candidates at zero weight leave.
    """
    n = C.shape[1]
    w = np.zeros(n)
    active: list[int] = []
    bn = float(np.linalg.norm(b))
    r = b.copy()
    cn = np.linalg.norm(C, axis=0)
    cn[cn == 0] = 1.0
    cap = n if max_elements is None else min(n, int(max_elements))
    while float(np.linalg.norm(r)) > tol * bn and len(active) < cap:
        g = (C.T @ r) / cn
        g[active] = -np.inf
        # several candidates per pass once the sample is large (cost ~ passes x nnls)
        batch = min(max(1, len(active) // 8), cap - len(active))
        top = np.argsort(g)[::-1][:batch]
        top = [int(j) for j in top if g[j] > 0]
        if not top:
            break
        active.extend(top)
        CA = C[:, active]
        G = CA.T @ CA
        G += np.eye(len(active)) * (1e-13 * np.trace(G) / len(active))
        L = np.linalg.cholesky(G)
        z, _ = nnls(L.T, np.linalg.solve(L, CA.T @ b), maxiter=50 * len(active) + 100)
        keep = z > 0
        active = [a for a, k in zip(active, keep) if k]
        w[:] = 0.0
        w[active] = z[keep]
        r = b - C @ w
    return w, float(np.linalg.norm(r)) / max(bn, 1e-300)


def train_ecsw(red, snapshots, *, tol: float = 1e-3, max_elements: int | None = None,
               every: int = 1, level: str = "element"):
    """ECSW weights for ``red`` from training snapshots.

    ``snapshots``: full states (n, full ndof) or reduced states (n, red.ndof), a list of such
    arrays, or HDF5 snapshot sets (dataset ``q``, full states); full states are projected on
    the basis (``red.project``). ``tol`` is the relative training residual at which the greedy
    NNLS stops; ``max_elements`` caps the sample size. ``level="point"`` samples membrane Gauss
    points instead of elements (plates only, :class:`PointECSWForce`).
    """
    if level not in ("element", "point"):
        raise InputError(f"ECSW: level must be 'element' or 'point', got {level!r}")
    from .vector import load_snapshot_sets
    if not 0.0 < float(tol) < 1.0:
        raise InputError(f"ECSW: tol must lie in (0, 1), got {tol!r}")
    t0 = time.perf_counter()
    if isinstance(snapshots, np.ndarray) and snapshots.ndim == 2 and snapshots.shape[1] == red.ndof:
        sets = [snapshots]
    else:
        raw = snapshots if isinstance(snapshots, (list, tuple)) else [snapshots]
        sets = []
        for s in raw:
            if isinstance(s, np.ndarray) and s.ndim == 2 and s.shape[1] == red.ndof:
                sets.append(s)
            else:
                sets.extend(red.project(Q) for Q in load_snapshot_sets([s], red.model.ndof))
    E = np.concatenate([np.atleast_2d(s)[::int(every)] for s in sets], axis=0)
    if level == "point":
        ec = train_point_ecsw(red, E, tol=tol, max_points=max_elements,
                              info={"method": "greedy NNLS, Gauss points", "n_snapshots": int(E.shape[0])})
        ec.info["train_time"] = time.perf_counter() - t0
        return ec
    C = _element_contributions(red, E)               # (ns, n, nel)
    b = C.sum(axis=2)                                 # exact projected force per snapshot
    scale = np.linalg.norm(b, axis=1)
    scale[scale == 0] = 1.0
    C = (C / scale[:, None, None]).reshape(-1, C.shape[2])
    b = (b / scale[:, None]).ravel()
    w, res = greedy_nnls(C, b, float(tol), max_elements)
    weights, k = [], 0
    for g in red.model.groups:
        weights.append(w[k:k + g.family.nel])
        k += g.family.nel
    info = {"method": "greedy NNLS", "tol": float(tol), "residual": res,
            "n_snapshots": int(E.shape[0]), "train_time": time.perf_counter() - t0}
    return ECSWForce(red, weights, info)


# ------------------------------------------------------------------------------ Gauss-point ECSW
class _PlatePoints:
    """Every membrane Gauss point of the plate groups, in reduced coordinates.

    At a point ``p`` of element ``e`` the gradients are linear in ``e``: ``r_x = A_x,p e``,
    ``r_y = A_y,p e`` with ``A_p = sum_a N_a,alpha(p) T_e[a]`` (3 x n). The membrane strains
    ``E = [(r_x.r_x - G0_xx)/2, (r_y.r_y - G0_yy)/2, r_x.r_y - G0_xy]``, forces ``n = C E`` and
    energy ``W_p E.n / 2`` are those of :class:`~ancflex.elements.plate.Plate` (same tables).
    """

    def __init__(self, red):
        from ..elements.plate import Plate
        d = red.dim
        A, G0, W, C = [], [], [], None
        for g in red.model.groups:
            fam = g.family
            if type(fam) is not Plate:
                raise InputError(f"Gauss-point ECSW is implemented for plate groups only; this model "
                                 f"has a {type(fam).__name__} group: use level='element'")
            if C is not None and not np.allclose(C, fam.C):
                raise InputError("Gauss-point ECSW needs one plate material/thickness; use level='element'")
            C = fam.C
            dofs = (g.scalar_conn[:, :, None] * d + np.arange(d)).reshape(fam.nel, -1)
            Te = red.T[dofs].reshape(fam.nel, 16, d, -1)              # (nel, 16, 3, n)
            for gi, idx in fam._groups():
                tab = fam._tables[gi]
                ng = tab.W.size
                D = tab.Dn2.reshape(2, ng, 16)
                ids = np.arange(fam.nel)[idx]
                A.append(np.einsum("kga,eain->egkin", D, Te[ids]).reshape(-1, 2, d, Te.shape[-1]))
                G0.append(fam._G0[ids].reshape(-1, 2, 2))
                W.append(np.tile(tab.W, ids.size))
        self.A = np.ascontiguousarray(np.concatenate(A))                 # (P, 2, 3, n)
        G0 = np.concatenate(G0)
        self.E0 = np.stack([0.5 * G0[:, 0, 0], 0.5 * G0[:, 1, 1], G0[:, 0, 1]], axis=1)
        self.W = np.concatenate(W)
        self.C = C
        self.Lc = np.linalg.cholesky(C)
        self._prepare()

    def take(self, idx):
        out = object.__new__(_PlatePoints)
        out.A = np.ascontiguousarray(self.A[idx])
        out.E0, out.W, out.C, out.Lc = self.E0[idx], self.W[idx], self.C, self.Lc
        out._prepare()
        return out

    def _prepare(self):
        P, _, d, n = self.A.shape
        self.A2 = self.A.reshape(P * 2 * d, n)                        # rows (p, a, i)
        self.A6 = self.A.reshape(P, 2 * d, n)
        self.d = d

    def _strain(self, e):
        if not hasattr(self, "A2"):
            self._prepare()
        R = (self.A2 @ e).reshape(-1, 2, self.d)                      # (P, 2, 3): r_x, r_y
        rx, ry = R[:, 0], R[:, 1]
        E = np.empty_like(self.E0)
        E[:, 0] = 0.5 * np.einsum("pi,pi->p", rx, rx)
        E[:, 1] = 0.5 * np.einsum("pi,pi->p", ry, ry)
        E[:, 2] = np.einsum("pi,pi->p", rx, ry)
        return rx, ry, E - self.E0

    def _coeff(self, rx, ry):
        """``Cf[p, s, (a, i)]`` with ``dE_s/de = sum_ai Cf A[p, a, i, :]``."""
        P, d = rx.shape
        Cf = np.zeros((P, 3, 2, d))
        Cf[:, 0, 0] = rx
        Cf[:, 1, 1] = ry
        Cf[:, 2, 0] = ry
        Cf[:, 2, 1] = rx
        return Cf.reshape(P, 3, 2 * d)

    def _jac(self, rx, ry):
        return np.matmul(self._coeff(rx, ry), self.A6)                # (P, 3, n)

    def contributions(self, e):
        """Per-point reduced forces ``W_p J_p^T n_p``, shape (P, n)."""
        rx, ry, E = self._strain(e)
        nn = E @ self.C.T
        return np.einsum("ps,psn->pn", self.W[:, None] * nn, self._jac(rx, ry))

    def _gvec(self, rx, ry, s):
        """``g[p, a, i]`` with ``F = sum g A``: ``g_x = s_0 r_x + s_2 r_y``, ``g_y = s_2 r_x + s_1 r_y``."""
        g = np.empty((rx.shape[0], 2, rx.shape[1]))
        g[:, 0] = s[:, 0, None] * rx + s[:, 2, None] * ry
        g[:, 1] = s[:, 2, None] * rx + s[:, 1, None] * ry
        return g.ravel()

    def force(self, e, w):
        rx, ry, E = self._strain(e)
        s = (E @ self.C.T) * (w * self.W)[:, None]
        return self._gvec(rx, ry, s) @ self.A2

    def force_and_tangent(self, e, w):
        rx, ry, E = self._strain(e)
        ww = w * self.W
        s = (E @ self.C.T) * ww[:, None]
        F = self._gvec(rx, ry, s) @ self.A2
        J = self._jac(rx, ry)                                          # (P, 3, n)
        JL = np.matmul(self.Lc.T, J) * np.sqrt(ww)[:, None, None]      # L^T J
        n = J.shape[2]
        JL = JL.reshape(-1, n)
        K = JL.T @ JL
        S = np.empty((s.shape[0], 2, 2))                               # initial-stress part
        S[:, 0, 0], S[:, 1, 1], S[:, 0, 1], S[:, 1, 0] = s[:, 0], s[:, 1], s[:, 2], s[:, 2]
        B = np.matmul(S, self.A.reshape(s.shape[0], 2, -1))            # (P, 2, 3n)
        K += self.A2.T @ B.reshape(-1, n)
        return F, K

    def energy(self, e, w):
        _, _, E = self._strain(e)
        return float(0.5 * np.sum(w * self.W * np.einsum("ps,ps->p", E @ self.C.T, E)))


class PointECSWForce:
    """ECSW on membrane Gauss points (plates): the sample is a set of quadrature points with
    weights ``w_p`` multiplying their Gauss weights; all points at weight 1 is the exact
    projection. Everything is in reduced coordinates (``A_p``: 3 x n per gradient), so the
    cost is ``~ 18 n^2`` flops per sampled point for force and tangent, independent of the mesh.
    """

    needs_full_state = False

    def __init__(self, reduced, points: _PlatePoints, weights: np.ndarray, info: dict | None = None):
        weights = np.asarray(weights, dtype=float)
        if weights.shape != (points.W.size,) or np.any(weights < 0):
            raise InputError("point ECSW weights must be non-negative, one per Gauss point")
        self.reduced = reduced
        self.n_points = points.W.size
        idx = np.flatnonzero(weights > 0)
        self.points = points.take(idx)
        self.w = weights[idx]
        self.info = dict(info or {})
        self.n_evaluations = 0

    @classmethod
    def all_points(cls, reduced) -> PointECSWForce:
        pts = _PlatePoints(reduced)
        return cls(reduced, pts, np.ones(pts.W.size), {"method": "all points"})

    @property
    def n_sampled(self) -> int:
        return int(self.w.size)

    def force(self, e, q=None):
        self.n_evaluations += 1
        return self.points.force(e, self.w)

    def force_and_tangent(self, e, q=None):
        self.n_evaluations += 1
        F, K = self.points.force_and_tangent(e, self.w)
        return F, 0.5 * (K + K.T)

    def energy(self, e) -> float:
        return self.points.energy(e, self.w)

    def summary(self) -> str:
        s = f"ECSW: {self.n_sampled} of {self.n_points} Gauss points"
        if "residual" in self.info:
            s += f" (training residual {self.info['residual']:.2e}, tol {self.info['tol']:g})"
        return s


def train_point_ecsw(red, E: np.ndarray, *, tol: float = 1e-3, max_points: int | None = None,
                     info: dict | None = None) -> PointECSWForce:
    """Gauss-point ECSW from reduced training states ``E`` (n_snap, n)."""
    pts = _PlatePoints(red)
    blocks = np.stack([pts.contributions(e).T for e in E])          # (ns, n, P)
    b = blocks.sum(axis=2)
    scale = np.linalg.norm(b, axis=1)
    scale[scale == 0] = 1.0
    C = (blocks / scale[:, None, None]).reshape(-1, blocks.shape[2])
    w, res = greedy_nnls(C, (b / scale[:, None]).ravel(), float(tol), max_points)
    return PointECSWForce(red, pts, w, dict(info or {}, residual=res, tol=float(tol)))
