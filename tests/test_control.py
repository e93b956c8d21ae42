"""The control layer: constraint elimination, linearisation, python-control bridge."""
import numpy as np
import pytest

import ancflex
from ancflex.control import (
    ConstrainedPlant,
    ConstraintForce,
    DriveAcceleration,
    GeneralizedForce,
    NodePosition,
    NodeVelocity,
    StateSpace,
    find_operating_point,
    linearize,
)
from ancflex.errors import InputError
from ancflex.mesh import straight_line
from ancflex.solvers import modal_analysis, solve_static

control = pytest.importorskip("control")

# the robot's strip (docs/method.md 6.3): phosphor bronze, 0.6 mm thick; width 20 mm assumed
STRIP = dict(E=1.1e11, rho=8.8e3, width=0.02, thickness=6e-4, L=0.35)
# a stocky steel cantilever: low axial/bending stiffness contrast, so dense eigensolvers
# give the lowest frequencies to ~1e-11 (see test_linearized_eigenvalues_are_modal_frequencies)
STEEL = dict(E=2.1e11, rho=7.8e3, width=0.02, thickness=0.01, L=1.0)


def cantilever(p, nel=6, gravity=None, damping=(0.0, 0.0)):
    A, I = p["width"] * p["thickness"], p["width"] * p["thickness"] ** 3 / 12
    model = ancflex.Model(2)
    body = model.add_mesh(straight_line([0.0, 0.0], [p["L"], 0.0], nel), name="strip",
                          material=ancflex.Material(E=p["E"], rho=p["rho"]), area=A, inertia=I)
    base, tip = int(body.node_set("start")[0]), int(body.node_set("end")[0])
    model.fix([base], ("r", "r_x"), name="clamp")
    if gravity is not None:
        model.set_gravity(gravity)
    model.rayleigh = damping
    return model, body, base, tip


def omegas_of(A, n):
    """Lowest ``n`` distinct |Im| of the eigenvalues of A (conjugate pairs counted once)."""
    ev = np.linalg.eigvals(A)
    return np.sort(np.abs(ev.imag[ev.imag > 0]))[:n]


# ---------------------------------------------------------------------------- basics
def test_state_space_record_and_shapes():
    ss = StateSpace(np.zeros((2, 2)), np.ones((2, 1)), np.eye(2), np.zeros((2, 1)),
                    ["x.a", "x.a"], ["u"], ["y1", "y2"])
    sys = ss.to_control()
    assert sys.nstates == 2 and sys.ninputs == 1 and sys.noutputs == 2
    assert sys.state_labels == ["x_a", "x_a_1"]          # made distinct and '.'-free
    with pytest.raises(ValueError, match="inconsistent"):
        StateSpace(np.zeros((2, 2)), np.ones((3, 1)), np.eye(2), np.zeros((2, 1)))


def test_plant_rejects_unconstrained_drive_and_unknown_specs():
    model, body, base, tip = cantilever(STRIP, nel=2)
    with pytest.raises(InputError, match="not fixed or prescribed"):
        ConstrainedPlant(model, inputs=[DriveAcceleration(model.dofs([tip], "r", [1]))])
    with pytest.raises(InputError, match="unknown input"):
        ConstrainedPlant(model, inputs=["force"])
    latch = model.add_latch([tip], ("r",), engaged=False)
    with pytest.raises(InputError, match="not active"):
        ConstrainedPlant(model, inputs=[ConstraintForce(latch)])


# ---------------------------------------------------------------------------- modal truth
def test_linearized_eigenvalues_are_modal_frequencies():
    model, *_ = cantilever(STEEL, nel=6)
    plant = ConstrainedPlant(model)
    assert plant.nx == model.ndof - 4 and plant.ns == 0
    lin = linearize(plant)
    ev = np.linalg.eigvals(lin.A)
    assert np.max(np.abs(ev.real)) < 1e-9 * np.max(np.abs(ev))   # undamped: +-i omega
    mod = modal_analysis(model, 6)
    om = omegas_of(lin.A, 6)
    rel = np.abs(om - mod.omega) / mod.omega
    print("relative differences to modal_analysis:", rel)
    assert np.max(rel) < 1e-8
    # and the Euler-Bernoulli value (6 cubic elements and a 6-digit beta L: 1.1e-5)
    EI = STEEL["E"] * STEEL["width"] * STEEL["thickness"] ** 3 / 12
    rA = STEEL["rho"] * STEEL["width"] * STEEL["thickness"]
    w1 = 1.87510 ** 2 * np.sqrt(EI / (rA * STEEL["L"] ** 4))
    assert om[0] == pytest.approx(w1, rel=3e-5)


