"""Paper 000 Sec. 3's study parts: start/goal pairs drawn inside V', the study's guard and outcome classes.

Sampler ``face_pairs``: each pair (initial pose, goal pose of the four-point face in the camera) is drawn
inside V' through the chart of :mod:`vsim.math.face_chart`: q = (q1, ..., q6) uniform in a box inside
Table 1's bounds (the corrected half-widths alpha, gamma of the camera's FOV pyramid and |q4|, |q5| <
pi/2, q1 a distance from the apex varrho e3), mapped to H = h(q) by ``FaceChart.from_coords`` and kept
only when h^-1(H) lies in the chart's domain (Table 1's bounds), every feature projects into the image and the
face faces the camera (T . r3 > 0): a check rather than a filter, as a box inside Table 1's bounds lies in V' by
construction (the ``rejected`` column counts no draw over the study's pairs). Initial poses fill most of the box (including poses very close to the camera);
goals lie in a smaller, better-conditioned part of it. Pair i comes from default_rng([study seed, i]),
goal first, so every row (condition) of a study runs the same pairs; the poses are rounded as a scenario
file holds them (:func:`scenario_pose`).

Referee ``face_guard``: :class:`RunGuard` around the controller (ends runs whose outcome is decided) and
:func:`classify` of each run; the study files cap every row's twist commands with ``controller.max_speed``
(0.5 m/s, a setting of any scenario: ``Command.speed_limited``). Outcome classes (a run may be in several;
"success" excludes every failure):

* converged: pose error under the scenario's tolerance, held ``hold_s``;
* success: converged, every feature visible (in the image and unoccluded) at every control step, and
  the camera never hit;
* stalled: ran to the time limit without converging, away from the goal (position error > AWAY x
  tolerance or rotation error > AWAY x tolerance) with the camera speed |v| + rho |w| below STALL_SPEED
  over the final STALL_WINDOW_S: a local minimum; "at_twin" counts the stalls within TWIN_TOL of the
  goal's flipped-tilt twin h(q1*, q2*, q3*, -q4*, -q5*, q6*) (the face tilted the other way about the
  line of sight, which projects nearly like the goal);
* left_fov: some feature's true projection left the image (or went behind the camera) at some step;
* self_occluded: the face turned away from the pinhole (T . r3 <= 0) at some step;
* hit_camera: some feature came nearer than HIT_DEPTH_M to the image plane (the runner stops a run
  whose depth reaches 0: "diverged");
* other: not converged for another reason, by cause: slow (still moving at the time limit), blew up
  (the sampled loop went unstable: see :func:`first_blow_up`), left V' (the NF's pose left the chart's
  domain, which stops the run), blind (the controller could not act at the end, e.g. IBVS with fewer
  than three features), diverged (runner stop without a camera hit), too far (the target beyond
  ``termination.max_distance``), undetected start (fewer than 4
  features measured in the first image: with the rendered sensor, tags not found) and lost markers (fewer
  than 4 measured when the run stopped: with the analytic sensor too, where the face turned away and
  self-occluded them, as IBVS's 21 in the analytic study).

The study itself is ``scenarios/studies/paper000_face.yaml`` (``vsim sweep``); :func:`study_rows` reads its
rows' scenarios for the analyses of scripts/study_face.py (:func:`search_candidates` for the Figs. 2 and 5
cases, :func:`held_wrench_unstable_goals` for the damped law's control period, :func:`batched_against_one_at_a_time`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
from pydantic import Field, model_validator

from vsim.controllers.base import resolved_gains, twist_speed
from vsim.math.face_chart import FaceChart
from vsim.math.se3 import Pose
from vsim.run.runner import build_target
from vsim.run.sampling import SamplingError
from vsim.run.scenario import Distance, ordered_range
from vsim.sensing.analytic import view_features
from vsim.study.parts import Draw, Params, Referee, Sampler, TrialRef, register_referee, register_sampler
from vsim.study.parts import pose_field as parts_pose_field
from vsim.study.spec import StudyError
from vsim.study.parts import scenario_pose as parts_scenario_pose

STUDY = Path(__file__).resolve().parent.parent.parent / "scenarios" / "studies" / "paper000_face.yaml"

STALL_SPEED = 1e-3  # m/s, |v| + rho |w|


STALL_WINDOW_S = 2.0


AWAY = 10.0  # stalled means farther than AWAY x the success tolerance


HIT_DEPTH_M = 0.05


TWIN_TOL = (0.02, 10.0)  # m, deg


ENERGY_SLACK = 1.05  # blown up: kinetic energy above 1.05 x the damped law's energy bound (first_blow_up)


MAX_DRAWS = 10_000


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



# -- drawing poses inside V' ---------------------------------------------------------------------


def draw_coords(chart: FaceChart, box: Box, rng: np.random.Generator) -> np.ndarray:
    half = np.array(chart.half_widths)
    return np.concatenate(
        [[rng.uniform(*box.q1)], box.reach * half * rng.uniform(-1.0, 1.0, 4), [rng.uniform(-math.pi, math.pi)]]
    )


def in_visible_set(chart: FaceChart, camera, target, pose: Pose) -> bool:
    """h^-1(H) inside the chart's box and every feature visible: in the image, the face facing the pinhole (its
    plane hides every feature otherwise)."""
    return bool(chart.in_domain(chart.to_coords(pose)) and view_features(camera, target, pose).visible.all())


def draw_pose(chart: FaceChart, camera, target, box: Box, rng: np.random.Generator) -> tuple[Pose, int]:
    """h(q) for q uniform in the box, redrawn until in V' and fully visible; also the rejections."""
    for rejected in range(MAX_DRAWS):
        pose = chart.from_coords(draw_coords(chart, box, rng))
        if in_visible_set(chart, camera, target, pose):
            return pose, rejected
    raise SamplingError(f"face_pairs: no pose in V' after {MAX_DRAWS} draws from {box.describe()}")



