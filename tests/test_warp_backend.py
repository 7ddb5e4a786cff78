"""The MuJoCo Warp backend (vsim.sim.warp_worlds, the ``warp`` extra), on the Warp device there is (the CPU
device here): its worlds step as MuJoCo C steps them, to float32 rounding, and the vector env on it gives
the CPU backend's numbers within the stated tolerance, images included. Skipped without mujoco-warp."""
import gymnasium as gym
import mujoco
import numpy as np
import pytest

pytest.importorskip("mujoco_warp")

import vsim  # noqa: F401,E402  (chooses the GL back end before mujoco is imported)
from vsim.envs import register_envs  # noqa: E402
from vsim.envs.episodes import Episodes  # noqa: E402
from vsim.envs.scenarios import DEFAULT_SCENARIOS  # noqa: E402
from vsim.run.scenario import parse_scenario  # noqa: E402
from vsim.sim.warp_worlds import WarpWorlds, feature_model, sensed_points_in_camera  # noqa: E402

register_envs()

#: float32 tolerances of the Warp backend against the CPU backend over the runs below (measured: states
#: 3e-7 after 20 physics steps; the device's pixels 2e-4 px; features 9e-6 and rewards 2e-7 over 24 env steps).
STATE_TOLERANCE = 2e-6
PIXEL_TOLERANCE = 2e-3  # px
FEATURE_TOLERANCE = 1e-4
REWARD_TOLERANCE = 1e-5
N = 8


def test_warp_worlds_step_as_mujoco_c_does_to_float32_rounding():
    """Wrenches held, then twists tracked (the plant changes the joint damping), in a subset of the worlds."""
    scenario = parse_scenario(DEFAULT_SCENARIOS["polyhedron_face"])
    cpu, warp = (Episodes(scenario, 3, "twist", np.ones(6), backend) for backend in ("cpu", "warp"))
    assert isinstance(warp.worlds, WarpWorlds)
    rng = np.random.default_rng(0)
    poses = cpu.draw_poses("initial", [np.random.default_rng(seed) for seed in range(3)])
    for episodes in (cpu, warp):
        episodes.worlds.reset(poses)
    wrenches = rng.uniform(-1, 1, (10, 3, 6)) * [1, 1, 1, 0.02, 0.02, 0.02]
    twists = rng.uniform(-1, 1, (10, 2, 6)) * [0.3, 0.3, 0.3, 0.5, 0.5, 0.5]
    for wrench, twist in zip(wrenches, twists):
        for episodes in (cpu, warp):
            episodes.plant.apply_wrench(episodes.worlds.all, wrench, 2)
            episodes.plant.track_twist(np.array([0, 2]), twist, 2)
    assert np.array_equal(warp.worlds.time(warp.worlds.all), cpu.worlds.time(cpu.worlds.all))  # host float64 time
    assert np.abs(warp.worlds.states - cpu.worlds.states).max() < STATE_TOLERANCE
    assert np.abs(cpu.worlds.states - cpu.worlds.scene.rest_state).max() > 0.1  # the worlds moved


def test_a_wrench_mujoco_refuses_stops_the_world_on_both_backends():
    """Old: Warp stepped on (omega ~1e9 rad/s) where MuJoCo C reset the world and the plant reported it stopped."""
    scenario = parse_scenario(DEFAULT_SCENARIOS["polyhedron_face"])
    cpu, warp = (Episodes(scenario, 2, "wrench", np.ones(6), backend) for backend in ("cpu", "warp"))
    poses = cpu.draw_poses("initial", [np.random.default_rng(seed) for seed in range(2)])
    wrench = np.array([[0, 0, 0, 0, 0, 0.01], [0, 0, 0, 0, 0, 5e8]])
    for episodes in (cpu, warp):
        episodes.worlds.reset(poses)
        assert episodes.plant.apply_wrench(episodes.worlds.all, wrench, 2).tolist() == [True, False]
    assert np.array_equal(warp.worlds.states[1], cpu.worlds.states[1])  # both keep the state from before the call
    assert np.abs(warp.worlds.states[0] - cpu.worlds.states[0]).max() < STATE_TOLERANCE


#: A camera whose principal point is off the image's centre, with fx != fy and an odd size: MuJoCo's camprojection
#: sensor, which the device's pixels were before, put them 39.6 px (x) and -30.9 px (y) off here.
OFF_CENTRE = {"width": 643, "height": 401, "fx": 610.7, "fy": 540.3, "cx": 281.9, "cy": 231.4}


