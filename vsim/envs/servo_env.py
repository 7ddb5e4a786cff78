"""A Gymnasium environment: drive the camera body until its view of the target matches a goal view.

## Description

A target (a polyhedron face, a marked sphere, a truncated pyramid or a point
cloud) is fixed at the world origin; the camera body floats freely (vsim's
scene and plant). Each episode draws an initial and a goal pose from the
scenario (``RandomPoseSpec``, or fixed poses) with the episode's seed, exactly as
:class:`vsim.run.runner.Simulation` does with ``scenario.seed``. The agent moves
the camera until the features seen match the goal features.

## Action space

``Box(-1, 1, (6,), float32)``, camera frame, linear part first:

* ``action="wrench"`` (the default on a ``second_order`` plant): the body wrench
  ``(force * max_force, torque * max_torque)``, held for ``frame_skip`` physics steps;
* ``action="twist"`` (the default on a ``kinematic`` plant): the body twist
  ``(v * max_linear_speed, w * max_angular_speed)``, followed exactly on the
  kinematic plant or through the plant's velocity loop on a second-order one.

Actions are clipped to [-1, 1]; a non-finite action raises ``ValueError``.

## Observation space (``observation=``)

* ``"features"``: ``Box(float32)``, the concatenation of (see ``observation_structure``)

  ==============  =======  ===================================================================
  part            size     content
  ==============  =======  ===================================================================
  pixels          2N       current feature pixels (u, v) as ``2 u / width - 1``, ``2 v / height - 1``
                           (in [-1, 1] inside the image); 0 where the feature is not seen
  goal_pixels     2N       the goal features, the same way
  visible         N        1 where the feature is seen, else 0
  twist           6        the camera body's own twist over (max_linear_speed, max_angular_speed),
                           clipped to [-2, 2]
  outline         6        marked sphere only: centre pixel of the sphere (clipped to [-2, 2]) and
                           its apparent radius lambda = rho / |d| (paper 001 eq. 6), current then goal;
                           0 while the sphere image is not measured
  ==============  =======  ===================================================================

* ``"image"``: the eye camera's rendered image, ``Box(0, 255, (H, W, 3), uint8)`` at
  ``image_size = (W, H)`` with the scenario camera's field of view (K scaled to the
  image size); with ``goal_image=True`` the goal view is stacked on the channels:
  ``(H, W, 6)``, current first.
* ``"both"``: ``Dict(features=..., image=...)`` (one level).

## Rewards

Per step, from the true state (not the measurement)::

    reward = - error_weight * e - action_cost_weight * mean(action**2)
             + convergence_bonus                 on the step that converges
             - (feature_loss_penalty + error_weight * e * steps_left)   on feature loss / divergence

``e`` is the RMS, over the target's feature points (plus, for the marked sphere,
its centre point and the relative apparent-radius error ``lambda / lambda* - 1``),
of the distance between the current and goal normalised pixels, each distance
capped at 2 (points behind the camera count 2). The loss penalty charges the
current error for every step the episode would still have had, so ending an
episode by losing the features never pays. ``info`` holds each term.

## Episode end

``terminated`` when the rules of :class:`~vsim.run.runner.ConvergenceTracker`
(the runner's) say ``converged`` (pose errors under ``success`` tolerances for ``hold_s``),
``features_lost`` (with ``termination.stop_on_feature_loss``) or ``diverged``
(too far, behind the camera). ``truncated`` when ``duration_s`` is reached
(``max_episode_steps = ceil(duration_s / dt)`` steps). The last step's ``info`` has
``termination``, ``is_success`` and ``metrics``: :class:`vsim.run.metrics.RunMetrics`
as a dict, kept up to date step by step (:class:`vsim.run.metrics.RunningMetrics`; a test
checks it against :func:`vsim.run.metrics.compute_metrics` on the episode's trajectory),
the same numbers ``vsim run`` reports for a classical controller.
Every step's ``info`` has ``time_s``, ``position_error_m``, ``rotation_error_deg``,
``visible_features``, ``min_fov_margin_px``, ``feature_error`` and the reward terms
``reward_error``, ``reward_action``, ``reward_bonus``, ``reward_penalty``.
The runner's ``left_safe_set`` end is a controller's and does not apply here.

## What controllers and scripts read

``env.unwrapped.measurement`` (the scenario's sensor now), ``goal_measurement``,
``camera_twist``, ``estimate`` (the controller's camera and target model),
``action_from_command(command)``, ``measurement_from_features(obs)``,
``metrics()`` and, with ``record_trajectory=True``, ``trajectory`` (the runner's
Trajectory, for plots); see :mod:`vsim.envs.policies`.

## Rendering

``render_mode="rgb_array"``: :meth:`render` returns the overview camera and the
eye camera side by side, each ``render_size``; :meth:`render_views` returns them
apart. No ``"human"`` mode. Renderers are created on first use, in the process
that uses them, so no GL context exists before vector-env workers start.

## Arguments

See :class:`ServoEnv`. ``dt = frame_skip * dynamics.dt`` and
``metadata["render_fps"] = 1 / dt``; the built-in scenarios step the physics at
25 ms, two steps per action (20 Hz, 200 steps in 10 s).

## Speed

The true state is read straight from MuJoCo's ``qpos``/``qvel`` and projected with
plain Python floats (:class:`_Geometry`); a wrench action is :meth:`Plant.apply_wrench`
written out (one ``mj_step`` call for all physics steps of an action; the Scene turns
MuJoCo's collision and constraint phases off where it has no contact or constraint to
find); the run metrics are updated at each step rather than computed from a stored
trajectory (kept only with ``record_trajectory=True``); a drawn goal pose is viewed
without moving the scene there. Tests check each of these against Scene,
``view_features``, ``Plant.apply_wrench``, ConvergenceTracker, compute_metrics and ``vsim run``.
"""
from __future__ import annotations

import math
import operator
from itertools import chain
import time as wallclock
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from vsim.controllers.base import Command, ControllerError
from vsim.envs import _kernels as kernels
from vsim.math.se3 import Pose, matrix_to_quat, pose_distance
from vsim.measurement import Measurement
from vsim.run.metrics import RunMetrics, RunningMetrics
from vsim.run.runner import Trajectory, build_estimate, build_target, resolve_state
from vsim.run.sampling import PoseSampler
from vsim.run.scenario import Scenario, ScenarioError, load_scenario, parse_scenario
from vsim.sensing.analytic import AnalyticSensor
from vsim.sim.plant import Plant, VelocityLoop
from vsim.sim.render import eye_option, mujoco_renderer, overview_option, render_settings
from vsim.sim.scene import CAMERA_NAME, OVERVIEW_CAMERA, BodyParams, Scene
from vsim.targets import MarkedSphere

