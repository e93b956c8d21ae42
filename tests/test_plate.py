"""Invariants and analytic checks of the 48-DOF bicubic ANCF plate."""
import numpy as np
import pytest

from ancflex import Material, Model, rectangular_plate, solve_static
from ancflex.elements.plate import Plate
from ancflex.errors import InputError

from .conftest import random_rotation

MAT = Material(E=1e5, rho=7810.0, nu=0.3)


def plate_model(nx=3, ny=2, Lx=0.3, Ly=0.2, mat=MAT, h=0.01, **kw):
    m = Model(3)
    body = m.add_mesh(rectangular_plate(Lx, Ly, nx, ny), material=mat, thickness=h, **kw)
    return m, body


def rigidly_moved(m, R, c):
    """q of the reference moved rigidly: positions R X + c, gradients R g."""
    Q = m.reference_coordinates().reshape(m.nscalar, 3) @ R.T
    for n, kinds in enumerate(m.node_kinds):
        Q[m.scalar_index(n, "r")] += c
    return Q.ravel()


def test_rigid_motion_gives_zero_elastic_force(rng):
    m, _ = plate_model()
    for _ in range(3):
        q = rigidly_moved(m, random_rotation(rng), rng.standard_normal(3))
        f = m.internal_force(q)
        scale = np.abs(m.internal_force(m.reference_coordinates() + 0.01 * rng.standard_normal(m.ndof))).max()
        assert np.abs(f).max() < 1e-10 * scale


def test_affine_fields_have_zero_bending_energy(rng):
    m, _ = plate_model()
    m.finalize()
    # an arbitrary affine map per component: r = A X + c, gradients A e_x, A e_y, r_xy = 0
    A = rng.standard_normal((3, 3))
    Q = m.reference_coordinates().reshape(m.nscalar, 3) @ A.T
    for n in range(len(m.node_kinds)):
        Q[m.scalar_index(n, "r")] += rng.standard_normal(3) * 0 + 1.0
    q = Q.ravel()
    Kc = m.constant_stiffness()
    assert np.abs(Kc @ q).max() < 1e-12 * abs(Kc).max() * np.abs(q).max()
    # K_c is symmetric positive semi-definite with exactly the 3 affine fields per component null
    k = m.k_scalar.toarray()
    assert np.allclose(k, k.T, atol=1e-14 * np.abs(k).max())
    ev = np.linalg.eigvalsh(k)
    assert ev[0] > -1e-12 * ev[-1]
    assert np.sum(ev < 1e-10 * ev[-1]) == 3


def test_mass_symmetric_positive_definite_and_total_mass():
    m, _ = plate_model()
    M = m.mass().toarray()
    assert np.allclose(M, M.T, atol=1e-15 * np.abs(M).max())
    assert np.linalg.eigvalsh(M)[0] > 0
    # a uniform translation has kinetic energy of the whole plate mass
    v = np.zeros(m.ndof)
    v[m.dofs(np.arange(len(m.node_kinds)), ("r",), [2])] = 1.0
    assert v @ M @ v == pytest.approx(7810.0 * 0.01 * 0.3 * 0.2, rel=1e-12)


def test_tangent_and_force_match_finite_differences(rng):
    m, _ = plate_model(2, 2)
    q = m.reference_coordinates() + 0.02 * rng.standard_normal(m.ndof)
    f, K = m.internal_force_and_tangent(q)
    K = K.toarray()
    eps = 1e-6
    cols = rng.choice(m.ndof, 12, replace=False)
    for j in cols:
        d = np.zeros(m.ndof)
        d[j] = eps
        fd = (m.internal_force(q + d) - m.internal_force(q - d)) / (2 * eps)
        assert np.abs(fd - K[:, j]).max() < 1e-6 * np.abs(K).max()
        e = lambda x: m.energies(x, np.zeros(m.ndof))["elastic"]
        assert (e(q + d) - e(q - d)) / (2 * eps) == pytest.approx(f[j], abs=1e-6 * np.abs(f).max())
    assert np.allclose(K, K.T, atol=1e-9 * np.abs(K).max())


def test_membrane_patch_uniform_stretch_gives_exact_green_lagrange_stress(rng):
    """r = diag(lx, ly, 1) X: interior nodes carry no force, each edge carries P = F S exactly."""
    Lx, Ly, h = 0.3, 0.2, 0.01
    m, body = plate_model(3, 2, Lx, Ly, h=h)
    lx, ly = 1.3, 0.9
    F = np.diag([lx, ly, 1.0])
    R = random_rotation(rng)
    q = (m.reference_coordinates().reshape(m.nscalar, 3) @ (R @ F).T).ravel()
    f = m.internal_force(q).reshape(m.nscalar, 3) @ R     # back to the plate frame
    E, nu = MAT.E, MAT.nu
    Exx, Eyy = 0.5 * (lx**2 - 1), 0.5 * (ly**2 - 1)
    Sxx = E * h / (1 - nu**2) * (Exx + nu * Eyy)
    Syy = E * h / (1 - nu**2) * (Eyy + nu * Exx)
    rs = [m.scalar_index(n, "r") for n in range(len(m.node_kinds))]
    interior = np.setdiff1d(np.arange(len(m.node_kinds)), body.node_set("boundary"))
    scale = Sxx * Ly
    assert np.abs(f[[rs[n] for n in interior]]).max() < 1e-12 * scale
    right = [rs[n] for n in body.node_set("edge_x1")]
    top = [rs[n] for n in body.node_set("edge_y1")]
    assert f[right, 0].sum() == pytest.approx(lx * Sxx * Ly, rel=1e-12)
    assert f[top, 1].sum() == pytest.approx(ly * Syy * Lx, rel=1e-12)
    assert np.abs(f[:, 2]).max() < 1e-12 * scale


def test_strip_rolls_into_a_circle_under_end_moment():
    """A strip (nu = 0) under M = 2 pi D b / L rolls up; the tip returns to the root."""
    L, b, h = 1.0, 0.05, 0.002
    mat = Material(E=1e7, rho=1000.0, nu=0.0)
    m = Model(3)
    body = m.add_mesh(rectangular_plate(L, b, 16, 1), material=mat, thickness=h)
    m.fix(body.node_set("edge_x0"), ("r", "r_x", "r_y", "r_xy"))
    D = mat.E * h**3 / 12
    M = 2 * np.pi * D * b / L
    for n in body.node_set("edge_x1"):
        m.add_nodal_moment(int(n), [0.0, -M / 2, 0.0], kind="r_x")
    res = solve_static(m, n_steps=24)
    tip = m.node_positions(res.q_final, body.node_set("edge_x1")).mean(axis=0)
    root = m.node_positions(m.reference_coordinates(), body.node_set("edge_x0")).mean(axis=0)
    print("tip - root:", tip - root)
    assert np.linalg.norm(tip - root) < 0.01 * L


def test_bad_plate_input_is_named():
    with pytest.raises(InputError, match="thickness"):
        Plate(np.zeros((1, 16, 3)), np.ones((1, 2)), MAT, -1.0)
    with pytest.raises(InputError, match="Young"):
        Material(E=-1.0, rho=1.0)
    with pytest.raises(InputError, match="nx, ny"):
        rectangular_plate(1.0, 1.0, 0, 2)
