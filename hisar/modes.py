"""View modes as data: one frozen :class:`ModeSpec` per mode, in one registry.

A view mode is what the operator picks (pan, zoom, rotate, pivot) and what Appendix I calls a view
control task. Everything that depends on the mode is in its spec: the DOF it commands, the frame its
command is expressed in, the Appendix I weights of its task-frame objectives, whether θ7 may keep the
horizon during it, its speeds, its jog directions and its name in scripts. The tasks
(:func:`hisar.tasks.build_task`), the teleoperator, the script runner, Fig. 4 and the panel read it
from here; adding a mode is one :func:`register` call (the panel's labels are optional, in app/).

==============  ======  =====  ==============================  =======
mode            script  frame  Appendix I objectives           horizon
==============  ======  =====  ==============================  =======
translate-gaze  pan     {g}    {g} [HHHLLH]                    yes
zoom-gaze       zoom    {c}    {c} [LLHLLH], {g} [LLHLLH]      yes
rotate-view     rotate  {g}    {g} [LLLHHH]                    no
pivot-gaze      pivot   {g}    {g} [LLLHHH]                    yes
==============  ======  =====  ==============================  =======

A command is a per-cycle displacement 6-vector (vx, vy, vz, ωx, ωy, ωz) of the mode's frame, in that
frame (m, rad). Each objective asks for that displacement carried rigidly into its own frame
(:meth:`ModeSpec.in_frame`): the camera and gaze frames are attached to each other, {g} being {c}
turned half a turn about x and moved the gaze distance along the optical axis (Geometry.c_T_g). For
zoom's Δᶜx = [0, 0, dz, 0, 0, 0] that is Appendix I's "the displacement of the gaze frame is the
negative of the camera frame displacement".
"""

from __future__ import annotations

import functools
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hisar.transforms import Mat, inverse, make_pose, skew

Frame = Literal["g", "c"]
FRAMES: tuple[Frame, ...] = ("g", "c")  # the frames a command or an objective may be in
DOF_NAMES = ("x", "y", "z", "rx", "ry", "rz")
WEIGHT_LETTERS = "HML"  # Appendix I's high, medium and low weights (values in hisar.tasks)
DEG = np.pi / 180


