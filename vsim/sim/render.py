"""Offscreen rendering of a :class:`~vsim.sim.scene.Scene`: the eye view and an overview.

:class:`CameraRenderer` renders what the camera body's ``eye`` camera sees (RGB,
and for ground truth in tests: depth along the optical axis and per-pixel geom
ids), with the camera's own shell geoms hidden, and an external overview of
camera and target.

Fast by default for software EGL (Mesa llvmpipe): no shadows (the shadow map
pass costs ~10x a frame), no multisampling (``vis.quality.offsamples = 0``) and
an offscreen buffer the size of the image. ``pretty=True`` turns shadows and
multisampling (8 samples asked for) on, for videos. For the marked sphere, whose silhouette is
measured (``vsim.vision.sphere_fit``), MuJoCo's built-in sphere mesh is made
finer (:data:`SILHOUETTE_MESH`): with MuJoCo's default 28 slices x 16 stacks its
silhouette is a polygon 0.6% smaller than the sphere, which would bias lambda by
-0.6%; 48 x 24 leaves -0.2% at 1.4x the frame time (64 x 32: -0.1%, 2x).

Reading the eye view: the GL buffer is read into an array the renderer keeps
(no array made per frame); :meth:`CameraRenderer.rgb` hands out a fresh
top-down copy, and :meth:`CameraRenderer.frame` the fast path for measuring: a
top-down RGBA *view* of that buffer (rows reversed by strides, no copy), read as
RGBA, which Mesa copies out of its RGBA framebuffer without converting each
pixel (RGB costs ~0.2 ms more at 640x480).

GL contexts are created lazily, on the first image, in the process that asks
for it; :meth:`CameraRenderer.close` is idempotent. A GL context must not cross
a fork: a child forked from a process holding one deadlocks when it creates its
own, so in a child forked from a process that has made a context here,
rendering raises :class:`RenderError` instead of hanging. Create scenes and renderers
inside worker processes, after the fork (the parent should not render first). On EGL a context is also
bound to the thread that made it (``eglMakeCurrent`` refuses it in another while it is current): a
renderer whose contexts were made in one thread raises :class:`RenderError` in another.
"""
from __future__ import annotations

import os
import threading
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from vsim.camera import Camera
from vsim.sim.scene import CAMERA_NAME, CAMERA_SHELL_GROUP, OVERVIEW_CAMERA, Scene
from vsim.targets import MarkedSphere, Target

#: (slices, stacks) of MuJoCo's built-in sphere and cylinder meshes: MuJoCo's default,
#: and the finer one used where a sphere's silhouette is measured.
DEFAULT_MESH = (28, 16)
SILHOUETTE_MESH = (48, 24)

#: glReadPixels formats (MjrContext.readPixelFormat): MuJoCo's default, and the fast one.
_GL_RGB = 0x1907
_GL_RGBA = 0x1908

#: Process ids that have created a GL context (inherited by forked children).
_PROCESSES_WITH_CONTEXT: set[int] = set()


class RenderError(RuntimeError):
    """Rendering is not possible here (closed renderer, a GL context inherited across a fork or made in another
    thread)."""


@dataclass(frozen=True)
class RenderSettings:
    shadows: bool
    offsamples: int  # multisamples of the offscreen buffer
    shadowsize: int  # shadow map size (0: none allocated)
    mesh: tuple[int, int] = DEFAULT_MESH  # (slices, stacks) of built-in meshes


FAST = RenderSettings(shadows=False, offsamples=0, shadowsize=0)
PRETTY = RenderSettings(shadows=True, offsamples=8, shadowsize=4096)


def render_settings(target: Target, pretty: bool = False, shadows: bool = False) -> RenderSettings:
    """FAST or PRETTY (FAST with shadows: the scene's lights cast them, at ~10x a frame's cost on
    software EGL), with the finer sphere mesh for a target whose silhouette is measured."""
    base = PRETTY if pretty else replace(FAST, shadows=True, shadowsize=2048) if shadows else FAST
    if isinstance(target, MarkedSphere):
        return replace(base, mesh=SILHOUETTE_MESH)
    return base


def set_render_settings(spec: mujoco.MjSpec, settings: RenderSettings) -> None:
    """Write ``settings`` into a scene spec, so that MuJoCo's own renderer of its MJCF draws the eye view as
    vsim does: the offscreen multisamples, the shadow map, the built-in meshes' quality, and the lights casting
    shadows only when shadows are on (``vsim export``)."""
    spec.visual.quality.offsamples = settings.offsamples
    spec.visual.quality.shadowsize = settings.shadowsize
    spec.visual.quality.numslices, spec.visual.quality.numstacks = settings.mesh
    for light in spec.lights:
        light.castshadow = light.castshadow and settings.shadows


def _check_process() -> None:
    """Refuse to create a context in a forked child of a process that held one (it would deadlock)."""
    pid = os.getpid()
    inherited = _PROCESSES_WITH_CONTEXT - {pid}
    if inherited:
        raise RenderError(
            f"a GL context was created in parent process {min(inherited)} before this process was forked; "
            "a forked child cannot render then (EGL deadlocks): render only in worker processes, "
            "or start workers with the 'spawn' method"
        )


