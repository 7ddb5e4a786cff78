"""Frame rate, latency and pixel noise, applied alike on top of any sensor, per world.

:class:`SampledSensor` wraps a sensor (``measure(truth) -> Measurement`` for the worlds of a
:class:`~vsim.sim.worlds.TrueState`: the rendered sensor, or the analytic sensor's adapter) and
turns it into a camera in each world that

* takes a frame only at ``rate_hz`` (frame k at t0 + k / rate_hz, t0 the world's first
  call after :meth:`~SampledSensor.reset`) and holds the last measurement in
  between; ``rate_hz=None`` takes a frame at every call. A frame is taken at
  the first call at or after its time, so the rate should not exceed the
  control rate (faster frames would be skipped);
* delivers each frame ``latency_frames`` frames late (before that many frames
  exist, the first frame stands in: the camera is taken to have sat at its
  initial pose before the run);
* adds Gaussian pixel noise of standard deviation ``noise_px`` to each
  coordinate of every seen feature, from the world's seed's own stream (:func:`noise_generator`,
  PIXEL_STREAM: apart from the scenario's random poses, which default_rng(seed) draws): the same seed
  gives the same numbers after every reset, whatever the other worlds do, and the noise of frame k does
  not depend on which features were seen; and to every found tag corner (the rendered sensor's, from which
  a controller takes the pose), from a second stream (CORNER_STREAM), so the features' noise is the same
  on both sensors.

A measurement's ``time`` stays the time its frame was taken, ``frame`` is the frame's index
and ``delivered`` the time it was handed over. A sensor that takes images (the rendered one: its
``last_images``) has each frame's image kept with it once :meth:`SampledSensor.images` has been asked for
them (what the envs' image observation shows: the images of the frames delivered); a run that never asks
keeps none (latency_frames 300 at 1024 x 1024 held 920 MB of images a world). For the marked sphere, paper 001's
(Q, lambda, s) is derived again from the noisy mark and arrow pixels (lambda and s, fitted to
hundreds of outline points, keep their values: their noise is averaged away), with
``camera``, the camera that turned the sensor's pixels into rays.

The calibration error is not here: it lives in the controller's camera
estimate (:meth:`vsim.camera.Camera.with_relative_error`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsim.camera import Camera
from vsim.math.se3 import Pose
from vsim.math.sphere_map import SphereImage
from vsim.measurement import Measurement
from vsim.vision.sphere_fit import sphere_features

#: A frame due at t is taken by a call at t - slack, slack = _TIME_SLACK_S + _TIME_SLACK_PER_S * (t - first frame's):
#: a run's times are float sums of dt, n of them to t off by up to about n ulp(t) ~ 2.2e-16 n t, and a run takes at
#: most 1e7 physics steps (the scenario's MAX_PHYSICS_STEPS), so by up to 2.2e-9 t (a fixed 1e-9 s took 50 Hz frames
#: one 100 Hz control step late from 335 s on).
_TIME_SLACK_S = 1e-9
_TIME_SLACK_PER_S = 4e-9


#: The sensors' random streams: default_rng([seed, SENSOR_STREAMS, stream, *index]) (noise_generator).
SENSOR_STREAMS = 0x53454E53  # "SENS"
PIXEL_STREAM, CORNER_STREAM, IMAGE_STREAM = 1, 2, 3


def noise_generator(seed: int, stream: int, *index: int) -> np.random.Generator:
    """World seed ``seed``'s generator of one kind of sensor noise (``stream``; the image noise's also by frame,
    ``index``), apart from default_rng(seed), which draws the scenario's random poses (numpy takes [s] and
    [s, 0] for one seed, so default_rng((seed, frame)) gave frame 0 the poses' numbers)."""
    return np.random.default_rng([int(seed), SENSOR_STREAMS, stream, *map(int, index)])


@dataclass(frozen=True)
class SensorSettings:
    rate_hz: float | None = None
    noise_px: float = 0.0
    latency_frames: int = 0

    def __post_init__(self) -> None:
        if self.rate_hz is not None and not self.rate_hz > 0:
            raise ValueError("sensing.rate_hz: must be positive, or null for a frame at every control step")
        if not self.noise_px >= 0:
            raise ValueError("sensing.noise_px: must be >= 0")
        if self.latency_frames < 0 or int(self.latency_frames) != self.latency_frames:
            raise ValueError("sensing.latency_frames: must be a whole number >= 0")

    @classmethod
    def from_spec(cls, spec) -> "SensorSettings":
        """From a scenario's ``sensing`` section (rate_hz, noise_px, latency_frames)."""
        return cls(spec.rate_hz, spec.noise_px, spec.latency_frames)

    @property
    def every_frame(self) -> bool:
        """A frame at every call, handed over at once."""
        return self.rate_hz is None and self.latency_frames == 0


