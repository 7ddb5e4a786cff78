"""Run metrics of N worlds, kept up to date step by step from the true state (not the measurements).

:class:`Metrics` is the one implementation: the runner adds every control step of its running
worlds, the Gymnasium envs every env step; :meth:`Metrics.result` gives a world's
:class:`RunMetrics` at any time.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from vsim.camera import Camera
from vsim.math.se3 import Pose, pose_distance

HOLD_SLACK = 1e-9  # s: a stretch held for hold_s - slack counts as held (float sums of dt)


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
        """The fields by name (every field is a scalar, a string or None)."""
        return asdict(self)


def pose_errors(target_in_camera: Pose, goal: Pose) -> tuple[np.ndarray, np.ndarray]:
    """Position error (m) and rotation error (deg) of poses (n,) to their goals (n,)."""
    position, angle = pose_distance(target_in_camera, goal)
    return position, np.degrees(angle)


class Metrics:
    """The running metrics of N worlds (arrays (N,)), from each world's initial and goal pose."""

    def __init__(self, success, camera: Camera, initial: Pose, goal: Pose):
        self.success = success
        self.camera = camera
        count = len(goal)
        self.goal = Pose(goal.R.copy(), goal.d.copy())
        self.reference_depth = np.zeros(count)
        self.steps = np.zeros(count, dtype=np.int64)
        self.time = np.zeros(count)
        self.position_error = np.full(count, np.nan)
        self.rotation_error_deg = np.full(count, np.nan)
        self.inside_since = np.full(count, np.nan)  # start of the current stretch inside the tolerances
        self.min_margin = np.full(count, np.inf)
        self.all_visible = np.ones(count, dtype=bool)
        self.all_unoccluded = np.ones(count, dtype=bool)
        self.min_depth = np.full(count, np.inf)
        self.path_length = np.zeros(count)
        self.visibility_lost = np.zeros(count)
        self.max_depth_along_axis = np.full(count, -np.inf)
        self.camera_position = np.full((count, 3), np.nan)
        self.visible_now = np.ones(count, dtype=bool)
        self.reset(np.arange(count), initial, goal)

    def reset(self, worlds: np.ndarray, initial: Pose, goal: Pose) -> None:
        """Start the metrics of ``worlds`` anew, with new initial and goal poses (n,)."""
        self.goal.R[worlds], self.goal.d[worlds] = goal.R, goal.d
        self.reference_depth[worlds] = np.maximum(initial.d[:, 2], goal.d[:, 2])
        self.steps[worlds] = 0
        self.time[worlds] = 0.0
        for array, start in (
            (self.position_error, np.nan), (self.rotation_error_deg, np.nan), (self.inside_since, np.nan),
            (self.min_margin, np.inf), (self.min_depth, np.inf), (self.max_depth_along_axis, -np.inf),
            (self.path_length, 0.0), (self.visibility_lost, 0.0), (self.camera_position, np.nan),
        ):
            array[worlds] = start
        self.all_visible[worlds] = self.all_unoccluded[worlds] = self.visible_now[worlds] = True

    def add(self, truth) -> tuple[np.ndarray, np.ndarray]:
        """One control step of the worlds of ``truth`` (a TrueState); returns their pose errors (m, deg)."""
        worlds, time, view = truth.worlds, truth.time, truth.view
        position_error, rotation_error = pose_errors(truth.target_in_camera, self.goal[worlds])
        self.visibility_lost[worlds] += np.where(self.visible_now[worlds], 0.0, time - self.time[worlds])
        step = np.linalg.norm(truth.camera_in_world.d - self.camera_position[worlds], axis=1)
        self.path_length[worlds] += np.where(np.isfinite(step), step, 0.0)
        self.camera_position[worlds] = truth.camera_in_world.d
        visible = view.visible.all(axis=1)
        self.visible_now[worlds] = visible
        self.steps[worlds] += 1
        self.time[worlds] = time
        self.position_error[worlds], self.rotation_error_deg[worlds] = position_error, rotation_error
        inside = (position_error < self.success.position_tol) & (rotation_error < self.success.rotation_tol_deg)
        since = self.inside_since[worlds]
        self.inside_since[worlds] = np.where(inside, np.where(np.isnan(since), time, since), np.nan)
        margins = np.where(np.isfinite(view.pixels).all(axis=2), self.camera.border_margin(view.pixels), -np.inf)
        self.min_margin[worlds] = np.minimum(self.min_margin[worlds], margins.min(axis=1))
        self.all_visible[worlds] &= visible
        self.all_unoccluded[worlds] &= view.unoccluded.all(axis=1)
        self.min_depth[worlds] = np.minimum(self.min_depth[worlds], view.depth.min(axis=1))
        self.max_depth_along_axis[worlds] = np.maximum(self.max_depth_along_axis[worlds], truth.target_in_camera.d[:, 2])
        return position_error, rotation_error

    def held(self, worlds: np.ndarray) -> np.ndarray:
        """(n,) True where the final stretch inside the tolerances has lasted ``hold_s``."""
        return self.time[worlds] - self.inside_since[worlds] >= self.success.hold_s - HOLD_SLACK

    def result(self, world: int, termination: str, wall_time: float) -> RunMetrics:
        """World ``world``'s RunMetrics so far; a run that reached its time limit converged if it held the goal
        for ``hold_s`` at the end."""
        held = bool(self.held(np.array([world]))[0])
        time_to_converge = float(self.inside_since[world]) if held else None
        if termination == "time_limit" and held:
            termination = "converged"
        min_margin = float(self.min_margin[world])
        return RunMetrics(
            converged=termination == "converged",
            termination=termination,
            time_to_converge_s=time_to_converge,
            final_position_error_m=float(self.position_error[world]),
            final_rotation_error_deg=float(self.rotation_error_deg[world]),
            min_fov_margin_px=min_margin,
            max_fov_excursion_px=max(0.0, -min_margin),
            features_lost=not bool(self.all_visible[world]),
            self_occluded=not bool(self.all_unoccluded[world]),
            min_depth_m=float(self.min_depth[world]),
            path_length_m=float(self.path_length[world]),
            max_retreat_m=max(0.0, float(self.max_depth_along_axis[world] - self.reference_depth[world])),
            steps=int(self.steps[world]),
            sim_time_s=float(self.time[world]),
            wall_time_s=float(wall_time),
            visibility_lost_s=float(self.visibility_lost[world]),
        )

