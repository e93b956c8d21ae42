"""Contact of a rigid sphere with flexible bodies (the seed's body hitting a net).

Two laws.  :class:`SphereCableContact` (cables, 3D): the closest point of every element's
centre line, friction, stiffness scaled to the body's energy and step control so that no
body tunnels through a cable (``docs/net.md``).  :class:`SphereContact` (any element,
plates): the sample-point law below.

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


# =========================================================================== cable contact
def _hermite_xi(xi: np.ndarray, L: np.ndarray):
    """Cubic Hermite functions of the cable and their first two ``xi``-derivatives.

    ``xi`` in [0, 1], shape (k,); ``L`` shape (k,).  Returns ``N, N1, N2`` of shape (k, 4):
    ``r(xi) = sum_a N_a X_a`` with ``X = [r^0, r_x^0, r^1, r_x^1]`` (the slope functions carry
    the factor ``L``), ``N1 = dN/dxi``, ``N2 = d^2N/dxi^2``.
    """
    x2 = xi * xi
    x3 = x2 * xi
    N = np.empty(xi.shape + (4,))
    N1 = np.empty(xi.shape + (4,))
    N2 = np.empty(xi.shape + (4,))
    N[..., 0] = 1 - 3 * x2 + 2 * x3
    N[..., 1] = L * (xi - 2 * x2 + x3)
    N[..., 2] = 3 * x2 - 2 * x3
    N[..., 3] = L * (x3 - x2)
    N1[..., 0] = 6 * (x2 - xi)
    N1[..., 1] = L * (1 - 4 * xi + 3 * x2)
    N1[..., 2] = -N1[..., 0]
    N1[..., 3] = L * (3 * x2 - 2 * xi)
    N2[..., 0] = 12 * xi - 6
    N2[..., 1] = L * (6 * xi - 4)
    N2[..., 2] = -N2[..., 0]
    N2[..., 3] = L * (6 * xi - 2)
    return N, N1, N2


#: Newton iterations of the closest-point search on the Hermite curve parameter.
CLOSEST_POINT_ITERATIONS = 8
#: Starts of the closest-point search (Newton from each; the nearest result is kept).
CLOSEST_POINT_STARTS = 5


class SphereCableContact:
    """Contact of a sphere with ANCF cables along the whole element (closest point).

    The gap of the sphere (centre ``c``, radius ``R``) to a cable element is measured at the
    point of the element's cubic Hermite centre line closest to ``c``,

    .. math::

        \\xi^* = \\arg\\min_{\\xi\\in[0,1]} |r(\\xi) - c|, \\qquad
        g(\\xi) = r_{,\\xi}\\cdot(r - c) = 0 \\ \\text{(Newton, clamped to the ends)},

    ``d = r(xi*) - c``, ``n = d/|d|``, penetration ``delta = R + a - |d|`` (``a`` the cable's
    radius, default 0: the centre line).  Normal force on the cable point (opposite on the
    sphere), Hunt-Crossley type:

    .. math::

        f_n = k\\,\\delta^{e}\\,(1 + \\tfrac32\\alpha\\dot\\delta)_+, \\qquad
        \\dot\\delta = -n\\cdot v_{rel},\\quad v_{rel} = \\dot r(\\xi^*) - \\dot c,

    and, with ``friction = mu > 0``, regularised Coulomb friction opposing the tangential
    relative velocity ``v_t = (I - n n^T) v_rel``:
    ``f_t = -mu f_n v_t / sqrt(|v_t|^2 + v_reg^2)`` (the sphere's spin is not coupled: the
    friction acts on its centre, as for a body that slides without rolling).

    Every element within reach contributes (the potential is the sum over the elements,
    continuous in ``q``): a sphere at a node touches each element that ends there, so the
    contact is stiffer at nodes (twice on a cable, four times at a crossing, at the same
    penetration) than between them; counting a node once would make the potential jump when
    the closest point leaves the node.  ``stiffness='auto'`` is therefore an upper bound on
    the penetration.

    Broad phase: the curve lies in the convex hull of its Bezier control points ``r^0,
    r^0 + L r_x^0/3, r^1 - L r_x^1/3, r^1``; elements whose box is farther than ``R`` from
    ``c`` are skipped (vectorised over all elements, so a 32 x 32 net stays cheap).

    Step control (continuous detection): :meth:`check_step` samples the step's straight
    motion of sphere and cables at sub-steps no longer than ``R/4`` of relative motion and
    rejects a step in which the penetration exceeds ``max_penetration * R`` anywhere, or
    (from the first touch on) whose energy error exceeds ``energy_tolerance`` of the body's
    energy; the integrator then halves the step (see ``Integrator.step``).  A body cannot tunnel through
    a cable between two accepted states, and a contact law too soft to stop the body makes
    the run fail with a message instead of letting it through.

    ``stiffness`` may be ``'auto'``: ``k = (e + 1) E_ref / (s R)^(e+1)``, the stiffness that
    stops the body's kinetic energy ``E_ref`` (default: from the model's initial velocity of
    the sphere node) within a penetration of ``s = stop_fraction`` of the radius against a
    rigid cable.  A compliant net stops it with less.

    Parameters
    ----------
    model : Model
    sphere_node : int
    radius : float
    bodies : list of str
        Bodies made of 3D cable elements.
    stiffness : float or 'auto'
    exponent : float
        ``e`` >= 1 (1.5: Hertz).
    damping : float
        Hunt-Crossley ``alpha`` [s/m].
    friction : float
        Coulomb coefficient ``mu`` >= 0.
    friction_velocity : float
        Regularisation velocity ``v_reg`` [m/s] > 0.
    stop_fraction : float
        ``s`` in (0, 1] for ``stiffness='auto'``.
    energy : float, optional
        ``E_ref`` [J] for ``stiffness='auto'``.
    max_penetration : float
        Steps with a penetration above this fraction of ``R`` are rejected (``None``: no
        step control).
    energy_tolerance : float
        From the first touch on, steps whose energy error exceeds this fraction of ``E_ref``
        are rejected (``None``: no energy control); see :meth:`check_step`.
    cable_radius : float
        ``a`` >= 0, added to ``R``.
    """

    def __init__(self, model, sphere_node: int, radius: float, bodies, *, stiffness="auto",
                 exponent: float = 1.5, damping: float = 0.0, friction: float = 0.0,
                 friction_velocity: float = 0.1, stop_fraction: float = 0.25,
                 energy: float | None = None, max_penetration: float | None = 0.75,
                 energy_tolerance: float | None = 1e-5, cable_radius: float = 0.0):
        from .elements.cable import Cable
        if not radius > 0:
            raise InputError(f"contact radius must be positive, got {radius}")
        if not exponent >= 1:
            raise InputError(f"contact exponent must be >= 1, got {exponent}")
        if damping < 0:
            raise InputError(f"contact damping must be >= 0, got {damping}")
        if friction < 0:
            raise InputError(f"contact friction must be >= 0, got {friction}")
        if not friction_velocity > 0:
            raise InputError(f"contact friction_velocity must be positive, got {friction_velocity}")
        if not 0 < stop_fraction <= 1:
            raise InputError(f"contact stop_fraction must be in (0, 1], got {stop_fraction}")
        if max_penetration is not None and not 0 < max_penetration <= 1:
            raise InputError(f"contact max_penetration must be in (0, 1] or None, got {max_penetration}")
        if cable_radius < 0:
            raise InputError(f"contact cable_radius must be >= 0, got {cable_radius}")
        if isinstance(stiffness, str):
            if stiffness != "auto":
                raise InputError(f"contact stiffness must be a number or 'auto', got {stiffness!r}")
            self._k = None
        else:
            if not stiffness > 0:
                raise InputError(f"contact stiffness must be positive, got {stiffness}")
            self._k = float(stiffness)
        if energy is not None and not energy > 0:
            raise InputError(f"contact energy must be positive, got {energy}")
        self.model = model
        self.R = float(radius) + float(cable_radius)
        self.e, self.alpha = float(exponent), float(damping)
        self.mu, self.v_reg = float(friction), float(friction_velocity)
        self.stop_fraction, self.energy_ref = float(stop_fraction), energy
        self.max_penetration = None if max_penetration is None else float(max_penetration)
        if energy_tolerance is not None and not energy_tolerance > 0:
            raise InputError(f"contact energy_tolerance must be positive or None, got {energy_tolerance}")
        self.energy_tolerance = None if energy_tolerance is None else float(energy_tolerance)
        model.finalize()
        if model.dim != 3:
            raise InputError("cable contact needs a 3D model")
        self.c_dofs = model.dofs([sphere_node], ("r",))
        dofs, Ls = [], []
        for name in bodies:
            if name not in model.bodies:
                raise InputError(f"contact: no body named '{name}'")
            for gi in model.bodies[name].groups:
                g = model.groups[gi]
                if not isinstance(g.family, Cable):
                    raise InputError(f"contact: body '{name}' has {type(g.family).__name__} "
                                     "elements; closest-point contact is for cables (use "
                                     "method = 'samples' for plates)")
                dofs.append(g.scalar_conn[:, :, None] * 3 + np.arange(3))   # (nel, 4, 3)
                Ls.append(np.asarray(g.family.L, dtype=float))
        if not dofs:
            raise InputError("contact needs at least one cable body")
        self.E_dofs = np.concatenate(dofs)            # (nel, 4, 3): [r0, r0_x, r1, r1_x]
        self.L = np.concatenate(Ls)
        self.nel = self.L.size
        self._cache: list = []    # the last two (q, contacts): the step's start and end
        self._energy_memo = None  # (q, v, E, dissipation rate) of the last checked step end
        self._touched = False     # the body has touched: the energy control is on from then
        self.n_contacts = 0

    # ------------------------------------------------------------------ parameters
    @property
    def k(self) -> float:
        """Penalty stiffness ``k`` [N/m^e] (resolved on first use for ``'auto'``)."""
        if self._k is None:
            E = self.reference_energy()
            if not E > 0:
                raise InputError("contact stiffness = 'auto' needs the body's kinetic energy: "
                                 "give the sphere an initial velocity, or 'energy' [J], or a "
                                 "stiffness")
            self._k = (self.e + 1.0) * E / (self.stop_fraction * self.R) ** (self.e + 1.0)
        return self._k

    def reference_energy(self) -> float:
        """``E_ref``: ``energy`` if given, else the sphere's initial kinetic energy."""
        if self.energy_ref is None:
            _, v0 = self.model.initial_state()
            vc = v0[self.c_dofs]
            Mc = self.model.mass()[self.c_dofs][:, self.c_dofs]
            Mc = Mc.toarray() if sp.issparse(Mc) else np.asarray(Mc)
            self.energy_ref = 0.5 * float(vc @ Mc @ vc)
        return self.energy_ref

    # ------------------------------------------------------------------ geometry
    def _candidates(self, X: np.ndarray, c: np.ndarray, reach: float) -> np.ndarray:
        """Elements whose Bezier box is within ``reach`` of ``c`` (``X`` of all elements)."""
        L3 = (self.L / 3.0)[:, None]
        P = np.stack([X[:, 0], X[:, 0] + L3 * X[:, 1], X[:, 2] - L3 * X[:, 3], X[:, 2]], axis=1)
        lo, hi = P.min(axis=1), P.max(axis=1)
        gap = np.maximum(np.maximum(lo - c, c - hi), 0.0)
        return np.flatnonzero(np.einsum("ki,ki->k", gap, gap) < reach * reach)

    def _closest(self, X: np.ndarray, L: np.ndarray, c: np.ndarray) -> np.ndarray:
        """``xi*`` in [0, 1] for elements ``X`` (k, 4, 3), centres ``c`` (k, 3).

        The squared distance is a polynomial of degree 6 in ``xi``: up to three local minima.
        Newton runs from every one of :data:`CLOSEST_POINT_STARTS` evenly spaced starts and the
        nearest result is kept, so the distance (and the contact potential) is the global
        minimum, continuous in ``q``, even on an element wrapped around the body.
        """
        k = X.shape[0]
        S = CLOSEST_POINT_STARTS
        # the curve as a cubic in xi: r = A0 + A1 xi + A2 xi^2 + A3 xi^3 (power basis)
        Lb = L[:, None]
        A0, A1 = X[:, 0] - c, Lb * X[:, 1]
        A2 = -3 * X[:, 0] - 2 * Lb * X[:, 1] + 3 * X[:, 2] - Lb * X[:, 3]
        A3 = 2 * X[:, 0] + Lb * X[:, 1] - 2 * X[:, 2] + Lb * X[:, 3]
        A0, A1, A2, A3 = (np.repeat(A, S, axis=0) for A in (A0, A1, A2, A3))
        xi = np.tile(np.linspace(0.0, 1.0, S), k)
        for _ in range(CLOSEST_POINT_ITERATIONS):
            x = xi[:, None]
            d = A0 + x * (A1 + x * (A2 + x * A3))
            p1 = A1 + x * (2 * A2 + 3 * x * A3)
            p2 = 2 * A2 + 6 * x * A3
            g = (p1 * d).sum(1)
            gp = (p2 * d).sum(1) + (p1 * p1).sum(1)
            # a Newton step where the distance is convex, a gradient step otherwise
            conv = gp > 0
            step = np.where(conv, g / np.where(conv, gp, 1.0), np.sign(g) * 0.25 / S)
            xi = np.clip(xi - step, 0.0, 1.0)
            if np.all(np.abs(step) < 1e-13):
                break
        x = xi[:, None]
        d = A0 + x * (A1 + x * (A2 + x * A3))
        best = np.argmin((d * d).sum(1).reshape(k, S), axis=1)
        return xi.reshape(k, S)[np.arange(k), best]

    def _contacts(self, q: np.ndarray):
        """Active contacts at ``q``: elements, ``xi*``, interior flags, gap vectors (the last
        result is kept: force, tangent and energy are asked at the same ``q``)."""
        for key, val in self._cache:
            if key.shape == q.shape and np.array_equal(key, q):
                return val
        out = self._contacts_at(q)
        self._cache = [(q.copy(), out)] + self._cache[:1]
        return out

    def _contacts_at(self, q: np.ndarray):
        X = q[self.E_dofs]
        c = q[self.c_dofs]
        cand = self._candidates(X, c, self.R)
        if cand.size == 0:
            return cand, np.zeros(0), np.zeros(0, bool), np.zeros((0, 3))
        Xc, Lc = X[cand], self.L[cand]
        xi = self._closest(Xc, Lc, np.broadcast_to(c, (cand.size, 3)))
        N, _, _ = _hermite_xi(xi, Lc)
        d = np.einsum("ka,kai->ki", N, Xc) - c
        dist = np.linalg.norm(d, axis=1)
        act = dist < self.R
        interior = (xi > 0.0) & (xi < 1.0)
        sel = np.flatnonzero(act)
        return cand[sel], xi[sel], interior[sel], d[sel]

    # ------------------------------------------------------------------ force law
    def _law(self, d: np.ndarray, vrel: np.ndarray, jac: bool = False):
        """Force ``F`` (k, 3) on the cable point and, with ``jac``, ``dF/dd``, ``dF/dvrel``."""
        k, e, a = self.k, self.e, self.alpha
        rho = np.linalg.norm(d, axis=1)
        n = d / np.maximum(rho, 1e-300)[:, None]
        delta = self.R - rho
        ddot = -np.einsum("ki,ki->k", n, vrel)
        base = k * delta**e
        damp = 1.0 + 1.5 * a * ddot
        on = damp > 0
        fn = np.where(on, base * damp, 0.0)
        F = fn[:, None] * n
        if self.mu:
            vt = vrel + ddot[:, None] * n                        # (I - n n^T) vrel
            s = np.sqrt(np.einsum("ki,ki->k", vt, vt) + self.v_reg**2)
            F = F - (self.mu * fn / s)[:, None] * vt
        if not jac:
            return F, fn, base
        I3 = np.eye(3)[None]
        P = I3 - n[:, :, None] * n[:, None, :]
        Pr = P / rho[:, None, None]                              # dn/dd
        # dfn/dd, dfn/dvrel  (rows)
        dfn_dd = on[:, None] * (-(k * e * delta ** (e - 1) * damp)[:, None] * n
                                - (base * 1.5 * a)[:, None] * np.einsum("kj,kji->ki", vrel, Pr))
        dfn_dv = on[:, None] * (-(base * 1.5 * a)[:, None] * n)
        Gd = n[:, :, None] * dfn_dd[:, None, :] + fn[:, None, None] * Pr
        Gv = n[:, :, None] * dfn_dv[:, None, :]
        if self.mu:
            nv = np.einsum("ki,ki->k", n, vrel)
            dvt_dd = -(nv[:, None, None] * Pr + n[:, :, None] * np.einsum("kj,kji->ki", vrel, Pr)[:, None, :])
            dvt_dv = P
            u = vt / s[:, None]
            Ts = (I3 - u[:, :, None] * u[:, None, :]) / s[:, None, None]
            mf = self.mu * fn
            Gd = Gd - self.mu * u[:, :, None] * dfn_dd[:, None, :] - mf[:, None, None] * Ts @ dvt_dd
            Gv = Gv - self.mu * u[:, :, None] * dfn_dv[:, None, :] - mf[:, None, None] * Ts @ dvt_dv
        return F, fn, base, Gd, Gv

    def _state(self, q, v):
        el, xi, interior, d = self._contacts(q)
        self.n_contacts = el.size
        N, N1, N2 = _hermite_xi(xi, self.L[el])
        vrel = np.einsum("ka,kai->ki", N, v[self.E_dofs[el]]) - v[self.c_dofs]
        return el, xi, interior, d, vrel, N, N1, N2

    def force(self, t, q, v):
        out = np.zeros(q.size)
        el, xi, interior, d, vrel, N, *_ = self._state(q, v)
        if el.size == 0:
            return out
        F, *_ = self._law(d, vrel)
        np.add.at(out, self.E_dofs[el], N[:, :, None] * F[:, None, :])
        out[self.c_dofs] -= F.sum(axis=0)
        return out

    def potential(self, q: np.ndarray) -> float:
        """Stored penalty energy ``sum k delta^(e+1) / (e+1)``."""
        el, _, _, d = self._contacts(q)
        delta = self.R - np.linalg.norm(d, axis=1)
        return float(np.sum(self.k * delta ** (self.e + 1) / (self.e + 1)))

    def jacobians(self, t, q, v):
        el, xi, interior, d, vrel, N, N1, N2 = self._state(q, v)
        if el.size == 0:
            return None, None
        F, fn, base, Gd, Gv = self._law(d, vrel, jac=True)
        kk = el.size
        X = q[self.E_dofs[el]]
        W = v[self.E_dofs[el]]
        # B (k, 3, 15): d = B u with u = [X_0..X_3, c]; B1 = dB/dxi
        I3 = np.eye(3)
        B = np.zeros((kk, 3, 15))
        B1 = np.zeros((kk, 3, 15))
        for a in range(4):
            B[:, :, 3 * a:3 * a + 3] = N[:, a, None, None] * I3
            B1[:, :, 3 * a:3 * a + 3] = N1[:, a, None, None] * I3
        B[:, :, 12:] = -I3
        p1 = np.einsum("ka,kai->ki", N1, X)
        p2 = np.einsum("ka,kai->ki", N2, X)
        w1 = np.einsum("ka,kai->ki", N1, W)                      # d vrel / d xi
        # d xi*/du from g = p1 . d = 0 (zero at a clamped end)
        g_u = np.einsum("ki,kij->kj", d, B1) + np.einsum("ki,kij->kj", p1, B)
        g_xi = np.einsum("ki,ki->k", p2, d) + np.einsum("ki,ki->k", p1, p1)
        xi_u = np.where(interior, -1.0 / np.where(interior, g_xi, 1.0), 0.0)[:, None] * g_u
        dF_du = (np.einsum("kij,kjl->kil", Gd, B)
                 + np.einsum("kij,kj->ki", Gd, p1)[:, :, None] * xi_u[:, None, :]
                 + np.einsum("kij,kj->ki", Gv, w1)[:, :, None] * xi_u[:, None, :])
        Jq = (np.einsum("kia,kil->kal", B, dF_du)
              + np.einsum("kia,ki->ka", B1, F)[:, :, None] * xi_u[:, None, :])
        Jv = np.einsum("kia,kij,kjl->kal", B, Gv, B) if (self.alpha or self.mu) else None
        idx = np.concatenate([self.E_dofs[el].reshape(kk, 12),
                              np.broadcast_to(self.c_dofs, (kk, 3))], axis=1)
        return self._scatter(Jq, idx, q.size), (None if Jv is None else self._scatter(Jv, idx, q.size))

    @staticmethod
    def _scatter(J, idx, ndof):
        rows = np.broadcast_to(idx[:, :, None], J.shape).ravel()
        cols = np.broadcast_to(idx[:, None, :], J.shape).ravel()
        return sp.csr_array((J.ravel(), (rows, cols)), shape=(ndof, ndof))

    # ------------------------------------------------------------------ reporting
    def report(self, q: np.ndarray, v: np.ndarray) -> dict:
        """Contact state at ``(q, v)``: count, total normal force, largest penetration,
        power of the contact forces ``P = sum F . v_rel`` and the dissipated part
        ``D = -(P + dPhi/dt) >= 0`` (damping and friction), the contact points."""
        el, xi, interior, d, vrel, *_ = self._state(q, v)
        if el.size == 0:
            return {"n": 0, "normal_force": 0.0, "penetration": 0.0, "power": 0.0,
                    "dissipation": 0.0, "elements": el, "xi": xi}
        F, fn, base = self._law(d, vrel)
        n = d / np.linalg.norm(d, axis=1)[:, None]
        P = float(np.einsum("ki,ki->", F, vrel))
        Pel = float(np.einsum("k,ki,ki->", base, n, vrel))      # = -dPhi/dt
        delta = self.R - np.linalg.norm(d, axis=1)
        return {"n": int(el.size), "normal_force": float(fn.sum()), "penetration": float(delta.max()),
                "power": P, "dissipation": Pel - P, "elements": el, "xi": xi}

    def point(self, q: np.ndarray, element: int, xi: float) -> np.ndarray:
        """Position of the material point ``xi`` of cable element ``element`` at ``q``."""
        N, _, _ = _hermite_xi(np.array([float(xi)]), self.L[[element]])
        return N[0] @ q[self.E_dofs[element]]

    def lowest_point(self, q: np.ndarray, n: int = 9) -> float:
        """Lowest ``z`` of the cables' centre lines (``n`` points per element)."""
        s = np.linspace(0.0, 1.0, n)
        N, _, _ = _hermite_xi(np.tile(s, self.nel), np.repeat(self.L, n))
        X = np.repeat(q[self.E_dofs], n, axis=0)
        return float(np.einsum("ma,ma->m", N, X[:, :, 2]).min())

    # ------------------------------------------------------------------ step control
    def check_step(self, t0: float, q0: np.ndarray, v0: np.ndarray, t1: float, q1: np.ndarray,
                   v1: np.ndarray) -> str | None:
        """``None`` if the step ``(q0, v0) -> (q1, v1)`` is acceptable, else the reason.

        Rejected: a penetration above ``max_penetration * R`` anywhere along the straight
        motion from ``q0`` to ``q1`` (sampled every ``R/4`` of relative motion: no body
        tunnels through a cable between two states), and, from the first touch on, an energy
        error ``|E_1 - E_0 + D|`` above ``energy_tolerance * E_ref`` (``E`` the model's
        mechanical energy with the contact potential, ``D`` the energy the contact and the
        Rayleigh damping dissipate in the step, trapezoidal rule): a contact shorter than the
        step cannot create or destroy energy unseen, nor can the net's violent ringing after
        the impact (the implicit method is not energy conserving for the nonlinear cables).
        """
        if self.max_penetration is None and self.energy_tolerance is None:
            return None
        X0, X1 = q0[self.E_dofs], q1[self.E_dofs]
        c0, c1 = q0[self.c_dofs], q1[self.c_dofs]
        # elements near the swept path: boxes of both states against the path's box
        sweep = float(np.linalg.norm(c1 - c0))
        mid = 0.5 * (c0 + c1)
        cand = np.union1d(self._candidates(X0, mid, self.R + 0.5 * sweep),
                          self._candidates(X1, mid, self.R + 0.5 * sweep))
        if cand.size == 0:
            return self._energy_check(q0, v0, t0, t1, q1, v1) if self._touched else None
        dX = X1[cand] - X0[cand]
        rel = sweep + float(np.abs(dX[:, [0, 2]]).max(initial=0.0)) * np.sqrt(3.0)
        ns = int(min(64, np.ceil(rel / (0.25 * self.R)))) + 1
        s = np.linspace(0.0, 1.0, ns)
        k = cand.size
        Xs = (X0[cand][None] + s[:, None, None, None] * dX[None]).reshape(ns * k, 4, 3)
        cs = np.repeat(c0[None] + s[:, None] * (c1 - c0)[None], k, axis=0)
        Ls = np.tile(self.L[cand], ns)
        xi = self._closest(Xs, Ls, cs)
        N, _, _ = _hermite_xi(xi, Ls)
        pen = self.R - np.linalg.norm(np.einsum("ka,kai->ki", N, Xs) - cs, axis=1)
        worst = float(pen.max())
        if worst <= 0.0:
            return self._energy_check(q0, v0, t0, t1, q1, v1) if self._touched else None
        self._touched = True
        if self.max_penetration is not None and worst > self.max_penetration * self.R:
            j = int(np.argmax(pen))
            return (f"contact penetration {worst:.3g} m > max_penetration x R = "
                    f"{self.max_penetration * self.R:.3g} m (element {int(cand[j % k])}, sub-step "
                    f"{j // k}/{ns - 1} of the step to t={t1:.9g}); a stiffer contact (stiffness, "
                    "stop_fraction) or a shorter step is needed")
        return self._energy_check(q0, v0, t0, t1, q1, v1)

    def _energy_check(self, q0, v0, t0, t1, q1, v1) -> str | None:
        if self.energy_tolerance is None or not self.reference_energy() > 0:
            return None
        err = self.step_energy_error(q0, v0, t1 - t0, q1, v1)
        tol = self.energy_tolerance * self.reference_energy()
        if abs(err) > tol:
            return (f"step energy error {err:.3g} J > energy_tolerance x E_ref = {tol:.3g} J "
                    f"(contact step control) in the step to t={t1:.9g}")
        return None

    def dissipation_rate(self, q: np.ndarray, v: np.ndarray) -> float:
        """Power dissipated by the contact (damping and friction) and the model's Rayleigh
        damping at ``(q, v)`` [W], >= 0."""
        rate = self.report(q, v)["dissipation"]
        D = self.model.damping_matrix()
        if D is not None:
            rate += float(v @ (D @ v))
        return rate

    def step_energy_error(self, q0, v0, h, q1, v1) -> float:
        """``E(q1, v1) - E(q0, v0) + D`` of one step (``D``: trapezoidal dissipation)."""
        memo = self._energy_memo
        if memo is not None and np.array_equal(memo[0], q0) and np.array_equal(memo[1], v0):
            E0, r0 = memo[2], memo[3]
        else:
            E0, r0 = self.model.energy(q0, v0), self.dissipation_rate(q0, v0)
        E1, r1 = self.model.energy(q1, v1), self.dissipation_rate(q1, v1)
        self._energy_memo = (q1.copy(), v1.copy(), E1, r1)
        return E1 - E0 + 0.5 * h * (r0 + r1)
