"""Follow the instrument: a second instrument through its own port, and a view mode that keeps it in view.

Section 5 of the paper looks ahead to a camera that tracks the surgeon's instrument (as LARS holds
one, Fig. 5). Here the second instrument is plain data (:class:`Instrument`: its port and its tip in
{b}, m), and the Follow mode is a visual-servo law on the tip's image position (:class:`FollowLaw`):

* the tip's image position comes from its coordinates in the camera frame {c} (+z the viewing
  direction): its image radius ``ρ = tan θ / tan(AOV/2)``, θ the angle from the optical axis, is 1 at
  the edge of the 70° view cone and 1/3 at the edge of the image's central third;
* a dead zone with hysteresis: the law starts centring when the tip leaves the disc ``ρ ≤ start_radius``
  (inside the central third) and stops when it is back within ``ρ ≤ stop_radius``; likewise the tip's
  depth along the optical axis is brought back into ``[depth_min, depth_max]`` (a zoom);
* the command is a displacement of the gaze frame {g} (x right, y up in the image, z towards the
  camera), first order toward the tip with the time constant ``tau``, at most the mode's speed, with
  the jogs' ramp; it goes through the same Appendix I objectives ({g} [H H H L L H], as translate-gaze),
  the horizon term, the fulcrum constraint (Eq. 6) and the joint limits as every other mode.

The mode is registered on demand (:func:`follow_mode`): a run has it when it has a second instrument
(a script's ``instrument`` line), so the paper's four modes stay the
registry of every other run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hisar.control.objectives import HorizonObjective
from hisar.modes import Mode, ModeSpec, by_script_name, register
from hisar.tasks import TELEOP_SMOOTHING, H, ViewTask, build_task
from hisar.transforms import Mat
from hisar.weights import PAPER_WEIGHTS, Weights

CENTRAL_THIRD = 1 / 3  # image radius of the central third of the image
MIN_INSTRUMENT_LENGTH = 0.01  # m: a tip closer than this to its port gives the instrument no axis

FOLLOW = ModeSpec(
    name="follow-instrument",
    script_name="follow",
    dofs=(0, 1, 2),  # the gaze point's x, y (centring) and z (the distance), in {g}
    # The gaze point is tracked (H) as in translate-gaze, the port tilts the scope (L); the roll about
    # the line of sight is left to the horizon term (M), which keeps the image upright.
    objectives={"g": "HHHLLL"},
    max_speed=0.040,  # m/s, pan's
    click_step=0.002,
    # The operator may still nudge the distance while following (the law takes over again when released).
    jog={"in": (0, 0, -1), "out": (0, 0, 1)},
)


# The horizon term, weighted H rather than the M of the other modes: at a kilohertz, behind the
# teleoperation's joint smoothing (weight 3), an M-weighted horizon corrects with a time constant of
# seconds, while the camera following the tip rolls the image by tens of degrees in less.
FOLLOW_HORIZON = HorizonObjective(weight=H)  # at the paper's weights (the live ones: follow_task)


def follow_task(
    increment: ArrayLike,
    gaze_distance: float,
    smoothing: float = TELEOP_SMOOTHING,
    weights: Weights = PAPER_WEIGHTS,
) -> ViewTask:
    """This cycle's task: the Follow mode's {g} objective for the law's increment, the H-weighted
    horizon, and every task's constraints (the fulcrum, Eq. 6; the joint limits), at ``weights``."""
    task = build_task(
        follow_mode(), increment, horizon=False, smoothing=smoothing, gaze_distance=gaze_distance, weights=weights
    )
    horizon = FOLLOW_HORIZON if weights == PAPER_WEIGHTS else HorizonObjective(weight=weights.H)
    return ViewTask(task.mode, (*task.objectives, horizon), task.constraints)


def follow_mode() -> Mode:
    """The Follow mode, registered the first time it is asked for (idempotent)."""
    return by_script_name(FOLLOW.script_name) or register(FOLLOW)


@dataclass(frozen=True)
class Instrument:
    """The second instrument: a straight shaft through its port (a fixed point) to its tip, m in {b}."""

    port: tuple[float, float, float]
    tip: tuple[float, float, float]

    def __post_init__(self) -> None:
        port, tip = np.asarray(self.port, dtype=float), np.asarray(self.tip, dtype=float)
        if port.shape != (3,) or tip.shape != (3,) or not (np.all(np.isfinite(port)) and np.all(np.isfinite(tip))):
            raise ValueError(f"an instrument needs a finite port and tip (3 numbers each), got {self.port}, {self.tip}")
        if np.linalg.norm(tip - port) < MIN_INSTRUMENT_LENGTH:
            raise ValueError("the instrument's tip must be at least 10 mm from its port")
        object.__setattr__(self, "port", tuple(port.tolist()))
        object.__setattr__(self, "tip", tuple(tip.tolist()))

    @property
    def direction(self) -> NDArray[np.float64]:
        """Unit vector along the shaft, from the port toward the tip (into the patient)."""
        d = np.subtract(self.tip, self.port)
        return d / np.linalg.norm(d)


