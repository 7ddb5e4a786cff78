"""Paper 000 Sec. 3 on vsim's runner: random initial/goal pairs inside V', six controllers.

Each pair (initial pose, goal pose of the four-point face in the camera) is drawn
inside V' through the chart of :mod:`vsim.math.face_chart`: q = (q1, ..., q6) is
drawn uniformly in a box inside Table 1's bounds (the corrected half-widths
alpha, gamma of the camera's FOV pyramid and |q4|, |q5| < pi/2, q1 a distance
from the apex varrho e3), mapped to H = h(q) by ``FaceChart.from_coords`` and
kept only when h^-1(H) is back inside the box, every feature projects into the
image and the face faces the camera (T . r3 > 0). Initial poses fill most of the
box (including poses very close to the camera); goals lie in a smaller,
better-conditioned part of it. Every row runs the same pairs, from rest, with the
analytic sensor handing each controller the true pose (the paper's c^-1), or with
``--rendered`` the rendered pipeline (MuJoCo image, marker detection, pose by PnP;
no true pose); the camera, target, plant and gains of each row are those of the
bundled scenario named in ``ROWS`` (only its initial and goal poses, its duration
and, with ``--rendered``, its sensing are replaced), with ``termination.stop_on_feature_loss: false`` so that a law may run
on through a self-occlusion or a FOV exit and its outcome can be classed; (9) and
(10) use the ``reprojected`` features, as the paper's simulations do.

With the analytic sensor a row's pairs run as one Simulation of many worlds (one batch per
worker process; the worlds run in lockstep, each stopping on its own), with the rendered
sensor one Simulation per pair. A world runs the same in a batch as alone
(:func:`batched_against_one_at_a_time` times both ways and checks the outcomes agree).

Outcome classes (a run may be in several; "success" excludes every failure):

* converged: pose error under the scenario's tolerance, held ``hold_s``;
* success: converged, every feature visible (in the image and unoccluded) at
  every control step, and the camera never hit;
* stalled: ran to the time limit without converging, away from the goal (position
  error > AWAY x tolerance or rotation error > AWAY x tolerance) with the camera
  speed |v| + rho |w| below STALL_SPEED over the final STALL_WINDOW_S: a local
  minimum; "twin" counts the stalls within TWIN_TOL of the goal's flipped-tilt
  twin h(q1*, q2*, q3*, -q4*, -q5*, q6*) (the face tilted the other way about the
  line of sight, which projects nearly like the goal);
* left the FOV: some feature's true projection left the image (or went behind
  the camera) at some step;
* self-occluded: the face turned away from the pinhole (T . r3 <= 0) at some step;
* hit the camera: some feature came nearer than HIT_DEPTH_M to the image plane
  (the runner stops a run whose depth reaches 0: "diverged");
* other: not converged for another reason, counted by cause: slow (still moving
  at the time limit), blew up (the sampled loop went unstable: see ``first_blow_up``),
  left V' (the NF's pose left the chart's domain, which stops the run), blind (the controller could not act at the end, e.g. IBVS with fewer
  than three features), diverged (runner stop without a camera hit), error; with the
  rendered sensor also: undetected start (fewer than 4 markers detected in the first
  image: a far, steeply tilted face makes a marker too small) and lost markers (fewer
  than 4 detected when the run stopped).

    python scripts/study_face.py --quick
    python scripts/study_face.py --pairs 200 --json face.json [--rendered] [--workers 2] [--records face.jsonl]
    python scripts/study_face.py --pairs 200 --controllers nf_kinematic,nf_damped [--pairs-only 29,149]
    python scripts/study_face.py --search fig2 --candidates 200 --workers 2
    python scripts/study_face.py --sampled-check --pairs 200
    python scripts/study_face.py --compare-batched --pairs 200 [--controllers nf_damped]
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
from vsim.math.face_chart import FaceChart
from vsim.math.se3 import Pose, matrix_to_quat
from vsim.run.scenario import PoseSpec, load_scenario_data, parse_scenario
from vsim.sensing.analytic import view_features

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
ROWS = {  # row -> the bundled scenario that holds its camera, target, plant and gains
    "NF kinematic (8)": "paper000/fig2a_nf.yaml",
    "NF damped": "paper000/fig2a_nf_damped.yaml",
    "(9) image": "paper000/fig2b_image_potential.yaml",
    "(10) obstacle": "paper000/fig2c_obstacle_potential.yaml",
    "IBVS": "classical/ibvs_rot90.yaml",
    "PBVS": "classical/pbvs_face.yaml",
}
ROW_KEYS = {  # --controllers names
    "nf_kinematic": "NF kinematic (8)", "nf_damped": "NF damped", "image": "(9) image",
    "obstacle": "(10) obstacle", "ibvs": "IBVS", "pbvs": "PBVS",
}
DURATION_S = 30.0
STALL_SPEED = 1e-3  # m/s, |v| + rho |w|
STALL_WINDOW_S = 2.0
MAX_SPEED = 0.5  # m/s, |v| + rho |w| of a twist command (the guard's cap)
AWAY = 10.0  # stalled means farther than AWAY x the success tolerance
HIT_DEPTH_M = 0.05
TWIN_TOL = (0.02, 10.0)  # m, deg
ENERGY_SLACK = 1.05  # blown up: kinetic energy above 1.05 x the damped law's energy bound (first_blow_up)
MAX_DRAWS = 10_000
QUICK_PAIRS = 20
MIN_DETECTED = 4  # features PnP needs


@dataclass(frozen=True)
class Box:
    """A box inside Table 1's bounds: q1 in ``q1`` (m), |q2..q5| < ``reach`` x half-width, q6 free."""

    q1: tuple[float, float]
    reach: float

    def describe(self) -> str:
        return f"q1 in [{self.q1[0]:g}, {self.q1[1]:g}] m, |q2..q5| <= {self.reach:g} x half-width, q6 in [-pi, pi)"


