"""Figures of servo runs, like the papers': image trajectories, errors, twists, internals.

Each ``plot_*`` function takes a run result and returns a matplotlib
:class:`~matplotlib.figure.Figure`; :func:`write_run_plots` saves them all as PNGs
(a study's figures: vsim.study.report). Figures are drawn on the Agg
canvas directly (no pyplot), so nothing here needs a display, touches the
process-wide backend or keeps figures alive after they are saved. Each PNG is written
to a temporary name and renamed once complete (:mod:`vsim.run.atomic`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from vsim.math.se3 import Pose, so3_log
from vsim.run.atomic import save_figure
from vsim.run.metrics import pose_errors as metric_pose_errors
from vsim.run.runner import RunResult, build_target
from vsim.sensing.effects import Distortion

_DPI = 120
_AXIS_LABELS = ("x", "y", "z")


def _figure(rows: int = 1, width: float = 7.0, row_height: float = 2.6, sharex: bool = True):
    figure = Figure(figsize=(width, max(3.0, row_height * rows)), layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(rows, 1, sharex=sharex, squeeze=False)[:, 0]
    return figure, axes


def _set_title(ax, result: RunResult, what: str) -> None:
    ax.set_title(f"{what}\n{result.scenario.name}, controller {result.scenario.controller.type}", fontsize=10)


def _colours(result: RunResult) -> np.ndarray:
    return build_target(result.scenario).colours / 255.0


def goal_pixels(result: RunResult) -> np.ndarray:
    """(N, 2) pixels of the features at the goal pose, projected with the true camera."""
    camera = result.scenario.sensor_camera()
    target = build_target(result.scenario)
    return camera.project(result.goal_pose.apply(target.points))


def pose_errors(result: RunResult) -> dict[str, np.ndarray]:
    """Per step: the components of the position error d - d* (K, 3) m and of the rotation error log(R R*^T) (K, 3)
    deg, and the norms the metrics score (:func:`vsim.run.metrics.pose_errors`)."""
    poses = result.trajectory.target_in_camera
    goal = result.goal_pose
    position_norm, rotation_norm = metric_pose_errors(Pose.from_matrix(poses), goal)
    return {
        "position": poses[:, :3, 3] - goal.d,
        "position_norm": position_norm,
        "rotation": np.degrees(so3_log(poses[:, :3, :3] @ goal.R.T)),
        "rotation_norm": rotation_norm,
    }


# -- one run --------------------------------------------------------------------------------------


def plot_image_trajectories(result: RunResult) -> Figure:
    """Feature trajectories in the image plane: true (solid where the feature is visible, dotted where it is hidden
    or outside the image), measured (dots), start (o), goal (*), border; the legend below the axes."""
    trajectory = result.trajectory
    camera = result.scenario.sensor_camera()
    figure = Figure(figsize=(7.0, 7.0 * camera.height / camera.width + 0.8), layout="constrained")
    FigureCanvasAgg(figure)
    ax = figure.subplots()
    border = camera.image_corners
    if camera.lens == (0.0, 0.0):
        ax.add_patch(Rectangle(border[0], camera.width, camera.height, fill=False, color="0.3", lw=1.5, label="image border"))
    else:  # the pixels are ideal ones: the border is where the lens forms the image's edge
        border = Distortion(camera, *camera.lens).undistort(_border_polyline(camera))
        ax.plot(border[:, 0], border[:, 1], color="0.3", lw=1.5, label="image border (through the lens)")
    goal = goal_pixels(result)
    labels = build_target(result.scenario).labels
    for index, colour in enumerate(_colours(result)):
        true = trajectory.true_pixels[:, index]
        measured = trajectory.measured_pixels[:, index]
        seen = np.where(trajectory.visible[:, index, None], true, np.nan)
        ax.plot(true[:, 0], true[:, 1], ":", color=colour, lw=1.0)
        ax.plot(seen[:, 0], seen[:, 1], "-", color=colour, lw=1.5, label=f"{labels[index]} true")
        ax.plot(measured[:, 0], measured[:, 1], ".", color=colour, ms=2.5, alpha=0.6)
        ax.plot(*true[0], "o", mfc="none", mec=colour, ms=9, mew=1.5)
        ax.plot(*goal[index], "*", color=colour, mec="k", mew=0.5, ms=13)
    ax.plot([], [], "k:", lw=1.0, label="not visible")
    ax.plot([], [], "k.", ms=4, label="measured")
    ax.plot([], [], "o", mfc="none", mec="k", label="start")
    ax.plot([], [], "*", color="w", mec="k", ms=11, label="goal")
    _image_limits(ax, camera, trajectory.true_pixels, np.vstack([goal, border]))
    ax.set_aspect("equal")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    _set_title(ax, result, "image-plane feature trajectories")
    figure.legend(fontsize=7, loc="outside lower center", ncols=5, frameon=False)  # off the image: nothing covered
    return figure


def _border_polyline(camera, per_edge: int = 64) -> np.ndarray:
    """(4 per_edge + 1, 2) the image's outer edge, clockwise from the top-left corner, closed."""
    corners = np.vstack([camera.image_corners, camera.image_corners[:1]])
    steps = np.linspace(0.0, 1.0, per_edge, endpoint=False)[:, None]
    edges = [start + steps * (end - start) for start, end in zip(corners[:-1], corners[1:])]
    return np.vstack([*edges, corners[:1]])


