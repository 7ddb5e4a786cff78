"""Frame rate, latency and pixel noise, applied alike on top of any sensor.

:class:`SampledSensor` wraps a sensor with the runner's calling convention
(``measure(scene, time) -> Measurement``: the rendered sensor, or the analytic
sensor's adapter) and turns it into a camera that

* takes a frame only at ``rate_hz`` (frame k at t0 + k / rate_hz, t0 the first
  call after :meth:`~SampledSensor.reset`) and holds the last measurement in
  between; ``rate_hz=None`` takes a frame at every call. A frame is taken at
  the first call at or after its time, so the rate should not exceed the
  control rate (faster frames would be skipped);
* delivers each frame ``latency_frames`` frames late (before that many frames
  exist, the first frame stands in: the camera is taken to have sat at its
  initial pose before the run);
* adds Gaussian pixel noise of standard deviation ``noise_px`` to each
  coordinate of every seen feature, from ``numpy.random.default_rng(seed)``:
  the same seed gives the same numbers after every reset, and the noise of
  frame k does not depend on which features were seen.

A measurement's ``time`` stays the time its frame was taken;
``extras['frame']`` is the frame's index and ``extras['delivered']`` the time it
was handed over. For the marked sphere, paper 001's (Q, lambda, s) is derived
again from the noisy mark and arrow pixels (lambda and s, fitted to hundreds of
outline points, keep their values: their noise is averaged away), with
``camera``, the camera that turned the sensor's pixels into rays.

The calibration error is not here: it lives in the controller's camera
estimate (:meth:`vsim.camera.Camera.with_relative_error`).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from vsim.camera import Camera
from vsim.measurement import Measurement
from vsim.targets import MarkedSphere, Target
from vsim.vision.sphere_fit import sphere_features

_TIME_SLACK = 1e-9  # s: a frame due at t is taken by a call at t - slack (float sums of dt)


@dataclass(frozen=True)
class SensorSettings:
    rate_hz: float | None = None
    noise_px: float = 0.0
    latency_frames: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.rate_hz is not None and not self.rate_hz > 0:
            raise ValueError("sensing.rate_hz: must be positive, or null for a frame at every control step")
        if self.noise_px < 0:
            raise ValueError("sensing.noise_px: must be >= 0")
        if self.latency_frames < 0 or int(self.latency_frames) != self.latency_frames:
            raise ValueError("sensing.latency_frames: must be a whole number >= 0")

    @classmethod
    def from_spec(cls, spec, seed: int = 0) -> "SensorSettings":
        """From a scenario's ``sensing`` section (rate_hz, noise_px, latency_frames)."""
        return cls(spec.rate_hz, spec.noise_px, spec.latency_frames, seed)


class SampledSensor:
    """A sensor seen through a camera with a frame rate, a latency and pixel noise.

    The wrapped sensor's ``measure`` must return a new :class:`Measurement` at each call: its
    ``extras`` get the frame's index and delivery time in place.
    """

    def __init__(self, sensor, settings: SensorSettings, camera: Camera | None = None, target: Target | None = None):
        if settings.noise_px > 0 and isinstance(target, MarkedSphere) and camera is None:
            raise ValueError("SampledSensor: noise on a marked sphere needs the camera that made its rays")
        self.sensor = sensor
        self.settings = settings
        self.camera = camera
        self.target = target
        self.reset()

    @property
    def settings(self) -> SensorSettings:
        return self._settings

    @settings.setter
    def settings(self, settings: SensorSettings) -> None:
        self._settings = settings
        self._every_frame = settings.rate_hz is None and settings.latency_frames == 0

    def reset(self) -> None:
        """Forget every frame and restart the noise from the seed."""
        self._rng = np.random.default_rng(self.settings.seed)
        self._frames: deque[Measurement] = deque(maxlen=self.settings.latency_frames + 1)
        self._first_frame_time: float | None = None
        self._next_slot = 0
        reset = getattr(self.sensor, "reset", None)
        if reset is not None:
            reset()

    def measure(self, scene, time: float) -> Measurement:
        """The measurement delivered at ``time``: a new frame when one is due, else the last one.

        The deque holds the last latency_frames + 1 frames, so its oldest is the
        one due now (or the first frame, while fewer have been taken).
        """
        if self._every_frame:  # a frame at each call, handed over at once
            frame = self._take_frame(scene, time)
            frame.extras.update(frame=self._next_slot, delivered=float(time))
            self._next_slot += 1
            return frame
        slot = self._due_slot(time)
        if slot is not None:
            self._next_slot = slot + 1
            frame = self._take_frame(scene, time)
            frame.extras.update(frame=slot, delivered=float(time))  # the inner sensor's new measurement: ours to fill
            self._frames.append(frame)
        frame = self._frames[0]
        if frame.extras["delivered"] == time:
            return frame
        return _with_extras(frame, delivered=float(time))

    def goal_measurement(self, scene) -> Measurement:
        """The goal as the controller is given it: one noise-free frame, now."""
        goal = getattr(self.sensor, "goal_measurement", None)
        return goal(scene) if goal is not None else self.sensor.measure(scene, scene.time)

    def close(self) -> None:
        close = getattr(self.sensor, "close", None)
        if close is not None:
            close()

    # -- internals ----------------------------------------------------------------
    def _due_slot(self, time: float) -> int | None:
        """The frame slot (index) to take at ``time``, or None while the last frame still holds."""
        if self._first_frame_time is None:
            self._first_frame_time = float(time)
            return 0
        if self.settings.rate_hz is None:
            return self._next_slot
        slot = int(np.floor((time - self._first_frame_time + _TIME_SLACK) * self.settings.rate_hz))
        return slot if slot >= self._next_slot else None

    def _take_frame(self, scene, time: float) -> Measurement:
        """The inner sensor's measurement now, with pixel noise (none drawn while noise_px is 0)."""
        measurement = self.sensor.measure(scene, time)
        if self.settings.noise_px > 0:
            noise = self._rng.standard_normal(measurement.pixels.shape) * self.settings.noise_px
            return self._with_noise(measurement, noise)
        return measurement

    def _with_noise(self, measurement: Measurement, noise: np.ndarray) -> Measurement:
        pixels = np.where(measurement.visible[:, None], measurement.pixels + noise, np.nan)
        sphere = measurement.sphere
        if sphere is not None:
            if not isinstance(self.target, MarkedSphere) or self.camera is None:
                raise ValueError("SampledSensor: noise on sphere features needs the camera and the MarkedSphere target")
            sphere = sphere_features(pixels[0], pixels[1], sphere.radius, sphere.centre, self.camera)
        return replace(measurement, pixels=pixels, sphere=sphere)


def _with_extras(measurement: Measurement, **extras: float) -> Measurement:
    """A copy of ``measurement`` with ``extras`` added (``dataclasses.replace``, without its per-call introspection)."""
    m = measurement
    return Measurement(m.time, m.pixels, m.visible, m.target_in_camera, m.sphere, {**m.extras, **extras})
