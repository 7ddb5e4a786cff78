"""Paper 001 Sec. V on vsim's runner: random trials of the nf_sphere controller inside Y_safe.

For {exact marked sphere, point cloud read through (38)-(41), point cloud read
through its PnP pose} x {kinematic law (42) on the kinematic plant, damped law on
the damped MuJoCo camera body} x {rho true, rho x 0.5, rho x 2}, each trial runs
25 s (stopping early once converged) and is scored:

* success: final position error < 1% of the goal distance and rotation error
  < 1 deg (held 0.2 s), with every feature visible all the way and the
  controller's measured y inside Y_safe (26) all the way;
* left Y_safe: the controller's y left the safe set (run stopped there);
* self-occlusion / FOV: a feature went behind the body / out of the image.

Initial and goal poses are drawn here, not by the schema's ``random`` sampler
(which draws poses with every feature in the image, not y in Y_safe): z is drawn
in the model space Z = B x S^1 x [-1, 1] x B (27), mapped to y = f^-1(z) (30)
and to H = c^-1(y) (46) with rho = 0.1 m, and redrawn until every feature is
visible and the y the controller will measure is inside Y_safe. Shares of the
trials: 40% uniform in Z (|v|, |zeta|, |u| <= 0.9), 30% with the initial y near
the boundary of Y_safe (one of |v|, |zeta|, |u| in [0.9, 0.98]), 30% whose
initial pose is the goal turned by 135-180 deg about the optical axis (and
moved 0.85-1.2 times as far). Trial i of every row of one target has the same
initial and goal poses, so those rows differ only by plant and rho (the exact
sphere and the PnP cloud, both read as c(H), share them too). For the point cloud, every tenth trial
uses the paper's hand-picked bad geometry delta_x = 0.2, delta_z = 0 (planar);
the others draw delta_x in [0.2, 1] and delta_z in [0, 1]; the cloud is scaled
to rho = 0.1 m (its features inside that sphere about the body origin).

A row's trials that share a target (all of the marked sphere's; a point cloud's only every
tenth, the others draw their own geometry) run as one Simulation of a world per trial (a batch
per worker process) with the analytic sensor, one Simulation per trial with the rendered one.
The success tolerance is each trial's own (a share of its goal's distance), so the worlds'
scenario does not stop on convergence: the study's referee (:class:`TrialReferee`) holds each
world's tolerance and stops it once converged.

Gains and plants are those of the bundled sphere_roll170_{kinematic,damped}.yaml.
The damped law's stiffness in depth scales as lambda^4 / rho_est^2 (J's v
columns carry lambda^2 / rho), so one (K, B) must serve goals ~600 times apart
in stiffness: the far ones (lambda* ~ 0.05) need K / B large to converge within
25 s, the near ones a short wrench hold (a zero-order hold of T acts as a
negative damping of about k T / 2). K 8, B 2 at a 1 ms control period does both;
K 4, B 4 at 2 ms missed the 25 s on a far goal with rho x2, K 8, B 2 at 2 ms
left Y_safe on a near goal with rho x0.5.

With ``--rendered`` only the exact-sphere rows run, measured from the rendered
MuJoCo eye image (coloured-marker detection and the outline fit of
vsim.vision.sphere_fit) instead of the exact c(H), a frame every control step as
in the analytic rows (a longer hold of y destabilises the damped law at near,
stiff goals: at a 5 ms hold a quarter of the rho x0.5 trials left Y_safe).

    python scripts/study_sphere.py --quick
    python scripts/study_sphere.py --trials 250 --json sphere.json [--rendered] [--workers 2] [--records trials.jsonl]
"""
from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

