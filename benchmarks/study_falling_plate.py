"""Issue 5: the falling plate, reduced vs full, measured honestly.

The seed's falling plate (docs/falling_plate_study.md, docs/method.md 6.1): 0.3 m x 0.3 m,
h = 0.01 m, rho = 7.81e3 kg/m^3, E = 0.1 MPa, nu = 0.3 (assumed), g = 9.81 m/s^2 along -Z,
pinned at ``corner_00`` (position fixed, free to rotate), released from rest horizontally.
Generalized-alpha, rho_inf = 0.9, constant step ``H`` (shown converged below).

Error measure: ``max_{t <= T} |r_red(t) - r_full(t)| / 0.3 m`` for the free corner
(``corner_11``) and for all four corners, at T = 0.25, 0.5, 1.0 s.

Parts (all printed as tables; JSON ``study.json`` written after every run; figures PNG):

1. error vs DOF vs wall time for the seed's basis (1, 2, 3, 6, 12 modes) and enrichments
   (more boundary nodes, LoadRitz, ModalDerivatives, TangentModes, POD of OTHER runs), on the
   2 x 2 and 4 x 4 meshes;
2. the goal: <= 60 DOF, corners within 2 % of 0.3 m over 0-0.5 s, basis trained only on other
   runs (the candidate is chosen on a held-out validation run, then judged on the test run);
3. context: growth of a 1e-6 m perturbation (full runs), mesh (2x2, 4x4 vs 8x8), Gauss rule
   (5 vs 7), time step;
4. wall time reduced vs full at equal accuracy (2 x 2 and 8 x 8), with a breakdown of where the
   time goes.

Run: ``python benchmarks/study_falling_plate.py [--out out/study] [--jobs 2] [--quick]``.
Independent runs of parts 1-3 go to ``--jobs`` worker processes (their wall times are
measured while another run shares the machine); part 4 runs alone, serially.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

import ancflex
from ancflex.integrate import simulate
from ancflex.reduction import POD, LoadRitz, ModalDerivatives, TangentModes, reduce

L = 0.3                      # plate size [m]: the error scale
CORNERS = ("corner_00", "corner_10", "corner_11", "corner_01")
FREE = CORNERS.index("corner_11")
TS = (0.25, 0.5, 1.0)        # error horizons [s]
RHO_INF = 0.9
H = 2.5e-4                   # study step [s] (converged: part 0)
H_TRAIN = 5e-4               # step of the training runs (no accuracy needed there)
SEED_BOUNDARY = ("corner_00", "corner_11")
GOAL_DOF, GOAL_ERR, GOAL_T = 60, 0.02, 0.5


# ------------------------------------------------------------------------------ configurations
@dataclass(frozen=True)
class Config:
    """One falling-plate configuration (the judged run is the default)."""

    n: int = 2                 # elements per direction
    E: float = 1e5             # Young's modulus [Pa]
    nu: float = 0.3
    rho: float = 7810.0
    thickness: float = 0.01
    quadrature: int = 7        # Gauss points per direction of the membrane force (7 = exact)
    pin: str = "corner_00"
    tilt_deg: float = 0.0      # release angle: rotation about the edge x = 0 (the Y axis)
    perturb: float = 0.0       # initial Z offset of corner_11 [m]
    spin: float = 0.0          # initial rigid angular velocity about the Y axis through the pin [rad/s]

    def label(self) -> str:
        s = [f"{self.n}x{self.n}"]
        if self.E != 1e5:
            s.append(f"E={self.E / 1e6:g}MPa")
        if self.quadrature != 7:
            s.append(f"gauss{self.quadrature}")
        if self.pin != "corner_00":
            s.append(f"pin {self.pin}")
        if self.tilt_deg:
            s.append(f"tilt {self.tilt_deg:g}deg")
        if self.perturb:
            s.append(f"dz={self.perturb:g}m")
        if self.spin:
            s.append(f"spin {self.spin:g}rad/s")
        return " ".join(s)


def build(cfg: Config):
    """``(model, body)`` of a configuration (finalised)."""
    th = math.radians(cfg.tilt_deg)
    mesh = ancflex.rectangular_plate(L, L, cfg.n, cfg.n, e1=(math.cos(th), 0.0, math.sin(th)))
    model = ancflex.Model()
    body = model.add_mesh(mesh, name="plate", thickness=cfg.thickness, quadrature=cfg.quadrature,
                          material=ancflex.Material(E=cfg.E, rho=cfg.rho, nu=cfg.nu))
    model.fix(body.node_set(cfg.pin))
    model.set_gravity([0.0, 0.0, -9.81])
    if cfg.perturb:
        q0 = model.reference_coordinates().copy()
        q0[model.dofs(body.node_set("corner_11"), ("r",), [2])] += cfg.perturb
        model.set_initial_coordinates(q0)
    if cfg.spin:
        # rigid velocity field omega x (r - r_pin) on positions, omega x r_,k on gradients
        w = np.array([0.0, cfg.spin, 0.0])
        kinds = [k for ks in model.node_kinds for k in ks]
        X = model.reference_coordinates().reshape(-1, 3)
        pin = X[int(model.dofs(body.node_set(cfg.pin), ("r",))[0]) // 3]
        arm = np.where(np.array([k == "r" for k in kinds])[:, None], X - pin, X)
        model.set_initial_velocity(np.cross(w, arm).ravel())
    model.finalize()
    return model, body


def corner_dofs(model, body) -> np.ndarray:
    """Full coordinates of the corner positions, shape (12,) in CORNERS order x (X, Y, Z)."""
    return np.concatenate([model.dofs(body.node_set(c), ("r",)) for c in CORNERS])


# ------------------------------------------------------------------------------ bases
def seed_basis(modes=3, **kw) -> dict:
    return dict(boundary=list(SEED_BOUNDARY), modes=modes, **kw)


def make_reduced(model, body, spec: dict, snapshots=None):
    """A ReducedModel from a picklable basis spec.

    ``spec``: ``boundary`` (node sets), ``extra_boundary`` (node sets or ``"edge_mid"``),
    ``modes``, ``enrich``: list of ``(kind, options)`` with kind ``ritz``, ``md``, ``tangent``,
    ``pod`` (its snapshots are the ``snapshots`` argument).
    """
    extra = []
    for name in spec.get("extra_boundary", ()):
        if name == "edge_mid":
            n = int(round(math.sqrt(len(body.nodes)))) - 1
            nid = np.asarray(body.nodes).reshape(n + 1, n + 1)
            m = n // 2
            extra += [int(nid[0, m]), int(nid[-1, m]), int(nid[m, 0]), int(nid[m, -1])]
        else:
            extra += [int(i) for i in body.node_set(name)]
    enrich = []
    for kind, opts in spec.get("enrich", ()):
        if kind == "ritz":
            enrich.append(LoadRitz(**opts))
        elif kind == "md":
            enrich.append(ModalDerivatives(**opts))
        elif kind == "tangent":
            enrich.append(TangentModes(**opts))
        elif kind == "pod":
            enrich.append(POD(snapshots, **{k: v for k, v in opts.items() if k != "train"}))
        else:
            raise ValueError(kind)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return reduce(model, boundary=list(spec["boundary"]), modes=spec["modes"],
                      extra_boundary=np.asarray(extra, dtype=int) if extra else None,
                      enrich=enrich)


# ------------------------------------------------------------------------------ runs
def _use_tensors(red, mode) -> bool:
    if mode == "off" or not hasattr(red, "precompute_tensors"):
        return False
    red.precompute_tensors()
    return True


def run(cfg: Config, T: float, h: float = H, basis: dict | None = None, snapshots=None, *,
        keep_every: int = 0, snap_times=(), tensors: str = "auto") -> dict:
    """One run (full when ``basis`` is None): corner trajectories and costs.

    Returns a dict with ``t`` (nt,), ``P`` (nt, 4, 3) corner positions, ``ndof``, ``wall``
    (integration only), ``setup`` (reduce + tensors), ``stats``; ``Q`` every ``keep_every``-th
    full state (training snapshots); ``snaps`` full states at ``snap_times``.
    """
    model, body = build(cfg)
    idx = corner_dofs(model, body)
    t0 = time.perf_counter()
    system, red, tens = model, None, False
    if basis is not None:
        red = make_reduced(model, body, basis, snapshots)
        tens = _use_tensors(red, tensors)
        system = red
    setup = time.perf_counter() - t0
    sol = simulate(system, (0.0, T), h, rho_inf=RHO_INF, progress=False, throw=False)
    if red is not None:
        Trows = red.T[idx]
        P = np.asarray(Trows @ sol.q.T).T
        full_q = red.expand
    else:
        P = sol.q[:, idx]
        full_q = lambda q: q
    out = dict(label=cfg.label(), cfg=asdict(cfg), T=T, h=h, t=sol.t, P=P.reshape(-1, 4, 3),
               ndof=int(system.ndof), wall=float(sol.stats["wall_time"]), setup=setup,
               success=bool(sol.success), message=sol.message, tensors=tens,
               stats={k: (float(v) if isinstance(v, (float, np.floating)) else v)
                      for k, v in sol.stats.items()})
    if keep_every:
        out["Q"] = full_q(sol.q[::keep_every])
    if snap_times:
        ii = [int(np.argmin(np.abs(sol.t - ts))) for ts in snap_times]
        out["snaps"] = full_q(sol.q[ii])
        out["snap_t"] = sol.t[ii]
    return out


def _job(args):
    kind, a, kw = args
    return run(*a, **kw)


def distance(ref: dict, other: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(t, d)``: corner distances ``|P_other - P_ref| / L`` on ``ref``'s times, (nt, 4)."""
    t = ref["t"]
    tmax = min(t[-1], other["t"][-1])
    t = t[t <= tmax + 1e-12]
    Po = np.stack([[np.interp(t, other["t"], other["P"][:, k, j]) for j in range(3)]
                   for k in range(4)]).transpose(2, 0, 1)
    return t, np.linalg.norm(Po - ref["P"][: t.size], axis=2) / L