OBSERVATIONS = ("features", "image", "both")
ACTIONS = ("wrench", "twist")
TERMINAL = ("converged", "features_lost", "diverged")
ERROR_CAP = 2.0  # largest per-point distance in normalised pixels (and that of a point behind the camera)
TWIST_CLIP = 2.0
OUTLINE_CLIP = 2.0
_IN_FRONT = 1e-9  # view_features' depth threshold
_INTEGRATION_STATE = mujoco.mjtState.mjSTATE_INTEGRATION

_COMMON = {
    "seed": 0,
    "camera": {"width": 640, "height": 480, "fovy_deg": 45.0},
    "sensing": {"mode": "analytic"},
    "dynamics": {
        "mode": "second_order", "mass": 1.0, "inertia": [0.01, 0.01, 0.01], "linear_damping": 2.0,
        "angular_damping": 0.02, "dt": 0.025, "control_period_steps": 2, "velocity_loop_gain": 20.0,
    },
    "duration_s": 10.0,
    "success": {"position_tol": 0.01, "rotation_tol_deg": 1.0, "hold_s": 0.25},
    "termination": {"stop_on_feature_loss": True, "stop_on_convergence": True, "max_distance": 5.0},
}
_GOAL_VIEW = {
    "distance": [0.6, 0.9], "lateral_fraction": 0.2, "tilt_deg": 10.0, "roll_deg": [-20.0, 20.0], "margin_px": 60.0,
}


def _random_view(distance: list[float], lateral_fraction: float, tilt_deg: float) -> dict:
    return {
        "distance": distance, "lateral_fraction": lateral_fraction, "tilt_deg": tilt_deg,
        "roll_deg": [-90.0, 90.0], "margin_px": 40.0,
    }


#: The registered environments' scenarios; scenarios/env_*.yaml hold the same (a test checks it).
DEFAULT_SCENARIOS: dict[str, dict] = {
    "polyhedron_face": {
        "name": "env_face",
        "description": "Gymnasium env: four-point face, random initial and goal views, wrench-driven camera body",
        **_COMMON,
        "target": {"type": "polyhedron_face", "feature_radius": 0.1},
        "controller": {"type": "nf_polyhedron", "gains": {"k": 1.0}},
        "initial": {"random": _random_view([0.7, 1.2], 0.4, 25.0)},
        "goal": {"random": _GOAL_VIEW},
    },
    "marked_sphere": {
        "name": "env_sphere",
        "description": (
            "Gymnasium env: marked sphere, random views inside nf_sphere's safe set, wrench-driven camera body"
        ),
        **_COMMON,
        "target": {"type": "marked_sphere", "radius": 0.1, "arrow_angle_deg": 34.4},
        "controller": {"type": "nf_sphere", "gains": {"K": 1.0}},
        "initial": {"random": _random_view([0.6, 1.2], 0.3, 25.0)},
        "goal": {"random": {**_GOAL_VIEW, "distance": [0.5, 0.8]}},
    },
    "truncated_pyramid": {
        "name": "env_pyramid",
        "description": "Gymnasium env: truncated pyramid (eight corners), random views, wrench-driven camera body",
        **_COMMON,
        "target": {"type": "truncated_pyramid"},
        "controller": {"type": "ibvs", "gains": {"k": 0.5}},
        "initial": {"random": _random_view([0.7, 1.2], 0.4, 20.0)},
        "goal": {"random": _GOAL_VIEW},
    },
}


