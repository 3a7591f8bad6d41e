"""The constrained Cartesian controller of Section 2: terms fill rows, the controller stacks and solves."""

from hisar.control.constraints import FulcrumConstraint, InsertionLimits, JointLimits, VelocityLimits
from hisar.control.context import PAPER_LENGTH_UNIT, ControlContext
from hisar.control.controller import QP_OK, Controller, QPResult
from hisar.control.objectives import (
    HorizonObjective,
    JointMotionObjective,
    JointSmoothnessObjective,
    TaskFrameObjective,
)

__all__ = [
    "PAPER_LENGTH_UNIT",
    "QP_OK",
    "ControlContext",
    "Controller",
    "FulcrumConstraint",
    "HorizonObjective",
    "InsertionLimits",
    "JointLimits",
    "JointMotionObjective",
    "JointSmoothnessObjective",
    "QPResult",
    "TaskFrameObjective",
    "VelocityLimits",
]
