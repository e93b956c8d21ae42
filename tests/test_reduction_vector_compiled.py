"""The compiled integrator path of a vector-basis reduced model with Gauss-point ECSW.

The compiled point kernel (ancflex.reduction._tensors_compiled, kind 2) evaluates the same
sampled membrane force, exact tangent and energy as PointECSWForce, so the compiled and the
Python integrator take the same Newton iterations, tangents and factorisations and their
trajectories differ only by round-off.  A vector model with another nonlinear force (the
full projection, element ECSW) keeps the Python path and says why.
"""
from __future__ import annotations

import logging
import warnings

import numpy as np
import pytest

import ancflex
from ancflex.errors import InputError
from ancflex.integrate import GeneralizedAlpha, simulate
from ancflex.reduction.vector import VectorPOD, reduce_vector

pytest.importorskip("numba")

SEED = ["corner_00", "corner_11"]
COUNTERS = ("n_steps", "n_newton", "n_jac", "n_factorizations", "n_rejected", "n_force")


def _plate(n=2, E=1e5, tilt=0.0, rayleigh=None):
    mesh = ancflex.rectangular_plate(0.3, 0.3, n, n, e1=(np.cos(tilt), 0.0, np.sin(tilt)))
    m = ancflex.Model()
    b = m.add_mesh(mesh, name="plate", thickness=0.01,
                   material=ancflex.Material(E=E, rho=7810.0, nu=0.3))
    m.fix(b.node_set("corner_00"))
    m.set_gravity([0.0, 0.0, -9.81])
    if rayleigh is not None:
        m.rayleigh = rayleigh
    m.finalize()
    return m, b


@pytest.fixture(scope="module")
def train():
    m, _ = _plate(2, 0.8e5, 0.2)
    return simulate(m, (0.0, 0.06), 1e-3, rho_inf=0.9, progress=False).q


