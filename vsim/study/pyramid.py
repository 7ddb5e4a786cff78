"""Paper 002 (Cunha et al. 2011)'s study parts: random starts in and around the set J, and what a run shows.

Sampler ``pyramid_starts``, parameter ``set``:

* ``J``: the paper's set J (11)-(14) with n_pi = -e3 and z~*(t0) = z_hat*(t0) - z* = 0.5: z > 0 (12), and
  ^I p = -R^T p and -R^T p* inside the cone C (13)-(14) about ^I p* of half-angle alpha_pi - epsilon,
  alpha_pi = arccos(|S(n_pi)^T ^I p*| / |^I p*|) (the elevation of ^I p* above the plane, 67.5 deg),
  epsilon = 2 atan(sqrt((z* gamma)^2 + z*/kz z~*(t0)^2) / |^I p*|) (53.9 deg), which leaves 13.6 deg. The
  zero-measure N_A is not excluded. J says nothing about the FOV, so draws are also required to show all 8
  points (the visibility the study scores starts from all points in view).
* ``in_view``: the looser set of starts where all 8 points are seen (which puts the camera above the upper
  face's plane).

Draws: the camera at ``distance_m`` (1.5-7.5 m; the paper's start is 7.4 m away), its direction uniform in C
(J) or in the half-space above the plane (in_view), aimed so that the pyramid's origin lands at a uniform
pixel, rolled uniformly about that ray; redrawn until all 8 points are ``margin_px`` inside the image and
unoccluded (and, for J, the pose is in J). The goal is the scenario's. Trial i's start comes from
default_rng([seed, set, i]) (the same in every condition) and its noise seed is (seed x 100003 + i) mod 2^63.

Referee ``pyramid_checks`` (:func:`trajectory_checks`), scored from the true state: out of image (a point left
the image; ``visibility_violation``); occluded (a point hidden by the solid frustum: vsim's X2 lies behind the
upper face, the paper's points never hide); upper lost (one of the 4 upper points, all the controller needs,
unseen); below plane (camera at or below the upper face's plane, (10)); z <= 0 (9); left cone (^I p left
Theorem 8's cone of half-angle alpha_pi about ^I p*). Success = converged and no point left the image.

The studies: ``scenarios/studies/paper002_pyramid.yaml`` (random starts) and ``paper002_sec4.yaml`` (Sec. 4).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from vsim.controllers.base import ControllerError, resolved_gains
from vsim.math.se3 import Pose, axis_angle_to_matrix, rotation_angle
from vsim.math.two_stage import feature_plane_height, rotation_error
from vsim.run.runner import build_target
from vsim.run.scenario import MAX_SEED, Distance, ordered_range
from vsim.run.sampling import SamplingError
from vsim.sensing.analytic import view_features
from vsim.study.parts import Draw, Params, Referee, Sampler, TrialRef, register_referee, register_sampler, scenario_pose
from vsim.study.spec import StudyError

SETS = ("J", "in_view")


N_PI = np.array([0.0, 0.0, -1.0])  # the feature plane's normal in {I}, towards the camera side


DISTANCE_M = (1.5, 7.5)


MARGIN_PX = 5.0


MAX_DRAWS = 200_000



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
    """epsilon (14) = 2 atan(sqrt((z* gamma)^2 + z*/kz z~*(t0)^2) / |^I p*|). The print has z~*/kz in the second
    term; z*/kz is what Remark 6's bound on V2 gives (V2 = |p - p*|^2 + z* z~^2 / kz), so vsim takes it."""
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


def all_in_view(pose: Pose, camera, target, margin_px: float = MARGIN_PX) -> bool:
    view = view_features(camera, target, pose)
    return bool(view.visible.all()) and float(np.min(camera.border_margin(view.pixels))) >= margin_px


@dataclass(frozen=True)
class StartSampler:
    camera: object
    target: object
    goal: Pose
    cone: Cone
    distance_m: tuple[float, float] = DISTANCE_M
    margin_px: float = MARGIN_PX

    def propose(self, rng: np.random.Generator, set_name: str) -> Pose:
        if set_name == "J":
            direction = direction_in_cap(rng, self.cone.axis, self.cone.half_angle)
        else:
            direction = direction_in_cap(rng, N_PI, math.pi / 2)
        position = rng.uniform(*self.distance_m) * direction
        return aimed_pose(rng, position, self.camera)

    def accepts(self, pose: Pose, set_name: str) -> bool:
        if not all_in_view(pose, self.camera, self.target, self.margin_px):
            return False
        return set_name != "J" or in_set_j(pose, self.goal, self.cone)

    def draw(self, rng: np.random.Generator, set_name: str) -> Pose:
        for _ in range(MAX_DRAWS):
            pose = self.propose(rng, set_name)
            if self.accepts(pose, set_name):
                return pose
        raise SamplingError(f"pyramid_starts: set {set_name}: no start found in {MAX_DRAWS} draws")


def trial_seed(seed: int, index: int) -> int:
    """The noise seed of trial ``index``, a seed for every study seed (mod 2^63: MAX_SEED + 1)."""
    return (seed * 100_003 + index) % (MAX_SEED + 1)


