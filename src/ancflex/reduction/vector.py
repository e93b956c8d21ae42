"""General (vector) reduced bases beside the Kronecker ones ``T = T_s ⊗ I``.

A :class:`VectorReducedModel` has a dense basis ``T`` (full ndof x n) of the form

.. math::

    T = [\\,T_b \\;|\\; T_K \\;|\\; W\\,],

* ``T_b``: the boundary constraint modes ``[I; Psi] ⊗ I`` of :func:`~ancflex.reduction.reduce`
  (one column per boundary coordinate, physical: ``e_b = q_b``). They hold every field that is
  affine per component, so every rigid motion of the reference is exactly representable
  (docs/reduction.md, section 2);
* ``T_K``: optional Kronecker interior vectors (fixed-interface modes / scalar enrichments,
  each copied into every direction), ``modes=`` and ``enrich=`` of ``reduce``;
* ``W``: **vector** enrichments, full-coordinate fields that are *not* copied per direction
  (:class:`VectorPOD`, :class:`VectorTangentModes`, :class:`NonlinearRitz`), zero on the
  boundary, ``M``-orthonormal to ``T_K`` and to each other.

Interior columns are ``M_ii``-orthonormal, so the projection of a full state is
``e_b = q_b``, ``xi = T_i^T M (q - T_b q_b)`` (exact for states in the span). The span is not
invariant under rotation as the Kronecker span is (a vector POD learnt from runs that rotate
the plate differently holds a different space); rigid motions stay exact through ``T_b``.

The Green-Lagrange force is the Galerkin projection ``T^T Q_nl(T e)``: in full coordinates
(:class:`VectorProjectedForce`) or hyper-reduced by ECSW
(:class:`~ancflex.reduction.ecsw.ECSWForce`, element sample with weights, cost independent of
the mesh). The Kronecker model of the seed is not changed by any of this.
"""
from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from ..errors import AncflexWarning, DimensionError, InputError
from .craig_bampton import SPAN_RTOL, ProjectionWarning, ReducedModel, reduce

#: default significance of a candidate direction (relative to the largest candidate norm)
VECTOR_RTOL = 1e-7
#: default number of directions each snapshot set is compressed to before it is combined
DEFAULT_COMPRESS = 200


# ------------------------------------------------------------------------------ snapshot sets
def save_snapshot_set(path, Q: np.ndarray, *, t: np.ndarray | None = None,
                      attrs: dict | None = None) -> Path:
    """Write a snapshot set (full states ``Q``, shape (n, ndof)) as a plain HDF5 file.

    Layout: dataset ``q`` (n, ndof), optional ``t`` (n,), attributes from ``attrs`` (e.g. the
    parameters of the run). A ``results.h5`` of ``ancflex run`` has the same ``q`` dataset,
    so either kind of file can be given to :func:`load_snapshot_sets`.
    """
    import h5py
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        f.create_dataset("q", data=np.asarray(Q, dtype=float), compression="gzip")
        if t is not None:
            f.create_dataset("t", data=np.asarray(t, dtype=float))
        f.attrs["kind"] = "ancflex snapshot set"
        for k, v in (attrs or {}).items():
            f.attrs[k] = v
    return path


def load_snapshot_sets(sources, ndof: int | None = None, *, every: int = 1) -> list[np.ndarray]:
    """Snapshot sets from arrays (n, ndof) and/or HDF5 paths (dataset ``q``); each stays one set.

    ``every`` keeps every ``every``-th state of a file. ``ndof`` (optional) is checked.
    """
    import h5py
    if isinstance(sources, (str, Path, np.ndarray)):
        sources = [sources]
    out = []
    for i, s in enumerate(sources):
        if isinstance(s, (str, Path)):
            p = Path(s)
            if not p.exists():
                raise InputError(f"snapshot set {i}: file '{p}' does not exist")
            try:
                with h5py.File(p, "r") as f:
                    Q = np.asarray(f["q"][::int(every)], dtype=float)
            except (OSError, KeyError) as exc:
                raise InputError(f"snapshot set {i}: cannot read dataset 'q' of '{p}': {exc}") from exc
        else:
            Q = np.atleast_2d(np.asarray(s, dtype=float))
        if Q.ndim != 2 or (ndof is not None and Q.shape[1] != ndof):
            raise DimensionError(f"snapshot set {i} has shape {Q.shape}; the model has {ndof} "
                                 "coordinates (use runs of the same mesh)")
        out.append(Q)
    return out


