"""The envs' features observation, over N worlds: its layout, its space, and the way back to a measurement.

A row is the concatenation of (``FeatureLayout.parts``, sizes for P features):

==============  =======  ===================================================================
part            size     content
==============  =======  ===================================================================
pixels          2P       current feature pixels (u, v) as ``2 u / width - 1``, ``2 v / height - 1``
                         (about [-1, 1] inside the image: exactly [-1 - 1/width, 1 - 1/width] across, as
                         pixel u's centre is at u; a measurement can lie just outside it, with
                         pixel noise or undistorted from a lens's distortion), clipped to [-2, 2];
                         0 where the feature is not seen
goal_pixels     2P       the goal features, the same way (0 where the goal's measurement lacks one)
error           2P       the image error e = pixels - goal_pixels on the signed log scale of
                         :func:`log_scale`, in [-1, 1]: 1 px (on a 640 px wide image) reads 0.11,
                         10 px 0.37, 100 px 0.72, so the last pixels of it still move a policy
                         (the reward's cost c(e) is the same scale); 0 where not seen now or at the goal
visible         P        1 where the feature is seen, else 0
goal_visible    P        1 where the goal's measurement has the feature, else 0
twist           6        the camera body's own twist over (max_linear_speed, max_angular_speed),
                         clipped to [-2, 2]
outline         6        marked sphere only: centre pixel of the sphere (clipped to [-2, 2]) and
                         its apparent radius lambda (paper 001 eq. 6), current then goal;
                         0 while the sphere image is not measured
==============  =======  ===================================================================
"""
from __future__ import annotations

import numpy as np
from gymnasium import spaces

from vsim.camera import Camera
from vsim.measurement import Measurement

TWIST_CLIP = 2.0
PIXEL_CLIP = 2.0  # normalised pixels: the image is [-1, 1]
OUTLINE_CLIP = 2.0
ERROR_SCALE = 0.003  # where the log scale bends: ~1 px in normalised pixels (640 px wide)
ERROR_CAP = 2.0  # the largest normalised error inside the image: it reads 1 (and the reward caps a distance there)


def normalised(pixels: np.ndarray, camera: Camera) -> np.ndarray:
    """Pixels (..., 2) as (2 u / width - 1, 2 v / height - 1): -1 at the first pixel's centre, about [-1, 1] over
    the image (its edges, half a pixel beyond the centres, at -1 - 1/width and 1 - 1/width)."""
    return np.asarray(pixels, dtype=float) / (0.5 * camera.size) - 1.0


def clipped(pixels: np.ndarray, camera: Camera) -> np.ndarray:
    """Normalised pixels, clipped to [-PIXEL_CLIP, PIXEL_CLIP]."""
    return np.clip(normalised(pixels, camera), -PIXEL_CLIP, PIXEL_CLIP)


def log_scale(error: np.ndarray) -> np.ndarray:
    """sign(e) log(1 + |e| / ERROR_SCALE) / log(1 + ERROR_CAP / ERROR_SCALE), clipped to [-1, 1]: the envs' one
    scale for image errors (normalised pixels), the observation's error part and the reward's cost c(e). Halving
    an error moves it as much at 1 px as at 100 px."""
    scaled = np.log1p(np.abs(error) / ERROR_SCALE) / np.log1p(ERROR_CAP / ERROR_SCALE)
    return np.sign(error) * np.minimum(scaled, 1.0)


def from_normalised(values: np.ndarray, camera: Camera) -> np.ndarray:
    return (np.asarray(values, dtype=float) + 1.0) * (0.5 * camera.size)


def sphere_outline(measurement: Measurement, camera: Camera) -> np.ndarray:
    """(n, 3): the measured sphere's normalised centre pixel (clipped) and lambda; zeros where not measured."""
    sphere = measurement.sphere
    measured = sphere.measured
    centre = clipped(camera.project(np.where(measured[:, None], sphere.centre, [0.0, 0.0, 1.0])), camera)
    outline = np.column_stack([centre, sphere.radius])
    return np.where(measured[:, None], outline, 0.0)


