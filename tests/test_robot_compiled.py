"""The robot on the compiled generalized-alpha path: the compiled drag and floor contact
equal the Python classes (force and Jacobians), and a robot run with a located landing, a
release and a lock equals the Python path (same Newton iterations, events, trajectory)."""
import numpy as np
import pytest

from ancflex import Material, Model
from ancflex.drag import QuadraticDrag
from ancflex.elements.cable import Section
from ancflex.floor_contact import FloorContact
from ancflex.mesh.lines import straight_line

pytest.importorskip("numba")
from numba import njit

from ancflex.integrate._extra_compiled import (
    CompiledExtraForces,
    extra_arrays,
    extra_tangent,
)


@njit
def _tangent(q, v, ext, A, bw, s, sgv):
    extra_tangent(q, v, ext, A, bw, s, sgv)


def _lying_strip(dim, n=6):
    m = Model(dim=dim)
    end = [0.35] + [0.0] * (dim - 1)
    sec = Section.rectangle(6e-4, 6e-4) if dim == 3 else Section.rectangle(6e-4, 0.02)
    body = m.add_mesh(straight_line([0.0] * dim, end, n), material=Material(E=110e9, rho=8800.0),
                      name="strip", section=sec)
    m.finalize()
    m.extra_forces.append(QuadraticDrag(m, ["strip"], cd=2.0, width=0.02))
    m.extra_forces.append(FloorContact(m, body.nodes, floor=0.0, k=2e3, b=5.0, mu=0.5, v_eps=0.01))
    return m, body


def _dense(A, n, bw):
    D = np.zeros((n, n))
    for i in range(n):
        for j in range(max(0, i - bw), min(n, i + bw + 1)):
            D[i, j] = A[i, bw + j - i]
    return D


@pytest.mark.parametrize("dim", [2, 3])
def test_compiled_drag_and_floor_equal_the_python_classes(dim):
    """Force, df/dq and df/dv of the compiled kernels equal the sum of QuadraticDrag and
    FloorContact (some nodes in contact and sliding, some approaching, some leaving)."""
    m, body = _lying_strip(dim)
    rng = np.random.default_rng(3)
    q = m.reference_coordinates() + 1e-3 * rng.normal(size=m.ndof)
    v = 0.3 * rng.normal(size=m.ndof)
    fc = m.extra_forces[1]
    assert 2 <= np.count_nonzero(fc.normal_forces(q, v)) < len(body.nodes)
    f_py = sum(ef.force(0.0, q, v) for ef in m.extra_forces)
    f_c = CompiledExtraForces(m).force(0.0, q, v)
    assert np.max(np.abs(f_c - f_py)) <= 1e-13 * np.max(np.abs(f_py))
    ext = extra_arrays(m)
    n, bw = m.ndof, 4 * dim - 1
    Jq = sum(ef.jacobians(0.0, q, v)[0] for ef in m.extra_forces
             if ef.jacobians(0.0, q, v)[0] is not None).toarray()
    Jv = sum(ef.jacobians(0.0, q, v)[1] for ef in m.extra_forces).toarray()
    for s, sgv in ((1.0, 0.0), (0.0, 1.0), (0.3, 2.0)):
        A = np.zeros((n, 2 * bw + 1))
        _tangent(q, v, ext, A, bw, s, sgv)
        ref = -(s * Jq + sgv * Jv)
        assert np.max(np.abs(_dense(A, n, bw) - ref)) <= 1e-13 * np.max(np.abs(ref))


def test_unsupported_extra_force_names_itself():
    from ancflex.integrate._extra_compiled import extra_reason
    m, _ = _lying_strip(2)

    class Wind:
        def force(self, t, q, v):
            return np.zeros(q.size)

        def jacobians(self, t, q, v):
            return None, None

    m.extra_forces.append(Wind())
    assert "Wind" in extra_reason(m)


