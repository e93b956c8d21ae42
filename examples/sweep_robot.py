"""Sweep: the flipping robot (seed Fig. 6) over its controller, with ancflex.sweep.map_function.

The robot is not a scenario file but the Python dataclass
``ancflex.reproduce.robot.FlippingRobot`` (docs/robot.md); ``map_function`` sweeps any of its
fields.  Here the saturated velocity-feedback law ``controller = "heuristic"`` over its ``gain``
[1/s] and the designed law over its placed ``growth_rate`` [1/s], each run recording the
first landing time and how far the robot got.  Run (each run is one full robot simulation;
``--t-end 0.05 --scheduler serial`` checks the set-up in seconds):

    python examples/sweep_robot.py [--t-end 6] [--out robot_sweep]

The ``if __name__ == "__main__"`` guard is needed by every Dask (multiprocessing) script.
"""
from __future__ import annotations

import argparse
import dataclasses

import ancflex


def flip(**fields) -> dict:
    """One robot run with the given FlippingRobot fields; the columns of the summary."""
    from ancflex.reproduce.robot import FlippingRobot, simulate_robot
    cfg = dataclasses.replace(FlippingRobot(), **fields)
    m, ctl, body, info, sol, rows = simulate_robot(cfg, progress=False)
    landings = [e["t"] for e in ctl.log if e["event"] == "landing"]
    feet = [e["new_foot_position"][0] for e in ctl.log if e["event"] == "release"]
    return {"first_landing": landings[0] if landings else float("nan"),
            "n_landings": len(landings), "advance": feet[-1] if feet else 0.0,
            "t_final": float(sol.t[-1]), "sim_status": sol.message}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-end", type=float, default=6.0)
    ap.add_argument("--out", default="robot_sweep")
    ap.add_argument("--scheduler", default=None, help="tcp://HOST:8786 (default: local)")
    a = ap.parse_args()
    velocity = ancflex.sweep.map_function(
        flip, vary={"gain": [1.5, 2.5, 4.0, 6.0]},
        fixed={"controller": "heuristic", "t_end": a.t_end}, out=f"{a.out}/velocity",
        scheduler=a.scheduler)
    designed = ancflex.sweep.map_function(
        flip, vary={"growth_rate": [1.0, 1.5, 2.0]},
        fixed={"controller": "designed", "t_end": a.t_end}, out=f"{a.out}/designed",
        scheduler=a.scheduler)
    for name, df in (("velocity feedback", velocity), ("designed", designed)):
        print(f"\n{name}:")
        print(df.drop(columns=["worker", "message"]).to_string(index=False))


if __name__ == "__main__":
    main()
