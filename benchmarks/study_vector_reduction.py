"""Issue 8: vector bases + ECSW on the falling plate, trained on OTHER runs, judged honestly.

Setup as benchmarks/study_falling_plate.py (0.3 m plate, E = 0.1 MPa, pinned corner, 7x7
Gauss, generalized-alpha rho_inf = 0.9). Error = max over t <= T of the distance of the four
corners, reduced vs the full model of the same mesh and step (h = 2.5e-4 s), / 0.3 m.

Training runs (full, h = 5e-4 s, 0-0.5 s, states every 2 ms, each written as an HDF5 snapshot
set ``out/snapshots/<label>.h5``): E = 0.08 MPa, E = 0.12 MPa, tilted +15 deg, tilted -10 deg,
a rigid spin of 1 rad/s about the Y axis through the pin. Validation run (held out, used only
to choose the basis): E = 0.11 MPa tilted +5 deg. Test run: the seed's plate. ECSW is trained
on the training snapshots only.

Run: ``python benchmarks/study_vector_reduction.py --mesh 4 [--out out/vector] [--T 0.5]``.
Prints the tables and writes ``out/vector/vector_study.json``.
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
from ancflex.reduction import POD, reduce
from ancflex.reduction.vector import (
    NonlinearRitz,
    VectorPOD,
    VectorTangentModes,
    load_snapshot_sets,
    reduce_vector,
    save_snapshot_set,
)

_here = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("study_falling_plate", _here / "study_falling_plate.py")
S = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = S
_spec.loader.exec_module(S)

L, H, H_TRAIN, RHO = S.L, S.H, 5e-4, S.RHO_INF
SEED = list(S.SEED_BOUNDARY)


def train_configs(n):
    C = S.Config
    return {"E0.08": C(n, E=0.8e5), "E0.12": C(n, E=1.2e5), "tilt+15": C(n, tilt_deg=15.0),
            "tilt-10": C(n, tilt_deg=-10.0), "spin1": C(n, spin=1.0)}


def valid_config(n):
    return S.Config(n, E=1.1e5, tilt_deg=5.0)


def full_run(cfg, T, h, out: Path, snap_dt=2e-3) -> dict:
    """Full run (cached as an HDF5 snapshot set with corner trajectories)."""
    import h5py
    p = out / "snapshots" / f"{cfg.label().replace(' ', '_')}_h{h:g}_T{T:g}.h5"
    if p.exists():
        with h5py.File(p, "r") as f:
            return dict(t=f["t_all"][()], P=f["P"][()], wall=float(f.attrs["wall"]), path=p,
                        ndof=int(f["q"].shape[1]), success=True)
    model, body = S.build(cfg)
    idx = S.corner_dofs(model, body)
    sol = simulate(model, (0.0, T), h, rho_inf=RHO, progress=False)
    every = max(1, int(round(snap_dt / h)))
    save_snapshot_set(p, sol.q[::every], t=sol.t[::every],
                      attrs={"wall": sol.stats["wall_time"], "label": cfg.label(), "h": h})
    with h5py.File(p, "a") as f:
        f.create_dataset("t_all", data=sol.t)
        f.create_dataset("P", data=sol.q[:, idx].reshape(-1, 4, 3))
    return dict(t=sol.t, P=sol.q[:, idx].reshape(-1, 4, 3), wall=sol.stats["wall_time"], path=p,
                ndof=model.ndof, success=True)


def build_reduced(model, spec: dict, sets: list):
    """A reduced model from a spec: kind 'kron' (scalar POD) or 'vector'."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if spec["kind"] == "kron":
            en = [POD(np.concatenate(sets), n_vectors=spec["pod"])] if spec.get("pod") else []
            return reduce(model, boundary=SEED, modes=spec["modes"], enrich=en)
        vec = []
        if spec.get("nlritz"):
            vec.append(NonlinearRitz(scales=(0.5, 1.0, 2.0), max_vectors=spec["nlritz"]))
        if spec.get("tangent"):
            vec.append(VectorTangentModes(spec["tangent"]))
        if spec.get("pod"):
            vec.append(VectorPOD(sets, n_vectors=spec["pod"]))
        return reduce_vector(model, boundary=spec.get("boundary", SEED), modes=spec["modes"],
                             vector=vec)


