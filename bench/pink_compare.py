"""Pink's ``solve_ik`` on the same model, configurations and solver as ours: the peer the cycle is held against.

Pink gets what a pink user would write for the same job: a ``FrameTask`` on the camera frame whose
target is the camera pose our controller reached this cycle, a ``PostureTask`` towards home, its
default configuration and velocity limits, ``Configuration.update(q)`` for the kinematics, and the
same daqp settings as ours (``SOLVER_OPTIONS``). bench.cycle runs it interleaved with the demo's own
cycle, so that a busy machine slows both alike and the ratio stays meaningful.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from hisar.control.controller import DEFAULT_SOLVER, SOLVER_OPTIONS
from hisar.simulation import Simulation
from hisar.urdf import FRAME_LINKS

POSTURE_COST = 1e-3


class PinkIK:
    """One pink problem on a simulation's model: :meth:`time` solves it once at q and says how long it took."""

    def __init__(self, sim: Simulation, solver: str = DEFAULT_SOLVER) -> None:
        import pink  # the bench-only extra (pin-pink)
        from pink.tasks import FrameTask, PostureTask

        self._pink = pink
        model = sim.robot.model
        self.configuration = pink.Configuration(model, model.createData(), sim.plant.q)
        self.camera = FrameTask(FRAME_LINKS["c"], position_cost=1.0, orientation_cost=1.0)
        self.posture = PostureTask(cost=POSTURE_COST)
        self.posture.set_target(sim.plant.q)
        self.solver, self.options = solver, SOLVER_OPTIONS.get(solver, {})
        self.dt = sim.dt
        self.failures = 0

    def time(self, q: NDArray[np.float64], camera_target: NDArray[np.float64]) -> float:
        """Seconds for one cycle of pink: the kinematics at q, the camera task's target, the QP."""
        target = pin.SE3(camera_target)
        start = time.perf_counter()
        self.configuration.update(q)
        self.camera.set_target(target)
        try:
            self._pink.solve_ik(
                self.configuration,
                [self.camera, self.posture],
                self.dt,
                solver=self.solver,
                safety_break=False,
                **self.options,
            )
        except Exception:  # NoSolutionFound and friends: counted, not fatal
            self.failures += 1
        return time.perf_counter() - start
