"""Frame rate holding, latency and seeded pixel noise, alike on the analytic and the rendered sensor."""
import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math.se3 import Pose, rot_x
from vsim.math.sphere_map import camera_map
from vsim.measurement import Measurement
from vsim.run.scenario import SensingSpec
from vsim.sensing.analytic import AnalyticSensor
from vsim.sensing.rendered import RenderedSensor
from vsim.sensing.settings import SampledSensor, SensorSettings
from vsim.sim.scene import Scene
from vsim.targets import MarkedSphere, PolyhedronFace

CAMERA = Camera.from_fovy(320, 240, np.deg2rad(45.0))
DT = 0.01  # control period of the tests (s)


class ClockSensor:
    """A fake sensor: feature 0 sits at u = 100 * time, feature 1 is never seen; counts its frames."""

    def __init__(self):
        self.frames = 0

    def measure(self, scene, time: float) -> Measurement:
        self.frames += 1
        pixels = np.array([[100.0 * time, 50.0], [np.nan, np.nan]])
        return Measurement(time=time, pixels=pixels, visible=np.array([True, False]))


class AnalyticSceneSensor:
    """The analytic sensor with the (scene, time) convention, as the runner's adapter has it."""

    def __init__(self, camera, target):
        self.sensor = AnalyticSensor(camera, target)

    def measure(self, scene: Scene, time: float) -> Measurement:
        return self.sensor.measure(scene.target_in_camera(), time)


def run(sensor: SampledSensor, steps: int) -> list[Measurement]:
    return [sensor.measure(None, k * DT) for k in range(steps)]


def test_every_call_is_a_frame_without_a_rate():
    inner = ClockSensor()
    out = run(SampledSensor(inner, SensorSettings()), 5)
    assert inner.frames == 5
    assert [m.time for m in out] == [k * DT for k in range(5)]


def test_frames_are_held_between_frame_times():
    inner = ClockSensor()
    out = run(SampledSensor(inner, SensorSettings(rate_hz=10.0)), 35)
    assert inner.frames == 4  # at 0, 0.1, 0.2, 0.3 s
    times = np.array([m.time for m in out])
    assert np.allclose(times, np.floor(np.arange(35) * DT * 10 + 1e-9) / 10)
    assert [m.extras["frame"] for m in out[::10]] == [0, 1, 2, 3]
    assert out[14].extras["delivered"] == pytest.approx(0.14)


def test_frames_missed_between_slow_calls_are_skipped():
    inner = ClockSensor()
    sensor = SampledSensor(inner, SensorSettings(rate_hz=100.0))
    out = [sensor.measure(None, t) for t in (0.0, 0.035, 0.07)]
    assert [m.extras["frame"] for m in out] == [0, 3, 7]


def test_latency_delivers_frames_late_and_the_first_frame_stands_in_before():
    inner = ClockSensor()
    out = run(SampledSensor(inner, SensorSettings(rate_hz=10.0, latency_frames=2)), 50)
    frames = [m.extras["frame"] for m in out]
    assert frames[:30] == [0] * 30  # frames 0 (and its stand-in) until frame 2 is taken at 0.2 s
    assert frames[30] == 1 and frames[40] == 2  # at 0.3 s frame 1 (taken at 0.1 s) arrives
    assert out[45].time == pytest.approx(0.2)


def test_noise_is_seeded_and_same_seed_gives_same_numbers():
    settings = SensorSettings(noise_px=2.0, seed=7)
    first = run(SampledSensor(ClockSensor(), settings), 20)
    second = run(SampledSensor(ClockSensor(), settings), 20)
    other = run(SampledSensor(ClockSensor(), SensorSettings(noise_px=2.0, seed=8)), 20)
    a = np.array([m.pixels[0] for m in first])
    assert np.array_equal(a, np.array([m.pixels[0] for m in second]))
    assert not np.allclose(a, np.array([m.pixels[0] for m in other]))
    assert all(np.isnan(m.pixels[1]).all() and not m.visible[1] for m in first)  # missing stays missing


def test_reset_restarts_the_noise_and_the_frames():
    sensor = SampledSensor(ClockSensor(), SensorSettings(rate_hz=10.0, noise_px=1.0, seed=3))
    first = run(sensor, 25)
    sensor.reset()
    again = run(sensor, 25)
    assert all(np.array_equal(a.pixels, b.pixels, equal_nan=True) and a.extras["frame"] == b.extras["frame"] for a, b in zip(first, again))


