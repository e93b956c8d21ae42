"""Enrichments of the Craig-Bampton basis.

Each enrichment proposes *scalar* interior vectors (``n_i`` entries, zero on the boundary),
which :meth:`ComponentContext.add` makes ``m_ii``-orthonormal to the current interior vectors
``V`` and appends, keeping the significant directions only.  Because they live on the interior
and the static constraint modes stay in the basis, every enrichment keeps rigid motion exact,
and because every scalar vector is copied into each direction (``T = T_s ⊗ I``) the enriched
span stays invariant under rotations of all nodal vectors.  A full-coordinate vector (a
deformed state, a modal derivative) contributes its ``dim`` components as ``dim`` scalar
vectors.

* :class:`LoadRitz`: static response of the constant part to gravity and applied loads with
  the boundary fixed, ``k_ii^{-1} f_i`` (load-dependent Ritz vectors / static correction).
  With it the linear static response of the constant part to those loads is exact.
* :class:`ModalDerivatives`: static modal derivatives of the fixed-interface modes through the
  q-dependence of the Green-Lagrange tangent,
  ``theta_AB = -K_0,ii^{-1} (dK_t/dxi_B) phi_A`` with ``K_0 = K_c + K_t(q_ref)``; the
  directional derivative is a central difference of the tangent, exact up to round-off for the
  quadratic tangents of Green-Lagrange strain.
* :class:`POD`: proper orthogonal decomposition of the non-affine remainder
  ``q_i - Psi q_b`` of a training trajectory (full states from another run), projected out of
  the current basis, truncated by an energy fraction and/or a count.  Since each state gives
  its ``dim`` component columns, the POD basis learnt from a rotated run is the same.
* "More boundary nodes" is not an object: pass ``extra_boundary=`` to :func:`reduce`.
* :class:`ReferenceShape` is applied automatically first: it adds the non-affine part of the
  reference configuration (non-zero only for curved references) so that ``q_ref`` and all its
  rigid motions are in the span.
"""
from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import DimensionError, InputError, SingularSystemError

#: default significance of a candidate direction, relative to the largest candidate norm
DEFAULT_RTOL = 1e-6
#: modal-derivative step: the mode is scaled to this fraction of the component's extent
MD_STEP = 1e-2


class Enrichment(ABC):
    """Base class.  Subclasses implement ``candidates(ctx) -> (n_i, k)`` or ``apply(ctx)``."""

    label = "enrichment"

    def __init__(self, *, max_vectors: int | None = None, rtol: float = DEFAULT_RTOL):
        if max_vectors is not None and (isinstance(max_vectors, bool) or int(max_vectors) < 0):
            raise InputError(f"{type(self).__name__}: max_vectors must be a count >= 0, got {max_vectors!r}")
        if not 0.0 < float(rtol) < 1.0:
            raise InputError(f"{type(self).__name__}: rtol must lie in (0, 1), got {rtol!r}")
        self.max_vectors = None if max_vectors is None else int(max_vectors)
        self.rtol = float(rtol)

    @abstractmethod
    def candidates(self, ctx) -> np.ndarray:
        """Scalar interior candidate vectors, shape (n_i, k)."""

    def apply(self, ctx) -> int:
        """Append the significant, orthonormalised candidates to ``ctx.V``; return how many."""
        C = self.candidates(ctx)
        return ctx.add(C, self.label, rtol=self.rtol, max_vectors=self.max_vectors)


class ReferenceShape(Enrichment):
    """The non-affine part of the reference shape (applied automatically by ``reduce``)."""

    label = "reference"

    def __init__(self, atol_rel: float = 1e-10):
        super().__init__(rtol=1e-8)
        self.atol_rel = atol_rel

    def candidates(self, ctx) -> np.ndarray:
        q_ref = ctx.model.reference_coordinates()
        return ctx.interior_remainder(q_ref[None])

    def apply(self, ctx) -> int:
        R = self.candidates(ctx)
        Q = ctx.model.reference_coordinates().reshape(-1, ctx.dim)
        scale = max(float(np.linalg.norm(Q[np.concatenate([ctx.boundary, ctx.interior])])), 1e-300)
        if np.linalg.norm(R) <= self.atol_rel * scale:
            return 0
        return ctx.add(R, self.label, rtol=self.rtol)


