"""The rendered sensor: a MuJoCo image of the scene as the camera takes it, measured with OpenCV.

Calling convention (shared with the analytic sensor's adapter in
``vsim.run.sensors`` and with :class:`vsim.sensing.settings.SampledSensor`):
``measure(truth) -> Measurement`` for the worlds of a :class:`~vsim.sim.worlds.TrueState`; each
world is rendered in turn (its state loaded into the scene's MjData), the camera's effects applied
(:mod:`vsim.sensing.effects`: motion blur, distortion, exposure, gamma, noise) and the image measured
with the world's own trackers; ``reset(worlds)`` and ``close()`` complete it.

Only the image is used: the detector never sees the segmentation or the true pose (the truth only
says which worlds to render, when, and along which motion the exposure blurs; and, with
``provide_pose``, the ideal sensor's pose). The printed targets' features are read from their tags
(:mod:`vsim.vision.fiducials`: ``cv2.aruco``, a missing tag a missing feature); the marked sphere's
mark, arrow and outline from its colours (:mod:`vsim.vision.sphere_fit`), and ``sphere`` holds paper
001's y = (Q, lambda, s) measured with the controller's *camera estimate* (so calibration error acts on
it, as on a real camera), a NaN row where the outline or a print is not seen. Distortion is undone on
the measured points (``cv2.undistortPoints``) before anything is read from them.

A measurement's ``extras["found"]`` (n, P) says which features the detector found, and its ``tag_corners``
(n, T, 4, 2) are the detected tags' corners (undistorted), from which a controller takes the pose. ``visible`` is
``found``: a feature is a point of its tag's plane (a corner or the centre of its sheet's layout), read through the
homography of its tag, so it may lie a little outside the image or behind the target's own geometry while its tag
is in view, where the analytic sensor calls it not visible; its pixel is where that point is.
"""
from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from vsim.camera import Camera
from vsim.math.se3 import se3_exp
from vsim.math.sphere_map import SphereImage
from vsim.measurement import Measurement
from vsim.sensing.effects import Distortion, ImageEffects, finish
from vsim.sensing.settings import IMAGE_STREAM, noise_generator
from vsim.sim.render import CameraRenderer
from vsim.sim.worlds import TrueState, Worlds
from vsim.targets import MarkedSphere, Target
from vsim.vision.fiducials import TagDetector, TagLayout, TagTracker, feature_pixels
from vsim.vision.sphere_fit import OutlineSettings, SphereMeter


class Reading(NamedTuple):
    """One image's measurement: feature pixels (P, 2) (NaN where missing) and, for the marked sphere, y
    (one row); for a printed target the tags' corners (T, 4, 2) (NaN where a tag is missing)."""

    pixels: np.ndarray
    sphere: SphereImage | None
    tag_corners: np.ndarray | None = None