@dataclass(frozen=True, eq=False)
class ModeSpec:
    """One view mode. Immutable; identified by its ``name``."""

    name: str  # recorded in session files and settings, e.g. "zoom-gaze" (the paper's task name)
    script_name: str  # the word scripts use after ``mode``, e.g. "zoom"
    dofs: tuple[int, ...]  # the DOF it commands: indices into (x, y, z, rx, ry, rz), all linear or all angular
    objectives: Mapping[str, str]  # Appendix I: task frame -> weight letter per row, e.g. {"g": "HHHLLH"}
    max_speed: float  # full jog speed: m/s for a linear mode, rad/s for an angular one
    click_step: float  # a click (press and release) moves at least this far, m or rad
    jog: Mapping[str, tuple[float, ...]]  # named jog directions, one entry (-1, 0, 1) per DOF, in `frame`
    frame: Frame = "g"  # the frame its command (jog, Fig. 4's caption) is expressed in
    horizon: bool = True  # may θ7 keep the image upright during it (not when the mode turns the image)

    def __post_init__(self) -> None:
        object.__setattr__(self, "dofs", tuple(int(d) for d in self.dofs))
        object.__setattr__(self, "objectives", MappingProxyType(dict(self.objectives)))
        # Directions keep their given numbers: scripts send them, and session files record them, as written.
        object.__setattr__(self, "jog", MappingProxyType({name: tuple(d) for name, d in self.jog.items()}))
        problems = []
        if not self.name or not self.script_name or any(c.isspace() for c in self.script_name):
            problems.append("name and script_name must be non-empty (script_name one word)")
        if not self.dofs or len(set(self.dofs)) != len(self.dofs) or not set(self.dofs) <= set(range(6)):
            problems.append(f"dofs must be distinct indices 0..5, got {self.dofs}")
        elif len({d < 3 for d in self.dofs}) != 1:
            problems.append("dofs must be all translations or all rotations (one speed unit)")
        if self.frame not in FRAMES:
            problems.append(f"frame must be one of {FRAMES}, got {self.frame!r}")
        if not self.objectives:
            problems.append("a mode needs at least one task-frame objective")
        for frame, letters in self.objectives.items():
            if frame not in FRAMES or len(letters) != 6 or not set(letters) <= set(WEIGHT_LETTERS):
                problems.append(f"objective {frame!r}: {letters!r} is not 6 of {WEIGHT_LETTERS} in {FRAMES}")
        if not (self.max_speed > 0 and self.click_step > 0):
            problems.append("max_speed and click_step must be positive")
        if not self.jog:
            problems.append("a mode needs at least one jog direction")
        for name, direction in self.jog.items():
            if len(direction) != len(self.dofs) or not np.all(np.isfinite(direction)) or not any(direction):
                problems.append(f"jog {name!r}: {direction} is not a direction with one entry per DOF")
        if problems:
            raise ValueError(f"view mode {self.name!r}: " + "; ".join(problems))

    @property
    def mode(self) -> Mode:
        return Mode(self.name)

    @property
    def linear(self) -> bool:
        """True if the mode commands translations (speeds in m/s), False for rotations (rad/s)."""
        return self.dofs[0] < 3

    def in_frame(self, command: ArrayLike, frame: Frame, gaze_distance: float) -> NDArray[np.float64]:
        """A command (a displacement of the mode's frame, in it) as the displacement of ``frame``, in it."""
        command = np.asarray(command, dtype=float)
        if frame == self.frame:
            return command
        return twist_map(self.frame, frame, gaze_distance) @ command

    def to_gaze(self, command: ArrayLike, gaze_distance: float) -> NDArray[np.float64]:
        """The gaze frame's displacement Δᵍx for a command in the mode's frame."""
        return self.in_frame(command, "g", gaze_distance)

    def from_gaze(self, delta_g: ArrayLike, gaze_distance: float) -> NDArray[np.float64]:
        """The command, in the mode's frame, that displaces the gaze frame by ``delta_g``."""
        delta_g = np.asarray(delta_g, dtype=float)
        if self.frame == "g":
            return delta_g
        return twist_map("g", self.frame, gaze_distance) @ delta_g


def gaze_in_camera(gaze_distance: float) -> Mat:
    """ᶜT_g: {g} on the optical axis, its z opposite to the camera's (Geometry.c_T_g).

    Written with exact zeros and ones, so that a pure-z command carries over as exactly its negative
    (Appendix I) and recorded sessions replay bit for bit.
    """
    return make_pose(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, gaze_distance])


@functools.lru_cache(maxsize=16)
def twist_map(source: Frame, target: Frame, gaze_distance: float) -> NDArray[np.float64]:
    """Ad(ᵗT_s): a displacement of ``source`` in itself as that of the rigidly attached ``target``."""
    c_T_g = gaze_in_camera(gaze_distance)
    t_T_s = {("c", "g"): inverse(c_T_g), ("g", "c"): c_T_g}[(source, target)]
    R, p = t_T_s[:3, :3], t_T_s[:3, 3]
    ad = np.zeros((6, 6))
    ad[:3, :3] = ad[3:, 3:] = R
    ad[:3, 3:] = skew(p) @ R
    ad.setflags(write=False)
    return ad


class _ModeType(type):
    """Iterating :class:`Mode` gives the registered modes, in registration order."""

    def __iter__(cls) -> Iterator[Mode]:
        return iter(list(_MODES.values()))

    def __len__(cls) -> int:
        return len(_MODES)


