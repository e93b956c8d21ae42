"""Exact reduced polynomial (tensor) evaluation of the Green-Lagrange force.

Every Green-Lagrange part in ancflex (plate membrane, cable axial, pointwise or mean, 24-DOF
beam axial/shear/cross-section, also its excess-curvature terms) has the same structure: at
each integration point ``p`` of an element a few *gradient vectors* ``g_c = sum_a B_ca X_a``
(``X`` the element's nodal vectors, ``B`` constant: shape-function derivatives), strains that
are quadratic forms of them,

.. math::

    E_s = \\sum_{cd} P_{s,cd}\\, g_c \\cdot g_d - \\bar E_s ,

and the energy ``U = 1/2 sum_p w_p E^T D E`` (``D`` constant, symmetric positive
semi-definite).  With the Craig-Bampton basis ``q = (T_s ⊗ I) e`` and the reduced coordinates
of one component arranged as the matrix ``Y`` (``nr x dim``, row = scalar reduced coordinate,
``e = vec(Y)`` row-major), ``X = T_e Y`` with ``T_e`` the element's rows of ``T_s``, so
``g_c = (R Y)_c`` with ``R = B T_e`` and

.. math::

    E_s = \\tfrac12 \\langle \\Gamma_s, S \\rangle - \\bar E_s, \\qquad
    \\Gamma_s = 2 R^T P_s R \\ (nr \\times nr), \\qquad S = Y Y^T .

Because every component uses the same scalar functions, ``Gamma`` acts on the *scalar* reduced
coordinates only (``nr = n / dim``) and the whole evaluation goes through the ``nr x nr`` Gram
matrix ``S``.  Whitening ``w_p D = L L^T`` gives per point ``k = 1..rank(D)`` strains
``eps_k = 1/2 <G_k, S> - rho_k`` with ``U = 1/2 sum_k eps_k^2``, and

.. math::

    F = \\frac{\\partial U}{\\partial Y} = \\Sigma Y, \\quad \\Sigma = \\sum_k \\varepsilon_k G_k,
    \\qquad
    K_{(a i),(c j)} = \\Sigma_{ac} \\delta_{ij} + \\sum_k (G_k Y)_{ai} (G_k Y)_{cj}.

Two storage forms, both exact:

* ``"gauss"``: the ``G_k`` of every integration point of the component, ``m x nr^2``
  doubles (``m`` = points x strains); cost per force + tangent ``~ m (nr dim)^2``.
* ``"quartic"``: the contracted 4th-order tensor ``U4 = sum_k vec(G_k) vec(G_k)^T``,
  ``b = sum_k rho_k G_k`` and ``c = 1/2 sum rho_k^2``:
  ``Sigma = 1/2 U4 : S - b``, ``K_(ai),(cj) = Sigma_ac delta_ij + sum_be Y_bi U4_abce Y_ej``,
  ``U = 1/8 S:U4:S - 1/2 b:S + c``.  ``U4`` is symmetric in ``(a, b)``, so it is stored
  half-packed, ``nr^3 (nr + 1) / 2`` doubles; cost ``~ nr^4 dim / 2`` multiply-adds,
  independent of the mesh.

That is about ``2 dim^4`` (= 162 in 3D) times less than the ``n^4`` of a tensor over all
reduced coordinates: 33 reduced coordinates (nr = 11) need 64 kB, 60 (nr = 20) 0.67 MB,
180 (nr = 60) 53 MB, 300 (nr = 100) 0.4 GB.

Groups that are not handled are evaluated in full coordinates and projected, group by
group, so the result is always exact: element families other than Plate, Cable and Beam3D
(exact types; subclasses too, since they may change the energy), groups of bodies kept in
full coordinates (then the full evaluation is the cheapest one), and groups with an indefinite
``D``.  Rigid bodies have no nonlinear force and are skipped.
"""
from __future__ import annotations

import logging
import time

import numpy as np
import scipy.sparse as sp

from ..errors import InputError

log = logging.getLogger(__name__)

