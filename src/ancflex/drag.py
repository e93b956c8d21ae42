"""Aerodynamic (quadratic) drag on cables, beams and plates.

Per unit length (lines) or area (plates), on the velocity component normal to the body:

.. math::

    f = -\\tfrac12 \\rho_{air} C_d\\, b\\, |v_n|\\, v_n,

with ``v_n = v - (t·v) t`` for lines (``t`` the unit tangent, ``b`` the projected width) and
``v_n = (n·v) n`` for plates (``n`` the unit normal, ``b = 1``).  Integrated with Gauss
points and distributed by the shape functions.  The velocity Jacobian is exact; the
dependence of the normal direction on q is left out of the position Jacobian (it only slows
Newton slightly).  The seed adds air drag to the robot but gives no values: ``rho_air``
(default 1.2 kg/m^3) and ``C_d`` are parameters.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .elements._hermite import gauss_legendre, hermite
from .errors import InputError
from .sampling import family_kind, sample


class QuadraticDrag:
    """Quadratic drag on the elements of some bodies (an ``extra_forces`` entry of a Model)."""

    def __init__(self, model, bodies, *, cd: float, width: float = 1.0, rho_air: float = 1.2,
                 n_points: int = 4):
        if cd < 0 or width <= 0 or rho_air < 0:
            raise InputError("drag needs cd >= 0, width > 0 and rho_air >= 0")
        model.finalize()
        self.model = model
        self.coef = 0.5 * rho_air * cd * width
        d = model.dim
        self.parts = []
        for name in bodies:
            if name not in model.bodies:
                raise InputError(f"drag: no body named '{name}'")
            for gi in model.bodies[name].groups:
                g = model.groups[gi]
                fam = g.family
                kind = family_kind(fam)     # ExactCable counts as a cable
                if kind not in ("Cable", "Beam3D", "Plate"):
                    continue
                N, W = sample(fam, n_points)
                if kind == "Plate":
                    from .elements.plate import _bicubic
                    x, _ = gauss_legendre(n_points)
                    Dx = np.empty_like(N)
                    Dy = np.empty_like(N)
                    for gj, (a, b) in enumerate(fam._sizes):
                        idx = fam._group == gj
                        f = _bicubic(x, x * 1.0, a, b)
                        Dx[idx], Dy[idx] = f["N_x"], f["N_y"]
                    tang = (Dx, Dy)
                else:
                    x, _ = gauss_legendre(n_points)
                    _, Hx, _ = hermite(x, np.asarray(fam.L, dtype=float))
                    Dx = Hx if kind == "Cable" else np.zeros_like(N)
                    if kind == "Beam3D":
                        Dx[:, :, [0, 1, 4, 5]] = Hx
                    tang = (Dx,)
                gd = g.scalar_conn[:, :, None] * d + np.arange(d)
                self.parts.append((N, W, tang, gd, kind == "Plate"))

    def _eval(self, q, v, jac):
        ndof = q.size
        F = np.zeros(ndof)
        rows, cols, vals = [], [], []
        for N, W, tang, gd, plate in self.parts:
            X, V = q[gd], v[gd]
            pv = np.einsum("ega,eai->egi", N, V)
            if plate:
                rx = np.einsum("ega,eai->egi", tang[0], X)
                ry = np.einsum("ega,eai->egi", tang[1], X)
                n = np.cross(rx, ry)
                n /= np.linalg.norm(n, axis=-1, keepdims=True)
                P = n[..., :, None] * n[..., None, :]                   # v_n = P v
            else:
                t = np.einsum("ega,eai->egi", tang[0], X)
                t /= np.linalg.norm(t, axis=-1, keepdims=True)
                P = np.eye(q.size and gd.shape[-1])[None, None] - t[..., :, None] * t[..., None, :]
            vn = np.einsum("egij,egj->egi", P, pv)
            s = np.linalg.norm(vn, axis=-1)
            f = -self.coef * s[..., None] * vn * W[..., None]             # (e, g, d)
            Qe = np.einsum("ega,egi->eai", N, f)
            np.add.at(F, gd, Qe)
            if jac:
                # d f / d pv = -c W (|vn| P + vn vn^T P / |vn|)
                safe = np.where(s > 0, s, 1.0)
                J = -self.coef * W[..., None, None] * (s[..., None, None] * P
                                                       + (vn[..., :, None] * vn[..., None, :] / safe[..., None, None]) @ P)
                Ke = np.einsum("ega,egb,egij->eaibj", N, N, J)
                ne, na, dd = gd.shape
                rows.append(np.broadcast_to(gd[:, :, :, None, None], (ne, na, dd, na, dd)).ravel())
                cols.append(np.broadcast_to(gd[:, None, None, :, :], (ne, na, dd, na, dd)).ravel())
                vals.append(Ke.ravel())
        if not jac:
            return F
        Jv = sp.csr_array((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(ndof, ndof)) if vals else None
        return F, Jv

    def force(self, t, q, v):
        return self._eval(q, v, False)

    def jacobians(self, t, q, v):
        return None, self._eval(q, v, True)[1]
