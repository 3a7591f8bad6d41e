"""Operator commands: what a GUI, a script or a recorded session asks of the teleoperator.

Plain, immutable data, so that a command can be queued between threads, written to a session file
and replayed. Poses are in the base frame {b}; speeds are fractions of each mode's maximum.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from hisar.modes import Mode
from hisar.weights import Weights


@dataclass(frozen=True)
class SetMode:
    mode: Mode


@dataclass(frozen=True)
class Jog:
    """Hold-to-move: ``hold`` starts or keeps a jog alive, ``release`` ends it.

    ``direction`` has one entry per DOF of the mode (``ModeSpec.dofs``, in the mode's frame), each
    in [-1, 1]: e.g. (1, 0) pans towards the image's right at the jog speed, and (0.5, 0) at half of
    it: an analog stick's deflection, whose length (up to 1) is the fraction of the jog speed.
    ``ModeSpec.jog`` names the buttons' ones. A hold that is not renewed within the dead-man timeout
    stops; renewed with a direction less than 30° away, the motion goes on in the new direction.
    """

    direction: tuple[float, ...]
    phase: Literal["hold", "release"] = "hold"


@dataclass(frozen=True)
class GizmoTarget:
    """A drag of the gaze gizmo: the target gaze pose, position (m) and unit quaternion (w, x, y, z)."""

    position: tuple[float, float, float]
    wxyz: tuple[float, float, float, float]
    phase: Literal["start", "update", "end"] = "update"


@dataclass(frozen=True)
class CentreOn:
    """Bring this point (m, in {b}: a click on tissue) to the image centre at the current viewing
    distance: the gaze point moves to it, through the same QP, limits and fulcrum constraint."""

    point: tuple[float, float, float]


@dataclass(frozen=True)
class MoveInstrument:
    """The second instrument (hisar.follow) through its port to its tip, m in {b}: a script's or a
    dragged tip's position. Not a motion of the arm; the Follow mode keeps the tip in view."""

    port: tuple[float, float, float]
    tip: tuple[float, float, float]


@dataclass(frozen=True)
class HoldLost:
    """The hold signal of a ``"jog"`` or a ``"drag"`` stopped arriving in time (the dead-man, in time).

    The control loop sends it, from its clock, so that the dead-man counts seconds even when cycles
    run late; as a command it is recorded, and a replay ends the motion at the same cycle.
    """

    motion: Literal["jog", "drag"]


@dataclass(frozen=True)
class Stop:
    """Halt now: end every motion, and refuse new ones until :class:`Resume` (a latched stop)."""

    reason: str = "Stop pressed"


@dataclass(frozen=True)
class Resume:
    """The explicit action that ends a Stop or a protective stop."""


@dataclass(frozen=True)
class Home:
    """Return smoothly to the home pose."""


@dataclass(frozen=True)
class SetSpeed:
    fraction: float  # of each mode's maximum speed, (0, 1]


@dataclass(frozen=True)
class SetHorizon:
    enabled: bool  # keep the image upright with θ7


@dataclass(frozen=True)
class SetWeights:
    """Objective weights from the next cycle on (Section 4: "other choices of weights could be used").

    A :class:`~hisar.weights.Weights` is valid by construction; motion in progress goes on under them.
    """

    weights: Weights


@dataclass(frozen=True)
class StoreView:
    slot: int


@dataclass(frozen=True)
class GoToView:
    slot: int


@dataclass(frozen=True)
class SetPortModel:
    """Switch the plant's port (hisar.port.PORT_MODELS: "ideal" or "compliant") between two cycles.

    A simulation option, not an operator's: the controller still never reads the true port. The new
    port starts at the current pivot, at rest (hisar.plant.Plant.switch_port), so nothing moves.
    """

    model: str


@dataclass(frozen=True)
class AddNoGo:
    """A region the scope must not enter (hisar.nogo), m in {b}: a ``"sphere"`` of size (radius,) about
    ``centre`` (a click on tissue, then a radius), or a ``"box"``, axis-aligned, of size its half extents."""

    shape: Literal["sphere", "box"]
    centre: tuple[float, float, float]
    size: tuple[float, ...]


@dataclass(frozen=True)
class ClearNoGo:
    """Remove the no-go region numbered ``number`` (1, 2, ... as the status names them), or all of them."""

    number: int | None = None


Command = (
    SetMode
    | Jog
    | GizmoTarget
    | CentreOn
    | MoveInstrument
    | HoldLost
    | Stop
    | Resume
    | Home
    | SetSpeed
    | SetHorizon
    | SetWeights
    | StoreView
    | GoToView
    | SetPortModel
    | AddNoGo
    | ClearNoGo
)
