"""A latch that locks during a run is a perfectly inelastic impulse (issue 12: the spikes after
locks are not the event's velocity projection): the projected velocity equals the closed
form ``v+ = v- - M^-1 C_q^T (C_q M^-1 C_q^T)^-1 C_q v-``, the kinetic energy lost equals the
kinetic energy of the velocity jump (Carnot / Kelvin), and the impulse acts on the held
coordinates only."""
import numpy as np

from ancflex import Material, Model
from ancflex.elements.cable import Section
from ancflex.integrate import simulate
from ancflex.integrate.events import StateEvent, project_velocities
from ancflex.mesh.lines import straight_line


def _swinging_cable():
    m = Model(dim=2)
    body = m.add_mesh(straight_line([0.0, 0.0], [0.3, 0.0], 4), material=Material(E=2e8, rho=1000.0),
                      name="c", section=Section.rectangle(0.01, 0.01))
    n0, n1 = int(body.node_set("start")[0]), int(body.node_set("end")[0])
    m.fix([n0], ("r",), name="pivot")
    m.set_gravity([0.0, -9.81])
    latch = m.add_latch([n1], ("r",), name="tip")        # engaged by the event below
    m.finalize()
    return m, latch, n1


def test_projection_is_the_inelastic_impulse_of_the_closed_form():
    m, latch, n1 = _swinging_cable()
    rng = np.random.default_rng(0)
    q = m.reference_coordinates() + 1e-3 * rng.normal(size=m.ndof)
    latch.engage(q)
    M = m.mass().toarray()
    # velocities consistent with the constraints before the lock (the first pin)
    v = rng.normal(size=m.ndof)
    Cq = m.constraint_jacobian(0.0, q).toarray()
    vp, Lam = project_velocities(m, 0.0, q, v, M)
    Mi = np.linalg.inv(M)
    ref = v - Mi @ Cq.T @ np.linalg.solve(Cq @ Mi @ Cq.T, Cq @ v)
    assert np.allclose(vp, ref, rtol=1e-10, atol=1e-10 * np.abs(v).max())
    assert np.max(np.abs(Cq @ vp)) <= 1e-10 * np.abs(v).max()
    dv = vp - v
    T0, T1 = 0.5 * v @ M @ v, 0.5 * vp @ M @ vp
    assert abs((T0 - T1) - 0.5 * dv @ M @ dv) <= 1e-10 * T0        # Carnot's loss
    assert np.allclose(M @ dv, -Cq.T @ Lam, atol=1e-10 * np.abs(M @ v).max())


def test_a_located_lock_during_a_run_loses_the_carnot_energy():
    """A cable pendulum whose tip is caught when it passes under the pivot: the event's
    velocity jump loses exactly the kinetic energy of the jump, and the run's energy drops by
    that amount at the event (nothing else jumps: no spike after the lock)."""
    m, latch, n1 = _swinging_cable()
    iy = m.dofs([n1], ("r",), [1])[0]
    y_catch = -0.15

    def g(t, q, v):
        return q[iy] - y_catch

    def catch(t, q, v):
        latch.engage(q)

    ev = StateEvent(g, catch, direction=-1, name="catch")
    sol = simulate(m, (0.0, 0.4), 1e-3, events=[ev], rho_inf=0.9, start="consistent", progress=False)
    assert sol.success
    rec = [e for e in sol.events if e.name == "catch"]
    assert len(rec) == 1
    k = int(np.argmin(np.abs(sol.t - rec[0].t)))
    M = m.mass().toarray()
    vp = sol.v[k]
    vm = vp - rec[0].velocity_jump
    loss = 0.5 * vm @ M @ vm - 0.5 * vp @ M @ vp
    dv = rec[0].velocity_jump
    assert loss > 0
    assert abs(loss - 0.5 * dv @ M @ dv) <= 1e-8 * loss
    # after the lock the energy never exceeds its value at the event (no spike): the held
    # strip only loses energy (numerical dissipation, rho_inf < 1)
    assert np.max(sol.energy[k:]) <= sol.energy[k] + 1e-6 * abs(sol.energy[k]) + 1e-9