def _image_limits(ax, camera, pixels: np.ndarray, goal: np.ndarray) -> None:
    """The image plus any excursion of the trajectories beyond it (up to an image size), a small margin; v grows down."""
    points = np.vstack([pixels.reshape(-1, 2), goal, camera.image_corners])
    points = points[np.isfinite(points).all(axis=1)]
    size = np.array([camera.width, camera.height], dtype=float)
    low, high = np.maximum(points.min(axis=0), -size), np.minimum(points.max(axis=0), 2.0 * size)
    margin = 0.04 * (high - low)
    ax.set_xlim(low[0] - margin[0], high[0] + margin[0])
    ax.set_ylim(high[1] + margin[1], low[1] - margin[1])


def plot_pose_errors(result: RunResult) -> Figure:
    """Position error (m) and rotation error (deg) over time, components and norm, with the success tolerances."""
    time = result.trajectory.time
    errors = pose_errors(result)
    success = result.scenario.success
    figure, (position_ax, rotation_ax) = _figure(2)
    for ax, key, tolerance, unit in (
        (position_ax, "position", success.position_tol, "m"),
        (rotation_ax, "rotation", success.rotation_tol_deg, "deg"),
    ):
        ax.plot(time, errors[f"{key}_norm"], color="0.15", lw=2.5, alpha=0.5, label="norm")
        for axis, label in enumerate(_AXIS_LABELS):
            ax.plot(time, errors[key][:, axis], lw=1.2, label=label)
        ax.axhline(tolerance, color="0.5", ls="--", lw=1.0, label="tolerance")
        ax.axhline(0.0, color="0.8", lw=0.8)
        if result.metrics.time_to_converge_s is not None:
            ax.axvline(result.metrics.time_to_converge_s, color="g", ls=":", lw=1.2, label="time to converge")
        ax.set_ylabel(f"{key} error ({unit})")
        ax.legend(fontsize=7, ncols=6, loc="best")
        ax.grid(alpha=0.3)
    _set_title(position_ax, result, "pose error (target in camera vs goal)")
    rotation_ax.set_xlabel("time (s)")
    return figure


def _plot_six(result: RunResult, key: str, what: str, linear_unit: str, angular_unit: str) -> Figure:
    time, values = result.trajectory.time, getattr(result.trajectory, key)
    figure, (linear_ax, angular_ax) = _figure(2)
    for axis, label in enumerate(_AXIS_LABELS):
        linear_ax.plot(time, values[:, axis], lw=1.2, label=label)
        angular_ax.plot(time, values[:, 3 + axis], lw=1.2, label=label)
    linear_ax.set_ylabel(linear_unit)
    angular_ax.set_ylabel(angular_unit)
    angular_ax.set_xlabel("time (s)")
    _set_title(linear_ax, result, what)
    for ax in (linear_ax, angular_ax):
        ax.axhline(0.0, color="0.8", lw=0.8)
        ax.legend(fontsize=7, ncols=3, loc="best")
        ax.grid(alpha=0.3)
    return figure


def plot_twists(result: RunResult) -> Figure:
    """The camera body's twist (v, w) in the camera frame over time."""
    return _plot_six(result, "twist", "camera twist (camera frame)", "v (m/s)", "w (rad/s)")


def plot_commands(result: RunResult) -> Figure:
    """The controller's command over time: a twist (v, w) or a wrench (force, torque), as the run's controller gave."""
    if result.trajectory.command_kind == "wrench":
        return _plot_six(result, "command", "controller command: wrench (camera frame)", "force (N)", "torque (N m)")
    return _plot_six(result, "command", "controller command: twist (camera frame)", "v (m/s)", "w (rad/s)")


