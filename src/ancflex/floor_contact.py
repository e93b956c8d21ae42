"""Contact of the nodes of flexible bodies with a flat floor, with friction.

Penalty contact of Hunt-Crossley type with the plane ``r[axis] = height`` (the floor below,
bodies above it): for a penetration ``p = height - r[axis] > 0``

.. math::

    N = k\\, p\\, \\max(0, 1 - b\\, \\dot r_{axis}),

continuous at first touch (``N = 0`` at ``p = 0``); the damping ``b`` [s/m] only resists the
approach and the floor never pulls.  Friction is regularised Coulomb on each tangential
component ``j``: ``F_j = -mu N tanh(v_j / v_eps)`` (``v_eps`` the velocity below which it
acts like a stiff viscous damper; the velocity Jacobian is exact).  Acts at nodes only:
between nodes a line body may dip into the floor by a fraction of its sag.

The object is an ``extra_forces`` entry of a :class:`~ancflex.model.Model` (``force`` and
``jacobians``); it does no work in equilibrium and is not conservative (no ``potential``):
energy balances count its work with the other non-conservative forces.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from .errors import InputError


class FloorContact:
    """Penalty floor contact with Coulomb friction at the nodes ``nodes`` of a model.

    Parameters
    ----------
    model : Model
    nodes : array of int
        Nodes that can touch the floor (their position coordinates ``r``).
    floor : float
        Height of the floor along ``axis`` [m].
    k : float
        Penalty stiffness per node [N/m] (> 0).
    b : float
        Hunt-Crossley damping [s/m] (>= 0).
    mu : float
        Coulomb friction coefficient (>= 0).
    v_eps : float
        Regularisation velocity of the ``tanh`` friction law [m/s] (> 0).
    axis : int, optional
        The floor normal (default: the last component, y in 2D, z in 3D).
    """

    def __init__(self, model, nodes, *, floor: float, k: float, b: float, mu: float,
                 v_eps: float, axis: int | None = None):
        for name, val, ok in (("k", k, k > 0), ("b", b, b >= 0), ("mu", mu, mu >= 0),
                              ("v_eps", v_eps, v_eps > 0), ("floor", floor, math.isfinite(floor))):
            if not ok:
                raise InputError(f"floor contact '{name}' is out of range: {val!r}")
        axis = model.dim - 1 if axis is None else int(axis)
        if not 0 <= axis < model.dim:
            raise InputError(f"floor contact axis must be in 0..{model.dim - 1}, got {axis}")
        nodes = np.asarray(nodes, dtype=int).ravel()
        if nodes.size == 0:
            raise InputError("floor contact needs at least one node")
        self.axis = axis
        self.iy = model.dofs(nodes, ("r",), [axis])
        self.itan = [model.dofs(nodes, ("r",), [j]) for j in range(model.dim) if j != axis]
        self.ix = self.itan[0]
        self.floor, self.k, self.b, self.mu, self.v_eps = float(floor), float(k), float(b), float(mu), float(v_eps)
        self.ndof = model.ndof

    def _parts(self, q, v):
        p = np.maximum(self.floor - q[self.iy], 0.0)
        vy = v[self.iy]
        fac = np.maximum(1.0 - self.b * vy, 0.0)
        N = self.k * p * fac
        th = [np.tanh(v[ix] / self.v_eps) for ix in self.itan]
        return p, fac, N, th

    def normal_forces(self, q, v) -> np.ndarray:
        """Normal force ``N`` at each node [N]."""
        return self._parts(q, v)[2]

    def force(self, t, q, v):
        p, fac, N, th = self._parts(q, v)
        f = np.zeros(self.ndof)
        f[self.iy] = N
        for ix, tj in zip(self.itan, th):
            f[ix] = -self.mu * N * tj
        return f

    def jacobians(self, t, q, v):
        """``(df/dq, df/dv)`` as sparse ``(ndof, ndof)`` arrays."""
        p, fac, N, th = self._parts(q, v)
        on = p > 0
        dN_dy = np.where(on, -self.k * fac, 0.0)                       # dN / dq_y
        dN_dvy = np.where(on & (fac > 0), -self.k * p * self.b, 0.0)   # dN / dv_y
        iy = self.iy
        rq, cq, vq = [iy], [iy], [dN_dy]
        rv, cv, vv = [iy], [iy], [dN_dvy]
        for ix, tj in zip(self.itan, th):
            dth = (1.0 - tj**2) / self.v_eps
            rq.append(ix), cq.append(iy), vq.append(-self.mu * tj * dN_dy)
            rv += [ix, ix]
            cv += [iy, ix]
            vv += [-self.mu * tj * dN_dvy, -self.mu * N * dth]
        Jq = sp.csr_array((np.concatenate(vq), (np.concatenate(rq), np.concatenate(cq))),
                          shape=(self.ndof, self.ndof))
        Jv = sp.csr_array((np.concatenate(vv), (np.concatenate(rv), np.concatenate(cv))),
                          shape=(self.ndof, self.ndof))
        return Jq, Jv
