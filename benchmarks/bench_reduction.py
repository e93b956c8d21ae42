"""Cost of Craig-Bampton reduction on plate meshes of growing size.

For an ``n x n`` pinned plate (boundary: pinned and opposite corner, 3 modes + gravity Ritz)
prints: full and reduced sizes, the time of ``reduce()``, of one full
``internal_force_and_tangent`` and of the reduced one (which evaluates the Green-Lagrange part
in full coordinates and projects it, ``FullOrderNonlinearForce``), and the time of a 0.1 s
falling-plate run (h = 1 ms) full and reduced for the small meshes.

Run: ``python benchmarks/bench_reduction.py [n ...]`` (default 2 4 8 16).
"""
from __future__ import annotations

import sys
import time

import numpy as np

import ancflex
from ancflex.reduction import LoadRitz, reduce


def build(n):
    model = ancflex.Model()
    body = model.add_mesh(ancflex.rectangular_plate(0.3, 0.3, n, n), name="plate",
                          material=ancflex.Material(E=1e5, rho=7810.0), thickness=0.01)
    model.fix(body.node_set("corner_00"))
    model.set_gravity([0.0, 0.0, -9.81])
    model.finalize()
    return model


def best(fn, repeat=3):
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts)


def main(sizes):
    print(f"{'mesh':>6} {'full':>7} {'red':>5} {'reduce[s]':>10} {'tangent full[s]':>16} "
          f"{'tangent red[s]':>15} {'run full[s]':>12} {'run red[s]':>11}")
    for n in sizes:
        model = build(n)
        t0 = time.perf_counter()
        red = reduce(model, boundary=["corner_00", "corner_11"], modes=3, enrich=[LoadRitz()])
        t_red = time.perf_counter() - t0
        q0, _ = model.initial_state()
        e0, _ = red.initial_state()
        rng = np.random.default_rng(0)
        q = q0 + 1e-3 * rng.standard_normal(q0.size)
        e = red.project(q)
        tf = best(lambda: model.internal_force_and_tangent(q))
        tr = best(lambda: red.internal_force_and_tangent(e))
        run_f = run_r = float("nan")
        if n <= 4:
            from ancflex.integrate import simulate
            run_f = best(lambda: simulate(model, (0.0, 0.1), 1e-3, rho_inf=0.9), 1)
            run_r = best(lambda: simulate(red, (0.0, 0.1), 1e-3, rho_inf=0.9), 1)
        print(f"{n:>3}x{n:<2} {model.ndof:>7} {red.ndof:>5} {t_red:>10.3f} {tf:>16.4f} {tr:>15.4f} "
              f"{run_f:>12.2f} {run_r:>11.2f}")


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [2, 4, 8, 16])
