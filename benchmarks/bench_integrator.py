"""Steps per second of the generalized-alpha integrator on a chain of point masses.

A planar chain of N point masses joined by geometrically nonlinear axial springs (so the
tangent changes every Newton iteration), hanging under gravity, first mass pinned (linear
constraint), released from a horizontal line.  ndof = 2 N.  For each N the same run is timed
with the dense path with one BLAS thread, the dense path with the default BLAS threads, and
the sparse (SuperLU) path; full Newton.

Second part: the seed's 33-DOF reduced falling plate (``examples/falling_plate_reduced.toml``:
Craig-Bampton, precomputed reduced tensors, pin) for 1 s at h = 1e-3 s, with the example's
full Newton and with modified Newton, on the compiled path (``ancflex.integrate._compiled``)
and on the Python path (``compiled=False``): wall time, time per step, the real-time factor
(simulated / wall time; also from the CPU time, less disturbed by other processes on a
shared machine) and the largest difference of the reduced coordinates between the
two paths.  The JIT compile time (or cache load) of the compiled path is measured by a short
warm-up run and printed separately.

Run::

    .venv/bin/python benchmarks/bench_integrator.py [N ...] [--plate-only] [--h 1e-3]
"""
from __future__ import annotations

import sys
import time

import numpy as np
import scipy.sparse as sp

from ancflex.integrate import simulate


class NonlinearChain:
    def __init__(self, N, L=1.0, k=1e4, m=0.1, g=9.81):
        self.N, self.ndof = N, 2 * N
        self.l0 = L / N
        self.k, self.m, self.g = k, m, g
        self.linear_constraints = True
        i = np.arange(N - 1)
        self.ia = np.stack([2 * i, 2 * i + 1], 1)          # dofs of node i
        self.ib = self.ia + 2                              # dofs of node i+1

    def initial_state(self):
        q = np.zeros(self.ndof)
        q[0::2] = np.arange(self.N) * self.l0
        return q, np.zeros(self.ndof)

    def mass(self):
        return sp.identity(self.ndof, format="csr") * self.m

    def _spring(self, q):
        d = q[self.ib] - q[self.ia]                        # (N-1, 2)
        ln = np.linalg.norm(d, axis=1)
        n = d / ln[:, None]
        return d, ln, n

    def force(self, t, q, v):
        d, ln, n = self._spring(q)
        fs = (self.k * (ln - self.l0))[:, None] * n        # tension on node a towards b
        f = np.zeros(self.ndof)
        np.add.at(f, self.ia, fs)
        np.add.at(f, self.ib, -fs)
        f[1::2] -= self.m * self.g
        return f

    def force_jacobians(self, t, q, v):
        d, ln, n = self._spring(q)
        # spring stiffness k n n^T + k (1 - l0/l) (I - n n^T)
        nn = n[:, :, None] * n[:, None, :]
        ke = self.k * nn + (self.k * (1 - self.l0 / ln))[:, None, None] * (np.eye(2) - nn)
        rows, cols, vals = [], [], []
        for A, B, sgn in ((self.ia, self.ia, 1), (self.ib, self.ib, 1),
                          (self.ia, self.ib, -1), (self.ib, self.ia, -1)):
            rows.append(np.repeat(A, 2, axis=1).ravel())
            cols.append(np.tile(B, (1, 2)).ravel())
            vals.append((sgn * ke).ravel())
        K = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(self.ndof, self.ndof))
        return K, None

    def n_constraints(self):
        return 2

    def constraints(self, t, q):
        return q[:2].copy()

    def constraint_jacobian(self, t, q):
        return sp.csr_matrix((np.ones(2), ([0, 1], [0, 1])), shape=(2, self.ndof))

    def constraint_time_derivative(self, t, q):
        return np.zeros(2)


def run(N, solver, threads, n_steps, h=1e-3):
    chain = NonlinearChain(N)
    simulate(chain, (0.0, 2 * h), h, linear_solver=solver, blas_threads=threads)  # warm-up
    t0 = time.perf_counter()
    sol = simulate(chain, (0.0, n_steps * h), h, linear_solver=solver, blas_threads=threads)
    wall = time.perf_counter() - t0
    return sol.stats["n_steps"] / wall, sol.stats["n_newton"] / sol.stats["n_steps"]


