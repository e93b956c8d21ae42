"""Scenario table ``[reduction]``: run any scenario as a Craig-Bampton reduced model.

:func:`build_system` turns a model built from a scenario into the system the solvers get:
the :class:`~ancflex.reduction.ReducedModel` that the ``[reduction]`` table describes, or the
model itself when there is no table (or ``enabled = false``).  ``ancflex run``, ``modes``,
``static`` and ``check`` use it; :func:`~ancflex.scenarios.build_run` puts it in
``Run.system``::

    sc = load_scenario("examples/falling_plate_reduced.toml")
    run = build_run(sc)                       # run.model: 108 coordinates, run.system: 33
    sol = simulate(run.system, run.t_span, run.h, events=run.events, **run.options)
    q = run.system.expand(sol.q)              # full coordinates

Keys (every one optional; see ``docs/reduction.md``, section "Scenarios")
-------------------------------------------------------------------------
``enabled``         true (default when the table is present) | false: build the full model
``boundary``        node-set names and/or node numbers of the body (a list, used for every
                    reduced body), or a table ``{body = [...], ...}`` per body; default:
                    every node a constraint, latch, drive, load or point mass touches
``extra_boundary``  same form, added to the boundary
``modes``           fixed-interface modes per body: a count >= 0 or ``"all"`` (default 3)
``max_frequency``   keep only modes below this [Hz]
``tensors``         true (default): exact precomputed reduced tensors of the Green-Lagrange
                    force (``ReducedModel.precompute_tensors``); false: full evaluation, projected
``enrich``          list of tables ``{type = "load_ritz"}``, ``{type = "tangent_modes", n = 4}``,
                    ``{type = "modal_derivatives"}``, ``{type = "pod", snapshots =
                    "full_run/results.h5", energy = 0.999, n_vectors = 6}``
``bodies``          names of the bodies to reduce (default all; the others stay full)
``basis``           "kronecker" (default: ``T = T_s ⊗ I``) | "vector": the constraint modes of
                    the boundary plus vector enrichments (``ancflex.reduction.vector``)
``vector``          (basis = "vector") list of tables ``{type = "pod", snapshots = ["a.h5",
                    "b/results.h5"], energy = 0.9999, n_vectors = 36, every = 1}``,
                    ``{type = "tangent_modes", n = 6}``, ``{type = "nonlinear_ritz", scales =
                    [0.5, 1.0, 2.0], max_vectors = 6}``
``hyper_reduction`` (basis = "vector") "none" (default: projected full evaluation) | "ecsw"
``ecsw``            table ``{snapshots = [...], tol = 1e-3, max_elements = n}``: ECSW training
                    (snapshots default: those of the vector POD)
``indicator``       true (default) | false: the error indicator on ``ancflex run``
``indicator_every`` check every N accepted steps (default 10)
``indicator_threshold``  warn above this relative position error (default 0.05)
``indicator_length``     length scale of the relative error [m] (default: body size)
``indicator_mode``  "reference" (default) | "linear" | "positive" | "absolute" | "drift"
``indicator_calibration``  JSON file of an IndicatorCalibration (fitted on other runs; optional)
``adapt``           (basis = "vector") table ``{every = 40, max_dof = 60, method = "residual",
                    time_scale, correct = "none", indicator_mode = "absolute", indicator_every,
                    rtol = 1e-6, drop = "energy", energy_tol, stable_only = false}``: adapt
                    the basis during ``ancflex run`` from the full residual
                    (``ancflex.reduction.adaptive``, docs/reduction.md 7.6); the adaptations
                    go to ``/reduction/adaptations`` of results.h5

An empty ``[reduction]`` table counts as absent (as an empty ``[dynamics]`` does): write at
least one key (``enabled = true`` for all defaults).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import AncflexError, InputError, ScenarioError
from .loader import Scenario, section
from .schema import Table, at_least, positive

#: ``reduce()``'s default number of fixed-interface modes
DEFAULT_MODES = 3

_ENRICH_TYPES = ("load_ritz", "tangent_modes", "modal_derivatives", "pod")
_VECTOR_TYPES = ("pod", "tangent_modes", "nonlinear_ritz")


# --------------------------------------------------------------------------- parsing
def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _node_list(value, key: str) -> list:
    if isinstance(value, str) or _is_int(value):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(x, str) or _is_int(x) for x in value):
        raise ScenarioError(key, "must be a list of node-set names and/or node numbers (or a "
                            f"table of such lists per body), got {value!r}")
    for i, x in enumerate(value):
        if _is_int(x) and x < 0:
            raise ScenarioError(f"{key}[{i}]", f"node numbers must be >= 0, got {x}")
    return value


def _node_spec(t: Table, name: str):
    """None, a list (every reduced body) or ``{body: list}``."""
    value = t.get(name, Any, None)
    if value is None:
        return None
    if isinstance(value, dict):
        return {b: _node_list(v, f"{t.key(name)}.{b}") for b, v in value.items()}
    return _node_list(value, t.key(name))


def _modes(t: Table):
    value = t.get("modes", Any, DEFAULT_MODES)
    if value == "all" or (_is_int(value) and value >= 0):
        return value
    raise ScenarioError(t.key("modes"), f"must be a count >= 0 or \"all\", got {value!r}")


def _optional_count(t: Table, name: str, least: int):
    return t.get(name, int, None, check=at_least(least))


def _enrichment(t: Table) -> dict:
    kind = t.get("type", str, choices=_ENRICH_TYPES)
    e: dict = {"type": kind, "key": t.path}
    if kind == "load_ritz":
        e["gravity"] = t.get("gravity", bool, True)
        e["loads"] = t.get("loads", bool, True)
        e["max_vectors"] = _optional_count(t, "max_vectors", 0)
    elif kind == "tangent_modes":
        e["n"] = t.get("n", int, check=at_least(1))
        e["max_vectors"] = _optional_count(t, "max_vectors", 0)
    elif kind == "modal_derivatives":
        e["modes"] = _optional_count(t, "modes", 1)
        e["max_vectors"] = _optional_count(t, "max_vectors", 0)
        e["step"] = t.get("step", float, 1e-2, check=positive)
    else:
        e["snapshots"] = t.get("snapshots", str)
        e["energy"] = t.get("energy", float, None,
                            check=lambda v: None if 0.0 < v <= 1.0 else f"must lie in (0, 1], got {v}")
        e["n_vectors"] = _optional_count(t, "n_vectors", 1)
    t.finish()
    return e


def _paths(t: Table, name: str, required: bool = True):
    value = t.get(name, Any) if required else t.get(name, Any, None)
    if value is None:
        return None
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value or not all(isinstance(x, str) for x in value):
        raise ScenarioError(t.key(name), "must be a file name or a non-empty list of file names "
                            f"(HDF5 snapshot sets or results.h5 of full runs), got {value!r}")
    return value


def _fraction(v):
    return None if 0.0 < v <= 1.0 else f"must lie in (0, 1], got {v}"


def _vector_item(t: Table) -> dict:
    kind = t.get("type", str, choices=_VECTOR_TYPES)
    e: dict = {"type": kind, "key": t.path}
    if kind == "pod":
        e["snapshots"] = _paths(t, "snapshots")
        e["energy"] = t.get("energy", float, None, check=_fraction)
        e["n_vectors"] = _optional_count(t, "n_vectors", 1)
        e["every"] = t.get("every", int, 1, check=at_least(1))
    elif kind == "tangent_modes":
        e["n"] = t.get("n", int, check=at_least(1))
        e["max_vectors"] = _optional_count(t, "max_vectors", 0)
    else:
        scales = t.get("scales", Any, [0.5, 1.0, 2.0])
        if (not isinstance(scales, list) or not scales
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in scales)):
            raise ScenarioError(t.key("scales"), f"must be a non-empty list of numbers, got {scales!r}")
        e["scales"] = [float(x) for x in scales]
        e["max_vectors"] = _optional_count(t, "max_vectors", 0)
    t.finish()
    return e


_ADAPT_METHODS = ("residual", "newton", "indicator")
_INDICATOR_MODES = ("reference", "linear", "positive", "absolute", "drift")


def _adapt(t: Table | None):
    """``[reduction.adapt]``: the options of :class:`~ancflex.reduction.adaptive.AdaptiveBasis`."""
    if t is None:
        return None
    if not isinstance(t.data, dict):
        raise ScenarioError(t.path, "must be a table, e.g. adapt = {every = 40, max_dof = 60, "
                            f'method = "residual"}}, got {t.data!r}')
    out = {"every": t.get("every", int, 40, check=at_least(1)),
           "max_dof": t.get("max_dof", int, None, check=at_least(1)),
           "method": t.get("method", str, "residual", choices=_ADAPT_METHODS),
           "time_scale": t.get("time_scale", float, None, check=positive),
           "correct": t.get("correct", str, "none", choices=("none", "position", "state")),
           "indicator_mode": t.get("indicator_mode", str, "absolute", choices=_INDICATOR_MODES),
           "indicator_every": t.get("indicator_every", int, None, check=at_least(1)),
           "rtol": t.get("rtol", float, 1e-6,
                         check=lambda v: None if 0.0 < v < 1.0 else f"must lie in (0, 1), got {v}"),
           "drop": t.get("drop", str, "energy", choices=("energy", "adaptive")),
           "energy_tol": t.get("energy_tol", float, None, check=positive),
           "stable_only": t.get("stable_only", bool, False),
           "key": t.path}
    t.finish()
    key = t.path
    if out["time_scale"] is not None and out["method"] != "residual":
        raise ScenarioError(f"{key}.time_scale", 'applies to method = "residual" only')
    if out["correct"] != "none" and out["method"] == "residual":
        raise ScenarioError(f"{key}.correct", 'applies to method = "newton" or "indicator" only')
    if "indicator_mode" in t.data and out["method"] != "indicator":
        raise ScenarioError(f"{key}.indicator_mode", 'applies to method = "indicator" only')
    if out["energy_tol"] is not None and out["correct"] == "none":
        raise ScenarioError(f"{key}.energy_tol", 'guards a state correction: set correct = '
                            '"state" or "position" too')
    if out["stable_only"] and out["correct"] == "none":
        raise ScenarioError(f"{key}.stable_only", 'gates a state correction: set correct = '
                            '"state" or "position" too')
    ie = out["indicator_every"]
    if ie is not None and (out["method"] != "indicator" or out["every"] % ie):
        raise ScenarioError(f"{key}.indicator_every", 'applies to method = "indicator" and must '
                            f"divide every ({out['every']}), got {ie}")
    return out


def _ecsw(t: Table | None) -> dict:
    if t is None:
        return {"snapshots": None, "tol": 1e-3, "max_elements": None, "key": None}
    out = {"snapshots": _paths(t, "snapshots", required=False),
           "tol": t.get("tol", float, 1e-3,
                        check=lambda v: None if 0.0 < v < 1.0 else f"must lie in (0, 1), got {v}"),
           "max_elements": _optional_count(t, "max_elements", 1), "key": t.path}
    t.finish()
    return out


@section("reduction")
def _reduction(t: Table) -> dict:
    if not t.data:
        return {}
    out = {"enabled": t.get("enabled", bool, True),
           "boundary": _node_spec(t, "boundary"),
           "extra_boundary": _node_spec(t, "extra_boundary"),
           "modes": _modes(t),
           "max_frequency": t.get("max_frequency", float, None, check=positive),
           "tensors": t.get("tensors", bool, True),
           "enrich": [_enrichment(e) for e in t.array_of_tables("enrich")],
           "bodies": None, "key": t.path or "reduction",
           "basis": t.get("basis", str, "kronecker", choices=("kronecker", "vector")),
           "vector": [_vector_item(e) for e in t.array_of_tables("vector")],
           "hyper_reduction": t.get("hyper_reduction", str, "none", choices=("none", "ecsw")),
           "ecsw": _ecsw(t.sub("ecsw")),
           "indicator": t.get("indicator", bool, True),
           "indicator_every": t.get("indicator_every", int, 10, check=at_least(1)),
           "indicator_threshold": t.get("indicator_threshold", float, 0.05, check=positive),
           "indicator_length": t.get("indicator_length", float, None, check=positive),
           "indicator_mode": t.get("indicator_mode", str, "reference",
                                   choices=("reference", "linear", "positive", "absolute", "drift")),
           "indicator_calibration": t.get("indicator_calibration", str, None),
           "adapt": _adapt(t.sub("adapt"))}
    key = out["key"]
    if out["basis"] == "kronecker":
        for k in ("vector", "hyper_reduction", "ecsw", "adapt"):
            if k in t.data:
                raise ScenarioError(f"{key}.{k}", 'applies to basis = "vector" only; set basis = '
                                    '"vector" or remove it')
    elif "tensors" in t.data:
        raise ScenarioError(f"{key}.tensors", 'precomputed tensors exist for basis = "kronecker" '
                            'only; for a vector basis use hyper_reduction = "ecsw"')
    if out["hyper_reduction"] == "ecsw" and out["ecsw"]["snapshots"] is None:
        pods = [p for e in out["vector"] if e["type"] == "pod" for p in e["snapshots"]]
        if not pods:
            raise ScenarioError(f"{key}.ecsw.snapshots", "ECSW needs training snapshots: give "
                                "them here or through a vector POD")
        out["ecsw"]["snapshots"] = pods
    bodies = t.get("bodies", Any, None)
    if bodies is not None:
        if isinstance(bodies, str):
            bodies = [bodies]
        if not isinstance(bodies, list) or not bodies or not all(isinstance(b, str) for b in bodies):
            raise ScenarioError(t.key("bodies"), f"must be a non-empty list of body names, got {bodies!r}")
        out["bodies"] = bodies
    return out


# --------------------------------------------------------------------------- building
def reduction_options(sc: Scenario) -> dict:
    """The parsed ``[reduction]`` table, ``{}`` when there is none or it is disabled."""
    opts = sc.sections.get("reduction") or {}
    return opts if opts.get("enabled") else {}


def _body_nodes(body, spec: list, key: str) -> np.ndarray:
    """Global node ids of a body from node-set names and body-local node numbers."""
    out = []
    for i, it in enumerate(spec):
        if isinstance(it, str):
            if it not in body.node_sets:
                raise ScenarioError(key, f"body '{body.name}' has no node set '{it}'; it has: "
                                    f"{', '.join(sorted(body.node_sets))}")
            out.append(np.asarray(body.node_sets[it], dtype=int))
        else:
            if it >= body.nodes.size:
                raise ScenarioError(f"{key}[{i}]", f"node number {it} out of range: body "
                                    f"'{body.name}' has nodes 0..{body.nodes.size - 1}")
            out.append(np.asarray(body.nodes[[it]], dtype=int))
    return np.unique(np.concatenate(out)) if out else np.zeros(0, dtype=int)


def _per_body(spec, name: str, body, key: str):
    if spec is None:
        return None
    if isinstance(spec, dict):
        if name not in spec:
            return None
        return _body_nodes(body, spec[name], f"{key}.{name}")
    return _body_nodes(body, spec, key)


def _load_snapshots(sc: Scenario, e: dict, model) -> np.ndarray:
    import h5py
    key = e["key"] + ".snapshots"
    path = Path(e["snapshots"])
    if not path.is_absolute() and sc.path is not None:
        path = Path(sc.path).parent / path
    if not path.exists():
        raise ScenarioError(key, f"snapshot file '{path}' does not exist (give the results.h5 "
                            "of a previous full run; relative paths are from the scenario file)")
    try:
        with h5py.File(path, "r") as f:
            Q = np.asarray(f["q"][()], dtype=float)
    except (OSError, KeyError) as exc:
        raise ScenarioError(key, f"cannot read the dataset 'q' of '{path}': {exc}") from exc
    if Q.ndim != 2 or Q.shape[1] != model.ndof:
        raise ScenarioError(key, f"the snapshots in '{path}' have shape {Q.shape}; this model "
                            f"has {model.ndof} coordinates (use the results of a run of the same "
                            "model)")
    return Q


def _enrichment_objects(sc: Scenario, items: list[dict], model) -> list:
    from ..reduction import POD, LoadRitz, ModalDerivatives, TangentModes
    out = []
    for e in items:
        try:
            if e["type"] == "load_ritz":
                out.append(LoadRitz(gravity=e["gravity"], loads=e["loads"],
                                    max_vectors=e["max_vectors"]))
            elif e["type"] == "tangent_modes":
                out.append(TangentModes(e["n"], max_vectors=e["max_vectors"]))
            elif e["type"] == "modal_derivatives":
                out.append(ModalDerivatives(modes=e["modes"], max_vectors=e["max_vectors"],
                                            step=e["step"]))
            else:
                out.append(POD(_load_snapshots(sc, e, model), energy=e["energy"],
                               n_vectors=e["n_vectors"]))
        except ScenarioError:
            raise
        except InputError as exc:
            raise ScenarioError(e["key"], str(exc)) from exc
    return out


def _resolve(sc: Scenario, p: str, key: str) -> Path:
    path = Path(p)
    if not path.is_absolute() and sc.path is not None:
        path = Path(sc.path).parent / path
    if not path.exists():
        raise ScenarioError(key, f"snapshot file '{path}' does not exist (an HDF5 snapshot set or "
                            "the results.h5 of a full run; relative paths are from the scenario file)")
    return path


def _build_vector(sc: Scenario, opts: dict, model, boundary, extra):
    from ..reduction.vector import NonlinearRitz, VectorPOD, VectorTangentModes, reduce_vector
    vec = []
    for e in opts["vector"]:
        try:
            if e["type"] == "pod":
                files = [_resolve(sc, p, e["key"] + ".snapshots") for p in e["snapshots"]]
                vec.append(VectorPOD(files, energy=e["energy"], n_vectors=e["n_vectors"],
                                     every=e["every"]))
            elif e["type"] == "tangent_modes":
                vec.append(VectorTangentModes(e["n"], max_vectors=e["max_vectors"]))
            else:
                vec.append(NonlinearRitz(scales=e["scales"], max_vectors=e["max_vectors"]))
        except InputError as exc:
            raise ScenarioError(e["key"], str(exc)) from exc
    key = opts["key"]
    try:
        red = reduce_vector(model, boundary=boundary, modes=opts["modes"], vector=vec,
                            max_frequency=opts["max_frequency"], extra_boundary=extra,
                            bodies=opts["bodies"])
    except InputError as exc:
        raise ScenarioError(key, str(exc)) from exc
    except AncflexError as exc:
        raise ScenarioError(key + ".boundary", str(exc)) from exc
    if opts["hyper_reduction"] == "ecsw":
        ek = (opts["ecsw"]["key"] or key + ".ecsw") + ".snapshots"
        files = [_resolve(sc, p, ek) for p in opts["ecsw"]["snapshots"]]
        try:
            red.hyper_reduce(files, tol=opts["ecsw"]["tol"], max_elements=opts["ecsw"]["max_elements"])
        except InputError as exc:
            raise ScenarioError(ek, str(exc)) from exc
    return red


def make_indicator(sc: Scenario, system):
    """The error indicator the ``[reduction]`` table asks for (``None``: none, or full model)."""
    opts = reduction_options(sc)
    if not opts or not opts.get("indicator", False) or not is_reduced(system):
        return None
    from ..reduction.indicator import ErrorIndicator, IndicatorCalibration
    cal = None
    if opts.get("indicator_calibration"):
        import json
        p = Path(opts["indicator_calibration"])
        if not p.is_absolute() and getattr(sc, "path", None):
            p = Path(sc.path).parent / p
        try:
            cal = IndicatorCalibration.from_dict(json.loads(p.read_text()))
        except (OSError, ValueError, KeyError, InputError) as exc:
            raise ScenarioError(f"{opts['key']}.indicator_calibration",
                                f"cannot read the calibration {str(p)!r} ({exc}); give a JSON file "
                                "written from IndicatorCalibration.to_dict()") from exc
    return ErrorIndicator(system, every=opts["indicator_every"],
                          threshold=opts["indicator_threshold"], length=opts["indicator_length"],
                          mode=opts["indicator_mode"], calibration=cal)


def make_adaptive(sc: Scenario, system):
    """The :class:`~ancflex.reduction.adaptive.AdaptiveBasis` of ``[reduction] adapt`` (None:
    no adaptation). ``max_dof`` defaults to the starting basis' size (replacement only)."""
    opts = reduction_options(sc)
    a = opts.get("adapt") if opts else None
    if not a or not is_reduced(system):
        return None
    from ..reduction.adaptive import AdaptiveBasis, _column_groups
    max_dof = a["max_dof"] if a["max_dof"] is not None else system.ndof
    fixed, _ = _column_groups(system)
    if max_dof < fixed.size + 1:
        raise ScenarioError(f"{a['key']}.max_dof", f"is {max_dof}: it must hold the {fixed.size} "
                            "boundary and Kronecker coordinates plus one adaptive direction")
    if max_dof < system.ndof:
        raise ScenarioError(f"{a['key']}.max_dof", f"is {max_dof}, but the starting basis already "
                            f"has {system.ndof} coordinates; raise it or make the basis smaller")
    try:
        return AdaptiveBasis(every=a["every"], max_dof=max_dof, method=a["method"],
                             time_scale=a["time_scale"], correct=a["correct"],
                             indicator_mode=a["indicator_mode"], indicator_every=a["indicator_every"],
                             rtol=a["rtol"], drop=a["drop"], energy_tol=a["energy_tol"],
                             stable_only=a["stable_only"])
    except InputError as exc:
        raise ScenarioError(a["key"], str(exc)) from exc


