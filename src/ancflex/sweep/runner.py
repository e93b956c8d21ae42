"""Running a sweep: one task per run on Dask distributed, one summary table.

Layout of the output directory::

    OUT/sweep.json              the sweep: scenario, base overrides, every run's parameters
    OUT/run_NNNN/results.h5     each run's results (ancflex.io.results layout)
    OUT/run_NNNN/row.json       its summary row, written by the worker when the run ends
    OUT/summary.parquet         all rows (summary.csv where pyarrow is absent), rewritten as
                                runs finish (at most every SUMMARY_INTERVAL s, and at the end)

A run is a pure function of its task (scenario data + overrides), so it can run on any worker;
Dask reschedules the task of a worker that dies (up to ``distributed.scheduler.
allowed-failures`` times, default 3).  ``resume=True`` keeps every run whose ``row.json``
exists and whose parameters are unchanged.
"""
from __future__ import annotations

import json
import logging
import os
import socket
import time
import tomllib
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import AncflexError, ScenarioError
from .probes import STANDARD_COLUMNS, evaluate_probes, probe_columns, standard_columns
from .spec import SweepSpec, _probe, canonical_key

#: Seconds between rewrites of the summary table while runs finish.
SUMMARY_INTERVAL = 1.0
#: Environment of local workers: one BLAS / OpenMP thread each (one process per core).
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "NUMBA_NUM_THREADS": "1"}


# ------------------------------------------------------------------------------- one run
def _atomic_json(path: Path, obj) -> None:
    tmp = path.with_suffix(path.suffix + f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(obj, indent=1, default=_json_default))
    os.replace(tmp, path)


def _json_default(x):
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def run_one(task: dict) -> dict:
    """Build and integrate one run of a sweep; never raises for a failing run.

    ``task``: ``index``, ``data`` (the scenario's TOML data), ``path``, ``overrides`` (list of
    ``(key, value)``), ``dir`` (the run's folder, or None: no files), ``probes``, ``results``
    (write results.h5).  Returns the row: standard columns and probes (no parameters)."""
    from .._threads import blas_threads
    from ..integrate import simulate
    from ..io.export import EveryNth
    from ..io.results import ResultsWriter
    from ..scenarios import build_run
    from ..scenarios.loader import parse_scenario

    wall0, cpu0 = time.perf_counter(), time.process_time()
    d = Path(task["dir"]) if task.get("dir") else None
    row: dict[str, Any] = {"run": int(task["index"]), "status": "error", "message": "",
                           "worker": f"{socket.gethostname()}:{os.getpid()}",
                           "dir": d.name if d else ""}
    probes = task.get("probes", [])
    dim = 3
    try:
        with blas_threads():
            sc = parse_scenario(task["data"], task["overrides"])
            dim = sc.dim
            sc.path = Path(task["path"]) if task.get("path") else None
            r = build_run(sc)
            system = r.system
            reduced = system is not r.model
            h5 = None
            if d is not None:
                d.mkdir(parents=True, exist_ok=True)
            if d is not None and task.get("results", True):
                h5 = ResultsWriter(d / "results.h5", reduced=system if reduced else None,
                                   model=r.model)
            writer = None if h5 is None else (h5 if r.output == 1 else EveryNth(h5, r.output))
            meta = {"scenario": str(task.get("path") or ""), "name": sc.name,
                    "sweep_run": int(task["index"]),
                    "overrides": json.dumps([[k, v] for k, v in task["overrides"]],
                                            default=_json_default)}
            try:
                sol = simulate(system, r.t_span, r.h, events=r.events, writer=writer,
                               progress=False, throw=False, metadata=meta, **r.options)
            finally:
                if h5 is not None:
                    h5.close()
            q, v = sol.q, sol.v
            if reduced:                                   # probes in full coordinates
                q, v = system.expand(q.T).T, system.expand(v.T).T
            row.update(standard_columns(sol, system))
            row.update(evaluate_probes(probes, r.model, sol.t, q, v, sol.events))
    except AncflexError as exc:
        row["message"] = f"{type(exc).__name__}: {exc}"
    except Exception as exc:                         # a bug or a library error: keep going
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        row["message"] = (f"{type(exc).__name__}: {exc} (at {Path(tb.filename).name}:"
                          f"{tb.lineno})")
    for col in probe_columns(probes, dim):
        row.setdefault(col, float("nan"))
    row["wall_time"] = time.perf_counter() - wall0
    row["cpu_time"] = time.process_time() - cpu0
    if d is not None:
        d.mkdir(parents=True, exist_ok=True)
        _atomic_json(d / "row.json", {"overrides": [[k, v] for k, v in task["overrides"]],
                                      "row": row})
    return row


