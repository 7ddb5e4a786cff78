"""Random initial and goal poses for sweeps, drawn (seeded) until every feature is in view.

Each candidate takes its random numbers from ``rng`` in a fixed order (distance, lateral x,
lateral y, roll: uniform; tilt axis: two normals; tilt angle: uniform), so a seed gives the same
poses everywhere.
"""
from __future__ import annotations

import math

import numpy as np

from vsim.camera import Camera
from vsim.math.se3 import Pose, rot_z, so3_exp
from vsim.run.scenario import ScenarioError
from vsim.sensing.analytic import view_features
from vsim.targets import Target

MAX_DRAWS = 10_000


class SamplingError(ScenarioError):
    pass


def draw_candidate(spec, camera: Camera, rng: np.random.Generator) -> Pose:
    """A candidate pose: the target at ``distance`` along a ray inside ``lateral_fraction`` of the image
    half-size, tilted by up to ``tilt_deg`` about a random axis in the image plane, rolled by ``roll_deg``
    about the optical axis: R = exp(tilt [k]x) Rz(roll)."""
    u_distance, u_x, u_y, u_roll = rng.random(4)
    distance = spec.distance[0] + (spec.distance[1] - spec.distance[0]) * u_distance
    tan_x, tan_y = (math.tan(angle) for angle in camera.half_fov())
    x = tan_x * spec.lateral_fraction * (2.0 * u_x - 1.0)
    y = tan_y * spec.lateral_fraction * (2.0 * u_y - 1.0)
    roll = math.radians(spec.roll_deg[0] + (spec.roll_deg[1] - spec.roll_deg[0]) * u_roll)
    axis = np.append(rng.normal(size=2), 0.0)
    tilt = math.radians(spec.tilt_deg * rng.random())
    norm = np.linalg.norm(axis)
    unit_axis = np.divide(axis, norm, out=np.zeros(3), where=norm > 0.0)
    scale = distance / math.sqrt(x * x + y * y + 1.0)
    return Pose(so3_exp(tilt * unit_axis) @ rot_z(roll), [x * scale, y * scale, scale])


def in_view(pose: Pose, camera: Camera, target: Target, margin_px: float) -> bool:
    """Every feature in front of the camera, at least ``margin_px`` inside the image, and not hidden by the body."""
    view = view_features(camera, target, pose)
    margins = camera.border_margin(view.pixels)
    return bool(view.in_front.all() and np.all(margins >= margin_px) and view.unoccluded.all())


def sample_pose(spec, camera: Camera, target: Target, rng: np.random.Generator) -> Pose:
    """A pose with every feature visible at least ``spec.margin_px`` inside the image."""
    for _ in range(MAX_DRAWS):
        pose = draw_candidate(spec, camera, rng)
        if in_view(pose, camera, target, spec.margin_px):
            return pose
    raise SamplingError(
        f"random: no pose with every feature in view was found in {MAX_DRAWS} draws; widen distance or lower margin_px"
    )