def build_system(sc: Scenario, model):
    """The system the solvers get: ``model`` itself without an (enabled) ``[reduction]``
    table, else its reduced model (with precomputed tensors unless ``tensors = false``).

    Build the model completely first (latches, drives, damping, drag: ``build_run`` calls this
    at its end), because the default boundary is every node that a constraint or load touches.
    """
    opts = reduction_options(sc)
    if not opts:
        return model
    from ..reduction import reduce
    key = opts["key"]
    model.finalize()
    names = list(model.bodies) if opts["bodies"] is None else opts["bodies"]
    for n in names:
        if n not in model.bodies:
            raise ScenarioError(key + ".bodies", f"unknown body '{n}'; defined: "
                                f"{', '.join(model.bodies)}")
    for what in ("boundary", "extra_boundary"):
        spec = opts[what]
        if isinstance(spec, dict):
            for b in spec:
                if b not in names:
                    raise ScenarioError(f"{key}.{what}.{b}", f"'{b}' is not a reduced body; "
                                        f"reduced: {', '.join(names)}")
    if opts["basis"] == "vector":
        if isinstance(opts["boundary"], dict) or isinstance(opts["extra_boundary"], dict) or len(names) != 1:
            raise ScenarioError(key + ".basis", 'basis = "vector" reduces one body; give "bodies" '
                                "with one name and boundary as a list")
        body = model.bodies[names[0]]
        if opts["enrich"]:
            raise ScenarioError(key + ".enrich", 'scalar enrichments are not combined with basis = '
                                '"vector"; use [[reduction.vector]] items')
        b = _per_body(opts["boundary"], names[0], body, key + ".boundary")
        x = _per_body(opts["extra_boundary"], names[0], body, key + ".extra_boundary")
        opts = dict(opts, bodies=names if opts["bodies"] is not None else None)
        return _build_vector(sc, opts, model, b, x)
    enrich = _enrichment_objects(sc, opts["enrich"], model)
    per = {}
    for n in names:
        body = model.bodies[n]
        o = {"modes": opts["modes"], "max_frequency": opts["max_frequency"], "enrich": enrich}
        b = _per_body(opts["boundary"], n, body, key + ".boundary")
        if b is not None:
            o["boundary"] = b
        x = _per_body(opts["extra_boundary"], n, body, key + ".extra_boundary")
        if x is not None:
            o["extra_boundary"] = x
        per[n] = o
    try:
        red = reduce(model, bodies=per)
    except InputError as exc:
        raise ScenarioError(key, str(exc)) from exc
    except AncflexError as exc:       # a singular interior stiffness: the boundary is too small
        raise ScenarioError(key + ".boundary", str(exc)) from exc
    if opts["tensors"]:
        from ..reduction import TensorMemoryError
        try:
            red.precompute_tensors()
        except TensorMemoryError as exc:
            raise ScenarioError(key + ".tensors", f"{exc}; set tensors = false to evaluate the "
                                "force in full coordinates") from exc
    return red


