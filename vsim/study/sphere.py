"""Paper 001 Sec. V's study parts: trials drawn inside Y_safe, and the referee that scores them.

Sampler ``sphere_safe_set``: initial and goal poses are drawn in the model space, not by the schema's
``random`` sampler (which draws poses with every feature in the image, not y in Y_safe): z is drawn in
Z = B x S^1 x [-1, 1] x B (27), mapped to y = f^-1(z) (30) and to H = c^-1(y) (46) with rho = 0.1 m, and
redrawn until every feature is visible and the y the controller will read (its own reading, through its estimate) is inside Y_safe. Shares of
the trials: 40% uniform in Z (|v|, |zeta|, |u| <= 0.9), 30% with the initial y near the boundary of
Y_safe (one of |v|, |zeta|, |u| in [0.9, 0.98]), 30% whose initial pose is the goal turned by 135-180
deg about the optical axis (and moved 0.85-1.2 times as far); the column ``kind`` says which. Trial i
of every condition comes from default_rng([study seed, i]), so rows that differ only by plant and rho
estimate share their poses (the exact sphere and the PnP cloud, both read as c(H), share them too). For
the point cloud, every tenth trial uses the paper's hand-picked bad geometry delta_x = 0.2, delta_z = 0
(planar); the others draw delta_x in [0.2, 1] and delta_z in [0, 1] (the trial then runs alone, its
target its own); the cloud is scaled to rho = 0.1 m (its features inside that sphere about the body
origin). Which target a condition reads comes from its scenario: the marked sphere, or the point cloud
through (38)-(41) (``controller.gains.measurement: approximation``) or its PnP pose (``pnp``).

Referee ``sphere_safe_set``: success = final position error < 1% of the goal distance and rotation
error < the scenario's rotation tolerance (held its ``hold_s``), with every feature visible all the way
and the controller's measured y inside Y_safe (26) all the way. The tolerance is each trial's own, so
the scenario must not stop on convergence (``termination.stop_on_convergence: false``): the referee
(:class:`TrialReferee`) holds each world's tolerance and stops it once converged, and ends a world the
controller cannot act on ('left_safe_set', 'no_measurement', 'singular'). The runner's columns of a world the
referee stopped read ``termination`` 'stopped_by_referee', ``converged`` False and no ``time_to_converge_s``
(its own tolerance is not the trial's): ``success``, ``outcome`` and ``converged_at_s`` are the study's verdict.
``other``: the termination of
a failure with no safe-set, occlusion or FOV event. The point cloud read through (38)-(41) fails this way,
'time_limit', where the paper reports all its trials converged; many of these runs are slow, not stuck: given
75 s instead of 25 the kinematic rows (2026-12-25) converge in 44, 43 and 45 of 50 (rho true, halved, doubled;
42, 32 and 43 in 25 s). With rho true the 6 left are the 5 planar clouds (delta_z = 0: NF values of 7e-8 to
3e-6 at 75 s, 2.7-54 deg from the goal, and trial 35 still moving, 103 deg off) and trial 42, standing still with the NF's value
at 5e-15 and the pose 49 deg off: the approximate image at the goal's while the pose is not, an equilibrium of
the approximation away from the goal.

The study: ``scenarios/studies/paper001_sphere.yaml`` (and ``paper001_sphere_rendered.yaml``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
from pydantic import Field

from vsim.controllers.base import ControllerError, Estimate, resolved_gains
from vsim.controllers.nf_sphere import read_sphere_image
from vsim.math.se3 import Pose, rot_z
from vsim.math.sphere_map import (
    SafeSet,
    camera_map_inverse,
    model_map,
    model_map_inverse,
)
from vsim.run.metrics import pose_errors
from vsim.run.runner import build_estimate, build_target as runner_build_target
from vsim.run.sampling import SamplingError
from vsim.run.scenario import parse_scenario
from vsim.run.termination import ConvergenceClock
from vsim.run.sensors import AnalyticSensorAdapter
from vsim.sensing.analytic import view_features
from vsim.study.parts import Draw, Params, Referee, Sampler, TrialRef, register_referee, register_sampler, scenario_pose
from vsim.study.spec import StudyError

RHO = 0.1  # the true radius (m): of the marked sphere, and of the cloud's sphere about its origin


POSITION_TOL_FRACTION = 0.01


INTERIOR_REACH = 0.9  # |v|, |zeta|, |u| of goals and uniform initial conditions


BOUNDARY_REACH = (0.9, 0.98)  # one of them, for near-boundary initial conditions


ROLL_DEG = (135.0, 180.0)


ROLL_DEPTH_FACTOR = (0.85, 1.2)


BAD_CLOUD = (0.2, 0.0)


MAX_DRAWS = 20_000



def safe_set(controller) -> SafeSet:
    """The safe set (26) of a scenario's nf_sphere controller, its gains resolved as the controller resolves them;
    StudyError naming the gains where they make none."""
    try:
        gains = resolved_gains(controller)
    except ControllerError as error:  # it names the gain
        raise StudyError(str(error)) from None
    try:
        return SafeSet(gains["theta"], gains["lambda_min"], gains["lambda_max"], gains["epsilon"])
    except ValueError as error:  # "<gain>: ..."
        raise StudyError(f"controller.gains.{error}") from None



# -- the target of a trial ----------------------------------------------------------------------


def cloud_geometry(index: int, rng: np.random.Generator) -> tuple[float, float]:
    if index % 10 == 5:
        return BAD_CLOUD
    return float(rng.uniform(0.2, 1.0)), float(rng.uniform(0.0, 1.0))


def target_spec(target: str, geometry: tuple[float, float]) -> dict:
    """The schema's target field; the cloud (43) scaled so its farthest feature is RHO from its origin."""
    if target == "sphere":
        return {"type": "marked_sphere", "radius": RHO, "arrow_angle_deg": 34.4}
    delta_x, delta_z = geometry
    extent = max(math.hypot(0.5, delta_z), math.hypot(1.0, delta_x))
    return {"type": "point_cloud", "delta_x": delta_x, "delta_z": delta_z, "scale": RHO / extent}


