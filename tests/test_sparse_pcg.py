"""Conjugate gradients preconditioned by the constant part of the iteration matrix
(``sparse_solve='pcg'``, ancflex.solvers._sparse) give the direct Cholesky path's Newton
iterations and trajectory; bad options are named; failures fall back to the direct solve."""
from __future__ import annotations

import numpy as np
import pytest

from ancflex import InputError
from ancflex.integrate import generalized_alpha as ga_mod
from ancflex.integrate import simulate
from ancflex.integrate.generalized_alpha import GeneralizedAlpha
from ancflex.solvers import _sparse

from .test_sparse_elimination import TIGHT, assert_same, plate

pytest.importorskip("cvxopt", reason="PCG is preconditioned by a CHOLMOD factor")


def run(m, steps=15, h=1e-3, **kw):
    return simulate(m, (0.0, steps * h), h, rho_inf=0.9, progress=False, linear_solver="sparse",
                    **TIGHT, **kw)


@pytest.mark.parametrize("damping", [(0.0, 0.0), (0.5, 1e-3)])
@pytest.mark.parametrize("newton", ["full", "modified"])
def test_pcg_same_iterations_and_trajectory_as_direct(damping, newton):
    """Same Newton iteration count and factor refreshes, same trajectory to 1e-10 (far below
    the Newton tolerance: the PCG increments are exact to |r| <= 1e-10 |b|)."""
    a = run(plate(damping=damping)[0], sparse_solve="direct", newton=newton)
    b = run(plate(damping=damping)[0], sparse_solve="pcg", newton=newton)
    assert_same(a, b)
    for k in ("n_steps", "n_newton", "n_factorizations"):
        assert a.stats[k] == b.stats[k], k
    assert b.stats["n_pcg_iterations"] >= b.stats["n_pcg_solves"] > 0
    assert b.stats["n_pcg_fallbacks"] == 0
    # the constant part is factorised once per step size, not per iteration
    assert b.stats["n_preconditioner_factorizations"] == 1


def test_pcg_backend_and_eigenvalue_bound():
    """The iteration matrix uses PCG; CG on an SPD matrix whose preconditioned spectrum lies
    in [1, kmax] converges at least like ((sqrt k - 1)/(sqrt k + 1))^j: measured against the
    bound from the exact generalized eigenvalues at the release."""
    import scipy.linalg as sla
    import scipy.sparse as sp
    m, _ = plate(n=3)
    integ = GeneralizedAlpha(m, 0.0, 1.0, 1e-3, rho_inf=1.0, linear_solver="sparse",
                             sparse_solve="pcg")
    integ.step()
    assert integ._sparse_solver.backend_used == "pcg"
    lin = integ._lin
    free = lin.E.free
    A = lin._A.toarray()[np.ix_(free, free)]
    s = integ.beta * 1e-3**2 * (1.0 - integ.alpha_f) / (1.0 - integ.alpha_m)
    P = (sp.csr_matrix(integ.M) + s * integ._Kc).toarray()[np.ix_(free, free)]
    b = np.random.default_rng(2).standard_normal(free.size)
    # the preconditioner (a factor of the scalar matrix, applied to the 3 components) is P^-1
    assert np.linalg.norm(P @ lin._pre._solve_ff(b) - b) <= 1e-10 * np.linalg.norm(b)
    ev = sla.eigvalsh(A, P)
    assert ev.min() > 0.99 and ev.max() < 2.0       # the constant part dominates at h = 1e-3
    kappa = ev.max() / ev.min()
    rate = (np.sqrt(kappa) - 1.0) / (np.sqrt(kappa) + 1.0)
    b = np.random.default_rng(1).standard_normal(free.size)
    own = integ._sparse_solver
    n0 = own.n_pcg_iterations
    x = lin._pcg(b)
    its = own.n_pcg_iterations - n0
    assert np.linalg.norm(A @ x - b) <= 1e-10 * np.linalg.norm(b) * 1.0001
    # A-norm error bound 2 rate^j, and |r| <= sqrt(cond(A)) * that: j below the bound's count
    bound = np.log(1e-10 / (2.0 * np.sqrt(np.linalg.cond(A)))) / np.log(rate)
    assert its <= np.ceil(bound) + 1


def test_pcg_failure_falls_back_to_direct():
    """One PCG iteration per solve cannot reach 1e-10: every solve falls back to the Cholesky
    factorisation, and the trajectory is the direct one."""
    a = run(plate()[0], steps=5, sparse_solve="direct")
    b = run(plate()[0], steps=5, sparse_solve="pcg", pcg_maxiter=1)
    assert_same(a, b)
    assert b.stats["n_pcg_fallbacks"] > 0


