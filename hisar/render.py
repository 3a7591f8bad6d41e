"""The image through the laparoscope: the cavity as the scope sees it, rendered with OpenGL (moderngl,
headless EGL: a GPU's driver, or Mesa's llvmpipe where there is none).

The cavity is the patient's anatomy (hisar.anatomy, the one source: the viser scene draws the same
parts) plus the second instrument when a run has one, lit as a laparoscope lights it: by its own light
at the lens, falling off with distance, a little wet sheen, a little ambient. Colours are sRGB, lit in
linear light. The demo server runs it in a process of its own (app.monitor.render); the Gymnasium
environment (hisar.gym) renders with it directly. moderngl is imported only when a renderer is made.
"""

from __future__ import annotations

import math
import os

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from hisar.anatomy import Anatomy, Color, load_anatomy
from hisar.follow import Instrument
from hisar.nogo import NoGoRegion
from hisar.transforms import Mat, inverse, pose_along

NEAR, FAR = 0.002, 1.0  # m: the lens is millimetres from tissue; the cavity is ~0.5 m across
BACKGROUND = (0.10, 0.03, 0.03)  # what no tissue covers: the dark of an unlit abdomen
LIGHT_REACH = 0.09  # m: the scope's light falls to half at this distance (1 / (1 + (d / reach)²))
LIGHT, AMBIENT, SHEEN = 2.1, 0.10, 0.18  # the lens light's strength, the ambient floor, the specular

# The second instrument, as the scene draws it too (app.scene.instrument_view)
SHAFT_LENGTH = 0.36  # m, drawn back from the tip (the tip stays well within this of its port)
SHAFT_RADIUS = 0.0025  # m, a 5 mm instrument
SHAFT_COLOR = (200, 205, 215)
TIP_COLOR = (235, 60, 60)
NOGO_COLOR = (235, 60, 200)  # the no-go regions (hisar.nogo), magenta: no tissue is that colour
NOGO_OPACITY = 0.35

Cavity = list[tuple[str, trimesh.Trimesh, Color | None]]


def cavity(port: ArrayLike, anatomy: Anatomy | None = None) -> Cavity:
    """What the scope sees inside the abdomen below ``port``, in {b}: the opaque parts of the anatomy
    (the default patient if None), placed at ``port``: the textured floor (no colour) and the organs
    on it. The viser scene and this renderer both draw this."""
    placed = (anatomy or load_anatomy()).placed_at(port)
    return [(p.name, p.mesh, p.color) for p in placed.parts if p.opacity >= 1.0]


_VERTEX = """
#version 330
uniform mat4 view_projection;
uniform mat4 model;
in vec3 in_position;
in vec3 in_normal;
in vec2 in_uv;
out vec3 position;
out vec3 normal;
out vec2 uv;
void main() {
    vec4 world = model * vec4(in_position, 1.0);
    position = world.xyz;
    normal = mat3(model) * in_normal;
    uv = in_uv;
    gl_Position = view_projection * world;
}
"""

_FRAGMENT = """
#version 330
uniform vec3 albedo;          // linear RGB
uniform bool textured;
uniform sampler2D texture0;   // sRGB texels
uniform vec3 lens;            // the scope's light, at the lens
uniform float reach, light, ambient, sheen;
uniform float alpha;          // 1 but for the translucent no-go regions
in vec3 position;
in vec3 normal;
in vec2 uv;
out vec4 colour;
void main() {
    // sRGB as gamma 2: a square and a square root (software GL pays for every pow of every pixel)
    vec3 texel = textured ? texture(texture0, uv).rgb : vec3(1.0);
    vec3 base = textured ? texel * texel : albedo;
    vec3 to_lens = lens - position;
    float d2 = dot(to_lens, to_lens);
    vec3 l = to_lens * inversesqrt(d2);
    vec3 n = normalize(normal);
    float facing = abs(dot(n, l));  // both sides lit: the lens may see any face
    float falloff = 1.0 / (1.0 + d2 / (reach * reach));
    float s = facing * facing; s *= s; s *= s; s *= s; s *= s; s *= s;  // facing^64: light and eye coincide
    vec3 lit = base * (ambient + light * falloff * facing) + sheen * falloff * s;
    colour = vec4(sqrt(clamp(lit, 0.0, 1.0)), alpha);
}
"""


