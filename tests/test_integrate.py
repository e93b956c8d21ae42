"""Generalized-alpha integration of the index-3 DAE, events, failures.

Every test system here implements the MechanicalSystem protocol itself (point masses in
absolute coordinates), so these tests do not depend on the model layer.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.special import ellipj, ellipk

from ancflex.errors import AncflexWarning, ConvergenceError, InputError
from ancflex.integrate import (
    GeneralizedAlpha,
    StateEvent,
    TimeEvent,
    chung_hulbert_parameters,
    simulate,
)
from ancflex.io.results import read_results
from ancflex.system import MechanicalSystem

G = 9.81


# --------------------------------------------------------------------------- test systems
class Pendulum:
    """Point mass on a massless rod, ``|r|^2 - L^2 = 0`` (nonlinear constraint), gravity -y."""

    def __init__(self, theta0, L=1.0, m=1.0, v0=0.0, hessian=True):
        self.ndof = 2
        self.L, self.m, self.theta0, self.v0 = L, m, theta0, v0
        if hessian:
            self.constraint_force_jacobian = lambda t, q, lam: 2.0 * lam[0] * np.eye(2)

    def initial_state(self):
        th = self.theta0
        r = self.L * np.array([np.sin(th), -np.cos(th)])
        tangent = np.array([np.cos(th), np.sin(th)])
        return r, self.v0 * tangent

    def mass(self):
        return self.m * np.eye(2)

    def force(self, t, q, v):
        return np.array([0.0, -self.m * G])

    def force_jacobians(self, t, q, v):
        return np.zeros((2, 2)), None

    def n_constraints(self):
        return 1

    def constraints(self, t, q):
        return np.array([q @ q - self.L**2])

    def constraint_jacobian(self, t, q):
        return 2.0 * q[None, :]

    def constraint_time_derivative(self, t, q):
        return np.zeros(1)

    def energy(self, q, v):
        return 0.5 * self.m * v @ v + self.m * G * q[1]

    # exact large-amplitude solution (released from rest)
    def period(self):
        k = np.sin(self.theta0 / 2)
        return 4.0 * np.sqrt(self.L / G) * ellipk(k * k)

    def exact(self, t):
        k = np.sin(self.theta0 / 2)
        w = np.sqrt(G / self.L)
        sn, cn, dn, _ = ellipj(ellipk(k * k) - w * t, k * k)
        th, thd = 2.0 * np.arcsin(k * sn), -2.0 * k * w * cn
        L = self.L
        return (np.array([L * np.sin(th), -L * np.cos(th)]),
                np.array([L * np.cos(th) * thd, L * np.sin(th) * thd]))


class LatchedMasses:
    """Point masses in 2D (gravity -y), optional rigid rods between pairs, and latches that
    lock a mass at its current position when switched on (linear constraints)."""

    def __init__(self, masses, q0, v0, rods=()):
        self.m = np.asarray(masses, float)
        self.nm = len(masses)
        self.ndof = 2 * self.nm
        self.q0, self.v0 = np.asarray(q0, float), np.asarray(v0, float)
        self.rods = [(i, j, float(np.linalg.norm(self.q0[2 * i:2 * i + 2]
                                                   - self.q0[2 * j:2 * j + 2])))
                     for i, j in rods]
        self.latches: list[tuple[int, np.ndarray]] = []

    def latch(self, i, q):
        self.latches.append((i, q[2 * i:2 * i + 2].copy()))

    def initial_state(self):
        return self.q0.copy(), self.v0.copy()

    def mass(self):
        return np.diag(np.repeat(self.m, 2))

    def force(self, t, q, v):
        f = np.zeros(self.ndof)
        f[1::2] = -self.m * G
        return f

    def force_jacobians(self, t, q, v):
        return np.zeros((self.ndof, self.ndof)), None

    def n_constraints(self):
        return len(self.rods) + 2 * len(self.latches)

    def constraints(self, t, q):
        c = [np.sum((q[2 * i:2 * i + 2] - q[2 * j:2 * j + 2]) ** 2) - d * d
             for i, j, d in self.rods]
        for i, X in self.latches:
            c.extend(q[2 * i:2 * i + 2] - X)
        return np.array(c)

    def constraint_jacobian(self, t, q):
        J = np.zeros((self.n_constraints(), self.ndof))
        for k, (i, j, _) in enumerate(self.rods):
            d = q[2 * i:2 * i + 2] - q[2 * j:2 * j + 2]
            J[k, 2 * i:2 * i + 2] = 2 * d
            J[k, 2 * j:2 * j + 2] = -2 * d
        row = len(self.rods)
        for i, _ in self.latches:
            J[row, 2 * i] = J[row + 1, 2 * i + 1] = 1.0
            row += 2
        return J

    def constraint_time_derivative(self, t, q):
        return np.zeros(self.n_constraints())

    def constraint_force_jacobian(self, t, q, lam):
        Kl = np.zeros((self.ndof, self.ndof))
        for k, (i, j, _) in enumerate(self.rods):
            for a, b, sgn in ((i, i, 1), (j, j, 1), (i, j, -1), (j, i, -1)):
                Kl[2 * a:2 * a + 2, 2 * b:2 * b + 2] += 2 * lam[k] * sgn * np.eye(2)
        return Kl

    def energy(self, q, v):
        return 0.5 * v @ self.mass() @ v + np.sum(self.m * G * q[1::2])


class CubicSpring:
    """``m x'' = -k3 x^3 + F(t)``, ``F = F0`` for ``t >= t_kick`` (no constraints)."""

    ndof = 1

    def __init__(self, k3=1e6, F0=1e8, t_kick=0.055, nan_after=None):
        self.k3, self.F0, self.t_kick, self.nan_after = k3, F0, t_kick, nan_after

    def initial_state(self):
        return np.zeros(1), np.zeros(1)

    def mass(self):
        return np.eye(1)

    def force(self, t, q, v):
        if self.nan_after is not None and t > self.nan_after:
            return np.array([np.nan])
        return -self.k3 * q**3 + (self.F0 if t >= self.t_kick else 0.0)

    def force_jacobians(self, t, q, v):
        return np.array([[3 * self.k3 * q[0] ** 2]]), None

    def n_constraints(self):
        return 0

    def constraints(self, t, q):
        return np.zeros(0)

    def constraint_jacobian(self, t, q):
        return np.zeros((0, 1))

    def constraint_time_derivative(self, t, q):
        return np.zeros(0)


class SpringChain:
    """N point masses on a line (x only) joined by linear springs and dampers, first mass
    pinned by a linear constraint; sparse matrices."""

    def __init__(self, N, k=1e3, c=0.5, m=0.1, forcing=1.0):
        self.ndof = N
        self.forcing = forcing
        main = np.full(N, 2 * k)
        main[-1] = k
        self.K = sp.diags([main, -k * np.ones(N - 1), -k * np.ones(N - 1)], [0, 1, -1],
                          format="csr")
        self.D = (c / k) * self.K
        self.M = sp.identity(N, format="csr") * m
        self.linear_constraints = True

    def initial_state(self):
        q = np.zeros(self.ndof)
        v = np.linspace(0.0, 1.0, self.ndof)
        return q, v

    def mass(self):
        return self.M

    def force(self, t, q, v):
        f = -(self.K @ q) - self.D @ v
        f[-1] += self.forcing * np.sin(10 * t)
        return f

    def force_jacobians(self, t, q, v):
        return self.K, self.D

    def energy(self, q, v):
        return 0.5 * v @ (self.M @ v) + 0.5 * q @ (self.K @ q)

    def n_constraints(self):
        return 1

    def constraints(self, t, q):
        return q[:1].copy()

    def constraint_jacobian(self, t, q):
        return sp.csr_matrix(([1.0], ([0], [0])), shape=(1, self.ndof))

    def constraint_time_derivative(self, t, q):
        return np.zeros(1)


# --------------------------------------------------------------------------- parameters
def test_systems_implement_protocol():
    for s in (Pendulum(1.0), LatchedMasses([1.0], [0, 1], [0, 0]), CubicSpring(), SpringChain(4)):
        assert isinstance(s, MechanicalSystem)


def test_chung_hulbert_parameters():
    np.testing.assert_allclose(chung_hulbert_parameters(1.0), (0.5, 0.5, 0.25, 0.5))
    np.testing.assert_allclose(chung_hulbert_parameters(0.0), (-1.0, 0.0, 1.0, 1.5))
    am, af, beta, gamma = chung_hulbert_parameters(0.8)
    assert gamma == pytest.approx(0.5 + af - am)
    assert beta == pytest.approx(0.25 * (gamma + 0.5) ** 2)
    with pytest.raises(InputError, match="rho_inf"):
        chung_hulbert_parameters(1.2)


def test_options_are_checked():
    with pytest.raises(TypeError):
        simulate(Pendulum(1.0), (0, 0.1), 1e-2, rho_inf=0.9, not_an_option=3)
    with pytest.raises(InputError, match="h must be positive"):
        simulate(Pendulum(1.0), (0, 0.1), -1e-2)
    with pytest.raises(InputError, match="newton"):
        simulate(Pendulum(1.0), (0, 0.1), 1e-2, newton="quasi")
    integ = GeneralizedAlpha(Pendulum(1.0), 0.0, 0.02, 0.01)
    while integ.status == "running":
        integ.step()
    assert integ.status == "finished" and integ.t == 0.02 and integ.n_steps == 2
    with pytest.raises(RuntimeError):
        integ.step()


# --------------------------------------------------------------------------- accuracy
def test_consistent_initial_accelerations_nonlinear_constraint():
    # moving pendulum at 150 deg: zeta = 2 v.v by finite differences of C_q v
    P = Pendulum(np.radians(150), v0=2.0)
    integ = GeneralizedAlpha(P, 0.0, 1.0, 1e-3, start="consistent")
    q, v = P.initial_state()
    # exact: C_q a = -2 v.v; tension from the radial balance
    a, lam = integ.state.a, integ.state.lam
    assert 2 * q @ a == pytest.approx(-2 * v @ v, rel=1e-8)
    th = P.theta0
    tension = P.m * (v @ v) / P.L + P.m * G * np.cos(th)   # rod force on the mass, inward
    assert lam[0] == pytest.approx(tension / (2 * P.L), rel=1e-8)
    np.testing.assert_allclose(integ.constraint_acceleration_terms(0.0, q, v), [2 * v @ v],
                               rtol=1e-8)


@pytest.mark.parametrize("theta0_deg", [90.0, 150.0])
def test_pendulum_large_amplitude_period(theta0_deg):
    P = Pendulum(np.radians(theta0_deg))
    T = P.period()
    errors = []
    for h in (4e-3, 2e-3, 1e-3):
        ev = StateEvent(lambda t, q, v: q[0], direction=-1, name="x down")
        sol = simulate(P, (0.0, 1.3 * T), h, rho_inf=0.9, events=[ev])
        times = [e.t for e in sol.events]
        assert len(times) == 2   # at T/4 and 5T/4
        errors.append(abs((times[1] - times[0]) - T) / T)
        assert sol.stats["max_constraint_residual"] < 1e-10
    print(f"theta0={theta0_deg}: period relative errors {errors}")
    assert errors[-1] < 1e-4
    assert errors[0] > 3.0 * errors[1] > 9.0 * errors[2]   # ~h^2


def test_energy_conservation_rho_1_linear_chain():
    # undamped pinned spring chain: rho_inf = 1 is the trapezoidal rule, which conserves the
    # quadratic energy of a linear system exactly; rho_inf < 1 dissipates
    chain = SpringChain(10, c=0.0, forcing=0.0)
    sol = simulate(chain, (0.0, 20.0), 1e-2, rho_inf=1.0)
    E = sol.energy
    assert np.max(np.abs(E - E[0])) / E[0] < 1e-10
    assert np.max(sol.constraint_residual) < 1e-14   # pinned mass, every step
    lossy = simulate(chain, (0.0, 20.0), 1e-2, rho_inf=0.8)
    assert (lossy.energy[0] - lossy.energy[-1]) / lossy.energy[0] > 1e-3


def test_energy_conservation_rho_1_pendulum():
    # nonlinear constraint: energy error O(h^2) over one large-amplitude period
    P = Pendulum(np.radians(150))
    T = P.period()
    drift = []
    for h in (2e-3, 1e-3):
        with pytest.warns(AncflexWarning, match="rho_inf = 1"):
            sol = simulate(P, (0.0, T), h, rho_inf=1.0)
        drift.append(np.max(np.abs(sol.energy - sol.energy[0])) / (P.m * G * P.L))
        assert np.max(sol.constraint_residual) < 1e-10   # every step
    print(f"rho_inf=1 energy deviation / (m g L) over one period: {drift}")
    assert drift[-1] < 5e-5
    assert 3.5 < drift[0] / drift[1] < 4.5


@pytest.mark.filterwarnings("ignore:rho_inf = 1")
@pytest.mark.parametrize("rho_inf", [0.8, 1.0])
def test_second_order_convergence(rho_inf):
    P = Pendulum(np.radians(90))
    t_end = 1.0
    hs = np.array([4e-3, 2e-3, 1e-3])
    eq, ev = [], []
    for h in hs:
        sol = simulate(P, (0.0, t_end), h, rho_inf=rho_inf)
        assert sol.t[-1] == t_end
        q_ex, v_ex = P.exact(t_end)
        eq.append(np.linalg.norm(sol.q[-1] - q_ex))
        ev.append(np.linalg.norm(sol.v[-1] - v_ex))
    slope_q = np.polyfit(np.log(hs), np.log(eq), 1)[0]
    slope_v = np.polyfit(np.log(hs), np.log(ev), 1)[0]
    print(f"rho_inf={rho_inf}: observed order q {slope_q:.3f}, v {slope_v:.3f}")
    order = GeneralizedAlpha.order
    assert abs(slope_q - order) < 0.2, slope_q
    assert abs(slope_v - order) < 0.2, slope_v
    assert eq[-1] < 1e-5


def test_constraint_hessian_options_agree():
    # large step, so that s * d(C_q^T lam)/dq matters in the iteration matrix
    h = 0.05
    P = Pendulum(np.radians(150), hessian=False)
    ref = simulate(Pendulum(np.radians(150)), (0, 1), h)
    fd = simulate(P, (0, 1), h, constraint_hessian="fd")
    none = simulate(P, (0, 1), h, constraint_hessian="none")
    np.testing.assert_allclose(fd.q[-1], ref.q[-1], atol=1e-12)
    np.testing.assert_allclose(none.q[-1], ref.q[-1], atol=1e-7)   # Newton tolerance
    # finite differences give the exact Newton iteration; without the term it is slower
    assert fd.stats["n_newton"] == ref.stats["n_newton"]
    assert none.stats["n_newton"] > 1.2 * ref.stats["n_newton"]


def test_sparse_dense_and_modified_newton_agree():
    chain = SpringChain(30)
    dense = simulate(chain, (0, 0.2), 1e-3, linear_solver="dense")
    sparse = simulate(chain, (0, 0.2), 1e-3, linear_solver="sparse")
    modified = simulate(chain, (0, 0.2), 1e-3, newton="modified")
    np.testing.assert_allclose(sparse.q, dense.q, atol=1e-12)
    np.testing.assert_allclose(modified.q[-1], dense.q[-1], atol=1e-8)
    # linear system: modified Newton factors once; full Newton once per step
    assert modified.stats["n_factorizations"] == 1
    assert dense.stats["n_factorizations"] == dense.stats["n_steps"]
    assert np.all(np.abs(dense.q[:, 0]) < 1e-14)   # pinned mass stays put
    assert np.all(dense.n_active == 1)


# --------------------------------------------------------------------------- events
def test_free_fall_latch_event():
    y0, vx0, vy0, H, m = 1.0, 0.3, 0.5, 0.2, 2.0
    sysm = LatchedMasses([m], [0.0, y0], [vx0, vy0])
    ev = StateEvent(lambda t, q, v: q[1] - H, direction=-1,
                    action=lambda t, q, v: sysm.latch(0, q), name="latch")
    h = 1e-2
    sol = simulate(sysm, (0.0, 1.0), h, events=[ev])
    assert sol.success
    t_exact = (vy0 + np.sqrt(vy0**2 + 2 * G * (y0 - H))) / G
    (rec,) = sol.events
    assert abs(rec.t - t_exact) < 1e-6
    assert abs(rec.t / h - round(rec.t / h)) > 1e-3   # located inside a step, not at a node
    assert rec.n_constraints_before == 0 and rec.n_constraints_after == 2
    v_minus = np.array([vx0, vy0 - G * t_exact])
    np.testing.assert_allclose(rec.velocity_jump, -v_minus, atol=1e-6)
    # the impulse equals the change of momentum, and M dv = -C_q^T Lambda (C_q = I)
    np.testing.assert_allclose(rec.impulse, -m * v_minus, atol=1e-5)
    np.testing.assert_allclose(rec.multiplier_impulse, m * v_minus, atol=1e-5)
    # after the latch: at rest, the multipliers carry the weight (M a + lam = f)
    after = sol.t >= rec.t   # the state recorded at the event time is the post-event one
    np.testing.assert_allclose(sol.v[after], 0.0, atol=1e-12)
    np.testing.assert_allclose(sol.lam[after], np.tile([0.0, -m * G], (after.sum(), 1)),
                               rtol=1e-10, atol=1e-10)
    assert np.all(sol.n_active[~after] == 0) and np.all(sol.n_active[after] == 2)
    assert np.all(np.isnan(sol.lam[~after]))   # padding before the latch


def test_dumbbell_latch_projection_conserves_angular_momentum():
    # rotating, falling dumbbell (rod constraint); mass 0 is latched when it crosses y = 0
    m = [1.0, 3.0]
    q0 = [0.0, 0.5, 0.6, 0.9]
    v0 = [1.2, -0.4, 0.1, 2.0]
    sysm = LatchedMasses(m, q0, [0, 0, 0, 0], rods=[(0, 1)])
    # make v0 consistent with the rod (remove the stretching component)
    d = np.subtract(q0[:2], q0[2:])
    dv = np.subtract(v0[:2], v0[2:])
    dv_ok = dv - (dv @ d) / (d @ d) * d
    vcm = (m[0] * np.array(v0[:2]) + m[1] * np.array(v0[2:])) / sum(m)
    sysm.v0 = np.concatenate([vcm + m[1] / sum(m) * dv_ok, vcm - m[0] / sum(m) * dv_ok])
    ev = StateEvent(lambda t, q, v: q[1], direction=-1,
                    action=lambda t, q, v: sysm.latch(0, q), name="latch mass 0")
    sol = simulate(sysm, (0.0, 1.0), 2e-3, rho_inf=0.8, events=[ev])
    assert sol.success
    (rec,) = sol.events
    i = int(np.searchsorted(sol.t, rec.t))
    assert sol.t[i] == rec.t
    q = sol.q[i]
    v_plus = sol.v[i]
    v_minus = v_plus - rec.velocity_jump
    M = sysm.mass()
    # impulse = change of momentum = -C_q^T Lambda
    np.testing.assert_allclose(rec.impulse, M @ (v_plus - v_minus), atol=1e-12)
    Cq = sysm.constraint_jacobian(rec.t, q)
    np.testing.assert_allclose(rec.impulse, -Cq.T @ rec.multiplier_impulse, atol=1e-10)
    # the new velocity constraints hold: latched mass at rest, rod not stretching
    np.testing.assert_allclose(Cq @ v_plus, 0.0, atol=1e-12)
    assert abs(q[1]) < 1e-6
    # angular momentum about the latch point is conserved by the impact; energy is lost

    def ang_mom(v):
        P = q[:2]
        d = [q[2 * k:2 * k + 2] - P for k in range(2)]
        return sum(m[k] * (d[k][0] * v[2 * k + 1] - d[k][1] * v[2 * k]) for k in range(2))

    assert ang_mom(v_plus) == pytest.approx(ang_mom(v_minus), rel=1e-10)
    assert 0.5 * v_plus @ M @ v_plus < 0.5 * v_minus @ M @ v_minus
    # ragged multipliers: 1 before, 3 after; constraint drift tiny throughout
    assert set(sol.n_active[sol.t < rec.t]) == {1} and set(sol.n_active[sol.t >= rec.t]) == {3}
    assert sol.stats["max_constraint_residual"] < 1e-10
    # latched mass stays at rest, mass 1 swings on the rod about it
    assert np.max(np.abs(sol.q[sol.t > rec.t][:, :2] - q[:2])) < 1e-10


def test_time_event_switches_at_exact_time():
    sysm = LatchedMasses([1.0], [0.0, 0.0], [1.0, 2.0])
    T = 0.1234567
    ev = TimeEvent(T, action=lambda t, q, v: sysm.latch(0, q), name="lock")
    sol = simulate(sysm, (0.0, 0.3), 1e-2, events=[ev])
    (rec,) = sol.events
    assert rec.t == T and rec.kind == "time"
    assert T in sol.t
    np.testing.assert_allclose(sol.q[-1], [T, 2 * T - 0.5 * G * T**2], atol=1e-12)
    assert sol.t[-1] == 0.3


def test_terminal_event_stops():
    sysm = LatchedMasses([1.0], [0.0, 1.0], [0.0, 0.0])
    ev = StateEvent(lambda t, q, v: q[1], direction=-1, terminal=True, name="ground")
    sol = simulate(sysm, (0.0, 5.0), 1e-2, events=[ev])
    assert sol.status == 1 and sol.success
    assert sol.t[-1] == pytest.approx(np.sqrt(2 / G), abs=1e-8)


# --------------------------------------------------------------------------- failures
def test_newton_failure_names_time_and_keeps_results(tmp_path):
    path = tmp_path / "fail.h5"
    h = 0.01
    with pytest.raises(ConvergenceError, match=r"t=0\.06") as info:
        simulate(CubicSpring(), (0.0, 1.0), h, min_step=h, writer=path)
    err = info.value
    assert err.where.startswith("t=0.06") and err.iterations > 0 and err.residual > 0
    res = read_results(path)
    # steps t = 0, 0.01, ..., 0.05 were done before the failing step to 0.06
    np.testing.assert_allclose(res.t, np.arange(6) * h, atol=1e-14)
    assert res.status == -1 and not res.success and "t=0.05" in res.message
    assert res.stats["n_rejected"] == 1


def test_step_reduction_recovers():
    sol = simulate(CubicSpring(), (0.0, 0.1), 0.01)
    assert sol.success and sol.t[-1] == 0.1
    assert sol.stats["n_rejected"] > 0
    assert sol.stats["min_step_used"] < 0.01
    i_min = int(np.argmin(sol.h[1:])) + 1
    assert np.max(sol.h[i_min:]) > sol.h[i_min]   # the step grew again after the reduction
    # static equilibrium k3 x^3 = F0 is approached (x oscillates about it)
    x_eq = (1e8 / 1e6) ** (1 / 3)
    assert 0.0 < np.max(sol.q[:, 0]) < 2.5 * x_eq


def test_failure_without_throw_and_nan_detection():
    sol = simulate(CubicSpring(F0=0.0, nan_after=0.031), (0.0, 1.0), 0.01, throw=False)
    assert not sol.success and sol.status == -1
    assert "non-finite generalized force" in sol.message
    assert "t=0.03" in sol.message
    assert 0.03 <= sol.t[-1] < 0.031   # halved down to min_step in front of the NaN