# ------------------------------------------------------------------------------- table
def _param_value(v):
    if isinstance(v, (bool, int, float, str)):
        return v
    return json.dumps(v, default=_json_default)


def summary_frame(rows: list[dict], params: list[dict], keys: list[str], probe_cols: list[str]):
    """The summary as a pandas DataFrame with fixed columns and dtypes: ``run``, one column
    per varied key (float64 / int64 / bool / str; lists as JSON strings), the standard
    columns, the probes (float64)."""
    import pandas as pd
    cols: dict[str, Any] = {"run": pd.array([r["run"] for r in rows], dtype="int64")}
    for k in keys:
        vals = [_param_value(p[k]) for p in (params[r["run"]] for r in rows)]
        if vals and all(isinstance(x, bool) for x in vals):
            dtype = "bool"
        elif vals and all(isinstance(x, int) and not isinstance(x, bool) for x in vals):
            dtype = "int64"
        elif vals and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in vals):
            dtype = "float64"
        else:
            dtype, vals = "str", [str(x) for x in vals]
        cols[k] = pd.array(vals, dtype=dtype) if vals else pd.array([], dtype="float64")
    std = {c: t for c, t in STANDARD_COLUMNS.items() if c != "run"}
    for c in ("status", "message"):
        cols[c] = pd.array([r.get(c, "") for r in rows], dtype="str")
    for c in probe_cols:
        cols[c] = pd.array([float(r.get(c, np.nan)) for r in rows], dtype="float64")
    for c, t in std.items():
        if c in ("status", "message"):
            continue
        default = {"int64": 0, "float64": np.nan, "str": ""}[t]
        vals = [r.get(c, default) for r in rows]
        cols[c] = pd.array([float(x) for x in vals] if t == "float64" else vals, dtype=t)
    return pd.DataFrame(cols)


def _have_pyarrow() -> bool:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return False
    return True


def write_summary(df, out: Path, fmt: str = "auto") -> Path:
    """Write the table atomically: ``summary.parquet`` (``fmt='parquet'``, or ``'auto'`` with
    pyarrow installed) or ``summary.csv``."""
    if fmt == "auto":
        fmt = "parquet" if _have_pyarrow() else "csv"
    path = out / f"summary.{fmt}"
    tmp = out / f".summary.{fmt}.tmp"
    if fmt == "parquet":
        df.to_parquet(tmp, index=False)
    elif fmt == "csv":
        df.to_csv(tmp, index=False)
    else:
        raise ValueError(f"summary format must be 'auto', 'parquet' or 'csv', got {fmt!r}")
    os.replace(tmp, path)
    return path


def read_summary(out) -> Any:
    """The summary table of a sweep directory (Parquet, else CSV) as a DataFrame."""
    import pandas as pd
    out = Path(out)
    if (out / "summary.parquet").exists():
        return pd.read_parquet(out / "summary.parquet")
    path = out / "summary.csv"
    header = pd.read_csv(path, nrows=0).columns
    text = {c: "str" for c, t in STANDARD_COLUMNS.items() if t == "str" and c in header}
    df = pd.read_csv(path, dtype=text)
    for c in text:
        df[c] = df[c].fillna("")
    return df


# ------------------------------------------------------------------------------- executors
class _Serial:
    """Runs tasks in this process, one by one (``scheduler='serial'``)."""

    def run(self, tasks, on_row, fn=None):
        for t in tasks:
            on_row(t["index"], (fn or run_one)(t))

    def close(self):
        pass


class _Dask:
    def __init__(self, scheduler, n_workers: int | None):
        from distributed import Client, LocalCluster
        self.cluster = None
        self.own_client = True
        if isinstance(scheduler, Client):
            self.client, self.own_client = scheduler, False
        elif scheduler is None or scheduler == "local":
            n = n_workers or os.cpu_count() or 1
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                        dashboard_address=":0", silence_logs=logging.ERROR,
                                        env=dict(WORKER_ENV))
            self.client = Client(self.cluster)
        else:
            self.client = Client(scheduler)

    def run(self, tasks, on_row, fn=None):
        from distributed import as_completed
        futs = {}
        for t in tasks:
            f = self.client.submit(fn or run_one, t, pure=False, key=f"ancflex-run-{t['index']:05d}-"
                                   f"{os.getpid()}-{time.time_ns()}")
            futs[f] = t["index"]
        for f in as_completed(list(futs)):
            i = futs[f]
            try:
                row = f.result()
            except Exception as exc:        # KilledWorker after allowed-failures, lost client
                row = {"run": i, "status": "error",
                       "message": f"{type(exc).__name__}: {exc}"}
            on_row(i, row)

    def close(self):
        if self.own_client:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()


