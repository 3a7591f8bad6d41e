"""One control cycle, end to end: read the joints, track the fulcrum, solve the QP, move the plant."""

from __future__ import annotations

from dataclasses import dataclass, field
from time import perf_counter
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from hisar.control.clearance import ClearanceReading
from hisar.control.context import PAPER_LENGTH_UNIT as LENGTH
from hisar.control.context import ControlContext
from hisar.control.controller import DEFAULT_SOLVER, QP_OK, Controller, QPResult
from hisar.estimator import ESTIMATORS, Axis, Estimator, EstimatorUpdate, FulcrumEstimator, make_estimator
from hisar.geometry import Geometry
from hisar.jit import kernel
from hisar.keep_clear import DEFAULT_ANATOMY, DEFAULT_TISSUE_CLEARANCE, KeepClear
from hisar.plant import Plant, PlantStep
from hisar.port import PortOptions
from hisar.robot import Kinematics, Robot
from hisar.tasks import ViewTask

# The stages of one cycle as Simulation.step times them (CycleReport.stamps: perf_counter at each
# boundary); the bench and the headless summary read the same ones.
STAGES = ("QP build", "QP solve", "plant", "kinematics", "estimator")


class CycleReport(NamedTuple):
    kinematics: Kinematics  # at the start of the cycle, where the controller linearised
    context: ControlContext
    qp: QPResult
    plant: PlantStep
    estimator: EstimatorUpdate  # the fulcrum estimate for the state after the step
    kinematics_after: Kinematics
    watched: tuple[tuple[str, EstimatorUpdate], ...] = ()  # the estimators run alongside, by name
    # perf_counter (s) at the start of the step and at the end of each of STAGES (the QP's solve
    # includes its checks; QPResult.solve_time is the backend call alone)
    stamps: tuple[float, ...] = ()
    clearance: ClearanceReading | None = None  # the scope's nearest tissue, and what the clearance did (issue 22)

    @property
    def q(self) -> NDArray[np.float64]:
        return self.plant.q


@dataclass(frozen=True)
class SimulationOptions:
    """The plant's port, the readings' noise and the estimators, as plain data (it crosses processes)."""

    port: PortOptions = field(default_factory=PortOptions)
    encoder_noise: float = 0.0  # rad, σ of each joint reading
    estimator: str = FulcrumEstimator.name  # the one the controller reads
    watch: tuple[str, ...] = ()  # run alongside, for comparison
    anatomy: str = DEFAULT_ANATOMY  # the patient (hisar.anatomy): a folder, "default" or "none"
    tissue_clearance: float | None = DEFAULT_TISSUE_CLEARANCE  # m the scope keeps from tissue; None: none

    def simulation(
        self,
        dt: float,
        solver: str = DEFAULT_SOLVER,
        geometry: Geometry | None = None,
        port: NDArray[np.float64] | None = None,
        q0: NDArray[np.float64] | None = None,
    ) -> Simulation:
        """The simulation with these options, for ``geometry``'s arm, and a script's trocar and start pose if given."""
        return Simulation(
            geometry,
            dt=dt,
            solver=solver,
            port=port,
            q0=q0,
            estimator=self.estimator,
            watch=self.watch,
            port_options=self.port,
            encoder_noise=self.encoder_noise,
            anatomy=self.anatomy,
            tissue_clearance=self.tissue_clearance,
        )


HOLDING_STILL = "holding still"  # the QPResult detail of a cycle that solved nothing


def fulcrum_point_motion(report: CycleReport) -> NDArray[np.float64]:
    """This cycle's motion of the instrument's point at the fulcrum, in the cycle's {f} (Fig. 4's dashes).

    The point is the one that was at T(z, -λ̂) from {r} when the cycle began; x, y are what Eq. (6)
    holds to ε_f (to first order), z is the sliding through the port.
    """
    out = np.empty(3)
    _fulcrum_point_motion(
        report.kinematics.poses["r"], report.kinematics_after.poses["r"], report.context.lambda_hat, out
    )
    return out


