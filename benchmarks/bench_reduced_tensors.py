"""Reduced tensors vs projection: cost of the Green-Lagrange force and of falling-plate runs.

For ``n x n`` plates (E = 0.1 MPa, pinned at corner_00; boundary corner_00 + corner_11;
3 and 12 fixed-interface modes) prints, per force + tangent evaluation (the internal force and
its tangent, what Newton calls; best of several, 1 BLAS thread):

* ``full``: ``model.internal_force_and_tangent(q)`` (sparse),
* ``proj``: the reduced model with the full Green-Lagrange evaluation projected
  (``FullOrderNonlinearForce``),
* ``tensor``: after ``red.precompute_tensors()`` (method ``auto``),

the precomputation time and the tensor memory; then the wall time of a 0.5 s falling-plate
run (h = 1 ms, rho_inf = 0.9) full vs reduced projected vs reduced tensor, with ratios, and the
maximum node-position difference between the two reduced runs.

Run: ``python benchmarks/bench_reduced_tensors.py [--eval 2 4 8 16] [--run 2 4 8] [--t-end 0.5]``
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

import ancflex
from ancflex.integrate import simulate
from ancflex.reduction import FullOrderNonlinearForce, reduce


def build(n):
    model = ancflex.Model()
    body = model.add_mesh(ancflex.rectangular_plate(0.3, 0.3, n, n), name="plate",
                          material=ancflex.Material(E=1e5, rho=7810.0), thickness=0.01)
    model.fix(body.node_set("corner_00"))
    model.set_gravity([0.0, 0.0, -9.81])
    model.finalize()
    return model


def best(fn, budget=0.3, max_repeat=200):
    ts = []
    start = time.perf_counter()
    while len(ts) < 3 or (time.perf_counter() - start < budget and len(ts) < max_repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts)


def evaluations(sizes, modes_list):
    print("per force + tangent evaluation [ms] (1 BLAS thread)")
    print(f"{'mesh':>6} {'modes':>5} {'full':>6} {'red':>4} {'full':>8} {'proj':>8} {'tensor':>8} "
          f"{'proj/full':>9} {'tensor/full':>11} {'proj/tensor':>11} {'method':>8} {'MB':>7} "
          f"{'precomp[s]':>10}")
    for n in sizes:
        model = build(n)
        q0 = model.reference_coordinates()
        for modes in modes_list:
            red = reduce(model, boundary=["corner_00", "corner_11"], modes=modes)
            rng = np.random.default_rng(0)
            e = red.e_ref + 1e-2 * rng.standard_normal(red.ndof)
            q = red.expand(e)
            tf = best(lambda: model.internal_force_and_tangent(q))
            red.nonlinear = FullOrderNonlinearForce(red)
            tp = best(lambda: red.internal_force_and_tangent(e))
            t0 = time.perf_counter()
            red.precompute_tensors(check=False)
            tpre = time.perf_counter() - t0
            tt = best(lambda: red.internal_force_and_tangent(e))
            info = red.nonlinear.info[0]
            print(f"{n:>3}x{n:<2} {modes:>5} {q0.size:>6} {red.ndof:>4} {1e3 * tf:>8.3f} "
                  f"{1e3 * tp:>8.3f} {1e3 * tt:>8.3f} {tp / tf:>9.2f} {tt / tf:>11.3f} "
                  f"{tp / tt:>11.1f} {info['method']:>8} {red.nonlinear.nbytes / 2**20:>7.2f} "
                  f"{tpre:>10.3f}")


def runs(sizes, modes_list, t_end, h=1e-3):
    print(f"\n{t_end} s falling plate, h = {h * 1e3:g} ms, rho_inf = 0.9: wall time [s]")
    print(f"{'mesh':>6} {'modes':>5} {'full':>6} {'red':>4} {'full':>8} {'proj':>8} {'tensor':>8} "
          f"{'full/proj':>9} {'full/tensor':>11} {'proj/tensor':>11} {'Newton':>7} {'|dP| [m]':>9}")
    opts = dict(rho_inf=0.9, progress=False)
    for n in sizes:
        model = build(n)
        full = simulate(model, (0.0, t_end), h, **opts)
        t_full = full.stats["wall_time"]
        for modes in modes_list:
            red = reduce(model, boundary=["corner_00", "corner_11"], modes=modes)
            proj = simulate(red, (0.0, t_end), h, **opts)
            t0 = time.perf_counter()
            red.precompute_tensors()
            tpre = time.perf_counter() - t0
            ten = simulate(red, (0.0, t_end), h, **opts)
            t_p, t_t = proj.stats["wall_time"], ten.stats["wall_time"] + tpre
            P1 = np.array([red.node_positions(x) for x in proj.q])
            P2 = np.array([red.node_positions(x) for x in ten.q])
            dP = np.abs(P1 - P2).max() if P1.shape == P2.shape else float("nan")
            print(f"{n:>3}x{n:<2} {modes:>5} {model.ndof:>6} {red.ndof:>4} {t_full:>8.2f} "
                  f"{t_p:>8.2f} {t_t:>8.2f} {t_full / t_p:>9.2f} {t_full / t_t:>11.2f} "
                  f"{t_p / t_t:>11.2f} {ten.stats['n_newton']:>7d} {dP:>9.1e}")
    print("(tensor wall time includes the precomputation)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--eval", type=int, nargs="*", default=[2, 4, 8, 16])
    ap.add_argument("--run", type=int, nargs="*", default=[2, 4, 8])
    ap.add_argument("--modes", type=int, nargs="*", default=[3, 12])
    ap.add_argument("--t-end", type=float, default=0.5)
    a = ap.parse_args()
    with threadpool_limits(limits=1, user_api="blas"):
        evaluations(a.eval, a.modes)
    runs(a.run, a.modes, a.t_end)


if __name__ == "__main__":
    main()
