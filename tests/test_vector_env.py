"""The native vector env (vsim.envs.vector_env): N envs in one batch give, bit for bit, what N single envs
reset with the same seeds give (Gymnasium's SyncVectorEnv over them), observations, rewards, ends and
info laid out as Gymnasium's vector envs lay it out, in each autoreset mode."""
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import vsim  # noqa: F401  (chooses the GL back end before mujoco is imported)
from vsim.envs import ENV_IDS, register_envs
from vsim.envs.scenarios import DEFAULT_SCENARIOS
from vsim.envs.vector_env import ServoVectorEnv
from vsim.math.se3 import Pose

register_envs()

N = 8
NOISY_FACE = {**DEFAULT_SCENARIOS["polyhedron_face"], "sensing": {"mode": "analytic", "noise_px": 0.5}}


def singles(env_id: str, mode: AutoresetMode, **kwargs) -> SyncVectorEnv:
    return SyncVectorEnv([lambda: gym.make(env_id, **kwargs) for _ in range(N)], autoreset_mode=mode)


def native(env_id: str, mode: AutoresetMode, **kwargs):
    return gym.make_vec(env_id, num_envs=N, vectorization_mode="vector_entry_point", autoreset_mode=mode, **kwargs)


def assert_same(a, b, where=""):
    """Equal observations / infos, bit for bit (NaN equal to NaN); wall times (the only clock) aside."""
    if isinstance(a, tuple):
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{k}]")
        return
    if isinstance(a, dict):
        assert set(a) == set(b), (where, sorted(set(a) ^ set(b)))
        for key in a:
            if key not in ("wall_time_s", "_wall_time_s"):
                assert_same(a[key], b[key], f"{where}/{key}")
        return
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape, (where, a.dtype, b.dtype, a.shape, b.shape)
    if a.dtype != object:
        assert np.array_equal(a, b, equal_nan=True), where
        return
    for x, y in zip(a, b):
        if isinstance(x, (dict, np.ndarray)):
            assert_same(x, y, where)
        else:
            assert x == y or (x is None and y is None), (where, x, y)


def run_both(env_id: str, mode: AutoresetMode, steps: int, scale: float, **kwargs) -> int:
    """Step the native vector env and the single envs with the same seeds and actions; the episodes that ended."""
    batch, reference = native(env_id, mode, **kwargs), singles(env_id, mode, **kwargs)
    seeds = [11, 12, 13, 14, 15, 16, 17, 18]
    assert_same(batch.reset(seed=seeds), reference.reset(seed=seeds), "reset")
    actions = np.random.default_rng(5).uniform(-scale, scale, (steps, N, 6)).astype(np.float32)
    ended = 0
    for k, action in enumerate(actions):
        got, expected = batch.step(action), reference.step(action)
        for name, x, y in zip(("observation", "reward", "terminated", "truncated", "info"), got, expected):
            assert_same(x, y, f"step {k} {name}")
        ended += int((got[2] | got[3]).sum())
    batch.close()
    reference.close()
    return ended


def test_make_vec_gives_the_native_vector_env_for_every_id():
    for env_id in ENV_IDS:
        assert gym.spec(env_id).vector_entry_point == "vsim.envs.vector_env:ServoVectorEnv"
    envs = gym.make_vec("vsim/ServoFace-v0", num_envs=3)  # the registered vector entry point by default
    assert isinstance(envs, ServoVectorEnv) and isinstance(envs, gym.vector.VectorEnv)
    assert envs.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert envs.observation_space.shape == (3, 38) and envs.action_space.shape == (3, 6)
    assert envs.single_observation_space == gym.make("vsim/ServoFace-v0").observation_space
    envs.close()


