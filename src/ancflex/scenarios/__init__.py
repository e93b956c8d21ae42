"""Scenario files (TOML): validated, then built into a model.

Each TOML table maps onto library objects, so anything the CLI does is a few lines of Python::

    sc = load_scenario("examples/square_cantilever_plate.toml")
    model = build_model(sc)
    modal_analysis(model, sc.modal["n_modes"])
"""
from .loader import Scenario, build_model, load_scenario

__all__ = ["Scenario", "build_model", "load_scenario"]
