"""Build N seeded simulations of a scenario, run them in lockstep, record and score each of them.

One control step, for all the running worlds at once: true state -> sensor -> measurement ->
controller -> command (a twist at most ``controller.max_speed``) -> record, metrics, termination ->
plant (wrench, or twist through the inner velocity loop) -> physics steps; a world whose command MuJoCo
refuses (not finite, or beyond its bound) ends as ``invalid_command``. A world whose run has ended stops counting: it is no longer
measured, commanded, stepped or recorded. One run (``vsim run``) is N = 1.
"""
from __future__ import annotations

import math
import time as wallclock
from dataclasses import dataclass, replace
from functools import partial
from typing import Callable, Protocol, Sequence

import mujoco
import numpy as np

from vsim.camera import Camera
from vsim.controllers.base import Controller, ControllerError, Estimate, available_controllers, controller_class
from vsim.math.se3 import Pose
from vsim.run.metrics import RunMetrics, compute_metrics, inside_tolerance, pose_errors
from vsim.run.sampling import sample_poses
from vsim.run.scenario import Scenario, ScenarioError, StateSpec, checked_seeds, control_step_count, parse_scenario
from vsim.run.sensors import build_sensor
from vsim.run.termination import ConvergenceClock, Termination, check_termination
from vsim.run.trajectory import Recorder, StepRecord, Trajectory
from vsim.sensing.analytic import view_features
from vsim.sim.plant import Plant, VelocityLoop
from vsim.sim.scene import BodyParams, Scene, scene_spec
from vsim.sim.worlds import Worlds
from vsim.targets import Target, make_target

MIN_VISIBLE = 4  # features a pose must show when not all are required
MIN_TAG_SIDE_M = 1e-3  # a printed tag smaller than this is refused (the prints round their sizes to whole mm)
RUNNING = Termination.RUNNING.value


class Observer(Protocol):
    """Something that watches a run step by step (a video writer, a progress bar)."""

    def on_step(self, simulation: "Simulation", step: StepRecord) -> None: ...

    def close(self) -> None: ...  # the run ended; an observer with ``abort()`` gets that call instead where it failed


def build_target(scenario: Scenario) -> Target:
    """The scenario's target; ScenarioError where its sizes leave a printed tag under MIN_TAG_SIDE_M across."""
    params = scenario.target.model_dump(exclude={"type"})
    if "arrow_angle_deg" in params:
        params["arrow_angle"] = math.radians(params.pop("arrow_angle_deg"))
    target = make_target(scenario.target.type, **params)
    sides = [tag.side for sheet in target.sheets for tag in sheet.tags]
    if sides and min(sides) < MIN_TAG_SIDE_M:
        raise ScenarioError(
            f"target: a {target.kind} of these sizes has printed tags {1e3 * min(sides):g} mm across; accepted: "
            f"sizes that leave every tag at least {1e3 * MIN_TAG_SIDE_M:g} mm"
        )
    return target


def build_estimate(scenario: Scenario, camera: Camera, target: Target) -> Estimate:
    spec = scenario.estimate
    return Estimate(  # a pinhole: the sensor hands the controller undistorted pixels, whatever the lens
        replace(camera.with_relative_error(focal=spec.focal_error, principal=spec.principal_error), lens=(0.0, 0.0)),
        target.scaled(spec.rho_scale),
    )


def body_params(scenario: Scenario) -> BodyParams:
    dyn = scenario.dynamics
    return BodyParams(dyn.mass, tuple(dyn.inertia), dyn.linear_damping, dyn.angular_damping, dyn.dt)


def build_scene(scenario: Scenario, camera: Camera, target: Target) -> Scene:
    return Scene(target, camera, body_params(scenario))


def scenario_spec(scenario: Scenario) -> mujoco.MjSpec:
    """The MjSpec of the model a run of ``scenario`` steps (``vsim export`` writes it as MJCF)."""
    return scene_spec(build_target(scenario), scenario.camera.camera(), body_params(scenario))