@kernel
def _fulcrum_point_motion(
    before: NDArray[np.float64], after: NDArray[np.float64], lam: float, out: NDArray[np.float64]
) -> None:
    # {f} = {r} T(z, -λ̂): the same axes as {r}, the origin moved down z; in the cycle's {f}: Rᵀ (moved).
    mx = (after[0, 3] - lam * after[0, 2]) - (before[0, 3] - lam * before[0, 2])
    my = (after[1, 3] - lam * after[1, 2]) - (before[1, 3] - lam * before[1, 2])
    mz = (after[2, 3] - lam * after[2, 2]) - (before[2, 3] - lam * before[2, 2])
    for a in range(3):
        out[a] = before[0, a] * mx + before[1, a] * my + before[2, a] * mz


class Simulation:
    """Robot model, plant (with the true port), fulcrum estimator and controller, stepped together.

    ``estimator`` names the estimator the controller reads (hisar.estimator.ESTIMATORS, Fig. 3's
    "two-line" by default); ``watch`` names others run alongside on the same readings, for comparison.
    ``port_options`` chooses the plant's port (hisar.port: ideal by default). ``encoder_noise`` (rad,
    the standard deviation of each joint reading, seeded by ``noise_seed``) is added to what the
    controller and the estimators read, never to the plant's state.
    """

    def __init__(
        self,
        geometry: Geometry | None = None,
        dt: float = 0.002,
        solver: str = DEFAULT_SOLVER,
        lambda_error: float = 0.0,
        port: NDArray[np.float64] | None = None,
        q0: NDArray[np.float64] | None = None,
        estimator: str = FulcrumEstimator.name,
        watch: tuple[str, ...] = (),
        port_options: PortOptions | None = None,
        encoder_noise: float = 0.0,
        noise_seed: int = 0,
        anatomy: str = DEFAULT_ANATOMY,
        tissue_clearance: float | None = DEFAULT_TISSUE_CLEARANCE,
    ) -> None:
        if not (np.isfinite(encoder_noise) and encoder_noise >= 0):
            raise ValueError(f"encoder noise must be finite and ≥ 0 rad, got {encoder_noise}")
        self.robot = Robot(geometry)
        self.geometry = self.robot.geometry
        self.dt = dt
        self.plant = Plant(self.robot, dt=dt, port=port, q0=q0, port_options=port_options)
        self.controller = Controller(solver)
        self.encoder_noise = float(encoder_noise)
        self._noise = np.random.default_rng(noise_seed) if encoder_noise > 0 else None
        self._kinematics = self._read()
        lambda0 = self.plant.lambda_true + lambda_error
        self.estimator: Estimator = make_estimator(estimator, lambda0, self._kinematics)
        self.watched: dict[str, Estimator] = {
            name: make_estimator(name, lambda0, self._kinematics) for name in watch if name != estimator
        }
        self._previous_dq = np.zeros(self.geometry.n_joints)
        still = np.zeros(self.geometry.n_joints)
        still.setflags(write=False)
        self._holding_still = QPResult(still, QP_OK, 0.0, 0.0, HOLDING_STILL)  # Δq = 0 exactly, no QP
        # The tissue clearance and the no-go regions (issue 22): every task's answer slowed near them.
        self.keep_clear = KeepClear(self.geometry, self.plant.port, anatomy, tissue_clearance)

    def _read(self) -> Kinematics:
        """The kinematics of the joints as the encoders read them (with their noise, if any)."""
        q = self.plant.q
        if self._noise is not None:
            q = q + self._noise.normal(0.0, self.encoder_noise, size=q.shape)
        return self.robot.kinematics(q)

    def kinematics(self) -> Kinematics:
        """Kinematics of the current joint readings (computed once per cycle)."""
        return self._kinematics

    def step(self, task: ViewTask | None) -> CycleReport:
        """Linearise at the current state, solve, move the plant, then update λ̂ for the new state.

        ``task=None`` holds still: no QP, Δq = 0 exactly (a solver's tolerance would let it creep).
        """
        clock = perf_counter
        started = clock()
        kinematics = self._kinematics
        ctx = ControlContext(kinematics, self.estimator.lambda_hat, self.dt, self.geometry, LENGTH, self._previous_dq)
        if task is None:
            qp = self._holding_still
            built = clock()
        else:
            controller = self.controller
            tableau = controller.fill(ctx, task.terms)
            built = clock()
            qp = self.keep_clear.clearance.scale(ctx, controller.solve_tableau(tableau))  # slowed near tissue
        solved = clock()
        plant_step = self.plant.step(qp.dq)
        stepped = clock()
        # The joint-smoothness term smooths the controller's own steps. At the ideal port the plant moves
        # the joints exactly as commanded, passive ones included, and the applied step is that step; a
        # compliant wall adds its own give to the passive wrist, and smoothing toward that fed the wall's
        # chatter back into the next command (the true λ jumped 2.8 mm RMS a cycle).
        self._previous_dq = plant_step.applied_dq if self._ideal_port() else qp.dq
        after = self._kinematics = self._read()
        read = clock()
        estimate = self.estimator.update(after)
        watched = tuple((name, other.update(after)) for name, other in self.watched.items()) if self.watched else ()
        clearance = self.keep_clear.reading(kinematics, ctx.lambda_hat, qp.binding)
        stamps = (started, built, solved, stepped, read, clock())
        return CycleReport(kinematics, ctx, qp, plant_step, estimate, after, watched, stamps, clearance)

    def _ideal_port(self) -> bool:
        return self.plant.port_model.options.model == "ideal"

    def watch(self, names: tuple[str, ...]) -> None:
        """Run these estimators alongside from the next cycle on (only for comparison: the controller
        reads its own); each newcomer starts from the controller's λ̂. ``()`` stops them all."""
        for name in names:
            if name not in ESTIMATORS:
                raise ValueError(f"estimator must be one of {', '.join(ESTIMATORS)}, got {name!r}")
        kept = {name: self.watched[name] for name in names if name in self.watched}
        for name in names:
            if name not in kept and name != self.estimator.name:
                kept[name] = make_estimator(name, self.estimator.lambda_hat, self._kinematics)
        self.watched = kept

    @property
    def replayable(self) -> bool:
        """Whether :meth:`snapshot` holds the whole state: the default plant, readings and estimator."""
        return (
            self.plant.port_model.moves is False
            and self._noise is None
            and isinstance(self.estimator, FulcrumEstimator)
        )

    def snapshot(self) -> dict[str, Any]:
        """The state a replay must start from (JSON-ready): joints, λ̂ and the estimator's reference."""
        est = self.estimator
        if not isinstance(est, FulcrumEstimator):
            raise ValueError("only the two-line estimator's state is recorded")
        return {
            "q": self.plant.q.tolist(),
            "lambda_hat": est.lambda_hat,
            "reference_point": est._reference_axis.point.tolist(),
            "reference_direction": est._reference_axis.direction.tolist(),
            "reference_wrist": est._reference_wrist.tolist(),
            "previous_dq": self._previous_dq.tolist(),
        }

    @classmethod
    def from_snapshot(
        cls, state: dict[str, Any], geometry: Geometry, dt: float, solver: str, port: NDArray[np.float64]
    ) -> Simulation:
        sim = cls(geometry, dt=dt, solver=solver, port=port, q0=np.array(state["q"], dtype=float))
        if not np.array_equal(sim.plant.q, np.array(state["q"], dtype=float)):
            raise ValueError("the recorded joint state is not one the plant reproduces (passive wrist)")
        est = sim.estimator
        est.lambda_hat = float(state["lambda_hat"])
        est._reference_axis = Axis(np.array(state["reference_point"]), np.array(state["reference_direction"]))
        est._reference_wrist = np.array(state["reference_wrist"], dtype=float)
        sim._previous_dq = np.array(state["previous_dq"], dtype=float)
        return sim
