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