def build_plant(scenario: Scenario, worlds: Worlds) -> Plant:
    dyn = scenario.dynamics
    return Plant(worlds, dyn.mode, VelocityLoop(dyn.velocity_loop_gain, dyn.velocity_loop_gain))


def resolve_states(scenario: Scenario, field_name: str, camera: Camera, target: Target, rngs) -> Pose:
    """The poses (n,) the scenario's ``initial`` or ``goal`` (``field_name``) gives, one per generator of ``rngs``: a
    given pose (checked in view) in every row, or random ones, each drawn from its generator in view (every feature
    at least ``margin_px`` >= 0 inside the image; with the rendered camera, the whole tag that carries it too)."""
    state: StateSpec = getattr(scenario, field_name)
    if state.target_in_camera is None:
        whole_tags = scenario.sensing.mode == "rendered"
        return sample_poses(state.random, camera, target, rngs, f"{field_name}.random", whole_tags)
    pose = state.target_in_camera.pose()
    label = f"{field_name}.target_in_camera"
    unseen = require_in_view(pose, label, camera, target, state.require_all_visible)
    if unseen and field_name == "initial" and scenario.termination.stop_on_feature_loss:
        # allowed by require_all_visible: false, but the loss rule would end the run at its first step
        raise ScenarioError(
            f"{label}: features {', '.join(unseen)} start out of view, and termination.stop_on_feature_loss: true "
            "ends the run at its first step (features_lost); set termination.stop_on_feature_loss: false with "
            "initial.require_all_visible: false"
        )
    return Pose.stack([pose] * len(rngs))


def require_in_view(pose: Pose, label: str, camera: Camera, target: Target, all_visible: bool = True) -> list[str]:
    """ScenarioError (naming ``label``) unless every feature (``all_visible``), else MIN_VISIBLE of them (all of a
    target with fewer: the marked sphere's two), is in view; the labels of the features not in view (none with
    ``all_visible``)."""
    view = view_features(camera, target, pose)
    hidden = [name for name, seen in zip(target.labels, view.visible) if not seen]
    enough = view.visible.all() if all_visible else view.visible.sum() >= min(MIN_VISIBLE, len(target.labels))
    if not enough:
        reasons = []
        if not view.in_front.all():
            reasons.append("behind the camera")
        if not view.in_image.all():
            reasons.append("outside the image")
        if not view.unoccluded.all():
            reasons.append("hidden by the body")
        count = len(target.labels)
        wanted = "every feature" if all_visible or count <= MIN_VISIBLE else f"at least {MIN_VISIBLE} of the {count} features"
        raise ScenarioError(
            f"{label}: {'the target is not fully visible' if all_visible else 'too few features are in view'} from this pose "
            f"(features {', '.join(hidden)} {' and '.join(reasons)}); choose a pose with {wanted} in view"
        )
    return hidden


def scenario_poses(scenario: Scenario, camera: Camera, target: Target, seeds: Sequence[int]) -> tuple[Pose, Pose]:
    """(initial, goal) poses (n,) of the scenario with each of ``seeds``: the random ones drawn from default_rng(seed),
    initial first."""
    rngs = [np.random.default_rng(seed) for seed in seeds]
    initial = resolve_states(scenario, "initial", camera, target, rngs)
    return initial, resolve_states(scenario, "goal", camera, target, rngs)


def require_rigid_poses(poses: tuple[Pose, Pose]) -> None:
    """ValueError unless every row of poses (initial, goal) given to a Simulation is a finite rigid transform. What
    the camera sees there is the run's to find (a start with its features out of view ends as features_lost at its
    first step, as a study's draw may)."""
    for field_name, pose in zip(("initial", "goal"), poses):
        problem = pose.rigid_problem()
        if problem:
            raise ValueError(f"Simulation: poses ({field_name}) {problem}")


def controllers_for(target_kind: str) -> list[str]:
    return [name for name, cls in available_controllers().items() if target_kind in cls.targets]


