"""Search for repeated flipping with the seed's hardware only (issue 12, robot item 2).

Every strategy is a few numbers of :class:`ancflex.reproduce.robot_seed.SeedStrategy` (what the
old carriage does while latched, when the old foot is released, when the new foot is locked,
an open-loop swing-over of the new carriage) on top of ``FlippingRobot`` fields; the runs go
through the project's sweep engine (``ancflex.sweep.map_function``, Dask LocalCluster on the
machine's cores, or ``--serial``) and every run is appended to
``benchmarks/robot_search_results.json`` (keys ``r<family>_<n>``; the old entries are kept).

To keep each run short:

* **restart after the first landing**: every run of a family starts from a checkpoint (the
  full state at the first controller sample after the first landing, and the controller's
  phase), written once per first-flip configuration (``checkpoint``).  Only what happens
  after the landing differs between the runs of a family, so nothing is lost; the restart is
  an ordinary consistent restart at a sample time, like every sample of the loop (checked:
  ``check-restart`` compares a restarted run with a continuous one);
* **stop when the flip is judged**: at the ``stop_landings``-th landing (+0.05 s), or
  ``give_up`` seconds after the last lock without a landing, or when the mechanical energy
  exceeds ``energy_cap`` (a spike: not trusted).

    PYTHONPATH=$PWD/src python benchmarks/robot_search.py FAMILY [--serial] [--workers N]
    PYTHONPATH=$PWD/src python benchmarks/robot_search.py check-restart

FAMILY is one of the keys of ``FAMILIES`` below (``python benchmarks/robot_search.py list``),
run in this order in the search of ``docs/robot.md``: release, release2, sine, carriage,
carriage2, span, span2.  The exploratory full run ``rlk_00`` of the log is
``run_strategy("rlk_00", BASE, {"lock_rule": "lean_max", "latched_law": "push",
"lock_lean_deg": -30.0, "lock_timeout": 0.3}, {"latched_push": 0.1, "latch_delay": 0.5},
resume=False)``.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import pickle
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "robot_search_results.json"
CHECKPOINTS = HERE.parent / "out" / "robot_search"

#: the first flip of every family: growth 4 1/s lands at 1.947 s (the short first flip, item 4)
BASE = {"new_foot_lock": "landing", "growth_rate": 4.0, "rho_inf": 0.9}
#: the same with more numerical damping (generalized-alpha rho_inf = 0.7)
BASE7 = {**BASE, "rho_inf": 0.7}


# ----------------------------------------------------------------------------- checkpoints
def _first_phase_key(base: dict) -> str:
    return hashlib.sha1(json.dumps(base, sort_keys=True, default=str).encode()).hexdigest()[:10]


def make_checkpoint(base: dict) -> Path:
    """Run ``base`` (no strategy) to the first controller sample after the first landing and
    save the state and the controller's phase there."""
    from ancflex.reproduce.robot import FlippingRobot, simulate_robot
    CHECKPOINTS.mkdir(parents=True, exist_ok=True)
    path = CHECKPOINTS / f"first_landing_{_first_phase_key(base)}.pkl"
    if path.exists():
        return path
    cfg = FlippingRobot(**{**base, "t_end": 10.0})
    saved = {}

    def stop(ctl, integ):
        t = integ.state.t
        if ctl.phase == "latched" and not saved:
            car = ctl.units[ctl.foot].carriage
            if abs(car.segments[-1][0] - t) < 1e-12:       # a sample at this very time
                tip = ctl.tip_unit
                saved.update(t=float(t), q=integ.state.q.copy(), v=integ.state.v.copy(),
                             log=json.loads(json.dumps(ctl.log)), segments=list(car.segments),
                             pin=tip.pin.values.copy(), tip=tip.name,
                             t_landing=[e["t"] for e in ctl.log if e["event"] == "landing"][0])
                return True
        return False

    m, ctl, body, info, sol, rows = simulate_robot(cfg, progress=False, energy_terms=False, stop=stop)
    if not saved:
        raise RuntimeError(f"no landing in the first-flip run {base}: {sol.message}")
    saved["base"] = base
    path.write_bytes(pickle.dumps(saved))
    return path


