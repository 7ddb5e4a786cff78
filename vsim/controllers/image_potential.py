"""Paper 000's image-based baselines: the potentials (9) and (10), as gradient laws.

Both work in normalized image coordinates s (pixels through the controller's
camera estimate), per row (n, P, 2). A potential V(s) changes along a camera twist xi as
dV/dt = grad_s V . L xi, so its gradient w.r.t. the twist is g = L^T grad_s V, with
L the stacked point interaction matrix (:func:`vsim.math.projection.interaction_matrix`). Gains:

* ``metric='chart'`` (default): the same plant as ``nf_polyhedron``, qdot = -k D_q V
  in the chart q of :mod:`vsim.math.face_chart`, i.e. xi = -k M M^T g (as in the
  paper's Fig. 2, where the three potentials drive the same gradient system);
  ``metric='twist'``: xi = -k g.
* ``law='damped'``: F = -k M^-T D_q V - B xi = -k g - B xi (either metric; the chart
  metric's D_q V = M^T g pulls back to g), B = diag(b I3, b_angular I3).
* ``depth``: the depths in L, ``'pose'`` from the pose estimate (the sensor's pose,
  else PnP) or ``'fixed'``, each feature's goal depth.
* ``features``: ``'measured'`` pixels (the law stops, valid False, as soon as one
  feature is missing) or ``'reprojected'``: the target model projected with the pose
  estimate, which lets the law run on through self-occlusion and FOV exits, as the
  paper's simulations (Figs. 2, 5) do.

Eq. (10)'s denominator is divided by its goal value so that k has the same scale
for both potentials (a constant factor).

A row is invalid (zero command) where the pose it needs is unknown, a measured feature is
missing, a depth is <= 0 or a determinant of eq. (10) vanishes. Info per row: ``potential``
(V, NaN where not valid) and, where the law uses a pose, ``facing`` (T . r3 > 0; NaN without a pose).
"""
from __future__ import annotations

from abc import abstractmethod
from itertools import combinations

import numpy as np

from vsim.controllers.base import LAWS, Command, Controller, Estimate, register
from vsim.controllers.nf_polyhedron import face_chart
from vsim.math.projection import interaction_matrix, normalized_projection, point_depths
from vsim.math.se3 import Pose
from vsim.measurement import Measurement
from vsim.vision.pnp import measured_pose


