"""A Gymnasium environment: drive the camera body until its view of the target matches a goal view.

## Description

A target (a polyhedron face, a marked sphere, a truncated pyramid or a point
cloud) is fixed at the world origin; the camera body floats freely (vsim's
scene and plant). Each episode draws an initial and a goal pose from the
scenario (``RandomPoseSpec``, or fixed poses) with the episode's generator, as
:class:`vsim.run.runner.Simulation` does with a seed. The agent moves
the camera until the features seen match the goal features. The env is the runner's
parts stepped one world at a time (:class:`vsim.envs.episodes.Episodes`, N = 1).

## Action space

``Box(-1, 1, (6,), float32)``, camera frame, linear part first:

* ``action="wrench"`` (the default on a ``second_order`` plant): the body wrench
  ``(force * max_force, torque * max_torque)``, held for ``frame_skip`` physics steps;
* ``action="twist"`` (the default on a ``kinematic`` plant): the body twist
  ``(v * max_linear_speed, w * max_angular_speed)``, followed exactly on the
  kinematic plant or through the plant's velocity loop on a second-order one.

Actions are clipped to [-1, 1]; an action that is not 6 finite numbers raises ``ValueError``, as does a
keyword argument of the wrong kind (naming it and what it accepts).

## Observation space (``observation=``)

* ``"features"``: ``Box(float32)``, the features of :mod:`vsim.envs.features` (pixels, goal
  pixels, their scaled error, which are seen now and at the goal, twist and, for the marked sphere, its outline),
  from the scenario's sensor.
* ``"image"``: the eye camera's image, ``Box(0, 255, (H, W, 3), uint8)`` at ``image_size = (W, H)``;
  with ``goal_image=True`` the goal view is stacked on the channels: ``(H, W, 6)``, current first
  (with ``"image"`` or ``"both"`` only). Through the rendered sensor (``sensing.mode: rendered``) it is
  the image of the frame the sensor delivered, as its camera took it (frame rate, latency, exposure,
  gamma, image noise, blur and distortion), scaled to ``image_size`` (``cv2.INTER_AREA``), and the goal view is the
  goal's frame; with the analytic sensor, which takes no image, it is the eye's ideal view now (rendered
  at ``image_size``).
* ``"both"``: ``Dict(features=..., image=...)`` (one level).

## Rewards

:mod:`vsim.envs.rewards`, from the true state; ``info`` holds each term.

## Episode end

``terminated`` when the runner's rules (:func:`vsim.run.termination.check_termination`) say
``converged`` (pose errors under ``success`` tolerances for ``hold_s``), ``features_lost`` (with
``termination.stop_on_feature_loss``), ``diverged`` (a feature behind the camera), ``too_far`` (beyond
``termination.max_distance``) or ``invalid_command`` (MuJoCo refused the action's command and stopped the
world, as in ``vsim run``). ``truncated``
when ``duration_s`` is reached (``max_episode_steps = ceil(duration_s / dt)`` steps, ``termination``
``time_limit``; the registered ids leave ``spec.max_episode_steps`` None, since the limit follows
``duration_s``, ``control_hz`` and ``frame_skip``: ``env.unwrapped.max_episode_steps`` holds it. A
``gym.make(..., max_episode_steps=K)`` TimeLimit truncates sooner, without vsim's last-step keys). The last
step's ``info`` has ``termination``, ``is_success`` and ``metrics``: the runner's
:class:`vsim.run.metrics.RunMetrics` as a dict, the numbers ``vsim run`` reports.
Every step's ``info`` has ``time_s``, ``position_error_m``, ``rotation_error_deg``,
``visible_features``, ``min_fov_margin_px``, ``feature_error`` and the reward terms
``reward_error``, ``reward_action``, ``reward_bonus``, ``reward_penalty``.

## What controllers and scripts read

``env.unwrapped.model`` and ``.data`` (MuJoCo's, as Gymnasium's ``MujocoEnv`` has them; ``data``
is set to the current state each time it is read, a copy: hold it across a step and it is stale),
``measurement`` (the scenario's sensor now), ``goal_measurement``, ``camera_twist``, ``estimate`` (the
controller's camera and target model), ``action_from_command(command)``, ``measurement_from_features(obs)``,
``metrics()`` and ``trajectory`` (the episode so far, the runner's Trajectory, for plots); see :mod:`vsim.envs.policies`.

## Rendering

``render_mode="rgb_array"``: :meth:`render` returns the overview camera and the eye camera side
by side, each ``render_size``; :meth:`render_views` returns them apart. ``render_mode="human"``:
MuJoCo's passive viewer shows the scene at every ``reset`` and ``step``, paced to real time
(:mod:`vsim.run.viewer`; it needs a display, checked when the env is made).

## Arguments

See :class:`ServoEnv`. ``dt = frame_skip * dynamics.dt`` and ``metadata["render_fps"] = 1 / dt``;
the built-in scenarios step the physics at 25 ms, two steps per action (20 Hz, 200 steps in 10 s).
"""
from __future__ import annotations