def reduced_run(cfg, spec, sets, T, h=H, force="ecsw", tol=1e-3, indicator=None) -> dict:
    model, body = S.build(cfg)
    idx = S.corner_dofs(model, body)
    t0 = time.perf_counter()
    red = build_reduced(model, spec, sets)
    info = ""
    if spec["kind"] == "kron":
        red.precompute_tensors()
        info = "tensors"
    elif force == "ecsw":
        ec = red.hyper_reduce(sets, tol=tol)
        info = f"ECSW {ec.n_sampled}/{ec.n_elements} elements"
    elif force == "point":
        ec = red.hyper_reduce([x[::8] for x in sets], tol=tol, level="point")
        info = f"ECSW {ec.n_sampled}/{ec.n_points} points"
    setup = time.perf_counter() - t0
    obs = [indicator(red)] if indicator is not None else ()
    sol = simulate(red, (0.0, T), h, rho_inf=RHO, progress=False, throw=False, observers=obs)
    Tr = red.T[idx]
    Tr = Tr.toarray() if hasattr(Tr, "toarray") else Tr
    P = (sol.q @ Tr.T).reshape(-1, 4, 3)
    return dict(t=sol.t, P=P, e=sol.q, wall=sol.stats["wall_time"], setup=setup, ndof=red.ndof,
                success=sol.success, info=info, observer=obs[0] if obs else None, red=red)


def full_states(r):
    """``(t, Q)`` of a cached full run: the snapshot set (every 2 ms)."""
    import h5py
    with h5py.File(r["path"], "r") as f:
        return f["t"][()], f["q"][()]


def indicator_part(n, T, sets, test, spec, tol, every=8, modes=("reference", "linear")) -> dict:
    """The indicator (both stiffness modes, one run) beside the true error (max nodal position
    error / L) at the stored times of the full test run (every 2 ms = 8 steps)."""
    from ancflex.reduction.indicator import ErrorIndicator
    tq, Qf = full_states(test)
    model, body = S.build(S.Config(n))
    idx = S.corner_dofs(model, body)
    red = build_reduced(model, spec, sets)
    ec = red.hyper_reduce([x[::8] for x in sets], tol=tol, level="point")
    obs = [ErrorIndicator(red, every=every, length=L, mode=m) for m in modes]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sol = simulate(red, (0.0, T), H, rho_inf=RHO, progress=False, observers=obs, newton="modified")
    P = (sol.q @ red.T[idx].T).reshape(-1, 4, 3)
    out = dict(info=ec.summary(), corners=errors(test, dict(t=sol.t, P=P, success=sol.success)))
    for ob in obs:
        t = np.asarray(ob.t)
        true = np.full(t.size, np.nan)
        for i, tc in enumerate(t):
            j, k = int(np.argmin(np.abs(tq - tc))), int(np.argmin(np.abs(sol.t - tc)))
            if abs(tq[j] - tc) < 1e-9:
                d = (Qf[j] - red.expand(sol.q[k]))[ob.pos_dofs].reshape(-1, 3)
                true[i] = np.max(np.linalg.norm(d, axis=1)) / L
        est = np.asarray(ob.estimate) / L
        ok = np.isfinite(true) & (true > 1e-3)
        ratio = est[ok] / true[ok]
        out[ob.mode] = dict(t=t.tolist(), estimate=est.tolist(), true=true.tolist(),
                            ratio_min=float(ratio.min()), ratio_max=float(ratio.max()),
                            true_passes_5pct=float(t[true > 0.05][0]) if (true > 0.05).any() else None,
                            estimate_passes_5pct=float(t[est > 0.05][0]) if (est > 0.05).any() else None)
    return out


