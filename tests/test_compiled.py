"""The compiled generalized-alpha path (ancflex.integrate._compiled) against the Python one.

Both run the same algorithm with the same tolerances, so they must take the same Newton
iterations, tangent evaluations and factorisations, and the trajectories may differ only by
round-off (summation order of the compiled kernels, banded LU of the eliminated system
instead of the LU of the saddle-point matrix).  Systems without a compiled description must
take the Python path and say why.
"""
from __future__ import annotations

import logging
import warnings

import numpy as np
import pytest

from ancflex import Material, Model
from ancflex.errors import InputError
from ancflex.integrate import GeneralizedAlpha, StateEvent, TimeEvent, simulate
from ancflex.mesh.base import ElementBlock, Mesh

pytest.importorskip("numba")

G = 9.81
COUNTERS = ("n_steps", "n_newton", "n_jac", "n_factorizations", "n_rejected", "n_force",
            "n_events", "n_event_trials")


def line_mesh(L, nel, y0=0.0):
    x = np.linspace(0.0, L, nel + 1)
    coords = np.zeros((nel + 1, 2, 2))
    coords[:, 0, 0], coords[:, 0, 1], coords[:, 1, 0] = x, y0, 1.0
    blk = ElementBlock("cable", np.stack([np.arange(nel), np.arange(1, nel + 1)], 1),
                       ("r", "r_x"), np.full(nel, L / nel))
    return Mesh(2, ("r", "r_x"), coords, [blk], {"start": [0], "end": [nel]})


def pendulum(nel=8, mean=False):
    """The cable pendulum of benchmarks/bench_cable_pendulum_exudyn.py (pinned, horizontal)."""
    m = Model(2)
    body = m.add_mesh(line_mesh(1.2, nel), material=Material(E=0.7e6, rho=5540.0),
                      area=0.0018, inertia=1.215e-8, mean_axial_strain=mean)
    m.fix(body.node_set("start"), ("r",))
    m.set_gravity([0.0, -G])
    return m, body


def both(make, *args, **kw):
    """Run the Python and the compiled path on fresh systems from ``make()``; also returns
    the mass matrix (for the energy scale)."""
    out = []
    for compiled in (False, True):
        system = make()
        out.append(simulate(system, *args, progress=False, compiled=compiled, **kw))
    py, co = out
    assert py.stats["compiled"] is False and co.stats["compiled"] is True
    M = system.mass()
    py.M = M.toarray() if hasattr(M, "toarray") else np.asarray(M)
    return py, co


def same(py, co, rtol=1e-11):
    for k in COUNTERS:
        assert py.stats[k] == co.stats[k], k
    np.testing.assert_array_equal(py.t, co.t)
    scale = np.max(np.abs(py.q))
    err = np.max(np.abs(py.q - co.q)) / scale
    print(f"max |q_py - q_compiled| / max |q| = {err:.2e}")
    assert err <= rtol
    # energies to round-off of the largest kinetic energy (the total is nearly constant)
    T_max = max(0.5 * v @ py.M @ v for v in py.v)
    np.testing.assert_allclose(co.energy, py.energy, rtol=0, atol=1e-10 * T_max)


@pytest.mark.parametrize("newton", ["modified", "full"])
def test_cable_pendulum_same_trajectory(newton):
    py, co = both(lambda: pendulum()[0], (0.0, 0.03), 1e-4, rho_inf=0.8, newton=newton)
    same(py, co)
    assert co.stats["max_constraint_residual"] == 0.0   # the pin is eliminated exactly


def test_mean_strain_spatial_cable_with_rayleigh_damping():
    def make():
        m = Model(3)
        x = np.linspace(0.0, 1.0, 5)
        coords = np.zeros((5, 2, 3))
        coords[:, 0, 0], coords[:, 1, 0] = x, 1.0
        blk = ElementBlock("cable", np.stack([np.arange(4), np.arange(1, 5)], 1), ("r", "r_x"),
                           np.full(4, 0.25))
        mesh = Mesh(3, ("r", "r_x"), coords, [blk], {"start": [0], "end": [4]})
        body = m.add_mesh(mesh, material=Material(E=1e6, rho=1000.0), area=1e-3,
                          inertia=1e-8, mean_axial_strain=True)
        m.fix(body.node_set("start"), ("r", "r_x"))            # a clamp
        m.set_gravity([0.0, -G, -0.5 * G])
        m.rayleigh = (0.3, 1e-3)
        return m
    py, co = both(make, (0.0, 0.05), 1e-3, rho_inf=0.9, newton="modified")
    same(py, co)


