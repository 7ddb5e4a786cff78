"""Projections of points in the camera frame (x right, y down, z forward)."""
from __future__ import annotations

import numpy as np


def spherical_projection(points: np.ndarray) -> np.ndarray:
    """Panoramic projection pi(p) = p / ||p|| of paper 001 eq. (1), row-wise."""
    points = np.asarray(points, dtype=float)
    return points / np.linalg.norm(points, axis=-1, keepdims=True)


def spherical_projection_jacobian(point: np.ndarray) -> np.ndarray:
    """T_p pi = (I - pi pi^T) / ||p||, paper 001 eq. (3)."""
    point = np.asarray(point, dtype=float)
    norm = np.linalg.norm(point)
    direction = point / norm
    return (np.eye(3) - np.outer(direction, direction)) / norm


def normalized_projection(points: np.ndarray) -> np.ndarray:
    """Perspective projection onto the plane z = 1: (x/z, y/z), row-wise."""
    points = np.asarray(points, dtype=float)
    return points[..., :2] / points[..., 2:3]


def point_interaction_matrix(x: float, y: float, depth: float) -> np.ndarray:
    """2x6 interaction matrix of a normalized image point for a camera twist (v, w).

    d(x, y)/dt = L @ (v, w) when the camera moves with body twist (v, w) and the
    point is fixed in the world (Chaumette & Hutchinson 2006, eq. 11).
    """
    inv_z = 1.0 / depth
    return np.array(
        [
            [-inv_z, 0.0, x * inv_z, x * y, -(1.0 + x * x), y],
            [0.0, -inv_z, y * inv_z, 1.0 + y * y, -x * y, -x],
        ]
    )