class FeatureLayout:
    """The features observation of one target: ``parts`` (name -> size), its Box, and its rows."""

    def __init__(self, camera: Camera, num_features: int, sphere: bool, twist_scale: np.ndarray):
        self.camera = camera
        self.twist_scale = np.asarray(twist_scale, dtype=float)
        self.parts = {
            "pixels": 2 * num_features, "goal_pixels": 2 * num_features, "error": 2 * num_features,
            "visible": num_features, "goal_visible": num_features, "twist": 6,
        }
        if sphere:
            self.parts["outline"] = 6

    @property
    def size(self) -> int:
        return sum(self.parts.values())

    def space(self) -> spaces.Box:
        bounds = {
            "pixels": (-PIXEL_CLIP, PIXEL_CLIP), "goal_pixels": (-PIXEL_CLIP, PIXEL_CLIP), "visible": (0.0, 1.0),
            "goal_visible": (0.0, 1.0), "twist": (-TWIST_CLIP, TWIST_CLIP), "outline": (-OUTLINE_CLIP, OUTLINE_CLIP),
        }
        low = np.concatenate([np.full(size, bounds.get(part, (-1.0, 1.0))[0]) for part, size in self.parts.items()])
        high = np.concatenate([np.full(size, bounds.get(part, (-1.0, 1.0))[1]) for part, size in self.parts.items()])
        return spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)

    @property
    def goal_size(self) -> int:
        """The size of a goal part (:meth:`goal_part`)."""
        return self.parts["goal_pixels"] + self.parts["goal_visible"] + (3 if "outline" in self.parts else 0)

    def goal_part(self, goal: Measurement) -> np.ndarray:
        """(n, 3P [+ 3]) the goal's pixels (0 where it lacks a feature), which it has, and its outline: what a row
        shows of the goal."""
        seen = goal.visible
        pixels = np.where(seen[..., None], clipped(goal.pixels, self.camera), 0.0)  # as rows() shows the current ones
        parts = [pixels.reshape(len(goal), -1), seen.astype(float)]
        if "outline" in self.parts:
            parts.append(sphere_outline(goal, self.camera))
        return np.concatenate(parts, axis=1)

    def rows(self, measurement: Measurement, goal_part: np.ndarray, twist: np.ndarray) -> np.ndarray:
        """(n, size) float32 observations from the current measurement, the goal part and the bodies' twists."""
        count = len(measurement)
        seen = measurement.visible
        pixels = np.where(seen[..., None], clipped(measurement.pixels, self.camera), 0.0).reshape(count, -1)
        twist = np.clip(twist / self.twist_scale, -TWIST_CLIP, TWIST_CLIP)
        pixel_size, size = self.parts["goal_pixels"], self.parts["goal_pixels"] + self.parts["goal_visible"]
        points, goal_seen = goal_part[:, :pixel_size], goal_part[:, pixel_size:size]
        seen_twice = np.repeat(seen & (goal_seen > 0.5), 2, axis=1)
        error = np.where(seen_twice, log_scale(pixels - points), 0.0)
        parts = [pixels, points, error, seen.astype(float), goal_seen, twist]
        if "outline" in self.parts:
            parts += [sphere_outline(measurement, self.camera), goal_part[:, size:]]
        return np.concatenate(parts, axis=1).astype(np.float32)

    def split(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """The parts of observations (n, size), by name."""
        rows = np.asarray(rows, dtype=float)
        cuts = np.cumsum(list(self.parts.values()))[:-1]
        return dict(zip(self.parts, np.split(rows, cuts, axis=-1)))

    def measurements(self, rows: np.ndarray, time: np.ndarray) -> tuple[Measurement, Measurement, np.ndarray]:
        """(current measurement, goal measurement, camera twists) rebuilt from features observations (n, size).

        Pixels come back from the normalised values (NaN where not seen, now or at the goal); the twist is the
        observation's, clipped as it is there. No pose or sphere image:
        controllers that need one run PnP, or cannot act.
        """
        parts = self.split(np.atleast_2d(rows))
        count = len(parts["visible"])
        worlds = np.arange(count)
        visible = parts["visible"] > 0.5
        pixels = np.where(visible[..., None], from_normalised(parts["pixels"].reshape(count, -1, 2), self.camera), np.nan)
        goal_visible = parts["goal_visible"] > 0.5
        goal_pixels = from_normalised(parts["goal_pixels"].reshape(count, -1, 2), self.camera)
        current = Measurement(np.asarray(time, dtype=float), pixels, visible, worlds)
        goal = Measurement(np.zeros(count), np.where(goal_visible[..., None], goal_pixels, np.nan), goal_visible, worlds)
        return current, goal, parts["twist"] * self.twist_scale