def test_eight_envs_in_one_batch_are_eight_single_envs_with_the_same_seeds():
    """Each row of the batch, step by step until its episode ends, is what a lone env reset with its seed gives:
    observation, reward, terminated, truncated and every info value it reports (wall times aside)."""
    kwargs = {"duration_s": 1.0, "action": "twist"}
    batch = native("vsim/ServoFace-v0", AutoresetMode.NEXT_STEP, **kwargs)
    envs = [gym.make("vsim/ServoFace-v0", **kwargs) for _ in range(N)]
    seeds = [100 + 7 * i for i in range(N)]
    observations, info = batch.reset(seed=seeds)
    for i, (env, seed) in enumerate(zip(envs, seeds)):
        observation, single_info = env.reset(seed=seed)
        assert np.array_equal(observations[i], observation) and info["_time_s"][i]
        assert all(info[key][i] == value for key, value in single_info.items() if key != "wall_time_s")
    actions = np.random.default_rng(3).uniform(-1.0, 1.0, (20, N, 6)).astype(np.float32)
    running = np.ones(N, dtype=bool)
    ended_by = set()
    for action in actions:
        observations, rewards, terminated, truncated, info = batch.step(action)
        for i in np.flatnonzero(running).tolist():
            observation, reward, single_terminated, single_truncated, single_info = envs[i].step(action[i])
            assert np.array_equal(observations[i], observation) and rewards[i] == reward
            assert (terminated[i], truncated[i]) == (single_terminated, single_truncated)
            for key, value in single_info.items():
                if key == "metrics":
                    for name, number in value.items():
                        if name == "wall_time_s":
                            continue
                        got = info[key][name][i]
                        assert got == number or (got is None and number is None) or (got != got and number != number), name
                elif key != "wall_time_s":
                    assert info[f"_{key}"][i] and info[key][i] == value, key
            if single_terminated or single_truncated:
                running[i] = False
                ended_by.add(single_info["termination"])
    assert not running.any() and len(ended_by) >= 2  # time limits and feature losses
    batch.close()


@pytest.mark.parametrize(
    "env_id, kwargs",
    [("vsim/ServoFace-v0", {}), ("vsim/ServoSphere-v0", {"action": "twist"}), ("vsim/Servo-v0", {"scenario": NOISY_FACE})],
)
def test_next_step_autoreset_equals_single_envs_bit_for_bit(env_id, kwargs):
    """Short episodes and strong actions: time limits and feature losses end episodes on different steps."""
    assert run_both(env_id, AutoresetMode.NEXT_STEP, 70, 1.0, duration_s=1.5, **kwargs) >= 8


@pytest.mark.slow
def test_same_step_autoreset_with_images_equals_single_envs():
    ended = run_both(
        "vsim/ServoPyramid-v0", AutoresetMode.SAME_STEP, 14, 1.0, duration_s=0.5, observation="both",
        image_size=(24, 16), goal_image=True,
    )
    assert ended >= 8


def test_next_step_autoreset_returns_the_first_observation_with_no_reward():
    envs = native("vsim/ServoFace-v0", AutoresetMode.NEXT_STEP, duration_s=0.1)
    envs.reset(seed=0)
    first, *_ = envs.step(np.zeros((N, 6), np.float32))
    _, rewards, terminated, truncated, info = envs.step(np.zeros((N, 6), np.float32))
    assert truncated.all() and not terminated.any() and info["_metrics"].all()
    assert list(info["termination"]) == ["time_limit"] * N and info["metrics"]["steps"].tolist() == [3] * N
    observations, rewards, terminated, truncated, info = envs.step(np.ones((N, 6), np.float32))
    assert not (terminated | truncated).any() and not rewards.any()
    assert "reward_error" not in info and info["_time_s"].all() and not info["time_s"].any()  # episodes begin


def test_disabled_autoreset_resets_the_envs_a_mask_names():
    envs = native("vsim/ServoFace-v0", AutoresetMode.DISABLED, duration_s=0.1)
    single = gym.make("vsim/ServoFace-v0", duration_s=0.1)
    envs.reset(seed=0)
    for _ in range(2):
        *_, truncated, _ = envs.step(np.zeros((N, 6), np.float32))
    assert truncated.all()
    with pytest.raises(RuntimeError, match="reset_mask"):
        envs.step(np.zeros((N, 6), np.float32))
    mask = np.zeros(N, dtype=bool)
    mask[[2, 5]] = True
    observations, info = envs.reset(seed=[0, 0, 42, 0, 0, 43, 0, 0], options={"reset_mask": mask})
    assert np.array_equal(observations[2], single.reset(seed=42)[0]) and np.array_equal(observations[5], single.reset(seed=43)[0])
    assert info["_time_s"].tolist() == mask.tolist()


