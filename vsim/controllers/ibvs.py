"""Classical image-based visual servoing of point features: v = -k L^+ (s - s*).

Chaumette & Hutchinson (2006): ``s`` are the normalized image coordinates of the
visible features (from the pixels through the controller's camera estimate), ``L``
their stacked interaction matrices (:func:`vsim.math.projection.interaction_matrix`),
chosen by the gain ``interaction``:

* ``'current'``: L(s, Z) with the current depths (the classical law);
* ``'desired'``: L(s*, Z*) at the goal, constant;
* ``'mean'``: (L(s, Z) + L(s*, Z*)) / 2 (Malis' mean of the two).

The current depths Z come from the gain ``depth``: ``'true'`` from the pose estimate
(the sensor's pose when it provides one, PnP otherwise), ``'fixed'`` the goal depths
Z* (no pose needed), ``'estimated'`` always from PnP on the pixels. IBVS is not a
gradient law, so it has only the kinematic law (a wrench plant follows its twist
through the plant's velocity loop).

A feature that is not seen drops out of the system: its rows of L and of s - s* are zero,
which leaves the least-squares solution of the remaining rows unchanged. A row needs 3
seen features, a depth for each, all in front of the camera. L^+ (s - s*) is solved by QR, or by the
pseudo-inverse where L is rank deficient (:func:`vsim.math.linear.least_squares`).
"""
from __future__ import annotations

import numpy as np

from vsim.controllers.base import POINT_TARGETS, Command, Controller, Estimate, register
from vsim.math.linear import least_squares
from vsim.math.projection import interaction_matrix, point_depths
from vsim.measurement import Measurement
from vsim.vision.pnp import estimate_pose, measured_pose

MIN_FEATURES = 3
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
        self.choice("law", ("kinematic",))
        self.interaction = self.choice("interaction", self.INTERACTIONS)
        self.depth = self.choice("depth", self.DEPTHS)
        self.positive("k")
        self.require_all_visible_goal()
        self.model_points = estimate.target.points
        self.goal_normalized = estimate.camera.pixel_to_normalized(goal.pixels)  # s*, (N, P, 2)
        self.goal_in_camera = self.goal_pose()
        self.goal_depths = point_depths(self.goal_in_camera, self.model_points)  # Z*
        self.goal_interaction = interaction_matrix(self.goal_normalized, self.goal_depths)  # L(s*, Z*)

    @property
    def needs_pose(self) -> bool:
        """Whether a step reads the current pose (the measured one, else PnP's) for the depths of L: not with
        ``depth: fixed`` (the goal's depths) nor ``interaction: desired`` (L(s*, Z*) alone)."""
        return not (self.depth == "fixed" or self.interaction == "desired")

    def _depths(self, measurement: Measurement) -> tuple[np.ndarray, np.ndarray]:
        """The depths Z (n, P) the current L(s, Z) takes, and where they are known (n,)."""
        worlds = measurement.worlds
        if not self.needs_pose:
            return self.goal_depths[worlds], np.ones(len(worlds), dtype=bool)
        camera = self.estimate.camera
        if self.depth == "true":
            pose, known = measured_pose(measurement, camera, self.estimate.target)
        else:
            pose, known = estimate_pose(measurement.pixels, measurement.visible, self.model_points, camera)
        return point_depths(pose, self.model_points), known

    def step(self, measurement: Measurement, camera_twist: np.ndarray) -> Command:
        worlds, seen = measurement.worlds, measurement.visible
        count = seen.sum(axis=1)
        depths, known = self._depths(measurement)
        depths = np.where(known[:, None], depths, 1.0)
        in_front = (np.where(seen, depths, 1.0) > 0.0).all(axis=1)
        s = self.estimate.camera.pixel_to_normalized(measurement.pixels)
        error = np.where(seen[..., None], s - self.goal_normalized[worlds], 0.0).reshape(len(worlds), 2 * seen.shape[1])  # s - s*
        L = self._interaction(np.where(seen[..., None], s, 0.0), np.where(seen, depths, 1.0), worlds)
        L = np.where(np.repeat(seen, 2, axis=1)[..., None], L, 0.0)
        valid = (count >= MIN_FEATURES) & known & in_front
        twist = -self.gains["k"] * least_squares(L, error)[0]  # v = -k L^+ (s - s*)
        return Command.of(
            "twist", twist, valid, visible_features=count, error_norm=np.sqrt((error * error).sum(axis=1))
        )

    def _interaction(self, normalized: np.ndarray, depths: np.ndarray, worlds: np.ndarray) -> np.ndarray:
        if self.interaction == "desired":
            return self.goal_interaction[worlds]
        current = interaction_matrix(normalized, depths)
        return current if self.interaction == "current" else 0.5 * (current + self.goal_interaction[worlds])
