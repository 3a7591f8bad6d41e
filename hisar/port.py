"""The port of entry as the plant sees it: a fixed point (the paper's model) or a compliant wall.

Section 5 of the paper names its own idealisation: the fulcrum is taken as a fixed point in space,
while the abdominal wall is a thick, soft layer. The compliant model here keeps the one property the
passive wrist relies on (the instrument axis passes through a pivot) and lets the pivot move:

* **sideways**, in the wall's plane: the passive wrist is not frictionless, so the arm carries the
  instrument (wrist locked) and drags the wall with it until the wall's elastic force k·δ reaches the
  force at which the wrist's friction gives (``slip_force``); then the wrist slips and the wall holds
  at |δ| = slip_force / k. At rest the wall stays where it was left (the friction holds it);
* **through** the wall's thickness: a wall is a soft outer layer (skin, fat) on a stiff inner one
  (fascia, muscle), and the pivot is where the wall's lateral reaction balances. Unloaded that is the
  rest port; as the push grows the soft layer gives and the reaction moves inwards along the wall's
  normal, by the whole ``thickness`` (10 mm: ±5 mm about the wall's middle) at the full push. The
  instrument slides in the trocar's seal without dragging the wall.

The sideways part is a "play" (a stop operator): the pivot follows the instrument's point at the
pivot while inside its bound, and stays on the bound while the instrument keeps pushing. The
controller never reads any of this; only the plant does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

IDEAL = "ideal"
COMPLIANT = "compliant"
PORT_MODELS = (IDEAL, COMPLIANT)
WALL_NORMAL = np.array([0.0, 0.0, 1.0])  # the patient lies supine: the wall's plane is horizontal in {b}
_NO_FORCE = np.zeros(3)
_NO_FORCE.flags.writeable = False


@dataclass(frozen=True)
class PortOptions:
    """Which port the plant has, as plain data (it crosses to the control process)."""

    model: str = IDEAL
    stiffness: float = 500.0  # N/m, the wall's lateral stiffness (0.5 N/mm)
    slip_force: float = 0.5  # N, the lateral force at the port at which the passive wrist's friction gives
    thickness: float = 0.010  # m, how far the pivot sinks through the wall, along its normal, at the full push

    def __post_init__(self) -> None:
        if self.model not in PORT_MODELS:
            raise ValueError(f"port model must be one of {', '.join(PORT_MODELS)}, got {self.model!r}")
        for name in ("stiffness", "slip_force", "thickness"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")

    @property
    def lateral_play(self) -> float:
        """m: how far the wall gives sideways before the wrist slips (slip_force / k)."""
        return self.slip_force / self.stiffness


class IdealPort:
    """The paper's port: a fixed point in space."""

    moves = False

    def __init__(self, rest: NDArray[np.float64]) -> None:
        self.rest = rest
        self.options = PortOptions()

    @property
    def pivot(self) -> NDArray[np.float64]:
        return self.rest

    @property
    def force(self) -> NDArray[np.float64]:
        """N, what the instrument pushes the wall with: nothing, a point does not resist."""
        return _NO_FORCE


@dataclass(frozen=True)
class WallState:
    """The pivot's displacement from the rest port: δ in the wall's plane, s ≤ 0 along its normal (m)."""

    lateral: NDArray[np.float64]
    axial: float


class CompliantPort:
    """A pivot that the instrument drags within a compliant wall of lateral stiffness k."""

    moves = True

    def __init__(self, rest: NDArray[np.float64], options: PortOptions) -> None:
        self.rest = rest
        self.options = options
        self.wall = WallState(np.zeros(3), 0.0)

    def pivot_of(self, wall: WallState) -> NDArray[np.float64]:
        return self.rest + wall.lateral + wall.axial * WALL_NORMAL

    @property
    def pivot(self) -> NDArray[np.float64]:
        return self.pivot_of(self.wall)

    @property
    def force(self) -> NDArray[np.float64]:
        """N, the lateral force of the instrument on the wall (the wall pushes back with −k·δ)."""
        return self.options.stiffness * self.wall.lateral

    def pushed_to(self, point: ArrayLike, axis: ArrayLike) -> WallState:
        """The wall after the arm has carried the instrument's point at the pivot to ``point``.

        The carried point's motion across the instrument ``axis``, in the wall's plane, pushes the
        wall sideways: it follows within its lateral play; beyond, the wrist slips. The pushed wall's
        reaction moves into its stiff inner layer: the pivot sinks, in proportion to the push.
        """
        d = np.asarray(axis, dtype=float)
        moved = np.asarray(point, dtype=float) - self.pivot
        across = moved - float(moved @ d) * d
        lateral = self.wall.lateral + across - float(across @ WALL_NORMAL) * WALL_NORMAL
        size, bound = float(np.linalg.norm(lateral)), self.options.lateral_play
        if size > bound:  # the wrist slips: the wall holds where its force equals the friction
            lateral *= bound / size
            size = bound
        return WallState(lateral, -self.options.thickness * size / bound)


PortModel = IdealPort | CompliantPort


def make_port(rest: NDArray[np.float64], options: PortOptions | None) -> PortModel:
    if options is None or options.model == IDEAL:
        return IdealPort(rest)
    return CompliantPort(rest, options)
