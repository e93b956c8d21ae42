"""Sweeps on Dask: speed-up of a local cluster over serial runs, overhead per run, identity.

    python benchmarks/bench_sweep.py [--runs 8] [--t-end 0.25] [--tiny 40] [--workers 2] [--repeat 2]

1. ``--runs`` falling-plate runs (examples/sweep_falling_plate.toml: E x tilt, shortened to
   ``--t-end`` s) serially in this process (``scheduler='serial'``, the same code path as
   ``ancflex run``) and on a LocalCluster of ``--workers`` processes; the ratio is printed
   with and without the cluster's start-up.  The results are compared bitwise.
2. Overhead per run: ``--tiny`` tiny runs (a 2-element cable, 5 steps) through a 1-worker
   cluster (already started): sweep wall time per run minus the mean time inside
   ``run_one`` (the run itself, as ``ancflex run`` would do it).

The machine may be shared: ``os.getloadavg()`` is printed, and the CPU share of the runs
(CPU time / wall time).  On a Linux machine with ``sched_autogroup_enabled`` the kernel shares
the CPUs between sessions, not processes: when other sessions keep both cores busy, a session
gets about the same CPU time with one process or two, and no parallel speed-up is possible;
the CPU seconds per run show that the work per run is the same serially and on the cluster.
"""
from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

import ancflex
from ancflex.sweep.runner import _Dask

ROOT = Path(__file__).resolve().parents[1]
PLATE = ROOT / "examples" / "sweep_falling_plate.toml"
TINY = """
[scenario]
name = "tiny"
[model]
dim = 2
[materials.m]
E = 2.0e7
rho = 1000.0
[[bodies]]
name = "cable"
type = "cable"
length = 0.5
elements = 2
area = 1e-4
inertia = 1e-9
material = "m"
[[constraints]]
type = "pin"
body = "cable"
nodes = [0]
[loads]
gravity = [0.0, -9.81]
[dynamics]
t_end = 0.005
h = 1e-3
progress = false
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--t-end", type=float, default=0.25)
    ap.add_argument("--tiny", type=int, default=40)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    print(f"cores {os.cpu_count()}, workers {a.workers}, load average before "
          f"{tuple(round(x, 2) for x in os.getloadavg())}")

    # ---------------------------------------------------------------- 1. speed-up
    # serial and cluster sweeps alternate (--repeat times) so that a change of the machine's
    # load hits both; the cluster is started once (its start-up is timed separately)
    angles = np.linspace(0.0, 0.6, a.runs).tolist()
    kw = dict(vary={"initial_pose[0].angle": angles},
              overrides=[f"dynamics.t_end={a.t_end}", "sweep.grid={}"], progress=False)
    t = time.perf_counter()
    ex = _Dask(None, a.workers)
    t_start = time.perf_counter() - t
    ts, tp, cpu_s, cpu_p = [], [], [], []
    for rep in range(a.repeat):
        t = time.perf_counter()
        serial = ancflex.sweep(PLATE, scheduler="serial", out=tmp / f"serial{rep}", **kw)
        ts.append(time.perf_counter() - t)
        t = time.perf_counter()
        par = ancflex.sweep(PLATE, scheduler=ex.client, out=tmp / f"dask{rep}", **kw)
        tp.append(time.perf_counter() - t)
        cpu_run = (float(serial["cpu_time"].mean()), float(par["cpu_time"].mean()))
        cpu_s.append(float(serial["cpu_time"].sum() / serial["wall_time"].sum()))
        cpu_p.append(float(par["cpu_time"].sum() / par["wall_time"].sum()))
        print(f"  repeat {rep}: serial {ts[-1]:.2f} s, cluster {tp[-1]:.2f} s, ratio "
              f"{ts[-1] / tp[-1]:.2f}; CPU share of a run: serial {cpu_s[-1]:.2f}, cluster "
              f"{cpu_p[-1]:.2f}; CPU s per run: serial {cpu_run[0]:.2f}, cluster {cpu_run[1]:.2f}; "
              f"load {os.getloadavg()[0]:.2f}")
    ex.close()
    assert (serial["status"] == "ok").all() and (par["status"] == "ok").all()
    same = all(np.array_equal(h5py.File(tmp / "serial0" / d / "results.h5")["q"][:],
                              h5py.File(tmp / "dask0" / d / "results.h5")["q"][:])
               for d in serial["dir"])
    n_steps = int(serial["n_steps"].iloc[0])
    print(f"\n{a.runs} falling-plate runs (108 coordinates, {n_steps} steps each, t_end = "
          f"{a.t_end} s), best of {a.repeat}:")
    print(f"  serial, this process          {min(ts):8.2f} s  ({min(ts) / a.runs:.2f} s/run)")
    print(f"  LocalCluster({a.workers} workers)       {min(tp):8.2f} s  + start-up {t_start:.2f} s")
    print(f"  speed-up                      {min(ts) / min(tp):8.2f}x  (goal >= 1.8; with "
          f"start-up {min(ts) / (min(tp) + t_start):.2f}x; per repeat "
          f"{', '.join(f'{x / y:.2f}' for x, y in zip(ts, tp))})")
    print(f"  results bitwise identical     {same}")
    print(f"  load average now {tuple(round(x, 2) for x in os.getloadavg())}")

    # ---------------------------------------------------------------- 2. overhead per run
    # within one sweep on a 1-worker cluster: wall time per run minus the mean time spent
    # inside run_one (build, integrate, write results.h5 and row.json), i.e. everything the
    # sweep adds: submission, scheduling, transfer, the client's table and progress
    p = tmp / "tiny.toml"
    p.write_text(TINY)
    kw = dict(vary={"materials.m.E": np.linspace(1e7, 3e7, a.tiny).tolist()}, progress=False)
    ex = _Dask(None, 1)
    ancflex.sweep(p, scheduler=ex.client, out=tmp / "t_warm", **kw)                # warm worker
    over, alone, serial_over = [], [], []
    for rep in range(a.repeat + 1):
        t = time.perf_counter()
        d = ancflex.sweep(p, scheduler=ex.client, out=tmp / f"t_dask{rep}", **kw)
        t_d = time.perf_counter() - t
        assert (d["status"] == "ok").all()
        alone.append(float(d["wall_time"].mean()))
        over.append(t_d / a.tiny - alone[-1])
        t = time.perf_counter()
        s = ancflex.sweep(p, scheduler="serial", out=tmp / f"t_serial{rep}", **kw)
        serial_over.append((time.perf_counter() - t) / a.tiny - float(s["wall_time"].mean()))
    ex.close()
    print(f"\n{a.tiny} tiny runs ({int(d['n_steps'].iloc[0])} steps; median of {a.repeat + 1}):")
    print(f"  time inside run_one           {1e3 * np.median(alone):8.1f} ms/run")
    print(f"  overhead per run, 1-worker LocalCluster  {1e3 * np.median(over):6.1f} ms "
          f"(goal < 50 ms; per repeat {', '.join(f'{1e3 * x:.1f}' for x in over)})")
    print(f"  overhead per run, serial in-process      {1e3 * np.median(serial_over):6.1f} ms "
          "(the table, row.json, validation)")
    print(f"  load average after {tuple(round(x, 2) for x in os.getloadavg())}")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