@pytest.mark.parametrize("target, camera", [("polyhedron_face", None), ("marked_sphere", None), ("polyhedron_face", OFF_CENTRE)])
def test_the_device_pixels_are_the_projection_of_the_points_mujoco_places_in_the_camera(target, camera):
    """feature_model's sensors in MuJoCo C place the features where vsim's pose does, so their projection is the
    host's; on the device, to float32."""
    scenario = dict(DEFAULT_SCENARIOS[target], **({"camera": camera} if camera else {}))
    cpu, warp = (Episodes(parse_scenario(scenario), 3, "twist", np.ones(6), b) for b in ("cpu", "warp"))
    poses = cpu.draw_poses("initial", [np.random.default_rng(seed) for seed in (1, 2, 3)])
    for episodes in (cpu, warp):
        episodes.worlds.reset(poses)
    expected = cpu.worlds.truth(cpu.worlds.all).view.pixels
    model = feature_model(cpu.scene)
    data = mujoco.MjData(model)
    for world in range(3):
        mujoco.mj_setState(model, data, cpu.worlds.states[world], mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(model, data)
        sensed = cpu.scene.camera.project(sensed_points_in_camera(data.sensordata[None]))[0]
        assert np.abs(sensed - expected[world]).max() < 1e-9  # MuJoCo C, float64
    got = warp.worlds.truth(warp.worlds.all).view.pixels
    assert np.abs(got - expected).max() < PIXEL_TOLERANCE and not np.array_equal(got, expected)  # the device's


def test_the_vector_env_on_warp_gives_the_cpu_backends_numbers():
    kwargs = {"num_envs": N, "vectorization_mode": "vector_entry_point", "duration_s": 1.0, "action": "twist"}
    cpu = gym.make_vec("vsim/ServoFace-v0", **kwargs)
    warp = gym.make_vec("vsim/ServoFace-v0", backend="warp", **kwargs)
    first, _ = cpu.reset(seed=4)
    assert np.abs(warp.reset(seed=4)[0] - first).max() < FEATURE_TOLERANCE  # the same start (drawn on the host)
    actions = np.random.default_rng(1).uniform(-1, 1, (24, N, 6)).astype(np.float32)
    for action in actions:
        expected, got = cpu.step(action), warp.step(action)
        assert np.abs(got[0] - expected[0]).max() < FEATURE_TOLERANCE
        assert np.abs(got[1] - expected[1]).max() < REWARD_TOLERANCE
        assert np.array_equal(got[2], expected[2]) and np.array_equal(got[3], expected[3])
    assert expected[3].all() or warp.unwrapped.task.episodes.steps.min() < 20  # the episodes ended and restarted
    cpu.close()
    warp.close()


def sphere_mask(images: np.ndarray) -> np.ndarray:
    """(n, H, W) the matte orange sphere's pixels (saturated; the backdrop is grey, its prints black)."""
    rgb = images.astype(int)
    return (rgb.max(axis=-1) - rgb.min(axis=-1)) > 120


@pytest.mark.parametrize("size", [(64, 48), (84, 84)])
def test_warp_eye_images_are_the_cpu_renderers(size):
    """The same scene and views: the sphere's silhouette where the CPU renderer draws it (IoU >= 0.9; measured
    0.92-0.96 at 64x48; upside down 0.26 at most) and the pixels within a few grey levels on average (measured
    4.3; upside down 12.3). Pixel for pixel they differ along edges and in the textures (1-5% of pixels by more
    than 30): the CPU backend renders 4 x 4 times finer and averages (vsim.envs.views) through MuJoCo's OpenGL
    renderer, which filters textures through mipmaps; MuJoCo Warp's ray tracer samples one point a pixel. At 84 x 84, not the eye's 4:3, both draw its whole field of view (old: Warp cropped it to
    its middle square, stretched 4/3 across)."""
    kwargs = {"num_envs": 3, "vectorization_mode": "vector_entry_point", "observation": "image", "image_size": size}
    cpu = gym.make_vec("vsim/ServoSphere-v0", **kwargs)
    warp = gym.make_vec("vsim/ServoSphere-v0", backend="warp", **kwargs)
    expected, got = cpu.reset(seed=2)[0], warp.reset(seed=2)[0]
    assert got.shape == (3, size[1], size[0], 3) and got.dtype == np.uint8
    ours, theirs = sphere_mask(got), sphere_mask(expected)
    overlap = (ours & theirs).sum(axis=(1, 2)) / (ours | theirs).sum(axis=(1, 2))
    assert theirs.sum(axis=(1, 2)).min() > 50 and overlap.min() > 0.9
    assert np.abs(got.astype(int) - expected.astype(int)).mean() < 8.0 and got.std() > 10
    cpu.close()
    warp.close()
