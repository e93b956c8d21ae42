"""Scenario tables for time integration: ``[dynamics]``, ``[damping]``, ``[[drag]]``,
``[[latches]]``, ``[[drives]]``, ``[[initial_velocity]]``; and :func:`build_run`.

``build_model(sc)`` builds bodies, supports and loads; :func:`build_run` adds what only a
time integration needs and returns a :class:`Run` (the model, the events, the options of
:func:`ancflex.integrate.simulate`), so ``ancflex run`` is three lines of Python::

    run = build_run(load_scenario("examples/falling_plate.toml"))
    sol = simulate(run.model, run.t_span, run.h, events=run.events, **run.options)

Tables (every key is documented in ``docs/dynamics.md``; unknown keys raise)
----------------------------------------------------------------------------
``[dynamics]``  t_end (required), h (required), t0 = 0, rho_inf = 0.8, newton = 'full' |
                'modified', rtol = 1e-8, atol = 1e-10, maxiter = 10, min_step = h / 1024,
                linear_solver = 'auto' | 'dense' | 'sparse', sparse_solve = 'auto' | 'direct' |
                'pcg', ordering = 'auto' | 'amd' | 'nested_dissection', start = 'perturbed' |
                'consistent', output = 1 (write every n-th step), progress = true
``[damping]``   alpha [1/s], beta [s]: Rayleigh damping ``D = alpha M + beta K_c``, where
                ``K_c`` is the constant (bending) stiffness only; the membrane / axial
                Green-Lagrange part is not damped
``[[drag]]``    body, cd, width = 1 (lines: projected width [m]; plates: ignored, per area),
                rho_air = 1.2 kg/m^3, n_points = 4
``[[latches]]`` name, body, nodes, kinds = ['r'], components (default all), engaged = false,
                position (default: where the coordinates are when it engages), engage =
                {event}, release = {event}
``[[drives]]``  name, body, nodes, kinds = ['r'], components (default all), motion =
                'sinusoid' (amplitude, frequency [Hz], phase [rad]) | 'ramp' (distance,
                duration), t_start = 0
``[[initial_velocity]]``  body (default: every body), nodes (default: all), velocity,
                angular_velocity, center: a rigid velocity field ``v + w x (r - c)`` at the
                initial positions (after ``[[initial_pose]]``, :mod:`.initial`)

An ``{event}`` is an inline table: ``{when = "time", t = 0.2}`` (fires exactly at t) or
``{when = "below" | "above", component = 2, value = 0.0}`` (a state event: fires when the
lowest / highest of the watched nodes' position component crosses ``value``, located in time
to ``tol`` = 1e-9 s); optional ``body``, ``nodes`` (watched nodes, default the latch's),
``tol``, ``terminal`` (stop the run).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError, ScenarioError
from ..integrate.events import EVENT_TOL, StateEvent, TimeEvent
from ..integrate.generalized_alpha import DEFAULT_RHO_INF
from ..integrate.newton import NEWTON_ATOL, NEWTON_MAXITER, NEWTON_RTOL
from ..model import Model
from .loader import Scenario, _nodes, array_section, build_model, section
from .schema import Table, at_least, non_negative, positive

#: Default smallest step after halvings: ``h / 2**DEFAULT_HALVINGS``.
DEFAULT_HALVINGS = 10
#: Default air density [kg/m^3] (sea level, 20 C).
DEFAULT_RHO_AIR = 1.2

_KINDS = ("r", "r_x", "r_y", "r_z", "r_xy")


#: a run shorter than this many steps is refused when h exceeds the span (the hint uses it)
MIN_STEPS = 10

# --------------------------------------------------------------------------- parsing
@section("dynamics")
def _dynamics(t: Table) -> dict:
    if not t.data:
        return {}
    h = t.get("h", float, check=positive)
    out = {
        "t0": t.get("t0", float, 0.0),
        "t_end": t.get("t_end", float),
        "h": h,
        "rho_inf": t.get("rho_inf", float, DEFAULT_RHO_INF,
                         check=lambda v: None if 0.0 <= v <= 1.0 else f"must be in [0, 1], got {v}"),
        "newton": t.get("newton", str, "full", choices=("full", "modified")),
        "rtol": t.get("rtol", float, NEWTON_RTOL, check=non_negative),
        "atol": t.get("atol", float, NEWTON_ATOL, check=non_negative),
        "maxiter": t.get("maxiter", int, NEWTON_MAXITER, check=at_least(1)),
        "min_step": t.get("min_step", float, h / 2**DEFAULT_HALVINGS,
                          check=lambda v: None if 0 < v <= h else f"must be in (0, h = {h}], got {v}"),
        "linear_solver": t.get("linear_solver", str, "auto", choices=("auto", "dense", "sparse")),
        "sparse_solve": t.get("sparse_solve", str, "auto", choices=("auto", "direct", "pcg")),
        "ordering": t.get("ordering", str, "auto", choices=("auto", "amd", "nested_dissection")),
        "start": t.get("start", str, "perturbed", choices=("perturbed", "consistent")),
        "output": t.get("output", int, 1, check=at_least(1)),
        "progress": t.get("progress", bool, True),
    }
    if not out["t_end"] > out["t0"]:
        raise ScenarioError(t.key("t_end"), f"must be greater than t0 = {out['t0']}, got {out['t_end']}")
    span = out["t_end"] - out["t0"]
    if h > span:
        raise ScenarioError(t.key("h"), f"the step h = {h:g} s is longer than the time span "
                            f"t_end - t0 = {span:g} s: choose h at most {span / MIN_STEPS:g} s "
                            f"({MIN_STEPS} steps)")
    if out["rtol"] + out["atol"] == 0.0:
        raise ScenarioError(t.key("rtol"), "rtol and atol must not both be 0")
    return out


@section("damping")
def _damping(t: Table) -> dict:
    return {"alpha": t.get("alpha", float, 0.0, check=non_negative),
            "beta": t.get("beta", float, 0.0, check=non_negative)}


@array_section("drag")
def _drag(items: list[Table]) -> list[dict]:
    out = []
    for t in items:
        out.append({"body": t.get("body", str), "cd": t.get("cd", float, check=non_negative),
                    "width": t.get("width", float, 1.0, check=positive),
                    "rho_air": t.get("rho_air", float, DEFAULT_RHO_AIR, check=non_negative),
                    "n_points": t.get("n_points", int, 4, check=at_least(1)), "key": t.path})
        t.finish()
    return out


def _kinds(t: Table) -> tuple[str, ...]:
    kinds = t.get("kinds", Any, ["r"])
    if isinstance(kinds, str):
        kinds = [kinds]
    if not isinstance(kinds, list) or not kinds or not all(k in _KINDS for k in kinds):
        raise ScenarioError(t.key("kinds"), f"must be a list of coordinate kinds from {_KINDS}, got {kinds!r}")
    return tuple(kinds)


def _event(t: Table, name: str) -> dict | None:
    sub = t.sub(name)
    if sub is None:
        return None
    when = sub.get("when", str, choices=("time", "below", "above"))
    ev = {"when": when, "key": sub.path, "terminal": sub.get("terminal", bool, False)}
    if when == "time":
        ev["t"] = sub.get("t", float)
    else:
        ev["component"] = sub.get("component", int, check=non_negative)
        ev["value"] = sub.get("value", float)
        ev["tol"] = sub.get("tol", float, EVENT_TOL, check=positive)
        ev["body"] = sub.get("body", str, None)
        ev["nodes"] = sub.get("nodes", Any, None)
    sub.finish()
    return ev


@array_section("latches")
def _latches(items: list[Table]) -> list[dict]:
    out = []
    for i, t in enumerate(items):
        lt = {"name": t.get("name", str, f"latch{i}"), "body": t.get("body", str),
              "nodes": t.get("nodes", Any), "kinds": _kinds(t),
              "components": t.get("components", ("ints", None), None),
              "engaged": t.get("engaged", bool, False),
              "position": t.get("position", ("vector", None), None),
              "engage": _event(t, "engage"), "release": _event(t, "release"), "key": t.path}
        if lt["engaged"] and lt["engage"] is not None and lt["release"] is None:
            raise ScenarioError(t.key("engage"), "the latch is engaged from the start: give a "
                                "'release' event first (or engaged = false)")
        if lt["engage"] is None and lt["release"] is None:
            raise ScenarioError(t.key("engage"), "a latch needs an 'engage' or a 'release' event "
                                "(a latch that never switches is a [[constraints]] entry)")
        t.finish()
        out.append(lt)
    return out


@array_section("drives")
def _drives(items: list[Table]) -> list[dict]:
    out = []
    for i, t in enumerate(items):
        d = {"name": t.get("name", str, f"drive{i}"), "body": t.get("body", str),
             "nodes": t.get("nodes", Any), "kinds": _kinds(t),
             "components": t.get("components", ("ints", None), None),
             "motion": t.get("motion", str, choices=("sinusoid", "ramp")),
             "t_start": t.get("t_start", float, 0.0), "key": t.path}
        if d["motion"] == "sinusoid":
            d["amplitude"] = t.get("amplitude", Any)
            d["frequency"] = t.get("frequency", float, check=positive)
            d["phase"] = t.get("phase", float, 0.0)
        else:
            d["distance"] = t.get("distance", Any)
            d["duration"] = t.get("duration", float, check=positive)
        for k in ("amplitude", "distance"):
            if k in d:
                v = d[k]
                ok = (isinstance(v, (int, float)) and not isinstance(v, bool)) or (
                    isinstance(v, list) and v and all(isinstance(x, (int, float))
                                                      and not isinstance(x, bool) for x in v))
                if not ok:
                    raise ScenarioError(t.key(k), f"must be a number or a list of numbers, got {v!r}")
        t.finish()
        out.append(d)
    return out


@array_section("initial_velocity")
def _initial_velocity(items: list[Table]) -> list[dict]:
    out = []
    for t in items:
        out.append({"body": t.get("body", str, None), "nodes": t.get("nodes", Any, None),
                    "velocity": t.get("velocity", ("vector", None), None),
                    "angular_velocity": t.get("angular_velocity", ("vector", None), None),
                    "center": t.get("center", ("vector", None), None), "key": t.path})
        if out[-1]["velocity"] is None and out[-1]["angular_velocity"] is None:
            raise ScenarioError(t.key("velocity"), "give velocity and/or angular_velocity")
        t.finish()
    return out


# --------------------------------------------------------------------------- motions
@dataclass
class Sinusoid:
    """``x(t) = x_ref + A [sin(2 pi f (t - t_start) + phase) - sin(phase)]`` for ``t >=
    t_start`` (``x_ref`` before): it starts at the reference, with velocity
    ``2 pi f A cos(phase)`` (``phase = pi/2``: starts at rest)."""

    x_ref: np.ndarray
    amplitude: np.ndarray
    frequency: float
    phase: float = 0.0
    t_start: float = 0.0

    def __call__(self, t):
        if t < self.t_start:
            z = np.zeros_like(self.x_ref)
            return self.x_ref.copy(), z, z
        w = 2.0 * math.pi * self.frequency
        arg = w * (t - self.t_start) + self.phase
        A = self.amplitude
        return (self.x_ref + A * (math.sin(arg) - math.sin(self.phase)), A * w * math.cos(arg),
                -A * w * w * math.sin(arg))


@dataclass
class SmoothRamp:
    """``x(t) = x_ref + d s(tau)``, ``tau = (t - t_start) / duration`` clipped to [0, 1],
    ``s = 10 tau^3 - 15 tau^4 + 6 tau^5``: zero velocity and acceleration at both ends (C2)."""

    x_ref: np.ndarray
    distance: np.ndarray
    duration: float
    t_start: float = 0.0

    def __call__(self, t):
        tau = (t - self.t_start) / self.duration
        if tau <= 0.0 or tau >= 1.0:
            z = np.zeros_like(self.x_ref)
            return self.x_ref + (self.distance if tau >= 1.0 else 0.0), z, z
        s = tau**3 * (10 - 15 * tau + 6 * tau * tau)
        ds = 30 * tau * tau * (1 - tau) ** 2 / self.duration
        dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / self.duration**2
        return self.x_ref + self.distance * s, self.distance * ds, self.distance * dds


# --------------------------------------------------------------------------- building
@dataclass
class Run:
    """What :func:`build_run` returns: everything ``simulate`` needs.

    ``simulate(run.system, run.t_span, run.h, events=run.events, **run.options)``;
    ``output`` (write every n-th step) and ``progress`` are for the driver.  ``system`` is
    the reduced model when the scenario has a ``[reduction]`` table (then ``events`` are
    written for its reduced states), else ``model`` itself.
    """

    model: Model
    t_span: tuple[float, float]
    h: float
    events: list
    options: dict
    output: int = 1
    progress: bool = True
    latches: dict = field(default_factory=dict)
    drives: dict = field(default_factory=dict)
    system: Any = None

    def __post_init__(self):
        if self.system is None:
            self.system = self.model


def _body(model: Model, name, key: str):
    if name not in model.bodies:
        raise ScenarioError(key, f"unknown body '{name}'; defined: {', '.join(model.bodies)}")
    return model.bodies[name]


def _vector(value, n: int, key: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size == 1:
        return np.full(n, float(arr[0]))
    if arr.size != n:
        raise ScenarioError(key, f"needs 1 or {n} values (one per selected coordinate), got {arr.size}")
    return arr


def _components(model: Model, comps, key: str):
    if comps is None:
        return None
    for c in comps:
        if not 0 <= c < model.dim:
            raise ScenarioError(key, f"component {c} out of range for a {model.dim}D model")
    return comps


def _state_event(model: Model, ev: dict, nodes: np.ndarray, action, name: str) -> StateEvent:
    c = ev["component"]
    if c >= model.dim:
        raise ScenarioError(ev["key"] + ".component", f"must be < {model.dim} in a {model.dim}D model")
    if ev["nodes"] is not None or ev["body"] is not None:
        if ev["body"] is None or ev["nodes"] is None:
            raise ScenarioError(ev["key"], "give both body and nodes to watch other nodes")
        nodes = _nodes(_body(model, ev["body"], ev["key"] + ".body"), ev["nodes"], ev["key"] + ".nodes")
    dofs = model.dofs(nodes, ("r",), [c])
    value = ev["value"]
    if ev["when"] == "below":
        g, direction = (lambda t, q, v: float(np.min(q[dofs])) - value), -1
    else:
        g, direction = (lambda t, q, v: float(np.max(q[dofs])) - value), 1
    return StateEvent(g, action=action, direction=direction, terminal=ev["terminal"],
                      tol=ev["tol"], name=name)


def _event_object(model: Model, ev: dict, nodes, action, name: str):
    if ev["when"] == "time":
        return TimeEvent(ev["t"], action=action, terminal=ev["terminal"], name=name)
    return _state_event(model, ev, nodes, action, name)


def build_run(sc: Scenario, *, controlled_ok: bool = False) -> Run:
    """Build the model of ``sc`` with latches, drives, damping, drag and initial velocities,
    and the events and integrator options of its ``[dynamics]`` table.

    A scenario with a controller (``[[drive_units]]``, ``[controller]``, ...) is refused
    unless ``controlled_ok`` (``ancflex check`` only validates it): the run here has no
    controller (``ancflex reproduce flipping-robot --scenario FILE`` runs it)."""
    dyn = sc.sections.get("dynamics") or {}
    if not dyn:
        raise ScenarioError("dynamics", "this scenario has no [dynamics] table (t_end and h are "
                            "needed to run it)")
    from .robot import refuse_controlled  # drive units and controllers: not for `run`
    if not controlled_ok:
        refuse_controlled(sc)
    model = build_model(sc)
    events: list = []
    latches, drives = {}, {}
    for d in sc.sections.get("drives", []):
        body = _body(model, d["body"], d["key"] + ".body")
        nodes = _nodes(body, d["nodes"], d["key"] + ".nodes")
        comps = _components(model, d["components"], d["key"] + ".components")
        try:
            dofs = model.dofs(nodes, d["kinds"], comps)
        except InputError as exc:
            raise ScenarioError(d["key"], str(exc)) from exc
        x_ref = model.reference_coordinates()[dofs]
        if d["motion"] == "sinusoid":
            motion = Sinusoid(x_ref, _vector(d["amplitude"], dofs.size, d["key"] + ".amplitude"),
                              d["frequency"], d["phase"], d["t_start"])
        else:
            motion = SmoothRamp(x_ref, _vector(d["distance"], dofs.size, d["key"] + ".distance"),
                                d["duration"], d["t_start"])
        try:
            drives[d["name"]] = model.prescribe(nodes, d["kinds"], comps, motion, name=d["name"])
        except InputError as exc:
            raise ScenarioError(d["key"], str(exc)) from exc
    for lt in sc.sections.get("latches", []):
        body = _body(model, lt["body"], lt["key"] + ".body")
        nodes = _nodes(body, lt["nodes"], lt["key"] + ".nodes")
        comps = _components(model, lt["components"], lt["key"] + ".components")
        try:
            n = model.dofs(nodes, lt["kinds"], comps).size
            if lt["position"] is not None and len(lt["position"]) not in (1, n):
                raise ScenarioError(lt["key"] + ".position",
                                    f"needs 1 or {n} values (one per latched coordinate)")
            latch = model.add_latch(nodes, lt["kinds"], comps, position=lt["position"],
                                    engaged=lt["engaged"], name=lt["name"])
        except InputError as exc:
            if isinstance(exc, ScenarioError):
                raise
            raise ScenarioError(lt["key"], str(exc)) from exc
        latches[lt["name"]] = latch
        if lt["engage"] is not None:
            events.append(_event_object(model, lt["engage"], nodes, latch.engage_action(),
                                        f"{lt['name']} engage"))
        if lt["release"] is not None:
            events.append(_event_object(model, lt["release"], nodes, latch.release_action(),
                                        f"{lt['name']} release"))
    damp = sc.sections.get("damping") or {}
    if damp.get("alpha", 0.0) or damp.get("beta", 0.0):
        model.rayleigh = (damp["alpha"], damp["beta"])
    if sc.sections.get("drag"):
        from ..drag import QuadraticDrag
        for dr in sc.sections["drag"]:
            _body(model, dr["body"], dr["key"] + ".body")
            try:
                model.extra_forces.append(QuadraticDrag(model, [dr["body"]], cd=dr["cd"],
                                                        width=dr["width"], rho_air=dr["rho_air"],
                                                        n_points=dr["n_points"]))
            except InputError as exc:
                raise ScenarioError(dr["key"], str(exc)) from exc
    if sc.sections.get("initial_velocity") or drives:
        model.set_initial_velocity(_initial_velocities(model, sc.sections.get("initial_velocity", []),
                                                       drives, dyn["t0"]))
    options = {k: dyn[k] for k in ("rho_inf", "newton", "rtol", "atol", "maxiter", "min_step",
                                   "linear_solver", "sparse_solve", "ordering", "start")}
    from .reduction import build_system, reduced_event  # [reduction]: the reduced model
    system = build_system(sc, model)
    if system is not model:
        events = [reduced_event(ev, system) for ev in events]
    return Run(model, (dyn["t0"], dyn["t_end"]), dyn["h"], events, options,
               output=dyn["output"], progress=dyn["progress"], latches=latches, drives=drives,
               system=system)


def _initial_velocities(model: Model, entries: list[dict], drives: dict, t0: float) -> np.ndarray:
    """Rigid velocity fields per node set, then the drives' velocities at ``t0`` on the driven
    coordinates (so that the start is consistent with the drives)."""
    d = model.dim
    v0 = np.zeros(model.ndof)
    # the field acts on the initial positions ([[initial_pose]] may have moved the bodies)
    q0 = model.reference_coordinates() if model._q0_override is None else model._q0_override
    for e in entries:
        key = e["key"]
        if e["body"] is None:
            if e["nodes"] is not None:
                raise ScenarioError(key + ".nodes", "nodes needs a body")
            nodes = np.arange(len(model.node_kinds))
        else:
            body = _body(model, e["body"], key + ".body")
            nodes = body.nodes if e["nodes"] is None else _nodes(body, e["nodes"], key + ".nodes")
        vel = np.zeros(d) if e["velocity"] is None else np.asarray(e["velocity"])
        if vel.size != d:
            raise ScenarioError(key + ".velocity", f"must have {d} components")
        nw = 3 if d == 3 else 1
        w = np.zeros(nw) if e["angular_velocity"] is None else np.asarray(e["angular_velocity"])
        if w.size != nw:
            raise ScenarioError(key + ".angular_velocity", f"must have {nw} component(s) in {d}D")
        c = np.zeros(d) if e["center"] is None else np.asarray(e["center"])
        if c.size != d:
            raise ScenarioError(key + ".center", f"must have {d} components")

        def cross(x):
            if d == 3:
                return np.cross(w, x)
            return w[0] * np.array([-x[1], x[0]])

        for n in nodes:
            for kind in model.node_kinds[int(n)]:
                s = model.scalar_index(int(n), kind)
                x = q0[s * d:(s + 1) * d]
                if kind == "r":
                    v0[s * d:(s + 1) * d] = vel + cross(x - c)
                else:                       # gradients rotate with the body: dr_x/dt = w x r_x
                    v0[s * d:(s + 1) * d] = cross(x)
    for c in drives.values():
        v0[c.dofs()] = c._target(t0)[1]
    return v0