def chart_of(scenario) -> tuple[FaceChart, object, object]:
    """The true chart of a face scenario (the controllers' estimates are exact in the study), its camera, target."""
    camera = scenario.sensor_camera()
    target = build_target(scenario)
    return FaceChart.for_camera(camera, target.print_radius), camera, target


def draw_pair(
    chart: FaceChart, camera, target, index: int, seed: int, initial_box: Box = INITIAL_BOX, goal_box: Box = GOAL_BOX
) -> tuple[Pose, Pose, int]:
    """(initial, goal, rejected draws) of pair ``index``: from default_rng([seed, index]), the goal first."""
    rng = np.random.default_rng([seed, index])
    goal, rejected_goal = draw_pose(chart, camera, target, goal_box, rng)
    initial, rejected_initial = draw_pose(chart, camera, target, initial_box, rng)
    return initial, goal, rejected_goal + rejected_initial


def flipped_tilt_twin(chart: FaceChart, goal: Pose) -> Pose:
    """h(q1, q2, q3, -q4, -q5, q6): R' = A Rz(pi) B Rz(pi), the tilt mirrored about the line of sight."""
    q = chart.to_coords(goal)
    q[3:5] *= -1.0
    return chart.from_coords(q)


def pose_field(pose: Pose) -> dict:
    """A pose as the study's records hold it: position to 1 um, quaternion to 1e-8."""
    return parts_pose_field(pose, 6, 8)


def scenario_pose(pose: Pose) -> Pose:
    """The pose as a scenario file holds it (:func:`pose_field`, rounded) and the loader reads it back."""
    return parts_scenario_pose(pose, 6, 8)


# -- the guard and the outcome classes ---------------------------------------------------------------


class GuardOutcome(NamedTuple):
    """What the guard saw of one world: why it stopped the run (None, 'hit', 'still')."""

    reason: str | None


class RunGuard:
    """The study's referee around a simulation's controller: ends runs whose outcome is decided.

    * Stop: the camera still (speed below STALL_SPEED) for STALL_WINDOW_S, or a feature
      nearer than HIT_DEPTH_M. The runner ends a world whose command reports
      ``referee_stop = 1`` (as 'stopped_by_referee'); ``reason`` says which. The guard, a
      referee and not part of any law, reads the worlds' true poses (``simulation.worlds``);
      the controller it wraps sees only the measurement.

    Every array is per world (N,), the rows of a step indexed by ``measurement.worlds``.
    """

    def __init__(self, simulation):
        self.controller = simulation.controller
        self.worlds = simulation.worlds
        self.points = simulation.target.points
        self.rho = simulation.target.rho
        count = simulation.count
        self.still_since = np.full(count, np.nan)  # start of the current stretch below STALL_SPEED
        self.reason = np.full(count, None, dtype=object)

    def __getattr__(self, name):
        return getattr(self.controller, name)

    def step(self, measurement, camera_twist):
        worlds = measurement.worlds
        command = self.controller.step(measurement, camera_twist)
        speed = twist_speed(camera_twist, self.rho)
        since = self.still_since[worlds]
        self.still_since[worlds] = np.where(speed < STALL_SPEED, np.where(np.isnan(since), measurement.time, since), np.nan)
        depth = self.worlds.camera_pose(worlds).inverse().apply(self.points)[..., 2].min(axis=1)
        hit = depth < HIT_DEPTH_M
        still = ~hit & (measurement.time - self.still_since[worlds] >= STALL_WINDOW_S - 1e-9)
        self.reason[worlds[hit]] = "hit"
        self.reason[worlds[still]] = "still"
        return command._replace(info={**command.info, "referee_stop": (hit | still).astype(float)})

    def outcome(self, world: int) -> GuardOutcome:
        return GuardOutcome(self.reason[world])


