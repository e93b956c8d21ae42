"""Plate frequencies converge to the references of docs/method.md section 7 under refinement."""
import numpy as np
import pytest

from ancflex import Material, Model, modal_analysis, rectangular_plate

E, NU, RHO, H, A = 2.0e11, 0.3, 7800.0, 0.01, 1.0
D = E * H**3 / (12 * (1 - NU**2))
#: converged conforming bicubic (BFS) values, docs/method.md section 7
CANTILEVER = np.array([3.471, 8.507, 21.29, 27.20])
SIMPLY_SUPPORTED = np.pi**2 * np.array([2.0, 5.0, 5.0, 8.0])   # (m^2 + n^2) for (1,1),(1,2),(2,1),(2,2)


def lambdas(n, support):
    m = Model(3)
    b = m.add_mesh(rectangular_plate(A, A, n, n), material=Material(E, RHO, NU), thickness=H)
    if support == "cantilever":
        m.fix(b.node_set("edge_x0"), ("r", "r_x", "r_y", "r_xy"))
    else:
        m.fix(b.node_set("edge_x0"), ("r", "r_y"))
        m.fix(b.node_set("edge_x1"), ("r", "r_y"))
        m.fix(np.setdiff1d(b.node_set("edge_y0"), b.node_set("corners")), ("r", "r_x"))
        m.fix(np.setdiff1d(b.node_set("edge_y1"), b.node_set("corners")), ("r", "r_x"))
        m.fix(b.node_set("corners"), ("r_x",))
    om = modal_analysis(m, 4).omega
    return om * A**2 * np.sqrt(RHO * H / D)


@pytest.mark.parametrize("support,ref", [("cantilever", CANTILEVER), ("simply_supported", SIMPLY_SUPPORTED)])
def test_square_plate_frequencies_converge(support, ref):
    errs = []
    print(f"\n{support}: lambda = omega a^2 sqrt(rho h / D), reference {np.round(ref, 3)}")
    for n in (2, 4, 8):
        lam = lambdas(n, support)
        err = np.abs(lam - ref) / ref
        errs.append(err.max())
        print(f"  {n:2d} x {n:<2d}  {np.round(lam, 3)}  max rel. error {err.max():.2e}")
    assert errs[-1] < 5e-3
    assert errs[2] <= errs[1] <= errs[0] or support == "cantilever"
