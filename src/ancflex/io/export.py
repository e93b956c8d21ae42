"""Export deformed shapes to VTK (``.vtu``, for ParaView) with meshio, during or after a run.

Elements are sampled, not their nodes: a bicubic plate element becomes an ``n x n`` grid of
points joined by ``(n-1)^2`` quads, a cable or beam element a polyline of ``n`` points (planar
models get ``z = 0``), a rigid body one vertex at its centre.  Point data: ``displacement``
from the reference configuration.  The times are in the ``series.pvd`` collection (meshio's
VTU writer drops field data), so ParaView plays the series on the true time axis.

* :func:`shape_cells` -- points and cells of a model at coordinates ``q``;
* :func:`write_vtu` -- one file;
* :class:`VTKWriter` -- a writer for :func:`ancflex.integrate.simulate` that writes every
  ``every``-th step as it is taken (``DIR/step_XXXX.vtu``, ``XXXX`` the step number);
* :class:`EveryNth`, :class:`Tee` -- writer adaptors: keep every n-th step of a results
  writer (plus the last one and the steps at events), and fan one run out to several writers;
* :data:`BufferedResultsWriter` -- compatibility alias of
  :class:`~ancflex.io.results.ResultsWriter` (which now writes blocks of rows at its flushes).

A :class:`VTKWriter` given a reduced model (:class:`~ancflex.reduction.ReducedModel`) draws
the expanded full state ``T e`` of each step.
"""
from __future__ import annotations

import os
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from .results import ResultsWriter

#: Sample points per element edge (plates: n x n, lines: n).
DEFAULT_SAMPLES = 5
#: ``series.pvd`` is rewritten after this many new files (and at the end): rewriting it at
#: every file cost as much as the file itself.
PVD_EVERY = 10


def shape_cells(model, q: np.ndarray, n: int = DEFAULT_SAMPLES):
    """Sampled points (npts, 3) and meshio cell blocks ``[(type, conn), ...]`` at ``q``."""
    if int(n) < 2:
        raise ValueError(f"n (samples per element edge) must be >= 2, got {n}")
    model.finalize()
    q = np.asarray(q, dtype=float)
    pts, cells, off = [], [], 0
    for g in model.groups:
        fam = g.family
        X = model._element_coords(g, q)
        name = type(fam).__name__
        if name == "Plate":
            P = fam.points(X, n)                                  # (nel, n*n, 3), x fastest
            i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
            a = (j * n + i).ravel()
            quad = np.stack([a, a + 1, a + 1 + n, a + n], axis=1)  # (n-1)^2 quads per element
            conn = (np.arange(fam.nel)[:, None, None] * n * n + quad[None]).reshape(-1, 4)
            cells.append(("quad", conn + off))
        elif hasattr(fam, "points"):
            P = fam.points(X, n)                                  # (nel, n, dim)
            seg = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
            conn = (np.arange(fam.nel)[:, None, None] * n + seg[None]).reshape(-1, 2)
            cells.append(("line", conn + off))
        else:                                                     # rigid body: its centre
            P = X[:, :1, :]
            cells.append(("vertex", (np.arange(P.shape[0])[:, None] + off)))
        P = P.reshape(-1, P.shape[-1])
        if P.shape[1] == 2:
            P = np.column_stack([P, np.zeros(len(P))])
        pts.append(P)
        off += len(P)
    return np.concatenate(pts, axis=0), cells


def write_vtu(path, model, q: np.ndarray, *, t: float | None = None, n: int = DEFAULT_SAMPLES,
              reference: np.ndarray | None = None) -> Path:
    """Write the deformed shape at ``q`` to ``path`` (``.vtu``); ``t`` is not stored in the
    file (see :func:`write_pvd`)."""
    import meshio
    pts, cells = shape_cells(model, q, n)
    ref, _ = shape_cells(model, model.reference_coordinates() if reference is None else reference, n)
    mesh = meshio.Mesh(pts, cells, point_data={"displacement": pts - ref})
    path = Path(path)
    meshio.write(path, mesh, file_format="vtu")
    return path