def test_chunks_equal_single_steps():
    """The chunked driver and step-by-step compiled attempts are the same computation."""
    m, _ = pendulum()
    chunked = simulate(m, (0.0, 0.01), 1e-4, newton="modified", progress=False)
    m, _ = pendulum()
    stepped = simulate(m, (0.0, 0.01), 1e-4, newton="modified", progress=False,
                       callback=lambda integ: None)
    np.testing.assert_array_equal(chunked.q, stepped.q)
    np.testing.assert_array_equal(chunked.lam, stepped.lam)


def test_latch_event_and_drive_same_results():
    """A falling cable caught by a latch (a state event located by re-stepping, after which
    the active set changes) and a time event the steps must land on: the event times, the
    impulses and the trajectory agree."""
    def make():
        m = Model(2)
        body = m.add_mesh(line_mesh(1.0, 8, 1.0), material=Material(E=1e6, rho=1000.0),
                          area=1e-4, inertia=1e-10)
        m.set_gravity([0.0, -G])
        tip = body.node_set("end")
        latch = m.add_latch(tip, ("r",), name="catch")
        y = m.dofs(tip, ("r",), [1])[0]
        ev = StateEvent(lambda t, q, v: q[y] - 0.6, direction=-1, action=latch.engage_action(),
                        name="catch")
        return m, ev
    out = []
    for compiled in (False, True):
        m, ev = make()
        out.append(simulate(m, (0.0, 0.5), 1e-2, events=[TimeEvent(0.1234, name="mark"), ev],
                            rho_inf=0.9, newton="modified", progress=False, compiled=compiled))
    py, co = out
    py.M = m.mass().toarray()
    assert [e.name for e in py.events] == [e.name for e in co.events] == ["mark", "catch"]
    assert py.events[0].t == co.events[0].t == 0.1234
    assert abs(py.events[1].t - co.events[1].t) <= 1e-12
    imp = py.events[1].multiplier_impulse
    np.testing.assert_allclose(co.events[1].multiplier_impulse, imp, rtol=0,
                               atol=1e-10 * np.max(np.abs(imp)))
    same(py, co, rtol=1e-10)
    assert co.stats["compiled"] is True


def test_drive():
    def make():
        m, body = pendulum(4)
        m.constraint_set.clear()
        x = m.dofs(body.node_set("start"), ("r",))

        def motion(t):
            # from rest: x = x_ref + 0.05 (1 - cos 30 t) along x
            return (m.reference_coordinates()[x] + np.array([0.05 * (1 - np.cos(30 * t)), 0.0]),
                    np.array([1.5 * np.sin(30 * t), 0.0]),
                    np.array([45.0 * np.cos(30 * t), 0.0]))

        m.prescribe(body.node_set("start"), ("r",), None, motion, name="drive")
        return m
    py, co = both(make, (0.0, 0.02), 1e-4, rho_inf=0.8, newton="full")
    same(py, co)


def test_reduced_falling_plate_same_trajectory():
    import pathlib

    from ancflex.scenarios import build_run, load_scenario
    path = pathlib.Path(__file__).parents[1] / "examples" / "falling_plate_reduced.toml"

    def make():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")        # the reduction's ProjectionWarning
            return build_run(load_scenario(path)).system
    system = make()
    assert system.ndof == 33
    py, co = both(make, (0.0, 0.05), 1e-3, rho_inf=1.0, newton="full")
    same(py, co)


def test_fallback_is_logged_and_forced_raises(caplog):
    from ancflex.mesh.plate import rectangular_plate
    m = Model(3)
    m.add_mesh(rectangular_plate(0.3, 0.3, 1, 1), material=Material(E=1e5, rho=7810.0, nu=0.3),
               thickness=0.01)
    m.set_gravity([0.0, 0.0, -G])
    with caplog.at_level(logging.DEBUG, logger="ancflex.integrate"):
        integ = GeneralizedAlpha(m, 0.0, 1e-3, 1e-3)
    assert integ.stats["compiled"] is False
    assert "Python path" in caplog.text and "Plate" in caplog.text
    with pytest.raises(InputError, match="Plate"):
        GeneralizedAlpha(m, 0.0, 1e-3, 1e-3, compiled=True)


def test_uniform_times_are_exact_on_both_paths():
    """Chunks and Python steps put uniform steps at t0 + k h (no drift of a running sum)."""
    py, co = both(lambda: pendulum()[0], (0.0, 0.3), 1e-3, rho_inf=0.9)
    for sol in (py, co):
        np.testing.assert_array_equal(sol.t, np.arange(301) * 1e-3)
