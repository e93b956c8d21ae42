"""Capture nets of 4x4 to 32x32 meshes hit by the seed's body: time per step and scaling.

The seed's net (8 m x 8 m, corners pinned, one cable element per mesh side) refined to
``n x n`` meshes, hit at its centre by the body of ``examples/net_impact.toml`` (20 kg,
8 m/s) of radius ``--radius`` (default 0.1 m: a body wider than a mesh, as the seed's 0.3 m
on the 0.25 m meshes of 32 x 32, is touched by strongly wrapped elements whose closest point
can jump, see docs/net.md) starting in contact.  For each size: coordinates, elements, steps, wall time
per accepted step of the whole integrator (Newton, sparse solve, step control) with full and
with modified Newton (factorisations re-used, ``[dynamics] newton = "modified"``), and the cost
of one contact evaluation (force + tangent) with the Bezier-box broad phase against the same
closest-point search over every element (no broad phase), side by side in this run.

``--capture``: the issue's capture goal instead: bodies of the seed's momentum (160 kg m/s),
radius 0.05-0.3 m, mass 2-20 kg (80-8 m/s), at the centre crossing and between crossings
(on the cable x = 4 m, y = 3 m; frictionless and mu = 0.3), on the example's net (4 x 4 meshes, 2 elements per mesh
side), ``--after`` seconds after contact: outcome, lowest height of the body above the net's
lowest point, deepest penetration / radius, energy balance.

Run:  PYTHONPATH=src python benchmarks/bench_net.py [--sizes 4 8 16 32] [--steps 20]
      PYTHONPATH=src python benchmarks/bench_net.py --capture [--after 0.1]
"""
from __future__ import annotations

import argparse
import json
import time
import tomllib
from pathlib import Path

import numpy as np

from ancflex.contact import SphereCableContact
from ancflex.integrate import simulate
from ancflex.scenarios.dynamics import build_run
from ancflex.scenarios.loader import parse_scenario

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "net_impact.toml"


def scenario(n: int, steps: int, radius: float, newton: str = "full") -> dict:
    d = tomllib.loads(EXAMPLE.read_text())
    d["dynamics"]["newton"] = newton
    d["contacts"][0]["radius"] = radius
    d["bodies"][0]["meshes"] = [n, n]
    d["bodies"][0]["elements_per_cell"] = 1
    d["constraints"] = d["constraints"][:1]            # one element per mesh: no unused gradients
    d["rigid_bodies"][0]["position"] = [4.0, 4.0, radius - 1e-3]   # 1 mm penetration at the start
    d["dynamics"]["t_end"] = steps * d["dynamics"]["h"]
    return d


def contact_cost(ct: SphereCableContact, q, v, repeat: int = 20) -> tuple[float, float]:
    """Seconds per force + tangent evaluation, with and without the broad phase."""
    def timed():
        t0 = time.perf_counter()
        for _ in range(repeat):
            ct._cache = []
            ct.force(0.0, q, v)
            ct._cache = []
            ct.jacobians(0.0, q, v)
        return (time.perf_counter() - t0) / repeat

    with_bp = timed()
    keep = ct._candidates
    ct._candidates = lambda X, c, reach: np.arange(ct.nel)     # every element is a candidate
    try:
        without = timed()
    finally:
        ct._candidates = keep
    return with_bp, without


