"""Run videos: valid H.264 mp4s with one frame per tick of the output clock, even sizes, and
playable files after an exception or Ctrl-C in the middle of a run."""
import math
import os
import signal
import threading
import time

import imageio.v2 as imageio
import cv2
import numpy as np
import pytest

import vsim  # noqa: F401  (chooses the GL back end before mujoco is imported)
import mujoco

from vsim.controllers.base import Command, Controller, register
from vsim.math.se3 import Pose, rot_z
from vsim.run.runner import Simulation, run_simulation
from vsim.run.atomic import signals_deferred
from vsim.run.scenario import load_scenario, parse_scenario
from vsim.run.video import (
    external_view,
    frames_point,
    ExternalView,
    VideoError,
    VideoRecorder,
    check_video,
    even_padded,
    frames_due,
)
from vsim.vision.fiducials import TagDetector, TagLayout
from vsim.sim.render import CameraRenderer


@register
class VideoTestTwist(Controller):
    """Test-only: a constant camera twist; raises or sends itself Ctrl-C at ``fail_at`` seconds if asked."""

    name = "test_video_constant_twist"
    description = "constant twist (tests only)"
    targets = ("polyhedron_face",)
    default_gains = {"fail_at": -1.0, "failure": "none"}

    def step(self, measurement, camera_twist):
        if 0.0 <= self.gains["fail_at"] <= measurement.time.min():
            if self.gains["failure"] == "sigint":
                os.kill(os.getpid(), signal.SIGINT)
            else:
                raise RuntimeError("controller failed on purpose")
        twist = np.tile([0.05, 0.0, 0.1, 0.0, 0.0, 0.2], (len(measurement), 1))
        return Command.of("twist", twist, np.ones(len(measurement), dtype=bool), nf=measurement.time)


def make_scenario(duration_s=1.0, control_period_steps=10, mode="kinematic", sensing="analytic", **gains):
    return parse_scenario({
        "target": {"type": "polyhedron_face"},
        "controller": {"type": "test_video_constant_twist", "gains": gains},
        "initial": {"target_in_camera": {"position": [0.05, 0.0, 1.0], "rotation": {"axis": [0, 0, 1], "angle_deg": 20}}},
        "goal": {"target_in_camera": {"position": [0.0, 0.0, 0.8]}},
        "dynamics": {"mode": mode, "control_period_steps": control_period_steps},
        "sensing": {"mode": sensing},
        "duration_s": duration_s,
    })


def make_sim(duration_s=1.0, control_period_steps=10, mode="kinematic", **gains) -> Simulation:
    return Simulation(make_scenario(duration_s, control_period_steps, mode, **gains))


