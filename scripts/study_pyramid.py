"""Paper 002 (Cunha et al. 2011) on vsim's runner: Sec. 4, and random starts in and around the set J.

Controller ``two_stage_homography`` (kinematic law (15)-(17), M (24), adaptive
z*), truncated pyramid, camera and gains of Sec. 4, goal p* = [0.05 0.06 1],
R* = rot(-0.4, [0.77 0.63 -0.1]), z_hat*(t0) = 1.5 (z* = 1), kinematic plant.
Two conditions, from scenarios/paper002: ``ideal`` (exact K, noise-free pixels)
and ``noisy`` (f/sx, f/sy 25% wrong, 3 px noise); both take 10 frames/s.

1. Sec. 4 itself (the bundled scenarios, control period 0.02 s, full 100 s):
   p_e(t0), theta_e(t0), final |p_e| and theta_e, stage-switch time, minimum
   depth, the camera's height above the feature plane, whether all 8 points
   stayed in the image; analytic sensing (kinematic and second-order plant) and,
   with ``--rendered``, the rendered-image pipeline (sensing.mode: rendered).
2. Random starts, two sets of ``--trials`` each, run in both conditions:

   * ``J``: the paper's set J (11)-(14) with n_pi = -e3 and
     z~*(t0) = z_hat*(t0) - z* = 0.5: z > 0 (12), and ^I p = -R^T p and
     -R^T p* inside the cone C (13)-(14) about ^I p* of half-angle
     alpha_pi - epsilon, alpha_pi = arccos(|S(n_pi)^T ^I p*| / |^I p*|) (the
     elevation of ^I p* above the plane, 67.5 deg), epsilon =
     2 atan(sqrt((z* gamma)^2 + z*/kz z~*(t0)^2) / |^I p*|) (53.9 deg), which
     leaves 13.6 deg. The zero-measure N_A is not excluded. J says nothing
     about the FOV, so draws are also required to show all 8 points (the
     visibility the study scores starts from all points in view).
   * ``in_view``: the looser set of starts where all 8 points are seen (which
     puts the camera above the upper face's plane).

   Draws: the camera at distance 1.5-7.5 m (the paper's start is 7.4 m away),
   its direction uniform in C (J) or in the half-space above the plane
   (in_view), aimed so that the pyramid's origin lands at a uniform pixel, rolled
   uniformly about that ray; redrawn until all 8 points are 5 px inside the
   image and unoccluded (and, for J, the pose is in J). Trial i uses the same
   start in both conditions (and a noise seed of its own). Runs last up to
   300 s, stop once converged (the scenario's tolerances), and take one
   control step per frame (0.1 s: exact for the kinematic plant, whose
   command the controller holds between frames). A set and condition's trials
   run as one Simulation of a world per trial (a batch per worker process).

   Scored from the true state: converged; out of image (a point left the
   image); occluded (a point hidden by the solid frustum: vsim's X2 lies
   behind the upper face, the paper's points never hide); upper lost (one of
   the 4 upper points, all the controller needs, unseen); below plane (camera
   at or below the upper face's plane, (10)); z <= 0 (9); left cone (^I p
   left Theorem 8's cone of half-angle alpha_pi about ^I p*). Success =
   converged and no point left the image; visibility violations = trials in
   which some point left the image.

``--json PATH`` writes {"study": "pyramid", "settings", "sec4": [per run], "rows":
[per set and condition: n, success, success_rate, visibility_violations, ...]}
through a temporary file and os.replace.

    python scripts/study_pyramid.py --quick
    python scripts/study_pyramid.py --trials 100 --json out.json [--rendered] [--workers 2] [--records trials.jsonl]
"""
from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import vsim  # noqa: F401  (chooses the GL back end before mujoco loads)
import vsim.controllers.two_stage_homography  # noqa: F401  (registers two_stage_homography)
from vsim.math.se3 import Pose, axis_angle_to_matrix, matrix_to_quat, rotation_angle
from vsim.math.two_stage import feature_plane_height, rotation_error
from vsim.run.scenario import PoseSpec, apply_overrides, load_scenario, load_scenario_data, parse_scenario
from vsim.sensing.analytic import view_features

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios" / "paper002"
CONDITIONS = {"ideal": "cunha2011_sec4_ideal.yaml", "noisy": "cunha2011_sec4.yaml"}
SETS = ("J", "in_view")
N_PI = np.array([0.0, 0.0, -1.0])  # the feature plane's normal in {I}, towards the camera side
DISTANCE_M = (1.5, 7.5)
MARGIN_PX = 5.0
MAX_DRAWS = 200_000
STUDY_OVERRIDES = ["dynamics.dt=0.1", "dynamics.control_period_steps=1", "duration_s=300",
                   "termination.stop_on_convergence=true"]