def test_noise_has_the_requested_spread_and_no_bias():
    sensor = SampledSensor(ClockSensor(), SensorSettings(noise_px=1.5, seed=0))
    errors = np.array([m.pixels[0] - (100.0 * m.time, 50.0) for m in run(sensor, 4000)])
    assert np.allclose(errors.std(axis=0), 1.5, rtol=0.05)
    assert np.all(np.abs(errors.mean(axis=0)) < 0.1)


def test_settings_are_checked_and_built_from_a_scenario_spec():
    with pytest.raises(ValueError, match="rate_hz"):
        SensorSettings(rate_hz=0.0)
    with pytest.raises(ValueError, match="noise_px"):
        SensorSettings(noise_px=-1.0)
    with pytest.raises(ValueError, match="latency_frames"):
        SensorSettings(latency_frames=-1)
    settings = SensorSettings.from_spec(SensingSpec(rate_hz=10.0, noise_px=3.0, latency_frames=1), seed=5)
    assert settings == SensorSettings(10.0, 3.0, 1, 5)


def test_same_settings_act_alike_on_the_analytic_and_the_rendered_sensor():
    """Same seed, same poses: both pipelines hold frames at the same times and add the same noise."""
    target = PolyhedronFace()
    scene = Scene(target, CAMERA)
    settings = SensorSettings(rate_hz=20.0, noise_px=1.0, latency_frames=1, seed=11)
    rendered = RenderedSensor(scene, CAMERA)
    renders = []
    original_frame = rendered.renderer.frame
    rendered.renderer.frame = lambda: renders.append(1) or original_frame()
    analytic = SampledSensor(AnalyticSceneSensor(CAMERA, target), settings)
    through_renderer = SampledSensor(rendered, settings)
    try:
        for k in range(12):
            scene.reset(Pose(rot_x(0.02 * k), [0.01 * k, 0.0, 0.8]))
            a = analytic.measure(scene, k * DT)
            b = through_renderer.measure(scene, k * DT)
            assert a.time == b.time and a.extras["frame"] == b.extras["frame"]
            assert np.abs(a.pixels - b.pixels).max() < 0.5  # the same noise on (nearly) the same pixels
    finally:
        through_renderer.close()
    assert len(renders) == 3  # frames at 0, 0.05 and 0.10 s only (every 5th control step)


def test_goal_measurement_is_noise_free_and_immediate():
    target = PolyhedronFace()
    scene = Scene(target, CAMERA)
    scene.reset(Pose(np.eye(3), [0.0, 0.0, 0.8]))
    sensor = SampledSensor(AnalyticSceneSensor(CAMERA, target), SensorSettings(noise_px=5.0, latency_frames=3))
    goal = sensor.goal_measurement(scene)
    assert np.allclose(goal.pixels, CAMERA.project(scene.target_in_camera().apply(target.points)))


def test_noise_on_the_marked_sphere_moves_Q_and_keeps_lambda_and_s():
    target = MarkedSphere()
    scene = Scene(target, CAMERA)
    pose = Pose(rot_x(0.2), [0.03, -0.02, 0.7])
    scene.reset(pose)
    Q, radius, centre = camera_map(pose, target.radius)
    with pytest.raises(ValueError, match="needs the camera"):
        SampledSensor(AnalyticSceneSensor(CAMERA, target), SensorSettings(noise_px=1.0), target=target)
    noisy = SampledSensor(AnalyticSceneSensor(CAMERA, target), SensorSettings(noise_px=1.0), CAMERA, target)
    exact = SampledSensor(AnalyticSceneSensor(CAMERA, target), SensorSettings(), CAMERA, target)
    y_noisy = noisy.measure(scene, 0.0).sphere
    y_exact = exact.measure(scene, 0.0).sphere
    assert np.allclose(y_exact.Q, Q) and y_exact.radius == pytest.approx(radius, rel=1e-12)
    assert y_noisy.radius == pytest.approx(radius) and np.allclose(y_noisy.centre, centre)
    assert 1e-4 < np.linalg.norm(y_noisy.Q - Q) < 0.2