def read_frames(path) -> tuple[list[np.ndarray], dict]:
    with imageio.get_reader(path) as reader:
        return [frame for frame in reader], reader.get_meta_data()


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One 1 s second-order run recorded at 10 fps with both panels: (recorder, simulation, result)."""
    recorder = VideoRecorder(tmp_path_factory.mktemp("video") / "run.mp4", fps=10)
    sim = make_sim(mode="second_order")
    (result,) = run_simulation(sim, [recorder])
    return recorder, sim, result


def test_video_is_an_h264_mp4_with_one_frame_per_clock_tick(recorded):
    recorder, _, _ = recorded
    frames, meta = read_frames(recorder.path)
    assert recorder.frames_written == len(frames) == math.floor(1.0 * 10) + 1
    assert meta["codec"] == "h264" and meta["fps"] == pytest.approx(10)
    width, height = recorder.frame_size
    assert width % 2 == 0 and height % 2 == 0
    assert (width, height) == (640 + 640, 480)  # eye view and external view side by side
    assert all(frame.shape == (height, width, 3) for frame in frames)


def test_recording_leaves_the_run_unchanged(recorded):
    _, _, result = recorded
    (plain,) = run_simulation(make_sim(mode="second_order"))
    assert np.array_equal(result.trajectory.target_in_camera, plain.trajectory.target_in_camera)


def test_goal_marks_are_drawn_at_the_goal_pixels(recorded):
    recorder, sim, _ = recorded
    frame = read_frames(recorder.path)[0][0].astype(float)
    u, v = np.round(sim.controller.goal.pixels[0, 0]).astype(int)  # world 0's feature 0, red
    ring = frame[v - 10 : v + 11, u - 10 : u + 11]
    distance = np.hypot(*np.meshgrid(np.arange(-10, 11), np.arange(-10, 11)))
    on_ring = ring[(distance > 8) & (distance < 10)]
    assert on_ring[:, 0].mean() > 150 and on_ring[:, 1:].mean() < 100


def test_the_external_view_shows_the_camera_frustum(recorded):
    recorder, _, _ = recorded
    overview = read_frames(recorder.path)[0][-1][:, 640:].astype(float)
    yellow = (overview[..., 0] > 180) & (overview[..., 1] > 150) & (overview[..., 2] < 100)
    assert yellow.sum() > 500


def test_a_truncated_file_fails_the_check(recorded, tmp_path):
    recorder, _, _ = recorded
    assert check_video(recorder.path, recorder.frames_written) == recorder.frames_written
    with pytest.raises(VideoError, match="incomplete"):
        check_video(recorder.path, recorder.frames_written + 1)
    cut = tmp_path / "cut.mp4"
    data = recorder.path.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(VideoError):
        check_video(cut, recorder.frames_written)
    with pytest.raises(VideoError, match="no video"):
        check_video(tmp_path / "missing.mp4", 1)


@pytest.mark.slow
def test_a_video_of_several_worlds_shows_world_0(tmp_path):
    """The rendered sensor loads every world's state in turn; the video still shows world 0's, frame for frame
    the video of world 0 run alone (the same frames make the same H.264 file)."""
    scenario = make_scenario(duration_s=0.3, sensing="rendered")
    alone = Simulation(scenario)
    other = Pose(rot_z(-0.4), [-0.08, 0.05, 1.2])
    together = Simulation(scenario, poses=(Pose.stack([alone.initial_pose[0], other]), Pose.stack([alone.goal_pose[0]] * 2)))
    paths = [tmp_path / "alone.mp4", tmp_path / "together.mp4"]
    for sim, path in zip((alone, together), paths):
        try:
            run_simulation(sim, [VideoRecorder(path, fps=10)])
        finally:
            sim.close()
    assert paths[0].read_bytes() == paths[1].read_bytes()


def test_the_eye_panel_is_the_image_the_rendered_camera_took(tmp_path):
    """With the rendered sensor the eye panel is the image its detector read (image noise and lens distortion
    drawn), not the ideal render; the measured marks, undistorted by the sensor, are drawn where the lens put
    them. Old: the ideal render, so a video never showed the noise or the lens a run measured through."""
    scenario = parse_scenario({
        "target": {"type": "polyhedron_face"}, "controller": {"type": "ibvs"}, "duration_s": 0.01,
        "initial": {"target_in_camera": {"position": [0.12, 0.08, 0.7], "rotation": {"axis": [0, 0, 1], "angle_deg": 20}}},
        "goal": {"target_in_camera": {"position": [0.0, 0.0, 0.8]}},
        "sensing": {"mode": "rendered", "image_noise": 4, "distortion": [-0.3, 0.1]},
    })
    sim = Simulation(scenario)
    frames = []

    class Kept(VideoRecorder):
        def _write(self, frame, count):
            frames.append((frame, sim.sensor.sensor.last_images[0].copy(), self._renderer.rgb()))

    try:
        (result,) = run_simulation(sim, [Kept(tmp_path / "eye.mp4", overview=False)])
        lens = sim.sensor.sensor.distortion
        frame, taken, ideal = frames[0]
        assert (frame == taken).all(-1).mean() > 0.85 and (frame == ideal).all(-1).mean() < 0.05
        measured = result.trajectory.measured_pixels[0]
        seen = lens.distort(measured)
        assert np.isfinite(measured).all() and np.linalg.norm(seen - measured, axis=-1).max() > 4.0
        for pixel, colour in zip(seen, sim.target.colours):
            u, v = np.round(pixel).astype(int)
            assert np.array_equal(frame[v, u], colour)
    finally:
        sim.close()


def test_long_control_periods_repeat_frames_to_play_in_real_time(tmp_path):
    recorder = VideoRecorder(tmp_path / "slow.mp4", fps=30, overview=False)
    run_simulation(make_sim(duration_s=0.5, control_period_steps=100), [recorder])
    assert recorder.frames_written == check_video(recorder.path, recorder.frames_written) == 16


def test_every_writes_every_nth_control_step(tmp_path):
    recorder = VideoRecorder(tmp_path / "every.mp4", fps=30, every=3, overview=False)
    (result,) = run_simulation(make_sim(duration_s=0.5, control_period_steps=100), [recorder])
    assert result.metrics.steps == 6
    assert recorder.frames_written == check_video(recorder.path, recorder.frames_written) == 3  # steps 0 and 3, and the last, 5


def test_the_last_frame_shows_the_runs_last_step(tmp_path):
    """Old: a run ending between two frame ticks (converged, diverged, a short run) lost its end: a 0.01 s run's
    one frame showed t = 0."""
    recorder = VideoRecorder(tmp_path / "short.mp4", fps=30, overview=False)
    (result,) = run_simulation(make_sim(duration_s=0.01), [recorder])
    assert result.metrics.steps == 2 and recorder.frames_written == check_video(recorder.path, recorder.frames_written) == 2


def test_odd_frame_sizes_are_padded_to_even(tmp_path):
    recorder = VideoRecorder(tmp_path / "odd.mp4", fps=10, size=(321, 241), overview=False)
    run_simulation(make_sim(duration_s=0.2), [recorder])
    assert recorder.frame_size == (322, 242)
    frames, _ = read_frames(tmp_path / "odd.mp4")
    assert len(frames) == 3 and frames[0].shape == (242, 322, 3)
    assert even_padded(np.zeros((3, 5, 3), np.uint8)).shape == (4, 6, 3)


def test_an_exception_mid_run_still_leaves_a_playable_file(tmp_path):
    path = tmp_path / "failed.mp4"
    recorder = VideoRecorder(path, fps=20, overview=False)
    with pytest.raises(RuntimeError, match="on purpose"):
        run_simulation(make_sim(duration_s=2.0, fail_at=0.475), [recorder])
    frames, _ = read_frames(path)
    assert len(frames) == recorder.frames_written == 11  # t = 0 .. 0.45 s, then the last step seen (0.47 s)
    recorder.close()  # idempotent


@pytest.fixture
def ctrl_c_raises():
    """SIGINT raises KeyboardInterrupt here even where the test runner was started with SIGINT ignored."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def test_ctrl_c_mid_run_still_leaves_a_playable_file(tmp_path, ctrl_c_raises):
    path = tmp_path / "interrupted.mp4"
    recorder = VideoRecorder(path, fps=20, overview=False)
    with pytest.raises(KeyboardInterrupt):
        run_simulation(make_sim(duration_s=2.0, fail_at=0.2, failure="sigint"), [recorder])
    frames, _ = read_frames(path)
    assert 0 < len(frames) == recorder.frames_written


