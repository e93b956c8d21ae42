"""Quadratic manifolds over a vector basis (issue 8, item 3): ``q = T e + W k(xi)``.

Truths tested: every rigid motion stays exact (the quadratic term vanishes at zero elastic
coordinates, the constraint modes hold the affine fields); ``W = 0`` is the linear model; the
tangent ``P(e)`` is the derivative of the map (central differences of a quadratic map are
exact); the optimal projection inverts the map on the manifold; the least-squares fit recovers
a known manifold from states on it; the modal-derivative manifold removes the quadratic term
of the static interior force along it (its defining property).
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import ancflex
from ancflex.errors import DimensionError, InputError
from ancflex.reduction.manifold import (
    QuadraticFit,
    QuadraticManifold,
    fit_quadratic_manifold,
    modal_derivative_manifold,
    quadratic_features,
    quadratic_features_jacobian,
)
from ancflex.reduction.vector import reduce_vector

SEED = ["corner_00", "corner_11"]


def _plate(n=2):
    mesh = ancflex.rectangular_plate(0.3, 0.3, n, n)
    m = ancflex.Model()
    b = m.add_mesh(mesh, name="plate", thickness=0.01,
                   material=ancflex.Material(E=1e5, rho=7810.0, nu=0.3))
    m.fix(b.node_set("corner_00"))
    m.set_gravity([0.0, 0.0, -9.81])
    m.finalize()
    return m


@pytest.fixture(scope="module")
def linear():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return reduce_vector(_plate(2), boundary=SEED, modes=2)      # 24 boundary + 6 elastic


def _random_W(lin, rng, scale=1.0, orthogonal=False):
    n = lin.interior_columns.size
    W = rng.normal(size=(lin.model.ndof, n * (n + 1) // 2)) * scale
    W[lin.boundary_full_dofs] = 0.0
    if orthogonal:                     # M-orthogonal to the elastic columns (as a fitted W is)
        Ti = lin.T[:, lin.interior_columns]
        W -= Ti @ (Ti.T @ (lin._M_full @ W))
        W[lin.boundary_full_dofs] = 0.0
    return W


def _rigid(model, R, c):
    kinds = [k for ks in model.node_kinds for k in ks]
    q0 = model.reference_coordinates().reshape(-1, 3)
    shift = np.array([c if k == "r" else (0.0, 0.0, 0.0) for k in kinds])
    return (q0 @ R.T + shift).ravel()


def test_features_and_jacobian():
    rng = np.random.default_rng(0)
    xi = rng.normal(size=5)
    k = quadratic_features(xi)
    assert k.size == 15
    assert np.allclose(np.sort(k), np.sort(np.outer(xi, xi)[np.triu_indices(5)]))
    D = quadratic_features_jacobian(xi)
    h = 1e-6
    Dfd = np.stack([(quadratic_features(xi + h * np.eye(5)[c]) - quadratic_features(xi - h * np.eye(5)[c]))
                    / (2 * h) for c in range(5)], axis=1)
    assert np.allclose(D, Dfd, atol=1e-9)


def test_rigid_motion_exact(linear):
    rng = np.random.default_rng(1)
    man = QuadraticManifold(linear, _random_W(linear, rng, 10.0))
    for k in range(3):
        q = _rigid(linear.model, Rotation.random(random_state=k + 3).as_matrix(), rng.normal(size=3))
        e = man.project(q)                                    # optimal projection
        assert np.linalg.norm(e[man.elastic]) < 1e-10 * np.linalg.norm(e)
        assert np.linalg.norm(man.expand(e) - q) < 1e-10 * np.linalg.norm(q)
        e0 = np.zeros(man.ndof)                               # any boundary data with xi = 0
        e0[man.boundary] = q[linear.boundary_full_dofs]
        assert np.linalg.norm(man.expand(e0) - q) < 1e-10 * np.linalg.norm(q)


def test_zero_W_is_the_linear_model(linear):
    rng = np.random.default_rng(2)
    man = QuadraticManifold(linear, np.zeros((linear.model.ndof, linear.interior_columns.size * 7 // 2)))
    e = rng.normal(size=(4, man.ndof))
    assert np.array_equal(man.expand(e), linear.expand(e))
    assert np.array_equal(man.tangent(e[0]), linear.T)
    q = linear.model.reference_coordinates() + 0.01 * rng.normal(size=linear.model.ndof)
    assert np.allclose(man.project(q), linear.project(q), rtol=0, atol=1e-12)
    assert np.array_equal(man.project(q, method="linear"), linear.project(q))


def test_tangent_matches_finite_differences(linear):
    rng = np.random.default_rng(3)
    man = QuadraticManifold(linear, _random_W(linear, rng))
    e = rng.normal(size=man.ndof)
    P = man.tangent(e)
    h = 1e-3                                      # exact for a quadratic map up to round-off
    Pfd = np.stack([(man.expand(e + h * np.eye(man.ndof)[c]) - man.expand(e - h * np.eye(man.ndof)[c]))
                    / (2 * h) for c in range(man.ndof)], axis=1)
    assert np.linalg.norm(P - Pfd) < 1e-9 * np.linalg.norm(P)


def test_optimal_projection_inverts_the_map(linear):
    rng = np.random.default_rng(4)
    man = QuadraticManifold(linear, _random_W(linear, rng, 0.2))
    e = linear.project(linear.model.reference_coordinates())
    e[man.elastic] = 0.3 * rng.normal(size=man.n_elastic)
    assert np.allclose(man.project(man.expand(e)), e, rtol=0, atol=1e-9)


def test_fit_recovers_a_known_manifold(linear):
    rng = np.random.default_rng(5)
    W = _random_W(linear, rng, 0.5, orthogonal=True)
    true = QuadraticManifold(linear, W)
    E = np.tile(linear.project(linear.model.reference_coordinates()), (60, 1))
    E[:, true.elastic] = rng.normal(size=(60, true.n_elastic))
    E[:, true.boundary] += 0.1 * rng.normal(size=(60, true.boundary.size))
    Q = true.expand(E)
    fitted = fit_quadratic_manifold(linear, [Q[:30], Q[30:]], regularization=1e-14)
    assert np.linalg.norm(fitted.W - W) < 1e-6 * np.linalg.norm(W)
    # the fitted W is M-orthogonal to the elastic columns: linear coordinates are unchanged
    Ti = linear.T[:, linear.interior_columns]
    assert np.abs(Ti.T @ (linear._M_full @ fitted.W)).max() < 1e-10 * np.abs(fitted.W).max()
    # a strong regularisation shrinks W towards the linear model
    fit = QuadraticFit(linear, [Q])
    assert np.linalg.norm(fit.manifold(1e3).W) < 1e-2 * np.linalg.norm(W)


def test_modal_derivative_manifold_cancels_the_quadratic_force(linear):
    """Along ``q(s xi)`` the interior static force has no ``s^2`` term (the definition of the
    static modal derivatives); the linear span keeps it."""
    model = linear.model
    md = modal_derivative_manifold(linear)
    lin0 = QuadraticManifold(linear, np.zeros_like(md.W))
    rng = np.random.default_rng(6)
    e = linear.project(model.reference_coordinates())
    xi = rng.normal(size=md.n_elastic)
    xi *= 0.01 / np.abs(linear.T[:, md.elastic] @ xi).max()
    mask = np.ones(model.ndof, dtype=bool)
    mask[linear.boundary_full_dofs] = False

    def second_difference(man, s):
        f = []
        for c in (-s, 0.0, s):
            ee = e.copy()
            ee[man.elastic] += c * xi
            f.append(model.internal_force_and_tangent(man.expand(ee))[0][mask])
        return np.linalg.norm(f[0] + f[2] - 2 * f[1]) / s**2

    s = 1e-2
    assert second_difference(md, s) < 1e-3 * second_difference(lin0, s)


def test_bad_input(linear):
    n = linear.interior_columns.size * (linear.interior_columns.size + 1) // 2
    with pytest.raises(DimensionError, match="W must have shape"):
        QuadraticManifold(linear, np.zeros((linear.model.ndof, n + 1)))
    W = np.zeros((linear.model.ndof, n))
    W[linear.boundary_full_dofs[0], 0] = 1.0
    with pytest.raises(InputError, match="boundary"):
        QuadraticManifold(linear, W)
    with pytest.raises(InputError, match="regularization"):
        QuadraticFit(linear, [np.tile(linear.model.reference_coordinates(), (3, 1))]).manifold(0.0)
    with pytest.raises(InputError, match="method"):
        QuadraticManifold(linear, np.zeros((linear.model.ndof, n))).project(
            linear.model.reference_coordinates(), method="best")


# ------------------------------------------------------------------------------ online (stage 2)
def test_zero_W_run_equals_the_linear_reduced_run(linear):
    """With W = 0 the manifold step is the linear Galerkin model's generalized-alpha step."""
    from ancflex.integrate import simulate
    from ancflex.reduction.manifold import simulate_manifold
    man = QuadraticManifold(linear, np.zeros((linear.model.ndof, 21)))
    s = simulate_manifold(man, (0.0, 0.03), 1e-3, rho_inf=0.9, rtol=1e-12)
    r = simulate(linear, (0.0, 0.03), 1e-3, rho_inf=0.9, start="consistent", progress=False)
    assert s.success and s.e.shape == r.q.shape
    assert np.abs(s.e - r.q).max() < 1e-8 * np.abs(r.q).max()


