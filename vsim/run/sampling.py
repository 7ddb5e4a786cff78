"""Random initial and goal poses for sweeps, drawn (seeded) until every feature is in view."""
from __future__ import annotations

import numpy as np

from vsim.camera import Camera
from vsim.math.se3 import Pose, axis_angle_to_matrix, rot_z
from vsim.run.scenario import ScenarioError
from vsim.sensing.analytic import view_features
from vsim.targets import Target

MAX_DRAWS = 10_000


class SamplingError(ScenarioError):
    pass


def _draw(spec, camera: Camera, rng: np.random.Generator) -> Pose:
    distance = rng.uniform(*spec.distance)
    half_x, half_y = camera.half_fov()
    x = np.tan(half_x) * spec.lateral_fraction * rng.uniform(-1.0, 1.0)
    y = np.tan(half_y) * spec.lateral_fraction * rng.uniform(-1.0, 1.0)
    ray = np.array([x, y, 1.0])
    position = distance * ray / np.linalg.norm(ray)
    roll = np.deg2rad(rng.uniform(*spec.roll_deg))
    tilt_axis = np.array([*rng.normal(size=2), 0.0])
    tilt = np.deg2rad(rng.uniform(0.0, spec.tilt_deg))
    tilt_rotation = axis_angle_to_matrix(tilt_axis, tilt) if np.linalg.norm(tilt_axis) > 0 else np.eye(3)
    return Pose(tilt_rotation @ rot_z(roll), position)


def sample_pose(spec, camera: Camera, target: Target, rng: np.random.Generator) -> Pose:
    """A pose with every feature visible at least ``spec.margin_px`` inside the image."""
    for _ in range(MAX_DRAWS):
        pose = _draw(spec, camera, rng)
        view = view_features(camera, target, pose)
        if view.visible.all() and np.min(camera.border_margin(view.pixels)) >= spec.margin_px:
            return pose
    raise SamplingError(
        "random: no pose with every feature in view was found in "
        f"{MAX_DRAWS} draws; widen distance or lower margin_px"
    )