# ------------------------------------------------------------------------------ enrichments
class VectorEnrichment:
    """Base class: ``candidates(ctx) -> (ndof, k)`` full-coordinate fields (any boundary part
    is removed by the builder: only the interior remainder ``q - T_b q_b`` is kept)."""

    label = "vector"

    def __init__(self, *, max_vectors: int | None = None, energy: float | None = None,
                 rtol: float = VECTOR_RTOL):
        if max_vectors is not None and (isinstance(max_vectors, bool) or int(max_vectors) < 0):
            raise InputError(f"{type(self).__name__}: max_vectors must be a count >= 0, got {max_vectors!r}")
        if energy is not None and not 0.0 < float(energy) <= 1.0:
            raise InputError(f"{type(self).__name__}: energy must lie in (0, 1], got {energy!r}")
        self.max_vectors = None if max_vectors is None else int(max_vectors)
        self.energy = None if energy is None else float(energy)
        self.rtol = float(rtol)

    def candidates(self, ctx: VectorContext) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def apply(self, ctx: VectorContext) -> int:
        return ctx.add(self.candidates(ctx), self.label, rtol=self.rtol,
                       max_vectors=self.max_vectors, energy=self.energy)


class VectorPOD(VectorEnrichment):
    """Vector POD of the non-affine remainder of snapshot sets from many runs.

    Each set (array (n, ndof) or HDF5 path with dataset ``q``) is reduced to its remainder
    ``q - T_b q_b`` (the part the constraint modes do not give), projected out of the current
    basis, and compressed to at most ``compress`` ``M``-orthonormal directions (weighted by
    their singular values); the compressed sets are combined and truncated by the energy
    fraction ``energy`` and/or the count ``max_vectors`` (alias ``n_vectors``). Every set
    counts by its own energy: normalise with ``normalize=True`` (each set scaled to unit
    energy) so that a short run is not drowned by a long one.
    """

    label = "vpod"

    def __init__(self, snapshots, *, energy: float | None = None, n_vectors: int | None = None,
                 max_vectors: int | None = None, every: int = 1, compress: int = DEFAULT_COMPRESS,
                 normalize: bool = True, rtol: float = VECTOR_RTOL):
        super().__init__(max_vectors=max_vectors if max_vectors is not None else n_vectors,
                         energy=energy, rtol=rtol)
        self.snapshots = snapshots
        self.every = int(every)
        self.compress = int(compress)
        self.normalize = bool(normalize)

    def candidates(self, ctx: VectorContext) -> np.ndarray:
        sets = load_snapshot_sets(self.snapshots, ctx.model.ndof, every=self.every)
        parts = []
        for Q in sets:
            R = ctx.orthogonal_remainder(ctx.remainder(Q.T))
            lam, U = ctx.gram_pod(R)
            k = min(self.compress, int(np.count_nonzero(lam > 0)))
            if k == 0:
                continue
            s = np.sqrt(lam[:k])
            if self.normalize:
                s = s / np.sqrt(np.sum(lam[lam > 0]))
            parts.append(U[:, :k] * s)
        return np.hstack(parts) if parts else np.zeros((ctx.model.ndof, 0))