def steps_for(N):
    """Same number of steps for the three configurations of one N (same Newton work)."""
    return 300 if N <= 100 else (100 if N <= 300 else 20)


def reduced_plate(h: float = 1e-3, t_end: float = 1.0, repeat: int = 3) -> None:
    import os
    import pathlib
    import warnings

    from ancflex.scenarios import build_run, load_scenario
    path = pathlib.Path(__file__).parents[1] / "examples" / "falling_plate_reduced.toml"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # the reduction's ProjectionWarning
        run = build_run(load_scenario(path))
    system = run.system
    opts = {k: v for k, v in run.options.items() if k not in ("progress", "newton")}
    t0 = time.perf_counter()
    simulate(system, (0.0, 3 * h), h, progress=False, **opts)
    jit = time.perf_counter() - t0
    print(f"\nreduced falling plate ({system.ndof} coordinates), h = {h:g} s, t = {t_end:g} s; "
          f"JIT compile or cache load {jit:.2f} s (not in the timings); load average "
          f"{os.getloadavg()[0]:.1f}")
    print(f"{'newton':>9} {'path':>9} | {'wall [s]':>8} {'us/step':>8} {'x real time':>11} "
          f"{'CPU us/step':>11} {'x real (CPU)':>12} {'Newton':>7} {'Jac':>6} | "
          "max |e_py - e_compiled|")
    for newton in ("full", "modified"):
        sols = {}
        for compiled in (True, False):
            best = cbest = None
            walls, cpus = [], []
            for _ in range(repeat if compiled else 1):
                w0, c0 = time.perf_counter(), time.process_time()
                sol = simulate(system, (0.0, t_end), h, progress=False, newton=newton,
                               compiled=compiled, **opts)
                wall, cpu = time.perf_counter() - w0, time.process_time() - c0
                walls.append(wall)
                cpus.append(cpu)
                best = wall if best is None else min(best, wall)
                cbest = cpu if cbest is None else min(cbest, cpu)
            sols[compiled] = sol
            st = sol.stats
            diff = (f"{np.max(np.abs(sols[True].q - sol.q)):.1e}" if not compiled else "")
            print(f"{newton:>9} {'compiled' if compiled else 'Python':>9} | {best:8.3f} "
                  f"{best / st['n_steps'] * 1e6:8.1f} {t_end / best:11.1f} "
                  f"{cbest / st['n_steps'] * 1e6:11.1f} {t_end / cbest:12.1f} {st['n_newton']:7d} "
                  f"{st['n_jac']:6d} | {diff}", flush=True)
            if compiled and repeat > 1:
                print(f"{'':>19} x real time over {repeat} runs: wall "
                      f"{', '.join(f'{t_end / w:.1f}' for w in walls)}; CPU "
                      f"{', '.join(f'{t_end / c:.1f}' for c in cpus)}", flush=True)
    print(f"load average (1 min) at the end: {os.getloadavg()[0]:.1f}")


def main(argv):
    h = 1e-3
    if "--h" in argv:
        i = argv.index("--h")
        h = float(argv[i + 1])
        argv = argv[:i] + argv[i + 2:]
    if "--plate-only" in argv:
        reduced_plate(h)
        return
    Ns = [int(a) for a in argv] or [10, 30, 100, 300, 1000]
    print(f"{'N':>6} {'ndof':>6} | {'dense 1 thr':>12} {'dense all':>12} {'sparse':>12}"
          "   steps/s (Newton it./step)")
    for N in Ns:
        cells = []
        for solver, threads in (("dense", 1), ("dense", None), ("sparse", 1)):
            if solver == "dense" and N > 1000:
                cells.append(f"{'-':>12}")
                continue
            sps, it = run(N, solver, threads, steps_for(N))
            cells.append(f"{sps:8.1f} ({it:.1f})")
        print(f"{N:>6} {2 * N:>6} | " + " ".join(f"{c:>12}" for c in cells), flush=True)
    reduced_plate(h)


if __name__ == "__main__":
    main(sys.argv[1:])
