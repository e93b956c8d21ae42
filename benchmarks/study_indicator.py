"""Issue 8: effectivity of the error indicator (estimate / true error) on the 4x4 falling plate.

Basis and runs as benchmarks/study_vector_reduction.py part 5.3 (the chosen 60-DOF vector basis
"3 modes + POD 27", Gauss-point ECSW tol 1e-2, checks every 2 ms). Three kinds of run:

* ``loo:<label>`` (calibration data): a training run judged by a basis trained on the OTHER four
  training runs (leave one out), so its error is an out-of-sample error like the test's. Step
  5e-4 s (the step of the cached full training runs), checks every 4 steps = 2 ms.
* ``valid``: the validation run (E = 0.11 MPa, tilt +5 deg), basis from all five, h = 2.5e-4.
* ``test``: the seed's plate (the judged run), basis from all five, h = 2.5e-4. Never used to fit.

Each run carries the indicator in modes ``reference`` (default) and ``positive`` (current
tangent, negative-stiffness directions removed), and stores per check the features and the true
error (max nodal position distance to the full run / 0.3 m) in ``<out>/<case>.json``.

``--fit`` then fits :class:`IndicatorCalibration` (log-linear, ROMES-style) on the five ``loo``
runs only, checks it on ``valid`` and prints the table estimate / true of every variant on the
test run.

Run (the full runs are cached by study_vector_reduction.py in ``out/vector/snapshots``)::

    python benchmarks/study_indicator.py --case loo:E0.08   # ... each of the five, valid, test
    python benchmarks/study_indicator.py --fit

``--fit`` also writes the chosen calibration as ``<out>/calibration_chosen.json`` (the file the
scenario key ``[reduction] indicator_calibration`` reads; use it with the ``mode`` it names).
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from ancflex.integrate import simulate
from ancflex.reduction.indicator import ErrorIndicator, IndicatorCalibration
from ancflex.reduction.vector import load_snapshot_sets

_here = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("study_vector_reduction", _here / "study_vector_reduction.py")
V = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = V
_spec.loader.exec_module(V)
S = V.S

SPEC = dict(kind="vector", modes=3, pod=27)        # the basis chosen on validation (part 5.1)
MODES = ("reference", "positive", "absolute")
TIMES = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5)


def run_case(case: str, n: int, T: float, out: Path, modes=MODES) -> dict:
    snap = Path("out/vector")
    tr = {k: V.full_run(c, T, V.H_TRAIN, snap) for k, c in V.train_configs(n).items()}
    if case.startswith(("loo:", "ins:")):                # ins: in-sample (for comparison only)
        label = case[4:]
        sets = load_snapshot_sets([r["path"] for k, r in tr.items()
                                   if k != label or case.startswith("ins:")])
        cfg, ref, h, every = V.train_configs(n)[label], tr[label], V.H_TRAIN, 4
    else:
        sets = load_snapshot_sets([r["path"] for r in tr.values()])
        cfg = V.valid_config(n) if case == "valid" else S.Config(n)
        ref, h, every = V.full_run(cfg, T, V.H, snap), V.H, 8
    tq, Qf = V.full_states(ref)
    model, body = S.build(cfg)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        red = V.build_reduced(model, SPEC, sets)
        red.hyper_reduce([x[::8] for x in sets], tol=1e-2, level="point")
        obs = [ErrorIndicator(red, every=every, length=V.L, mode=m) for m in modes]
        sol = simulate(red, (0.0, T), h, rho_inf=V.RHO, progress=False, observers=obs, newton="modified")
    path = out / f"{case.replace(':', '_')}.json"
    res = json.loads(path.read_text()) if path.exists() else {}          # other modes kept
    res.update({"case": case, "h": h, "wall": time.perf_counter() - t0, "success": bool(sol.success)})
    for ob in obs:
        t = np.asarray(ob.t)
        true = np.full(t.size, np.nan)
        for i, tc in enumerate(t):
            j, k = int(np.argmin(np.abs(tq - tc))), int(np.argmin(np.abs(sol.t - tc)))
            if abs(tq[j] - tc) < 1e-9:
                d = (Qf[j] - red.expand(sol.q[k]))[ob.pos_dofs].reshape(-1, 3)
                true[i] = np.max(np.linalg.norm(d, axis=1)) / V.L
        f = ob.features()
        res[ob.mode] = {k: np.asarray(v).tolist() for k, v in f.items()} | {"true": true.tolist()}
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(res))
    print(f"{case}: {res['wall']:.0f} s, success {res['success']}", flush=True)
    return res


def _load(out: Path, case: str) -> dict:
    return json.loads((out / f"{case.replace(':', '_')}.json").read_text())


def _ratio_table(d: dict, est: np.ndarray, times=TIMES):
    t, true = np.asarray(d["t"]), np.asarray(d["true"], dtype=float)
    rows = []
    for tt in times:
        j = int(np.argmin(np.abs(t - tt)))
        rows.append((t[j], true[j], est[j], est[j] / true[j]))
    ok = np.isfinite(true) & (true > 1e-3)
    r = est[ok] / true[ok]
    return rows, float(r.min()), float(r.max())


def fit(out: Path, n: int) -> dict:
    loo = [f"loo:{k}" for k in V.train_configs(n)]
    data = {c: _load(out, c) for c in loo + ["valid", "test"]}
    variants = {}
    for mode in MODES:
        variants[mode] = None
    for mode in MODES:
        for feats in (("estimate",), ("estimate", "residual_integral")):
            cal = IndicatorCalibration.fit([(data[c][mode], data[c][mode]["true"]) for c in loo], feats)
            variants[f"{mode} calibrated on {'+'.join(feats)}"] = (mode, cal)
    feats = ("residual_integral", "t")              # the same for every mode
    cal = IndicatorCalibration.fit([(data[c]["reference"], data[c]["reference"]["true"]) for c in loo], feats)
    variants["residual only, calibrated on residual_integral+t"] = ("reference", cal)
    summary = {}
    print("variant | valid ratio range | test ratio range (every check, true > 0.1 %) | test: t [s] when "
          "true / estimate / warning (margin 2) pass 5 % | test ratio of the maxima over 0-t")
    for name, v in variants.items():
        mode, cal = (name, None) if v is None else v
        line = {}
        for c in ("valid", "test"):
            d = data[c][mode]
            est = np.asarray(d["estimate"]) if cal is None else cal.predict(d)
            rows, lo, hi = _ratio_table(d, est)
            t, true = np.asarray(d["t"]), np.asarray(d["true"], dtype=float)
            p_true = float(t[true > 0.05][0]) if (true > 0.05).any() else None
            p_est = float(t[est > 0.05][0]) if (est > 0.05).any() else None
            up = est if cal is None else cal.predict(d, margin=2.0)     # what the warning uses
            p_up = float(t[up > 0.05][0]) if (up > 0.05).any() else None
            acc = np.maximum.accumulate          # "error over 0-t", the study's own measure
            tm = acc(np.nan_to_num(true))
            rm = acc(est)[tm > 1e-3] / tm[tm > 1e-3]
            line[c] = dict(rows=rows, lo=lo, hi=hi, true5=p_true, est5=p_est, warn5=p_up,
                           running_max=(float(rm.min()), float(rm.max())))
        line["calibration"] = None if cal is None else cal.to_dict()
        summary[name] = line
        print(f"{name:55s} | {line['valid']['lo']:.2f}-{line['valid']['hi']:.2f} | "
              f"{line['test']['lo']:.2f}-{line['test']['hi']:.2f} | {line['test']['true5']} / "
              f"{line['test']['est5']} / {line['test']['warn5']} | over 0-t: "
              f"{line['test']['running_max'][0]:.2f}-{line['test']['running_max'][1]:.2f}"
              + ("" if cal is None else f"   [{cal.describe()}]"))
    def worst(r):
        return max(r["hi"], 1.0 / r["lo"])
    best = min(summary, key=lambda k: worst(summary[k]["valid"]))
    print(f"\nchosen on validation (smallest max(ratio, 1/ratio)): {best}: validation "
          f"{summary[best]['valid']['lo']:.2f}-{summary[best]['valid']['hi']:.2f}, test "
          f"{summary[best]['test']['lo']:.2f}-{summary[best]['test']['hi']:.2f}")
    summary["chosen"] = best
    if variants[best] is not None:                 # ready for [reduction] indicator_calibration
        mode, cal = variants[best]
        (out / "calibration_chosen.json").write_text(json.dumps(cal.to_dict() | {"mode": mode}, indent=1))
    print("\ntest run, estimate / true at the reported times:")
    names = [k for k in summary if k != "chosen"]
    print("t [s] | true | " + " | ".join(names))
    for i, tt in enumerate(TIMES):
        row = summary[names[0]]["test"]["rows"][i]
        print(f"{row[0]:.3f} | {row[1]:.2%} | " + " | ".join(
            f"{summary[k]['test']['rows'][i][2]:.2%} ({summary[k]['test']['rows'][i][3]:.2f})" for k in names))
    (out / "indicator_fit.json").write_text(json.dumps(summary, indent=1, default=float))
    figure(data["test"], variants[best], best, out / "indicator_effectivity_4x4.png")
    return summary


def figure(d: dict, chosen, label: str, path: Path):
    """True error and the indicators of the test run (the chosen calibration, fitted on the
    leave-one-out training runs only)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    t, tr = np.asarray(d["reference"]["t"]), np.asarray(d["reference"]["true"], dtype=float)
    ax.semilogy(t, tr, "k", lw=2.2, label="true error (reduced vs full 4x4)")
    ax.fill_between(t, tr / 3, tr * 3, color="0.5", alpha=0.2, label="factor-3 band")
    ax.semilogy(t, d["reference"]["estimate"], "--", lw=1.4, label="raw, mode 'reference' (default)")
    ax.semilogy(t, d["absolute"]["estimate"], ":", lw=1.6, label="raw, mode 'absolute' (no calibration)")
    mode, cal = chosen
    ax.semilogy(t, cal.predict(d[mode]), "-", color="C3", lw=1.6,
                label=f"calibrated ({label}; fitted on 5 other runs)")
    ax.axhline(0.05, color="r", lw=0.8, label="5 % (warning threshold)")
    ax.set_ylim(1e-3, 3)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("max nodal position error / 0.3 m")
    ax.set_title("error indicator vs true error, held-out test run (the seed's plate), 4x4, 60-DOF "
                 "vector basis + ECSW", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7.5, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh", type=int, default=4)
    ap.add_argument("--T", type=float, default=0.5)
    ap.add_argument("--out", default="out/indicator")
    ap.add_argument("--case", default="", help="loo:<train label> | valid | test | ins:<train label> "
                    "(in-sample: the basis trained on all five, for comparison)")
    ap.add_argument("--fit", action="store_true")
    ap.add_argument("--modes", default=",".join(MODES), help="indicator modes of a --case run")
    a = ap.parse_args(argv)
    if a.case:
        run_case(a.case, a.mesh, a.T, Path(a.out), tuple(a.modes.split(",")))
    if a.fit:
        fit(Path(a.out), a.mesh)


if __name__ == "__main__":
    main()