def _stretches(time: np.ndarray, flags: np.ndarray) -> list[tuple[tuple[float, float], bool]]:
    """The time stretches where ``flags`` (K,) holds, each from its first step to the next step after its last
    (a step's state lasts until the next step; the run's last step, one period), and whether it is the first."""
    period = float(time[-1] - time[-2]) if len(time) > 1 else 0.0
    ends = np.append(time[1:], time[-1] + period)
    change = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(change == 1), np.flatnonzero(change == -1) - 1
    return [((float(time[a]), float(ends[b])), k == 0) for k, (a, b) in enumerate(zip(starts, stops))]


def plot_visibility(result: RunResult) -> Figure:
    """The smallest distance of any true feature to the image border (px, < 0 outside), the stretches where a feature
    is not visible (outside the image or hidden by the body) or not measured (the sensor did not report it), and
    the feature depths."""
    trajectory = result.trajectory
    time = trajectory.time
    camera = result.scenario.sensor_camera()
    margins = camera.border_margin(trajectory.true_pixels)  # (K, P); NaN (a gap) where a feature has no image
    figure, (margin_ax, depth_ax) = _figure(2)
    margin_ax.plot(time, margins.min(axis=1), "k", lw=1.5, label="min over features")
    margin_ax.axhline(0.0, color="r", ls="--", lw=1.0, label="image border")
    lost = ~trajectory.visible.all(axis=1)
    unmeasured = ~np.isfinite(trajectory.measured_pixels).all(axis=(1, 2))
    for (start, end), first in _stretches(time, lost):
        margin_ax.axvspan(start, end, 0.5, 1.0, color="r", alpha=0.15, lw=0, label="a feature not visible" if first else None)
    for (start, end), first in _stretches(time, unmeasured):
        margin_ax.axvspan(start, end, 0.0, 0.5, color="tab:orange", alpha=0.2, lw=0,
                          label="a feature not measured" if first else None)
    margin_ax.set_ylabel("border margin (px)")
    _set_title(margin_ax, result, "field of view")
    for index, colour in enumerate(_colours(result)):
        depth_ax.plot(time, trajectory.depth[:, index], color=colour, lw=1.2)
    depth_ax.set_ylabel("feature depth (m)")
    depth_ax.set_xlabel("time (s)")
    for ax in (margin_ax, depth_ax):
        ax.grid(alpha=0.3)
    margin_ax.legend(fontsize=7, loc="best")
    return figure


def controller_internals(result: RunResult) -> dict[str, np.ndarray]:
    """The controller's info over the steps, by key, with the command's 'valid' flag beside it; empty
    when the controller reports no info."""
    trajectory = result.trajectory
    if not trajectory.info:
        return {}
    return {**trajectory.info, "valid": trajectory.valid.astype(float)}


def plot_controller_internals(result: RunResult) -> Figure | None:
    """Every key of the controller's info over time (e.g. navigation-function value 'nf', 'stage') and whether
    the command was valid; None if the controller reports no info."""
    info = controller_internals(result)
    if not info:
        return None
    time = result.trajectory.time
    figure, axes = _figure(len(info), row_height=1.8)
    for ax, (key, column) in zip(axes, sorted(info.items())):
        ax.plot(time, column, drawstyle="steps-post", lw=1.3)
        ax.set_ylabel(key)
        values = np.asarray(column, dtype=float)
        if np.all(np.isin(values[np.isfinite(values)], (0.0, 1.0))):  # a flag such as 'valid'
            ax.set_ylim(-0.15, 1.15)
            ax.set_yticks([0.0, 1.0])
        ax.grid(alpha=0.3)
    _set_title(axes[0], result, "controller internals")
    axes[-1].set_xlabel("time (s)")
    return figure


RUN_PLOTS = {
    "image_trajectories": plot_image_trajectories,
    "pose_errors": plot_pose_errors,
    "twists": plot_twists,
    "commands": plot_commands,
    "visibility": plot_visibility,
    "controller_internals": plot_controller_internals,
}


def run_plot_files(directory: str | Path) -> list[Path]:
    """The files :func:`write_run_plots` may write in ``directory``."""
    return [Path(directory) / f"{name}.png" for name in RUN_PLOTS]


def write_run_plots(result: RunResult, directory: str | Path) -> list[Path]:
    """Save every run figure as ``<directory>/<name>.png``; returns the paths written."""
    written = []
    for path, plot in zip(run_plot_files(directory), RUN_PLOTS.values()):
        figure = plot(result)
        if figure is not None:
            written.append(save_figure(figure, path, _DPI))
    return written
