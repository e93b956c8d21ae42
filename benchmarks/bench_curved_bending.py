"""Cost of the rotation-invariant (projected) bending of curved references, side by side.

Run:  python benchmarks/bench_curved_bending.py [--repeat N] [--threads N]

Prints microseconds per element of the element force + tangent for the same mesh with
``bending="constant"`` (the seed's: bending in the constant ``k``, nothing extra per
iteration) and ``bending="auto"`` (curved elements: projected bending in the nonlinear
part), and their ratio: a 24-DOF beam on a 45-degree arc and a bicubic cylindrical panel.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from ancflex.elements.beam3d import Beam3D
from ancflex.elements.cable import Section
from ancflex.elements.plate_curvature import CurvedPlate
from ancflex.materials import Material
from ancflex.mesh import circular_arc, cylindrical_panel


def _time(fn, repeat: int) -> float:
    fn()
    n = 1
    while True:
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


def _X0(mesh, nshape):
    blk = mesh.blocks[0]
    return mesh.coords[np.asarray(blk.nodes)].reshape(len(blk.nodes), nshape, 3), blk.size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    try:
        from threadpoolctl import threadpool_limits
        limit = threadpool_limits(args.threads)
    except ImportError:                # without threadpoolctl: whatever BLAS uses
        limit = None
    rng = np.random.default_rng(0)
    print("family            elements  constant [us/el]  auto [us/el]  ratio")
    beam_mat, plate_mat = Material(E=1e7, rho=1.0, nu=0.3), Material(E=1e9, rho=1e3, nu=0.3)
    sec = Section.rectangle(1.0, 1.0)
    for nel in (16, 256, 1024):
        X0, L = _X0(circular_arc(nel, radius=100.0, family="beam3d"), 8)
        X = X0 + 1e-3 * rng.standard_normal(X0.shape)
        t = []
        for mode in ("constant", "auto"):
            b = Beam3D(X0, L, beam_mat, sec, bending=mode)
            t.append(_time(lambda b=b: b.nonlinear_force_and_tangent(X), args.repeat) / nel * 1e6)
        print(f"beam3d arc        {nel:8d}  {t[0]:16.1f}  {t[1]:12.1f}  {t[1] / t[0]:5.2f}")
    for n in (4, 8, 16):
        X0, size = _X0(cylindrical_panel(1.0, 60.0, 0.5, n, n), 16)
        X = X0 + 1e-4 * rng.standard_normal(X0.shape)
        t = []
        for mode in ("constant", "auto"):
            p = CurvedPlate(X0, size, plate_mat, 0.01, bending=mode)
            t.append(_time(lambda p=p: p.nonlinear_force_and_tangent_blocks(X), args.repeat)
                     / n**2 * 1e6)
        print(f"plate panel       {n * n:8d}  {t[0]:16.1f}  {t[1]:12.1f}  {t[1] / t[0]:5.2f}")
    del limit


if __name__ == "__main__":
    main()
