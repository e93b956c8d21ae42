"""Initial placement of bodies: ``[[initial_pose]]`` (exact rigid rotation and translation)
and ``[initial_perturbation]`` (seeded random perturbation); the initial *velocity* of a rigid
spin is ``[[initial_velocity]]`` (``angular_velocity``, ``center``) of
:mod:`ancflex.scenarios.dynamics`, evaluated at the placed positions.

The reference configuration (stress-free state, supports, Craig-Bampton basis) stays the one
the mesh describes; only the initial coordinates ``q(0)`` change.  Because ANCF coordinates
are positions and gradients, a rigid motion is exact and linear in them::

    r  ->  c + R (r - c) + d          (positions)
    g  ->  R g                        (gradients r_x, r_y, r_z, r_xy; rigid-body axes)

so a rotated flat plate has zero elastic force (Green-Lagrange strains are invariant, and the
constant bending force ``K_c (q - q_ref)`` vanishes because ``K_c = k ⊗ I`` commutes with
``I ⊗ R`` and ``K_c q_ref = 0`` for a flat or straight reference).

``[[initial_pose]]`` keys: ``body`` (default: every body), ``center`` [m] (the point rotated
about, default the origin), ``translation`` [m] (default 0), and the rotation as one of

* ``axis`` (any non-zero vector, normalised) and ``angle`` [rad] (3D); in 2D ``angle`` only
  (about the out-of-plane axis);
* ``euler`` = three angles [rad] with ``sequence`` (default ``"xyz"``; lower case: extrinsic,
  upper case: intrinsic axes, as ``scipy.spatial.transform.Rotation.from_euler``).

Entries are applied in order (a body listed twice gets both motions).  A pose that moves a
coordinate held by a constraint at t = 0 (a pin not at ``center``, an attachment to a body
that was not moved with it) is an error naming the constraint: rotate about the support.

``[initial_perturbation]`` keys: ``seed`` (int, required), ``amplitude`` [m] (largest change
of any perturbed coordinate, required), ``body`` (default every body), ``kinds`` (coordinate
kinds perturbed, default all).  Only coordinates that no constraint involves are perturbed
(the start stays consistent); the draw is ``numpy.random.default_rng(seed)``, normal,
scaled so that its largest entry is ``amplitude``, as in the falling-plate sensitivity run.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import ScenarioError
from . import rigid as _rigid  # noqa: F401  its hook (rigid bodies) must run before ours
from .loader import MODEL_HOOKS, array_section, section
from .schema import Table, non_negative

#: Largest constraint residual [m] tolerated at the placed initial state.
POSE_CONSTRAINT_TOL = 1e-9
_KINDS = ("r", "r_x", "r_y", "r_z", "r_xy")


@array_section("initial_pose")
def _initial_pose(items: list[Table]) -> list[dict]:
    out = []
    for t in items:
        e = {"key": t.path, "body": t.get("body", str, None),
             "center": t.get("center", ("vector", None), None),
             "translation": t.get("translation", ("vector", None), None),
             "axis": t.get("axis", ("vector", 3), None),
             "angle": t.get("angle", float, None),
             "euler": t.get("euler", ("vector", 3), None),
             "sequence": t.get("sequence", str, "xyz")}
        if e["euler"] is not None and (e["axis"] is not None or e["angle"] is not None):
            raise ScenarioError(t.key("euler"), "give either euler angles or axis and angle, "
                                "not both")
        if e["axis"] is not None and e["angle"] is None:
            raise ScenarioError(t.key("angle"), "is required with axis (radians)")
        if e["axis"] is not None and not np.linalg.norm(e["axis"]) > 0:
            raise ScenarioError(t.key("axis"), "must be a non-zero vector")
        seq = e["sequence"]
        if not (len(seq) == 3 and (set(seq) <= set("xyz") or set(seq) <= set("XYZ"))):
            raise ScenarioError(t.key("sequence"), "must be 3 axes, all lower case (extrinsic) "
                                f"or all upper case (intrinsic), e.g. 'xyz' or 'ZYX'; got {seq!r}")
        t.finish()
        out.append(e)
    return out


@section("initial_perturbation")
def _initial_perturbation(t: Table) -> dict:
    if not t.data:
        return {}
    out = {"key": t.path, "seed": t.get("seed", int, check=non_negative),
           "amplitude": t.get("amplitude", float, check=non_negative),
           "body": t.get("body", str, None), "kinds": t.get("kinds", Any, list(_KINDS))}
    kinds = [out["kinds"]] if isinstance(out["kinds"], str) else out["kinds"]
    if not isinstance(kinds, list) or not kinds or not all(k in _KINDS for k in kinds):
        raise ScenarioError(t.key("kinds"), f"must be a list of coordinate kinds from {_KINDS}")
    out["kinds"] = kinds
    return out


def rotation_matrix(entry: dict, dim: int) -> np.ndarray:
    """The rotation of one ``[[initial_pose]]`` entry (``dim x dim``)."""
    key = entry["key"]
    if dim == 2:
        if entry["axis"] is not None or entry["euler"] is not None:
            raise ScenarioError(key + ".angle", "in a 2D model a pose is one angle (about the "
                                "out-of-plane axis): give angle only")
        a = entry["angle"] or 0.0
        return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    if entry["euler"] is not None:
        from scipy.spatial.transform import Rotation
        return Rotation.from_euler(entry["sequence"], entry["euler"]).as_matrix()
    if entry["angle"] is None:
        return np.eye(3)
    if entry["axis"] is None:
        raise ScenarioError(key + ".axis", "is required with angle in a 3D model")
    n = np.asarray(entry["axis"], dtype=float)
    n = n / np.linalg.norm(n)
    a = entry["angle"]
    K = np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])
    return np.eye(3) + np.sin(a) * K + (1.0 - np.cos(a)) * (K @ K)     # Rodrigues


def _vec(entry: dict, name: str, dim: int) -> np.ndarray:
    v = entry[name]
    if v is None:
        return np.zeros(dim)
    if len(v) != dim:
        raise ScenarioError(f"{entry['key']}.{name}", f"must have {dim} components")
    return np.asarray(v, dtype=float)


def _body_nodes(model, name, key: str) -> np.ndarray:
    if name is None:
        return np.arange(len(model.node_kinds))
    if name not in model.bodies:
        raise ScenarioError(key, f"unknown body '{name}'; defined: {', '.join(model.bodies)}")
    return np.asarray(model.bodies[name].nodes)


def place(model, q0: np.ndarray, entry: dict) -> np.ndarray:
    """Apply one ``[[initial_pose]]`` entry to the coordinates ``q0`` (a new array)."""
    d = model.dim
    R = rotation_matrix(entry, d)
    c = _vec(entry, "center", d)
    tr = _vec(entry, "translation", d)
    q = q0.copy().reshape(-1, d)
    for n in _body_nodes(model, entry["body"], entry["key"] + ".body"):
        for kind in model.node_kinds[int(n)]:
            s = model.scalar_index(int(n), kind)
            q[s] = (c + R @ (q[s] - c) + tr) if kind == "r" else R @ q[s]
    return q.ravel()


def _constrained_dofs(model, q: np.ndarray) -> np.ndarray:
    cols = [np.unique(c.jacobian(0.0, q, model.ndof).tocoo().col) for c in model.constraint_set]
    return np.unique(np.concatenate(cols)) if cols else np.zeros(0, dtype=int)


def _check_constraints(model, q: np.ndarray, key: str) -> None:
    for c in model.constraint_set:
        if getattr(c, "motion", None) is not None:
            continue
        res = np.abs(np.asarray(c.residual(0.0, q))).max(initial=0.0)
        if res > POSE_CONSTRAINT_TOL:
            raise ScenarioError(key, f"the initial placement violates the constraint "
                                f"'{c.name}' by {res:.3g} (it holds the reference position): "
                                "rotate about the supported point (center) or move the support")


def _build(sc, model) -> None:
    poses = sc.sections.get("initial_pose", [])
    pert = sc.sections.get("initial_perturbation") or {}
    if not poses and not pert:
        return
    q = model.reference_coordinates() if model._q0_override is None else model._q0_override
    for e in poses:
        q = place(model, q, e)
        _check_constraints(model, q, e["key"])
    if pert:
        nodes = _body_nodes(model, pert["body"], pert["key"] + ".body")
        d = model.dim
        dofs = np.asarray([model.scalar_index(int(n), k) * d + i for n in nodes
                           for k in model.node_kinds[int(n)] if k in pert["kinds"]
                           for i in range(d)], dtype=int)
        dofs = np.setdiff1d(dofs, _constrained_dofs(model, q))
        if dofs.size == 0:
            raise ScenarioError(pert["key"], "no coordinate to perturb (every selected one is "
                                "held by a constraint)")
        dq = np.random.default_rng(pert["seed"]).standard_normal(dofs.size)
        q = q.copy()
        q[dofs] += pert["amplitude"] * dq / np.abs(dq).max()
    model.set_initial_coordinates(q)


MODEL_HOOKS.append(_build)
