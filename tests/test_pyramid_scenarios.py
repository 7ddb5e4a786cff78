"""Paper 002's Sec. 4 scenarios (scenarios/paper002) on vsim's runner, and the study's set J, sampler and checks."""
import math
from pathlib import Path

import numpy as np
import pytest

import vsim  # noqa: F401  (before mujoco)
import vsim.controllers.two_stage_homography  # noqa: F401  (registers two_stage_homography)
from vsim.math import two_stage as ts
from vsim.math.se3 import Pose, rotation_angle
from vsim.run.runner import Simulation, run_scenario
from vsim.run.scenario import load_scenario
from vsim.study import pyramid as study
from vsim.study.plan import make_plan
from vsim.study.spec import load_study
from vsim.study.worker import run_batch
from vsim.sensing.analytic import view_features

ROOT = Path(__file__).resolve().parent.parent
SEC4 = ROOT / "scenarios" / "paper002" / "cunha2011_sec4.yaml"
IDEAL = ROOT / "scenarios" / "paper002" / "cunha2011_sec4_ideal.yaml"
RENDERED = ROOT / "scenarios" / "paper002" / "cunha2011_sec4_rendered.yaml"
STOP_ONCE_CONVERGED = ["termination.stop_on_convergence=true"]
STUDY = ROOT / "scenarios" / "studies" / "paper002_pyramid.yaml"


def run(scenario):
    (result,) = run_scenario(scenario)
    return result


def camera_positions(data) -> np.ndarray:
    """^I p = -R^T d per step: the camera in the target frame, whose z < 0 side is the camera side."""
    poses = data["target_in_camera"]
    return -np.einsum("kji,kj->ki", poses[:, :3, :3], poses[:, :3, 3])


@pytest.mark.parametrize("path", [SEC4, IDEAL], ids=["sec4", "ideal"])
def test_scenarios_hold_the_papers_sec4_setup(path):
    scenario = load_scenario(path)
    assert scenario.description.strip()
    assert scenario.target.model_dump(exclude={"type"}) == ts.PAPER_SEC4_TARGET
    gains = scenario.controller.gains
    assert scenario.controller.type == "two_stage_homography"
    assert {k: gains[k] for k in ts.PAPER_SEC4_GAINS} == ts.PAPER_SEC4_GAINS
    assert gains["gamma"] == 0.1
    camera = scenario.camera.camera()
    assert (camera.width, camera.height, camera.cx, camera.cy) == (640, 480, 320.0, 240.0)
    assert camera.fx == pytest.approx(8.0 / 0.011) and camera.fy == pytest.approx(8.0 / 0.01)
    initial, goal = ts.paper_sec4_poses()
    for state, pose in ((scenario.initial, initial), (scenario.goal, goal)):
        written = state.target_in_camera.pose()
        assert np.allclose(written.R, pose.R, atol=1e-12) and np.allclose(written.d, pose.d, atol=1e-12)
    assert np.allclose(study.camera_in_target(scenario.initial.target_in_camera.pose()), [-4.5, 4.5, -3.8])
    assert scenario.sensing.mode == "analytic" and scenario.sensing.rate_hz == 10.0
    assert scenario.dynamics.mode == "kinematic"


def test_noise_and_calibration_error_only_in_the_sec4_scenario():
    noisy, ideal = load_scenario(SEC4), load_scenario(IDEAL)
    assert (noisy.estimate.focal_error, noisy.sensing.noise_px) == (0.25, 3.0)
    assert (ideal.estimate.focal_error, ideal.sensing.noise_px) == (0.0, 0.0)
    assert (ideal.success.position_tol, ideal.success.rotation_tol_deg) == (0.001, 0.1)
    # Above the ~1 cm / ~3 deg noise floor the description states.
    assert noisy.success.position_tol >= 0.02 and noisy.success.rotation_tol_deg >= 4.0


def check_sec4_run(data, switch_window=(5.0, 15.0)):
    """Above the feature plane, z > 0, the upper face always seen, all 8 in the image after t0,
    one switch from stage 1 to stage 2."""
    assert np.all(camera_positions(data)[:, 2] < 0.0)
    assert np.all(data["target_in_camera"][:, 2, 3] > 0.5)
    assert data["visible"][:, :4].all()
    assert not data["in_image"][0].all()  # the paper's start: x2_0 just outside the image
    assert data["in_image"][1:].all()
    stage = data["info_stage"]
    assert stage[0] == 1.0 and stage[-1] == 2.0
    assert np.count_nonzero(np.diff(stage)) == 1
    switch = data["time"][np.argmax(stage == 2.0)]
    assert switch_window[0] < switch < switch_window[1]