class RenderedSensor:
    """Renders each world's eye view as the camera takes it and measures it; create it in the process that
    renders.

    ``camera_estimate`` turns pixels into rays for the sphere measurement (the pixels themselves are image
    measurements and need no camera). ``target`` defaults to the scene's target. ``provide_pose`` also
    hands over the true pose (the papers' ideal sensor). ``seeds`` (one per world) seed the image noise.
    The renderer's GL context is made on the first measurement.
    """

    def __init__(
        self,
        worlds: Worlds,
        camera_estimate: Camera,
        target: Target | None = None,
        *,
        effects: ImageEffects = ImageEffects(),
        seeds=None,
        shadows: bool = False,
        pretty: bool = False,
        provide_pose: bool = False,
        outline: OutlineSettings = OutlineSettings(),
    ):
        self.worlds = worlds
        self.camera_estimate = camera_estimate
        self.target = target if target is not None else worlds.scene.target
        self.effects = effects
        self.seeds = np.zeros(worlds.count, dtype=np.int64) if seeds is None else np.array(seeds, dtype=np.int64)
        self.provide_pose = provide_pose
        self.outline = outline
        camera = worlds.scene.camera
        self.distortion = Distortion(camera, *effects.distortion) if effects.distorted else None
        canvas = None if self.distortion is None else self.distortion.canvas
        self.renderer = CameraRenderer(worlds.scene, pretty=pretty, shadows=shadows, eye=canvas)
        self.layout = None if isinstance(self.target, MarkedSphere) else TagLayout.of(self.target)
        self._detector = None if self.layout is None else TagDetector(self.layout)
        self._trackers: dict[int, TagTracker | SphereMeter] = {}  # per world, made on first use
        self._frames = np.zeros(worlds.count, dtype=np.int64)  # images taken per world since its reset
        #: The last image each world's camera took (what its detector read), by world; none before its first.
        self.last_images: dict[int, np.ndarray] = {}

    def __enter__(self) -> "RenderedSensor":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def measure(self, truth: TrueState) -> Measurement:
        """Render and measure the worlds of ``truth`` (each at its current state), one row per world."""
        readings = [
            self.measure_image(self.image(truth, row), int(world)) for row, world in enumerate(truth.worlds)
        ]
        pixels = np.stack([reading.pixels for reading in readings])
        sphere = None
        if isinstance(self.target, MarkedSphere):
            sphere = SphereImage(*(np.concatenate(field) for field in zip(*(reading.sphere for reading in readings))))
        found = np.isfinite(pixels).all(axis=-1)
        return Measurement(
            time=truth.time, pixels=pixels, visible=found, worlds=truth.worlds,
            target_in_camera=truth.target_in_camera if self.provide_pose else None, sphere=sphere,
            extras={"found": found},
            tag_corners=None if self.layout is None else np.stack([reading.tag_corners for reading in readings]),
        )

    def image(self, truth: TrueState, row: int) -> np.ndarray:
        """World ``truth.worlds[row]``'s image as its camera takes it (RGB uint8): the render (averaged over
        the exposure along the body's twist when blurred), then distortion, tone and noise."""
        world = int(truth.worlds[row])
        offsets = self.effects.exposure_offsets()
        if len(offsets) == 1:
            self.worlds.load(world)
            rendered = self._render()
        else:
            rendered = self._blurred(truth, row, offsets)
        frame = self._frames[world]
        self._frames[world] += 1
        rng = noise_generator(self.seeds[world], IMAGE_STREAM, frame) if self.effects.noise > 0.0 else None
        self.last_images[world] = finish(rendered, self.effects, self.distortion, rng)
        return self.last_images[world]

    def _blurred(self, truth: TrueState, row: int, offsets: np.ndarray) -> np.ndarray:
        """The mean of the renders at the camera's poses ``offsets`` (s) before the frame along its twist."""
        scene = self.worlds.scene
        camera_poses = truth.camera_in_world[row : row + 1] @ se3_exp(-offsets[:, None] * truth.twist[row])
        total = None
        for state in scene.states_at(camera_poses.inverse()):
            scene.load(state)
            frame = self._render().astype(np.float32)
            total = frame if total is None else total + frame
        return np.round(total / len(offsets)).astype(np.uint8)

    def _render(self) -> np.ndarray:
        """The eye view of the loaded state, RGB uint8: the renderer's bottom-up RGBA view made contiguous and
        converted by OpenCV (0.1 ms at 640x480; numpy's copy of its three channels takes 2 ms)."""
        return cv2.cvtColor(np.ascontiguousarray(self.renderer.frame()), cv2.COLOR_RGBA2RGB)

    def measure_image(self, image: np.ndarray, world: int = 0) -> Reading:
        """The features of one world's image (RGB or RGBA; no true state involved), tracked from the world's
        previous image."""
        tracker = self.tracker(world)
        if isinstance(tracker, SphereMeter):
            return Reading(*tracker.measure(image))
        grey = cv2.cvtColor(np.ascontiguousarray(image[..., :3]), cv2.COLOR_RGB2GRAY)
        corners = self._undistort_points(tracker.corners(grey))
        return Reading(feature_pixels(self.layout, corners), None, corners)

    def tracker(self, world: int) -> TagTracker | SphereMeter:
        """The tracker of ``world`` (made on its first image)."""
        if world not in self._trackers:
            if self._detector is None:
                self._trackers[world] = SphereMeter(
                    self.camera_estimate, self.outline, self._undistort_points, self.target.print_extent
                )
            else:
                self._trackers[world] = TagTracker(self._detector)
        return self._trackers[world]

    def _undistort_points(self, pixels: np.ndarray) -> np.ndarray:
        return pixels if self.distortion is None else self.distortion.undistort(pixels)

    def reset(self, worlds=None, seeds=None) -> None:
        """Forget the tracked tags and outlines of ``worlds`` (all by default), and restart their frame
        counts: a new run starts with a full search and the same noise (``seeds``: new noise seeds for them)."""
        if seeds is not None:
            self.seeds[slice(None) if worlds is None else np.asarray(worlds)] = seeds
        chosen = list(self._trackers) if worlds is None else np.asarray(worlds).tolist()
        for world in chosen:
            self._trackers.pop(world, None)
            self.last_images.pop(world, None)
        self._frames[slice(None) if worlds is None else np.asarray(worlds)] = 0

    def close(self) -> None:
        self.renderer.close()