def run_guarded(scenario, poses: tuple[Pose, Pose] | None = None) -> list[tuple]:
    """A scenario on the runner, as one Simulation of the pairs ``poses`` = (initial, goal) (N,) (default: the
    scenario's own), the study's RunGuard around its controller; (result, GuardOutcome) per pair."""
    from vsim.run.runner import Simulation, run_simulation

    simulation = Simulation(scenario, poses=poses)
    guard = RunGuard(simulation)
    simulation.controller = guard
    try:
        results = run_simulation(simulation)
    finally:
        simulation.close()
    return [(result, guard.outcome(world)) for world, result in enumerate(results)]


def final_speed(data: dict, rho: float) -> float:
    """Largest |v| + rho |w| of the camera over the final STALL_WINDOW_S."""
    time_s, twist = data["time"], data["twist"]
    window = time_s >= time_s[-1] - STALL_WINDOW_S
    return float(np.max(twist_speed(twist[window], rho)))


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
    exactly as commanded and the study caps the command (``controller.max_speed``).
    """
    poses, twist = data["target_in_camera"], data["twist"]
    bad = ~(np.isfinite(poses).all(axis=(1, 2)) & np.isfinite(twist).all(axis=1))
    if command_kind == "wrench" and "info_phi" in data and np.isfinite(data["info_phi"][0]):
        energy = kinetic_energy(np.nan_to_num(twist), scenario.dynamics)
        bound = float(resolved_gains(scenario.controller)["k"]) * float(data["info_phi"][0]) + energy[0]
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
    at_twin = stalled and twin_position < TWIN_TOL[0] and math.degrees(twin_rotation) < TWIN_TOL[1]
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
        "capped_steps": int(data["info_speed_limited"].sum()) if "info_speed_limited" in data else 0,
        "peak_command_speed": float(np.max(data["info_command_speed"], initial=0.0)) if "info_command_speed" in data else 0.0,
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
    if metrics.termination in ("diverged", "too_far"):
        return metrics.termination.replace("_", " ")
    if detected[0] < MIN_DETECTED:
        return "undetected start"
    if not valid_at_end and detected[1] < MIN_DETECTED:
        return "lost markers"
    if metrics.termination == "left_safe_set" and reason is None:
        return "left V'"
    if not valid_at_end:
        return "blind"
    return "still near goal" if reason == "still" else "slow"


COUNTED = ("success", "converged", "stalled", "at_twin", "left_fov", "self_occluded", "hit_camera")



# -- the damped law's control period (sampled-data check) ------------------------------------------


def matrix_exponential(A: np.ndarray, terms: int = 40) -> np.ndarray:
    """exp(A) by its Taylor series (A T is small here: entries below about 1)."""
    result, term = np.eye(len(A)), np.eye(len(A))
    for n in range(1, terms):
        term = term @ A / n
        result = result + term
    return result


def held_wrench_radius(goal: Pose, period: float, scenario) -> float:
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

    gains, dynamics = resolved_gains(scenario.controller), scenario.dynamics
    chart, _, _ = chart_of(scenario)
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


def held_wrench_unstable_goals(periods_s: tuple[float, ...], pairs: int = 200, seed: int = 0) -> dict:
    """For each control period: the study's goals (pairs 0..pairs-1) at which the NF damped row's loop, linearized
    with the wrench held that period (:func:`held_wrench_radius`), is unstable (spectral radius >= 1), and the
    largest radius."""
    scenario = study_rows()["NF damped"]
    view = chart_of(scenario)
    goals = [draw_pair(*view, index, seed)[1] for index in range(pairs)]
    figures = {}
    for period in periods_s:
        radii = np.array([held_wrench_radius(goal, period, scenario) for goal in goals])
        figures[f"{period * 1e3:g} ms"] = {
            "unstable_pairs": np.flatnonzero(radii >= 1.0).tolist(), "largest_radius": float(radii.max()),
        }
    return figures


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
    scenario = study_rows()[row]
    view = chart_of(scenario)
    drawn = [draw_pair(*view, index, seed)[:2] for index in range(pairs)]
    batched, batched_wall, batched_cpu = timed(lambda: classify_pairs(scenario, drawn))
    single, single_wall, single_cpu = timed(lambda: [record for pair in drawn for record in classify_pairs(scenario, [pair])])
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
    rows = study_rows()
    view = chart_of(rows["NF kinematic (8)"])
    pairs = {index: draw_pair(*view, index, spec.seed, initial_box)[:2] for index in spec.indices}
    found = {
        index: {"case": spec.case, "pair": index, "initial": pose_field(initial), "goal": pose_field(goal)}
        for index, (initial, goal) in pairs.items()
    }

    def run(row: str, indices: list[int]) -> dict[int, dict]:
        return dict(zip(indices, classify_pairs(rows[row], [pairs[index] for index in indices])))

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



def classify_pairs(scenario, pairs: list[tuple[Pose, Pose]]) -> list[dict]:
    """The outcome classes of a scenario (a study row) from each (initial, goal) pair, the poses rounded as a
    scenario file holds them: all the pairs as one Simulation with the analytic sensor, one Simulation per
    pair with the rendered one."""
    if not pairs:
        return []
    chart, _, _ = chart_of(scenario)
    initial = Pose.stack([scenario_pose(pair[0]) for pair in pairs])
    goal = Pose.stack([scenario_pose(pair[1]) for pair in pairs])
    if scenario.sensing.mode == "analytic":
        runs = run_guarded(scenario, (initial, goal))
    else:
        runs = [run for k in range(len(pairs)) for run in run_guarded(scenario, (initial[k : k + 1], goal[k : k + 1]))]
    return [classify(result, guard, chart) for result, guard in runs]


def study_rows(path: Path = STUDY) -> dict:
    """The scenario of each row (base) of the face study file, as its trials run it."""
    from vsim.study.spec import conditions, load_study

    return {condition.base.label: condition.scenario for condition in conditions(load_study(path))}


# -- the study's parts ------------------------------------------------------------------------------


class BoxParams(Params):
    """:class:`Box`: ``q1`` [low, high] (m, above 0, at most 1000), ``reach`` 0 to 1 (of the half-widths)."""

    q1: tuple[Distance, Distance]
    reach: float = Field(ge=0.0, le=1.0)

    @model_validator(mode="after")
    def _q1_in_order(self):
        ordered_range("q1", self.q1)
        return self


@register_sampler
class FacePairs(Sampler):
    """Pairs inside V' (the module docstring); ``initial_box``, ``goal_box``: {q1: [min, max] m, reach}."""

    name = "face_pairs"
    columns = {"rejected": int}

    class Params(Params):
        initial_box: BoxParams = BoxParams(q1=INITIAL_BOX.q1, reach=INITIAL_BOX.reach)
        goal_box: BoxParams = BoxParams(q1=GOAL_BOX.q1, reach=GOAL_BOX.reach)

    def __init__(self, params, scenario):
        super().__init__(params, scenario)
        if scenario.target.type != "polyhedron_face":
            raise StudyError(f"sampler face_pairs: draws poses of a polyhedron_face, not a {scenario.target.type}")
        self.view = chart_of(scenario)
        self.boxes = (Box(params.initial_box.q1, params.initial_box.reach), Box(params.goal_box.q1, params.goal_box.reach))

    def draw(self, trial: TrialRef) -> Draw:
        initial, goal, rejected = draw_pair(*self.view, trial.index, trial.study_seed, *self.boxes)
        return Draw(scenario_pose(initial), scenario_pose(goal), columns={"rejected": rejected})


