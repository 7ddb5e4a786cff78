"""The rendered sensor: a MuJoCo image of the scene, markers found by colour, the sphere measured.

Calling convention (shared with the analytic sensor's adapter in
``vsim.run.runner`` and with :class:`vsim.sensing.settings.SampledSensor`):
``measure(scene, time) -> Measurement`` takes the scene itself, not the pose,
because an image can only be made of a scene; ``goal_measurement(scene)``,
``reset()`` and ``close()`` complete it.

Only the image is used: the detector never sees the segmentation or the true
pose. Pixels are those of the marker centroids (NaN where a feature is
missing); for the marked sphere, ``sphere`` holds paper 001's y = (Q, lambda, s)
measured with the controller's *camera estimate* (so calibration error acts on
it, as on a real camera), or None when the outline or a mark is not seen.
"""
from __future__ import annotations

import numpy as np

from vsim.camera import Camera
from vsim.measurement import Measurement
from vsim.sim.render import CameraRenderer
from vsim.sim.scene import Scene
from vsim.targets import MarkedSphere, Target, TruncatedPyramid
from vsim.vision.detect import DetectorSettings, MarkerDetector, MarkerTracker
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


class RenderedSensor:
    """Renders the scene's eye view and measures it; create it in the process that renders.

    ``camera_estimate`` turns pixels into rays for the sphere measurement (the
    pixels themselves are image measurements and need no camera). ``target``
    defaults to the scene's target: its colours say which marker is which
    feature.
    ``provide_pose`` also hands over the true pose (the papers' ideal sensor).
    The renderer's GL context is made on the first measurement.
    """

    def __init__(
        self,
        scene: Scene,
        camera_estimate: Camera,
        target: Target | None = None,
        *,
        pretty: bool = False,
        provide_pose: bool = False,
        detector: DetectorSettings | None = None,
        outline: OutlineSettings = OutlineSettings(),
    ):
        self.scene = scene
        self.camera_estimate = camera_estimate
        self.target = target if target is not None else scene.target
        self.provide_pose = provide_pose
        self.renderer = CameraRenderer(scene, pretty=pretty)
        settings = detector if detector is not None else detector_settings_for(self.target)
        self.detector = MarkerDetector(self.target.colours, settings)
        self.tracker = MarkerTracker(self.detector)
        self.sphere_meter = (
            SphereMeter(camera_estimate, outline)
            if isinstance(self.target, MarkedSphere)
            else None
        )

    def __enter__(self) -> "RenderedSensor":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def measure(self, scene: Scene, time: float) -> Measurement:
        """Render ``scene`` (the one this sensor was made for) now and measure the image."""
        if scene is not self.scene:
            raise ValueError("RenderedSensor.measure: this sensor renders the scene it was created with")
        measurement = self.measure_image(self.renderer.frame(), time)
        if self.provide_pose:
            return Measurement(
                measurement.time,
                measurement.pixels,
                measurement.visible,
                scene.target_in_camera(),
                measurement.sphere,
                measurement.extras,
            )
        return measurement

    def measure_image(self, image: np.ndarray, time: float) -> Measurement:
        """The measurement of an RGB or RGBA eye-view image (no true state involved).

        Markers and the sphere's outline are tracked from the previous image
        (:class:`~vsim.vision.detect.MarkerTracker`): the same measurement as from
        the image alone, found faster while the target stays in view.
        """
        detection = self.tracker.detect(image)
        sphere = None
        if self.sphere_meter is not None and detection.visible[0] and detection.visible[1]:
            sphere = self.sphere_meter.measure(image, detection.pixels[0], detection.pixels[1])
        return Measurement(
            time=time,
            pixels=detection.pixels,
            visible=detection.visible,
            sphere=sphere,
            extras={"status": detection.status, "area": detection.area},
        )

    def goal_measurement(self, scene: Scene) -> Measurement:
        return self.measure(scene, scene.time)

    def reset(self) -> None:
        """Forget the tracked markers and outline (a new run starts with a full search)."""
        self.tracker.reset()
        if self.sphere_meter is not None:
            self.sphere_meter.reset()

    def close(self) -> None:
        self.renderer.close()
