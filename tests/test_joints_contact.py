"""Rigid bodies in natural coordinates, attachments, couplings, latches, contact and drag."""
import numpy as np
import pytest

from ancflex import Material, Model, rectangular_plate
from ancflex.contact import SphereContact
from ancflex.drag import QuadraticDrag
from ancflex.errors import InputError
from ancflex.integrate import simulate


def fd_check(fn, x, J, rng, eps=1e-7, n=12):
    J = J.toarray()
    worst = 0.0
    for j in rng.choice(x.size, n, replace=False):
        d = np.zeros(x.size)
        d[j] = eps
        worst = max(worst, np.abs((fn(x + d) - fn(x - d)) / (2 * eps) - J[:, j]).max())
    return worst / np.abs(J).max()


def test_free_rigid_body_conserves_energy_and_angular_momentum():
    m = Model(3)
    Ib = np.diag([2.0, 3.0, 4.0])
    m.add_rigid_body(2.0, Ib, [0.0, 0.0, 0.0])
    w = np.array([0.3, 2.0, 0.5])                 # body rates (= space rates at t = 0)
    V = np.zeros((4, 3))
    V[1:] = np.cross(w, np.eye(3))                # de_k/dt = w x e_k
    m.set_initial_velocity(V.ravel())
    sol = simulate(m, (0.0, 2.0), 1e-3, rho_inf=0.9, progress=False)
    assert sol.success
    E = np.array([m.energy(q, v) for q, v in zip(sol.q, sol.v)])
    assert np.ptp(E) / E[0] < 1e-3
    # spatial angular momentum L = R Ib w, with R = [e1 e2 e3] and w from R^T dR/dt
    def L(q, v):
        R = q[3:12].reshape(3, 3).T
        Rd = v[3:12].reshape(3, 3).T
        W = R.T @ Rd
        wb = np.array([W[2, 1], W[0, 2], W[1, 0]])
        return R @ Ib @ wb
    L0 = L(sol.q[0], sol.v[0])
    assert np.allclose(L0, Ib @ w)
    assert max(np.linalg.norm(L(q, v) - L0) for q, v in zip(sol.q, sol.v)) < 2e-3 * np.linalg.norm(L0)
    assert np.abs(sol.constraint_residual).max() < 1e-9


def test_natural_coordinate_mass_gives_rigid_kinetic_energy(rng):
    m = Model(3)
    Ib = np.array([[3.0, 0.2, 0.0], [0.2, 2.5, 0.1], [0.0, 0.1, 2.0]])
    R = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    R *= np.sign(np.linalg.det(R))
    m.add_rigid_body(1.5, Ib, [1.0, 2.0, 3.0], R)
    vc, w = rng.standard_normal(3), rng.standard_normal(3)
    V = np.vstack([vc[None], np.cross(w, R.T)])   # rows: v_c, de_k/dt = w x e_k
    T = 0.5 * V.ravel() @ (m.mass() @ V.ravel())
    Ispace = R @ Ib @ R.T
    assert T == pytest.approx(0.5 * 1.5 * vc @ vc + 0.5 * w @ Ispace @ w, rel=1e-12)


def test_flat_lamina_is_refused():
    with pytest.raises(InputError, match="I1 \\+ I2 > I3"):
        Model(3).add_rigid_body(1.0, np.diag([1.0, 2.0, 3.0]), [0, 0, 0])


def test_plate_attached_to_swinging_rigid_body_keeps_the_attachment():
    """A plate corner attached (position and gradients) to a rigid body that is pinned."""
    m = Model(3)
    plate = m.add_mesh(rectangular_plate(0.2, 0.2, 2, 2), material=Material(1e6, 1000.0, 0.3),
                       thickness=0.005, name="plate")
    body = m.add_rigid_body(0.5, np.diag([1e-3, 1e-3, 1e-3]), [-0.05, 0.0, 0.0])
    corner = int(plate.node_set("corner_00")[0])
    m.attach(corner, body, ("r", "r_x", "r_y"))
    m.fix(body.nodes, ("r",))                    # the body centre is a spherical joint
    m.set_gravity([0.0, 0.0, -9.81])
    sol = simulate(m, (0.0, 0.2), 1e-3, rho_inf=0.8, progress=False)
    assert sol.success
    assert np.abs(sol.constraint_residual).max() < 1e-9
    zc = m.node_positions(sol.q[-1], [corner])[0, 2]
    assert zc < -1e-3                            # it swings down