def is_reduced(system) -> bool:
    """True for a reduced model (it has ``expand`` and its full ``model``)."""
    return hasattr(system, "expand") and hasattr(system, "model")


def describe(system) -> str:
    """``"33 coordinates (reduced from 108: ...)"`` or ``"108 coordinates"``."""
    if not is_reduced(system):
        return f"{system.ndof} coordinates"
    if getattr(system, "basis_kind", "") == "vector":
        s = system.summary().replace("vector reduced model: ", "")
        nl = getattr(system.nonlinear, "summary", None)
        return f"{s}; {nl()}" if nl else s
    parts = []
    for c in system.components:
        if c.reduced:
            parts.append(f"{c.name}: {c.boundary_nodes.size} boundary nodes, {c.n_modes} modes, "
                         f"{c.V.shape[1] - c.n_modes} enrichment vectors")
        else:
            parts.append(f"{c.name}: full")
    return (f"{system.ndof} coordinates (Craig-Bampton reduced from {system.model.ndof}; "
            + "; ".join(parts) + ")")


# --------------------------------------------------------------------------- events
def reduced_event(ev, red):
    """The event ``ev`` (written for full states) for a run of the reduced model ``red``: its
    ``g`` and ``action`` see the expanded states ``T e``, ``T de``."""
    expand = red.expand
    changes: dict = {}
    g = getattr(ev, "g", None)
    if g is not None:
        changes["g"] = lambda t, e, de, _g=g: _g(t, expand(e), expand(de))
    act = ev.action
    if act is not None:
        def action(t, e, de, _act=act):
            out = _act(t, expand(e), expand(de))
            if out is None:
                return None
            out = np.asarray(out, dtype=float).reshape(-1)
            return red.project(out) if out.size == red.model.ndof else out
        changes["action"] = action
    return dataclasses.replace(ev, **changes)
