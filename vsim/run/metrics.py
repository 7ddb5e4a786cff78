"""Run metrics, computed from the recorded trajectory (the true state, not the measurements)."""
from __future__ import annotations

import math
from dataclasses import dataclass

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
    visibility_lost_s: float = 0.0  # time with at least one feature not truly visible (out of the image or hidden)

    def to_dict(self) -> dict:
        """The fields by name, floats as Python floats (every field is a scalar, a string or None)."""
        values = ((name, getattr(self, name)) for name in self.__dataclass_fields__)
        return {k: (float(v) if isinstance(v, (np.floating, float)) and v is not None else v) for k, v in values}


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


def _time_not_all_visible(time: np.ndarray, visible: np.ndarray) -> float:
    """Total duration of the control periods that start with some feature not visible."""
    lost = ~visible.all(axis=1)
    return float(np.sum(np.diff(time)[lost[:-1]]))


def _final_termination(termination: str, time_to_converge: float | None) -> str:
    """A run that reached its time limit converged if it held the goal for ``hold_s`` at the end."""
    if termination == "time_limit" and time_to_converge is not None:
        return "converged"
    return termination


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
    termination = _final_termination(termination, time_to_converge)
    return RunMetrics(
        converged=termination == "converged",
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
        visibility_lost_s=_time_not_all_visible(time, data["visible"]),
    )


class RunningMetrics:
    """:func:`compute_metrics`' numbers kept up to date step by step, without storing the trajectory.

    For many short episodes (the Gymnasium env): :meth:`add` each control step's true
    state, :meth:`result` gives the :class:`RunMetrics` that compute_metrics gives on the
    same steps (a test checks it). The sums (path length, time not all visible) run in
    step order, so they may differ from numpy's pairwise sums in the last bits.
    """

    def __init__(self, scenario, initial: Pose, goal: Pose):
        self.success = scenario.success
        self.reference_depth = max(float(initial.d[2]), float(goal.d[2]))
        self.steps = 0
        self.time = 0.0
        self.position_error = self.rotation_error_deg = math.nan
        self.inside_since: float | None = None  # first time of the run of steps inside the success tolerances
        self.min_margin = math.inf
        self.all_visible = self.all_unoccluded = True
        self.min_depth = math.inf
        self.max_depth_along_axis = -math.inf
        self.path_length = 0.0
        self.visibility_lost = 0.0
        self._camera_position: tuple | None = None
        self._visible_now = True

    def add(
        self, time: float, errors: tuple[float, float], min_margin: float, visible: bool, unoccluded: bool,
        min_depth: float, camera_position: tuple, depth_along_axis: float,
    ) -> None:
        """One control step: ``errors`` (position m, rotation deg) to the goal, the smallest border margin
        of the true pixels (-inf behind the camera), whether every feature is visible / unoccluded, the
        smallest feature depth, the camera position in the world and the target's depth d_z."""
        if not self._visible_now:
            self.visibility_lost += time - self.time
        if self._camera_position is not None:
            self.path_length += math.dist(camera_position, self._camera_position)
        self._camera_position = camera_position
        self._visible_now = visible
        self.steps += 1
        self.time = time
        self.position_error, self.rotation_error_deg = errors
        success = self.success
        if self.position_error < success.position_tol and self.rotation_error_deg < success.rotation_tol_deg:
            if self.inside_since is None:
                self.inside_since = time
        else:
            self.inside_since = None
        self.min_margin = min(self.min_margin, min_margin)
        self.all_visible = self.all_visible and visible
        self.all_unoccluded = self.all_unoccluded and unoccluded
        self.min_depth = min(self.min_depth, min_depth)
        self.max_depth_along_axis = max(self.max_depth_along_axis, depth_along_axis)

    def time_to_converge(self) -> float | None:
        """As compute_metrics: the start of the final stretch inside the tolerances, if it lasted ``hold_s``."""
        if self.inside_since is None or self.time - self.inside_since < self.success.hold_s - 1e-9:
            return None
        return self.inside_since

    def result(self, termination: str, wall_time: float) -> RunMetrics:
        time_to_converge = self.time_to_converge()
        termination = _final_termination(termination, time_to_converge)
        return RunMetrics(
            converged=termination == "converged",
            termination=termination,
            time_to_converge_s=time_to_converge,
            final_position_error_m=float(self.position_error),
            final_rotation_error_deg=float(self.rotation_error_deg),
            min_fov_margin_px=float(self.min_margin),
            max_fov_excursion_px=float(max(0.0, -self.min_margin)),
            features_lost=not self.all_visible,
            self_occluded=not self.all_unoccluded,
            min_depth_m=float(self.min_depth),
            path_length_m=self.path_length,
            max_retreat_m=float(max(0.0, self.max_depth_along_axis - self.reference_depth)),
            steps=self.steps,
            sim_time_s=float(self.time),
            wall_time_s=float(wall_time),
            visibility_lost_s=self.visibility_lost,
        )
