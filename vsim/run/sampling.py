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
from vsim.sim import _kernels as kernels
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


def _uniform(low: float, high: float, u: float) -> float:
    """``rng.uniform(low, high)`` from the generator's next ``u = rng.random()``: low + (high - low) u."""
    return low + (high - low) * u


def _draw(spec, tan_half_fov: tuple[float, float], rng: np.random.Generator) -> tuple[tuple, tuple]:
    """A candidate pose as (R row-major, d): the target at ``distance`` along a ray inside
    ``lateral_fraction`` of the image half-size, tilted and rolled."""
    u_distance, u_x, u_y, u_roll = rng.random(4).tolist()  # the numbers of four rng.random() calls, in order
    distance = _uniform(*spec.distance, u_distance)
    x = tan_half_fov[0] * spec.lateral_fraction * _uniform(-1.0, 1.0, u_x)
    y = tan_half_fov[1] * spec.lateral_fraction * _uniform(-1.0, 1.0, u_y)
    scale = distance / math.sqrt(x * x + y * y + 1.0)
    roll = math.radians(_uniform(*spec.roll_deg, u_roll))
    axis_x, axis_y = rng.normal(size=2).tolist()
    tilt = math.radians(_uniform(0.0, spec.tilt_deg, rng.random()))
    return _tilt_then_roll(axis_x, axis_y, tilt, roll), (x * scale, y * scale, scale)


def _min_border_margin(R: tuple, d: tuple, points: list, intrinsics: tuple) -> float:
    """Smallest signed distance (px) of the projected points to the image border; -inf if one is behind."""
    fx, fy, cx, cy, skew, width, height = intrinsics
    r0, r1, r2, r3, r4, r5, r6, r7, r8 = R
    d0, d1, d2 = d
    min_u = min_v = math.inf
    max_u = max_v = -math.inf
    for px, py, pz in points:
        z = r6 * px + r7 * py + r8 * pz + d2
        if not z > _IN_FRONT:
            return -math.inf
        nx = (r0 * px + r1 * py + r2 * pz + d0) / z
        ny = (r3 * px + r4 * py + r5 * pz + d1) / z
        u, v = nx * fx + cx + skew * ny, ny * fy + cy  # Camera.project
        if u < min_u:
            min_u = u
        if u > max_u:
            max_u = u
        if v < min_v:
            min_v = v
        if v > max_v:
            max_v = v
    return min(min_u, width - max_u, min_v, height - max_v)  # width - u is smallest at the largest u


def occlusion_rule(target: Target):
    """``target.unoccluded`` as a function of (R row-major, d) in floats: the rule of its
    :class:`~vsim.targets.OccludingPlanes` at the pinhole c = -R^T d, by the scene's compiled
    :func:`vsim.sim._kernels.unoccluded`."""
    planes = target.occluding_planes
    arguments = (planes.points, planes.normals, planes.offsets, planes.incidence)
    seen = np.empty(target.num_features, dtype=bool)

    def unoccluded(R, d) -> list[bool]:
        pinhole = np.array((
            -(R[0] * d[0] + R[3] * d[1] + R[6] * d[2]),
            -(R[1] * d[0] + R[4] * d[1] + R[7] * d[2]),
            -(R[2] * d[0] + R[5] * d[1] + R[8] * d[2]),
        ))
        kernels.unoccluded(pinhole, *arguments, seen)
        return seen.tolist()

    return unoccluded


class PoseSampler:
    """:func:`sample_pose` for one camera and target, with their constants converted once."""

    def __init__(self, camera: Camera, target: Target):
        self.tan_half_fov = tuple(math.tan(angle) for angle in camera.half_fov())
        self.points = [tuple(point) for point in target.points.tolist()]
        self.intrinsics = tuple(
            float(value)
            for value in (camera.fx, camera.fy, camera.cx, camera.cy, camera.skew, camera.width, camera.height)
        )
        self.unoccluded = occlusion_rule(target)

    def draw(self, spec, rng: np.random.Generator) -> tuple[tuple, tuple]:
        """A pose as (R row-major, d) floats with every feature visible at least ``spec.margin_px`` inside."""
        for _ in range(MAX_DRAWS):
            R, d = _draw(spec, self.tan_half_fov, rng)
            if _min_border_margin(R, d, self.points, self.intrinsics) >= spec.margin_px and all(self.unoccluded(R, d)):
                return R, d
        raise SamplingError(
            "random: no pose with every feature in view was found in "
            f"{MAX_DRAWS} draws; widen distance or lower margin_px"
        )


def sample_pose(spec, camera: Camera, target: Target, rng: np.random.Generator) -> Pose:
    """A pose with every feature visible at least ``spec.margin_px`` inside the image."""
    R, d = PoseSampler(camera, target).draw(spec, rng)
    return Pose(np.reshape(R, (3, 3)), d)
