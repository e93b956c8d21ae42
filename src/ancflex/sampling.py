"""Points on elements for loads and contact: shape-function values and quadrature weights.

``sample(family, n)`` returns ``N`` (nel, npts, nshape) with ``r(point) = N @ X`` and the
weights ``w`` (nel, npts) of an ``n``-point Gauss rule along (cables, beams: the centre line)
or over (plates: n x n) each element.  Elements stay ignorant of the loads that use this.
"""
from __future__ import annotations

import numpy as np

from .elements._hermite import gauss_legendre, hermite


def family_kind(family) -> str:
    """The family's class name, ``"Cable"`` also for its formulation subclasses (ExactCable)."""
    from .elements.cable import Cable
    return "Cable" if isinstance(family, Cable) else type(family).__name__


def sample(family, n: int = 4) -> tuple[np.ndarray, np.ndarray]:
    name = family_kind(family)
    x, w = gauss_legendre(n)
    if name == "Plate":
        from .elements.plate import _bicubic
        N = np.empty((family.nel, n * n, 16))
        W = np.empty((family.nel, n * n))
        for gi, (a, b) in enumerate(family._sizes):
            idx = family._group == gi
            N[idx] = _bicubic(x, x * 1.0, a, b)["N"]
            W[idx] = (w[:, None] * w[None, :]).ravel() * a * b
        return N, W
    if name in ("Cable", "Beam3D"):
        L = np.asarray(family.L, dtype=float)
        H, _, _ = hermite(x, L)                             # (nel, n, 4): r0, r_x0, r1, r_x1
        if name == "Cable":
            N = H
        else:                                              # node kinds r, r_x, r_y, r_z: centre line
            N = np.zeros((family.nel, n, 8))
            N[:, :, [0, 1, 4, 5]] = H
        return N, L[:, None] * w[None, :]
    raise TypeError(f"no sampling rule for element family {name}")
