"""Read a results file without the model: what is in it, a node's history, CSV export.

These are the library side of ``ancflex info``, ``ancflex plot`` and ``ancflex export``; each
works from the file alone (its ``/model`` group names the nodes, see
:mod:`ancflex.io.results`).
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import h5py
import numpy as np

from ..errors import InputError
from .results import Results, read_results

#: what ``plot`` and ``export`` can draw for a node, and its label
QUANTITIES = {"position": ("q", "position [m]"), "velocity": ("v", "velocity [m/s]"),
              "acceleration": ("a", "acceleration [m/s^2]")}


def open_results(path) -> Results:
    """:func:`read_results` with errors a user can act on (missing file, not HDF5, not ours)."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"results file '{p}' does not exist")
    if p.is_dir():
        if (p / "results.h5").exists():
            p = p / "results.h5"
        else:
            raise InputError(f"'{p}' is a directory without results.h5; give the file")
    if not h5py.is_hdf5(p):
        raise InputError(f"'{p}' is not an HDF5 file (ancflex writes results.h5 with `ancflex run`)")
    with h5py.File(p, "r") as f:
        if "t" not in f or "q" not in f:
            raise InputError(f"'{p}' is an HDF5 file but not an ancflex results file (no /t, /q)")
    return read_results(p)


def describe(path) -> str:
    """A plain-text description of a results file (``ancflex info``)."""
    res = open_results(path)
    a = res.attrs
    n = len(res.t)
    lines = [f"{path}: ancflex results ({a.get('format', 'unknown format')})"]
    if "name" in a:
        lines.append(f"scenario: {a['name']}" + (f" ({a['scenario']})" if "scenario" in a else ""))
    state = ("complete" if a.get("complete") else
             "INCOMPLETE (the run failed or was killed; every step written is kept)")
    lines.append(f"status: {state}; {res.message}")
    if n:
        span = f"t = {res.t[0]:.6g} .. {res.t[-1]:.6g} s"
        lines.append(f"steps: {n} rows ({span}), method {a.get('method', '?')}, "
                     f"h = {a.get('h', float('nan')):g} s")
    lines.append(f"coordinates: {res.q.shape[1]}" + (
        f" (reduced run: {a.get('reduced_ndof')} reduced coordinates under /reduced)"
        if a.get("reduced") else ""))
    if res.energy is not None and n > 1:
        drift = float(np.nanmax(np.abs(res.energy - res.energy[0])))
        lines.append(f"energy: E0 = {res.energy[0]:.6g} J, max |E - E0| = {drift:.3e} J")
    if res.events:
        lines.append(f"events: {len(res.events)}: " + ", ".join(
            f"{e.name} at t = {e.t:.6g} s" for e in res.events[:8])
            + (" ..." if len(res.events) > 8 else ""))
    from .results import read_reduction_switches
    fp = Path(path) / "results.h5" if Path(path).is_dir() else Path(path)
    sw = read_reduction_switches(fp)
    if sw is not None:
        ns = sw["t"].size
        lines.append(f"local-basis switches: {ns}" + (": " if ns else "") + ", ".join(
            f"{int(a_)} -> {int(b_)} at t = {t_:.6g} s (transfer residual {r_:.2e})"
            for t_, a_, b_, r_ in zip(sw["t"][:8], sw["from_basis"][:8], sw["to_basis"][:8],
                                      sw["position_residual"][:8]))
            + (" ..." if ns > 8 else ""))
    lay = res.layout
    if lay is None:
        lines.append("model: not described in this file (written without a model)")
    else:
        lines.append(f"model: {lay.n_nodes} nodes, dim {lay.dim}, element groups: " + ", ".join(
            f"{e['family']} x {len(e['scalar_connectivity'])} ({e['body']})" for e in lay.elements))
        for body, sets in lay.node_sets.items():
            lines.append(f"  body '{body}': {len(lay.bodies[body])} nodes; node sets: "
                         + ", ".join(sorted(sets)))
    if "units" in a:
        u = json.loads(a["units"])
        lines.append("units: " + ", ".join(f"{k} {v}" for k, v in u.items()))
    if "scenario_text" in a:
        lines.append(f"scenario text: stored ({len(str(a['scenario_text']).splitlines())} lines)")
    return "\n".join(lines)


