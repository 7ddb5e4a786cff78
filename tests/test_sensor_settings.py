"""Frame rate holding, latency and seeded pixel noise, per world, alike on the analytic and the rendered sensor."""
from types import SimpleNamespace

import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math.se3 import Pose, rot_x
from vsim.math.sphere_map import camera_map
from vsim.measurement import Measurement
from vsim.run.scenario import SensingSpec
from vsim.run.sensors import AnalyticSensorAdapter
from vsim.sensing.rendered import RenderedSensor
from vsim.sensing.settings import SampledSensor, SensorSettings
from vsim.sim.scene import Scene
from vsim.sim.worlds import Worlds
from vsim.targets import MarkedSphere, PolyhedronFace

CAMERA = Camera.from_fovy(320, 240, np.deg2rad(45.0))
DT = 0.01  # control period of the tests (s)


class ClockSensor:
    """A fake sensor: in world w feature 0 sits at u = 100 * time + w, feature 1 is never seen; counts its frames."""

    def __init__(self):
        self.frames = 0

    def measure(self, truth) -> Measurement:
        count = len(truth.worlds)
        self.frames += count
        pixels = np.full((count, 2, 2), np.nan)
        pixels[:, 0] = np.column_stack([100.0 * truth.time + truth.worlds, np.full(count, 50.0)])
        return Measurement(truth.time, pixels, np.tile([True, False], (count, 1)), truth.worlds)


class Clock(SimpleNamespace):
    """The part of a TrueState the fake sensor reads: the worlds and their time."""

    def select(self, rows):
        return Clock(worlds=self.worlds[rows], time=self.time[rows])


def clock(worlds, time):
    return Clock(worlds=np.asarray(worlds), time=np.full(len(worlds), float(time)))


def run(sensor: SampledSensor, steps: int, worlds=(0,)) -> list[Measurement]:
    return [sensor.measure(clock(worlds, k * DT)) for k in range(steps)]


def test_every_call_is_a_frame_without_a_rate():
    inner = ClockSensor()
    out = run(SampledSensor(inner, SensorSettings(), [0]), 5)
    assert inner.frames == 5
    assert [m.time[0] for m in out] == [k * DT for k in range(5)]


def test_frames_are_held_between_frame_times():
    inner = ClockSensor()
    out = run(SampledSensor(inner, SensorSettings(rate_hz=10.0), [0]), 35)
    assert inner.frames == 4  # at 0, 0.1, 0.2, 0.3 s
    times = np.array([m.time[0] for m in out])
    assert np.allclose(times, np.floor(np.arange(35) * DT * 10 + 1e-9) / 10)
    assert [m.frame[0] for m in out[::10]] == [0, 1, 2, 3]
    assert out[14].delivered[0] == pytest.approx(0.14)


def test_frames_keep_their_times_over_long_float_sums_of_dt():
    """Times are float sums of dt (MuJoCo's clock; numpy's cumsum adds in the same order): over 400 s of 1 ms steps
    they fall 2.5e-9 s behind k dt, and a fixed 1e-9 s slack took the 50 Hz frame due at 334.60 s one 100 Hz control
    step late, and every frame after it. Now every frame is taken at its time (an hour of 0.1 ms steps, the most
    a run may take, was checked the same way when this was written: 3.6e7 sums, too slow for the suite)."""
    for dt, steps_per_control in ((1e-3, 10), (1e-4, 100)):
        times = np.cumsum(np.concatenate([[0.0], np.full(round(400.0 / dt), dt)]))[::steps_per_control]
        sensor = SampledSensor(ClockSensor(), SensorSettings(rate_hz=50.0), [0])
        slots = np.array([sensor._due_slots(np.array([0]), time[None])[0] for time in times])
        taken = np.flatnonzero(slots >= 0)
        assert np.array_equal(taken, np.arange(0, len(slots), 2)) and np.array_equal(slots[taken], np.arange(len(taken)))


def test_frames_missed_between_slow_calls_are_skipped():
    sensor = SampledSensor(ClockSensor(), SensorSettings(rate_hz=100.0), [0])
    out = [sensor.measure(clock([0], t)) for t in (0.0, 0.035, 0.07)]
    assert [m.frame[0] for m in out] == [0, 3, 7]