INITIAL_BOX = Box((0.05, 1.2), 0.8)
GOAL_BOX = Box((0.15, 0.5), 0.5)
CLOSE_BOX = Box((0.01, 0.06), 0.8)  # Fig. 5: very close to the camera, yet inside V'


# -- the settings of each row -----------------------------------------------------------------


def row_base(row: str) -> dict:
    """The raw scenario mapping of a row's bundled scenario."""
    return load_scenario_data(SCENARIOS / ROWS[row])


def chart_and_view(base: dict):
    """The true chart (the controllers' estimates are exact here), camera and target of a base."""
    from vsim.run.runner import build_target

    scenario = parse_scenario(base)
    camera = scenario.camera.camera()
    target = build_target(scenario)
    return FaceChart.for_camera(camera, target.rho), camera, target


# -- drawing poses inside V' ---------------------------------------------------------------------


def draw_coords(chart: FaceChart, box: Box, rng: np.random.Generator) -> np.ndarray:
    half = np.array(chart.half_widths)
    return np.concatenate(
        [[rng.uniform(*box.q1)], box.reach * half * rng.uniform(-1.0, 1.0, 4), [rng.uniform(-math.pi, math.pi)]]
    )


def in_visible_set(chart: FaceChart, camera, target, pose: Pose) -> bool:
    """h^-1(H) inside the chart's box, every feature in the image, the face facing the pinhole."""
    return bool(
        chart.in_domain(chart.to_coords(pose))
        and view_features(camera, target, pose).visible.all()
        and target.facing(pose)
    )


def draw_pose(chart: FaceChart, camera, target, box: Box, rng: np.random.Generator) -> tuple[Pose, int]:
    """h(q) for q uniform in the box, redrawn until in V' and fully visible; also the rejections."""
    for rejected in range(MAX_DRAWS):
        pose = chart.from_coords(draw_coords(chart, box, rng))
        if in_visible_set(chart, camera, target, pose):
            return pose, rejected
    raise RuntimeError(f"no pose in V' after {MAX_DRAWS} draws from {box.describe()}")


def draw_pair(index: int, seed: int, initial_box: Box = INITIAL_BOX) -> tuple[Pose, Pose, int]:
    """(initial, goal, rejected draws) of pair ``index``: the same for every row."""
    chart, camera, target = chart_and_view(row_base("NF kinematic (8)"))
    rng = np.random.default_rng([seed, index])
    goal, rejected_goal = draw_pose(chart, camera, target, GOAL_BOX, rng)
    initial, rejected_initial = draw_pose(chart, camera, target, initial_box, rng)
    return initial, goal, rejected_goal + rejected_initial


def flipped_tilt_twin(chart: FaceChart, goal: Pose) -> Pose:
    """h(q1, q2, q3, -q4, -q5, q6): R' = A Rz(pi) B Rz(pi), the tilt mirrored about the line of sight."""
    q = chart.to_coords(goal)
    q[3:5] *= -1.0
    return chart.from_coords(q)


def pose_field(pose: Pose) -> dict:
    return {
        "position": [round(float(v), 6) for v in pose.d],
        "rotation": {"quat_wxyz": [round(float(v), 8) for v in matrix_to_quat(pose.R)]},
    }


def scenario_pose(pose: Pose) -> Pose:
    """The pose as a scenario file holds it (:func:`pose_field`, rounded) and the loader reads it back."""
    return PoseSpec.model_validate(pose_field(pose)).pose()


def scenario_data(row: str, duration_s: float = DURATION_S, sensing: str = "analytic") -> dict:
    """The row's scenario for the study's pairs (which replace its initial and goal poses); ``sensing='rendered'``:
    rendered image, pose by PnP."""
    data = row_base(row)
    data.update(name=f"{data['name']}-pairs", duration_s=duration_s)
    data.setdefault("termination", {})["stop_on_feature_loss"] = False
    if sensing == "rendered":
        data["sensing"] = {**data.get("sensing", {}), "mode": "rendered", "provide_pose": False}
    return data


# -- the runs and their classes ---------------------------------------------------------------------


class GuardOutcome(NamedTuple):
    """What the guard saw of one world: why it stopped the run (None, 'hit', 'still'), capped steps, peak speed."""

    reason: str | None
    capped: int
    peak_speed: float


