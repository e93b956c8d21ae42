"""Speed of the flipping robot (``examples/flipping_robot.toml``): simulated time per wall
time and per CPU time, compiled path against the Python path, full (52 coordinates) and
reduced (Craig-Bampton, 14 DOF) model.

    PYTHONPATH=src python benchmarks/bench_robot.py [--t-end 2.0] [--repeat 2] [--reduced]
                                                   [--no-python]

Each run is ``simulate_robot`` of the default robot (designed controller, wrist, energy
terms recorded as ``reproduce flipping-robot`` does) over ``--t-end`` seconds.  Printed per
configuration: the best of ``--repeat`` runs of the integration alone (``simulate``; the
setup -- model, reduction, controller design, python-control import -- is timed apart), as
x real time (simulated / wall and simulated / CPU), and the whole call.  The first compiled
run of a session loads the numba cache (about 1 s, excluded: a warm-up run comes first).
Set ``OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1``; state the load.
"""
from __future__ import annotations

import argparse
import os
import time


def one(t_end: float, compiled, reduced: bool) -> dict:
    import ancflex.reproduce.robot as R
    orig = R.simulate
    tm = {}

    def sim(*a, **k):
        w0, c0 = time.perf_counter(), time.process_time()
        try:
            return orig(*a, **k)
        finally:
            tm["wall"] = time.perf_counter() - w0
            tm["cpu"] = time.process_time() - c0

    R.simulate = sim
    try:
        cfg = R.FlippingRobot(t_end=t_end)
        w0, c0 = time.perf_counter(), time.process_time()
        m, ctl, body, info, sol, rows = R.simulate_robot(cfg, progress=False, reduced=reduced,
                                                       compiled=compiled)
        tm["total_wall"] = time.perf_counter() - w0
        tm["total_cpu"] = time.process_time() - c0
    finally:
        R.simulate = orig
    tm["t"] = float(sol.t[-1])
    tm["compiled"] = bool(sol.stats.get("compiled"))
    tm["n_newton"] = int(sol.stats["n_newton"])
    tm["steps"] = int(sol.stats["n_steps"])
    return tm


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=2.0)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--reduced", action="store_true", help="also the reduced robot")
    ap.add_argument("--no-python", action="store_true", help="skip the Python path")
    a = ap.parse_args(argv)
    print(f"load average {os.getloadavg()}")
    one(0.05, "auto", False)          # warm-up: numba cache, python-control import
    if a.reduced:
        one(0.05, "auto", True)
    cases = [("full", False, "auto")]
    if not a.no_python:
        cases.append(("full", False, False))
    if a.reduced:
        cases.append(("reduced", True, "auto"))
        if not a.no_python:
            cases.append(("reduced", True, False))
    res = {}
    for rep in range(a.repeat):           # interleaved: the load changes during a run
        for name, red, comp in cases:
            r = one(a.t_end, comp, red)
            key = (name, comp)
            if key not in res or r["wall"] < res[key]["wall"]:
                best_cpu = min(r["cpu"], res[key]["cpu"]) if key in res else r["cpu"]
                res[key] = dict(r, cpu=best_cpu)
            else:
                res[key]["cpu"] = min(res[key]["cpu"], r["cpu"])
    print(f"{'model':8s} {'path':8s} {'steps':>6s} {'Newton':>7s} {'sim wall':>9s} {'sim CPU':>8s} "
          f"{'x real (wall)':>14s} {'x real (CPU)':>13s} {'whole call wall / CPU':>22s}")
    for (name, comp), r in res.items():
        path = "compiled" if r["compiled"] else "python"
        print(f"{name:8s} {path:8s} {r['steps']:6d} {r['n_newton']:7d} {r['wall']:8.2f}s "
              f"{r['cpu']:7.2f}s {r['t'] / r['wall']:14.2f} {r['t'] / r['cpu']:13.2f} "
              f"{r['total_wall']:10.2f}s / {r['total_cpu']:.2f}s")
    for name in ("full", "reduced"):
        if (name, "auto") in res and (name, False) in res:
            c, p = res[(name, "auto")], res[(name, False)]
            print(f"{name}: compiled / Python, integration: wall {c['wall'] / p['wall']:.3f}, "
                  f"CPU {c['cpu'] / p['cpu']:.3f}")
    print(f"load average {os.getloadavg()}")


if __name__ == "__main__":
    main()