# ---------------------------------------------------------------------------- analytic = fd
def test_analytic_and_finite_difference_linearization_agree_deformed():
    # the strip sagging under 3 g (tip deflection ~ 0.4 L), damped, with a drive, a tip force
    model, body, base, tip = cantilever(STRIP, nel=6, gravity=[0.0, -3 * 9.81], damping=(0.5, 1e-4))
    inputs = [DriveAcceleration(model.dofs([base], "r", [1])),
              GeneralizedForce(model.dofs([tip], "r"))]
    outputs = [NodePosition([tip], relative_to=base), NodeVelocity([tip], [1])]
    plant = ConstrainedPlant(model, inputs=inputs, outputs=outputs)
    op = find_operating_point(plant)
    ref = solve_static(model, n_steps=10)
    assert np.linalg.norm(op.q - ref.q_final) < 1e-9 * np.linalg.norm(ref.q_final)
    sag = -plant.outputs(0.0, op.x)[1]
    assert sag > 0.3 * STRIP["L"]                                  # really deformed
    # a moving state about the equilibrium: velocities of order 0.1 m/s
    X = op.x.copy()
    X[plant.npos:] = 0.1 * np.sin(np.arange(plant.npos))
    u = np.array([0.3, 0.02, -0.05])
    an = linearize(plant, X, u, method="analytic")
    fd = linearize(plant, X, u, method="fd")
    n = plant.npos
    for name, a, b in (("A_qK", an.A[n:, :n], fd.A[n:, :n]), ("A_vD", an.A[n:, n:], fd.A[n:, n:]),
                       ("B", an.B, fd.B), ("C", an.C, fd.C)):
        err = np.linalg.norm(a - b) / np.linalg.norm(a)
        print(f"{name}: relative difference {err:.2e}")
        assert err < 1e-6, name
    np.testing.assert_array_equal(an.A[:n, n:], np.eye(n))
    assert an.state_labels == plant.state_labels and an.input_labels == plant.input_labels


# ---------------------------------------------------------------------------- ODE = DAE
def test_ode_reproduces_dae_pinned_cable_pendulum():
    from scipy.integrate import solve_ivp

    from ancflex.elements.cable import Section
    from ancflex.integrate import simulate
    model = ancflex.Model(2)
    body = model.add_mesh(straight_line([0.0, 0.0], [1.0, 0.0], 4), name="cable",
                          material=ancflex.Material(E=2e7, rho=7800.0), section=Section.circle(0.005))
    base = int(body.node_set("start")[0])
    model.fix([base], ("r",))                         # a pin: the gradient stays free
    model.set_gravity([0.0, -9.81])
    plant = ConstrainedPlant(model, outputs=[NodePosition(body.nodes)])
    T = 0.2
    ode = solve_ivp(plant.rhs, (0.0, T), plant.initial_state(), method="Radau", rtol=1e-8,
                    atol=1e-10, jac=plant.jacobian, dense_output=True)
    assert ode.success
    errs = []
    for h in (5e-4, 2.5e-4):
        dae = simulate(model, (0.0, T), h, rho_inf=0.9)
        e = 0.0
        for k in range(0, dae.t.size, 20):
            pos_dae = model.node_positions(dae.q[k], body.nodes).ravel()
            e = max(e, np.max(np.abs(plant.outputs(dae.t[k], ode.sol(dae.t[k])) - pos_dae)))
        errs.append(e)
    drop = -plant.outputs(T, ode.y[:, -1])[-1]
    print(f"tip drop {drop:.3f} m; max node position differences {errs}")
    assert drop > 0.15                                 # the pendulum swung
    assert errs[-1] < 2e-6                             # ~1e-5 asked; generalized-alpha's O(h^2)
    assert 3.0 < errs[0] / errs[1] < 5.0               # the difference is the DAE solver's error


# ---------------------------------------------------------------------------- reduced model
def test_reduced_plant_frequencies_are_upper_bounds():
    from ancflex.reduction import reduce
    model, body, base, tip = cantilever(STRIP, nel=8)
    inputs = [DriveAcceleration(model.dofs([base], "r", [1]))]
    outputs = [NodePosition([tip], [1], relative_to=base)]
    full = ConstrainedPlant(model, inputs=inputs, outputs=outputs)
    red_model = reduce(model, boundary=["start", "end"], modes=3)
    red = ConstrainedPlant(red_model, inputs=inputs, outputs=outputs)
    assert red.nstates < full.nstates / 2
    w_full = omegas_of(linearize(full).A, 5)
    w_red = omegas_of(linearize(red).A, 5)
    print("full", w_full, "reduced", w_red)
    assert np.all(w_red >= w_full * (1 - 1e-9))        # Rayleigh-Ritz: upper bounds
    assert w_red[0] == pytest.approx(w_full[0], rel=1e-4)
    # same outputs and inputs: the static tip deflection per base acceleration agrees
    g_full = np.squeeze(linearize(full).to_control()(1j * 0.003 * w_full[0])).real
    g_red = np.squeeze(linearize(red).to_control()(1j * 0.003 * w_full[0])).real
    assert g_red == pytest.approx(g_full, rel=1e-3)