class RunGuard:
    """The study's referee around a simulation's controller: caps twist commands, ends runs whose outcome is decided.

    * Speed cap: a twist command whose feature speed |v| + rho |w| exceeds MAX_SPEED is
      scaled down to it. For a kinematic law this only reparametrizes time (the path of
      the continuous-time flow is unchanged); it keeps each explicit 10 ms step short
      where a gradient is steep (far from the goal, near a barrier). Wrench commands
      are left alone. ``capped`` counts each world's capped steps.
    * Stop: the camera still (speed below STALL_SPEED) for STALL_WINDOW_S, or a feature
      nearer than HIT_DEPTH_M. The runner ends a world whose command reports
      ``in_domain = 0`` (as 'left_safe_set'); ``reason`` tells these stops from the NF's
      own exits from V'. The guard, a referee and not part of any law, reads the worlds'
      true poses (``simulation.worlds``); the controller it wraps sees only the measurement.

    Every array is per world (N,), the rows of a step indexed by ``measurement.worlds``.
    """

    def __init__(self, simulation, speed_cap: bool = True):
        self.controller = simulation.controller
        self.worlds = simulation.worlds
        self.points = simulation.target.points
        self.rho = simulation.target.rho
        self.speed_cap = speed_cap
        count = simulation.count
        self.capped = np.zeros(count, dtype=np.int64)
        self.peak_speed = np.zeros(count)
        self.still_since = np.full(count, np.nan)  # start of the current stretch below STALL_SPEED
        self.reason = np.full(count, None, dtype=object)

    def __getattr__(self, name):
        return getattr(self.controller, name)

    def feature_speed(self, twist: np.ndarray) -> np.ndarray:
        """|v| + rho |w| of twists (n, 6)."""
        return np.linalg.norm(twist[:, :3], axis=1) + self.rho * np.linalg.norm(twist[:, 3:], axis=1)

    def step(self, measurement, camera_twist):
        worlds = measurement.worlds
        command = self.controller.step(measurement, camera_twist)
        if command.kind == "twist":
            command = self.cap(worlds, command)
        speed = self.feature_speed(np.asarray(camera_twist, dtype=float))
        since = self.still_since[worlds]
        self.still_since[worlds] = np.where(speed < STALL_SPEED, np.where(np.isnan(since), measurement.time, since), np.nan)
        depth = self.worlds.camera_pose(worlds).inverse().apply(self.points)[..., 2].min(axis=1)
        hit = depth < HIT_DEPTH_M
        still = ~hit & (measurement.time - self.still_since[worlds] >= STALL_WINDOW_S - 1e-9)
        self.reason[worlds[hit]] = "hit"
        self.reason[worlds[still]] = "still"
        in_domain = np.where(hit | still, 0.0, command.info.get("in_domain", 1.0))
        return command._replace(info={**command.info, "in_domain": in_domain})

    def cap(self, worlds: np.ndarray, command):
        """The twist command with each row faster than MAX_SPEED scaled down to it (with speed_cap)."""
        commanded = self.feature_speed(command.value)
        self.peak_speed[worlds] = np.maximum(self.peak_speed[worlds], commanded)
        if not self.speed_cap:
            return command
        capped = commanded > MAX_SPEED
        self.capped[worlds] += capped
        scale = np.where(capped, MAX_SPEED / np.maximum(commanded, MAX_SPEED), 1.0)
        return command._replace(value=command.value * scale[:, None])

    def outcome(self, world: int) -> GuardOutcome:
        return GuardOutcome(self.reason[world], int(self.capped[world]), float(self.peak_speed[world]))


def run_guarded(scenario, poses: tuple[Pose, Pose] | None = None, speed_cap: bool = True) -> list[tuple]:
    """A scenario on the runner, as one Simulation of the pairs ``poses`` = (initial, goal) (N,) (default: the
    scenario's own), the study's RunGuard around its controller; (result, GuardOutcome) per pair."""
    from vsim.run.runner import Simulation, run_simulation

    simulation = Simulation(scenario, poses=poses)
    guard = RunGuard(simulation, speed_cap)
    simulation.controller = guard
    try:
        results = run_simulation(simulation)
    finally:
        simulation.close()
    return [(result, guard.outcome(world)) for world, result in enumerate(results)]


def run_pairs(
    row: str, initial: list[Pose], goal: list[Pose], duration_s: float = DURATION_S, speed_cap: bool = True,
    sensing: str = "analytic",
) -> list[tuple]:
    """(result, GuardOutcome) of one row from each start to its goal, the poses rounded as a scenario file holds
    them: all the pairs as one Simulation with the analytic sensor, one Simulation per pair with the rendered one."""
    scenario = parse_scenario(scenario_data(row, duration_s, sensing))
    initial, goal = Pose.stack([scenario_pose(p) for p in initial]), Pose.stack([scenario_pose(p) for p in goal])
    if sensing == "analytic":
        return run_guarded(scenario, (initial, goal), speed_cap)
    return [run for k in range(len(goal)) for run in run_guarded(scenario, (initial[k : k + 1], goal[k : k + 1]), speed_cap)]


def final_speed(data: dict, rho: float) -> float:
    """Largest |v| + rho |w| of the camera over the final STALL_WINDOW_S."""
    time_s, twist = data["time"], data["twist"]
    window = time_s >= time_s[-1] - STALL_WINDOW_S
    speed = np.linalg.norm(twist[window, :3], axis=1) + rho * np.linalg.norm(twist[window, 3:], axis=1)
    return float(np.max(speed))


def kinetic_energy(twist: np.ndarray, dynamics) -> np.ndarray:
    """1/2 (m |v|^2 + w^T J w) of the camera body at each step (J diagonal in the body frame)."""
    return 0.5 * (dynamics.mass * np.sum(twist[:, :3] ** 2, axis=1) + twist[:, 3:] ** 2 @ np.asarray(dynamics.inertia))


