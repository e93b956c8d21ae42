"""Load a scenario TOML file, validate it strictly, and build the model.

Top-level tables
----------------
``[scenario]``   name, description
``[model]``      dim (2 or 3)
``[materials.NAME]``  E [Pa], rho [kg/m^3], nu (default 0.3)
``[[bodies]]``   name, type (``plate``; line types once their builders exist), material,
                 geometry and mesh keys of the type
``[[constraints]]``  type = pin | clamp | simple_support | fix; body; nodes (a node-set name or
                 a list of node numbers of the body); for ``fix``: kinds, components.
                 ``simple_support`` fixes ``r`` and, on plates and nets, the gradient along
                 the supported edge(s) (:func:`simple_support`)
``[loads]``      gravity = [gx, gy, gz]; ``[[loads.nodal]]`` body, nodes, force, moment, kind
                 (the gradient the moment acts through; ``"section"`` on a 24-DOF beam:
                 ``Model.add_section_moment``);
                 ``[[loads.pressure]]`` body, p
``[static]``     n_steps, tol
``[modal]``      n_modes
Further sections (``dynamics``, ``reduction``, ...) are registered by the modules that
handle them in :data:`SECTIONS`.
"""
from __future__ import annotations

import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError, ScenarioError
from ..materials import Material
from ..model import Body, Model
from .memory import check_body_memory
from .schema import Table, all_positive, at_least, positive

#: section name -> parser(Table) -> dict ; extend to add sections
SECTIONS: dict[str, Callable[[Table], dict]] = {}
#: name -> parser(list[Table]) -> list ; top-level arrays of tables (``[[name]]``), e.g. the
#: ``[[latches]]`` of :mod:`ancflex.scenarios.dynamics`; absent arrays give an empty list
ARRAY_SECTIONS: dict[str, Callable[[list[Table]], list]] = {}
#: functions ``hook(scenario, model)`` run by :func:`build_model` after bodies and constraints
MODEL_HOOKS: list[Callable] = []
#: body type -> builder(Table, model dim) -> (Mesh, family params dict)
BODY_TYPES: dict[str, Callable[[Table, int], tuple[Any, dict]]] = {}


@dataclass
class Scenario:
    """A validated scenario: plain data, built into a model by :func:`build_model`."""

    path: Path | None
    name: str
    description: str
    dim: int
    materials: dict[str, Material]
    bodies: list[dict]
    constraints: list[dict]
    loads: dict
    sections: dict[str, dict] = field(default_factory=dict)
    #: the file's text (stored in results files so a run can be read without the file)
    text: str | None = None

    def __getattr__(self, name: str):
        sections = self.__dict__.get("sections", {})
        if name in sections:
            return sections[name]
        raise AttributeError(name)


def section(name: str):
    """Decorator registering a parser for a top-level table."""
    def deco(fn):
        SECTIONS[name] = fn
        return fn
    return deco


def array_section(name: str):
    """Decorator registering a parser for a top-level array of tables ``[[name]]``."""
    def deco(fn):
        ARRAY_SECTIONS[name] = fn
        return fn
    return deco


def body_type(name: str):
    def deco(fn):
        BODY_TYPES[name] = fn
        return fn
    return deco


@section("static")
def _static(t: Table) -> dict:
    return {"n_steps": t.get("n_steps", int, 10, check=at_least(1)),
            "tol": t.get("tol", float, 1e-10, check=positive)}


@section("modal")
def _modal(t: Table) -> dict:
    return {"n_modes": t.get("n_modes", int, 10, check=at_least(1))}


@body_type("plate")
def _plate(t: Table, dim: int):
    from ..mesh.plate import rectangular_plate
    if dim != 3:
        raise ScenarioError(t.key("type"), "plates need a 3D model ([model] dim = 3)")
    size = t.get("size", ("vector", 2), check=all_positive)
    mesh = t.get("mesh", ("ints", 2), check=lambda v: None if min(v) >= 1 else "needs >= 1 element per side")
    origin = t.get("origin", ("vector", 3), [0.0, 0.0, 0.0])
    e1 = t.get("e1", ("vector", 3), [1.0, 0.0, 0.0])
    e2 = t.get("e2", ("vector", 3), [0.0, 1.0, 0.0])
    params = {"thickness": t.get("thickness", float, check=positive),
              "quadrature": t.get("quadrature", int, 7, check=at_least(1))}
    nq = params["quadrature"]
    check_body_memory(t.key("mesh"), t.key("quadrature"), "plate", mesh[0] * mesh[1], nq * nq, nq)
    try:
        m = rectangular_plate(size[0], size[1], mesh[0], mesh[1], origin=origin, e1=e1, e2=e2)
    except InputError as exc:
        raise ScenarioError(t.path, str(exc)) from exc
    return m, params


