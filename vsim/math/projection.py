"""Projections of points in the camera frame (x right, y down, z forward), and the point interaction matrix.

Points are the last axis of arrays of any leading shape: (..., 3).
"""
from __future__ import annotations

import numpy as np


def normalized_projection(points: np.ndarray) -> np.ndarray:
    """Perspective projection onto the plane z = 1: (x/z, y/z)."""
    points = np.asarray(points, dtype=float)
    return points[..., :2] / points[..., 2:3]


def point_depths(pose, model_points: np.ndarray) -> np.ndarray:
    """Depths (n, P), z in the camera frame, of the model points (P, 3) under poses (n,) (a ``Pose``)."""
    return np.einsum("nj,pj->np", pose.R[:, 2], model_points) + pose.d[:, 2:3]


def point_interaction_matrix(normalized: np.ndarray, depths: np.ndarray) -> np.ndarray:
    """The 2x6 interaction matrices (..., 2, 6) of normalized image points (..., 2) at depths (...).

    d(x, y)/dt = L @ (v, w) when the camera moves with body twist (v, w) and the
    point is fixed in the world (Chaumette & Hutchinson 2006, eq. 11):

        L = [[-1/Z,    0, x/Z,     x y, -(1 + x^2),  y],
             [   0, -1/Z, y/Z, 1 + y^2,       -x y, -x]]
    """
    xy = np.asarray(normalized, dtype=float)
    x, y = xy[..., 0], xy[..., 1]
    inv_z = 1.0 / np.asarray(depths, dtype=float)
    L = np.zeros(np.broadcast_shapes(x.shape, inv_z.shape) + (2, 6))
    L[..., 0, 0] = L[..., 1, 1] = -inv_z
    L[..., 0, 2], L[..., 1, 2] = x * inv_z, y * inv_z
    L[..., 0, 3], L[..., 1, 3] = x * y, 1.0 + y * y
    L[..., 0, 4], L[..., 1, 4] = -(1.0 + x * x), -x * y
    L[..., 0, 5], L[..., 1, 5] = y, -x
    return L


def interaction_matrix(normalized: np.ndarray, depths: np.ndarray) -> np.ndarray:
    """The stacked interaction matrix (..., 2P, 6) of P points (..., P, 2) at depths (..., P), rows (x0, y0, x1, ...)."""
    L = point_interaction_matrix(normalized, depths)
    return L.reshape(L.shape[:-3] + (2 * L.shape[-3], 6))