class Mode(str, metaclass=_ModeType):
    """A registered view mode, by name: a ``str`` equal to its name ("zoom-gaze").

    Used like the enum it replaces: ``Mode.ZOOM_GAZE``, ``Mode("zoom-gaze")`` (ValueError if no such
    mode is registered), ``mode.value``, ``for mode in Mode``; one instance per name, so ``is`` works.
    """

    __slots__ = ()
    TRANSLATE_GAZE: ClassVar[Mode]
    ZOOM_GAZE: ClassVar[Mode]
    ROTATE_VIEW: ClassVar[Mode]
    PIVOT_GAZE: ClassVar[Mode]

    def __new__(cls, value: str) -> Mode:
        mode = _MODES.get(value) if isinstance(value, str) else None
        if mode is None:
            raise ValueError(f"{value!r} is not a view mode (one of {', '.join(_MODES)})")
        return mode

    @property
    def value(self) -> str:
        return str.__str__(self)

    @property
    def spec(self) -> ModeSpec:
        return _SPECS[self]

    def __str__(self) -> str:
        return self.value

    def __repr__(self) -> str:
        return f"Mode({self.value!r})"

    def __reduce__(self) -> tuple[Any, ...]:
        return Mode, (self.value,)

    def __copy__(self) -> Mode:
        return self

    def __deepcopy__(self, memo: dict[int, Any]) -> Mode:
        return self


_MODES: dict[str, Mode] = {}
_SPECS: dict[str, ModeSpec] = {}


def register(spec: ModeSpec) -> Mode:
    """Add a view mode; every part of the library and the panel pick it up from here."""
    if spec.name in _MODES:
        raise ValueError(f"view mode {spec.name!r} is already registered")
    if spec.script_name in {s.script_name for s in _SPECS.values()}:
        raise ValueError(f"script name {spec.script_name!r} is already taken")
    mode = str.__new__(Mode, spec.name)
    _MODES[spec.name] = mode
    _SPECS[spec.name] = spec
    return mode


def unregister(mode: Mode | str) -> None:
    """Remove a view mode (for tests and experiments; the four of Appendix I stay)."""
    if mode in BUILT_IN:
        raise ValueError(f"{mode} is one of Appendix I's modes")
    del _MODES[mode], _SPECS[mode]


def mode_spec(mode: Mode | str) -> ModeSpec:
    """The spec of a registered mode, by Mode or name."""
    return Mode(mode).spec


def by_script_name(word: str) -> Mode | None:
    """The mode a script's ``mode WORD`` selects, or None."""
    return next((Mode(s.name) for s in _SPECS.values() if s.script_name == word), None)


# The four view control tasks of Section 4 and Appendix I. Jog directions: gaze frame x is the
# image's right, y its up; zoom's "in" moves the camera forward (+z of {c}); rotate's "left" is
# counter-clockwise about the line of sight.
Mode.TRANSLATE_GAZE = register(
    ModeSpec(
        name="translate-gaze",
        script_name="pan",
        dofs=(0, 1),
        objectives={"g": "HHHLLH"},
        max_speed=0.040,
        click_step=0.002,
        jog={"left": (-1, 0), "right": (1, 0), "up": (0, 1), "down": (0, -1)},
    )
)
Mode.ZOOM_GAZE = register(
    ModeSpec(
        name="zoom-gaze",
        script_name="zoom",
        dofs=(2,),
        frame="c",  # "more naturally expressed with respect to the camera frame" (Appendix I)
        objectives={"c": "LLHLLH", "g": "LLHLLH"},
        max_speed=0.030,
        click_step=0.002,
        jog={"in": (1,), "out": (-1,)},
    )
)
Mode.ROTATE_VIEW = register(
    ModeSpec(
        name="rotate-view",
        script_name="rotate",
        dofs=(5,),
        objectives={"g": "LLLHHH"},
        horizon=False,  # a horizon term would fight the commanded rotation
        max_speed=45 * DEG,
        click_step=2 * DEG,
        jog={"left": (1,), "right": (-1,)},
    )
)
Mode.PIVOT_GAZE = register(
    ModeSpec(
        name="pivot-gaze",
        script_name="pivot",
        dofs=(3, 4),
        objectives={"g": "LLLHHH"},
        max_speed=20 * DEG,
        click_step=1 * DEG,
        jog={"up": (-1, 0), "down": (1, 0), "left": (0, -1), "right": (0, 1)},
    )
)
BUILT_IN: tuple[Mode, ...] = tuple(Mode)