def rendering_thread(contexts_made: bool, made_in: int, owner: str) -> int:
    """The thread that renders now; RenderError where ``owner`` has made its contexts (``contexts_made``) in another
    thread, ``made_in``, on EGL (vsim's back end, MUJOCO_GL=egl: it binds a context to the thread that made it
    current; the other back ends are not checked)."""
    thread = threading.get_ident()
    if contexts_made and thread != made_in and os.environ.get("MUJOCO_GL", "").lower() == "egl":
        raise RenderError(
            f"{owner}: its GL contexts were made in thread {made_in}, and EGL binds a context to its thread; render "
            f"from that thread, or make the simulation or env in the thread that uses it ({thread})"
        )
    return thread


def mujoco_renderer(model: mujoco.MjModel, width: int, height: int, settings: RenderSettings) -> mujoco.Renderer:
    """A mujoco.Renderer whose GL context gets ``settings`` and a ``width`` x ``height`` buffer.

    The offscreen buffer, multisampling and mesh quality are read from the model
    when the context is made; they are set for that moment and restored after.
    """
    _check_process()
    saved = (
        model.vis.global_.offwidth,
        model.vis.global_.offheight,
        model.vis.quality.offsamples,
        model.vis.quality.shadowsize,
        model.vis.quality.numslices,
        model.vis.quality.numstacks,
    )
    try:
        model.vis.global_.offwidth = width
        model.vis.global_.offheight = height
        model.vis.quality.offsamples = settings.offsamples
        model.vis.quality.shadowsize = settings.shadowsize
        model.vis.quality.numslices, model.vis.quality.numstacks = settings.mesh
        renderer = mujoco.Renderer(model, height, width)
    finally:
        (
            model.vis.global_.offwidth,
            model.vis.global_.offheight,
            model.vis.quality.offsamples,
            model.vis.quality.shadowsize,
            model.vis.quality.numslices,
            model.vis.quality.numstacks,
        ) = saved
    _PROCESSES_WITH_CONTEXT.add(os.getpid())
    return renderer


def eye_option() -> mujoco.MjvOption:
    """Visualisation options for the eye view: the camera's own shell group hidden."""
    option = mujoco.MjvOption()
    option.geomgroup[CAMERA_SHELL_GROUP] = 0
    return option


def overview_option() -> mujoco.MjvOption:
    """Visualisation options for the overview: the camera's shell shown (MuJoCo hides groups 3-5 by default)."""
    option = mujoco.MjvOption()
    option.geomgroup[CAMERA_SHELL_GROUP] = 1
    return option


def fixed_camera(model: mujoco.MjModel, name: str) -> mujoco.MjvCamera:
    """The MjvCamera that renders through the model's camera ``name``."""
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
    camera.fixedcamid = model.camera(name).id
    return camera