def restore(saved: dict):
    """``setup(model, controller)`` for :func:`simulate_robot` that puts a fresh robot into the
    checkpoint's state (the first foot clamped on its carriage, the caught end pinned)."""
    def setup(m, ctl):
        # the integrator reads the initial state once; the design model (ConstrainedPlant)
        # reads the model's initial state as its reference: give it back after the first step
        q_ref, v_ref = m.initial_state()
        m.set_initial_coordinates(saved["q"])
        m.set_initial_velocity(saved["v"])
        setup.reset = lambda: (m.set_initial_coordinates(q_ref), m.set_initial_velocity(v_ref))
        ctl.log[:] = saved["log"]
        ctl.phase = "latched"
        car = ctl.units[ctl.foot].carriage
        car.segments[:] = [tuple(s) for s in saved["segments"]]
        tip = ctl.tip_unit
        tip.pin.engage(saved["q"])
        tip.pin.values = saved["pin"].copy()
        ctl.catch.armed = False
        ctl.releaser.schedule(saved["t_landing"])
        if hasattr(ctl, "start_latched"):       # the strategy's part of the landing
            ctl.start_latched(saved["t_landing"], saved["q"], saved["v"])
            if ctl.strategy.carriage_pin:        # the pin rides on the caught end's carriage
                tip.t_catch = saved["t_landing"]
                tip.catch(saved["q"])
                ctl.carriages.append(tip.carriage)
    return setup


# ----------------------------------------------------------------------------- one run
def run_strategy(name: str, base: dict, strategy: dict, fields: dict | None = None,
                 stop_landings: int = 2, give_up: float = 2.5, energy_cap: float = 3.0,
                 t_end: float = 10.0, resume: bool = True) -> dict:
    """One seed-hardware run; returns the columns of the sweep table (``record``: the whole
    log entry as JSON)."""
    from ancflex.reproduce.robot import FlippingRobot, energy_balance, simulate_robot
    from ancflex.reproduce.robot_seed import SeedStrategy
    fields = dict(fields or {})
    cfg = FlippingRobot(**{**base, **fields, "t_end": t_end, "seed_strategy": SeedStrategy.of(strategy)})
    saved = pickle.loads(make_checkpoint(base).read_bytes()) if resume else None
    state = {"reason": "t_end", "reset": True}
    setup = restore(saved) if saved else None

    def stop(ctl, integ):
        if saved and state.pop("reset", None) is not None:
            setup.reset()
        st = integ.state
        n_land = sum(e["event"] == "landing" for e in ctl.log)
        if n_land >= stop_landings:
            t_l = [e["t"] for e in ctl.log if e["event"] == "landing"][-1]
            if st.t >= t_l + 0.05:
                state["reason"] = f"{stop_landings} landings"
                return True
        locks = [e["t"] for e in ctl.log if e["event"] in ("lock", "release")]
        if locks and ctl.phase != "latched" and st.t > max(locks) + give_up:
            state["reason"] = f"no landing {give_up} s after the last lock"
            return True
        e = float(ctl.model.energy(st.q, st.v))
        if e > energy_cap:
            state["reason"] = f"energy {e:.3g} J > {energy_cap} J (spike: not trusted)"
            return True
        return False

    wall0, cpu0 = time.perf_counter(), time.process_time()
    m, ctl, body, info, sol, rows = simulate_robot(
        cfg, progress=False, energy_terms=True, t0=saved["t"] if saved else 0.0,
        setup=setup, stop=stop)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    rec = summarize(cfg, ctl, sol, rows, m, energy_balance)
    rec.update(name=name, base=base, fields=fields, strategy=strategy, stop_reason=state["reason"],
               resumed_from=saved["t"] if saved else None, wall_s=wall, cpu_s=cpu)
    return {"flips": rec["flips"], "landings": len(rec["landings_t_x"]),
            "max_ahead_m": (rec.get("after_last_lock") or {}).get("max_ahead_m", math.nan),
            "min_height_ahead_m": (rec.get("after_last_lock") or {}).get("min_height_ahead_m") or math.nan,
            "lock_lean_deg": (rec["lock_lean_deg"] or [math.nan])[-1], "stop_reason": state["reason"],
            "record": json.dumps(rec, default=float)}