def corner_errors(ref: dict, other: dict, Ts=TS) -> dict:
    """``{"corner_11": {T: err}, "corners": {T: err}}`` (max over t <= T, / L); None past the end."""
    t, d = distance(ref, other)
    out = {"corner_11": {}, "corners": {}}
    for T in Ts:
        ok = t <= T + 1e-9
        have = t[-1] >= T - 1e-9 and other["success"]
        out["corner_11"][str(T)] = float(d[ok, FREE].max()) if have else None
        out["corners"][str(T)] = float(d[ok].max()) if have else None
    return out


# ------------------------------------------------------------------------------ output
class Store:
    """``study.json`` (rewritten after every addition) and the time series ``series.npz``."""

    def __init__(self, out: Path):
        self.out = out
        out.mkdir(parents=True, exist_ok=True)
        self.data = {"setup": dict(L=L, TS=TS, rho_inf=RHO_INF, H=H, H_train=H_TRAIN,
                                   corners=CORNERS, goal=dict(dof=GOAL_DOF, err=GOAL_ERR, T=GOAL_T),
                                   python=sys.version.split()[0], cpus=os.cpu_count()),
                     "runs": {}}
        self.series: dict[str, np.ndarray] = {}
        self.save()

    def add(self, key, value):
        self.data[key] = value
        self.save()

    def run(self, key, r):
        self.data["runs"][key] = {k: v for k, v in r.items()
                                  if k not in ("t", "P", "Q", "snaps", "snap_t")}
        self.series[key + "/t"] = r["t"]
        self.series[key + "/P"] = r["P"]
        self.save()

    def save(self):
        tmp = self.out / "study.json.tmp"
        tmp.write_text(json.dumps(self.data, indent=1, default=_jsonable))
        tmp.replace(self.out / "study.json")
        if self.series:
            np.savez_compressed(self.out / "series.npz", **self.series)


