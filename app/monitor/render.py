"""The image through the laparoscope, rendered on the server with OpenGL (moderngl, headless EGL).

The scope monitor must refresh at 10 Hz or more while the arm moves, on any browser. A browser that
renders WebGL in software (hospital PCs, VMs, remote desktops) draws our page 2-4 times a second,
and ``client.get_render`` renders inside one of those frames, so a monitor rendered by the page ran
at 0.5 images/s there (bench/page_cost.py). The scope sees only the abdominal cavity, a few thousand
triangles: rendered here, once for every browser, it takes a few milliseconds (a GPU's driver, or
Mesa's llvmpipe where there is none), and each page only shows a 320x240 JPEG.

The cavity is the one the scene draws (app.scene.cavity: the textured floor and the organs), plus the
second instrument when a run has one, lit as a laparoscope lights it: by its own light at the lens,
falling off with distance, a little wet sheen, a little ambient. Colours are sRGB, lit in linear light.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
from multiprocessing.connection import Connection

import numpy as np
import trimesh
from numpy.typing import NDArray

from app.scene.instrument_view import SHAFT_COLOR, SHAFT_LENGTH, SHAFT_RADIUS, TIP_COLOR
from app.scene.meshes import Color, pose_along
from hisar.follow import Instrument
from hisar.transforms import Mat, inverse

STARTUP_S = 30.0  # for the render process to import, open EGL and load the cavity (~1 s here)
NEAR, FAR = 0.002, 1.0  # m: the lens is millimetres from tissue; the cavity is ~0.5 m across
BACKGROUND = (0.10, 0.03, 0.03)  # what no tissue covers: the dark of an unlit abdomen
LIGHT_REACH = 0.09  # m: the scope's light falls to half at this distance (1 / (1 + (d / reach)²))
LIGHT, AMBIENT, SHEEN = 2.1, 0.10, 0.18  # the lens light's strength, the ambient floor, the specular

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
    colour = vec4(sqrt(clamp(lit, 0.0, 1.0)), 1.0);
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

    def __init__(self, cavity: list[tuple[str, trimesh.Trimesh, Color | None]], width: int, height: int) -> None:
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

    def render(self, pose: Mat, fov: float, instrument: Instrument | None = None) -> NDArray[np.uint8]:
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
        for drawable in drawables:
            program["model"].write(drawable.model.T.astype("f4").tobytes())
            program["albedo"].value = drawable.albedo
            program["textured"].value = drawable.texture is not None
            if drawable.texture is not None:
                drawable.texture.use(0)
                program["texture0"].value = 0
            drawable.vao.render()
        pixels = self._framebuffer.read(components=3, alignment=1)
        return np.frombuffer(pixels, dtype=np.uint8).reshape(self.height, self.width, 3)[::-1].copy()

    def release(self) -> None:
        self.ctx.release()


Cavity = list[tuple[str, trimesh.Trimesh, Color | None]]


class RenderProcess:
    """A :class:`CavityRenderer` in a process of its own, asked for one image at a time.

    OpenGL calls hold Python's GIL for the whole frame: in the server's process another thread
    waited up to 7 ms (p99; 86 ms for the first frame) per image, so the publisher and the websocket
    would wait for every image, and a control loop run as a thread would miss its cycles. Here the
    server's thread only waits on a pipe (which releases the GIL); the pixels come back as bytes.
    """

    def __init__(self, cavity: Cavity, width: int, height: int) -> None:
        context = multiprocessing.get_context("spawn")  # a fresh interpreter: no copy of the server's threads
        self._conn, child = context.Pipe()
        self._process = context.Process(
            target=_serve, args=(child, cavity, width, height), name="hisar-scope-render", daemon=True
        )
        self._process.start()
        child.close()
        self.width, self.height = width, height
        if not self._conn.poll(STARTUP_S):
            self.close()
            raise RuntimeError(f"the scope renderer did not start in {STARTUP_S:.0f} s")
        status, detail = self._conn.recv()
        if status != "ready":
            self.close()
            raise RuntimeError(detail)
        self.renderer: str = detail  # the GL renderer's name

    def render(self, pose: Mat, fov: float, instrument: Instrument | None = None) -> NDArray[np.uint8]:
        """As :meth:`CavityRenderer.render`; EOFError or OSError if the process is gone."""
        self._conn.send((pose, fov, instrument))
        pixels = self._conn.recv_bytes()
        return np.frombuffer(pixels, dtype=np.uint8).reshape(self.height, self.width, 3)

    def close(self) -> None:
        with contextlib.suppress(OSError, ValueError):  # already gone
            self._conn.send(None)
        self._process.join(2.0)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(2.0)
        self._conn.close()


def _serve(conn: Connection, cavity: Cavity, width: int, height: int) -> None:
    """The render process: open the renderer, say so (or why not), then answer each request with pixels."""
    os.nice(10)  # the picture yields to the control loop and the browsers on a small machine
    try:
        renderer = CavityRenderer(cavity, width, height)
    except Exception as error:  # no EGL, no OpenGL 3.3: the server's browsers render instead
        conn.send(("failed", f"{type(error).__name__}: {error}"))
        return
    conn.send(("ready", renderer.renderer))
    try:
        while (request := conn.recv()) is not None:
            conn.send_bytes(renderer.render(*request).tobytes())
    except (EOFError, OSError):  # the server is gone
        pass
    finally:
        renderer.release()