def first_blow_up(data: dict, scenario, command_kind: str) -> int | None:
    """The first step at which the sampled loop blew up, or None.

    Blown up: a non-finite pose or twist, or, for a wrench law (``command_kind``) with a
    navigation function, kinetic energy above the energy the continuous-time law can ever hold:
    Appendix A's u = -k D phi_bar - D qdot makes KE + k phi_bar non-increasing (the
    plant's own damping only removes energy), so from the start KE <= k phi_bar(0) +
    KE(0). Only the held (zero-order-hold) wrench of a too-long control period can
    inject more. Twist laws are not judged by speed: the kinematic plant moves
    exactly as commanded and the guard caps the command.
    """
    poses, twist = data["target_in_camera"], data["twist"]
    bad = ~(np.isfinite(poses).all(axis=(1, 2)) & np.isfinite(twist).all(axis=1))
    if command_kind == "wrench" and "info_phi" in data and np.isfinite(data["info_phi"][0]):
        energy = kinetic_energy(np.nan_to_num(twist), scenario.dynamics)
        bound = float(scenario.controller.gains["k"]) * float(data["info_phi"][0]) + energy[0]
        bad |= energy > ENERGY_SLACK * bound
    steps = np.nonzero(bad)[0]
    return int(steps[0]) if len(steps) else None


def classify(result, guard: GuardOutcome, chart: FaceChart) -> dict:
    """The outcome classes of one run (see the module docstring)."""
    reason = guard.reason
    metrics, success_spec = result.metrics, result.scenario.success
    data = result.trajectory.arrays()
    left_fov = not bool(data["in_image"].all())
    self_occluded = not bool(data["unoccluded"].all())
    blow_up = first_blow_up(data, result.scenario, result.trajectory.command_kind)
    depth_before_blow_up = np.min(data["depth"][: len(data["depth"]) if blow_up is None else max(blow_up, 1)])
    hit_camera = bool(depth_before_blow_up < HIT_DEPTH_M)
    blew_up = blow_up is not None
    valid_at_end = bool(data["valid"][-1])
    detected_per_step = np.isfinite(data["measured_pixels"]).all(axis=2).sum(axis=1)
    detected = (int(detected_per_step[0]), int(detected_per_step[-1]))
    speed = final_speed(data, chart.rho)
    away = (
        metrics.final_position_error_m > AWAY * success_spec.position_tol
        or metrics.final_rotation_error_deg > AWAY * success_spec.rotation_tol_deg
    )
    still = reason == "still" or (metrics.termination == "time_limit" and speed < STALL_SPEED)
    stalled = still and away and valid_at_end and not (hit_camera or blew_up or metrics.converged)
    final = Pose.from_matrix(data["target_in_camera"][-1])
    twin_position, twin_rotation = (float(v) for v in final.distance_to(flipped_tilt_twin(chart, result.goal_pose)))
    at_twin = not metrics.converged and twin_position < TWIN_TOL[0] and math.degrees(twin_rotation) < TWIN_TOL[1]
    failed = not metrics.converged or left_fov or self_occluded or hit_camera or blew_up
    return {
        "success": not failed,
        "converged": bool(metrics.converged),
        "stalled": bool(stalled),
        "at_twin": bool(at_twin),
        "left_fov": left_fov,
        "self_occluded": self_occluded,
        "hit_camera": bool(hit_camera),
        "blew_up": blew_up,
        "other": None if metrics.converged or stalled else other_cause(
            metrics, reason, valid_at_end, hit_camera, blew_up, detected
        ),
        "termination": metrics.termination,
        "guard": reason,
        "capped_steps": guard.capped,
        "peak_command_speed": guard.peak_speed,
        "time_to_converge_s": metrics.time_to_converge_s,
        "final_position_error_m": metrics.final_position_error_m,
        "final_rotation_error_deg": metrics.final_rotation_error_deg,
        "final_speed": speed,
        "twin_distance": [twin_position, math.degrees(twin_rotation)],
        "min_depth_m": metrics.min_depth_m,
        "min_fov_margin_px": metrics.min_fov_margin_px,
        "max_retreat_m": metrics.max_retreat_m,
        "sim_time_s": metrics.sim_time_s,
    }


def other_cause(
    metrics, reason: str | None, valid_at_end: bool, hit_camera: bool, blew_up: bool, detected: tuple[int, int]
) -> str:
    """Why a run that neither converged nor stalled away from the goal failed.

    ``detected``: the features the sensor reported at the first and the last step
    (fewer than 4 happens with the rendered sensor: a marker too small to detect).
    """
    if blew_up and not hit_camera:
        return "blew up"
    if hit_camera:
        return "camera hit"
    if metrics.termination == "diverged":
        return "diverged"
    if detected[0] < MIN_DETECTED:
        return "undetected start"
    if not valid_at_end and detected[1] < MIN_DETECTED:
        return "lost markers"
    if metrics.termination == "left_safe_set" and reason is None:
        return "left V'"
    if not valid_at_end:
        return "blind"
    return "still near goal" if reason == "still" else "slow"


def classify_pairs(row: str, pairs: list[tuple[Pose, Pose]], sensing: str = "analytic", **options) -> list[dict]:
    """The outcome classes of one row on each (initial, goal) pair (``options``: those of :func:`run_pairs`)."""
    if not pairs:
        return []
    chart, _, _ = chart_and_view(row_base(row))
    runs = run_pairs(row, [initial for initial, _ in pairs], [goal for _, goal in pairs], sensing=sensing, **options)
    return [classify(result, guard, chart) for result, guard in runs]


