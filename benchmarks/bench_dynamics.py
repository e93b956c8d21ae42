"""Cost per time step of the falling plate (docs/method.md 6.1) and where the time goes.

* the seed's 2 x 2 plate (108 coordinates) over the full second: faster than real time?
* a mesh series n x n, n = 2, 4, 8, 16, 32 (108 ... 13068 coordinates): cost per step on the
  sparse path and per element (``simulate``, set-up included);
* BLAS threads (threadpoolctl): 1 thread against the library default;
* full against modified Newton;
* a breakdown of runs: kernels + tangent assembly, the iteration matrix (pattern sum,
  elimination of the pinned coordinates, CHOLMOD), the solves, and the rest;
* SuperLU orderings on the saddle-point matrix (the path before the elimination).

``--scaling [n ...]`` prints only the steady per-step series (2 warm-up steps, then
``STEADY_STEPS[n]`` timed steps, 3x as many with modified Newton; set-up reported apart) for
the old path (SuperLU on the saddle system, up to 16 x 16) and the eliminated one (pins
eliminated; ``sparse_solve='direct'``: CHOLMOD per refresh, ``'pcg'``: conjugate gradients
preconditioned by the constant part; full and modified Newton) side by side, wall and CPU
time, with the CPU ratio to the previous mesh, its growth per doubling of the coordinates
(``ratio ** (1 / log2(ndof ratio))``; 2.0 = linear) and the growth of the cost per
coordinate per doubling (1.0 = linear).  ``--cases`` picks paths; ``--orderings amd
nested_dissection`` runs every case with each fill-reducing ordering of the CHOLMOD
factorisations (``GeneralizedAlpha(ordering=...)``) side by side, and prints the CPU ratio
of each ordering to the first.

Run::

    .venv/bin/python benchmarks/bench_dynamics.py                     # everything (~3 min)
    .venv/bin/python benchmarks/bench_dynamics.py --quick             # n = 2, 4, 8, 16 only
    .venv/bin/python benchmarks/bench_dynamics.py --scaling 2 4 8 16 32 64   # ~10 min
    .venv/bin/python benchmarks/bench_dynamics.py --scaling 16 32 64 --cases "pcg, full"
    .venv/bin/python benchmarks/bench_dynamics.py --scaling 16 32 64 \
        --cases "direct, full" "direct, modified" --orderings amd nested_dissection
"""
from __future__ import annotations

import argparse
import functools
import time
from collections import defaultdict

import numpy as np
from threadpoolctl import threadpool_info

from ancflex import Material, Model, rectangular_plate
from ancflex.integrate import generalized_alpha as ga_mod
from ancflex.integrate import newton as nw_mod
from ancflex.integrate import simulate

G = 9.81


def falling_plate(n: int) -> Model:
    m = Model(3)
    body = m.add_mesh(rectangular_plate(0.3, 0.3, n, n), material=Material(1.0e5, 7810.0, 0.3),
                      thickness=0.01, name="plate")
    m.fix(body.node_set("corner_00"), ("r",))
    m.set_gravity([0.0, 0.0, -G])
    m.finalize()
    return m


#: Timings are the best of this many runs (the machine may be shared).
REPEAT = 3


def per_step(n: int, steps: int, h: float = 1e-3, repeat: int | None = None,
             **kw) -> tuple[float, dict]:
    """Best-of-``repeat`` wall time per step of ``steps`` steps from the release."""
    best = None
    for _ in range(REPEAT if repeat is None else repeat):
        m = falling_plate(n)
        t0 = time.perf_counter()
        sol = simulate(m, (0.0, steps * h), h, rho_inf=1.0, progress=False, **kw)
        wall = time.perf_counter() - t0
        if best is None or wall < best[0]:
            best = (wall, sol.stats, m.ndof)
    wall, stats, ndof = best
    return wall / stats["n_steps"], dict(stats, ndof=ndof, wall=wall)