def test_an_env_reset_with_a_given_pose_draws_the_rest_as_the_single_env_does():
    """The envs draw their episodes ahead (vsim.envs.draws); an episode whose initial pose is given draws only its goal
    and noise seed from the env's generator, as the single env's does, and the episodes after it go on alike."""
    envs = native("vsim/Servo-v0", AutoresetMode.DISABLED, scenario=NOISY_FACE)
    single = gym.make("vsim/Servo-v0", scenario=NOISY_FACE)
    envs.reset(seed=0)
    single.reset(seed=2)
    given = Pose(np.eye(3), [0.02, -0.01, 0.7])
    mask = np.zeros(N, dtype=bool)
    mask[2] = True
    for options in ({}, {}, {"initial": given}, {}, {"goal": given}, {}):
        batch_options = {key: Pose.stack([pose]) for key, pose in options.items()}
        observations, _ = envs.reset(options={"reset_mask": mask, **batch_options})
        observation, _ = single.reset(options=options)
        assert np.array_equal(observations[2], observation), options
        batch_episodes, single_episodes = envs.unwrapped.task.episodes, single.unwrapped.task.episodes
        for which in ("initial_pose", "goal_pose"):
            assert np.array_equal(getattr(batch_episodes, which).d[2], getattr(single_episodes, which).d[0]), which
        assert batch_episodes.sensor.seeds[2] == single_episodes.sensor.seeds[0]


def test_seeds_poses_and_argument_errors():
    envs = native("vsim/ServoFace-v0", AutoresetMode.NEXT_STEP)
    single = gym.make("vsim/ServoFace-v0")
    observations, _ = envs.reset(seed=7)
    assert all(np.array_equal(observations[i], single.reset(seed=7 + i)[0]) for i in (0, N - 1))
    pose = Pose.stack([Pose(np.eye(3), [0.0, 0.0, 0.8 + 0.01 * i]) for i in range(N)])
    _, info = envs.reset(seed=0, options={"initial": pose, "goal": pose.matrix()})
    assert np.allclose(info["position_error_m"], 0.0)
    with pytest.raises(ValueError, match=r"shape \(8, 6\)"):
        envs.step(np.zeros(6, np.float32))
    with pytest.raises(ValueError, match="finite"):
        envs.step(np.full((N, 6), np.nan, np.float32))
    with pytest.raises(ValueError, match="num_envs=8"):
        envs.reset(seed=[1, 2])
    for bad in (1.5, "3"):
        with pytest.raises(ValueError, match="seed: expected None, an int or a list"):
            envs.reset(seed=bad)
    envs.reset(seed=10)
    assert envs.np_random_seed == 10  # the base's generator, seeded as Gymnasium's vector envs seed it
    _, _, _, _, info = envs.step(np.zeros((N, 6), np.float32))
    info["_time_s"][0] = False
    assert info["_position_error_m"][0] and info["_reward_error"][0]  # each key its own mask
    with pytest.raises(TypeError, match="colour"):
        ServoVectorEnv(2, target="polyhedron_face", colour="red")
    with pytest.raises(ValueError, match="observation: unknown value"):
        ServoVectorEnv(2, target="polyhedron_face", observation="pixels")
    with pytest.raises(ValueError, match="render_size: expected"):
        ServoVectorEnv(2, target="polyhedron_face", render_size=(0, 0))
    with pytest.raises(ValueError, match="autoreset_mode: unknown mode 'sometimes'; accepted"):
        ServoVectorEnv(2, target="polyhedron_face", autoreset_mode="sometimes")


def test_a_sooner_time_limit_gives_the_rewards_and_ends_of_single_envs_under_timelimit():
    """max_episode_steps: the native env truncates as gym.make's TimeLimit does, with the same rewards (the loss
    penalty counts the steps to duration_s in both); the info differs where documented (vsim's last-step keys)."""
    limit = 40
    batch = gym.make_vec("vsim/ServoFace-v0", num_envs=N, vectorization_mode="vector_entry_point", max_episode_steps=limit)
    reference = gym.make_vec("vsim/ServoFace-v0", num_envs=N, vectorization_mode="sync", max_episode_steps=limit)
    assert_same(batch.reset(seed=0)[0], reference.reset(seed=0)[0])
    push = np.tile(np.float32([1, 0, 0, 0, 0, 0]), (N, 1))  # features lost at different steps
    losses = 0
    for k in range(limit + 3):
        got, expected = batch.step(push), reference.step(push)
        for name, x, y in zip(("observation", "reward", "terminated", "truncated"), got[:4], expected[:4]):
            assert_same(x, y, f"step {k} {name}")
        losses += int(got[2].sum())
    assert losses > 0
    batch.close()
    reference.close()


