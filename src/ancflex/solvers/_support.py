"""Is every rigid motion held?  The check static analysis runs before its first load step.

An ANCF body's elastic energy is exactly invariant under rigid motion, so the tangent at a
stress-free state has the rigid fields of every body in its null space: translations move
the positions ``r``; an (infinitesimal) rotation ``omega`` turns every nodal vector,
``dX = omega x (X - c)`` for positions and ``dX = omega x X`` for gradients (``r_x, r_y,
r_xy``, ... and a rigid body's frame vectors alike).  Only the constraints can hold them:
the motion ``R v`` (``R`` the rigid fields of all bodies, ``v`` their amplitudes) is free
when ``C_q R v = 0``.  A free combination is a body (or a chain of bodies) with no support;
the saddle-point tangent is then singular whatever the load, and Newton would report an
overflow or "take more load steps" instead of the cause.

The test is exact (no tolerance on the stiffness): ``R`` is orthonormalised per body, the
rows of ``C_q`` are normalised, and a singular value of ``C_q R`` below
:data:`FREE_RTOL` is a free motion.  It needs the node kinds of a full model
(``system.node_kinds``); a reduced system is checked through the model it reduces
(``system.model`` and ``system.project``, the reduced basis contains rigid motion exactly);
any other system is not checked.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

#: singular value of the normalised ``C_q R`` below which a rigid motion counts as free
FREE_RTOL = 1e-8


def _skew_generators(dim: int) -> list[np.ndarray]:
    if dim == 2:
        return [np.array([[0.0, -1.0], [1.0, 0.0]])]
    out = []
    for k in range(3):
        w = np.zeros(3)
        w[k] = 1.0
        out.append(np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]]))
    return out


def rigid_fields(model, q: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Per body (and for nodes outside every body): ``(name, F, c)`` with ``F`` (ndof, k)
    the ``dim`` translation and the rotation fields (about the centroid ``c`` of the body's
    positions) at ``q``."""
    model.finalize()
    d, nn = model.dim, len(model.node_kinds)
    Q = np.asarray(q, dtype=float).reshape(model.nscalar, d)
    groups = [(b.name, np.asarray(b.nodes, dtype=int)) for b in model.bodies.values()]
    seen = np.zeros(nn, dtype=bool)
    for _, nodes in groups:
        seen[nodes] = True
    if not seen.all():
        groups.append(("<nodes outside bodies>", np.flatnonzero(~seen)))
    out = []
    for name, nodes in groups:
        pos = np.array([model.scalar_index(int(n), "r") for n in nodes
                        if "r" in model.node_kinds[int(n)]], dtype=int)
        grads = np.array([model.scalar_index(int(n), k) for n in nodes
                          for k in model.node_kinds[int(n)] if k != "r"], dtype=int)
        c = Q[pos].mean(axis=0) if pos.size else np.zeros(d)
        cols = []
        for i in range(d):
            F = np.zeros((model.nscalar, d))
            F[pos, i] = 1.0
            cols.append(F.ravel())
        for W in _skew_generators(d):
            F = np.zeros((model.nscalar, d))
            F[pos] = (Q[pos] - c) @ W.T
            if grads.size:
                F[grads] = Q[grads] @ W.T
            cols.append(F.ravel())
        out.append((name, np.stack(cols, axis=1), c))
    return out


def _vec(v) -> str:
    return "(" + ", ".join(f"{x:.3g}" for x in (0.0 if abs(x) < 1e-12 else x for x in v)) + ")"


