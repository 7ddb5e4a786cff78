"""The analytic sensor: exact projection of the target's features, with visibility flags.

Fast and exact, it is the ground truth the rendered pipeline is checked against.
Each feature is seen when it is in front of the camera, projects inside the
image, and the body itself does not hide it (:meth:`Target.unoccluded`). Everything is
computed for a batch of poses at once (one row per world).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from vsim.camera import Camera
from vsim.math.se3 import Pose
from vsim.math.sphere_map import camera_map, visibility
from vsim.math.sphere_map import SphereImage
from vsim.measurement import Measurement
from vsim.targets import MarkedSphere, Target


class FeatureView(NamedTuple):
    """Per-feature ground truth of a batch of poses, each (n, P) (pixels (n, P, 2))."""

    pixels: np.ndarray  # projected even when not seen; NaN behind the camera
    in_front: np.ndarray  # depth > IN_FRONT_DEPTH
    in_image: np.ndarray  # in front and projects inside the image
    unoccluded: np.ndarray  # not hidden by the body
    depth: np.ndarray  # z in the camera frame
    visible: np.ndarray  # in_image & unoccluded

    def select(self, rows) -> "FeatureView":
        return FeatureView(*(field[rows] for field in self))


def view_features(camera: Camera, target: Target, target_in_camera: Pose) -> FeatureView:
    """The exact view of the target's features from poses (n,) (or one pose: rows of shape ())."""
    points = target_in_camera.apply(target.points)
    pixels, in_front, in_image = camera.project_in_front(points)
    unoccluded = target.unoccluded(target_in_camera)
    return FeatureView(pixels, in_front, in_image, unoccluded, points[..., 2], in_image & unoccluded)


def sphere_in_fov(camera: Camera, target_in_camera: Pose, radius: float) -> np.ndarray:
    """True where the whole bounding sphere of the body lies inside the FOV pyramid: the sphere's centre at a
    signed distance of at least ``radius`` inside each of the pyramid's four side planes. The pinhole's pyramid,
    also under a lens (``Camera.lens``: a barrel lens sees a little more, a pincushion one less, near the image's
    edges)."""
    corners = camera.pixel_to_ray(camera.image_corners)
    inward = np.cross(corners, np.roll(corners, -1, axis=0))
    inward /= np.linalg.norm(inward, axis=1, keepdims=True)
    return np.all(target_in_camera.d @ inward.T >= radius, axis=-1)


class AnalyticSensor:
    """Exact pixels of the visible features; missing features are NaN.

    ``provide_pose`` hands the controller the true pose as well (the papers' ideal
    "virtual sensor"); otherwise pose-based controllers run PnP. For the marked sphere the
    measurement holds paper 001's exact y = c(H) where the mark and arrow are both seen and
    nu(H) > 0 (eq. 8).
    """

    def __init__(self, camera: Camera, target: Target, provide_pose: bool = False):
        self.camera = camera
        self.target = target
        self.provide_pose = provide_pose

    def measure(self, target_in_camera: Pose, view: FeatureView, time: np.ndarray, worlds: np.ndarray) -> Measurement:
        """The measurement of rows ``worlds`` at the poses (n,) with their exact ``view``."""
        pixels = np.where(view.visible[..., None], view.pixels, np.nan)
        return Measurement(
            time=np.asarray(time, dtype=float),
            pixels=pixels,
            visible=view.visible,
            worlds=np.asarray(worlds),
            target_in_camera=target_in_camera if self.provide_pose else None,
            sphere=self._sphere_features(target_in_camera, view.visible),
        )

    def _sphere_features(self, target_in_camera: Pose, visible: np.ndarray) -> SphereImage | None:
        if not isinstance(self.target, MarkedSphere):
            return None
        rho = self.target.radius
        seen = visible.all(axis=-1) & (visibility(target_in_camera, rho) > 0.0)
        Q, radius, centre = camera_map(target_in_camera, rho)
        return SphereImage(
            np.where(seen[:, None, None], Q, np.nan), np.where(seen, radius, np.nan), np.where(seen[:, None], centre, np.nan)
        )