def test_latency_delivers_frames_late_and_the_first_frame_stands_in_before():
    out = run(SampledSensor(ClockSensor(), SensorSettings(rate_hz=10.0, latency_frames=2), [0]), 50)
    frames = [m.frame[0] for m in out]
    assert frames[:30] == [0] * 30  # frames 0 (and its stand-in) until frame 2 is taken at 0.2 s
    assert frames[30] == 1 and frames[40] == 2  # at 0.3 s frame 1 (taken at 0.1 s) arrives
    assert out[45].time[0] == pytest.approx(0.2)


def test_each_world_keeps_its_own_clock_latency_and_noise():
    """Three worlds, one reset late and measured in another order: each sees what it would see alone."""
    settings = SensorSettings(rate_hz=10.0, latency_frames=1, noise_px=1.0)
    together = SampledSensor(ClockSensor(), settings, [5, 6, 7])
    alone = [SampledSensor(ClockSensor(), settings, [5, 6, 7]) for _ in range(3)]  # alone[w] measures only world w
    for k in range(40):
        time = k * DT
        if k == 13:
            together.reset(np.array([1]))
            alone[1].reset(np.array([1]))
        worlds = np.array([2, 0, 1]) if k % 2 else np.array([0, 1, 2])
        batch = together.measure(clock(worlds, time))
        assert np.array_equal(batch.worlds, worlds)
        for row, world in enumerate(worlds.tolist()):
            single = alone[world].measure(Clock(worlds=np.array([world]), time=np.array([time])))
            assert batch.frame[row] == single.frame[0] and batch.time[row] == single.time[0]
            assert np.array_equal(batch.pixels[row], single.pixels[0], equal_nan=True)


def test_noise_is_seeded_and_same_seed_gives_same_numbers():
    settings = SensorSettings(noise_px=2.0)
    first = run(SampledSensor(ClockSensor(), settings, [7]), 20)
    second = run(SampledSensor(ClockSensor(), settings, [7]), 20)
    other = run(SampledSensor(ClockSensor(), settings, [8]), 20)
    a = np.array([m.pixels[0, 0] for m in first])
    assert np.array_equal(a, np.array([m.pixels[0, 0] for m in second]))
    assert not np.allclose(a, np.array([m.pixels[0, 0] for m in other]))
    assert all(np.isnan(m.pixels[0, 1]).all() and not m.visible[0, 1] for m in first)  # missing stays missing


class TagClockSensor(ClockSensor):
    """The fake sensor with one detected tag, its corners at (100 * time + w, 50) + the unit square, and a
    second tag missing."""

    def measure(self, truth) -> Measurement:
        measurement = super().measure(truth)
        corners = np.full((len(truth.worlds), 2, 4, 2), np.nan)
        corners[:, 0] = measurement.pixels[:, :1] + np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
        return measurement.replace(tag_corners=corners)


def test_tag_corners_get_the_noise_too_from_a_second_stream_and_are_held_and_delayed_alike():
    """Each found corner coordinate gets noise_px of noise (seeded; a missing tag stays missing), while the
    features get the very numbers they get without corners; frames held and delivered late carry their corners."""
    settings = SensorSettings(rate_hz=20.0, noise_px=1.5, latency_frames=1)
    with_corners = run(SampledSensor(TagClockSensor(), settings, [4]), 2000)
    without = run(SampledSensor(ClockSensor(), settings, [4]), 2000)
    again = run(SampledSensor(TagClockSensor(), settings, [4]), 2000)
    for a, b, c in zip(with_corners, without, again):
        assert np.array_equal(a.pixels, b.pixels, equal_nan=True) and a.frame == b.frame
        assert np.array_equal(a.tag_corners, c.tag_corners, equal_nan=True)
        assert np.isnan(a.tag_corners[0, 1]).all()
    exact = [TagClockSensor().measure(clock([0], m.time[0])).tag_corners[0, 0] for m in with_corners]
    errors = np.array([m.tag_corners[0, 0] - e for m, e in zip(with_corners, exact)])[::5]  # one row per frame
    assert np.allclose(errors.std(axis=0), 1.5, rtol=0.1) and np.abs(errors.mean(axis=0)).max() < 0.3
    assert not np.allclose(errors[:, 0], errors[:, 1])  # each corner its own draw


def test_reset_restarts_the_noise_and_the_frames():
    sensor = SampledSensor(ClockSensor(), SensorSettings(rate_hz=10.0, noise_px=1.0), [3])
    first = run(sensor, 25)
    sensor.reset()
    again = run(sensor, 25)
    assert all(np.array_equal(a.pixels, b.pixels, equal_nan=True) and a.frame == b.frame for a, b in zip(first, again))