class ServoEnv(gym.Env, EzPickle):
    """Visual servoing as a Gymnasium environment (the module docstring documents spaces, reward, ends).

    Args:
        scenario: a scenario YAML path, a mapping, a :class:`Scenario`, or None for the
            built-in scenario of ``target`` (:data:`DEFAULT_SCENARIOS`).
        target: target type of the built-in scenario; with ``scenario`` it must match it.
        observation: ``"features"`` | ``"image"`` | ``"both"``.
        action: ``"wrench"`` | ``"twist"``; None: wrench on a second-order plant, twist on a kinematic one.
        frame_skip: physics steps per env step (default: the scenario's ``dynamics.control_period_steps``).
        control_hz: env steps per second, instead of ``frame_skip`` (a whole number of physics steps).
        physics_dt: physics time step (default: ``dynamics.dt``).
        duration_s: episode time limit (default: the scenario's ``duration_s``).
        image_size: (width, height) of the image observation.
        goal_image: stack the goal view on the image observation's channels.
        render_mode: None or ``"rgb_array"``.
        render_size: (width, height) of each view :meth:`render` returns.
        max_force, max_torque: the wrench of a unit action (N, N m).
        max_linear_speed, max_angular_speed: the twist of a unit action (m/s, rad/s); they
            also scale the twist in the observation.
        error_weight, action_cost_weight, convergence_bonus, feature_loss_penalty: the reward terms.
        record_trajectory: keep every step's true state for :attr:`trajectory` (plots, checks). Off by
            default: ``info["metrics"]`` does not need it, and keeping the frames costs time.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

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
        record_trajectory: bool = False,
    ):
        EzPickle.__init__(
            self, scenario, target, observation, action, frame_skip, control_hz, physics_dt, duration_s,
            image_size, goal_image, render_mode, render_size, max_force, max_torque, max_linear_speed,
            max_angular_speed, error_weight, action_cost_weight, convergence_bonus, feature_loss_penalty,
            record_trajectory,
        )
        self.record_trajectory = bool(record_trajectory)
        self.scenario = _env_scenario(scenario, target, frame_skip, control_hz, physics_dt, duration_s)
        self.observation_mode = _choice("observation", observation, OBSERVATIONS)
        self.action_mode = _action_mode(action, self.scenario.dynamics.mode)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: unknown mode '{render_mode}'; accepted: rgb_array or None")
        self.render_mode = render_mode
        self.image_size = _size("image_size", image_size)
        self.render_size = _size("render_size", render_size)
        self.goal_image = bool(goal_image)
        if self.action_mode == "wrench":
            self.action_scale = _scale("max_force, max_torque", max_force, max_torque)
        else:
            self.action_scale = _scale("max_linear_speed, max_angular_speed", max_linear_speed, max_angular_speed)
        self.twist_scale = _scale("max_linear_speed, max_angular_speed", max_linear_speed, max_angular_speed)
        self.reward_weights = {
            "error": float(error_weight), "action": float(action_cost_weight),
            "bonus": float(convergence_bonus), "loss": float(feature_loss_penalty),
        }
        self._build_world()
        self.frame_skip = self.scenario.dynamics.control_period_steps
        self.dt = self.frame_skip * self.scenario.dynamics.dt
        self.max_episode_steps = int(math.ceil(self.scenario.duration_s / self.dt - 1e-9))
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / self.dt}
        self.observation_structure = self._observation_structure()
        self._all_seen_flags = [1.0] * self.target.num_features
        self.observation_space = self._observation_space()
        self.action_space = spaces.Box(-1.0, 1.0, (6,), np.float32)
        self._views: _Views | None = None
        self.record: _EpisodeRecord | None = None
        self._episode_ended = True
        self.episode = 0

    # -- construction -----------------------------------------------------------------
    def _build_world(self) -> None:
        scenario = self.scenario
        self.camera = scenario.camera.camera()
        self.target = build_target(scenario)
        self.estimate = build_estimate(scenario, self.camera, self.target)
        dyn = scenario.dynamics
        body = BodyParams(dyn.mass, tuple(dyn.inertia), dyn.linear_damping, dyn.angular_damping, dyn.dt)
        self.scene = Scene(self.target, self.camera, body)
        self.plant = Plant(self.scene, dyn.mode, VelocityLoop(dyn.velocity_loop_gain, dyn.velocity_loop_gain))
        self._wrench_ctrl = self.scene.wrench_control
        self.is_sphere = isinstance(self.target, MarkedSphere)
        self.sensor = _sensor_for(self)
        self._exact_sensing = _is_exact(scenario.sensing)
        self._geometry = _Geometry(self.scene, self.camera, self.target)
        self._sampler = PoseSampler(self.camera, self.target)
        self._reset_state, self._state_camera = _reset_state(self.scene, self._geometry.qpos_slice)
        self._exact_sensor = AnalyticSensor(self.camera, self.target, provide_pose=scenario.sensing.provide_pose)

    def _observation_structure(self) -> dict[str, int]:
        count = self.target.num_features
        structure = {"pixels": 2 * count, "goal_pixels": 2 * count, "visible": count, "twist": 6}
        if self.is_sphere:
            structure["outline"] = 6
        return structure

    def _features_space(self) -> spaces.Box:
        bounds = {"visible": (0.0, 1.0), "twist": (-TWIST_CLIP, TWIST_CLIP), "outline": (-OUTLINE_CLIP, OUTLINE_CLIP)}
        low, high = [], []
        for part, size in self.observation_structure.items():
            part_low, part_high = bounds.get(part, (-1.0, 1.0))
            low += [part_low] * size
            high += [part_high] * size
        return spaces.Box(np.array(low, np.float32), np.array(high, np.float32), dtype=np.float32)

    def _image_space(self) -> spaces.Box:
        width, height = self.image_size
        return spaces.Box(0, 255, (height, width, 6 if self.goal_image else 3), np.uint8)

    def _observation_space(self) -> spaces.Space:
        if self.observation_mode == "features":
            return self._features_space()
        if self.observation_mode == "image":
            return self._image_space()
        return spaces.Dict({"features": self._features_space(), "image": self._image_space()})

    # -- the Gymnasium API ------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """New episode: initial and goal poses drawn with ``np_random`` (``options`` may fix them).

        ``options={"initial": Pose | 4x4, "goal": Pose | 4x4}`` sets either pose.
        """
        super().reset(seed=seed)
        options = dict(options or {})
        self.initial_pose = _option_pose(options, "initial") or self._draw_pose(self.scenario.initial, "initial")
        self.goal_pose = _option_pose(options, "goal") or self._draw_pose(self.scenario.goal, "goal")
        self._reset_goal()
        initial_qpos = _camera_qpos(self.initial_pose)
        self._reset_scene(initial_qpos)
        self._reseed_sensor(seed)
        # the exact sensor is only asked through `measurement`: it is reset there, before its first frame
        self._sensor_stale = self._exact_sensing
        if not self._sensor_stale:
            self.sensor.reset()
        self.record = _EpisodeRecord() if self.record_trajectory else None
        self._tracker = _Termination(self.scenario, self._goal_frame)
        self._running_metrics = RunningMetrics(self.scenario, self.initial_pose, self.goal_pose)
        self._steps = 0
        self._wall = 0.0
        self._episode_ended = False
        self.episode += 1
        frame = self._geometry.frame_of(initial_qpos, [0.0] * 6, 0.0, self._goal_pairs)
        self._set_frame(frame)
        if self.record is not None:
            self.record.append(self._geometry.with_details(frame), (0.0,) * 6, self._measured_pixels())
        errors = self._tracker.errors(frame)
        self._add_to_metrics(frame, errors)
        return self._observation(), self._step_info(frame, errors)

    def step(self, action):
        if self._episode_ended:
            raise RuntimeError("ServoEnv.step: the episode has ended; call reset() first")
        started = wallclock.perf_counter()
        action = _checked_action(action)
        command = list(map(operator.mul, action, self.action_scale))
        self._actuate(command)
        self._steps += 1
        self._frame = frame = self._geometry.frame(self.scene.data, self._goal_pairs)
        self._measurement = None
        if self.record is not None:
            self.record.append(self._geometry.with_details(frame), command, self._measured_pixels())
        errors = self._tracker.errors(frame)
        self._add_to_metrics(frame, errors)
        termination = self._tracker.check(frame, errors)
        terminated = termination in TERMINAL
        truncated = not terminated and self._steps >= self.max_episode_steps
        reward, info = self._reward(frame, action, termination, errors)
        observation = self._observation()
        self._wall += wallclock.perf_counter() - started
        if terminated or truncated:
            self._episode_ended = True
            info.update(self._episode_info(termination if terminated else "time_limit"))
        return observation, reward, terminated, truncated, info

    def render(self):
        """``rgb_array``: the overview and the eye camera side by side, (H, 2 W, 3) at ``render_size``."""
        if self.render_mode != "rgb_array":
            return None
        views = self.render_views()
        return np.concatenate([views["overview"], views["camera"]], axis=1)

    def render_views(self) -> dict[str, np.ndarray]:
        """The overview (external) camera and the eye camera, each at ``render_size``."""
        views = self._views_now()
        return {"overview": views.overview(self.render_size), "camera": views.eye(self.render_size)}

    def close(self) -> None:
        if self._views is not None:
            self._views.close()
            self._views = None
        close = getattr(self.sensor, "close", None)
        if close is not None:
            close()

    # -- what policies and scripts read ------------------------------------------------
    @property
    def measurement(self) -> Measurement:
        """What the scenario's sensor reports now: the measurement a vsim controller steps on."""
        if self._measurement is None:
            if self._sensor_stale:
                self.sensor.reset()
                self._sensor_stale = False
            self._measurement = self.sensor.measure(self.scene, self.scene.time)
        return self._measurement

    @property
    def goal_measurement(self) -> Measurement:
        """The sensor's measurement at the goal pose (what a vsim controller is built from)."""
        if self._goal_measurement is None:
            self._goal_measurement = self._exact_sensor.measure(frame_pose(self._goal_frame), 0.0)
        return self._goal_measurement

    @property
    def camera_twist(self) -> np.ndarray:
        """The camera body's own twist (v, w) in the camera frame: the controllers' proprioception."""
        return np.array(self._frame.twist)

    @property
    def trajectory(self) -> Trajectory:
        """The episode so far as the runner's :class:`~vsim.run.runner.Trajectory` (for plots)."""
        if self.record is None:
            raise RuntimeError("ServoEnv.trajectory: this env keeps no trajectory; make it with record_trajectory=True")
        return self.record.trajectory()

    def measurement_from_features(self, features) -> tuple[Measurement, Measurement, np.ndarray]:
        """(current measurement, goal measurement, camera twist) rebuilt from a features observation.

        Pixels come back from the normalised values (NaN where not seen); the goal
        features are all seen; the twist is the observation's, clipped as it is there.
        No pose or sphere image: controllers that need one run PnP, or cannot act.
        """
        values = np.asarray(features, dtype=float)
        parts, start = {}, 0
        for name, size in self.observation_structure.items():
            parts[name] = values[start : start + size]
            start += size
        half = np.array(self._geometry.half_size)
        visible = parts["visible"] > 0.5
        pixels = np.where(visible[:, None], (parts["pixels"].reshape(-1, 2) + 1.0) * half, np.nan)
        goal_pixels = (parts["goal_pixels"].reshape(-1, 2) + 1.0) * half
        current = Measurement(self.scene.time, pixels, visible)
        goal = Measurement(0.0, goal_pixels, np.ones(len(goal_pixels), dtype=bool))
        return current, goal, parts["twist"] * np.array(self.twist_scale)

    def action_from_command(self, command: Command) -> np.ndarray:
        """A vsim controller's command as this env's normalised action, clipped to [-1, 1].

        A twist on a wrench env goes through the plant's velocity loop, computed once
        per env step from the current twist and held (the runner recomputes it at
        every physics step).
        """
        value = np.asarray(command.value, dtype=float)
        if command.kind == "wrench" and self.action_mode == "twist":
            raise ControllerError(
                "this env takes twist actions, but the controller outputs a wrench; "
                "use action='wrench' (second-order plant) or the controller's kinematic law"
            )
        if command.kind == "twist" and self.action_mode == "wrench":
            value = self.plant.tracking_wrench(value, np.array(self._frame.twist))
        return np.clip(value / np.array(self.action_scale), -1.0, 1.0).astype(np.float32)

    def metrics(self, termination: str = "time_limit") -> RunMetrics:
        """RunMetrics of the episode so far (what the last step's ``info['metrics']`` holds): the
        numbers :func:`vsim.run.metrics.compute_metrics` gives on :attr:`trajectory`, kept up to date
        at each step (:class:`~vsim.run.metrics.RunningMetrics`)."""
        return self._running_metrics.result(termination, self._wall)

    # -- one step's pieces ------------------------------------------------------------
    def _draw_pose(self, state, field_name: str) -> Pose:
        """The runner's resolve_state; a random pose that needs every feature in view is sample_pose's as
        it stands (sample_pose already draws until every feature is in view; the env keeps its sampler)."""
        if state.random is not None and state.require_all_visible:
            R, d = self._sampler.draw(state.random, self.np_random)
            return Pose._owning(np.array(R).reshape(3, 3), np.array(d))
        return resolve_state(state, field_name, self.camera, self.target, self.np_random)

    def _reset_scene(self, camera_qpos: list[float]) -> None:
        """Scene.reset with the camera body's position already computed (:func:`_camera_qpos`): MuJoCo's
        integration state (time, qpos, qvel, controls, applied forces...: all that mj_step reads) set to that
        of mj_resetData with the camera there, then mj_forward. mj_resetData would also clear a 20 kB buffer
        that mj_forward computes again."""
        model, data = self.scene.model, self.scene.data
        state = self._reset_state
        state[self._state_camera] = camera_qpos
        mujoco.mj_setState(model, data, state, _INTEGRATION_STATE)
        mujoco.mj_forward(model, data)

    def _reset_goal(self) -> None:
        wants_image = self.goal_image and self.observation_mode != "features"
        if self._exact_sensing and not wants_image:  # the goal view without moving the scene there
            self._goal_frame = goal = self._geometry.frame_at_rest(_camera_qpos(self.goal_pose))
        else:
            self._reset_scene(_camera_qpos(self.goal_pose))
            self._goal_frame = goal = self._geometry.frame(self.scene.data)
        self._goal_measurement = None if self._exact_sensing else self.sensor.goal_measurement(self.scene)
        if self._exact_sensing:
            self._goal_features = list(goal.normalised)
        else:
            self._goal_features = self._geometry.normalised(self._goal_measurement.pixels.tolist())
        self._goal_pairs = list(zip(goal.normalised[0::2], goal.normalised[1::2]))  # what frames are compared to
        if self.is_sphere:
            self._goal_outline_true = self._geometry.outline(goal)
            self._goal_features_outline = self._current_outline(goal, self._goal_measurement)
        self._goal_image = self._views_now().eye(self.image_size) if wants_image else None

    def _reseed_sensor(self, seed: int | None) -> None:
        """Seed the sensor's pixel noise per episode: with the reset seed (as ``vsim sweep`` seeds a
        trial's noise with its scenario seed), else a draw from ``np_random`` after the poses."""
        settings = getattr(self.sensor, "settings", None)
        if self._exact_sensing or not hasattr(settings, "seed"):
            return
        noise_seed = seed if seed is not None else int(self.np_random.integers(2**31))
        self.sensor.settings = replace(settings, seed=noise_seed)

    def _add_to_metrics(self, frame: "_Frame", errors: tuple[float, float]) -> None:
        self._running_metrics.add(
            frame.time, errors, frame.min_margin, frame.all_visible, frame.all_unoccluded, frame.min_depth,
            frame.camera_position, frame.d[2],
        )

    def _set_frame(self, frame: "_Frame") -> None:
        self._frame = frame
        self._measurement = None

    def _actuate(self, command: list[float]) -> None:
        if self.action_mode == "wrench":  # Plant.apply_wrench (a test checks they agree)
            self._wrench_ctrl[:] = command
            mujoco.mj_step(self.scene.model, self.scene.data, nstep=self.frame_skip)
            self._wrench_ctrl.fill(0.0)
        else:
            self.plant.track_twist(np.array(command), self.frame_skip)

    def _measured_pixels(self):
        return None if self._exact_sensing else self.measurement.pixels

    def _feature_error(self, frame: "_Frame") -> float:
        """RMS of the capped distances between current and goal normalised pixels (the reward's e)."""
        total, count = frame.goal_squares, len(self._goal_pairs)
        if self.is_sphere:
            (u, v, radius), (goal_u, goal_v, goal_radius) = self._geometry.outline(frame), self._goal_outline_true
            total += _capped_square(u - goal_u, v - goal_v) + min(abs(radius / goal_radius - 1.0), ERROR_CAP) ** 2
            count += 2
        return math.sqrt(total / count)

    def _reward(
        self, frame: "_Frame", action: list[float], termination: str | None, errors: tuple[float, float]
    ) -> tuple[float, dict]:
        """The step's reward and its info: the reward terms, then :meth:`_step_info`'s entries."""
        weights = self.reward_weights
        error = self._feature_error(frame)
        reward_error = -weights["error"] * error
        reward_action = -weights["action"] * sum(map(operator.mul, action, action)) / 6.0
        bonus = weights["bonus"] if termination == "converged" else 0.0
        penalty = 0.0
        if termination in ("features_lost", "diverged"):
            steps_left = self.max_episode_steps - self._steps
            penalty = -(weights["loss"] + weights["error"] * error * steps_left)
        info = {
            "feature_error": error, "reward_error": reward_error, "reward_action": reward_action,
            "reward_bonus": bonus, "reward_penalty": penalty,
            "time_s": frame.time, "position_error_m": errors[0], "rotation_error_deg": errors[1],
            "visible_features": frame.visible_count, "min_fov_margin_px": frame.min_margin,
        }
        return reward_error + reward_action + bonus + penalty, info

    def _step_info(self, frame: "_Frame", errors: tuple[float, float]) -> dict[str, Any]:
        position_error, rotation_error_deg = errors
        return {
            "time_s": frame.time,
            "position_error_m": position_error,
            "rotation_error_deg": rotation_error_deg,
            "visible_features": frame.visible_count,
            "min_fov_margin_px": frame.min_margin,
        }

    def _episode_info(self, termination: str) -> dict[str, Any]:
        metrics = self.metrics(termination)
        return {"termination": metrics.termination, "is_success": bool(metrics.converged), "metrics": metrics.to_dict()}

    # -- observations -------------------------------------------------------------------
    def _observation(self):
        if self.observation_mode == "features":
            return self._features()
        if self.observation_mode == "image":
            return self._image()
        return {"features": self._features(), "image": self._image()}

    def _current_view(self) -> tuple[list, list, bool]:
        """Normalised pixels (u0, v0, u1, ...) and visibility flags of what the sensor reports now, and whether
        all are seen (the exact sensor's are the frame's)."""
        if self._exact_sensing:
            frame = self._frame
            return frame.normalised, frame.visible, frame.all_visible
        measurement = self.measurement
        visible = measurement.visible.tolist()
        return self._geometry.normalised(measurement.pixels.tolist()), visible, all(visible)

    def _features(self) -> np.ndarray:
        normalised, visible, all_seen = self._current_view()
        if all_seen:
            values = normalised + self._goal_features + self._all_seen_flags
        else:
            values, flags = [], []
            for u, v, seen in zip(normalised[0::2], normalised[1::2], visible):
                if seen:
                    values += (u, v)
                    flags.append(1.0)
                else:
                    values += (0.0, 0.0)
                    flags.append(0.0)
            values += self._goal_features
            values += flags
        values += [
            -TWIST_CLIP if t < -TWIST_CLIP else TWIST_CLIP if t > TWIST_CLIP else t
            for t in map(operator.truediv, self._frame.twist, self.twist_scale)
        ]
        if self.is_sphere:
            values += self._current_outline(self._frame, None if self._exact_sensing else self.measurement)
            values += self._goal_features_outline
        return np.array(values, dtype=np.float32)

    def _current_outline(self, frame: "_Frame", measurement: Measurement | None) -> list[float]:
        """The outline part of the features: from the measurement's sphere image, else from the true frame."""
        if measurement is None:
            return self._geometry.measured_outline(frame)
        sphere = measurement.sphere
        if sphere is None:
            return [0.0, 0.0, 0.0]
        u, v = self._geometry.normalised([self._geometry.project(*sphere.centre.tolist())])
        return [_clip(u, OUTLINE_CLIP), _clip(v, OUTLINE_CLIP), float(sphere.radius)]

    def _image(self) -> np.ndarray:
        image = self._views_now().eye(self.image_size)
        if self._goal_image is not None:
            image = np.concatenate([image, self._goal_image], axis=2)
        return image

    def _views_now(self) -> "_Views":
        if self._views is None:
            self._views = _Views(self.scene)
        return self._views


