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
                                          ``stats/<name>`` at the end; ``complete`` (bool)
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

import h5py
import numpy as np

#: Flush after this many appended steps ...
FLUSH_EVERY = 100
#: ... or after this many seconds of wall time since the last flush.
FLUSH_INTERVAL = 2.0
#: Rows per chunk of the per-step datasets.
CHUNK_ROWS = 64

_SCALARS = ("constraint_residual", "velocity_constraint_residual", "energy", "h")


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
                 reduced=None):
        if int(flush_every) < 1:
            raise ValueError(f"flush_every must be >= 1, got {flush_every}")
        if reduced is not None and not (hasattr(reduced, "expand") and hasattr(reduced, "model")):
            raise TypeError("reduced must be a ReducedModel (with expand() and .model), got "
                            f"{type(reduced).__name__}")
        self.reduced = reduced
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
        self._f = f = h5py.File(self.path, "w")
        self.ndof = int(ndof) if red is None else int(red.model.ndof)
        f.attrs["ndof"] = self.ndof
        f.attrs["complete"] = False
        f.attrs["format"] = "ancflex-results-1"
        for k, val in (metadata or {}).items():
            f.attrs[k] = _attr_value(val)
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

    def append(self, t: float, q, v, a, lam, *, constraint_residual: float = np.nan,
               velocity_constraint_residual: float = np.nan, energy: float = np.nan,
               h: float = np.nan, n_newton: int = 0, **_ignored) -> None:
        """Append one step (kept in memory until the next flush; with ``reduced``, ``q, v, a``
        are reduced coordinates, expanded at the flush).  Other keywords are ignored."""
        self._file()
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
        f.attrs["complete"] = True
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


def read_metadata(path) -> dict:
    """Root attributes of a results file (metadata, status, ``stats/...``)."""
    with h5py.File(path, "r") as f:
        return {k: (v.item() if isinstance(v, np.generic) else v) for k, v in f.attrs.items()}


def read_results(path, coordinates: str = "full"):
    """Read a results file written by :class:`ResultsWriter` into a
    :class:`~ancflex.integrate.Solution` (``stats`` from the ``stats/...`` attributes).

    ``coordinates="reduced"`` returns, for a file of a reduced run, the reduced coordinates
    ``e, de, dde`` as ``q, v, a`` (events stay in full coordinates); the default is the full
    coordinates, for every file."""
    from ..integrate.base import Solution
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
    stats = {k[len("stats/"):]: (v.item() if isinstance(v, np.generic) else v)
             for k, v in attrs.items() if k.startswith("stats/")}
    if "status" in attrs:
        status, message = int(attrs["status"]), str(attrs["message"])
    else:
        status, message = -1, "incomplete file (the run did not finish)"
    energy = arrays["energy"]
    return Solution(
        t=arrays["t"], q=arrays["q"], v=arrays["v"], a=arrays["a"], lam=lam,
        n_active=arrays["n_active"].astype(int),
        constraint_residual=arrays["constraint_residual"],
        velocity_constraint_residual=arrays["velocity_constraint_residual"],
        energy=None if np.all(np.isnan(energy)) else energy, h=arrays["h"], events=events,
        status=status, message=message, success=status >= 0, stats=stats)
