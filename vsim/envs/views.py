"""The envs' offscreen views: the eye camera (image observations) and the overview (``render``) of one world.

Built with :mod:`vsim.sim.render` (its fast settings for software EGL: no shadows, no
multisampling; its fork check; the eye view hides the camera's own shell), at the env's
``image_size`` and ``render_size``; renderers are created on first use, in the process that
renders, so no GL context exists before vector-env workers start, and are used in the thread that made them
(:class:`~vsim.sim.render.RenderError` in another).

The eye view (the image observation) is rendered at EYE_SUPERSAMPLE times its size (fewer times, down to once,
where that would pass MAX_EYE_RENDER pixels a side) and averaged down (``cv2.INTER_AREA``): each pixel is the mean
of the scene over its area, as a camera's pixel is, so a tag's cells and the sphere's thin prints show as the grey
levels they cover instead of aliasing away. At the default 84 x 84 a face tag covers about 10 x 10 pixels at the goal (0.6-0.9 m), a pyramid tag
13 x 13, the marked sphere's disc about 700 pixels (its mark and arrow a few pixels each).

On the warp backend the eye views are MuJoCo Warp's ray-traced images at their own size, one ray a pixel (not
supersampled: EYE_SUPERSAMPLE^2 = 16 rays a pixel would be 16 times the GPU's work): edges and tag cells alias
where the CPU backend's are averaged, so the two backends' image observations differ along edges (7 grey levels
on average for the face at 48 x 36), while their features agree within float32 (tests/test_warp_backend.py).
"""
from __future__ import annotations

import threading

import cv2
import mujoco
import numpy as np

from vsim.sim.render import eye_option, mujoco_renderer, overview_option, render_settings, rendering_thread
from vsim.sim.scene import CAMERA_NAME, OVERVIEW_CAMERA
from vsim.sim.worlds import Worlds


#: The eye view is rendered this many times finer in each direction and averaged down ...
EYE_SUPERSAMPLE = 4
#: ... to at most this many pixels a side (an image_size of 4096 was rendered at 16384 x 16384: 21 s and 5 GB).
MAX_EYE_RENDER = 4096


def eye_supersample(size: tuple[int, int]) -> int:
    """How many times finer an eye view of ``size`` (width, height) is rendered."""
    return max(1, min(EYE_SUPERSAMPLE, MAX_EYE_RENDER // max(size)))


class Views:
    def __init__(self, worlds: Worlds):
        self.worlds = worlds
        self.settings = render_settings(worlds.scene.target)
        self.renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self.options = {CAMERA_NAME: eye_option(), OVERVIEW_CAMERA: overview_option()}
        self.thread = threading.get_ident()  # the thread the renderers are made in and bound to

    def _renderer(self, size: tuple[int, int]) -> mujoco.Renderer:
        self.thread = rendering_thread(bool(self.renderers), self.thread, "the env's views")
        if size not in self.renderers:
            self.renderers[size] = mujoco_renderer(self.worlds.scene.model, size[0], size[1], self.settings)
        return self.renderers[size]

    def render(self, world: int, camera: str, size: tuple[int, int]) -> np.ndarray:
        """World ``world`` through ``camera`` (the eye or the overview), (height, width, 3) uint8."""
        data = self.worlds.load(world)
        renderer = self._renderer(size)
        renderer.update_scene(data, camera=camera, scene_option=self.options[camera])
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.settings.shadows
        return renderer.render()

    def eye(self, world: int, size: tuple[int, int]) -> np.ndarray:
        factor = eye_supersample(size)
        fine = self.render(world, CAMERA_NAME, (size[0] * factor, size[1] * factor))
        return fine if factor == 1 else cv2.resize(fine, size, interpolation=cv2.INTER_AREA)

    def eyes(self, worlds: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        """The eye views of ``worlds`` (n, height, width, 3): one batch on MuJoCo Warp's renderer (the warp
        backend), else one world after another."""
        batched = getattr(self.worlds, "eye_images", None)
        if batched is not None:
            return batched(worlds, size)
        return np.stack([self.eye(world, size) for world in worlds.tolist()])

    def overview(self, world: int, size: tuple[int, int]) -> np.ndarray:
        return self.render(world, OVERVIEW_CAMERA, size)

    def close(self) -> None:
        for renderer in self.renderers.values():
            renderer.close()
        self.renderers.clear()
