"""ancflex: extremely flexible multibody systems with ANCF and Craig-Bampton reduction.

The data flow is one way: scenario -> model -> (reduced model) -> solver -> results -> figures.
"""
from .errors import AncflexError, ConvergenceError, InputError, ScenarioError, SingularSystemError
from .materials import Material
from .mesh import rectangular_plate
from .model import Body, Model
from .solvers import modal_analysis, solve_static

__version__ = "0.1.0"


def __getattr__(name):
    if name == "sweep":               # ancflex.sweep(...): parameter sweeps (callable module)
        import importlib
        return importlib.import_module(".sweep", __name__)
    raise AttributeError(f"module 'ancflex' has no attribute {name!r}")

__all__ = [
    "AncflexError",
    "Body",
    "ConvergenceError",
    "InputError",
    "Material",
    "Model",
    "ScenarioError",
    "SingularSystemError",
    "modal_analysis",
    "rectangular_plate",
    "solve_static",
    "sweep",
]