@dataclass(frozen=True)
class BatchSpec:
    """One row on some pairs: one job of the worker pool."""

    row: str
    indices: tuple[int, ...]
    seed: int
    sensing: str = "analytic"


def run_batch(spec: BatchSpec) -> list[dict]:
    """One row on the batch's pairs, a record per pair; never raises (an error is every pair's record).
    ``wall_s``: the batch's wall time, shared out evenly among its pairs."""
    started = time.perf_counter()
    records = [{"row": spec.row, "pair": index} for index in spec.indices]
    try:
        drawn = [draw_pair(index, spec.seed) for index in spec.indices]
        classes = classify_pairs(spec.row, [(initial, goal) for initial, goal, _ in drawn], spec.sensing)
        for record, (initial, goal, rejected), outcome in zip(records, drawn, classes):
            record.update(rejected=rejected, initial=pose_field(initial), goal=pose_field(goal), **outcome)
    except Exception as error:  # recorded; the study goes on
        for record in records:
            record.update(success=False, converged=False, other="error", error=f"{type(error).__name__}: {error}")
    for record in records:
        record["wall_s"] = (time.perf_counter() - started) / len(records)
    return records


def batch_specs(rows: list[str], indices: list[int], seed: int, sensing: str, workers: int) -> list[BatchSpec]:
    """The jobs of a study: with the analytic sensor each row's pairs in ``workers`` batches (one Simulation
    each), with the rendered sensor one pair per job."""
    chunks = [indices[k::workers] for k in range(workers)] if sensing == "analytic" else [[i] for i in indices]
    return [BatchSpec(row, tuple(chunk), seed, sensing) for row in rows for chunk in chunks if chunk]


def run_all(function, specs: list, workers: int, progress) -> list[dict]:
    """``function(spec)`` (a list of records) for every spec, in a spawn pool of ``workers``; the records in order."""
    if workers == 1:
        return [record for spec in specs for record in progress(function(spec))]
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        return [record for records in pool.map(function, specs) for record in progress(records)]


def timed(run) -> tuple:
    """(run(), wall seconds, CPU seconds of this process)."""
    wall, cpu = time.perf_counter(), time.process_time()
    result = run()
    return result, time.perf_counter() - wall, time.process_time() - cpu


def batched_against_one_at_a_time(row: str = "NF kinematic (8)", pairs: int = 200, seed: int = 0) -> dict:
    """One row on ``pairs`` pairs twice, in this process: as one Simulation of all the pairs (batched) and as
    one Simulation per pair (one at a time). Wall and CPU seconds of each (the pairs' draws excluded), trials
    per CPU second, and whether the pairs' outcomes agree: ``same_outcomes``, the same classes, termination,
    guard stop and capped steps; ``identical``, every number of the records equal."""
    drawn = [draw_pair(index, seed)[:2] for index in range(pairs)]
    batched, batched_wall, batched_cpu = timed(lambda: classify_pairs(row, drawn))
    single, single_wall, single_cpu = timed(lambda: [record for pair in drawn for record in classify_pairs(row, [pair])])
    keys = (*COUNTED, "blew_up", "other", "termination", "guard", "capped_steps")
    return {
        "row": row,
        "pairs": pairs,
        "batched_wall_s": batched_wall,
        "single_wall_s": single_wall,
        "batched_cpu_s": batched_cpu,
        "single_cpu_s": single_cpu,
        "batched_trials_per_s": pairs / batched_cpu,
        "single_trials_per_s": pairs / single_cpu,
        "same_outcomes": all({k: a[k] for k in keys} == {k: b[k] for k in keys} for a, b in zip(batched, single)),
        "identical": batched == single,
        "successes": sum(record["success"] for record in batched),
    }


# -- the damped law's control period (sampled-data check) ------------------------------------------


def matrix_exponential(A: np.ndarray, terms: int = 40) -> np.ndarray:
    """exp(A) by its Taylor series (A T is small here: entries below about 1)."""
    result, term = np.eye(len(A)), np.eye(len(A))
    for n in range(1, terms):
        term = term @ A / n
        result = result + term
    return result