class VectorTangentModes(VectorEnrichment):
    """Lowest ``n`` modes of the linearised full tangent ``K_c + K_t(q)`` with the boundary fixed
    (interior coordinates, mass ``M_ii``), at the reference and at each of ``states``
    (full states, e.g. from training runs). Vector modes: the membrane-stiffened tangent of a
    deformed state couples the directions, which a scalar basis cannot represent.
    """

    label = "vtangent"

    def __init__(self, n: int, states=None, *, max_vectors: int | None = None,
                 rtol: float = VECTOR_RTOL):
        if isinstance(n, bool) or int(n) < 1:
            raise InputError(f"VectorTangentModes: n must be a count >= 1, got {n!r}")
        super().__init__(max_vectors=max_vectors, rtol=rtol)
        self.n = int(n)
        self.states = states

    def candidates(self, ctx: VectorContext) -> np.ndarray:
        model = ctx.model
        Qs = [model.reference_coordinates()]
        if self.states is not None:
            Qs += list(np.atleast_2d(np.asarray(self.states, dtype=float)))
        i = ctx.interior_dofs
        M = sp.csr_array(model.mass())[i][:, i].toarray()
        out = []
        for q in Qs:
            _, K = model.internal_force_and_tangent(q)
            K = sp.csr_array(K)[i][:, i].toarray()
            k = min(self.n, i.size)
            lam, Y = sla.eigh(0.5 * (K + K.T), 0.5 * (M + M.T), subset_by_index=[0, k - 1])
            Z = np.zeros((model.ndof, k))
            Z[i] = Y
            out.append(Z)
        return np.hstack(out)


class NonlinearRitz(VectorEnrichment):
    """Static nonlinear (membrane-aware) Ritz vectors: the boundary held at the reference, the
    equilibria ``K_c (q - q0) + Q_nl(q) = s m g_d`` of the full model under a body force of
    ``s`` times gravity's magnitude along each direction ``d`` of ``directions``, for every
    ``s`` of ``scales`` (solved by Newton with load stepping in that order). Each equilibrium
    ``q - q0`` is a candidate; the deformation of the membrane under a large load is in it.
    """

    label = "nlritz"

    def __init__(self, scales: Sequence[float] = (0.25, 0.5, 1.0),
                 directions=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)), *,
                 g: float = 9.81, max_vectors: int | None = None, rtol: float = VECTOR_RTOL,
                 newton_tol: float = 1e-10, max_iter: int = 40):
        super().__init__(max_vectors=max_vectors, rtol=rtol)
        self.scales = [float(s) for s in scales]
        self.directions = np.atleast_2d(np.asarray(directions, dtype=float))
        self.g = float(g)
        self.newton_tol = float(newton_tol)
        self.max_iter = int(max_iter)

    def candidates(self, ctx: VectorContext) -> np.ndarray:
        import scipy.sparse.linalg as spla
        model = ctx.model
        i = ctx.interior_dofs
        q0 = model.reference_coordinates()
        mvec = np.repeat(model.mass_vector_scalar, model.dim)
        out = []
        for dvec in self.directions:
            if dvec.size != model.dim:
                raise DimensionError(f"NonlinearRitz: directions must have {model.dim} entries")
            q = q0.copy()
            for s in self.scales:
                F = s * self.g * mvec * np.tile(dvec, model.nscalar)
                for _ in range(self.max_iter):
                    f, K = model.internal_force_and_tangent(q)
                    r = (F - f)[i]
                    if np.linalg.norm(r) <= self.newton_tol * max(np.linalg.norm(F[i]), 1e-300):
                        break
                    Kii = sp.csc_array(sp.csr_array(K)[i][:, i])
                    q[i] += spla.spsolve(Kii, r)
                out.append(q - q0)
        return np.stack(out, axis=1) if out else np.zeros((model.ndof, 0))