def load_scenario(path: str | Path, overrides=None) -> Scenario:
    """Read and validate a scenario file; every error names the TOML key.

    ``overrides``: ``['materials.soft.E=1.2e5', 'bodies[0].mesh=[4,4]']`` or a mapping
    ``{key: value}``, set before validation (:mod:`ancflex.scenarios.overrides`)."""
    path = Path(path)
    if not path.exists():
        raise ScenarioError("", f"scenario file '{path}' does not exist")
    if path.is_dir():
        raise ScenarioError("", f"'{path}' is a directory; give a scenario .toml file")
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError("", f"{path} is not a UTF-8 text file (byte 0x{raw[exc.start]:02x} at "
                                f"offset {exc.start}): a scenario is a TOML text file, saved as "
                                f"UTF-8") from None
    return load_scenario_text(text, path, overrides)


def load_scenario_text(text: str, path: str | Path | None = None, overrides=None) -> Scenario:
    """Validate a scenario given as TOML text (``path`` only names it in messages), e.g. the
    ``scenario_text`` stored in a results file; ``overrides`` as for :func:`load_scenario`."""
    where = str(path) if path is not None else "the scenario text"
    if "\x00" in text:
        raise ScenarioError("", f"{where} contains NUL bytes: it looks like a binary file, not a "
                                f"TOML scenario")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError("", f"{where} is not valid TOML: {exc}") from exc
    sc = parse_scenario(data, overrides)
    sc.path = Path(path) if path is not None else None
    sc.text = text
    return sc


def parse_scenario(data: dict, overrides=None) -> Scenario:
    """Validate TOML ``data`` (with ``overrides`` applied first) into a :class:`Scenario`."""
    if not overrides:
        return _parse_scenario(data)
    from .overrides import apply_overrides, format_key, parse_overrides
    items = parse_overrides(overrides)
    data = apply_overrides(data, items)
    try:
        return _parse_scenario(data)
    except ScenarioError as exc:
        keys = [format_key(p) for p, _ in items]
        hit = [k for k in keys if exc.key and (exc.key == k or exc.key.startswith((k + ".", k + "["))
                                               or k.startswith((exc.key + ".", exc.key + "[")))]
        if hit:
            exc.args = (f"{exc.args[0]} (set by the override {hit[-1]}=...)",)
        raise