def _reduced(train, level="point", **kw):
    model, _ = _plate(2, **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        red = reduce_vector(model, boundary=SEED, modes=2, vector=[VectorPOD([train], n_vectors=12)])
    red.hyper_reduce([train], tol=1e-2, level=level)
    return red


def _same(py, co, red, rtol=1e-11):
    assert py.stats["compiled"] is False and co.stats["compiled"] is True
    for k in COUNTERS:
        assert py.stats[k] == co.stats[k], k
    np.testing.assert_array_equal(py.t, co.t)
    err = np.max(np.abs(py.q - co.q)) / np.max(np.abs(py.q))
    assert err <= rtol, err
    M = red.mass()
    T_max = max(0.5 * v @ M @ v for v in py.v)
    np.testing.assert_allclose(co.energy, py.energy, rtol=0, atol=1e-10 * T_max)


def test_point_kernel_equals_python_force_tangent_energy(train):
    from numba import njit

    from ancflex.integrate import _compiled as C
    from ancflex.reduction._tensors_compiled import tensor_energy, tensor_force_tangent

    @njit
    def force_tangent(e, ten, F, Ab, bw):
        return tensor_force_tangent(e, ten, F, Ab, bw, 1.0, True)

    red = _reduced(train)
    desc = C.describe(red)
    assert not isinstance(desc, str), desc
    ec = red.nonlinear
    n = red.ndof
    rng = np.random.default_rng(3)
    for _ in range(2):
        e = red.e_ref + 0.05 * rng.standard_normal(n)
        F0, K0 = ec.force_and_tangent(e)
        F, Ab = np.zeros(n), np.zeros((n, 2 * n - 1))
        U = force_tangent(e, desc.ten, F, Ab, n - 1)
        K = np.array([Ab[i, n - 1 - i:2 * n - 1 - i] for i in range(n)])
        U0 = ec.energy(e)
        assert np.abs(F - F0).max() <= 1e-12 * np.abs(F0).max()
        assert np.abs(K - K0).max() <= 1e-12 * np.abs(K0).max()
        assert abs(U - U0) <= 1e-12 * abs(U0)
        assert abs(tensor_energy(e, desc.ten) - U0) <= 1e-12 * abs(U0)


@pytest.mark.parametrize("modes", [0, 1, 3])
def test_point_kernel_column_split(train, modes):
    """The kernel splits the basis into Kronecker triples (boundary constraint modes and
    Kronecker modes: one scalar field per direction) and general columns; with an odd
    number of scalars and without Kronecker modes the force, tangent and energy are still
    those of the Python ECSW force, and the split finds every Kronecker column."""
    from numba import njit

    from ancflex.integrate import _compiled as C
    from ancflex.reduction._tensors_compiled import _split_columns, tensor_force_tangent

    @njit
    def force_tangent(e, ten, F, Ab, bw):
        return tensor_force_tangent(e, ten, F, Ab, bw, 1.0, True)

    model, _ = _plate(2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        red = reduce_vector(model, boundary=SEED, modes=modes,
                            vector=[VectorPOD([train], n_vectors=9)])
    red.hyper_reduce([train], tol=1e-2, level="point")
    ec = red.nonlinear
    scols, vcols = _split_columns(ec.points.A)
    # 2 boundary nodes x 4 scalar kinds + the Kronecker modes, each copied to x, y, z
    assert scols.shape == (8 + modes, 3)
    assert vcols.size == 9
    assert np.array_equal(np.sort(np.concatenate([scols.ravel(), vcols])), np.arange(red.ndof))
    desc = C.describe(red)
    n = red.ndof
    e = red.e_ref + 0.05 * np.random.default_rng(5).standard_normal(n)
    F0, K0 = ec.force_and_tangent(e)
    F, Ab = np.zeros(n), np.zeros((n, 2 * n - 1))
    U = force_tangent(e, desc.ten, F, Ab, n - 1)
    K = np.array([Ab[i, n - 1 - i:2 * n - 1 - i] for i in range(n)])
    assert np.abs(F - F0).max() <= 1e-12 * np.abs(F0).max()
    assert np.abs(K - K0).max() <= 1e-12 * np.abs(K0).max()
    assert abs(U - ec.energy(e)) <= 1e-12 * abs(ec.energy(e))


@pytest.mark.parametrize("newton", ["modified", "full"])
def test_point_ecsw_falling_plate_same_trajectory(train, newton):
    runs = []
    for compiled in (False, True):
        red = _reduced(train)
        runs.append(simulate(red, (0.0, 0.05), 5e-4, rho_inf=0.9, newton=newton,
                             progress=False, compiled=compiled))
    _same(*runs, red)


def test_point_ecsw_with_rayleigh_damping_same_trajectory(train):
    runs = []
    for compiled in (False, True):
        red = _reduced(train, rayleigh=(2.0, 1e-3))
        runs.append(simulate(red, (0.0, 0.03), 5e-4, rho_inf=1.0, progress=False,
                             compiled=compiled))
    _same(*runs, red)


def test_other_vector_forces_keep_the_python_path(train, caplog):
    red = _reduced(train, level="element")
    with caplog.at_level(logging.DEBUG, logger="ancflex.integrate"):
        integ = GeneralizedAlpha(red, 0.0, 1e-3, 1e-3)
    assert integ.stats["compiled"] is False
    assert "Python path" in caplog.text and "ECSWForce" in caplog.text
    with pytest.raises(InputError, match="level='point'"):
        GeneralizedAlpha(red, 0.0, 1e-3, 1e-3, compiled=True)
    from ancflex.reduction.vector import VectorProjectedForce
    red.nonlinear = VectorProjectedForce(red)
    with pytest.raises(InputError, match="VectorProjectedForce"):
        GeneralizedAlpha(red, 0.0, 1e-3, 1e-3, compiled=True)


@pytest.mark.parametrize("n, bw", [(33, 32), (40, 7), (1, 0)])
def test_symmetric_band_factorisation_equals_lu(n, bw):
    """The LDL^T used for the symmetric iteration matrices of reduced models gives the
    factors of the band LU (U = D L^T in the same storage) and solves A x = b."""
    from numba import njit

    from ancflex.integrate import _compiled as C

    @njit
    def factor(L, bw, sym):
        return C._band_ldlt(L, bw) if sym else C._band_lu(L, bw)

    @njit
    def solve(L, bw, b):
        C._band_solve(L, bw, b)

    rng = np.random.default_rng(n + bw)
    A = np.zeros((n, n))
    for i in range(n):
        for j in range(max(0, i - bw), i + 1):
            A[i, j] = A[j, i] = rng.standard_normal()
    A += (2.0 * bw + 2.0) * np.eye(n)          # pivots away from zero (no pivoting)
    Ab = np.zeros((n, 2 * bw + 1))
    for i in range(n):
        for j in range(max(0, i - bw), min(n, i + bw + 1)):
            Ab[i, bw + j - i] = A[i, j]
    L1, L2 = Ab.copy(), Ab.copy()
    r1, r2 = factor(L1, bw, False), factor(L2, bw, True)
    assert r2 == pytest.approx(r1, rel=1e-13)
    assert np.abs(L1 - L2).max() <= 1e-13 * np.abs(L1).max()
    b = rng.standard_normal(n)
    x = b.copy()
    solve(L2, bw, x)
    assert np.abs(A @ x - b).max() <= 1e-12 * np.abs(b).max()
