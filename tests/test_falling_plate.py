"""The seed's falling plate (docs/method.md 6.1) and a latch caught by a state event.

* energy and constraint invariants of the undamped 108-coordinate plate over the seed's 1 s,
* second order in time of the free corner's position (polyfit slope),
* a falling planar cable whose tip is caught by a latch at a given height: located event
  time and the momentum jump against the latch impulse.
"""
from pathlib import Path

import numpy as np
import pytest

from ancflex import Material, Model, rectangular_plate
from ancflex.integrate import StateEvent, simulate
from ancflex.scenarios import build_run, load_scenario

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "falling_plate.toml"
G = 9.81


def falling_plate(n: int = 2):
    """The seed's plate: 0.3 x 0.3 x 0.01 m, rho 7810, E = 0.1 MPa, nu = 0.3, pinned corner."""
    m = Model(3)
    body = m.add_mesh(rectangular_plate(0.3, 0.3, n, n), material=Material(1.0e5, 7810.0, 0.3),
                      thickness=0.01, name="plate")
    m.fix(body.node_set("corner_00"), ("r",))
    m.set_gravity([0.0, 0.0, -G])
    return m, body


def kinetic(model, V):
    M = model.mass()
    return 0.5 * np.einsum("ij,ij->i", V, (M @ V.T).T)


def test_example_plate_conserves_energy_and_keeps_the_pin():
    """Undamped, rho_inf = 1, the example's step h = 2.5e-4 over the seed's 1 s.

    The energy error is measured against the largest kinetic energy of the run (15.5 J): the
    total is 0 at the start (all energies from the released reference state), and the kinetic
    energy is what the potential energy turns into, so it is the scale of what could be lost.
    (m g L with L the plate diagonal, 29 J, would be a looser scale.)
    """
    run = build_run(load_scenario(EXAMPLE))
    model = run.model
    assert model.ndof == 108 and run.options["rho_inf"] == 1.0 and run.t_span == (0.0, 1.0)
    sol = simulate(model, run.t_span, run.h, events=run.events, progress=False, **run.options)
    assert sol.success and sol.t[-1] == pytest.approx(1.0)
    T = kinetic(model, sol.v)
    drift = np.max(np.abs(sol.energy - sol.energy[0])) / T.max()
    print(f"energy drift {drift:.2e} of max kinetic energy {T.max():.4g} J")
    assert T.max() == pytest.approx(15.47, rel=1e-2)
    assert drift < 1e-4
    # the pinned corner stays at the origin at every step (linear constraint: to round-off)
    assert np.max(sol.constraint_residual) < 1e-9
    pin = model.dofs(model.bodies["plate"].node_set("corner_00"), ("r",))
    assert np.max(np.abs(sol.q[:, pin])) < 1e-9
    # energy check is not vacuous: parts are exchanged (potential -> kinetic + elastic)
    parts = model.energies(sol.q[-1], sol.v[-1])
    assert parts["potential"] < -10.0 and parts["elastic"] > 0.1


def test_corner_position_converges_at_second_order():
    """Free-corner position at t = 0.25 s, h = 2e-3, 1e-3, 5e-4 against h = 1.25e-4.

    t = 0.25 s: large motion (the corner has dropped 0.29 m) while the solution is still
    smooth in h; after ~0.5 s the heavily stretched plate folds and the asymptotic range
    starts only below h ~ 2.5e-4 (see examples/falling_plate.toml).
    """
    t_end = 0.25

    def corner(h):
        m, body = falling_plate()
        sol = simulate(m, (0.0, t_end), h, rho_inf=1.0, progress=False)
        assert sol.t[-1] == pytest.approx(t_end)
        return m.node_positions(sol.q[-1], body.node_set("corner_11"))[0]

    ref = corner(1.25e-4)
    hs = np.array([2e-3, 1e-3, 5e-4])
    err = np.array([np.linalg.norm(corner(h) - ref) for h in hs])
    slope = np.polyfit(np.log(hs), np.log(err), 1)[0]
    print(f"errors {err}, observed order {slope:.3f}")
    assert abs(slope - 2.0) < 0.2, slope
    assert err[-1] < 5e-5