class Simulation:
    """A scenario made concrete in N worlds, one per seed (default: the scenario's own): scene, worlds,
    plant, sensor, controller, and each world's initial and goal pose.

    ``poses``: (initial, goal) poses (N,) given instead of the scenario's (a study's own draws: finite rigid
    transforms, ValueError else); each world's seed then seeds only its noise. ``sensor_factory(simulation)``
    replaces the scenario's sensor. A Simulation runs once (:func:`run_simulation`).
    """

    def __init__(
        self,
        scenario: Scenario,
        seeds: Sequence[int] | None = None,
        sensor_factory: Callable | None = None,
        poses: tuple[Pose, Pose] | None = None,
    ):
        if not isinstance(scenario, Scenario):
            raise TypeError(f"Simulation: scenario: expected a Scenario (vsim.run.scenario.load_scenario or parse_scenario "
                            f"makes one), got {type(scenario).__name__}")
        parse_scenario(scenario.model_dump())  # its whole-scenario checks again, after any change made to its sections
        self.scenario = scenario
        if poses is not None and not all(isinstance(pose, Pose) and len(pose.batch_shape) == 1 for pose in poses):
            raise ValueError("Simulation: poses are (initial, goal), each a Pose batch (N,); Pose.stack([pose]) makes one")
        if seeds is None:
            seeds = [scenario.seed] * (1 if poses is None else len(poses[1]))
        self.seeds = checked_seeds(seeds)
        self.camera = scenario.sensor_camera()
        self.target = build_target(scenario)
        self.estimate = build_estimate(scenario, self.camera, self.target)
        try:
            controller_cls = controller_class(scenario.controller.type)
        except ControllerError as error:
            raise ScenarioError(str(error)) from None
        if self.target.kind not in controller_cls.targets:
            raise ScenarioError(
                f"controller.type: '{controller_cls.name}' does not fit target '{self.target.kind}'; "
                f"for {self.target.kind} use one of: {', '.join(controllers_for(self.target.kind))}"
            )
        if poses is None:
            poses = scenario_poses(scenario, self.camera, self.target, self.seeds)
        else:
            require_rigid_poses(poses)
        self.initial_pose, self.goal_pose = poses
        if not len(self.initial_pose) == len(self.goal_pose) == len(self.seeds):
            raise ValueError("Simulation: give one seed, one initial and one goal pose per world")
        self.scene = build_scene(scenario, self.camera, self.target)
        self.worlds = Worlds(self.scene, len(self.seeds))
        self.plant = build_plant(scenario, self.worlds)
        self.sensor = (sensor_factory or build_sensor)(self)
        self.worlds.reset(self.goal_pose)
        goal = self.sensor.goal_measurement(self.worlds.truth(self.worlds.all))
        try:
            self.controller: Controller = controller_cls(goal, self.estimate, dict(scenario.controller.gains))
            self.controller.check_camera(self.camera)
        except ControllerError as error:
            raise ScenarioError(str(error)) from None
        if scenario.dynamics.mode == "kinematic" and self.controller.output == "wrench":
            raise ScenarioError(
                "dynamics.mode: kinematic needs a twist command, but this controller law outputs a wrench; "
                "use dynamics.mode: second_order or the controller's kinematic law"
            )
        self.worlds.reset(self.initial_pose)
        self.sensor.reset()
        self.controller.reset()
        self.ran = False  # a Simulation runs once (run_simulation leaves it where its worlds ended)

    @property
    def count(self) -> int:
        return len(self.seeds)

    def close(self) -> None:
        self.sensor.close()


def start_state(scenario: Scenario) -> tuple[np.ndarray, str]:
    """The MuJoCo state (``Scene.STATE``) a run of ``scenario`` starts from (a random start: its seed's draw), after
    the checks a run makes of its start and goal (ScenarioError), and its controller's command kind (twist or
    wrench); with the analytic sensor, so that no GL context is made (a rendered goal image is not detected here)."""
    simulation = Simulation(scenario, sensor_factory=partial(build_sensor, analytic=True))
    simulation.close()
    return simulation.worlds.states[0].copy(), simulation.controller.output


