"""Run metrics, computed from a world's recorded trajectory: its true state (the exact pinhole view: what
``features_lost``, ``visibility_lost_s`` and ``min_fov_margin_px`` read), and what the sensor reported
(``features_unmeasured``, ``unmeasured_s``: a rendered camera's detector can miss a feature in view, and a lens
can show one the pinhole view has lost), and what the controller did (``controller_idle_s``).

A trajectory holds one row per control step, so every metric is of the state at the control steps: a feature that
leaves the view and comes back between two of them (possible only where a control period is long against the
motion) is not seen lost.

:func:`compute_metrics` is the one implementation: the runner scores each world's run with it, the
Gymnasium envs each episode (their worlds record their steps too). :func:`pose_errors` and
:func:`inside_tolerance` are the per-step quantities the runner's termination rules share with it.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from vsim.camera import Camera
from vsim.math.se3 import Pose, pose_distance

HOLD_SLACK = 1e-9  # s: a stretch held for hold_s - slack counts as held (float sums of dt)


@dataclass
class RunMetrics:
    converged: bool
    termination: str
    time_to_converge_s: float | None  # when the final stretch held inside the tolerances began; None unless converged
    final_position_error_m: float
    final_rotation_error_deg: float
    min_fov_margin_px: float  # smallest distance of any true feature to the image border; < 0 outside
    max_fov_excursion_px: float  # how far any feature got beyond the border (0 if never)
    features_lost: bool
    self_occluded: bool
    min_depth_m: float
    path_length_m: float
    max_retreat_m: float
    steps: int  # control steps recorded, the first (at t = 0) included: an env episode of n actions records n + 1
    sim_time_s: float
    wall_time_s: float  # from the start of the run's loop to its end; a world of a batch shares its batch's clock
    visibility_lost_s: float = 0.0  # time with at least one feature not truly visible (out of the image or hidden)
    features_unmeasured: bool = False  # the sensor reported fewer than every feature at some step (a detector's miss too)
    unmeasured_s: float = 0.0  # time the controller had fewer than every feature from the sensor
    controller_idle_s: float = 0.0  # time the controller could not act (no command it could give: held at zero)

    def to_dict(self) -> dict:
        """The fields by name (every field is a scalar, a string or None)."""
        return {field.name: getattr(self, field.name) for field in fields(self)}


def pose_errors(target_in_camera: Pose, goal: Pose) -> tuple[np.ndarray, np.ndarray]:
    """Position error (m) and rotation error (deg) of poses (...) to their goals (...)."""
    position, angle = pose_distance(target_in_camera, goal)
    return position, np.degrees(angle)


def inside_tolerance(position_error: np.ndarray, rotation_error_deg: np.ndarray, success) -> np.ndarray:
    """Both pose errors under the scenario's ``success`` tolerances."""
    return (position_error < success.position_tol) & (rotation_error_deg < success.rotation_tol_deg)


def border_margins(camera: Camera, pixels: np.ndarray) -> np.ndarray:
    """(..., P) each true feature's signed distance to the image border, -inf behind the camera (NaN pixel) or in a
    direction the lens forms no image of (Camera.border_margin)."""
    return np.where(np.isfinite(pixels).all(axis=-1), camera.border_margin(pixels), -np.inf)


def time_to_converge(time: np.ndarray, inside: np.ndarray, hold_s: float) -> float | None:
    """The start of the final stretch of steps inside the tolerances, if it lasted ``hold_s``; else None."""
    if not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    first = outside[-1] + 1 if len(outside) else 0
    return float(time[first]) if time[-1] - time[first] >= hold_s - HOLD_SLACK else None


def compute_metrics(
    trajectory, success, camera: Camera, initial: Pose, goal: Pose, termination: str, wall_time: float
) -> RunMetrics:
    """The RunMetrics of one world's trajectory; a run that reached its time limit converged if it held the goal
    for ``hold_s`` at the end. A run that ended otherwise (features lost, a referee's stop) did not converge, and has
    no time to converge, whatever its last steps held."""
    time, poses = trajectory.time, Pose.from_matrix(trajectory.target_in_camera)
    position_error, rotation_error = pose_errors(poses, goal)
    converge_time = time_to_converge(time, inside_tolerance(position_error, rotation_error, success), success.hold_s)
    if termination == "time_limit" and converge_time is not None:
        termination = "converged"
    min_margin = float(border_margins(camera, trajectory.true_pixels).min())
    lost = ~trajectory.visible.all(axis=1)
    unmeasured = ~np.isfinite(trajectory.measured_pixels).all(axis=(1, 2))
    camera_positions = trajectory.camera_in_world[:, :3, 3]
    return RunMetrics(
        converged=termination == "converged",
        termination=termination,
        time_to_converge_s=converge_time if termination == "converged" else None,
        final_position_error_m=float(position_error[-1]),
        final_rotation_error_deg=float(rotation_error[-1]),
        min_fov_margin_px=min_margin,
        max_fov_excursion_px=max(0.0, -min_margin),
        features_lost=bool(lost.any()),
        self_occluded=not bool(trajectory.unoccluded.all()),
        min_depth_m=float(trajectory.depth.min()),
        path_length_m=float(np.linalg.norm(np.diff(camera_positions, axis=0), axis=1).sum()),
        max_retreat_m=max(0.0, float(poses.d[:, 2].max() - max(initial.d[2], goal.d[2]))),
        steps=len(time),
        sim_time_s=float(time[-1]),
        wall_time_s=float(wall_time),
        visibility_lost_s=float(np.diff(time)[lost[:-1]].sum()),  # the control periods that start with a feature lost
        features_unmeasured=bool(unmeasured.any()),
        unmeasured_s=float(np.diff(time)[unmeasured[:-1]].sum()),
        controller_idle_s=float(np.diff(time)[~trajectory.valid[:-1]].sum()),
    )