def line_mesh(L, nel, y0):
    """A horizontal planar cable mesh (mesh/lines.py when present)."""
    try:
        from ancflex.mesh.lines import straight_line
        return straight_line([0.0, y0], [L, y0], nel)
    except ImportError:                                   # pragma: no cover
        from ancflex.mesh.base import ElementBlock, Mesh
        x = np.linspace(0.0, L, nel + 1)
        coords = np.zeros((nel + 1, 2, 2))
        coords[:, 0, 0], coords[:, 0, 1], coords[:, 1, 0] = x, y0, 1.0
        blk = ElementBlock("cable", np.stack([np.arange(nel), np.arange(1, nel + 1)], 1),
                           ("r", "r_x"), np.full(nel, L / nel))
        return Mesh(2, ("r", "r_x"), coords, [blk], {"start": [0], "end": [nel]})


def test_falling_cable_tip_caught_by_latch_at_located_time():
    """An unsupported, stress-free cable in uniform gravity falls as a rigid translation (no
    elastic force ever acts), and the generalized-alpha method integrates a constant
    acceleration exactly; so the exact crossing time of the height H is
    ``t* = (vy0 + sqrt(vy0^2 + 2 g (y0 - H))) / g`` and the located event must match it to
    the event tolerance (1e-9 s), well within 1e-6 s.  At the catch the latch impulse
    ``Lambda`` (``M dv = -C_q^T Lambda``) must equal minus the jump of the cable's linear
    momentum ``p = int rho A r_t dx`` (the mass vector times v), since for a translation
    ``u_i`` of the whole cable ``u_i^T M dv = -(C_q u_i)^T Lambda = -Lambda_i``."""
    L, nel, y0, H, vx0, vy0 = 1.0, 8, 1.0, 0.6, 0.4, 0.5
    m = Model(2)
    body = m.add_mesh(line_mesh(L, nel, y0), material=Material(E=1e6, rho=1000.0),
                      area=1e-4, inertia=1e-10, name="cable")
    m.set_gravity([0.0, -G])
    tip = body.node_set("end")
    latch = m.add_latch(tip, ("r",), name="catch")
    v0 = np.zeros(m.ndof)
    r_dofs = m.dofs(body.nodes, ("r",)).reshape(-1, 2)
    v0[r_dofs[:, 0]], v0[r_dofs[:, 1]] = vx0, vy0
    m.set_initial_velocity(v0)
    ytip = m.dofs(tip, ("r",), [1])
    ev = StateEvent(lambda t, q, v: q[ytip[0]] - H, direction=-1, action=latch.engage_action(),
                    name="catch")
    h = 1e-2
    sol = simulate(m, (0.0, 0.6), h, events=[ev], rho_inf=0.9, progress=False)
    assert sol.success
    (rec,) = sol.events
    t_exact = (vy0 + np.sqrt(vy0**2 + 2 * G * (y0 - H))) / G
    print(f"event at {rec.t:.12f} s, exact {t_exact:.12f} s")
    assert abs(rec.t - t_exact) < 1e-6
    assert abs(rec.t / h - round(rec.t / h)) > 1e-3          # located inside a step
    assert rec.n_constraints_before == 0 and rec.n_constraints_after == 2
    # momentum jump = -latch impulse; before the catch the cable moved as a whole
    mvec = m.mass_vector_scalar
    dp = np.array([mvec @ rec.velocity_jump.reshape(-1, 2)[:, i] for i in range(2)])
    mass = 1000.0 * 1e-4 * L
    p_minus = mass * np.array([vx0, vy0 - G * t_exact])
    print(f"momentum before {p_minus}, jump {dp}, latch impulse {rec.multiplier_impulse}")
    np.testing.assert_allclose(dp, -rec.multiplier_impulse, rtol=1e-9, atol=1e-12)
    # an inelastic catch at one end removes a part of the momentum (the rest swings on); for
    # this soft, extensible cable only the tip's effective mass is stopped (~1 %)
    frac = -dp / p_minus
    assert np.all((0.0 < frac) & (frac < 0.1)), frac
    after = sol.t >= rec.t
    held = sol.q[after][:, m.dofs(tip, ("r",))]
    np.testing.assert_allclose(held, [[L + vx0 * t_exact, H]] * after.sum(), atol=1e-8)
    assert np.all(sol.n_active[after] == 2)