def describe_motions(P: np.ndarray, c: np.ndarray) -> str:
    """Words for the free rigid motions of one body: rows of ``P`` are amplitudes
    ``(v, omega)`` of ``dr = v + omega x (x - c)`` (2D: ``omega J (x - c)``)."""
    d = c.size
    nrot = P.shape[1] - d
    Pr, Pt = P[:, d:], P[:, :d]
    r_all = np.linalg.matrix_rank(P, tol=1e-8)
    r_rot = np.linalg.matrix_rank(Pr, tol=1e-8)
    parts = []
    if r_all - r_rot > 0:                       # pure translations in the free span
        N = sla.null_space(Pr.T, rcond=1e-8)    # combinations with omega = 0
        T = sla.orth((N.T @ Pt).T, rcond=1e-8).T
        if T.shape[0] == d:
            parts.append("translation in every direction")
        else:
            parts.append("translation along " + " and ".join(_vec(t / t[np.argmax(np.abs(t))]) for t in T))
    if r_rot:
        what = ("rotation" if d == 2 else
                "rotation about every axis" if r_rot == 3 else
                "rotation about " + " and ".join(
                    _vec(w / w[np.argmax(np.abs(w))]) for w in sla.orth(Pr.T, rcond=1e-8).T))
        if r_all == r_rot:                      # no free translation: a fixed point exists
            if d == 2:
                rows = [(np.array([[0.0, -1.0], [1.0, 0.0]]) * w[0], -v) for v, w in zip(Pt, Pr)]
            else:
                rows = [(np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]]), -v)
                        for v, w in zip(Pt, Pr)]
            A = np.concatenate([a for a, _ in rows])
            b = np.concatenate([b for _, b in rows])
            x, *_ = np.linalg.lstsq(A, b, rcond=None)
            if np.linalg.norm(A @ x - b) <= 1e-6 * max(np.linalg.norm(b), 1e-300) + 1e-12:
                what += f" through {_vec(c + x)}"
        parts.append(what)
    n = r_all
    return f"{n} free rigid motion{'s' if n > 1 else ''}: " + ", ".join(parts) if nrot >= 0 else ""


def free_rigid_motions(system, t: float, q: np.ndarray, Cq=None, rows=None) -> list[str]:
    """Descriptions of the rigid motions no constraint holds (empty when all are held, or
    when the system cannot be checked).  ``rows`` restricts ``C_q`` to those rows."""
    if hasattr(system, "node_kinds") and hasattr(system, "bodies"):
        model, to_sys = system, None
        qm = q
    elif hasattr(system, "model") and hasattr(system, "project") and hasattr(system, "expand"):
        model, to_sys = system.model, system.project
        qm = system.expand(q)
    else:
        return []
    if Cq is None:
        Cq = system.constraint_jacobian(t, q)
    Cq = sp.csr_array(Cq)
    if rows is not None:
        Cq = Cq[np.asarray(rows, dtype=int)]
    fields = rigid_fields(model, qm)
    basis, owners = [], []
    for name, F, c in fields:
        nrm = np.linalg.norm(F, axis=0)
        keep = nrm > 1e-12 * max(nrm.max(), 1e-300)        # e.g. a straight cable's own axis
        if not keep.any():
            continue
        Fk = F[:, keep] / nrm[keep]
        U, s, _ = np.linalg.svd(Fk, full_matrices=False)
        U = U[:, : int(np.sum(s > 1e-10 * s[0]))]            # orthonormal rigid fields
        Us = U if to_sys is None else np.stack([to_sys(U[:, j]) for j in range(U.shape[1])], axis=1)
        basis.append(Us)
        owners.append((name, Fk, keep, nrm, c, U))
    if not basis:
        return []
    B = np.concatenate(basis, axis=1)
    k = B.shape[1]
    if Cq.shape[0] == 0:
        free = np.eye(k)
    else:
        rn = np.sqrt(np.asarray(Cq.multiply(Cq).sum(axis=1)).ravel())
        rn[rn == 0] = 1.0
        A = np.asarray(Cq @ B) / rn[:, None]
        if A.shape[0] < k:                                  # pad: the k x k R below
            A = np.vstack([A, np.zeros((k - A.shape[0], k))])
        R = np.linalg.qr(A, mode="r")                       # k x k, however many rows
        _, s, Vt = np.linalg.svd(R)
        free = Vt[s < FREE_RTOL]
    if free.shape[0] == 0:
        return []
    out, j = [], 0
    for name, Fk, keep, nrm, c, U in owners:
        seg = free[:, j:j + U.shape[1]]
        j += U.shape[1]
        rows = seg[np.linalg.norm(seg, axis=1) > 1e-6]
        if rows.size == 0:
            continue
        # physical amplitudes (v, omega) of the free motions that move this body
        amp = np.linalg.lstsq(Fk, U @ rows.T, rcond=None)[0].T / nrm[keep]
        P = np.zeros((amp.shape[0], keep.size))
        P[:, keep] = amp
        out.append(f"body '{name}': {describe_motions(P, c)}")
    return out
