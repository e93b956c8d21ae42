"""One-dimensional cubic Hermite shape functions and Gauss rules shared by all ANCF families.

On an element of length ``L`` with ``x in [0, L]`` and ``xi = x / L`` the four functions

    H0 = 1 - 3 xi^2 + 2 xi^3          (value at node 0)
    H1 = L (xi - 2 xi^2 + xi^3)       (slope at node 0)
    H2 = 3 xi^2 - 2 xi^3              (value at node 1)
    H3 = L (-xi^2 + xi^3)             (slope at node 1)

interpolate a field and its derivative with respect to the physical coordinate ``x``; this
is what makes the nodal coordinates of ANCF position vectors and position gradients.
"""
from __future__ import annotations

import numpy as np


def gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Points and weights of the ``n``-point Gauss-Legendre rule on [0, 1]."""
    if n < 1:
        raise ValueError(f"quadrature order must be >= 1, got {n}")
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w


def hermite(xi: np.ndarray, L: float | np.ndarray = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cubic Hermite functions and their first and second x-derivatives.

    Parameters
    ----------
    xi : ndarray, shape (npts,)
        Points in [0, 1].
    L : float or ndarray, shape (nel,)
        Element length(s).

    Returns
    -------
    H, H_x, H_xx : ndarray, shape (npts, 4), or (nel, npts, 4) when ``L`` is an array.
    """
    xi = np.asarray(xi, dtype=float)
    L = np.asarray(L, dtype=float)
    Lb = L[..., None, None] if L.ndim else L
    one = np.ones_like(xi)
    # reference functions of xi (slope functions without the factor L)
    h = np.stack([1 - 3 * xi**2 + 2 * xi**3, xi - 2 * xi**2 + xi**3,
                  3 * xi**2 - 2 * xi**3, -(xi**2) + xi**3], axis=-1)
    dh = np.stack([-6 * xi + 6 * xi**2, one - 4 * xi + 3 * xi**2,
                   6 * xi - 6 * xi**2, -2 * xi + 3 * xi**2], axis=-1)
    ddh = np.stack([-6 * one + 12 * xi, -4 * one + 6 * xi,
                    6 * one - 12 * xi, -2 * one + 6 * xi], axis=-1)
    scale = np.array([1.0, 0.0, 1.0, 0.0])
    slope = 1.0 - scale
    # value functions: H = h ; slope functions: H = L h.  d/dx = (1/L) d/dxi.
    fac = scale + slope * Lb  # broadcasting (…,1,4)
    H = h * fac
    H_x = dh * fac / Lb
    H_xx = ddh * fac / Lb**2
    return H, H_x, H_xx