def _parse_scenario(data: dict) -> Scenario:
    root = Table(data, "")
    meta = root.sub("scenario")
    name, desc = "scenario", ""
    if meta is not None:
        name = meta.get("name", str, name)
        desc = meta.get("description", str, "")
        meta.finish()
    mt = root.sub("model")
    dim = 3
    if mt is not None:
        dim = mt.get("dim", int, 3, choices=(2, 3))
        mt.finish()
    mats = {}
    mtab = root.sub("materials", required=True)
    for mname in list(mtab.data):
        sub = mtab.sub(mname)
        E = sub.get("E", float, check=lambda v: None if v > 0 else
                    f"Young's modulus must be positive [Pa], got {v}")
        rho = sub.get("rho", float, check=lambda v: None if v > 0 else
                      f"density must be positive [kg/m^3], got {v}")
        nu = sub.get("nu", float, 0.3, check=lambda v: None if -1.0 < v < 0.5 else
                     f"Poisson's ratio must lie in (-1, 0.5), got {v}")
        mats[mname] = Material(E=E, rho=rho, nu=nu)
        sub.finish()
    mtab.finish()
    bodies = []
    for bt in root.array_of_tables("bodies"):
        btype = bt.get("type", str, choices=tuple(BODY_TYPES))
        bname = bt.get("name", str, f"body{len(bodies)}")
        if any(b["name"] == bname for b in bodies):
            raise ScenarioError(bt.key("name"), f"two bodies are named '{bname}'")
        mat = bt.get("material", str)
        if mat not in mats:
            raise ScenarioError(bt.key("material"), f"unknown material '{mat}'; defined: {', '.join(mats)}")
        mesh, params = BODY_TYPES[btype](bt, dim)
        bt.finish()
        bodies.append({"name": bname, "type": btype, "material": mat, "mesh": mesh, "params": params,
                       "key": bt.path})
    if not bodies:
        raise ScenarioError("bodies", "a scenario needs at least one [[bodies]] entry")
    names = {b["name"] for b in bodies}
    constraints = []
    for ct in root.array_of_tables("constraints"):
        c = {"type": ct.get("type", str, choices=("pin", "clamp", "simple_support", "fix")),
             "body": ct.get("body", str, choices=tuple(names)),
             "nodes": ct.get("nodes", Any), "key": ct.path}
        if c["type"] == "fix":
            c["kinds"] = ct.get("kinds", Any, ["r"])
            c["components"] = ct.get("components", ("ints", None), None)
        ct.finish()
        constraints.append(c)
    loads = {"gravity": None, "nodal": [], "pressure": []}
    lt = root.sub("loads")
    if lt is not None:
        loads["gravity"] = lt.get("gravity", ("vector", dim), None)
        for nt in lt.array_of_tables("nodal"):
            loads["nodal"].append({"body": nt.get("body", str, choices=tuple(names)),
                                   "nodes": nt.get("nodes", Any),
                                   "force": nt.get("force", ("vector", dim), None),
                                   "moment": nt.get("moment", Any, None),
                                   "kind": nt.get("kind", str, "r_x"), "key": nt.path})
            nt.finish()
        for pt in lt.array_of_tables("pressure"):
            loads["pressure"].append({"body": pt.get("body", str, choices=tuple(names)),
                                      "p": pt.get("p", float), "key": pt.path})
            pt.finish()
        lt.finish()
    sections = {}
    for sname, parser in SECTIONS.items():
        st = root.sub(sname)
        if st is not None:
            sections[sname] = parser(st)
            st.finish()
        else:
            sections[sname] = parser(Table({}, sname))
    for sname, parser in ARRAY_SECTIONS.items():
        sections[sname] = parser(root.array_of_tables(sname))
    root.finish()
    return Scenario(None, name, desc, dim, mats, bodies, constraints, loads, sections)


def _nodes(body: Body, spec, key: str) -> np.ndarray:
    if isinstance(spec, str):
        try:
            return body.node_set(spec)
        except InputError as exc:
            raise ScenarioError(key, str(exc)) from exc
    if isinstance(spec, int) and not isinstance(spec, bool):
        spec = [spec]
    if isinstance(spec, list) and all(isinstance(i, int) and not isinstance(i, bool) for i in spec) and spec:
        ids = np.asarray(spec)
        if ids.min() < 0 or ids.max() >= body.nodes.size:
            raise ScenarioError(key, f"node numbers must lie in 0..{body.nodes.size - 1}")
        return body.nodes[ids]
    raise ScenarioError(key, f"must be a node-set name or a list of node numbers, got {spec!r}")


#: edge node sets of plates and nets and the gradient that is tangent to each edge
EDGE_TANGENTS = {"edge_x0": "r_y", "edge_x1": "r_y", "edge_y0": "r_x", "edge_y1": "r_x"}


