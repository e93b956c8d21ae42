"""Run flipping-robot variants and write their key results (events, landings, feet, energy
balance, drive maxima) as JSON: the search log of ``docs/robot.md`` and the reference of the
refactoring test come from here.

    PYTHONPATH=src python benchmarks/robot_runs.py OUT.json [--reduced] key=value ...

``key=value`` are :class:`ancflex.reproduce.robot.FlippingRobot` fields (values parsed as
Python literals, e.g. ``new_foot_lock='landing' latch_delay=0.05``).
"""
from __future__ import annotations

import ast
import json
import sys
import time

import numpy as np


def main(argv: list[str]) -> dict:
    from ancflex.reproduce.robot import FlippingRobot, energy_balance, simulate_robot
    out, rest = argv[0], argv[1:]
    reduced = "--reduced" in rest
    kw = {}
    for a in rest:
        if a.startswith("--"):
            continue
        k, v = a.split("=", 1)
        try:
            kw[k] = ast.literal_eval(v)
        except (ValueError, SyntaxError):
            kw[k] = v
    cfg = FlippingRobot(**kw)
    t0 = time.perf_counter()
    m, ctl, body, info, sol, rows = simulate_robot(cfg, progress=False, energy_terms=not reduced,
                                                   reduced=reduced, reduced_modes=cfg.reduced_modes)
    wall = time.perf_counter() - t0
    q = ctl.simulated_system.expand(sol.q) if reduced else sol.q
    A, B = ctl.units
    res = {"config": kw, "reduced": reduced, "wall_s": wall, "status": sol.message,
           "success": bool(sol.success), "t_final": float(sol.t[-1]), "flips": ctl.flips,
           "events": ctl.log,
           "landings": [[e["t"], e["tip"][0]] for e in ctl.log if e["event"] == "landing"],
           "final_A": q[-1, A.rdofs].tolist(), "final_B": q[-1, B.rdofs].tolist(),
           "max_energy_J": float(np.max(sol.energy)) if sol.energy is not None else None,
           "drive_max": [max(float(np.max(np.abs(np.array([s[k] for s in c.segments]))))
                             for c in ctl.carriages) for k in (2, 3)],
           "stroke_max": max(float(np.max(np.abs(c.history(np.array([s[0] for s in c.segments]))[0]
                                                 - c.home))) for c in ctl.carriages)}
    if not reduced:
        res["energy_balance"] = energy_balance(m, sol, rows)
    # after the last foot change: how far ahead of the standing foot the free end got, and how
    # low it came while ahead (a landing ahead needs the height to reach 0 there)
    t_last = max([e["t"] for e in ctl.log if e["event"] in ("lock", "wrist")] or [0.0])
    foot = ctl.units[ctl.foot]
    tip = ctl.tip_unit
    sel = sol.t > t_last + 0.05
    if np.any(sel):
        dx = q[sel, tip.rdofs[0]] - q[sel, foot.rdofs[0]]
        hy = q[sel, tip.rdofs[1]] - cfg.floor
        ahead = dx > 0
        res["after_last_lock"] = {"t_from": t_last, "max_ahead_m": float(dx.max()),
                                  "min_height_ahead_m": float(hy[ahead].min()) if ahead.any() else None,
                                  "min_height_m": float(hy.min()), "max_height_m": float(hy.max())}
    np.savez_compressed(out.replace(".json", ".npz"), t=sol.t, A=q[:, np.r_[A.rdofs, A.gdofs]],
                        B=q[:, np.r_[B.rdofs, B.gdofs]])
    with open(out, "w") as f:
        json.dump(res, f, indent=1, default=float)
    print(json.dumps({k: res[k] for k in ("flips", "landings", "t_final", "status", "wall_s")},
                     default=float))
    return res


if __name__ == "__main__":
    main(sys.argv[1:])
