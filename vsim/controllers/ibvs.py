"""Classical image-based visual servoing of point features: v = -k L^+ (s - s*).

Chaumette & Hutchinson (2006): ``s`` are the normalized image coordinates of the
visible features (from the pixels through the controller's camera estimate), ``L``
their stacked interaction matrices, chosen by the gain ``interaction``:

* ``'current'``: L(s, Z) with the current depths (the classical law);
* ``'desired'``: L(s*, Z*) at the goal, constant;
* ``'mean'``: (L(s, Z) + L(s*, Z*)) / 2 (Malis' mean of the two).

The current depths Z come from the gain ``depth``: ``'true'`` from the pose estimate
(the sensor's pose when it provides one, PnP otherwise), ``'fixed'`` the goal depths
Z* (no pose needed), ``'estimated'`` always from PnP on the pixels. IBVS is not a
gradient law, so it has only the kinematic law (a wrench plant follows its twist
through the plant's velocity loop).

This module also holds the helpers the other controllers of paper 000 share.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from vsim.camera import Camera
from vsim.controllers import _kernels as kernels
from vsim.controllers.base import Command, Controller, ControllerError, Estimate, register
from vsim.math.se3 import Pose
from vsim.measurement import Measurement
from vsim.vision.pnp import estimate_pose, measured_pose

LAWS = ("kinematic", "damped")
POINT_TARGETS = ("polyhedron_face", "truncated_pyramid", "point_cloud")


def gain_choice(controller: str, gains: dict, key: str, options: tuple[str, ...]) -> str:
    """The string gain ``key`` if it is one of ``options``, else a ControllerError."""
    value = gains[key]
    if value not in options:
        raise ControllerError(
            f"controller.gains.{key}: unknown value '{value}' for '{controller}'; "
            f"accepted: {', '.join(options)}"
        )
    return value


def invalid_command(kind: str, **info: float) -> Command:
    """The zero command of a controller that cannot act this step."""
    return Command(kind, np.zeros(6), {"valid": 0.0, **{k: float(v) for k, v in info.items()}})


def goal_pose(controller: str, goal: Measurement, estimate: Estimate) -> Pose:
    """The goal pose: the goal measurement's pose, else PnP on its pixels; ControllerError if neither."""
    pose = measured_pose(goal, estimate.camera, estimate.target.points)
    if pose is None:
        raise ControllerError(
            f"controller '{controller}': the goal pose cannot be reconstructed "
            "(fewer than 4 goal features visible and no pose in the goal measurement)"
        )
    return pose


def twist_damping(gains: dict) -> np.ndarray:
    """Diagonal of B in a damped law's ``- B xi``: ``b`` on v, ``b_angular`` on w."""
    return np.repeat([gains["b"], gains["b_angular"]], 3)


def interaction_matrix(normalized: np.ndarray, depths: np.ndarray) -> np.ndarray:
    """(2N, 6) stacked point interaction matrices, rows (x0, y0, x1, y1, ...).

    Row pairs equal :func:`vsim.math.projection.point_interaction_matrix`. Built from plain
    floats, as one flat list: for a few points that is cheaper than a dozen numpy calls.
    """
    entries = []
    for (x, y), depth in zip(np.asarray(normalized, dtype=float).tolist(), np.asarray(depths, dtype=float).tolist()):
        inv_z = 1.0 / depth
        xy = x * y
        entries += (-inv_z, 0.0, x * inv_z, xy, -(1.0 + x * x), y)
        entries += (0.0, -inv_z, y * inv_z, 1.0 + y * y, -xy, -x)
    return np.array(entries).reshape(-1, 6)


def pseudo_inverse_solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A^+ b, the minimum-norm least-squares solution (as np.linalg.lstsq), by OpenCV's SVD solver:
    about 4 us against lstsq's 13 us for an 8 x 6 system; ``b`` a vector or a column."""
    _, solution = cv2.solve(np.ascontiguousarray(A, dtype=float), np.asarray(b, dtype=float).reshape(-1, 1), flags=cv2.DECOMP_SVD)
    return solution.ravel()


