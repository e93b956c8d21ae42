"""Static and modal solvers: analytic plate bending, sparse vs dense eigensolvers, failures."""
import numpy as np
import pytest

from ancflex import (
    ConvergenceError,
    Material,
    Model,
    modal_analysis,
    rectangular_plate,
    solve_static,
)

E, NU, RHO, H, A = 2.0e11, 0.3, 7800.0, 0.01, 1.0
D = E * H**3 / (12 * (1 - NU**2))


def simply_supported(n, p=None):
    m = Model(3)
    b = m.add_mesh(rectangular_plate(A, A, n, n), material=Material(E, RHO, NU), thickness=H, name="p")
    m.fix(b.node_set("edge_x0"), ("r", "r_y"))
    m.fix(b.node_set("edge_x1"), ("r", "r_y"))
    m.fix(np.setdiff1d(b.node_set("edge_y0"), b.node_set("corners")), ("r", "r_x"))
    m.fix(np.setdiff1d(b.node_set("edge_y1"), b.node_set("corners")), ("r", "r_x"))
    m.fix(b.node_set("corners"), ("r_x",))
    if p is not None:
        m.add_pressure("p", p)
    return m, b


def navier_center_deflection(p, terms=99):
    """Navier's double series for a uniformly loaded simply supported square plate."""
    w = 0.0
    for mm in range(1, terms + 1, 2):
        for nn in range(1, terms + 1, 2):
            w += (16 * p / (np.pi**6 * D * mm * nn * (mm**2 + nn**2) ** 2)
                  * np.sin(mm * np.pi / 2) * np.sin(nn * np.pi / 2)) * A**4
    return w


def test_pressure_on_simply_supported_plate_matches_navier():
    p = 1.0            # Pa: deflection ~ 1e-7 m, the linear regime
    w_ref = navier_center_deflection(p)
    errs = []
    for n in (4, 8):
        m, b = simply_supported(n, p)
        res = solve_static(m, n_steps=1)
        c = b.node_set("center")
        w = (m.node_positions(res.q_final, c) - m.node_positions(m.reference_coordinates(), c))[0, 2]
        errs.append(abs(w - w_ref) / w_ref)
        print(f"{n}x{n}: w = {w:.6e}, Navier {w_ref:.6e}, rel. error {errs[-1]:.2e}")
    assert errs[1] < 1e-3 and errs[1] < errs[0]


def test_pressure_tangent_matches_finite_difference(rng):
    m, b = simply_supported(2, 1e3)
    q = m.reference_coordinates() + 1e-2 * rng.standard_normal(m.ndof)
    ld = m.loads[0]
    K = ld.tangent(0.0, q).toarray()
    eps = 1e-7
    for j in rng.choice(m.ndof, 10, replace=False):
        d = np.zeros(m.ndof)
        d[j] = eps
        fd = (ld.force(0.0, q + d) - ld.force(0.0, q - d)) / (2 * eps)
        assert np.abs(fd - K[:, j]).max() < 1e-6 * np.abs(K).max()


def test_sparse_shift_invert_equals_dense_eigensolver():
    m, _ = simply_supported(6)
    dense = modal_analysis(m, 6, dense=True).omega
    sparse = modal_analysis(m, 6, dense=False).omega
    assert np.allclose(sparse, dense, rtol=1e-9)
    exact = np.pi**2 * np.array([2, 5, 5, 8, 10, 10]) / A**2 * np.sqrt(D / (RHO * H))
    assert np.allclose(dense, exact, rtol=5e-3)


def test_unsupported_plate_has_six_rigid_modes():
    m = Model(3)
    m.add_mesh(rectangular_plate(A, A, 2, 2), material=Material(E, RHO, NU), thickness=H)
    om = modal_analysis(m, 7).omega
    # omega^2 of a rigid mode is round-off of the stiff membrane part (~1e-16 of its largest
    # eigenvalue), i.e. ~1e-6 of the first elastic omega here; an elastic mode would be O(1)
    assert np.all(om[:6] < 1e-4 * om[6])
    assert om[6] > 0.5 * om[5] * 1e4


def test_static_failure_says_which_load_step():
    m = Model(3)
    b = m.add_mesh(rectangular_plate(1.0, 0.1, 4, 1), material=Material(1e6, 1000.0, 0.3), thickness=0.01)
    m.fix(b.node_set("edge_x0"), ("r", "r_x", "r_y", "r_xy"))
    for n in b.node_set("edge_x1"):
        m.add_nodal_force(int(n), [0.0, 0.0, -1e5])
    with pytest.raises(ConvergenceError, match="static load factor 1"):
        solve_static(m, n_steps=1, max_cuts=0, max_iter=3)


def test_free_body_static_problem_reports_singularity():
    m = Model(3)
    b = m.add_mesh(rectangular_plate(1.0, 1.0, 1, 1), material=Material(1e6, 1000.0, 0.3), thickness=0.01)
    m.add_nodal_force(int(b.node_set("corner_11")[0]), [0.0, 0.0, -1.0])
    with pytest.raises(ConvergenceError, match="singular"):
        solve_static(m, n_steps=1, max_cuts=0)
