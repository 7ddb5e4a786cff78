"""Run metrics, computed from the recorded trajectory (the true state, not the measurements)."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from vsim.camera import Camera
from vsim.math.se3 import Pose

TERMINATIONS = ("converged", "time_limit", "features_lost", "left_safe_set", "diverged", "error")


@dataclass
class RunMetrics:
    converged: bool
    termination: str
    time_to_converge_s: float | None
    final_position_error_m: float
    final_rotation_error_deg: float
    min_fov_margin_px: float  # smallest distance of any true feature to the image border; < 0 outside
    max_fov_excursion_px: float  # how far any feature got beyond the border (0 if never)
    features_lost: bool
    self_occluded: bool
    min_depth_m: float
    path_length_m: float
    max_retreat_m: float
    steps: int
    sim_time_s: float
    wall_time_s: float

    def to_dict(self) -> dict:
        return {k: (float(v) if isinstance(v, (np.floating, float)) and v is not None else v) for k, v in asdict(self).items()}


def _pose_errors(poses: np.ndarray, goal: Pose) -> tuple[np.ndarray, np.ndarray]:
    position = np.linalg.norm(poses[:, :3, 3] - goal.d, axis=1)
    relative = np.einsum("kij,jl->kil", poses[:, :3, :3], goal.R.T)
    cos_angle = np.clip(0.5 * (np.trace(relative, axis1=1, axis2=2) - 1.0), -1.0, 1.0)
    return position, np.degrees(np.arccos(cos_angle))


def _time_to_converge(time, position_error, rotation_error, success) -> float | None:
    inside = (position_error < success.position_tol) & (rotation_error < success.rotation_tol_deg)
    if not inside[-1]:
        return None
    outside = np.nonzero(~inside)[0]
    first = outside[-1] + 1 if len(outside) else 0
    if time[-1] - time[first] < success.hold_s - 1e-9:
        return None
    return float(time[first])


def compute_metrics(record, scenario, camera: Camera, initial: Pose, goal: Pose, termination: str, wall_time: float) -> RunMetrics:
    data = record.arrays()
    time = data["time"]
    poses = data["target_in_camera"]
    position_error, rotation_error = _pose_errors(poses, goal)
    pixels = data["true_pixels"].reshape(-1, 2)
    margins = np.where(np.isfinite(pixels).all(axis=1), camera.border_margin(np.nan_to_num(pixels)), -math.inf)
    min_margin = float(np.min(margins))
    camera_positions = data["camera_in_world"][:, :3, 3]
    depth_along_axis = poses[:, 2, 3]
    reference_depth = max(initial.d[2], goal.d[2])
    time_to_converge = _time_to_converge(time, position_error, rotation_error, scenario.success)
    converged = termination == "converged" or (termination == "time_limit" and time_to_converge is not None)
    if converged:
        termination = "converged"
    return RunMetrics(
        converged=bool(converged),
        termination=termination,
        time_to_converge_s=time_to_converge,
        final_position_error_m=float(position_error[-1]),
        final_rotation_error_deg=float(rotation_error[-1]),
        min_fov_margin_px=min_margin,
        max_fov_excursion_px=float(max(0.0, -min_margin)),
        features_lost=bool(not data["visible"].all()),
        self_occluded=bool(not data["unoccluded"].all()),
        min_depth_m=float(np.min(data["depth"])),
        path_length_m=float(np.sum(np.linalg.norm(np.diff(camera_positions, axis=0), axis=1))),
        max_retreat_m=float(max(0.0, np.max(depth_along_axis) - reference_depth)),
        steps=int(len(time)),
        sim_time_s=float(time[-1]),
        wall_time_s=float(wall_time),
    )
