"""The geometric nested-dissection ordering of the sparse Cholesky factorisations
(``ordering='nested_dissection'``, ancflex.solvers.ordering): a permutation of the free
coordinates, a factor that solves the system, the AMD run's Newton iterations and trajectory;
bad options are named."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ancflex import InputError
from ancflex.integrate import simulate
from ancflex.integrate.generalized_alpha import GeneralizedAlpha
from ancflex.solvers.ordering import rcb_order

from .test_sparse_elimination import TIGHT, plate

pytest.importorskip("cvxopt", reason="the ordering is passed to CHOLMOD")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def integrator(n=6, ordering="nested_dissection", **kw):
    m, _ = plate(n=n)
    integ = GeneralizedAlpha(m, 0.0, 1.0, 1e-3, rho_inf=0.9, linear_solver="sparse",
                             sparse_solve="direct", ordering=ordering, **kw)
    integ.step()
    return m, integ


def test_dof_positions_are_the_nodes_reference_positions():
    m, _ = plate(n=2)
    m.finalize()
    X = m.dof_positions()
    assert X.shape == (m.ndof, 3)
    ref = m.q_ref.reshape(-1, 3)                       # one row per scalar coordinate
    for node, kinds in enumerate(m.node_kinds):
        for kind in kinds:
            for c in range(3):
                dof = m.scalar_index(node, kind) * 3 + c
                np.testing.assert_array_equal(X[dof], ref[m.scalar_index(node, "r")])


def test_nd_permutation_of_the_free_coordinates_and_separator_property():
    """A permutation of the free coordinates (the pin eliminated), used by CHOLMOD; and the
    nested-dissection property: in the order, the two halves before the top separator are not
    coupled to each other."""
    m, integ = integrator(n=6)
    lin = integ._lin
    assert integ._sparse_solver.ordering_used == "nested_dissection"
    E = lin.E
    assert E.free.size == m.ndof - 3
    np.testing.assert_array_equal(np.sort(E.perm), np.arange(E.free.size))
    # top level again: rcb_order of the same pattern is deterministic; its first split
    G = E.A_ff(lin.data).tocsr()
    G.data[:] = 1.0                                    # the pattern
    X = m.dof_positions()[E.free]
    perm = rcb_order(G, X, leaf=96)
    np.testing.assert_array_equal(perm, E.perm)
    ax = int(np.argmax(X.max(0) - X.min(0)))
    lo = X[:, ax] <= np.median(X[:, ax])
    hi_idx = np.flatnonzero(~lo)
    touch = np.asarray(abs(G[np.flatnonzero(lo)][:, hi_idx]).sum(axis=1)).ravel() > 0
    sep = np.flatnonzero(lo)[touch]
    rest = np.setdiff1d(np.arange(E.free.size), sep)
    np.testing.assert_array_equal(np.sort(perm[-sep.size:]), np.sort(sep))   # separator last
    a, b = np.flatnonzero(lo)[~touch], hi_idx
    assert a.size and b.size and rest.size == a.size + b.size
    assert abs(G[a][:, b]).sum() == 0.0                # the halves are decoupled


def test_nd_factor_solves_to_1e10():
    m, integ = integrator(n=6)
    lin = integ._lin
    assert lin.backend == "cholmod"
    A = lin.E.A_ff(lin.data)
    b = np.random.default_rng(1).standard_normal(A.shape[0])
    x = lin._solve_ff(b)
    assert np.linalg.norm(A @ x - b) <= 1e-10 * np.linalg.norm(b)


@pytest.mark.parametrize("sparse_solve,newton", [("direct", "full"), ("direct", "modified"),
                                                 ("pcg", "full")])
def test_nd_run_equals_amd_run(sparse_solve, newton):
    """Same steps, Newton iterations and factorisations; the trajectories agree to the Newton
    tolerance (the increments differ by round-off only)."""
    runs = []
    for ordering in ("amd", "nested_dissection"):
        m, _ = plate(n=6)
        runs.append(simulate(m, (0.0, 0.01), 1e-3, rho_inf=0.9, progress=False,
                             linear_solver="sparse", sparse_solve=sparse_solve, newton=newton,
                             ordering=ordering, **TIGHT))
    a, b = runs
    assert a.success and b.success
    assert np.max(np.abs(a.q - a.q[0])) > 1e-5
    for k in ("n_steps", "n_newton", "n_factorizations"):
        assert a.stats[k] == b.stats[k], k
    np.testing.assert_array_equal(a.t, b.t)
    tol = TIGHT["atol"] + TIGHT["rtol"] * np.max(np.abs(a.q))
    assert np.max(np.abs(a.q - b.q)) <= tol


def test_pcg_preconditioner_uses_nd():
    integ2 = GeneralizedAlpha(plate(n=6)[0], 0.0, 1.0, 1e-3, linear_solver="sparse",
                              sparse_solve="pcg", ordering="nested_dissection")
    integ2.step()
    pre = integ2._lin._pre
    assert pre.ordering == "nested_dissection"
    b = np.random.default_rng(3).standard_normal(integ2._lin.E.free.size)
    import scipy.sparse as sp
    s = integ2.beta * 1e-3**2 * (1.0 - integ2.alpha_f) / (1.0 - integ2.alpha_m)
    free = integ2._lin.E.free
    P = (sp.csr_matrix(integ2.M) + s * integ2._Kc).tocsr()[free][:, free]
    assert np.linalg.norm(P @ pre._solve_ff(b) - b) <= 1e-10 * np.linalg.norm(b)


def test_auto_picks_amd_on_small_models():
    _, integ = integrator(n=3, ordering="auto")
    assert integ._sparse_solver.ordering_used == "amd"


def test_bad_ordering_named():
    m, _ = plate(n=2)
    with pytest.raises(InputError, match="ordering"):
        GeneralizedAlpha(m, 0.0, 1.0, 1e-3, linear_solver="sparse", ordering="metis")


def test_nd_without_positions_named():
    class NoPositions:
        """A system without dof_positions (as a reduced model)."""

        def __init__(self, m):
            self._m = m

        def __getattr__(self, name):
            if name == "dof_positions":
                raise AttributeError(name)
            return getattr(self._m, name)

    m, _ = plate(n=2)
    m.finalize()
    with pytest.raises(InputError, match="ordering='nested_dissection' needs"):
        GeneralizedAlpha(NoPositions(m), 0.0, 1.0, 1e-3, linear_solver="sparse",
                         ordering="nested_dissection")


def test_scenario_key():
    from ancflex.errors import ScenarioError
    from ancflex.scenarios import load_scenario
    from ancflex.scenarios.dynamics import build_run
    run = build_run(load_scenario(EXAMPLES / "falling_plate.toml",
                                  overrides=["dynamics.ordering='nested_dissection'"]))
    assert run.options["ordering"] == "nested_dissection"
    with pytest.raises(ScenarioError, match="ordering"):
        build_run(load_scenario(EXAMPLES / "falling_plate.toml",
                                overrides=["dynamics.ordering='metis'"]))


def test_auto_threshold_direct_nd_preconditioner_amd(monkeypatch):
    """'auto' from ND_AUTO_MIN_NDOF free coordinates on: nested dissection for the iteration
    matrix, AMD kept for the scalar PCG preconditioner."""
    from ancflex.solvers import ordering
    monkeypatch.setattr(ordering, "ND_AUTO_MIN_NDOF", 100)
    _, integ = integrator(n=3, ordering="auto")
    assert integ._sparse_solver.ordering_used == "nested_dissection"
    integ2 = GeneralizedAlpha(plate(n=3)[0], 0.0, 1.0, 1e-3, linear_solver="sparse",
                              sparse_solve="pcg")
    integ2.step()
    assert integ2._lin.backend == "pcg" and integ2._lin._pre.ordering == "amd"


def test_cholmod_uses_the_given_permutation():
    """The permutation reaches CHOLMOD as given: a random order and the natural (banded) one
    fill more than the nested dissection of a plate (with the permutation ignored all three
    would be AMD's, equal)."""
    import cvxopt
    import cvxopt.cholmod as chm
    import scipy.sparse as sp

    from ancflex.solvers.ordering import cholmod_symbolic
    m, integ = integrator(n=6)
    lin = integ._lin
    L = sp.tril(lin.E.A_ff(lin.data), format="coo")
    fill = {}
    rand = np.random.default_rng(0).permutation(L.shape[0])
    for name, perm in (("nd", lin.E.perm), ("natural", np.arange(L.shape[0])), ("random", rand)):
        A = cvxopt.spmatrix(L.data, L.row.astype(int), L.col.astype(int), L.shape)
        F = cholmod_symbolic(chm, A, perm)
        chm.numeric(A, F)
        fill[name] = len(chm.getfactor(F).V)
    assert fill["nd"] < fill["natural"] and 2 * fill["nd"] < fill["random"]
    assert "nmethods" not in chm.options            # the option was restored