class _Frame:
    """The true state after a step, in plain floats.

    ``R`` (row-major, 9) and ``d`` are the target in the camera frame, ``camera_R`` (its
    transpose) and ``camera_position`` the camera in the world; ``normalised``: the features' pixels as
    (u0, v0, u1, v1, ...) with ``2 u / width - 1``, ``2 v / height - 1`` (NaN behind the camera); per
    feature: ``unoccluded``, ``visible``;
    ``min_margin`` is the smallest signed distance (px) of a feature to the image border
    (Camera.border_margin; -inf behind the camera); ``min_depth``, ``all_visible``, ``visible_count``
    and ``all_unoccluded`` summarise the per-feature lists; ``goal_squares`` is the sum over the
    features of the squared distances to the goal's normalised pixels, each capped at ERROR_CAP**2.
    ``pixels`` (NaN behind the camera), ``depth`` and ``in_image`` are filled in only where they are
    kept (:meth:`_Geometry.with_details`).
    """

    __slots__ = (
        "time", "R", "d", "camera_position", "twist", "pixels", "normalised", "depth", "in_image", "unoccluded",
        "visible", "visible_count", "min_margin", "min_depth", "all_visible", "all_unoccluded", "goal_squares",
    )

    @property
    def camera_R(self) -> tuple:
        R = self.R
        return (R[0], R[3], R[6], R[1], R[4], R[7], R[2], R[5], R[8])