def node_history(res: Results, node: str, quantity: str = "position") -> np.ndarray:
    """``(n_steps, dim)`` history of ``quantity`` at one node (a node set of one node, a
    ``BODY.SET`` or a node number)."""
    if quantity not in QUANTITIES:
        raise InputError(f"quantity must be one of {', '.join(QUANTITIES)}, got {quantity!r}")
    X = res.node(node, QUANTITIES[quantity][0])
    if X.ndim == 3:
        raise InputError(f"'{node}' is a set of {X.shape[1]} nodes: name one node (a set of one, "
                         f"or a node number)")
    return X


def plot(path, nodes: list[str], quantity: str, out) -> Path:
    """Components of ``quantity`` at ``nodes`` (or the energy, ``quantity='energy'``) against
    time, to a PNG."""
    from .plots import _mpl
    res = open_results(path)
    plt = _mpl()
    if quantity == "energy":
        if res.energy is None:
            raise InputError("this results file holds no energy")
        fig, ax = plt.subplots(figsize=(7, 3.8))
        ax.plot(res.t, res.energy, color="C0")
        ax.set_ylabel("total energy [J]")
        axes = [ax]
    else:
        if not nodes:
            raise InputError("name at least one node with --node (see `ancflex info FILE` for the "
                             "node sets)")
        dim = res.layout.dim if res.layout is not None else 3
        fig, axes = plt.subplots(dim, 1, figsize=(7, 2.2 * dim + 0.6), sharex=True)
        for k, node in enumerate(nodes):
            X = node_history(res, node, quantity)
            for i, ax in enumerate(axes):
                ax.plot(res.t, X[:, i], color=f"C{k}", label=node if i == 0 else None)
        for i, ax in enumerate(axes):
            ax.set_ylabel(f"{'xyz'[i]} {QUANTITIES[quantity][1]}")
            ax.grid(alpha=0.3)
            ax.ticklabel_format(axis="y", useOffset=False)
        axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time t [s]")
    axes[0].set_title(f"{Path(path).name}: {quantity}" + ("" if quantity == "energy" else
                                                             f" of {', '.join(nodes)}"))
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def export_csv(path, out, nodes: list[str], quantity: str = "position") -> Path:
    """Time, energy and the ``quantity`` components of ``nodes`` as one CSV table."""
    res = open_results(path)
    dim = res.layout.dim if res.layout is not None else 3
    cols = {"t [s]": res.t}
    if res.energy is not None:
        cols["energy [J]"] = res.energy
    unit = QUANTITIES[quantity][1].split()[-1] if quantity in QUANTITIES else ""
    for node in nodes:
        X = node_history(res, node, quantity)
        for i in range(dim):
            cols[f"{node} {quantity} {'xyz'[i]} {unit}"] = X[:, i]
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(list(cols))
        for row in zip(*cols.values()):
            w.writerow([repr(float(x)) for x in row])
    return out


def export_vtk(path, directory, every: int = 1) -> tuple[Path, int]:
    """Every ``every``-th step of a results file as ParaView files (``step_XXXX.vtu`` and
    ``results.pvd`` in ``directory``).  The model is rebuilt from the scenario text stored in
    the file, so the surfaces are the element interpolation itself; returns the collection and
    the number of frames."""
    from .export import write_pvd, write_vtu
    res = open_results(path)
    text = res.attrs.get("scenario_text")
    if text is None:
        raise InputError(f"{path} does not store its scenario text (written without one), so "
                         "its model cannot be rebuilt for VTK: rerun with `ancflex run`")
    if every < 1:
        raise InputError(f"--every must be >= 1, got {every}")
    from ..scenarios import build_model, load_scenario_text
    overrides = tuple(json.loads(res.attrs.get("overrides", "[]")))
    sc = load_scenario_text(str(text), res.attrs.get("scenario", "results.h5"), overrides)
    model = build_model(sc)
    model.finalize()
    if model.ndof != res.q.shape[1]:
        raise InputError(f"the stored scenario builds {model.ndof} coordinates, the file holds "
                         f"{res.q.shape[1]}: not the same model")
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    for old in list(d.glob("step_*.vtu")):
        old.unlink()
    idx = list(range(0, len(res.t), every))
    if idx[-1] != len(res.t) - 1:
        idx.append(len(res.t) - 1)
    entries = [(res.t[i], write_vtu(d / f"step_{k:04d}.vtu", model, res.q[i]))
               for k, i in enumerate(idx)]
    return write_pvd(d / "results.pvd", entries), len(entries)
