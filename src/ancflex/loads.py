"""Applied loads.

A load returns its generalized force ``Q(t, q)`` (shape (ndof,)) and, when it depends on q
(follower loads), its derivative ``dQ/dq``.  ``amplitude(t)`` scales a load in time; in a
static analysis ``t`` runs over the load steps from 0 to 1.
"""
from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from .errors import InputError


class LoadWarning(UserWarning):
    """A load that does not do the work its input suggests (e.g. part of a moment lost)."""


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


# ------------------------------------------------------------------ moments through gradients
def effective_moments(model) -> dict[int, tuple[np.ndarray, list]]:
    """Per node loaded by :class:`GradientMoment` s (3D): ``(M_eff, [(kind, ĝ, M_i), ...])``.

    A rigid rotation ``dtheta`` of the node's gradients does the work
    ``sum_i Q_i · (dtheta × g_i) = dtheta · M_eff`` with
    ``M_eff = sum_i (I - ĝ_i ĝ_i^T) M_i`` (reference gradients): the component of each ``M_i``
    along its own gradient does no work (turning ``g`` about itself does not change it).
    """
    d = model.dim
    if d != 3:
        return {}
    owner = {}
    for n, kinds in enumerate(model.node_kinds):
        for k in kinds:
            owner[model.scalar_index(n, k)] = (n, k)
    qref = model.reference_coordinates()
    out: dict[int, tuple[np.ndarray, list]] = {}
    for ld in model.loads:
        if not isinstance(ld, GradientMoment) or ld.dofs.size != 3:
            continue
        n, kind = owner.get(int(ld.dofs[0]) // d, (None, None))
        if n is None:
            continue
        g = qref[ld.dofs]
        gn = np.linalg.norm(g)
        gh = g / gn if gn > 0 else g
        meff, parts = out.get(n, (np.zeros(3), []))
        out[n] = (meff + ld.moment - (ld.moment @ gh) * gh, parts + [(kind, gh, ld.moment)])
    return out


def check_gradient_moments(model, rtol: float = 1e-6) -> None:
    """Reject a nodal moment that does no work at all, warn when part of it is lost.

    Called by :meth:`ancflex.model.Model.finalize`.  The moments at a node do the work of
    ``M_eff`` (:func:`effective_moments`).  The component of a moment along the gradient it is
    applied through is lost unless the other gradients of the node carry that direction:
    when ``M_eff`` has no component along such a lost direction, a :class:`LoadWarning` says
    so, and when ``M_eff = 0`` altogether (a torque about a beam's axis through ``r_x`` alone)
    it is an :class:`InputError`.  The section-moment splits (``M/2`` on each of
    ``r_x, r_y, r_z``, or :meth:`~ancflex.model.Model.add_section_moment`) have
    ``M_eff = M``.
    """
    for n, (meff, parts) in effective_moments(model).items():
        lost = [(k, gh, M) for k, gh, M in parts
                if abs(M @ gh) > rtol * np.linalg.norm(M)
                and abs(meff @ gh) <= rtol * abs(M @ gh)]
        if not lost:
            continue
        via = ", ".join(k for k, _, _ in parts)
        gone = ", ".join(f"{(M @ gh) * gh} through {k}" for k, gh, M in lost)
        hint = ("a rotation about a gradient does not change it, so a moment component along "
                "the gradient it is applied through does no work (a torque about a beam's axis "
                "through r_x alone twists nothing); apply the moment through the section "
                "gradients too (24-DOF beam: Model.add_section_moment, or M/2 on each of r_x, "
                "r_y, r_z; docs/beam3d.md)")
        total = sum(M for _, _, M in parts)
        if np.linalg.norm(meff) <= rtol * np.linalg.norm(total):
            raise InputError(f"the moment {total.tolist()} at node {n} (through {via}) does no "
                             f"work: {hint}")
        warnings.warn(f"part of the moment at node {n} (through {via}) does no work: {gone}; "
                      f"the node is loaded by {np.round(meff, 12).tolist()} only: {hint}",
                      LoadWarning, stacklevel=3)


def section_moment_split(family, element: int, node: int, moment) -> dict[str, np.ndarray]:
    """Moments on ``r_x, r_y, r_z`` of a 24-DOF beam node that carry ``moment`` without
    distorting the section (docs/beam3d.md, "Moments on a beam node").

    Each component of ``moment`` in the node's reference frame ``(t, n1, n2)`` is shared by
    the two gradients that turn about it, in proportion to their share of that stiffness:
    torque ``M_t`` on ``r_y : r_z`` as ``b' : c'``, ``M_1`` (about ``n1``) on ``r_x : r_z`` as
    ``a' : c'``, ``M_2`` on ``r_x : r_y`` as ``a' : b'``, with the weights ``a, b, c`` of the
    constant part plus half of an excess term on each of its two gradients.  For a rigid
    section the split does the work ``M · dtheta`` (as the equal split does); unlike the equal
    split it loads no gradient that the element does not stiffen (``b = 0`` for a narrow
    rectangle: the equal split would twist ``r_y`` against the section shear alone, an error
    growing as ``1 / L_e`` under refinement).
    """
    X0 = family.X0[element, 4 * node:4 * node + 4]
    t = X0[1] / np.linalg.norm(X0[1])
    n1 = X0[2] - (X0[2] @ t) * t
    n1 /= np.linalg.norm(n1)
    n2 = np.cross(t, n1)
    M = np.asarray(moment, dtype=float)
    mt, m1, m2 = M @ t, M @ n1, M @ n2
    e1, e2, e3 = family.excess
    a, b, c = family.a, family.b, family.c

    def share(p, q):
        s = p + q
        return (0.5, 0.5) if s <= 0.0 else (p / s, q / s)
    ty, tz = share(b + 0.5 * e3, c + 0.5 * e3)
    ax1, z1 = share(a + 0.5 * e1, c + 0.5 * e1)
    ax2, y2 = share(a + 0.5 * e2, b + 0.5 * e2)
    return {"r_x": ax1 * m1 * n1 + ax2 * m2 * n2,
            "r_y": ty * mt * t + y2 * m2 * n2,
            "r_z": tz * mt * t + z1 * m1 * n1}
