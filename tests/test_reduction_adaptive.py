"""Reduced bases adapted during the run from the full residual (issue 8, item 3).

Truths tested: after any number of adaptations every rigid motion of the reference is still in
the basis (the boundary constraint modes are never touched) and the interior columns stay
M-orthonormal and zero on the boundary; a state transfer that only ADDS vectors is exact, one
that removes columns keeps the boundary exactly and the momentum along every new interior
column; a complete basis gives the full run; the adaptations are events in results.h5; bad
`[reduction] adapt` keys are rejected with a message naming the key.
"""
from __future__ import annotations

import h5py
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ancflex.errors import InputError, ScenarioError
from ancflex.integrate import simulate
from ancflex.integrate.base import State
from ancflex.reduction.adaptive import (
    AdaptiveBasis,
    new_direction,
    rebuild,
    simulate_adaptive,
    transfer,
)
from ancflex.reduction.vector import VectorPOD, VectorTangentModes, reduce_vector
from ancflex.scenarios import build_run, load_scenario

from .test_reduction_scenarios import falling_plate, invoke, write
from .test_reduction_vector import SEED, _plate


@pytest.fixture(scope="module")
def training():
    """A full 2x2 run of another plate (E x 0.8, tilted): the snapshot set."""
    m, _ = _plate(2, 0.8e5, 0.2)
    return [simulate(m, (0.0, 0.04), 1e-3, rho_inf=0.9, progress=False).q]


def _rigid(model, R, c):
    kinds = [k for ks in model.node_kinds for k in ks]
    q0 = model.reference_coordinates().reshape(-1, 3)
    shift = np.array([c if k == "r" else (0.0, 0.0, 0.0) for k in kinds])
    return (q0 @ R.T + shift).ravel()


@pytest.mark.parametrize("method, kw", [("residual", {}), ("residual", {"time_scale": 0.01}),
                                        ("newton", {"correct": "state"}),
                                        ("newton", {"correct": "position"}),
                                        ("indicator", {"correct": "state", "indicator_every": 2}),
                                        ("indicator", {"correct": "state", "indicator_every": 2,
                                                       "energy_tol": 0.05})])
def test_rigid_motion_exact_after_adaptations(training, method, kw):
    model, _ = _plate(2)
    red = reduce_vector(model, boundary=SEED, modes=2, vector=[VectorPOD(training, n_vectors=6)])
    n0 = red.ndof                                     # 24 boundary + 6 Kronecker + 6 POD
    ad = AdaptiveBasis(every=4, max_dof=n0 + 2, method=method, **kw)
    sol = simulate_adaptive(red, (0.0, 0.04), 1e-3, ad, rho_inf=0.9)
    assert sol.success and len(sol.adaptations) == 9
    fin = sol.reduced
    assert sum(a.n_added for a in sol.adaptations) >= 3     # the basis did change
    assert sum(a.n_removed for a in sol.adaptations) >= 1 and fin.ndof == n0 + 2
    # the boundary and Kronecker columns are untouched
    keep = [j for j, lab in enumerate(red.labels) if lab in ("boundary", "kron")]
    keep2 = [j for j, lab in enumerate(fin.labels) if lab in ("boundary", "kron")]
    assert np.array_equal(red.T[:, keep], fin.T[:, keep2])
    rng = np.random.default_rng(1)
    for k in range(3):
        q = _rigid(model, Rotation.random(random_state=k + 4).as_matrix(), rng.normal(size=3))
        assert fin.span_residual(q) < 1e-10
        assert np.abs(fin.internal_force(fin.project(q))).max() < 1e-10 * 1e5 * 0.01 * 0.3
    Ti = fin.T[:, fin.interior_columns]
    assert np.abs(Ti.T @ (model.mass() @ Ti) - np.eye(Ti.shape[1])).max() < 1e-10
    assert np.abs(Ti[fin.boundary_full_dofs]).max() == 0.0


def _state(red, rng):
    n = red.ndof
    return State(t=0.1, q=red.e_ref + 0.01 * rng.normal(size=n), v=rng.normal(size=n),
                 a=rng.normal(size=n), lam=np.zeros(3), extra={"acc": rng.normal(size=n)}, h=1e-3)