#: default memory limit of the stored tensors, bytes
DEFAULT_MAX_BYTES = 512 * 2**20
#: work arrays of the precomputation are bounded to about this many doubles per chunk
_CHUNK_DOUBLES = 4_000_000
_METHODS = ("auto", "quartic", "gauss")
#: the quartic contraction streams the whole tensor once per tangent (memory bound): its
#: multiply-adds count this much more than the compute-bound GEMMs of the gauss form (measured)
QUARTIC_COST_FACTOR = 2.5


class TensorMemoryError(InputError, MemoryError):
    """The reduced tensors would exceed the configured memory limit."""


# ------------------------------------------------------------------------------ family data
def _quadratic_strains(family):
    """The quadratic-strain description of a family, or ``None`` (then: full evaluation).

    Returns ``(B, P, ref, w, D)``: ``B`` (nel, np, nc, nshape) gradient maps, ``P`` (ns, nc,
    nc) symmetric strain forms, ``ref`` (nel, np, ns) reference strains, ``w`` (nel, np)
    weights and ``D`` (ns, ns) the constant material matrix, such that the element energy is
    ``1/2 sum_p w_p E_p^T D E_p``, ``E_ps = <P_s, G G^T> - ref_ps``, ``G = B_p X``.
    """
    from ..elements.beam3d import Beam3D
    from ..elements.cable import Cable
    from ..elements.plate import Plate
    t = type(family)
    if t is Plate:
        nel, ng = family.nel, family.quadrature**2
        B = np.empty((nel, ng, 2, 16))
        w = np.empty((nel, ng))
        for gi, idx in family._groups():
            T = family._tables[gi]
            B[idx] = T.Dn2.reshape(2, ng, 16).transpose(1, 0, 2)[None]
            w[idx] = T.W[None]
        P = np.zeros((3, 2, 2))
        P[0, 0, 0] = P[1, 1, 1] = 0.5
        P[2, 0, 1] = P[2, 1, 0] = 0.5
        G0 = family._G0
        ref = np.stack([0.5 * G0[..., 0, 0], 0.5 * G0[..., 1, 1], G0[..., 0, 1]], axis=-1)
        return B, P, ref, w, np.asarray(family.C, dtype=float)
    if t is Cable:
        Hx = family._Hx                                         # (nel, ng, 4)
        if family.mean_axial_strain:
            wq = family._w
            B = Hx[:, None, :, :]                               # one point, ng gradients
            P = np.diag(0.5 * wq)[None]
            ref = 0.5 * (family._c0 @ wq)[:, None, None]
            w = (family.EA * family.L)[:, None]
        else:
            B = Hx[:, :, None, :]
            P = np.full((1, 1, 1), 0.5)
            ref = 0.5 * family._c0[..., None]
            w = family._cw
        return B, P, ref, w, np.ones((1, 1))
    if t is Beam3D:
        return family._B, family._P, family._ref, family._W, family._D
    return None


def _skip(family) -> bool:
    from ..elements.rigid import RigidBody
    return type(family) is RigidBody


def _whitening(D: np.ndarray) -> np.ndarray | None:
    """``L`` (ns, nk) with ``D = L L^T``; ``None`` when ``D`` is indefinite."""
    D = 0.5 * (D + D.T)
    lam, V = np.linalg.eigh(D)
    tol = 1e-13 * max(float(np.abs(lam).max()), 1e-300)
    if lam.min() < -tol:
        return None
    keep = lam > tol
    return V[:, keep] * np.sqrt(lam[keep])


