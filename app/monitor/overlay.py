"""What the scope monitor draws over the image through the laparoscope.

A crosshair at the gaze point, a horizon mark (the world's level line, as the image shows it), and
the current mode's directions: where each of its jog directions moves the view. Everything is
computed from the camera pose and the mode registry (hisar.modes), so a mode added there gets its
arrows here without a line of UI code. Images are (H, W, 3) uint8, pixels x right and y down, the
camera in viser's OpenCV convention ({c}: +x right, +y down, +z forward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from PIL import Image, ImageDraw

from hisar.modes import ModeSpec
from hisar.transforms import Mat

CROSSHAIR = (255, 255, 255)
SHADOW = (0, 0, 0)
HORIZON = (255, 210, 60)
ARROW = (90, 200, 255)
LEVEL_EPS = 0.05  # |z_b × z_c| below this (within ~3° of looking straight up or down): no horizon


def horizon_direction(R_b_c: Mat) -> NDArray[np.float64] | None:
    """The image direction (unit, pixels: x right, y down) of the world's level line, or None.

    The level line through the gaze point is horizontal in {b} and square to the line of sight:
    h = z_b × z_c. Its image direction is h in {c}'s x and y. Looking straight down it is undefined
    (as for the horizon objective, hisar.control.objectives.HorizonObjective).
    """
    z_c = R_b_c[:, 2]
    h = np.cross([0.0, 0.0, 1.0], z_c)
    if np.linalg.norm(h) < LEVEL_EPS:
        return None
    d = np.array([h @ R_b_c[:, 0], h @ R_b_c[:, 1]])
    return d / np.linalg.norm(d)


@dataclass(frozen=True)
class Glyph:
    """How one jog direction moves the view: ``kind`` in {"pan", "zoom", "roll"} and its image direction."""

    kind: str
    direction: tuple[float, float]  # pan: the unit image direction the view moves; zoom/roll: (±1, 0)


def mode_glyphs(spec: ModeSpec, gaze_distance: float) -> list[Glyph]:
    """One glyph per jog direction of ``spec``: its motion of the camera frame, classified.

    The camera's twist in {c} (ModeSpec.in_frame) says it: a sideways motion of the camera (pan,
    or pivot, which swings the camera about the gaze point) is an arrow that way; a motion along the
    line of sight is zoom (+1 in); a turn about it is a roll (+1: the camera turns clockwise as seen
    from behind, the image turns counter-clockwise).
    """
    glyphs = []
    for direction in spec.jog.values():
        command = np.zeros(6)
        command[list(spec.dofs)] = direction
        twist = spec.in_frame(command, "c", gaze_distance)
        v, w = twist[:3], twist[3:]
        sideways = np.hypot(v[0], v[1])
        if not spec.linear and abs(w[2]) > np.hypot(w[0], w[1]):
            glyphs.append(Glyph("roll", (float(np.sign(w[2])), 0.0)))
        elif sideways > abs(v[2]):
            glyphs.append(Glyph("pan", (float(v[0] / sideways), float(v[1] / sideways))))
        elif abs(v[2]) > 0:
            glyphs.append(Glyph("zoom", (float(np.sign(v[2])), 0.0)))
    return glyphs


def draw_overlay(
    image: NDArray[np.uint8],
    R_b_c: Mat | None,
    glyphs: list[Glyph],
    caption: str = "",
) -> NDArray[np.uint8]:
    """The image with the crosshair (centre: the gaze point is on the optical axis), horizon and glyphs.

    ``R_b_c`` None (an overview image) draws the caption only.
    """
    picture = Image.fromarray(np.ascontiguousarray(image[..., :3]))
    draw = ImageDraw.Draw(picture)
    h, w = image.shape[:2]
    cx, cy = w / 2, h / 2
    unit = min(w, h) / 24  # the glyphs scale with the image
    if R_b_c is not None:
        level = horizon_direction(R_b_c)
        if level is not None:
            for inner, outer in ((2.2, 6.0), (-6.0, -2.2)):  # two bars beside the crosshair, like an attitude mark
                p0 = (cx + inner * unit * level[0], cy + inner * unit * level[1])
                p1 = (cx + outer * unit * level[0], cy + outer * unit * level[1])
                _line(draw, p0, p1, HORIZON, max(2, round(unit / 4)))
        for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            _line(
                draw,
                (cx + dx * 0.5 * unit, cy + dy * 0.5 * unit),
                (cx + dx * 1.6 * unit, cy + dy * 1.6 * unit),
                CROSSHAIR,
                max(1, round(unit / 6)),
            )
        for glyph in glyphs:
            _glyph(draw, glyph, cx, cy, unit)
    if caption:
        draw.text((6 + 1, h - 16 + 1), caption, fill=SHADOW)
        draw.text((6, h - 16), caption, fill=CROSSHAIR)
    return np.asarray(picture)


def _line(
    draw: ImageDraw.ImageDraw, p0: tuple[float, float], p1: tuple[float, float], color: tuple[int, ...], width: int
) -> None:
    """A line with a dark outline, legible on bright tissue and on the dark cavity alike."""
    draw.line([p0, p1], fill=SHADOW, width=width + 2)
    draw.line([p0, p1], fill=color, width=width)


def _arrow(draw: ImageDraw.ImageDraw, tail: tuple[float, float], tip: tuple[float, float], unit: float) -> None:
    _line(draw, tail, tip, ARROW, max(2, round(unit / 5)))
    angle = math.atan2(tip[1] - tail[1], tip[0] - tail[0])
    head = [tip]
    for side in (-1, 1):
        a = angle + math.pi + side * 0.5
        head.append((tip[0] + 0.9 * unit * math.cos(a), tip[1] + 0.9 * unit * math.sin(a)))
    draw.polygon(head, fill=ARROW, outline=SHADOW)


def _glyph(draw: ImageDraw.ImageDraw, glyph: Glyph, cx: float, cy: float, unit: float) -> None:
    if glyph.kind == "pan":  # an arrow near the edge, pointing the way the view goes
        dx, dy = glyph.direction
        reach = (cx - 1.5 * unit) * abs(dx) + (cy - 1.5 * unit) * abs(dy)
        _arrow(
            draw,
            (cx + dx * (reach - 2.2 * unit), cy + dy * (reach - 2.2 * unit)),
            (cx + dx * reach, cy + dy * reach),
            unit,
        )
    elif glyph.kind == "zoom":  # zoom in: arrows towards the corners (the image grows); out: to the centre
        inward = glyph.direction[0] < 0
        for sx in (-1, 1):
            for sy in (-1, 1):
                far = (cx + sx * (cx - 1.5 * unit), cy + sy * (cy - 1.5 * unit))
                near = (far[0] - sx * 2.0 * unit, far[1] - sy * 2.0 * unit)
                _arrow(draw, far if inward else near, near if inward else far, unit)
    elif glyph.kind == "roll":  # an arc around the crosshair, turning the way the image turns
        radius = 3.4 * unit
        box = [cx - radius, cy - radius, cx + radius, cy + radius]
        start = -60 if glyph.direction[0] > 0 else 120  # left (−) and right (+) arcs on opposite sides
        draw.arc(box, start, start + 120, fill=ARROW, width=max(2, round(unit / 5)))
        # Image angles grow clockwise (y down): the camera's positive roll turns the image the other way.
        end = math.radians(start if glyph.direction[0] > 0 else start + 120)
        tip = (cx + radius * math.cos(end), cy + radius * math.sin(end))
        along = end - (math.pi / 2 if glyph.direction[0] > 0 else -math.pi / 2)
        tail = (tip[0] - 0.8 * unit * math.cos(along), tip[1] - 0.8 * unit * math.sin(along))
        _arrow(draw, tail, tip, unit)