import copy
import numbers
import time as wallclock
from pathlib import Path


import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from vsim.controllers.base import Command, ControllerError
from vsim.envs.draws import noise_seed
from vsim.envs.episodes import ACTIONS
from vsim.envs.rewards import RewardWeights
from vsim.envs.scenarios import env_scenario
from vsim.envs.task import BACKENDS, OBSERVATIONS, REWARD_INFO, ServoTask
from vsim.math.se3 import RIGID_TOLERANCE, Pose
from vsim.measurement import Measurement
from vsim.run.metrics import RunMetrics
from vsim.run.runner import require_in_view
from vsim.run.scenario import MAX_SEED, Scenario
from vsim.run.termination import Termination
from vsim.run.trajectory import Trajectory

_WORLD = np.zeros(1, dtype=np.int64)


class ServoEnv(gym.Env, EzPickle):
    """Visual servoing as a Gymnasium environment (the module docstring documents spaces, reward, ends).

    Args:
        scenario: a scenario YAML path, a mapping, a :class:`Scenario`, or None for the
            built-in scenario of ``target`` (:data:`vsim.envs.scenarios.DEFAULT_SCENARIOS`).
        target: target type of the built-in scenario; with ``scenario`` it must match it.
        observation: ``"features"`` | ``"image"`` | ``"both"``.
        action: ``"wrench"`` | ``"twist"``; None: wrench on a second-order plant, twist on a kinematic one.
        frame_skip: physics steps per env step (default: the scenario's ``dynamics.control_period_steps``).
        control_hz: env steps per second, instead of ``frame_skip`` (a whole number of physics steps).
        physics_dt: physics time step (default: ``dynamics.dt``).
        duration_s: episode time limit (default: the scenario's ``duration_s``).
        image_size: (width, height) of the image observation.
        goal_image: stack the goal view on the image observation's channels.
        render_mode: None, ``"rgb_array"`` or ``"human"``.
        render_size: (width, height) of each view :meth:`render` returns.
        max_force, max_torque: the wrench of a unit action (N, N m).
        max_linear_speed, max_angular_speed: the twist of a unit action (m/s, rad/s); they
            also scale the twist in the observation.
        error_weight, action_cost_weight, convergence_bonus, feature_loss_penalty: the reward terms
            (:mod:`vsim.envs.rewards`).
        backend: ``"cpu"`` (MuJoCo C) or ``"warp"`` (MuJoCo Warp's worlds and batched renderer; the
            ``warp`` extra).

    Every episode is recorded (:attr:`trajectory`), as the runner records a run, and scored from the record.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 20}

    def __init__(
        self,
        scenario: str | Path | dict | Scenario | None = None,
        target: str | None = None,
        observation: str = "features",
        action: str | None = None,
        frame_skip: int | None = None,
        control_hz: float | None = None,
        physics_dt: float | None = None,
        duration_s: float | None = None,
        image_size: tuple[int, int] = (84, 84),
        goal_image: bool = False,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (320, 240),
        max_force: float = 1.0,
        max_torque: float = 0.02,
        max_linear_speed: float = 0.5,
        max_angular_speed: float = 1.0,
        error_weight: float = 1.0,
        action_cost_weight: float = 0.05,
        convergence_bonus: float = 10.0,
        feature_loss_penalty: float = 10.0,
        backend: str = "cpu",
    ):
        EzPickle.__init__(
            self, scenario, target, observation, action, frame_skip, control_hz, physics_dt, duration_s,
            image_size, goal_image, render_mode, render_size, max_force, max_torque, max_linear_speed,
            max_angular_speed, error_weight, action_cost_weight, convergence_bonus, feature_loss_penalty, backend,
        )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: unknown mode '{render_mode}'; accepted: rgb_array, human or None")
        if render_mode == "human":
            _require_display()
        self.render_mode = render_mode
        self.render_size = checked_size("render_size", render_size)
        self.task = build_task(
            1, scenario=scenario, target=target, observation=observation, action=action, frame_skip=frame_skip,
            control_hz=control_hz, physics_dt=physics_dt, duration_s=duration_s, image_size=image_size,
            goal_image=goal_image, max_force=max_force, max_torque=max_torque, max_linear_speed=max_linear_speed,
            max_angular_speed=max_angular_speed, error_weight=error_weight, action_cost_weight=action_cost_weight,
            convergence_bonus=convergence_bonus, feature_loss_penalty=feature_loss_penalty, backend=backend,
        )
        self.scenario, self.observation_mode, self.action_mode = self.task.scenario, self.task.observation_mode, self.task.action
        self.image_size, self.goal_image = self.task.image_size, self.task.goal_image
        self.twist_scale, self.weights = self.task.layout.twist_scale, self.task.weights
        self.episodes = self.task.episodes
        self.camera, self.target, self.estimate = self.episodes.camera, self.episodes.target, self.episodes.estimate
        self.plant = self.episodes.plant
        self.is_sphere = self.task.rho is not None
        self.layout = self.task.layout
        self.observation_structure = dict(self.layout.parts)
        self.frame_skip = self.episodes.frame_skip
        self.dt = self.episodes.dt
        self.max_episode_steps = self.episodes.max_episode_steps
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / self.dt}
        self.observation_space = self.task.observation_space()
        self.action_space = spaces.Box(-1.0, 1.0, (6,), np.float32)
        self._viewer = None  # MuJoCo's passive viewer (render_mode "human"), opened at the first reset
        self._episode_ended = True
        self._wall = 0.0
        self.episode = 0

    # -- MuJoCo, as MujocoEnv has it -----------------------------------------------------------
    @property
    def model(self) -> mujoco.MjModel:
        return self.episodes.scene.model

    @property
    def data(self) -> mujoco.MjData:
        """A new MjData set to the current state each time it is read: the env keeps its worlds' states in one array
        (:class:`vsim.sim.worlds.Worlds`), so this is a copy of it; writing to it changes nothing, and one held across
        ``step`` keeps the state it was read at (it was the scene's one MjData, refilled whenever anything read it)."""
        return copy.copy(self.episodes.worlds.load(0))

    # -- the Gymnasium API ---------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """New episode: initial and goal poses drawn with ``np_random`` (``options`` may fix them).

        ``options={"initial": Pose | 4x4, "goal": Pose | 4x4}`` sets either pose. The sensor's pixel
        noise is seeded with ``seed``, else (when the scenario has noise) with a draw from ``np_random``
        after the poses, as ``vsim sweep`` seeds a trial's noise with its seed.
        """
        super().reset(seed=checked_seed(seed))
        options = checked_options(options)
        initial, goal = (
            self.episodes.draw_poses(which, [self.np_random])[0] if options.get(which) is None else self._option_pose(options, which)
            for which in ("initial", "goal")
        )
        noise = noise_seed(seed, self.np_random, self.scenario.sensing.noisy)
        self.task.start(_WORLD, _batch(initial), _batch(goal), np.array([noise]))
        self._wall = 0.0
        self._episode_ended = False
        self.episode += 1
        step = self.task.observe()
        self._show_human(new_episode=True)
        return self._first(step.observation), {key: _scalar(step.info[key]) for key in step.info if key not in REWARD_INFO}

    def step(self, action):
        if self._episode_ended:
            raise RuntimeError("ServoEnv.step: the episode has ended; call reset() first")
        started = wallclock.perf_counter()
        actions = checked_actions(action, (6,), "ServoEnv.step")[None]
        self.task.actuate(_WORLD, actions)
        step = self.task.observe()
        terminated, truncated = bool(step.terminated[0]), bool(step.truncated[0])
        info = {key: _scalar(value) for key, value in step.info.items()}
        self._wall += wallclock.perf_counter() - started
        self._show_human()
        if terminated or truncated:
            self._episode_ended = True
            termination = Termination(int(step.termination[0])) if terminated else Termination.TIME_LIMIT
            info.update(self.task.episode_info(0, termination, self._wall))
        return self._first(step.observation), float(step.reward[0]), terminated, truncated, info

    def render(self):
        """``rgb_array``: the overview and the eye camera side by side, (H, 2 W, 3) at ``render_size``."""
        if self.render_mode != "rgb_array":
            return None
        views = self.render_views()
        return np.concatenate([views["overview"], views["camera"]], axis=1)

    def render_views(self) -> dict[str, np.ndarray]:
        """The overview (external) camera and the eye camera, each at ``render_size``."""
        views = self.task.views_now()
        return {"overview": views.overview(0, self.render_size), "camera": views.eye(0, self.render_size)}

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        self.task.close()

    # -- what policies and scripts read ------------------------------------------------------------
    @property
    def initial_pose(self) -> Pose:
        """This episode's start (a copy: editing it changes nothing)."""
        return self.episodes.initial_pose[0].copy()

    @property
    def goal_pose(self) -> Pose:
        """This episode's goal (a copy)."""
        return self.episodes.goal_pose[0].copy()

    @property
    def measurement(self) -> Measurement:
        """What the scenario's sensor reported at this step: the measurement a vsim controller steps on."""
        return self.episodes.observation.measurement

    @property
    def goal_measurement(self) -> Measurement:
        """The sensor's measurement at the goal pose (what a vsim controller is built from)."""
        return self.episodes.goal

    @property
    def camera_twist(self) -> np.ndarray:
        """The camera body's own twist (v, w) in the camera frame, (1, 6): the controllers' proprioception (a copy)."""
        return self.episodes.observation.truth.twist.copy()

    @property
    def trajectory(self) -> Trajectory:
        """The episode so far as the runner's :class:`~vsim.run.trajectory.Trajectory` (for plots)."""
        return self.episodes.trajectory(0)

    def measurement_from_features(self, features) -> tuple[Measurement, Measurement, np.ndarray]:
        """(current measurement, goal measurement, camera twist) rebuilt from a features observation."""
        return self.layout.measurements(features, self.episodes.worlds.time(_WORLD))

    def action_from_command(self, command: Command) -> np.ndarray:
        """A vsim controller's command (one row) as this env's normalised action, clipped to [-1, 1].

        A twist on a wrench env goes through the plant's velocity loop, computed once per env step
        from the current twist and held (the runner recomputes it at every physics step).
        """
        value = np.asarray(command.value, dtype=float).reshape(1, 6)
        if command.kind == "wrench" and self.action_mode == "twist":
            raise ControllerError(
                "this env takes twist actions, but the controller outputs a wrench; "
                "use action='wrench' (second-order plant) or the controller's kinematic law"
            )
        if command.kind == "twist" and self.action_mode == "wrench":
            value = self.plant.tracking_wrench(value, self.camera_twist)
        return np.clip(value[0] / self.episodes.action_scale, -1.0, 1.0).astype(np.float32)

    def metrics(self, termination: Termination = Termination.TIME_LIMIT) -> RunMetrics:
        """RunMetrics of the episode so far (what the last step's ``info['metrics']`` holds)."""
        return self.task.result(0, termination, self._wall)

    # -- pieces ------------------------------------------------------------------------------------
    @staticmethod
    def _first(observation):
        """World 0's observation of a batch of one."""
        if isinstance(observation, dict):
            return {key: value[0] for key, value in observation.items()}
        return observation[0]


    def _show_human(self, new_episode: bool = False) -> None:
        """render_mode "human": the current state in MuJoCo's viewer (opened on first use), each episode paced
        to real time; once the window is closed, the episodes go on unshown and unpaced."""
        if self.render_mode != "human":
            return
        from vsim.run import viewer as views

        if self._viewer is None:
            self._viewer, self._pacer = views.open_viewer(self.episodes.scene), views.Pacer()
        if not self._viewer.is_running():
            return
        if new_episode:
            self._pacer.restart()
        self._pacer.wait(float(self.episodes.worlds.time(_WORLD)[0]))
        views.show(self._viewer, lambda: self.episodes.worlds.load(0))

    def _option_pose(self, options: dict, which: str) -> Pose:
        return checked_pose(options[which], f"options['{which}']", self.task, which)


def checked_pose(value, label: str, task: ServoTask, which: str) -> Pose:
    """A reset option's pose (a Pose or a 4x4 matrix), checked: a rigid transform with the target in view as the
    scenario's ``which`` ("initial" or "goal") state asks; ValueError naming ``label`` otherwise."""
    pose = _rigid_pose(value, label)
    state = getattr(task.scenario, which)
    require_in_view(pose, label, task.episodes.camera, task.episodes.target, state.require_all_visible)
    return pose


def build_task(
    count: int, *, scenario, target, observation, action, frame_skip, control_hz, physics_dt, duration_s, image_size,
    goal_image, max_force, max_torque, max_linear_speed, max_angular_speed, error_weight, action_cost_weight,
    convergence_bonus, feature_loss_penalty, backend,
) -> ServoTask:
    """The task of ``count`` worlds from :class:`ServoEnv`'s keyword arguments (checked, each error naming its
    argument): the single env's and the vector env's."""
    scenario = env_scenario(
        scenario, target, _optional(checked_whole, "frame_skip", frame_skip), _optional(_number, "control_hz", control_hz),
        _optional(_number, "physics_dt", physics_dt), _optional(_number, "duration_s", duration_s),
    )
    observation = _choice("observation", observation, OBSERVATIONS)
    action = _action_mode(action, scenario.dynamics.mode)
    if action == "wrench":
        action_scale = _scale("max_force", max_force, "max_torque", max_torque)
    else:
        action_scale = _scale("max_linear_speed", max_linear_speed, "max_angular_speed", max_angular_speed)
    twist_scale = _scale("max_linear_speed", max_linear_speed, "max_angular_speed", max_angular_speed)
    weights = RewardWeights(*(
        _number(name, value, positive=False) for name, value in (
            ("error_weight", error_weight), ("action_cost_weight", action_cost_weight),
            ("convergence_bonus", convergence_bonus), ("feature_loss_penalty", feature_loss_penalty),
        )
    ))
    return ServoTask(
        scenario, count, observation, action, action_scale, twist_scale, weights, checked_size("image_size", image_size),
        _goal_image(goal_image, observation), _choice("backend", backend, BACKENDS),
    )


# -- argument checks ------------------------------------------------------------------------------
def checked_actions(actions, shape: tuple[int, ...], who: str) -> np.ndarray:
    """The actions as floats of ``shape`` clipped to [-1, 1]; ValueError naming ``who`` for another shape (a list or
    an array alike), an entry that is not a real number (a complex one included), or a non-finite entry."""
    try:
        if np.iscomplexobj(actions):
            raise TypeError
        values = np.asarray(actions, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{who}: expected actions of shape {shape} of real numbers, got {actions!r:.80}") from None
    if values.shape != shape:
        raise ValueError(f"{who}: expected actions of shape {shape}, got shape {values.shape}")
    if not np.isfinite(values).all():
        raise ValueError(f"{who}: the actions must be finite, got {values.tolist()!s:.80}")
    return np.clip(values, -1.0, 1.0)


def checked_seed(seed, who: str = "seed"):
    """A reset's seed: None, or a whole number 0 to MAX_SEED (2^63 - 1: the noise seeds are int64, as a scenario's)."""
    if seed is not None and not (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and 0 <= seed <= MAX_SEED):
        raise ValueError(f"{who}: {seed!r:.40}: accepted: None or a whole number 0 to 2^63 - 1")
    return None if seed is None else int(seed)


def _choice(name: str, value: str, options: tuple[str, ...]) -> str:
    if value not in options:
        raise ValueError(f"{name}: unknown value '{value}'; accepted: {', '.join(options)}")
    return value


def _action_mode(action: str | None, dynamics_mode: str) -> str:
    if action is None:
        return "wrench" if dynamics_mode == "second_order" else "twist"
    _choice("action", action, ACTIONS)
    if action == "wrench" and dynamics_mode == "kinematic":
        raise ValueError(
            "action: a wrench cannot drive the kinematic plant; use action='twist' or dynamics.mode: second_order"
        )
    return action


def checked_size(name: str, size) -> tuple[int, int]:
    """(width, height) as two whole numbers of pixels, 1 to 4096 each; ValueError naming ``name`` otherwise."""
    try:
        width, height = size
    except (TypeError, ValueError):
        width = height = None
    if not all(_is_whole(value) and 1 <= value <= 4096 for value in (width, height)):
        raise ValueError(f"{name}: expected (width, height), whole numbers of pixels from 1 to 4096, got {size!r}")
    return int(width), int(height)


def _is_whole(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))


def checked_whole(name: str, value) -> int:
    """A whole number >= 1 (not a float, text or bool); ValueError naming ``name`` otherwise."""
    if not (_is_whole(value) and value >= 1):
        raise ValueError(f"{name}: expected a whole number >= 1, got {value!r}")
    return int(value)


def _number(name: str, value, positive: bool = True) -> float:
    """A finite real number, > 0 (``positive``) or >= 0; ValueError naming ``name`` otherwise."""
    real = isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
    if not (real and np.isfinite(value) and (value > 0 if positive else value >= 0)):
        raise ValueError(f"{name}: expected a finite number {'> 0' if positive else '>= 0'}, got {value!r}")
    return float(value)


def _optional(check, name: str, value):
    return None if value is None else check(name, value)


def _scale(linear_name: str, linear, angular_name: str, angular) -> np.ndarray:
    """(6,): a linear scale (> 0) thrice and an angular one thrice."""
    return np.repeat([_number(linear_name, linear), _number(angular_name, angular)], 3)


def _goal_image(goal_image, observation: str) -> bool:
    if not isinstance(goal_image, (bool, np.bool_)):
        raise ValueError(f"goal_image: expected True or False, got {goal_image!r}")
    if goal_image and observation == "features":
        raise ValueError("goal_image: it stacks the goal view on the image observation, which observation='features' "
                         "has not; accepted: observation='image' or 'both', or goal_image=False")
    return bool(goal_image)


OPTION_KEYS = ("initial", "goal")


def checked_options(options, accepted: tuple[str, ...] = OPTION_KEYS) -> dict:
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ValueError(f"options: expected a dict with keys {', '.join(accepted)}, got {type(options).__name__}")
    unknown = sorted(str(key) for key in options if key not in accepted)
    if unknown:
        raise ValueError(f"options: unknown key(s) {', '.join(unknown)}; accepted: {', '.join(accepted)}")
    return options


def _rigid_pose(value, label: str) -> Pose:
    """A Pose or a 4x4 matrix as one Pose; ValueError naming ``label`` unless it is a finite rigid transform."""
    if isinstance(value, Pose):
        R, d = np.asarray(value.R, dtype=float), np.asarray(value.d, dtype=float)
        if R.shape != (3, 3) or d.shape != (3,):
            raise ValueError(f"{label}: expected one pose (R (3, 3), d (3,)), got R {R.shape}, d {d.shape}")
        T = Pose(R, d).matrix()
    else:
        try:
            T = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{label}: expected a Pose or a 4x4 homogeneous matrix, got {type(value).__name__}") from None
        if T.shape != (4, 4):
            raise ValueError(f"{label}: expected a Pose or a 4x4 homogeneous matrix, got shape {T.shape}")
    pose = Pose.from_matrix(T)
    problem = pose.rigid_problem() or (None if np.abs(T[3] - [0.0, 0.0, 0.0, 1.0]).max() <= RIGID_TOLERANCE else
                                      f"not a rigid transform (last row {T[3].tolist()}); accepted: last row 0 0 0 1")
    if problem:
        raise ValueError(f"{label}: {problem}")
    return pose


def _require_display() -> None:
    from vsim.run.viewer import display_problem

    problem = display_problem()
    if problem is not None:
        raise ValueError(f"render_mode: 'human' opens MuJoCo's viewer, which cannot open here: {problem}")


def _scalar(value: np.ndarray):
    """World 0's info value as a Python number (int for counts, else float)."""
    return int(value[0]) if value.dtype.kind in "iu" else float(value[0])


def _batch(pose: Pose) -> Pose:
    """One pose as a batch of one."""
    return Pose(pose.R.reshape(1, 3, 3), pose.d.reshape(1, 3))