def image_error_potential(normalized: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (9): sum_i ||s_i - s_i*||^2 (...) and its gradient 2 (s - s*) (..., P, 2) w.r.t. s (..., P, 2)."""
    error = normalized - goal
    return np.sum(error * error, axis=(-2, -1)), 2.0 * error


class Triangles:
    """The index sets of eq. (10)'s triples and their determinants det [[y_i, y_j, y_k], [1, 1, 1]]."""

    def __init__(self, count: int):
        self.triples = np.array(list(combinations(range(count), 3)))  # S: all triples
        self.next = self.triples[:, [1, 2, 0]]
        self.after_next = self.triples[:, [2, 0, 1]]
        # incidence[p, 3 t + c] = 1 where point p is corner c of triple t: scatters per-corner terms.
        self.incidence = np.zeros((count, self.triples.size))
        self.incidence[self.triples.ravel(), np.arange(self.triples.size)] = 1.0

    def determinants(self, normalized: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Determinant per triple (..., T) of points (..., P, 2) and its gradient (..., T, 3, 2) w.r.t. the
        triple's corners."""
        x, y = normalized[..., 0], normalized[..., 1]
        # Cofactor expansion: det = x_i (y_j - y_k) + x_j (y_k - y_i) + x_k (y_i - y_j).
        d_x = y[..., self.next] - y[..., self.after_next]
        d_y = x[..., self.after_next] - x[..., self.next]
        det = np.sum(x[..., self.triples] * d_x, axis=-1)
        return det, np.stack([d_x, d_y], axis=-1)

    def scatter(self, per_corner: np.ndarray) -> np.ndarray:
        """Sum (..., T, 3, 2) per-corner terms onto the (..., P, 2) points."""
        flat = per_corner.reshape(per_corner.shape[:-3] + (self.triples.size, 2))
        return np.einsum("pk,...kc->...pc", self.incidence, flat)


def obstacle_potential(
    normalized: np.ndarray, goal: np.ndarray, triangles: Triangles, goal_denominator
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (10) times the goal denominator D*: V = E(s) D* / D, D = prod_t |det_t|^(1/2), and its gradient.

    grad V = (D* / D) grad E - V grad log D, grad log D = sum_t grad det_t / (2 det_t). Where a
    determinant vanishes: V infinite, gradient NaN.
    """
    error_value, error_gradient = image_error_potential(normalized, goal)
    det, det_gradient = triangles.determinants(normalized)
    degenerate = np.any(det == 0.0, axis=-1)
    det = np.where(det == 0.0, 1.0, det)
    log_gradient = triangles.scatter(0.5 * det_gradient / det[..., None, None])
    scale = goal_denominator / np.prod(np.sqrt(np.abs(det)), axis=-1)
    value = scale * error_value
    gradient = scale[..., None, None] * error_gradient - value[..., None, None] * log_gradient
    return np.where(degenerate, np.inf, value), np.where(degenerate[..., None, None], np.nan, gradient)


def twist_gradient(normalized: np.ndarray, depths: np.ndarray, feature_gradient: np.ndarray) -> np.ndarray:
    """g = L(s, Z)^T grad_s V (..., 6): dV/dt = grad_s V . ds/dt = grad_s V . L xi = g . xi."""
    L = interaction_matrix(normalized, depths)
    return np.einsum("...ki,...k->...i", L, feature_gradient.reshape(feature_gradient.shape[:-2] + (L.shape[-2],)))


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
    }

    METRICS = ("chart", "twist")
    DEPTHS = ("pose", "fixed")
    FEATURES = ("measured", "reprojected")

    def __init__(self, goal: Measurement, estimate: Estimate, gains: dict | None = None):
        super().__init__(goal, estimate, gains)
        self.law = self.choice("law", LAWS)
        self.output = "wrench" if self.law == "damped" else "twist"
        self.metric = self.choice("metric", self.METRICS)
        self.depth = self.choice("depth", self.DEPTHS)
        self.features = self.choice("features", self.FEATURES)
        self.positive("k")
        self.chart = face_chart(self)
        self.model_points = estimate.target.points
        self.goal_in_camera = self.goal_pose()
        self.goal_normalized = self._goal_features(goal)  # s* (N, P, 2)
        self.goal_depths = point_depths(self.goal_in_camera, self.model_points)  # Z* (N, P)
        self.damping = self.twist_damping()
        chart_metric = self.metric == "chart" and self.law == "kinematic"
        self.needs_pose = chart_metric or self.depth == "pose" or self.features == "reprojected"

    def _goal_features(self, goal: Measurement) -> np.ndarray:
        """s*, from the same source as s: the goal pixels, or the model reprojected at the goal pose."""
        if self.features == "reprojected":
            return self._project(self.goal_in_camera)
        self.require_all_visible_goal()
        return self.estimate.camera.pixel_to_normalized(goal.pixels)

    def _project(self, pose: Pose) -> np.ndarray:
        return normalized_projection(pose.apply(self.model_points))

    @abstractmethod
    def potential(self, normalized: np.ndarray, worlds=None) -> tuple[np.ndarray, np.ndarray]:
        """The potential (n,) of the normalized features (n, P, 2) of rows ``worlds`` and its gradient
        (n, P, 2) w.r.t. them (without ``worlds``: one row per goal)."""

    def _features(self, measurement: Measurement, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """s (n, P, 2) and where it is complete (n,); the goal's s* in incomplete rows."""
        if self.features == "reprojected":
            return self._project(pose), np.ones(len(measurement), dtype=bool)
        seen = measurement.all_visible
        s = self.estimate.camera.pixel_to_normalized(measurement.pixels)
        return np.where(seen[:, None, None], s, self.goal_normalized[measurement.worlds]), seen

    def _command(self, g: np.ndarray, pose: Pose, camera_twist: np.ndarray) -> np.ndarray:
        k = self.gains["k"]
        if self.law == "damped":
            return -k * g - self.damping * camera_twist
        if self.metric == "twist":
            return -k * g
        M = self.chart.twist_jacobian(self.chart.to_coords(pose))
        qdot = np.einsum("nji,nj->ni", M, -k * g)  # qdot = -k D_q V, D_q V = M^T g
        return np.einsum("nij,nj->ni", M, qdot)

    def step(self, measurement: Measurement, camera_twist: np.ndarray) -> Command:
        worlds = measurement.worlds
        goal = self.goal_in_camera[worlds]
        if self.needs_pose:
            pose, known = measured_pose(measurement, self.estimate.camera, self.estimate.target)
            pose = pose.where(known, goal)
        else:
            pose, known = goal, np.ones(len(worlds), dtype=bool)
        s, complete = self._features(measurement, pose)
        depths = point_depths(pose, self.model_points) if self.depth == "pose" else self.goal_depths[worlds]
        in_front = np.all(depths > 0.0, axis=-1)
        value, feature_gradient = self.potential(s, worlds)
        finite = np.isfinite(value)
        g = twist_gradient(s, np.where(in_front[:, None], depths, 1.0), feature_gradient)  # g = L^T grad_s V
        valid = known & complete & in_front & finite
        info = {"potential": np.where(valid, value, np.nan)}
        if self.needs_pose:
            info["facing"] = np.where(known, self.chart.facing(pose), np.nan)
        return Command.of(self.output, self._command(g, pose, camera_twist), valid, **info)


@register
class ImagePotential(_ImagePotentialController):
    name = "image_potential"
    description = "paper 000 eq. (9): gradient law on sum_i ||y_i - y_i*||^2 (baseline of Figs. 2b, 5)"

    def potential(self, normalized: np.ndarray, worlds=None) -> tuple[np.ndarray, np.ndarray]:
        goal = self.goal_normalized if worlds is None else self.goal_normalized[worlds]
        return image_error_potential(normalized, goal)


@register
class ImagePotentialObstacle(_ImagePotentialController):
    name = "image_potential_obstacle"
    description = "paper 000 eq. (10): eq. (9) over the product of triangle determinants (Fig. 2c)"

    def __init__(self, goal: Measurement, estimate: Estimate, gains: dict | None = None):
        super().__init__(goal, estimate, gains)
        self.triangles = Triangles(len(self.model_points))  # the paper's four triples for P = 4
        det, _ = self.triangles.determinants(self.goal_normalized)
        self.goal_denominator = np.prod(np.sqrt(np.abs(det)), axis=-1)  # D* (N,)

    def potential(self, normalized: np.ndarray, worlds=None) -> tuple[np.ndarray, np.ndarray]:
        if worlds is None:
            return obstacle_potential(normalized, self.goal_normalized, self.triangles, self.goal_denominator)
        return obstacle_potential(
            normalized, self.goal_normalized[worlds], self.triangles, self.goal_denominator[worlds]
        )