def study_sampler(scenario, distance_m=DISTANCE_M, margin_px: float = MARGIN_PX) -> StartSampler:
    """The start sampler of a Sec. 4 scenario: its camera, target, goal and the cone C of its gains."""
    goal = scenario.goal.target_in_camera.pose()
    cone = cone_c(goal, resolved_gains(scenario.controller))  # the gains as the controller resolves them
    return StartSampler(scenario.sensor_camera(), build_target(scenario), goal, cone, tuple(distance_m), margin_px)


# -- what a run shows ------------------------------------------------------------------------


def trajectory_checks(result) -> dict:
    """The quantities issue 7 asks for, from the recorded true state and the controller's info (the final errors,
    convergence and minimum feature depth are the runner's metrics)."""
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
        **dict(zip(("p_e0_x", "p_e0_y", "p_e0_z"), (initial.d - goal.d).tolist())),
        "theta_e0_deg": math.degrees(rotation_angle(rotation_error(initial, goal))),
        "switch_time_s": float(time_s[switches[0]]) if len(switches) else None,
        "stage_changes": int(np.count_nonzero(np.diff(stage[np.isfinite(stage)]))),
        "min_origin_depth_m": float(np.min(poses[:, 2, 3])),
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



# -- the study's parts ------------------------------------------------------------------------------


@register_sampler
class PyramidStarts(Sampler):
    """Starts in J or in view (the module docstring), to the scenario's goal."""

    name = "pyramid_starts"

    class Params(Params):
        """``set``: J or in_view; ``distance_m``: [low, high] (m, above 0, at most 1000) of the starts' distances;
        ``margin_px`` (0 to 4096): how far inside the image every point must be."""

        set: Literal["J", "in_view"] = "J"
        distance_m: tuple[Distance, Distance] = DISTANCE_M
        margin_px: float = Field(MARGIN_PX, ge=0.0, le=4096.0)

        @model_validator(mode="after")
        def _distances_in_order(self):
            ordered_range("distance_m", self.distance_m)
            return self

    def __init__(self, params, scenario):
        super().__init__(params, scenario)
        if scenario.controller.type != "two_stage_homography" or scenario.goal.target_in_camera is None:
            raise StudyError("sampler pyramid_starts: draws starts for two_stage_homography to a given goal pose")
        camera = scenario.sensor_camera()
        if 2.0 * params.margin_px >= min(camera.width, camera.height):
            raise StudyError(f"sampler.margin_px: {params.margin_px:g} leaves no image to draw in; accepted: under "
                             f"{min(camera.width, camera.height) / 2:g} px for a {camera.width}x{camera.height} image")
        try:
            self.sampler = study_sampler(scenario, params.distance_m, params.margin_px)
        except ControllerError as error:
            raise StudyError(str(error)) from None
        cone = self.sampler.cone
        if params.set == "J" and cone.half_angle <= 0.0:
            raise StudyError(f"controller.gains: the cone C of (14) is empty (alpha_pi - epsilon = "
                             f"{math.degrees(cone.half_angle):.1f} deg): set J holds no start; a smaller gamma, a "
                             f"larger kz or a z_star_initial nearer the goal's depth shrink epsilon")

    def draw(self, trial: TrialRef) -> Draw:
        rng = np.random.default_rng([trial.study_seed, SETS.index(self.params.set), trial.index])
        start = scenario_pose(self.sampler.draw(rng, self.params.set))
        return Draw(start, self.sampler.goal, noise_seed=trial_seed(trial.study_seed, trial.index))


@register_referee
class PyramidChecks(Referee):
    """:func:`trajectory_checks` and :func:`sensing_check` of each run; success = converged, every point in the
    image at every step."""

    name = "pyramid_checks"
    columns = {
        "success": bool, "visibility_violation": bool, "upper_lost": bool, "below_plane": bool,
        "depth_nonpositive": bool, "left_cone": bool, "p_e0_x": float, "p_e0_y": float, "p_e0_z": float,
        "theta_e0_deg": float, "switch_time_s": float, "stage_changes": int, "min_origin_depth_m": float,
        "min_height_m": float, "above_plane": bool, "all_in_image_at_t0": bool, "all_in_image_after_t0": bool,
        "out_of_image_until_s": float, "occluded": bool, "occluded_until_s": float, "upper_always_visible": bool,
        "max_cone_angle_deg": float, "plane_angle_deg": float, "sensing_problem": str,
    }
    report = {"counts": ["success", "visibility_violation", "converged", "occluded", "upper_lost", "below_plane",
                         "depth_nonpositive", "left_cone"],
              "median": ["time_to_converge_s", "final_position_error_m", "final_rotation_error_deg"]}

    @classmethod
    def check(cls, params, scenario) -> None:
        if scenario.controller.type != "two_stage_homography":
            raise StudyError("referee pyramid_checks: scores two_stage_homography runs (it reads their stage)")

    def score(self, world: int, result) -> dict:
        checks = trajectory_checks(result)
        in_image = checks["all_in_image_at_t0"] and checks["all_in_image_after_t0"]
        return {
            **checks,
            "success": bool(result.metrics.converged and in_image),
            "visibility_violation": not in_image,
            "upper_lost": not checks["upper_always_visible"],
            "below_plane": not checks["above_plane"],
            "depth_nonpositive": checks["min_origin_depth_m"] <= 0.0,
            "left_cone": checks["max_cone_angle_deg"] >= checks["plane_angle_deg"],
            "sensing_problem": sensing_check(result, result.scenario),
        }