import vsim  # noqa: F401  (chooses the GL back end before mujoco loads)
from vsim.math.se3 import Pose, matrix_to_quat, rot_z
from vsim.math.sphere_map import (
    SafeSet,
    approximate_sphere_image,
    camera_map,
    camera_map_inverse,
    model_map,
    model_map_inverse,
)
from vsim.run.metrics import pose_errors
from vsim.run.runner import Simulation, run_simulation
from vsim.run.runner import build_target as runner_build_target
from vsim.run.scenario import PoseSpec, load_scenario_data, parse_scenario
from vsim.run.termination import ConvergenceClock
from vsim.sensing.analytic import view_features

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios" / "paper001"
PLANT_SCENARIOS = {"kinematic": "sphere_roll170_kinematic.yaml", "damped": "sphere_roll170_damped.yaml"}
TARGETS = ("sphere", "cloud_approximation", "cloud_pnp")
PLANTS = ("kinematic", "damped")
RHO_SCALES = (1.0, 0.5, 2.0)
RHO = 0.1  # the true radius (m): of the marked sphere, and of the cloud's sphere about its origin
DURATION_S = 25.0
POSITION_TOL_FRACTION = 0.01
ROTATION_TOL_DEG = 1.0
HOLD_S = 0.2
INTERIOR_REACH = 0.9  # |v|, |zeta|, |u| of goals and uniform initial conditions
BOUNDARY_REACH = (0.9, 0.98)  # one of them, for near-boundary initial conditions
ROLL_DEG = (135.0, 180.0)
ROLL_DEPTH_FACTOR = (0.85, 1.2)
BAD_CLOUD = (0.2, 0.0)
MAX_DRAWS = 20_000


def plant_base(plant: str) -> dict:
    """Camera, dynamics and controller gains of a plant, from its bundled 170 deg scenario."""
    data = load_scenario_data(SCENARIOS / PLANT_SCENARIOS[plant])
    return {"camera": data["camera"], "dynamics": dict(data["dynamics"]), "gains": dict(data["controller"]["gains"])}


def safe_set(gains: dict) -> SafeSet:
    return SafeSet(gains["theta"], gains["lambda_min"], gains["lambda_max"], gains["epsilon"])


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


def measured_image(target: str, target_object, camera, pose: Pose):
    """The y the controller will read at this pose (noise-free PnP is the pose itself)."""
    if target == "cloud_approximation":
        rays = camera.pixel_to_ray(view_features(camera, target_object, pose).pixels)
        return approximate_sphere_image(rays)
    return camera_map(pose, RHO)


def reach(z: np.ndarray) -> float:
    """How far z is towards the boundary of Z: the largest of |v|, |zeta|, |u|."""
    return max(math.hypot(z[0], z[1]), abs(z[3]), math.hypot(z[4], z[5]))


@dataclass(frozen=True)
class Condition:
    """What one draw must satisfy: features visible and the measured y inside Y_safe, within reach."""

    target: str
    target_object: object
    camera: object
    safe: SafeSet

    def measured_reach(self, pose: Pose) -> float | None:
        view = view_features(self.camera, self.target_object, pose)
        if not view.visible.all():
            return None
        image = measured_image(self.target, self.target_object, self.camera, pose)
        if not self.safe.contains(*image):
            return None
        return reach(model_map(*image, self.safe))


def draw(condition: Condition, rng: np.random.Generator, propose, accept) -> Pose:
    for _ in range(MAX_DRAWS):
        pose = propose(rng)
        measured = condition.measured_reach(pose)
        if measured is not None and accept(measured):
            return pose
    raise RuntimeError(f"{condition.target}: no acceptable pose in {MAX_DRAWS} draws")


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


# -- the trials of a row ----------------------------------------------------------------------------

SENSINGS = ("analytic", "rendered")


@dataclass(frozen=True)
class TrialSpec:
    target: str
    plant: str
    rho_scale: float
    index: int
    seed: int
    sensing: str = "analytic"


