"""Videos of servo runs: the camera's view with feature overlays beside an external view.

:class:`VideoRecorder` is a run observer (``run_simulation(sim, observers=[recorder])``).
Of a run of several worlds it shows world 0. Each frame shows, on the left,
what the camera saw: with the rendered sensor, the last image its camera took (at its frame rate, with its
blur, distortion, exposure, gamma and image noise: the image its detector read; the marks drawn are the
measurement delivered, an earlier image's under latency), with the analytic sensor the ideal pinhole render;
with the measured features, their trails, the goal
features and a status line drawn on top and, on the right, an external view of
the camera (its viewing frustum out to the target), its goal pose and the path
it took, framed at the start and framed again over the whole path whenever the camera leaves the panel.
Frames stream to an H.264 mp4 through imageio-ffmpeg at a fixed frame rate; control steps are sub-sampled (or
repeated) so that the video plays in real time, and the run's last step is always the last frame (one frame
more where the rate skipped it).

Interruptions: ffmpeg writes to a temporary name beside the final one
(:mod:`vsim.run.atomic`), renamed to the final name once the file is finished and read
back, so a killed run never leaves a corrupt mp4 under that name. A run stopped by an exception or
Ctrl-C: the runner calls :meth:`VideoRecorder.abort`, which ends a finished, playable file of the frames so far
(``keep_partial``, the default) or leaves no file (``vsim run``). Ctrl-C is held back while a frame is handed to ffmpeg and while
ffmpeg finishes the file (a KeyboardInterrupt inside imageio-ffmpeg's writer
kills ffmpeg and leaves a file without its index); it is raised right after.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import imageio_ffmpeg
import mujoco
import numpy as np

from vsim.camera import Camera
from vsim.math.se3 import Pose
from vsim.run.atomic import signals_deferred, temporary_path
from vsim.sensing.effects import Distortion
from vsim.sensing.rendered import RenderedSensor
from vsim.sim.render import CameraRenderer
from vsim.sim.scene import OVERVIEW_CAMERA, Scene

_SUBPIXEL_BITS = 4  # cv2 drawing takes fixed-point coordinates: 1/16 px
_SUBPIXEL = 1 << _SUBPIXEL_BITS
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_WHITE = (255, 255, 255)
_FRUSTUM_RGB = (255, 215, 30)
_GOAL_RGB = (60, 255, 80)
_PATH_RGB = (60, 200, 255)
_MAX_PATH_SEGMENTS = 400
_MAX_TRAIL_POINTS = 2000  # the features' trails drawn through at most this many control steps (a frame's cost stays flat)


class VideoError(RuntimeError):
    """The video could not be written, or the written file is incomplete."""


def even_padded(frame: np.ndarray) -> np.ndarray:
    """The frame with one black row/column added where its height/width is odd (H.264 with yuv420p needs even sizes)."""
    pad_rows, pad_cols = frame.shape[0] % 2, frame.shape[1] % 2
    if not (pad_rows or pad_cols):
        return frame
    return np.pad(frame, ((0, pad_rows), (0, pad_cols), (0, 0)))


def frames_due(time_s: float, start_s: float, fps: float, written: int) -> int:
    """How many frames to write now so that frame j shows sim time start + j / fps (real-time playback)."""
    slots = math.floor((time_s - start_s) * fps + 1e-6) + 1
    return max(0, slots - written)


# -- the external view -------------------------------------------------------------------------


@dataclass(frozen=True)
class ExternalView:
    """A MuJoCo free camera (z up) rendered ``render_size`` and turned by ``quarter_turns`` x 90 deg clockwise.

    MuJoCo's free camera keeps world z up on the screen; turning the image lets
    the line of sight from camera to target run left to right across the panel.
    """

    lookat: np.ndarray
    distance: float
    azimuth_deg: float
    elevation_deg: float
    fovy_deg: float
    render_size: tuple[int, int]  # (width, height) before turning
    quarter_turns: int  # 0, +-1 or 2 (a half turn)

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) of the turned image."""
        return self.render_size[::-1] if self.quarter_turns in (1, -1) else self.render_size

    def mjv_camera(self) -> mujoco.MjvCamera:
        camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        camera.lookat[:] = self.lookat
        camera.distance = self.distance
        camera.azimuth = self.azimuth_deg
        camera.elevation = self.elevation_deg
        return camera

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Viewpoint, forward, up and right as MuJoCo's free camera places them (mjv_updateCamera)."""
        azimuth, elevation = math.radians(self.azimuth_deg), math.radians(self.elevation_deg)
        forward = np.array([math.cos(elevation) * math.cos(azimuth), math.cos(elevation) * math.sin(azimuth), math.sin(elevation)])
        up = np.array([-math.sin(elevation) * math.cos(azimuth), -math.sin(elevation) * math.sin(azimuth), math.cos(elevation)])
        return self.lookat - self.distance * forward, forward, up, np.cross(forward, up)

    def project(self, points_in_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N, 2) in the turned image of world points (N, 3), and which lie in front of the viewpoint: the
        free camera as the pinhole of its fovy (``Camera.from_fovy``) along its right, down and forward axes, its
        principal point at the image's centre as MuJoCo's ((W - 1) / 2, (H - 1) / 2 with pixel centres at whole
        numbers), points behind it at pixel (0, 0), flagged."""
        viewpoint, forward, up, right = self.axes()
        relative = np.atleast_2d(points_in_world) - viewpoint
        in_view_frame = np.stack([relative @ right, -(relative @ up), relative @ forward], axis=-1)
        width, height = self.render_size
        lens = Camera.from_fovy(width, height, math.radians(self.fovy_deg), principal=((width - 1) / 2, (height - 1) / 2))
        pixels, in_front, _ = lens.project_in_front(in_view_frame)
        return self._turn(np.where(in_front[:, None], pixels, 0.0)), in_front

    def _turn(self, pixels: np.ndarray) -> np.ndarray:
        width, height = self.render_size
        last_u, last_v = width - 1, height - 1  # the last pixels' centres: cv2.rotate's turns of the pixel grid
        if self.quarter_turns == 1:  # clockwise: (u, v) -> (H - 1 - v, u)
            return np.column_stack([last_v - pixels[:, 1], pixels[:, 0]])
        if self.quarter_turns == -1:  # anticlockwise: (u, v) -> (v, W - 1 - u)
            return np.column_stack([pixels[:, 1], last_u - pixels[:, 0]])
        if self.quarter_turns == 2:  # a half turn: (u, v) -> (W - 1 - u, H - 1 - v)
            return np.column_stack([last_u - pixels[:, 0], last_v - pixels[:, 1]])
        return pixels

    def turned(self, image: np.ndarray) -> np.ndarray:
        rotations = {1: cv2.ROTATE_90_CLOCKWISE, -1: cv2.ROTATE_90_COUNTERCLOCKWISE, 2: cv2.ROTATE_180}
        return image if self.quarter_turns == 0 else cv2.rotate(image, rotations[self.quarter_turns])


def external_view(
    target_position: np.ndarray, camera_positions: list[np.ndarray], radius: float, side: np.ndarray,
    fovy_deg: float, panel_size: tuple[int, int], also_show: np.ndarray | None = None,
) -> ExternalView:
    """A view framing the target (a ball of ``radius`` at ``target_position``), the camera positions and the
    points ``also_show``.

    The first camera is on the left, the target on the right: the view looks
    across that line of sight from ``side`` (a world direction, e.g. the scene's
    overview camera) and 35 deg from behind the camera, so that the target's
    side facing the camera shows.
    """
    sight = target_position - camera_positions[0]
    sight = sight / max(np.linalg.norm(sight), 1e-9)
    across = _unit_perpendicular(-np.asarray(side, dtype=float), sight)
    forward = math.cos(math.radians(35.0)) * across + math.sin(math.radians(35.0)) * sight
    forward = forward / np.linalg.norm(forward)
    points = np.vstack([target_position, *camera_positions])
    pads = np.r_[radius, np.zeros(len(camera_positions))]
    if also_show is not None:
        points = np.vstack([points, also_show])
        pads = np.r_[pads, np.zeros(len(also_show))]
    lookat = 0.5 * (points.min(axis=0) + points.max(axis=0))
    upright = ExternalView(
        lookat, 1.0, math.degrees(math.atan2(forward[1], forward[0])), math.degrees(math.asin(np.clip(forward[2], -1, 1))),
        fovy_deg, panel_size, 0,
    )
    _, _, up, right = upright.axes()
    upward, rightward = float(sight @ up), float(sight @ right)
    if abs(upward) >= abs(rightward):
        turns = 1 if upward > 0 else -1
    else:
        turns = 0 if rightward > 0 else 2  # a line of sight running leftward: turned half round
    render_size = panel_size if turns in (0, 2) else (panel_size[1], panel_size[0])
    view = ExternalView(lookat, 1.0, upright.azimuth_deg, upright.elevation_deg, fovy_deg, render_size, turns)
    return ExternalView(
        lookat, _fitting_distance(view, points, pads, radius), view.azimuth_deg, view.elevation_deg, fovy_deg,
        render_size, turns,
    )


def frames_point(view: ExternalView, point: np.ndarray, border: float = 0.05) -> bool:
    """Whether ``point`` (world) lies in front of the view and inside its image, ``border`` of each side in."""
    pixel, in_front = view.project(point)
    size = np.array(view.image_size, dtype=float)
    return bool(in_front[0] and np.all(pixel[0] >= border * size) and np.all(pixel[0] <= (1.0 - border) * size))


def _fitting_distance(view: ExternalView, points: np.ndarray, pads: np.ndarray, radius: float, fill: float = 0.85) -> float:
    """The smallest distance at which every point, grown by its pad, lies in the central ``fill`` of the image."""
    _, forward, up, right = view.axes()
    width, height = view.render_size
    tan_y = fill * math.tan(math.radians(0.5 * view.fovy_deg))
    tan_x = tan_y * width / height
    relative = points - view.lookat
    along = relative @ forward
    needed = [np.abs(relative @ right) + pads, np.abs(relative @ up) + pads]
    distance = max(np.max(needed[0] / tan_x - along), np.max(needed[1] / tan_y - along), 3.0 * radius)
    return float(distance)


def _unit_perpendicular(vector: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The unit part of ``vector`` perpendicular to the unit ``axis`` (any perpendicular if they are parallel)."""
    for candidate in (vector, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
        perpendicular = candidate - (candidate @ axis) * axis
        norm = np.linalg.norm(perpendicular)
        if norm > 1e-6:
            return perpendicular / norm
    raise ValueError("axis must be a non-zero unit vector")


def frustum_lines(camera_in_world: Pose, camera: Camera, depth: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """World segments of the camera's viewing pyramid cut at ``depth`` (m) along its optical axis."""
    rays = np.column_stack([camera.pixel_to_normalized(camera.image_corners), np.ones(4)]) * depth
    apex = camera_in_world.d
    far = camera_in_world.apply(rays)
    return [(apex, corner) for corner in far] + [(far[i], far[(i + 1) % 4]) for i in range(4)]


def draw_world_segments(image: np.ndarray, view: ExternalView, segments, colour, thickness: int = 1) -> None:
    """Draw world segments [(start, end), ...] projected through ``view``; segments reaching behind it are left out."""
    if not segments:
        return
    pixels, in_front = view.project(np.array([point for segment in segments for point in segment]))
    pairs = _fixed(pixels).reshape(-1, 2, 2)
    visible = in_front.reshape(-1, 2).all(axis=1)
    cv2.polylines(image, list(pairs[visible]), False, colour, thickness, cv2.LINE_AA, _SUBPIXEL_BITS)


# -- rendering ----------------------------------------------------------------------------------


def _make_renderer(scene: Scene, pretty: bool) -> CameraRenderer:
    """The one place that picks the renderer: vsim.sim.render's, GL contexts made on the first image."""
    return CameraRenderer(scene, pretty=pretty)


# -- overlays -----------------------------------------------------------------------------------


def _fixed(points: np.ndarray) -> np.ndarray:
    """cv2's fixed-point pixel coordinates, clipped far outside any image so that they fit int32."""
    return np.round(np.clip(np.asarray(points), -1e5, 1e5) * _SUBPIXEL).astype(np.int32)


def _finite_runs(track: np.ndarray) -> list[np.ndarray]:
    """The pieces of a (K, 2) pixel track between missing (NaN) samples."""
    finite = np.isfinite(track).all(axis=1)
    breaks = np.flatnonzero(np.diff(finite.astype(np.int8))) + 1
    return [piece for piece in np.split(track, breaks) if len(piece) > 1 and np.isfinite(piece).all()]


def draw_features(image: np.ndarray, trails: np.ndarray, goal: np.ndarray, colours: np.ndarray) -> None:
    """Trails (K, N, 2) of the measured features, the goal features (hollow) and the current ones (filled)."""
    for index, colour in enumerate(colours):
        colour = tuple(int(c) for c in colour)
        runs = [_fixed(run) for run in _finite_runs(trails[:, index])]
        if runs:
            cv2.polylines(image, runs, False, colour, 1, cv2.LINE_AA, _SUBPIXEL_BITS)
        if np.isfinite(goal[index]).all():
            centre = tuple(_fixed(goal[index]))
            cv2.circle(image, centre, 9 * _SUBPIXEL, colour, 2, cv2.LINE_AA, _SUBPIXEL_BITS)
            cv2.drawMarker(image, tuple(int(c) for c in np.round(goal[index])), colour, cv2.MARKER_CROSS, 8, 1)
        current = trails[-1, index]
        if np.isfinite(current).all():
            centre = tuple(_fixed(current))
            cv2.circle(image, centre, 6 * _SUBPIXEL, (0, 0, 0), -1, cv2.LINE_AA, _SUBPIXEL_BITS)
            cv2.circle(image, centre, 5 * _SUBPIXEL, colour, -1, cv2.LINE_AA, _SUBPIXEL_BITS)


def text_scale(width_px: int) -> float:
    """How large the overlays' text is on an image ``width_px`` wide: 1 at 640 px, from 0.6 to 3."""
    return float(np.clip(width_px / 640.0, 0.6, 3.0))


def _thickness(scale: float) -> int:
    return 1 if scale < 1.0 else 2


def draw_text_lines(image: np.ndarray, lines: list[str], origin: tuple[int, int] = (8, 8), scale: float = 0.5) -> None:
    """Text on a darkened band, one string per line, from the top-left ``origin``."""
    lines = [line for line in lines if line]
    if not lines:
        return
    thickness = _thickness(scale)
    (_, height), baseline = cv2.getTextSize("Ag", _FONT, scale, thickness)
    step = height + baseline + round(4 * scale / 0.5)
    width = max(cv2.getTextSize(line, _FONT, scale, thickness)[0][0] for line in lines)
    x0, y0 = origin
    band = image[y0 : y0 + step * len(lines) + 4, x0 : x0 + width + 8]
    band[:] = (band * 0.35).astype(image.dtype)
    for row, line in enumerate(lines):
        cv2.putText(image, line, (x0 + 4, y0 + 2 + height + row * step), _FONT, scale, _WHITE, thickness, cv2.LINE_AA)


def status_lines(
    time_s: float, controller: str, position_error: float, rotation_error_deg: float, info: dict, width_px: int,
    scale: float = 0.5,
) -> list[str]:
    """The status text: time, controller and pose error, then the controller's internals, wrapped to ``width_px``
    at the text ``scale``."""
    items = [f"t {time_s:6.2f} s", controller, f"pose error {position_error:.4f} m  {rotation_error_deg:.2f} deg"]
    items += [f"{key} {value:.3g}" for key, value in info.items() if np.isfinite(value)]
    lines, current = [], ""
    for index, item in enumerate(items):
        candidate = f"{current}   {item}" if current else item
        fits = cv2.getTextSize(candidate, _FONT, scale, _thickness(scale))[0][0] <= width_px - 24
        if current and (not fits or index == 3):  # the internals start a line of their own
            lines.append(current)
            candidate = item
        current = candidate
    return lines + ([current] if current else [])


# -- the recorder -------------------------------------------------------------------------------


def _rendered_sensor(sim) -> RenderedSensor | None:
    """The simulation's rendered camera, inside the frame rate, latency and noise (None: the analytic sensor)."""
    sensor = getattr(sim.sensor, "sensor", None)
    return sensor if isinstance(sensor, RenderedSensor) else None


def _lens(sim) -> Distortion | None:
    """The lens the rendered camera's images are distorted by (None: pinhole images)."""
    sensor = _rendered_sensor(sim)
    return None if sensor is None else sensor.distortion


class VideoRecorder:
    """Write a run to an mp4: the eye view with overlays beside an external view.

    ``fps``: output frame rate. ``every``: None writes frames on a fixed sim-time
    clock (one per 1/fps s, repeating a control step when the control period is
    longer), so the video plays in real time; an int writes every ``every``-th
    control step instead. ``size``: (width, height) to scale the composed frame
    to (None: eye camera size plus the external view at the same height).
    ``overview``: False leaves the external view out. ``pretty``: shadows and
    multisampling (slower; see vsim.sim.render). ``verify``: read the file back
    after closing and raise :class:`VideoError` unless it holds every frame. ``keep_partial``: a run that
    stops on an exception or Ctrl-C ends the file with the frames so far (True) or leaves no file (False:
    ``vsim run``, whose outputs are all or nothing). ``commit_on_close``: False leaves the finished, verified file
    under its temporary name until :meth:`commit` renames it (``vsim run`` renames it with its other outputs, signals
    held back) or :meth:`discard` removes it.
    """

    def __init__(
        self,
        path: str | Path,
        fps: float = 30.0,
        every: int | None = None,
        size: tuple[int, int] | None = None,
        overview: bool = True,
        pretty: bool = False,
        quality: float = 6.0,
        verify: bool = True,
        keep_partial: bool = True,
        commit_on_close: bool = True,
    ):
        if not fps > 0:
            raise ValueError(f"video fps must be positive, got {fps}")
        if every is not None and (int(every) != every or every < 1):
            raise ValueError(f"video every must be a positive whole number of control steps, got {every}")
        if size is not None and (len(size) != 2 or min(size) < 2):
            raise ValueError(f"video size must be (width, height) of at least 2 px each, got {size}")
        self.path = Path(path)
        self.fps = float(fps)
        self.every = None if every is None else int(every)
        self.size = None if size is None else (int(size[0]), int(size[1]))
        self.show_overview = overview
        self.pretty = pretty
        self.quality = quality
        self.verify = verify
        self.keep_partial = keep_partial
        self.commit_on_close = commit_on_close
        self._finished = False  # the temporary file is whole and verified, not yet renamed
        self.frames_written = 0
        self.frame_size: tuple[int, int] | None = None  # (width, height) of the written frames
        self.closed = False
        self._steps_seen = 0
        self._unshown = None  # (simulation, record) of the last step seen, when it has no frame yet
        self._start_time: float | None = None
        self._trails: list[np.ndarray] = []
        self._camera_path: list[np.ndarray] = []
        self._renderer: CameraRenderer | None = None
        self._view: ExternalView | None = None
        self._writer = None
        self._temporary: Path | None = None  # the file ffmpeg writes, renamed to path once complete

    # -- observer interface
    def on_step(self, sim, step) -> None:
        """One control step (a StepRecord); the video shows world 0 of the simulation."""
        if self.closed:
            raise VideoError(f"{self.path}: the recorder is closed; make a new VideoRecorder for each run")
        record = step.row(0)
        if not len(record.worlds):
            return
        measured = np.array(record.measured_pixels[0], dtype=float)
        lens = _lens(sim)  # the measurement is undistorted: its marks drawn where the lens put them, once a step
        self._trails.append(measured if lens is None else lens.distort(measured))
        self._camera_path.append(record.camera_in_world[0][:3, 3].copy())
        time_s = float(record.time[0])
        if self._start_time is None:
            self._start_time = time_s
        count = self._frames_for_step(time_s)
        self._steps_seen += 1
        self._unshown = (sim, record) if count == 0 else None
        if count == 0:
            return
        frame = self.compose(sim, record)
        self._write(frame, count)

    def _frames_for_step(self, time_s: float) -> int:
        if self.every is not None:
            return 1 if self._steps_seen % self.every == 0 else 0
        return frames_due(time_s, self._start_time, self.fps, self.frames_written)

    def close(self) -> None:
        """Finish the file (idempotent): verify that the temporary file holds every frame written, then rename it
        to ``path`` (so ``path`` is never a partial video); a failed video leaves no file."""
        if self.closed:
            return
        self.closed = True
        try:
            if self._writer is not None:
                if self._unshown is not None:  # the run's last step, which the frame rate skipped: the last frame
                    self._write(self.compose(*self._unshown), 1)
                    self._unshown = None
                with signals_deferred():
                    self._finish()
        finally:
            self._release_renderer()

    def abort(self) -> None:
        """The run stopped on an exception: finish the file with the frames so far (``keep_partial``) or leave
        none (idempotent, as :meth:`close`)."""
        if self.keep_partial or self.closed:
            self.close()
            return
        self.closed = True
        try:
            if self._writer is not None:
                with signals_deferred():
                    try:
                        self._writer.close()
                    finally:
                        self._temporary.unlink(missing_ok=True)
        finally:
            self._release_renderer()

    def _release_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def _finish(self) -> None:
        try:
            self._writer.close()
            if self.verify:
                check_video(self._temporary, self.frames_written, self.path)
            self._finished = True
            if self.commit_on_close:
                self.commit()
        except BaseException:
            self._temporary.unlink(missing_ok=True)
            raise

    def commit(self) -> None:
        """Rename the finished file to ``path`` (once; nothing before the file is finished)."""
        if self._finished:
            os.replace(self._temporary, self.path)
            self._finished = False

    def discard(self) -> None:
        """Remove a finished file not yet renamed (idempotent)."""
        if self._finished:
            self._temporary.unlink(missing_ok=True)
            self._finished = False

    # -- frames
    def compose(self, sim, record) -> np.ndarray:
        """One video frame (H, W, 3) uint8 RGB for the current step (``record``: world 0's StepRecord)."""
        if self._renderer is None:
            self._renderer = _make_renderer(sim.scene, self.pretty)
        sim.worlds.load(0)
        eye = self._eye_panel(sim, record)
        panels = [eye]
        if self.show_overview:
            panels.append(self._overview_panel(sim, record))
        frame = np.hstack(panels)
        if self.size is not None and (frame.shape[1], frame.shape[0]) != self.size:
            frame = cv2.resize(frame, self.size, interpolation=cv2.INTER_AREA)
        return even_padded(frame)

    @staticmethod
    def _overview_size(scene: Scene) -> tuple[int, int]:
        """4:3 at the eye image's height, rounded to even."""
        height = scene.camera.height
        return 2 * round(height * 2 / 3), height

    def _eye_panel(self, sim, record) -> np.ndarray:
        sensor = _rendered_sensor(sim)
        if sensor is not None and 0 in sensor.last_images:  # the image its detector read
            image = sensor.last_images[0].copy()
        else:
            image = self._renderer.rgb()
        goal = np.asarray(sim.controller.goal.pixels[0], dtype=float)
        lens = None if sensor is None else sensor.distortion
        draw_features(image, np.asarray(_thinned(self._trails, _MAX_TRAIL_POINTS)), goal if lens is None else lens.distort(goal), sim.target.colours)
        pose = Pose.from_matrix(record.target_in_camera[0])
        position_error, rotation_error = pose.distance_to(sim.goal_pose[0])
        info = {"valid": float(record.valid[0]), **{key: column[0] for key, column in record.info.items()}}
        scale = text_scale(image.shape[1])
        lines = status_lines(
            record.time[0], sim.controller.name, position_error, math.degrees(rotation_error), info, image.shape[1],
            0.5 * scale,
        )
        draw_text_lines(image, lines, scale=0.5 * scale)
        draw_text_lines(
            image, ["camera view: ring goal  dot measured  line trail"], (8, image.shape[0] - round(30 * scale)), 0.45 * scale
        )
        return image

    def _overview_panel(self, sim, record) -> np.ndarray:
        scene = sim.scene
        goal = sim.goal_pose[0]
        goal_camera = goal.inverse()  # the target sits at the world origin
        camera_in_world = Pose.from_matrix(record.camera_in_world[0])
        frustum = frustum_lines(camera_in_world, sim.camera, max(float(record.target_in_camera[0][2, 3]), 0.05))
        goal_frustum = frustum_lines(goal_camera, sim.camera, max(float(goal.d[2]), 0.05))
        if self._view is None or not frames_point(self._view, camera_in_world.d):
            # framed at the start, and framed again (zoomed out over the whole path) when the camera leaves the panel
            side = np.asarray(scene.model.camera(OVERVIEW_CAMERA).pos, dtype=float)
            corners = np.array([end for _, end in frustum[:4] + goal_frustum[:4]])
            self._view = external_view(
                np.zeros(3), [self._camera_path[0], goal_camera.d, camera_in_world.d], sim.target.rho, side,
                float(scene.model.vis.global_.fovy), self._overview_size(scene),
                also_show=np.vstack([corners, *self._camera_path]),
            )
        view = self._view
        image = view.turned(self._renderer.overview(*view.render_size, camera=view.mjv_camera()))
        draw_world_segments(image, view, goal_frustum, _GOAL_RGB, 1)
        draw_world_segments(image, view, _path_segments(self._camera_path), _PATH_RGB, 2)
        draw_world_segments(image, view, frustum, _FRUSTUM_RGB, 2)
        apex, in_front = view.project(camera_in_world.d)
        if in_front[0]:
            cv2.circle(image, tuple(_fixed(apex[0])), 5 * _SUBPIXEL, _FRUSTUM_RGB, -1, cv2.LINE_AA, _SUBPIXEL_BITS)
        draw_text_lines(
            image, ["external view: camera (yellow), goal (green), path (blue)"], scale=0.45 * text_scale(image.shape[1])
        )
        return image

    def _write(self, frame: np.ndarray, count: int) -> None:
        if self._writer is None:
            self._open(frame)
        if (frame.shape[1], frame.shape[0]) != self.frame_size:
            raise VideoError(f"{self.path}: frame size changed from {self.frame_size} to {frame.shape[1::-1]}")
        data = np.ascontiguousarray(frame)
        for _ in range(count):
            with signals_deferred():
                self._writer.send(data)
                self.frames_written += 1

    def _open(self, frame: np.ndarray) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.frame_size = (frame.shape[1], frame.shape[0])
        self._temporary = temporary_path(self.path)
        self._writer = imageio_ffmpeg.write_frames(
            str(self._temporary), self.frame_size, pix_fmt_in="rgb24", pix_fmt_out="yuv420p", fps=self.fps,
            codec="libx264", quality=self.quality, macro_block_size=2, ffmpeg_log_level="error",
        )
        self._writer.send(None)


def check_video(path: str | Path, expected_frames: int, name: str | Path | None = None) -> int:
    """Decode the video at ``path``; raise VideoError (about ``name``, default ``path``) unless it holds
    ``expected_frames``. Returns the count."""
    path = Path(path)
    name = path if name is None else name
    if not path.is_file() or path.stat().st_size == 0:
        raise VideoError(
            f"{name}: ffmpeg wrote no video ({expected_frames} frames were sent); "
            "check that the name ends in .mp4 and that the frame size is even"
        )
    try:
        frames, _ = imageio_ffmpeg.count_frames_and_secs(str(path))
    except RuntimeError as error:
        raise VideoError(f"{name}: the written video cannot be read back: {error}") from None
    if frames != expected_frames:
        raise VideoError(f"{name}: incomplete video: {expected_frames} frames sent, the file holds {frames}")
    return frames


def _thinned(items: list, most: int) -> list:
    """At most ``most`` + 1 of ``items``, every k-th from the first (k as small as that allows), and always the last."""
    if len(items) < 2:
        return list(items)
    stride = max(1, math.ceil((len(items) - 1) / most))
    picked = items[::stride]
    if picked[-1] is not items[-1]:
        picked.append(items[-1])
    return picked


def _path_segments(positions: list[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Consecutive segments through at most _MAX_PATH_SEGMENTS + 1 of the camera positions (always the last)."""
    picked = _thinned(positions, _MAX_PATH_SEGMENTS)
    return list(zip(picked[:-1], picked[1:]))
