"""The constrained Cartesian controller of Section 2: terms fill their rows of a shared tableau, one QP solves it."""

from hisar.control.constraints import (
    FulcrumConstraint,
    InsertionLimits,
    JointLimits,
    SingularityDamper,
    VelocityLimits,
)
from hisar.control.context import PAPER_LENGTH_UNIT, ControlContext
from hisar.control.controller import QP_OK, Controller, QPResult
from hisar.control.objectives import (
    HorizonObjective,
    JointMotionObjective,
    JointSmoothnessObjective,
    TaskFrameObjective,
)
from hisar.control.tableau import BOUND, CONSTRAINT, JOINT_OBJECTIVE, OBJECTIVE, Binding, Kind, Tableau, Term

__all__ = [
    "BOUND",
    "CONSTRAINT",
    "JOINT_OBJECTIVE",
    "OBJECTIVE",
    "PAPER_LENGTH_UNIT",
    "QP_OK",
    "Binding",
    "ControlContext",
    "Controller",
    "FulcrumConstraint",
    "HorizonObjective",
    "InsertionLimits",
    "JointLimits",
    "JointMotionObjective",
    "JointSmoothnessObjective",
    "Kind",
    "QPResult",
    "SingularityDamper",
    "Tableau",
    "TaskFrameObjective",
    "Term",
    "VelocityLimits",
]