def srgb_to_linear(color: Color) -> tuple[float, float, float]:
    """sRGB to linear light as gamma 2 (the shader's: a square, and a square root back)."""
    r, g, b = (float(c) / 255.0 for c in color)
    return (r * r, g * g, b * b)


def projection(fov: float, aspect: float, near: float = NEAR, far: float = FAR) -> NDArray[np.float64]:
    """OpenCV camera axes (+x right, +y down, +z forward) to OpenGL clip space, vertical angle ``fov``.

    The image's top row is the camera's −y side; depth runs from ``near`` (−1) to ``far`` (+1).
    """
    f = 1.0 / math.tan(fov / 2.0)
    return np.array(
        [
            [f / aspect, 0.0, 0.0, 0.0],
            [0.0, -f, 0.0, 0.0],
            [0.0, 0.0, (far + near) / (far - near), -2.0 * far * near / (far - near)],
            [0.0, 0.0, 1.0, 0.0],
        ]
    )


def view_projection(pose: Mat, fov: float, aspect: float) -> NDArray[np.float64]:
    """{b} to clip space for a camera at ``pose`` (4x4 in {b}, OpenCV axes)."""
    return projection(fov, aspect) @ inverse(pose)


class _Drawable:
    """One mesh on the GPU: its vertex array, colour or texture, and where it is."""

    def __init__(self, ctx, program, mesh: trimesh.Trimesh, color: Color | None) -> None:  # type: ignore[no-untyped-def]
        vertices = np.asarray(mesh.vertices, dtype="f4")
        normals = np.asarray(mesh.vertex_normals, dtype="f4")
        uv = getattr(mesh.visual, "uv", None)
        self.texture = None
        if color is None and uv is not None:
            image = np.asarray(mesh.visual.material.image.convert("RGB"))[::-1]  # rows bottom-up: v = 0 below
            self.texture = ctx.texture((image.shape[1], image.shape[0]), 3, np.ascontiguousarray(image).tobytes())
            self.texture.build_mipmaps()  # the floor seen at a glancing angle: no shimmer
        else:
            uv = np.zeros((len(vertices), 2))
        data = np.hstack([vertices, normals, np.asarray(uv, dtype="f4")]).astype("f4")
        indices = np.asarray(mesh.faces, dtype="i4")
        self.vao = ctx.vertex_array(
            program,
            [(ctx.buffer(data.tobytes()), "3f 3f 2f", "in_position", "in_normal", "in_uv")],
            ctx.buffer(indices.tobytes()),
        )
        self.albedo = srgb_to_linear(color if color is not None else (255, 255, 255))
        self.model = np.eye(4)
        self.visible = True