@pytest.fixture(scope="module")
def fitted(linear):
    from ancflex.integrate import simulate
    Q = simulate(linear.model, (0.0, 0.1), 1e-3, rho_inf=0.9, progress=False).q
    return fit_quadratic_manifold(linear, [Q], regularization=1e-6)


def test_manifold_run_conserves_energy_to_second_order(fitted):
    """Undamped, rho_inf = 1: the energy error is the step's truncation error, O(h^2)."""
    from ancflex.reduction.manifold import simulate_manifold
    assert np.linalg.norm(fitted.W) > 0
    drift = []
    for h in (1e-3, 5e-4):
        s = simulate_manifold(fitted, (0.0, 0.06), h, rho_inf=1.0)
        assert s.success, s.message
        kin = max(fitted.model.energies(q, v)["kinetic"] for q, v in zip(s.q, s.v))
        drift.append(np.abs(s.energy - s.energy[0]).max() / kin)
    assert drift[0] < 1e-4
    assert drift[0] / drift[1] > 3.0                          # second order: ~4 per halving
    # the quadratic term is active: the run leaves the linear span
    e = s.e[-1]
    assert np.linalg.norm(fitted.expand(e) - fitted.linear.expand(e)) > 1e-6


def test_simulate_manifold_rejects_unsupported_constraints():
    """A fixed coordinate off the boundary cannot be held by the reduced coordinates."""
    from ancflex.reduction.manifold import simulate_manifold
    mesh = ancflex.rectangular_plate(0.3, 0.3, 2, 2)
    m = ancflex.Model()
    b = m.add_mesh(mesh, name="plate", thickness=0.01, material=ancflex.Material(E=1e5, rho=7810.0, nu=0.3))
    m.fix(b.node_set("corner_10"))
    m.finalize()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        lin = reduce_vector(m, boundary=SEED, modes=1)
    man = QuadraticManifold(lin, np.zeros((m.ndof, 6)))
    with pytest.raises(InputError, match="not boundary coordinates"):
        simulate_manifold(man, (0.0, 0.01), 1e-3)
    with pytest.raises(InputError, match="h > 0"):
        simulate_manifold(man, (0.0, 0.01), 0.0)