# -- scenarios and a start the runner would refuse -------------------------------------------------


def load_condition(condition: str, overrides=()):
    return load_scenario(SCENARIOS / CONDITIONS[condition], list(overrides))


def run(scenario, seeds=None, poses=None) -> list:
    """The runs of a scenario on vsim's runner, one world per seed or per (initial, goal) pair of ``poses``
    (default: the scenario's own, one world); the Sec. 4 scenarios set initial.require_all_visible false:
    the paper's start shows 6 of the 8 points."""
    from vsim.run.runner import Simulation, run_simulation

    simulation = Simulation(scenario, seeds=seeds, poses=poses)
    try:
        return run_simulation(simulation)
    finally:
        simulation.close()


# -- the set J (11)-(14) ----------------------------------------------------------------------


def camera_in_target(pose: Pose) -> np.ndarray:
    """^I p = -R^T p: the camera's position in the feature frame {I}."""
    return -pose.R.T @ pose.d


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    cosine = float(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return math.acos(max(-1.0, min(1.0, cosine)))


def plane_angle(goal: Pose) -> float:
    """alpha_pi (14) = arccos(|S(n_pi)^T ^I p*| / |^I p*|): the elevation of ^I p* above the plane."""
    camera = camera_in_target(goal)
    return math.acos(float(np.linalg.norm(np.cross(N_PI, camera)) / np.linalg.norm(camera)))


def cone_reduction(goal: Pose, gains: dict) -> float:
    """epsilon (14) = 2 atan(sqrt((z* gamma)^2 + z*/kz z~*(t0)^2) / |^I p*|)."""
    z_star = float(goal.d[2])
    z_star_error = gains["z_star_initial"] - z_star
    reach = math.sqrt((z_star * gains["gamma"]) ** 2 + z_star / gains["kz"] * z_star_error**2)
    return 2.0 * math.atan(reach / float(np.linalg.norm(camera_in_target(goal))))


@dataclass(frozen=True)
class Cone:
    """{x : angle(x, axis) < half_angle}: C of (14) about ^I p*, or Theorem 8's cone."""

    axis: np.ndarray
    half_angle: float

    def angle(self, point: np.ndarray) -> float:
        return angle_between(point, self.axis)

    def contains(self, point: np.ndarray) -> bool:
        return self.angle(point) < self.half_angle


def cone_c(goal: Pose, gains: dict) -> Cone:
    return Cone(camera_in_target(goal), plane_angle(goal) - cone_reduction(goal, gains))


def theorem8_cone(goal: Pose) -> Cone:
    return Cone(camera_in_target(goal), plane_angle(goal))


def in_set_j(pose: Pose, goal: Pose, cone: Cone) -> bool:
    """(12) z > 0 and (13) ^I p in C and -R^T p* in C."""
    return pose.d[2] > 0.0 and cone.contains(camera_in_target(pose)) and cone.contains(-pose.R.T @ goal.d)


# -- drawing starts ---------------------------------------------------------------------------


def _rotation_taking(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A rotation R with R a = b for unit a, b (about a x b)."""
    axis = np.cross(a, b)
    if np.linalg.norm(axis) > 1e-9:
        return axis_angle_to_matrix(axis, angle_between(a, b))
    if a @ b > 0.0:
        return np.eye(3)
    perpendicular = np.cross(a, [1.0, 0.0, 0.0])
    if np.linalg.norm(perpendicular) < 1e-6:
        perpendicular = np.cross(a, [0.0, 1.0, 0.0])
    return axis_angle_to_matrix(perpendicular, math.pi)


def direction_in_cap(rng: np.random.Generator, axis: np.ndarray, half_angle: float) -> np.ndarray:
    """Uniform on the unit sphere's cap of ``half_angle`` about ``axis``."""
    cos_polar = rng.uniform(math.cos(half_angle), 1.0)
    azimuth = rng.uniform(-math.pi, math.pi)
    sin_polar = math.sqrt(1.0 - cos_polar**2)
    around_z = np.array([sin_polar * math.cos(azimuth), sin_polar * math.sin(azimuth), cos_polar])
    unit_axis = axis / np.linalg.norm(axis)
    return _rotation_taking(np.array([0.0, 0.0, 1.0]), unit_axis) @ around_z


def aimed_pose(rng: np.random.Generator, camera_position: np.ndarray, camera) -> Pose:
    """Target-in-camera pose with the camera at ``camera_position`` in {I}, the origin of {I}
    imaged at a uniform pixel, rolled uniformly about that ray: p = -R ^I p along the ray."""
    pixel = np.array([rng.uniform(0.0, camera.width), rng.uniform(0.0, camera.height)])
    ray = camera.pixel_to_ray(pixel[None])[0]
    ray = ray / np.linalg.norm(ray)
    distance = float(np.linalg.norm(camera_position))
    align = _rotation_taking(-camera_position / distance, ray)
    roll = axis_angle_to_matrix(ray, rng.uniform(-math.pi, math.pi))
    R = roll @ align
    return Pose(R, -R @ camera_position)


def all_in_view(pose: Pose, camera, target) -> bool:
    view = view_features(camera, target, pose)
    return bool(view.visible.all()) and float(np.min(camera.border_margin(view.pixels))) >= MARGIN_PX


@dataclass(frozen=True)
class StartSampler:
    camera: object
    target: object
    goal: Pose
    cone: Cone

    def propose(self, rng: np.random.Generator, set_name: str) -> Pose:
        if set_name == "J":
            direction = direction_in_cap(rng, self.cone.axis, self.cone.half_angle)
        else:
            direction = direction_in_cap(rng, N_PI, math.pi / 2)
        position = rng.uniform(*DISTANCE_M) * direction
        return aimed_pose(rng, position, self.camera)

    def accepts(self, pose: Pose, set_name: str) -> bool:
        if not all_in_view(pose, self.camera, self.target):
            return False
        return set_name != "J" or in_set_j(pose, self.goal, self.cone)

    def draw(self, rng: np.random.Generator, set_name: str) -> Pose:
        for _ in range(MAX_DRAWS):
            pose = self.propose(rng, set_name)
            if self.accepts(pose, set_name):
                return pose
        raise RuntimeError(f"set {set_name}: no start found in {MAX_DRAWS} draws")


def study_sampler() -> StartSampler:
    from vsim.run.runner import build_target

    scenario = load_condition("ideal")
    goal = scenario.goal.target_in_camera.pose()
    return StartSampler(scenario.camera.camera(), build_target(scenario), goal, cone_c(goal, scenario.controller.gains))


def pose_field(pose: Pose) -> dict:
    return {"position": [float(v) for v in pose.d], "rotation": {"quat_wxyz": [float(v) for v in matrix_to_quat(pose.R)]}}


# -- what a run shows ------------------------------------------------------------------------


def trajectory_checks(result) -> dict:
    """The quantities issue 7 asks for, from the recorded true state and the controller's info."""
    data = result.trajectory.arrays()
    time_s, poses = data["time"], data["target_in_camera"]
    goal = result.goal_pose
    heights = np.array([feature_plane_height(Pose.from_matrix(T)) for T in poses])
    camera_positions = -np.einsum("kji,kj->ki", poses[:, :3, :3], poses[:, :3, 3])
    stage = data["info_stage"]
    in_image = data["in_image"].all(axis=1)
    occluded = ~data["unoccluded"].all(axis=1)
    switches = np.nonzero(stage == 2.0)[0]
    out_after_start = np.nonzero(~in_image[1:])[0]
    initial = result.initial_pose
    return {
        "p_e0": (initial.d - goal.d).tolist(),
        "theta_e0_deg": math.degrees(rotation_angle(rotation_error(initial, goal))),
        "final_position_error_m": result.metrics.final_position_error_m,
        "final_rotation_error_deg": result.metrics.final_rotation_error_deg,
        "converged": result.metrics.converged,
        "time_to_converge_s": result.metrics.time_to_converge_s,
        "switch_time_s": float(time_s[switches[0]]) if len(switches) else None,
        "stage_changes": int(np.count_nonzero(np.diff(stage[np.isfinite(stage)]))),
        "min_origin_depth_m": float(np.min(poses[:, 2, 3])),
        "min_feature_depth_m": result.metrics.min_depth_m,
        "min_height_m": float(np.min(heights)),
        "above_plane": bool(np.all(camera_positions[:, 2] < 0.0)),
        "all_in_image_at_t0": bool(in_image[0]),
        "all_in_image_after_t0": bool(in_image[1:].all()),
        "out_of_image_until_s": float(time_s[1 + out_after_start[-1]]) if len(out_after_start) else None,
        "occluded": bool(occluded.any()),
        "occluded_until_s": float(time_s[np.nonzero(occluded)[0][-1]]) if occluded.any() else None,
        "upper_always_visible": bool(data["visible"][:, :4].all()),
        "max_cone_angle_deg": math.degrees(max(theorem8_cone(goal).angle(c) for c in camera_positions)),
        "plane_angle_deg": math.degrees(plane_angle(goal)),
        "steps": result.metrics.steps,
        "sim_time_s": result.metrics.sim_time_s,
    }


def sensing_check(result, scenario) -> str | None:
    """Why the run's measurements do not show the scenario's noise and frame rate, or None."""
    data = result.trajectory.arrays()
    measured, true = data["measured_pixels"], data["true_pixels"]
    first_gap = float(np.nanmax(np.abs(measured[0] - true[0])))
    if scenario.sensing.noise_px > 0 and first_gap == 0.0:
        return f"sensing.noise_px {scenario.sensing.noise_px:g}: the first measurement is noise-free"
    period = scenario.dynamics.dt * scenario.dynamics.control_period_steps
    if scenario.sensing.rate_hz is not None and scenario.sensing.rate_hz * period < 0.999 and len(measured) > 2:
        if not np.array_equal(measured[1], measured[0], equal_nan=True):
            return f"sensing.rate_hz {scenario.sensing.rate_hz:g}: the frame is not held between control steps"
    return None


# -- jobs -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Sec4Spec:
    condition: str
    plant: str
    sensing: str


def run_sec4(spec: Sec4Spec) -> dict:
    started = time.perf_counter()
    record = {"job": "sec4", "condition": spec.condition, "plant": spec.plant, "sensing": spec.sensing}
    try:
        scenario = load_condition(spec.condition, [f"dynamics.mode={spec.plant}", f"sensing.mode={spec.sensing}"])
        (result,) = run(scenario)
        record.update(trajectory_checks(result))
        record["sensing_problem"] = sensing_check(result, scenario)
    except Exception as error:  # recorded; the study goes on
        record["error"] = f"{type(error).__name__}: {error}"
    record["wall_s"] = time.perf_counter() - started
    return record


@dataclass(frozen=True)
class TrialSpec:
    set_name: str
    condition: str
    index: int
    seed: int


@dataclass(frozen=True)
class BatchSpec:
    """Trials of one set and condition: one job of the worker pool, one Simulation of a world per trial."""

    set_name: str
    condition: str
    indices: tuple[int, ...]
    seed: int


def trial_start(spec: TrialSpec, sampler: StartSampler) -> PoseSpec:
    """Trial ``spec.index``'s start, as a scenario file holds it (the same in both conditions)."""
    rng = np.random.default_rng([spec.seed, SETS.index(spec.set_name), spec.index])
    return PoseSpec.model_validate(pose_field(sampler.draw(rng, spec.set_name)))


def trial_seed(seed: int, index: int) -> int:
    """The noise seed of trial ``index``."""
    return seed * 100_003 + index


def run_batch(spec: BatchSpec) -> list[dict]:
    """The batch's trials as one Simulation (their own starts and noise seeds, the condition's goal); a record
    per trial, never raising (an error is every trial's record). ``wall_s``: the batch's wall time shared out
    evenly among its trials."""
    started = time.perf_counter()
    records = [{"job": "trial", "set": spec.set_name, "condition": spec.condition, "trial": i} for i in spec.indices]
    try:
        sampler = study_sampler()
        starts = [trial_start(TrialSpec(spec.set_name, spec.condition, i, spec.seed), sampler) for i in spec.indices]
        scenario = load_condition(spec.condition, STUDY_OVERRIDES)
        goal = scenario.goal.target_in_camera.pose()
        poses = Pose.stack([start.pose() for start in starts]), Pose.stack([goal] * len(starts))
        results = run(scenario, [trial_seed(spec.seed, i) for i in spec.indices], poses)
        for record, start, result in zip(records, starts, results):
            record["initial"] = start.model_dump()
            record.update(trajectory_checks(result))
            record["sensing_problem"] = sensing_check(result, scenario)
            record["success"] = bool(record["converged"] and record["all_in_image_after_t0"] and record["all_in_image_at_t0"])
    except Exception as error:  # recorded; the study goes on
        for record in records:
            record.update(success=False, error=f"{type(error).__name__}: {error}")
    for record in records:
        record["wall_s"] = (time.perf_counter() - started) / len(records)
    return records


def run_trial(spec: TrialSpec) -> dict:
    """One trial's record, alone in its Simulation."""
    return run_batch(BatchSpec(spec.set_name, spec.condition, (spec.index,), spec.seed))[0]


def run_job(spec) -> list[dict]:
    return [run_sec4(spec)] if isinstance(spec, Sec4Spec) else run_batch(spec)


def run_all(specs: list, workers: int, progress) -> list[dict]:
    """Every job's records, in the order of ``specs``, from a spawn pool of ``workers``."""
    if workers == 1:
        return [record for spec in specs for record in progress(run_job(spec))]
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        return [record for records in pool.map(run_job, specs) for record in progress(records)]


# -- printing ---------------------------------------------------------------------------------


def header(trials: int, seed: int) -> list[str]:
    sampler = study_sampler()
    goal, gains = sampler.goal, load_condition("ideal").controller.gains
    initial = load_condition("ideal").initial.target_in_camera.pose()
    noisy = load_condition("noisy")
    start_angles = [math.degrees(sampler.cone.angle(v)) for v in (camera_in_target(initial), -initial.R.T @ goal.d)]
    return [
        "Paper 002 (Cunha et al. 2011) on vsim's runner: two_stage_homography, truncated pyramid, kinematic plant",
        f"gains {dict(gains)}",
        f"ideal: exact K, no noise, {noisy.sensing.rate_hz:g} frames/s; noisy: K {noisy.estimate.focal_error:.0%} wrong, "
        f"{noisy.sensing.noise_px:g} px noise, {noisy.sensing.rate_hz:g} frames/s",
        f"set J (11)-(14), n_pi = -e3, z~*(t0) = {gains['z_star_initial'] - goal.d[2]:g} m: alpha_pi "
        f"{math.degrees(plane_angle(goal)):.1f} deg, epsilon {math.degrees(cone_reduction(goal, gains)):.1f} deg, "
        f"cone C half-angle {math.degrees(sampler.cone.half_angle):.1f} deg about ^I p* = {np.round(sampler.cone.axis, 3).tolist()}",
        f"Sec. 4 start: ^I p(t0) and -R(t0)^T p* lie {start_angles[0]:.1f} and {start_angles[1]:.1f} deg from ^I p*, "
        f"so it is {'inside' if in_set_j(initial, goal, sampler.cone) else 'outside'} J",
        f"random starts: {trials} per set (seed {seed}), camera {DISTANCE_M[0]}-{DISTANCE_M[1]} m away, all 8 points "
        f"{MARGIN_PX:g} px inside the image; up to 300 s, one control step per frame",
        f"success: converged (ideal {load_condition('ideal').success.position_tol * 1000:g} mm / "
        f"{load_condition('ideal').success.rotation_tol_deg:g} deg, noisy {noisy.success.position_tol * 1000:g} mm / "
        f"{noisy.success.rotation_tol_deg:g} deg, held {load_condition('ideal').success.hold_s:g} / {noisy.success.hold_s:g} s) "
        "and no point left the image",
    ]


def _format(value, unit="", digits=2) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return f"{value:.{digits}f}{unit}"


def sec4_lines(records: list[dict]) -> list[str]:
    lines = ["Sec. 4 (the bundled scenarios, 100 s):"]
    for record in records:
        label = f"  {record['condition']}, {record['sensing']}, {record['plant']}:"
        if "error" in record:
            lines.append(f"{label} not run: {record['error']}")
            continue
        lines.append(
            f"{label} p_e(t0) = {np.round(record['p_e0'], 2).tolist()} m, theta_e(t0) = {record['theta_e0_deg']:.1f} deg; "
            f"final |p_e| = {record['final_position_error_m'] * 1000:.3f} mm, theta_e = {record['final_rotation_error_deg']:.3f} deg "
            f"(converged: {_format(record['converged'])}, at {_format(record['time_to_converge_s'], ' s', 1)}); "
            f"switch at {_format(record['switch_time_s'], ' s', 2)} ({record['stage_changes']} stage change(s)); "
            f"min depth z = {record['min_origin_depth_m']:.3f} m (features {record['min_feature_depth_m']:.3f} m); "
            f"above the feature plane: {_format(record['above_plane'])} (min height {record['min_height_m']:.3f} m); "
            f"all 8 in the image: at t0 {_format(record['all_in_image_at_t0'])}, after t0 "
            f"{_format(record['all_in_image_after_t0'])} (some out until {_format(record['out_of_image_until_s'], ' s', 2)}); "
            f"some occluded until {_format(record['occluded_until_s'], ' s', 2)}; "
            f"upper 4 always seen: {_format(record['upper_always_visible'])}; max angle from ^I p* "
            f"{record['max_cone_angle_deg']:.1f} deg (alpha_pi {record['plane_angle_deg']:.1f}); wall {record['wall_s']:.0f} s"
        )
        if record.get("sensing_problem"):
            lines.append(f"    WARNING: {record['sensing_problem']}")
    return lines


COLUMNS = (
    ("set", 7), ("condition", 9), ("trials", 6), ("success", 10), ("converged", 9), ("out of image", 12),
    ("occluded", 8), ("upper lost", 10), ("below plane", 11), ("z<=0", 4), ("left cone", 9),
    ("t_conv med", 10), ("final mm med/max", 16), ("final deg med/max", 17), ("errors", 6), ("wall s", 6),
)


def table(records: list[dict]) -> list[str]:
    lines = ["  ".join(f"{name:>{width}}" for name, width in COLUMNS)]
    for set_name in SETS:
        for condition in CONDITIONS:
            row = [r for r in records if (r["set"], r["condition"]) == (set_name, condition)]
            if row:
                lines.append(_row(set_name, condition, row))
    return lines


def _count(row: list[dict], predicate) -> str:
    return str(sum(1 for r in row if "error" not in r and predicate(r)))


def _row(set_name: str, condition: str, row: list[dict]) -> str:
    ran = [r for r in row if "error" not in r]
    successes = sum(r["success"] for r in row)
    times = [r["time_to_converge_s"] for r in ran if r["converged"]]
    finals_mm = [1000 * r["final_position_error_m"] for r in ran]
    finals_deg = [r["final_rotation_error_deg"] for r in ran]
    cells = [
        set_name, condition, str(len(row)), f"{successes} ({successes / len(row):.0%})",
        _count(row, lambda r: r["converged"]),
        _count(row, lambda r: not (r["all_in_image_at_t0"] and r["all_in_image_after_t0"])),
        _count(row, lambda r: r["occluded"]),
        _count(row, lambda r: not r["upper_always_visible"]),
        _count(row, lambda r: not r["above_plane"]),
        _count(row, lambda r: r["min_origin_depth_m"] <= 0.0),
        _count(row, lambda r: r["max_cone_angle_deg"] >= r["plane_angle_deg"]),
        f"{np.median(times):.1f}" if times else "-",
        f"{np.median(finals_mm):.2f}/{np.max(finals_mm):.1f}" if ran else "-",
        f"{np.median(finals_deg):.3f}/{np.max(finals_deg):.2f}" if ran else "-",
        str(len(row) - len(ran)),
        f"{sum(r['wall_s'] for r in row):.0f}",
    ]
    return "  ".join(f"{cell:>{width}}" for cell, (_, width) in zip(cells, COLUMNS))


def failure_lines(records: list[dict]) -> list[str]:
    lines = []
    for r in (r for r in records if r["job"] == "trial"):
        if "error" in r:
            lines.append(f"  error in {r['set']}/{r['condition']} trial {r['trial']}: {r['error']}")
        elif not r["success"]:
            lines.append(
                f"  {r['set']}/{r['condition']} trial {r['trial']}: theta_e(t0) {r['theta_e0_deg']:.1f} deg, "
                f"|p_e(t0)| {np.linalg.norm(r['p_e0']):.2f} m, final {r['final_position_error_m'] * 1000:.1f} mm / "
                f"{r['final_rotation_error_deg']:.2f} deg, switch {_format(r['switch_time_s'], ' s', 1)}, "
                f"out of image until {_format(r['out_of_image_until_s'], ' s', 1)}"
            )
    problems = sorted({r["sensing_problem"] for r in records if r.get("sensing_problem")})
    lines.extend(f"  WARNING: {problem} (vsim.run.sensors does not apply the scenario's sensing)" for problem in problems)
    return lines


def record_order(record: dict) -> tuple:
    """The records in the order the jobs list them: the Sec. 4 runs, then trials by set, condition and index."""
    if record["job"] == "sec4":
        return (0,)
    return 1, SETS.index(record["set"]), list(CONDITIONS).index(record["condition"]), record["trial"]


def job_specs(trials: int, seed: int, rendered: bool, sec4_only: bool, workers: int = 1) -> list:
    """The Sec. 4 runs (one job each), then each set and condition's trials in ``workers`` batches."""
    specs: list = [Sec4Spec(c, p, "analytic") for c, p in (("ideal", "kinematic"), ("noisy", "kinematic"), ("noisy", "second_order"))]
    if rendered:
        specs += [Sec4Spec(c, "kinematic", "rendered") for c in CONDITIONS]
    if not sec4_only:
        chunks = [tuple(range(k, trials, workers)) for k in range(min(workers, trials))]
        specs += [BatchSpec(s, c, chunk, seed) for s in SETS for c in CONDITIONS for chunk in chunks]
    return specs


def sec4_entry(record: dict) -> dict:
    """One Sec. 4 run as the JSON output's ``sec4`` entry."""
    entry = {key: record[key] for key in ("condition", "sensing", "plant")}
    if "error" in record:
        return {**entry, "error": record["error"]}
    return {
        **entry,
        "final_position_error": record["final_position_error_m"],  # m
        "final_rotation_error_deg": record["final_rotation_error_deg"],
        "switch_time": record["switch_time_s"],  # s, None if stage 2 never came
        "min_depth": record["min_origin_depth_m"],  # z (9) of the feature frame's origin, m
        "min_feature_depth": record["min_feature_depth_m"],
        "above_plane": record["above_plane"],
        "all_in_view": record["all_in_image_after_t0"],  # every step after t0
        "all_in_view_at_t0": record["all_in_image_at_t0"],
        "converged": record["converged"],
        "time_to_converge": record["time_to_converge_s"],
        "p_e0": record["p_e0"],
        "theta_e0_deg": record["theta_e0_deg"],
    }


def row_entry(set_name: str, condition: str, row: list[dict]) -> dict:
    """One (set, condition) cell of the JSON output's ``rows``: counts over ``n`` trials."""
    ran = [r for r in row if "error" not in r]
    successes = sum(r["success"] for r in row)
    return {
        "set": set_name,
        "condition": condition,
        "n": len(row),
        "success": successes,
        "success_rate": successes / len(row),
        "visibility_violations": sum(not (r["all_in_image_at_t0"] and r["all_in_image_after_t0"]) for r in ran),
        "converged": sum(r["converged"] for r in ran),
        "occluded": sum(r["occluded"] for r in ran),
        "upper_lost": sum(not r["upper_always_visible"] for r in ran),
        "below_plane": sum(not r["above_plane"] for r in ran),
        "errors": len(row) - len(ran),
    }


def results_json(records: list[dict], settings: dict) -> dict:
    trials = [r for r in records if r["job"] == "trial"]
    rows = []
    for set_name in SETS:
        for condition in CONDITIONS:
            row = [r for r in trials if (r["set"], r["condition"]) == (set_name, condition)]
            if row:
                rows.append(row_entry(set_name, condition, row))
    return {
        "study": "pyramid",
        "settings": settings,
        "sec4": [sec4_entry(r) for r in records if r["job"] == "sec4"],
        "rows": rows,
    }


def write_json_atomically(path: Path, data: dict) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and os.replace."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "w") as stream:
            json.dump(data, stream, indent=2)
            stream.write("\n")
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def study_settings(args, trials: int, wall_s: float) -> dict:
    sampler = study_sampler()
    ideal, noisy = load_condition("ideal"), load_condition("noisy")
    return {
        "trials_per_set": trials,
        "seed": args.seed,
        "rendered": args.rendered,
        "quick": args.quick,
        "sec4_only": args.sec4_only,
        "workers": args.workers,
        "gains": dict(ideal.controller.gains),
        "conditions": {
            "ideal": {"focal_error": ideal.estimate.focal_error, "noise_px": ideal.sensing.noise_px,
                      "rate_hz": ideal.sensing.rate_hz, "position_tol": ideal.success.position_tol,
                      "rotation_tol_deg": ideal.success.rotation_tol_deg, "hold_s": ideal.success.hold_s},
            "noisy": {"focal_error": noisy.estimate.focal_error, "noise_px": noisy.sensing.noise_px,
                      "rate_hz": noisy.sensing.rate_hz, "position_tol": noisy.success.position_tol,
                      "rotation_tol_deg": noisy.success.rotation_tol_deg, "hold_s": noisy.success.hold_s},
        },
        "trial_overrides": STUDY_OVERRIDES,
        "distance_m": list(DISTANCE_M),
        "margin_px": MARGIN_PX,
        "cone_c_half_angle_deg": math.degrees(sampler.cone.half_angle),
        "plane_angle_deg": math.degrees(plane_angle(sampler.goal)),
        "success": "converged (the condition's tolerances, held) and all 8 points in the image at every step",
        "visibility_violations": "trials in which some point left the image",
        "wall_s": wall_s,
    }


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=100, help="random starts per set (default 100)")
    parser.add_argument("--workers", type=int, default=1, help="processes (spawn pool)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="4 starts per set (overrides --trials)")
    parser.add_argument("--rendered", action="store_true", help="also run Sec. 4 with sensing.mode: rendered")
    parser.add_argument("--sec4-only", action="store_true", help="only the Sec. 4 runs")
    parser.add_argument("--json", type=Path, default=None, help="write the results as JSON (atomically)")
    parser.add_argument("--records", type=Path, default=None, help="write every run's record to this JSON-lines file")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    trials = 4 if args.quick else args.trials
    if trials < 1 or args.workers < 1:
        parser.error("--trials and --workers must be at least 1")
    for line in header(trials, args.seed):
        print(line)
    specs = job_specs(trials, args.seed, args.rendered, args.sec4_only, args.workers)
    total = sum(len(spec.indices) if isinstance(spec, BatchSpec) else 1 for spec in specs)
    started = time.perf_counter()
    done: list[dict] = []

    def progress(records: list[dict]) -> list[dict]:
        done.extend(records)
        print(f"  {len(done)}/{total} runs, {time.perf_counter() - started:.0f} s", file=sys.stderr, flush=True)
        return records

    records = sorted(run_all(specs, args.workers, progress), key=record_order)
    wall = time.perf_counter() - started
    print()
    for line in sec4_lines([r for r in records if r["job"] == "sec4"]):
        print(line)
    trial_records = [r for r in records if r["job"] == "trial"]
    if trial_records:
        print()
        for line in table(trial_records):
            print(line)
    for line in failure_lines(records):
        print(line)
    print(f"\n{len(records)} runs in {wall:.0f} s on {args.workers} worker(s)")
    if args.records is not None:
        args.records.write_text("".join(json.dumps(r) + "\n" for r in records))
    if args.json is not None:
        write_json_atomically(args.json, results_json(records, study_settings(args, trials, wall)))
        print(f"results written to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
