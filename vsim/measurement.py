"""What a sensor hands a controller: the measurement of one camera frame.

Controllers see only this (plus the camera body's own twist and their parameter
estimates), never the simulator's true state.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vsim.math.se3 import Pose


@dataclass(frozen=True)
class SphereFeatures:
    """Paper 001's image of the marked sphere, y = (Q, lambda, s), eq. (12)."""

    Q: np.ndarray  # 3x3 rotation built from the mark q1 and the arrow q2, eq. (11)
    radius: float  # lambda: projected radius on the image sphere, eq. (6)
    centre: np.ndarray  # s: projected centre on the image sphere, eq. (6)


@dataclass(frozen=True)
class Measurement:
    """One frame: feature pixels (NaN where missing), which were seen, and derived features.

    ``target_in_camera`` is set only by sensors that know the pose (the ideal
    analytic sensor when asked to); controllers that need a pose otherwise run
    PnP on ``pixels`` with their own camera estimate.
    """

    time: float
    pixels: np.ndarray  # (N, 2) float, NaN where not seen
    visible: np.ndarray  # (N,) bool
    target_in_camera: Pose | None = None
    sphere: SphereFeatures | None = None
    extras: dict = field(default_factory=dict)

    @property
    def all_visible(self) -> bool:
        return bool(np.all(self.visible))

    def visible_pixels(self) -> np.ndarray:
        return self.pixels[self.visible]