class CameraRenderer:
    """The eye view (RGB, depth, segmentation) and the overview of a scene, rendered offscreen.

    Every image shows the scene's current state: the camera pose is recomputed
    from ``qpos`` first (``mj_kinematics`` + ``mj_camlight``), because after
    ``mj_step`` MuJoCo's derived poses are those of the state before the step.
    Images are fresh arrays the caller may keep, but for :meth:`frame`, a view
    that the next image overwrites.
    """

    def __init__(self, scene: Scene, pretty: bool = False, shadows: bool = False, eye: Camera | None = None):
        self.scene = scene
        self.eye = scene.camera if eye is None else eye  # the pinhole image the eye renders: the sensor's by default
        self._eye_model = scene.model if self.eye == scene.camera else scene.eye_model(self.eye)
        self.pretty = pretty
        self.settings = render_settings(scene.target, pretty, shadows)
        self._eye: mujoco.Renderer | None = None
        self._overviews: dict[tuple[int, int], mujoco.Renderer] = {}
        self._eye_option = eye_option()
        self._overview_option = overview_option()
        self._eye_camera = fixed_camera(scene.model, CAMERA_NAME)
        self._perturb = mujoco.MjvPerturb()
        self._pixels: dict[tuple[int, int], np.ndarray] = {}  # (readPixelFormat, renderer id) -> buffer
        self._pid = os.getpid()
        self._thread = threading.get_ident()  # the thread its contexts are made in and bound to
        self._closed = False

    # -- life cycle ---------------------------------------------------------------
    def __enter__(self) -> "CameraRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Free the GL contexts (idempotent). A closed renderer cannot render again."""
        self._closed = True
        if os.getpid() != self._pid:
            self._forget_inherited()
            return
        renderers = [self._eye, *self._overviews.values()]
        self._eye = None
        self._overviews = {}
        self._pixels = {}
        for renderer in renderers:
            if renderer is not None:
                renderer.close()

    def _forget_inherited(self) -> None:
        """Drop contexts inherited across a fork without touching them (they belong to the parent)."""
        self._eye = None
        self._overviews = {}
        self._pixels = {}
        self._pid = os.getpid()

    # -- images -------------------------------------------------------------------
    def rgb(self) -> np.ndarray:
        """The eye view, (H, W, 3) uint8, row 0 at the top (pixel (u, v) is ``image[v, u]``)."""
        renderer = self._eye_renderer()
        self._draw(renderer, self._eye_camera, self._eye_option)
        return self._read(renderer, _GL_RGB).copy()

    def frame(self) -> np.ndarray:
        """The eye view as a read-only (H, W, 4) RGBA view of the renderer's buffer, row 0 at the top.

        No copy is made: the view's rows run backwards through the GL buffer, and
        the next image from this renderer overwrites it. The alpha channel carries
        no information. For measuring images without keeping them (the rendered sensor).
        """
        renderer = self._eye_renderer()
        self._draw(renderer, self._eye_camera, self._eye_option)
        view = self._read(renderer, _GL_RGBA)
        view.flags.writeable = False
        return view

    def depth(self) -> np.ndarray:
        """(H, W) float32: depth z (m) along the optical axis; the far plane where nothing is seen."""
        renderer = self._eye_renderer()
        self._update(renderer, CAMERA_NAME, self._eye_option)
        renderer.enable_depth_rendering()
        try:
            return renderer.render()
        finally:
            renderer.disable_depth_rendering()

    def segmentation(self) -> np.ndarray:
        """(H, W) int32: the id of the geom seen at each pixel, -1 where no geom is seen."""
        renderer = self._eye_renderer()
        self._update(renderer, CAMERA_NAME, self._eye_option)
        renderer.enable_segmentation_rendering()
        try:
            ids = renderer.render()
        finally:
            renderer.disable_segmentation_rendering()
        return np.where(ids[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), ids[..., 0], -1).astype(np.int32)

    def overview(self, width: int = 640, height: int = 480, camera: str | mujoco.MjvCamera = OVERVIEW_CAMERA) -> np.ndarray:
        """An external view of camera body and target, (height, width, 3) uint8.

        ``camera`` is the scene's overview camera by default, or any MjvCamera
        (e.g. a free camera with lookat, distance, azimuth, elevation).
        """
        renderer = self._overview_renderer(width, height)
        self._update(renderer, camera, self._overview_option)
        return renderer.render()

    # -- internals ----------------------------------------------------------------
    def _usable(self) -> None:
        if self._closed:
            raise RenderError("CameraRenderer: render called after close()")
        if os.getpid() != self._pid:
            self._forget_inherited()
        self._thread = rendering_thread(self._eye is not None or bool(self._overviews), self._thread, "CameraRenderer")

    def _eye_renderer(self) -> mujoco.Renderer:
        self._usable()
        if self._eye is None:
            self._eye = mujoco_renderer(self._eye_model, self.eye.width, self.eye.height, self.settings)
        return self._eye

    def _overview_renderer(self, width: int, height: int) -> mujoco.Renderer:
        self._usable()
        key = (int(width), int(height))
        if key not in self._overviews:
            self._overviews[key] = mujoco_renderer(self.scene.model, key[0], key[1], self.settings)
        return self._overviews[key]

    def _pose_from_state(self) -> None:
        """MuJoCo's derived poses (bodies, cameras, lights) from the current ``qpos``."""
        mujoco.mj_kinematics(self.scene.model, self.scene.data)
        mujoco.mj_camlight(self.scene.model, self.scene.data)

    def _update(self, renderer: mujoco.Renderer, camera, option: mujoco.MjvOption) -> None:
        self._pose_from_state()
        renderer.update_scene(self.scene.data, camera=camera, scene_option=option)
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.settings.shadows

    def _draw(self, renderer: mujoco.Renderer, camera: mujoco.MjvCamera, option: mujoco.MjvOption) -> None:
        """Render the current state into the renderer's offscreen buffer: what ``update_scene`` +
        ``render`` do, without looking the camera up by name or reading the pixels."""
        self._pose_from_state()
        model, data = self._eye_model, self.scene.data
        scene = renderer.scene
        mujoco.mjv_updateScene(model, data, option, self._perturb, camera, mujoco.mjtCatBit.mjCAT_ALL, scene)
        scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.settings.shadows
        if renderer._gl_context is not None:
            renderer._gl_context.make_current()
        mujoco.mjr_render(renderer._rect, scene, renderer._mjr_context)

    def _read(self, renderer: mujoco.Renderer, pixel_format: int) -> np.ndarray:
        """The drawn image, (H, W, 3) RGB or (H, W, 4) RGBA, row 0 at the top: a view of a buffer kept per
        format (GL writes the bottom row first; the view reverses the rows, no copy)."""
        key = (pixel_format, id(renderer))
        pixels = self._pixels.get(key)
        if pixels is None:
            channels = 4 if pixel_format == _GL_RGBA else 3
            pixels = self._pixels[key] = np.empty((renderer.height, renderer.width, channels), dtype=np.uint8)
        context = renderer._mjr_context
        context.readPixelFormat = pixel_format
        try:
            mujoco.mjr_readPixels(pixels, None, renderer._rect, context)
        finally:
            context.readPixelFormat = _GL_RGB
        return pixels[::-1] if renderer._gl_context is not None else pixels[:]