def summarize(cfg, ctl, sol, rows, m, energy_balance) -> dict:
    """The log entry of one run: events, landings, lock leans, how far ahead / how low the free
    end got after the last lock, drive maxima and which limits were reached, energy."""
    A, B = ctl.units
    q = sol.q
    ext = [c.extremes() for c in ctl.carriages]
    L = {"stroke": cfg.stroke, "v_max": cfg.v_max, "a_max": cfg.a_max}
    drive = {"max_abs_excursion_m": max(e["max_abs_excursion_m"] for e in ext),
             "max_abs_velocity_m_s": max(e["max_abs_velocity_m_s"] for e in ext),
             "max_abs_acceleration_m_s2": max(e["max_abs_acceleration_m_s2"] for e in ext)}
    reached = [k for k, key in (("stroke", "max_abs_excursion_m"), ("v_max", "max_abs_velocity_m_s"),
                                ("a_max", "max_abs_acceleration_m_s2")) if drive[key] >= L[k] * (1 - 1e-6)]
    violated = [k for k, key in (("stroke", "max_abs_excursion_m"), ("v_max", "max_abs_velocity_m_s"),
                                 ("a_max", "max_abs_acceleration_m_s2")) if drive[key] > L[k] * (1 + 1e-9)]
    rec = {"status": sol.message, "success": bool(sol.success), "t_start": float(sol.t[0]),
           "t_final": float(sol.t[-1]), "flips": ctl.flips, "events": ctl.log,
           "landings_t_x": [[e["t"], e["tip"][0]] for e in ctl.log if e["event"] == "landing"],
           "lock_lean_deg": [e["lean_deg"] for e in ctl.log if e["event"] == "lock"],
           "final_A": q[-1, A.rdofs].tolist(), "final_B": q[-1, B.rdofs].tolist(),
           "max_energy_J": float(np.max(sol.energy)), "drive": drive, "limits_reached": reached,
           "limits_violated": violated}
    try:
        eb = energy_balance(m, sol, rows)
        rec["energy_balance_residual_relative"] = eb["residual_relative"]
    except Exception as exc:       # pragma: no cover - report, do not lose the run
        rec["energy_balance_error"] = str(exc)
    t_last = max([e["t"] for e in ctl.log if e["event"] in ("lock", "swing end")] or [0.0])
    foot, tip = ctl.units[ctl.foot], ctl.tip_unit
    sel = sol.t > t_last + 0.05
    if np.any(sel) and ctl.phase in ("excite", "maneuver"):
        dx = q[sel, tip.rdofs[0]] - q[sel, foot.rdofs[0]]
        hy = q[sel, tip.rdofs[1]] - cfg.floor
        ahead = dx > 0
        rec["after_last_lock"] = {"t_from": t_last, "max_ahead_m": float(dx.max()),
                                  "min_height_ahead_m": float(hy[ahead].min()) if ahead.any() else None,
                                  "min_height_m": float(hy.min()), "max_height_m": float(hy.max())}
    return rec


# ----------------------------------------------------------------------------- the families
def _fam(prefix, runs, base=BASE, **run_options):
    return {"prefix": prefix, "base": base, "runs": runs, "options": run_options}


_PUSH = {"_fields": {"latched_push": 0.1, "latch_delay": 1.2}}

