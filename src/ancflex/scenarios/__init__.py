"""Scenario files (TOML): validated, then built into a model.

Each TOML table maps onto library objects, so anything the CLI does is a few lines of Python::

    sc = load_scenario("examples/square_cantilever_plate.toml")
    model = build_model(sc)
    modal_analysis(model, sc.modal["n_modes"])

and for a time integration (:mod:`ancflex.scenarios.dynamics`)::

    run = build_run(load_scenario("examples/falling_plate.toml"))
    sol = simulate(run.model, run.t_span, run.h, events=run.events, **run.options)
"""
from .dynamics import Run, build_run  # registers [dynamics], [damping], [[latches]], ...
from .loader import (
    Scenario,
    build_model,
    load_scenario,
    load_scenario_text,
    parse_scenario,
)
from .reduction import build_system  # registers [reduction]

__all__ = ["Run", "Scenario", "build_model", "build_run", "build_system", "load_scenario",
           "load_scenario_text", "parse_scenario"]
from ..sweep import spec as _sweep_spec  # noqa: F401  registers [sweep]
from . import (
    bodies_lines,  # noqa: F401  registers the cable, beam3d and net body types
    initial,  # noqa: F401  registers [[initial_pose]], [initial_perturbation]
    rigid,  # noqa: F401  registers [[rigid_bodies]] and [[contacts]]
)
from . import robot as _robot  # noqa: F401  registers [[floor_contacts]], [[drive_units]], [controller], ...
