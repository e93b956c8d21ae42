"""Issue 8, item 3: a quadratic manifold over the 60-DOF vector basis of the falling plate.

Stage 1 (offline, decisive): the BEST APPROXIMATION of the held-out judged full trajectory
(the seed's plate, 4x4 mesh, h = 2.5e-4 s, a state every 2 ms) on

* the linear span of the vector basis (boundary constraint modes + elastic columns), and
* the quadratic manifold ``q = T e + W k(xi)`` over the same basis (same number of reduced
  coordinates; ``src/ancflex/reduction/manifold.py``),

both with the boundary coordinates exact and ``xi`` minimising ``||q - q(e)||_M``. ``W`` is
fitted on the TRAINING snapshots only (five other runs, as in part 5 of the study: E x 0.8,
E x 1.2, tilt +15 deg, tilt -10 deg, spin 1 rad/s; h = 5e-4, a state every 2 ms); its
regularisation is chosen on the validation run (E = 0.11 MPa tilted +5 deg). The modal
derivative manifold (no data) of the same basis is measured beside it.

Error = max over t <= T of the four corners' distance (approximation vs full) / 0.3 m, over
0-0.25 and 0-0.5 s, the metric of the study (the corners on the boundary are exact here).

Run (the full runs are those of ``study_vector_reduction.py``, cached in
``out/vector/snapshots``; generated here if missing, about 80 s):

    python benchmarks/study_quadratic_manifold.py [--out out/vector] [--json out/qman/stage1.json]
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

from ancflex.reduction.manifold import QuadraticFit, QuadraticManifold, modal_derivative_manifold
from ancflex.reduction.vector import VectorPOD, load_snapshot_sets, reduce_vector

_here = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("study_vector_reduction", _here / "study_vector_reduction.py")
V = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = V
_spec.loader.exec_module(V)
S = V.S
L = S.L
TS = (0.25, 0.5)
REGS = (1e-12, 1e-10, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2)


def stored(run: dict):
    """``(t, Q)``: the stored full states (every 2 ms) of a cached full run."""
    return V.full_states(run)


def corner_error(model, body, t, Q_ref, Q_apx, Ts=TS) -> list[float]:
    idx = S.corner_dofs(model, body)
    ref = dict(t=t, P=Q_ref[:, idx].reshape(-1, 4, 3), success=True)
    oth = dict(t=t, P=Q_apx[:, idx].reshape(-1, 4, 3), success=True)
    e = S.corner_errors(ref, oth, Ts)["corners"]
    return [e[str(T)] for T in Ts]


def corner_series(model, body, t, Q_ref, Q_apx) -> list[float]:
    """Max over the four corners of the distance / L at every stored time."""
    idx = S.corner_dofs(model, body)
    d = (Q_apx[:, idx] - Q_ref[:, idx]).reshape(-1, 4, 3)
    return (np.linalg.norm(d, axis=2).max(axis=1) / L).tolist()


def nodal_error(model, t, Q_ref, Q_apx, T=0.5) -> float:
    """Max over t <= T and all nodes of the position distance / L."""
    pos = np.flatnonzero(np.array([k == "r" for ks in model.node_kinds for k in ks]))
    pd = np.concatenate([np.arange(3 * p, 3 * p + 3) for p in pos])
    ok = t <= T + 1e-9
    d = (Q_apx[ok][:, pd] - Q_ref[ok][:, pd]).reshape(ok.sum(), -1, 3)
    return float(np.linalg.norm(d, axis=2).max() / L)


def linear_basis(model, sets, modes, pod):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return reduce_vector(model, boundary=list(S.SEED_BOUNDARY), modes=modes,
                             vector=[VectorPOD(sets, n_vectors=pod)] if pod else [])


def approximations(man: QuadraticManifold, Q: np.ndarray) -> dict:
    """Full-state approximations of the rows of ``Q``: linear projection, quadratic with the
    linear encoder, quadratic best approximation."""
    lin = man.linear
    El = lin.project(Q)
    Eo = man.project(Q, method="optimal")
    return dict(linear=lin.expand(El), quad_encoder=man.expand(El), quad_optimal=man.expand(Eo))


def stage1(out: Path, bases, regs=REGS, md=True) -> dict:
    n, T = 4, 0.5
    t0 = time.perf_counter()
    tr = {k: V.full_run(c, T, V.H_TRAIN, out) for k, c in V.train_configs(n).items()}
    paths = [r["path"] for r in tr.values()]
    sets = load_snapshot_sets(paths)
    val = V.full_run(V.valid_config(n), T, V.H, out)
    test = V.full_run(S.Config(n), T, V.H, out)
    tv, Qv = stored(val)
    tt, Qt = stored(test)
    mv, bv = S.build(V.valid_config(n))
    mt, bt = S.build(S.Config(n))
    print(f"[{time.perf_counter() - t0:.0f} s] full runs ready: {len(sets)} training sets "
          f"({sum(s.shape[0] for s in sets)} states), validation {Qv.shape[0]}, test {Qt.shape[0]} "
          f"states of {Qt.shape[1]} DOF", flush=True)
    rows = []
    for label, modes, pod in bases:
        lv, lt = linear_basis(mv, sets, modes, pod), linear_basis(mt, sets, modes, pod)
        fv, ft = QuadraticFit(lv, sets), QuadraticFit(lt, sets)
        # regularisation chosen on the validation run (best approximation, all corners, 0-0.5 s)
        sweep = []
        for reg in regs:
            ap = approximations(fv.manifold(reg), Qv)
            sweep.append(dict(reg=reg, valid=corner_error(mv, bv, tv, Qv, ap["quad_optimal"]),
                              valid_encoder=corner_error(mv, bv, tv, Qv, ap["quad_encoder"])))
            print(f"  {label}: reg {reg:8.0e}  validation best approx {sweep[-1]['valid'][1]:.4f} "
                  f"(linear encoder {sweep[-1]['valid_encoder'][1]:.4f})", flush=True)
        best = min(sweep, key=lambda r: r["valid"][1])
        lin_v = corner_error(mv, bv, tv, Qv, lv.expand(lv.project(Qv)))
        man = ft.manifold(best["reg"])
        ap = approximations(man, Qt)
        row = dict(label=label, ndof=lt.ndof, n_elastic=int(lt.interior_columns.size),
                   reg=best["reg"], valid_linear=lin_v, valid_quad=best["valid"],
                   test_linear=corner_error(mt, bt, tt, Qt, ap["linear"]),
                   test_quad_encoder=corner_error(mt, bt, tt, Qt, ap["quad_encoder"]),
                   test_quad=corner_error(mt, bt, tt, Qt, ap["quad_optimal"]),
                   test_nodes_linear=nodal_error(mt, tt, Qt, ap["linear"]),
                   test_nodes_quad=nodal_error(mt, tt, Qt, ap["quad_optimal"]), sweep=sweep)
        # in-sample check: how much of the TRAINING remainder the quadratic term explains
        Qtr = np.concatenate(sets)
        Rl = Qtr - lt.expand(lt.project(Qtr))
        Rq = Qtr - man.expand(man.project(Qtr, method="linear"))
        row["train_remainder_explained"] = float(1 - np.linalg.norm(Rq) ** 2 / np.linalg.norm(Rl) ** 2)
        row["series"] = dict(t=tt.tolist(), linear=corner_series(mt, bt, tt, Qt, ap["linear"]),
                             quad_optimal=corner_series(mt, bt, tt, Qt, ap["quad_optimal"]),
                             quad_encoder=corner_series(mt, bt, tt, Qt, ap["quad_encoder"]))
        if md:
            mdm = modal_derivative_manifold(lt)
            Qmd = mdm.expand(mdm.project(Qt))
            row["test_md"] = corner_error(mt, bt, tt, Qt, Qmd)
            row["series"]["modal_derivatives"] = corner_series(mt, bt, tt, Qt, Qmd)
        rows.append(row)
        print(f"{label:32s} {row['ndof']:4d} DOF: test linear {row['test_linear'][0]:.4f} / "
              f"{row['test_linear'][1]:.4f}; quadratic (reg {row['reg']:g}) {row['test_quad'][0]:.4f} / "
              f"{row['test_quad'][1]:.4f} (encoder {row['test_quad_encoder'][1]:.4f}); "
              + (f"modal derivatives {row['test_md'][0]:.4f} / {row['test_md'][1]:.4f}; " if md else "")
              + f"training remainder explained {row['train_remainder_explained']:.3f}", flush=True)
    return dict(rows=rows, wall=time.perf_counter() - t0)


def figure(row: dict, path: Path) -> Path:
    """Corner error of the best approximations vs time (one basis)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    se = row["series"]
    t = np.asarray(se["t"])
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for key, style, lab in (("linear", "k-", "linear span"),
                            ("quad_optimal", "C0-", "quadratic manifold, best approximation"),
                            ("quad_encoder", "C0:", "quadratic manifold, linear encoder"),
                            ("modal_derivatives", "C3--", "modal-derivative manifold")):
        if key in se:
            ax.semilogy(t, np.maximum(se[key], 1e-5), style, lw=1.5, label=lab)
    ax.axhline(0.02, color="r", lw=0.8, label="2 % (goal)")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("max corner distance / 0.3 m")
    ax.set_title(f"held-out 4x4 run on a {row['ndof']}-DOF basis ({row['label']}): best approximation",
                 fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def manifold_run(cfg, man_for_model, T, h=None) -> dict:
    """One Galerkin run on the manifold (simulate_manifold) of a configuration: corner
    trajectories at every stored state (every 8 steps = 2 ms at h = 2.5e-4)."""
    from ancflex.reduction.manifold import simulate_manifold
    model, body = S.build(cfg)
    man = man_for_model(model)
    sol = simulate_manifold(man, (0.0, T), h or V.H, rho_inf=V.RHO, store_every=8)
    idx = S.corner_dofs(model, body)
    return dict(t=sol.t, P=sol.q[:, idx].reshape(-1, 4, 3), success=sol.success, wall=sol.wall,
                cpu=sol.cpu, message=sol.message, iterations=float(np.mean(sol.iterations[1:]))
                if len(sol.iterations) > 1 else 0.0)


def stage2(out: Path, regs=(1e-5, 1e-4, 1e-3), T=0.5, modes=3, pod=27, T_timing=0.1) -> dict:
    """Galerkin runs on the manifold: regularisation chosen on the validation run (the linear
    model, W = 0, is a candidate too), judged on the test run; wall time side by side."""
    from ancflex.integrate import simulate
    n = 4
    tr = {k: V.full_run(c, T, V.H_TRAIN, out) for k, c in V.train_configs(n).items()}
    sets = load_snapshot_sets([r["path"] for r in tr.values()])
    val = V.full_run(V.valid_config(n), T, V.H, out)
    test = V.full_run(S.Config(n), T, V.H, out)

    def factory(reg):
        def make(model):
            lin = linear_basis(model, sets, modes, pod)
            if reg is None:
                k = lin.interior_columns.size
                return QuadraticManifold(lin, np.zeros((model.ndof, k * (k + 1) // 2)), label="linear")
            return QuadraticFit(lin, sets).manifold(reg)
        return make

    rows = []
    for reg in (None,) + tuple(regs):
        rv = manifold_run(V.valid_config(n), factory(reg), T)
        rt = manifold_run(S.Config(n), factory(reg), T)
        td, dd = S.distance(test, rt)
        row = dict(reg=reg, valid=V.errors(val, rv), test=V.errors(test, rt), wall=rt["wall"],
                   series=dict(t=td[::8].tolist(), corners=dd.max(axis=1)[::8].tolist()),
                   cpu=rt["cpu"], iterations=rt["iterations"], ok=rv["success"] and rt["success"],
                   message=rv["message"] or rt["message"])
        rows.append(row)
        print(f"  Galerkin on the manifold, reg {reg}: validation {row['valid']}, test {row['test']}, "
              f"test wall {row['wall']:.1f} s ({row['iterations']:.2f} Newton it./step) {row['message']}",
              flush=True)
    okrows = [r for r in rows if r["ok"] and r["valid"][1] is not None]
    best = min(okrows, key=lambda r: r["valid"][1])
    # wall time side by side over 0-T_timing: full model, linear reduced model (repo simulate,
    # projected full force), the same through simulate_manifold (W = 0), the chosen manifold
    cfg = S.Config(n)
    timing = {}
    for rep in range(3):
        model, body = S.build(cfg)
        c0 = time.process_time()
        sol = simulate(model, (0.0, T_timing), V.H, rho_inf=V.RHO, progress=False)
        timing.setdefault("full", []).append((sol.stats["wall_time"], time.process_time() - c0))
        lin = linear_basis(model, sets, modes, pod)
        c0 = time.process_time()
        sol = simulate(lin, (0.0, T_timing), V.H, rho_inf=V.RHO, progress=False)
        timing.setdefault("linear reduced (simulate, projected force)", []).append(
            (sol.stats["wall_time"], time.process_time() - c0))
        for key, reg in (("linear via simulate_manifold (W = 0)", None), ("manifold (chosen)", best["reg"])):
            r = manifold_run(cfg, factory(reg), T_timing)
            timing.setdefault(key, []).append((r["wall"], r["cpu"]))
    timing = {k: dict(wall_best=min(w for w, _ in v), wall_all=[w for w, _ in v],
                      cpu_all=[c for _, c in v]) for k, v in timing.items()}
    return dict(rows=rows, chosen=best["reg"], chosen_test=best["test"], timing=timing, T_timing=T_timing,
                basis=f"{modes} modes + POD {pod}", ndof=24 + 3 * modes + pod)


def figure2(res: dict, path: Path) -> Path:
    """Corner error of the Galerkin runs vs time (test run)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for i, r in enumerate(res["rows"]):
        lab = "linear Galerkin (W = 0)" if r["reg"] is None else f"manifold Galerkin, reg {r['reg']:g}"
        if r["reg"] == res["chosen"]:
            lab += " (chosen on validation)"
        ax.semilogy(r["series"]["t"], np.maximum(r["series"]["corners"], 1e-5),
                    "k-" if r["reg"] is None else f"C{i - 1}-", lw=2 if r["reg"] in (None, res["chosen"]) else 1,
                    label=lab)
    ax.axhline(0.02, color="r", lw=0.8, label="2 % (goal)")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("max corner distance / 0.3 m")
    ax.set_title(f"held-out 4x4 run, Galerkin reduced runs on {res['ndof']} DOF ({res['basis']})", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


BASES = [
    ("3 modes + POD 27", 3, 27),
    ("POD 36", 0, 36),
    ("3 modes + POD 15", 3, 15),
    ("POD 24", 0, 24),
    ("3 modes + POD 51", 3, 51),
    ("3 modes + POD 87", 3, 87),
]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="out/vector", help="cache of the full runs (snapshots/)")
    ap.add_argument("--json", default="out/qman/stage1.json")
    ap.add_argument("--bases", default="", help="comma list of indices into BASES (default all)")
    ap.add_argument("--no-md", action="store_true", help="skip the modal-derivative manifold")
    ap.add_argument("--stage", type=int, default=1, help="1: best approximations; 2: Galerkin runs")
    ap.add_argument("--modes", type=int, default=3, help="stage 2: Kronecker modes of the basis")
    ap.add_argument("--pod", type=int, default=27, help="stage 2: vector POD vectors of the basis")
    a = ap.parse_args(argv)
    if a.stage == 2:
        res = stage2(Path(a.out), modes=a.modes, pod=a.pod)
        print(f"\nStage 2: Galerkin on the manifold (simulate_manifold), {res['basis']} ({res['ndof']} DOF), "
              "all corners / 0.3 m over 0-0.25 / 0-0.5 s")
        for r in res["rows"]:
            lab = "linear (W = 0)" if r["reg"] is None else f"quadratic, reg {r['reg']:g}"
            f = (lambda x: "failed" if x is None else f"{x:.4f}")
            print(f"  {lab:24s} validation {f(r['valid'][1])}  test {f(r['test'][0])} / {f(r['test'][1])}"
                  f"  wall {r['wall']:.1f} s  {r['iterations']:.2f} it./step {r['message']}")
        print(f"chosen on validation: reg {res['chosen']}: test {res['chosen_test']}")
        tag = f"{a.modes}m{a.pod}"
        print(f"wall time over 0-{res['T_timing']} s (best of 3):")
        for k, v in res["timing"].items():
            cpu = ", ".join("-" if c is None else f"{c:.2f}" for c in v["cpu_all"])
            print(f"  {k:45s} {v['wall_best']:.2f} s  (all: {', '.join(f'{w:.2f}' for w in v['wall_all'])}; "
                  f"CPU {cpu})")
        p = Path(a.json).with_name(f"stage2_{tag}.json")
        p.parent.mkdir(parents=True, exist_ok=True)
        figure2(res, p.with_name(f"manifold_galerkin_4x4_{tag}.png"))
        p.write_text(json.dumps(res, indent=1, default=str))
        return
    bases = BASES if not a.bases else [BASES[int(i)] for i in a.bases.split(",")]
    res = stage1(Path(a.out), bases, md=not a.no_md)
    print("\nStage 1: best approximation of the held-out test run (all corners / 0.3 m, "
          "0-0.25 / 0-0.5 s); W fitted on training, regularisation chosen on validation")
    print(f"{'basis':24s} {'DOF':>4s} {'linear':>15s} {'quadratic':>15s} {'quad, lin. enc.':>15s} "
          f"{'modal deriv.':>15s} {'reg':>7s} {'valid lin/quad':>15s} {'nodes lin/quad':>15s}")
    for r in res["rows"]:
        md = f"{r['test_md'][0]:.3f} / {r['test_md'][1]:.3f}" if "test_md" in r else "-"
        print(f"{r['label']:24s} {r['ndof']:4d} {r['test_linear'][0]:.3f} / {r['test_linear'][1]:.3f}  "
              f"{r['test_quad'][0]:.3f} / {r['test_quad'][1]:.3f}  "
              f"{r['test_quad_encoder'][0]:.3f} / {r['test_quad_encoder'][1]:.3f}  {md:>15s} {r['reg']:7.0e} "
              f"{r['valid_linear'][1]:.3f} / {r['valid_quad'][1]:.3f} "
              f"{r['test_nodes_linear']:.3f} / {r['test_nodes_quad']:.3f}")
    p = Path(a.json)
    p.parent.mkdir(parents=True, exist_ok=True)
    figure(res["rows"][0], p.parent / "manifold_best_approximation_4x4.png")
    print("error vs t of the first basis (linear / quadratic best approx. / quadratic, linear encoder):")
    se = res["rows"][0]["series"]
    for tt in (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5):
        j = int(np.argmin(np.abs(np.asarray(se["t"]) - tt)))
        print(f"  t = {se['t'][j]:.3f}: {se['linear'][j]:.4f} / {se['quad_optimal'][j]:.4f} / "
              f"{se['quad_encoder'][j]:.4f}" + (f" / MD {se['modal_derivatives'][j]:.4f}"
                                                 if "modal_derivatives" in se else ""))
    p.write_text(json.dumps(res, indent=1, default=str))
    print(f"total {res['wall']:.0f} s; {p}")


if __name__ == "__main__":
    main()