def held_wrench_radius(goal: Pose, period: float, row: str = "NF damped") -> float:
    """Spectral radius of the damped NF loop linearized at its goal, the wrench held ``period`` s.

    State: the camera's small displacement eps (H = exp(-eps^) H*) and twist nu; the
    plant G nudot = F - C nu (G = diag(m I, J), C its own damping) integrated exactly
    over the period with F = -K eps - B nu frozen at the period's start (zero-order
    hold), K = -dF/d eps by central differences of the controller's own wrench. Below 1:
    the goal is a stable equilibrium of the sampled loop; the continuous-time law is
    stable at any period, so a radius above 1 is the hold's doing.
    """
    from vsim.math.face_chart import FaceNavigationFunction
    from vsim.math.se3 import se3_exp

    base = row_base(row)
    gains, dynamics = base["controller"]["gains"], parse_scenario(base).dynamics
    chart, _, _ = chart_and_view(base)
    nf, damping = FaceNavigationFunction(chart, goal), np.diag(np.repeat([gains["b"], gains["b_angular"]], 3))

    def wrench(eps: np.ndarray) -> np.ndarray:
        return nf.damped_wrench(chart.to_coords(se3_exp(-eps) @ goal), np.zeros(6), gains["k"], np.diag(damping))

    step = 1e-6
    stiffness = np.column_stack([-(wrench(step * e) - wrench(-step * e)) / (2 * step) for e in np.eye(6)])
    inertia = np.diag([dynamics.mass] * 3 + list(dynamics.inertia))
    plant_damping = np.diag([dynamics.linear_damping] * 3 + [dynamics.angular_damping] * 3)
    augmented = np.zeros((18, 18))
    augmented[:6, 6:12] = np.eye(6)
    augmented[6:12, 6:12] = -np.linalg.solve(inertia, plant_damping)
    augmented[6:12, 12:] = np.linalg.inv(inertia)
    flow = matrix_exponential(augmented * period)
    closed = flow[:12, :12] - flow[:12, 12:] @ np.hstack([stiffness, damping])
    return float(np.max(np.abs(np.linalg.eigvals(closed))))


def sampled_check(pairs: list[int], seed: int, periods_ms: tuple[float, ...] = (5, 4, 3, 2, 1)) -> int:
    """Print, per control period, the study goals at which the held-wrench loop is unstable."""
    goals = {index: draw_pair(index, seed)[1] for index in pairs}
    dynamics = row_base("NF damped")["dynamics"]
    print(f"NF damped, linearized at each of {len(goals)} goals (seed {seed}); the scenario's period: "
          f"{dynamics['dt'] * dynamics['control_period_steps'] * 1000:g} ms")
    for period in periods_ms:
        radius = {index: held_wrench_radius(goal, period / 1000.0) for index, goal in goals.items()}
        unstable = sorted((index for index, value in radius.items() if value > 1.0), key=lambda i: -radius[i])
        worst = max(radius, key=radius.get)
        print(f"  {period:g} ms: unstable at {len(unstable)} goals {unstable[:20]}; largest radius "
              f"{radius[worst]:.4f} (pair {worst})")
    return 0


# -- the table ------------------------------------------------------------------------------------


SENSING_LINES = {
    "analytic": "sensor: analytic, true pose handed to the controllers (c^-1)",
    "rendered": "sensor: rendered MuJoCo image, coloured-marker detection, pose by PnP on the detected markers "
    "(no true pose); a law without 4 detected markers commands zero",
}


def study_settings(pairs: int, seed: int, sensing: str) -> dict:
    """The settings of a study run, for its JSON file."""
    base = row_base("NF kinematic (8)")
    chart, camera, target = chart_and_view(base)
    return {
        "pairs": pairs,
        "seed": seed,
        "sensing": sensing,
        "camera": base["camera"],
        "half_fov_deg": [math.degrees(a) for a in camera.half_fov()],
        "face": base["target"],
        "rho_m": target.rho,
        "apex_offset_m": chart.apex_offset,
        "goal_box": GOAL_BOX.describe(),
        "initial_box": INITIAL_BOX.describe(),
        "duration_s": DURATION_S,
        "success": base["success"],
        "rows": {row: {"scenario": path, "controller": row_base(row)["controller"]} for row, path in ROWS.items()},
    }


def settings_header(pairs: int, seed: int, sensing: str = "analytic") -> list[str]:
    base = row_base("NF kinematic (8)")
    chart, camera, target = chart_and_view(base)
    lines = [
        "Paper 000 (Cowan, Lopes, Koditschek) Sec. 3 on vsim's runner: random initial/goal pairs inside V'",
        f"camera {base['camera']}: fx {camera.fx:.1f} px, half-FOV {math.degrees(chart.alpha):.2f} x "
        f"{math.degrees(camera.half_fov()[1]):.2f} deg (chart alpha {math.degrees(chart.alpha):.2f}, "
        f"gamma {math.degrees(chart.gamma):.2f} deg); face {base['target']}: 4 coplanar features on a circle "
        f"rho {target.rho:g} m, apex offset varrho = rho / sin(min half-FOV) = {chart.apex_offset:.4f} m",
        f"pairs: {pairs} (seed {seed}); q uniform in a box, H = h(q) (FaceChart.from_coords), kept when in V', "
        "every feature in the image and facing; goals: " + GOAL_BOX.describe() + "; initial: " + INITIAL_BOX.describe(),
        SENSING_LINES[sensing] + "; stop_on_feature_loss false; from rest",
    ]
    for row, path in ROWS.items():
        data = row_base(row)
        dyn = data["dynamics"]
        period = dyn["dt"] * dyn.get("control_period_steps", 10)
        lines.append(
            f"  {row:<17} {data['controller']['type']} {data['controller'].get('gains', {})}; "
            f"plant {dyn['mode']}, control period {period * 1000:g} ms  [{path}]"
        )
    success = base["success"]
    lines += [
        f"{DURATION_S:g} s per run, stopped once converged: position error < {success['position_tol']} m and rotation "
        f"error < {success['rotation_tol_deg']} deg held {success['hold_s']} s",
        "success = converged, every feature visible at every step, camera not hit; stalled = time limit, "
        f"error > {AWAY:g} x tolerance, |v| + rho|w| < {STALL_SPEED:g} m/s over the last {STALL_WINDOW_S:g} s "
        f"(twin: final pose within {TWIN_TOL[0]} m, {TWIN_TOL[1]:g} deg of the flipped-tilt twin of the goal); "
        "left FOV = a feature's projection outside the image at some step; self-occluded = T . r3 <= 0 at some "
        f"step; hit camera = a feature depth < {HIT_DEPTH_M} m; classes overlap, 'other' lists the remaining causes",
    ]
    return lines