def test_ctrl_c_is_held_back_until_the_block_ends_even_with_other_threads(ctrl_c_raises):
    release = threading.Event()
    bystander = threading.Thread(target=release.wait)  # the OS may hand a process's SIGINT to any thread
    bystander.start()
    reached_end_of_block = False
    try:
        with pytest.raises(KeyboardInterrupt):
            with signals_deferred():
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)  # the signal arrives and Python's handler runs in here
                reached_end_of_block = True
    finally:
        release.set()
        bystander.join()
    assert reached_end_of_block
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_frame_clock():
    assert [frames_due(t, 0.0, 30.0, n) for t, n in [(0.0, 0), (0.01, 1), (0.0334, 1), (0.1, 2)]] == [1, 0, 1, 2]
    with pytest.raises(ValueError):
        VideoRecorder("x.mp4", fps=0)
    with pytest.raises(ValueError):
        VideoRecorder("x.mp4", every=0)


def test_external_view_axes_are_mujocos_free_camera():
    sim = make_sim(duration_s=0.1)
    view = ExternalView(np.array([0.1, -0.2, -0.4]), 2.3, 37.0, -24.0, 45.0, (640, 480), 0)
    scene = mujoco.MjvScene(sim.scene.model, maxgeom=100)
    mujoco.mjv_updateScene(
        sim.scene.model, sim.scene.data, mujoco.MjvOption(), None, view.mjv_camera(), mujoco.mjtCatBit.mjCAT_ALL, scene
    )
    viewpoint, forward, up, _ = view.axes()
    gl_camera = mujoco.mjv_averageCamera(scene.camera[0], scene.camera[1])  # mono: between the stereo eyes
    np.testing.assert_allclose(gl_camera.pos, viewpoint, atol=1e-6)
    np.testing.assert_allclose(gl_camera.forward, forward, atol=1e-6)
    np.testing.assert_allclose(gl_camera.up, up, atol=1e-6)
    assert gl_camera.frustum_top / gl_camera.frustum_near == pytest.approx(math.tan(math.radians(22.5)), rel=1e-5)


