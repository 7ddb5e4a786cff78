"""Random initial and goal poses for sweeps, drawn (seeded) until every feature is in view.

A candidate is computed and tested in plain Python floats: numpy's per-call overhead on
3-vectors was most of the cost of an episode's reset in the Gymnasium env. Each
candidate takes its random numbers from ``rng`` in a fixed order (distance, lateral x,
lateral y, roll: uniform; tilt axis: two normals; tilt angle: uniform), so a seed gives
the same poses (the same draws as the former numpy version, equal to it within 1e-15).
"""
from __future__ import annotations

import math

import numpy as np

from vsim.camera import Camera
from vsim.math.se3 import Pose
from vsim.run.scenario import ScenarioError
from vsim.targets import Target

MAX_DRAWS = 10_000
_IN_FRONT = 1e-9  # view_features' depth threshold


class SamplingError(ScenarioError):
    pass


def _tilt_then_roll(axis_x: float, axis_y: float, tilt: float, roll: float) -> tuple[float, ...]:
    """Row-major R = exp(tilt [k]x) rot_z(roll), k = (axis_x, axis_y, 0) / |.| (Rodrigues, in floats)."""
    norm = math.hypot(axis_x, axis_y)
    if norm > 0.0:
        kx, ky = axis_x / norm, axis_y / norm
        s, c1 = math.sin(tilt), 1.0 - math.cos(tilt)
        tilt_rows = (
            (1.0 + c1 * (kx * kx - 1.0), c1 * kx * ky, s * ky),
            (c1 * kx * ky, 1.0 + c1 * (ky * ky - 1.0), -s * kx),
            (-s * ky, s * kx, 1.0 - c1),
        )
    else:
        tilt_rows = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    cos_roll, sin_roll = math.cos(roll), math.sin(roll)
    rows = []
    for a, b, z in tilt_rows:
        rows += (a * cos_roll + b * sin_roll, b * cos_roll - a * sin_roll, z)
    return tuple(rows)


def _uniform(rng: np.random.Generator, low: float, high: float) -> float:
    """``rng.uniform(low, high)`` (the same number: low + (high - low) u), without its per-call overhead."""
    return low + (high - low) * rng.random()


def _draw(spec, tan_half_fov: tuple[float, float], rng: np.random.Generator) -> tuple[tuple, tuple]:
    """A candidate pose as (R row-major, d): the target at ``distance`` along a ray inside
    ``lateral_fraction`` of the image half-size, tilted and rolled."""
    distance = _uniform(rng, *spec.distance)
    x = tan_half_fov[0] * spec.lateral_fraction * _uniform(rng, -1.0, 1.0)
    y = tan_half_fov[1] * spec.lateral_fraction * _uniform(rng, -1.0, 1.0)
    scale = distance / math.sqrt(x * x + y * y + 1.0)
    roll = math.radians(_uniform(rng, *spec.roll_deg))
    axis_x, axis_y = rng.normal(size=2).tolist()
    tilt = math.radians(_uniform(rng, 0.0, spec.tilt_deg))
    return _tilt_then_roll(axis_x, axis_y, tilt, roll), (x * scale, y * scale, scale)


def _min_border_margin(R: tuple, d: tuple, points: list, intrinsics: tuple) -> float:
    """Smallest signed distance (px) of the projected points to the image border; -inf if one is behind."""
    fx, fy, cx, cy, skew, width, height = intrinsics
    margin = math.inf
    for px, py, pz in points:
        z = R[6] * px + R[7] * py + R[8] * pz + d[2]
        if not z > _IN_FRONT:
            return -math.inf
        nx = (R[0] * px + R[1] * py + R[2] * pz + d[0]) / z
        ny = (R[3] * px + R[4] * py + R[5] * pz + d[1]) / z
        u, v = nx * fx + cx + skew * ny, ny * fy + cy  # Camera.project
        margin = min(margin, u, width - u, v, height - v)
    return margin


def sample_pose(spec, camera: Camera, target: Target, rng: np.random.Generator) -> Pose:
    """A pose with every feature visible at least ``spec.margin_px`` inside the image."""
    tan_half_fov = tuple(math.tan(angle) for angle in camera.half_fov())
    points = [tuple(point) for point in target.points.tolist()]
    intrinsics = tuple(
        float(value) for value in (camera.fx, camera.fy, camera.cx, camera.cy, camera.skew, camera.width, camera.height)
    )
    for _ in range(MAX_DRAWS):
        R, d = _draw(spec, tan_half_fov, rng)
        if _min_border_margin(R, d, points, intrinsics) >= spec.margin_px:
            pose = Pose(np.reshape(R, (3, 3)), d)
            if target.unoccluded(pose).all():
                return pose
    raise SamplingError(
        "random: no pose with every feature in view was found in "
        f"{MAX_DRAWS} draws; widen distance or lower margin_px"
    )