# ---------------------------------------------------------------------------- base excitation
def test_base_acceleration_transfer_function():
    p = STRIP
    model, body, base, tip = cantilever(p, nel=8)
    plant = ConstrainedPlant(model, inputs=[DriveAcceleration(model.dofs([base], "r", [1]))],
                             outputs=[NodePosition([tip], [1], relative_to=base)])
    assert plant.ns == 1 and plant.state_labels[plant.nx] == f"s_n{base}_r_y"
    sys = linearize(plant).to_control()
    w = modal_analysis(model, 8).omega
    bending = omegas_of(linearize(ConstrainedPlant(model)).A, 3)
    # static gain: the inertial load q = -rho A a on the clamped cantilever, w = q L^4 / (8 EI)
    EI = p["E"] * p["width"] * p["thickness"] ** 3 / 12
    rA = p["rho"] * p["width"] * p["thickness"]
    w_eb = -rA * p["L"] ** 4 / (8 * EI)
    # omega -> 0: (omega / omega_1)^2 = 1e-5 quasi-static correction, plus round-off of the
    # drive's double integrator (a pole pair at 0 that the relative output cancels)
    g0 = np.squeeze(sys(1j * 0.003 * bending[0])).real
    assert g0 == pytest.approx(w_eb, rel=1e-4)
    # resonance peaks at the clamped-cantilever (bending) frequencies
    for wk in bending:
        grid = wk * np.linspace(0.95, 1.05, 1001)      # spacing 1e-4 wk
        mag = np.abs(np.squeeze(control.frequency_response(sys, grid).complex))
        k = int(np.argmax(mag))
        assert abs(grid[k] - wk) <= 1.5e-4 * wk
        assert mag[k] > 100 * abs(w_eb)
    assert np.isin(np.round(bending, 6), np.round(w, 6)).all()   # they are modal frequencies


# ---------------------------------------------------------------------------- latch force
def test_latch_force_as_input_balances_the_constrained_equilibrium():
    model, body, base, tip = cantilever(STRIP, nel=4, gravity=[0.0, -9.81])
    latch = model.add_latch([tip], ("r",), components=[1], engaged=True, name="tip latch")
    # the propped cantilever's equilibrium, on the plant that keeps the latch
    held = ConstrainedPlant(model)
    op = find_operating_point(held)
    ly = model.dofs([tip], "r", [1])
    lam = model.force(0.0, op.q, op.v)[ly]             # M q'' = f - C^T lam = 0 on that row
    st = solve_static(model, n_steps=2)                # the DAE's own multiplier, same sign
    assert st.lam[-1][-1] == pytest.approx(lam[0], rel=1e-5)   # latch rows come last
    assert lam[0] < 0.0                                # reaction -lam > 0 holds the tip up
    free = ConstrainedPlant(model, inputs=[ConstraintForce(latch)])
    assert free.nx == held.nx + 1                      # the latched coordinate is free again
    X = free.state(op.q, t=0.0)
    a_fall = np.linalg.norm(free.rhs(0.0, X, [0.0]))
    assert a_fall > 1.0                                # without the latch force the tip falls
    assert np.linalg.norm(free.rhs(0.0, X, lam)) < 1e-8 * a_fall
    # linearised: held = propped cantilever, free = plain cantilever (lower first frequency)
    w_held = omegas_of(linearize(held, op).A, 1)[0]
    w_free = omegas_of(linearize(free, X, lam).A, 1)[0]
    assert w_free < 0.5 * w_held


# ---------------------------------------------------------------------------- python-control
def test_lqr_closes_the_loop_and_nlsys_matches_rhs():
    from ancflex.reduction import reduce
    model, body, base, tip = cantilever(STRIP, nel=6, damping=(0.05, 1e-5))
    red = reduce(model, boundary=["start", "end"], modes=2)
    plant = ConstrainedPlant(red, inputs=[DriveAcceleration(model.dofs([base], "r", [1]))],
                             outputs=[NodePosition([tip], [1], relative_to=base)])
    lin = linearize(plant)
    sys = lin.to_control()
    Q = np.diag(np.r_[np.full(plant.npos, 1e2), np.full(plant.npos, 1.0)])
    K, S, E = control.lqr(sys, Q, np.eye(1))
    cl = np.linalg.eigvals(lin.A - lin.B @ K)
    assert np.all(cl.real < 0)
    assert np.max(np.linalg.eigvals(lin.A).real) > -1e-12   # open loop: drive integrator at 0
    nl = plant.to_control()
    X = plant.initial_state() + 1e-3
    np.testing.assert_allclose(nl.dynamics(0.0, X, [0.2]), plant.rhs(0.0, X, [0.2]))
    np.testing.assert_allclose(nl.output(0.0, X, [0.2]), plant.outputs(0.0, X, [0.2]))