def test_coupling_and_latch():
    m = Model(2)
    a = m.add_nodes(("r",), np.array([[[0.0, 0.0]], [[1.0, 0.0]]]))
    for n in a:
        m.add_point_mass(int(n), 1.0)
    m.couple([a[0]], [a[1]])                     # the two masses fall together, 1 m apart
    latch = m.add_latch([a[1]], position=[1.0, -0.5], name="catch")
    m.set_gravity([0.0, -9.81])
    from ancflex.integrate import StateEvent
    q0, _ = m.initial_state()
    yi = m.dofs([a[1]], ("r",), [1])[0]
    ev = StateEvent(lambda t, q, v: q[yi] + 0.5, latch.engage_action(), direction=-1, name="catch")
    sol = simulate(m, (0.0, 0.6), 1e-3, events=[ev], rho_inf=0.8, progress=False)
    assert sol.success and len(sol.events) == 1
    assert sol.events[0].t == pytest.approx(np.sqrt(2 * 0.5 / 9.81), abs=1e-6)
    qf = sol.q[-1]
    assert np.allclose(m.node_positions(qf, a), [[0.0, -0.5], [1.0, -0.5]], atol=1e-8)
    assert np.allclose(sol.v[-1], 0.0, atol=1e-8)
    # impulse: both masses stopped: 2 kg x the fall speed
    assert np.abs(sol.events[0].impulse).sum() == pytest.approx(2 * np.sqrt(2 * 9.81 * 0.5), rel=1e-4)


def contact_model(alpha=0.0):
    m = Model(3)
    m.add_mesh(rectangular_plate(1.0, 1.0, 2, 2), material=Material(1e6, 1000.0, 0.3),
               thickness=0.01, name="p")
    s = int(m.add_nodes(("r",), np.array([[[0.5, 0.5, 0.15]]]))[0])
    m.add_point_mass(s, 1.0)
    c = SphereContact(m, s, 0.1, ["p"], stiffness=1e5, damping=alpha)
    m.extra_forces.append(c)
    return m, s, c


@pytest.mark.parametrize("alpha", [0.0, 0.5])
def test_contact_jacobians_match_finite_differences(rng, alpha):
    m, s, c = contact_model(alpha)
    q0, _ = m.initial_state()
    q = q0 + 1e-3 * rng.standard_normal(q0.size)
    q[m.dofs([s], ("r",), [2])] = 0.08           # penetrating
    v = rng.standard_normal(q0.size)
    Jq, Jv = c.jacobians(0.0, q, v)
    assert c.n_contacts > 0
    assert fd_check(lambda x: c.force(0.0, x, v), q, Jq, rng) < 1e-6
    if alpha:
        assert fd_check(lambda x: c.force(0.0, q, x), v, Jv, rng) < 1e-6


def test_sphere_bounces_off_a_clamped_plate_elastically():
    m, s, c = contact_model(0.0)
    m.fix(m.bodies["p"].node_set("boundary"), ("r", "r_x", "r_y", "r_xy"))
    v0 = np.zeros(m.ndof)
    v0[m.dofs([s], ("r",), [2])] = -1.0
    m.set_initial_velocity(v0)
    sol = simulate(m, (0.0, 0.2), 2e-4, rho_inf=1.0, progress=False)
    assert sol.success
    vz = sol.v[:, m.dofs([s], ("r",), [2])[0]]
    assert vz[-1] > 0.0                           # it came back up (part of the energy rings in the plate)
    E = np.array([m.energy(q, v) for q, v in zip(sol.q, sol.v)])
    assert np.ptp(E) < 2e-2 * E[0]               # penalty contact without damping conserves energy


def test_drag_velocity_jacobian_and_terminal_velocity(rng):
    rho_p, h, cd = 10.0, 0.01, 2.0
    m = Model(3)
    m.add_mesh(rectangular_plate(0.5, 0.5, 1, 1), material=Material(1e5, rho_p, 0.3), thickness=h, name="p")
    d = QuadraticDrag(m, ["p"], cd=cd, rho_air=1.2)
    m.extra_forces.append(d)
    m.set_gravity([0.0, 0.0, -9.81])
    q0, _ = m.initial_state()
    v = rng.standard_normal(q0.size)
    assert fd_check(lambda x: d.force(0.0, q0, x), v, d.jacobians(0.0, q0, v)[1], rng) < 1e-6
    sol = simulate(m, (0.0, 2.0), 2e-3, rho_inf=0.8, progress=False)
    vt = np.sqrt(2 * rho_p * h * 9.81 / (1.2 * cd))
    vz = sol.v[-1][m.dofs([0], ("r",), [2])[0]]
    assert vz == pytest.approx(-vt, rel=1e-3)