class Timers:
    """Wrap functions by name and accumulate their wall time (exclusive of nothing: nested
    timers are reported separately and may overlap)."""

    def __init__(self):
        self.t = defaultdict(float)
        self.n = defaultdict(int)
        self._undo = []

    def wrap(self, owner, attr, label):
        fn = getattr(owner, attr)

        @functools.wraps(fn)
        def timed(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                self.t[label] += time.perf_counter() - t0
                self.n[label] += 1

        setattr(owner, attr, timed)
        self._undo.append((owner, attr, fn))

    def restore(self):
        for owner, attr, fn in reversed(self._undo):
            setattr(owner, attr, fn)


def breakdown(n: int, steps: int, h: float = 1e-3, **kw) -> None:
    from ancflex.solvers import _sparse
    m = falling_plate(n)
    tm = Timers()
    tm.wrap(m, "internal_force_and_tangent", "kernels + tangent assembly")
    tm.wrap(m, "force", "force f(t, q, v) (incl. kernels)")
    tm.wrap(_sparse.SparseIterationSolver, "factor", "iteration matrix: sum + eliminate + factor")
    tm.wrap(_sparse.EliminatedFactor, "_factor_cholmod", "  of which CHOLMOD (values + numeric)")
    tm.wrap(_sparse.EliminatedFactor, "solve", "eliminated solves")
    tm.wrap(ga_mod, "saddle_matrix", "iteration matrix: saddle block")
    tm.wrap(nw_mod.LinearSolver, "__init__", "LU factorisation")
    tm.wrap(nw_mod.LinearSolver, "solve", "LU solves")
    tm.wrap(ga_mod.GeneralizedAlpha, "_build", "_build (tangents + matrix + factor)")
    t0 = time.perf_counter()
    sol = simulate(m, (0.0, steps * h), h, rho_inf=1.0, progress=False, **kw)
    wall = time.perf_counter() - t0
    tm.restore()
    st = sol.stats
    print(f"\nbreakdown, {n} x {n} plate ({m.ndof} coordinates), {kw or 'defaults'}, "
          f"{st['n_steps']} steps, {st['n_newton']} Newton iterations, "
          f"{st['n_factorizations']} factorisations, wall {wall:.3f} s "
          f"= {1e3 * wall / st['n_steps']:.3f} ms/step (incl. set-up)")
    for label in tm.t:
        print(f"  {label:44s} {tm.t[label]:8.3f} s  {100 * tm.t[label] / wall:5.1f} %  "
              f"({tm.n[label]} calls, {1e6 * tm.t[label] / max(tm.n[label], 1):9.1f} us each)")


def steady(n: int, steps: int, warm: int = 2, h: float = 1e-3, **kw) -> dict:
    """Wall time per step of ``steps`` steps after ``warm`` warm-up steps (the set-up: model
    assembly, the first consistent accelerations, pattern maps and the symbolic analysis,
    is reported separately as ``setup``), one BLAS thread."""
    from threadpoolctl import threadpool_limits

    from ancflex.integrate.generalized_alpha import GeneralizedAlpha
    with threadpool_limits(1):
        t0 = time.perf_counter()
        m = falling_plate(n)
        integ = GeneralizedAlpha(m, 0.0, 1.0, h, rho_inf=1.0, linear_solver="sparse", **kw)
        for _ in range(warm):
            integ.step()
        t1 = time.perf_counter()
        c1 = time.process_time()
        it0, f0 = integ.n_newton, integ.n_factorizations
        ss = getattr(integ, "_sparse_solver", None)
        pcg0 = ss.n_pcg_iterations if ss is not None else 0
        for _ in range(steps):
            integ.step()
        t2 = time.perf_counter()
        c2 = time.process_time()
    backend = ss.backend_used if ss is not None else "superlu (saddle)"
    if ss is not None and ss.ordering_used is not None and "ordering" in kw:
        backend += f" {ss.ordering_used[:3]}"      # the ordering CHOLMOD was given
    newton = (integ.n_newton - it0) / steps
    pcg = ((ss.n_pcg_iterations - pcg0) / max(integ.n_newton - it0, 1)) if ss is not None else 0.0
    return dict(ndof=m.ndof, step=(t2 - t1) / steps, cpu=(c2 - c1) / steps, setup=t1 - t0,
                steps=steps, newton=newton, fact=(integ.n_factorizations - f0) / steps,
                backend=backend, pcg=pcg)


STEADY_STEPS = {2: 50, 4: 40, 8: 20, 16: 10, 32: 5, 64: 3}


#: the cases of the scaling series: label -> GeneralizedAlpha options
SCALING_CASES = {
    "saddle SuperLU, full": dict(eliminate_fixed=False),
    "direct, full": dict(sparse_solve="direct"),
    "direct, modified": dict(sparse_solve="direct", newton="modified"),
    "pcg, full": dict(sparse_solve="pcg"),
    "pcg, modified": dict(sparse_solve="pcg", newton="modified"),
}


def scaling_series(sizes, old_up_to: int = 16, cases=None, orderings=None,
                   repeat: int = 1) -> None:
    """Per-step cost, old path (SuperLU on the saddle system) against the eliminated one
    (direct: CHOLMOD per refresh; pcg: conjugate gradients preconditioned by the constant
    part), full and modified Newton; growth per doubling of coordinates of the CPU time per
    step (``x prev ** (1 / log2(ndof ratio))``: 2.0 = linear) and of the CPU time per
    coordinate (1.0 = linear)."""
    print("\nper-step cost after 2 warm-up steps (1 BLAS thread), h = 1e-3, rho_inf = 1; "
          "growth columns from the CPU time")
    print(f"{'mesh':>7} {'ndof':>6} {'path':>32} {'steps':>5} {'Newton/st':>9} {'PCG/it':>6} "
          f"{'setup s':>8} {'ms/step':>8} {'cpu ms':>8} {'x prev':>6} {'/doubling':>9} "
          f"{'per coord':>9}")
    prev = {}
    variants = []
    for label, kw in SCALING_CASES.items():
        if cases is not None and label not in cases:
            continue
        if orderings and not label.startswith("saddle"):
            for o in orderings:
                variants.append((f"{label}, {o[:6]}", dict(kw, ordering=o), label, o))
        else:
            variants.append((label, kw, label, None))
    for n in sizes:
        first = {}
        runs = {}
        for _ in range(repeat):        # the variants alternate: the load hits them alike
            for label, kw, case, order in variants:
                if label.startswith("saddle") and n > old_up_to:
                    continue
                # modified Newton refreshes every few steps: time more steps to average that in
                steps = STEADY_STEPS[n] * (3 if kw.get("newton") == "modified" else 1)
                runs.setdefault(label, []).append(steady(n, steps, **kw))
        for label, kw, case, order in variants:
            if label not in runs:
                continue
            rs = runs[label]
            r = min(rs, key=lambda x: x["cpu"])          # best of repeat (CPU)
            spread = max(x["cpu"] for x in rs) / r["cpu"]
            name = f"{label} [{r['backend']}]"
            if order is not None:
                if case not in first:
                    first[case] = r["cpu"]
                else:
                    name += f" {r['cpu'] / first[case]:.3f}x"
            if repeat > 1:
                name += f" (spread {spread:.2f})"
            grow = per_d = per_c = ""
            if label in prev:
                ratio = r["cpu"] / prev[label][0]
                doublings = np.log2(r["ndof"] / prev[label][1])
                grow = f"{ratio:.2f}"
                per_d = f"{ratio ** (1.0 / doublings):.2f}"
                per_c = f"{(ratio * prev[label][1] / r['ndof']) ** (1.0 / doublings):.2f}"
            prev[label] = (r["cpu"], r["ndof"])
            print(f"{n:>3} x {n:<3} {r['ndof']:6d} {name:>32} {r['steps']:5d} {r['newton']:9.2f} "
                  f"{r['pcg']:6.1f} {r['setup']:8.2f} {1e3 * r['step']:8.2f} {1e3 * r['cpu']:8.2f} "
                  f"{grow:>6} {per_d:>9} {per_c:>9}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--scaling", type=int, nargs="*", default=None,
                    help="only the per-step scaling series for these meshes (e.g. 2 4 8 16 32 64)")
    ap.add_argument("--cases", nargs="+", default=None, choices=list(SCALING_CASES),
                    help="with --scaling: only these paths")
    ap.add_argument("--orderings", nargs="+", default=None,
                    choices=("auto", "amd", "nested_dissection"),
                    help="with --scaling: run each case with these CHOLMOD orderings side by side")
    ap.add_argument("--repeat", type=int, default=1,
                    help="with --scaling: best of this many runs (alternating the paths), "
                         "with the spread max / min")
    args = ap.parse_args()
    if args.scaling is not None:
        scaling_series(args.scaling or (2, 4, 8, 16, 32, 64), cases=args.cases,
                       orderings=args.orderings, repeat=args.repeat)
        return
    blas = [(i["internal_api"], i["num_threads"]) for i in threadpool_info()]
    print(f"BLAS pools: {blas}")

    # 1. the seed's plate over the full second
    _, st = per_step(2, 1000)
    wall = st["wall"]
    print(f"\n2 x 2 plate (108 coordinates), 1 s with h = 1e-3 (best of {REPEAT}): wall {wall:.2f} s "
          f"({st['n_steps']} steps, {st['n_newton']} Newton iterations, "
          f"{1e3 * wall / st['n_steps']:.2f} ms/step) -> "
          f"{'FASTER' if wall < 1.0 else 'SLOWER'} than real time ({1.0 / wall:.2f} x)")
    for newton in ("modified",):
        _, s2 = per_step(2, 1000, newton=newton)
        print(f"  {newton} Newton: wall {s2['wall']:.2f} s ({s2['n_newton']} iterations, "
              f"{s2['n_factorizations']} factorisations) -> "
              f"{'FASTER' if s2['wall'] < 1.0 else 'SLOWER'} than real time ({1.0 / s2['wall']:.2f} x)")

    # 2. BLAS threads on the dense (108) and sparse (3468) paths
    print("\nBLAS threads (ms/step):")
    for n, steps in ((2, 200), (16, 10)):
        rep = 1 if n >= 16 else None
        one, _ = per_step(n, steps, blas_threads=1, repeat=rep)
        allt, info = per_step(n, steps, blas_threads=None, repeat=rep)
        print(f"  {n:2d} x {n:<2d} ({info['ndof']:5d} coordinates): 1 thread {1e3 * one:8.2f}, "
              f"default threads {1e3 * allt:8.2f}  (ratio {allt / one:.2f})")

    # 3. the mesh series on the sparse path
    print("\nmesh series, sparse path, h = 1e-3, full Newton (set-up included):")
    print(f"{'mesh':>7} {'ndof':>6} {'elements':>8} {'steps':>5} {'Newton/step':>11} "
          f"{'ms/step':>9} {'us/element/step':>15} {'ratio to previous':>17}")
    prev = None
    series = (2, 4, 8, 16) if args.quick else (2, 4, 8, 16, 32)
    out = {}
    for n in series:
        steps = {2: 200, 4: 100, 8: 40, 16: 10, 32: 5}[n]
        t, info = per_step(n, steps, linear_solver="sparse", repeat=1 if n >= 16 else None)
        out[n] = t
        nel = n * n
        ratio = f"{t / prev:.2f}" if prev else ""
        print(f"{n:>3} x {n:<3} {info['ndof']:6d} {nel:8d} {info['n_steps']:5d} "
              f"{info['n_newton'] / info['n_steps']:11.2f} {1e3 * t:9.2f} {1e6 * t / nel:15.1f} "
              f"{ratio:>17}")
        prev = t
    print(f"  cost ratio 16x16 / 2x2 per step: {out[16] / out[2]:.1f} (elements x 64)")

    # 4. where the time goes
    breakdown(2, 200)
    breakdown(16, 10)
    breakdown(16, 10, linear_solver="sparse", newton="modified")

    # 5. the sparse LU: SuperLU's default column ordering against its symmetric mode
    lu_orderings((16,) if args.quick else (16, 32))


def lu_orderings(sizes) -> None:
    """SuperLU on the generalized-alpha iteration matrix ``[[M + s K, C^T], [C, 0]]`` at the
    release (s = beta h^2, h = 1e-3): default options (COLAMD, partial pivoting) against
    ``permc_spec='MMD_AT_PLUS_A', diag_pivot_thresh=0, SymmetricMode`` (the matrix is
    structurally symmetric, its upper block SPD)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from ancflex.integrate.newton import saddle_matrix
    print("\nSuperLU orderings on the iteration matrix (best of 3):")
    variants = {"default (COLAMD)": {},
                "symmetric mode (MMD_AT_PLUS_A, no pivoting)": dict(
                    permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                    options=dict(SymmetricMode=True))}
    for n in sizes:
        m = falling_plate(n)
        q, v = m.initial_state()
        K, _ = m.force_jacobians(0.0, q, v)
        s = 0.25 * 1e-3**2
        S = sp.csc_matrix(saddle_matrix(sp.csr_matrix(m.mass()) + s * sp.csr_matrix(K),
                                        m.constraint_jacobian(0.0, q), "sparse"))
        b = np.random.default_rng(0).standard_normal(S.shape[0])
        for name, opts in variants.items():
            times = []
            for _ in range(3):
                t0 = time.perf_counter()
                lu = spla.splu(S, **opts)
                times.append(time.perf_counter() - t0)
            x = lu.solve(b)
            res = np.linalg.norm(S @ x - b) / np.linalg.norm(b)
            print(f"  {n:2d} x {n:<2d} ({S.shape[0]:5d}): {name:44s} {1e3 * min(times):8.1f} ms, "
                  f"nnz(L+U) {lu.L.nnz + lu.U.nnz:9d}, residual {res:.1e}")


if __name__ == "__main__":
    main()
