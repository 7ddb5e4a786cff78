"""Episodes of a scenario in N worlds at once: the runner's parts, as the Gymnasium envs step them.

:class:`Episodes` holds the runner's pieces (scene, worlds, plant, sensor, metrics, termination:
vsim.run and vsim.sim) for N worlds whose episodes start and end on their own. An env step is
:meth:`Episodes.start` for the worlds that begin an episode, :meth:`Episodes.actuate` for the
others, then one :meth:`Episodes.observe` of every world: its true state, one sensor frame, its
metrics and, for the worlds that moved, whether their episode ended (:meth:`Episodes.observe` of some
worlds observes only those: a vector env's partial reset). The single env is N = 1.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from vsim.controllers.base import Command
from vsim.math.se3 import Pose
from vsim.measurement import Measurement
from vsim.run.metrics import RunMetrics, compute_metrics, inside_tolerance, pose_errors
from vsim.run.runner import build_estimate, build_plant, build_scene, build_target, resolve_states
from vsim.run.scenario import Scenario
from vsim.run.sensors import build_sensor
from vsim.run.termination import ConvergenceClock, Termination, check_termination
from vsim.run.trajectory import EpisodeLog, StepRecord, Trajectory
from vsim.sim.worlds import TrueState, Worlds

ACTIONS = ("wrench", "twist")
_NO_INFO = Command("twist", np.zeros((0, 6)), np.zeros(0, dtype=bool), {})  # an env's actions carry no controller info
_VALID = np.ones(1 << 16, dtype=bool)  # every action is a valid command


class Observation(NamedTuple):
    """Every world after an env step."""

    truth: TrueState
    measurement: Measurement
    position_error: np.ndarray  # (N,) m
    rotation_error_deg: np.ndarray  # (N,)
    termination: np.ndarray  # (N,) Termination codes; RUNNING where the episode goes on (and where it just began)
    truncated: np.ndarray  # (N,) the time limit reached while running


class Episodes:
    """N worlds of a scenario with episodes of their own.

    ``action``: ``"wrench"`` (body wrenches) or ``"twist"`` (body twists, tracked by the plant's
    velocity loop or followed exactly on a kinematic plant); ``action_scale`` (6,) turns a unit
    action into that command. ``backend``: ``"cpu"`` (:class:`~vsim.sim.worlds.Worlds`, MuJoCo C) or
    ``"warp"`` (:class:`~vsim.sim.warp_worlds.WarpWorlds`, MuJoCo Warp). Each world's episode is recorded (:meth:`trajectory`), and scored from its
    record (:meth:`result`), as the runner scores a run. ``images``: the episodes keep the sensor's images (its
    goal images, and its frames' for latency: the image observation's); without it none is kept.
    """

    def __init__(
        self, scenario: Scenario, count: int, action: str, action_scale: np.ndarray, backend: str = "cpu", images: bool = False,
    ):
        self.scenario = scenario
        self.images = images
        self.count = count
        self.action = action
        self.action_scale = np.asarray(action_scale, dtype=float)
        self.camera = scenario.sensor_camera()
        self.target = build_target(scenario)
        self.estimate = build_estimate(scenario, self.camera, self.target)
        self.scene = build_scene(scenario, self.camera, self.target)
        self.worlds = build_worlds(self.scene, count, backend)
        self.plant = build_plant(scenario, self.worlds)
        self.seeds = np.zeros(count, dtype=np.int64)  # the sensors' noise seeds
        self.sensor = build_sensor(self)
        self.frame_skip = scenario.dynamics.control_period_steps
        self.dt = self.frame_skip * scenario.dynamics.dt
        #: ``duration_s`` in steps: the loss penalty's horizon (the steps an episode would still have had)
        self.duration_steps = int(np.ceil(scenario.duration_s / self.dt - 1e-9))
        #: the truncation: duration_steps, or a sooner limit the vector env was given (as gym.make's TimeLimit)
        self.max_episode_steps = self.duration_steps
        self.initial_pose = Pose.identity(count)
        self.goal_pose = Pose.identity(count)
        self.goal: Measurement | None = None  # each world's goal measurement (a row per world)
        self.clock = ConvergenceClock(count, scenario.success.hold_s)
        self.log = EpisodeLog(count, action)
        self.steps = np.zeros(count, dtype=np.int64)
        self.moved = np.zeros(count, dtype=bool)  # actuated since the last observation
        self.refused = np.zeros(count, dtype=bool)  # MuJoCo refused the last command (the runner's invalid_command)
        self.commands = np.zeros((count, 6))
        self.observation: Observation | None = None
        #: Each world's goal image as its camera took it, by world (a sensor that takes images: the rendered one).
        self.goal_images: dict[int, np.ndarray] = {}

    def draw_poses(self, which: str, rngs: list[np.random.Generator]) -> Pose:
        """The scenario's ``initial`` or ``goal`` poses (n,), drawn from each of ``rngs`` where they are random (as
        the runner draws a seed's: initial, then goal)."""
        return resolve_states(self.scenario, which, self.camera, self.target, rngs)

    def start(self, worlds: np.ndarray, initial: Pose, goal: Pose, noise_seeds: np.ndarray) -> None:
        """New episodes in ``worlds`` (the first call: every world) from the poses (n,), with these noise seeds."""
        self.initial_pose.R[worlds], self.initial_pose.d[worlds] = initial.R, initial.d
        self.goal_pose.R[worlds], self.goal_pose.d[worlds] = goal.R, goal.d
        self.worlds.reset(goal, worlds)
        self.sensor.reset(worlds, noise_seeds)  # the goal image as a new run's: full search, its own noise
        goal_rows = self.sensor.goal_measurement(self.worlds.truth(worlds))
        goal_images = self.sensor.images(worlds) if self.images else None
        if goal_images is not None:
            self.goal_images.update(zip(worlds.tolist(), goal_images))
        if self.goal is None:
            if len(worlds) != self.count:
                raise ValueError("Episodes.start: the first episodes must start in every world")
            self.goal = goal_rows
        else:
            self.goal.assign(worlds, goal_rows)
        self.worlds.reset(initial, worlds)
        self.sensor.reset(worlds, noise_seeds)
        self.clock.reset(worlds)
        self.log.begin(worlds)
        self.steps[worlds] = 0
        self.moved[worlds] = False
        self.refused[worlds] = False
        self.commands[worlds] = 0.0

    def actuate(self, worlds: np.ndarray, actions: np.ndarray) -> None:
        """One env step of ``worlds`` with unit actions (n, 6), already clipped to [-1, 1]."""
        command = actions * self.action_scale
        self.refused[worlds] = ~self.plant.execute(worlds, self.action, command, self.frame_skip)
        self.steps[worlds] += 1
        self.moved[worlds] = True
        self.commands[worlds] = command

    def observe(self, worlds: np.ndarray | None = None) -> Observation:
        """Worlds ``worlds`` (all by default) now: true state, one sensor frame, metrics; the episodes of the
        worlds that moved may end. The rows of the Observation are those worlds."""
        worlds = self.worlds.all if worlds is None else worlds
        truth = self.worlds.truth(worlds)
        measurement = self.sensor.measure(truth)
        self.log.append(StepRecord.of(truth, measurement, Command(self.action, self.commands[worlds], _VALID[: len(worlds)], {})))
        goal_pose = self.goal_pose if len(worlds) == self.count else self.goal_pose[worlds]
        position_error, rotation_error = pose_errors(truth.target_in_camera, goal_pose)
        held = self.clock.held(worlds, truth.time, inside_tolerance(position_error, rotation_error, self.scenario.success))
        termination = check_termination(self.scenario.termination, truth, position_error, _NO_INFO, held)
        moved = self.moved[worlds]
        termination = np.where(self.refused[worlds], Termination.INVALID_COMMAND, termination)
        termination = np.where(moved, termination, Termination.RUNNING)
        truncated = (termination == Termination.RUNNING) & moved & (self.steps[worlds] >= self.max_episode_steps)
        self.moved[worlds] = False
        self.observation = Observation(truth, measurement, position_error, rotation_error, termination, truncated)
        return self.observation

    def result(self, world: int, termination: Termination, wall_time: float) -> RunMetrics:
        """World ``world``'s RunMetrics of its episode so far, from its record (as the runner scores a run)."""
        return compute_metrics(
            self.trajectory(world), self.scenario.success, self.camera, self.initial_pose[world], self.goal_pose[world],
            termination.label, wall_time,
        )

    def trajectory(self, world: int) -> Trajectory:
        """World ``world``'s episode so far."""
        return self.log.trajectory(world)

    def close(self) -> None:
        self.sensor.close()


def build_worlds(scene, count: int, backend: str) -> Worlds:
    """The N worlds of ``scene`` on ``backend``; MuJoCo Warp is imported only when asked for."""
    if backend == "warp":
        from vsim.sim.warp_worlds import WarpWorlds

        return WarpWorlds(scene, count)
    return Worlds(scene, count)
