"""Sphere against cables along the whole element: closest point, tangents, step control, capture."""
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from ancflex import Material, Model
from ancflex.contact import SphereCableContact
from ancflex.errors import ConvergenceError
from ancflex.integrate import simulate

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "net_impact.toml"


def _cable_model(X0, L, centre, **kw):
    """One spatial cable element ``X0`` (4, 3) and a 1 kg point mass at ``centre``."""
    from ancflex.mesh.lines import straight_line
    m = Model(3)
    mesh = straight_line([0, 0, 0], [1, 0, 0], 1)
    mesh.coords[:, 0] = X0[[0, 2]]
    mesh.coords[:, 1] = X0[[1, 3]]
    mesh.blocks[0].size = np.array([float(L)])
    m.add_mesh(mesh, material=Material(1e7, 1000.0, 0.3), area=1e-4, inertia=1e-9, name="c")
    s = int(m.add_nodes(("r",), np.asarray(centre, float)[None, None, :])[0])
    m.add_point_mass(s, 1.0)
    c = SphereCableContact(m, s, 0.2, ["c"], stiffness=kw.pop("stiffness", 1e5), **kw)
    m.extra_forces.append(c)
    return m, s, c


def test_closest_point_on_a_curved_element_is_the_true_minimum():
    # a quarter-circle-like Hermite element, radius 1: r(0) = (1, 0, 0), r(1) = (0, 1, 0)
    L = np.pi / 2
    X0 = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 1.0, 0], [-1.0, 0, 0]])
    m, s, c = _cable_model(X0, L, [0.2, 0.1, 0.0])
    rng = np.random.default_rng(1)
    xs = np.linspace(0, 1, 20001)
    from ancflex.contact import _hermite_xi
    N, _, _ = _hermite_xi(xs, np.full(xs.size, c.L[0]))
    curve = N @ X0
    for _ in range(20):
        p = rng.uniform(-0.5, 1.5, 3) * [1, 1, 0.3]
        xi = c._closest(X0[None], c.L[:1], p[None])[0]
        dist = np.linalg.norm(N @ X0 - p, axis=1)
        assert np.linalg.norm(_hermite_xi(np.array([xi]), c.L[:1])[0][0] @ X0 - p) == pytest.approx(
            dist.min(), abs=1e-8)
    # a point on the normal of the circle through r(xi): the closest point is the foot
    assert np.allclose(curve[0], [1, 0, 0]) and np.allclose(curve[-1], [0, 1, 0])


def test_straight_cable_gap_and_force_are_analytic():
    X0 = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0]])
    m, s, c = _cable_model(X0, 1.0, [0.3, 0.0, 0.15], exponent=1.0)
    q, v = m.initial_state()
    rep = c.report(q, v)
    assert rep["n"] == 1 and rep["xi"][0] == pytest.approx(0.3, abs=1e-12)
    assert rep["penetration"] == pytest.approx(0.05, abs=1e-12)
    f = c.force(0.0, q, v)
    assert f[m.dofs([s], ("r",))] == pytest.approx([0, 0, 1e5 * 0.05], abs=1e-9)   # pushes up
    # the reaction on the cable is distributed by the Hermite functions at xi = 0.3
    fz = f[:-3].reshape(-1, 3)[:, 2]                  # on r^0, r_x^0, r^1, r_x^1
    H = [1 - 3 * .09 + 2 * .027, .3 - 2 * .09 + .027, 3 * .09 - 2 * .027, .027 - .09]
    assert fz == pytest.approx(-5e3 * np.array(H), abs=1e-9)


