"""Line meshes for the cable and 24-DOF beam families: straight, curved, the 45-degree arc,
and a net of cables.

Every builder returns a :class:`~ancflex.mesh.base.Mesh` whose nodes carry absolute positions
and *unit tangent* gradients ``r_x`` (the element parameter is the reference arc length, so
the cable's axial strain is the Green-Lagrange strain of the reference).  For
``family="beam3d"`` the nodes also carry the cross-section directions ``r_y``, ``r_z``
(an orthonormal frame ``(r_x, r_y, r_z)`` with ``r_y`` the section's y axis).

Node sets: lines have ``start``, ``end``, ``ends``, ``all`` and ``middle`` (when the middle of
the line is a node); the net's sets are listed in :func:`net`.
"""
from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..errors import DimensionError, InputError
from .base import ElementBlock, Mesh

__all__ = ["bathe_bolourchi_arc", "circular_arc", "curved_line", "net", "straight_line"]

#: families a line mesh can carry and the node kinds they need
_LINE_KINDS = {"cable": ("r", "r_x"), "beam3d": ("r", "r_x", "r_y", "r_z")}
#: Gauss points per element for the arc length of a curved element
_ARC_LENGTH_POINTS = 12


def _check_family(family: str, dim: int) -> tuple[str, ...]:
    if family not in _LINE_KINDS:
        raise InputError(f"family must be one of {', '.join(map(repr, _LINE_KINDS))}, got {family!r}")
    if family == "beam3d" and dim != 3:
        raise DimensionError(f"family 'beam3d' needs 3D points, got dim={dim}")
    return _LINE_KINDS[family]


