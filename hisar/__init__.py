"""HISAR: constrained Cartesian control of a 7-axis laparoscope robot (Funda et al., 1995).

The names a researcher needs without the server::

    from hisar import Simulation, Mode, build_task, fulcrum_point_motion

the geometry and its pinocchio model (``Geometry``, ``Robot``, ``Kinematics``), the passive-wrist
``Plant``, the Section 2 ``Controller``, the view modes (``Mode``, the registry of ``ModeSpec``:
``mode_spec``, ``register``) and their Appendix I tasks (``build_task``, the weights ``H``, ``M``,
``L``, or another choice of them: ``Weights``, ``PAPER_WEIGHTS``), the Fig. 3 ``FulcrumEstimator``,
the ``LeastSquaresEstimator`` and the ``WallModelEstimator`` (by name: ``ESTIMATORS``), the plant's
port (``PortOptions``: ideal or compliant), one control cycle end to end (``Simulation``, its plain-data
``SimulationOptions``) and the command-driven ``Teleoperator``.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("hisar-teleop")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

# After __version__, so that a submodule that reads it (hisar.session) finds it set.
from hisar.control import PAPER_LENGTH_UNIT, Controller, QPResult
from hisar.eq5 import eq5_frames
from hisar.estimator import ESTIMATORS, FulcrumEstimator, LeastSquaresEstimator, WallModelEstimator
from hisar.geometry import JOINT_NAMES, Geometry
from hisar.modes import ModeSpec, mode_spec, register
from hisar.plant import PassiveWristError, Plant
from hisar.port import PortOptions
from hisar.robot import Kinematics, Robot
from hisar.simulation import CycleReport, Simulation, SimulationOptions, fulcrum_point_motion
from hisar.singularity import torso_axis_distance
from hisar.tasks import H, L, M, Mode, ViewTask, build_task, joint_goal
from hisar.teleop import Teleoperator, TeleopLimits, TeleopReport
from hisar.weights import PAPER_WEIGHTS, Weights

__all__ = [
    "ESTIMATORS",
    "JOINT_NAMES",
    "PAPER_LENGTH_UNIT",
    "PAPER_WEIGHTS",
    "Controller",
    "CycleReport",
    "FulcrumEstimator",
    "Geometry",
    "H",
    "Kinematics",
    "L",
    "LeastSquaresEstimator",
    "M",
    "Mode",
    "ModeSpec",
    "PassiveWristError",
    "Plant",
    "PortOptions",
    "QPResult",
    "Robot",
    "Simulation",
    "SimulationOptions",
    "TeleopLimits",
    "TeleopReport",
    "Teleoperator",
    "ViewTask",
    "WallModelEstimator",
    "Weights",
    "__version__",
    "build_task",
    "eq5_frames",
    "fulcrum_point_motion",
    "joint_goal",
    "mode_spec",
    "register",
    "torso_axis_distance",
]
