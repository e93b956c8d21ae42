"""Time the vectorised force + tangent kernels of the cable and 24-DOF beam families.

Run:  python benchmarks/bench_cable_kernels.py [--repeat N] [--threads N]

Prints microseconds per element of ``nonlinear_force_and_tangent`` for 8 ... 4096 elements
(best of ``--repeat`` runs, each averaged over enough calls to last ~0.2 s).  Goal for the
planar cable: < 3 us/element at 4096 elements.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from ancflex.elements.beam3d import Beam3D
from ancflex.elements.cable import Cable, Section
from ancflex.materials import Material

SIZES = (8, 32, 128, 512, 1024, 4096)


def _time(fn, repeat: int) -> float:
    fn()
    n = 1
    while True:                        # calls per sample: about 0.2 s
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        dt = time.perf_counter() - t0
        if dt > 0.2 or n > 10000:
            break
        n *= 2
    best = dt / n
    for _ in range(repeat - 1):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def families(nel: int):
    mat = Material(E=2.0e9, rho=7.8e3, nu=0.3)
    rng = np.random.default_rng(0)
    out = {}
    for name, dim, kw in (("cable2d", 2, {}), ("cable2d-mean", 2, dict(mean_axial_strain=True)),
                          ("cable3d", 3, {})):
        c = Cable.straight(np.zeros(dim), np.eye(dim)[0], nel, mat, Section.circle(0.01), **kw)
        out[name] = (c, c.X0 + 1e-3 * rng.standard_normal(c.X0.shape))
    b = Beam3D.straight([0, 0, 0], [1, 0, 0], nel, mat, Section.rectangle(0.01, 0.01))
    out["beam3d"] = (b, b.X0 + 1e-3 * rng.standard_normal(b.X0.shape))
    bs = Beam3D.straight([0, 0, 0], [1, 0, 0], nel, mat, Section.rectangle(0.0006, 0.02))
    out["beam3d-strip"] = (bs, bs.X0 + 1e-3 * rng.standard_normal(bs.X0.shape))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1, help="BLAS threads (default 1)")
    args = ap.parse_args()
    try:
        from threadpoolctl import threadpool_limits
        limit = threadpool_limits(args.threads)
    except ImportError:  # pragma: no cover
        limit = None
    names = list(families(8))
    print("force + tangent, microseconds per element (best of %d)" % args.repeat)
    print(f"{'nel':>6} " + " ".join(f"{n:>13}" for n in names))
    for nel in SIZES:
        fams = families(nel)
        row = []
        for n in names:
            fam, X = fams[n]
            row.append(_time(lambda: fam.nonlinear_force_and_tangent(X), args.repeat) / nel * 1e6)
        print(f"{nel:>6} " + " ".join(f"{v:13.2f}" for v in row))
    del limit


if __name__ == "__main__":
    main()
