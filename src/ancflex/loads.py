"""Applied loads.

A load returns its generalized force ``Q(t, q)`` (shape (ndof,)) and, when it depends on q
(follower loads), its derivative ``dQ/dq``.  ``amplitude(t)`` scales a load in time; in a
static analysis ``t`` runs over the load steps from 0 to 1.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from .errors import InputError


def _amplitude(amplitude: Callable[[float], float] | float | None) -> Callable[[float], float]:
    if amplitude is None:
        return lambda t: 1.0
    if callable(amplitude):
        return amplitude
    value = float(amplitude)
    return lambda t: value


class Load:
    """Base class: a constant-direction (dead) load ``amplitude(t) * F``."""

    conservative = True

    def __init__(self, F: np.ndarray, amplitude=None, name: str = ""):
        self.F = np.asarray(F, dtype=float)
        self.amplitude = _amplitude(amplitude)
        self.name = name

    def force(self, t: float, q: np.ndarray) -> np.ndarray:
        return self.amplitude(t) * self.F

    def tangent(self, t: float, q: np.ndarray):
        """``dQ/dq`` or ``None`` when the load does not depend on q."""
        return

    def potential(self, q: np.ndarray, q0: np.ndarray) -> float:
        """Potential ``-F·(q - q0)`` of a constant load (amplitude 1)."""
        return -float(self.F @ (q - q0))


class GradientMoment(Load):
    """A moment applied through gradient coordinates.

    A rotation ``dtheta`` turns a gradient ``g`` by ``dg = dtheta × g``; the moment ``Mv`` then does
    the work of the generalized force ``Q_g = (Mv × g) / (g·g)`` on the gradient coordinate, which
    is the exact conjugate of the rotation angle about ``Mv``'s axis for motion in the plane normal
    to it (in 2D ``Q_g = M (-g_y, g_x) / |g|^2``: the potential is ``-M theta``).  This is how an
    end moment rolls a cantilever into a circle.

    Parameters
    ----------
    dofs : array of int, shape (dim,)
        Global coordinates of the gradient vector ``g``.
    moment : float (2D) or array (3,) (3D)
    """

    conservative = False

    def __init__(self, dofs, moment, amplitude=None, name: str = ""):
        self.dofs = np.asarray(dofs, dtype=int)
        self.moment = np.asarray(moment, dtype=float)
        self.dim = self.dofs.size
        if self.dim == 2 and self.moment.size != 1:
            raise InputError("a planar moment is a scalar (about the out-of-plane axis)")
        if self.dim == 3 and self.moment.shape != (3,):
            raise InputError("a spatial moment needs 3 components")
        self.amplitude = _amplitude(amplitude)
        self.name = name

    def _local(self, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        gg = g @ g
        if self.dim == 2:
            m = float(self.moment)
            J = np.array([[0.0, -1.0], [1.0, 0.0]]) * m   # Q = J g / gg
        else:
            mv = self.moment
            J = np.array([[0.0, -mv[2], mv[1]], [mv[2], 0.0, -mv[0]], [-mv[1], mv[0], 0.0]])
        Q = J @ g / gg
        dQ = J / gg - 2.0 * np.outer(J @ g, g) / gg**2
        return Q, dQ

    def force(self, t: float, q: np.ndarray) -> np.ndarray:
        out = np.zeros(q.size)
        out[self.dofs] = self.amplitude(t) * self._local(q[self.dofs])[0]
        return out

    def tangent(self, t: float, q: np.ndarray):
        dQ = self.amplitude(t) * self._local(q[self.dofs])[1]
        r, c = np.meshgrid(self.dofs, self.dofs, indexing="ij")
        return sp.csr_array((dQ.ravel(), (r.ravel(), c.ravel())), shape=(q.size, q.size))

    def potential(self, q: np.ndarray, q0: np.ndarray) -> float:
        return 0.0


class PressureLoad(Load):
    """Follower pressure ``p`` [Pa] on every plate element of a group (along ``r_x × r_y``).

    Built by :meth:`ancflex.model.Model.add_pressure`; depends on q, so it has a tangent.
    """

    conservative = False

    def __init__(self, model, group_ids, p: float, amplitude=None, name: str = "pressure"):
        self.model = model
        self.group_ids = list(group_ids)
        self.p = float(p)
        self.amplitude = _amplitude(amplitude)
        self.name = name

    def _eval(self, t, q, tangent):
        m = self.model
        d, ns = m.dim, m.nscalar
        F = np.zeros((ns, d))
        rows, cols, vals = [], [], []
        for gi in self.group_ids:
            g = m.groups[gi]
            Q, K = g.family.pressure_force_and_tangent(q.reshape(ns, d)[g.scalar_conn],
                                                       self.amplitude(t) * self.p)
            for i in range(d):
                F[:, i] += np.bincount(g.scalar_conn.ravel(), Q[..., i].ravel(), minlength=ns)
            if tangent:
                gd = (g.scalar_conn[:, :, None] * d + np.arange(d)).reshape(g.scalar_conn.shape[0], -1)
                nd = gd.shape[1]
                rows.append(np.repeat(gd, nd, axis=1).ravel())
                cols.append(np.tile(gd, (1, nd)).ravel())
                vals.append(K.reshape(K.shape[0], -1).ravel())
        if not tangent:
            return F.ravel()
        n = ns * d
        T = sp.csr_array((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
        return F.ravel(), T

    def force(self, t, q):
        return self._eval(t, q, False)

    def tangent(self, t, q):
        return self._eval(t, q, True)[1]

    def potential(self, q, q0):
        return 0.0