def build_target(spec: dict):
    return runner_build_target(parse_scenario(_scenario_shell(spec)))


def _scenario_shell(target: dict) -> dict:
    identity = {"target_in_camera": {"position": [0.0, 0.0, 0.5]}}
    return {"target": target, "controller": {"type": "nf_sphere"}, "initial": identity, "goal": identity}



# -- drawing initial and goal poses inside Y_safe ---------------------------------------------


def _disc_point(rng: np.random.Generator, low: float, high: float) -> list[float]:
    """A point of the annulus low <= |p| <= high, uniform in area."""
    radius = math.sqrt(rng.uniform(low * low, high * high))
    angle = rng.uniform(-math.pi, math.pi)
    return [radius * math.cos(angle), radius * math.sin(angle)]


def interior_z(rng: np.random.Generator) -> np.ndarray:
    """z = (v, alpha, zeta, u) in Z with |v|, |zeta|, |u| <= INTERIOR_REACH."""
    v = _disc_point(rng, 0.0, INTERIOR_REACH)
    u = _disc_point(rng, 0.0, INTERIOR_REACH)
    alpha = rng.uniform(-math.pi, math.pi)
    zeta = rng.uniform(-INTERIOR_REACH, INTERIOR_REACH)
    return np.array([*v, alpha, zeta, *u])


def boundary_z(rng: np.random.Generator) -> np.ndarray:
    """z in Z with one of |v| (mark near the outline), |zeta| (too near or far), |u| (near the FOV cone) near 1."""
    z = interior_z(rng)
    factor = rng.integers(3)
    if factor == 0:
        z[0:2] = _disc_point(rng, *BOUNDARY_REACH)
    elif factor == 1:
        z[3] = rng.choice([-1.0, 1.0]) * rng.uniform(*BOUNDARY_REACH)
    else:
        z[4:6] = _disc_point(rng, *BOUNDARY_REACH)
    return z


def pose_from_z(z: np.ndarray, safe: SafeSet) -> Pose:
    """H = c^-1(f^-1(z)), eqs. (30) and (46), for a sphere of radius RHO."""
    return camera_map_inverse(*model_map_inverse(z, safe), RHO)


def reach(z: np.ndarray) -> float:
    """How far z is towards the boundary of Z: the largest of |v|, |zeta|, |u|."""
    return max(math.hypot(z[0], z[1]), abs(z[3]), math.hypot(z[4], z[5]))


