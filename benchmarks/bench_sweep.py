"""Sweeps on Dask: speed-up of a local cluster over serial runs, overhead per run, identity.

    python benchmarks/bench_sweep.py [--runs 8] [--t-end 0.25] [--tiny 40] [--workers 2]

1. ``--runs`` falling-plate runs (examples/sweep_falling_plate.toml: E x tilt, shortened to
   ``--t-end`` s) serially in this process (``scheduler='serial'``, the same code path as
   ``ancflex run``) and on a LocalCluster of ``--workers`` processes; the ratio is printed
   with and without the cluster's start-up.  The results are compared bitwise.
2. Overhead per run: ``--tiny`` tiny runs (a 2-element cable, 5 steps) one by one in this
   process against the same runs through a 1-worker cluster (already started):
   ``(sweep wall time - serial wall time) / runs``.

The machine may be shared: ``os.getloadavg()`` is printed before and after.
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
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    print(f"cores {os.cpu_count()}, workers {a.workers}, load average before "
          f"{tuple(round(x, 2) for x in os.getloadavg())}")

    # ---------------------------------------------------------------- 1. speed-up
    angles = np.linspace(0.0, 0.6, a.runs).tolist()
    kw = dict(vary={"initial_pose[0].angle": angles},
              overrides=[f"dynamics.t_end={a.t_end}", "sweep.grid={}"], progress=False)
    t = time.perf_counter()
    serial = ancflex.sweep(PLATE, scheduler="serial", out=tmp / "serial", **kw)
    t_serial = time.perf_counter() - t
    t = time.perf_counter()
    ex = _Dask(None, a.workers)
    t_start = time.perf_counter() - t
    t = time.perf_counter()
    par = ancflex.sweep(PLATE, scheduler=ex.client, out=tmp / "dask", **kw)
    t_par = time.perf_counter() - t
    ex.close()
    assert (serial["status"] == "ok").all() and (par["status"] == "ok").all()
    same = all(np.array_equal(h5py.File(tmp / "serial" / d / "results.h5")["q"][:],
                              h5py.File(tmp / "dask" / d / "results.h5")["q"][:])
               for d in serial["dir"])
    n_steps = int(serial["n_steps"].iloc[0])
    print(f"\n{a.runs} falling-plate runs (108 coordinates, {n_steps} steps each, t_end = "
          f"{a.t_end} s):")
    print(f"  serial, this process          {t_serial:8.2f} s  ({t_serial / a.runs:.2f} s/run)")
    print(f"  LocalCluster({a.workers} workers)       {t_par:8.2f} s  + start-up {t_start:.2f} s")
    print(f"  speed-up                      {t_serial / t_par:8.2f}x  (with start-up "
          f"{t_serial / (t_par + t_start):.2f}x)")
    print(f"  results bitwise identical     {same}")
    print(f"  load average now {tuple(round(x, 2) for x in os.getloadavg())}")

    # ---------------------------------------------------------------- 2. overhead per run
    p = tmp / "tiny.toml"
    p.write_text(TINY)
    kw = dict(vary={"materials.m.E": np.linspace(1e7, 3e7, a.tiny).tolist()}, progress=False)
    ancflex.sweep(p, scheduler="serial", out=tmp / "warm", results=False, **kw)   # imports
    t = time.perf_counter()
    s = ancflex.sweep(p, scheduler="serial", out=tmp / "t_serial", **kw)
    t_s = time.perf_counter() - t
    ex = _Dask(None, 1)
    ancflex.sweep(p, scheduler=ex.client, out=tmp / "t_warm", **kw)                # warm worker
    t = time.perf_counter()
    d = ancflex.sweep(p, scheduler=ex.client, out=tmp / "t_dask", **kw)
    t_d = time.perf_counter() - t
    ex.close()
    run_alone = float(s["wall_time"].mean())
    print(f"\n{a.tiny} tiny runs ({int(s['n_steps'].iloc[0])} steps, "
          f"{1e3 * run_alone:.1f} ms per run inside run_one):")
    print(f"  serial sweep, this process    {1e3 * t_s / a.tiny:8.1f} ms/run")
    print(f"  1-worker LocalCluster sweep   {1e3 * t_d / a.tiny:8.1f} ms/run")
    print(f"  overhead of Dask per run      {1e3 * (t_d - t_s) / a.tiny:8.1f} ms "
          f"(goal < 50 ms)")
    print(f"  overhead beyond the run       {1e3 * (t_d / a.tiny - run_alone):8.1f} ms "
          "(sweep wall time per run - run_one's own wall time)")
    assert (d["status"] == "ok").all()
    print(f"  load average after {tuple(round(x, 2) for x in os.getloadavg())}")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
