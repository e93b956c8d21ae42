"""Scenario body types for line bodies: ``cable`` (2D or 3D), ``beam3d`` and ``net``.

Keys (every one checked, unknown keys rejected):

``type = "cable"``
    ``length`` [m], ``elements``, ``start`` (default origin), ``direction`` (default +x; any
    non-zero vector, normalised), the section (below), ``mean_axial_strain`` (default
    false), ``quadrature`` (Gauss points for the axial energy, default 5: exact),
    ``strain`` (``"green"``, default, or ``"engineering"``: ``|r_x| - |r0_x|``),
    ``curvature`` (``"linear"``, default: ``r_xx``, or ``"exact"``: the material curvature
    ``(r_x x r_xx) / |r_x|^2`` of Exudyn's ANCFCable2D; spatial cables only on straight
    lines) and, with ``curvature = "exact"`` only, ``bending_quadrature`` (default 3); see
    :class:`ancflex.elements.cable.ExactCable` and docs/cable.md for which to use when.
``type = "beam3d"`` (3D models)
    ``length``, ``elements``, ``start``, ``direction``, ``y_axis`` (the section's y axis,
    made normal to the line; default global y, or z for a line along y), ``section`` (a
    table, required: the torsion constant needs a shape), ``quadrature``, ``poisson``
    (``"decoupled"``/``"coupled"``), ``shear_interpolation`` (``"linear"``/``"hermite"``),
    ``section_strain`` (``"nodal"``/``"interpolated"``).
``type = "net"`` (3D models)
    ``size = [Lx, Ly]``, ``meshes = [nx, ny]``, ``elements_per_cell`` (default 1),
    ``origin``, ``e1``, ``e2``, the section, ``mean_axial_strain``, ``quadrature``,
    ``strain``, ``curvature``, ``bending_quadrature`` (as for a cable).  With
    ``elements_per_cell > 1`` the interior nodes of the cables carry one unused gradient:
    fix them (``[[constraints]] type = "fix", nodes = "unused_r_y", kinds = ["r_y"]`` and
    the same for ``unused_r_x``), see :func:`ancflex.mesh.lines.net`.

The section of a cable or net is either ``section = {shape = "rectangle", b = .., h = ..}``
(``b`` along the section's y axis, ``h`` along z), ``section = {shape = "circle", d = ..}``,
or ``area`` [m^2] and ``inertia`` [m^4] (bending; a spatial cable has one bending stiffness,
so a 3D cable's rectangle must be square).
"""
from __future__ import annotations

import math

import numpy as np

from ..elements.cable import CURVATURES, STRAINS, Section
from ..errors import InputError, ScenarioError
from ..mesh.lines import net, straight_line
from .loader import body_type
from .memory import check_body_memory
from .schema import Table, all_positive, at_least, non_negative, positive

_SHAPES = ("rectangle", "circle")


def _section_table(t: Table) -> Section:
    st = t.sub("section", required=True)
    shape = st.get("shape", str, choices=_SHAPES)
    if shape == "rectangle":
        sec = Section.rectangle(st.get("b", float, check=positive), st.get("h", float, check=positive))
    else:
        sec = Section.circle(st.get("d", float, check=positive))
    st.finish()
    return sec


def _cable_section(t: Table, dim: int) -> dict:
    """``section=`` or ``area=``/``inertia=`` for the cable family."""
    has_sec = "section" in t.data
    has_ai = "area" in t.data or "inertia" in t.data
    if has_sec and has_ai:
        raise ScenarioError(t.key("section"), "give either a section table or area and inertia, not both")
    if has_sec:
        sec = _section_table(t)
        if dim == 3 and not math.isclose(sec.Iy, sec.Iz, rel_tol=1e-12):
            raise ScenarioError(t.key("section"), "a spatial cable has one bending stiffness: use a "
                                "circle or a square, or give area and inertia")
        return {"section": sec}
    if not has_ai:
        raise ScenarioError(t.key("section"), "is required (or give area and inertia)")
    return {"area": t.get("area", float, check=positive),
            "inertia": t.get("inertia", float, check=non_negative)}