_BEHIND = (math.nan, math.nan)


class _Geometry:
    """:func:`vsim.sensing.analytic.view_features` and the scene's pose reading, for the env's frames.

    The env reads the true state at every step; numpy's per-call overhead on 3-vectors
    dominated the step time, so a frame's quantities come from one compiled call
    (:func:`vsim.envs._kernels.frame_values`) and the rest is plain floats (a test checks
    them against ``Scene`` and ``view_features`` on random poses). The camera has no
    skew (MuJoCo cannot render it; :func:`vsim.sim.scene.set_intrinsics`).
    """

    def __init__(self, scene: Scene, camera, target):
        if not (np.allclose(scene.target_in_world.R, np.eye(3)) and np.allclose(scene.target_in_world.d, 0.0)):
            raise ValueError("ServoEnv expects the target at the world origin (Scene.target_in_world)")
        self.target = target
        self.points = [tuple(point) for point in target.points.tolist()]
        # Python floats: numpy scalars would make every product below a slow numpy operation
        self.fx, self.fy, self.cx, self.cy = (float(value) for value in (camera.fx, camera.fy, camera.cx, camera.cy))
        self.width, self.height = float(camera.width), float(camera.height)
        self.half_size = (camera.width / 2.0, camera.height / 2.0)
        self.all_seen = [True] * len(self.points)  # every frame that sees every feature shares it: read only
        self.rho = float(target.rho)
        joint = scene.model.joint("camera_free")
        self.qpos_slice = slice(int(joint.qposadr[0]), int(joint.qposadr[0]) + 7)
        self.qvel_slice = slice(int(joint.dofadr[0]), int(joint.dofadr[0]) + 6)
        self._data = scene.data
        self._camera_qpos, self._camera_qvel = scene.data.qpos[self.qpos_slice], scene.data.qvel[self.qvel_slice]
        planes = target.occluding_planes
        constants = np.array([self.fx, self.fy, self.cx, self.cy, self.width, self.height])
        self._kernel_terms = (constants, ERROR_CAP * ERROR_CAP, planes.points, planes.normals, planes.offsets,
                              planes.incidence)
        self._points = np.ascontiguousarray(target.points, dtype=float)
        self._layout = kernels.layout(len(self.points))
        self._values = np.empty(self._layout[-1].stop)  # frame_values' output, read out at once
        self._centre_array = np.zeros((len(self.points), 2))  # the goal of a frame that has none
        self._goal_list: list | None = None
        self._goal_pixels = self._centre_array

    def frame(self, data, goal: list | None = None) -> _Frame:
        """The frame of the scene's state (MjData); ``goal``: the goal's normalised pixels as (u, v) pairs."""
        if data is self._data:
            qpos, qvel = self._camera_qpos, self._camera_qvel
        else:
            qpos, qvel = data.qpos[self.qpos_slice], data.qvel[self.qvel_slice]
        return self._frame_of(qpos, qvel, float(data.time), goal)

    def frame_at_rest(self, camera_qpos: list[float]) -> _Frame:
        """The frame of the scene reset with the camera body at ``camera_qpos`` (:func:`_camera_qpos`), at
        rest, at time 0, without touching MuJoCo."""
        return self.frame_of(camera_qpos, [0.0] * 6, 0.0)

    def frame_of(self, qpos: list, qvel: list, time: float, goal: list | None = None) -> _Frame:
        """The frame of the camera body's free-joint position (x, y, z, quaternion w, x, y, z) and velocity."""
        return self._frame_of(np.array(qpos, dtype=float), np.array(qvel, dtype=float), time, goal)

    def _frame_of(self, qpos: np.ndarray, qvel: np.ndarray, time: float, goal: list | None) -> _Frame:
        kernels.frame_values(qpos, qvel, self._points, self._goal_array(goal), *self._kernel_terms, self._values)
        values = self._values.tolist()
        R, d, twist, position, normalised, summaries, unoccluded = self._layout
        frame = _Frame()
        frame.time = time
        frame.R, frame.d, frame.twist = tuple(values[R]), tuple(values[d]), tuple(values[twist])
        frame.camera_position, frame.normalised = tuple(values[position]), values[normalised]
        frame.goal_squares, frame.min_depth, frame.min_margin = values[summaries]
        frame.unoccluded = [flag > 0.0 for flag in values[unoccluded]]
        self._visibility(frame, frame.min_margin >= 0.0)
        return frame

    def _goal_array(self, goal: list | None) -> np.ndarray:
        """``goal`` as an (N, 2) array, converted once per goal list."""
        if goal is None:
            return self._centre_array
        if goal is not self._goal_list:
            self._goal_list, self._goal_pixels = goal, np.array(goal, dtype=float).reshape(-1, 2)
        return self._goal_pixels

    def _visibility(self, frame: _Frame, all_in_image: bool) -> None:
        """``visible`` and the summaries of it and ``unoccluded``; ``all_in_image``: every feature's pixel is in
        the image (0 <= u <= width, 0 <= v <= height: a border margin >= 0), else they are looked at one by one."""
        unoccluded = frame.unoccluded
        frame.all_unoccluded = all(unoccluded)
        if all_in_image and frame.all_unoccluded:
            frame.visible, frame.visible_count, frame.all_visible = self.all_seen, len(self.points), True
            return
        frame.visible = visible = [
            seen and inside for seen, inside in zip(unoccluded, self.with_details(frame).in_image)
        ]
        frame.visible_count = visible.count(True)
        frame.all_visible = frame.visible_count == len(visible)

    def with_details(self, frame: _Frame) -> _Frame:
        """The frame with ``pixels``, ``depth`` and ``in_image`` filled in (what a kept trajectory holds)."""
        fx, fy, cx, cy = self.fx, self.fy, self.cx, self.cy
        r0, r1, r2, r3, r4, r5, r6, r7, r8 = frame.R
        d0, d1, d2 = frame.d
        depth, pixels, in_image = [], [], []
        for x, y, z in self.points:
            pz = r6 * x + r7 * y + r8 * z + d2
            depth.append(pz)
            if pz > _IN_FRONT:
                u = fx * ((r0 * x + r1 * y + r2 * z + d0) / pz) + cx
                v = fy * ((r3 * x + r4 * y + r5 * z + d1) / pz) + cy
                pixels.append((u, v))
                in_image.append(0.0 <= u <= self.width and 0.0 <= v <= self.height)
            else:
                pixels.append(_BEHIND)
                in_image.append(False)
        frame.depth, frame.pixels, frame.in_image = depth, pixels, in_image
        return frame

    def project(self, x: float, y: float, z: float) -> tuple[float, float]:
        """Camera.project of one point; NaN behind the camera (depth <= 1e-9), as view_features."""
        if not z > _IN_FRONT:
            return (math.nan, math.nan)
        return (self.fx * (x / z) + self.cx, self.fy * (y / z) + self.cy)

    def normalised(self, pixels) -> list[float]:
        """(u0, v0, u1, v1, ...) of pixels (u, v): ``2 u / width - 1``, ``2 v / height - 1``."""
        half_w, half_h = self.half_size
        return [value for u, v in pixels for value in (u / half_w - 1.0, v / half_h - 1.0)]

    def outline(self, frame: _Frame) -> tuple[float, float, float]:
        """The sphere's normalised centre pixel and apparent radius rho / |d| (paper 001 eq. 6), true state."""
        x, y, z = frame.d
        radius = self.rho / math.sqrt(x * x + y * y + z * z)
        if not z > _IN_FRONT:
            return (math.inf, math.inf, radius)
        u, v = self.normalised([self.project(x, y, z)])
        return (u, v, radius)

    def measured_outline(self, frame: _Frame) -> list[float]:
        """The outline features the analytic sensor's sphere image gives (zeros when it gives none).

        The analytic sensor measures y when every feature is seen and nu(H) = d . r3 - rho > 0
        (paper 001 eq. 8); its centre s = d / |d| projects to the pixel of d.
        """
        R, d = frame.R, frame.d
        if not frame.all_visible or d[0] * R[2] + d[1] * R[5] + d[2] * R[8] - self.rho <= 0.0:
            return [0.0, 0.0, 0.0]
        u, v, radius = self.outline(frame)
        return [_clip(u, OUTLINE_CLIP), _clip(v, OUTLINE_CLIP), radius]