def write_pvd(path, entries) -> Path:
    """A ParaView collection ``path`` of ``(time, file)`` pairs (files relative to it)."""
    path = Path(path)
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">', "  <Collection>"]
    for t, f in entries:
        rel = os.path.relpath(f, path.parent)
        lines.append(f'    <DataSet timestep="{float(t)!r}" group="" part="0" file={quoteattr(rel)}/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    path.write_text("\n".join(lines))
    return path


class VTKWriter:
    """Writer (``begin``, ``append``, ``add_event``, ``finish``) exporting every ``every``-th
    step to ``directory/step_XXXX.vtu`` and the last step at :meth:`finish`; keeps
    ``directory/series.pvd`` up to date.  ``model`` may be a reduced model: the files then
    show its full model at the expanded coordinates ``T e``."""

    def __init__(self, model, directory, *, every: int = 10, n: int = DEFAULT_SAMPLES):
        if int(every) < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        # a reduced model: draw its full model at the expanded states T e
        self._expand = None
        if hasattr(model, "expand") and hasattr(model, "model"):
            self._expand, model = model.expand, model.model
        self.model, self.dir, self.every, self.n = model, Path(directory), int(every), int(n)
        self.files: list[tuple[float, Path]] = []
        self._i = 0
        self._last = None

    def begin(self, ndof, metadata=None):
        self.dir.mkdir(parents=True, exist_ok=True)
        self._ref = self.model.reference_coordinates()

    def _write(self, i, t, q):
        if self._expand is not None:
            q = self._expand(np.asarray(q, dtype=float))
        f = write_vtu(self.dir / f"step_{i:04d}.vtu", self.model, q, t=t, n=self.n, reference=self._ref)
        self.files.append((t, f))
        if (len(self.files) - 1) % PVD_EVERY == 0:   # the first file, then every PVD_EVERY-th
            write_pvd(self.dir / "series.pvd", self.files)

    def append(self, t, q, v, a, lam, **kw):
        if self._i % self.every == 0:
            self._write(self._i, t, q)
            self._last = None
        else:
            self._last = (self._i, t, np.array(q, dtype=float))
        self._i += 1

    def add_event(self, rec):
        pass

    def finish(self, **kw):
        if self._last is not None:
            self._write(*self._last)
            self._last = None
        if self.files:
            write_pvd(self.dir / "series.pvd", self.files)


class EveryNth:
    """Pass every ``n``-th step (0, n, 2n, ...), the step at every event and the last step
    to ``writer``; the rest is dropped."""

    def __init__(self, writer, n: int):
        if int(n) < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        self.writer, self.n = writer, int(n)
        self._i = 0
        self._held = None

    def begin(self, ndof, metadata=None):
        self.writer.begin(ndof, metadata=metadata)

    def append(self, *args, **kw):
        if self._i % self.n == 0:
            self.writer.append(*args, **kw)
            self._held = None
        else:
            self._held = (args, kw)
        self._i += 1

    def _release(self):
        if self._held is not None:
            args, kw = self._held
            self.writer.append(*args, **kw)
            self._held = None

    def add_event(self, rec):
        self._release()          # the post-event state of the step at the event
        self.writer.add_event(rec)

    def finish(self, **kw):
        self._release()
        self.writer.finish(**kw)


class Tee:
    """Send every call to several writers."""

    def __init__(self, *writers):
        self.writers = [w for w in writers if w is not None]

    def begin(self, ndof, metadata=None):
        for w in self.writers:
            w.begin(ndof, metadata=metadata)

    def append(self, *args, **kw):
        for w in self.writers:
            w.append(*args, **kw)

    def add_event(self, rec):
        for w in self.writers:
            w.add_event(rec)

    def finish(self, **kw):
        for w in self.writers:
            w.finish(**kw)


#: Compatibility alias: the buffered writer (rows written in blocks at each flush, same layout
#: and flush policy) is now :class:`ancflex.io.results.ResultsWriter` itself.
BufferedResultsWriter = ResultsWriter