def test_transfer_adding_is_exact_and_removing_keeps_boundary_and_momentum(training):
    model, _ = _plate(2)
    red = reduce_vector(model, boundary=SEED, modes=2, vector=[VectorPOD(training, n_vectors=6)])
    rng = np.random.default_rng(0)
    st = _state(red, rng)
    # adding a direction: positions, velocities and both accelerations carry over exactly
    col, frac = new_direction(red, rng.normal(size=model.ndof))
    assert 0 < frac and col is not None
    big = rebuild(red, np.hstack([red.T, col[:, None]]), red.labels + ["adapt 1"])
    st2, info = transfer(red, big, st)
    for x, y in ((st.q, st2.q), (st.v, st2.v), (st.a, st2.a), (st.extra["acc"], st2.extra["acc"])):
        scale = np.abs(red.T).max() * np.abs(x).sum()         # round-off scale of T e
        assert np.abs(big.expand(y) - red.expand(x)).max() < 1e-13 * scale
    assert abs(st2.q[-1]) < 1e-12 * np.abs(st.q).sum() and info["position_residual"] < 1e-12
    assert abs(info["kinetic_energy_change"]) < 1e-12 * 0.5 * st.v @ red.mass() @ st.v
    # removing two POD columns: boundary exact, momentum along every new interior column exact
    drop = [j for j, lab in enumerate(big.labels) if lab.startswith("vpod")][:2]
    keep = np.setdiff1d(np.arange(big.ndof), drop)
    small = rebuild(big, big.T[:, keep], [big.labels[j] for j in keep])
    st3, info = transfer(big, small, st2)
    v, v3 = big.expand(st2.v), small.expand(st3.v)
    bd = small.boundary_full_dofs
    assert np.abs(v3[bd] - v[bd]).max() < 1e-13 and info["velocity_residual"] > 1e-6
    M = model.mass()
    Ti = small.T[:, small.interior_columns]
    assert np.abs(Ti.T @ (M @ (v3 - v))).max() < 1e-12 * np.abs(Ti.T @ (M @ v)).max()
    # the kinetic energy can only be lost (projection in the M inner product)
    assert info["kinetic_energy_change"] < 0


def test_complete_basis_adaptive_run_equals_full_run():
    model, _ = _plate(2)
    full = simulate(model, (0.0, 0.03), 1e-3, rho_inf=0.9, progress=False)
    red = reduce_vector(model, boundary=SEED, modes=0, vector=[VectorTangentModes(84)])
    assert red.ndof == model.ndof
    for method in ("residual", "newton"):
        sol = simulate_adaptive(red, (0.0, 0.03), 1e-3, AdaptiveBasis(every=3, max_dof=108,
                                                                      method=method), rho_inf=0.9)
        assert len(sol.adaptations) == 9
        assert all(a.n_added == 0 and a.n_removed == 0 for a in sol.adaptations)
        assert sol.t.shape == full.t.shape and np.abs(sol.t - full.t).max() < 1e-14
        assert np.abs(sol.q - full.q).max() / np.abs(full.q).max() < 1e-10


def test_adaptive_run_restarts_nothing_when_the_basis_does_not_change(training):
    """Segments continue the generalized-alpha state: with nothing added (rtol ~ 1) the
    adaptive run is the fixed run step for step."""
    model, _ = _plate(2)
    red = reduce_vector(model, boundary=SEED, modes=2, vector=[VectorPOD(training, n_vectors=6)])
    fixed = simulate(red, (0.0, 0.02), 1e-3, rho_inf=0.9, progress=False)
    sol = simulate_adaptive(red, (0.0, 0.02), 1e-3,
                            AdaptiveBasis(every=5, max_dof=red.ndof + 1, rtol=0.999999), rho_inf=0.9)
    assert all(a.n_added == 0 for a in sol.adaptations) and len(sol.adaptations) == 3
    assert np.abs(sol.q - red.expand(fixed.q)).max() < 1e-13


def test_bad_arguments():
    for kw, word in ((dict(every=0), "every"), (dict(method="x"), "method"),
                     (dict(max_dof=0), "max_dof"), (dict(time_scale=1.0, method="newton"), "time_scale"),
                     (dict(correct="state"), "correct"), (dict(method="newton", correct="yes"), "correct"), (dict(drop="all"), "drop"),
                     (dict(method="newton", stable_only=True), "stable_only"),
                     (dict(method="indicator", every=10, indicator_every=3), "indicator_every")):
        with pytest.raises(InputError, match=word):
            AdaptiveBasis(**kw)


ADAPT = """boundary = ["corner_00", "corner_11"]
modes = 1
basis = "vector"
indicator_every = 4
adapt = {{every = 4, max_dof = 36, method = "{method}"{extra}}}
[[reduction.vector]]
type = "pod"
snapshots = "{snap}"
n_vectors = 8
"""


@pytest.fixture(scope="module")
def snapshots(tmp_path_factory):
    d = tmp_path_factory.mktemp("full")
    p = write(d, falling_plate("0.02", reduced_example=False), "full.toml")
    invoke("run", p, "--out", d / "run", "--vtk-every", 0)
    return d / "run" / "results.h5"


def test_adaptations_are_events_in_results(tmp_path, snapshots):
    p = write(tmp_path, falling_plate("0.01", ADAPT.format(snap=snapshots, method="residual",
                                                           extra="")))
    out = invoke("run", p, "--out", tmp_path / "o", "--vtk-every", 0)
    assert "basis adaptations" in out and "error indicator" in out
    with h5py.File(tmp_path / "o" / "results.h5", "r") as f:
        g = f["reduction/adaptations"]
        t = g["t"][()]
        n_steps = f["t"].shape[0]
        assert f["q"].shape[1] == 108 and "reduced" not in f
        assert np.allclose(np.diff(f["t"][()]), f["t"][1] - f["t"][0])      # no repeated states
        h = f["t"][1] - f["t"][0]
        assert t.size == (n_steps - 1) // 4 - ((n_steps - 1) % 4 == 0)
        assert np.allclose(t, h * 4 * np.arange(1, t.size + 1))
        assert np.all(g["ndof_after"][()] <= 36) and g["n_added"][()].sum() >= 1
        assert g.attrs["method"] == "residual" and np.all(np.isfinite(g["residual"][()]))
        assert f["reduction/indicator/t"].shape[0] >= 3


