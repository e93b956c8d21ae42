"""Vector (non-Kronecker) reduced bases and ECSW hyper-reduction (issue 8).

Truths tested: every rigid motion of the reference lies in every vector basis (the boundary
constraint modes hold the affine fields); a complete basis reproduces the full run; ECSW with
every element at weight 1 is the exact Galerkin projection; an undamped ECSW model integrated
with rho_inf = 1 conserves energy (the sampled force is the gradient of a weighted energy).
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import ancflex
from ancflex.integrate import simulate
from ancflex.reduction import reduce
from ancflex.reduction.ecsw import ECSWForce, greedy_nnls, train_ecsw
from ancflex.reduction.vector import (
    NonlinearRitz,
    VectorPOD,
    VectorTangentModes,
    load_snapshot_sets,
    reduce_vector,
    save_snapshot_set,
)

SEED = ["corner_00", "corner_11"]


def _plate(n=2, E=1e5, tilt=0.0):
    mesh = ancflex.rectangular_plate(0.3, 0.3, n, n, e1=(np.cos(tilt), 0.0, np.sin(tilt)))
    m = ancflex.Model()
    b = m.add_mesh(mesh, name="plate", thickness=0.01,
                   material=ancflex.Material(E=E, rho=7810.0, nu=0.3))
    m.fix(b.node_set("corner_00"))
    m.set_gravity([0.0, 0.0, -9.81])
    m.finalize()
    return m, b


@pytest.fixture(scope="module")
def training():
    """Full 2x2 runs of two other plates (E varied, tilted): the snapshot sets."""
    out = []
    for E, tilt in ((0.8e5, 0.0), (1.2e5, 0.25)):
        m, _ = _plate(2, E, tilt)
        out.append(simulate(m, (0.0, 0.06), 1e-3, rho_inf=0.9, progress=False).q)
    return out


def _rigid(model, R, c):
    kinds = [k for ks in model.node_kinds for k in ks]
    q0 = model.reference_coordinates().reshape(-1, 3)
    shift = np.array([c if k == "r" else (0.0, 0.0, 0.0) for k in kinds])
    return (q0 @ R.T + shift).ravel()


def _bases(model, training):
    return {
        "boundary only": dict(modes=0),
        "vector POD": dict(modes=0, vector=[VectorPOD(training, n_vectors=12)]),
        "tangent modes": dict(modes=2, vector=[VectorTangentModes(4, states=training[0][-1:])]),
        "nonlinear Ritz": dict(modes=0, vector=[NonlinearRitz(scales=(0.5, 1.0))]),
        "all": dict(modes=3, vector=[VectorPOD(training, energy=0.9999), VectorTangentModes(3),
                                      NonlinearRitz(scales=(1.0,))]),
    }


def test_rigid_motion_in_every_vector_basis(training):
    model, _ = _plate(2)
    rng = np.random.default_rng(3)
    for name, kw in _bases(model, training).items():
        red = reduce_vector(model, boundary=SEED, **kw)
        for k in range(3):
            R = Rotation.random(random_state=k + 10).as_matrix()
            q = _rigid(model, R, rng.normal(size=3))
            assert red.span_residual(q) < 1e-10, name
            e = red.project(q)
            # the reduced elastic force of a rigid motion vanishes
            f = red.internal_force(e)
            # scale of the cancelling membrane terms: E h L (a unit strain over the plate)
            assert np.abs(f).max() < 1e-10 * 1e5 * 0.01 * 0.3, name


def test_vector_basis_is_m_orthonormal_and_zero_on_boundary(training):
    model, _ = _plate(2)
    red = reduce_vector(model, boundary=SEED, **_bases(model, training)["all"])
    Ti = red.T[:, red.interior_columns]
    G = Ti.T @ (model.mass() @ Ti)
    assert np.abs(G - np.eye(G.shape[0])).max() < 1e-10
    assert np.abs(Ti[red.boundary_full_dofs]).max() == 0.0
    assert red.ndof == 24 + Ti.shape[1]


def test_complete_vector_basis_equals_full_run():
    model, _ = _plate(2)
    full = simulate(model, (0.0, 0.03), 1e-3, rho_inf=0.9, progress=False)
    # boundary + vector tangent modes of every interior coordinate: a complete basis
    red = reduce_vector(model, boundary=SEED, modes=0, vector=[VectorTangentModes(84)])
    assert red.ndof == model.ndof
    sol = simulate(red, (0.0, 0.03), 1e-3, rho_inf=0.9, progress=False)
    err = np.abs(red.expand(sol.q) - full.q).max() / np.abs(full.q).max()
    assert err < 1e-10


def test_seed_kronecker_model_unchanged():
    model, _ = _plate(2)
    assert reduce(model, boundary=SEED, modes=3).ndof == 33
    red = reduce_vector(model, boundary=SEED, modes=3)
    assert red.ndof == 33                       # the same span, as a dense vector basis
    kron = reduce(model, boundary=SEED, modes=3)
    assert np.abs(red.T - kron.T.toarray()).max() < 1e-14


def test_snapshot_sets_hdf5_roundtrip(tmp_path, training):
    p = save_snapshot_set(tmp_path / "s.h5", training[0], attrs={"E": 0.8e5})
    (Q,) = load_snapshot_sets([p], training[0].shape[1])
    assert np.array_equal(Q, training[0])
    model, _ = _plate(2)
    a = reduce_vector(model, boundary=SEED, modes=0, vector=[VectorPOD([p, training[1]], n_vectors=8)])
    b = reduce_vector(model, boundary=SEED, modes=0, vector=[VectorPOD(training, n_vectors=8)])
    assert np.abs(a.T - b.T).max() < 1e-9
    with pytest.raises(ancflex.errors.DimensionError):
        load_snapshot_sets([p], 300)


def test_pod_of_a_run_reproduces_its_states(training):
    model, _ = _plate(2, 0.8e5)
    red = reduce_vector(model, boundary=SEED, modes=0, vector=[VectorPOD(training[:1], energy=1.0)])
    res = max(red.span_residual(q) for q in training[0][::5])
    assert res < 1e-6


def test_ecsw_all_elements_equals_projection(training):
    model, _ = _plate(3)
    red = reduce_vector(model, boundary=SEED, modes=3, vector=[NonlinearRitz(scales=(1.0,))])
    rng = np.random.default_rng(0)
    ec = ECSWForce.all_elements(red)
    for _ in range(3):
        e = red.e_ref + 0.05 * rng.standard_normal(red.ndof)
        F0, K0 = red.nonlinear.force_and_tangent(e, red.expand(e))
        F1, K1 = ec.force_and_tangent(e)
        assert np.abs(F1 - F0).max() <= 1e-12 * np.abs(F0).max()
        assert np.abs(K1 - K0).max() <= 1e-12 * np.abs(K0).max()
        assert np.abs(ec.force(e) - F0).max() <= 1e-12 * np.abs(F0).max()
        assert abs(ec.energy(e) - red.nonlinear.energy(e)) <= 1e-12 * abs(red.nonlinear.energy(e))


def test_greedy_nnls_recovers_a_sparse_nonnegative_combination():
    rng = np.random.default_rng(1)
    C = rng.random((200, 40))
    w0 = np.zeros(40)
    w0[[3, 17, 29]] = [0.5, 2.0, 1.0]
    w, res = greedy_nnls(C, C @ w0, 1e-10)
    assert res < 1e-10 and np.all(w >= 0)
    assert np.abs(C @ w - C @ w0).max() < 1e-8


def test_ecsw_energy_conserved_undamped():
    model, _ = _plate(3)
    train = simulate(model, (0.0, 0.08), 1e-3, rho_inf=0.9, progress=False).q
    red = reduce_vector(model, boundary=SEED, modes=0, vector=[VectorPOD([train], n_vectors=20)])
    ec = red.hyper_reduce([train], tol=1e-2)
    assert 0 < ec.n_sampled < ec.n_elements            # a real sample
    sol = simulate(red, (0.0, 0.1), 2.5e-4, rho_inf=1.0, progress=False)
    E = sol.energy
    v = sol.v
    kin = 0.5 * np.einsum("ni,ij,nj->n", v, red.mass(), v)
    assert np.abs(E - E[0]).max() < 1e-4 * kin.max()


def test_ecsw_training_errors():
    model, _ = _plate(2)
    red = reduce_vector(model, boundary=SEED, modes=1)
    with pytest.raises(ancflex.errors.InputError):
        train_ecsw(red, [model.reference_coordinates()[None]], tol=2.0)
    with pytest.raises(ancflex.errors.InputError):
        red.precompute_tensors()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ECSWForce.all_elements(red)


def test_point_ecsw_all_points_equals_projection_and_conserves_energy():
    from ancflex.reduction.ecsw import PointECSWForce
    model, _ = _plate(3)
    train = simulate(model, (0.0, 0.08), 1e-3, rho_inf=0.9, progress=False).q
    red = reduce_vector(model, boundary=SEED, modes=2, vector=[VectorPOD([train], n_vectors=16)])
    pe = PointECSWForce.all_points(red)
    assert pe.n_sampled == 9 * 49
    rng = np.random.default_rng(5)
    for _ in range(2):
        e = red.e_ref + 0.05 * rng.standard_normal(red.ndof)
        F0, K0 = red.nonlinear.force_and_tangent(e, red.expand(e))
        F1, K1 = pe.force_and_tangent(e)
        assert np.abs(F1 - F0).max() <= 1e-12 * np.abs(F0).max()
        assert np.abs(K1 - K0).max() <= 1e-12 * np.abs(K0).max()
        assert abs(pe.energy(e) - red.nonlinear.energy(e)) <= 1e-12 * abs(red.nonlinear.energy(e))
    ec = red.hyper_reduce([train], tol=1e-2, level="point")
    assert 0 < ec.n_sampled < 9 * 49
    sol = simulate(red, (0.0, 0.1), 2.5e-4, rho_inf=1.0, progress=False)
    kin = 0.5 * np.einsum("ni,ij,nj->n", sol.v, red.mass(), sol.v)
    assert np.abs(sol.energy - sol.energy[0]).max() < 1e-4 * kin.max()