class CavityRenderer:
    """Renders the scope's view of the cavity; create and use it in one thread (its GL context's)."""

    def __init__(self, cavity: Cavity, width: int, height: int) -> None:
        import moderngl

        # llvmpipe (no GPU) spreads a frame over every core by default; one thread renders this
        # small image in a few ms and leaves the other core to the control loop.
        os.environ.setdefault("LP_NUM_THREADS", "1")
        self.ctx = moderngl.create_standalone_context(backend="egl")
        self.renderer = self.ctx.info["GL_RENDERER"]
        self.width, self.height = width, height
        self.program = self.ctx.program(vertex_shader=_VERTEX, fragment_shader=_FRAGMENT)
        self.program["reach"].value = LIGHT_REACH
        self.program["light"].value = LIGHT
        self.program["ambient"].value = AMBIENT
        self.program["sheen"].value = SHEEN
        # No multisampling: on llvmpipe it more than doubles a frame (7 -> 16 ms at 320x240), and the
        # organs' edges at this size are barely stepped.
        size = (width, height)
        self._framebuffer = self.ctx.framebuffer(
            color_attachments=[self.ctx.renderbuffer(size)], depth_attachment=self.ctx.depth_renderbuffer(size)
        )
        # Untextured first: the organs lie on the floor, and what they hide of it the depth test skips.
        drawables = [_Drawable(self.ctx, self.program, mesh, color) for _, mesh, color in cavity]
        self._tissue = sorted(drawables, key=lambda d: d.texture is not None)
        shaft = trimesh.creation.cylinder(radius=SHAFT_RADIUS, height=SHAFT_LENGTH, sections=24)
        shaft.apply_translation((0.0, 0.0, SHAFT_LENGTH / 2))  # from the tip back along +z, as in the scene
        self._shaft = _Drawable(self.ctx, self.program, shaft, SHAFT_COLOR)
        self._tip = _Drawable(
            self.ctx, self.program, trimesh.creation.icosphere(subdivisions=2, radius=0.004), TIP_COLOR
        )
        # The no-go regions: a unit sphere and a unit box, scaled and placed per region.
        self._shapes = {
            "sphere": _Drawable(self.ctx, self.program, trimesh.creation.icosphere(subdivisions=3), NOGO_COLOR),
            "box": _Drawable(self.ctx, self.program, trimesh.creation.box((2.0, 2.0, 2.0)), NOGO_COLOR),
        }

    def render(
        self, pose: Mat, fov: float, instrument: Instrument | None = None, regions: tuple[NoGoRegion, ...] = ()
    ) -> NDArray[np.uint8]:
        """The image (height x width x 3, RGB, top row first) of a camera at ``pose`` with angle ``fov``."""
        drawables = list(self._tissue)
        if instrument is not None:
            at_tip = pose_along(-np.asarray(instrument.direction), np.asarray(instrument.tip))
            self._shaft.model = self._tip.model = at_tip
            drawables += [self._shaft, self._tip]
        ctx, program = self.ctx, self.program
        self._framebuffer.use()
        ctx.enable(ctx.DEPTH_TEST)
        ctx.clear(*BACKGROUND, 1.0)
        program["view_projection"].write(view_projection(pose, fov, self.width / self.height).T.astype("f4").tobytes())
        program["lens"].value = tuple(float(v) for v in pose[:3, 3])
        program["alpha"].value = 1.0
        for drawable in drawables:
            self._draw(drawable, drawable.model)
        if regions:  # after the opaque ones, blended over them, hiding nothing behind (no depth written)
            ctx.enable(ctx.BLEND)
            ctx.blend_func = ctx.SRC_ALPHA, ctx.ONE_MINUS_SRC_ALPHA
            self._framebuffer.depth_mask = False
            program["alpha"].value = NOGO_OPACITY
            for region in regions:
                model = np.diag([*(region.size * 3 if region.shape == "sphere" else region.size), 1.0])
                model[:3, 3] = region.centre
                self._draw(self._shapes[region.shape], model)
            self._framebuffer.depth_mask = True
            ctx.disable(ctx.BLEND)
        pixels = self._framebuffer.read(components=3, alignment=1)
        return np.frombuffer(pixels, dtype=np.uint8).reshape(self.height, self.width, 3)[::-1].copy()

    def _draw(self, drawable: _Drawable, model: NDArray[np.float64]) -> None:
        program = self.program
        program["model"].write(model.T.astype("f4").tobytes())
        program["albedo"].value = drawable.albedo
        program["textured"].value = drawable.texture is not None
        if drawable.texture is not None:
            drawable.texture.use(0)
            program["texture0"].value = 0
        drawable.vao.render()

    def release(self) -> None:
        self.ctx.release()