def trial_setup(spec: TrialSpec, base: dict) -> tuple[dict, str]:
    """The scenario mapping of one trial, and its kind (uniform, boundary, roll)."""
    rng = np.random.default_rng([spec.seed, spec.index])
    geometry = cloud_geometry(spec.index, rng)
    target = target_spec(spec.target, geometry)
    target_object = build_target(target)
    camera = parse_scenario({**_scenario_shell(target), "camera": base["camera"]}).camera.camera()
    safe = safe_set(base["gains"])
    kind = trial_kind(spec.index)
    initial, goal = draw_poses(Condition(spec.target, target_object, camera, safe), kind, rng)
    gains = dict(base["gains"])
    if spec.target != "sphere":
        gains["measurement"] = "approximation" if spec.target == "cloud_approximation" else "pnp"
    scenario = {
        "name": f"study-{spec.target}-{spec.plant}-rho{spec.rho_scale:g}-{spec.index}",
        "description": f"paper 001 random trial {spec.index} ({kind})",
        "seed": spec.seed + spec.index,
        "target": target,
        "camera": base["camera"],
        "estimate": {"rho_scale": spec.rho_scale},
        "sensing": {"mode": spec.sensing},
        "dynamics": base["dynamics"],
        "controller": {"type": "nf_sphere", "gains": gains},
        "initial": {"target_in_camera": _pose_field(initial)},
        "goal": {"target_in_camera": _pose_field(goal)},
        "duration_s": DURATION_S,
        "success": {
            "position_tol": POSITION_TOL_FRACTION * float(np.linalg.norm(goal.d)),
            "rotation_tol_deg": ROTATION_TOL_DEG,
            "hold_s": HOLD_S,
        },
    }
    return scenario, kind


def _pose_field(pose: Pose) -> dict:
    return {
        "position": [float(v) for v in pose.d],
        "rotation": {"quat_wxyz": [float(v) for v in matrix_to_quat(pose.R)]},
    }


class TrialReferee:
    """The study's referee around a simulation's controller, per world (arrays (N,), rows ``measurement.worlds``).

    * A step the controller cannot act on ends the run (the runner stops a world whose command
      reports ``in_domain`` 0); ``reason`` records why: 'left_safe_set' (the measured y is
      outside Y_safe), 'no_measurement' (features missing, PnP failed) or 'singular'. Either
      stop ends the world's run, so each world gets one reason at most.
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
        self.goal = simulation.goal_pose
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
        in_domain = np.where(invalid | converged, 0.0, command.info.get("in_domain", 1.0))
        return command._replace(info={**command.info, "in_domain": in_domain})

    def hold(self, worlds: np.ndarray) -> np.ndarray:
        """Update and return (n,) whether each world's pose errors have stayed inside its tolerances hold_s."""
        position_error, rotation_error = pose_errors(self.worlds.camera_pose(worlds).inverse(), self.goal[worlds])
        inside = (position_error < self.position_tol[worlds]) & (rotation_error < self.rotation_tol_deg)
        self.held[worlds] = self.clock.held(worlds, self.worlds.time(worlds), inside)
        return self.held[worlds]

    def _why(self, measurement, rows: np.ndarray) -> np.ndarray:
        image = self.controller.image(measurement.select(rows))
        inside = self.controller.safe.contains(*image)
        return np.where(~image.measured, "no_measurement", np.where(inside, "singular", "left_safe_set"))

    def outcome(self, world: int, termination: str) -> "TrialOutcome":
        """World ``world``'s outcome once its run ended with the runner's ``termination``."""
        stopped = termination == "left_safe_set" and self.reason[world] is not None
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
    termination: str  # converged, time_limit, left_safe_set, no_measurement, singular, features_lost, diverged
    time_to_converge_s: float | None
    invalid: str | None  # why the controller could not act, if it could not at some step


def run_trials(scenarios: list[dict]) -> list[tuple]:
    """(result, TrialOutcome) of trials that share a target, plant, rho estimate and sensing, as one Simulation
    of a world per trial (each with its own poses, noise seed and position tolerance)."""
    data = {**scenarios[0], "termination": {**scenarios[0].get("termination", {}), "stop_on_convergence": False}}
    poses = tuple(Pose.stack([PoseSpec.model_validate(s[which]["target_in_camera"]).pose() for s in scenarios])
                  for which in ("initial", "goal"))
    simulation = Simulation(parse_scenario(data), seeds=[s["seed"] for s in scenarios], poses=poses)
    referee = TrialReferee(
        simulation, [s["success"]["position_tol"] for s in scenarios], ROTATION_TOL_DEG, HOLD_S
    )
    simulation.controller = referee
    try:
        results = run_simulation(simulation)
    finally:
        simulation.close()
    return [(result, referee.outcome(world, result.metrics.termination)) for world, result in enumerate(results)]