@register_referee
class FaceGuard(Referee):
    """The study's :class:`RunGuard` around the controller and :func:`classify` of each run."""

    name = "face_guard"
    columns = {
        "success": bool, "stalled": bool, "at_twin": bool, "left_fov": bool, "self_occluded": bool,
        "hit_camera": bool, "blew_up": bool, "other": str, "guard": str, "capped_steps": int,
        "peak_command_speed": float, "final_speed": float, "twin_position_m": float, "twin_rotation_deg": float,
    }
    report = {"counts": list(COUNTED), "tally": ["other"], "median": ["time_to_converge_s"]}

    @classmethod
    def check(cls, params, scenario) -> None:
        if scenario.target.type != "polyhedron_face":
            raise StudyError("referee face_guard: scores runs on a polyhedron_face (it reads the face's chart)")

    def __init__(self, params, simulation, draws):
        super().__init__(params, simulation, draws)
        self.guard = RunGuard(simulation)
        simulation.controller = self.guard
        self.chart = FaceChart.for_camera(simulation.camera, simulation.target.print_radius)

    def score(self, world: int, result) -> dict:
        classes = classify(result, self.guard.outcome(world), self.chart)
        classes["twin_position_m"], classes["twin_rotation_deg"] = classes.pop("twin_distance")
        return {key: classes[key] for key in self.columns}