@pytest.fixture(scope="module")
def both_paths():
    """A strongly excited heuristic robot (gain 40) whose tip lands at 1.0005 s, is
    released 0.1 s later and locked (wrist): compiled and Python path."""
    from ancflex.reproduce.robot import FlippingRobot, energy_balance, simulate_robot
    out = {}
    for comp in ("auto", False):
        cfg = FlippingRobot(controller="heuristic", gain=40.0, perturbation=0.05, t_end=1.15,
                            latch_delay=0.1, landing_side=0)
        m, ctl, body, info, sol, rows = simulate_robot(cfg, progress=False, compiled=comp)
        out[comp] = (sol, ctl, energy_balance(m, sol, rows))
    return out


def test_robot_run_takes_the_compiled_path(both_paths):
    assert both_paths["auto"][0].stats["compiled"] is True
    assert both_paths[False][0].stats["compiled"] is False


def test_compiled_robot_equals_the_python_path(both_paths):
    """Same steps, event trials and events, Newton iterations and tangents to one; the landing located at the
    same time to 1e-10 s; the trajectory to 1e-9 relative before the landing and 1e-8 after
    it, the energy terms to 1e-8 (measured: 2e-10 before, 5.6e-10 after, the landing 2.5e-12 s
    apart).  The differences are round-off amplified by the run, not a different model: the
    Python path itself moves by as much when one initial coordinate is changed by one ulp
    (default robot, 0.2 s: 1.8e-13 in q from the ulp, 2e-13 compiled vs Python)."""
    (a, ca, ea), (b, cb, eb) = both_paths["auto"], both_paths[False]
    assert a.success and b.success
    for k in ("n_steps", "n_event_trials", "n_rejected"):
        assert a.stats[k] == b.stats[k], k
    # one Newton convergence test in the run may be decided differently at round-off (with the
    # error-checked step regrowth: 4313 against 4312 iterations in 1459 steps); a different
    # algorithm would differ in many steps and in the trajectory checked below
    for k in ("n_newton", "n_jac", "n_factorizations"):
        assert abs(a.stats[k] - b.stats[k]) <= 1, k
    assert [e["event"] for e in ca.log] == [e["event"] for e in cb.log] == ["landing", "release", "lock"]
    for x, y in zip(ca.log, cb.log):
        assert abs(x["t"] - y["t"]) <= 1e-10
    assert a.t.shape == b.t.shape and np.max(np.abs(a.t - b.t)) <= 1e-10
    before = a.t < ca.log[0]["t"] - 1e-6
    assert np.max(np.abs(a.q[before] - b.q[before])) <= 1e-9 * np.max(np.abs(b.q))
    assert np.max(np.abs(a.q - b.q)) <= 1e-8 * np.max(np.abs(b.q))
    assert np.max(np.abs(a.energy - b.energy)) <= 1e-8 * np.max(np.abs(b.energy))
    for k in ("delta_energy", "work_constraints_drive", "dissipated_structural",
              "work_drag_and_floor", "impact_jumps"):
        assert abs(ea[k] - eb[k]) <= 1e-8 * abs(eb[k]), k


def test_compiled_reduced_robot_equals_the_python_path():
    """The Craig-Bampton robot (14 DOF, drag and floor evaluated at ``T e`` and projected):
    compiled (exact reduced tensors) and Python (full-coordinate force) paths take the same
    Newton iterations and give the same trajectory to 1e-10 relative (measured 2e-12)."""
    from ancflex.reproduce.robot import FlippingRobot, simulate_robot
    sols = {}
    for comp in ("auto", False):
        cfg = FlippingRobot(t_end=0.3)
        *_, sol, _ = simulate_robot(cfg, progress=False, reduced=True, compiled=comp)
        sols[comp] = sol
    a, b = sols["auto"], sols[False]
    assert a.stats["compiled"] is True and b.stats["compiled"] is False
    for k in ("n_steps", "n_newton", "n_factorizations", "n_rejected"):
        assert a.stats[k] == b.stats[k], k
    assert np.max(np.abs(a.q - b.q)) <= 1e-10 * np.max(np.abs(b.q))