def test_ideal_sec4_converges_to_the_goal():
    result = run(load_scenario(IDEAL, STOP_ONCE_CONVERGED))
    metrics = result.metrics
    assert metrics.converged and metrics.termination == "converged"
    assert metrics.final_position_error_m < 1e-3 and metrics.final_rotation_error_deg < 0.1
    data = result.trajectory.arrays()
    start = Pose.from_matrix(data["target_in_camera"][0])
    assert math.degrees(rotation_angle(ts.rotation_error(start, result.goal_pose))) == pytest.approx(159.5, abs=0.1)
    check_sec4_run(data)


def test_noisy_sec4_converges_within_its_tolerance():
    scenario = load_scenario(SEC4, STOP_ONCE_CONVERGED)
    result = run(scenario)
    data = result.trajectory.arrays()
    gap = data["measured_pixels"][0] - data["true_pixels"][0]
    seen = np.isfinite(gap[:, 0])
    assert 1.0 < np.sqrt(np.mean(gap[seen] ** 2)) < 6.0, "the measurements must carry sensing.noise_px = 3"
    frame = np.floor(data["time"] * scenario.sensing.rate_hz + 1e-6)
    same_frame = frame[1:] == frame[:-1]
    held = [np.array_equal(a, b, equal_nan=True) for a, b in zip(data["measured_pixels"][1:], data["measured_pixels"][:-1])]
    assert np.array_equal(np.array(held), same_frame), "frames must come at 10 per second and be held between"
    metrics = result.metrics
    assert metrics.converged
    assert metrics.final_position_error_m < scenario.success.position_tol
    assert metrics.final_rotation_error_deg < scenario.success.rotation_tol_deg
    check_sec4_run(data)


# --- the set J (11)-(14) and the study's draws --------------------------------------------------


def test_set_j_cone_of_sec4():
    scenario = load_scenario(IDEAL)
    initial, goal = ts.paper_sec4_poses()
    camera_at_goal = -goal.R.T @ goal.d
    elevation = math.asin(-camera_at_goal[2] / np.linalg.norm(camera_at_goal))
    assert study.plane_angle(goal) == pytest.approx(elevation)
    gains = dict(scenario.controller.gains)
    radius = math.hypot(0.1, 0.5)  # sqrt((z* gamma)^2 + z*/kz z~*^2), z* = 1, z~* = 0.5
    assert study.cone_reduction(goal, gains) == pytest.approx(2 * math.atan(radius / np.linalg.norm(camera_at_goal)))
    cone = study.cone_c(goal, gains)
    assert math.degrees(cone.half_angle) == pytest.approx(13.6, abs=0.1)
    assert study.in_set_j(goal, goal, cone)
    # Sec. 4's start lies ~37 deg off ^I p*: outside J for z_hat*(t0) = 1.5, inside for an exact z_hat*(t0).
    assert not study.in_set_j(initial, goal, cone)
    assert study.in_set_j(initial, goal, study.cone_c(goal, {**gains, "z_star_initial": 1.0}))


def test_study_draws_starts_in_j_and_in_view():
    sampler = study.study_sampler(load_scenario(IDEAL))
    rng = np.random.default_rng(3)
    for set_name in study.SETS:
        angles = []
        for _ in range(15):
            pose = sampler.draw(rng, set_name)
            view = view_features(sampler.camera, sampler.target, pose)
            assert view.visible.all()
            assert study.camera_in_target(pose)[2] < 0.0
            if set_name == "J":
                assert study.in_set_j(pose, sampler.goal, sampler.cone)
            angles.append(sampler.cone.angle(study.camera_in_target(pose)))
        assert max(angles) > (0.5 * sampler.cone.half_angle if set_name == "J" else sampler.cone.half_angle)


def test_aimed_pose_puts_the_camera_where_asked():
    sampler = study.study_sampler(load_scenario(IDEAL))
    rng = np.random.default_rng(4)
    for _ in range(10):
        position = rng.uniform(1.5, 5.0) * study.direction_in_cap(rng, study.N_PI, math.pi / 2)
        pose = study.aimed_pose(rng, position, sampler.camera)
        assert np.allclose(study.camera_in_target(pose), position)
        assert np.allclose(pose.R @ pose.R.T, np.eye(3)) and np.linalg.det(pose.R) == pytest.approx(1.0)
        pixel = sampler.camera.project(pose.d[None])[0]
        assert 0.0 <= pixel[0] <= sampler.camera.width and 0.0 <= pixel[1] <= sampler.camera.height


@pytest.fixture(scope="module")
def noisy_batch() -> tuple[list[dict], list[dict]]:
    """The study file's first two noisy in_view trials as one batch (one Simulation), and each alone."""
    plan = make_plan(load_study(STUDY, trials=2), only=["noisy/in_view"])
    (batch,) = plan.batches(plan.trials, workers=1)
    return run_batch(batch), [row for alone in batch.split(attempt=0) for row in run_batch(alone)]


