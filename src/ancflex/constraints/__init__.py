"""Constraints ``C(q, t) = 0`` with Lagrange multipliers."""
from .base import Constraint, CoordinateConstraint

__all__ = ["Constraint", "CoordinateConstraint"]
