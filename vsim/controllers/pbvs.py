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

from vsim.controllers.base import LAWS, POINT_TARGETS, Command, Controller, Estimate, register
from vsim.math.se3 import Pose, cross, pose_distance, so3_log
from vsim.measurement import Measurement
from vsim.vision.pnp import measured_pose


def camera_error(pose: Pose, goal: Pose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(c*t_c, theta.u of c*R_c, c*R_c) for the current and goal target poses: c*H_c = H* H^-1."""
    camera_in_goal_camera = goal @ pose.inverse()
    return camera_in_goal_camera.d, so3_log(camera_in_goal_camera.R), camera_in_goal_camera.R


def pbvs_twist(pose: Pose, goal: Pose, error: str) -> np.ndarray:
    """The kinematic PBVS twists (n, 6) at unit gain."""
    t, theta_u, R = camera_error(pose, goal)
    if error == "camera":
        return -np.concatenate([np.einsum("nji,nj->ni", R, t), theta_u], axis=-1)  # -(R^T t, theta.u)
    return np.concatenate([pose.d - goal.d - cross(pose.d, theta_u), -theta_u], axis=-1)


def pbvs_gradient(pose: Pose, goal: Pose, error: str) -> np.ndarray:
    """The gradients g (n, 6) of V w.r.t. the camera twist (dV/dt = g . xi)."""
    t, theta_u, R = camera_error(pose, goal)
    if error == "camera":
        return np.concatenate([np.einsum("nji,nj->ni", R, t), theta_u], axis=-1)
    return np.concatenate([goal.d - pose.d, theta_u + cross(pose.d, goal.d)], axis=-1)


@register
class PBVS(Controller):
    name = "pbvs"
    description = "position-based visual servoing on (t, theta.u), pose from PnP"
    targets = POINT_TARGETS
    default_gains = {"k": 0.5, "b": 2.0, "b_angular": 0.6, "law": "kinematic", "error": "camera"}

    ERRORS = ("camera", "target")

    def __init__(self, goal: Measurement, estimate: Estimate, gains: dict | None = None):
        super().__init__(goal, estimate, gains)
        self.law = self.choice("law", LAWS)
        self.output = "wrench" if self.law == "damped" else "twist"
        self.error = self.choice("error", self.ERRORS)
        self.positive("k")
        self.goal_in_camera = self.goal_pose()
        self.damping = self.twist_damping()

    def step(self, measurement: Measurement, camera_twist: np.ndarray) -> Command:
        pose, known = measured_pose(measurement, self.estimate.camera, self.estimate.target)
        pose = pose.where(known, Pose.identity(len(known)))
        goal = self.goal_in_camera[measurement.worlds]
        k = self.gains["k"]
        if self.law == "damped":
            value = -k * pbvs_gradient(pose, goal, self.error) - self.damping * camera_twist
        else:
            value = k * pbvs_twist(pose, goal, self.error)
        translation, rotation = pose_distance(pose, goal)
        return Command.of(self.output, value, known, translation_error=translation, rotation_error=rotation)