class SampledSensor:
    """A sensor seen through a camera with a frame rate, a latency and pixel noise, in each of N worlds.

    ``seeds`` (N,): each world's noise seed. ``camera``: the camera that turns the pixels into rays
    (needed to derive the marked sphere's y again from noisy pixels).
    """

    def __init__(self, sensor, settings: SensorSettings, seeds, camera: Camera | None = None):
        self.sensor = sensor
        self.settings = settings
        self.camera = camera
        self.seeds = np.array(seeds, dtype=np.int64)
        count = len(self.seeds)
        self._rngs: list[np.random.Generator | None] = [None] * count  # made from the seeds at first use
        self._corner_rngs: list[np.random.Generator | None] = [None] * count
        self._first_time = np.full(count, np.nan)  # each world's first frame time since its reset
        self._next_slot = np.zeros(count, dtype=np.int64)  # the index of its next frame (a frame time)
        self._taken = np.zeros(count, dtype=np.int64)  # frames taken since its reset
        self._ring: list[Measurement | None] = [None] * (settings.latency_frames + 1)  # the last frames, by slot
        self._image_ring: list[dict[int, np.ndarray]] = [{} for _ in self._ring]  # their images, by world
        self._keep_images = False  # from the first call of images() on

    def reset(self, worlds: np.ndarray | None = None, seeds=None) -> None:
        """Forget the frames of ``worlds`` (all by default) and restart their noise from their seeds
        (``seeds``: new ones for those worlds)."""
        worlds = np.arange(len(self.seeds)) if worlds is None else np.asarray(worlds)
        if seeds is not None:
            self.seeds[worlds] = seeds
        for world in worlds.tolist():
            self._rngs[world] = self._corner_rngs[world] = None
            for images in self._image_ring:
                images.pop(world, None)
        self._first_time[worlds] = np.nan
        self._next_slot[worlds] = 0
        self._taken[worlds] = 0
        reset = getattr(self.sensor, "reset", None)
        if reset is not None:
            reset(worlds, self.seeds[worlds])

    def goal_measurement(self, truth) -> Measurement:
        """The goal as the controller is given it: one frame, now, without pixel noise (a rendered goal image has its
        image noise: frame 0's field, which the run's first frame shares, at other pixels of another view)."""
        measurement = self.sensor.measure(truth)
        return measurement.replace(frame=np.zeros(len(truth.worlds), dtype=np.int64), delivered=truth.time)

    def measure(self, truth) -> Measurement:
        """The measurements delivered now in the worlds of ``truth``: new frames where one is due, else the
        last ones (the one ``latency_frames`` frames back)."""
        worlds, time = truth.worlds, truth.time
        slots = self._due_slots(worlds, time)
        if self.settings.every_frame:
            return self._take_frames(truth, slots, delivered=time)
        due = slots >= 0
        if due.any():
            self._store(self._take_frames(truth.select(due), slots[due]))
        return self._delivered(worlds, time)

    def images(self, worlds: np.ndarray) -> list[np.ndarray] | None:
        """The images (RGB uint8) of the frames the last :meth:`measure` delivered to ``worlds``, as their camera took
        them (effects and all), or of the goal after :meth:`goal_measurement`; None for a sensor that takes none (the
        analytic one)."""
        taken = getattr(self.sensor, "last_images", None)
        if taken is None:
            return None
        self._keep_images = True
        if self.settings.every_frame:
            return [taken[world] for world in worlds.tolist()]
        slots = self._delivered_slots(worlds)
        return [self._image_ring[slot].get(world, taken.get(world)) for slot, world in zip(slots.tolist(), worlds.tolist())]

    def close(self) -> None:
        close = getattr(self.sensor, "close", None)
        if close is not None:
            close()

    # -- internals ----------------------------------------------------------------
    def _due_slots(self, worlds: np.ndarray, time: np.ndarray) -> np.ndarray:
        """(n,) the index of the frame each world takes now, -1 where its last frame still holds: frame k is
        due at the world's first call + k / rate_hz (every call without a rate); missed frames are skipped."""
        first = np.isnan(self._first_time[worlds])
        self._first_time[worlds] = np.where(first, time, self._first_time[worlds])
        next_slot = self._next_slot[worlds]
        if self.settings.rate_hz is None:
            slots = next_slot
        else:
            elapsed = time - self._first_time[worlds]
            slots = np.floor((elapsed + _TIME_SLACK_S + _TIME_SLACK_PER_S * elapsed) * self.settings.rate_hz).astype(np.int64)
            slots = np.where(first, 0, np.where(slots >= next_slot, slots, -1))
        self._next_slot[worlds] = np.where(slots >= 0, slots + 1, next_slot)
        return slots

    def _take_frames(self, truth, slots: np.ndarray, delivered: np.ndarray | None = None) -> Measurement:
        """The inner sensor's measurements now, with pixel noise (none drawn while noise_px is 0), as frames ``slots``."""
        measurement = self.sensor.measure(truth)
        if self.settings.noise_px > 0:
            measurement = self._with_noise(measurement)
        return measurement.replace(frame=slots, delivered=delivered)

    def _with_noise(self, measurement: Measurement) -> Measurement:
        """Gaussian noise of noise_px on every seen feature pixel (each world's generator) and on every found
        tag corner (each world's second generator: the features' noise is the analytic sensor's)."""
        worlds = measurement.worlds.tolist()
        shape = measurement.pixels.shape[1:]
        noise = np.stack([self._generator(world).standard_normal(shape) for world in worlds])
        pixels = np.where(measurement.visible[..., None], measurement.pixels + noise * self.settings.noise_px, np.nan)
        corners = measurement.tag_corners
        if corners is not None:
            corner_noise = np.stack([self._generator(world, corners=True).standard_normal(corners.shape[1:]) for world in worlds])
            measurement = measurement.replace(tag_corners=corners + corner_noise * self.settings.noise_px)
        sphere = measurement.sphere
        if sphere is not None:
            if self.camera is None:
                raise ValueError("SampledSensor: noise on sphere features needs the camera that made their rays")
            sphere = sphere_features(pixels[:, 0], pixels[:, 1], sphere.radius, sphere.centre, self.camera)
        return measurement.replace(pixels=pixels, sphere=sphere)

    def _generator(self, world: int, corners: bool = False) -> np.random.Generator:
        """World ``world``'s pixel noise generator (``corners``: its tag corners'), made from its seed at its first use
        since the world's reset."""
        generators = self._corner_rngs if corners else self._rngs
        if generators[world] is None:
            generators[world] = noise_generator(self.seeds[world], CORNER_STREAM if corners else PIXEL_STREAM)
        return generators[world]

    def _store(self, frames: Measurement) -> None:
        """Keep new frames in their worlds' ring slots (frames taken modulo latency_frames + 1; row = world)."""
        slots = self._taken[frames.worlds] % len(self._ring)
        self._taken[frames.worlds] += 1
        taken = getattr(self.sensor, "last_images", None)
        if taken is not None and self._keep_images:
            for slot, world in zip(slots.tolist(), frames.worlds.tolist()):
                self._image_ring[slot][world] = taken[world]
        for slot in np.unique(slots).tolist():
            rows = np.flatnonzero(slots == slot)
            if self._ring[slot] is None:
                self._ring[slot] = _blank(frames, len(self.seeds))
            self._ring[slot].assign(frames.worlds[rows], frames, rows)

    def _delivered(self, worlds: np.ndarray, time: np.ndarray) -> Measurement:
        """The frame each world hands over now: the oldest of its last latency_frames + 1 (the first while fewer)."""
        slots = self._delivered_slots(worlds)
        unique = np.unique(slots).tolist()
        if len(unique) == 1:
            delivered = self._ring[unique[0]].select(worlds)
        else:
            delivered = _blank(self._ring[unique[0]], len(worlds))
            for slot in unique:
                rows = np.flatnonzero(slots == slot)
                delivered.assign(rows, self._ring[slot], worlds[rows])
        return delivered.replace(worlds=worlds, delivered=time)

    def _delivered_slots(self, worlds: np.ndarray) -> np.ndarray:
        """(n,) the ring slot of the frame each world hands over now."""
        return np.maximum(self._taken[worlds] - len(self._ring), 0) % len(self._ring)


def _blank(like: Measurement, count: int) -> Measurement:
    """A measurement of ``count`` rows with the fields (and shapes) of ``like``, not yet filled."""
    grow = lambda array: np.zeros((count,) + array.shape[1:], dtype=array.dtype)  # noqa: E731
    pose = like.target_in_camera
    return Measurement(
        time=grow(like.time), pixels=grow(like.pixels), visible=grow(like.visible), worlds=np.arange(count),
        target_in_camera=None if pose is None else Pose(grow(pose.R), grow(pose.d)),
        sphere=None if like.sphere is None else SphereImage(*(grow(field) for field in like.sphere)),
        frame=grow(like.frame), extras={key: grow(value) for key, value in like.extras.items()},
        tag_corners=None if like.tag_corners is None else grow(like.tag_corners),
    )
