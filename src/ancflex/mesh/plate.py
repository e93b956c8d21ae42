"""Structured rectangular plate meshes."""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from .base import ElementBlock, Mesh


def rectangular_plate(Lx: float, Ly: float, nx: int, ny: int, *, origin=(0.0, 0.0, 0.0),
                      e1=(1.0, 0.0, 0.0), e2=(0.0, 1.0, 0.0)) -> Mesh:
    """A flat ``Lx x Ly`` plate of ``nx x ny`` bicubic elements, stress free.

    The plate spans ``origin + x e1 + y e2`` with ``e1, e2`` orthonormal (default: the XY
    plane).  Nodes are numbered x fastest.  Node sets: ``corner_00, corner_10, corner_11,
    corner_01`` (corner ``ij`` at ``x = i Lx, y = j Ly``), ``corners``, ``edge_x0, edge_x1,
    edge_y0, edge_y1`` (``edge_x0`` is the edge ``x = 0``), ``boundary``, ``all``, ``center``
    (when it is a node).
    """
    if not (float(Lx) > 0 and float(Ly) > 0):
        raise InputError(f"plate size must be positive, got Lx={Lx}, Ly={Ly}")
    if int(nx) != nx or int(ny) != ny or nx < 1 or ny < 1:
        raise InputError(f"plate mesh needs nx, ny >= 1 elements, got nx={nx}, ny={ny}")
    nx, ny = int(nx), int(ny)
    e1 = np.asarray(e1, dtype=float)
    e2 = np.asarray(e2, dtype=float)
    if abs(np.linalg.norm(e1) - 1) > 1e-12 or abs(np.linalg.norm(e2) - 1) > 1e-12 or abs(e1 @ e2) > 1e-12:
        raise InputError("plate directions e1, e2 must be orthonormal")
    x = np.linspace(0.0, Lx, nx + 1)
    y = np.linspace(0.0, Ly, ny + 1)
    XX, YY = np.meshgrid(x, y)           # (ny+1, nx+1), x fastest when raveled
    xs, ys = XX.ravel(), YY.ravel()
    nn = xs.size
    coords = np.zeros((nn, 4, 3))
    coords[:, 0] = np.asarray(origin, dtype=float) + xs[:, None] * e1 + ys[:, None] * e2
    coords[:, 1] = e1
    coords[:, 2] = e2
    nid = np.arange(nn).reshape(ny + 1, nx + 1)
    i, j = np.meshgrid(np.arange(nx), np.arange(ny))
    i, j = i.ravel(), j.ravel()
    elements = np.stack([nid[j, i], nid[j, i + 1], nid[j + 1, i + 1], nid[j + 1, i]], axis=1)
    size = np.column_stack([np.full(elements.shape[0], Lx / nx), np.full(elements.shape[0], Ly / ny)])
    sets = {
        "corner_00": [nid[0, 0]], "corner_10": [nid[0, -1]], "corner_11": [nid[-1, -1]],
        "corner_01": [nid[-1, 0]],
        "corners": [nid[0, 0], nid[0, -1], nid[-1, -1], nid[-1, 0]],
        "edge_x0": nid[:, 0], "edge_x1": nid[:, -1], "edge_y0": nid[0, :], "edge_y1": nid[-1, :],
        "boundary": np.unique(np.concatenate([nid[:, 0], nid[:, -1], nid[0, :], nid[-1, :]])),
        "all": np.arange(nn),
    }
    if nx % 2 == 0 and ny % 2 == 0:
        sets["center"] = [nid[ny // 2, nx // 2]]
    return Mesh(dim=3, kinds=("r", "r_x", "r_y", "r_xy"), coords=coords,
                blocks=[ElementBlock("plate", elements, ("r", "r_x", "r_y", "r_xy"), size)],
                node_sets=sets)


def cylindrical_panel(radius: float, angle: float, width: float, nx: int, ny: int) -> Mesh:
    """A cylindrical panel of ``radius``, opening ``angle`` (degrees) and ``width``, meshed by
    ``nx x ny`` bicubic elements (a curved plate reference, stress free).

    The element parameter ``x`` is the arc length around the axis (``0 .. radius * angle``),
    ``y`` the length along the axis (global y); the panel starts at the origin with tangent
    +x and curves towards +z (axis through ``(0, y, radius)``):
    ``r(x, y) = (R sin(x/R), y, R (1 - cos(x/R)))``, so ``r_x`` and ``r_y`` are unit and
    orthogonal at the nodes and ``r_xy = 0``.  Node sets as :func:`rectangular_plate`.
    """
    R, W = float(radius), float(width)
    if not (np.isfinite(R) and R > 0.0):
        raise InputError(f"radius must be positive, got {radius!r}")
    if not (np.isfinite(angle) and 0.0 < angle < 360.0):
        raise InputError(f"angle must lie in (0, 360) degrees, got {angle!r}")
    Lx = R * np.radians(angle)
    mesh = rectangular_plate(Lx, W, nx, ny)
    s, y = mesh.coords[:, 0, 0].copy(), mesh.coords[:, 0, 1].copy()
    th = s / R
    mesh.coords[:, 0] = np.column_stack([R * np.sin(th), y, R * (1.0 - np.cos(th))])
    mesh.coords[:, 1] = np.column_stack([np.cos(th), np.zeros_like(th), np.sin(th)])
    mesh.coords[:, 2] = [0.0, 1.0, 0.0]
    mesh.coords[:, 3] = 0.0
    return mesh
