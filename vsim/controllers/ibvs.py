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

import numpy as np

from vsim.camera import Camera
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

    Row pairs equal :func:`vsim.math.projection.point_interaction_matrix`.
    """
    x, y = normalized[:, 0], normalized[:, 1]
    inv_z = 1.0 / depths
    L = np.zeros((len(x), 2, 6))
    L[:, 0, 0] = -inv_z
    L[:, 0, 2] = x * inv_z
    L[:, 0, 3] = x * y
    L[:, 0, 4] = -(1.0 + x * x)
    L[:, 0, 5] = y
    L[:, 1, 1] = -inv_z
    L[:, 1, 2] = y * inv_z
    L[:, 1, 3] = 1.0 + y * y
    L[:, 1, 4] = -x * y
    L[:, 1, 5] = -x
    return L.reshape(-1, 6)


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
        self.model_points = estimate.target.points
        self.normalize = PixelNormalizer(estimate.camera)
        self.goal_normalized = self.normalize(goal.pixels)
        self.goal_depths = point_depths(goal_pose(self.name, goal, estimate), self.model_points)
        self.goal_interaction = interaction_matrix(self.goal_normalized, self.goal_depths)

    def _current_depths(self, measurement: Measurement, visible: np.ndarray) -> np.ndarray | None:
        if self.depth == "fixed":
            return self.goal_depths[visible]
        if self.depth == "true":
            pose = measured_pose(measurement, self.estimate.camera, self.model_points)
        else:
            pose = estimate_pose(measurement.pixels, measurement.visible, self.model_points, self.estimate.camera)
        if pose is None:
            return None
        return point_depths(pose, self.model_points[visible])

    def _interaction(self, normalized: np.ndarray, depths: np.ndarray | None, visible: np.ndarray) -> np.ndarray:
        rows = np.repeat(visible, 2)
        if self.interaction == "desired":
            return self.goal_interaction[rows]
        current = interaction_matrix(normalized, depths)
        if self.interaction == "current":
            return current
        return 0.5 * (current + self.goal_interaction[rows])

    def step(self, measurement: Measurement, camera_twist: np.ndarray) -> Command:
        visible = measurement.visible
        count = int(visible.sum())
        if count < 3:
            return invalid_command("twist", visible_features=count)
        depths = None
        if self.interaction != "desired":
            depths = self._current_depths(measurement, visible)
            if depths is None or np.any(depths <= 0.0):
                return invalid_command("twist", visible_features=count)
        normalized = self.normalize(measurement.pixels[visible])
        error = (normalized - self.goal_normalized[visible]).ravel()
        L = self._interaction(normalized, depths, visible)
        # v = -lambda L^+ (s - s*); lstsq gives the pseudo-inverse solution
        twist = -self.gains["k"] * np.linalg.lstsq(L, error, rcond=None)[0]
        info = {"valid": 1.0, "visible_features": float(count), "error_norm": float(np.linalg.norm(error))}
        return Command("twist", twist, info)