@dataclass(frozen=True)
class Condition:
    """What one draw must satisfy: features visible and the y the controller reads inside Y_safe, within reach: the
    analytic sensor's measurement at the pose, as the runner's sensor makes it (the marked sphere's y through the
    camera estimate), read as the controller reads it (:func:`vsim.controllers.nf_sphere.read_sphere_image`)."""

    target: str
    target_object: object
    camera: object
    safe: SafeSet
    estimate: Estimate
    reading: str  # the controller's gains.measurement: how it reads a point cloud's y

    @cached_property
    def sensor(self) -> AnalyticSensorAdapter:
        """The runner's analytic sensor of this camera, estimate and target (one for every draw)."""
        return AnalyticSensorAdapter(self.camera, self.estimate.camera, self.target_object)

    def measured_reach(self, pose: Pose) -> float | None:
        poses = Pose.stack([pose])
        view = view_features(self.camera, self.target_object, poses)
        if not view.visible.all():
            return None
        measurement = self.sensor.measure_at(poses, view, np.zeros(1), np.zeros(1, dtype=int))
        image = read_sphere_image(measurement, self.estimate, self.reading)[0]
        if not self.safe.contains(*image)[0]:
            return None
        return reach(model_map(*image, self.safe)[0])


def draw(condition: Condition, rng: np.random.Generator, propose, accept) -> Pose:
    for _ in range(MAX_DRAWS):
        pose = propose(rng)
        measured = condition.measured_reach(pose)
        if measured is not None and accept(measured):
            return pose
    raise SamplingError(f"sphere_safe_set: {condition.target}: no acceptable pose in {MAX_DRAWS} draws")


KINDS = ("uniform", "boundary", "roll", "uniform", "boundary", "roll", "uniform", "boundary", "roll", "uniform")


def trial_kind(index: int) -> str:
    """40% uniform, 30% near the boundary, 30% rolled, interleaved so that short runs see every kind."""
    return KINDS[index % len(KINDS)]


def _interior(measured_reach: float) -> bool:
    return measured_reach <= INTERIOR_REACH


def _near_boundary(measured_reach: float) -> bool:
    return BOUNDARY_REACH[0] <= measured_reach <= BOUNDARY_REACH[1]


def _inside(measured_reach: float) -> bool:
    return measured_reach < 1.0


def draw_poses(condition: Condition, kind: str, rng: np.random.Generator) -> tuple[Pose, Pose]:
    """(initial, goal) for one trial of the given kind."""
    safe = condition.safe
    goal = draw(condition, rng, lambda r: pose_from_z(interior_z(r), safe), _interior)
    if kind == "uniform":
        initial = draw(condition, rng, lambda r: pose_from_z(interior_z(r), safe), _interior)
    elif kind == "boundary":
        initial = draw(condition, rng, lambda r: pose_from_z(boundary_z(r), safe), _near_boundary)
    else:
        initial = draw(condition, rng, lambda r: rolled(goal, r), _inside)
    return initial, goal


def rolled(goal: Pose, rng: np.random.Generator) -> Pose:
    """The goal turned by +-(135-180) deg about the optical axis, at 0.85-1.2 times its distance."""
    angle = math.radians(rng.uniform(*ROLL_DEG)) * rng.choice([-1.0, 1.0])
    turn = rot_z(angle)
    return Pose(turn @ goal.R, rng.uniform(*ROLL_DEPTH_FACTOR) * (turn @ goal.d))



# -- the referee ----------------------------------------------------------------------------------