@dataclass(frozen=True)
class BatchSpec:
    """Trials of one row (target, plant, rho_scale): one job of the worker pool."""

    target: str
    plant: str
    rho_scale: float
    indices: tuple[int, ...]
    seed: int
    sensing: str = "analytic"

    def trial(self, index: int) -> TrialSpec:
        return TrialSpec(self.target, self.plant, self.rho_scale, index, self.seed, self.sensing)


def run_batch(spec: BatchSpec) -> list[dict]:
    """Run a batch's trials and return their records (never raises: errors are records). Trials with the same
    target (all the marked sphere's; the point cloud's differ but for every tenth) run as one Simulation with
    the analytic sensor; with the rendered one, each trial is its own. ``wall_s``: each Simulation's wall time
    shared out evenly among its trials."""
    base = plant_base(spec.plant)
    records, groups = {}, {}
    for index in spec.indices:
        started = time.perf_counter()
        record = {
            "target": spec.target, "plant": spec.plant, "rho_scale": spec.rho_scale, "trial": index,
            "sensing": spec.sensing,
        }
        try:
            scenario_data, record["kind"] = trial_setup(spec.trial(index), base)
            record["initial"] = scenario_data["initial"]["target_in_camera"]
            record["goal"] = scenario_data["goal"]["target_in_camera"]
            record["cloud"] = [scenario_data["target"].get(k) for k in ("delta_x", "delta_z")]
            shared = json.dumps(scenario_data["target"]) if spec.sensing == "analytic" else index
            groups.setdefault(shared, []).append((index, scenario_data))
        except Exception as error:  # recorded; the study goes on
            record.update(success=False, termination="error", error=f"{type(error).__name__}: {error}")
        record["wall_s"] = time.perf_counter() - started
        records[index] = record
    for trials in groups.values():
        started = time.perf_counter()
        try:
            runs = run_trials([scenario_data for _, scenario_data in trials])
            for (index, scenario_data), (result, outcome) in zip(trials, runs):
                records[index].update(score(result, outcome, scenario_data["success"]["position_tol"]))
        except Exception as error:  # recorded; the study goes on
            for index, _ in trials:
                records[index].update(success=False, termination="error", error=f"{type(error).__name__}: {error}")
        for index, _ in trials:
            records[index]["wall_s"] += (time.perf_counter() - started) / len(trials)
    return [records[index] for index in spec.indices]


def score(result, outcome: TrialOutcome, position_tol: float) -> dict:
    data = result.trajectory.arrays()
    metrics = result.metrics
    fov_event = not bool(data["in_image"].all())
    occlusion_event = not bool(data["unoccluded"].all())
    left_safe_set = outcome.invalid == "left_safe_set"
    final_ok = metrics.final_position_error_m < position_tol and metrics.final_rotation_error_deg < ROTATION_TOL_DEG
    success = outcome.converged and final_ok and not (fov_event or occlusion_event or outcome.invalid)
    termination = outcome.termination
    if termination == "no_measurement" and len(data["time"]) == 1:
        termination = "no_measurement_at_start"  # the sensor could not measure the initial view
    return {
        "success": bool(success),
        "termination": termination,
        "left_safe_set": left_safe_set,
        "fov_event": fov_event,
        "occlusion_event": occlusion_event,
        "time_to_converge_s": outcome.time_to_converge_s,
        "final_position_error_m": metrics.final_position_error_m,
        "final_rotation_error_deg": metrics.final_rotation_error_deg,
        "sim_time_s": metrics.sim_time_s,
    }


# -- the study ------------------------------------------------------------------------------


def row_counts(targets, trials: int, cloud_trials: int, damped_trials: int) -> dict[tuple[str, str], int]:
    """Trials per (target, plant): ``trials`` (sphere) or ``cloud_trials``, at most ``damped_trials`` when damped."""
    counts = {}
    for target in targets:
        for plant in PLANTS:
            count = trials if target == "sphere" else cloud_trials
            counts[target, plant] = min(count, damped_trials) if plant == "damped" else count
    return counts


