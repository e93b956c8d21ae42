"""The 48-DOF bicubic ANCF thin plate (seed eqs. 1-6).

Each of the four nodes carries ``r, r_x, r_y, r_xy`` (12 coordinates); each component of
``r(x, y)`` is interpolated by the same 16 bicubic Hermite (Bogner-Fox-Schmit) functions,
products of 1D cubic Hermite functions in ``x in [0, a]`` and ``y in [0, b]``.

Energy (Kirchhoff), split as in the seed into a constant and a nonlinear part:

.. math::

    U_\\kappa = \\frac12 \\int D\\,(r_{xx}\\cdot r_{xx} + r_{yy}\\cdot r_{yy}
               + 2\\nu\\, r_{xx}\\cdot r_{yy} + 2(1-\\nu)\\, r_{xy}\\cdot r_{xy})\\,dA,
    \\qquad D = \\frac{E h^3}{12(1-\\nu^2)}

(linearised curvatures; constant stiffness ``K_kappa = k ⊗ I_3``), and the Green-Lagrange
membrane energy

.. math::

    U_\\varepsilon = \\frac12 \\int h\\, \\varepsilon^T C\\, \\varepsilon\\,dA, \\quad
    \\varepsilon = (\\tfrac12(G_{xx} - G^0_{xx}),\\ \\tfrac12(G_{yy} - G^0_{yy}),\\ G_{xy} - G^0_{xy}),
    \\quad G = [r_x, r_y]^T [r_x, r_y]

with plane-stress ``C = E/(1-nu^2) [[1, nu, 0], [nu, 1, 0], [0, 0, (1-nu)/2]]``.  ``G^0`` is the
metric of the reference configuration, so the reference is stress free whatever its
parameterisation (for a flat plate with unit orthogonal gradients ``G^0 = I`` and these are
the seed's strains).  Its force ``Q_eps(q)`` is cubic in q.

Quadrature: the membrane integrand has degree 12 in each direction for the product of two
strains, so a 7 x 7 Gauss rule integrates ``U_eps`` exactly; that is the default
(``quadrature=7``).  ``M``, ``K_kappa`` and loads use an exact 4 x 4 rule.
"""
from __future__ import annotations

import numpy as np

from ..errors import DimensionError, InputError
from ..materials import Material
from ._hermite import gauss_legendre, hermite
from .base import ElementFamily

#: (ix, iy) of the four nodes, counter-clockwise from (0, 0)
NODE_CORNERS = ((0, 0), (1, 0), (1, 1), (0, 1))
#: (x-slope?, y-slope?) of the four coordinate kinds per node
KIND_SLOPES = ((0, 0), (1, 0), (0, 1), (1, 1))
DEFAULT_QUADRATURE = 7
_CHUNK = 512  # elements per batch in the tangent: bounds the work arrays to ~20 MB


def _bicubic(xi: np.ndarray, eta: np.ndarray, a: float, b: float) -> dict[str, np.ndarray]:
    """Shape functions and derivatives at the tensor grid xi x eta; arrays (npts, 16)."""
    Hx, Hx_x, Hx_xx = hermite(xi, a)
    Hy, Hy_y, Hy_yy = hermite(eta, b)
    cols = []
    for ix, iy in NODE_CORNERS:
        for sx, sy in KIND_SLOPES:
            cols.append((2 * ix + sx, 2 * iy + sy))
    ix = np.array([c[0] for c in cols])
    iy = np.array([c[1] for c in cols])

    def outer(fx: np.ndarray, fy: np.ndarray) -> np.ndarray:
        return (fx[:, None, ix] * fy[None, :, iy]).reshape(-1, 16)

    return {
        "N": outer(Hx, Hy), "N_x": outer(Hx_x, Hy), "N_y": outer(Hx, Hy_y),
        "N_xx": outer(Hx_xx, Hy), "N_yy": outer(Hx, Hy_yy), "N_xy": outer(Hx_x, Hy_y),
    }