class TrialReferee:
    """The study's referee around a simulation's controller, per world (arrays (N,), rows ``measurement.worlds``).

    * A step the controller cannot act on ends the run (the runner stops a world whose command
      reports ``referee_stop`` 1, as 'stopped_by_referee'); ``reason`` records why:
      'left_safe_set' (the measured y is outside Y_safe), 'no_measurement' (features missing,
      PnP failed) or 'singular'. Either stop ends the world's run, so each world gets one
      reason at most.
    * Success tolerances of each trial's own: the position tolerance is a share of each goal's
      distance (``position_tol`` (N,)), which the runner's metrics (one tolerance for all worlds)
      cannot hold, so the worlds' scenario does not stop on convergence and the referee does: a
      world whose pose errors (:func:`vsim.run.metrics.pose_errors` of its true pose) have stayed
      under its tolerances for ``hold_s`` (the runner's own :class:`~vsim.run.termination.ConvergenceClock`)
      stops with reason 'converged'. ``held`` is each world's at its latest step.
    """

    def __init__(self, simulation, position_tol: np.ndarray, rotation_tol_deg: float, hold_s: float):
        self.controller = simulation.controller
        self.worlds = simulation.worlds
        self.goal_pose = simulation.goal_pose  # not 'goal': that is the controller's goal measurement
        self.position_tol = np.asarray(position_tol, dtype=float)
        self.rotation_tol_deg = rotation_tol_deg
        self.reason = np.full(simulation.count, None, dtype=object)
        self.clock = ConvergenceClock(simulation.count, hold_s)
        self.held = np.zeros(simulation.count, dtype=bool)

    def __getattr__(self, name):
        return getattr(self.controller, name)

    def step(self, measurement, camera_twist):
        worlds = measurement.worlds
        command = self.controller.step(measurement, camera_twist)
        invalid = ~command.valid
        converged = self.hold(worlds) & ~invalid  # a step it cannot act on is no convergence (as the runner ranks them)
        if invalid.any():
            self.reason[worlds[invalid]] = self._why(measurement, invalid)
        self.reason[worlds[converged]] = "converged"
        return command._replace(info={**command.info, "referee_stop": (invalid | converged).astype(float)})

    def hold(self, worlds: np.ndarray) -> np.ndarray:
        """Update and return (n,) whether each world's pose errors have stayed inside its tolerances hold_s."""
        position_error, rotation_error = pose_errors(self.worlds.camera_pose(worlds).inverse(), self.goal_pose[worlds])
        inside = (position_error < self.position_tol[worlds]) & (rotation_error < self.rotation_tol_deg)
        self.held[worlds] = self.clock.held(worlds, self.worlds.time(worlds), inside)
        return self.held[worlds]

    def _why(self, measurement, rows: np.ndarray) -> np.ndarray:
        image = self.controller.image(measurement.select(rows))
        inside = self.controller.safe.contains(*image)
        return np.where(~image.measured, "no_measurement", np.where(inside, "singular", "left_safe_set"))

    def outcome(self, world: int, termination: str) -> "TrialOutcome":
        """World ``world``'s outcome once its run ended with the runner's ``termination``."""
        stopped = termination == "stopped_by_referee"
        ran_out = termination in ("time_limit", "converged")  # the runner's own 'converged': its one tolerance
        converged = (stopped and self.reason[world] == "converged") or (ran_out and bool(self.held[world]))
        if stopped:
            termination = self.reason[world]
        elif ran_out:
            termination = "converged" if converged else "time_limit"
        invalid = self.reason[world] if self.reason[world] != "converged" else None
        since = float(self.clock.inside_since[world]) if converged else None
        return TrialOutcome(converged, termination, since, invalid)


class TrialOutcome(NamedTuple):
    converged: bool
    termination: str  # converged, time_limit, left_safe_set, no_measurement, singular, features_lost, diverged, too_far
    time_to_converge_s: float | None
    invalid: str | None  # why the controller could not act, if it could not at some step


def score(result, outcome: TrialOutcome, position_tol: float, rotation_tol_deg: float) -> dict:
    data = result.trajectory.arrays()
    metrics = result.metrics
    fov_event = not bool(data["in_image"].all())
    occlusion_event = not bool(data["unoccluded"].all())
    left_safe_set = outcome.invalid == "left_safe_set"
    final_ok = metrics.final_position_error_m < position_tol and metrics.final_rotation_error_deg < rotation_tol_deg
    success = outcome.converged and final_ok and not (fov_event or occlusion_event or outcome.invalid)
    termination = outcome.termination
    if termination == "no_measurement" and len(data["time"]) == 1:
        termination = "no_measurement_at_start"  # the sensor could not measure the initial view
    return {
        "success": bool(success),
        "outcome": termination,
        "left_safe_set": left_safe_set,
        "fov_event": fov_event,
        "occlusion_event": occlusion_event,
        "converged_at_s": outcome.time_to_converge_s,
        "other": None if success or left_safe_set or fov_event or occlusion_event else termination,
    }


