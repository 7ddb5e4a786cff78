"""The analytic sensor: exact projection of the target's features, with visibility flags.

Fast and exact, it is the ground truth the rendered pipeline is checked against.
Each feature is seen when it is in front of the camera, projects inside the
image, and the body itself does not hide it (:meth:`Target.unoccluded`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vsim.camera import Camera
from vsim.math.se3 import Pose
from vsim.math.sphere_map import camera_map, visibility
from vsim.measurement import Measurement, SphereFeatures
from vsim.targets import MarkedSphere, Target


@dataclass(frozen=True)
class FeatureView:
    """Per-feature ground truth for one pose."""

    pixels: np.ndarray  # (N, 2), projected even when not seen (NaN behind the camera)
    in_front: np.ndarray  # (N,) depth > 0
    in_image: np.ndarray  # (N,) projects inside the image
    unoccluded: np.ndarray  # (N,) not hidden by the body
    depth: np.ndarray  # (N,) z in the camera frame

    visible: np.ndarray = field(init=False)  # (N,) in_front & in_image & unoccluded (read-only: readers share it)

    def __post_init__(self) -> None:
        visible = self.in_front & self.in_image & self.unoccluded
        visible.setflags(write=False)
        object.__setattr__(self, "visible", visible)

    @classmethod
    def of_rows(cls, pixels: np.ndarray, depth: np.ndarray, flags: np.ndarray) -> "FeatureView":
        """The view made of ``flags``' rows (in front, in image, unoccluded, visible: already combined) without
        copies, as the scene's compiled true state gives them."""
        view = object.__new__(cls)
        view.__dict__.update(
            pixels=pixels, in_front=flags[0], in_image=flags[1], unoccluded=flags[2], depth=depth, visible=flags[3]
        )
        return view


def view_features(camera: Camera, target: Target, target_in_camera: Pose) -> FeatureView:
    points = target_in_camera.apply(target.points)
    pixels, in_front, in_image = camera.project_in_front(points)
    pixels.setflags(write=False)  # measurements share it
    return FeatureView(pixels, in_front, in_image, target.unoccluded(target_in_camera), points[:, 2])


def sphere_in_fov(camera: Camera, target_in_camera: Pose, radius: float) -> bool:
    """True when the whole bounding sphere of the body lies inside the FOV pyramid.

    Tests the sphere's centre against each of the four side planes of the
    pyramid, at a signed distance of at least ``radius`` inside.
    """
    centre = target_in_camera.d
    corners = camera.pixel_to_ray(
        np.array([[0, 0], [camera.width, 0], [camera.width, camera.height], [0, camera.height]])
    )
    for a, b in zip(corners, np.roll(corners, -1, axis=0)):
        inward = np.cross(a, b)
        inward /= np.linalg.norm(inward)
        if centre @ inward < radius:
            return False
    return True


@dataclass
class AnalyticSensor:
    """Exact pixels of the visible features; missing features are NaN. The measurement shares the view's
    arrays where it can (``visible`` always; ``pixels`` when every feature is seen): treat them as read-only.

    ``provide_pose`` hands the controller the true pose as well (the papers'
    ideal "virtual sensor"); otherwise pose-based controllers run PnP.
    """

    camera: Camera
    target: Target
    provide_pose: bool = False

    def measure(self, target_in_camera: Pose, time: float = 0.0, view: FeatureView | None = None) -> Measurement:
        """The measurement at ``target_in_camera``; ``view`` is its exact view when already computed."""
        view = view if view is not None else view_features(self.camera, self.target, target_in_camera)
        visible = view.visible  # read-only: shared
        pixels = view.pixels if all(visible.tolist()) else np.where(visible[:, None], view.pixels, np.nan)
        return Measurement(
            time=time,
            pixels=pixels,
            visible=visible,
            target_in_camera=target_in_camera if self.provide_pose else None,
            sphere=self._sphere_features(target_in_camera, view.visible),
        )

    def _sphere_features(self, target_in_camera: Pose, visible: np.ndarray) -> SphereFeatures | None:
        """Paper 001's exact y = c(H) of a marked sphere whose mark and arrow are both seen."""
        if not isinstance(self.target, MarkedSphere) or not visible.all():
            return None
        if visibility(target_in_camera, self.target.radius) <= 0.0:
            return None
        return SphereFeatures(*camera_map(target_in_camera, self.target.radius))
