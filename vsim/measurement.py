"""What a sensor hands a controller: the measurements of one camera frame in each of N worlds.

Controllers see only this (plus the camera body's own twist and their parameter
estimates), never the simulator's true state. Every field has a leading axis of the
measured worlds (rows); ``worlds`` says which world each row is.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import numpy as np

from vsim.math.se3 import Pose
from vsim.math.sphere_map import SphereImage


@dataclass(frozen=True)
class Measurement:
    """One frame per row: feature pixels (NaN where missing), which were seen, and derived features.

    ``target_in_camera`` is set only by sensors that know the pose (the ideal
    analytic sensor when asked to); controllers that need a pose otherwise run
    PnP with their own camera estimate: on ``tag_corners`` where a tag detector
    gave them (every corner of every printed tag found, as a lab takes a marker
    board's pose), else on ``pixels``. ``time`` is when each frame was
    taken, ``delivered`` when it was handed over (later with latency, or while a frame is
    held between frames), ``frame`` its index since the sensor's reset.
    """

    time: np.ndarray  # (N,)
    pixels: np.ndarray  # (N, P, 2) float, NaN where not seen
    visible: np.ndarray  # (N, P) bool
    worlds: np.ndarray  # (N,) int: the world of each row
    target_in_camera: Pose | None = None  # batch (N,)
    sphere: SphereImage | None = None
    frame: np.ndarray | None = None  # (N,) int
    delivered: np.ndarray | None = None  # (N,)
    extras: dict = field(default_factory=dict)  # sensor details, (N, ...) arrays
    tag_corners: np.ndarray | None = None  # (N, T, 4, 2) the printed tags' corners, NaN where a tag is missing

    def __len__(self) -> int:
        return len(self.worlds)

    @property
    def all_visible(self) -> np.ndarray:
        """(N,) True where every feature was seen."""
        return self.visible.all(axis=-1)

    def select(self, rows) -> "Measurement":
        """The measurement of some rows (an index array or a mask)."""
        pick = lambda value: None if value is None else value[rows]  # noqa: E731
        return Measurement(
            self.time[rows], self.pixels[rows], self.visible[rows], self.worlds[rows],
            pick(self.target_in_camera), None if self.sphere is None else self.sphere.select(rows),
            pick(self.frame), pick(self.delivered),
            {key: value[rows] for key, value in self.extras.items()}, pick(self.tag_corners),
        )

    def arrays(self) -> list[np.ndarray]:
        """The per-row arrays (all but ``delivered``), in a fixed order."""
        pose, sphere = self.target_in_camera, self.sphere
        return [
            self.time, self.pixels, self.visible, self.worlds, self.frame,
            *(() if pose is None else (pose.R, pose.d)), *(() if sphere is None else sphere),
            *self.extras.values(), *(() if self.tag_corners is None else (self.tag_corners,)),
        ]

    def assign(self, rows, source: "Measurement", source_rows=slice(None)) -> None:
        """Write rows ``source_rows`` (all by default) of ``source`` into this measurement's rows ``rows``: every
        per-row field of :meth:`arrays`; ValueError unless ``source`` has the same fields (extras by name)."""
        shape = lambda m: (m.target_in_camera is None, m.sphere is None, m.tag_corners is None, list(m.extras))  # noqa: E731
        if shape(self) != shape(source):
            raise ValueError(f"Measurement.assign: the fields differ (pose, sphere, tag corners absent; extras): "
                             f"{shape(self)} against {shape(source)}")
        for into, values in zip(self.arrays(), source.arrays(), strict=True):
            into[rows] = values[source_rows]

    def replace(self, **changes) -> "Measurement":
        """A copy with some fields changed (dataclasses.replace, without its per-call introspection)."""
        fields = {
            "time": self.time, "pixels": self.pixels, "visible": self.visible, "worlds": self.worlds,
            "target_in_camera": self.target_in_camera, "sphere": self.sphere, "frame": self.frame,
            "delivered": self.delivered, "extras": self.extras, "tag_corners": self.tag_corners,
        }
        fields.update(changes)
        return Measurement(**fields)