COLUMNS = (
    ("controller", 17), ("pairs", 5), ("success", 11), ("converged", 9), ("stalled", 7), ("at twin", 7),
    ("left FOV", 8), ("self-occl", 9), ("hit cam", 7), ("other", 24), ("t_conv med", 10), ("wall s", 6),
)


def table(records: list[dict]) -> list[str]:
    lines = ["  ".join(f"{name:>{width}}" for name, width in COLUMNS)]
    for row in ROWS:
        of_row = [r for r in records if r["row"] == row]
        if of_row:
            lines.append(table_row(row, of_row))
    return lines


def table_row(row: str, records: list[dict]) -> str:
    def count(key: str) -> str:
        return str(sum(bool(r.get(key)) for r in records))

    successes = sum(r["success"] for r in records)
    others = Counter(r["other"] for r in records if r.get("other"))
    times = [r["time_to_converge_s"] for r in records if r["success"]]
    cells = [
        row, str(len(records)), f"{successes} ({successes / len(records):.0%})", count("converged"),
        count("stalled"), count("at_twin"), count("left_fov"), count("self_occluded"), count("hit_camera"),
        ", ".join(f"{cause} {n}" for cause, n in sorted(others.items())) or "-",
        f"{np.median(times):.1f}" if times else "-", f"{sum(r['wall_s'] for r in records):.0f}",
    ]
    return "  ".join(f"{cell:>{width}}" for cell, (_, width) in zip(cells, COLUMNS))


# -- searching for the Figs. 2 and 5 cases ------------------------------------------------------------


@dataclass(frozen=True)
class SearchSpec:
    case: str  # 'fig2' or 'fig5'
    indices: tuple[int, ...]
    seed: int


def search_candidates(spec: SearchSpec) -> list[dict]:
    """Whether each pair of ``indices`` shows the case: cheapest test first, each test run (batched) only on the
    pairs that passed the ones before.

    fig2: (9) self-occludes, (10) stalls in a local minimum without occlusion, FOV
    exit or camera hit, and the NF succeeds, all from the same start and goal.
    fig5: a start very close to the camera (CLOSE_BOX) from which (9) leaves the
    FOV, and the NF succeeds.
    """
    initial_box = CLOSE_BOX if spec.case == "fig5" else INITIAL_BOX
    pairs = {index: draw_pair(index, spec.seed, initial_box)[:2] for index in spec.indices}
    found = {
        index: {"case": spec.case, "pair": index, "initial": pose_field(initial), "goal": pose_field(goal)}
        for index, (initial, goal) in pairs.items()
    }

    def run(row: str, indices: list[int]) -> dict[int, dict]:
        return dict(zip(indices, classify_pairs(row, [pairs[index] for index in indices])))

    alive = list(spec.indices)
    for index, eq9 in run("(9) image", alive).items():
        found[index]["(9)"] = {k: eq9[k] for k in ("self_occluded", "left_fov", "stalled", "at_twin", "converged", "hit_camera")}
    alive = [index for index in alive if found[index]["(9)"]["self_occluded" if spec.case == "fig2" else "left_fov"]]
    if spec.case == "fig2":
        for index, eq10 in run("(10) obstacle", alive).items():
            found[index]["(10)"] = {k: eq10[k] for k in ("stalled", "at_twin", "self_occluded", "left_fov", "hit_camera")}
        alive = [
            index for index in alive
            if found[index]["(10)"]["stalled"]
            and not any(found[index]["(10)"][k] for k in ("self_occluded", "left_fov", "hit_camera"))
        ]
    for index, nf in run("NF kinematic (8)", alive).items():
        found[index].update(nf_time_to_converge_s=nf["time_to_converge_s"], match=bool(nf["success"]))
    return [{**found[index], "match": found[index].get("match", False)} for index in spec.indices]


def search(case: str, candidates: int, seed: int, workers: int) -> int:
    specs = [SearchSpec(case, tuple(range(k, candidates, workers)), seed) for k in range(min(workers, candidates))]
    records = sorted(run_all(search_candidates, specs, workers, lambda r: r), key=lambda r: r["pair"])
    matches = [r for r in records if r["match"]]
    print(f"{case}: {len(matches)} of {candidates} candidate pairs (seed {seed}) show the case")
    for record in matches:
        print(json.dumps(record))
    return 0


COUNTED = ("success", "converged", "stalled", "at_twin", "left_fov", "self_occluded", "hit_camera")


def summary_rows(records: list[dict]) -> list[dict]:
    """Counts per row, in ROWS order: the JSON form of the table."""
    rows = []
    for row in ROWS:
        of_row = [r for r in records if r["row"] == row]
        if of_row:
            counts = {key: sum(bool(r.get(key)) for r in of_row) for key in COUNTED}
            others = dict(sorted(Counter(r["other"] for r in of_row if r.get("other")).items()))
            rows.append({"controller": row, "n": len(of_row), **counts, "other": others})
    return rows


