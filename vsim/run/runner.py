"""Build a simulation from a scenario, run it headless, record the trajectory, score it.

One control step: true state -> sensor -> measurement -> controller -> command
-> plant (wrench, or twist through the inner velocity loop) -> physics steps.
"""
from __future__ import annotations

import math
import time as wallclock
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from vsim.camera import Camera
from vsim.controllers.base import Controller, ControllerError, Estimate, controller_class
from vsim.math.se3 import Pose
from vsim.measurement import Measurement
from vsim.run.metrics import RunMetrics, compute_metrics
from vsim.run.sampling import sample_pose
from vsim.run.scenario import Scenario, ScenarioError, StateSpec
from vsim.run.sensors import sensor_factory_for
from vsim.sensing.analytic import FeatureView, view_features
from vsim.sim.plant import Plant, VelocityLoop
from vsim.sim.scene import BodyParams, Scene
from vsim.targets import Target, make_target


MIN_VISIBLE = 4  # features a pose must show when not all are required


class Observer(Protocol):
    """Something that watches a run step by step (a video writer, a progress bar)."""

    def on_step(self, run: "Simulation", record: "Trajectory") -> None: ...

    def close(self) -> None: ...


@dataclass
class Trajectory:
    """Everything recorded at each control step; arrays are stacked by :meth:`arrays`."""

    time: list = field(default_factory=list)
    target_in_camera: list = field(default_factory=list)  # 4x4 true poses (read-only: shared with the scene)
    camera_in_world: list = field(default_factory=list)  # 4x4 (read-only)
    twist: list = field(default_factory=list)  # camera body twist (v, w)
    command: list = field(default_factory=list)  # (6,) as the controller gave it
    command_kind: list = field(default_factory=list)  # 'twist' or 'wrench', per step
    measured_pixels: list = field(default_factory=list)  # (N, 2), NaN where missing
    true_pixels: list = field(default_factory=list)  # (N, 2), exact projection
    visible: list = field(default_factory=list)  # (N,) truly visible
    in_image: list = field(default_factory=list)
    unoccluded: list = field(default_factory=list)
    depth: list = field(default_factory=list)  # (N,) feature depths
    info: dict = field(default_factory=dict)  # controller internals, one list per key
    _info_keys: tuple | None = field(default=None, repr=False)  # the last step's info keys, when they are all of info's
    _info_columns: list = field(default_factory=list, repr=False)  # info's lists in that order

    def append_info(self, info: dict) -> None:
        """Add this step's controller internals; a key first seen now is NaN before, a key missing now NaN."""
        keys = tuple(info)
        if keys == self._info_keys:  # the same keys as the last step: one value a column
            for column, value in zip(self._info_columns, info.values()):
                column.append(float(value))
            return
        step = len(self.time) - 1
        columns = self.info
        for key, value in info.items():
            column = columns.get(key)
            if column is None:
                column = columns[key] = [math.nan] * step
            column.append(float(value))
        if len(columns) > len(info):
            for column in columns.values():
                if len(column) < step + 1:
                    column.append(math.nan)
        same_columns = len(columns) == len(keys)
        self._info_keys = keys if same_columns else None
        self._info_columns = [columns[key] for key in keys] if same_columns else []

    def arrays(self) -> dict[str, np.ndarray]:
        out = {
            name: np.asarray(getattr(self, name))
            for name in (
                "time", "target_in_camera", "camera_in_world", "twist", "command", "command_kind", "measured_pixels",
                "true_pixels", "visible", "in_image", "unoccluded", "depth",
            )
        }
        out.update({f"info_{key}": np.asarray(value) for key, value in self.info.items()})
        return out


def build_target(scenario: Scenario) -> Target:
    params = scenario.target.model_dump(exclude={"type"})
    if "arrow_angle_deg" in params:
        params["arrow_angle"] = math.radians(params.pop("arrow_angle_deg"))
    return make_target(scenario.target.type, **params)


def build_estimate(scenario: Scenario, camera: Camera, target: Target) -> Estimate:
    spec = scenario.estimate
    return Estimate(
        camera.with_relative_error(focal=spec.focal_error, principal=spec.principal_error),
        target.scaled(spec.rho_scale),
    )