class LoadRitz(Enrichment):
    """Static response of the constant part to gravity and loads, boundary fixed.

    Parameters
    ----------
    gravity : bool
        Include the response to the body force ``m_vec`` (when the model's gravity is non-zero).
    loads : bool
        Include the response to each of the model's loads, taken at ``(t, q_ref)``.
    t : float
        Time at which the loads are evaluated (default 1: the full static load).
    """

    label = "ritz"

    def __init__(self, *, gravity: bool = True, loads: bool = True, t: float = 1.0,
                 max_vectors: int | None = None, rtol: float = DEFAULT_RTOL):
        super().__init__(max_vectors=max_vectors, rtol=rtol)
        self.gravity, self.loads, self.t = bool(gravity), bool(loads), float(t)

    def candidates(self, ctx) -> np.ndarray:
        model, d, i = ctx.model, ctx.dim, ctx.interior
        cols = []
        if self.gravity and np.any(model.gravity != 0.0):
            cols.append(model.mass_vector_scalar[i][:, None])
        if self.loads:
            q_ref = model.reference_coordinates()
            for ld in model.loads:
                F = np.asarray(ld.force(self.t, q_ref), dtype=float).reshape(-1, d)[i]
                cols.append(F)
        if not cols:
            return np.zeros((i.size, 0))
        F = np.hstack(cols)
        F = F[:, np.linalg.norm(F, axis=0) > 0]
        return ctx.solve_kii(F) if F.shape[1] else F


class ModalDerivatives(Enrichment):
    """Static modal derivatives of the fixed-interface modes (membrane coupling).

    Parameters
    ----------
    modes : int, optional
        Use the lowest ``modes`` fixed-interface scalar modes (default: all kept ones); with
        ``dim`` directions each, the ``A <= B`` pairs give ``n (n + 1) / 2`` vectors for
        ``n = modes * dim``, each contributing ``dim`` scalar candidates.
    max_vectors : int, optional
        Keep at most this many scalar vectors (the most energetic directions of the candidates).
    step : float
        Mode amplitude of the central difference, as a fraction of the component's extent.
    """

    label = "md"

    def __init__(self, *, modes: int | None = None, max_vectors: int | None = None,
                 rtol: float = DEFAULT_RTOL, step: float = MD_STEP):
        super().__init__(max_vectors=max_vectors, rtol=rtol)
        if modes is not None and (isinstance(modes, bool) or int(modes) < 1):
            raise InputError(f"ModalDerivatives: modes must be a count >= 1, got {modes!r}")
        if not float(step) > 0:
            raise InputError(f"ModalDerivatives: step must be positive, got {step!r}")
        self.modes = None if modes is None else int(modes)
        self.step = float(step)

    def candidates(self, ctx) -> np.ndarray:
        model, d = ctx.model, ctx.dim
        n = ctx.n_modes if self.modes is None else min(self.modes, ctx.n_modes)
        ni = ctx.interior.size
        if n == 0:
            return np.zeros((ni, 0))
        q_ref = model.reference_coordinates()
        I = ctx.interior_dofs
        _, K0 = model.internal_force_and_tangent(q_ref)
        K0_ii = sp.csc_array(sp.csr_array(K0)[I][:, I])
        try:
            lu = spla.splu(K0_ii)
        except RuntimeError as exc:
            raise SingularSystemError(f"ModalDerivatives: the interior tangent of '{ctx.name}' is "
                                      f"singular ({exc})") from exc
        # full interior vectors of the modes: scalar mode a in direction j -> column a * d + j
        Phi = ctx.V[:, :n]
        P = np.zeros((ni, d, n, d))
        for j in range(d):
            P[:, j, :, j] = Phi
        P = P.reshape(ni * d, n * d)
        Q0 = q_ref.reshape(-1, d)[np.concatenate([ctx.boundary, ctx.interior])]
        extent = float(np.linalg.norm(Q0.max(axis=0) - Q0.min(axis=0))) or 1.0
        out = []
        for B in range(n * d):
            h = self.step * extent / np.abs(P[:, B]).max()
            dq = np.zeros(q_ref.size)
            dq[I] = h * P[:, B]
            Kp = sp.csr_array(model.internal_force_and_tangent(q_ref + dq)[1])[I][:, I]
            Km = sp.csr_array(model.internal_force_and_tangent(q_ref - dq)[1])[I][:, I]
            dK = (Kp - Km) / (2.0 * h)
            rhs = -(dK @ P[:, B:])                  # pairs A >= B
            out.append(lu.solve(np.asarray(rhs)))
        theta = np.hstack(out)                      # (ni * d, npairs)
        return theta.reshape(ni, d * theta.shape[1])


