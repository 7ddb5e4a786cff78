"""The Gymnasium environments: API checkers, determinism, the env's fast paths against vsim's own
functions, reward and episode ends, rendering, vector envs, and controllers as policies."""
import json
import math
import pickle
import subprocess
import sys
import warnings
from pathlib import Path

import cv2
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import vsim  # noqa: F401  (chooses the GL back end before mujoco is imported)
import mujoco

from vsim.envs import ENV_IDS, register_envs
from vsim.envs.policies import ControllerPolicy, evaluate, summarize
from vsim.envs.features import ERROR_CAP, ERROR_SCALE
from vsim.envs.scenarios import DEFAULT_SCENARIOS
from vsim.envs.servo_env import ServoEnv
from vsim.math.se3 import Pose, rot_x, rot_z
from vsim.run.runner import Simulation, run_simulation
from vsim.run.scenario import load_scenario, parse_scenario
from vsim.run.viewer import display_problem
from vsim.sensing.analytic import view_features
from vsim.sim.plant import Plant
from vsim.sim.scene import Scene, camera_qpos
from vsim.sim.worlds import Worlds

register_envs()

REPO = Path(__file__).resolve().parents[1]
TARGET_IDS = {
    "polyhedron_face": "vsim/ServoFace-v0",
    "marked_sphere": "vsim/ServoSphere-v0",
    "truncated_pyramid": "vsim/ServoPyramid-v0",
}
SCENARIO_FILES = {
    "polyhedron_face": "env_face.yaml", "marked_sphere": "env_sphere.yaml", "truncated_pyramid": "env_pyramid.yaml",
}
MODES = ("features", "image", "both")


def make(env_id: str, **kwargs) -> ServoEnv:
    return gym.make(env_id, **kwargs).unwrapped


def scenario_dict(base: str, **changes) -> dict:
    data = {key: (dict(value) if isinstance(value, dict) else value) for key, value in DEFAULT_SCENARIOS[base].items()}
    for key, value in changes.items():
        if key != "target" and isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    return data


def run_actions(env, seed: int, actions):
    observation, _ = env.reset(seed=seed)
    observations, rewards = [observation], []
    for action in actions:
        observation, reward, terminated, truncated, _ = env.step(action)
        observations.append(observation)
        rewards.append(reward)
        if terminated or truncated:
            break
    return observations, rewards


