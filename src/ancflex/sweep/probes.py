"""What a sweep records per run: standard columns and the ``[[sweep.probes]]``.

Standard columns of every row (see :data:`STANDARD_COLUMNS` for their types): ``run``,
``status`` (``ok`` end reached, ``terminated`` by a terminal event, ``failed`` the
integration failed (Newton) with the steps before kept, ``error`` the run could not be built,
e.g. a bad parameter), ``message``, ``t_final`` [s], ``n_steps``, ``n_newton``, ``n_events``,
``events`` (JSON list of ``[name, t]``), ``energy_drift`` = ``max |E - E0|`` [J],
``energy_drift_rel`` (over the largest kinetic energy), ``max_constraint_residual``,
``wall_time`` [s] (the whole run: build, integration, writing), ``sim_wall_time`` [s] (the
integration alone), ``cpu_time`` [s] (CPU time of the worker process during the run: well
below ``wall_time`` when the machine is oversubscribed), ``worker``, ``dir``.

Probes (``[[sweep.probes]]``, each with a ``name``, the column prefix):

``type = "position"``  ``body``, ``node`` (node number or one-node set name), ``times`` [s]:
                       columns ``NAME.x@T`` (``.y``, ``.z``), linear between recorded steps,
                       NaN after the last step of a failed run
``type = "max"|"min"`` ``body`` (default every body), ``nodes`` (default all), ``of`` =
                       ``x|y|z`` (position component), ``displacement`` (distance from the
                       initial position) or ``speed``: columns ``NAME`` and ``NAME.t``
                       (when it is reached)
``type = "event"``     ``event`` (its name): column ``NAME`` = time of its first firing (NaN
                       when it did not fire)
"""
from __future__ import annotations

import json

import numpy as np

from ..errors import ScenarioError
from ..scenarios.loader import _nodes

#: column -> dtype of the standard columns (pandas names)
STANDARD_COLUMNS = {
    "run": "int64", "status": "str", "message": "str", "t_final": "float64",
    "n_steps": "int64", "n_newton": "int64", "n_events": "int64", "events": "str",
    "energy_drift": "float64", "energy_drift_rel": "float64",
    "max_constraint_residual": "float64", "wall_time": "float64", "sim_wall_time": "float64",
    "cpu_time": "float64",
    "worker": "str", "dir": "str",
}
_AXES = "xyz"


def probe_columns(probes: list[dict], dim: int = 3) -> list[str]:
    """Column names of the probes (all float64), known before any run."""
    cols = []
    for p in probes:
        if p["type"] == "position":
            cols += [f"{p['name']}.{_AXES[i]}@{t:g}" for t in p["times"] for i in range(dim)]
        elif p["type"] in ("max", "min"):
            cols += [p["name"], f"{p['name']}.t"]
        else:
            cols.append(p["name"])
    return cols


def empty_probes(probes: list[dict], dim: int = 3) -> dict[str, float]:
    return dict.fromkeys(probe_columns(probes, dim), float("nan"))


def _interp(t: np.ndarray, x: np.ndarray, ti: float) -> np.ndarray:
    """Linear interpolation of the rows of ``x`` at ``ti``; NaN outside the recorded span."""
    if len(t) == 0 or ti < t[0] - 1e-12 or ti > t[-1] + 1e-12:
        return np.full(x.shape[1:], np.nan)
    k = int(np.searchsorted(t, ti))
    if k == 0 or t[min(k, len(t) - 1)] == ti:
        return x[min(k, len(t) - 1)].copy()
    w = (ti - t[k - 1]) / (t[k] - t[k - 1])
    return (1.0 - w) * x[k - 1] + w * x[k]


def evaluate_probes(probes: list[dict], model, t: np.ndarray, q: np.ndarray, v: np.ndarray,
                    events: list) -> dict[str, float]:
    """The probe columns of one run from its full-coordinate history ``q, v`` at times ``t``."""
    d = model.dim
    out = empty_probes(probes, d)
    for p in probes:
        name = p["name"]
        if p["type"] == "position":
            if p["body"] not in model.bodies:
                raise ScenarioError(p["key"] + ".body", f"unknown body '{p['body']}'")
            nodes = _nodes(model.bodies[p["body"]], p["node"], p["key"] + ".node")
            if len(nodes) != 1:
                raise ScenarioError(p["key"] + ".node", f"must select one node, got {len(nodes)}")
            dofs = model.dofs(nodes, ("r",))
            for ti in p["times"]:
                x = _interp(t, q[:, dofs], ti)
                for i in range(d):
                    out[f"{name}.{_AXES[i]}@{ti:g}"] = float(x[i])
        elif p["type"] in ("max", "min"):
            if p["body"] is None:
                if p["nodes"] is not None:
                    raise ScenarioError(p["key"] + ".nodes", "nodes needs a body")
                nodes = np.arange(len(model.node_kinds))
                nodes = np.array([n for n in nodes if "r" in model.node_kinds[n]])
            else:
                if p["body"] not in model.bodies:
                    raise ScenarioError(p["key"] + ".body", f"unknown body '{p['body']}'")
                b = model.bodies[p["body"]]
                nodes = b.nodes if p["nodes"] is None else _nodes(b, p["nodes"], p["key"] + ".nodes")
            dofs = model.dofs(nodes, ("r",)).reshape(-1, d)          # (n_nodes, d)
            of = p["of"]
            if of in ("x", "y", "z"):
                c = "xyz".index(of)
                if c >= d:
                    raise ScenarioError(p["key"] + ".of", f"'{of}' does not exist in {d}D")
                val = q[:, dofs[:, c]]
            elif of == "displacement":
                val = np.linalg.norm(q[:, dofs] - q[:1, dofs], axis=2)
            else:
                val = np.linalg.norm(v[:, dofs], axis=2)
            if val.size:
                per_t = val.max(axis=1) if p["type"] == "max" else val.min(axis=1)
                k = int(np.argmax(per_t) if p["type"] == "max" else np.argmin(per_t))
                out[name], out[f"{name}.t"] = float(per_t[k]), float(t[k])
        else:
            ts = [ev.t for ev in events if ev.name == p["event"]]
            out[name] = float(ts[0]) if ts else float("nan")
    return out


def standard_columns(sol, system) -> dict:
    """The standard columns that come from a :class:`~ancflex.integrate.Solution`."""
    st = sol.stats
    drift = rel = float("nan")
    if sol.energy is not None and len(sol.energy) > 1:
        drift = float(np.max(np.abs(sol.energy - sol.energy[0])))
        M = system.mass()
        kin = 0.5 * np.einsum("ij,ij->i", sol.v, (M @ sol.v.T).T)
        rel = drift / max(float(np.max(kin)), 1e-300)
    status = {0: "ok", 1: "terminated", 2: "ok", -1: "failed"}[sol.status]
    return {"status": status, "message": sol.message, "t_final": float(sol.t[-1]),
            "n_steps": int(st.get("n_steps", len(sol.t) - 1)),
            "n_newton": int(st.get("n_newton", 0)), "n_events": len(sol.events),
            "events": json.dumps([[ev.name, float(ev.t)] for ev in sol.events]),
            "energy_drift": drift, "energy_drift_rel": rel,
            "max_constraint_residual": float(st.get("max_constraint_residual", np.nan)),
            "sim_wall_time": float(st.get("wall_time", np.nan))}