def test_noise_has_the_requested_spread_and_no_bias():
    sensor = SampledSensor(ClockSensor(), SensorSettings(noise_px=1.5), [0])
    errors = np.array([m.pixels[0, 0] - (100.0 * m.time[0], 50.0) for m in run(sensor, 4000)])
    assert np.allclose(errors.std(axis=0), 1.5, rtol=0.05)
    assert np.all(np.abs(errors.mean(axis=0)) < 0.1)


def test_settings_are_checked_and_built_from_a_scenario_spec():
    with pytest.raises(ValueError, match="rate_hz"):
        SensorSettings(rate_hz=0.0)
    with pytest.raises(ValueError, match="noise_px"):
        SensorSettings(noise_px=-1.0)
    with pytest.raises(ValueError, match="latency_frames"):
        SensorSettings(latency_frames=-1)
    assert SensorSettings.from_spec(SensingSpec(rate_hz=10.0, noise_px=3.0, latency_frames=1)) == SensorSettings(10.0, 3.0, 1)


def worlds_at(target, poses: Pose) -> Worlds:
    worlds = Worlds(Scene(target, CAMERA), len(poses))
    worlds.reset(poses)
    return worlds


def test_same_settings_act_alike_on_the_analytic_and_the_rendered_sensor():
    """Same seed, same poses: both pipelines hold frames at the same times and add the same noise."""
    target = PolyhedronFace()
    worlds = worlds_at(target, Pose(np.eye(3)[None], [[0.0, 0.0, 0.8]]))
    settings = SensorSettings(rate_hz=20.0, noise_px=1.0, latency_frames=1)
    rendered = RenderedSensor(worlds, CAMERA)
    renders = []
    original_frame = rendered.renderer.frame
    rendered.renderer.frame = lambda: renders.append(1) or original_frame()
    analytic = SampledSensor(AnalyticSensorAdapter(CAMERA, CAMERA, target), settings, [11])
    through_renderer = SampledSensor(rendered, settings, [11])
    try:
        for k in range(12):
            worlds.reset(Pose(rot_x(0.02 * k)[None], [[0.01 * k, 0.0, 0.8]]))
            worlds.states[:, 0] = k * DT
            truth = worlds.truth(worlds.all)
            a, b = analytic.measure(truth), through_renderer.measure(truth)
            assert a.time == b.time and a.frame == b.frame
            assert np.abs(a.pixels - b.pixels).max() < 0.5  # the same noise on (nearly) the same pixels
    finally:
        through_renderer.close()
    assert len(renders) == 3  # frames at 0, 0.05 and 0.10 s only (every 5th control step)


def test_goal_measurement_is_noise_free_and_immediate():
    target = PolyhedronFace()
    worlds = worlds_at(target, Pose(np.eye(3)[None], [[0.0, 0.0, 0.8]]))
    sensor = SampledSensor(AnalyticSensorAdapter(CAMERA, CAMERA, target), SensorSettings(noise_px=5.0, latency_frames=3), [0])
    truth = worlds.truth(worlds.all)
    goal = sensor.goal_measurement(truth)
    assert np.allclose(goal.pixels, CAMERA.project(truth.target_in_camera.apply(target.points)))


def test_noise_on_the_marked_sphere_moves_Q_and_keeps_lambda_and_s():
    target = MarkedSphere()
    pose = Pose(rot_x(0.2)[None], [[0.03, -0.02, 0.7]])
    truth = worlds_at(target, pose).truth(np.arange(1))
    Q, radius, centre = camera_map(pose, target.radius)
    inner = AnalyticSensorAdapter(CAMERA, CAMERA, target)
    with pytest.raises(ValueError, match="needs the camera"):
        SampledSensor(inner, SensorSettings(noise_px=1.0), [0]).measure(truth)
    y_noisy = SampledSensor(inner, SensorSettings(noise_px=1.0), [0], CAMERA).measure(truth).sphere
    y_exact = SampledSensor(inner, SensorSettings(), [0], CAMERA).measure(truth).sphere
    assert np.allclose(y_exact.Q, Q) and y_exact.radius == pytest.approx(radius, rel=1e-12)
    assert y_noisy.radius == pytest.approx(radius) and np.allclose(y_noisy.centre, centre)
    assert 1e-4 < np.linalg.norm(y_noisy.Q - Q) < 0.2


