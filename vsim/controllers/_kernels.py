"""Compiled per-step arithmetic of the point-feature controllers.

:func:`point_system` forms, in one call, what IBVS's step did with a dozen numpy
calls on a few points: the normalized coordinates of the seen features, their
error to the goal, their depths under a pose, and the stacked interaction matrix.
tests/test_face_controllers.py checks it against :func:`vsim.math.projection.point_interaction_matrix`
and the camera's own normalization.

Compiled with numba on first use and cached on disk (``cache=True``).
"""
from __future__ import annotations

import math

import numba
import numpy as np

from vsim._linalg import least_squares


@numba.njit(cache=True, nogil=True)
def point_system(
    pixels, visible, goal_normalized, model_points, depth_row, depth_offset, principal, normalizer
):  # pragma: no cover (compiled)
    """The point-feature IBVS system of the M features where ``visible``, in feature order.

    ``pixels`` (N, 2) measured; ``goal_normalized`` (N, 2); feature depths Z_i = model_points[i] .
    ``depth_row`` + ``depth_offset`` (the third row of a pose's R and d); pixel (u, v) -> normalized
    (x, y) = ((u, v) - ``principal``) @ ``normalizer`` (the transposed inverse of [[fx, skew], [0, fy]]).
    Returns the seen count M, the least seen depth (inf when M = 0), the error s - s* as a (2M, 1)
    column (x_0, y_0, x_1, ...), its norm, and L(s, Z) (2M, 6), Chaumette & Hutchinson's point
    interaction matrices stacked in the same order.
    """
    count = 0
    for i in range(visible.shape[0]):
        if visible[i]:
            count += 1
    error = np.empty((2 * count, 1))
    interaction = np.empty((2 * count, 6))
    least_depth = np.inf
    squares = 0.0
    row = 0
    for i in range(visible.shape[0]):
        if not visible[i]:
            continue
        du, dv = pixels[i, 0] - principal[0], pixels[i, 1] - principal[1]
        x = du * normalizer[0, 0] + dv * normalizer[1, 0]
        y = du * normalizer[0, 1] + dv * normalizer[1, 1]
        depth = (
            model_points[i, 0] * depth_row[0] + model_points[i, 1] * depth_row[1] + model_points[i, 2] * depth_row[2]
            + depth_offset
        )
        least_depth = min(least_depth, depth)
        ex, ey = x - goal_normalized[i, 0], y - goal_normalized[i, 1]
        error[row, 0], error[row + 1, 0] = ex, ey
        squares += ex * ex + ey * ey
        inv_z = 1.0 / depth
        xy = x * y
        interaction[row, 0], interaction[row, 1], interaction[row, 2] = -inv_z, 0.0, x * inv_z
        interaction[row, 3], interaction[row, 4], interaction[row, 5] = xy, -(1.0 + x * x), y
        interaction[row + 1, 0], interaction[row + 1, 1], interaction[row + 1, 2] = 0.0, -inv_z, y * inv_z
        interaction[row + 1, 3], interaction[row + 1, 4], interaction[row + 1, 5] = 1.0 + y * y, -xy, -x
        row += 2
    return count, least_depth, error, math.sqrt(squares), interaction


CURRENT, DESIRED, MEAN = range(3)  # ibvs_twist's interaction modes: L(s, Z), L(s*, Z*), their mean
@numba.njit(cache=True, nogil=True)
def ibvs_system(
    pixels, visible, goal_normalized, model_points, depth_row, depth_offset, principal, normalizer,
    goal_interaction, mode,
):  # pragma: no cover (compiled)
    """:func:`point_system` with the L that IBVS uses: the current L(s, Z) (``mode`` CURRENT), the seen
    features' rows of ``goal_interaction`` (DESIRED) or their mean (MEAN). Returns what point_system does."""
    count, least_depth, error, error_norm, interaction = point_system(
        pixels, visible, goal_normalized, model_points, depth_row, depth_offset, principal, normalizer
    )
    if mode != CURRENT:
        row = 0
        for i in range(visible.shape[0]):
            if not visible[i]:
                continue
            for axis in range(2):
                for j in range(6):
                    goal = goal_interaction[2 * i + axis, j]
                    interaction[row, j] = goal if mode == DESIRED else 0.5 * (interaction[row, j] + goal)
                row += 1
    return count, least_depth, error, error_norm, interaction


@numba.njit(cache=True, nogil=True)
def ibvs_twist(
    pixels, visible, goal_normalized, model_points, depth_row, depth_offset, principal, normalizer,
    goal_interaction, mode, gain,
):  # pragma: no cover (compiled)
    """IBVS v = -gain L^+ (s - s*) of the seen features (Chaumette & Hutchinson 2006), L as
    :func:`ibvs_system` chooses it. Returns the seen count, the least seen depth, |s - s*|, whether
    :func:`least_squares` solved it, and v (6,) (zero where it did not: the caller solves by SVD)."""
    count, least_depth, error, error_norm, interaction = ibvs_system(
        pixels, visible, goal_normalized, model_points, depth_row, depth_offset, principal, normalizer,
        goal_interaction, mode,
    )
    twist = np.zeros(6)
    solved = least_squares(interaction, error, twist)
    if solved:
        for j in range(6):
            twist[j] = -gain * twist[j]
    return count, least_depth, error_norm, solved, twist