@pytest.mark.parametrize("quarter_turns", [0, 1, -1, 2])
def test_world_points_project_onto_their_rendered_image(quarter_turns):
    sim = make_sim(duration_s=0.1)
    size = (640, 480) if quarter_turns in (0, 2) else (480, 640)
    view = ExternalView(np.zeros(3), 0.7, 30.0, 60.0, float(sim.scene.model.vis.global_.fovy), size, quarter_turns)
    far = sim.scene.states_at(Pose.stack([Pose(np.eye(3), [0.0, 0.0, 50.0])]))[0]
    sim.scene.load(far)  # the camera body out of the way: it would hide the tags' middles
    with CameraRenderer(sim.scene) as renderer:
        image = view.turned(renderer.overview(*size, camera=view.mjv_camera())).astype(float)
    assert image.shape == (480, 640, 3)
    grey = cv2.cvtColor(image.astype(np.uint8), cv2.COLOR_RGB2GRAY)
    found = TagDetector(TagLayout.of(sim.target)).corners(grey)  # (T, 4, 2) the printed tags' corners
    seen = np.isfinite(found).all(axis=(1, 2))
    assert seen.sum() >= 3
    printed = np.array([sheet.to_body(tag.corners()) for sheet in sim.target.sheets for tag in sheet.tags])
    pixel, in_front = view.project(printed[seen].reshape(-1, 3))  # the target sits at the world origin
    assert in_front.all()
    gap = pixel - found[seen].reshape(-1, 2)
    assert np.abs(gap).max() < 0.8 and np.abs(gap.mean(axis=0)).max() < 0.15, gap.mean(axis=0)  # was 0.5 px off


def test_the_external_view_frames_the_camera_again_when_it_leaves(tmp_path):
    """Old: framed once at the first frame: IBVS's 180 deg retreat to 20 m left the panel, camera and path."""
    from vsim.resources import scenarios_dir

    recorder = VideoRecorder(tmp_path / "retreat.mp4", fps=30)
    simulation = Simulation(load_scenario(scenarios_dir() / "classical" / "ibvs_rot180.yaml"))
    (result,) = run_simulation(simulation, [recorder])
    assert result.metrics.termination == "too_far" and result.metrics.final_position_error_m > 10.0
    assert frames_point(recorder._view, result.trajectory.camera_in_world[-1][:3, 3])
    assert frames_point(recorder._view, result.trajectory.camera_in_world[0][:3, 3])


def test_the_external_view_puts_the_camera_left_of_the_target_whatever_its_side():
    """Old: the view was turned by the size of the line of sight's screen components, not their signs: paper 002's
    camera came out on the right."""
    rng = np.random.default_rng(3)
    for direction in rng.normal(size=(40, 3)):
        camera = 1.5 * direction / np.linalg.norm(direction)
        view = external_view(np.zeros(3), [camera, 0.6 * camera], 0.1, np.array([2.0, -2.0, 1.5]), 45.0, (640, 480))
        (camera_pixel, target_pixel), in_front = view.project(np.array([camera, np.zeros(3)]))
        assert in_front.all() and camera_pixel[0] < target_pixel[0], (direction, view.quarter_turns)


def test_the_trails_and_the_path_are_drawn_through_a_bounded_number_of_steps():
    """Old: every frame drew the features' whole trail (19.6 ms a frame 30,000 steps into a run, 7 s at 360,000)."""
    from vsim.run import video

    steps = [np.full((4, 2), float(k)) for k in range(30_001)]
    picked = video._thinned(steps, video._MAX_TRAIL_POINTS)
    assert len(picked) <= video._MAX_TRAIL_POINTS + 1 and picked[0] is steps[0] and picked[-1] is steps[-1]
    assert len({float(b[0, 0] - a[0, 0]) for a, b in zip(picked[:-2], picked[1:-1])}) == 1  # evenly strided
    assert video._thinned(steps[:50], video._MAX_TRAIL_POINTS) == steps[:50]  # a short run's trail: every step
    assert len(video._path_segments(steps)) <= video._MAX_PATH_SEGMENTS
