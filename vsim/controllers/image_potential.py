"""Paper 000's image-based baselines: the potentials (9) and (10), as gradient laws.

Both work in normalized image coordinates s (pixels through the controller's
camera estimate). A potential V(s) changes along a camera twist xi as
dV/dt = grad_s V . L xi, so its gradient w.r.t. the twist is g = L^T grad_s V, with
L the stacked point interaction matrix. Gains:

* ``metric='chart'`` (default): the same plant as ``nf_polyhedron``, qdot = -k D_q V
  in the chart q of :mod:`vsim.math.face_chart`, i.e. xi = -k M M^T g (as in the
  paper's Fig. 2, where the three potentials drive the same gradient system);
  ``metric='twist'``: xi = -k g.
* ``law='damped'``: F = -k M^-T D_q V - B xi = -k g - B xi (either metric; the chart
  metric's D_q V = M^T g pulls back to g), B = diag(b I3, b_angular I3).
* ``depth``: the depths in L, ``'pose'`` from the pose estimate (the sensor's pose,
  else PnP) or ``'fixed'``, each feature's goal depth.
* ``features``: ``'measured'`` pixels (the law stops, valid = 0, as soon as one
  feature is missing) or ``'reprojected'``: the target model projected with the pose
  estimate, which lets the law run on through self-occlusion and FOV exits, as the
  paper's simulations (Figs. 2, 5) do.

Eq. (10)'s denominator is divided by its goal value so that k has the same scale
for both potentials (a constant factor).
"""
from __future__ import annotations

import math
from abc import abstractmethod
from itertools import combinations

import numpy as np

from vsim.controllers import _face_kernels as kernels
from vsim.controllers import _kernels as point_kernels
from vsim.controllers.base import Command, Controller, ControllerError, Estimate, register
from vsim.controllers.ibvs import (
    LAWS,
    PixelNormalizer,
    gain_choice,
    goal_pose,
    invalid_command,
    point_depths,
    twist_damping,
)
from vsim.controllers.nf_polyhedron import face_chart
from vsim.math.se3 import Pose
from vsim.measurement import Measurement
from vsim.vision.pnp import measured_pose


def image_error_potential(normalized: np.ndarray, goal: np.ndarray) -> tuple[float, np.ndarray]:
    """Eq. (9): sum_i ||s_i - s_i*||^2 and its gradient (N, 2) w.r.t. s."""
    error = normalized - goal
    return float((error * error).sum()), 2.0 * error


