"""Issue 12: the energy spike after a release (run c04 of docs/robot.md) and two remedies.

    PYTHONPATH=src python benchmarks/robot_release_spike.py [OUT.png] [--t-end 2.40]

Runs the robot with growth 6, ``new_foot_lock = "landing"``, ``latched_push = 0.1``,
``latch_delay = 0.8`` (release of A and lock of B at 2.35779 s) four ways: with the step
doubled back after every 4 good steps (``regrow_check=False``), with ``regrow_check=True`` (the default; doubled back
only when the local error estimate allows it), with the step regrown only after 50 good steps
(``ancflex.integrate.base.STEP_GROW_AFTER``), with ``rho_inf = 0.7``; prints the largest
energy, the energy-balance residual and the rejected steps, and draws energy, the released end's slope acceleration, the step size and the length
of its slope vector around the release (default ``docs/figures/robot_release_spike.png``).
"""
from __future__ import annotations

import argparse

import numpy as np


def run(mode: str, t_end: float):
    import ancflex.integrate.base as B
    import ancflex.reproduce.robot as R
    old = B.STEP_GROW_AFTER
    kw = dict(growth_rate=6.0, t_end=t_end, new_foot_lock="landing", latched_push=0.1,
              latch_delay=0.8)
    if mode == "grow50":
        B.STEP_GROW_AFTER = 50
    if mode == "rho07":
        kw["rho_inf"] = 0.7
    try:
        m, ctl, body, info, sol, rows = R.simulate_robot(
            R.FlippingRobot(**kw), progress=False,
            integrator_options={"regrow_check": mode == "default"})
    finally:
        B.STEP_GROW_AFTER = old
    eb = R.energy_balance(m, sol, rows)
    t_rel = [e["t"] for e in ctl.log if e["event"] == "release"][0]
    print(f"{mode:8s} max energy {np.max(sol.energy):10.4g} J, balance residual "
          f"{eb['residual_relative']:.2e} of the work terms, rejected steps "
          f"{sol.stats['n_rejected']}, release at {t_rel:.6f} s")
    return sol, t_rel


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("out", nargs="?", default="docs/figures/robot_release_spike.png")
    ap.add_argument("--t-end", type=float, default=2.40)
    a = ap.parse_args(argv)
    res = {mode: run(mode, a.t_end) for mode in ("unguarded", "default", "grow50", "rho07")}
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(4, 1, figsize=(8, 9.5), sharex=True)
    labels = {"unguarded": "regrow_check=False: step doubled after every 4 good steps",
              "default": "regrow_check (default): doubled only when the error estimate allows it"}
    for (mode, st) in (("unguarded", "r-"), ("default", "b--")):
        sol, t_rel = res[mode]
        t = (sol.t - t_rel) * 1e3
        sel = (t > -3) & (t < 8)
        Q = sol.q.reshape(len(sol.t), -1, 2)
        A = sol.a.reshape(len(sol.t), -1, 2)
        ax[0].semilogy(t[sel], sol.energy[sel], st, lw=1.2, label=labels[mode])
        ax[1].semilogy(t[sel], np.linalg.norm(A[sel, 1], axis=1), st, lw=1.2)
        ax[2].semilogy(t[sel], sol.h[sel], st, lw=1.2, drawstyle="steps-pre")
        ax[3].plot(t[sel], np.linalg.norm(Q[sel, 1], axis=1), st, lw=1.2)
    ax[0].set_ylabel("mechanical energy [J]")
    ax[1].set_ylabel("|r_x''|, released end [1/s^2]")
    ax[2].set_ylabel("step h [s]")
    ax[3].set_ylabel("|r_x|, released end [-]")
    ax[3].set_xlabel("t - t_release [ms]  (release of foot A and lock of B at 0, run c04)")
    for x in ax:
        x.axvline(0.0, color="k", ls=":", lw=0.8)
        x.grid(True, alpha=0.3)
    ax[0].legend(fontsize=8, loc="upper left")
    fig.suptitle("issue 12: the spike after a release (c04: growth 6, latched_push 0.1, "
                 "landing lock)", fontsize=10)
    fig.tight_layout()
    fig.savefig(a.out, dpi=100)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