def _line_geometry(t: Table, dim: int):
    length = t.get("length", float, check=positive)
    elements = t.get("elements", int, check=at_least(1))
    start = np.asarray(t.get("start", ("vector", dim), [0.0] * dim))
    direction = np.asarray(t.get("direction", ("vector", dim), [1.0] + [0.0] * (dim - 1)))
    n = float(np.linalg.norm(direction))
    if not n > 0.0:
        raise ScenarioError(t.key("direction"), "must be a non-zero vector")
    return start, start + length * direction / n, elements


def _mesh(t: Table, fn, *args, **kw):
    try:
        return fn(*args, **kw)
    except ScenarioError:
        raise
    except InputError as exc:
        raise ScenarioError(t.path, str(exc)) from exc


def _cable_formulation(t: Table, params: dict) -> dict:
    """``mean_axial_strain``, ``quadrature``, ``strain``, ``curvature``, ``bending_quadrature``."""
    params["mean_axial_strain"] = t.get("mean_axial_strain", bool, False)
    params["quadrature"] = t.get("quadrature", int, 5, check=at_least(1))
    params["strain"] = t.get("strain", str, "green", choices=STRAINS)
    params["curvature"] = t.get("curvature", str, "linear", choices=CURVATURES)
    if "bending_quadrature" in t.data:
        if params["curvature"] != "exact":
            raise ScenarioError(t.key("bending_quadrature"), "is only used with curvature = "
                                "'exact' (the linear curvature is integrated exactly); remove it")
        params["bending_quadrature"] = t.get("bending_quadrature", int, check=at_least(1))
    return params


@body_type("cable")
def _cable(t: Table, dim: int):
    start, end, nel = _line_geometry(t, dim)
    params = _cable_formulation(t, _cable_section(t, dim))
    nq = params["quadrature"]
    check_body_memory(t.key("elements"), t.key("quadrature"), "cable", nel, nq, nq)
    return _mesh(t, straight_line, start, end, nel, family="cable"), params


@body_type("beam3d")
def _beam3d(t: Table, dim: int):
    if dim != 3:
        raise ScenarioError(t.key("type"), "beam3d needs a 3D model ([model] dim = 3)")
    start, end, nel = _line_geometry(t, dim)
    y_axis = t.get("y_axis", ("vector", 3), None)
    params = {"section": _section_table(t),
              "quadrature": t.get("quadrature", int, 5, check=at_least(1)),
              "poisson": t.get("poisson", str, "decoupled", choices=("decoupled", "coupled")),
              "shear_interpolation": t.get("shear_interpolation", str, "linear",
                                           choices=("linear", "hermite")),
              "section_strain": t.get("section_strain", str, "nodal",
                                      choices=("nodal", "interpolated"))}
    nq = params["quadrature"]
    check_body_memory(t.key("elements"), t.key("quadrature"), "beam3d", nel, nq, nq)
    return _mesh(t, straight_line, start, end, nel, family="beam3d", y_axis=y_axis), params


@body_type("net")
def _net(t: Table, dim: int):
    if dim != 3:
        raise ScenarioError(t.key("type"), "a net needs a 3D model ([model] dim = 3)")
    size = t.get("size", ("vector", 2), check=all_positive)
    meshes = t.get("meshes", ("ints", 2), check=lambda v: None if min(v) >= 1 else "needs >= 1 mesh per side")
    epc = t.get("elements_per_cell", int, 1, check=at_least(1))
    origin = t.get("origin", ("vector", 3), [0.0, 0.0, 0.0])
    e1 = t.get("e1", ("vector", 3), [1.0, 0.0, 0.0])
    e2 = t.get("e2", ("vector", 3), [0.0, 1.0, 0.0])
    params = _cable_formulation(t, _cable_section(t, 3))
    nx, ny = meshes
    nq = params["quadrature"]
    check_body_memory(t.key("meshes"), t.key("quadrature"), "cable",
                      (nx * (ny + 1) + ny * (nx + 1)) * epc, nq, nq)
    mesh = _mesh(t, net, size[0], size[1], meshes[0], meshes[1], elements_per_cell=epc,
                 origin=origin, e1=e1, e2=e2)
    return mesh, params
