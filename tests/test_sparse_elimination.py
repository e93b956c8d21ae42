"""The sparse path with fixed coordinates eliminated (ancflex.solvers._sparse) gives the same
trajectories as SuperLU on the full saddle-point system, with Cholesky (CHOLMOD) when the
iteration matrix is symmetric and SuperLU otherwise or without cvxopt."""
from __future__ import annotations

import sys

import numpy as np
import pytest
import scipy.sparse as sp

from ancflex import Material, Model, rectangular_plate
from ancflex.integrate import simulate
from ancflex.integrate.generalized_alpha import GeneralizedAlpha
from ancflex.solvers import _sparse

try:
    import cvxopt  # noqa: F401
    HAVE_CVXOPT = True
except ImportError:  # pragma: no cover
    HAVE_CVXOPT = False

#: tight Newton tolerances: both paths converge to the same discrete solution, so the
#: comparison measures the linear algebra, not where Newton happened to stop
TIGHT = dict(rtol=1e-10, atol=1e-12)


def plate(n=3, damping=(0.0, 0.0)) -> tuple[Model, object]:
    m = Model(3)
    body = m.add_mesh(rectangular_plate(0.3, 0.3, n, n), material=Material(1.0e5, 7810.0, 0.3),
                      thickness=0.01, name="plate")
    m.fix(body.node_set("corner_00"), ("r",))
    m.set_gravity([0.0, 0.0, -9.81])
    m.rayleigh = damping
    return m, body


def run(m, steps=10, h=1e-3, **kw):
    return simulate(m, (0.0, steps * h), h, rho_inf=0.9, progress=False, linear_solver="sparse",
                    **TIGHT, **kw)


def backend_of(m, **kw) -> str:
    integ = GeneralizedAlpha(m, 0.0, 1.0, 1e-3, linear_solver="sparse", **kw)
    integ.step()
    return integ._sparse_solver.backend_used


def assert_same(a, b, tol=1e-10):
    assert a.success and b.success
    assert np.max(np.abs(a.q - a.q[0])) > 1e-5             # the plate did move
    np.testing.assert_array_equal(a.t, b.t)
    assert np.max(np.abs(a.q - b.q)) <= tol
    assert np.max(np.abs(a.v - b.v)) <= 1e3 * tol         # v ~ (q - q_t) / (beta h)
    lam_scale = max(1.0, float(np.nanmax(np.abs(a.lam))))
    assert np.nanmax(np.abs(a.lam - b.lam)) <= tol * lam_scale


@pytest.mark.parametrize("damping", [(0.0, 0.0), (0.5, 1e-3)])
def test_pinned_plate_same_trajectory_as_saddle_superlu(damping):
    m1, _ = plate(damping=damping)
    m2, _ = plate(damping=damping)
    ref = run(m1, eliminate_fixed=False)
    new = run(m2)
    assert_same(ref, new)
    # M + s K + s gamma/(beta h) D is symmetric (Rayleigh damping): Cholesky
    assert backend_of(m2) == ("cholmod" if HAVE_CVXOPT else "superlu")


def test_general_rows_and_drive_kept_in_reduced_saddle():
    """A coupling (two-entry rows) stays as a multiplier on the free coordinates; a drive
    (single-coordinate, time-dependent: Delta q_F != 0) and the pin are eliminated."""
    def build():
        m, body = plate()
        q0 = m.reference_coordinates()
        a = m.dofs(body.node_set("corner_10"), ("r",), [2])
        b = m.dofs(body.node_set("corner_11"), ("r",), [2])
        m.couple(body.node_set("corner_10"), body.node_set("corner_11"), ("r",), keep_offset=True)
        drv = m.dofs(body.node_set("corner_01"), ("r",), [2])
        z0 = q0[drv]
        m.prescribe(body.node_set("corner_01"), ("r",), [2],
                    lambda t: (z0 + 0.02 * (1.0 - np.cos(20 * t)), 0.4 * np.sin(20 * t) * np.ones(1),
                               8.0 * np.cos(20 * t) * np.ones(1)))
        assert a.size == b.size == 1
        return m
    m1, m2 = build(), build()
    ref = run(m1, eliminate_fixed=False)
    new = run(m2)
    assert_same(ref, new)
    assert backend_of(build()) == "superlu"      # indefinite reduced saddle: LU


def test_unsymmetric_tangent_uses_lu_and_agrees():
    """A follower pressure makes the tangent unsymmetric: no Cholesky, same trajectory."""
    def build():
        m, _ = plate()
        m.add_pressure("plate", 50.0)
        return m
    ref = run(build(), eliminate_fixed=False)
    new = run(build())
    assert_same(ref, new)
    assert backend_of(build()) == "superlu"


def test_fallback_without_cvxopt(monkeypatch):
    """With cvxopt missing (its import fails) the symmetric case falls back to SuperLU on the
    eliminated matrix, with the same trajectory."""
    m1, _ = plate()
    ref = run(m1, eliminate_fixed=False)
    monkeypatch.setitem(sys.modules, "cvxopt", None)
    monkeypatch.setitem(sys.modules, "cvxopt.cholmod", None)
    assert _sparse.symmetric_backend() == "superlu"
    m2, _ = plate()
    new = run(m2)
    assert_same(ref, new)
    assert backend_of(plate()[0]) == "superlu"


def test_eliminated_solve_equals_saddle_solve():
    """One solve: x from the eliminated factorisation solves the full saddle system (also
    with a non-zero right-hand side on the constraint rows and a redundant pin)."""
    m, body = plate(n=3)
    m.fix(body.node_set("corner_00"), ("r",), [0])          # fixes a coordinate twice
    m.fix(body.node_set("corner_11"), ("r_x",))
    q, v = m.initial_state()
    K, _ = m.force_jacobians(0.0, q, v)
    Cq = sp.csr_matrix(m.constraint_jacobian(0.0, q))
    A = sp.csr_matrix(m.mass()) + 1e-6 * sp.csr_matrix(K)
    rng = np.random.default_rng(1)
    # the duplicated pin row makes the saddle system singular, as it does for the full LU
    solver = _sparse.SparseIterationSolver()
    with pytest.raises(Exception, match="singular"):
        solver.factor([(m.mass(), 1.0), (K, 1e-6)], Cq)
    keep = np.ones(Cq.shape[0], dtype=bool)
    keep[3] = False                                         # row of the second fix
    Cq2 = Cq[np.flatnonzero(keep)]
    S2 = sp.bmat([[A, Cq2.T], [Cq2, None]], format="csc").toarray()
    b2 = rng.standard_normal(S2.shape[0])
    x = solver.factor([(m.mass(), 1.0), (K, 1e-6)], Cq2).solve(b2)
    assert np.linalg.norm(S2 @ x - b2) <= 1e-10 * np.linalg.norm(b2)
