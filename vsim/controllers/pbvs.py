"""Position-based visual servoing with the t-theta.u error (Chaumette & Hutchinson 2006).

The pose H = (R, d) of the target in the camera comes from the sensor when it
provides it, else from PnP with the controller's camera and target model; the
goal pose H* = (R*, d*) likewise from the goal measurement. The rotation error
is theta.u = log(R* R^T), the rotation of the current camera frame c in the goal
camera frame c*. With the camera body twist xi = (v, w), dH/dt = -xi^ H gives
d(c*t_c)/dt = (R* R^T) v and d(d)/dt = -v + d x w.

* ``error='camera'``: e = (t, theta.u), t = c*t_c = d* - R* R^T d; the law
  v = -k (R* R^T)^T t, w = -k theta.u makes e decay as exp(-k t); the camera moves
  on a straight line. It is the descent of V = (|t|^2 + |theta.u|^2) / 2, whose twist
  gradient is g = ((R* R^T)^T t, theta.u).
* ``error='target'``: e = (d - d*, theta.u); v = k ((d - d*) - d x theta.u),
  w = -k theta.u makes d - d* decay as exp(-k t): the target origin moves on a
  straight line in the camera frame (and in the image). V = (|d - d*|^2 + |theta.u|^2) / 2
  has g = (-(d - d*), theta.u + d x d*).
* ``law='damped'``: F = -k g - B xi, B = diag(b I3, b_angular I3), with g the twist
  gradient of V above.
"""
from __future__ import annotations

import numpy as np

from vsim.controllers import _kernels as kernels
from vsim.controllers.base import Command, Controller, Estimate, register
from vsim.controllers.ibvs import LAWS, POINT_TARGETS, gain_choice, goal_pose, invalid_command, twist_damping
from vsim.math.se3 import Pose, so3_log
from vsim.measurement import Measurement
from vsim.vision.pnp import measured_pose


def camera_error(pose: Pose, goal: Pose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(c*t_c, theta.u of c*R_c, c*R_c) for the current and goal target poses."""
    camera_in_goal_camera = goal @ pose.inverse()
    return camera_in_goal_camera.d, so3_log(camera_in_goal_camera.R), camera_in_goal_camera.R


def pbvs_twist(pose: Pose, goal: Pose, error: str) -> np.ndarray:
    """The kinematic PBVS twist at unit gain."""
    t, theta_u, R = camera_error(pose, goal)
    if error == "camera":
        return -np.concatenate([R.T @ t, theta_u])
    offset = pose.d - goal.d
    return np.concatenate([offset - np.cross(pose.d, theta_u), -theta_u])


def pbvs_gradient(pose: Pose, goal: Pose, error: str) -> np.ndarray:
    """The gradient g of V w.r.t. the camera twist (dV/dt = g . xi)."""
    t, theta_u, R = camera_error(pose, goal)
    if error == "camera":
        return np.concatenate([R.T @ t, theta_u])
    return np.concatenate([goal.d - pose.d, theta_u + np.cross(pose.d, goal.d)])


@register
class PBVS(Controller):
    name = "pbvs"
    description = "position-based visual servoing on (t, theta.u), pose from PnP"
    targets = POINT_TARGETS
    default_gains = {"k": 0.5, "b": 2.0, "b_angular": 0.6, "law": "kinematic", "error": "camera"}

    ERRORS = ("camera", "target")

    def __init__(self, goal: Measurement, estimate: Estimate, gains: dict | None = None):
        super().__init__(goal, estimate, gains)
        self.law = gain_choice(self.name, self.gains, "law", LAWS)
        self.output = "wrench" if self.law == "damped" else "twist"
        self.error = gain_choice(self.name, self.gains, "error", self.ERRORS)
        self.model_points = estimate.target.points
        self.goal_in_camera = goal_pose(self.name, goal, estimate)
        self.damping = twist_damping(self.gains).astype(float)

    def step(self, measurement: Measurement, camera_twist: np.ndarray) -> Command:
        pose = measured_pose(measurement, self.estimate.camera, self.model_points)
        if pose is None:
            return invalid_command(self.output)
        goal = self.goal_in_camera
        value, translation, rotation = kernels.pbvs_law(  # pbvs_twist / pbvs_gradient, compiled
            pose.R, pose.d, goal.R, goal.d, self.error == "camera", float(self.gains["k"]), self.law == "damped",
            self.damping, np.asarray(camera_twist, dtype=float),
        )
        info = {"valid": 1.0, "translation_error": translation, "rotation_error": rotation}
        return Command(self.output, value, info)
