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
        info = f"ECSW {ec.n_sampled}/{ec.n_elements}"
    setup = time.perf_counter() - t0
    obs = [indicator(red)] if indicator is not None else ()
    sol = simulate(red, (0.0, T), h, rho_inf=RHO, progress=False, throw=False, observers=obs)
    Tr = red.T[idx]
    Tr = Tr.toarray() if hasattr(Tr, "toarray") else Tr
    P = (sol.q @ Tr.T).reshape(-1, 4, 3)
    return dict(t=sol.t, P=P, wall=sol.stats["wall_time"], setup=setup, ndof=red.ndof,
                success=sol.success, info=info, observer=obs[0] if obs else None, red=red)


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
    a = ap.parse_args(argv)
    out = Path(a.out)
    n, T = a.mesh, a.T
    res: dict = {"mesh": n, "T": T}
    t0 = time.perf_counter()
    tr = {k: full_run(c, T, H_TRAIN, out) for k, c in train_configs(n).items()}
    sets = load_snapshot_sets([r["path"] for r in tr.values()])
    val = full_run(valid_config(n), T, H, out)
    test = full_run(S.Config(n), T, H, out)
    print(f"[{time.perf_counter() - t0:.0f} s] training {len(tr)} runs, validation, test: full "
          f"{test['ndof']} DOF, test wall {test['wall']:.1f} s", flush=True)
    rows = []
    for label, spec in BASELINES + CANDIDATES:
        rv = reduced_run(valid_config(n), spec, sets, T)
        rt = reduced_run(S.Config(n), spec, sets, T)
        row = dict(label=label, ndof=rt["ndof"], valid=errors(val, rv), test=errors(test, rt),
                   wall=rt["wall"], setup=rt["setup"], info=rt["info"])
        rows.append(row)
        print(f"{label:40s} {row['ndof']:4d}  val {row['valid'][1]:.4f}  test {row['test'][0]:.4f} / "
              f"{row['test'][1]:.4f}  wall {row['wall']:.2f} s  {row['info']}", flush=True)
    res["rows"] = rows
    cands = [r for r in rows if r["label"].startswith("vector") and r["ndof"] <= 60]
    best = min(cands, key=lambda r: r["valid"][1])
    res["chosen"] = best["label"]
    print(f"chosen on validation: {best['label']}: test error {best['test'][0]:.4f} / "
          f"{best['test'][1]:.4f} (0-0.25 / 0-0.5 s); goal 0.02 over 0-0.5 s: "
          f"{'MET' if best['test'][1] <= 0.02 else 'MISSED'}")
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