@pytest.mark.parametrize("table, key", [
    ("adapt = {every = 0}\n", "reduction.adapt.every"),
    ('adapt = {methd = "residual"}\n', "reduction.adapt.methd"),
    ('adapt = {method = "static"}\n', "reduction.adapt.method"),
    ('adapt = {method = "newton", time_scale = 0.1}\n', "reduction.adapt.time_scale"),
    ('adapt = {correct = "state"}\n', "reduction.adapt.correct"),
    ("adapt = {correct = true}\n", "reduction.adapt.correct"),
    ("adapt = {max_dof = 10}\n", "reduction.adapt.max_dof"),
    ('adapt = {drop = "all"}\n', "reduction.adapt.drop"),
    ('adapt = {method = "newton", energy_tol = 0.01}\n', "reduction.adapt.energy_tol"),
    ('adapt = {method = "newton", stable_only = true}\n', "reduction.adapt.stable_only"),
    ("adapt = 3\n", "reduction.adapt"),
])
def test_bad_adapt_keys_are_named(tmp_path, table, key):
    p = write(tmp_path, falling_plate("0.01", 'boundary = ["corner_00", "corner_11"]\nmodes = 1\n'
                                      'basis = "vector"\n' + table))
    with pytest.raises(ScenarioError) as exc:
        run = build_run(load_scenario(p))
        from ancflex.scenarios.reduction import make_adaptive
        make_adaptive(load_scenario(p), run.system)
    assert key in str(exc.value)


def test_adapt_needs_a_vector_basis(tmp_path):
    p = write(tmp_path, falling_plate("0.01", 'boundary = ["corner_00", "corner_11"]\n'
                                      "adapt = {every = 4}\n"))
    with pytest.raises(ScenarioError, match=r"reduction\.adapt"):
        build_run(load_scenario(p))


def test_energy_guard_accepts_energy_neutral_and_rejects_energy_changing_corrections(training):
    from ancflex.reduction.adaptive import _energy_guard
    model, _ = _plate(2)
    red = reduce_vector(model, boundary=SEED, modes=2, vector=[VectorPOD(training, n_vectors=6)])
    st = State(t=0.0, q=red.e_ref.copy(), v=red.project(_rigid(model, np.eye(3), (0.0, 0.0, 1.0))
                                                        - model.reference_coordinates()),
               a=np.zeros(red.ndof), lam=np.zeros(3), extra={"acc": np.zeros(red.ndof)})
    kinetic = 0.5 * 7810.0 * 0.01 * 0.09 * 1.0            # 1 m/s rigid translation
    q0 = model.reference_coordinates()
    horizontal = _rigid(model, np.eye(3), (0.01, 0.02, 0.0)) - q0      # no work, no strain
    assert _energy_guard(red, st, {"dq": horizontal}, 1e-9) == 1.0
    dz = 0.6 * 0.01 * kinetic / (7810.0 * 0.01 * 0.09 * 9.81)         # 0.6 tol of KE in m g dz
    up = _rigid(model, np.eye(3), (0.0, 0.0, dz)) - q0
    assert _energy_guard(red, st, {"dq": up}, 0.01) == 1.0
    assert _energy_guard(red, st, {"dq": 2.5 * up}, 0.01) == 0.5        # 1.5 tol -> half: 0.75
    assert _energy_guard(red, st, {"dq": 10 * up}, 0.01) == 0.0


def test_stability_check_of_stable_only(training):
    """The tangent with the boundary held is positive definite at the flat reference and
    indefinite for a uniformly compressed plate (10 % in-plane: the membrane buckles)."""
    from ancflex.reduction.adaptive import _Adapter
    model, _ = _plate(2)
    red = reduce_vector(model, boundary=SEED, modes=2, vector=[VectorPOD(training, n_vectors=6)])
    ada = _Adapter(red, AdaptiveBasis(method="indicator", correct="state", stable_only=True))
    z = np.zeros(red.ndof)
    ref = State(t=0.0, q=red.e_ref.copy(), v=z, a=z, lam=np.zeros(3), extra={"acc": z})
    assert ada.stable(red, ref)
    comp = _rigid(model, 0.9 * np.eye(3), (0.0, 0.0, 0.0))     # affine: in the span exactly
    assert red.span_residual(comp) < 1e-10
    st = State(t=0.0, q=red.project(comp), v=z, a=z, lam=np.zeros(3), extra={"acc": z})
    assert not ada.stable(red, st)
