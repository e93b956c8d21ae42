"""HDF5 results files: round trip, ragged multipliers, events, crashed runs."""
from __future__ import annotations

import pathlib
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from ancflex.integrate import StateEvent, simulate
from ancflex.io.results import ResultsWriter, read_metadata, read_results

from .test_integrate import LatchedMasses, Pendulum


def _dumbbell():
    sysm = LatchedMasses([1.0, 2.0], [0.0, 0.3, 0.5, 0.6], [0.4, 0.0, -0.2, 0.6], rods=[(0, 1)])
    d = sysm.q0[:2] - sysm.q0[2:]
    dv = sysm.v0[:2] - sysm.v0[2:]
    sysm.v0[:2] -= (dv @ d) / (d @ d) * d    # consistent with the rod
    ev = StateEvent(lambda t, q, v: q[1], direction=-1,
                    action=lambda t, q, v: sysm.latch(0, q), name="latch")
    return sysm, ev


def test_round_trip_with_events_and_ragged_multipliers(tmp_path):
    path = tmp_path / "run.h5"
    sysm, ev = _dumbbell()
    sol = simulate(sysm, (0.0, 0.6), 5e-3, rho_inf=0.7, events=[ev], writer=path,
                   metadata={"scenario": "dumbbell", "seed_eq": 10})
    assert len(sol.events) == 1
    assert set(sol.n_active) == {1, 3}
    back = read_results(path)
    for name in ("t", "q", "v", "a", "lam", "n_active", "constraint_residual",
                 "velocity_constraint_residual", "energy", "h"):
        np.testing.assert_array_equal(getattr(back, name), getattr(sol, name), err_msg=name)
    assert np.isnan(back.lam[0, 1:]).all() and np.isfinite(back.lam[-1]).all()
    np.testing.assert_array_equal(back.multipliers(0), sol.multipliers(0))
    assert back.status == sol.status == 0 and back.success
    assert back.message == sol.message
    for k, val in sol.stats.items():
        assert back.stats[k] == pytest.approx(val), k
    (e0,), (e1,) = sol.events, back.events
    for k in ("name", "kind", "index", "t", "g", "n_constraints_before", "n_constraints_after",
              "terminal"):
        assert getattr(e1, k) == getattr(e0, k), k
    for k in ("velocity_jump", "impulse", "multiplier_impulse"):
        np.testing.assert_array_equal(getattr(e1, k), getattr(e0, k))
    meta = read_metadata(path)
    assert meta["method"] == "generalized-alpha" and meta["rho_inf"] == 0.7
    assert meta["scenario"] == "dumbbell" and meta["complete"]
    assert meta["ndof"] == 4


def test_writer_by_hand_widens_multipliers(tmp_path):
    path = tmp_path / "hand.h5"
    with ResultsWriter(path, flush_every=2) as w:
        w.begin(2)
        w.append(0.0, [1, 2], [0, 0], [0, 0], [], energy=1.0)
        w.append(0.1, [1, 2], [0, 0], [0, 0], [5.0, 6.0, 7.0], energy=2.0)
        w.append(0.2, [1, 3], [0, 1], [0, 0], [8.0])
        w.finish(status=0, message="ok", stats={"n_steps": 2})
    res = read_results(path)
    np.testing.assert_array_equal(res.n_active, [0, 3, 1])
    np.testing.assert_array_equal(res.lam, [[np.nan] * 3, [5, 6, 7], [8, np.nan, np.nan]])
    np.testing.assert_array_equal(res.energy, [1.0, 2.0, np.nan])
    assert res.stats == {"n_steps": 2}


def test_energy_absent_reads_as_none(tmp_path):
    P = Pendulum(1.0)
    del_energy = type("NoEnergy", (), {k: getattr(P, k) for k in (
        "ndof", "initial_state", "mass", "force", "force_jacobians", "n_constraints",
        "constraints", "constraint_jacobian", "constraint_time_derivative")})
    sol = simulate(del_energy(), (0, 0.05), 1e-2, writer=tmp_path / "e.h5")
    assert sol.energy is None
    assert read_results(tmp_path / "e.h5").energy is None


def test_crashed_process_keeps_flushed_steps(tmp_path):
    # the process dies (os._exit) after 20 steps without closing the file
    path = tmp_path / "crash.h5"
    root = pathlib.Path(__file__).resolve().parents[1]
    script = textwrap.dedent(f"""
        import os, sys
        sys.path.insert(0, {str(root)!r})
        from tests.test_integrate import Pendulum
        from ancflex.integrate import simulate
        from ancflex.io.results import ResultsWriter
        w = ResultsWriter({str(path)!r}, flush_every=1)
        simulate(Pendulum(1.0), (0.0, 1.0), 1e-3, writer=w,
                 callback=lambda integ: os._exit(3) if integ.n_steps == 20 else None)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 3, proc.stderr
    res = read_results(path)
    assert res.t.size == 21     # initial state + 20 steps, each flushed
    np.testing.assert_allclose(res.t, np.arange(21) * 1e-3, atol=1e-15)
    assert res.status == -1 and not res.success and "incomplete" in res.message
    assert not read_metadata(path)["complete"]


def test_progress_bar(capsys):
    sol = simulate(Pendulum(1.0), (0.0, 0.05), 1e-2, progress=True)
    assert sol.success
    err = capsys.readouterr().err
    assert "t=0.05/0.05 s" in err
    simulate(Pendulum(1.0), (0.0, 0.05), 1e-2, progress=False)
    assert capsys.readouterr().err == ""