def test_auto_picks_pcg_by_size_and_switches_on_slow_convergence(monkeypatch):
    m, _ = plate(n=3)
    assert GeneralizedAlpha(m, 0.0, 1.0, 1e-3, linear_solver="sparse").sparse_solve == "direct"
    monkeypatch.setattr(ga_mod, "PCG_AUTO_MIN_NDOF", 50)
    integ = GeneralizedAlpha(plate(n=3)[0], 0.0, 1.0, 1e-3, linear_solver="sparse")
    assert integ.sparse_solve == "pcg"
    # modified Newton re-uses its factorisation: cheaper per iteration than PCG
    assert GeneralizedAlpha(plate(n=3)[0], 0.0, 1.0, 1e-3, linear_solver="sparse",
                            newton="modified").sparse_solve == "direct"
    integ.step()
    assert integ._sparse_solver.backend_used == "pcg"
    # a preconditioner that needs more than AUTO_SWITCH_ITERATIONS: switch to direct
    monkeypatch.setattr(_sparse, "AUTO_SWITCH_ITERATIONS", 1)
    integ = GeneralizedAlpha(plate(n=3)[0], 0.0, 1.0, 1e-3, linear_solver="sparse")
    integ.step()
    integ.step()
    assert integ.stats["pcg_switched_to_direct"]
    assert integ._sparse_solver.backend_used == "cholmod"


def test_non_symmetric_matrix_is_not_solved_by_pcg():
    """A follower pressure makes the tangent non-symmetric: SuperLU, not PCG."""
    m, body = plate()
    m.add_pressure("plate", 5.0)
    integ = GeneralizedAlpha(m, 0.0, 1.0, 1e-3, linear_solver="sparse", sparse_solve="pcg")
    integ.step()
    assert integ._sparse_solver.backend_used == "superlu"


@pytest.mark.parametrize("bad, name", [(dict(sparse_solve="cg"), "sparse_solve"),
                                       (dict(sparse_solve="pcg", pcg_rtol=0.0), "pcg_rtol"),
                                       (dict(pcg_rtol=2.0), "pcg_rtol"),
                                       (dict(sparse_solve="pcg", pcg_maxiter=0), "pcg_maxiter"),
                                       (dict(pcg_wtol=-1.0), "pcg_wtol")])
def test_bad_options_are_named(bad, name):
    with pytest.raises(InputError, match=name):
        GeneralizedAlpha(plate()[0], 0.0, 1.0, 1e-3, linear_solver="sparse", **bad)


def test_weighted_stop_saves_iterations_not_accuracy():
    """The weighted stop (the last PCG update below pcg_wtol in the Newton test's weights)
    takes fewer PCG iterations than the residual test alone, with the same Newton iterations
    and trajectory to 1e-10."""
    a = run(plate()[0], sparse_solve="pcg", pcg_wtol=0.0)
    b = run(plate()[0], sparse_solve="pcg")
    assert_same(a, b)
    assert a.stats["n_newton"] == b.stats["n_newton"]
    assert b.stats["n_pcg_iterations"] < a.stats["n_pcg_iterations"]


def test_scenario_key_sparse_solve(tmp_path):
    from ancflex.errors import ScenarioError
    from ancflex.scenarios import build_run, load_scenario

    from .test_run_cli import TINY, write
    base = TINY[: TINY.index("[dynamics]")]
    dyn = "[dynamics]\nt_end = 0.01\nh = 1e-3\nlinear_solver = 'sparse'\n"
    with pytest.raises(ScenarioError) as err:
        load_scenario(write(tmp_path, base + dyn + "sparse_solve = 'cg'\n"))
    assert err.value.key == "dynamics.sparse_solve" and "one of" in str(err.value)
    run = build_run(load_scenario(write(tmp_path, base + dyn + "sparse_solve = 'pcg'\n")))
    assert run.options["sparse_solve"] == "pcg"
    sol = simulate(run.model, run.t_span, run.h, progress=False, **run.options)
    assert sol.success and sol.stats["n_pcg_iterations"] > 0


def test_drive_of_one_component_uses_full_preconditioner():
    """A drive of one component (a time-dependent fixed increment, dq_F != 0) leaves the
    fixed set without whole (x, y, z) triples: the constant part is then factorised on the
    coordinates (not as p (x) I3), and PCG still gives the direct path's trajectory."""
    def build():
        m, body = plate()
        z0 = m.reference_coordinates()[m.dofs(body.node_set("corner_01"), ("r",), [2])]
        m.prescribe(body.node_set("corner_01"), ("r",), [2],
                    lambda t: (z0 + 0.02 * (1.0 - np.cos(20 * t)), 0.4 * np.sin(20 * t) * np.ones(1),
                               8.0 * np.cos(20 * t) * np.ones(1)))
        return m
    a = run(build(), sparse_solve="direct")
    b = run(build(), sparse_solve="pcg")
    assert_same(a, b)
    assert a.stats["n_newton"] == b.stats["n_newton"]
    integ = GeneralizedAlpha(build(), 0.0, 1.0, 1e-3, linear_solver="sparse", sparse_solve="pcg")
    integ.step()
    assert integ._sparse_solver.backend_used == "pcg"
    assert isinstance(integ._lin._pre, _sparse.EliminatedFactor)
