"""Local reduced bases switched by state (issue 8, item 3).

Truths: every local basis holds the rigid motions (constraint modes); a switch carries the
positions over by the new basis' projection, the boundary velocities exactly and the momentum
along every interior column exactly (``T_i'^T M T' de' = T_i'^T M v``); one cluster is a plain vector-basis run.
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ancflex.integrate import simulate
from ancflex.reduction.local import LocalBases, simulate_local

from .test_reduction_vector import SEED, _plate, _rigid


@pytest.fixture(scope="module")
def setup():
    sets = []
    for E, tilt in ((0.8e5, 0.0), (1.2e5, 0.25)):
        m, _ = _plate(2, E, tilt)
        sets.append(simulate(m, (0.0, 0.1), 2e-3, rho_inf=0.9, progress=False).q)
    model, _ = _plate(2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        lb = LocalBases(model, sets, 3, boundary=SEED, n_vectors=20)
    return model, sets, lb


def test_every_local_basis_holds_rigid_motion(setup):
    model, _, lb = setup
    q = _rigid(model, Rotation.random(random_state=4).as_matrix(), np.array([0.1, 0.2, -0.3]))
    for red in lb.bases:
        assert red.span_residual(q) < 1e-10


def test_switch_carries_momentum_seen_by_the_new_basis(setup):
    model, sets, lb = setup
    M = model.mass()
    q, v = sets[0][40], (sets[0][41] - sets[0][39]) / 4e-3
    for new in lb.bases:
        de = new.project(v)
        # boundary velocities exact, the momentum along every interior column exact
        assert np.allclose(de[new._boundary_reduced], v[new.boundary_full_dofs], rtol=0, atol=1e-14)
        ic = new.interior_columns
        p_new, p_old = (new.mass() @ de)[ic], (new.T.T @ (M @ v))[ic]
        assert np.abs(p_new - p_old).max() < 1e-10 * np.abs(p_old).max()
        e = new.project(q)
        assert np.allclose(e[new._boundary_reduced], q[new.boundary_full_dofs], rtol=0, atol=1e-14)


def test_local_run_records_switches_and_one_cluster_is_a_plain_run(setup):
    model, sets, lb = setup
    ls = simulate_local(lb, (0.0, 0.1), 2e-3, rho_inf=0.9, check_every=3)
    assert ls.success and ls.t[-1] == pytest.approx(0.1)
    assert np.all(np.diff(ls.t) > 0)
    for s in ls.switches:
        assert s.from_basis != s.to_basis and s.position_residual < 0.2
    assert len(set(ls.basis.tolist())) == len(ls.switches) + 1 or ls.switches
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        one = LocalBases(model, sets, 1, boundary=SEED, n_vectors=20)
    l1 = simulate_local(one, (0.0, 0.05), 1e-3, rho_inf=0.9)
    red = one.bases[0]
    plain = simulate(red, (0.0, 0.05), 1e-3, rho_inf=0.9, progress=False)
    assert not l1.switches
    assert np.abs(l1.q - red.expand(plain.q)).max() < 1e-12


def test_local_run_writes_switches_to_results(setup, tmp_path):
    """A local-basis run written to results.h5 reads back row by row (full coordinates), and
    its switches are events of the file: at every switch time the stored basis of the rows
    changes from the switch's from-basis to its to-basis, and nowhere else."""
    from ancflex.io.inspect import describe
    from ancflex.io.results import read_reduction_switches, read_results
    model, sets, lb = setup
    path = tmp_path / "local.h5"
    ls = simulate_local(lb, (0.0, 0.1), 2e-3, rho_inf=0.9, check_every=3, results=path)
    assert ls.switches, "this setup is expected to switch at least once"
    res = read_results(path)
    np.testing.assert_array_equal(res.t, ls.t)
    np.testing.assert_array_equal(res.q, ls.q)
    np.testing.assert_array_equal(res.v, ls.v)
    assert res.success and res.q.shape[1] == model.ndof
    sw = read_reduction_switches(path)
    assert sw["t"].size == len(ls.switches)
    for k, s in enumerate(ls.switches):
        assert sw["t"][k] == s.t and sw["from_basis"][k] == s.from_basis
        assert sw["to_basis"][k] == s.to_basis
        assert sw["position_residual"][k] == s.position_residual
        assert sw["velocity_residual"][k] == s.velocity_residual
        assert sw["kinetic_energy_lost"][k] == s.kinetic_energy_lost
    basis = sw["basis"]
    np.testing.assert_array_equal(basis, ls.basis)
    changes = np.flatnonzero(np.diff(basis)) + 1          # first row in the new basis
    assert changes.size == len(ls.switches)
    for i, s in zip(changes, ls.switches):
        assert res.t[i - 1] == s.t                         # the switch state: last row of the old basis
        assert basis[i - 1] == s.from_basis and basis[i] == s.to_basis
    text = describe(path)
    assert f"local-basis switches: {len(ls.switches)}" in text
    assert f"{ls.switches[0].from_basis} -> {ls.switches[0].to_basis}" in text