# -- the study's parts ------------------------------------------------------------------------------


def target_kind(scenario) -> str:
    """Which target a condition reads: 'sphere', 'cloud_approximation' or 'cloud_pnp'."""
    if scenario.target.type == "marked_sphere":
        return "sphere"
    return f"cloud_{scenario.controller.gains.get('measurement', 'approximation')}"


@register_sampler
class SphereSafeSet(Sampler):
    """Trials inside Y_safe (the module docstring): poses, and for a point cloud its geometry."""

    name = "sphere_safe_set"
    columns = {"kind": str, "cloud_delta_x": float, "cloud_delta_z": float}

    def __init__(self, params, scenario):
        super().__init__(params, scenario)
        if scenario.controller.type != "nf_sphere" or scenario.target.type not in ("marked_sphere", "point_cloud"):
            raise StudyError("sampler sphere_safe_set: draws trials of nf_sphere on a marked_sphere or a point_cloud")
        if scenario.target.type == "marked_sphere" and scenario.target.radius != RHO:
            raise StudyError(f"sampler sphere_safe_set: the marked sphere's radius must be {RHO} m (its draws' rho)")
        self.target = target_kind(scenario)
        self.camera = scenario.sensor_camera()
        self.safe = safe_set(scenario.controller)
        self.reading = resolved_gains(scenario.controller)["measurement"]

    def draw(self, trial: TrialRef) -> Draw:
        rng = np.random.default_rng([trial.study_seed, trial.index])
        geometry = cloud_geometry(trial.index, rng)
        target = target_spec(self.target, geometry)
        kind = trial_kind(trial.index)
        target_object = build_target(target)
        estimate = build_estimate(self.scenario, self.camera, target_object)
        condition = Condition(self.target, target_object, self.camera, self.safe, estimate, self.reading)
        initial, goal = draw_poses(condition, kind, rng)
        columns = {"kind": kind, "cloud_delta_x": target.get("delta_x"), "cloud_delta_z": target.get("delta_z")}
        overrides = {} if self.target == "sphere" else {"target": target}
        return Draw(scenario_pose(initial), scenario_pose(goal), overrides, columns)


@register_referee
class SphereReferee(Referee):
    """:class:`TrialReferee` around the controller, each world's position tolerance ``position_tol_fraction`` of
    its goal's distance; :func:`score` of each run."""

    name = "sphere_safe_set"
    columns = {"success": bool, "outcome": str, "left_safe_set": bool, "fov_event": bool, "occlusion_event": bool,
               "converged_at_s": float, "position_tol": float, "other": str}
    report = {"counts": ["success", "left_safe_set", "occlusion_event", "fov_event"], "tally": ["other"],
              "per_level": {"kind": "success"}, "median": ["converged_at_s"]}

    class Params(Params):
        position_tol_fraction: float = Field(POSITION_TOL_FRACTION, gt=0.0, le=1.0)  # of the goal's distance

    @classmethod
    def check(cls, params, scenario) -> None:
        if scenario.termination.stop_on_convergence:
            raise StudyError("referee sphere_safe_set: set termination.stop_on_convergence: false (the referee stops "
                             "each trial at its own tolerance)")
        if scenario.controller.type != "nf_sphere":
            raise StudyError("referee sphere_safe_set: scores nf_sphere runs (it reads the controller's safe set)")

    def __init__(self, params, simulation, draws):
        super().__init__(params, simulation, draws)
        success = simulation.scenario.success
        goal_distance = np.linalg.norm(simulation.goal_pose.d, axis=-1)
        self.position_tol = params.position_tol_fraction * goal_distance
        self.rotation_tol_deg = success.rotation_tol_deg
        self.referee = TrialReferee(simulation, self.position_tol, success.rotation_tol_deg, success.hold_s)
        simulation.controller = self.referee

    def score(self, world: int, result) -> dict:
        outcome = self.referee.outcome(world, result.metrics.termination)
        tolerance = float(self.position_tol[world])
        return {**score(result, outcome, tolerance, self.rotation_tol_deg), "position_tol": tolerance}