FAMILIES = {
    # (2)+(3) while both ends are latched: push / pump the arch with the old carriage and
    #     release (the new foot locks at once) at the caught end's most upright moment
    "release": _fam("re", [
        {"latched_law": "push", "release_rule": "lean_max", "release_after": 0.3,
         "release_lean_deg": -40.0, **_PUSH},
        {"latched_law": "push", "release_rule": "lean_max", "release_after": 0.3,
         "release_lean_deg": -40.0, "_fields": {"latched_push": 0.1, "push_frequency": 3.0, "latch_delay": 1.2}},
        {"latched_law": "pump", "pump_gain": 3.0, "pump_center": 0.05, "release_rule": "lean_max",
         "release_after": 0.6, "release_lean_deg": -40.0, "_fields": {"latch_delay": 1.5}},
        {"latched_law": "pump", "pump_gain": -3.0, "pump_center": 0.05, "release_rule": "lean_max",
         "release_after": 0.6, "release_lean_deg": -40.0, "_fields": {"latch_delay": 1.5}},
        {"latched_law": "sine", "sine_amplitude": 0.05, "sine_frequency": 3.0, "pump_center": 0.05,
         "sine_ramp": 0.0, "sine_kx": 0.0, "release_rule": "lean_max", "release_after": 0.6, "release_lean_deg": -40.0, "_fields": {"latch_delay": 1.5}},
        {"latched_law": "sine", "sine_amplitude": 0.04, "sine_frequency": 5.0, "pump_center": 0.06,
         "sine_ramp": 0.0, "sine_kx": 0.0, "release_rule": "lean_max", "release_after": 0.6, "release_lean_deg": -40.0, "_fields": {"latch_delay": 1.5}}]),
    # (the swing-over of item (1) is in "sine" below, rsn_04/05; the lock at a chosen phase
    # of item (3) with the pin left free is rrf_04 and the full run rlk_00)
    # second round: rho_inf = 0.7 (more numerical damping: the runs rre_01..05 spiked, like
    # c04/c10/c12 of the first search; c15 showed 0.7 removes the spike after the lock), and
    # the release at a higher lean
    "release2": _fam("rf", [
        {"latched_law": "push", "release_rule": "lean_max", "release_after": 0.3,
         "release_lean_deg": lean, "_fields": {"latched_push": 0.1, "push_frequency": f, "latch_delay": 1.2}}
        for f, lean in ((3.0, -20.0), (3.0, -12.0), (1.5, -20.0), (5.0, -12.0))] + [
        {"latched_law": "push", "lock_rule": "lean_max", "lock_lean_deg": -20.0, "lock_after": 0.02,
         "lock_timeout": 0.3, "_fields": {"latched_push": 0.1, "push_frequency": 3.0, "latch_delay": 0.6}},
        {"latched_law": "pump", "pump_gain": 1.0, "pump_center": 0.07, "release_rule": "lean_max",
         "release_after": 0.5, "release_lean_deg": -15.0, "_fields": {"latch_delay": 1.5}}], base=BASE7),
    # third round: an open-loop oscillation of the old carriage while latched, ramped in and
    # kept between home and the stroke's end towards the caught end (c >= A: never stretching
    # the arch), at a range of frequencies; release at the most upright moment above -15 deg.
    # And the swing-over of the new carriage after a push (rrf_00's latched phase).
    "sine": _fam("sn", [
        {"latched_law": "sine", "sine_amplitude": 0.05, "pump_center": 0.05, "sine_frequency": f,
         "release_rule": "lean_max", "release_after": 0.4, "release_lean_deg": -15.0,
         "_fields": {"latch_delay": 1.5}} for f in (2.0, 3.0, 4.0, 6.0)] + [
        {"latched_law": "push", "release_rule": "lean_max", "release_after": 0.3, "release_lean_deg": -20.0,
         "swing": sw, "swing_delay": 0.0, "_fields": {"latched_push": 0.1, "push_frequency": 3.0, "latch_delay": 1.2}}
        for sw in ([-0.1, 0.1], [0.1, -0.1, 0.1])], base=BASE7),
    # fourth round: the caught end's pin rides on its own carriage (CarriagePinDrive), which
    # pushes it towards the old foot while both ends are latched (the arch compressed from
    # both sides); release at the most upright moment above the threshold
    "carriage": _fam("cp", [
        {"carriage_pin": True, "pin_push": 0.1, "latched_law": "push", "release_rule": "lean_max",
         "release_after": 0.3, "release_lean_deg": lean,
         "_fields": {"latched_push": 0.1, "push_frequency": 3.0, "latch_delay": 1.2}} for lean in (-5.0, -15.0, 5.0)] + [
        {"carriage_pin": True, "pin_push": 0.1, "release_rule": "lean_max", "release_after": 0.3,
         "release_lean_deg": -10.0, "_fields": {"push_frequency": 3.0, "latch_delay": 1.2}}], base=BASE7),
    # fifth round: the carriage-pin strategy (rcp_00 lands a second time 0.45 s after the
    # first) followed over more flips: stop at the fourth landing
    "carriage2": _fam("cq", [
        {"carriage_pin": True, "pin_push": pp, "latched_law": "push", "release_rule": "lean_max",
         "release_after": 0.3, "release_lean_deg": -5.0,
         "_fields": {"latched_push": lp, "push_frequency": 3.0, "latch_delay": 1.2}}
        for pp, lp in ((0.1, 0.1), (0.05, 0.1), (0.1, 0.05))], base=BASE7, stop_landings=4),
    # sixth round: the continuous run of rcp_00 lands a second time, but the next latched
    # phase (both carriages 0.1 m towards each other again) folds the strip into a hairpin
    # (span 0.02 m) and the third landing fails to locate; "span" makes the carriages bring
    # the ends to a given span (0.107 m: rcp_00's) whatever the span at the landing
    "span": _fam("sp", [
        {"carriage_pin": True, "latched_law": "span", "latched_span": sp, "release_rule": "lean_max",
         "release_after": 0.3, "release_lean_deg": -5.0, "_fields": {"push_frequency": 3.0, "latch_delay": 1.2}}
        for sp in (0.107, 0.13, 0.16)], base=BASE7, stop_landings=4),
    # seventh round: how sensitive is rsp_02's gait? the span and the release threshold
    "span2": _fam("sq", [
        {"carriage_pin": True, "latched_law": "span", "latched_span": sp, "release_rule": "lean_max",
         "release_after": 0.3, "release_lean_deg": lean, "_fields": {"push_frequency": 3.0, "latch_delay": 1.2}}
        for sp, lean in ((0.15, -5.0), (0.17, -5.0), (0.18, -5.0), (0.16, -15.0))], base=BASE7, stop_landings=4),
}


