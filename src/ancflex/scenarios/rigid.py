"""``[[rigid_bodies]]`` and ``[[contacts]]`` scenario tables.

``[[rigid_bodies]]``: ``name``, ``mass`` [kg], ``position`` (centre of mass), and either
``inertia`` (3 principal values or a 3x3 tensor about the centre of mass, body axes) with an
optional ``orientation`` (3x3 rotation, columns = body axes) for a 6-DOF rigid body in natural
coordinates (3D only), or no inertia for a point mass (a particle: 2D or 3D).  ``attach`` is
a list of ``{body, nodes, kinds}``: flexible nodes fixed to the rigid body.  Give a rigid
body an initial velocity with ``[[initial_velocity]] body = NAME``.

``[[contacts]]``: a sphere of ``radius`` [m] centred on a rigid body or point mass
(``sphere``) against flexible ``bodies``.  ``method``: ``'closest_point'`` (cables, 3D: the
closest point of each element's centre line, with step control, see
:class:`ancflex.contact.SphereCableContact`), ``'samples'`` (``n_points`` sample points per
element direction, any element, :class:`ancflex.contact.SphereContact`) or ``'auto'``
(default: closest point when every body is made of cables).  Penalty ``stiffness``
[N/m^exponent] or ``'auto'`` (closest point only: stops the body's initial kinetic energy, or
``energy`` [J], within ``stop_fraction`` (0.25) of the radius against a rigid cable),
``exponent`` (default 1.5, Hertz), Hunt-Crossley ``damping`` [s/m] (default 0), Coulomb
``friction`` (default 0) regularised below ``friction_velocity`` [m/s] (0.1),
``max_penetration`` (0.75: steps that penetrate deeper than this fraction of the radius are
halved; ``false`` turns this control off), ``energy_tolerance`` (1e-5: steps from the first touch on
whose energy error exceeds this fraction of the body's energy are halved; ``false``: off),
``cable_radius`` [m] (0).  The seed's net
example states none of these (only the body's momentum): they are parameters.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InputError, ScenarioError
from .loader import MODEL_HOOKS, _nodes, array_section
from .schema import Table, at_least, non_negative, numeric_array, positive


@array_section("rigid_bodies")
def _rigid_bodies(tables: list[Table]) -> list[dict]:
    out = []
    for t in tables:
        d = {"key": t.path, "name": t.get("name", str), "mass": t.get("mass", float, check=positive),
             "position": t.get("position", ("vector", None)),
             "inertia": t.get("inertia", Any, None), "orientation": t.get("orientation", Any, None),
             "attach": []}
        for a in t.array_of_tables("attach"):
            d["attach"].append({"key": a.path, "body": a.get("body", str), "nodes": a.get("nodes", Any),
                                "kinds": a.get("kinds", Any, ["r"])})
            a.finish()
        t.finish()
        out.append(d)
    return out


_CONTACT_METHODS = ("auto", "closest_point", "samples")


def _tol(t: Table):
    v = t.get("energy_tolerance", Any, 1e-5)
    if v is False:
        return None
    if not (isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0):
        raise ScenarioError(t.key("energy_tolerance"), f"must be positive or false (no energy control), got {v!r}")
    return float(v)


@array_section("contacts")
def _contacts(tables: list[Table]) -> list[dict]:
    out = []
    for t in tables:
        bodies = t.get("bodies", Any)
        if not (isinstance(bodies, list) and bodies and all(isinstance(b, str) for b in bodies)):
            raise ScenarioError(t.key("bodies"), "must be a non-empty list of body names")
        method = t.get("method", str, "auto")
        if method not in _CONTACT_METHODS:
            raise ScenarioError(t.key("method"), f"must be one of {', '.join(_CONTACT_METHODS)}, got {method!r}")
        stiffness = t.get("stiffness", Any, "auto")
        if not (stiffness == "auto" or (isinstance(stiffness, (int, float)) and not isinstance(stiffness, bool)
                                        and stiffness > 0)):
            raise ScenarioError(t.key("stiffness"), f"must be a positive number or 'auto', got {stiffness!r}")
        maxpen = t.get("max_penetration", Any, 0.75)
        if not (maxpen is False or (isinstance(maxpen, (int, float)) and not isinstance(maxpen, bool)
                                    and 0 < maxpen <= 1)):
            raise ScenarioError(t.key("max_penetration"), f"must be in (0, 1] or false (no step control), got {maxpen!r}")
        out.append({"key": t.path, "sphere": t.get("sphere", str), "bodies": bodies, "method": method,
                    "radius": t.get("radius", float, check=positive),
                    "stiffness": stiffness if stiffness == "auto" else float(stiffness),
                    "exponent": t.get("exponent", float, 1.5, check=lambda v: None if v >= 1 else "must be >= 1"),
                    "damping": t.get("damping", float, 0.0, check=non_negative),
                    "friction": t.get("friction", float, 0.0, check=non_negative),
                    "friction_velocity": t.get("friction_velocity", float, 0.1, check=positive),
                    "stop_fraction": t.get("stop_fraction", float, 0.25,
                                           check=lambda v: None if 0 < v <= 1 else "must be in (0, 1]"),
                    "energy": t.get("energy", float, None, check=positive),
                    "max_penetration": None if maxpen is False else float(maxpen),
                    "energy_tolerance": _tol(t),
                    "cable_radius": t.get("cable_radius", float, 0.0, check=non_negative),
                    "n_points": t.get("n_points", int, 4, check=at_least(1))})
        t.finish()
    return out


def _build(sc, model) -> None:
    from ..contact import SphereCableContact, SphereContact
    for rb in sc.sections.get("rigid_bodies", []):
        key = rb["key"]
        pos = np.asarray(rb["position"], dtype=float)
        if pos.size != model.dim:
            raise ScenarioError(key + ".position", f"must have {model.dim} components")
        if rb["name"] in model.bodies:
            raise ScenarioError(key + ".name", f"a body named '{rb['name']}' exists already")
        try:
            if rb["inertia"] is None:
                if rb["orientation"] is not None:
                    raise ScenarioError(key + ".orientation", "a point mass (no inertia) has no orientation")
                node = model.add_nodes(("r",), pos[None, None, :])
                model.add_point_mass(int(node[0]), rb["mass"])
                from ..model import Body
                model.bodies[rb["name"]] = Body(rb["name"], model, node, {"center": node, "all": node})
                body = model.bodies[rb["name"]]
            else:
                J = numeric_array(rb["inertia"], key + ".inertia",
                                  "3 principal values or a 3x3 tensor [kg m^2]")
                J = np.diag(J) if J.shape == (3,) else J
                if J.shape != (3, 3):
                    raise ScenarioError(key + ".inertia", "give 3 principal values or a 3x3 tensor")
                R = None if rb["orientation"] is None else numeric_array(
                    rb["orientation"], key + ".orientation", "a 3x3 rotation matrix")
                if R is not None and R.shape != (3, 3):
                    raise ScenarioError(key + ".orientation", "must be a 3x3 rotation matrix")
                body = model.add_rigid_body(rb["mass"], J, pos, R, name=rb["name"])
        except InputError as exc:
            if isinstance(exc, ScenarioError):
                raise
            raise ScenarioError(key, str(exc)) from exc
        for a in rb["attach"]:
            if a["body"] not in model.bodies:
                raise ScenarioError(a["key"] + ".body", f"unknown body '{a['body']}'")
            if rb["inertia"] is None:
                raise ScenarioError(a["key"], "attach needs a rigid body with inertia (a 6-DOF body)")
            kinds = a["kinds"] if isinstance(a["kinds"], list) else [a["kinds"]]
            for n in _nodes(model.bodies[a["body"]], a["nodes"], a["key"] + ".nodes"):
                try:
                    model.attach(int(n), body, tuple(kinds))
                except InputError as exc:
                    raise ScenarioError(a["key"], str(exc)) from exc
    for c in sc.sections.get("contacts", []):
        if c["sphere"] not in model.bodies:
            raise ScenarioError(c["key"] + ".sphere", f"unknown body '{c['sphere']}'")
        for b in c["bodies"]:
            if b not in model.bodies:
                raise ScenarioError(c["key"] + ".bodies", f"unknown body '{b}'")
        node = int(model.bodies[c["sphere"]].nodes[0])
        method = c["method"]
        if method == "auto":
            from ..elements.cable import Cable
            cables = all(isinstance(model.groups[gi].family, Cable)
                         for b in c["bodies"] for gi in model.bodies[b].groups)
            method = "closest_point" if cables and model.dim == 3 else "samples"
        try:
            if method == "closest_point":
                contact = SphereCableContact(
                    model, node, c["radius"], c["bodies"], stiffness=c["stiffness"],
                    exponent=c["exponent"], damping=c["damping"], friction=c["friction"],
                    friction_velocity=c["friction_velocity"], stop_fraction=c["stop_fraction"],
                    energy=c["energy"], max_penetration=c["max_penetration"],
                    energy_tolerance=c["energy_tolerance"],
                    cable_radius=c["cable_radius"])
            else:
                if c["stiffness"] == "auto":
                    raise ScenarioError(c["key"] + ".stiffness", "method = 'samples' needs a number")
                if c["friction"]:
                    raise ScenarioError(c["key"] + ".friction", "friction needs method = 'closest_point'")
                contact = SphereContact(model, node, c["radius"], c["bodies"], stiffness=c["stiffness"],
                                        exponent=c["exponent"], damping=c["damping"],
                                        n_points=c["n_points"])
        except InputError as exc:
            if isinstance(exc, ScenarioError):
                raise
            raise ScenarioError(c["key"], str(exc)) from exc
        model.extra_forces.append(contact)


MODEL_HOOKS.append(_build)
