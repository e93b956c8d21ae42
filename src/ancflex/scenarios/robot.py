"""Scenario tables for floors, limited drives, sampled controllers and latch rules (the
flipping robot, ``examples/flipping_robot.toml``).

Every key is checked (unknown keys raise :class:`~ancflex.errors.ScenarioError` naming the
key); absent tables give empty values, so other scenarios are unaffected.

``[[floor_contacts]]`` (any scenario: built into the model by :func:`build_model`)
    ``bodies`` (list of body names), ``height`` = 0 [m], ``axis`` (normal component, default
    the last), ``stiffness`` [N/m per node], ``damping`` = 0 [s/m, Hunt-Crossley],
    ``friction`` = 0 (Coulomb coefficient), ``v_eps`` = 0.01 [m/s] (tanh regularisation):
    :class:`ancflex.floor_contact.FloorContact` on every node of the bodies.
``[[drive_units]]``
    clamp-and-drive units (:class:`ancflex.constraints.drives.ClampDrive`): ``name``,
    ``body``, ``nodes`` (one node: a node-set name or ``[i]``), ``axis`` = 0 (the driven
    position component), ``stroke`` [m, half stroke], ``v_max`` [m/s], ``a_max`` [m/s^2].
    The first unit is the standing foot at the start.
``[controller]``
    ``type`` = "designed" | "heuristic", ``sample_rate`` [Hz] (zero-order hold), designed:
    ``growth_rate`` [1/s], ``carriage_poles`` = [sigma, omega] [1/s], ``design_modes``,
    ``redesign_on_lock``, ``redesign_growth_rate`` (at later feet; default ``growth_rate``);
    heuristic: ``gain`` [1/s], ``kp`` [1/s^2], ``kd`` [1/s].
``[latch_rules]``
    ``landing_side`` (-1, 0, 1), ``arm_height`` [m], ``latch_delay`` [s], ``new_foot_lock``
    = "wrist" | "landing" | "vertical", ``max_flips``, ``latched_push`` [m] (the old foot's
    carriage moves towards the caught end while it is latched), ``push_frequency`` [Hz].
``[wrist]``
    ``time`` [s], ``lean_deg`` [deg] (only with ``new_foot_lock = "wrist"``).
``[seed_strategy]`` (optional; needs ``latch_rules.new_foot_lock = "landing"``)
    the seed-hardware strategy (:class:`ancflex.reproduce.robot_seed.SeedStrategy`):
    ``latched_law`` = "brake" | "push" | "pump" | "sine" | "span", ``latched_span`` [m], ``pump_gain`` [m/s^2 per rad/s],
    ``pump_center`` [m], ``pump_kp`` [1/s^2], ``pump_kd`` [1/s], ``sine_amplitude`` [m],
    ``sine_frequency`` [Hz], ``sine_ramp`` [s], ``sine_kx`` [1/s^2], ``release_rule`` = "delay" | "lean_max", ``release_after`` [s],
    ``release_lean_deg`` [deg], ``lock_rule`` = "release" | "lean_max", ``lock_lean_deg``
    [deg], ``lock_after`` [s], ``lock_timeout`` [s], ``carriage_pin`` (the catch latch rides on
    the carriage), ``pin_push`` [m], ``swing`` (waypoints [m from home, + ahead]),
    ``swing_pauses`` [s], ``swing_delay`` [s], ``swing_margin`` (0-1].
``[robot]``
    ``damping_ratio`` (first clamped mode, sets Rayleigh beta), ``perturbation`` [m/s],
    ``compare_reduced`` (also run the Craig-Bampton closed loop), ``reduced_modes`` (its
    fixed-interface modes, default ``controller.design_modes``), ``frame_dt``, ``panel``
    [s], ``gif_fps`` (figures).

Controlled scenarios (``[[drive_units]]``, ``[controller]``) are run by ``ancflex reproduce
flipping-robot --scenario FILE``; ``ancflex run`` refuses them (it has no controller).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InputError, ScenarioError
from .loader import MODEL_HOOKS, _nodes, array_section, section
from .schema import Table, at_least, non_negative, positive

_LOCKS = ("wrist", "landing", "vertical")


@array_section("floor_contacts")
def _floor_contacts(items: list[Table]) -> list[dict]:
    out = []
    for t in items:
        bodies = t.get("bodies", Any)
        if not (isinstance(bodies, list) and bodies and all(isinstance(b, str) for b in bodies)):
            raise ScenarioError(t.key("bodies"), "must be a non-empty list of body names")
        out.append({"key": t.path, "bodies": bodies, "height": t.get("height", float, 0.0),
                    "axis": t.get("axis", int, None, check=non_negative),
                    "stiffness": t.get("stiffness", float, check=positive),
                    "damping": t.get("damping", float, 0.0, check=non_negative),
                    "friction": t.get("friction", float, 0.0, check=non_negative),
                    "v_eps": t.get("v_eps", float, 0.01, check=positive)})
        t.finish()
    return out


@array_section("drive_units")
def _drive_units(items: list[Table]) -> list[dict]:
    out = []
    for i, t in enumerate(items):
        d = {"key": t.path, "name": t.get("name", str, f"unit{i}"), "body": t.get("body", str),
             "nodes": t.get("nodes", Any), "axis": t.get("axis", int, 0, choices=(0, 1)),
             "stroke": t.get("stroke", float, check=positive),
             "v_max": t.get("v_max", float, check=positive),
             "a_max": t.get("a_max", float, check=positive)}
        if any(o["name"] == d["name"] for o in out):
            raise ScenarioError(t.key("name"), f"two drive units are named '{d['name']}'")
        t.finish()
        out.append(d)
    return out


def _pair(v):
    ok = isinstance(v, list) and len(v) == 2 and all(x > 0 for x in v)
    return None if ok else f"must be two positive numbers [sigma, omega], got {v}"


@section("controller")
def _controller(t: Table) -> dict:
    if not t.data:
        return {}
    return {"type": t.get("type", str, "designed", choices=("designed", "heuristic")),
            "sample_rate": t.get("sample_rate", float, check=positive),
            "growth_rate": t.get("growth_rate", float, 1.5, check=positive),
            "redesign_growth_rate": t.get("redesign_growth_rate", float, None, check=positive),
            "carriage_poles": t.get("carriage_poles", ("vector", 2), [1.5, 1.5], check=_pair),
            "design_modes": t.get("design_modes", int, 3, check=at_least(1)),
            "redesign_on_lock": t.get("redesign_on_lock", bool, True),
            "gain": t.get("gain", float, 2.5, check=non_negative),
            "kp": t.get("kp", float, 4.0, check=non_negative),
            "kd": t.get("kd", float, 2.0, check=non_negative)}


@section("latch_rules")
def _latch_rules(t: Table) -> dict:
    if not t.data:
        return {}
    return {"landing_side": t.get("landing_side", int, 1, choices=(-1, 0, 1)),
            "arm_height": t.get("arm_height", float, 0.02, check=non_negative),
            "latch_delay": t.get("latch_delay", float, 0.2, check=non_negative),
            "new_foot_lock": t.get("new_foot_lock", str, "wrist", choices=_LOCKS),
            "max_flips": t.get("max_flips", int, 10, check=at_least(0)),
            "latched_push": t.get("latched_push", float, 0.0),
            "push_frequency": t.get("push_frequency", float, 1.5, check=positive)}


@section("wrist")
def _wrist(t: Table) -> dict:
    if not t.data:
        return {}
    return {"time": t.get("time", float, 0.3, check=positive),
            "lean_deg": t.get("lean_deg", float, 0.0,
                              check=lambda v: None if abs(v) < 90 else f"must be within +-90 degrees, got {v}")}


@section("seed_strategy")
def _seed_strategy(t: Table) -> dict:
    if not t.data:
        return {}
    from ..reproduce.robot_seed import _LATCHED, _LOCK, _RELEASE, SeedStrategy
    d = SeedStrategy()
    out = {"latched_law": t.get("latched_law", str, d.latched_law, choices=_LATCHED),
           "latched_span": t.get("latched_span", float, d.latched_span, check=positive),
           "pump_gain": t.get("pump_gain", float, d.pump_gain),
           "pump_center": t.get("pump_center", float, d.pump_center),
           "pump_kp": t.get("pump_kp", float, d.pump_kp, check=non_negative),
           "pump_kd": t.get("pump_kd", float, d.pump_kd, check=non_negative),
           "sine_amplitude": t.get("sine_amplitude", float, d.sine_amplitude, check=non_negative),
           "sine_frequency": t.get("sine_frequency", float, d.sine_frequency, check=positive),
           "sine_ramp": t.get("sine_ramp", float, d.sine_ramp, check=non_negative),
           "sine_kx": t.get("sine_kx", float, d.sine_kx, check=non_negative),
           "release_rule": t.get("release_rule", str, d.release_rule, choices=_RELEASE),
           "release_after": t.get("release_after", float, d.release_after, check=non_negative),
           "release_lean_deg": t.get("release_lean_deg", float, d.release_lean_deg),
           "lock_rule": t.get("lock_rule", str, d.lock_rule, choices=_LOCK),
           "lock_lean_deg": t.get("lock_lean_deg", float, d.lock_lean_deg),
           "lock_after": t.get("lock_after", float, d.lock_after, check=non_negative),
           "lock_timeout": t.get("lock_timeout", float, d.lock_timeout, check=non_negative),
           "carriage_pin": t.get("carriage_pin", bool, d.carriage_pin),
           "pin_push": t.get("pin_push", float, d.pin_push, check=non_negative),
           "swing": tuple(t.get("swing", ("vector", None), list(d.swing))),
           "swing_pauses": tuple(t.get("swing_pauses", ("vector", None), list(d.swing_pauses))),
           "swing_delay": t.get("swing_delay", float, d.swing_delay, check=non_negative),
           "swing_margin": t.get("swing_margin", float, d.swing_margin,
                                 check=lambda v: None if 0 < v <= 1 else f"must be in (0, 1], got {v}")}
    if out["swing_pauses"] and len(out["swing_pauses"]) != len(out["swing"]):
        raise ScenarioError(t.key("swing_pauses"), f"give one pause per swing waypoint ({len(out['swing'])})")
    return out


@section("robot")
def _robot(t: Table) -> dict:
    if not t.data:
        return {}
    return {"damping_ratio": t.get("damping_ratio", float, 0.005, check=non_negative),
            "perturbation": t.get("perturbation", float, 0.05),
            "compare_reduced": t.get("compare_reduced", bool, False),
            "reduced_modes": t.get("reduced_modes", int, None, check=at_least(1)),
            "frame_dt": t.get("frame_dt", float, 0.05, check=positive),
            "panel": t.get("panel", float, 1.0, check=positive),
            "gif_fps": t.get("gif_fps", int, 20, check=at_least(1))}


def _build_floors(sc, model) -> None:
    from ..floor_contact import FloorContact
    for c in sc.sections.get("floor_contacts", []):
        nodes = []
        for b in c["bodies"]:
            if b not in model.bodies:
                raise ScenarioError(c["key"] + ".bodies", f"unknown body '{b}'; defined: {', '.join(model.bodies)}")
            nodes.append(model.bodies[b].nodes)
        if c["axis"] is not None and c["axis"] >= model.dim:
            raise ScenarioError(c["key"] + ".axis", f"must be < {model.dim} in a {model.dim}D model")
        try:
            model.extra_forces.append(FloorContact(model, np.concatenate(nodes), floor=c["height"],
                                                   k=c["stiffness"], b=c["damping"], mu=c["friction"],
                                                   v_eps=c["v_eps"], axis=c["axis"]))
        except InputError as exc:
            raise ScenarioError(c["key"], str(exc)) from exc


def drive_unit_node(model, unit: dict) -> int:
    """The one node a ``[[drive_units]]`` entry names (error naming the key otherwise)."""
    if unit["body"] not in model.bodies:
        raise ScenarioError(unit["key"] + ".body", f"unknown body '{unit['body']}'")
    nodes = _nodes(model.bodies[unit["body"]], unit["nodes"], unit["key"] + ".nodes")
    if nodes.size != 1:
        raise ScenarioError(unit["key"] + ".nodes", f"a drive unit holds one node, got {nodes.size}")
    return int(nodes[0])


def refuse_controlled(sc) -> None:
    """``ancflex run`` has no controller: refuse scenarios that need one."""
    for name in ("drive_units", "controller", "latch_rules", "wrist", "seed_strategy"):
        if sc.sections.get(name):
            raise ScenarioError(name, "this scenario describes a controlled robot (drive units, "
                                "sampled controller, latch rules): run it with `ancflex reproduce "
                                "flipping-robot --scenario FILE`")


MODEL_HOOKS.append(_build_floors)