def write_json(path: Path, settings: dict, records: list[dict]) -> None:
    """{"study": "face", "settings": ..., "rows": [...]}, written atomically (temp file + os.replace)."""
    document = {"study": "face", "settings": settings, "rows": summary_rows(records)}
    path = Path(path)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    temporary.write_text(json.dumps(document, indent=2) + "\n")
    os.replace(temporary, path)


def chosen_rows(parser: argparse.ArgumentParser, names: str | None) -> list[str]:
    """The rows named by --controllers (ROW_KEYS), in ROWS order; all rows when not given."""
    if names is None:
        return list(ROWS)
    keys = [name.strip() for name in names.split(",") if name.strip()]
    unknown = [key for key in keys if key not in ROW_KEYS]
    if unknown or not keys:
        parser.error(f"--controllers: unknown {', '.join(unknown) or '(empty)'}; accepted: {', '.join(ROW_KEYS)}")
    return [row for key, row in ROW_KEYS.items() if key in keys]


def chosen_pairs(parser: argparse.ArgumentParser, indices: str | None) -> list[int] | None:
    """The pair indices named by --pairs-only (non-negative integers), or None."""
    if indices is None:
        return None
    try:
        chosen = [int(index) for index in indices.split(",")]
    except ValueError:
        chosen = []
    if not chosen or min(chosen) < 0:
        parser.error(f"--pairs-only: '{indices}' is not a comma-separated list of pair indices (0, 1, ...)")
    return chosen


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pairs", type=int, default=200)
    parser.add_argument("--workers", type=int, default=1, help="processes (spawn pool)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_PAIRS} pairs")
    parser.add_argument("--sensing", choices=("analytic", "rendered"), default="analytic")
    parser.add_argument("--rendered", action="store_true", help="same as --sensing rendered")
    parser.add_argument("--json", type=Path, default=None, help="write the table as JSON to this file")
    parser.add_argument("--records", type=Path, default=None, help="write every run's record to this JSON-lines file")
    parser.add_argument("--search", choices=("fig2", "fig5"), default=None, help="look for a Fig. 2 or Fig. 5 case")
    parser.add_argument("--candidates", type=int, default=100, help="pairs tried by --search")
    parser.add_argument(
        "--sampled-check", action="store_true",
        help="instead of running: the NF damped loop linearized at each goal, per control period (held_wrench_radius)",
    )
    parser.add_argument(
        "--controllers", type=str, default=None,
        help=f"comma-separated rows to run (default all): {', '.join(ROW_KEYS)}",
    )
    parser.add_argument(
        "--pairs-only", type=str, default=None, help="comma-separated pair indices to run instead of 0..pairs-1"
    )
    parser.add_argument(
        "--compare-batched", action="store_true",
        help="instead of the study: one row (default NF kinematic) on --pairs pairs batched and one at a time, timed",
    )
    args = parser.parse_args(argv)
    if min(args.pairs, args.workers, args.candidates) < 1:
        parser.error("--pairs, --workers and --candidates must be at least 1")
    rows = chosen_rows(parser, args.controllers)
    indices = chosen_pairs(parser, args.pairs_only)
    if args.search is not None:
        return search(args.search, args.candidates, args.seed, args.workers)
    if args.sampled_check:
        return sampled_check(list(range(args.pairs)) if indices is None else indices, args.seed)
    if args.compare_batched:
        row = rows[0] if args.controllers else "NF kinematic (8)"
        print(json.dumps(batched_against_one_at_a_time(row, args.pairs, args.seed), indent=1))
        return 0
    pairs = QUICK_PAIRS if args.quick else args.pairs
    indices = list(range(pairs)) if indices is None else indices
    pairs = len(indices)
    sensing = "rendered" if args.rendered else args.sensing
    for line in settings_header(pairs, args.seed, sensing):
        print(line)
    specs = batch_specs(rows, indices, args.seed, sensing, args.workers)
    total = len(rows) * len(indices)
    done: list[dict] = []
    started = time.perf_counter()

    def progress(records: list[dict]) -> list[dict]:
        done.extend(records)
        print(f"  {len(done)}/{total} runs, {time.perf_counter() - started:.0f} s", file=sys.stderr, flush=True)
        return records

    order = {(row, index): k for k, (index, row) in enumerate((index, row) for index in indices for row in rows)}
    records = sorted(run_all(run_batch, specs, args.workers, progress), key=lambda r: order[r["row"], r["pair"]])
    wall = time.perf_counter() - started
    print()
    for line in table(records):
        print(line)
    print(f"rejected draws (outside V' or not fully visible): {sum(r.get('rejected', 0) for r in records) // len(rows)}")
    if args.pairs_only is not None:
        for record in records:
            print(f"  pair {record['pair']} {record['row']}: success {record['success']}, other {record.get('other')}, "
                  f"t_conv {record.get('time_to_converge_s')}, min FOV margin {record.get('min_fov_margin_px')} px")
    for record in [r for r in records if r.get("other") == "error"][:5]:
        print(f"error in {record['row']} pair {record['pair']}: {record['error']}")
    print(f"\n{len(records)} runs in {wall:.0f} s on {args.workers} worker(s)")
    if args.records is not None:
        args.records.write_text("".join(json.dumps(r) + "\n" for r in records))
    if args.json is not None:
        write_json(args.json, study_settings(pairs, args.seed, sensing), records)
    return 0


if __name__ == "__main__":
    sys.exit(main())
