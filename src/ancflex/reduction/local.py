"""Local reduced bases switched by state (Amsallem, Zahr and Farhat, IJNME 92 (2012) 891-916).

Training snapshots (full states of other runs) are clustered (k-means) by their coordinates in
a global vector POD of the non-affine remainder; every cluster, enlarged by the snapshots that
lie almost as close to it as to their own centre (``overlap``), gets its own vector basis
(boundary constraint modes + vector POD of the cluster; optional ECSW trained on the cluster).
Every local basis holds the constraint modes, so every rigid motion stays exact in each.

Online (:func:`simulate_local`), every ``check_every`` steps the expanded state ``q = T_k e`` is
classified; when another cluster is closer by the margin ``hysteresis``, the run switches:

* positions: ``e' = P'(q)``, the projection of the basis ``k'`` (boundary coordinates exact,
  interior ``M``-orthogonal): the closest state of the new span in the kinetic-energy norm;
* velocities: ``de' = P'(v)``, the same projection: the boundary velocities are carried
  exactly (so velocity constraints on boundary coordinates still hold) and the momentum along
  every interior column is exact, ``T_i'^T M T' de' = T_i'^T M v`` (no momentum along the new
  interior directions is lost or created); the kinetic energy left outside the span is
  reported.

Each switch is a :class:`Switch` record (time, bases, position and velocity residuals of the
transfer, kinetic energy lost). Integration restarts consistently (generalized-alpha computes
the accelerations anew).

Results: ``simulate_local(..., results="run.h5")`` (or :func:`write_local_results` after the
run) writes a results file in full coordinates (the layout of :mod:`ancflex.io.results`,
readable by ``read_results`` and ``ancflex info``) with the basis of every row under
``/reduction/basis`` and the switches as events of the run under ``/reduction/switches``
(:func:`ancflex.io.results.write_reduction_switches`).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .craig_bampton import ProjectionWarning, reduce
from .vector import VectorContext, VectorPOD, load_snapshot_sets, reduce_vector


@dataclass
class Switch:
    """A change of local basis during a run (an event of the results)."""

    t: float
    from_basis: int
    to_basis: int
    position_residual: float      # ||T' e' - q|| / ||q - q_ref||  (relative)
    velocity_residual: float      # ||T' de' - v|| / ||v||
    kinetic_energy_lost: float    # 1/2 v^T M v - 1/2 de'^T M' de'  [J]


class LocalBases:
    """``n_clusters`` vector bases from clustered snapshots and the rule that picks one.

    Parameters
    ----------
    model : Model
    snapshots : snapshot sets (arrays (n, ndof) or HDF5 files with dataset ``q``)
    n_clusters : int
    boundary, modes : as in :func:`~ancflex.reduction.vector.reduce_vector`
    n_vectors : int
        Vector POD vectors of every local basis.
    features : int
        Global vector POD coordinates used to cluster and classify.
    overlap : float
        A snapshot also joins cluster ``j`` when its distance to centre ``j`` is at most
        ``(1 + overlap)`` times the distance to its own centre.
    ecsw_tol : float, optional
        Train an ECSW sample per local basis on its cluster's snapshots (every second one).
    ecsw_level : ``"element"`` or ``"point"``
    """

    def __init__(self, model, snapshots, n_clusters: int, *, boundary=None, modes=0,
                 n_vectors: int = 36, features: int = 10, overlap: float = 0.2,
                 ecsw_tol: float | None = None, ecsw_level: str = "element", seed: int = 0):
        from scipy.cluster.vq import kmeans2
        if isinstance(n_clusters, bool) or int(n_clusters) < 1:
            raise InputError(f"LocalBases: n_clusters must be >= 1, got {n_clusters!r}")
        self.model = model
        sets = load_snapshot_sets(snapshots, model.ndof)
        Q = np.concatenate(sets, axis=0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ProjectionWarning)
            kron = reduce(model, boundary=boundary, modes=modes)
        ctx = VectorContext(kron)
        R = ctx.orthogonal_remainder(ctx.remainder(Q.T))
        lam, U = ctx.gram_pod(R)
        nf = min(int(features), U.shape[1])
        self._ctx = ctx
        self._F = U[:, :nf]                                   # feature directions (M-orthonormal)
        X = self.features(Q)
        rng = np.random.default_rng(seed)
        best = None
        for _ in range(5):                                    # k-means, best of 5 starts
            c, lab = kmeans2(X, int(n_clusters), minit="++", seed=rng)
            inertia = float(np.sum((X - c[lab]) ** 2))
            if best is None or inertia < best[0]:
                best = (inertia, c, lab)
        _, self.centers, labels = best
        D = np.linalg.norm(X[:, None, :] - self.centers[None], axis=2)
        own = D[np.arange(len(X)), labels]
        self.members = []
        self.bases = []
        for k in range(int(n_clusters)):
            sel = (labels == k) | (D[:, k] <= (1.0 + overlap) * own)
            self.members.append(np.flatnonzero(sel))
            if not sel.any():
                raise InputError(f"LocalBases: cluster {k} is empty; use fewer clusters")
            red = reduce_vector(model, boundary=boundary, modes=modes,
                                vector=[VectorPOD([Q[sel]], n_vectors=n_vectors)])
            if ecsw_tol is not None:
                red.hyper_reduce([red.project(Q[sel][::2])], tol=ecsw_tol, level=ecsw_level)
            self.bases.append(red)

    def features(self, Q: np.ndarray) -> np.ndarray:
        """Global POD coordinates of full states (n, ndof) -> (n, features)."""
        R = self._ctx.remainder(np.atleast_2d(Q).T)
        return (self._F.T @ (self._ctx.M @ R)).T

    def classify(self, q: np.ndarray) -> tuple[int, np.ndarray]:
        d = np.linalg.norm(self.centers - self.features(q[None])[0], axis=1)
        return int(np.argmin(d)), d


@dataclass
class LocalSolution:
    t: np.ndarray
    q: np.ndarray            # full coordinates T_k e
    v: np.ndarray
    basis: np.ndarray        # index of the local basis per step
    switches: list
    wall: float
    success: bool
    a: np.ndarray | None = None          # full accelerations T_k dde
    lam: np.ndarray | None = None        # multipliers (NaN-padded)
    energy: np.ndarray | None = None     # full energies at (T_k e, T_k de)
    h: np.ndarray | None = None          # step that led to each row
    n_newton: int = 0
    message: str = ""


def simulate_local(lb: LocalBases, t_span, h: float, *, check_every: int = 20,
                   hysteresis: float = 0.1, max_switches: int = 200, results=None,
                   **options) -> LocalSolution:
    """Integrate with the local bases of ``lb``, switching by state (see the module docstring).

    ``results``: a path; the run is written there by :func:`write_local_results` (full
    coordinates, the basis of every row, the switches under ``/reduction/switches``)."""
    import time

    from ..integrate import simulate
    t0, t_end = t_span
    m = lb.model
    M = m.mass()
    q, v = m.initial_state()
    k, _ = lb.classify(q)
    ts, qs, vs, ks, switches = [], [], [], [], []
    accs, lams, ens, hs = [], [], [], []
    n_newton = 0
    message = ""
    wall0 = time.perf_counter()
    success = True
    t = t0
    first = True
    while t < t_end - 1e-12:
        red = lb.bases[k]
        e, de = red.project(q), red.project(v)
        red._initial = (e, de)
        state = {"n": 0, "to": None}

        def cb(integ, red=red, state=state, k=k):
            state["n"] += 1
            if state["n"] % check_every or len(switches) >= max_switches:
                return False
            j, d = lb.classify(red.expand(integ.q))
            if j != k and d[j] < (1.0 - hysteresis) * d[k]:
                state["to"] = j
                return True
            return False

        sol = simulate(red, (t, t_end), h, callback=cb, progress=False, throw=False, **options)
        Qf, Vf = red.expand(sol.q), red.expand(sol.v)
        s0 = 0 if first else 1                  # the restart state repeats the last one
        ts.append(sol.t[s0:])
        qs.append(Qf[s0:])
        vs.append(Vf[s0:])
        ks.append(np.full(sol.t.size - s0, k))
        accs.append(red.expand(sol.a)[s0:])
        lams.append(sol.lam[s0:])
        ens.append(sol.energy[s0:] if sol.energy is not None
                   else np.full(sol.t.size - s0, np.nan))
        hs.append(sol.h[s0:])
        n_newton += int(sol.stats.get("n_newton", 0))
        message = sol.message
        first = False
        if not sol.success:
            success = False
            break
        t, q, v = float(sol.t[-1]), Qf[-1], Vf[-1]
        if state["to"] is None:
            break
        j = state["to"]
        new = lb.bases[j]
        e2, de2 = new.project(q), new.project(v)
        q2, v2 = new.expand(e2), new.expand(de2)
        ke_old = 0.5 * float(v @ (M @ v))
        ke_new = 0.5 * float(de2 @ (new.mass() @ de2))
        switches.append(Switch(t, k, j,
                               float(np.linalg.norm(q2 - q) / max(np.linalg.norm(q - m.reference_coordinates()), 1e-300)),
                               float(np.linalg.norm(v2 - v) / max(np.linalg.norm(v), 1e-300)),
                               ke_old - ke_new))
        k = j
    width = max(x.shape[1] for x in lams)
    lam = np.concatenate([np.pad(x, ((0, 0), (0, width - x.shape[1])), constant_values=np.nan)
                          for x in lams])
    ls = LocalSolution(np.concatenate(ts), np.concatenate(qs), np.concatenate(vs),
                       np.concatenate(ks), switches, time.perf_counter() - wall0, success,
                       a=np.concatenate(accs), lam=lam, energy=np.concatenate(ens),
                       h=np.concatenate(hs), n_newton=n_newton, message=message)
    if results is not None:
        write_local_results(results, lb, ls, metadata={"h": float(h), "check_every": int(check_every),
                                                       "hysteresis": float(hysteresis)})
    return ls


def write_local_results(path, lb: LocalBases, ls: LocalSolution, *, metadata: dict | None = None) -> None:
    """Write a local-basis run to the results file ``path``: every row in full coordinates
    (``/t, /q, /v, /a, /lam, /energy, /h`` as :class:`~ancflex.io.results.ResultsWriter`
    writes them, with the model description), the basis of every row (``/reduction/basis``)
    and the switches (``/reduction/switches``: time, from and to basis, position and
    velocity residual of the transfer, kinetic energy lost)."""
    from ..io.results import ResultsWriter, write_reduction_switches
    model = lb.model
    meta = {"method": "generalized-alpha, local reduced bases", "local_bases": len(lb.bases),
            "local_bases_ndof": np.array([b.ndof for b in lb.bases], dtype=np.int64),
            "t0": float(ls.t[0]), "t_end": float(ls.t[-1])}
    meta.update(metadata or {})
    with ResultsWriter(path, model=model) as w:
        w.begin(model.ndof, metadata=meta)
        n = ls.t.size
        lam = ls.lam if ls.lam is not None else np.zeros((n, 0))
        for i in range(n):
            li = lam[i]
            w.append(ls.t[i], ls.q[i], ls.v[i],
                     ls.a[i] if ls.a is not None else np.full(model.ndof, np.nan),
                     li[~np.isnan(li)],
                     energy=np.nan if ls.energy is None else float(ls.energy[i]),
                     h=np.nan if ls.h is None else float(ls.h[i]))
        w.finish(status=0 if ls.success else -1,
                 message=ls.message or ("end reached" if ls.success else "failed"),
                 stats={"n_steps": n - 1, "n_newton": ls.n_newton,
                        "n_switches": len(ls.switches), "wall_time": ls.wall})
    write_reduction_switches(path, ls.switches, basis=ls.basis)