def _camera_qpos(target_in_camera: Pose) -> list[float]:
    """The camera body's free-joint position (x, y, z, quaternion w, x, y, z) for the target (at the world
    origin) at ``target_in_camera``: the numbers Scene.set_target_in_camera writes, bit for bit (the same
    numpy products where numpy's BLAS rounds differently from Python), without its Pose algebra.
    """
    R = target_in_camera.R
    position = (-(target_in_camera.d @ R)).tolist()
    return position + matrix_to_quat(R.T).tolist()


def _reset_state(scene: Scene, qpos_slice: slice) -> tuple[np.ndarray, slice]:
    """MuJoCo's integration state after mj_resetData, and where the camera body's qpos lies in it."""
    model, data = scene.model, scene.data
    saved = np.empty(mujoco.mj_stateSize(model, _INTEGRATION_STATE))
    mujoco.mj_getState(model, data, saved, _INTEGRATION_STATE)
    mujoco.mj_resetData(model, data)
    state = np.empty_like(saved)
    mujoco.mj_getState(model, data, state, _INTEGRATION_STATE)
    mujoco.mj_setState(model, data, saved, _INTEGRATION_STATE)
    mujoco.mj_forward(model, data)
    offset = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_TIME)  # the state holds time, then qpos
    return state, slice(offset + qpos_slice.start, offset + qpos_slice.stop)


