"""Static and modal solvers; they see only the :class:`~ancflex.system.MechanicalSystem` face."""
from .modal import ModalResult, modal_analysis
from .static import StaticResult, solve_static

__all__ = ["ModalResult", "StaticResult", "modal_analysis", "solve_static"]