class PixelNormalizer:
    """Camera.pixel_to_normalized as one affine map (fast for per-step use)."""

    def __init__(self, camera: Camera):
        self.offset = np.array([camera.cx, camera.cy])
        self.matrix_t = np.linalg.inv(np.array([[camera.fx, camera.skew], [0.0, camera.fy]])).T

    def __call__(self, pixels: np.ndarray) -> np.ndarray:
        return (pixels - self.offset) @ self.matrix_t


def point_depths(pose: Pose, model_points: np.ndarray) -> np.ndarray:
    """Depths (z in the camera frame) of the model points under a pose."""
    return model_points @ pose.R[2] + pose.d[2]


@register
class IBVS(Controller):
    name = "ibvs"
    description = "classical point-feature IBVS v = -k L^+ (s - s*), L current/desired/mean"
    targets = POINT_TARGETS
    default_gains = {"k": 0.5, "law": "kinematic", "interaction": "current", "depth": "true"}

    INTERACTIONS = ("current", "desired", "mean")
    DEPTHS = ("true", "fixed", "estimated")

    def __init__(self, goal: Measurement, estimate: Estimate, gains: dict | None = None):
        super().__init__(goal, estimate, gains)
        gain_choice(self.name, self.gains, "law", ("kinematic",))
        self.interaction = gain_choice(self.name, self.gains, "interaction", self.INTERACTIONS)
        self.depth = gain_choice(self.name, self.gains, "depth", self.DEPTHS)
        if not goal.all_visible:
            raise ControllerError(f"controller '{self.name}': every feature must be visible in the goal")
        self.model_points = np.ascontiguousarray(estimate.target.points)  # C order, as a masked copy: depths round alike
        self.normalize = PixelNormalizer(estimate.camera)
        self.goal_normalized = self.normalize(goal.pixels)
        self._mode = {"current": kernels.CURRENT, "desired": kernels.DESIRED, "mean": kernels.MEAN}[self.interaction]
        self._goal_terms = (self.goal_normalized, self.model_points)
        self._normalizer_terms = (self.normalize.offset, self.normalize.matrix_t)
        self.goal_in_camera = goal_pose(self.name, goal, estimate)
        goal_depths = point_depths(self.goal_in_camera, self.model_points)
        self.goal_interaction = interaction_matrix(self.goal_normalized, goal_depths)

    def _depth_pose(self, measurement: Measurement) -> Pose | None:
        """The pose whose depths Z the current L(s, Z) takes: the goal's with fixed depths (or with no
        current L at all), else the sensor's or PnP's as the ``depth`` gain says; None without one."""
        if self.depth == "fixed" or self.interaction == "desired":
            return self.goal_in_camera
        if self.depth == "true":
            return measured_pose(measurement, self.estimate.camera, self.model_points)
        return estimate_pose(measurement.pixels, measurement.visible, self.model_points, self.estimate.camera)

    def step(self, measurement: Measurement, camera_twist: np.ndarray) -> Command:
        visible = measurement.visible
        count = int(np.count_nonzero(visible))
        if count < 3:
            return invalid_command("twist", visible_features=count)
        pose = self._depth_pose(measurement)
        if pose is None:
            return invalid_command("twist", visible_features=count)
        system = (
            measurement.pixels, visible, *self._goal_terms, pose.R[2], pose.d[2], *self._normalizer_terms,
            self.goal_interaction, self._mode,
        )
        count, least_depth, error_norm, solved, twist = kernels.ibvs_twist(*system, self.gains["k"])
        if not least_depth > 0.0:
            return invalid_command("twist", visible_features=count)
        if not solved:  # L nearly rank deficient: the minimum-norm solution by SVD
            _, _, error, _, L = kernels.ibvs_system(*system)
            twist = -self.gains["k"] * pseudo_inverse_solve(L, error)  # v = -lambda L^+ (s - s*)
        return Command("twist", twist, {"valid": 1.0, "visible_features": float(count), "error_norm": error_norm})
