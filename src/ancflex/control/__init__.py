"""The control layer (docs/method.md section 5): from the constrained DAE to a state equation.

Workflow::

    from ancflex.control import (ConstrainedPlant, DriveAcceleration, ConstraintForce,
                                 NodePosition, linearize, find_operating_point)
    plant = ConstrainedPlant(model, inputs=[DriveAcceleration(model.dofs([base], "r", [1]))],
                             outputs=[NodePosition([tip], [1], relative_to=base)])
    plant.rhs(t, X, u)                 # nonlinear plant: solve_ivp, or plant.to_control()
    lin = linearize(plant, find_operating_point(plant))   # StateSpace (A, B, C, D, labels)
    sys = lin.to_control()             # python-control: lqr, frequency_response, feedback ...

* :class:`ConstrainedPlant` -- linear constraints eliminated, drives and latch forces as
  inputs, outputs on nodes (:mod:`ancflex.control.state_space`);
* :class:`StateSpace` -- the linear model, a thin record handed to python-control;
* :func:`linearize` (analytic or finite differences), :func:`find_operating_point`
  (:mod:`ancflex.control.linearize`).

See ``docs/control.md`` for the equations.
"""
from .linearize import OperatingPoint, find_operating_point, linearize
from .state_space import (
                          ConstrainedPlant,
                          ConstraintForce,
                          DriveAcceleration,
                          GeneralizedForce,
                          LinearOutput,
                          NodePosition,
                          NodeVelocity,
                          StateSpace,
)

__all__ = [
    "ConstrainedPlant", "ConstraintForce", "DriveAcceleration", "GeneralizedForce",
    "LinearOutput", "NodePosition", "NodeVelocity", "OperatingPoint", "StateSpace",
    "find_operating_point", "linearize",
]