def frame_pose(frame: _Frame) -> Pose:
    """The target-in-camera pose of a frame as a :class:`Pose`."""
    return Pose(np.array(frame.R).reshape(3, 3), frame.d)


class _Termination:
    """:class:`vsim.run.runner.ConvergenceTracker`'s rules on a :class:`_Frame` (a test checks they agree)."""

    def __init__(self, scenario: Scenario, goal: _Frame):
        self.success = scenario.success
        self.termination = scenario.termination
        self.goal_R = goal.R
        self.goal_d = goal.d
        self.inside_since: float | None = None

    def errors(self, frame: _Frame) -> tuple[float, float]:
        """Position error (m) and rotation error (deg) to the goal: Pose.distance_to."""
        position, angle = pose_distance(frame.R, frame.d, self.goal_R, self.goal_d)
        return position, math.degrees(angle)

    def check(self, frame: _Frame, errors: tuple[float, float]) -> str | None:
        """The termination this frame calls for, or None; ``errors`` are :meth:`errors` of the frame."""
        position_error, rotation_error_deg = errors
        if not math.isfinite(position_error) or math.hypot(*frame.d) > self.termination.max_distance:
            return "diverged"
        if frame.min_depth <= 0.0:
            return "diverged"
        if self.termination.stop_on_feature_loss and not frame.all_visible:
            return "features_lost"
        if not (position_error < self.success.position_tol and rotation_error_deg < self.success.rotation_tol_deg):
            self.inside_since = None
            return None
        if self.inside_since is None:
            self.inside_since = frame.time
        if self.termination.stop_on_convergence and frame.time - self.inside_since >= self.success.hold_s - 1e-9:
            return "converged"
        return None


class _EpisodeRecord:
    """The episode's frames; :meth:`arrays` gives a Trajectory's arrays (what compute_metrics reads).

    Keeping the frames and converting each field once, at the episode's end, costs
    less per step than buffering every field at every step.
    """

    FLAGS = ("visible", "in_image", "unoccluded")

    def __init__(self):
        self.frames: list[_Frame] = []
        self.commands: list = []
        self.measured: list = []

    @property
    def count(self) -> int:
        return len(self.frames)

    def append(self, frame: _Frame, command, measured_pixels) -> None:
        self.frames.append(frame)
        self.commands.append(command)
        self.measured.append(measured_pixels)

    def _column(self, name: str, *shape: int, nesting: int = 1, dtype=float) -> np.ndarray:
        """A frame field for every frame as one array; ``nesting``: the field's levels of sequences."""
        values = (getattr(frame, name) for frame in self.frames)
        for _ in range(nesting):
            values = chain.from_iterable(values)
        return np.fromiter(values, dtype=dtype).reshape(self.count, *shape)

    def _poses(self, rotation: str, translation: str) -> np.ndarray:
        poses = np.tile(np.eye(4), (self.count, 1, 1))
        poses[:, :3, :3] = self._column(rotation, 3, 3)
        poses[:, :3, 3] = self._column(translation, 3)
        return poses

    def arrays(self) -> dict[str, np.ndarray]:
        pixels = self._column("pixels", -1, 2, nesting=2)
        flags = {name: self._column(name, -1, dtype=bool) for name in self.FLAGS}
        if all(m is None for m in self.measured):  # exact sensing: the measured pixels are the visible true ones
            measured = np.where(flags["visible"][:, :, None], pixels, np.nan)
        else:
            measured = np.array(self.measured, dtype=float)
        return {
            "time": self._column("time", nesting=0),
            "target_in_camera": self._poses("R", "d"),
            "camera_in_world": self._poses("camera_R", "camera_position"),
            "twist": self._column("twist", 6),
            "command": np.array(self.commands, dtype=float).reshape(self.count, 6),
            "measured_pixels": measured,
            "true_pixels": pixels,
            "depth": self._column("depth", -1),
            **flags,
        }

    def trajectory(self) -> Trajectory:
        record = Trajectory()
        for name, values in self.arrays().items():
            getattr(record, name).extend(list(values))
        return record


