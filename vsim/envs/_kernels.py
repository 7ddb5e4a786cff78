"""Compiled per-step arithmetic of the Gymnasium env: the frame of one camera state.

:func:`frame_values` computes, in one call, what :class:`vsim.envs.servo_env._Geometry` reads of the
true state at every env step (the scene's pose reading and
:func:`vsim.sensing.analytic.view_features`, plus the reward's error terms); tests/test_envs.py checks
the frames against ``Scene`` and ``view_features`` on random poses.

Compiled with numba on first use and cached on disk (``cache=True``).
"""
from __future__ import annotations

import numba
import numpy as np

from vsim.sim._kernels import quat_to_matrix, target_in_camera, unoccluded

IN_FRONT = 1e-9  # view_features' depth threshold
_IDENTITY, _ORIGIN = np.eye(3), np.zeros(3)  # the target's pose in the world, the env's


def layout(count: int) -> tuple[slice, ...]:
    """Where :func:`frame_values` writes, for ``count`` features: R, d, twist, camera position, normalised
    pixels, the three summaries (goal squares, least depth, least margin), unoccluded flags."""
    sizes = (9, 3, 6, 3, 2 * count, 3, count)
    starts = np.cumsum((0, *sizes)).tolist()
    return tuple(slice(start, stop) for start, stop in zip(starts, starts[1:]))


@numba.njit(cache=True, nogil=True)
def frame_values(
    qpos, qvel, points, goal, constants, cap, plane_points, plane_normals, plane_offsets, incidence, out
):  # pragma: no cover (compiled)
    """The frame of the camera body's free-joint ``qpos`` (x, y, z, qw, qx, qy, qz) and ``qvel``, the target
    at the world origin, into ``out`` as :func:`layout` places it:

    * R (row-major) and d: the target in the camera (R = Rc^T, d = -Rc^T p); the twist (R v_world, w_body);
      the camera position p;
    * normalised pixels (2 u / width - 1, 2 v / height - 1) of every feature, NaN behind the camera
      (depth <= 1e-9); the sum over features of their squared distances to ``goal`` (N, 2), each capped at
      ``cap`` (a feature behind the camera counts ``cap``); the least depth; the least border margin
      min(u, width - u, v, height - v) over the features (-inf when one is behind the camera);
    * 1.0 where the body does not hide the feature (:class:`~vsim.targets.OccludingPlanes`), else 0.0.

    ``constants``: fx, fy, cx, cy, width, height.
    """
    count = points.shape[0]
    camera_rotation = np.empty((3, 3))
    quat_to_matrix(qpos[3:7], camera_rotation)
    target_in_camera(camera_rotation, qpos, _IDENTITY, _ORIGIN, out[0:9].reshape((3, 3)), out[9:12])
    for i in range(3):
        out[12 + i] = camera_rotation[0, i] * qvel[0] + camera_rotation[1, i] * qvel[1] + camera_rotation[2, i] * qvel[2]
        out[15 + i] = qvel[3 + i]
        out[18 + i] = qpos[i]
    fx, fy, cx, cy, width, height = constants[0], constants[1], constants[2], constants[3], constants[4], constants[5]
    half_w, half_h = 0.5 * width, 0.5 * height
    base = 21
    squares = 0.0
    min_depth = min_u = min_v = np.inf
    max_u = max_v = -np.inf
    behind = False
    for k in range(count):
        x, y, z = points[k, 0], points[k, 1], points[k, 2]
        depth = out[6] * x + out[7] * y + out[8] * z + out[11]
        min_depth = min(min_depth, depth)
        if depth > IN_FRONT:
            u = fx * ((out[0] * x + out[1] * y + out[2] * z + out[9]) / depth) + cx
            v = fy * ((out[3] * x + out[4] * y + out[5] * z + out[10]) / depth) + cy
            min_u, max_u, min_v, max_v = min(min_u, u), max(max_u, u), min(min_v, v), max(max_v, v)
            nu, nv = u / half_w - 1.0, v / half_h - 1.0
            du, dv = nu - goal[k, 0], nv - goal[k, 1]
            square = du * du + dv * dv
            squares += square if square <= cap else cap
        else:
            nu = nv = np.nan
            squares += cap
            behind = True
        out[base + 2 * k], out[base + 2 * k + 1] = nu, nv
    base += 2 * count
    out[base], out[base + 1] = squares, min_depth
    out[base + 2] = -np.inf if behind else min(min_u, width - max_u, min_v, height - max_v)
    # the camera position is the pinhole in the body frame: the target frame is the world frame
    unoccluded(qpos[:3], plane_points, plane_normals, plane_offsets, incidence, out[base + 3 : base + 3 + count])
