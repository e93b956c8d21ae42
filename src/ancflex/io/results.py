"""Incremental HDF5 results files.

Layout of a file written by :class:`ResultsWriter` (every dataset resizable along the first
axis, chunked, one row per accepted step):

========================================  =====================================================
``/t``                  (n,)              time
``/q``, ``/v``, ``/a``  (n, ndof)         coordinates, velocities, accelerations
``/lam``                (n, m_max)        multipliers, NaN-padded (``m_max`` grows as needed)
``/n_active``           (n,)              number of active constraints per step
``/constraint_residual``            (n,)  ``max |C|``
``/velocity_constraint_residual``   (n,)  ``max |C_q v + C_t|``
``/energy``             (n,)              ``system.energy(q, v)`` (NaN when not available)
``/h``, ``/n_newton``   (n,)              step length, Newton iterations
``/events/NNNN``        group per event   attrs ``name, kind, index, t, g, n_constraints_*,
                                          terminal``; datasets ``velocity_jump, impulse,
                                          multiplier_impulse``
root attributes                           ``ndof``, metadata (method, h, rho_inf, ...),
                                          ``status``, ``message``, ``success`` and
                                          ``stats/<name>`` at the end; ``complete`` (bool:
                                          false until the run ends, and on a failed run);
                                          ``units`` (JSON), ``scenario_text`` (the scenario
                                          file, when the run came from one)
========================================  =====================================================

When the writer knows the model (``ResultsWriter(path, model=model)``, what ``simulate`` and
``ancflex run`` do), the file also describes it, so it can be post-processed without
rebuilding the model (:class:`Results`):

========================================  =====================================================
``/model`` attributes                     ``dim``, ``n_nodes``, ``ndof``, ``layout`` (how a
                                          global coordinate is numbered)
``/model/node_kinds``   (n_nodes,)        coordinate kinds of each node, e.g. ``"r,r_x,r_y,r_xy"``
``/model/node_first_scalar`` (n_nodes,)   first scalar coordinate of each node
``/model/q0``           (ndof,)           reference coordinates
``/model/bodies/NAME/nodes``              global node ids of a body; ``node_sets/SET`` its
                                          named node sets (``corner_11``, ``edge_x0``, ...)
``/model/elements/NN``  group per         attrs ``family``, ``body``; ``scalar_connectivity``
element group                             (nel, nshape) and ``node_connectivity`` (nel, nodes)
========================================  =====================================================

A reduced run written with ``ResultsWriter(path, reduced=red)`` (what ``ancflex run`` does for
a scenario with a ``[reduction]`` table) has the same layout in **full** coordinates
(``/q = T e``, ``/v``, ``/a`` expanded, ``ndof`` the full model's; event ``velocity_jump`` and
``impulse`` expanded: ``T de`` and ``M T de``), plus:

========================================  =====================================================
root attributes ``reduced`` (True),       ``reduced_ndof``, ``full_ndof``
``/reduced/q``, ``/v``, ``/a`` (n, nr)    the reduced coordinates ``e``, ``de``, ``dde``
``/reduced/T_s_data, T_s_indices,         the scalar basis ``T_s`` (CSR, shape attribute
T_s_indptr``                              ``T_s_shape``); ``T = T_s ⊗ I_dim`` (attr ``dim``)
``/events/NNNN/velocity_jump_reduced``,   the event record in reduced coordinates
``impulse_reduced``
========================================  =====================================================

A run with local reduced bases (:func:`ancflex.reduction.local.simulate_local`,
``results=``) is written in full coordinates with ``/reduction/basis`` (n,) the basis of
every row and ``/reduction/switches/{t, from_basis, to_basis, position_residual,
velocity_residual, kinetic_energy_lost}`` (one entry per switch;
:func:`write_reduction_switches`, :func:`read_reduction_switches`).

The rows are kept in memory between flushes and written as one block per dataset (writing 13
datasets per step cost about 4.6 ms, more than a 108-coordinate step).  The file is flushed
every ``flush_every`` steps or ``flush_interval`` seconds (whichever comes first), at every
event and always on :meth:`ResultsWriter.finish` / :meth:`ResultsWriter.close`, so a failed
run keeps every step taken, and a crashed process (killed, out of memory) keeps every step up
to the last flush.  :func:`read_results` returns the
:class:`~ancflex.integrate.Solution`; a file without ``status`` (crashed run) is read with
``status = -1`` and ``message = 'incomplete file'``.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field

import h5py
import numpy as np

from ..errors import InputError
from ..integrate.base import Solution

#: Flush after this many appended steps ...
FLUSH_EVERY = 100
#: ... or after this many seconds of wall time since the last flush.
FLUSH_INTERVAL = 2.0
#: Rows per chunk of the per-step datasets.
CHUNK_ROWS = 64

_SCALARS = ("constraint_residual", "velocity_constraint_residual", "energy", "h")

#: SI units of every quantity in a results file
UNITS = {"length": "m", "mass": "kg", "time": "s", "force": "N", "moment": "N m",
         "energy": "J", "pressure": "Pa", "angle": "rad"}
#: how global coordinates are numbered (also stored in the file)
LAYOUT = ("global coordinate = s * dim + i for scalar coordinate s (a node and one of its "
          "coordinate kinds, node_first_scalar[node] + position of the kind in node_kinds) "
          "and component i")


def _attr_value(x):
    if isinstance(x, (bool, np.bool_, int, float, np.integer, np.floating, str)):
        return x
    if isinstance(x, np.ndarray):
        return x
    return json.dumps(x, default=str)


class ResultsWriter:
    """Append the steps of a run to an HDF5 file as they are taken.

    Parameters
    ----------
    path : str or os.PathLike
        Created or overwritten.
    flush_every : int
    flush_interval : float
        Seconds.
    compression : str, optional
        h5py compression filter for the array datasets (e.g. ``'gzip'``).
    reduced : ReducedModel, optional
        The run is of this reduced model: the states passed to :meth:`append` are reduced
        coordinates; the file holds them expanded (full coordinates) and, under ``/reduced``,
        as they are, with the basis.

    Use as ``simulate(..., writer=ResultsWriter(path))`` or ``writer=path``; or by hand::

        with ResultsWriter("run.h5") as w:
            w.begin(ndof, metadata={...})
            w.append(t, q, v, a, lam, constraint_residual=..., energy=...)
            w.finish(status=0, message="done", stats={...})
    """

    def __init__(self, path, *, flush_every: int = FLUSH_EVERY,
                 flush_interval: float = FLUSH_INTERVAL, compression: str | None = None,
                 reduced=None, model=None, scenario_text: str | None = None,
                 append: bool = False):
        if int(flush_every) < 1:
            raise ValueError(f"flush_every must be >= 1, got {flush_every}")
        if reduced is not None and not (hasattr(reduced, "expand") and hasattr(reduced, "model")):
            raise TypeError("reduced must be a ReducedModel (with expand() and .model), got "
                            f"{type(reduced).__name__}")
        self.reduced = reduced
        self.model = model if model is not None or reduced is None else reduced.model
        self.scenario_text = scenario_text
        self.append_mode = bool(append)
        self._skip_first = False
        self._rows: list[tuple] = []
        self.path = os.fspath(path)
        self.flush_every = int(flush_every)
        self.flush_interval = float(flush_interval)
        self.compression = compression
        self._f: h5py.File | None = None
        self.n = 0
        self.n_events = 0
        self._since_flush = 0
        self._last_flush = time.monotonic()

    # -------------------------------------------------------------- context manager
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    # -------------------------------------------------------------- writing
    def begin(self, ndof: int, *, metadata: dict | None = None) -> None:
        """Create the file and the (empty) datasets.

        ``ndof`` is the size of the states passed to :meth:`append` (with ``reduced``: the
        reduced model's ``ndof``; the file's ``ndof`` is then the full model's)."""
        self._rows = []
        self._row_ndof = int(ndof)
        red = self.reduced
        if red is not None and int(ndof) != red.ndof:
            raise ValueError(f"ResultsWriter: the reduced model has {red.ndof} coordinates, the "
                             f"run {ndof}")
        if self.append_mode:
            self._continue(metadata or {})
            return
        self._f = f = h5py.File(self.path, "w")
        self.ndof = int(ndof) if red is None else int(red.model.ndof)
        f.attrs["ndof"] = self.ndof
        f.attrs["complete"] = False
        f.attrs["format"] = "ancflex-results-1"
        f.attrs["units"] = json.dumps(UNITS)
        for k, val in (metadata or {}).items():
            f.attrs[k] = _attr_value(val)
        if self.scenario_text is not None:
            f.attrs["scenario_text"] = str(self.scenario_text)
        if self.model is not None and hasattr(self.model, "node_kinds"):
            write_model_description(f, self.model)
        kw = dict(compression=self.compression) if self.compression else {}
        f.create_dataset("t", shape=(0,), maxshape=(None,), chunks=(CHUNK_ROWS,), dtype="f8")
        for name in ("q", "v", "a"):
            f.create_dataset(name, shape=(0, self.ndof), maxshape=(None, self.ndof),
                             chunks=(CHUNK_ROWS, max(self.ndof, 1)), dtype="f8", **kw)
        f.create_dataset("lam", shape=(0, 0), maxshape=(None, None), chunks=(CHUNK_ROWS, 8),
                         dtype="f8", fillvalue=np.nan)
        f.create_dataset("n_active", shape=(0,), maxshape=(None,), chunks=(CHUNK_ROWS,),
                         dtype="i8")
        f.create_dataset("n_newton", shape=(0,), maxshape=(None,), chunks=(CHUNK_ROWS,),
                         dtype="i8")
        for name in _SCALARS:
            f.create_dataset(name, shape=(0,), maxshape=(None,), chunks=(CHUNK_ROWS,),
                             dtype="f8", fillvalue=np.nan)
        f.create_group("events")
        if red is not None:
            f.attrs["reduced"] = True
            f.attrs["reduced_ndof"] = red.ndof
            f.attrs["full_ndof"] = red.model.ndof
            g = f.create_group("reduced")
            g.attrs["dim"] = red.dim
            g.attrs["description"] = ("q, v, a of the root are T e, T de, T dde (full "
                                      "coordinates); here the reduced e, de, dde; T = T_s (x) I_dim")
            for name in ("q", "v", "a"):
                g.create_dataset(name, shape=(0, red.ndof), maxshape=(None, red.ndof),
                                 chunks=(CHUNK_ROWS, max(red.ndof, 1)), dtype="f8", **kw)
            Ts = red.T_s
            if Ts is None:                   # a vector basis (issue 8): the dense T itself
                g.attrs["description"] = "q, v, a of the root are T e, T de, T dde; here e, de, dde"
                g.create_dataset("T", data=np.asarray(red.T, dtype=float))
            else:
                g.create_dataset("T_s_data", data=np.asarray(Ts.data, dtype=float))
                g.create_dataset("T_s_indices", data=np.asarray(Ts.indices, dtype=np.int64))
                g.create_dataset("T_s_indptr", data=np.asarray(Ts.indptr, dtype=np.int64))
                g.attrs["T_s_shape"] = np.asarray(Ts.shape, dtype=np.int64)
        f.flush()

    def _continue(self, metadata: dict) -> None:
        """Reopen an unfinished file to continue its run (``append=True``): the rows already
        there stay, the resumed run's first row (the last row of the file) is not repeated."""
        self._f = f = h5py.File(self.path, "r+")
        full = self.ndof = int(self.reduced.model.ndof if self.reduced is not None
                               else self._row_ndof)
        if int(f.attrs.get("ndof", -1)) != full or ("reduced" in f) != (self.reduced is not None):
            f.close()
            self._f = None
            raise ValueError(f"ResultsWriter(append=True): {self.path} holds another model "
                             f"({f.attrs.get('ndof')} coordinates); cannot continue it")
        for k in [k for k in f.attrs if k.startswith("stats/")] + ["status", "message", "success"]:
            if k in f.attrs:
                del f.attrs[k]
        f.attrs["complete"] = False
        resumed = list(np.atleast_1d(f.attrs.get("resumed_at", np.zeros(0))))
        f.attrs["resumed_at"] = np.asarray(resumed + [float(metadata.get("t0", np.nan))])
        self.n = int(f["t"].shape[0])
        self.n_events = len(f["events"])
        self._skip_first = self.n > 0
        f.flush()

    def append(self, t: float, q, v, a, lam, *, constraint_residual: float = np.nan,
               velocity_constraint_residual: float = np.nan, energy: float = np.nan,
               h: float = np.nan, n_newton: int = 0, **_ignored) -> None:
        """Append one step (kept in memory until the next flush; with ``reduced``, ``q, v, a``
        are reduced coordinates, expanded at the flush).  Other keywords are ignored."""
        self._file()
        if self._skip_first:        # resumed run: its initial state is the file's last row
            self._skip_first = False
            return
        row = []
        for name, x in (("q", q), ("v", v), ("a", a)):
            x = np.array(x, dtype=float).reshape(-1)
            if x.size != self._row_ndof:
                raise ValueError(f"ResultsWriter.append: {name} has {x.size} entries, expected "
                                 f"{self._row_ndof}")
            row.append(x)
        self._rows.append((float(t), *row, np.array(lam, dtype=float).reshape(-1),
                           constraint_residual, velocity_constraint_residual, energy, h,
                           int(n_newton)))
        self.n += 1
        self._since_flush += 1
        if (self._since_flush >= self.flush_every
                or time.monotonic() - self._last_flush >= self.flush_interval):
            self.flush()

    def _write_rows(self) -> None:
        """Write the buffered rows as one block per dataset."""
        rows = self._rows
        if not rows or self._f is None:
            return
        f = self._f
        i0 = f["t"].shape[0]
        k = len(rows)
        i1 = i0 + k
        cols = list(zip(*rows))
        f["t"].resize((i1,))
        f["t"][i0:i1] = cols[0]
        for name, block in (("q", cols[1]), ("v", cols[2]), ("a", cols[3])):
            X = np.stack(block)
            if self.reduced is not None:
                ds = f[f"reduced/{name}"]
                ds.resize((i1, self._row_ndof))
                ds[i0:i1] = X
                X = self.reduced.expand(X)
            f[name].resize((i1, self.ndof))
            f[name][i0:i1] = X
        lam = cols[4]
        ds = f["lam"]
        width = max([ds.shape[1]] + [x.size for x in lam])
        ds.resize((i1, width))
        if width:
            L = np.full((k, width), np.nan)
            for r, x in enumerate(lam):
                L[r, : x.size] = x
            ds[i0:i1] = L
        for name, block in (("n_active", [x.size for x in lam]), ("n_newton", cols[9]),
                            ("constraint_residual", cols[5]),
                            ("velocity_constraint_residual", cols[6]), ("energy", cols[7]),
                            ("h", cols[8])):
            f[name].resize((i1,))
            f[name][i0:i1] = np.asarray(block)
        self._rows = []

    def add_event(self, rec) -> None:
        """Store one :class:`~ancflex.integrate.EventRecord`."""
        f = self._file()
        g = f["events"].create_group(f"{self.n_events:04d}")
        for k in ("name", "kind", "index", "t", "g", "n_constraints_before",
                  "n_constraints_after", "terminal"):
            g.attrs[k] = getattr(rec, k)
        red = self.reduced
        for k in ("velocity_jump", "impulse", "multiplier_impulse"):
            x = np.asarray(getattr(rec, k), dtype=float)
            if red is not None and k != "multiplier_impulse":
                g.create_dataset(k + "_reduced", data=x)
                dv = red.expand(np.asarray(rec.velocity_jump, dtype=float))
                # full coordinates: the velocity jump T de and the momentum jump M T de
                x = dv if k == "velocity_jump" else np.asarray(red.model.mass() @ dv).reshape(-1)
            g.create_dataset(k, data=x)
        self.n_events += 1
        self.flush()

    def finish(self, *, status: int, message: str, stats: dict | None = None) -> None:
        """Write the final status, message and counters, and flush."""
        f = self._file()
        f.attrs["status"] = int(status)
        f.attrs["message"] = str(message)
        f.attrs["success"] = bool(status >= 0)
        for k, val in (stats or {}).items():
            f.attrs[f"stats/{k}"] = _attr_value(val)
        # complete: the run reached its end (or a terminal event / callback stop) and every
        # step is in the file; a failed run's file keeps its steps but is not complete
        f.attrs["complete"] = bool(status >= 0)
        self.flush()

    def flush(self) -> None:
        """Write the buffered steps and flush the file."""
        self._write_rows()
        if self._f is not None:
            self._f.flush()
        self._since_flush = 0
        self._last_flush = time.monotonic()

    def close(self) -> None:
        self._write_rows()
        if self._f is not None:
            self._f.flush()
            self._f.close()
            self._f = None

    def _file(self) -> h5py.File:
        if self._f is None:
            raise RuntimeError("ResultsWriter: call begin() first (or the file is closed)")
        return self._f


#: fields of a basis switch of a local-basis run (``/reduction/switches``), in this order
SWITCH_FIELDS = ("t", "from_basis", "to_basis", "position_residual", "velocity_residual",
                 "kinetic_energy_lost")


def write_reduction_switches(path, switches, basis=None) -> None:
    """Store the basis switches of a local-basis run (records with the attributes of
    :data:`SWITCH_FIELDS`, e.g. :class:`ancflex.reduction.local.Switch`) under
    ``/reduction/switches`` of the results file ``path``, one dataset per field (one entry
    per switch), and, when given, the basis index of every row as ``/reduction/basis``."""
    with h5py.File(path, "a") as f:
        g = f.require_group("reduction")
        for name in ("switches", "basis"):
            if name in g:
                del g[name]
        gs = g.create_group("switches")
        for k in SWITCH_FIELDS:
            dt = np.int64 if k in ("from_basis", "to_basis") else np.float64
            gs.create_dataset(k, data=np.array([getattr(s, k) for s in switches], dtype=dt))
        gs.attrs["description"] = (
            "local reduced bases: at t the run moved from basis from_basis to to_basis; "
            "position_residual = ||T' e' - q|| / ||q - q_ref||, velocity_residual = "
            "||T' de' - v|| / ||v|| (the transfer), kinetic_energy_lost [J]")
        if basis is not None:
            g.create_dataset("basis", data=np.asarray(basis, dtype=np.int64))


def read_reduction_switches(path) -> dict | None:
    """The switches of ``/reduction/switches`` as a dict of arrays (:data:`SWITCH_FIELDS`,
    plus ``basis`` per row when stored), or None when the file has none."""
    with h5py.File(path, "r") as f:
        if "reduction/switches" not in f:
            return None
        g = f["reduction"]
        out = {k: g["switches"][k][()] for k in SWITCH_FIELDS}
        if "basis" in g:
            out["basis"] = g["basis"][()]
        return out


def write_model_description(f: h5py.File, model) -> None:
    """Write the ``/model`` group (nodes, kinds, layout, node sets, connectivity) of a full
    :class:`~ancflex.model.Model` into an open results file."""
    g = f.create_group("model")
    g.attrs["dim"] = int(model.dim)
    g.attrs["n_nodes"] = len(model.node_kinds)
    g.attrs["ndof"] = int(model.ndof)
    g.attrs["layout"] = LAYOUT
    g.create_dataset("node_kinds", data=np.array([",".join(k) for k in model.node_kinds],
                                                 dtype=h5py.string_dtype()))
    first = np.asarray(model._node_first, dtype=np.int64)
    g.create_dataset("node_first_scalar", data=first)
    g.create_dataset("q0", data=np.asarray(model.reference_coordinates(), dtype=float))
    # scalar coordinate -> node, for the node connectivity of each element group
    owner = np.empty(model.nscalar, dtype=np.int64)
    for n, (s0, kinds) in enumerate(zip(first, model.node_kinds)):
        owner[s0:s0 + len(kinds)] = n
    gb = g.create_group("bodies")
    for name, body in model.bodies.items():
        b = gb.create_group(name)
        b.create_dataset("nodes", data=np.asarray(body.nodes, dtype=np.int64))
        ns = b.create_group("node_sets")
        for sname, ids in body.node_sets.items():
            ns.create_dataset(sname, data=np.asarray(ids, dtype=np.int64))
    ge = g.create_group("elements")
    for k, grp in enumerate(model.groups):
        e = ge.create_group(f"{k:02d}")
        e.attrs["family"] = type(grp.family).__name__
        e.attrs["body"] = str(grp.body)
        conn = np.asarray(grp.scalar_conn, dtype=np.int64)
        e.create_dataset("scalar_connectivity", data=conn)
        nodes = owner[conn]
        # keep each element's nodes once, in order of first appearance
        keep = np.ones(nodes.shape, dtype=bool)
        keep[:, 1:] = nodes[:, 1:] != nodes[:, :-1]
        width = int(keep.sum(axis=1).max()) if nodes.size else 0
        e.create_dataset("node_connectivity",
                         data=np.stack([row[m][:width] for row, m in zip(nodes, keep)])
                         if nodes.size else np.zeros((0, 0), dtype=np.int64))


def read_metadata(path) -> dict:
    """Root attributes of a results file (metadata, status, ``stats/...``)."""
    with h5py.File(path, "r") as f:
        return {k: (v.item() if isinstance(v, np.generic) else v) for k, v in f.attrs.items()}


@dataclass
class ModelLayout:
    """What a results file says about its model (the ``/model`` group): enough to find a
    node's coordinates without rebuilding the model."""

    dim: int
    node_kinds: list[tuple[str, ...]]
    node_first_scalar: np.ndarray
    q0: np.ndarray
    bodies: dict[str, np.ndarray]
    node_sets: dict[str, dict[str, np.ndarray]]
    elements: list[dict]

    @property
    def n_nodes(self) -> int:
        return len(self.node_kinds)

    def coordinates(self, node: int, kind: str = "r") -> np.ndarray:
        """Global coordinate numbers of ``kind`` at ``node``, shape (dim,)."""
        if not 0 <= node < self.n_nodes:
            raise InputError(f"node {node} does not exist: the model has nodes 0..{self.n_nodes - 1}")
        kinds = self.node_kinds[node]
        if kind not in kinds:
            raise InputError(f"node {node} has no coordinate '{kind}'; it has {', '.join(kinds)}")
        s = int(self.node_first_scalar[node]) + kinds.index(kind)
        return s * self.dim + np.arange(self.dim)

    def nodes(self, name) -> np.ndarray:
        """Global node ids of a node given as a number, a set name (``corner_11``; unique over
        the bodies) or ``BODY.SET`` (``plate.corner_11``)."""
        if isinstance(name, (int, np.integer)):
            return np.array([int(name)])
        name = str(name)
        if name.lstrip("-").isdigit():
            return np.array([int(name)])
        if "." in name:
            body, sname = name.split(".", 1)
            if body not in self.node_sets:
                raise InputError(f"no body '{body}' in the results file; bodies: "
                                 f"{', '.join(self.node_sets) or 'none'}")
            sets = self.node_sets[body]
            if sname not in sets:
                raise InputError(f"body '{body}' has no node set '{sname}'; it has: "
                                 f"{', '.join(sorted(sets))}")
            return sets[sname]
        hits = [b for b, sets in self.node_sets.items() if name in sets]
        if not hits:
            known = sorted({s for sets in self.node_sets.values() for s in sets})
            raise InputError(f"no node set '{name}' in the results file; known: "
                             f"{', '.join(known) or 'none'} (or give a node number)")
        if len(hits) > 1:
            raise InputError(f"node set '{name}' exists in bodies {', '.join(hits)}: write "
                             f"BODY.{name}")
        return self.node_sets[hits[0]][name]


@dataclass
class Results(Solution):
    """A :class:`~ancflex.integrate.Solution` read from a file, with the model's layout
    (``None`` for files written without a model) and the file's attributes."""

    layout: ModelLayout | None = None
    attrs: dict = field(default_factory=dict)

    def node(self, name, what: str = "q", kind: str = "r") -> np.ndarray:
        """History of one node: ``what`` in ``q`` (position for ``kind='r'``), ``v``, ``a``;
        shape (n_steps, dim), or (n_steps, k, dim) for a node set of k nodes.

        >>> read_results("out/run/results.h5").node("corner_11")[-1]   # doctest: +SKIP
        """
        if self.layout is None:
            raise InputError("this results file has no /model group (written without a model): "
                             "node names are unknown")
        if what not in ("q", "v", "a"):
            raise InputError(f"what must be 'q', 'v' or 'a', got {what!r}")
        X = getattr(self, what)
        ids = self.layout.nodes(name)
        cols = np.stack([self.layout.coordinates(int(n), kind) for n in ids])
        out = X[:, cols]
        return out[:, 0, :] if len(ids) == 1 else out


def _read_layout(f: h5py.File) -> ModelLayout | None:
    if "model" not in f:
        return None
    g = f["model"]
    kinds = [(k.decode() if isinstance(k, bytes) else str(k)).split(",")
             for k in g["node_kinds"][()]]
    bodies, sets = {}, {}
    for name, b in g["bodies"].items():
        bodies[name] = b["nodes"][()]
        sets[name] = {k: v[()] for k, v in b["node_sets"].items()}
    elements = [{"family": str(e.attrs["family"]), "body": str(e.attrs["body"]),
                 "scalar_connectivity": e["scalar_connectivity"][()],
                 "node_connectivity": e["node_connectivity"][()]}
                for _, e in sorted(g["elements"].items())]
    return ModelLayout(dim=int(g.attrs["dim"]), node_kinds=[tuple(k) for k in kinds],
                       node_first_scalar=g["node_first_scalar"][()], q0=g["q0"][()],
                       bodies=bodies, node_sets=sets, elements=elements)


def read_results(path, coordinates: str = "full") -> Results:
    """Read a results file written by :class:`ResultsWriter` into :class:`Results` (a
    :class:`~ancflex.integrate.Solution` with the model layout; ``stats`` from the
    ``stats/...`` attributes).

    ``coordinates="reduced"`` returns, for a file of a reduced run, the reduced coordinates
    ``e, de, dde`` as ``q, v, a`` (events stay in full coordinates); the default is the full
    coordinates, for every file."""
    from ..integrate.events import EventRecord

    if coordinates not in ("full", "reduced"):
        raise ValueError(f"coordinates must be 'full' or 'reduced', got {coordinates!r}")
    with h5py.File(path, "r") as f:
        n = f["t"].shape[0]
        arrays = {k: f[k][:n] for k in ("t", "q", "v", "a", "n_active", "n_newton", *_SCALARS)}
        if coordinates == "reduced":
            if "reduced" not in f:
                raise ValueError(f"{path} is not the results file of a reduced run")
            for k in ("q", "v", "a"):
                arrays[k] = f["reduced"][k][:n]
        lam = f["lam"][:n]
        events = []
        for key in sorted(f["events"]):
            g = f["events"][key]
            at = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in g.attrs.items()}
            events.append(EventRecord(
                name=str(at["name"]), kind=str(at["kind"]), index=int(at["index"]),
                t=float(at["t"]), g=float(at["g"]),
                n_constraints_before=int(at["n_constraints_before"]),
                n_constraints_after=int(at["n_constraints_after"]),
                velocity_jump=g["velocity_jump"][()], impulse=g["impulse"][()],
                multiplier_impulse=g["multiplier_impulse"][()], terminal=bool(at["terminal"])))
        attrs = dict(f.attrs)
        layout = _read_layout(f)
    stats = {k[len("stats/"):]: (v.item() if isinstance(v, np.generic) else v)
             for k, v in attrs.items() if k.startswith("stats/")}
    if "status" in attrs:
        status, message = int(attrs["status"]), str(attrs["message"])
    else:
        status, message = -1, "incomplete file (the run did not finish)"
    energy = arrays["energy"]
    return Results(
        t=arrays["t"], q=arrays["q"], v=arrays["v"], a=arrays["a"], lam=lam,
        n_active=arrays["n_active"].astype(int),
        constraint_residual=arrays["constraint_residual"],
        velocity_constraint_residual=arrays["velocity_constraint_residual"],
        energy=None if np.all(np.isnan(energy)) else energy, h=arrays["h"], events=events,
        status=status, message=message, success=status >= 0, stats=stats, layout=layout,
        attrs={k: (v.item() if isinstance(v, np.generic) else v) for k, v in attrs.items()})