def _check_count(name: str, n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or int(n) < 1:
        raise InputError(f"{name} must be an integer >= 1, got {n!r}")
    return int(n)


def _default_hint(tangents: np.ndarray) -> np.ndarray:
    """Global y, or global z when some tangent is nearly along y (one hint for the whole line,
    so the section frame does not jump between nodes)."""
    return np.array([0.0, 0.0, 1.0]) if np.max(np.abs(tangents[:, 1])) > 0.9 else np.array([0.0, 1.0, 0.0])


def _section_frames(tangents: np.ndarray, y_axis) -> tuple[np.ndarray, np.ndarray]:
    """Unit section axes ``(n1, n2)`` at each node: ``n1`` is ``y_axis`` (a vector, or a
    callable of the node index) made normal to the tangent, ``n2 = t x n1``."""
    n = tangents.shape[0]
    if y_axis is None:
        hints = np.tile(_default_hint(tangents), (n, 1))
    elif callable(y_axis):
        hints = np.array([np.asarray(y_axis(i), dtype=float) for i in range(n)])
    else:
        hints = np.tile(np.asarray(y_axis, dtype=float), (n, 1))
    if hints.shape != (n, 3):
        raise DimensionError(f"y_axis must be a 3-vector, got shape {hints.shape[1:]}")
    n1 = hints - np.sum(hints * tangents, axis=1)[:, None] * tangents
    nn = np.linalg.norm(n1, axis=1)
    if np.any(nn < 1e-9 * np.maximum(np.linalg.norm(hints, axis=1), 1e-300)):
        raise InputError("y_axis must not be parallel to the line's tangent")
    n1 /= nn[:, None]
    return n1, np.cross(tangents, n1)


def _line_mesh(points: np.ndarray, tangents: np.ndarray, lengths: np.ndarray, family: str,
               y_axis) -> Mesh:
    """Nodes ``points`` with unit ``tangents``; element e joins nodes e and e + 1."""
    dim = points.shape[1]
    kinds = _check_family(family, dim)
    nn = points.shape[0]
    coords = np.zeros((nn, len(kinds), dim))
    coords[:, 0] = points
    coords[:, 1] = tangents
    if family == "beam3d":
        coords[:, 2], coords[:, 3] = _section_frames(tangents, y_axis)
    elif y_axis is not None:
        raise InputError("y_axis is only used by family 'beam3d'")
    nel = nn - 1
    elements = np.column_stack([np.arange(nel), np.arange(1, nel + 1)])
    sets = {"start": [0], "end": [nn - 1], "ends": [0, nn - 1], "all": np.arange(nn)}
    if nel % 2 == 0:
        sets["middle"] = [nel // 2]
    return Mesh(dim=dim, kinds=kinds, coords=coords,
                blocks=[ElementBlock(family, elements, kinds, np.asarray(lengths, dtype=float))],
                node_sets=sets)


def straight_line(start, end, elements: int, *, family: str = "cable", y_axis=None) -> Mesh:
    """``elements`` equal elements on the segment ``start -> end`` (2D or 3D).

    Parameters
    ----------
    start, end : array_like, shape (dim,)
    elements : int
    family : {"cable", "beam3d"}
        ``"beam3d"`` needs 3D points; its nodes carry ``r, r_x, r_y, r_z``.
    y_axis : array_like (3,), optional
        Beam only: the section's y axis, projected normal to the line (default global y, or
        global z for a line along y).  ``r_z = r_x x r_y``.
    """
    start = np.asarray(start, dtype=float)
    end = np.asarray(end, dtype=float)
    if start.ndim != 1 or start.shape != end.shape or start.size not in (2, 3):
        raise DimensionError(f"start and end must be 2D or 3D points of the same dimension, got "
                             f"shapes {start.shape} and {end.shape}")
    nel = _check_count("elements", elements)
    length = float(np.linalg.norm(end - start))
    if not length > 0.0:
        raise InputError("start and end coincide: zero length line")
    t = (end - start) / length
    s = np.linspace(0.0, 1.0, nel + 1)
    points = start + s[:, None] * (end - start)
    return _line_mesh(points, np.tile(t, (nel + 1, 1)), np.full(nel, length / nel), family, y_axis)


def curved_line(curve: Callable, params, *, derivative: Callable | None = None,
                family: str = "cable", y_axis=None) -> Mesh:
    """Nodes on a parametric curve ``curve(s) -> point`` at the parameters ``params``.

    Each node gets the unit tangent ``c'(s)/|c'(s)|``; each element's length (its parameter
    range) is the arc length between its nodes, by a 12-point Gauss rule on ``|c'(s)|``.
    The Hermite cubic through the nodes then approximates the curve with arc-length speed.

    Parameters
    ----------
    curve : callable
        ``curve(s)`` returns a point (2 or 3 components) for a scalar ``s``.
    params : array_like, shape (n + 1,)
        Strictly increasing node parameters (``n`` elements).
    derivative : callable, optional
        ``c'(s)``; by default central differences of ``curve``.
    family, y_axis
        As in :func:`straight_line`; ``y_axis`` may also be a callable of the node index.
    """
    s = np.asarray(params, dtype=float).ravel()
    if s.size < 2 or not np.all(np.isfinite(s)) or np.any(np.diff(s) <= 0.0):
        raise InputError("params must be at least two strictly increasing finite numbers")
    if derivative is None:
        h = 1e-6 * max(float(np.ptp(s)), 1.0)

        def derivative(x):
            return (np.asarray(curve(x + h), dtype=float) - np.asarray(curve(x - h), dtype=float)) / (2 * h)
    points = np.array([np.asarray(curve(x), dtype=float) for x in s])
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise DimensionError(f"curve(s) must return a 2D or 3D point, got shape {points.shape[1:]}")
    d = np.array([np.asarray(derivative(x), dtype=float) for x in s])
    speed = np.linalg.norm(d, axis=1)
    if np.any(~np.isfinite(speed) | (speed <= 0.0)):
        raise InputError("the curve must have a non-zero derivative at every node")
    xg, wg = np.polynomial.legendre.leggauss(_ARC_LENGTH_POINTS)
    lengths = np.empty(s.size - 1)
    for e in range(s.size - 1):
        a, b = s[e], s[e + 1]
        xs = 0.5 * (a + b) + 0.5 * (b - a) * xg
        lengths[e] = 0.5 * (b - a) * sum(w * np.linalg.norm(derivative(x)) for x, w in zip(xs, wg))
    return _line_mesh(points, d / speed[:, None], lengths, family, y_axis)


def circular_arc(elements: int, *, radius: float = 100.0, angle: float = 45.0, dim: int = 3,
                 family: str = "cable", y_axis=None) -> Mesh:
    """A circular arc of ``radius`` and opening ``angle`` (degrees), nodes at equal angles.

    The arc starts at the origin with tangent +x and bends towards +y (centre
    ``(0, radius)``): ``r(theta) = radius (sin theta, 1 - cos theta[, 0])``.  With the default
    beam frame (``y_axis=None``: global y made normal to the tangent) the section's y axis is
    the in-plane normal pointing to the centre and ``r_z`` is global z.
    """
    nel = _check_count("elements", elements)
    if not (math.isfinite(radius) and radius > 0.0):
        raise InputError(f"radius must be positive, got {radius!r}")
    if not (math.isfinite(angle) and 0.0 < angle < 360.0):
        raise InputError(f"angle must lie in (0, 360) degrees, got {angle!r}")
    if dim not in (2, 3):
        raise InputError(f"dim must be 2 or 3, got {dim!r}")
    pad = [0.0] * (dim - 2)

    def curve(th):
        return np.array([radius * math.sin(th), radius * (1.0 - math.cos(th)), *pad])

    def deriv(th):
        return np.array([radius * math.cos(th), radius * math.sin(th), *pad])
    return curved_line(curve, np.linspace(0.0, math.radians(angle), nel + 1), derivative=deriv,
                       family=family, y_axis=y_axis)


def bathe_bolourchi_arc(elements: int = 8, *, family: str = "beam3d") -> Mesh:
    """The 45-degree cantilever bend of Bathe & Bolourchi (1979): radius 100, 45 degrees, in
    the x-y plane (:func:`circular_arc`); it is clamped at ``start`` and loaded at ``end``
    along z (out of plane).  Unit square section in the original (E = 1e7, nu = 0)."""
    return circular_arc(elements, radius=100.0, angle=45.0, dim=3, family=family)


def net(Lx: float, Ly: float, nx: int, ny: int, *, elements_per_cell: int = 1,
        origin=(0.0, 0.0, 0.0), e1=(1.0, 0.0, 0.0), e2=(0.0, 1.0, 0.0)) -> Mesh:
    """A rectangular net of cables, ``nx x ny`` meshes, whose crossings share positions.

    ``ny + 1`` cables run along ``e1`` (x-cables) and ``nx + 1`` along ``e2`` (y-cables), each
    cut into ``elements_per_cell`` cable elements per mesh.  Every node carries ``r, r_x,
    r_y``: x-cables use ``(r, r_x)``, y-cables ``(r, r_y)`` (two element blocks), so at a
    crossing the two cables share the position but keep their own tangent, i.e. a pin joint.

    Nodes: the ``(nx + 1) (ny + 1)`` crossings first (x fastest), then the interior nodes of
    the x-cables, then those of the y-cables.  An interior node of an x-cable does not use its
    ``r_y`` (and one of a y-cable not its ``r_x``): with ``elements_per_cell > 1`` fix them
    (node sets ``unused_r_y``, ``unused_r_x``), or the model is singular.

    Node sets: ``corner_00, corner_10, corner_11, corner_01`` (corner ``ij`` at
    ``x = i Lx, y = j Ly``), ``corners``, ``crossings``, ``edge_x0, edge_x1, edge_y0,
    edge_y1`` (every node on that edge; ``edge_x0`` is ``x = 0``), ``boundary``, the edge
    midpoints ``mid_x0, mid_x1, mid_y0, mid_y1`` and ``edge_midpoints`` (when the middle of
    an edge is a node), ``center`` (when it is a node), ``all``, ``unused_r_x``,
    ``unused_r_y``.
    """
    if not (float(Lx) > 0 and float(Ly) > 0):
        raise InputError(f"net size must be positive, got Lx={Lx}, Ly={Ly}")
    nx, ny = _check_count("nx", nx), _check_count("ny", ny)
    m = _check_count("elements_per_cell", elements_per_cell)
    e1 = np.asarray(e1, dtype=float)
    e2 = np.asarray(e2, dtype=float)
    origin = np.asarray(origin, dtype=float)
    if e1.shape != (3,) or e2.shape != (3,) or origin.shape != (3,):
        raise DimensionError("origin, e1 and e2 must be 3-vectors")
    if abs(np.linalg.norm(e1) - 1) > 1e-12 or abs(np.linalg.norm(e2) - 1) > 1e-12 or abs(e1 @ e2) > 1e-12:
        raise InputError("net directions e1, e2 must be orthonormal")
    hx, hy = Lx / (nx * m), Ly / (ny * m)
    cross = np.arange((nx + 1) * (ny + 1)).reshape(ny + 1, nx + 1)   # cross[j, i]
    pos = [origin + (i * Lx / nx) * e1 + (j * Ly / ny) * e2 for j in range(ny + 1) for i in range(nx + 1)]
    nid = len(pos)
    # x-cables: along row j, fine node index k = 0 .. nx m
    xline = np.empty((ny + 1, nx * m + 1), dtype=int)
    xint = []
    for j in range(ny + 1):
        for k in range(nx * m + 1):
            if k % m == 0:
                xline[j, k] = cross[j, k // m]
            else:
                xline[j, k] = nid
                xint.append(nid)
                pos.append(origin + k * hx * e1 + (j * Ly / ny) * e2)
                nid += 1
    yline = np.empty((nx + 1, ny * m + 1), dtype=int)
    yint = []
    for i in range(nx + 1):
        for k in range(ny * m + 1):
            if k % m == 0:
                yline[i, k] = cross[k // m, i]
            else:
                yline[i, k] = nid
                yint.append(nid)
                pos.append(origin + (i * Lx / nx) * e1 + k * hy * e2)
                nid += 1
    coords = np.zeros((nid, 3, 3))
    coords[:, 0] = np.array(pos)
    coords[:, 1] = e1
    coords[:, 2] = e2
    xel = np.concatenate([np.column_stack([row[:-1], row[1:]]) for row in xline])
    yel = np.concatenate([np.column_stack([col[:-1], col[1:]]) for col in yline])
    sets = {
        "corner_00": [cross[0, 0]], "corner_10": [cross[0, -1]], "corner_11": [cross[-1, -1]],
        "corner_01": [cross[-1, 0]],
        "corners": [cross[0, 0], cross[0, -1], cross[-1, -1], cross[-1, 0]],
        "crossings": cross.ravel(),
        "edge_x0": yline[0], "edge_x1": yline[-1], "edge_y0": xline[0], "edge_y1": xline[-1],
        "all": np.arange(nid), "unused_r_y": np.asarray(xint, dtype=int),
        "unused_r_x": np.asarray(yint, dtype=int),
    }
    sets["boundary"] = np.unique(np.concatenate([yline[0], yline[-1], xline[0], xline[-1]]))
    mids = []
    if (ny * m) % 2 == 0:
        sets["mid_x0"], sets["mid_x1"] = [yline[0, ny * m // 2]], [yline[-1, ny * m // 2]]
        mids += [yline[0, ny * m // 2], yline[-1, ny * m // 2]]
    if (nx * m) % 2 == 0:
        sets["mid_y0"], sets["mid_y1"] = [xline[0, nx * m // 2]], [xline[-1, nx * m // 2]]
        mids += [xline[0, nx * m // 2], xline[-1, nx * m // 2]]
    if mids:
        sets["edge_midpoints"] = mids
    if nx % 2 == 0 and ny % 2 == 0:
        sets["center"] = [cross[ny // 2, nx // 2]]
    return Mesh(dim=3, kinds=("r", "r_x", "r_y"), coords=coords,
                blocks=[ElementBlock("cable", xel, ("r", "r_x"), np.full(len(xel), hx)),
                        ElementBlock("cable", yel, ("r", "r_y"), np.full(len(yel), hy))],
                node_sets=sets)