# ------------------------------------------------------------------------------- the API
def _probes_from(items) -> list[dict]:
    from ..scenarios.schema import Table
    out = []
    for i, p in enumerate(items or []):
        t = Table(dict(p), f"probes[{i}]")
        out.append(_probe(t, i))
    return out


def _comparable(x):
    return json.loads(json.dumps(x, default=_json_default))


def sweep(scenario, *, vary: dict | None = None, zip: dict | None = None,
          sample: dict | None = None, n_samples: int | None = None, seed: int | None = None,
          log: list | None = None, probes: list[dict] | None = None, overrides=None,
          out=None, scheduler=None, n_workers: int | None = None, resume: bool = False,
          retry_failed: bool = False, progress: bool | None = None, results: bool | None = None,
          summary_format: str = "auto", echo=None, dry_run: bool = False):
    """Run a parameter sweep of a scenario and return its summary table (pandas DataFrame).

    Parameters
    ----------
    scenario : str or Path
        Scenario file; its ``[sweep]`` table (:mod:`ancflex.sweep.spec`) gives the default
        axes, probes and output directory.
    vary : dict ``{key: [values]}``
        Grid axes added to the table's ``grid`` (Cartesian product).
    zip : dict ``{key: [values]}``
        Zipped lists (one length), added to the table's ``zip``.
    sample, n_samples, seed, log
        Latin-hypercube samples: ``sample = {key: (lo, hi)}``, ``n_samples`` points,
        ``seed``, ``log`` = keys sampled log-uniformly; they replace / update the table's
        ``[sweep.random]``.
    probes : list of dict
        More ``[[sweep.probes]]`` entries (:mod:`ancflex.sweep.probes`).
    overrides
        Base overrides applied to every run (``['dynamics.t_end=0.5', ...]``).
    out : path
        Output directory (default: ``[sweep] out``, else ``<scenario stem>_sweep``).
    scheduler : None | 'local' | 'serial' | 'tcp://host:8786' | distributed.Client
        None / 'local': a new ``LocalCluster`` of ``n_workers`` processes (default: one per
        core), one thread each, BLAS pinned to one thread; an address or a Client: that
        cluster; 'serial': in this process, one run after the other.
    resume : bool
        Keep the runs already finished in ``out`` (same parameters); ``retry_failed`` also
        reruns those whose status is ``failed`` or ``error``.
    progress : bool
        Progress bar over runs (default: when stderr is a terminal).
    results : bool
        Write every run's ``results.h5`` (default: ``[sweep] results``, true).
    summary_format : 'auto' | 'parquet' | 'csv'
    echo : callable, optional
        Called with one line about the cluster (workers, dashboard address) and the runs.
    dry_run : bool
        Return the runs' parameters (column ``run`` and one per key) without running or
        writing anything.

    Returns
    -------
    pandas.DataFrame, one row per run, ordered by run (also written to
    ``out/summary.parquet`` or ``out/summary.csv``).
    """
    import sys

    from ..scenarios.loader import parse_scenario
    from ..scenarios.overrides import parse_overrides

    path = Path(scenario)
    if not path.exists():
        raise ScenarioError("", f"scenario file '{path}' does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError("", f"{path} is not valid TOML: {exc}") from exc
    base = [(k, v) for k, v in parse_overrides(overrides)]
    sc = parse_scenario(data, base)                 # the base scenario must be valid
    table = sc.sections.get("sweep") or {}
    spec = SweepSpec(grid=dict(table.get("grid", {})), zip=dict(table.get("zip", {})),
                     random=dict(table["random"]) if table.get("random") else None,
                     probes=list(table.get("probes", [])) + _probes_from(probes))
    for k, v in (vary or {}).items():
        spec.grid[k] = list(v)
    for k, v in (zip or {}).items():
        spec.zip[k] = list(v)
    if sample or n_samples is not None or seed is not None or log is not None:
        r = spec.random or {"n": None, "seed": 0, "ranges": {}, "log": []}
        if sample:
            r["ranges"] = {k: [float(a), float(b)] for k, (a, b) in sample.items()}
        if n_samples is not None:
            r["n"] = int(n_samples)
        if seed is not None:
            r["seed"] = int(seed)
        if log is not None:
            r["log"] = list(log)
        if not r["n"] or r["n"] < 1:
            raise ScenarioError("sweep.random.n", "give the number of samples (n_samples >= 1)")
        from .spec import _check_random
        _check_random(r, "sweep.random")
        spec.random = r
    names = [p["name"] for p in spec.probes]
    if len(set(names)) != len(names):
        raise ScenarioError("sweep.probes", f"probe names must differ, got {names}")
    # one spelling per key: the column names
    spec.grid = {canonical_key(k): v for k, v in spec.grid.items()}
    spec.zip = {canonical_key(k): v for k, v in spec.zip.items()}
    if spec.random:
        spec.random["ranges"] = {canonical_key(k): v for k, v in spec.random["ranges"].items()}
        spec.random["log"] = [canonical_key(k) for k in spec.random["log"]]
    params = spec.runs()
    keys = spec.keys()
    if dry_run:
        import pandas as pd
        return pd.DataFrame([{"run": i, **{k: _param_value(p[k]) for k in keys}}
                             for i, p in enumerate(params)], columns=["run", *keys])
    if results is None:
        results = table.get("results", True)
    out = Path(out or table.get("out") or f"{path.stem}_sweep")
    out.mkdir(parents=True, exist_ok=True)
    base_key = [[str(k) if isinstance(k, str) else list(k), v] for k, v in base]
    record = _comparable({"scenario": str(path), "overrides": base_key,
                          "runs": [{"run": i, "params": p} for i, p in enumerate(params)]})
    if resume and (out / "sweep.json").exists():
        old = json.loads((out / "sweep.json").read_text())
        if old.get("overrides") != record["overrides"] or old.get("runs") != record["runs"]:
            raise ScenarioError("sweep", f"{out} holds a different sweep (parameters or base "
                                "overrides changed); use another --out or drop --resume")
    _atomic_json(out / "sweep.json", record)
    probe_cols = probe_columns(spec.probes, sc.dim)

    rows: dict[int, dict] = {}
    tasks = []
    first_error = None
    for i, p in enumerate(params):
        ov = base + list(p.items())
        d = out / f"run_{i:04d}"
        if resume and (d / "row.json").exists():
            saved = json.loads((d / "row.json").read_text())
            if saved.get("overrides") == _comparable([[k, v] for k, v in ov]):
                if not (retry_failed and saved["row"].get("status") in ("failed", "error")):
                    rows[i] = saved["row"]
                    continue
        task = {"index": i, "data": data, "path": str(path.resolve()), "overrides": ov,
                "dir": str(d.resolve()), "probes": spec.probes, "results": bool(results)}
        try:                                   # a bad parameter: recorded, not submitted
            parse_scenario(data, ov)
        except ScenarioError as exc:
            first_error = first_error or exc
            rows[i] = run_one(task)            # records the error (and writes row.json)
            continue
        tasks.append(task)
    if params and first_error is not None and len(rows) == len(params) and not any(
            r.get("status") != "error" for r in rows.values()):
        raise first_error                      # every run is invalid: the sweep is wrong

    if progress is None:
        progress = sys.stderr.isatty()
    from tqdm import tqdm
    bar = tqdm(total=len(params), initial=len(params) - len(tasks), unit="run",
               desc="sweep", disable=not progress)
    last = [0.0]

    def table_now():
        done = [rows[i] for i in sorted(rows)]
        return summary_frame(done, params, keys, probe_cols)

    def on_row(i, row):
        rows[i] = row
        bar.update(1)
        n_bad = sum(r.get("status") in ("failed", "error") for r in rows.values())
        if n_bad:
            bar.set_postfix(failed=n_bad)
        if time.monotonic() - last[0] >= SUMMARY_INTERVAL:
            write_summary(table_now(), out, summary_format)
            last[0] = time.monotonic()

    try:
        if tasks:
            ex = _Serial() if scheduler == "serial" else _Dask(scheduler, n_workers)
            if echo is not None:
                where = "this process"
                if not isinstance(ex, _Serial):
                    info = ex.client.scheduler_info(n_workers=-1)
                    where = (f"{len(info['workers'])} Dask workers at "
                             f"{ex.client.scheduler.address}"
                             + (f" (dashboard {ex.client.dashboard_link})"
                                if "dashboard" in info.get("services", {}) else ""))
                echo(f"{len(tasks)} of {len(params)} runs to do, on {where}")
            try:
                ex.run(tasks, on_row)
            finally:
                ex.close()
    finally:
        bar.close()
        df = table_now()
        summary = write_summary(df, out, summary_format)
    df.attrs["sweep_dir"] = str(out)
    df.attrs["summary"] = str(summary)
    return df


# ------------------------------------------------------------------------------- functions
def call_one(task: dict) -> dict:
    """One run of :func:`map_function`: ``fn(**fixed, **params)``; never raises."""
    from .._threads import blas_threads
    wall0 = time.perf_counter()
    row: dict[str, Any] = {"run": int(task["index"]), "status": "ok", "message": "",
                           "worker": f"{socket.gethostname()}:{os.getpid()}"}
    try:
        with blas_threads():
            res = task["fn"](**task["fixed"], **task["params"])
        if res is not None:
            if not isinstance(res, dict):
                raise TypeError(f"the function must return a dict of columns, got "
                                f"{type(res).__name__}")
            for k, v in res.items():
                if k in ("run", "status", "message", "wall_time", "worker"):
                    raise ValueError(f"the function returned the reserved column {k!r}")
                row[k] = v if isinstance(v, (bool, int, float, str)) or v is None else (
                    float(v) if np.ndim(v) == 0 else json.dumps(v, default=_json_default))
    except Exception as exc:
        row["status"] = "error"
        row["message"] = f"{type(exc).__name__}: {exc}"
    row["wall_time"] = time.perf_counter() - wall0
    return row


def map_function(fn, *, vary: dict | None = None, zip: dict | None = None,
                 sample: dict | None = None, n_samples: int | None = None, seed: int = 0,
                 log: list | None = None, fixed: dict | None = None, out=None, scheduler=None,
                 n_workers: int | None = None, progress: bool | None = None,
                 summary_format: str = "auto"):
    """Sweep a Python function: ``fn(**fixed, **params)`` for every parameter set of the grid /
    zip / Latin-hypercube axes (as :func:`sweep`, keys are the function's keyword names, e.g.
    the fields of a configuration dataclass).  ``fn`` returns a dict of scalar columns (lists
    are stored as JSON); an exception is an ``error`` row with its message.  Returns the table
    (``run``, the parameters, the function's columns, ``status``, ``message``, ``wall_time``,
    ``worker``); with ``out``, also ``out/summary.parquet`` (or ``.csv``).  ``fn`` must be
    importable by the workers (a module-level function; Dask pickles closures too)."""
    import sys

    import pandas as pd
    spec = SweepSpec(grid=dict(vary or {}), zip=dict(zip or {}))
    if sample:
        from .spec import _check_random
        spec.random = {"n": int(n_samples or 0), "seed": int(seed), "log": list(log or []),
                       "ranges": {k: [float(a), float(b)] for k, (a, b) in sample.items()}}
        if spec.random["n"] < 1:
            raise ScenarioError("n_samples", "give the number of samples (>= 1)")
        _check_random(spec.random, "sample")
    params = spec.runs()
    tasks = [{"index": i, "fn": fn, "fixed": dict(fixed or {}), "params": p}
             for i, p in enumerate(params)]
    rows: dict[int, dict] = {}
    if progress is None:
        progress = sys.stderr.isatty()
    from tqdm import tqdm
    bar = tqdm(total=len(tasks), unit="run", desc="sweep", disable=not progress)

    def on_row(i, row):
        rows[i] = row
        bar.update(1)

    try:
        ex = _Serial() if scheduler == "serial" else _Dask(scheduler, n_workers)
        try:
            ex.run(tasks, on_row, call_one)
        finally:
            ex.close()
    finally:
        bar.close()
    data = []
    for i in sorted(rows):
        r = dict(rows[i])
        data.append({"run": r.pop("run"), **{k: _param_value(v) for k, v in params[i].items()},
                     **{k: v for k, v in r.items()
                        if k not in ("status", "message", "wall_time", "worker")},
                     "status": r["status"], "message": r["message"],
                     "wall_time": r["wall_time"], "worker": r["worker"]})
    df = pd.DataFrame(data)
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        df.attrs["summary"] = str(write_summary(df, out, summary_format))
    return df
