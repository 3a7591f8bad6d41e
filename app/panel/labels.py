"""The panel's words per mode: button labels, help lines and the jog buttons of each registered mode.

The modes themselves (DOF, frame, jog directions, speeds) are the registry in hisar.modes; a mode
registered there and missing here still gets its controls, labelled with its name.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from typing import TypeVar

from hisar.modes import DOF_NAMES, Mode, ModeSpec, mode_spec

_LABELS: dict[str, str] = {
    "translate-gaze": "Pan",
    "zoom-gaze": "Zoom",
    "rotate-view": "Rotate",
    "pivot-gaze": "Pivot",
}
_HELP: dict[str, str] = {
    "translate-gaze": "Pan (translate-gaze): move the gaze point across the image.",
    "zoom-gaze": "Zoom (zoom-gaze): move camera and gaze point along the line of sight.",
    "rotate-view": "Rotate view: turn the image about the line of sight (camera head, θ7).",
    "pivot-gaze": "Pivot (pivot-gaze): turn the line of sight about the gaze point. The port allows "
    "only part of it: the paper's least well tracked task.",
}
# Jog button labels per mode, by the direction names of its spec (ModeSpec.jog).
_JOG_LABELS: dict[str, dict[str, str]] = {
    "translate-gaze": {"left": "← Left", "right": "→ Right", "up": "↑ Up", "down": "↓ Down"},
    "zoom-gaze": {"in": "Zoom in", "out": "Zoom out"},
    "rotate-view": {"left": "↺ Rotate left", "right": "↻ Rotate right"},
    "pivot-gaze": {"up": "Pivot ↑", "down": "Pivot ↓", "left": "Pivot ←", "right": "Pivot →"},
}
_V = TypeVar("_V")


class _PerMode(Mapping[Mode, _V]):
    """A table with an entry for every registered mode, read live: ``given`` by name, else ``default``."""

    def __init__(self, given: Mapping[str, _V], default: Callable[[ModeSpec], _V]) -> None:
        self._given = given
        self._default = default

    def __getitem__(self, mode: Mode | str) -> _V:
        try:
            spec = mode_spec(mode)
        except ValueError:
            raise KeyError(mode) from None
        return self._given[spec.name] if spec.name in self._given else self._default(spec)

    def __iter__(self) -> Iterator[Mode]:
        return iter(Mode)

    def __len__(self) -> int:
        return len(Mode)


def _jog_buttons(spec: ModeSpec) -> tuple[tuple[str, tuple[float, ...]], ...]:
    labels = _JOG_LABELS.get(spec.name, {})
    return tuple((labels.get(name, f"{MODE_LABELS[spec.name]} {name}"), d) for name, d in spec.jog.items())


MODE_LABELS: Mapping[Mode, str] = _PerMode(_LABELS, lambda spec: spec.name)
MODE_HELP: Mapping[Mode, str] = _PerMode(
    _HELP, lambda spec: f"{spec.name}: moves {', '.join(DOF_NAMES[d] for d in spec.dofs)} of the {spec.frame} frame."
)
# Jog buttons per mode: label and direction.
JOG_BUTTONS: Mapping[Mode, tuple[tuple[str, tuple[float, ...]], ...]] = _PerMode({}, _jog_buttons)