# ------------------------------------------------------------------------------ components
class _Component:
    """Tensor data of one reduced component (one body)."""

    def __init__(self, comp, dim):
        self.name = comp.name
        self.columns = np.asarray(comp.columns, dtype=int)
        self.nr = self.columns.size
        self.dim = dim
        self.idx = (self.columns[:, None] * dim + np.arange(dim)).ravel()
        self.groups = []           # (group index, B, Ptil, ref@L, w) before the build
        self.m = 0                 # whitened strains
        self.method = None
        self.G = self.rho = None               # gauss
        self.U4 = self.b = None                # quartic
        self.c = 0.0

    def cost(self, method):
        nr, d = self.nr, self.dim
        if method == "quartic":
            npk = nr * (nr + 1) // 2
            return QUARTIC_COST_FACTOR * npk * nr * nr * d + nr**3 * d * d, 8.0 * npk * nr * nr
        return self.m * (2.0 * nr * nr + nr * nr * d + 0.5 * (nr * d) ** 2), 8.0 * self.m * nr * nr

    def chunks(self, Tc, loc, conn_of):
        """Whitened ``(G, rho)`` in chunks of elements: G (k, nr, nr), rho (k,)."""
        nr = self.nr
        for gi, B, Pt, refL, w in self.groups:
            conn = conn_of(gi)
            nel, npt, nc, nsh = B.shape
            nk = Pt.shape[0]
            per_el = npt * (nk * nr * nr + nc * nr + nk * nc * nr) + nsh * nr
            step = max(1, int(_CHUNK_DOUBLES // max(per_el, 1)))
            for s in range(0, nel, step):
                sl = slice(s, min(nel, s + step))
                Te = Tc[loc[conn[sl]]]                                   # (ch, nsh, nr)
                R = np.matmul(B[sl], Te[:, None])                        # (ch, np, nc, nr)
                RP = np.einsum("epcr,kcd->epkrd", R, Pt, optimize=True)  # (ch, np, nk, nr, nc)
                G = 2.0 * np.matmul(RP, R[:, :, None])                   # (ch, np, nk, nr, nr)
                sw = np.sqrt(w[sl])
                G *= sw[:, :, None, None, None]
                rho = refL[sl] * sw[:, :, None]
                G = 0.5 * (G + G.swapaxes(-1, -2))
                yield G.reshape(-1, nr, nr), rho.reshape(-1)

    def build(self, method, Tc, loc, conn_of):
        nr = self.nr
        self.method = method
        self.pidx = self._pidx(nr)
        if method == "gauss":
            Gs, rs = [], []
            for G, rho in self.chunks(Tc, loc, conn_of):
                Gs.append(G)
                rs.append(rho)
            self.G = np.concatenate(Gs) if Gs else np.zeros((0, nr, nr))
            self.rho = np.concatenate(rs) if rs else np.zeros(0)
            self.c = 0.5 * float(self.rho @ self.rho)
        else:
            iu = np.triu_indices(nr)
            f = np.where(iu[0] == iu[1], 1.0, np.sqrt(2.0))         # <G, S> = packed dot
            npk = iu[0].size
            U4p = np.zeros((npk, npk))
            bp = np.zeros(npk)
            c = 0.0
            for G, rho in self.chunks(Tc, loc, conn_of):
                gp = G[:, iu[0], iu[1]] * f
                U4p += gp.T @ gp
                bp += gp.T @ rho
                c += 0.5 * float(rho @ rho)
            # store U4 half-packed: rows (a <= b), columns (c, e) full: nr^3 (nr + 1) / 2 doubles
            U4h = (U4p / f[:, None])[:, self._pidx(nr)] / self._fm(nr, f)[None]
            self.U4 = np.ascontiguousarray(U4h.reshape(npk, nr * nr))
            self.b = bp[self._pidx(nr)] / self._fm(nr, f)
            self.c = c
        self.groups = []                 # drop the element data

    @staticmethod
    def _pidx(nr):
        """Packed (upper-triangle, row-major) index of every (a, b), symmetric."""
        iu = np.triu_indices(nr)
        pidx = np.zeros((nr, nr), dtype=int)
        pidx[iu] = np.arange(iu[0].size)
        pidx[iu[1], iu[0]] = np.arange(iu[0].size)
        return pidx

    @staticmethod
    def _fm(nr, f):
        iu = np.triu_indices(nr)
        fm = np.ones((nr, nr))
        fm[iu] = f
        fm[iu[1], iu[0]] = f
        return fm

    def stress(self, Y):
        """``Sigma`` (nr, nr) and, for ``gauss``, the whitened strains."""
        S = Y @ Y.T
        if self.method == "quartic":
            sig = 0.5 * (self.U4 @ S.ravel())
            return sig[self.pidx] - self.b, S, None
        eps = 0.5 * (self.G.reshape(self.G.shape[0], -1) @ S.ravel()) - self.rho
        return (eps @ self.G.reshape(self.G.shape[0], -1)).reshape(self.nr, self.nr), S, eps

    def force(self, Y):
        Sig, _, _ = self.stress(Y)
        return Sig @ Y

    def force_and_tangent(self, Y):
        nr, d = self.nr, self.dim
        Sig, _, _ = self.stress(Y)
        F = Sig @ Y
        if self.method == "quartic":
            Zh = (self.U4.reshape(-1, nr) @ Y).reshape(-1, nr * d)                 # [(a<=b), (c j)]
            Z = Zh[self.pidx]                                                      # [a, b, (c j)]
            Km = np.matmul(Z.transpose(0, 2, 1), Y)                                # [a, (c j), i]
            Km = Km.reshape(nr, nr, d, d).transpose(0, 3, 1, 2).reshape(nr * d, nr * d)
        else:
            GY = np.matmul(self.G, Y).reshape(self.G.shape[0], nr * d)
            Km = GY.T @ GY
        K = Km + np.kron(Sig, np.eye(d))
        return F, 0.5 * (K + K.T)

    def energy(self, Y):
        Sig, S, eps = self.stress(Y)
        if self.method == "quartic":
            # U = 1/8 S:U4:S - 1/2 b:S + c and Sigma = 1/2 U4:S - b
            return float(0.25 * np.sum((Sig + self.b) * S) - 0.5 * np.sum(self.b * S) + self.c)
        return 0.5 * float(eps @ eps)

    @property
    def nbytes(self):
        if self.method == "quartic":
            return self.U4.nbytes + self.b.nbytes
        return self.G.nbytes + self.rho.nbytes


# ------------------------------------------------------------------------------ the force
class ReducedTensorForce:
    """``T^T Q_nl(T e)`` and ``T^T K_t(T e) T`` from precomputed reduced tensors (exact).

    Same interface as :class:`~ancflex.reduction.craig_bampton.FullOrderNonlinearForce`
    (``force(e, q)``, ``force_and_tangent(e, q)``, ``n_evaluations``); made by
    :meth:`ReducedModel.precompute_tensors` or directly.

    Parameters
    ----------
    reduced : ReducedModel
    method : {"auto", "quartic", "gauss"}
        Storage per component (module docstring).  ``"auto"`` takes the cheaper evaluation
        (estimated flops) among the forms that fit in ``max_bytes``.
    max_bytes : float
        Memory limit of the stored tensors of one component [bytes], default 512 MiB.
        :class:`TensorMemoryError` when no allowed form fits.
    check : bool
        Compare force and tangent with the projected full evaluation at one random state after
        the build (default ``True``); raises ``RuntimeError`` above ``check_rtol``.
    check_rtol : float
        Relative tolerance of that check (default 1e-8).

    Attributes
    ----------
    n_evaluations : int
    info : list of dict
        Per component: name, method, ``nr``, whitened strains, bytes, build time [s].
    fallback : list of (int, str)
        Element groups evaluated in full coordinates, with the reason.
    precompute_time : float
        Wall time of the build [s].
    """

    def __init__(self, reduced, *, method: str = "auto", max_bytes: float = DEFAULT_MAX_BYTES,
                 check: bool = True, check_rtol: float = 1e-8):
        if method not in _METHODS:
            raise InputError(f"precompute_tensors: method must be one of {_METHODS}, got {method!r}")
        t0 = time.perf_counter()
        self.reduced = reduced
        self.model = model = reduced.model
        self.dim = d = model.dim
        self.n_evaluations = 0
        self.fallback: list[tuple[int, str]] = []
        self.components: list[_Component] = []
        comp_of_body = {c.name: c for c in reduced.components}
        by_name: dict[str, _Component] = {}
        for gi, g in enumerate(model.groups):
            fam = g.family
            if _skip(fam):
                continue
            comp = comp_of_body.get(g.body)
            if comp is None or not comp.reduced:
                self.fallback.append((gi, "body kept in full coordinates"))
                continue
            data = _quadratic_strains(fam)
            if data is None:
                self.fallback.append((gi, f"family {type(fam).__name__} has no tensor form"))
                continue
            B, P, ref, w, D = data
            L = _whitening(D)
            if L is None:
                self.fallback.append((gi, "indefinite material matrix"))
                continue
            Pt = np.einsum("sk,scd->kcd", L, P)
            tc = by_name.get(comp.name)
            if tc is None:
                tc = by_name[comp.name] = _Component(comp, d)
                tc.basis = comp
                self.components.append(tc)
            tc.groups.append((gi, B, Pt, ref @ L, w))
            tc.m += B.shape[0] * B.shape[1] * Pt.shape[0]
        self.info = []
        for tc in self.components:
            t1 = time.perf_counter()
            choice = self._choose(tc, method, max_bytes)
            comp = tc.basis
            Tc = reduced.T_s[comp.scalars][:, comp.columns]
            Tc = Tc.toarray() if sp.issparse(Tc) else np.asarray(Tc)
            loc = np.full(model.nscalar, -1, dtype=int)
            loc[comp.scalars] = np.arange(comp.scalars.size)
            tc.build(choice, Tc, loc, lambda gi: model.groups[gi].scalar_conn)
            del tc.basis
            self.info.append({"component": tc.name, "method": choice, "nr": tc.nr,
                              "strains": tc.m, "bytes": tc.nbytes,
                              "time": time.perf_counter() - t1})
            log.info("reduced tensors of '%s': %s, nr=%d, %d strains, %.1f MB", tc.name, choice,
                     tc.nr, tc.m, tc.nbytes / 2**20)
        self.precompute_time = time.perf_counter() - t0
        if check:
            self.verify(rtol=check_rtol)

    @staticmethod
    def _choose(tc, method, max_bytes):
        forms = ("quartic", "gauss") if method == "auto" else (method,)
        fits = []
        for f in forms:
            cost, nbytes = tc.cost(f)
            if nbytes <= max_bytes:
                fits.append((cost, f))
        if not fits:
            need = ", ".join(f"{f}: {tc.cost(f)[1] / 2**20:.1f} MB" for f in forms)
            raise TensorMemoryError(
                f"precompute_tensors: the reduced tensors of component '{tc.name}' (nr = {tc.nr} "
                f"scalar reduced coordinates, {tc.m} whitened strains) need {need}, above "
                f"max_bytes = {max_bytes / 2**20:.1f} MB; raise max_bytes, use fewer modes, or keep "
                "the projected full evaluation (FullOrderNonlinearForce)")
        return min(fits)[1]

    # -- evaluation ----------------------------------------------------------------------------
    def _Y(self, e):
        return np.asarray(e, dtype=float).reshape(self.reduced.nscalar_reduced, self.dim)

    def _fallback_force(self, q, tangent):
        red, model, d = self.reduced, self.model, self.dim
        ns = model.nscalar
        Q = np.zeros((ns, d))
        K = None
        Qr = np.asarray(q, dtype=float).reshape(ns, d)
        for gi, _ in self.fallback:
            g = model.groups[gi]
            X = Qr[g.scalar_conn]
            conn = g.scalar_conn
            if tangent:
                Qe, Kb = g.family.nonlinear_force_and_tangent_blocks(X)
                nsh = conn.shape[1]
                rows = np.repeat(conn, nsh, axis=1).ravel()
                cols = np.tile(conn, (1, nsh)).ravel()
                nrr = red.nscalar_reduced
                if K is None:
                    K = np.zeros((nrr, d, nrr, d))
                for i in range(d):
                    for j in range(d):
                        Kij = sp.csr_array((Kb[..., i, j].ravel(), (rows, cols)), shape=(ns, ns))
                        R = red._Ts.T @ (Kij @ red._Ts)
                        K[:, i, :, j] += R.toarray() if sp.issparse(R) else R
            else:
                Qe = g.family.nonlinear_force(X)
            for i in range(d):
                Q[:, i] += np.bincount(conn.ravel(), Qe[..., i].ravel(), minlength=ns)
        F = np.asarray(red._Ts.T @ Q).ravel()
        return F, (None if K is None else K.reshape(red.ndof, red.ndof))

    def force(self, e: np.ndarray, q: np.ndarray | None = None) -> np.ndarray:
        """``T^T Q_nl(T e)``; ``q = T e`` is used by fallback groups only (computed if absent)."""
        self.n_evaluations += 1
        Y = self._Y(e)
        F = np.zeros_like(Y)
        for tc in self.components:
            F[tc.columns] += tc.force(Y[tc.columns])
        F = F.ravel()
        if self.fallback:
            F += self._fallback_force(self.reduced.expand(e) if q is None else q, False)[0]
        return F

    def force_and_tangent(self, e: np.ndarray, q: np.ndarray | None = None):
        """``T^T Q_nl(T e)`` and ``T^T K_t(T e) T`` (dense up to the reduced model's dense limit)."""
        self.n_evaluations += 1
        n = self.reduced.ndof
        Y = self._Y(e)
        F = np.zeros_like(Y)
        K = np.zeros((n, n))
        for tc in self.components:
            Fc, Kc = tc.force_and_tangent(Y[tc.columns])
            F[tc.columns] += Fc
            K[np.ix_(tc.idx, tc.idx)] += Kc
        F = F.ravel()
        if self.fallback:
            Ff, Kf = self._fallback_force(self.reduced.expand(e) if q is None else q, True)
            F += Ff
            K += Kf
        return F, self.reduced._out(K)

    def energy(self, e: np.ndarray, q: np.ndarray | None = None) -> float:
        """The Green-Lagrange energy ``U_nl(T e)`` (fallback groups evaluated in full)."""
        Y = self._Y(e)
        U = sum(tc.energy(Y[tc.columns]) for tc in self.components)
        if self.fallback:
            qq = self.reduced.expand(e) if q is None else q
            Qr = np.asarray(qq, dtype=float).reshape(self.model.nscalar, self.dim)
            for gi, _ in self.fallback:
                g = self.model.groups[gi]
                U += float(g.family.nonlinear_energy(Qr[g.scalar_conn]).sum())
        return float(U)

    @property
    def nbytes(self) -> int:
        """Memory of the stored tensors [bytes]."""
        return int(sum(tc.nbytes for tc in self.components))

    def summary(self) -> str:
        lines = [f"reduced tensors: {self.nbytes / 2**20:.2f} MB, built in "
                 f"{self.precompute_time:.3f} s"]
        for i in self.info:
            lines.append(f"  {i['component']}: {i['method']}, nr = {i['nr']}, "
                         f"{i['strains']} strains, {i['bytes'] / 2**20:.2f} MB, {i['time']:.3f} s")
        for gi, why in self.fallback:
            lines.append(f"  group {gi}: full evaluation ({why})")
        return "\n".join(lines)

    def verify(self, e: np.ndarray | None = None, rtol: float = 1e-8, seed: int = 0) -> float:
        """Relative difference to the projected full force and tangent at ``e`` (default: a
        random perturbation of the reference); raises ``RuntimeError`` above ``rtol``."""
        from .craig_bampton import FullOrderNonlinearForce
        red = self.reduced
        if e is None:
            rng = np.random.default_rng(seed)
            e0 = red.e_ref
            e = e0 + 0.05 * max(float(np.abs(e0).max()), 1.0) * rng.standard_normal(e0.size)
        q = red.expand(e)
        n0 = self.n_evaluations
        F, K = self.force_and_tangent(e, q)
        self.n_evaluations = n0
        Ff, Kf = FullOrderNonlinearForce(red).force_and_tangent(e, q)
        K = K.toarray() if sp.issparse(K) else K
        Kf = Kf.toarray() if sp.issparse(Kf) else Kf
        err = max(np.linalg.norm(F - Ff) / max(np.linalg.norm(Ff), 1e-300),
                  np.linalg.norm(K - Kf) / max(np.linalg.norm(Kf), 1e-300))
        if err > rtol:
            raise RuntimeError(f"reduced tensors disagree with the projected full force "
                               f"(relative {err:.2e} > {rtol:.0e}); please report")
        return float(err)
