"""[[initial_pose]] (exact rigid placement), spin through [[initial_velocity]] at the placed
positions, and [initial_perturbation] (seeded)."""
import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ancflex.errors import ScenarioError
from ancflex.scenarios import build_model, build_run, load_scenario

PLATE = "examples/falling_plate.toml"
POSE = "initial_pose[0]={body = 'plate', axis = [1, 2, 3], angle = 0.7}"


def _positions(model, q):
    return model.node_positions(q)


def test_rotated_plate_has_zero_elastic_force():
    sc = load_scenario(PLATE, [POSE, "materials.soft.E=1e7"])
    m = build_model(sc)
    q0, _ = m.initial_state()
    R = Rotation.from_rotvec(0.7 * np.array([1, 2, 3]) / np.sqrt(14)).as_matrix()
    ref = m.reference_coordinates().reshape(-1, 3)
    np.testing.assert_allclose(q0.reshape(-1, 3), ref @ R.T, atol=1e-15)   # every kind: R x
    # the same plate stretched by 1e-6: its force sets the scale of "zero"
    Q = m.internal_force(q0)
    Q_strain = m.internal_force(q0 * (1 + 1e-6))
    assert np.linalg.norm(Q) < 1e-7 * np.linalg.norm(Q_strain)
    assert np.abs(m.constraints(0.0, q0)).max() == 0.0        # rotated about the pin (origin)


def test_euler_and_translation_about_a_center():
    c, d = [0.15, 0.15, 0.0], [0.0, 0.0, 1.0]
    sc = load_scenario(PLATE, ["constraints=[]",
                               f"initial_pose[0]={{euler = [0.3, -0.2, 1.1], sequence = 'ZYX', "
                               f"center = {c}, translation = {d}}}"])
    m = build_model(sc)
    q0, _ = m.initial_state()
    R = Rotation.from_euler("ZYX", [0.3, -0.2, 1.1]).as_matrix()
    r_ref = m.node_positions(m.reference_coordinates())
    np.testing.assert_allclose(m.node_positions(q0), (r_ref - c) @ R.T + c + np.array(d),
                               atol=1e-14)
    assert np.linalg.norm(m.internal_force(q0)) < 1e-7 * np.linalg.norm(
        m.internal_force(q0 * (1 + 1e-6)))


def test_spin_about_a_point_is_rigid():
    w, c = np.array([0.5, -1.0, 2.0]), np.array([0.0, 0.0, 0.0])
    sc = load_scenario(PLATE, [POSE, f"initial_velocity=[{{angular_velocity = {w.tolist()}, "
                                     f"center = {c.tolist()}}}]"])
    r = build_run(sc)
    m = r.model
    q0, v0 = m.initial_state()
    # v = w x (r - c) at the placed (rotated) positions, and dg/dt = w x g for gradients
    np.testing.assert_allclose(v0.reshape(-1, 3), np.cross(w, q0.reshape(-1, 3) - 0.0),
                               atol=1e-14)
    np.testing.assert_allclose(m.node_positions(v0), np.cross(w, m.node_positions(q0) - c),
                               atol=1e-14)
    # a rigid velocity field does not strain: Q(q0 + s v0) = O(s^2)
    f1 = np.linalg.norm(m.internal_force(q0 + 1e-3 * v0))
    f2 = np.linalg.norm(m.internal_force(q0 + 2e-3 * v0))
    assert f2 / f1 == pytest.approx(4.0, rel=1e-3)


def test_pose_that_breaks_a_support_is_an_error():
    with pytest.raises(ScenarioError, match="constraints\\[0\\]") as e:
        build_model(load_scenario(PLATE, ["initial_pose[0]={translation = [0, 0, 0.1]}"]))
    assert e.value.key == "initial_pose[0]"
    with pytest.raises(ScenarioError, match="euler angles or axis"):
        load_scenario(PLATE, ["initial_pose[0]={axis = [0, 0, 1], angle = 1, euler = [0, 0, 1]}"])


def test_reduced_basis_contains_the_rotated_start():
    sc = load_scenario("examples/falling_plate_reduced.toml", [POSE])
    r = build_run(sc)
    with warnings.catch_warnings():
        warnings.simplefilter("error")                      # "not in the span" would warn
        e0, _ = r.system.initial_state()
    q0, _ = r.model.initial_state()
    np.testing.assert_allclose(r.system.expand(e0), q0, atol=1e-12)


def test_seeded_perturbation():
    def q0(seed, amp=1e-4):
        sc = load_scenario(PLATE, [f"initial_perturbation={{seed = {seed}, amplitude = {amp}}}"])
        return build_model(sc).initial_state()[0]
    m = build_model(load_scenario(PLATE))
    ref = m.reference_coordinates()
    a, b, c = q0(1), q0(1), q0(2)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.abs(a - ref).max() == pytest.approx(1e-4, rel=1e-12)
    pinned = m.constraint_set[0].dofs()
    np.testing.assert_array_equal(a[pinned], ref[pinned])        # the start stays consistent