def resolve_state(state: StateSpec, field_name: str, camera: Camera, target: Target, rng) -> Pose:
    pose = state.target_in_camera.pose() if state.target_in_camera is not None else sample_pose(
        state.random, camera, target, rng
    )
    view = view_features(camera, target, pose)
    enough = view.visible.all() if state.require_all_visible else view.visible.sum() >= MIN_VISIBLE
    if not enough:
        hidden = [label for label, seen in zip(target.labels, view.visible) if not seen]
        reasons = []
        if not view.in_front.all():
            reasons.append("behind the camera")
        if not view.in_image.all():
            reasons.append("outside the image")
        if not view.unoccluded.all():
            reasons.append("hidden by the body")
        raise ScenarioError(
            f"{field_name}.target_in_camera: the target is not fully visible from this pose "
            f"(features {', '.join(hidden)} {' and '.join(reasons)}); choose a pose with every feature in view"
        )
    return pose


class Simulation:
    """A scenario made concrete: scene, plant, sensor, controller, and the poses."""

    def __init__(self, scenario: Scenario, sensor_factory: Callable | None = None):
        self.scenario = scenario
        rng = np.random.default_rng(scenario.seed)
        self.camera = scenario.camera.camera()
        self.target = build_target(scenario)
        self.estimate = build_estimate(scenario, self.camera, self.target)
        try:
            controller_cls = controller_class(scenario.controller.type)
        except ControllerError as error:
            raise ScenarioError(str(error)) from None
        if self.target.kind not in controller_cls.targets:
            raise ScenarioError(
                f"controller.type: '{controller_cls.name}' does not fit target '{self.target.kind}'; "
                f"for {self.target.kind} use one of: {', '.join(_controllers_for(self.target.kind))}"
            )
        self.initial_pose = resolve_state(scenario.initial, "initial", self.camera, self.target, rng)
        self.goal_pose = resolve_state(scenario.goal, "goal", self.camera, self.target, rng)
        dyn = scenario.dynamics
        body = BodyParams(dyn.mass, tuple(dyn.inertia), dyn.linear_damping, dyn.angular_damping, dyn.dt)
        self.scene = Scene(self.target, self.camera, body)
        self.plant = Plant(self.scene, dyn.mode, VelocityLoop(dyn.velocity_loop_gain, dyn.velocity_loop_gain))
        self.sensor = (sensor_factory or sensor_factory_for(scenario))(self)
        self.scene.reset(self.goal_pose)
        goal = self.sensor.goal_measurement(self.scene)
        try:
            self.controller: Controller = controller_cls(goal, self.estimate, dict(scenario.controller.gains))
        except ControllerError as error:
            raise ScenarioError(str(error)) from None
        if dyn.mode == "kinematic" and getattr(self.controller, "output", "twist") == "wrench":
            raise ScenarioError(
                "dynamics.mode: kinematic needs a twist command, but this controller law outputs a wrench; "
                "use dynamics.mode: second_order or the controller's kinematic law"
            )
        self.scene.reset(self.initial_pose)
        self.sensor.reset()
        self.controller.reset()

    def close(self) -> None:
        close = getattr(self.sensor, "close", None)
        if close is not None:
            close()


def _controllers_for(target_kind: str) -> list[str]:
    from vsim.controllers.base import available_controllers

    return [name for name, cls in available_controllers().items() if target_kind in cls.targets]


@dataclass
class RunResult:
    scenario: Scenario
    metrics: RunMetrics
    trajectory: Trajectory
    initial_pose: Pose
    goal_pose: Pose