def test_reset_options_are_checked_as_the_single_env_checks_them():
    envs = native("vsim/ServoFace-v0", AutoresetMode.NEXT_STEP)
    envs.reset(seed=0)
    before = envs.unwrapped.task.episodes.worlds.states.copy()
    behind = np.tile(np.eye(4), (N, 1, 1))
    behind[:, 2, 3] = [0.8] * (N - 1) + [-0.8]
    refused = {
        "not a dict": ("x", "options: expected a dict with keys initial, goal, reset_mask, got str"),
        "a misspelt key": ({"inital": behind}, "options: unknown key(s) inital; accepted: initial, goal, reset_mask"),
        "one pose for eight envs": ({"initial": np.eye(4)}, "options['initial']: expected 8 poses (one per env reset)"),
        "a target behind the camera": ({"goal": behind}, f"options['goal'][{N - 1}]: the target is not fully visible"),
    }
    for case, (options, expected) in refused.items():
        with pytest.raises(ValueError) as raised:
            envs.reset(options=options)
        assert expected in str(raised.value), case
    assert np.array_equal(envs.unwrapped.task.episodes.worlds.states, before)


def test_render_gives_each_envs_views():
    envs = ServoVectorEnv(2, target="polyhedron_face", render_mode="rgb_array", render_size=(40, 30))
    envs.reset(seed=0)
    frames = envs.render()
    assert len(frames) == 2 and frames[0].shape == (30, 80, 3) and not np.array_equal(frames[0], frames[1])
    envs.close()


def test_stable_baselines3_adapter_steps_the_vector_env():
    pytest.importorskip("stable_baselines3")
    from vsim.envs.sb3 import VectorEnvAdapter

    envs = VectorEnvAdapter(native("vsim/ServoFace-v0", AutoresetMode.SAME_STEP, duration_s=0.1))
    envs.seed(3)
    first = envs.reset()
    assert np.array_equal(first[1], gym.make("vsim/ServoFace-v0").reset(seed=4)[0])
    for _ in range(2):
        observations, rewards, dones, infos = envs.step(np.zeros((N, 6), np.float32))
    assert dones.all() and rewards.dtype == np.float32
    assert infos[0]["TimeLimit.truncated"] and infos[0]["is_success"] is False
    assert infos[0]["terminal_observation"].shape == (38,) and not np.array_equal(infos[0]["terminal_observation"], observations[0])
    with pytest.raises(ValueError, match="SAME_STEP"):
        VectorEnvAdapter(native("vsim/ServoFace-v0", AutoresetMode.NEXT_STEP))


def test_stable_baselines3_adapter_passes_reset_options_and_renders():
    pytest.importorskip("stable_baselines3")
    from vsim.envs.sb3 import VectorEnvAdapter

    envs = VectorEnvAdapter(native("vsim/ServoFace-v0", AutoresetMode.SAME_STEP, render_mode="rgb_array", render_size=(40, 30)))
    pose = np.eye(4)
    pose[2, 3] = 0.8
    envs.set_options({"initial": pose, "goal": pose})  # SB3's one dict for every env
    envs.reset()
    assert np.allclose(envs.env.unwrapped.task.episodes.initial_pose.d, [0.0, 0.0, 0.8])
    assert envs.get_images()[0].shape == (30, 80, 3) and envs.render().ndim == 3
    envs.set_options({"initial": None, "goal": Pose(np.eye(3), [0.0, 0.0, 0.8])})  # None: drawn; a Pose
    envs.reset()
    assert np.allclose(envs.env.unwrapped.task.episodes.goal_pose.d, [0.0, 0.0, 0.8])
    envs.set_options([{"initial": pose}] + [{}] * (N - 1))
    with pytest.raises(ValueError, match="same keys"):
        envs.reset()


def test_a_pickled_vector_env_is_the_same_env_made_anew():
    """As the single env (EzPickle: its arguments, not its state); old: TypeError, cannot pickle 'MjSpec'."""
    import pickle

    env = ServoVectorEnv(num_envs=3, target="truncated_pyramid", autoreset_mode=AutoresetMode.SAME_STEP, max_episode_steps=7)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.num_envs == 3 and clone.max_episode_steps == 7 and clone.autoreset_mode == AutoresetMode.SAME_STEP
    assert np.array_equal(env.reset(seed=[1, 2, 3])[0], clone.reset(seed=[1, 2, 3])[0])
    actions = np.full((3, 6), 0.3, np.float32)
    assert np.array_equal(env.step(actions)[0], clone.step(actions)[0])