@pytest.mark.parametrize("mu,alpha", [(0.0, 0.0), (0.0, 0.4), (0.3, 0.4)])
def test_cable_contact_tangents_match_finite_differences(mu, alpha):
    X0 = np.array([[0.0, 0, 0], [1.0, 0.2, 0], [1.0, 0, 0.1], [1.0, -0.3, 0]])
    m, s, c = _cable_model(X0, 1.1, [0.4, 0.05, 0.12], friction=mu, damping=alpha)
    rng = np.random.default_rng(2)
    q0, _ = m.initial_state()
    q = q0 + 1e-3 * rng.standard_normal(q0.size)
    v = 0.3 * rng.standard_normal(q0.size)
    v[-3:] = [0.2, -0.1, -0.5]                     # approaching: the damped force stays on
    Jq, Jv = c.jacobians(0.0, q, v)
    assert c.n_contacts == 1
    Jq = Jq.toarray()
    for j in range(q.size):
        e = 1e-7 * max(1.0, abs(q[j]))
        d = np.zeros(q.size)
        d[j] = e
        fd = (c.force(0.0, q + d, v) - c.force(0.0, q - d, v)) / (2 * e)
        assert np.abs(fd - Jq[:, j]).max() < 1e-6 * np.abs(Jq).max()
    if mu or alpha:
        Jv = Jv.toarray()
        for j in range(q.size):
            d = np.zeros(q.size)
            d[j] = 1e-6
            fd = (c.force(0.0, q, v + d) - c.force(0.0, q, v - d)) / 2e-6
            assert np.abs(fd - Jv[:, j]).max() < 1e-6 * np.abs(Jv).max()
    # without damping and friction the tangent is a Hessian: symmetric
    if not (mu or alpha):
        assert np.abs(Jq - Jq.T).max() < 1e-8 * np.abs(Jq).max()


def _net_scenario(R, mass, xy, **contact):
    d = tomllib.loads(EXAMPLE.read_text())
    v0 = 160.0 / mass
    rb = d["rigid_bodies"][0]
    rb.update(mass=mass, position=[xy[0], xy[1], R + 0.005], inertia=[0.4 * mass * R * R] * 3)
    d["initial_velocity"][0]["velocity"] = [0.0, 0.0, -v0]
    d["contacts"][0].update(radius=R, **contact)
    d["bodies"][0]["elements_per_cell"] = 1
    d["constraints"] = d["constraints"][:1]          # one element per mesh: no unused gradients
    return d


def _simulate(d, t_end):
    from ancflex.scenarios.dynamics import build_run
    from ancflex.scenarios.loader import parse_scenario
    d = json.loads(json.dumps(d))
    d["dynamics"]["t_end"] = t_end
    run = build_run(parse_scenario(d))
    sol = simulate(run.model, run.t_span, run.h, progress=False, **run.options)
    return run.model, sol


@pytest.mark.parametrize("xy,law", [((4.0, 4.0), {}), ((4.0, 3.0), {"damping": 0.2, "friction": 0.3})],
                         ids=["centre-frictionless", "between-crossings-damped-friction"])
def test_small_fast_body_is_caught_and_the_energy_balance_closes(xy, law):
    """0.05 m, 2 kg at 80 m/s (the seed's momentum): it passed straight through the net with
    sample-point contact.  Now it stays above the net's lowest point, and kinetic + strain +
    gravity + contact potential + the energy the contact dissipated stays the initial energy."""
    from ancflex.reproduce.net import analyse
    m, sol = _simulate(_net_scenario(0.05, 2.0, xy, **law), 0.02)
    res = analyse(m, sol, (8.0, 8.0), 2.0)
    assert res["outcome"] == "caught"
    assert res["min_height_above_net_lowest_m"] > 0.0
    assert res["max_penetration_over_radius"] < 0.75
    assert res["energy_balance_max_rel"] < 1e-3
    if law:
        assert res["dissipated_by_contact_J"] > 1.0      # the damping and friction took energy
    # the net pushed the body up: an upward contact impulse
    assert res["contact_impulse"][2] > 0.1 * 160.0


def test_a_contact_too_soft_to_stop_the_body_fails_instead_of_tunnelling():
    """With a fixed stiffness 100 times too soft, the step control refuses the penetration."""
    d = _net_scenario(0.05, 2.0, (4.0, 4.0), stiffness=1e6)
    with pytest.raises(ConvergenceError, match="penetration"):
        _simulate(d, 0.02)


def test_auto_stiffness_without_a_body_energy_is_an_input_error():
    """stiffness='auto' without an initial velocity or energy is a clear input error."""
    from ancflex.errors import InputError
    X0 = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0]])
    m, s, c = _cable_model(X0, 1.0, [0.3, 0.0, 0.15], stiffness="auto")
    q, v = m.initial_state()
    with pytest.raises(InputError, match="initial velocity"):
        c.force(0.0, q, v)