def _record(record: Trajectory, time: float, frames: np.ndarray, view: FeatureView, measurement: Measurement,
            twist: np.ndarray, command) -> None:
    """Append this step to ``record``: the true state's arrays as they are (``frames``: the scene's read-only
    target-in-camera and camera-in-world matrices; ``view``: its exact view; it makes new ones per state), and
    ``twist`` (camera_twist's new array)."""
    record.time.append(time)
    record.target_in_camera.append(frames[0])
    record.camera_in_world.append(frames[1])
    record.twist.append(twist)
    record.command.append(np.asarray(command.value, dtype=float))
    record.command_kind.append(command.kind)
    record.measured_pixels.append(np.array(measurement.pixels, dtype=float))
    record.true_pixels.append(view.pixels)
    record.visible.append(view.visible)
    record.in_image.append(view.in_image)
    record.unoccluded.append(view.unoccluded)
    record.depth.append(view.depth)
    record.append_info(command.info)


def run_simulation(sim: Simulation, observers: list | None = None) -> RunResult:
    scenario = sim.scenario
    scene, sensor, controller, plant = sim.scene, sim.sensor, sim.controller, sim.plant
    observers = list(observers or [])
    steps = scenario.dynamics.control_period_steps
    period = steps * scenario.dynamics.dt
    n_control = int(math.ceil(scenario.duration_s / period - 1e-9)) + 1
    record = Trajectory()
    tracker = ConvergenceTracker(scenario, sim.goal_pose)
    termination = "time_limit"
    started = wallclock.perf_counter()
    try:
        for k in range(n_control):
            time = scene.time
            measurement = sensor.measure(scene, time)
            twist = scene.camera_twist()
            command = controller.step(measurement, twist)
            pose, view = scene.true_state()
            _record(record, time, scene.true_matrices(), view, measurement, twist, command)
            for observer in observers:
                observer.on_step(sim, record)
            termination = tracker.check(record, measurement, command, pose, view)
            if termination is not None or k == n_control - 1:
                termination = termination or "time_limit"
                break
            value = np.asarray(command.value, dtype=float)
            if not all(map(math.isfinite, value.tolist())):
                termination = "diverged"
                break
            plant.execute(command.kind, value, steps)
    finally:
        for observer in observers:
            observer.close()
    wall = wallclock.perf_counter() - started
    metrics = compute_metrics(record, scenario, sim.camera, sim.initial_pose, sim.goal_pose, termination, wall)
    return RunResult(scenario, metrics, record, sim.initial_pose, sim.goal_pose)


class ConvergenceTracker:
    """Decides when a run ends: converged (held in tolerance), features lost, left the safe set, diverged."""

    def __init__(self, scenario: Scenario, goal_pose: Pose):
        self.success = scenario.success
        self.termination = scenario.termination
        self.goal = goal_pose
        self.inside_since: float | None = None

    def check(
        self, record: Trajectory, measurement: Measurement, command, pose: Pose | None = None, view: FeatureView | None = None
    ) -> str | None:
        """Why the run ends after the step just recorded, or None.

        ``pose`` and ``view`` are that step's true pose and view if at hand (else read back from ``record``).
        """
        pose = pose if pose is not None else Pose.from_matrix(record.target_in_camera[-1])
        depth, visible = (view.depth, view.visible) if view is not None else (record.depth[-1], record.visible[-1])
        position_error, rotation_error = pose.distance_to(self.goal)
        x, y, z = pose.d.tolist()
        now = record.time[-1]
        if not math.isfinite(position_error) or math.sqrt(x * x + y * y + z * z) > self.termination.max_distance:
            return "diverged"
        if min(depth.tolist()) <= 0.0:
            return "diverged"
        if self.termination.stop_on_feature_loss and not all(visible.tolist()):
            return "features_lost"
        if command.info.get("in_domain", 1.0) < 0.5:
            return "left_safe_set"
        inside = position_error < self.success.position_tol and math.degrees(rotation_error) < self.success.rotation_tol_deg
        if not inside:
            self.inside_since = None
            return None
        if self.inside_since is None:
            self.inside_since = now
        if self.termination.stop_on_convergence and now - self.inside_since >= self.success.hold_s - 1e-9:
            return "converged"
        return None


def run_scenario(scenario: Scenario, observers: list | None = None, sensor_factory: Callable | None = None) -> RunResult:
    sim = Simulation(scenario, sensor_factory)
    try:
        return run_simulation(sim, observers)
    finally:
        sim.close()