def trial_specs(counts: dict[tuple[str, str], int], seed: int, sensing: str = "analytic") -> list[TrialSpec]:
    specs = []
    for (target, plant), count in counts.items():
        for rho_scale in RHO_SCALES:
            specs.extend(TrialSpec(target, plant, rho_scale, i, seed, sensing) for i in range(count))
    return specs


def batch_specs(counts: dict[tuple[str, str], int], seed: int, sensing: str, workers: int) -> list[BatchSpec]:
    """The jobs of a study: each row's trials in ``workers`` batches (the rendered sensor: one trial per job)."""
    specs = []
    for (target, plant), count in counts.items():
        indices = list(range(count))
        chunks = [indices[k::workers] for k in range(workers)] if sensing == "analytic" else [[i] for i in indices]
        for rho_scale in RHO_SCALES:
            specs.extend(BatchSpec(target, plant, rho_scale, tuple(c), seed, sensing) for c in chunks if c)
    return specs


def run_all(specs: list[BatchSpec], workers: int, progress) -> list[dict]:
    """Every batch's records, in the order of ``specs``, from a spawn pool of ``workers``."""
    if workers == 1:
        return [record for spec in specs for record in progress(run_batch(spec))]
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        return [record for records in pool.map(run_batch, specs) for record in progress(records)]


def study_settings(counts: dict[tuple[str, str], int], seed: int, sensing: str) -> dict:
    """Everything a row depends on, read from the two bundled plant scenarios: the JSON 'settings'."""
    kinematic, damped = plant_base("kinematic"), plant_base("damped")
    gains_k, gains_d, dyn_k, dyn_d = kinematic["gains"], damped["gains"], kinematic["dynamics"], damped["dynamics"]
    return {
        "paper": "001 (Cowan & Chang) Sec. V",
        "controller": "nf_sphere",
        "sensing": sensing,
        "seed": seed,
        "trials_per_row": {f"{target}/{plant}": n for (target, plant), n in counts.items()},
        "theta_rad": gains_k["theta"],
        "lambda_min": gains_k["lambda_min"],
        "lambda_max": gains_k["lambda_max"],
        "epsilon": gains_k["epsilon"],
        "kappa": [gains_k.get(k, 1.0) for k in ("kappa_v", "kappa_alpha", "kappa_zeta", "kappa_u")],
        "rho_m": RHO,
        "rho_scales": list(RHO_SCALES),
        "camera": kinematic["camera"],
        "kinematic": {
            "law": "(42)", "K": gains_k["K"], "plant": "kinematic (exact SE(3) step)",
            "control_period_s": dyn_k["dt"] * dyn_k["control_period_steps"],
        },
        "damped": {
            "law": "wrench = -K J^T grad phi - B xi", "K": gains_d["K"], "B": gains_d["B"],
            "B_angular": gains_d["B_angular"], "mass_kg": dyn_d["mass"], "inertia_kg_m2": dyn_d["inertia"],
            "joint_damping": [dyn_d["linear_damping"], dyn_d["angular_damping"]], "dt_s": dyn_d["dt"],
            "control_period_s": dyn_d["dt"] * dyn_d["control_period_steps"],
        },
        "duration_s": DURATION_S,
        "shares": {"uniform": 0.4, "boundary": 0.3, "roll": 0.3},
        "boundary_reach": list(BOUNDARY_REACH),
        "interior_reach": INTERIOR_REACH,
        "roll_deg": list(ROLL_DEG),
        "cloud": {"delta_x": [0.2, 1.0], "delta_z": [0.0, 1.0], "every_tenth": list(BAD_CLOUD)},
        "success": {
            "position_tol_fraction_of_goal_distance": POSITION_TOL_FRACTION,
            "rotation_tol_deg": ROTATION_TOL_DEG, "hold_s": HOLD_S,
            "no_feature_lost": True, "inside_safe_set_throughout": True,
        },
    }


