"""The env's inputs: ``reset(options=...)`` takes a rigid transform with the target in view, and ``step`` an action
of shape (6,), a list or an array alike; anything else is one clear ValueError, before the episode changes."""
import numpy as np
import pytest

from vsim.envs.servo_env import ServoEnv
from vsim.math.se3 import Pose, rot_z


def at(z: float, x: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [x, 0.0, z]
    return T


@pytest.fixture(scope="module")
def env():
    env = ServoEnv(target="polyhedron_face")
    yield env
    env.close()


def test_given_poses_are_used(env):
    env.reset(seed=0, options={"initial": at(1.0).tolist(), "goal": Pose(rot_z(0.2), [0.0, 0.0, 0.8])})
    assert np.allclose(env.initial_pose.matrix(), at(1.0)) and np.allclose(env.goal_pose.R, rot_z(0.2))


REFUSED = {
    "not a dict": ([at(1.0)], "options: expected a dict with keys initial, goal, got list"),
    "a misspelt key": ({"inital": at(1.0)}, "options: unknown key(s) inital; accepted: initial, goal"),
    "a 3x3": ({"initial": np.eye(3)}, "options['initial']: expected a Pose or a 4x4 homogeneous matrix, got shape (3, 3)"),
    "ragged": ({"initial": [[1, 0], [0]]}, "options['initial']: expected a Pose or a 4x4 homogeneous matrix, got list"),
    "text": ({"goal": "eye"}, "options['goal']: expected a Pose or a 4x4 homogeneous matrix, got str"),
    "NaN": ({"initial": np.full((4, 4), np.nan)}, "options['initial']: the transform must be finite"),
    "scaled": ({"initial": np.diag([2.0, 1.0, 1.0, 1.0]) + at(1.0) - np.eye(4)}, "options['initial']: not a rigid transform"),
    "a reflection": ({"initial": np.diag([1.0, 1.0, -1.0, 1.0]) + at(1.0) - np.eye(4)}, "det R = -1"),
    "a projective last row": ({"initial": at(1.0) + np.array([[0, 0, 0, 0]] * 3 + [[0.1, 0, 0, 0]])}, "last row [0.1, 0.0, 0.0, 1.0]"),
    "a batch of poses": ({"goal": Pose(np.eye(3)[None], np.array([[0.0, 0.0, 0.8]]))}, "expected one pose (R (3, 3), d (3,))"),
    "behind the camera": ({"initial": at(-1.0)}, "options['initial']: the target is not fully visible from this pose (features p0, p1, p2, p3 behind the camera"),
    "out of view": ({"goal": at(1.0, x=5.0)}, "options['goal']: the target is not fully visible from this pose (features p0, p1, p2, p3 outside the image"),
}


@pytest.mark.parametrize("case", sorted(REFUSED), ids=str)
def test_reset_options_are_checked(case, env):
    options, expected = REFUSED[case]
    env.reset(seed=0, options={"initial": at(1.0), "goal": at(0.8)})
    before = env.episodes.worlds.states.copy()
    with pytest.raises(ValueError) as raised:
        env.reset(seed=0, options=options)
    assert expected in str(raised.value) and "\n" not in str(raised.value)
    assert np.array_equal(env.episodes.worlds.states, before)


ACTIONS = {
    "five numbers": ([0.0] * 5, "expected actions of shape (6,), got shape (5,)"),
    "a row of six": ([[0.0] * 6], "expected actions of shape (6,), got shape (1, 6)"),
    "a number": (0.5, "expected actions of shape (6,), got shape ()"),
    "words": (["a"] * 6, "expected actions of shape (6,) of real numbers, got ['a', 'a'"),
    "ragged": ([[0.0, 1.0], [2.0]], "expected actions of shape (6,) of real numbers, got [[0.0, 1.0], [2.0]]"),
    "NaN": ([np.nan] * 6, "the actions must be finite"),
    "complex": ([1 + 5j] * 6, "expected actions of shape (6,) of real numbers"),  # old: the imaginary part dropped
}


@pytest.mark.parametrize("case", sorted(ACTIONS), ids=str)
def test_actions_are_checked_the_same_for_lists_and_arrays(case, env):
    action, expected = ACTIONS[case]
    env.reset(seed=0)
    forms = [action]
    try:
        forms.append(np.array(action, dtype=complex if case == "complex" else float))
    except (TypeError, ValueError):
        pass  # words and ragged lists have no array form
    for form in forms:
        with pytest.raises(ValueError, match="ServoEnv.step: ") as raised:
            env.step(form)
        assert expected in str(raised.value), str(raised.value)
    assert env.step([0.0] * 6)[0].shape == env.observation_space.shape


@pytest.mark.parametrize("seed", [2**63, 2**64, -1, 1.5, True])
def test_a_seed_beyond_int64_is_refused_by_name(seed, env):
    """Old: an OverflowError from deep inside (the noise seeds are int64), or numpy's SeedSequence error."""
    with pytest.raises(ValueError, match="seed: .*accepted: None or a whole number 0 to 2\\^63 - 1"):
        env.reset(seed=seed)
    assert env.reset(seed=2**63 - 1)[0].shape == env.observation_space.shape


def test_the_vector_envs_inputs_are_checked_by_name():
    """Old: words gave numpy's bare error, complex actions lost their imaginary part, seed + i overflowed, and
    max_episode_steps (which gym.make_vec passes on) was an unexpected keyword."""
    from vsim.envs.vector_env import ServoVectorEnv

    envs = ServoVectorEnv(num_envs=2, target="polyhedron_face", max_episode_steps=3)
    try:
        with pytest.raises(ValueError, match="seed \\(env 1's, seed \\+ 1\\): .*accepted"):
            envs.reset(seed=2**63 - 1)
        envs.reset(seed=0)
        for actions in ([["a"] * 6] * 2, np.ones((2, 6)) * (1 + 5j)):
            with pytest.raises(ValueError, match="ServoVectorEnv.step: expected actions of shape \\(2, 6\\) of real numbers"):
                envs.step(actions)
        ends = [envs.step(np.zeros((2, 6)))[3] for _ in range(3)]
        assert [truncated.tolist() for truncated in ends] == [[False, False], [False, False], [True, True]]
    finally:
        envs.close()
