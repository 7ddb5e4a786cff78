"""The rendered sensor: a MuJoCo image of the scene, markers found by colour, the sphere measured.

Calling convention (shared with the analytic sensor's adapter in
``vsim.run.sensors`` and with :class:`vsim.sensing.settings.SampledSensor`):
``measure(truth) -> Measurement`` for the worlds of a :class:`~vsim.sim.worlds.TrueState`; each
world is rendered in turn (its state loaded into the scene's MjData) and measured with its own
tracker; ``reset(worlds)`` and ``close()`` complete it.

Only the image is used: the detector never sees the segmentation or the true
pose (the truth only says which worlds to render, and when; and, with ``provide_pose``, the ideal
sensor's pose). Pixels are those of the marker centroids (NaN where a feature is missing); for the
marked sphere, ``sphere`` holds paper 001's y = (Q, lambda, s) measured with the controller's
*camera estimate* (so calibration error acts on it, as on a real camera), a NaN row where the
outline or a mark is not seen.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from vsim.camera import Camera
from vsim.math.sphere_map import SphereImage
from vsim.measurement import Measurement
from vsim.sim.render import CameraRenderer
from vsim.sim.worlds import TrueState, Worlds
from vsim.targets import MarkedSphere, Target, TruncatedPyramid
from vsim.vision.detect import Detection, DetectorSettings, MarkerDetector, MarkerTracker
from vsim.vision.sphere_fit import OutlineSettings, SphereMeter

#: Paper 002's scene images the truncated pyramid from up to 7.4 m with f = 727 px: its markers
#: are then 1.3 px in radius (4-7 pixels), so the coarse pass looks at every pixel (a stride s
#: only guarantees markers of radius >= s / sqrt(2)) and 4-pixel blobs count. The marked
#: sphere's bars are 0.06 rho wide, 20 lambda px at f = 343 px (1-5 px over paper 001's
#: Y_safe): thinner than the default stride of 4, so they need the same settings.
SMALL_MARKERS = DetectorSettings(stride=1, min_area=4)


def detector_settings_for(target: Target) -> DetectorSettings:
    """The detector thresholds a target's markers need (the defaults, but for the pyramid and the sphere)."""
    return SMALL_MARKERS if isinstance(target, (TruncatedPyramid, MarkedSphere)) else DetectorSettings()


class Tracking(NamedTuple):
    """One world's trackers: its markers, and the marked sphere's outline (None for other targets)."""

    markers: MarkerTracker
    sphere: SphereMeter | None


class RenderedSensor:
    """Renders each world's eye view and measures it; create it in the process that renders.

    ``camera_estimate`` turns pixels into rays for the sphere measurement (the
    pixels themselves are image measurements and need no camera). ``target``
    defaults to the scene's target: its colours say which marker is which
    feature. ``provide_pose`` also hands over the true pose (the papers' ideal sensor).
    The renderer's GL context is made on the first measurement. A measurement's ``extras``
    hold each feature's detector ``status`` ('found' or why not) and blob ``area`` (px), (n, P).
    """

    def __init__(
        self,
        worlds: Worlds,
        camera_estimate: Camera,
        target: Target | None = None,
        *,
        pretty: bool = False,
        provide_pose: bool = False,
        detector: DetectorSettings | None = None,
        outline: OutlineSettings = OutlineSettings(),
    ):
        self.worlds = worlds
        self.camera_estimate = camera_estimate
        self.target = target if target is not None else worlds.scene.target
        self.provide_pose = provide_pose
        self.outline = outline
        self.renderer = CameraRenderer(worlds.scene, pretty=pretty)
        settings = detector if detector is not None else detector_settings_for(self.target)
        self.detector = MarkerDetector(self.target.colours, settings)
        self._tracking: dict[int, Tracking] = {}  # per world, made on first use

    def __enter__(self) -> "RenderedSensor":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def measure(self, truth: TrueState) -> Measurement:
        """Render and measure the worlds of ``truth`` (each at its current state), one row per world."""
        detections, spheres = [], []
        for world in truth.worlds.tolist():
            self.worlds.load(world)
            detection, sphere = self.measure_image(self.renderer.frame(), world)
            detections.append(detection)
            spheres.append(sphere)
        sphere = None
        if isinstance(self.target, MarkedSphere):
            sphere = SphereImage(*(np.concatenate(field) for field in zip(*spheres)))
        extras = {
            "status": np.array([detection.status for detection in detections], dtype=object),  # (n, P) str
            "area": np.stack([detection.area for detection in detections]),
        }
        return Measurement(
            time=truth.time, pixels=np.stack([detection.pixels for detection in detections]),
            visible=np.stack([detection.visible for detection in detections]), worlds=truth.worlds,
            target_in_camera=truth.target_in_camera if self.provide_pose else None, sphere=sphere, extras=extras,
        )

    def measure_image(self, image: np.ndarray, world: int = 0) -> tuple[Detection, SphereImage | None]:
        """The markers' detection and, for the marked sphere, y (one row, NaN where not measured) of one world's
        eye-view image (RGB or RGBA; no true state involved).

        Markers and the sphere's outline are tracked from the world's previous image
        (:class:`~vsim.vision.detect.MarkerTracker`): the same measurement as from
        the image alone, found faster while the target stays in view.
        """
        tracking = self.tracking(world)
        detection = tracking.markers.detect(image)
        if tracking.sphere is None:
            return detection, None
        return detection, tracking.sphere.measure(image, detection.pixels[0], detection.pixels[1])

    def tracking(self, world: int) -> Tracking:
        """The trackers of ``world`` (made on its first image)."""
        if world not in self._tracking:
            meter = SphereMeter(self.camera_estimate, self.outline) if isinstance(self.target, MarkedSphere) else None
            self._tracking[world] = Tracking(MarkerTracker(self.detector), meter)
        return self._tracking[world]

    def reset(self, worlds=None) -> None:
        """Forget the tracked markers and outlines of ``worlds`` (all by default): a new run starts with a full search."""
        for world in list(self._tracking) if worlds is None else np.asarray(worlds).tolist():
            self._tracking.pop(world, None)

    def close(self) -> None:
        self.renderer.close()