class _Views:
    """Offscreen renderers at the env's sizes for the eye and overview cameras, created on first use.

    Built with :mod:`vsim.sim.render` (its fast settings for software EGL: no shadows,
    no multisampling; its fork check; the eye view hides the camera's own shell).
    ``CameraRenderer`` renders the eye at the camera's own resolution only, so the
    env makes its renderers with ``mujoco_renderer`` at ``image_size`` and ``render_size``.
    """

    def __init__(self, scene: Scene):
        self.scene = scene
        self.settings = render_settings(scene.target)
        self.renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self.eye_option = eye_option()
        self.overview_option = overview_option()

    def _renderer(self, size: tuple[int, int]) -> mujoco.Renderer:
        if size not in self.renderers:
            self.renderers[size] = mujoco_renderer(self.scene.model, size[0], size[1], self.settings)
        return self.renderers[size]

    def _render(self, size: tuple[int, int], camera: str, option) -> np.ndarray:
        model, data = self.scene.model, self.scene.data
        mujoco.mj_kinematics(model, data)  # after mj_step the derived poses are the previous state's
        mujoco.mj_camlight(model, data)
        renderer = self._renderer(size)
        renderer.update_scene(data, camera=camera, scene_option=option)
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.settings.shadows
        return renderer.render()

    def eye(self, size: tuple[int, int]) -> np.ndarray:
        return self._render(size, CAMERA_NAME, self.eye_option)

    def overview(self, size: tuple[int, int]) -> np.ndarray:
        return self._render(size, OVERVIEW_CAMERA, self.overview_option)

    def close(self) -> None:
        for renderer in self.renderers.values():
            renderer.close()
        self.renderers.clear()


# -- helpers ------------------------------------------------------------------------------
def _checked_action(action) -> list[float]:
    """The action as 6 floats clipped to [-1, 1]; ValueError if it holds NaN or infinity."""
    values = action.tolist() if isinstance(action, np.ndarray) else np.asarray(action, dtype=float).ravel().tolist()
    if len(values) != 6 or isinstance(values[0], list):
        raise ValueError(f"ServoEnv.step: expected an action of shape (6,), got {np.shape(action)}")
    if not math.isfinite(sum(values)) and not all(map(math.isfinite, values)):  # a finite sum: all are finite
        raise ValueError(f"ServoEnv.step: the action must be finite, got {values}")
    return [-1.0 if value < -1.0 else 1.0 if value > 1.0 else value for value in values]


def _clip(value: float, bound: float) -> float:
    return -bound if value < -bound else bound if value > bound else value


def _capped_square(du: float, dv: float) -> float:
    """Squared distance, capped at ERROR_CAP**2; NaN (a point behind the camera) counts the cap."""
    square = du * du + dv * dv
    return square if square <= ERROR_CAP * ERROR_CAP else ERROR_CAP * ERROR_CAP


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


def _size(name: str, size) -> tuple[int, int]:
    width, height = (int(v) for v in size)
    if not (1 <= width <= 4096 and 1 <= height <= 4096):
        raise ValueError(f"{name}: expected (width, height) in pixels, 1 to 4096, got {size}")
    return width, height


def _scale(names: str, linear: float, angular: float) -> tuple[float, ...]:
    linear, angular = float(linear), float(angular)
    if not (0.0 < linear < math.inf and 0.0 < angular < math.inf):
        raise ValueError(f"{names}: must be positive and finite, got {linear}, {angular}")
    return (linear,) * 3 + (angular,) * 3


def _scenario_from(scenario, target: str | None) -> Scenario:
    if scenario is None:
        if target not in DEFAULT_SCENARIOS:
            raise ValueError(
                "scenario: give a scenario (YAML path, mapping or Scenario) or a target with a built-in "
                f"scenario, one of: {', '.join(DEFAULT_SCENARIOS)} (got target={target!r})"
            )
        return parse_scenario(DEFAULT_SCENARIOS[target])
    if isinstance(scenario, (str, Path)):
        scenario = load_scenario(scenario)
    elif isinstance(scenario, dict):
        scenario = parse_scenario(scenario)
    elif not isinstance(scenario, Scenario):
        raise TypeError(f"scenario: expected a YAML path, a mapping or a Scenario, got {type(scenario).__name__}")
    if target is not None and scenario.target.type != target:
        raise ValueError(f"target: '{target}' does not match the scenario's target '{scenario.target.type}'")
    return scenario


def _env_scenario(scenario, target, frame_skip, control_hz, physics_dt, duration_s) -> Scenario:
    """The scenario with the env's keyword overrides applied (and validated by the schema)."""
    data = _scenario_from(scenario, target).model_dump(mode="json", exclude_none=True)
    dynamics = data["dynamics"]
    if physics_dt is not None:
        dynamics["dt"] = float(physics_dt)
    if frame_skip is not None and control_hz is not None:
        raise ValueError("frame_skip, control_hz: give at most one of them")
    if frame_skip is not None:
        dynamics["control_period_steps"] = int(frame_skip)
    if control_hz is not None:
        dynamics["control_period_steps"] = _steps_per_control(float(control_hz), dynamics["dt"])
    if duration_s is not None:
        data["duration_s"] = float(duration_s)
    try:
        return parse_scenario(data)
    except ScenarioError as error:
        raise ValueError(str(error)) from None


def _steps_per_control(control_hz: float, dt: float) -> int:
    steps = 1.0 / (control_hz * dt) if control_hz > 0 else 0.0
    if round(steps) < 1 or abs(steps - round(steps)) > 1e-6:
        raise ValueError(f"control_hz: {control_hz} Hz is not a whole number of physics steps of {dt} s")
    return int(round(steps))


def _option_pose(options: dict, key: str) -> Pose | None:
    value = options.get(key)
    if value is None or isinstance(value, Pose):
        return value
    return Pose.from_matrix(np.asarray(value, dtype=float))


def _is_exact(sensing) -> bool:
    """The scenario's sensor is the exact analytic projection (then the env computes it itself)."""
    return (
        sensing.mode == "analytic" and sensing.noise_px == 0.0 and sensing.rate_hz is None
        and sensing.latency_frames == 0
    )


def _sensor_for(env: ServoEnv):
    """The scenario's sensor with the runner's convention; the env stands in for the Simulation."""
    from vsim.run.sensors import sensor_factory_for

    try:
        factory = sensor_factory_for(env.scenario)
    except ScenarioError as error:
        raise ValueError(str(error)) from None
    return factory(env)