# -- registration and scenarios ------------------------------------------------------------
def test_import_vsim_registers_the_envs_without_importing_mujoco():
    register_envs()
    register_envs()
    for env_id in ENV_IDS:
        assert env_id in gym.registry
    code = (
        "import sys, vsim; import gymnasium as gym; "
        "heavy = [m for m in ('mujoco', 'cv2', 'torch', 'vsim.envs.servo_env') if m in sys.modules]; "
        "env = gym.make('vsim/ServoFace-v0'); env.reset(seed=0); "
        "print(heavy, all(i in gym.registry for i in vsim.envs.ENV_IDS), 'mujoco' in sys.modules)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "[] True True"


@pytest.mark.parametrize("target", list(SCENARIO_FILES))
def test_the_registered_envs_run_the_bundled_scenario_files(target):
    env_id = {"polyhedron_face": "vsim/ServoFace-v0", "marked_sphere": "vsim/ServoSphere-v0", "truncated_pyramid": "vsim/ServoPyramid-v0"}[target]
    env = gym.make(env_id)
    assert env.unwrapped.scenario == load_scenario(REPO / "scenarios" / SCENARIO_FILES[target])
    env.close()


def test_generic_id_takes_a_scenario_file_and_needs_one():
    env = make("vsim/Servo-v0", scenario=str(REPO / "scenarios" / "env_pyramid.yaml"))
    assert env.target.kind == "truncated_pyramid"
    with pytest.raises(ValueError, match="give a scenario"):
        gym.make("vsim/Servo-v0")
    with pytest.raises(ValueError, match="does not match"):
        gym.make("vsim/ServoFace-v0", scenario=str(REPO / "scenarios" / "env_sphere.yaml"))


def test_keyword_errors_name_the_argument():
    with pytest.raises(ValueError, match="observation: unknown value 'pixels'"):
        ServoEnv(target="polyhedron_face", observation="pixels")
    with pytest.raises(ValueError, match="control_hz"):
        ServoEnv(target="polyhedron_face", control_hz=7.0)
    with pytest.raises(ValueError, match="a wrench cannot drive the kinematic plant"):
        ServoEnv(scenario=scenario_dict("polyhedron_face", dynamics={"mode": "kinematic"}), action="wrench")
    with pytest.raises(ValueError, match="render_mode"):
        ServoEnv(target="polyhedron_face", render_mode="human")


@pytest.mark.parametrize(
    "keywords, expected",
    [
        ({"physics_dt": 1.0}, "physics_dt (the scenario's dynamics.dt): Input should be less than or equal to 0.1"),
        ({"frame_skip": 10**6}, "frame_skip (the scenario's dynamics.control_period_steps): Input should be less than or "
         "equal to 10000"),
        ({"control_hz": 0.001}, "control_hz 0.001 Hz, 40000 steps of 0.025 s (the scenario's "
         "dynamics.control_period_steps): Input should be less than or equal to 10000"),
        ({"duration_s": 4000.0}, "duration_s: Input should be less than or equal to 3600"),
    ],
)
def test_a_keyword_the_scenario_schema_refuses_is_named_by_it(keywords, expected):
    """Old: the schema's error named the YAML field the keyword set (dynamics.dt: ...), not the keyword given."""
    with pytest.raises(ValueError) as raised:
        ServoEnv(target="polyhedron_face", **keywords)
    assert str(raised.value) == expected


def test_a_sensing_check_a_keyword_failed_names_the_keyword():
    """The scenario's 0.04 s exposure fits its 20 Hz loop; control_hz 40 shortens the frame under it. Old: the
    error named sensing.exposure_time_s and the control period alone, not the keyword that changed it."""
    scenario = scenario_dict("polyhedron_face", sensing={"mode": "rendered", "exposure_time_s": 0.04})
    with pytest.raises(ValueError) as raised:
        ServoEnv(scenario=scenario, control_hz=40.0)
    assert str(raised.value) == (
        "sensing.exposure_time_s: 0.04 s is longer than a frame (0.025 s: the control period): a camera exposes a "
        "frame within its frame interval; accepted: 0 to 0.025 (with the env's control_hz 40 Hz, 1 steps of 0.025 s)")


KEYWORDS_REFUSED = {
    "frame_skip": (2.5, "frame_skip: expected a whole number >= 1, got 2.5"),
    "image_size": (84, "image_size: expected (width, height), whole numbers of pixels from 1 to 4096, got 84"),
    "render_size": ((84.7, 84), "render_size: expected (width, height), whole numbers of pixels from 1 to 4096"),
    "goal_image": ("yes", "goal_image: expected True or False, got 'yes'"),
    "max_force": ("a", "max_force: expected a finite number > 0, got 'a'"),
    "max_angular_speed": (0.0, "max_angular_speed: expected a finite number > 0, got 0.0"),
    "physics_dt": (-0.01, "physics_dt: expected a finite number > 0, got -0.01"),
    "error_weight": (float("nan"), "error_weight: expected a finite number >= 0, got nan"),
    "action_cost_weight": (-1.0, "action_cost_weight: expected a finite number >= 0, got -1.0"),
}


@pytest.mark.parametrize("keyword", sorted(KEYWORDS_REFUSED))
def test_a_keyword_of_the_wrong_kind_is_refused_by_name(keyword):
    value, expected = KEYWORDS_REFUSED[keyword]
    with pytest.raises(ValueError) as raised:
        ServoEnv(target="polyhedron_face", **{keyword: value})
    assert expected in str(raised.value)


def test_large_image_observations_are_rendered_less_finely_not_at_four_times_their_size():
    """The eye view is rendered 4x finer and averaged down, up to 4096 pixels a side: an image_size of 4096 was
    rendered at 16384 x 16384 (21 s, 5 GB a frame); now once, 2048 twice, 84 four times."""
    from vsim.envs.views import Views

    requested = []
    views = Views.__new__(Views)
    views.render = lambda world, camera, size: requested.append(size) or np.zeros((size[1], size[0], 3), np.uint8)
    for size in ((84, 84), (2048, 1000), (1500, 4096)):
        assert views.eye(0, size).shape == (size[1], size[0], 3)
    assert requested == [(336, 336), (4096, 2000), (1500, 4096)]


def test_a_goal_image_needs_an_image_observation():
    with pytest.raises(ValueError, match="goal_image: it stacks the goal view on the image observation"):
        ServoEnv(target="polyhedron_face", observation="features", goal_image=True)


@pytest.mark.parametrize("target", ["polyhedron_face", "marked_sphere"])
def test_noisy_pixels_at_the_border_stay_in_the_observation_space(target):
    """3 px noise on a feature at the image's edge can put its measurement outside the image: the pixels part is
    clipped to the space's [-2, 2], not to the image's [-1, 1]."""
    env = make("vsim/Servo-v0", scenario=scenario_dict(target, sensing={"mode": "analytic", "noise_px": 3.0}), action="twist")
    env.reset(seed=0)
    layout, outside = env.unwrapped.layout, 0
    for _ in range(400):
        observation, _, terminated, truncated, _ = env.step(np.array([0.3, 0, 0, 0, 0, 0], np.float32))
        assert env.observation_space.contains(observation)
        pixels = layout.split(observation)["pixels"]
        outside += (np.abs(pixels) > 1.0).sum()
        if terminated or truncated:
            env.reset()
    assert outside > 0  # the case this test is about happened


def test_rates_follow_frame_skip_and_control_hz():
    env = ServoEnv(target="polyhedron_face", control_hz=10.0)
    assert env.frame_skip == 4 and math.isclose(env.dt, 0.1)
    assert math.isclose(env.metadata["render_fps"], 1.0 / env.dt)
    env = ServoEnv(target="polyhedron_face", frame_skip=1, physics_dt=0.01, duration_s=1.0)
    assert math.isclose(env.dt, 0.01) and env.max_episode_steps == 100
    assert env.metadata["render_modes"] == ["rgb_array", "human"]


# -- the checkers --------------------------------------------------------------------------
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("target", list(TARGET_IDS))
def test_gymnasium_check_env_passes_without_warnings(target, mode):
    env = make(TARGET_IDS[target], observation=mode, goal_image=(mode == "both"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=display_problem() is not None)  # it makes an env of every render mode: "human" needs a display
    env.close()
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("target", list(TARGET_IDS))
def test_stable_baselines3_check_env_passes_without_warnings(target, mode):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = make(TARGET_IDS[target], observation=mode, goal_image=(mode == "both"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_checker.check_env(env, warn=True)
    env.close()
    assert [str(w.message) for w in caught] == []


# -- determinism ---------------------------------------------------------------------------
@pytest.mark.parametrize("target", list(TARGET_IDS))
def test_features_are_exactly_deterministic(target):
    actions = np.random.default_rng(7).uniform(-1, 1, (40, 6)).astype(np.float32)
    first = run_actions(make(TARGET_IDS[target]), 11, actions)
    second = run_actions(make(TARGET_IDS[target]), 11, actions)
    assert len(first[0]) == len(second[0]) > 1
    assert all(np.array_equal(a, b) for a, b in zip(first[0], second[0]))
    assert first[1] == second[1]
    other = run_actions(make(TARGET_IDS[target]), 12, actions)
    assert not np.array_equal(first[0][0], other[0][0])


def test_image_observations_are_exactly_deterministic():
    actions = np.random.default_rng(3).uniform(-1, 1, (5, 6)).astype(np.float32)
    first, rewards = run_actions(make("vsim/ServoFace-v0", observation="image"), 5, actions)
    second, rewards_again = run_actions(make("vsim/ServoFace-v0", observation="image"), 5, actions)
    assert all(np.array_equal(a, b) for a, b in zip(first, second)) and rewards == rewards_again
    assert first[0].shape == (84, 84, 3) and first[0].dtype == np.uint8
    assert not np.array_equal(first[0], first[-1])


def test_a_rendered_episode_is_its_seeds_whatever_ran_before():
    """Through the rendered camera with image noise, reset(seed=1) gives the goal measurement (its tag corners, which
    PnP reads, too) and the first observation of a fresh env's reset(seed=1) after another episode ran: the goal is
    imaged after the sensor's reset, all its rows are rewritten, and the episode's seed seeds the image noise (seeds
    1 and 2 at the same poses give other images; before, every episode's noise was seed 0's and the goal's corners
    stayed the first episode's)."""
    scenario = scenario_dict("polyhedron_face", sensing={"mode": "rendered", "image_noise": 8.0})
    actions = np.random.default_rng(2).uniform(-1, 1, (4, 6)).astype(np.float32)
    fresh = make("vsim/Servo-v0", scenario=scenario)
    observation, _ = fresh.reset(seed=1)
    goal = fresh.goal_measurement
    poses = {"initial": fresh.episodes.initial_pose[0], "goal": fresh.episodes.goal_pose[0]}
    used = make("vsim/Servo-v0", scenario=scenario)
    run_actions(used, 3, actions)
    again, _ = used.reset(seed=1)
    assert np.array_equal(again, observation)
    for field in ("pixels", "visible", "tag_corners", "frame"):
        assert np.array_equal(getattr(used.goal_measurement, field), getattr(goal, field), equal_nan=field != "visible"), field
    image = fresh.episodes.sensor.sensor.last_images[0].copy()
    fresh.reset(seed=2, options=poses)
    assert not np.array_equal(fresh.episodes.sensor.sensor.last_images[0], image)
    fresh.reset(seed=1, options=poses)
    assert np.array_equal(fresh.episodes.sensor.sensor.last_images[0], image)


def test_the_image_observation_of_a_rendered_sensor_is_the_frame_it_delivered():
    """Old: the image observation was the eye's ideal render of now whatever the sensing section said (latency,
    rate, image noise, exposure, distortion: images equal with and without them). Through the rendered camera it
    is the camera's image of the frame delivered, scaled to image_size: one frame late under latency 1 (frame 0
    standing in first), with the camera's noise, and the goal image the goal's frame."""
    actions = np.random.default_rng(4).uniform(-1, 1, (3, 6)).astype(np.float32)

    def images(**sensing):
        scenario = scenario_dict("polyhedron_face", sensing={"mode": "rendered", "image_noise": 6.0, **sensing})
        env = make("vsim/Servo-v0", scenario=scenario, observation="image", image_size=(96, 72), goal_image=True)
        observations, _ = run_actions(env, 7, actions)
        camera = cv2.resize(env.episodes.sensor.sensor.last_images[0], (96, 72), interpolation=cv2.INTER_AREA)
        env.close()
        return observations, camera

    now, last_taken = images()
    late, _ = images(latency_frames=1)
    assert now[0].shape == (72, 96, 6) and np.array_equal(now[-1][..., :3], last_taken)
    assert np.array_equal(late[0], now[0]) and np.array_equal(late[1], now[0])
    assert all(np.array_equal(late[k], now[k - 1]) for k in range(2, len(now)))
    assert not np.array_equal(now[1][..., :3], now[0][..., :3])
    assert all(np.array_equal(image[..., 3:], now[0][..., 3:]) for image in now + late)  # the goal's frame
    quiet, _ = images(image_noise=0.0)
    assert not np.array_equal(quiet[0], now[0])  # the camera's noise is in the observation


def test_pickled_env_behaves_the_same():
    env = make("vsim/ServoSphere-v0")
    clone = pickle.loads(pickle.dumps(env))
    assert np.array_equal(env.reset(seed=4)[0], clone.reset(seed=4)[0])


# -- the env is the runner's parts --------------------------------------------------------------
def test_a_goal_feature_not_seen_is_no_goal_pixel_and_no_error():
    """A goal whose measurement lacks features (require_all_visible off, the target half out of the image): the
    goal part is 0 there and goal_visible says so, the error is 0 there, and the measurement rebuilt from the
    observation lacks them too (it was a seen goal at pixel (0, 0) that the error was measured against)."""
    env = make("vsim/Servo-v0", scenario=scenario_dict("truncated_pyramid", goal={"require_all_visible": False}))
    env.reset(seed=0)
    goal = env.goal_pose.matrix()
    goal[0, 3] += 0.3
    observation, _ = env.reset(seed=0, options={"goal": goal})
    missing = ~env.goal_measurement.visible[0]
    assert 0 < missing.sum() < len(missing)
    parts = env.layout.split(observation)
    assert np.array_equal(parts["goal_visible"] > 0.5, ~missing)
    assert np.all(parts["goal_pixels"].reshape(-1, 2)[missing] == 0.0)
    assert np.all(parts["error"].reshape(-1, 2)[missing] == 0.0) and np.any(parts["error"].reshape(-1, 2)[~missing] != 0)
    _, rebuilt, _ = env.measurement_from_features(observation)
    assert np.array_equal(rebuilt.visible[0], ~missing) and np.isnan(rebuilt.pixels[0][missing]).all()
    assert np.allclose(rebuilt.pixels[0][~missing], env.goal_measurement.pixels[0][~missing], atol=1e-4)


def test_the_observation_is_the_sensors_view_of_the_true_state():
    env = make("vsim/ServoPyramid-v0")
    observation, _ = env.reset(seed=3)
    actions = np.random.default_rng(0).uniform(-1, 1, (30, 6)).astype(np.float32)
    half = np.array([env.camera.width, env.camera.height]) / 2.0
    goal = view_features(env.camera, env.target, env.goal_pose)
    for action in actions:
        observation, _, terminated, truncated, _ = env.step(action)
        data = env.data
        body = env.model.body("camera").id
        pose = Pose(data.xmat[body].reshape(3, 3), data.xpos[body]).inverse()  # MuJoCo's camera body
        view = view_features(env.camera, env.target, pose)
        parts = env.layout.split(observation)
        expected = np.where(view.visible[:, None], view.pixels / half - 1.0, 0.0).ravel()
        assert np.allclose(parts["pixels"], expected, atol=1e-5)
        assert np.array_equal(parts["visible"] > 0.5, view.visible)
        offset = (view.pixels - goal.pixels) / half  # the error part: sign(e) log(1 + |e| / s) / log(1 + 2 / s)
        scaled = np.sign(offset) * np.log1p(np.abs(offset) / ERROR_SCALE) / math.log1p(ERROR_CAP / ERROR_SCALE)
        assert np.allclose(parts["error"], np.where(view.visible[:, None], scaled, 0.0).ravel(), atol=1e-5)
        if terminated or truncated:
            break


def test_data_held_across_a_step_keeps_the_state_it_was_read_at():
    """Old: .data was the scene's one MjData, refilled whenever anything read it (render, a second reader): a held
    one jumped to the later state without a word."""
    env = make("vsim/ServoFace-v0", render_mode="rgb_array")
    env.reset(seed=0)
    held = env.data
    before = held.qpos.copy()
    env.step(np.full(6, 0.5, np.float32))
    env.render()
    now = env.data
    assert np.array_equal(held.qpos, before) and not np.array_equal(now.qpos, before) and now is not held
    now.qpos[:] = 0.0  # writing to it changes nothing
    assert not np.array_equal(env.data.qpos, now.qpos)


def test_the_envs_reset_leaves_mujoco_as_mj_resetData_does():
    env = make("vsim/ServoFace-v0")
    env.reset(seed=0)
    for seed in range(5):
        env.step(np.full(6, 0.5, np.float32))  # a moving state and a wrench left behind
        env.reset(seed=seed)
        reference = mujoco.MjData(env.model)
        reference.qpos[:7] = camera_qpos(env.initial_pose.inverse())
        mujoco.mj_forward(env.model, reference)
        data = env.data
        for name in ("time", "qpos", "qvel", "ctrl", "xpos", "xquat", "cam_xpos"):
            assert np.allclose(getattr(data, name), getattr(reference, name), atol=1e-15), name


def test_a_wrench_action_is_the_scaled_wrench_held_for_frame_skip_steps():
    env = make("vsim/ServoFace-v0", max_force=2.0, max_torque=0.05)
    pose = Pose(rot_z(0.4) @ rot_x(0.2), [0.05, -0.03, 0.9])
    env.reset(seed=0, options={"initial": pose, "goal": pose})
    reference = Worlds(Scene(env.target, env.camera, env.episodes.scene.body), 1)
    reference.reset(Pose(pose.R[None], pose.d[None]))
    plant = Plant(reference)
    action = np.array([0.3, -0.2, 0.5, 0.08, -0.12, 0.2], np.float32)
    for _ in range(20):
        env.step(action)
        plant.apply_wrench(reference.all, np.concatenate([action[:3].astype(float) * 2.0, action[3:].astype(float) * 0.05])[None], 2)
    assert env.frame_skip == 2
    assert np.array_equal(env.episodes.worlds.states, reference.states)
    assert np.linalg.norm(env.camera_twist) > 0.1


@pytest.mark.parametrize("max_speed", [None, 0.2])
def test_a_controller_in_the_env_scores_as_in_the_runner(max_speed):
    """IBVS on the kinematic plant with unclipped actions: env episode == vsim run (the twist capped by the
    scenario's controller.max_speed in both)."""
    data = scenario_dict(
        "polyhedron_face", seed=5, dynamics={"mode": "kinematic"},
        controller={"type": "ibvs", "gains": {"k": 1.0}, "max_speed": max_speed},
    )
    env = ServoEnv(scenario=data, max_linear_speed=50.0, max_angular_speed=50.0)
    policy = ControllerPolicy(env)
    episode = evaluate(env, policy, [5])[0]
    (result,) = run_simulation(Simulation(parse_scenario(data)))
    commands = result.trajectory.arrays()["command"]
    speeds = np.linalg.norm(commands[:, :3], axis=1) + env.target.rho * np.linalg.norm(commands[:, 3:], axis=1)
    assert speeds.max() > 0.6 if max_speed is None else speeds.max() <= max_speed + 1e-12
    assert np.allclose(env.initial_pose.matrix(), result.initial_pose.matrix())
    assert np.allclose(env.goal_pose.matrix(), result.goal_pose.matrix())
    expected = result.metrics.to_dict()
    assert episode["termination"] == expected["termination"] == "converged"
    assert episode["steps"] == expected["steps"]
    keys = ("final_position_error_m", "final_rotation_error_deg", "min_fov_margin_px", "path_length_m", "min_depth_m")
    for key in keys:
        assert math.isclose(episode[key], expected[key], rel_tol=1e-6, abs_tol=1e-9), key


# -- reward, episode ends, info ---------------------------------------------------------------
def test_reward_terms_and_feature_error():
    env = make("vsim/ServoFace-v0")
    env.reset(seed=2)
    action = np.array([0.5, -0.2, 0.1, 0.0, 0.3, -1.0], np.float32)
    _, reward, terminated, truncated, info = env.step(action)
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    pose, goal = env.episodes.observation.truth.target_in_camera[0], env.goal_pose
    half = np.array([env.camera.width, env.camera.height]) / 2.0
    current = view_features(env.camera, env.target, pose).pixels / half
    target = view_features(env.camera, env.target, goal).pixels / half
    error = math.sqrt(np.mean(np.sum((current - target) ** 2, axis=1)))
    assert math.isclose(info["feature_error"], error, rel_tol=1e-9)
    cost = math.log1p(error / ERROR_SCALE) / math.log1p(ERROR_CAP / ERROR_SCALE)  # c(e), vsim.envs.rewards
    assert math.isclose(info["reward_error"], -cost, rel_tol=1e-9) and 0.0 < cost < 1.0
    assert math.isclose(info["reward_action"], -0.05 * float(np.mean(action.astype(float) ** 2)), rel_tol=1e-6)
    assert math.isclose(reward, info["reward_error"] + info["reward_action"], rel_tol=1e-12)
    assert math.isclose(info["position_error_m"], float(np.linalg.norm(pose.d - goal.d)), rel_tol=1e-9)


def test_feature_loss_terminates_with_the_remaining_error_charged():
    env = make("vsim/ServoFace-v0")
    env.reset(seed=3)
    push = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], np.float32)
    while True:
        _, reward, terminated, truncated, info = env.step(push)
        if terminated or truncated:
            break
    assert terminated is True and truncated is False and type(reward) is float
    assert info["termination"] == "features_lost"
    assert info["metrics"]["features_lost"] and not info["is_success"]
    steps_left = env.max_episode_steps - info["metrics"]["steps"] + 1
    cost = math.log1p(info["feature_error"] / ERROR_SCALE) / math.log1p(ERROR_CAP / ERROR_SCALE)
    assert math.isclose(info["reward_penalty"], -(10.0 + cost * steps_left), rel_tol=1e-12)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(push)


def test_a_command_mujoco_refuses_ends_the_episode_as_in_the_runner():
    """Old: the refused world stood still at t = 0, the episode never ending, its reward the same every step."""
    env = make("vsim/ServoFace-v0", max_torque=1e9)
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(np.array([0, 0, 0, 0, 0, 1], np.float32))
    assert terminated is True and truncated is False and info["termination"] == "invalid_command"
    assert not info["is_success"] and info["reward_penalty"] < -10.0


def test_time_limit_truncates_with_metrics():
    env = make("vsim/ServoFace-v0", duration_s=0.2)
    env.reset(seed=0)
    flags = [env.step(np.zeros(6, np.float32))[2:4] for _ in range(4)]
    assert flags == [(False, False)] * 3 + [(False, True)]
    metrics = env.metrics()
    assert metrics.steps == 5 and math.isclose(metrics.sim_time_s, 0.2)


def test_metrics_are_those_of_the_recorded_episode():
    """The running metrics against their definitions on the episode's recorded true states."""
    drift = np.array([0.6, -0.4, 0.0, 0.0, 0.0, 0.5], np.float32)
    no_stop = scenario_dict("polyhedron_face", termination={"stop_on_feature_loss": False, "stop_on_convergence": False})
    cases = [
        (make("vsim/ServoFace-v0"), lambda env: ControllerPolicy(env, "nf_polyhedron"), 1, "converged"),
        (make("vsim/ServoFace-v0"), lambda env: (lambda _: drift), 3, "features_lost"),
        (ServoEnv(scenario=no_stop, duration_s=3.0), lambda env: (lambda _: drift), 4, "time_limit"),
    ]
    for env, policy, seed, termination in cases:
        observation, _ = env.reset(seed=seed)
        act = policy(env)
        while True:
            observation, _, terminated, truncated, info = env.step(act(observation))
            if terminated or truncated:
                break
        metrics, data = info["metrics"], env.trajectory.arrays()
        assert metrics["termination"] == termination and metrics["steps"] == len(data["time"])
        positions = data["camera_in_world"][:, :3, 3]
        assert math.isclose(metrics["path_length_m"], np.linalg.norm(np.diff(positions, axis=0), axis=1).sum(), rel_tol=1e-12)
        lost = ~data["visible"].all(axis=1)
        assert math.isclose(metrics["visibility_lost_s"], np.diff(data["time"])[lost[:-1]].sum(), abs_tol=1e-12)
        assert metrics["features_lost"] == bool(lost.any()) and metrics["min_depth_m"] == data["depth"].min()
        final = Pose.from_matrix(data["target_in_camera"][-1])
        assert math.isclose(metrics["final_position_error_m"], np.linalg.norm(final.d - env.goal_pose.d), rel_tol=1e-12)
        margins = np.where(np.isfinite(data["true_pixels"]).all(axis=2), env.camera.border_margin(data["true_pixels"]), -np.inf)
        assert metrics["min_fov_margin_px"] == margins.min()
    assert cases[2][0].metrics().visibility_lost_s > 0.0


def test_convergence_terminates_with_the_bonus():
    env = make("vsim/ServoFace-v0")
    episode = evaluate(env, ControllerPolicy(env, "nf_polyhedron"), [1])[0]
    assert episode["termination"] == "converged" and episode["converged"]
    assert episode["final_position_error_m"] < 0.01 and episode["final_rotation_error_deg"] < 1.0


def test_reset_options_fix_the_poses():
    env = make("vsim/ServoFace-v0")
    initial, goal = Pose(rot_z(0.3), [0.02, 0.0, 1.0]), Pose(np.eye(3), [0.0, 0.0, 0.8])
    _, info = env.reset(seed=0, options={"initial": initial, "goal": goal.matrix()})
    assert math.isclose(info["position_error_m"], float(np.linalg.norm(initial.d - goal.d)), rel_tol=1e-9)
    assert math.isclose(info["rotation_error_deg"], 0.3 * 180 / math.pi, rel_tol=1e-9)


# -- observations and rendering ---------------------------------------------------------------
def test_features_layout_and_round_trip_to_a_measurement():
    env = make("vsim/ServoPyramid-v0")
    observation, _ = env.reset(seed=8)
    assert sum(env.observation_structure.values()) == observation.shape[0] == 70  # 8 features: 2P + 2P + 2P + P + P + 6
    measurement, goal, twist = env.measurement_from_features(observation)
    truth = env.measurement
    assert np.array_equal(measurement.visible, truth.visible)
    assert np.allclose(measurement.pixels, truth.pixels, atol=1e-3, equal_nan=True)
    assert np.allclose(goal.pixels, env.goal_measurement.pixels, atol=1e-3) and np.allclose(twist, 0.0)


def test_sphere_outline_matches_the_sensors_sphere_image():
    env = make("vsim/ServoSphere-v0")
    observation, _ = env.reset(seed=6)
    outline = observation[-6:-3]
    sphere = env.measurement.sphere
    half = np.array([env.camera.width, env.camera.height]) / 2.0
    centre = env.camera.project(sphere.centre[0]) / half - 1.0
    assert np.allclose(outline, [*centre, sphere.radius[0]], atol=1e-6)


def test_image_observation_shows_the_tags_where_scaled_K_puts_them():
    """At 84 x 84 the face's tags (16 px across here) are read by OpenCV's detector from the observation
    (enlarged 4 x), and their centres lie where K scaled to the observation's size puts the features."""
    import cv2

    from vsim.vision.fiducials import TagDetector, TagLayout, feature_pixels

    env = make("vsim/ServoFace-v0", observation="image", goal_image=True)
    pose = Pose(rot_z(0.5), [0.03, -0.02, 0.45])
    image, _ = env.reset(seed=0, options={"initial": pose, "goal": pose})
    assert image.shape == (84, 84, 6) and np.array_equal(image[..., :3], image[..., 3:])
    scale = np.array([84 / env.camera.width, 84 / env.camera.height])
    predicted = (env.camera.project(pose.apply(env.target.points)) + 0.5) * scale - 0.5
    layout = TagLayout.of(env.target)
    enlarged = cv2.resize(cv2.cvtColor(image[..., :3], cv2.COLOR_RGB2GRAY), (336, 336), interpolation=cv2.INTER_CUBIC)
    found = (feature_pixels(layout, TagDetector(layout).corners(enlarged)) + 0.5) / 4.0 - 0.5
    assert np.isfinite(found).all(), "a tag was not read from the 84 x 84 observation"
    assert np.abs(found - predicted).max() < 0.5


def test_render_gives_overview_and_camera_and_no_gl_before_use():
    env = make("vsim/ServoFace-v0", render_mode="rgb_array", render_size=(160, 120))
    env.reset(seed=0)
    env.step(np.zeros(6, np.float32))
    assert env.task.views is None  # features mode: no renderer until something is drawn
    frame = env.render()
    assert frame.shape == (120, 320, 3) and frame.dtype == np.uint8
    views = env.render_views()
    assert np.array_equal(frame[:, 160:], views["camera"]) and views["overview"].std() > 0
    env.close()
    assert make("vsim/ServoFace-v0").render() is None


# -- vector envs -------------------------------------------------------------------------------
@pytest.mark.parametrize("context", ["spawn", "forkserver"])
def test_async_vector_env_with_spawn_or_forkserver_workers(context):
    envs = gym.make_vec(
        "vsim/ServoFace-v0", num_envs=2, vectorization_mode="async", vector_kwargs={"context": context},
        observation="both",
    )
    try:
        observations, _ = envs.reset(seed=[1, 2])
        assert observations["features"].shape == (2, 38) and observations["image"].shape == (2, 84, 84, 3)
        single = make("vsim/ServoFace-v0", observation="both")
        assert np.array_equal(observations["features"][1], single.reset(seed=2)[0]["features"])
        _, rewards, terminated, _, _ = envs.step(np.zeros((2, 6), np.float32))
        assert rewards.shape == (2,) and not terminated.any()
    finally:
        envs.close()


def test_stable_baselines3_subproc_vec_env():
    vec_env = pytest.importorskip("stable_baselines3.common.vec_env")
    # "vsim.envs:" makes the worker import the registering module (a fresh process has no vsim ids)
    envs = vec_env.SubprocVecEnv([lambda: gym.make("vsim.envs:vsim/ServoSphere-v0")] * 2, start_method="forkserver")
    try:
        envs.seed(4)
        observations = envs.reset()
        assert observations.shape == (2, 28)
        observations, rewards, dones, infos = envs.step(np.zeros((2, 6), np.float32))
        assert rewards.shape == (2,) and not dones.any() and "feature_error" in infos[0]
    finally:
        envs.close()


# -- controllers as policies -------------------------------------------------------------------
def test_policy_from_the_observation_matches_the_policy_from_the_measurement():
    env = make("vsim/ServoFace-v0")
    observation, _ = env.reset(seed=9)
    by_measurement = ControllerPolicy(env, "ibvs", {"depth": "estimated"})
    by_observation = ControllerPolicy(env, "ibvs", {"depth": "estimated"}, source="observation")
    assert np.allclose(by_measurement(observation), by_observation(observation), atol=1e-3)


def test_wrench_controller_drives_the_wrench_env_and_summary_counts():
    env = make("vsim/ServoSphere-v0")
    episodes = evaluate(env, ControllerPolicy(env, "nf_sphere", {"law": "damped"}), [0, 1])
    summary = summarize(episodes)
    assert summary["episodes"] == 2 and 0.0 <= summary["success_rate"] <= 1.0
    assert all(e["final_position_error_m"] < 0.3 for e in episodes) and summary["feature_loss_rate"] == 0.0


def test_twist_env_rejects_a_wrench_law():
    env = make("vsim/Servo-v0", scenario=scenario_dict("marked_sphere", dynamics={"mode": "kinematic"}))
    observation, _ = env.reset(seed=0)
    with pytest.raises(Exception, match="outputs a wrench"):
        ControllerPolicy(env, "nf_sphere", {"law": "damped"})(observation)


def test_kinematic_twist_env_follows_the_action_exactly():
    env = make("vsim/Servo-v0", scenario=scenario_dict("polyhedron_face", dynamics={"mode": "kinematic"}))
    assert env.action_mode == "twist"
    observation, _ = env.reset(seed=0)
    action = np.array([0.2, -0.1, 0.3, 0.1, 0.0, -0.2], np.float32)
    observation, *_ = env.step(action)
    expected = action.astype(float) * env.episodes.action_scale
    assert np.allclose(env.camera_twist[0], expected, atol=1e-12)
    structure = env.observation_structure
    start = sum(structure[part] for part in ("pixels", "goal_pixels", "error", "visible", "goal_visible"))
    assert np.allclose(observation[start : start + 6], action, atol=1e-6)  # twist over the same unit-action scale


def test_train_rl_caps_its_steps_writes_strict_json_and_checks_a_saved_model(tmp_path):
    """--timesteps is at most that many env steps (old: PPO finished its 2048-step rollouts, 8x the cap); the
    report names the training seed (old: runs could not be told apart by it); a policy that never converges has a
    null mean time (old: NaN, not JSON); a saved model given with another --algo or --env is refused in one line
    (old: a traceback), and evaluating it makes no output folder."""
    pytest.importorskip("stable_baselines3")
    script = Path(__file__).resolve().parent.parent / "scripts" / "train_rl.py"
    out = tmp_path / "rl"
    train = [
        sys.executable, str(script), "--timesteps", "64", "--num-envs", "2", "--eval-episodes", "1", "--seed", "3",
        "--out", str(out),
    ]
    subprocess.run(train, cwd=tmp_path, capture_output=True, text=True, check=True)
    report = json.loads((out / "evaluation.json").read_text(), parse_constant=lambda name: pytest.fail(name))
    assert report["training"]["timesteps"] == 64
    assert report["training"]["seed"] == 3 and '"seed": 3' in (out / "evaluation.md").read_text()  # old: no seed
    json.loads((out / "curve.json").read_text(), parse_constant=lambda name: pytest.fail(name))
    for flags, expected in (
        (["--algo", "sac"], "a PPO model; give --algo ppo"),
        (["--env", "sphere"], "give the --env it was trained on"),
    ):
        argv = [sys.executable, str(script), "--model", str(out / "model.zip"), "--eval-episodes", "1", *flags]
        done = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True)
        assert done.returncode == 2 and done.stderr.startswith("error: --model") and expected in done.stderr, done.stderr
    assert sorted(path.name for path in tmp_path.iterdir()) == ["rl"]


def test_the_poses_and_twist_an_env_hands_out_are_copies():
    """Old: initial_pose, goal_pose and camera_twist were views of the env's own arrays: a user's edit of the goal
    moved the goal the next step's info was scored against."""
    env = make("vsim/ServoFace-v0")
    try:
        env.reset(seed=0)
        goal, twist = env.goal_pose, env.camera_twist
        goal.d[2] += 0.5
        twist[:] = 9.0
        env.initial_pose.d[0] += 1.0
        assert env.goal_pose.d[2] == goal.d[2] - 0.5 and not (env.camera_twist == 9.0).any()
        assert np.array_equal(env.initial_pose.d, env.episodes.initial_pose.d[0])
    finally:
        env.close()


def test_an_image_env_refuses_a_thread_other_than_its_views():
    """Old: env.step in a worker thread, its views' GL context made in the main thread, died in PyOpenGL's
    EGLError(EGL_BAD_ACCESS); the env goes on in its own thread."""
    from concurrent.futures import ThreadPoolExecutor

    from vsim.sim.render import RenderError

    env = make("vsim/ServoFace-v0", observation="image")
    try:
        env.reset(seed=0)
        action = np.zeros(env.action_space.shape, dtype=np.float32)
        with ThreadPoolExecutor(1) as pool:
            with pytest.raises(RenderError, match="^the env's views: its GL contexts were made in thread"):
                pool.submit(env.step, action).result()
        assert env.step(action)[0].shape == env.observation_space.shape
    finally:
        env.close()


def test_a_features_env_keeps_no_frame_images():
    """Old: every env asked the sensor for its goal images, which made the rendered sensor keep latency_frames + 1
    images a world for the features observation too, which shows none of them."""
    from vsim.run.scenario import load_scenario

    scenario = load_scenario(REPO / "scenarios" / "env_face.yaml", ["sensing.mode=rendered", "sensing.latency_frames=3", "camera.width=320", "camera.height=240"])
    for observation, kept in (("features", 0), ("image", 4)):
        env = ServoEnv(scenario=scenario, observation=observation)
        try:
            env.reset(seed=0)
            for _ in range(3):
                env.step(np.zeros(env.action_space.shape, dtype=np.float32))
            assert sum(map(len, env.task.episodes.sensor._image_ring)) == kept, observation
        finally:
            env.close()
