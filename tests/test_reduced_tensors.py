"""Exact reduced tensors of the Green-Lagrange force (src/ancflex/reduction/tensors.py)."""
from __future__ import annotations

import numpy as np
import pytest

import ancflex
from ancflex.elements.cable import Cable, Section
from ancflex.mesh.base import ElementBlock, Mesh
from ancflex.reduction import FullOrderNonlinearForce, reduce
from ancflex.reduction.tensors import ReducedTensorForce, TensorMemoryError

from .conftest import random_rotation

RTOL = 1e-10


# ------------------------------------------------------------------------------ builders
def plate(n=2, *, E=1e5):
    model = ancflex.Model()
    body = model.add_mesh(ancflex.rectangular_plate(0.3, 0.3, n, n), name="plate",
                          material=ancflex.Material(E=E, rho=7810.0), thickness=0.01)
    model.fix(body.node_set("corner_00"))
    model.set_gravity([0.0, 0.0, -9.81])
    return model


def line_mesh(dim, L, nel, family="cable", kinds=("r", "r_x")):
    x = np.linspace(0.0, L, nel + 1)
    coords = np.zeros((nel + 1, len(kinds), dim))
    coords[:, 0, 0] = x
    for k, kind in enumerate(kinds[1:], start=1):
        coords[:, k, "xyz".index(kind[-1])] = 1.0
    elems = np.column_stack([np.arange(nel), np.arange(1, nel + 1)])
    sets = {"start": [0], "end": [nel], "middle": [nel // 2]}
    return Mesh(dim, kinds, coords, [ElementBlock(family, elems, kinds, np.full(nel, L / nel))], sets)


def cable(dim, mean=False, nel=6):
    model = ancflex.Model(dim)
    body = model.add_mesh(line_mesh(dim, 1.0, nel), name="cable",
                          material=ancflex.Material(E=2e7, rho=7800.0), section=Section.circle(0.01),
                          mean_axial_strain=mean)
    model.fix(body.node_set("start"))
    model.set_gravity([0.0, -9.81] if dim == 2 else [0.0, 0.0, -9.81])
    return model


def beam():
    kinds = ("r", "r_x", "r_y", "r_z")
    model = ancflex.Model(3)
    body = model.add_mesh(line_mesh(3, 1.0, 4, family="beam3d", kinds=kinds), name="beam",
                          material=ancflex.Material(E=2e7, rho=7800.0), section=Section.circle(0.01))
    model.fix(body.node_set("start"))
    return model


CASES = {
    "plate 2x2, 33 DOF": lambda: reduce(plate(2), boundary=["corner_00", "corner_11"], modes=3),
    "plate 4x4, 12 modes": lambda: reduce(plate(4), boundary=["corner_00", "corner_11"], modes=12),
    "cable 2D": lambda: reduce(cable(2), boundary=["start", "end"], modes=3),
    "cable 2D mean": lambda: reduce(cable(2, True), boundary=["start", "end"], modes=3),
    "cable 3D": lambda: reduce(cable(3), boundary=["start", "end"], modes=3),
    "cable 3D mean": lambda: reduce(cable(3, True), boundary=["start", "end"], modes=3),
    "beam3d": lambda: reduce(beam(), boundary=["start", "end"], modes=3),
}


def rotate(red, e, R, c):
    """Reduced coordinates of the full state ``T e`` rotated by ``R`` and translated by ``c``."""
    model = red.model
    Q = red.expand(e).reshape(-1, model.dim) @ R.T
    pos = [model.scalar_index(n, "r") for n in range(len(model.node_kinds))]
    Q[pos] += c
    q = Q.ravel()
    e2 = red.project(q)
    assert np.linalg.norm(red.expand(e2) - q) <= 1e-10 * np.linalg.norm(q)   # in the span
    return e2


def rel(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


def states(red, rng, n=3):
    """Random reduced states of moderate and large strain, some of them rotated."""
    scale = np.abs(red.e_ref).max()
    out = []
    for k in range(n):
        e = red.e_ref + (0.02, 0.1, 0.3)[k % 3] * scale * rng.standard_normal(red.ndof)
        out.append(e)
        out.append(rotate(red, e, random_rotation(rng, red.dim), rng.standard_normal(red.dim)))
    return out


# ------------------------------------------------------------------------------ exactness
@pytest.mark.parametrize("method", ["quartic", "gauss"])
@pytest.mark.parametrize("case", list(CASES))
def test_tensor_force_and_tangent_equal_projected_full(case, method, rng):
    red = CASES[case]()
    tf = ReducedTensorForce(red, method=method)
    assert not tf.fallback and tf.info[0]["method"] == method
    full = FullOrderNonlinearForce(red)
    for e in states(red, rng):
        q = red.expand(e)
        F, K = tf.force_and_tangent(e, q)
        Ff, Kf = full.force_and_tangent(e, q)
        assert rel(F, Ff) < RTOL
        assert rel(K, Kf) < RTOL
        assert rel(tf.force(e, q), Ff) < RTOL
        Un = sum(float(g.family.nonlinear_energy(q.reshape(-1, red.dim)[g.scalar_conn]).sum())
                 for g in red.model.groups)
        assert tf.energy(e) == pytest.approx(Un, rel=1e-10)
    assert tf.n_evaluations == 2 * len(states(red, np.random.default_rng(0)))


@pytest.mark.parametrize("case", ["plate 2x2, 33 DOF", "cable 3D mean", "beam3d"])
def test_tangent_is_the_derivative_of_the_force(case, rng):
    red = CASES[case]()
    tf = ReducedTensorForce(red)
    e = red.e_ref + 0.05 * np.abs(red.e_ref).max() * rng.standard_normal(red.ndof)
    _, K = tf.force_and_tangent(e)
    h = 1e-6 * np.abs(e).max()
    J = np.column_stack([(tf.force(e + h * u) - tf.force(e - h * u)) / (2 * h)
                         for u in np.eye(red.ndof)])
    assert np.abs(J - K).max() < 1e-6 * np.abs(K).max()
    np.testing.assert_allclose(K, K.T, atol=1e-13 * np.abs(K).max())


@pytest.mark.parametrize("case", list(CASES))
def test_rigid_motion_gives_zero_reduced_force(case, rng):
    red = CASES[case]()
    tf = ReducedTensorForce(red)
    _, K0 = tf.force_and_tangent(red.e_ref)
    for _ in range(3):
        e = rotate(red, red.e_ref, random_rotation(rng, red.dim), 10 * rng.standard_normal(red.dim))
        F, K = tf.force_and_tangent(e)
        # the terms that cancel are of the size |K0| |e|
        assert np.linalg.norm(F) < 1e-11 * np.linalg.norm(K0) * np.linalg.norm(e)
        assert tf.energy(e) < 1e-11 * np.linalg.norm(K0) * np.linalg.norm(e) ** 2
        # the tangent of a rotated stress-free state is the rotated reference tangent
        assert np.linalg.norm(K) == pytest.approx(np.linalg.norm(K0), rel=1e-9)


def test_auto_method_memory_limit_and_summary():
    red = CASES["plate 2x2, 33 DOF"]()
    tf = ReducedTensorForce(red)                       # auto: the quartic form is cheaper here
    assert tf.info[0]["method"] == "quartic" and tf.info[0]["nr"] == 11
    assert tf.nbytes == 8 * (11**3 * 12 // 2 + 11**2)     # 65 kB for the seed's 33 DOF
    assert "quartic" in tf.summary()
    # few integration points for a large nr (a 6-element cable, all modes): gauss
    red_all = reduce(cable(3), boundary=["start", "end"], modes="all")
    assert ReducedTensorForce(red_all).info[0]["method"] == "gauss"
    with pytest.raises(TensorMemoryError, match="max_bytes"):
        ReducedTensorForce(red, method="quartic", max_bytes=1e4)
    with pytest.raises(ValueError, match="method"):
        ReducedTensorForce(red, method="cubic")


def test_precompute_tensors_replaces_the_nonlinear_force(rng):
    red = CASES["plate 2x2, 33 DOF"]()
    e = red.e_ref + 0.05 * rng.standard_normal(red.ndof)
    f0, K0 = red.internal_force_and_tangent(e)
    assert isinstance(red.nonlinear, FullOrderNonlinearForce)
    red.precompute_tensors(method="gauss")
    assert isinstance(red.nonlinear, ReducedTensorForce)
    f1, K1 = red.internal_force_and_tangent(e)
    assert rel(f1, f0) < RTOL and rel(K1, K0) < RTOL
    assert rel(red.internal_force(e), f0) < RTOL


class _MyCable(Cable):
    """A subclass: it might change the energy, so it is evaluated in full."""


def test_fallback_groups_stay_exact(rng):
    """A family without a tensor form and a body kept in full coordinates: full evaluation."""
    import ancflex.model as am
    am.FAMILIES["_mycable"] = (__name__, "_MyCable")
    try:
        model = ancflex.Model(2)
        mat = ancflex.Material(E=2e7, rho=7800.0)
        a = model.add_mesh(line_mesh(2, 1.0, 4), name="a", material=mat, section=Section.circle(0.01))
        mesh = line_mesh(2, 1.0, 3)
        mesh.blocks[0].family = "_mycable"
        b = model.add_mesh(mesh, name="b", material=mat, section=Section.circle(0.01))
        c = model.add_mesh(line_mesh(2, 1.0, 3), name="c", material=mat, section=Section.circle(0.01))
        for body in (a, b, c):
            model.fix(body.node_set("start"))
        red = reduce(model, bodies={"a": {"boundary": ["start", "end"], "modes": 2},
                                    "b": {"boundary": ["start", "end"], "modes": 2}})
    finally:
        del am.FAMILIES["_mycable"]
    tf = ReducedTensorForce(red)
    assert [gi for gi, _ in tf.fallback] == [1, 2]
    assert "no tensor form" in tf.fallback[0][1] and "full coordinates" in tf.fallback[1][1]
    full = FullOrderNonlinearForce(red)
    for e in states(red, rng, 2):
        F, K = tf.force_and_tangent(e)
        Ff, Kf = full.force_and_tangent(e, red.expand(e))
        assert rel(F, Ff) < RTOL and rel(K, Kf) < RTOL
        assert rel(tf.force(e), Ff) < RTOL


# ------------------------------------------------------------------------------ dynamics
def test_dynamic_run_with_tensors_equals_run_without():
    from ancflex.integrate import simulate
    red = CASES["plate 2x2, 33 DOF"]()
    ref = simulate(red, (0.0, 0.1), 2e-3, rho_inf=0.9, progress=False)
    red.precompute_tensors()
    sol = simulate(red, (0.0, 0.1), 2e-3, rho_inf=0.9, progress=False)
    assert len(sol.t) == len(ref.t)
    assert abs(sol.stats["n_newton"] - ref.stats["n_newton"]) <= 2      # round-off at the tolerance
    P = np.array([red.node_positions(e) for e in sol.q])
    Pr = np.array([red.node_positions(e) for e in ref.q])
    P0 = red.model.node_positions(red.q_ref)
    # node positions: measured 1.6e-11 relative to the largest displacement (0.1 s, h = 2 ms)
    assert np.abs(P - Pr).max() < 1e-9 * np.abs(Pr - P0).max()


def test_dynamic_cable_run_with_tensors_equals_run_without():
    from ancflex.integrate import simulate
    red = reduce(cable(3, True), boundary=["start", "end"], modes=2)
    ref = simulate(red, (0.0, 0.1), 2e-3, rho_inf=0.9, progress=False)
    red.precompute_tensors()
    sol = simulate(red, (0.0, 0.1), 2e-3, rho_inf=0.9, progress=False)
    P = np.array([red.node_positions(e) for e in sol.q])
    Pr = np.array([red.node_positions(e) for e in ref.q])
    assert np.abs(P - Pr).max() < 1e-9 * np.abs(Pr - Pr[0]).max()


@pytest.mark.parametrize("method", ["quartic", "gauss"])
@pytest.mark.parametrize("case", ["plate 2x2, 33 DOF", "cable 2D", "cable 3D mean", "beam3d"])
def test_compiled_kernel_equals_numpy_tensors(case, method, rng):
    """The compiled tensor kernel (integrator path) gives the force, the symmetrised tangent
    and the energy of the NumPy tensors, in 2 and 3 dimensions, for both storage forms."""
    pytest.importorskip("numba")
    from numba import njit

    from ancflex.reduction._tensors_compiled import (
        tensor_arrays,
        tensor_energy,
        tensor_force_tangent,
    )

    @njit
    def force_tangent(e, ten, F, Ab, bw):
        return tensor_force_tangent(e, ten, F, Ab, bw, 1.0, True)

    red = CASES[case]()
    tf = ReducedTensorForce(red, method=method)
    ten = tensor_arrays(tf)
    n = red.ndof
    for e in states(red, rng, n=2):
        F0, K0 = tf.force_and_tangent(e, red.expand(e))
        F, Ab = np.zeros(n), np.zeros((n, 2 * n - 1))
        U = force_tangent(e, ten, F, Ab, n - 1)
        K = np.array([Ab[i, n - 1 - i:2 * n - 1 - i] for i in range(n)])
        assert rel(F, F0) < 1e-12
        assert rel(K, 0.5 * (K0 + K0.T)) < 1e-12
        assert np.array_equal(K, K.T)
        assert U == pytest.approx(tf.energy(e), rel=1e-11)
        assert tensor_energy(e, ten) == pytest.approx(tf.energy(e), rel=1e-11)