def test_pixel_noise_is_independent_of_the_random_poses_drawn_from_the_same_seed():
    """Random starts come from default_rng(seed), the noise from the seed's own stream: over 400 seeds the first
    frame's noise is uncorrelated with the start's distance draw (it was 0.8 when both read default_rng(seed))."""
    from vsim.run.runner import Simulation
    from vsim.run.scenario import load_scenario

    scenario = load_scenario("scenarios/sweep_face_ibvs.yaml", ["sensing.noise_px=1.0", "duration_s=0.1"])
    simulation = Simulation(scenario, seeds=list(range(400)))
    try:
        truth = simulation.worlds.truth(simulation.worlds.all)
        noise = (simulation.sensor.measure(truth).pixels - truth.view.pixels)[:, 0, 0]
        low, high = scenario.initial.random.distance
        distance_draw = (np.linalg.norm(simulation.initial_pose.d, axis=-1) - low) / (high - low)
    finally:
        simulation.close()
    ranks = lambda values: values.argsort().argsort()  # noqa: E731
    # the distance's uniform draw and the first normal share their leading bits when they share a stream
    correlation = np.corrcoef(ranks(np.abs(noise)), ranks((8.0 * distance_draw) % 1.0))[0, 1]
    assert abs(correlation) < 0.15, correlation
    assert 0.9 < noise.std() < 1.1


def test_assigning_rows_writes_every_field_by_name_and_refuses_other_fields():
    """Measurement.assign writes each per-row field into its own (extras by name): extras of the same names in
    another order, or of other names, are refused (they were paired by position: written crosswise)."""
    def frame(value, extras):
        return Measurement(np.full(2, value), np.full((2, 1, 2), value), np.ones((2, 1), bool), np.arange(2),
                           frame=np.zeros(2, dtype=np.int64), extras={key: np.full(2, value) for key in extras})

    into = frame(0.0, ("a", "b"))
    into.assign([1], frame(5.0, ("a", "b")), [0])
    assert into.time.tolist() == [0.0, 5.0] and into.extras["a"].tolist() == into.extras["b"].tolist() == [0.0, 5.0]
    for other in (("b", "a"), ("a", "c")):
        with pytest.raises(ValueError, match="the fields differ"):
            into.assign([0], frame(7.0, other))


def test_a_runs_trajectory_records_when_each_measured_frame_was_taken():
    """At 10 Hz with one frame of latency, a 100 Hz loop is handed frame 0 until 0.2 s (its stand-in before frame 1
    arrives), then each frame one frame late: the trajectory's measured_time says so, step by step."""
    from vsim.run.runner import Simulation, run_simulation
    from vsim.run.scenario import load_scenario

    scenario = load_scenario("scenarios/quickstart.yaml", [
        "sensing.mode=analytic", "sensing.rate_hz=10", "sensing.latency_frames=1", "duration_s=0.5",
        "dynamics.dt=0.001", "dynamics.control_period_steps=10", "termination.stop_on_convergence=false",
    ])
    simulation = Simulation(scenario, seeds=[scenario.seed])
    try:
        trajectory = run_simulation(simulation)[0].trajectory
    finally:
        simulation.close()
    taken = np.maximum(np.floor(trajectory.time * 10 + 1e-6) / 10 - 0.1, 0.0)
    assert len(trajectory) == 51 and np.allclose(trajectory.measured_time, taken, atol=1e-9)
    assert trajectory.measured_time[25] == pytest.approx(0.1) and np.all(trajectory.measured_time <= trajectory.time)


class ImageSensor(ClockSensor):
    """The fake sensor with an image per frame (the rendered sensor's last_images): a 1 MB array of the frame's time."""

    def __init__(self):
        super().__init__()
        self.last_images = {}

    def measure(self, truth) -> Measurement:
        for world, time in zip(truth.worlds.tolist(), truth.time.tolist()):
            self.last_images[world] = np.full((512, 512, 4), time)
        return super().measure(truth)


def test_frame_images_are_kept_only_once_asked_for():
    """Old: every frame's image was kept for latency_frames + 1 frames in every run, though only the envs' image
    observation reads them (latency_frames 300 at 1024 x 1024: 920 MB a world in vsim run)."""
    sensor = SampledSensor(ImageSensor(), SensorSettings(latency_frames=3), [0])
    run(sensor, 10)
    assert not any(sensor._image_ring)
    assert sensor.images(np.array([0]))[0][0, 0, 0] == 9 * DT  # before any is kept: the last image taken
    out = [sensor.measure(clock([0], k * DT)) for k in range(10, 20)]
    assert sensor.images(np.array([0]))[0][0, 0, 0] == out[-1].time[0] == 16 * DT  # the frame delivered, 3 late
