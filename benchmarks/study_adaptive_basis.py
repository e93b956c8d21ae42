"""Issue 8, item 3: reduced bases ADAPTED DURING THE RUN from the full residual, falling plate.

Protocol of benchmarks/study_vector_reduction.py (docs/falling_plate_study.md part 5): training
runs E x0.8, x1.2, tilt +15 / -10 deg, spin 1 rad/s (full, h = 5e-4, cached in
``out/vector/snapshots``); validation run E = 0.11 MPa tilted 5 deg (chooses the parameters);
test run: the seed's plate (judged). Error = max over t of the four corners' distance to the
full run of the same mesh and step (h = 2.5e-4) / 0.3 m, over 0-0.25 and 0-0.5 s.

Every variant starts from a vector basis (corner_00 + corner_11 constraint modes, 3 Kronecker
modes, vector POD ``pod`` of the training runs) and adapts it with
:func:`ancflex.reduction.adaptive.simulate_adaptive` (``method``, ``every``, ``max_dof``). The
fixed 60-DOF basis (POD 27) is the reference. The force is the exact projection unless
``ecsw`` (Gauss-point ECSW trained for the starting basis, reused on every adapted basis).

Run::

    python benchmarks/study_adaptive_basis.py --mesh 4 [--T 0.5] [--cases valid,test]
        [--variants fixed60,res-s-40,...] [--out out/adaptive]

Prints one row per variant and case and writes ``<out>/adaptive_<mesh>.json``.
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
from ancflex.reduction.adaptive import AdaptiveBasis, simulate_adaptive, train_point_weights
from ancflex.reduction.vector import load_snapshot_sets

_here = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("study_vector_reduction", _here / "study_vector_reduction.py")
V = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = V
_spec.loader.exec_module(V)
S = V.S

#: name -> (pod vectors of the start basis, AdaptiveBasis options or None for fixed, ecsw tol)
VARIANTS = {
    "fixed60": (27, None, None),
    "fixed54": (21, None, None),
    "res-static-20": (21, dict(method="residual", every=20), None),
    "res-static-40": (21, dict(method="residual", every=40), None),
    "res-static-80": (21, dict(method="residual", every=80), None),
    "res-dyn-40": (21, dict(method="residual", every=40, time_scale=0.02), None),
    "res-static-40-swap": (27, dict(method="residual", every=40), None),
    "newton-40": (21, dict(method="newton", every=40), None),
    "newton-corr-40": (21, dict(method="newton", every=40, correct=True), None),
    "newton-corr-8": (21, dict(method="newton", every=8, correct=True), None),
    "newton-corr-2": (21, dict(method="newton", every=2, correct=True), None),
    "ind-40": (21, dict(method="indicator", every=40, indicator_every=8), None),
    "ind-corr-40": (21, dict(method="indicator", every=40, indicator_every=8, correct=True), None),
    "ind-corr-80": (21, dict(method="indicator", every=80, indicator_every=8, correct=True), None),
    "res-static-40-keep": (21, dict(method="residual", every=40, drop="adaptive"), None),
    "newton-corr-40-keep": (21, dict(method="newton", every=40, correct=True, drop="adaptive"), None),
    "ind-corr-40-keep": (21, dict(method="indicator", every=40, indicator_every=8, correct=True,
                                  drop="adaptive"), None),
    "newton-corr-8-keep": (21, dict(method="newton", every=8, correct=True, drop="adaptive"), None),
    "ind-corr-40-lin-keep": (21, dict(method="indicator", every=40, indicator_every=8, correct=True,
                                      indicator_mode="linear", drop="adaptive"), None),
    "ind-corr-40-ref-keep": (21, dict(method="indicator", every=40, indicator_every=8, correct=True,
                                      indicator_mode="reference", drop="adaptive"), None),
    "ind-corr-20-lin-keep": (21, dict(method="indicator", every=20, indicator_every=4, correct=True,
                                      indicator_mode="linear", drop="adaptive"), None),
    "ind-corr-40-lin": (21, dict(method="indicator", every=40, indicator_every=8, correct=True,
                                 indicator_mode="linear"), None),
    "ind-pos-40-abs-keep": (21, dict(method="indicator", every=40, indicator_every=8,
                                     correct="position", drop="adaptive"), None),
    "ind-pos-40-ref-keep": (21, dict(method="indicator", every=40, indicator_every=8,
                                     correct="position", indicator_mode="reference", drop="adaptive"), None),
    "ind-40-keep": (21, dict(method="indicator", every=40, indicator_every=8, drop="adaptive"), None),
    "newton-40-keep": (21, dict(method="newton", every=40, drop="adaptive"), None),
    "newton-pos-40-keep": (21, dict(method="newton", every=40, correct="position", drop="adaptive"), None),
    "ind-corr-40-eg": (21, dict(method="indicator", every=40, indicator_every=8, correct="state",
                                energy_tol=0.01), None),
    "ind-corr-40-eg-keep": (21, dict(method="indicator", every=40, indicator_every=8, correct="state",
                                     energy_tol=0.01, drop="adaptive"), None),
    "ind-corr-40-lin-eg": (21, dict(method="indicator", every=40, indicator_every=8, correct="state",
                                    indicator_mode="linear", energy_tol=0.01), None),
    "ind-corr-40-eg2": (21, dict(method="indicator", every=40, indicator_every=8, correct="state",
                                 energy_tol=0.002), None),
    "ind-corr-40-eg05": (21, dict(method="indicator", every=40, indicator_every=8, correct="state",
                                  energy_tol=0.0005), None),
    "ind-corr-40-eg05-keep": (21, dict(method="indicator", every=40, indicator_every=8,
                                       correct="state", energy_tol=0.0005, drop="adaptive"), None),
    "ind-corr-40-eg05-keep-p24": (24, dict(method="indicator", every=40, indicator_every=8,
                                           correct="state", energy_tol=0.0005, drop="adaptive"), None),
    "ind-corr-40-st": (21, dict(method="indicator", every=40, indicator_every=8, correct="state",
                                stable_only=True), None),
    "ind-corr-40-st-keep": (21, dict(method="indicator", every=40, indicator_every=8, correct="state",
                                     stable_only=True, drop="adaptive"), None),
    "ind-corr-20-eg": (21, dict(method="indicator", every=20, indicator_every=4, correct="state",
                                energy_tol=0.01), None),
    "res-static-40-keep-p24": (24, dict(method="residual", every=40, drop="adaptive"), None),
    "res-static-40-keep-p25": (25, dict(method="residual", every=40, drop="adaptive"), None),
    "res-static-20-keep": (21, dict(method="residual", every=20, drop="adaptive"), None),
    "res-static-80-keep": (21, dict(method="residual", every=80, drop="adaptive"), None),
    "res-dyn-40-keep": (21, dict(method="residual", every=40, time_scale=0.02, drop="adaptive"), None),
    # beyond the goal (more than 60 DOF): does the adaptive information help at all?
    "grow-res-static-40": (27, dict(method="residual", every=40, max_dof=200), None),
    "grow-ind-corr-40-eg": (27, dict(method="indicator", every=40, indicator_every=8,
                                     correct="state", energy_tol=0.01, max_dof=200), None),
    "fixed60-ecsw": (27, None, 1e-2),
    "res-static-40-ecsw": (21, dict(method="residual", every=40), 1e-2),
    "res-static-40-keep-ecsw": (21, dict(method="residual", every=40, drop="adaptive"), 1e-2),
    "ind-corr-40-eg-ecsw": (21, dict(method="indicator", every=40, indicator_every=8, correct="state",
                                     energy_tol=0.01), 1e-2),
}


def run_variant(name, cfg, sets, ref, T, h=V.H, max_dof=60):
    pod, opts, tol = VARIANTS[name]
    model, body = S.build(cfg)
    idx = S.corner_dofs(model, body)
    spec = dict(kind="vector", modes=3, pod=pod)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        red = V.build_reduced(model, spec, sets)
        w = None
        if tol is not None:
            w = train_point_weights(red, np.concatenate([red.project(x[::8]) for x in sets]), tol)
        setup = time.perf_counter() - t0
        if opts is None:
            if w is not None:
                from ancflex.reduction.adaptive import rebuild
                red = rebuild(red, red.T, red.labels, w)
            c0 = time.process_time()
            sol = simulate(red, (0.0, T), h, rho_inf=V.RHO, progress=False, throw=False,
                           compiled=False)          # the Python path, as the adaptive runs
            Q = red.expand(sol.q)
            res = dict(t=sol.t, P=Q[:, idx].reshape(-1, 4, 3), success=sol.success)
            info = dict(wall=sol.stats["wall_time"], cpu=time.process_time() - c0, adapt_wall=0.0,
                        n_adapt=0, added=0, removed=0, ndof=red.ndof, n_full_residuals=0)
        else:
            ad = AdaptiveBasis(**{"max_dof": max_dof, **opts})
            s = simulate_adaptive(red, (0.0, T), h, ad, rho_inf=V.RHO, point_weights=w)
            res = dict(t=s.t, P=s.q[:, idx].reshape(-1, 4, 3), success=s.success)
            info = dict(wall=s.wall, cpu=s.cpu, adapt_wall=s.adapt_wall, n_adapt=len(s.adaptations),
                        added=int(sum(a.n_added for a in s.adaptations)),
                        removed=int(sum(a.n_removed for a in s.adaptations)),
                        ndof=int(s.ndof.max()), n_full_residuals=s.stats["n_full_residuals"],
                        max_transfer_residual=max([a.position_residual for a in s.adaptations] + [0.0]),
                        n_corrected=int(sum(a.correction_scale > 0 for a in s.adaptations)),
                        max_correction=max([a.correction for a in s.adaptations] + [0.0]))
    err = V.errors(ref, res, Ts=(min(T, 0.25), T))
    tt, d = S.distance(ref, res)
    marks = np.arange(0.05, T + 1e-9, 0.05)
    hist = [[float(m), float(d[tt <= m + 1e-9].max(initial=0.0)),
             float(d[np.argmin(np.abs(tt - m))].max())] for m in marks if tt[-1] >= m - 1e-9]
    return dict(variant=name, err=err, setup=setup, success=bool(res["success"]), history=hist,
                **info)


def full_run_modified(cfg, T, h, out: Path, snap_dt=2e-3) -> dict:
    """As study_vector_reduction.full_run, with modified Newton (same solution to the Newton
    tolerance, much cheaper on 8x8); cached separately."""
    import h5py

    from ancflex.reduction.vector import save_snapshot_set
    p = out / "snapshots" / f"{cfg.label().replace(' ', '_')}_h{h:g}_T{T:g}_modified.h5"
    if not p.exists():
        model, body = S.build(cfg)
        idx = S.corner_dofs(model, body)
        sol = simulate(model, (0.0, T), h, rho_inf=V.RHO, progress=False, newton="modified")
        every = max(1, int(round(snap_dt / h)))
        save_snapshot_set(p, sol.q[::every], t=sol.t[::every],
                          attrs={"wall": sol.stats["wall_time"], "label": cfg.label(), "h": h})
        with h5py.File(p, "a") as f:
            f.create_dataset("t_all", data=sol.t)
            f.create_dataset("P", data=sol.q[:, idx].reshape(-1, 4, 3))
    with h5py.File(p, "r") as f:
        return dict(t=f["t_all"][()], P=f["P"][()], wall=float(f.attrs["wall"]), path=p,
                    ndof=int(f["q"].shape[1]), success=True)


def _fmt(x):
    return "-" if x is None else ("> 100 %" if x > 1 else f"{100 * x:.1f} %")


def table(path: Path):
    """Markdown: one row per variant, validation and test errors, adaptations, wall times."""
    rows = json.loads(path.read_text())
    by = {}
    for r in rows:
        by.setdefault(r["variant"], {})[r["case"]] = r
    print("| variant | start DOF -> max | validation 0-0.25 / 0-0.5 | test 0-0.25 / 0-0.5 | "
          "adaptations (test: +added / -removed) | test wall [s] (of which adapting) | test cpu [s] |")
    print("|---|---|---|---|---|---|---|")
    for name, d in by.items():
        if name == "full":
            continue
        v, t = d.get("valid"), d.get("test")
        pod = VARIANTS[name][0]
        ve = f"{_fmt(v['err'][0])} / {_fmt(v['err'][1])}" if v else "-"
        te = f"{_fmt(t['err'][0])} / {_fmt(t['err'][1])}" if t else "-"
        ad = f"{t['n_adapt']} (+{t['added']} / -{t['removed']})" if t else (
            f"{v['n_adapt']} (+{v['added']} / -{v['removed']})" if v else "-")
        w = f"{t['wall']:.1f} ({t['adapt_wall']:.1f})" if t else "-"
        c = f"{t['cpu']:.1f}" if t else "-"
        mx = (VARIANTS[name][1] or {}).get("max_dof", d[next(iter(d))]["max_dof"])
        print(f"| {name} | {33 + pod} -> {mx if VARIANTS[name][1] else 33 + pod} | {ve} | {te} | {ad} | {w} | {c} |")
    for name, d in by.items():
        if name == "full":
            for c, r in d.items():
                print(f"full model ({c}): {r['ndof']} DOF, wall {r['wall']:.1f} s, cpu {r['cpu']:.1f} s")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh", type=int, default=4)
    ap.add_argument("--T", type=float, default=0.5)
    ap.add_argument("--cases", default="valid,test")
    ap.add_argument("--variants", default="fixed60,res-static-40,newton-corr-40,ind-corr-40")
    ap.add_argument("--max-dof", type=int, default=60)
    ap.add_argument("--train", default="", help="comma list of training labels (default all five)")
    ap.add_argument("--out", default="out/adaptive")
    ap.add_argument("--time-full", action="store_true", help="also time the full run of each case")
    ap.add_argument("--full-newton", default="full", choices=("full", "modified"),
                    help="Newton of the full (reference and training) runs; 'modified' for 8x8")
    ap.add_argument("--table", action="store_true", help="print the markdown table of the stored rows")
    a = ap.parse_args(argv)
    if a.table:
        return table(Path(a.out) / f"adaptive_{a.mesh}x{a.mesh}_T{a.T:g}.json")
    n, T = a.mesh, a.T
    snap = Path("out/vector")
    cfgs = V.train_configs(n)
    labels = a.train.split(",") if a.train else list(cfgs)
    fr = V.full_run if a.full_newton == "full" else full_run_modified
    if a.full_newton != "full":
        snap = Path(a.out)
    tr = {k: fr(cfgs[k], 0.5, V.H_TRAIN, snap) for k in labels}
    sets = load_snapshot_sets([r["path"] for r in tr.values()])
    cases = {"valid": V.valid_config(n), "test": S.Config(n)}
    refs = {c: fr(cases[c], 0.5, V.H, snap) for c in a.cases.split(",")}
    walls = ", ".join(f"{k} {r['wall']:.0f} s" for k, r in tr.items())
    print(f"full runs ready ({walls})", flush=True)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"adaptive_{n}x{n}_T{T:g}.json"
    rows = json.loads(path.read_text()) if path.exists() else []
    for c, ref in refs.items():
        if a.time_full:
            model, _ = S.build(cases[c])
            c0 = time.process_time()
            sol = simulate(model, (0.0, T), V.H, rho_inf=V.RHO, progress=False)
            rows.append(dict(variant="full", case=c, wall=sol.stats["wall_time"],
                             cpu=time.process_time() - c0, ndof=model.ndof, T=T))
            print(f"{c:5s} full model {model.ndof} DOF: wall {rows[-1]['wall']:.1f} s cpu "
                  f"{rows[-1]['cpu']:.1f} s", flush=True)
        for name in a.variants.split(","):
            r = run_variant(name, cases[c], sets, ref, T, max_dof=a.max_dof)
            r.update(case=c, T=T, train=labels, max_dof=a.max_dof)
            rows = [x for x in rows if not (x["variant"] == name and x["case"] == c
                                            and x.get("max_dof") == a.max_dof)] + [r]
            e = r["err"]
            print(f"{c:5s} {name:22s} DOF<={r['ndof']:3d} err {e[0] if e[0] is not None else float('nan'):.4f} / "
                  f"{e[1] if e[1] is not None else float('nan'):.4f}  adapt {r['n_adapt']:3d} (+{r['added']} "
                  f"-{r['removed']})  wall {r['wall']:.1f} s (adapt {r['adapt_wall']:.1f}) cpu {r['cpu']:.1f} "
                  f"full residuals {r['n_full_residuals']}  ok {r['success']}", flush=True)
            path.write_text(json.dumps(rows, indent=1, default=float))


if __name__ == "__main__":
    main()