def settings_header(settings: dict) -> list[str]:
    kin, dmp = settings["kinematic"], settings["damped"]
    sensor = {
        "analytic": "analytic sensor (exact c(H) / exact pixels)",
        "rendered": "rendered sensor (MuJoCo eye image, marker detection, outline fit), exact-sphere rows only",
    }[settings["sensing"]]
    return [
        f"Paper 001 (Cowan & Chang) Sec. V random trials on vsim's runner, controller nf_sphere, {sensor}",
        f"Y_safe (26): theta {settings['theta_rad']} rad, lambda [{settings['lambda_min']}, {settings['lambda_max']}], "
        f"epsilon {settings['epsilon']}; kappa_1..4 = {settings['kappa']}; rho = {RHO} m (sphere, and the cloud's "
        f"sphere about its origin); camera {settings['camera']}",
        f"kinematic: law (42), K {kin['K']} 1/s, kinematic plant (exact SE(3) step), "
        f"control period {kin['control_period_s']:g} s",
        f"damped:    wrench -K J^T grad(phi) - B xi, K {dmp['K']}, B {dmp['B']} N s/m, "
        f"B_angular {dmp['B_angular']} N m s; MuJoCo body mass {dmp['mass_kg']} kg, inertia {dmp['inertia_kg_m2']} "
        f"kg m^2, joint damping {dmp['joint_damping'][0]} / {dmp['joint_damping'][1]}, dt {dmp['dt_s']} s, "
        f"control period {dmp['control_period_s']:g} s",
        f"trials per row: {', '.join(f'{k} {n}' for k, n in settings['trials_per_row'].items())} "
        f"(seed {settings['seed']}); 40% uniform in Z, "
        f"30% initial near the boundary of Y_safe (reach {BOUNDARY_REACH[0]}-{BOUNDARY_REACH[1]}), "
        f"30% initial = goal turned {ROLL_DEG[0]:g}-{ROLL_DEG[1]:g} deg about the optical axis; "
        "cloud (43): delta_x in [0.2, 1], delta_z in [0, 1], every tenth (0.2, 0)",
        f"{DURATION_S:g} s each, stopped early once converged; success = position error < "
        f"{POSITION_TOL_FRACTION:.0%} of the goal distance and rotation error < {ROTATION_TOL_DEG:g} deg "
        f"(held {HOLD_S} s), no feature lost, y inside Y_safe throughout",
    ]


KINDS_REPORTED = ("uniform", "boundary", "roll")


def summary_rows(records: list[dict]) -> list[dict]:
    """One summary per (target, plant, rho_scale) in table order: the JSON form of the table."""
    rows = []
    for target in TARGETS:
        for plant in PLANTS:
            for rho_scale in RHO_SCALES:
                row = [r for r in records if (r["target"], r["plant"], r["rho_scale"]) == (target, plant, rho_scale)]
                if row:
                    rows.append(_summary(target, plant, rho_scale, row))
    return rows


def _summary(target: str, plant: str, rho_scale: float, row: list[dict]) -> dict:
    """Counts of one row; 'other' counts the failures with no safe-set, occlusion or FOV event, by termination."""
    others = Counter(
        r["termination"] for r in row
        if not r["success"] and not (r.get("left_safe_set") or r.get("fov_event") or r.get("occlusion_event"))
    )
    times = [r["time_to_converge_s"] for r in row if r["success"]]
    return {
        "target": target,
        "plant": plant,
        "rho_scale": rho_scale,
        "sensing": row[0]["sensing"],
        "n": len(row),
        "success": sum(bool(r["success"]) for r in row),
        "left_safe_set": sum(bool(r.get("left_safe_set")) for r in row),
        "self_occlusion": sum(bool(r.get("occlusion_event")) for r in row),
        "fov": sum(bool(r.get("fov_event")) for r in row),
        "other": dict(sorted(others.items())),
        "success_by_kind": {
            kind: [sum(bool(r["success"]) for r in row if r.get("kind") == kind),
                   sum(r.get("kind") == kind for r in row)]
            for kind in KINDS_REPORTED
        },
        "time_to_converge_median_s": float(np.median(times)) if times else None,
        "wall_s": sum(r["wall_s"] for r in row),
    }


COLUMNS = (
    ("target", 19), ("plant", 9), ("rho", 5), ("trials", 6), ("success", 13), ("uniform", 7),
    ("boundary", 8), ("roll", 6), ("left Y_safe", 11), ("self-occl", 9), ("FOV", 5), ("other", 18),
    ("t_conv med", 10), ("wall s", 7),
)