@dataclass
class RunResult:
    scenario: Scenario
    seed: int
    metrics: RunMetrics
    trajectory: Trajectory
    initial_pose: Pose
    goal_pose: Pose


def control_steps(scenario: Scenario) -> int:
    """Control steps of a run: t = 0, one period, ... up to duration_s (the last one included)."""
    dyn = scenario.dynamics
    return control_step_count(scenario.duration_s, dyn.dt, dyn.control_period_steps)


def run_simulation(simulation: Simulation, observers: Sequence[Observer] | None = None) -> list[RunResult]:
    """Run every world of ``simulation`` to its end; one RunResult per world, in world order. A Simulation runs once:
    RuntimeError for one that has run (its worlds, sensor and controller are where that run ended; a run that
    failed before its sensor's first measurement, a RenderError, has not run)."""
    if simulation.ran:
        raise RuntimeError("run_simulation: this Simulation has run already (its worlds, sensor and controller are where "
                           "that run ended); make a new Simulation to run it again")
    scenario, worlds, sensor, controller = simulation.scenario, simulation.worlds, simulation.sensor, simulation.controller
    observers = list(observers or [])
    steps, max_speed = scenario.dynamics.control_period_steps, scenario.controller.max_speed
    last_step = control_steps(scenario) - 1
    recorder = Recorder(simulation.count, controller.output)
    clock = ConvergenceClock(simulation.count, scenario.success.hold_s)
    terminations = np.full(simulation.count, Termination.TIME_LIMIT.value, dtype=np.int64)
    walls = np.zeros(simulation.count)
    active = worlds.all
    started = wallclock.perf_counter()
    try:
        for k in range(last_step + 1):
            truth = worlds.truth(active)
            measurement = sensor.measure(truth)
            simulation.ran = True  # the sensor has moved on (its frame queue, its noise)
            command = controller.step(measurement, truth.twist).speed_limited(max_speed, simulation.target.rho)
            record = StepRecord.of(truth, measurement, command)
            recorder.append(record)
            for observer in observers:
                observer.on_step(simulation, record)
            position_error, rotation_error = pose_errors(truth.target_in_camera, simulation.goal_pose[active])
            held = clock.held(active, truth.time, inside_tolerance(position_error, rotation_error, scenario.success))
            ended = check_termination(scenario.termination, truth, position_error, command, held)
            if k == last_step:
                ended = np.where(ended == RUNNING, Termination.TIME_LIMIT.value, ended)
            stopping = ended != RUNNING
            terminations[active[stopping]] = ended[stopping]
            walls[active[stopping]] = wallclock.perf_counter() - started
            going = ~stopping
            if not going.any():
                break
            moved = simulation.plant.execute(active[going], command.kind, command.value[going], steps)
            refused = active[going][~moved]  # MuJoCo refused the command (not finite, huge) or stopped the world
            terminations[refused] = Termination.INVALID_COMMAND.value
            walls[refused] = wallclock.perf_counter() - started
            active = active[going][moved]
            if not len(active):
                break
    except BaseException:
        if not simulation.ran:  # failed in the first measurement: the sensor's frame clock back to its start
            sensor.reset()
        for observer in observers:
            getattr(observer, "abort", observer.close)()
        raise
    for observer in observers:
        observer.close()
    return [
        RunResult(
            scenario, simulation.seeds[world],
            compute_metrics(
                trajectory, scenario.success, simulation.camera, simulation.initial_pose[world],
                simulation.goal_pose[world], Termination(terminations[world]).label, walls[world],
            ),
            trajectory, simulation.initial_pose[world].copy(), simulation.goal_pose[world].copy(),
        )
        for world, trajectory in enumerate(recorder.trajectories())
    ]


def run_scenario(scenario: Scenario, observers: Sequence[Observer] | None = None, seeds: Sequence[int] | None = None) -> list[RunResult]:
    """Build the simulation of ``scenario`` (one world per seed; default: the scenario's seed), run it, close it."""
    simulation = Simulation(scenario, seeds)
    try:
        return run_simulation(simulation, observers)
    finally:
        simulation.close()