class POD(Enrichment):
    """POD of the non-affine remainder of a training trajectory.

    Parameters
    ----------
    snapshots : array_like, shape (n, ndof) or (ndof,)
        Full states of the model (e.g. ``solution.q`` of a full run, or a static path).
    energy : float, optional
        Keep the fewest POD vectors that hold this fraction (0, 1] of the remainder's energy.
    n_vectors : int, optional
        Keep at most this many POD vectors.
    """

    label = "pod"

    def __init__(self, snapshots, *, energy: float | None = None, n_vectors: int | None = None,
                 rtol: float = DEFAULT_RTOL):
        super().__init__(max_vectors=n_vectors, rtol=rtol)
        S = np.asarray(snapshots, dtype=float)
        if S.ndim == 1:
            S = S[None]
        if S.ndim != 2 or S.shape[0] == 0:
            raise DimensionError(f"POD snapshots must have shape (n, ndof), got {S.shape}")
        if not np.all(np.isfinite(S)):
            raise InputError("POD snapshots contain NaN or infinite values")
        if energy is not None and not 0.0 < float(energy) <= 1.0:
            raise InputError(f"POD: energy must lie in (0, 1], got {energy!r}")
        self.snapshots = S
        self.energy = None if energy is None else float(energy)

    def candidates(self, ctx) -> np.ndarray:
        if self.snapshots.shape[1] != ctx.model.ndof:
            raise DimensionError(f"POD snapshots have {self.snapshots.shape[1]} coordinates, the "
                                 f"model has {ctx.model.ndof}")
        return ctx.interior_remainder(self.snapshots)

    def apply(self, ctx) -> int:
        return ctx.add(self.candidates(ctx), self.label, rtol=self.rtol,
                       max_vectors=self.max_vectors, energy=self.energy)


class TangentModes(Enrichment):
    """Fixed-interface modes of the *linearised* stiffness ``K_0 = K_c + K_t(q_ref)``.

    The Craig-Bampton modes use the constant part only.  When that part is much softer than the
    nonlinear one on some fields (the 24-DOF beam: rotating the cross-section gradients against
    the axis costs only the small ``|d_1'|^2`` weight in ``k`` but the shear stiffness in
    ``Q_nl``), its lowest modes are such fields and do not help; the lowest modes of ``K_0``
    do.  Each full-coordinate mode gives its ``dim`` component columns as scalar vectors.

    Parameters
    ----------
    n : int
        Number of lowest full-coordinate modes of ``(K_0,ii, M_ii)`` to use.
    """

    label = "tangent mode"

    def __init__(self, n: int, *, max_vectors: int | None = None, rtol: float = DEFAULT_RTOL):
        super().__init__(max_vectors=max_vectors, rtol=rtol)
        if isinstance(n, bool) or int(n) < 1:
            raise InputError(f"TangentModes: n must be a count >= 1, got {n!r}")
        self.n = int(n)

    def candidates(self, ctx) -> np.ndarray:
        import scipy.linalg as sla
        model, d = ctx.model, ctx.dim
        I = ctx.interior_dofs
        _, K0 = model.internal_force_and_tangent(model.reference_coordinates())
        K = sp.csr_array(K0)[I][:, I]
        M = sp.csr_array(model.mass())[I][:, I]
        n = min(self.n, I.size)
        if I.size <= 2000:
            Kd, Md = K.toarray(), M.toarray()
            _, Y = sla.eigh(0.5 * (Kd + Kd.T), 0.5 * (Md + Md.T), subset_by_index=[0, n - 1])
        else:
            _, Y = spla.eigsh(sp.csc_array(K), k=n, M=sp.csc_array(M), sigma=0.0, which="LM")
        ni = ctx.interior.size
        return Y.reshape(ni, d * n)