def table(rows: list[dict]) -> list[str]:
    lines = ["  ".join(f"{name:>{width}}" for name, width in COLUMNS)]
    for row in rows:
        n, successes, median = row["n"], row["success"], row["time_to_converge_median_s"]
        cells = [
            row["target"], row["plant"], f"x{row['rho_scale']:g}", str(n), f"{successes} ({successes / n:.0%})",
            *(f"{done}/{of}" for done, of in row["success_by_kind"].values()),
            str(row["left_safe_set"]), str(row["self_occlusion"]), str(row["fov"]),
            ",".join(f"{k} {v}" for k, v in row["other"].items()) or "-",
            f"{median:.1f}" if median is not None else "-",
            f"{row['wall_s']:.0f}",
        ]
        lines.append("  ".join(f"{cell:>{width}}" for cell, (_, width) in zip(cells, COLUMNS)))
    return lines


def write_json(path: Path, settings: dict, rows: list[dict]) -> None:
    """{"study": "sphere", "settings": ..., "rows": [...]}, written atomically (temp file + os.replace)."""
    document = {"study": "sphere", "settings": settings, "rows": rows}
    path = Path(path)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    temporary.write_text(json.dumps(document, indent=2) + "\n")
    os.replace(temporary, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=250, help="trials per exact-sphere row (paper: 250)")
    parser.add_argument("--cloud-trials", type=int, default=None, help="trials per point-cloud row (default: --trials)")
    parser.add_argument("--damped-trials", type=int, default=None, help="at most this many per damped row (default: all)")
    parser.add_argument("--workers", type=int, default=1, help="processes (spawn pool)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="3 trials per row (one of each kind)")
    parser.add_argument("--rendered", action="store_true", help="exact-sphere rows only, from the rendered image")
    parser.add_argument("--json", type=Path, default=None, help="write the table as JSON to this file")
    parser.add_argument("--records", type=Path, default=None, help="write every trial's record to this JSON-lines file")
    args = parser.parse_args(argv)
    trials = 3 if args.quick else args.trials
    cloud_trials = trials if args.quick or args.cloud_trials is None else args.cloud_trials
    uncapped = max(trials, cloud_trials)
    damped_trials = uncapped if args.quick or args.damped_trials is None else args.damped_trials
    if min(trials, cloud_trials, damped_trials) < 1 or args.workers < 1:
        parser.error("--trials, --cloud-trials, --damped-trials and --workers must be at least 1")
    sensing = "rendered" if args.rendered else "analytic"
    counts = row_counts(("sphere",) if args.rendered else TARGETS, trials, cloud_trials, damped_trials)
    settings = study_settings(counts, args.seed, sensing)
    for line in settings_header(settings):
        print(line)
    order = {(s.target, s.plant, s.rho_scale, s.index): k for k, s in enumerate(trial_specs(counts, args.seed, sensing))}
    specs = batch_specs(counts, args.seed, sensing, args.workers)
    done = []
    started = time.perf_counter()

    def progress(records: list[dict]) -> list[dict]:
        done.extend(records)
        print(f"  {len(done)}/{len(order)} trials, {time.perf_counter() - started:.0f} s", file=sys.stderr, flush=True)
        return records

    records = sorted(
        run_all(specs, args.workers, progress), key=lambda r: order[r["target"], r["plant"], r["rho_scale"], r["trial"]]
    )
    wall = time.perf_counter() - started
    rows = summary_rows(records)
    print()
    for line in table(rows):
        print(line)
    errors = [r for r in records if r["termination"] == "error"]
    for record in errors[:5]:
        row = f"{record['target']}/{record['plant']}/x{record['rho_scale']:g}"
        print(f"error in {row} trial {record['trial']}: {record['error']}")
    print(f"\n{len(records)} trials in {wall:.0f} s on {args.workers} worker(s)")
    if args.records is not None:
        args.records.write_text("".join(json.dumps(r) + "\n" for r in records))
    if args.json is not None:
        write_json(args.json, settings, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
