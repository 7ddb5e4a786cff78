"""What a sensor hands a controller: the measurements of one camera frame in each of N worlds.

Controllers see only this (plus the camera body's own twist and their parameter
estimates), never the simulator's true state. Every field has a leading axis of the
measured worlds (rows); ``worlds`` says which world each row is.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from vsim.math.se3 import Pose


class SphereFeatures(NamedTuple):
    """Paper 001's image of the marked sphere, y = (Q, lambda, s), eq. (12), per row; NaN where not measured."""

    Q: np.ndarray  # (N, 3, 3) rotation built from the mark q1 and the arrow q2, eq. (11)
    radius: np.ndarray  # (N,) lambda: projected radius on the image sphere, eq. (6)
    centre: np.ndarray  # (N, 3) s: projected centre on the image sphere, eq. (6)

    @classmethod
    def missing(cls, count: int) -> "SphereFeatures":
        return cls(np.full((count, 3, 3), np.nan), np.full(count, np.nan), np.full((count, 3), np.nan))

    @property
    def measured(self) -> np.ndarray:
        """(N,) True where y was measured."""
        return np.isfinite(self.radius)

    def select(self, rows) -> "SphereFeatures":
        return SphereFeatures(self.Q[rows], self.radius[rows], self.centre[rows])


@dataclass(frozen=True)
class Measurement:
    """One frame per row: feature pixels (NaN where missing), which were seen, and derived features.

    ``target_in_camera`` is set only by sensors that know the pose (the ideal
    analytic sensor when asked to); controllers that need a pose otherwise run
    PnP on ``pixels`` with their own camera estimate. ``time`` is when each frame was
    taken, ``delivered`` when it was handed over (later with latency, or while a frame is
    held between frames), ``frame`` its index since the sensor's reset.
    """

    time: np.ndarray  # (N,)
    pixels: np.ndarray  # (N, P, 2) float, NaN where not seen
    visible: np.ndarray  # (N, P) bool
    worlds: np.ndarray  # (N,) int: the world of each row
    target_in_camera: Pose | None = None  # batch (N,)
    sphere: SphereFeatures | None = None
    frame: np.ndarray | None = None  # (N,) int
    delivered: np.ndarray | None = None  # (N,)
    extras: dict = field(default_factory=dict)  # sensor details, (N, ...) arrays

    def __len__(self) -> int:
        return len(self.worlds)

    @property
    def all_visible(self) -> np.ndarray:
        """(N,) True where every feature was seen."""
        return self.visible.all(axis=-1)

    @property
    def visible_count(self) -> np.ndarray:
        return self.visible.sum(axis=-1)

    def select(self, rows) -> "Measurement":
        """The measurement of some rows (an index array or a mask)."""
        pick = lambda value: None if value is None else value[rows]  # noqa: E731
        return Measurement(
            self.time[rows], self.pixels[rows], self.visible[rows], self.worlds[rows],
            pick(self.target_in_camera), None if self.sphere is None else self.sphere.select(rows),
            pick(self.frame), pick(self.delivered),
            {key: value[rows] for key, value in self.extras.items()},
        )

    def replace(self, **changes) -> "Measurement":
        """A copy with some fields changed (dataclasses.replace, without its per-call introspection)."""
        fields = {
            "time": self.time, "pixels": self.pixels, "visible": self.visible, "worlds": self.worlds,
            "target_in_camera": self.target_in_camera, "sphere": self.sphere, "frame": self.frame,
            "delivered": self.delivered, "extras": self.extras,
        }
        fields.update(changes)
        return Measurement(**fields)