# ------------------------------------------------------------------------------ builder context
class VectorContext:
    """What a vector enrichment sees: the full ``model``, the Kronecker start ``kron``, the
    current basis columns, and helpers (interior remainder, POD of a candidate set)."""

    def __init__(self, kron: ReducedModel):
        self.kron = kron
        self.model = kron.model
        self.M = sp.csr_array(self.model.mass())
        T0 = kron.T.toarray()
        self.bdofs = kron.boundary_full_dofs
        self.bcols = kron._boundary_reduced
        self.Tb = T0[:, self.bcols]
        icol = np.setdiff1d(np.arange(kron.ndof), self.bcols)
        self.W = T0[:, icol]                      # current interior columns (M-orthonormal)
        self.labels = ["kron"] * icol.size
        mask = np.ones(self.model.ndof, dtype=bool)
        mask[self.bdofs] = False
        self.interior_dofs = np.flatnonzero(mask)

    def remainder(self, Q: np.ndarray) -> np.ndarray:
        """``Q - T_b Q_b`` for full fields as columns (ndof, k): zero on the boundary."""
        Q = np.asarray(Q, dtype=float)
        R = Q - self.Tb @ Q[self.bdofs]
        R[self.bdofs] = 0.0
        return R

    def orthogonal_remainder(self, R: np.ndarray) -> np.ndarray:
        """``R`` with its ``M``-projection on the current interior columns removed (twice)."""
        for _ in range(2):
            R = R - self.W @ (self.W.T @ (self.M @ R))
        return R

    def gram_pod(self, R: np.ndarray):
        """POD of the columns of ``R`` in the ``M`` inner product: ``(lam, U)``, ``U``
        M-orthonormal, ``lam`` the energies in decreasing order (method of snapshots)."""
        if R.shape[1] == 0:
            return np.zeros(0), np.zeros((R.shape[0], 0))
        MR = self.M @ R
        G = R.T @ MR
        lam, Y = np.linalg.eigh(0.5 * (G + G.T))
        lam, Y = lam[::-1], Y[:, ::-1]
        tiny = max(float(lam[0]), 0.0) * 1e-14
        keep = lam > tiny
        lam, Y = lam[keep], Y[:, keep]
        U = R @ (Y / np.sqrt(lam))
        return lam, U

    def add(self, C: np.ndarray, label: str, *, rtol: float = VECTOR_RTOL,
            max_vectors: int | None = None, energy: float | None = None) -> int:
        """Append the significant, M-orthonormalised part of the candidates ``C`` (ndof, k)."""
        C = np.asarray(C, dtype=float)
        if C.ndim != 2 or C.shape[0] != self.model.ndof:
            raise DimensionError(f"vector candidates must have shape ({self.model.ndof}, k), got {C.shape}")
        if C.shape[1] == 0:
            return 0
        R = self.remainder(C)
        ref = float(np.sqrt(np.max(np.einsum("ik,ik->k", R, self.M @ R))))
        if ref == 0.0:
            return 0
        R = self.orthogonal_remainder(R / ref)
        lam, U = self.gram_pod(R)
        nk = int(np.count_nonzero(lam > rtol**2))
        if energy is not None and nk:
            frac = np.cumsum(lam[:nk]) / float(np.sum(lam))
            nk = min(nk, int(np.searchsorted(frac, energy - 1e-15) + 1))
        if max_vectors is not None:
            nk = min(nk, int(max_vectors))
        if nk == 0:
            return 0
        Wn = U[:, :nk]
        for _ in range(2):                       # CGS2 + Cholesky QR against the current columns
            Wn = self.orthogonal_remainder(Wn)
            G = Wn.T @ (self.M @ Wn)
            L = np.linalg.cholesky(0.5 * (G + G.T))
            Wn = sla.solve_triangular(L, Wn.T, lower=True).T
        Wn[self.bdofs] = 0.0
        self.W = np.hstack([self.W, Wn])
        self.labels.extend(f"{label} {j + 1}" for j in range(nk))
        return nk


# ------------------------------------------------------------------------------ nonlinear force
class VectorProjectedForce:
    """``T^T Q_nl(T e)`` and ``T^T K_t(T e) T`` of a vector basis, evaluated in full coordinates."""

    needs_full_state = True

    def __init__(self, reduced: VectorReducedModel):
        self.reduced = reduced
        self.model = reduced.model
        self.n_evaluations = 0

    def force(self, e: np.ndarray, q: np.ndarray) -> np.ndarray:
        self.n_evaluations += 1
        return self.reduced.T.T @ self.model.nonlinear_force(q)

    def force_and_tangent(self, e: np.ndarray, q: np.ndarray):
        self.n_evaluations += 1
        m = self.model
        Q, blocks = m.nonlinear_force_and_tangent(q)
        K = m._bsr(blocks)
        T = self.reduced.T
        return T.T @ Q, T.T @ np.asarray(K @ T)

    def energy(self, e: np.ndarray) -> float:
        m = self.model
        q = self.reduced.expand(e)
        return float(sum(g.family.nonlinear_energy(m._element_coords(g, q)).sum() for g in m.groups))

    def summary(self) -> str:
        return "Green-Lagrange force in full coordinates, projected"


