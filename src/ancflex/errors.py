"""Exception and warning classes of ancflex.

Every exception is also a built-in (``ValueError``, ``RuntimeError``), so callers may catch
either the ancflex class or the built-in one.
"""
from __future__ import annotations

import numpy as np


class AncflexError(Exception):
    """Base class of every error raised deliberately by ancflex."""


class InputError(AncflexError, ValueError):
    """An invalid argument, mesh, material or model definition; the message names the field."""


class DimensionError(InputError):
    """Arrays of inconsistent shape."""


class ScenarioError(InputError):
    """An invalid scenario file; ``key`` is the dotted TOML key path that is wrong."""

    def __init__(self, key: str, message: str):
        self.key = key
        super().__init__(f"scenario key '{key}': {message}" if key else message)


class ConvergenceError(AncflexError, RuntimeError):
    """A Newton iteration failed.

    Carries where it happened (``where``, e.g. ``"static load step 3/10"`` or ``"t=0.1234"``),
    the last iterate ``q``, the residual norm and the number of iterations, as
    ``ArpackNoConvergence`` carries the eigenpairs that did converge.
    """

    def __init__(self, message: str, *, where: str = "", q: np.ndarray | None = None,
                 residual: float = float("nan"), iterations: int = 0):
        self.where = where
        self.q = q
        self.residual = residual
        self.iterations = iterations
        prefix = f"{where}: " if where else ""
        super().__init__(f"{prefix}{message} (residual {residual:.3e} after {iterations} iterations)")


class SingularSystemError(AncflexError, RuntimeError):
    """A singular stiffness, mass or constraint matrix; the message says what is missing."""


class AncflexWarning(UserWarning):
    """Base class of ancflex warnings."""