def simple_support(model: Model, body: Body, nodes: np.ndarray, spec, key: str) -> None:
    """A simple support: the positions, and on a surface the gradient along the edge.

    On a line body (cable, beam) it fixes the positions only (a pin).  On a body with edge
    node sets (plates, nets) the supported edge keeps its tangent: ``r`` and ``r_y`` on an
    edge ``x = const``, ``r`` and ``r_x`` on ``y = const``.  For a named edge set that edge is
    meant; for any other selection (``"boundary"``, a node list) each node gets the tangent
    of every edge along which the selection runs (two neighbouring nodes of the edge both
    selected), so a corner of two supported edges keeps both; a selected node on no such
    edge is an error (a point support is a ``pin``).
    """
    kinds = model.node_kinds[int(nodes[0])]
    edges = {k: body.node_sets[k] for k in EDGE_TANGENTS
             if k in body.node_sets and body.node_sets[k].size >= 2}
    if not edges or not {"r_x", "r_y"} <= set(kinds):
        model.fix(nodes, ("r",), name=key)
        return
    if isinstance(spec, str) and spec in EDGE_TANGENTS:
        model.fix(nodes, ("r", EDGE_TANGENTS[spec]), name=key)
        return
    ref = model.reference_coordinates_scalar()
    tangent = {"r_x": set(), "r_y": set()}
    selected = set(int(n) for n in nodes)
    for name, ids in edges.items():
        pos = ref[[model.scalar_index(int(n), "r") for n in ids]]
        order = np.argsort((pos - pos[0]) @ (pos[-1] - pos[0]))   # along the edge
        ids = np.asarray(ids)[order]
        for a, b in zip(ids[:-1], ids[1:]):
            if int(a) in selected and int(b) in selected:
                tangent[EDGE_TANGENTS[name]].update((int(a), int(b)))
    lonely = sorted(selected - tangent["r_x"] - tangent["r_y"])
    if lonely:
        local = np.searchsorted(body.nodes, lonely)
        raise ScenarioError(key + ".nodes", f"simple_support: node(s) {local[:8].tolist()} of body "
                            f"'{body.name}' lie on no supported edge (a simple support runs along "
                            "an edge: select at least two neighbouring edge nodes); use type = "
                            "'pin' for a point support, or type = 'fix' with kinds")
    model.fix(nodes, ("r",), name=key)
    for kind, ids in tangent.items():
        if ids:
            model.fix(np.array(sorted(ids)), (kind,), name=key)


def build_model(sc: Scenario) -> Model:
    """Build the full model a scenario describes."""
    model = Model(sc.dim)
    for b in sc.bodies:
        try:
            model.add_mesh(b["mesh"], material=sc.materials[b["material"]], name=b["name"], **b["params"])
        except InputError as exc:
            raise ScenarioError(b["key"], str(exc)) from exc
        except (OverflowError, FloatingPointError, ZeroDivisionError) as exc:
            raise ScenarioError(b["key"], f"a size, thickness or section value is out of the "
                                f"floating-point range ({exc}): check its magnitude and units "
                                f"(SI: m, kg, Pa)") from None
    for c in sc.constraints:
        body = model.bodies[c["body"]]
        nodes = _nodes(body, c["nodes"], c["key"] + ".nodes")
        try:
            if c["type"] == "pin":
                model.fix(nodes, ("r",), name=c["key"])
            elif c["type"] == "clamp":
                model.fix(nodes, model.node_kinds[nodes[0]], name=c["key"])
            elif c["type"] == "simple_support":
                simple_support(model, body, nodes, c["nodes"], c["key"])
            else:
                kinds = c["kinds"]
                if isinstance(kinds, str):
                    kinds = [kinds]
                model.fix(nodes, tuple(kinds), c["components"], name=c["key"])
        except InputError as exc:
            raise ScenarioError(c["key"], str(exc)) from exc
    for hook in MODEL_HOOKS:          # more bodies (rigid), contacts: before loads size vectors
        hook(sc, model)
    if sc.loads["gravity"] is not None:
        model.set_gravity(sc.loads["gravity"])
    for ld in sc.loads["nodal"]:
        nodes = _nodes(model.bodies[ld["body"]], ld["nodes"], ld["key"] + ".nodes")
        try:
            for n in nodes:
                if ld["force"] is not None:
                    model.add_nodal_force(int(n), ld["force"])
                if ld["moment"] is not None and ld["kind"] == "section":   # 24-DOF beam node
                    model.add_section_moment(int(n), ld["moment"])
                elif ld["moment"] is not None:
                    model.add_nodal_moment(int(n), ld["moment"], ld["kind"])
        except InputError as exc:
            raise ScenarioError(ld["key"], str(exc)) from exc
    for pr in sc.loads["pressure"]:
        model.add_pressure(pr["body"], pr["p"])
    return model