# ------------------------------------------------------------------------------ reduced model
class VectorReducedModel(ReducedModel):
    """A reduced model with a general dense basis ``T`` (see the module docstring).

    Same face as :class:`ReducedModel` (and :class:`ancflex.model.Model`): the solvers,
    events (:func:`~ancflex.scenarios.reduction.reduced_event`) and the results writer use it
    unchanged. ``T`` is a dense array (ndof x n); ``labels`` name its columns.
    """

    basis_kind = "vector"

    def __init__(self, model, T: np.ndarray, boundary_full_dofs: np.ndarray,
                 boundary_columns: np.ndarray, components, labels: list[str]):
        model.finalize()
        self.model = model
        self.dim = model.dim
        self.components = components
        self.T = np.ascontiguousarray(T, dtype=float)
        self.T_s = None
        self.ndof = self.T.shape[1]
        self.nscalar_reduced = None
        self.dense = True
        self.labels = list(labels)
        self.boundary_full_dofs = np.asarray(boundary_full_dofs, dtype=int)
        self._boundary_reduced = np.asarray(boundary_columns, dtype=int)
        self._full_to_reduced = np.full(model.ndof, -1, dtype=int)
        self._full_to_reduced[self.boundary_full_dofs] = self._boundary_reduced
        self.interior_columns = np.setdiff1d(np.arange(self.ndof), self._boundary_reduced)
        self._M_full = sp.csr_array(model.mass())
        self._M = self._sym(self.T.T @ np.asarray(self._M_full @ self.T))
        self._Kc = self._sym(self.T.T @ np.asarray(model.constant_stiffness() @ self.T))
        self.q_ref = model.reference_coordinates()
        self._fc0 = self.T.T @ (model.constant_stiffness() @ self.q_ref)
        self.nonlinear = VectorProjectedForce(self)
        self.e_ref = self.project(self.q_ref)
        res = self.span_residual(self.q_ref)
        if res > SPAN_RTOL:
            warnings.warn(f"the reference configuration is not in the reduced basis (relative "
                          f"residual {res:.1e})", ProjectionWarning, stacklevel=2)
        self._initial = None

    @staticmethod
    def _sym(A):
        A = np.asarray(A)
        return 0.5 * (A + A.T)

    # -- projections ---------------------------------------------------------------------------
    def project_vector(self, f: np.ndarray) -> np.ndarray:
        return self.T.T @ np.asarray(f, dtype=float)

    def project_blocks(self, blocks, indices, indptr):
        K = self.model._bsr(blocks)
        return self.T.T @ np.asarray(K @ self.T)

    def project_matrix(self, A):
        if A is None:
            return None
        A = sp.csr_array(A)
        return self.T.T @ np.asarray(A @ self.T)

    def expand(self, e: np.ndarray) -> np.ndarray:
        e = np.asarray(e, dtype=float)
        if e.shape[-1] != self.ndof:
            raise DimensionError(f"reduced states must have {self.ndof} entries, got {e.shape}")
        return e @ self.T.T

    def project(self, q: np.ndarray) -> np.ndarray:
        """``e_b = q_b``, ``xi = T_i^T M (q - T_b q_b)`` (exact for states in the span)."""
        q = np.asarray(q, dtype=float)
        if q.shape[-1] != self.model.ndof:
            raise DimensionError(f"full states must have {self.model.ndof} entries, got {q.shape}")
        Q = q.reshape(-1, self.model.ndof)
        E = np.zeros((Q.shape[0], self.ndof))
        bc = self._boundary_reduced
        E[:, bc] = Q[:, self.boundary_full_dofs]
        R = Q - E[:, bc] @ self.T[:, bc].T
        Ti = self.T[:, self.interior_columns]
        E[:, self.interior_columns] = np.asarray(self._M_full @ R.T).T @ Ti
        return E[0] if q.ndim == 1 else E.reshape(q.shape[:-1] + (self.ndof,))

    # -- forces (no expansion when the nonlinear force works on e alone) -------------------------
    def nonlinear_force(self, e: np.ndarray) -> np.ndarray:
        q = self.expand(e) if getattr(self.nonlinear, "needs_full_state", True) else None
        return self.nonlinear.force(e, q)

    def internal_force_and_tangent(self, e: np.ndarray):
        q = self.expand(e) if getattr(self.nonlinear, "needs_full_state", True) else None
        Q, K = self.nonlinear.force_and_tangent(e, q)
        return self._Kc @ e - self._fc0 + Q, K + self._Kc

    def external_force(self, t: float, e: np.ndarray, de: np.ndarray | None = None) -> np.ndarray:
        m = self.model
        if not m.loads and not m.extra_forces:          # gravity only: a constant, projected once
            if getattr(self, "_gravity_reduced", None) is None:
                self._gravity_reduced = self.T.T @ m._gravity_force
            return self._gravity_reduced.copy()
        return super().external_force(t, e, de)

    def external_jacobians(self, t: float, e: np.ndarray, de: np.ndarray | None = None):
        m = self.model
        if not m.loads and not m.extra_forces:
            return None, None
        return super().external_jacobians(t, e, de)

    def compiled_description(self):
        """The compiled integrator's description of this model (Gauss-point ECSW force only),
        or the reason why there is none (see :func:`ancflex.integrate._compiled.describe`)."""
        from ..integrate._compiled import describe_vector_reduced
        return describe_vector_reduced(self)

    def precompute_tensors(self, **options) -> None:
        raise InputError("precomputed reduced tensors exist for Kronecker bases T = T_s ⊗ I only; "
                         "for a vector basis use hyper-reduction: red.hyper_reduce(snapshots) (ECSW)")

    def hyper_reduce(self, snapshots, **options):
        """Replace :attr:`nonlinear` by an ECSW element sample trained on ``snapshots`` (full or
        reduced states); see :func:`ancflex.reduction.ecsw.train_ecsw`. Returns the force."""
        from .ecsw import train_ecsw
        self.nonlinear = train_ecsw(self, snapshots, **options)
        return self.nonlinear

    def summary(self) -> str:
        kinds: dict[str, int] = {}
        for lab in self.labels[self._boundary_reduced.size:]:
            k = lab.split(" ")[0]
            kinds[k] = kinds.get(k, 0) + 1
        parts = ", ".join(f"{v} {k}" for k, v in kinds.items())
        return (f"vector reduced model: {self.ndof} coordinates (full: {self.model.ndof}): "
                f"{self._boundary_reduced.size} boundary coordinates, {parts}")