@dataclass(frozen=True)
class TipInImage:
    """Where the tip is in the scope's image, from a camera pose."""

    p_c: NDArray[np.float64]  # the tip in {c}, m (x right, y down, z along the line of sight)
    angle: float  # rad, from the optical axis
    radius: float  # ρ = tan(angle) / tan(AOV/2): 1 at the edge of the view cone, inf behind the lens

    @property
    def depth(self) -> float:
        """m, the tip's distance along the optical axis."""
        return float(self.p_c[2])

    def in_view(self) -> bool:
        return self.radius <= 1.0

    def in_central_third(self) -> bool:
        return self.radius <= CENTRAL_THIRD


def tip_in_image(c_pose: Mat, tip: ArrayLike, angle_of_view: float) -> TipInImage:
    """The tip (m, {b}) seen from the camera pose ᵇT_c with the full cone angle ``angle_of_view`` (rad)."""
    R, o = c_pose[:3, :3], c_pose[:3, 3]
    p_c = R.T @ (np.asarray(tip, dtype=float) - o)
    angle = math.atan2(math.hypot(p_c[0], p_c[1]), p_c[2])
    radius = math.tan(angle) / math.tan(angle_of_view / 2) if angle < math.pi / 2 else math.inf
    return TipInImage(p_c, angle, radius)


@dataclass(frozen=True)
class FollowParams:
    """The law's dead zones and dynamics (image radii as fractions of the image radius; m, s)."""

    start_radius: float = 0.25  # start centring beyond this (inside the central third, 1/3)
    stop_radius: float = 0.06  # centred: stop within this
    depth_min: float = 0.045  # m, the tip's distance along the line of sight kept within these
    depth_max: float = 0.10  # m (the gaze distance, 0.07 m, in between)
    depth_margin: float = 0.008  # m, a zoom stops this far inside the bounds (the depth's hysteresis)
    tau: float = 0.25  # s, time constant of the approach (first order, then the speed limit)
    ramp_time: float = 0.15  # s from rest to full speed, as a jog (TeleopLimits.ramp_time)

    def __post_init__(self) -> None:
        if not 0 < self.stop_radius < self.start_radius < 1:
            raise ValueError("need 0 < stop_radius < start_radius < 1")
        if not 0 < self.depth_min + self.depth_margin < self.depth_max - self.depth_margin:
            raise ValueError("the depth bounds and margin leave no band")
        if not (self.tau > 0 and self.ramp_time > 0):
            raise ValueError("tau and ramp_time must be positive")


@dataclass
class FollowLaw:
    """Image error of the tip → this cycle's displacement of {g} (m, in {g}). Deterministic, cycle-counted."""

    params: FollowParams = field(default_factory=FollowParams)
    centring: bool = False  # the lateral dead zone's state
    zooming: bool = False  # the depth band's state
    velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))  # m/s, last command, in {g}

    def reset(self) -> None:
        """Another motion took over: start again from rest."""
        self.centring = self.zooming = False
        self.velocity = np.zeros(3)

    @property
    def moving(self) -> bool:
        return self.centring or self.zooming or bool(np.any(self.velocity))

    def step(self, view: TipInImage, dt: float, max_speed: float) -> NDArray[np.float64]:
        """The gaze frame's displacement (6-vector, m, in {g}) for this cycle."""
        p = self.params
        x, y, depth = view.p_c
        if view.radius > p.start_radius:
            self.centring = True
        elif view.radius <= p.stop_radius:
            self.centring = False
        if not p.depth_min <= depth <= p.depth_max:
            self.zooming = True
        elif p.depth_min + p.depth_margin <= depth <= p.depth_max - p.depth_margin:
            self.zooming = False
        # The error in {g}: ᶜT_g = diag(1, -1, -1) with the gaze distance along z. Laterally, the tip's
        # offset from the optical axis; along z, how far the camera must move: Δᵍz = −Δᶜz.
        error = np.zeros(3)
        if self.centring:
            error[:2] = x, -y
        if self.zooming:
            lo, hi = p.depth_min + p.depth_margin, p.depth_max - p.depth_margin
            error[2] = -(depth - min(max(depth, lo), hi))
        target = error / p.tau
        speed = float(np.linalg.norm(target))
        if speed > max_speed:
            target *= max_speed / speed
        change = target - self.velocity
        accel = max_speed / p.ramp_time * dt
        size = float(np.linalg.norm(change))
        if size > accel:
            change *= accel / size
        self.velocity = self.velocity + change
        if not (self.centring or self.zooming) and float(np.linalg.norm(self.velocity)) < 1e-9:
            self.velocity = np.zeros(3)
        return np.concatenate([self.velocity * dt, np.zeros(3)])


def horizon_angle(c_pose: Mat) -> float:
    """φ = atan2(x_c·z_b, −y_c·z_b), rad: 0 when the image is upright (as HorizonObjective keeps it)."""
    R = c_pose[:3, :3]
    return math.atan2(float(R[2, 0]), -float(R[2, 1]))
