"""Contact of a rigid sphere with flexible bodies (the seed's body hitting a net).

Penalty contact of Hunt-Crossley type between a sphere (centre = a node's position, radius
``R``) and sample points on the elements of the flexible bodies (``n_points`` Gauss points
per element along cables, ``n_points x n_points`` on plates):

.. math::

    \\delta = R - |p - c|, \\qquad f_n = k\\,\\delta^{e}\\,(1 + \\tfrac32 \\alpha \\dot\\delta)_+
    \\quad (\\delta > 0),

acting along ``n = (p - c)/|p - c|`` (``\\dot\\delta = -n·(\\dot p - \\dot c)``) on the point (and opposite on the sphere); the point
force is distributed to the element coordinates by the shape functions.  Frictionless.  The
seed states neither the body nor the contact model: ``k``, ``e`` (1 linear, 1.5 Hertz) and
``alpha`` (damping, s/m) are parameters; the default exponent 1.5 is Hertz's.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .errors import InputError
from .sampling import sample


class SphereContact:
    """Frictionless penalty contact between one sphere and the elements of some bodies.

    Parameters
    ----------
    model : Model
    sphere_node : int
        Node whose position ``r`` is the sphere centre (a point mass or rigid body node).
    radius : float
    bodies : list of str
        Flexible bodies the sphere can touch.
    stiffness : float
        ``k`` [N/m^e].
    exponent : float
        ``e`` (default 1.5).
    damping : float
        Hunt-Crossley ``alpha`` [s/m] (default 0).
    n_points : int
        Sample points per element direction.
    """

    def __init__(self, model, sphere_node: int, radius: float, bodies, *, stiffness: float,
                 exponent: float = 1.5, damping: float = 0.0, n_points: int = 4):
        if not radius > 0:
            raise InputError(f"contact radius must be positive, got {radius}")
        if not stiffness > 0:
            raise InputError(f"contact stiffness must be positive, got {stiffness}")
        if not exponent >= 1:
            raise InputError(f"contact exponent must be >= 1, got {exponent}")
        if damping < 0:
            raise InputError(f"contact damping must be >= 0, got {damping}")
        self.model = model
        self.R, self.k, self.e, self.alpha = float(radius), float(stiffness), float(exponent), float(damping)
        self.c_dofs = model.dofs([sphere_node], ("r",))
        model.finalize()
        d = model.dim
        Ns, dofs = [], []
        for name in bodies:
            if name not in model.bodies:
                raise InputError(f"contact: no body named '{name}'")
            for gi in model.bodies[name].groups:
                g = model.groups[gi]
                N, _ = sample(g.family, n_points)
                gd = g.scalar_conn[:, :, None] * d + np.arange(d)        # (nel, nshape, d)
                Ns.append(N.reshape(-1, N.shape[-1]))
                dofs.append(np.repeat(gd, N.shape[1], axis=0).reshape(-1, N.shape[-1], d)
                            if False else np.broadcast_to(gd[:, None], (gd.shape[0], N.shape[1]) + gd.shape[1:])
                            .reshape(-1, gd.shape[1], d))
        if not Ns:
            raise InputError("contact needs at least one flexible body")
        width = max(n.shape[1] for n in Ns)
        self.N = np.concatenate([np.pad(n, ((0, 0), (0, width - n.shape[1]))) for n in Ns])
        self.P_dofs = np.concatenate([np.pad(dd, ((0, 0), (0, width - dd.shape[1]), (0, 0)),
                                             constant_values=0) for dd in dofs])
        self.n_contacts = 0

    def _kinematics(self, q, v):
        X = q[self.P_dofs]                                  # (npts, nshape, d)
        V = v[self.P_dofs]
        p = np.einsum("ka,kai->ki", self.N, X)
        pv = np.einsum("ka,kai->ki", self.N, V)
        c, cv = q[self.c_dofs], v[self.c_dofs]
        dvec = p - c
        dist = np.linalg.norm(dvec, axis=1)
        act = np.flatnonzero(dist < self.R)
        return act, dvec[act], dist[act], (pv - cv)[act]

    def _forces(self, dvec, dist, vrel):
        n = dvec / np.maximum(dist, 1e-300)[:, None]
        delta = self.R - dist
        ddot = -np.einsum("ki,ki->k", n, vrel)
        base = self.k * delta**self.e
        damp = 1.0 + 1.5 * self.alpha * ddot
        fn = base * damp
        on = fn > 0
        return n, delta, ddot, base, damp, np.where(on, fn, 0.0), on

    def potential(self, q: np.ndarray) -> float:
        """Stored penalty energy ``sum k delta^(e+1) / (e+1)`` (the elastic part of the contact)."""
        act, dvec, dist, _ = self._kinematics(q, np.zeros_like(q))
        return float(np.sum(self.k * (self.R - dist) ** (self.e + 1) / (self.e + 1)))

    def force(self, t, q, v):
        out = np.zeros(q.size)
        act, dvec, dist, vrel = self._kinematics(q, v)
        self.n_contacts = act.size
        if act.size == 0:
            return out
        n, *_, fn, _ = self._forces(dvec, dist, vrel)
        F = fn[:, None] * n                                   # on the points
        np.add.at(out, self.P_dofs[act], self.N[act][:, :, None] * F[:, None, :])
        np.add.at(out, self.c_dofs, -F.sum(axis=0))
        return out

    def jacobians(self, t, q, v):
        act, dvec, dist, vrel = self._kinematics(q, v)
        self.n_contacts = act.size
        ndof = q.size
        if act.size == 0:
            return None, None
        n, delta, ddot, base, damp, fn, on = self._forces(dvec, dist, vrel)
        nn = n[:, :, None] * n[:, None, :]
        dfn = self.k * self.e * delta ** (self.e - 1) * damp * on
        # F = fn n with d = p - c: dF/dd = n (dfn/dd)^T + fn (I - n n^T) / dist, where
        # dfn/dd = -dfn n - base 1.5 alpha (I - n n^T) vrel / dist  (the rate term turns with n)
        Pn = np.eye(3)[None] - nn
        dfn_dd = (-dfn[:, None] * n
                  - ((base * 1.5 * self.alpha * on) / dist)[:, None] * np.einsum("kij,kj->ki", Pn, vrel))
        G = n[:, :, None] * dfn_dd[:, None, :] + (fn / dist)[:, None, None] * Pn
        Gv = -(self.k * delta**self.e * 1.5 * self.alpha * on)[:, None, None] * nn
        return self._scatter(G, act, ndof), (self._scatter(Gv, act, ndof) if self.alpha else None)

    def _scatter(self, G, act, ndof):
        N = self.N[act]                                        # (k, a)
        Pd = self.P_dofs[act]                                  # (k, a, d)
        cd = self.c_dofs
        k, na, d = Pd.shape
        rows, cols, vals = [], [], []
        # point-point: N_a N_b G
        rows.append(np.broadcast_to(Pd[:, :, None, :, None], (k, na, na, d, d)).ravel())
        cols.append(np.broadcast_to(Pd[:, None, :, None, :], (k, na, na, d, d)).ravel())
        vals.append((N[:, :, None, None, None] * N[:, None, :, None, None] * G[:, None, None]).ravel())
        # point-centre and centre-point: -N_a G
        rows.append(np.broadcast_to(Pd[:, :, :, None], (k, na, d, d)).ravel())
        cols.append(np.broadcast_to(cd[None, None, None, :], (k, na, d, d)).ravel())
        vals.append((-N[:, :, None, None] * G[:, None]).ravel())
        rows.append(np.broadcast_to(cd[None, None, :, None], (k, na, d, d)).ravel())
        cols.append(np.broadcast_to(Pd[:, :, None, :], (k, na, d, d)).ravel())
        vals.append((-N[:, :, None, None] * G[:, None]).ravel())
        rows.append(np.broadcast_to(cd[None, :, None], (k, d, d)).ravel())
        cols.append(np.broadcast_to(cd[None, None, :], (k, d, d)).ravel())
        vals.append(G.ravel())
        return sp.csr_array((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                            shape=(ndof, ndof))