def reduce_vector(model, boundary=None, modes=0, *, enrich=(), vector=(), max_frequency=None,
                  extra_boundary=None, bodies=None) -> VectorReducedModel:
    """A vector-basis reduced model: the Craig-Bampton constraint modes of ``reduce(model,
    boundary, modes, ...)`` (plus its Kronecker modes/enrichments) and the vector enrichments
    ``vector`` (:class:`VectorPOD`, :class:`VectorTangentModes`, :class:`NonlinearRitz`),
    applied in order.

    Every rigid motion of the reference stays exact (the constraint modes hold the affine
    fields); ``modes="all"`` with no vector enrichment gives the complete basis of the
    Kronecker model.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ProjectionWarning)
        kron = reduce(model, boundary=boundary, modes=modes, enrich=enrich,
                      max_frequency=max_frequency, extra_boundary=extra_boundary, bodies=bodies)
    ctx = VectorContext(kron)
    if isinstance(vector, VectorEnrichment):
        vector = (vector,)
    for en in vector:
        if not isinstance(en, VectorEnrichment):
            raise InputError(f"reduce_vector: vector items must be VectorEnrichment objects, got "
                             f"{type(en).__name__}")
        en.apply(ctx)
    nb = ctx.bcols.size
    T = np.hstack([ctx.Tb, ctx.W])
    labels = ["boundary"] * nb + ctx.labels
    red = VectorReducedModel(model, T, ctx.bdofs, np.arange(nb), kron.components, labels)
    if not ctx.W.shape[1] and not nb:
        warnings.warn("reduce_vector: empty basis", AncflexWarning, stacklevel=2)
    return red