def test_study_trials_are_scored_alike_in_a_batch_and_alone(noisy_batch):
    """Two noisy trials as one Simulation (each world its own start and noise seed), and each alone."""
    batch, alone = noisy_batch
    for record in batch:
        assert record["status"] == "ok", record.get("error")
        assert record["all_in_image_at_t0"] and record["sensing_problem"] is None
        assert record["success"] == (record["converged"] and record["all_in_image_after_t0"])
    assert batch[0]["initial_x"] != batch[1]["initial_x"]
    for together, single in zip(batch, alone):
        assert single["initial_x"] == together["initial_x"] and single["steps"] == together["steps"]
        assert single["final_position_error_m"] == pytest.approx(together["final_position_error_m"], abs=1e-9)
        assert single["converged"] == together["converged"] and single["switch_time_s"] == together["switch_time_s"]


# --- the rendered pipeline at the paper's range ---------------------------------------------


@pytest.mark.parametrize("where", ["start", "goal"])
def test_rendered_sensor_sees_the_upper_face_at_the_papers_start_and_goal(where):
    """At t0, 6.7 m away, the upper face is 78 px across on the rendered scenario's 1920x1440 sensor (its
    tags 30 px); at the goal two of X2's tags are out of the image. The controller needs the upper 4,
    and X2's points in view to choose the homography's decomposition."""
    scenario = load_scenario(RENDERED, ["sensing.noise_px=0"])
    simulation = Simulation(scenario)
    try:
        pose = simulation.initial_pose if where == "start" else simulation.goal_pose
        simulation.worlds.reset(pose)
        measurement = simulation.sensor.sensor.measure(simulation.worlds.truth(simulation.worlds.all))
    finally:
        simulation.close()
    truth = view_features(simulation.camera, simulation.target, pose)
    seen = measurement.visible[0]
    assert seen[:4].all(), seen
    assert not (seen & ~truth.visible[0]).any()
    error = np.linalg.norm(measurement.pixels[0] - truth.pixels[0], axis=1)[seen]
    assert error.max() < 1.0, error
    if where == "goal":
        assert seen[4:].sum() >= 2


# --- the study's checks of a run ---------------------------------------------------------------


def test_the_checks_of_a_short_sec4_run():
    """2 s of the ideal Sec. 4 run, scored by the study's referee: still in stage 1, above the plane, the start's
    x2_0 outside the image."""
    result = run(load_scenario(IDEAL, ["duration_s=2"]))
    checks = study.PyramidChecks(study.PyramidChecks.Params(), None, []).score(0, result)
    assert set(checks) == set(study.PyramidChecks.columns)
    assert checks["switch_time_s"] is None and not result.metrics.converged and not checks["success"]
    assert checks["min_origin_depth_m"] == pytest.approx(float(result.trajectory.target_in_camera[:, 2, 3].min()))
    assert checks["above_plane"] and not checks["below_plane"]
    assert checks["all_in_image_after_t0"] and not checks["all_in_image_at_t0"] and checks["visibility_violation"]
    assert checks["sensing_problem"] is None



def test_the_pyramid_study_refuses_settings_without_starts_at_once():
    """gamma 0.5 empties the cone C of (14) (set J holds no start) and margin_px 300 leaves no image to draw in: each
    a StudyError naming the field, before any draw (they searched 200,000 draws for 40-55 s first); the gains are
    the controller's own, defaults in (a scenario leaving gamma, kz or z_star_initial out was a KeyError); the
    pyramid referee scores two_stage_homography runs only, the face's guard a face."""
    from vsim.study.face import FaceGuard
    from vsim.study.spec import StudyError

    scenario = load_scenario(IDEAL)
    narrow = load_scenario(IDEAL, ["controller.gains.gamma=0.5"])
    with pytest.raises(StudyError, match=r"controller.gains: the cone C of \(14\) is empty"):
        study.PyramidStarts(study.PyramidStarts.Params(set="J"), narrow)
    study.PyramidStarts(study.PyramidStarts.Params(set="in_view"), narrow)  # in view of the image: no cone needed
    with pytest.raises(StudyError, match="sampler.margin_px: 300 leaves no image"):
        study.PyramidStarts(study.PyramidStarts.Params(margin_px=300.0), scenario)
    bare = scenario.model_copy(update={"controller": scenario.controller.model_copy(update={"gains": {}})})
    assert study.PyramidStarts(study.PyramidStarts.Params(), bare).sampler.cone.half_angle > 0.0
    sphere = load_scenario(ROOT / "scenarios" / "paper001" / "sphere_roll170_kinematic.yaml")
    with pytest.raises(StudyError, match="pyramid_checks: scores two_stage_homography"):
        study.PyramidChecks.check(study.PyramidChecks.Params(), sphere)
    with pytest.raises(StudyError, match="face_guard: scores runs on a polyhedron_face"):
        FaceGuard.check(FaceGuard.Params(), scenario)