def run_family(name: str, serial: bool, workers: int | None, only=None) -> list[dict]:
    import ancflex
    fam = FAMILIES[name]
    base = fam["base"]
    runs = fam["runs"] if only is None else [fam["runs"][i] for i in only]
    make_checkpoint(base)            # once, before the workers need it
    fields = [r.get("_fields", {}) for r in runs]
    runs = [{k: v for k, v in r.items() if k != "_fields"} for r in runs]
    names = [f"r{fam['prefix']}_{i:02d}" for i in range(len(runs))]
    df = ancflex.sweep.map_function(run_strategy, zip={"name": names, "strategy": runs, "fields": fields},
                                    fixed={"base": base, **fam.get("options", {})}, scheduler="serial" if serial else None,
                                    n_workers=workers, progress=False)
    out = []
    log = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    for _, row in df.iterrows():
        if row["status"] != "ok":
            rec = {"name": row["name"], "strategy": row["strategy"], "error": row["message"]}
        else:
            rec = json.loads(row["record"])
        key = rec["name"]
        while key in log:        # keep the old entries: a re-run gets a suffix
            key += "+"
        log[key] = rec
        out.append(rec)
        print(json.dumps({k: row[k] for k in ("name", "flips", "landings", "max_ahead_m", "min_height_ahead_m",
                                              "lock_lean_deg", "stop_reason", "wall_time") if k in row},
                         default=float))
    RESULTS.write_text(json.dumps(log, indent=1, default=float))
    return out


def check_restart() -> None:
    """A restarted run equals the continuous one (0.3 s after the first landing)."""
    from ancflex.reproduce.robot import FlippingRobot, simulate_robot
    from ancflex.reproduce.robot_seed import SeedStrategy
    saved = pickle.loads(make_checkpoint(BASE).read_bytes())
    st = SeedStrategy()        # brake while latched, release after latch_delay, lock there
    t1 = saved["t"] + 0.3
    cfg = FlippingRobot(**{**BASE, "t_end": t1, "seed_strategy": st})
    _, c1, _, _, s1, _ = simulate_robot(cfg, progress=False, energy_terms=False)
    setup = restore(saved)
    first = {}

    def stop(ctl, integ):
        if not first:
            first[0] = setup.reset()
        return False
    _, c2, _, _, s2, _ = simulate_robot(cfg, progress=False, energy_terms=False, t0=saved["t"],
                                        setup=setup, stop=stop)
    common = np.intersect1d(np.round(s1.t, 12), np.round(s2.t, 12))
    for tc in common[::max(1, len(common) // 12)].tolist() + [common[-1]]:
        i, j = np.argmin(np.abs(s1.t - tc)), np.argmin(np.abs(s2.t - tc))
        print(f"t = {tc:.4f} s: max |q| difference {np.max(np.abs(s1.q[i] - s2.q[j])):.2e} m, "
              f"|v| {np.max(np.abs(s1.v[i] - s2.v[j])):.2e} m/s")
    print("events continuous:", [(e["event"], round(e["t"], 6)) for e in c1.log])
    print("events restarted: ", [(e["event"], round(e["t"], 6)) for e in c2.log])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("family", help="a family of FAMILIES, 'list' or 'check-restart'")
    ap.add_argument("--serial", action="store_true", help="no Dask cluster")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--only", type=int, nargs="*", default=None, help="run indices of the family")
    a = ap.parse_args(argv)
    if a.family == "list":
        for k, f in FAMILIES.items():
            print(k, f["prefix"], len(f["runs"]), "runs")
        return
    if a.family == "check-restart":
        check_restart()
        return
    run_family(a.family, a.serial, a.workers, a.only)


if __name__ == "__main__":
    sys.exit(main())