def capture(after: float, out: Path | None) -> list[dict]:
    from ancflex.reproduce.net import analyse
    rows = []
    print(f"{'R [m]':>6} {'m [kg]':>6} {'v [m/s]':>7} {'where':>18} {'mu':>4} {'outcome':>22} "
          f"{'min height [m]':>14} {'pen/R':>6} {'balance':>8} {'steps':>5} {'wall s':>6}")
    cases = [(R, mass, where, xy, mu)
             for R, mass in ((0.05, 2.0), (0.05, 20.0), (0.1, 5.0), (0.3, 2.0), (0.3, 20.0))
             for where, xy, mus in (("centre crossing", (4.0, 4.0), (0.0,)),
                                    ("between crossings", (4.0, 3.0), (0.0, 0.3)))
             for mu in mus]
    for R, mass, where, xy, mu in cases:
        d = tomllib.loads(EXAMPLE.read_text())
        v0 = 160.0 / mass
        d["rigid_bodies"][0].update(mass=mass, position=[xy[0], xy[1], R + 0.005],
                                    inertia=[0.4 * mass * R * R] * 3)
        d["initial_velocity"][0]["velocity"] = [0.0, 0.0, -v0]
        d["contacts"][0].update(radius=R, friction=mu)
        d["dynamics"]["t_end"] = 0.005 / v0 + after
        run = build_run(parse_scenario(d))
        t0 = time.perf_counter()
        sol = simulate(run.model, run.t_span, run.h, progress=False, throw=False,
                       **run.options)
        wall = time.perf_counter() - t0
        res = analyse(run.model, sol, (8.0, 8.0), mass)
        res.pop("series")
        res.update(radius=R, mass=mass, speed=v0, where=where, friction=mu,
                   success=bool(sol.success), steps=int(sol.stats["n_steps"]), wall_s=wall)
        rows.append(res)
        print(f"{R:>6.2f} {mass:>6.0f} {v0:>7.0f} {where:>18} {mu:>4.1f} {res['outcome']:>22} "
              f"{res.get('min_height_above_net_lowest_m', float('nan')):>14.3f} "
              f"{res['max_penetration_over_radius']:>6.3f} "
              f"{res['energy_balance_max_rel']:>8.1e} {res['steps']:>5} {wall:>6.1f}"
              + ("" if sol.success else f"  FAILED: {sol.message}"))
        if out:
            out.write_text(json.dumps(rows, indent=1))
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[4, 8, 16, 32])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--radius", type=float, default=0.1,
                    help="body radius [m] (default 0.1: smaller than the 32 x 32 mesh, 0.25 m)")
    ap.add_argument("--json", type=str, default=None)
    ap.add_argument("--capture", action="store_true")
    ap.add_argument("--after", type=float, default=0.1)
    a = ap.parse_args(argv)
    if a.capture:
        capture(a.after, Path(a.json) if a.json else None)
        return
    rows = []
    print(f"{'meshes':>7} {'ndof':>6} {'elements':>8} {'steps':>5} {'rejected':>8} {'s/step':>8} "
          f"{'x 4x4':>6} {'modified s/step':>15} {'full/mod':>8} {'contact ms':>10} "
          f"{'no broad phase ms':>17} {'gain':>5}")
    for n in a.sizes:
        per = {}
        for newton in ("full", "modified"):
            run = build_run(parse_scenario(scenario(n, a.steps, a.radius, newton)))
            m = run.model
            ct = next(f for f in m.extra_forces if isinstance(f, SphereCableContact))
            t0 = time.perf_counter()
            sol = simulate(m, run.t_span, run.h, progress=False, **run.options)
            per[newton] = (time.perf_counter() - t0) / max(sol.stats["n_steps"], 1)
            if newton == "full":
                stats = sol.stats
                cbp, cno = contact_cost(ct, sol.q[-1], sol.v[-1])
        rows.append({"meshes": n, "ndof": int(m.ndof), "elements": int(ct.nel),
                     "steps": int(stats["n_steps"]), "rejected": int(stats["n_rejected"]),
                     "s_per_step": per["full"], "s_per_step_modified_newton": per["modified"],
                     "contact_eval_s": cbp, "contact_eval_all_elements_s": cno})
        base = rows[0]["s_per_step"]
        print(f"{n:>4}x{n:<2} {m.ndof:>6} {ct.nel:>8} {stats['n_steps']:>5} "
              f"{stats['n_rejected']:>8} {per['full']:>8.3f} {per['full'] / base:>6.1f} "
              f"{per['modified']:>15.3f} {per['full'] / per['modified']:>8.1f} {1e3 * cbp:>10.2f} "
              f"{1e3 * cno:>17.2f} {cno / cbp:>5.1f}")
    if len(rows) > 1:
        r0, r1 = rows[0], rows[-1]
        slope = np.log(r1["s_per_step"] / r0["s_per_step"]) / np.log(r1["ndof"] / r0["ndof"])
        print(f"time per step (full Newton) grows like ndof^{slope:.2f} from "
              f"{r0['meshes']}x{r0['meshes']} to {r1['meshes']}x{r1['meshes']}")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