def _grid_rule(n: int, a: float, b: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x, w = gauss_legendre(n)
    W = (w[:, None] * w[None, :]).ravel() * a * b
    return x, x, W


class _SumFactorTables:
    """Shape-function tables of one element size on the ``n x n`` Gauss grid.

    The tangent ``K_ab = sum_g sum_{alpha beta} N_{a,alpha} N_{b,beta} H^{alpha beta}(g)`` is
    evaluated by sum factorisation: ``N_a = h_{ax}(x) h_{ay}(y)`` and the Gauss grid is a tensor
    product, so the sum over ``y`` is done first for all ``(ay, by)``, then over ``x``:
    ~8x fewer operations than a dense ``B^T C B`` per Gauss point.
    """

    def __init__(self, a: float, b: float, n: int):
        x, w = gauss_legendre(n)
        self.n = n
        self.W = (w[:, None] * w[None, :]).ravel() * a * b       # gp index gx * n + gy
        f = _bicubic(x, x * 1.0, a, b)
        self.Dn2 = np.concatenate([f["N_x"], f["N_y"]], axis=0)  # (2 ng, 16)
        Hx, Hx_x, _ = hermite(x, a)
        Hy, Hy_y, _ = hermite(x, b)
        ax = np.array([2 * ix + sx for ix, iy in NODE_CORNERS for sx, sy in KIND_SLOPES])
        ay = np.array([2 * iy + sy for ix, iy in NODE_CORNERS for sx, sy in KIND_SLOPES])
        TX, TY = (Hx_x, Hx), (Hy, Hy_y)       # alpha = x: (h', h); alpha = y: (h, h')
        pairs = ((0, 0), (0, 1), (1, 0), (1, 1))
        self.TYt = np.stack([(TY[p][:, :, None] * TY[q][:, None, :]).reshape(n, 16).T for p, q in pairs])
        TXt = np.stack([TX[p][:, :, None] * TX[q][:, None, :] for p, q in pairs])   # (4, gx, 4, 4)
        self.TXf = TXt.transpose(2, 3, 0, 1).reshape(16, 4 * n)                     # (ax bx) x (pair gx)
        # (a, b) -> flat (ax, bx, ay, by) index of the sum-factorised result
        self.ab_map = ((ax[:, None] * 4 + ax[None, :]) * 16 + ay[:, None] * 4 + ay[None, :])

    def gradients(self, X: np.ndarray) -> np.ndarray:
        """``R[d, g, e, i]``: r_x (d=0) and r_y (d=1) at the Gauss points."""
        E = X.shape[0]
        Xt = X.transpose(1, 0, 2).reshape(16, E * 3)
        return (self.Dn2 @ Xt).reshape(2, -1, E, 3)

    def force(self, R: np.ndarray, n: np.ndarray) -> np.ndarray:
        nw = n * self.W[None, :, None]
        P = np.empty_like(R)                          # P_d = sum_f S_df r_f, weighted
        P[0] = nw[0][..., None] * R[0] + nw[2][..., None] * R[1]
        P[1] = nw[2][..., None] * R[0] + nw[1][..., None] * R[1]
        E = R.shape[2]
        Q = self.Dn2.T @ P.reshape(-1, E * 3)
        return Q.reshape(16, E, 3).transpose(1, 0, 2)

    def tangent_native(self, R: np.ndarray, n: np.ndarray, C: np.ndarray) -> np.ndarray:
        """The tangent in the sum-factorised layout (256 = (ax bx, ay by), E, 3, 3)."""
        ng, E = R.shape[1], R.shape[2]
        Rw = R * np.sqrt(self.W)[None, :, None, None]
        # all four outer products r_d r_f^T at once, then H_p = sum_df c_p,df r_d r_f^T (one GEMM)
        O = (Rw[:, None, :, :, :, None] * Rw[None, :, :, :, None, :]).reshape(4, -1)
        H = (_pair_coefficients(C) @ O).reshape(4, ng, E, 3, 3)
        nw = n * self.W[None, :, None]
        for i in range(3):                             # initial-stress part: n_ab I
            H[0, :, :, i, i] += nw[0]
            H[1, :, :, i, i] += nw[2]
            H[2, :, :, i, i] += nw[2]
            H[3, :, :, i, i] += nw[1]
        nq = self.n
        Z = np.matmul(self.TYt[:, None], H.reshape(4, nq, nq, E * 9))       # (4, gx, 16, E*9)
        return (self.TXf @ Z.reshape(4 * nq, 16 * E * 9)).reshape(256, E, 3, 3)

    def tangent_blocks(self, R: np.ndarray, n: np.ndarray, C: np.ndarray) -> np.ndarray:
        """The tangent as (E, 16, 16, 3, 3) blocks in node-major shape order."""
        return self.tangent_native(R, n, C)[self.ab_map].transpose(2, 0, 1, 3, 4)


def _pair_coefficients(C: np.ndarray) -> np.ndarray:
    """``H_p = sum_(d,f) c_p,(d,f) r_d r_f^T`` for the pairs p = (alpha, beta) = xx, xy, yx, yy
    of shape-function derivatives; columns (d, f) = xx, xy, yx, yy of gradient products."""
    c11, c12, c22, c33 = C[0, 0], C[0, 1], C[1, 1], C[2, 2]
    return np.array([[c11, 0.0, 0.0, c33],
                     [0.0, c12, c33, 0.0],
                     [0.0, c33, c12, 0.0],
                     [c33, 0.0, 0.0, c22]])


class Plate(ElementFamily):
    """Bicubic ANCF thin plates, batched.

    Parameters
    ----------
    X0 : ndarray, shape (nel, 16, 3)
        Reference nodal coordinates (node-major: node, kind ``r, r_x, r_y, r_xy``).
    size : ndarray, shape (nel, 2)
        Element side lengths ``(a, b)`` in the plate's parameter plane [m].
    material : Material
    thickness : float
        Plate thickness ``h`` [m].
    quadrature : int
        Gauss points per direction for the membrane force (default 7: exact).
    """

    dim = 3
    nnodes = 4
    dofnames = ("r", "r_x", "r_y", "r_xy")

    def __init__(self, X0: np.ndarray, size: np.ndarray, material: Material, thickness: float,
                 *, quadrature: int = DEFAULT_QUADRATURE):
        X0 = np.asarray(X0, dtype=float)
        size = np.asarray(size, dtype=float)
        if X0.ndim != 3 or X0.shape[1:] != (16, 3):
            raise DimensionError(f"plate X0 must have shape (nel, 16, 3), got {X0.shape}")
        if size.shape != (X0.shape[0], 2):
            raise DimensionError(f"plate size must have shape ({X0.shape[0]}, 2), got {size.shape}")
        if not np.all(np.isfinite(size)) or np.any(size <= 0):
            raise InputError("plate element sizes (a, b) must be positive; check the mesh")
        thickness = float(thickness)
        if not np.isfinite(thickness) or thickness <= 0:
            raise InputError(f"plate thickness must be positive, got {thickness!r}")
        if int(quadrature) < 1:
            raise InputError(f"plate quadrature must be >= 1 Gauss point per direction, got {quadrature}")
        self.X0 = X0
        self.nel = X0.shape[0]
        self.size = size
        self.material = material
        self.h = thickness
        self.quadrature = int(quadrature)
        E, nu = material.E, material.nu
        self.D = E * thickness**3 / (12.0 * (1.0 - nu**2))
        Cm = E * thickness / (1.0 - nu**2)
        self.C = Cm * np.array([[1.0, nu, 0.0], [nu, 1.0, 0.0], [0.0, 0.0, 0.5 * (1.0 - nu)]])
        self._Lc = np.linalg.cholesky(self.C)  # C = Lc Lc^T
        # group elements by size so that shape-function tables are shared (uniform meshes: 1 group)
        sizes, self._group = np.unique(np.round(size, 14), axis=0, return_inverse=True)
        self._group = self._group.ravel()
        self._sizes = sizes
        self._tables = [_SumFactorTables(a, b, self.quadrature) for a, b in sizes]
        self._G0 = np.empty((self.nel, self.quadrature**2, 2, 2))
        for gi, idx in self._groups():
            R0 = self._tables[gi].gradients(X0[idx])
            self._G0[idx] = np.einsum("dgei,fgei->egdf", R0, R0)
        self._m = self._k = self._mv = None

    @classmethod
    def from_block(cls, X0: np.ndarray, size: np.ndarray, material: Material, *, thickness: float,
                   quadrature: int = DEFAULT_QUADRATURE, **bending) -> Plate:
        """Build from a mesh block (used by :meth:`ancflex.model.Model.add_mesh`).

        A mesh with non-affine (curved) elements, or any ``bending=``/``straight_tol=``
        option, gets a :class:`~ancflex.elements.plate_curvature.CurvedPlate`
        (rotation-invariant bending on curved references)."""
        from .plate_curvature import CurvedPlate, plate_is_affine
        shapes_ok = (np.ndim(X0) == 3 and np.shape(X0)[1:] == (16, 3)
                     and np.shape(size) == (np.shape(X0)[0], 2))   # else __init__ says why
        if bending or (shapes_ok and not np.all(plate_is_affine(X0, size))):
            return CurvedPlate(X0, size, material, thickness, quadrature=quadrature, **bending)
        return cls(X0, size, material, thickness, quadrature=quadrature)

    # -- helpers ---------------------------------------------------------------------------
    def _groups(self):
        if len(self._tables) == 1:
            yield 0, slice(None)
        else:
            for gi in range(len(self._tables)):
                yield gi, np.flatnonzero(self._group == gi)

    def _constant_tables(self):
        out = []
        for a, b in self._sizes:
            xi, eta, W = _grid_rule(4, a, b)
            out.append((_bicubic(xi, eta, a, b), W))
        return out

    # -- constant part -----------------------------------------------------------------------
    def scalar_mass(self) -> np.ndarray:
        if self._m is None:
            self._fill_constant()
        return self._m

    def scalar_stiffness(self) -> np.ndarray:
        if self._k is None:
            self._fill_constant()
        return self._k

    def mass_vector(self) -> np.ndarray:
        if self._mv is None:
            self._fill_constant()
        return self._mv

    def _fill_constant(self) -> None:
        rho, nu, h, D = self.material.rho, self.material.nu, self.h, self.D
        m = np.empty((self.nel, 16, 16))
        k = np.empty((self.nel, 16, 16))
        mv = np.empty((self.nel, 16))
        for gi, (f, W) in enumerate(self._constant_tables()):
            idx = slice(None) if len(self._tables) == 1 else self._group == gi
            N, Nxx, Nyy, Nxy = f["N"], f["N_xx"], f["N_yy"], f["N_xy"]
            m[idx] = rho * h * np.einsum("g,ga,gb->ab", W, N, N)
            k[idx] = D * (np.einsum("g,ga,gb->ab", W, Nxx, Nxx) + np.einsum("g,ga,gb->ab", W, Nyy, Nyy)
                          + nu * (np.einsum("g,ga,gb->ab", W, Nxx, Nyy) + np.einsum("g,ga,gb->ab", W, Nyy, Nxx))
                          + 2.0 * (1.0 - nu) * np.einsum("g,ga,gb->ab", W, Nxy, Nxy))
            mv[idx] = rho * h * np.einsum("g,ga->a", W, N)
        self._m, self._k, self._mv = m, k, mv

    # -- nonlinear membrane part -------------------------------------------------------------
    # Layout: gradients R[d, g, e, i] (d: x or y derivative, g: Gauss point, e: element,
    # i: component) come from one GEMM of the shape-derivative table with all elements' nodal
    # vectors, and the tangent uses sum factorisation over the tensor-product Gauss grid.
    def _membrane(self, T: _SumFactorTables, X: np.ndarray, G0: np.ndarray):
        R = T.gradients(X)                                          # (2, g, e, 3)
        Gxx = np.einsum("gei,gei->ge", R[0], R[0])
        Gyy = np.einsum("gei,gei->ge", R[1], R[1])
        Gxy = np.einsum("gei,gei->ge", R[0], R[1])
        G0t = G0.transpose(1, 0, 2, 3)                               # (g, e, 2, 2)
        Ev = np.stack([0.5 * (Gxx - G0t[..., 0, 0]), 0.5 * (Gyy - G0t[..., 1, 1]), Gxy - G0t[..., 0, 1]])
        n = np.tensordot(self.C, Ev, axes=(1, 0))                   # (3, g, e) membrane forces
        return R, Ev, n

    def nonlinear_energy(self, X: np.ndarray) -> np.ndarray:
        X = self._check(X)
        U = np.empty(self.nel)
        for gi, idx in self._groups():
            T = self._tables[gi]
            _, Ev, n = self._membrane(T, X[idx], self._G0[idx])
            U[idx] = 0.5 * np.einsum("g,vge,vge->e", T.W, Ev, n)
        return U

    def nonlinear_force(self, X: np.ndarray) -> np.ndarray:
        X = self._check(X)
        Q = np.empty_like(X)
        for gi, idx in self._groups():
            T = self._tables[gi]
            R, _, n = self._membrane(T, X[idx], self._G0[idx])
            Q[idx] = T.force(R, n)
        return Q

    def nonlinear_force_and_tangent(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        Q, B = self.nonlinear_force_and_tangent_blocks(X)
        return Q, B.transpose(0, 1, 3, 2, 4)

    def nonlinear_force_and_tangent_blocks(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``Q_nl`` and the tangent as 3x3 blocks, shape (nel, 16, 16, 3, 3) (the assembly layout)."""
        X = self._check(X)
        Q = np.empty_like(X)
        K = np.empty((self.nel, 16, 16, 3, 3))
        for gi, idx in self._chunks():
            T = self._tables[gi]
            R, _, n = self._membrane(T, X[idx], self._G0[idx])
            Q[idx] = T.force(R, n)
            K[idx] = T.tangent_blocks(R, n, self.C)
        return Q, K

    def _chunks(self):
        for gi, gidx in self._groups():
            ids = np.arange(self.nel)[gidx]
            for start in range(0, ids.size, _CHUNK):
                yield gi, (ids[start:start + _CHUNK] if ids.size > _CHUNK else gidx)

    def nonlinear_force_and_tangent_native(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``Q_nl`` and the tangent entries as a flat array in the kernel's own order; entry
        ``k`` belongs at position ``native_order()[k]`` of the (nel, 16, 16, 3, 3) blocks.
        The assembly scatters it directly, skipping a reordering copy."""
        X = self._check(X)
        Q = np.empty_like(X)
        parts = []
        for gi, idx in self._chunks():
            T = self._tables[gi]
            R, _, n = self._membrane(T, X[idx], self._G0[idx])
            Q[idx] = T.force(R, n)
            parts.append(T.tangent_native(R, n, self.C).ravel())
        return Q, parts[0] if len(parts) == 1 else np.concatenate(parts)

    def native_order(self) -> np.ndarray:
        """Positions in the flat (nel, 16, 16, 3, 3) block array of the native tangent entries."""
        out = []
        for gi, idx in self._chunks():
            T = self._tables[gi]
            e = np.arange(self.nel)[idx]
            a_of = np.empty(256, dtype=np.int64)
            b_of = np.empty(256, dtype=np.int64)
            a_of[T.ab_map.ravel()] = np.repeat(np.arange(16), 16)
            b_of[T.ab_map.ravel()] = np.tile(np.arange(16), 16)
            ij = np.arange(9)
            pos = ((e[None, :, None] * 16 + a_of[:, None, None]) * 16 + b_of[:, None, None]) * 9 + ij[None, None, :]
            out.append(pos.ravel())
        return out[0] if len(out) == 1 else np.concatenate(out)

    def pressure_force_and_tangent(self, X: np.ndarray, p: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Follower pressure ``p`` [Pa] on the current surface: ``Q_a = ∫ p N_a (r_x × r_y) dA``.

        ``p`` acts along ``r_x × r_y`` (the current normal times the area stretch).  Returns the
        generalized force (nel, 16, 3) and its derivative ``dQ/dq`` (nel, 16, 3, 16, 3).
        """
        X = self._check(X)
        p = np.broadcast_to(np.asarray(p, dtype=float), (self.nel,))
        Q = np.empty_like(X)
        K = np.empty((self.nel, 16, 3, 16, 3))
        for gi, (f, W) in enumerate(self._constant_tables_q()):
            idx = slice(None) if len(self._tables) == 1 else self._group == gi
            N, Nx, Ny = f["N"], f["N_x"], f["N_y"]
            rx = np.einsum("gs,esi->egi", Nx, X[idx])
            ry = np.einsum("gs,esi->egi", Ny, X[idx])
            nrm = np.cross(rx, ry)
            pw = p[idx][:, None] * W[None, :]
            Q[idx] = np.einsum("eg,ga,egi->eai", pw, N, nrm)
            # d(rx × ry) = Nx_b (dX_b × ry) + Ny_b (rx × dX_b) = (-Nx_b [ry]x + Ny_b [rx]x) dX_b
            K[idx] = (np.einsum("eg,ga,gb,egij->eaibj", pw, N, Nx, -_skew(ry))
                      + np.einsum("eg,ga,gb,egij->eaibj", pw, N, Ny, _skew(rx)))
        return Q, K

    def _constant_tables_q(self):
        # degree of N * (r_x × r_y) is 3 + 2 + 3 = 8 in x: a 5-point rule integrates it exactly
        out = []
        for a, b in self._sizes:
            xi, eta, W = _grid_rule(5, a, b)
            out.append((_bicubic(xi, eta, a, b), W))
        return out

    def points(self, X: np.ndarray, n: int = 5) -> np.ndarray:
        """Positions on an ``n x n`` grid of each element (x fastest), shape (nel, n*n, 3)."""
        X = self._check(X)
        t = np.linspace(0.0, 1.0, n)
        out = np.empty((self.nel, n * n, 3))
        for gi, idx in self._groups():
            a, b = self._sizes[gi]
            N = _bicubic(t * 1.0, t * 1.0, a, b)["N"]   # evaluated at xi, eta in [0,1]
            out[idx] = np.einsum("ps,esi->epi", N.reshape(n, n, 16).transpose(1, 0, 2).reshape(-1, 16), X[idx])
        return out

    def _check(self, X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        if X.shape != (self.nel, 16, 3):
            raise DimensionError(f"plate coordinates must have shape ({self.nel}, 16, 3), got {X.shape}")
        return X


def _skew(v: np.ndarray) -> np.ndarray:
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S