def indicator_figure(ind: dict, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.2))
    first = True
    for mode, ls in (("reference", "--"), ("linear", ":")):
        if mode not in ind:
            continue
        d = ind[mode]
        t, tr = np.asarray(d["t"]), np.asarray(d["true"], dtype=float)
        if first:
            ax.semilogy(t, tr, "k", lw=2, label="true error (reduced vs full 4x4)")
            ax.fill_between(t, tr / 3, tr * 3, color="0.5", alpha=0.2, label="factor-3 band")
            first = False
        ax.semilogy(t, d["estimate"], ls, lw=1.8, label=f"indicator, mode '{mode}'")
    ax.axhline(0.05, color="r", lw=0.8, label="5 % (warning threshold)")
    ax.set_ylim(1e-3, 10)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("max nodal position error / 0.3 m")
    ax.set_title("error indicator vs true error: 4x4 plate, 60-DOF vector basis + ECSW", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def local_part(n, T, sets, val, test, K, n_vectors=27, modes=3, tol=None) -> dict:
    """Local bases switched by state: validation and test errors, switches."""
    from ancflex.reduction.local import LocalBases, simulate_local
    out = {}
    for name, cfg, ref in (("valid", valid_config(n), val), ("test", S.Config(n), test)):
        model, body = S.build(cfg)
        idx = S.corner_dofs(model, body)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            lb = LocalBases(model, [s[::2] for s in sets], K, boundary=SEED, modes=modes,
                            n_vectors=n_vectors, ecsw_tol=tol, ecsw_level="point")
        ls = simulate_local(lb, (0.0, T), H, rho_inf=RHO, check_every=8)
        r = dict(t=ls.t, P=ls.q[:, idx].reshape(-1, 4, 3), success=ls.success)
        out[name] = errors(ref, r)
        out[name + "_switches"] = [(round(w.t, 4), w.from_basis, w.to_basis, round(w.position_residual, 4),
                                    round(w.kinetic_energy_lost, 6)) for w in ls.switches]
        out["ndof"] = max(b.ndof for b in lb.bases)
        out[name + "_wall"] = ls.wall
    return out


def regime_part(n=2, T=0.5, h=5e-4, Es=(1e8, 1e7, 1e6, 1e5)) -> list:
    """Strain regime map: full vs seed 33 DOF vs a 60-DOF vector basis (trained on E x 0.8 and
    tilted 15 deg at the same E), max diagonal stretch of the full run, 2x2 mesh."""
    out = []
    for E in Es:
        cfg = S.Config(n, E=E)
        model, body = S.build(cfg)
        idx = S.corner_dofs(model, body)
        sol = simulate(model, (0.0, T), h, rho_inf=RHO, progress=False)
        ref = dict(t=sol.t, P=sol.q[:, idx].reshape(-1, 4, 3), success=True)
        diag = np.linalg.norm(ref["P"][:, 2] - ref["P"][:, 0], axis=1) / (np.sqrt(2) * L) - 1.0
        sets = []
        for c in (S.Config(n, E=0.8 * E), S.Config(n, E=E, tilt_deg=15.0)):
            mt, _ = S.build(c)
            sets.append(simulate(mt, (0.0, T), h, rho_inf=RHO, progress=False).q[::4])
        row = dict(E=E, stretch=float(np.max(np.abs(diag))))
        for label, spec, force in (("seed 33", dict(kind="kron", modes=3), None),
                                   ("vector 60", dict(kind="vector", modes=3, pod=27), "point")):
            r = reduced_run(cfg, spec, sets, T, h=h, force=force or "none", tol=1e-3)
            row[label] = errors(ref, r)
        out.append(row)
        print(f"E = {E:8.0e}: max diagonal stretch {row['stretch']:.2%}; seed 33 DOF "
              f"{row['seed 33'][0]:.3f} / {row['seed 33'][1]:.3f}; vector 60 DOF + ECSW "
              f"{row['vector 60'][0]:.3f} / {row['vector 60'][1]:.3f}", flush=True)
    return out


def errors(ref, r, Ts=(0.25, 0.5)):
    e = S.corner_errors(ref, r, Ts)["corners"]
    return [e[str(T)] for T in Ts]


CANDIDATES = [
    ("vector: POD 36", dict(kind="vector", modes=0, pod=36)),
    ("vector: 3 modes + POD 27", dict(kind="vector", modes=3, pod=27)),
    ("vector: NL Ritz 6 + POD 30", dict(kind="vector", modes=0, nlritz=6, pod=30)),
    ("vector: tangent 6 + POD 30", dict(kind="vector", modes=0, tangent=6, pod=30)),
    ("vector: 4 corners + POD 12", dict(kind="vector", modes=0, pod=12,
                                         boundary=["corner_00", "corner_10", "corner_11", "corner_01"])),
]
BASELINES = [
    ("Kronecker: seed 3 modes", dict(kind="kron", modes=3)),
    ("Kronecker: 3 modes + scalar POD 9", dict(kind="kron", modes=3, pod=9)),
]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh", type=int, default=4)
    ap.add_argument("--out", default="out/vector")
    ap.add_argument("--T", type=float, default=0.5)
    ap.add_argument("--dofs", default="", help="comma list: error vs DOF sweep of vector POD")
    ap.add_argument("--parts", default="candidates,indicator,local")
    a = ap.parse_args(argv)
    out = Path(a.out)
    n, T = a.mesh, a.T
    res: dict = {"mesh": n, "T": T}
    t0 = time.perf_counter()
    parts = a.parts.split(",")
    if parts == ["regime"]:
        res["regime"] = regime_part()
        out.mkdir(parents=True, exist_ok=True)
        (out / "regime.json").write_text(json.dumps(res, indent=1, default=str))
        return
    tr = {k: full_run(c, T, H_TRAIN, out) for k, c in train_configs(n).items()}
    sets = load_snapshot_sets([r["path"] for r in tr.values()])
    val = full_run(valid_config(n), T, H, out)
    test = full_run(S.Config(n), T, H, out)
    print(f"[{time.perf_counter() - t0:.0f} s] training {len(tr)} runs, validation, test: full "
          f"{test['ndof']} DOF, test wall {test['wall']:.1f} s", flush=True)
    rows = []
    for label, spec in (BASELINES + CANDIDATES) if "candidates" in parts else ():
        rv = reduced_run(valid_config(n), spec, sets, T)
        rt = reduced_run(S.Config(n), spec, sets, T)
        row = dict(label=label, ndof=rt["ndof"], valid=errors(val, rv), test=errors(test, rt),
                   wall=rt["wall"], setup=rt["setup"], info=rt["info"])
        rows.append(row)
        print(f"{label:40s} {row['ndof']:4d}  val {row['valid'][1]:.4f}  test {row['test'][0]:.4f} / "
              f"{row['test'][1]:.4f}  wall {row['wall']:.2f} s  {row['info']}", flush=True)
    res["rows"] = rows
    cands = [r for r in rows if r["label"].startswith("vector") and r["ndof"] <= 60]
    if cands:
        best = min(cands, key=lambda r: r["valid"][1])
        res["chosen"] = best["label"]
        print(f"chosen on validation: {best['label']}: test error {best['test'][0]:.4f} / "
              f"{best['test'][1]:.4f} (0-0.25 / 0-0.5 s); goal 0.02 over 0-0.5 s: "
              f"{'MET' if best['test'][1] <= 0.02 else 'MISSED'}")
    chosen = dict(CANDIDATES)[res.get("chosen", "vector: 3 modes + POD 27")]
    if "indicator" in parts:
        ind = indicator_part(n, T, sets, test, chosen, 1e-2)
        res["indicator"] = ind
        out.mkdir(parents=True, exist_ok=True)
        indicator_figure(ind, out / f"indicator_{n}x{n}.png")
        print(f"indicator ({ind['info']}; corners {ind['corners'][0]:.4f} / {ind['corners'][1]:.4f}):")
        for mode in ("reference", "linear"):
            d = ind[mode]
            print(f"  {mode}: estimate / true in [{d['ratio_min']:.2f}, {d['ratio_max']:.2f}] where "
                  f"true > 0.1 %; true passes 5 % at t = {d['true_passes_5pct']}, estimate at "
                  f"{d['estimate_passes_5pct']}")
        for tt in (0.05, 0.1, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5):
            j = int(np.argmin(np.abs(np.asarray(ind["reference"]["t"]) - tt)))
            print(f"   t = {ind['reference']['t'][j]:.3f}: true {ind['reference']['true'][j]:.4f}  "
                  f"reference {ind['reference']['estimate'][j]:.4f}  linear {ind['linear']['estimate'][j]:.4f}")
    if "regime" in parts:
        res["regime"] = regime_part()
    if "local" in parts:
        for K in (2, 3):
            lo = local_part(n, T, sets, val, test, K, tol=1e-2)
            res[f"local_K{K}"] = lo
            print(f"local bases K = {K} ({lo['ndof']} DOF each): valid {lo['valid'][1]:.4f}, test "
                  f"{lo['test'][0]:.4f} / {lo['test'][1]:.4f}, {len(lo['test_switches'])} switches "
                  f"{lo['test_switches'][:6]}", flush=True)
    if a.dofs:
        sweep = []
        for k in [int(x) for x in a.dofs.split(",")]:
            spec = dict(kind="vector", modes=0, pod=k)
            rt = reduced_run(S.Config(n), spec, sets, T)
            sweep.append(dict(ndof=rt["ndof"], test=errors(test, rt), wall=rt["wall"], info=rt["info"]))
            print(f"  vector POD {k}: {rt['ndof']} DOF test {sweep[-1]['test']} wall {rt['wall']:.2f}", flush=True)
        res["dof_sweep"] = sweep
    out.mkdir(parents=True, exist_ok=True)
    (out / f"vector_study_{n}x{n}.json").write_text(json.dumps(res, indent=1, default=str))
    print(f"total {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