def _jsonable(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    return str(x)


def fmt(x, w=8):
    if x is None:
        return f"{'-':>{w}}"
    if x != 0 and abs(x) < 1e-3:
        return f"{100 * x:>{w - 1}.0e}%"
    return f"{100 * x:>{w - 1}.2f}%"


def print_table(title, rows):
    TS = [float(x) for x in rows[0]["errors"]["corners"]]
    print(f"\n{title}")
    print(f"{'basis':<44} {'DOF':>4} {'setup':>6} {'wall':>6} | corner_11 at T = "
          f"{'  '.join(f'{T:g}' for T in TS):<16} | all corners at T = {'  '.join(f'{T:g}' for T in TS)}")
    for r in rows:
        e = r["errors"]
        print(f"{r['basis'][:44]:<44} {r['ndof']:>4} {r['setup']:>6.2f} {r['wall']:>6.1f} | "
              + " ".join(fmt(e["corner_11"][str(T)]) for T in TS) + " | "
              + " ".join(fmt(e["corners"][str(T)]) for T in TS))


# ------------------------------------------------------------------------------ the study
def basis_catalogue(n: int, train_keys: list[str]) -> list[tuple[str, dict]]:
    """Part-1 bases: the seed's with 1-12 modes and each enrichment added to the seed's."""
    cat = [(f"seed, {m} modes", seed_basis(m)) for m in (1, 2, 3, 6, 12)]
    cat += [
        ("4 corners, 3 modes", seed_basis(3, extra_boundary=["corners"])),
        ("corners + edge midpoints, 3 modes", seed_basis(3, extra_boundary=["corners", "edge_mid"])),
        ("seed + LoadRitz(gravity)", seed_basis(3, enrich=[("ritz", {})])),
        ("seed + ModalDerivatives (4 vectors)", seed_basis(3, enrich=[("md", {"max_vectors": 4})])),
        ("seed + ModalDerivatives (9 vectors)", seed_basis(3, enrich=[("md", {"max_vectors": 9})])),
        ("seed + TangentModes(6)", seed_basis(3, enrich=[("tangent", {"n": 6})])),
        ("seed + TangentModes(12)", seed_basis(3, enrich=[("tangent", {"n": 12})])),
    ]
    for k in (3, 6, 9):
        cat.append((f"seed + POD {k} (other runs)",
                    seed_basis(3, enrich=[("pod", {"n_vectors": k, "train": train_keys})])))
    if n == 2:
        cat.append(("seed, all modes (= full)", seed_basis("all")))
    # not allowed for the goal: POD of the judged run itself, the bound of a 60-DOF basis
    oracle = [f"full {n}x{n}"]
    cat.append(("ORACLE 3 modes + POD 9 of the judged run",
                seed_basis(3, enrich=[("pod", {"n_vectors": 9, "train": oracle})])))
    cat.append(("ORACLE 0 modes + POD 12 of the judged run",
                seed_basis(0, enrich=[("pod", {"n_vectors": 12, "train": oracle})])))
    return cat


def goal_candidates(train: dict[str, list[str]]) -> list[tuple[str, dict]]:
    """Bases of at most 60 DOF trained only on other runs."""
    allk = train["all"]
    pod = lambda k, keys=allk: ("pod", {"n_vectors": k, "train": keys})
    return [
        ("2 corners + 3 modes + POD 9 (all other runs)", seed_basis(3, enrich=[pod(9)])),
        ("2 corners + 0 modes + POD 12 (all other runs)", seed_basis(0, enrich=[pod(12)])),
        ("2 corners + 3 modes + Ritz + POD 8 (all)", seed_basis(3, enrich=[("ritz", {}), pod(8)])),
        ("2 corners + 6 modes + POD 6 (all)", seed_basis(6, enrich=[pod(6)])),
        ("2 corners + 3 modes + POD 9 (tilted runs)", seed_basis(3, enrich=[pod(9, train["tilt"])])),
        ("2 corners + 3 modes + POD 9 (E-varied runs)", seed_basis(3, enrich=[pod(9, train["E"])])),
        ("2 corners + 3 modes + POD 9 (other pin)", seed_basis(3, enrich=[pod(9, train["pin"])])),
    ]


def training_configs(n: int) -> dict[str, Config]:
    return {"tilt15": Config(n, tilt_deg=15.0), "E0.08": Config(n, E=0.8e5),
            "E0.12": Config(n, E=1.2e5), "pin10": Config(n, pin="corner_10")}


TRAIN_GROUPS = {"all": ["tilt15", "E0.08", "E0.12", "pin10"], "tilt": ["tilt15"],
                "E": ["E0.08", "E0.12"], "pin": ["pin10"]}


def validation_config(n: int) -> Config:
    """Held out for choosing the goal basis: neither the test run nor a training run."""
    return Config(n, E=1.1e5, tilt_deg=-10.0)


class Runner:
    def __init__(self, jobs: int):
        self.pool = ProcessPoolExecutor(jobs) if jobs > 1 else None
        self.report = None

    def map(self, calls):
        """``calls``: list of (key, args, kwargs) -> dict key -> result (in submission order)."""
        if self.pool is None:
            return {k: run(*a, **kw) for k, a, kw in calls}
        from concurrent.futures import as_completed
        futs = {self.pool.submit(_job, ("run", a, kw)): k for k, a, kw in calls}
        res = {}
        for f in as_completed(futs):
            res[futs[f]] = r = f.result()
            if self.report is not None:
                self.report(futs[f], r)
        return {k: res[k] for k, _, _ in calls}

    def close(self):
        if self.pool is not None:
            self.pool.shutdown()


def stack_snapshots(results: dict, keys: list[str], rank: int = 120) -> np.ndarray:
    """Training states of the runs ``keys``, compressed to at most ``rank`` combinations.

    The POD remainder ``q_i - Psi q_b`` is linear in the state, so replacing the snapshot rows
    by their leading singular combinations ``Sigma_r V_r^T`` keeps the span the POD sees (the
    dropped part holds < 1e-12 of the energy here) and makes the Gram eigenproblem of
    ``POD`` small (it is ``3 n_states`` square otherwise).
    """
    S = np.concatenate([results[k]["Q"] for k in keys], axis=0)
    if S.shape[0] <= rank:
        return S
    U, sv, Vt = np.linalg.svd(S, full_matrices=False)
    return sv[:rank, None] * Vt[:rank]


def study(out: Path, jobs: int = 2, quick: bool = False, meshes=(2, 4), n_fine: int = 8,
          T: float = 1.0, T_fine: float = 0.3, tensors: str = "auto") -> dict:
    """The whole study; returns the JSON data (also written to ``out/study.json``)."""
    st = Store(out)
    if quick:
        meshes, n_fine, T, T_fine = (2,), 3, GOAL_T, 0.2
    Ts = tuple(x for x in TS if x <= T + 1e-9)
    runner = Runner(jobs)
    t_start = time.perf_counter()
    R: dict[str, dict] = {}

    def report(k, r):
        R[k] = r
        st.run(k, r)
        print(f"  [{time.perf_counter() - t_start:6.0f} s] {k}: {r['ndof']} DOF, "
              f"{r['wall']:.1f} s{'' if r['success'] else ' FAILED: ' + r['message']}", flush=True)

    runner.report = report

    def collect(calls):
        res = runner.map(calls)
        for k, r in res.items():
            if k not in R:
                report(k, r)
        return res

    # ---- phase A: full runs (references, training, validation, context)
    print("phase A: full runs", flush=True)
    calls = []
    for n in meshes:
        calls.append((f"full {n}x{n}", (Config(n), T), dict(snap_times=(0.25, 0.5, T),
                                                                  keep_every=8)))
        for name, c in training_configs(n).items():
            calls.append((f"train {n}x{n} {name}", (c, T, H_TRAIN), dict(keep_every=4)))
        calls.append((f"valid {n}x{n}", (validation_config(n), GOAL_T), {}))
        calls.append((f"perturbed {n}x{n}", (Config(n, perturb=1e-6), T), {}))
        calls.append((f"gauss5 {n}x{n}", (Config(n, quadrature=5), T), {}))
        for hh in (1e-3, 5e-4) + ((H / 2,) if n == 2 else ()):
            calls.append((f"full {n}x{n} h={hh:g}", (Config(n), T, hh), {}))
    for name in ("tilt15", "E0.12"):
        calls.append((f"train {n_fine}x{n_fine} {name}",
                      (training_configs(n_fine)[name], T_fine, H_TRAIN), dict(keep_every=4)))
    collect(calls)

    # ---- time-step convergence of the full model
    hconv = {}
    for n in meshes:
        finest = f"full {n}x{n} h={H / 2:g}" if n == 2 else f"full {n}x{n}"
        ref = R[finest]
        hconv[f"{n}x{n}"] = {"reference": finest, "errors": {
            k: corner_errors(ref, R[k], Ts) for k in R
            if k.startswith(f"full {n}x{n}") and k != finest}}
    st.add("h_convergence", hconv)
    print("\nTime-step convergence (full model, corner distance to the finest step, % of 0.3 m)")
    for mesh, d in hconv.items():
        for k, e in d["errors"].items():
            print(f"  {k:<24} vs {d['reference']:<22}: corner_11 "
                  + " ".join(fmt(e["corner_11"][str(x)]) for x in Ts)
                  + " | corners " + " ".join(fmt(e["corners"][str(x)]) for x in Ts))

    # ---- phase B: reduced runs, part 1 table and goal candidates
    print("\nphase B: reduced runs", flush=True)
    calls, meta = [], {}
    for n in meshes:
        train = {g: [f"train {n}x{n} {k}" for k in ks] for g, ks in TRAIN_GROUPS.items()}
        for label, spec in basis_catalogue(n, train["all"]):
            snaps = _snaps_for(spec, R)
            key = f"red {n}x{n} {label}"
            calls.append((key, (Config(n), T, H, spec, snaps),
                          dict(tensors=tensors, snap_times=(0.25, 0.5, T))))
            meta[key] = (n, label, "table")
        for label, spec in goal_candidates(train):
            snaps = _snaps_for(spec, R)
            key = f"goal {n}x{n} {label}"
            calls.append((key, (Config(n), T, H, spec, snaps),
                          dict(tensors=tensors, snap_times=(0.25, 0.5, T))))
            meta[key] = (n, label, "goal")
            calls.append((f"goalval {n}x{n} {label}", (validation_config(n), GOAL_T, H, spec, snaps),
                          dict(tensors=tensors)))
    collect(calls)
    table1 = {}
    for key, (n, label, what) in meta.items():
        if what != "table":
            continue
        r = R[key]
        table1.setdefault(f"{n}x{n}", []).append(dict(
            basis=label, ndof=r["ndof"], wall=r["wall"], setup=r["setup"], tensors=r["tensors"],
            errors=corner_errors(R[f"full {n}x{n}"], r, Ts)))
    for mesh, rows in table1.items():
        full = R[f"full {mesh}"]
        rows.insert(0, dict(basis="FULL (reference)", ndof=full["ndof"], wall=full["wall"],
                            setup=0.0, tensors=False,
                            errors={"corner_11": {str(x): 0.0 for x in Ts},
                                    "corners": {str(x): 0.0 for x in Ts}}))
        print_table(f"Part 1, mesh {mesh}: error vs DOF vs wall time (h = {H:g} s, T_end = {T:g} s;"
                    f" setup = reduce [+ tensors] [s], wall = integration [s], 2 concurrent jobs)",
                    rows)
    st.add("table1", table1)

    goal = {}
    for n in meshes:
        rows = []
        for key, (nn, label, what) in meta.items():
            if what != "goal" or nn != n:
                continue
            r, rv = R[key], R[f"goalval {n}x{n} {label}"]
            ev = corner_errors(R[f"valid {n}x{n}"], rv, (GOAL_T,))
            rows.append(dict(basis=label, ndof=r["ndof"], wall=r["wall"], setup=r["setup"],
                             errors=corner_errors(R[f"full {n}x{n}"], r, Ts),
                             validation=ev["corners"][str(GOAL_T)]))
        ok = [x for x in rows if x["validation"] is not None]
        chosen = min(ok, key=lambda x: x["validation"]) if ok else None
        best_test = min(rows, key=lambda x: x["errors"]["corners"][str(GOAL_T)] or 9e9)
        goal[f"{n}x{n}"] = dict(rows=rows, chosen=chosen and chosen["basis"],
                                chosen_test=chosen and chosen["errors"]["corners"][str(GOAL_T)],
                                best_test=best_test["basis"],
                                best_test_err=best_test["errors"]["corners"][str(GOAL_T)])
        print_table(f"Part 2, mesh {n}x{n}: goal candidates (<= {GOAL_DOF} DOF, trained on other runs)",
                    rows)
        for x in rows:
            print(f"    validation ({validation_config(n).label()}) all corners <= {GOAL_T} s: "
                  f"{fmt(x['validation'])}  {x['basis']}")
        g = goal[f"{n}x{n}"]
        met = g["chosen_test"] is not None and g["chosen_test"] <= GOAL_ERR
        print(f"  chosen on validation: {g['chosen']} -> test error (all corners, 0-{GOAL_T} s) "
              f"{fmt(g['chosen_test'])}: goal {'MET' if met else 'MISSED'}; best on test: "
              f"{g['best_test']} {fmt(g['best_test_err'])}")
    st.add("goal", goal)

    # ---- phase D (serial): 8x8 full runs (mesh context) and timing
    runner.close()
    print("\nphase D (serial, alone on the machine): mesh context and timing", flush=True)
    timing_part(R, st, collect_serial=lambda c: _serial(c, R, st, t_start),
              meshes=meshes, n_fine=n_fine, T_fine=T_fine, tensors=tensors,
              goal=goal)

    # ---- context table
    ctx = context_part(R, st, meshes, n_fine, T, T_fine, Ts)
    st.add("elapsed", time.perf_counter() - t_start)
    figures(R, st, meshes, n_fine, T, goal, ctx)
    print(f"\nall done in {time.perf_counter() - t_start:.0f} s; results in {out}")
    return st.data


def _snaps_for(spec, R):
    for kind, opts in spec.get("enrich", ()):
        if kind == "pod":
            return stack_snapshots(R, opts["train"])
    return None


def _serial(calls, R, st, t_start):
    for k, a, kw in calls:
        r = run(*a, **kw)
        R[k] = r
        st.run(k, r)
        print(f"  [{time.perf_counter() - t_start:6.0f} s] {k}: {r['ndof']} DOF, {r['wall']:.1f} s",
              flush=True)
    return R


def timing_part(R, st, collect_serial, meshes, n_fine, T_fine, tensors, goal) -> dict:
    """Part 4: reduced vs full wall time at equal accuracy (0-T_fine s), 2x2 and n_fine."""
    m0 = f"{meshes[0]}x{meshes[0]}"
    chosen = goal[m0]["chosen"]
    groups0 = {g: [f"train {m0} {k}" for k in ks] for g, ks in TRAIN_GROUPS.items()}
    spec = dict(goal_candidates(groups0))[chosen]
    out = {}
    for n in (meshes[0], n_fine):
        m = f"{n}x{n}"
        if n == meshes[0]:
            sp_n = spec
        else:       # fine mesh: two training runs only (cost), tilted and stiffer
            sp_n = _with_train(spec, [f"train {m} tilt15", f"train {m} E0.12"])
        train = [o["train"] for k, o in sp_n.get("enrich", ()) if k == "pod"]
        train = train[0] if train else []
        snaps = _snaps_for(sp_n, R)
        calls = [(f"time full {m} h={hh:g}", (Config(n), T_fine, hh), {})
                 for hh in (H, 5e-4, 1e-3, 2e-3)]
        calls += [(f"time red {m} h={hh:g}", (Config(n), T_fine, hh, sp_n, snaps),
                   dict(tensors=tensors)) for hh in (H, 5e-4, 1e-3)]
        if n == meshes[0]:
            calls += [(f"time red {m} h={H:g} projected", (Config(n), T_fine, H, sp_n, snaps),
                       dict(tensors="off"))]
        calls += [(f"time red {m} seed 33 h={H:g}", (Config(n), T_fine, H, seed_basis(3), None),
                   dict(tensors=tensors))]
        collect_serial(calls)
        ref = R[f"time full {m} h={H:g}"]
        rows = []
        for k in [c[0] for c in calls]:
            e = corner_errors(ref, R[k], (T_fine,))["corners"][str(T_fine)]
            rows.append(dict(run=k, ndof=R[k]["ndof"], wall=R[k]["wall"], setup=R[k]["setup"],
                             tensors=R[k]["tensors"], err=e, newton=R[k]["stats"]["n_newton"],
                             steps=R[k]["stats"]["n_steps"]))
        red = R[f"time red {m} h={H:g}"]
        e_red = corner_errors(ref, red, (T_fine,))["corners"][str(T_fine)]
        # equal accuracy: the cheapest full run whose error (vs the finest full run) is <= e_red
        fulls = [x for x in rows if x["run"].startswith("time full") and x["err"] is not None
                 and x["err"] <= max(e_red, 1e-12)]
        cheapest = min(fulls, key=lambda x: x["wall"]) if fulls else None
        reds = [x for x in rows if x["run"].startswith("time red") and "seed" not in x["run"]
                and x["err"] is not None and x["err"] <= max(e_red, 1e-12) * 1.0001
                and "projected" not in x["run"]]
        best_red = min(reds, key=lambda x: x["wall"] + x["setup"]) if reds else None
        out[m] = dict(basis=chosen, train=train, T=T_fine, rows=rows, e_red=e_red,
                      same_h_ratio=ref["wall"] / red["wall"],
                      same_h_ratio_with_setup=ref["wall"] / (red["wall"] + red["setup"]),
                      equal_accuracy_full=cheapest and cheapest["run"],
                      equal_accuracy_reduced=best_red and best_red["run"],
                      equal_accuracy_ratio=(cheapest["wall"] / best_red["wall"])
                      if cheapest and best_red else None,
                      profile_full=profile(Config(n), None, None, min(0.05, T_fine), tensors),
                      profile_red=profile(Config(n), sp_n, snaps, min(0.05, T_fine), tensors))
        if best_red is not None:
            out[m]["best_reduced_run"] = best_red["run"]
        out[m]["loadavg"] = os.getloadavg()
        st.add("timing", out)
        print(f"\nPart 4, mesh {m}, 0-{T_fine:g} s, basis '{chosen}' trained on {train}")
        print(f"  {'run':<40} {'DOF':>4} {'setup[s]':>8} {'wall[s]':>8} {'steps':>6} {'Newton':>6}"
              f" {'err corners':>11}")
        for x in rows:
            print(f"  {x['run']:<40} {x['ndof']:>4} {x['setup']:>8.2f} {x['wall']:>8.2f} "
                  f"{x['steps']:>6} {x['newton']:>6} {fmt(x['err'], 11)}")
        o = out[m]
        print(f"  same step h={H:g}: full/reduced wall = {o['same_h_ratio']:.2f} "
              f"({o['same_h_ratio_with_setup']:.2f} with setup)")
        if cheapest:
            print(f"  equal accuracy (error <= {fmt(e_red).strip()}): cheapest full = "
                  f"{cheapest['run']} {cheapest['wall']:.2f} s, cheapest reduced = "
                  f"{best_red['run']} {best_red['wall']:.2f} s -> full/reduced "
                  f"{o['equal_accuracy_ratio']:.2f} (the full run is the more accurate one)")
        for which in ("profile_full", "profile_red"):
            p = o[which]
            print(f"  where the time goes ({which[8:]}, {p['T']:g} s, total {p['total']:.2f} s): "
                  + ", ".join(f"{k} {v / p['total'] * 100:.0f}%" for k, v in p["parts"].items()))
    return out


def _with_train(spec, train):
    spec = dict(spec)
    spec["enrich"] = [(k, dict(o, train=train) if k == "pod" else o) for k, o in spec.get("enrich", ())]
    return spec


# ------------------------------------------------------------------------------ profile
def profile(cfg, spec, snaps, T, tensors="auto") -> dict:
    """Exclusive wall time per category of one short run (instrumented methods)."""
    from ancflex.elements.plate import Plate
    from ancflex.integrate import newton as nw
    from ancflex.model import Model
    from ancflex.reduction import craig_bampton as cb

    model, body = build(cfg)
    system = model
    if spec is not None:
        system = make_reduced(model, body, spec, snaps)
        _use_tensors(system, tensors)
    cats = {"element kernels": [(Plate, "nonlinear_force_and_tangent_blocks"),
                                (Plate, "nonlinear_force")],
            "full assembly": [(Model, "nonlinear_force_and_tangent"), (Model, "nonlinear_force"),
                              (Model, "internal_force_and_tangent"), (Model, "internal_force")],
            "projection / reduced force": [(cb.ReducedModel, "project_blocks"),
                                           (cb.ReducedModel, "project_vector"),
                                           (cb.ReducedModel, "expand"),
                                           (cb.ReducedModel, "project_matrix")],
            "linear solves (LU)": [(nw.LinearSolver, "__init__"), (nw.LinearSolver, "solve")]}
    if spec is not None:
        nl = type(system.nonlinear)
        cats["projection / reduced force"] += [(nl, "force"), (nl, "force_and_tangent")]
    acc = {k: 0.0 for k in cats}
    stack = []
    saved = []

    def wrap(cat, fn):
        def w(*a, **k):
            t0 = time.perf_counter()
            stack.append(0.0)
            try:
                return fn(*a, **k)
            finally:
                dt = time.perf_counter() - t0
                inner = stack.pop()
                acc[cat] += dt - inner
                if stack:
                    stack[-1] += dt
        return w

    for cat, items in cats.items():
        for cls, name in items:
            if name in cls.__dict__:
                saved.append((cls, name, cls.__dict__[name]))
                setattr(cls, name, wrap(cat, cls.__dict__[name]))
    try:
        t0 = time.perf_counter()
        simulate(system, (0.0, T), H, rho_inf=RHO_INF, progress=False)
        total = time.perf_counter() - t0
    finally:
        for cls, name, fn in reversed(saved):
            setattr(cls, name, fn)
    parts = dict(acc)
    parts["integrator + Python overhead"] = total - sum(acc.values())
    return dict(T=T, total=total, parts=parts, ndof=int(system.ndof))


# ------------------------------------------------------------------------------ context
def context_part(R, st, meshes, n_fine, T, T_fine, Ts) -> dict:
    """Part 3: the problem's own sensitivities next to the reduction error."""
    fine = R.get(f"time full {n_fine}x{n_fine} h={H:g}")
    ctx = {}
    for n in meshes:
        m = f"{n}x{n}"
        ref = R[f"full {m}"]
        items = {
            "reduction: seed 33 DOF": R[f"red {m} seed, 3 modes"],
            "perturbation 1e-6 m (full)": R[f"perturbed {m}"],
            "Gauss 5 vs 7 (full)": R[f"gauss5 {m}"],
            "time step 5e-4 vs 2.5e-4 (full)": R[f"full {m} h=0.0005"],
        }
        if n == 2:
            items["time step 2.5e-4 vs 1.25e-4 (full)"] = R[f"full {m} h={H / 2:g}"]
        for nn in meshes:
            if nn > n:
                items[f"mesh {m} vs {nn}x{nn} (full)"] = R[f"full {nn}x{nn}"]
        if fine is not None:
            items[f"mesh {m} vs {n_fine}x{n_fine} (full, {T_fine:g} s)"] = fine
        rows = {}
        for k, r in items.items():
            rows[k] = corner_errors(ref, r, Ts)
        # Lyapunov-like growth rate of the perturbation: fit log d over the window where
        # 1e-5 L < d < 1e-2 L (above round-off, before saturation)
        t, d = distance(ref, R[f"perturbed {m}"])
        dm = d.max(axis=1)
        sel = (dm > 1e-5) & (dm < 1e-2)
        lam = None
        if sel.sum() > 10:
            lam = float(np.polyfit(t[sel], np.log(dm[sel]), 1)[0])
        ctx[m] = dict(rows=rows, growth_rate=lam,
                      growth_window=[float(t[sel].min()), float(t[sel].max())] if sel.any() else None,
                      perturbation_at={str(x): float(dm[t <= x + 1e-9][-1]) for x in Ts})
        print(f"\nPart 3, mesh {m}: context (corner distance to the full {m} run, % of 0.3 m)")
        print(f"  {'difference':<44} corner_11 {'  '.join(f'{x:g}' for x in Ts):<20} "
              f"all corners")
        for k, e in rows.items():
            print(f"  {k:<44} " + " ".join(fmt(e['corner_11'][str(x)]) for x in Ts) + " | "
                  + " ".join(fmt(e['corners'][str(x)]) for x in Ts))
        if lam is not None:
            print(f"  1e-6 m perturbation: growth rate {lam:.1f} 1/s (e-folding {1 / lam * 1e3:.0f} ms) "
                  f"fitted over t = {ctx[m]['growth_window'][0]:.2f}-{ctx[m]['growth_window'][1]:.2f} s")
    st.add("context", ctx)
    return ctx


# ------------------------------------------------------------------------------ figures
def figures(R, st, meshes, n_fine, T, goal, ctx):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out = st.out
    files = []
    tab = st.data["table1"]

    # 1. error vs DOF and vs wall time
    fig, axes = plt.subplots(2, len(meshes), figsize=(6.5 * len(meshes), 9), squeeze=False)
    for j, n in enumerate(meshes):
        m = f"{n}x{n}"
        rows = [r for r in tab[m] if not r["basis"].startswith("FULL")]
        grows = goal[m]["rows"]
        for i, xkey in enumerate(("ndof", "wall")):
            ax = axes[i, j]
            seed = [r for r in rows if r["basis"].startswith("seed,") and "all" not in r["basis"]]
            ax.plot([r[xkey] for r in seed], [r["errors"]["corners"]["0.5"] for r in seed], "k-o",
                    label="seed basis, 1/2/3/6/12 modes")
            for r in seed:
                ax.annotate(r["basis"].split(",")[1].split()[0], (r[xkey], r["errors"]["corners"]["0.5"]),
                            fontsize=7, xytext=(3, 3), textcoords="offset points")
            marks = {"ORACLE": ("x", "0.4"), "corner": ("s", "C0"), "LoadRitz": ("^", "C1"), "Modal": ("v", "C2"),
                     "Tangent": ("D", "C3"), "POD": ("P", "C4")}
            done = set()
            for r in rows:
                for key, (mk, c) in marks.items():
                    if key in r["basis"]:
                        lab = {"ORACLE": "oracle: POD of the judged run (not allowed)",
                               "corner": "more boundary nodes", "LoadRitz": "+ LoadRitz",
                               "Modal": "+ modal derivatives", "Tangent": "+ tangent modes",
                               "POD": "+ POD of other runs"}[key]
                        ax.plot(r[xkey], max(r["errors"]["corners"]["0.5"], 1e-6), mk, color=c,
                                label=None if key in done else lab, ms=7)
                        done.add(key)
                        break
            ax.plot([r[xkey] for r in grows], [r["errors"]["corners"]["0.5"] for r in grows], "*",
                    color="C5", ms=11, label="goal candidates (<= 60 DOF)")
            full = tab[m][0]
            if xkey == "wall":
                ax.axvline(full["wall"], color="gray", ls=":", label=f"full model ({full['wall']:.1f} s)")
            else:
                ax.axvline(GOAL_DOF, color="gray", ls=":", label=f"{GOAL_DOF} DOF")
            ax.axhline(GOAL_ERR, color="r", ls="--", label="goal: 2 % of 0.3 m")
            ax.set_yscale("log")
            ax.set_xlabel("reduced DOF" if xkey == "ndof" else f"wall time of the 0-{T:g} s run [s]")
            ax.set_ylabel("max corner error over 0-0.5 s / 0.3 m")
            ax.set_title(f"{m} mesh ({full['ndof']} DOF full)")
            ax.grid(True, which="both", alpha=0.3)
            if i == 0 and j == 0:
                ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    files.append(out / "errors_vs_dof.png")
    fig.savefig(files[-1], dpi=100)
    plt.close(fig)

    # 2. context: reduction error beside the problem's own sensitivities
    fig, axes = plt.subplots(1, len(meshes), figsize=(7 * len(meshes), 5), squeeze=False)
    for j, n in enumerate(meshes):
        m = f"{n}x{n}"
        ax = axes[0, j]
        ref = R[f"full {m}"]
        curves = [("reduction: seed 33 DOF", R[f"red {m} seed, 3 modes"], "k", "-", 2.0)]
        ch = goal[m]["chosen"]
        if ch:
            curves.append((f"reduction: goal basis ({R[f'goal {m} {ch}']['ndof']} DOF)",
                           R[f"goal {m} {ch}"], "C5", "-", 2.0))
        curves += [("(a) 1e-6 m initial perturbation", R[f"perturbed {m}"], "C3", "-", 1.3),
                   ("(c) Gauss rule 5 vs 7", R[f"gauss5 {m}"], "C2", "-", 1.3),
                   ("time step 5e-4 vs 2.5e-4 s", R[f"full {m} h=0.0005"], "C7", ":", 1.3)]
        for nn in meshes:
            if nn > n:
                curves.append((f"(b) mesh {m} vs {nn}x{nn}", R[f"full {nn}x{nn}"], "C0", "--", 1.3))
        fk = f"time full {n_fine}x{n_fine} h={H:g}"
        if fk in R:
            curves.append((f"(b) mesh {m} vs {n_fine}x{n_fine}", R[fk], "C0", "-", 1.3))
        for lab, r, c, ls, lw in curves:
            t, d = distance(ref, r)
            ax.semilogy(t, np.maximum(d.max(axis=1), 1e-12), color=c, ls=ls, lw=lw, label=lab)
        lam = ctx[m]["growth_rate"]
        if lam:
            t0, t1 = ctx[m]["growth_window"]
            tt = np.linspace(t0, t1, 10)
            t, d = distance(ref, R[f"perturbed {m}"])
            dm = d.max(axis=1)
            i0 = np.searchsorted(t, t0)
            ax.semilogy(tt, dm[i0] * np.exp(lam * (tt - t[i0])) * 3, "C3", lw=0.8, ls="-.",
                        label=f"growth exp({lam:.0f} t) (x3 offset)")
        ax.axhline(GOAL_ERR, color="r", ls="--", lw=0.8, label="2 % of plate size")
        ax.set_ylim(1e-9, 3)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("max over 4 corners of |r - r_full| / 0.3 m")
        ax.set_title(f"differences to the full {m} run (h = {H:g} s, rho_inf = {RHO_INF})")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    files.append(out / "context.png")
    fig.savefig(files[-1], dpi=100)
    plt.close(fig)

    # 3. corner trajectories
    fig, axes = plt.subplots(2, 2, figsize=(12, 8), sharex=True)
    for (ci, comp), ax in zip([(FREE, 0), (FREE, 2), (1, 0), (1, 2)], axes.ravel()):
        for n, c in zip(meshes, ("C0", "C1")):
            m = f"{n}x{n}"
            for lab, r, ls in [(f"full {m}", R[f"full {m}"], "-"),
                               (f"seed 33 DOF {m}", R[f"red {m} seed, 3 modes"], ":")] + (
                    [(f"goal basis {m}", R[f"goal {m} {goal[m]['chosen']}"], "--")]
                    if goal[m]["chosen"] else []):
                ax.plot(r["t"], r["P"][:, ci, comp], color=c, ls=ls, label=lab)
        fk = f"time full {n_fine}x{n_fine} h={H:g}"
        if fk in R:
            ax.plot(R[fk]["t"], R[fk]["P"][:, ci, comp], "k-", lw=0.8, label=f"full {n_fine}x{n_fine}")
        ax.set_ylabel(f"{CORNERS[ci]} {'XYZ'[comp]} [m]")
        ax.grid(True, alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("corner trajectories (pin at corner_00 = origin; corner_10 and corner_01 are "
                 "mirror images)")
    fig.tight_layout()
    files.append(out / "corner_trajectories.png")
    fig.savefig(files[-1], dpi=100)
    plt.close(fig)

    # 4. deformed shapes side by side (largest mesh of the table)
    from ancflex.io.plots import snapshots_side_by_side
    n = meshes[-1]
    m = f"{n}x{n}"
    model, _ = build(Config(n))
    panels = [(f"full {m} ({model.ndof} DOF)", model, list(R[f"full {m}"]["snaps"])),
              (f"seed basis ({R[f'red {m} seed, 3 modes']['ndof']} DOF)", model,
               list(R[f"red {m} seed, 3 modes"]["snaps"]))]
    if goal[m]["chosen"]:
        g = R[f"goal {m} {goal[m]['chosen']}"]
        panels.append((f"goal basis ({g['ndof']} DOF)", model, list(g["snaps"])))
    files.append(snapshots_side_by_side(out / "shapes.png", panels, list(R[f"full {m}"]["snap_t"]),
                                        title=f"falling plate {m}: full vs reduced"))
    st.add("figures", [str(f) for f in files])
    return files


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="out/study")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--quick", action="store_true",
                    help="2x2 only, 0-0.5 s; 3x3 as the fine mesh (0.2 s)")
    ap.add_argument("--tensors", choices=("auto", "off"), default="auto",
                    help="use ReducedModel.precompute_tensors when it exists (auto)")
    a = ap.parse_args(argv)
    study(Path(a.out), jobs=a.jobs, quick=a.quick, tensors=a.tensors)


if __name__ == "__main__":
    main()