class Triangles:
    """The index sets of eq. (10)'s triples and their determinants det [[y_i, y_j, y_k], [1, 1, 1]]."""

    def __init__(self, count: int):
        self.triples = np.array(list(combinations(range(count), 3)))  # S: all triples
        self.corners = [tuple(triple) for triple in self.triples.tolist()]  # the same, as Python ints
        self.next = self.triples[:, [1, 2, 0]]
        self.after_next = self.triples[:, [2, 0, 1]]
        # incidence[n, 3 t + c] = 1 where point n is corner c of triple t: scatters per-corner terms.
        self.incidence = np.zeros((count, self.triples.size))
        self.incidence[self.triples.ravel(), np.arange(self.triples.size)] = 1.0

    def determinants(self, normalized: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Determinant per triple (T,) and its gradient (T, 3, 2) w.r.t. the triple's corners."""
        x, y = normalized[:, 0], normalized[:, 1]
        # Cofactor expansion: det = x_i (y_j - y_k) + x_j (y_k - y_i) + x_k (y_i - y_j).
        d_x = y[self.next] - y[self.after_next]
        d_y = x[self.after_next] - x[self.next]
        det = np.sum(x[self.triples] * d_x, axis=1)
        return det, np.stack([d_x, d_y], axis=-1)

    def scatter(self, per_corner: np.ndarray) -> np.ndarray:
        """Sum (T, 3, 2) per-corner terms onto the (N, 2) points."""
        return self.incidence @ per_corner.reshape(-1, 2)


def obstacle_potential(
    normalized: np.ndarray, goal: np.ndarray, triangles: Triangles, goal_denominator: float
) -> tuple[float, np.ndarray]:
    """Eq. (10) times the goal denominator: E(s) D* / prod_t |det_t|^(1/2), and its gradient.

    The determinants and grad log D = sum_t grad det_t / (2 det_t) are summed in plain floats
    (the arithmetic of :meth:`Triangles.determinants`): a few triples are too few for numpy.
    """
    error_value, error_gradient = image_error_potential(normalized, goal)
    points = normalized.tolist()
    log_gradient = [[0.0, 0.0] for _ in points]
    denominator = 1.0
    for corners in triangles.corners:
        (xi, yi), (xj, yj), (xk, yk) = (points[c] for c in corners)
        d_x = (yj - yk, yk - yi, yi - yj)  # d det / d x_c; d det / d y_c below
        d_y = (xk - xj, xi - xk, xj - xi)
        det = xi * d_x[0] + xj * d_x[1] + xk * d_x[2]
        if det == 0.0:
            return math.inf, np.full_like(normalized, np.nan)
        denominator *= math.sqrt(abs(det))
        for c, gx, gy in zip(corners, d_x, d_y):
            log_gradient[c][0] += 0.5 * gx / det
            log_gradient[c][1] += 0.5 * gy / det
    scale = goal_denominator / denominator
    value = scale * error_value
    return value, scale * error_gradient - value * np.array(log_gradient)


class _ImagePotentialController(Controller):
    """Shared machinery; subclasses give the potential of the normalized features."""

    targets = ("polyhedron_face",)
    default_gains = {
        "k": 1.0,
        "b": 2.0,
        "b_angular": 0.6,
        "law": "kinematic",
        "metric": "chart",
        "depth": "pose",
        "features": "measured",
        "rotation_reference": "line_of_sight",
        "apex_margin": 1.0,
        "q1_scale": 1.0,
    }

    METRICS = ("chart", "twist")
    DEPTHS = ("pose", "fixed")
    FEATURES = ("measured", "reprojected")

    def __init__(self, goal: Measurement, estimate: Estimate, gains: dict | None = None):
        super().__init__(goal, estimate, gains)
        self.law = gain_choice(self.name, self.gains, "law", LAWS)
        self.output = "wrench" if self.law == "damped" else "twist"
        self.metric = gain_choice(self.name, self.gains, "metric", self.METRICS)
        self.depth = gain_choice(self.name, self.gains, "depth", self.DEPTHS)
        self.features = gain_choice(self.name, self.gains, "features", self.FEATURES)
        self.chart = face_chart(self.name, estimate, self.gains)
        self._chart = kernels.chart_parameters(self.chart)
        self.model_points = estimate.target.points
        self.normalize = PixelNormalizer(estimate.camera)
        goal_in_camera = goal_pose(self.name, goal, estimate)
        self.goal_normalized = self._goal_features(goal, goal_in_camera)
        self.goal_depths = point_depths(goal_in_camera, self.model_points)
        self.damping = twist_damping(self.gains)
        chart_metric = self.metric == "chart" and self.law == "kinematic"
        self._triples = np.zeros((0, 3), dtype=np.int64)  # eq. (9); eq. (10)'s subclass sets them
        self._goal_denominator = 1.0
        self.needs_pose = chart_metric or self.depth == "pose" or self.features == "reprojected"

    def _goal_features(self, goal: Measurement, goal_in_camera: Pose) -> np.ndarray:
        """s*, from the same source as s: the goal pixels, or the model reprojected at the goal pose."""
        if self.features == "reprojected":
            return self._project(goal_in_camera)
        if not goal.all_visible:
            raise ControllerError(f"controller '{self.name}': every feature must be visible in the goal")
        return self.normalize(goal.pixels)

    def _project(self, pose: Pose) -> np.ndarray:
        points = pose.apply(self.model_points)
        return points[:, :2] / points[:, 2:3]

    @abstractmethod
    def potential(self, normalized: np.ndarray) -> tuple[float, np.ndarray]:
        """The potential of the normalized features (N, 2) and its gradient w.r.t. them: the readable
        reference of what :meth:`step` computes in one compiled call (``_kernels.potential_twist_gradient``)."""

    def _features(self, measurement: Measurement, pose: Pose | None) -> np.ndarray | None:
        if self.features == "reprojected":
            return self._project(pose)
        if not measurement.all_visible:
            return None
        return self.normalize(measurement.pixels)

    def _command(self, gradient: np.ndarray, pose: Pose | None, camera_twist: np.ndarray) -> np.ndarray:
        k = self.gains["k"]
        if self.law == "damped":
            return -k * gradient - self.damping * camera_twist
        if self.metric == "twist":
            return -k * gradient
        return kernels.chart_metric_twist(pose.R, pose.d, self._chart, gradient, float(k))  # qdot = -k D_q V, D_q V = M^T g

    def step(self, measurement: Measurement, camera_twist: np.ndarray) -> Command:
        pose = measured_pose(measurement, self.estimate.camera, self.model_points) if self.needs_pose else None
        if self.needs_pose and pose is None:
            return invalid_command(self.output)
        normalized = self._features(measurement, pose)
        if normalized is None:
            return invalid_command(self.output)
        depths = point_depths(pose, self.model_points) if self.depth == "pose" else self.goal_depths
        if (depths <= 0.0).any():
            return invalid_command(self.output)
        value, gradient = point_kernels.potential_twist_gradient(  # V and g = L^T grad_s V
            normalized, depths, self.goal_normalized, self._triples, self._goal_denominator
        )
        if not math.isfinite(value):
            return invalid_command(self.output)
        command = self._command(gradient, pose, np.asarray(camera_twist, dtype=float))
        info = {"valid": 1.0, "potential": value}
        if pose is not None:
            info["facing"] = float(self.chart.facing(pose))
        return Command(self.output, command, info)


@register
class ImagePotential(_ImagePotentialController):
    name = "image_potential"
    description = "paper 000 eq. (9): gradient law on sum_i ||y_i - y_i*||^2 (baseline of Figs. 2b, 5)"

    def potential(self, normalized: np.ndarray) -> tuple[float, np.ndarray]:
        return image_error_potential(normalized, self.goal_normalized)


@register
class ImagePotentialObstacle(_ImagePotentialController):
    name = "image_potential_obstacle"
    description = "paper 000 eq. (10): eq. (9) over the product of triangle determinants (Fig. 2c)"

    def __init__(self, goal: Measurement, estimate: Estimate, gains: dict | None = None):
        super().__init__(goal, estimate, gains)
        self.triangles = Triangles(len(self.model_points))  # the paper's four triples for N = 4
        det, _ = self.triangles.determinants(self.goal_normalized)
        self.goal_denominator = float(np.prod(np.sqrt(np.abs(det))))
        self._triples = np.ascontiguousarray(self.triangles.triples, dtype=np.int64)
        self._goal_denominator = self.goal_denominator

    def potential(self, normalized: np.ndarray) -> tuple[float, np.ndarray]:
        return obstacle_potential(normalized, self.goal_normalized, self.triangles, self.goal_denominator)
