"""``hisar/CameraPositioning-v0``: bring an instrument's tip to the centre of the laparoscope's image.

The autonomous-camera task of SurRoL, LapGym and sofa_env on this project's controller and plant: each
step applies a view-mode velocity (the action, a fraction of the mode's full speed per DOF, as a
jog's analog deflection) for ``frame_skip`` control cycles through :class:`~hisar.simulation.Simulation`
(the Appendix I task of :func:`~hisar.tasks.build_task`, the QP with the fulcrum constraint, the plant
with the passive wrist and the true port, the fulcrum estimator), exactly as the teleoperator's jog.

- observation (float32): the joints q (rad), the gaze frame's position (m, {b}) and orientation
  (w, x, y, z), and the target in the image: (x, y) of the tip divided by the half-width of the view
  at its depth (±1 at the edge of the 70° cone; clipped to ±2, and (2, 2) behind the lens);
- action: the mode's DOF (pan: image x, y), each in [-1, 1] of the mode's full speed;
- reward: −ρ − ``effort_weight`` ‖a‖², ρ the tip's radius in the image (0 centred, 1 at the edge);
- terminated when ρ < ``centred_within``; truncated by the step limit of the registration.

Each episode starts at the home pose with the tip placed at random in the image (ρ in ``target_radius``,
seeded by ``reset(seed=)``), at the gaze distance. ``render_mode="rgb_array"`` renders the scope's
image with the demo's scope renderer (hisar.render: OpenGL through EGL), opened at the first picture.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from hisar.follow import Instrument, TipInImage, tip_in_image
from hisar.modes import Mode, mode_spec
from hisar.render import CavityRenderer, cavity
from hisar.simulation import CycleReport, Simulation
from hisar.tasks import build_task
from hisar.transforms import quat_wxyz
from hisar.weights import PAPER_WEIGHTS

RATE_HZ = 500.0  # the control loop's rate
BEHIND = 2.0  # the image coordinate of a tip behind the lens (and the clip of one far outside the view)
INSTRUMENT_PORT_OFFSET = (0.12, 0.08, -0.044)  # m from the scope's port: where the second instrument enters
RENDER_SIZE = (320, 240)  # as the scope monitor


class CameraPositioningEnv(gymnasium.Env[NDArray[np.float32], NDArray[np.float32]]):
    """Centre the tip in the scope's image by driving a view mode (see the module's docstring)."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        mode: str = Mode.TRANSLATE_GAZE.value,
        frame_skip: int = 5,
        centred_within: float = 0.05,
        effort_weight: float = 0.1,
        target_radius: tuple[float, float] = (0.3, 0.8),
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        if frame_skip < 1 or not 0 < centred_within < 1 or not 0 <= target_radius[0] <= target_radius[1] < 1:
            raise ValueError("frame_skip ≥ 1, 0 < centred_within < 1 and 0 ≤ target_radius ≤ 1 are needed")
        self.spec_mode = mode_spec(mode)
        self.mode = self.spec_mode.mode
        self.frame_skip = int(frame_skip)
        self.centred_within = float(centred_within)
        self.effort_weight = float(effort_weight)
        self.target_radius = target_radius
        self.render_mode = render_mode
        self.sim = Simulation(dt=1.0 / RATE_HZ)
        self._home = self.sim.plant.q.copy()
        geometry = self.sim.geometry
        n = geometry.n_joints
        low = np.concatenate([geometry.q_min, [-2.0] * 3, [-1.0] * 4, [-BEHIND] * 2]).astype(np.float32)
        high = np.concatenate([geometry.q_max, [2.0] * 3, [1.0] * 4, [BEHIND] * 2]).astype(np.float32)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (len(self.spec_mode.dofs),), dtype=np.float32)
        self._n_joints = n
        self._speed = self.spec_mode.max_speed / RATE_HZ  # full speed, per cycle
        self._instrument: Instrument | None = None
        self._report: CycleReport | None = None
        self._renderer: CavityRenderer | None = None

    # -- the episode -------------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        super().reset(seed=seed)
        self.sim = Simulation(dt=1.0 / RATE_HZ, q0=self._home)
        c = self.sim.kinematics().poses["c"]
        rho = self.np_random.uniform(*self.target_radius)
        angle = self.np_random.uniform(0.0, 2 * math.pi)
        half = math.tan(self.sim.geometry.angle_of_view / 2) * self.sim.geometry.gaze_distance
        in_camera = np.array(
            [rho * half * math.cos(angle), rho * half * math.sin(angle), self.sim.geometry.gaze_distance]
        )
        tip = c[:3, :3] @ in_camera + c[:3, 3]
        port = self.sim.plant.port + np.array(INSTRUMENT_PORT_OFFSET)
        self._instrument = Instrument(tuple(port.tolist()), tuple(tip.tolist()))  # type: ignore[arg-type]
        self._report = None
        view = self._view()
        return self._observation(view), {"centring_error": view.radius}

    def step(self, action: NDArray[np.float32]) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        a = np.clip(np.asarray(action, dtype=float).reshape(self.action_space.shape), -1.0, 1.0)
        task = None
        if np.any(a):
            increment = np.zeros(6)
            increment[list(self.spec_mode.dofs)] = a * self._speed
            task = build_task(
                self.mode,
                increment,
                smoothing=PAPER_WEIGHTS.smooth,
                gaze_distance=self.sim.geometry.gaze_distance,
                weights=PAPER_WEIGHTS,
            )
        qp_failures = 0
        for _ in range(self.frame_skip):
            self._report = self.sim.step(task)  # task None: hold still, no QP (as the teleoperator at rest)
            qp_failures += not self._report.qp.ok
        view = self._view()
        rho = min(view.radius, BEHIND)
        reward = -rho - self.effort_weight * float(a @ a)
        terminated = rho < self.centred_within
        info = {"centring_error": rho, "qp_failures": qp_failures, "port_distance": self._report.plant.port_distance}
        return self._observation(view), float(reward), bool(terminated), False, info

    def _view(self) -> TipInImage:
        assert self._instrument is not None, "call reset() first"
        c = self.sim.kinematics().poses["c"]  # the encoders' reading: the plant's joints (no noise here)
        return tip_in_image(c, self._instrument.tip, self.sim.geometry.angle_of_view)

    def _observation(self, view: TipInImage) -> NDArray[np.float32]:
        kinematics = self.sim.kinematics()
        g = kinematics.poses["g"]
        x, y, depth = view.p_c.tolist()
        half = math.tan(self.sim.geometry.angle_of_view / 2) * depth
        image = np.clip([x / half, y / half], -BEHIND, BEHIND) if depth > 0 else np.array([BEHIND, BEHIND])
        observation = np.concatenate([kinematics.q, g[:3, 3], quat_wxyz(g[:3, :3]), image]).astype(np.float32)
        return np.clip(observation, self.observation_space.low, self.observation_space.high)

    # -- the picture -------------------------------------------------------------------------

    def render(self) -> NDArray[np.uint8] | None:  # type: ignore[override]
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = _scope_renderer(self.sim.plant.port)
        c = self.sim.kinematics().poses["c"]
        return self._renderer.render(c, self.sim.geometry.angle_of_view, self._instrument)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.release()
            self._renderer = None


def _scope_renderer(port: NDArray[np.float64]) -> CavityRenderer:
    """The scope renderer the demo server's monitor uses (hisar.render: OpenGL through EGL), with the
    default patient's cavity at ``port`` (the one the simulation keeps clear of)."""
    return CavityRenderer(cavity(port), *RENDER_SIZE)
