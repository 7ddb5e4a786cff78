"""Paper 001's bundled scenarios on the runner and the MuJoCo plant, and the study's sampler and referee."""
import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest

import vsim  # noqa: F401  (before mujoco)
import vsim.controllers.nf_sphere  # noqa: F401  (registers nf_sphere)
from vsim.cli import main
from vsim.math.se3 import Pose, rotation_angle
from vsim.math.sphere_map import SafeSet, camera_map, model_map
from vsim.run.runner import Simulation, build_target, resolve_states, run_scenario, run_simulation
from vsim.run.scenario import apply_overrides, load_scenario, parse_scenario
from vsim.study import sphere
from vsim.study.parts import TrialRef
from vsim.study.spec import conditions, load_study, yaml_text
from vsim.sensing.analytic import view_features
from vsim.sim.scene import CAMERA_BODY

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = sorted((ROOT / "scenarios" / "paper001").glob("*.yaml"))
DAMPED_ROLL = ROOT / "scenarios" / "paper001" / "sphere_roll170_damped.yaml"
RANDOM_SWEEP = ROOT / "scenarios" / "paper001" / "sphere_random_kinematic.yaml"
STUDY = ROOT / "scenarios" / "studies" / "paper001_sphere.yaml"


def safe_set_of(scenario) -> SafeSet:
    gains = scenario.controller.gains
    return SafeSet(gains["theta"], gains["lambda_min"], gains["lambda_max"], gains["epsilon"])


def reach(z) -> float:
    """The largest of |v|, |zeta|, |u|: below 1 exactly when y is inside Y_safe (26)."""
    return max(math.hypot(z[0], z[1]), abs(z[3]), math.hypot(z[4], z[5]))


def run(path, overrides=()):
    scenario = load_scenario(path, list(overrides))
    simulation = Simulation(scenario)
    try:
        (result,) = run_simulation(simulation)
        return simulation, result
    finally:
        simulation.close()


def study_condition(target: str, plant: str = "kinematic", rho_scale: float = 1.0, cli_set=()):
    """The condition of the paper 001 study file for one row (with ``cli_set``, as vsim sweep's --set)."""
    return next(
        c for c in conditions(load_study(STUDY, cli_set=list(cli_set)))
        if (c.columns["target"], c.part, c.scenario.estimate.rho_scale) == (target, plant, rho_scale)
    )


def drawn_trial(condition, index: int):
    """(the trial's scenario, its Draw): the condition's scenario with the draw's own fields (a cloud's geometry)."""
    draw = sphere.SphereSafeSet(sphere.SphereSafeSet.Params(), condition.scenario).draw(TrialRef(index, index, 0))
    data = apply_overrides(copy.deepcopy(condition.data), [f"{k}={yaml_text(v)}" for k, v in draw.overrides.items()])
    return parse_scenario(data), draw


def test_the_bundled_set_is_complete():
    names = {path.name for path in SCENARIOS}
    assert {
        "sphere_roll170_damped.yaml",
        "sphere_roll170_kinematic.yaml",
        "cloud_approximation_kinematic.yaml",
        "cloud_pnp_kinematic.yaml",
        "sphere_random_kinematic.yaml",
    } <= names


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda path: path.stem)
def test_scenario_has_a_description_and_a_safe_cone_inside_the_fov(path):
    scenario = load_scenario(path)
    assert scenario.description.strip()
    assert scenario.controller.type == "nf_sphere"
    safe = safe_set_of(scenario)
    # The sphere's outline lies within theta + asin(lambda_max) of the optical axis (Fig. 2).
    outline_angle = safe.theta + math.asin(safe.lambda_max)
    assert outline_angle < min(scenario.camera.camera().half_fov())


@pytest.mark.parametrize(
    "path", [p for p in SCENARIOS if p != DAMPED_ROLL], ids=lambda path: path.stem
)
def test_bundled_scenario_converges_through_the_runner(path):
    simulation, result = run(path)
    metrics = result.metrics
    assert metrics.converged, metrics.termination
    assert not metrics.features_lost
    assert metrics.final_position_error_m < simulation.scenario.success.position_tol
    assert metrics.final_rotation_error_deg < simulation.scenario.success.rotation_tol_deg
    assert metrics.sim_time_s < simulation.scenario.duration_s  # stopped early, once converged


def test_exact_sphere_170_deg_converges_on_the_damped_mujoco_plant():
    simulation, result = run(DAMPED_ROLL)
    scenario = simulation.scenario
    # The set-up is what it says: 170 deg about the optical axis, a wrench law on the second-order plant,
    # and MuJoCo integrating the camera body with the scenario's mass and inertia.
    turn = simulation.initial_pose.R[0] @ simulation.goal_pose.R[0].T
    assert math.degrees(rotation_angle(turn)) == pytest.approx(170.0, abs=1e-6)
    assert turn[2, 2] == pytest.approx(1.0)  # about e3
    assert simulation.controller.output == "wrench" and simulation.plant.mode == "second_order"
    body = simulation.scene.model.body(CAMERA_BODY).id
    assert simulation.scene.model.body_mass[body] == pytest.approx(scenario.dynamics.mass)
    np.testing.assert_allclose(simulation.scene.model.body_inertia[body], scenario.dynamics.inertia)

    metrics = result.metrics
    assert metrics.termination == "converged"
    assert metrics.final_position_error_m < 0.005
    assert metrics.final_rotation_error_deg < 1.0
    data = result.trajectory.arrays()
    assert data["visible"].all()  # mark and arrow in the image and in front of the horizon, every step
    assert data["unoccluded"].all() and data["in_image"].all()
    assert not metrics.features_lost and not metrics.self_occluded
    assert data["valid"].all() and (data["info_in_domain"] == 1.0).all()
    assert data["info_phi"][-1] < 1e-3 * data["info_phi"][0]
    assert np.abs(data["command"][:, 3:]).max() > 0.0  # it really turned the body by torques


@pytest.mark.parametrize("name", ["sphere_roll170_kinematic", "sphere_roll170_damped"])
def test_a_start_outside_the_safe_set_ends_as_left_safe_set(name):
    """lambda = 0.33 > lambda_max: the law has no command there, and the run says so at its first step (it stood
    still until the time limit)."""
    scenario = load_scenario(ROOT / "scenarios" / "paper001" / f"{name}.yaml", [
        "initial.target_in_camera.position=[0, 0, 0.3]", "initial.target_in_camera.rotation={rpy_deg: [0, 0, 30]}",
    ])
    (result,) = run_simulation(Simulation(scenario))
    assert result.metrics.termination == "left_safe_set" and result.metrics.steps == 1


def test_cli_runs_a_bundled_scenario(tmp_path):
    metrics_path = tmp_path / "m.json"
    scenario = ROOT / "scenarios" / "paper001" / "sphere_roll170_kinematic.yaml"
    assert main(["run", str(scenario), "--metrics", str(metrics_path), "--quiet"]) == 0
    metrics = json.loads(metrics_path.read_text())
    assert metrics["converged"] and not metrics["features_lost"]


def test_random_sweep_scenario_draws_inside_the_safe_set():
    """The schema's sampler with these ranges keeps every start and goal inside Y_safe (26)."""
    scenario = load_scenario(RANDOM_SWEEP)
    safe = safe_set_of(scenario)
    camera, target = scenario.camera.camera(), build_target(scenario)
    for seed in range(200):
        rng = np.random.default_rng(seed)  # the runner's draws: initial first, then goal
        initial = resolve_states(scenario, "initial", camera, target, [rng])[0]
        goal = resolve_states(scenario, "goal", camera, target, [rng])[0]
        for pose in (initial, goal):
            image = camera_map(pose, target.rho)
            assert safe.contains(*image)
            assert view_features(camera, target, pose).visible.all()
        assert reach(model_map(*camera_map(goal, target.rho), safe)) < 0.9


@pytest.mark.parametrize("target, cli_set", [
    ("sphere", ()), ("cloud_approximation", ()), ("cloud_pnp", ()),
    ("cloud_approximation", ("estimate.focal_error=0.2",)),  # old: the sampler read y by the true camera
    ("sphere", ("estimate.focal_error=0.2",)),  # ... and the marked sphere's by it too (the runner's through the estimate)
])
def test_study_draws_visible_trials_inside_the_safe_set(target, cli_set):
    """The study's own sampler, checked with the controller's own reading of the sensor's measurement (the
    sampler reads it so too: with a camera estimate 20% off, the boundary starts it drew by the true camera lay
    outside the controller's Y_safe, or short of its boundary band)."""
    condition = study_condition(target, cli_set=cli_set)
    rolls = []
    for index in range(12):
        scenario, draw = drawn_trial(condition, index)
        simulation = Simulation(scenario, poses=(draw.initial[None], draw.goal[None]))  # the goal check passes
        controller = simulation.controller
        assert controller.rho == pytest.approx(sphere.RHO)
        measurement = simulation.sensor.measure(simulation.worlds.truth(simulation.worlds.all))
        assert measurement.all_visible.all()
        image = controller.image(measurement)
        assert controller.safe.contains(*image).all()
        initial_reach = reach(model_map(*image, controller.safe)[0])
        assert reach(controller.goal_z[0]) <= sphere.INTERIOR_REACH + 1e-6
        kind = draw.columns["kind"]
        if kind == "boundary":
            assert sphere.BOUNDARY_REACH[0] - 1e-6 <= initial_reach <= sphere.BOUNDARY_REACH[1] + 1e-6
        if kind == "roll":
            turn = simulation.initial_pose.R[0] @ simulation.goal_pose.R[0].T
            assert turn[2, 2] == pytest.approx(1.0)  # about the optical axis
            rolls.append(math.degrees(rotation_angle(turn)))
        if target != "sphere":
            assert (draw.columns["cloud_delta_x"], draw.columns["cloud_delta_z"]) == (
                sphere.BAD_CLOUD if index % 10 == 5 else (scenario.target.delta_x, scenario.target.delta_z))
    assert rolls and all(135.0 <= angle <= 180.0 for angle in rolls)


@pytest.mark.slow
def test_study_referee_stops_each_world_where_the_runner_stops_its_trial_alone():
    """A batch of sphere trials (one Simulation, each world its own tolerance, stopped by the study's referee)
    against each trial as its own scenario on the runner (its own tolerance, stopped on convergence)."""
    condition = study_condition("sphere", rho_scale=0.5)
    trials = [drawn_trial(condition, index) for index in range(3)]
    scenario = trials[0][0]
    poses = Pose.stack([draw.initial for _, draw in trials]), Pose.stack([draw.goal for _, draw in trials])
    simulation = Simulation(scenario, seeds=[0, 1, 2], poses=poses)
    referee = sphere.SphereReferee(sphere.SphereReferee.Params(), simulation, [draw for _, draw in trials])
    try:
        batched = run_simulation(simulation)
    finally:
        simulation.close()
    tolerances = referee.position_tol
    for world, ((_, draw), result) in enumerate(zip(trials, batched)):
        alone_scenario = parse_scenario(apply_overrides(copy.deepcopy(condition.data), [
            f"success.position_tol={float(tolerances[world])!r}", "termination.stop_on_convergence=true", f"seed={world}"]))
        alone_simulation = Simulation(alone_scenario, poses=(draw.initial[None], draw.goal[None]))
        try:
            (alone,) = run_simulation(alone_simulation)
        finally:
            alone_simulation.close()
        assert result.metrics.termination == "stopped_by_referee"  # the referee's stop, not the law's exit from Y_safe
        outcome = referee.referee.outcome(world, result.metrics.termination)
        assert outcome.converged == alone.metrics.converged and outcome.termination == alone.metrics.termination
        assert outcome.time_to_converge_s == alone.metrics.time_to_converge_s
        assert result.metrics.steps == alone.metrics.steps
        assert result.metrics.final_position_error_m == pytest.approx(alone.metrics.final_position_error_m, abs=1e-9)
        record = referee.score(world, result)
        assert record["success"] and record["outcome"] == "converged" and record["other"] is None
    assert max(tolerances) > 1.2 * min(tolerances)  # the worlds' tolerances differ


def test_the_study_refuses_a_scenario_that_stops_on_convergence(tmp_path):
    from vsim.study.engine import prepare
    from vsim.study.spec import StudyError

    study = load_study(STUDY, cli_set=["termination.stop_on_convergence=true"], trials=1)
    with pytest.raises(StudyError, match="stop_on_convergence: false"):
        prepare(study, tmp_path / "never")
    assert not (tmp_path / "never").exists()


def test_rendered_sensor_measures_the_study_poses_of_a_near_sphere():
    """Every drawn start and goal with lambda >= 0.1 and the mark off the limb (|v| <= 0.9) is measured
    from the image: the sphere's thin bars need the detector's full-resolution pass."""
    from vsim.math.se3 import so3_log
    from vsim.sensing.rendered import RenderedSensor

    condition = study_condition("sphere")
    scenario, first = drawn_trial(condition, 0)
    simulation = Simulation(scenario, poses=(first.initial[None], first.goal[None]))
    sensor = RenderedSensor(simulation.worlds, simulation.estimate.camera, simulation.target)
    checked = 0
    try:
        for index in range(20):
            _, draw = drawn_trial(condition, index)
            for which in ("initial", "goal"):
                pose = getattr(draw, which)[None]
                Q, radius, centre = (value[0] for value in camera_map(pose, sphere.RHO))
                z = model_map(Q, radius, centre, simulation.controller.safe)
                if radius < 0.1 or math.hypot(z[0], z[1]) > 0.9:
                    continue
                simulation.worlds.reset(pose)
                seen = sensor.measure(simulation.worlds.truth(simulation.worlds.all)).sphere
                assert seen.measured[0], f"trial {index} {which}: the rendered sensor measured no y"
                assert seen.radius[0] == pytest.approx(radius, rel=0.01)
                assert np.degrees(np.linalg.norm(so3_log(seen.Q[0] @ Q.T))) < 2.0
                assert np.degrees(np.arccos(min(1.0, float(np.dot(seen.centre[0], centre))))) < 0.1
                checked += 1
    finally:
        sensor.close()
        simulation.close()
    assert checked >= 15


def test_analytic_sphere_features_are_read_through_the_camera_estimate():
    from vsim.camera import Camera
    from vsim.math.se3 import Pose, rot_x
    from vsim.math.sphere_map import camera_map
    from vsim.math.sphere_map import SphereImage
    from vsim.vision.sphere_fit import sphere_through_estimate
    from vsim.targets import MarkedSphere

    camera = Camera.from_fovy(640, 480, np.deg2rad(70.0))
    target = MarkedSphere()
    pose = Pose(rot_x(0.3)[None], np.array([[0.05, -0.03, 0.6]]))
    Q, radius, centre = camera_map(pose, target.radius)
    pixels = camera.project(pose.apply(target.points))
    exact = sphere_through_estimate(SphereImage(Q, radius, centre), pixels, camera, camera)
    assert np.allclose(exact.Q, Q, atol=1e-9) and np.allclose(exact.radius, radius, rtol=1e-9)
    assert np.allclose(exact.centre, centre, atol=1e-9)
    longer = camera.with_relative_error(focal=0.25)
    seen = sphere_through_estimate(SphereImage(Q, radius, centre), pixels, camera, longer)
    assert seen.radius[0] < 0.9 * radius[0]  # a longer assumed focal length shrinks every angle
    assert np.linalg.norm(seen.centre[0, :2]) < np.linalg.norm(centre[0, :2])


def test_a_study_trial_with_its_referee_replays_with_a_video(tmp_path):
    """Old: the referee's own goal pose hid the controller's goal measurement, which the video draws: a traceback."""
    from vsim.cli import main

    study = Path(__file__).resolve().parent.parent / "scenarios" / "studies" / "paper001_sphere.yaml"
    video = tmp_path / "t.mp4"
    argv = ["trial", str(study), "kinematic/nf_kinematic/sphere/estimate.rho_scale=1.0", "0", "--set", "duration_s=0.2"]
    assert main([*argv, "--video", str(video), "--quiet"]) == 0 and video.stat().st_size > 0


def test_a_study_trial_prints_its_referees_verdict(capsys):
    """vsim trial prints the referee's columns after the run's metrics: the sphere referee ends a run at its own
    tolerance (success, outcome converged) where the metrics, at the scenario's 5 mm, read NOT converged, which was
    all the trial said (and then, above the referee's verdict, its headline; now it says the referee stopped it,
    with no time to converge: the runner's tolerance is not the trial's)."""
    from vsim.cli import main

    study = Path(__file__).resolve().parent.parent / "scenarios" / "studies" / "paper001_sphere.yaml"
    assert main(["trial", str(study), "kinematic/nf_kinematic/cloud_approximation/estimate.rho_scale=1.0", "1"]) == 0
    out = capsys.readouterr().out
    assert "NOT converged" not in out and ": stopped by its study's referee (its columns say why)\n" in out
    assert "  time to converge         -\n" in out
    verdict = out.split("referee sphere_safe_set:\n")[1]
    assert "  success                  True\n" in verdict and "  outcome                  converged\n" in verdict


def test_a_sphere_start_in_view_is_accepted_without_require_all_visible():
    """MIN_VISIBLE (4) features were wanted of the marked sphere's two: a start in full view was refused as 'too few
    features are in view (features  )'."""
    scenario = load_scenario(ROOT / "scenarios" / "env_sphere.yaml", [
        "initial={target_in_camera: {position: [0, 0, 0.8]}, require_all_visible: false}",
        "goal={target_in_camera: {position: [0, 0, 0.7]}}", "duration_s=0.1",
    ])
    (result,) = run_simulation(Simulation(scenario))
    assert result.metrics.steps >= 1


def test_the_sphere_studys_safe_set_is_the_controllers_own():
    """The study's safe set takes the controller's gains with its defaults (a scenario giving only law and K was a
    KeyError 'theta'), and gains that make none are a StudyError naming them (a ValueError traceback)."""
    from vsim.controllers.nf_sphere import NFSphere
    from vsim.run.scenario import load_scenario
    from vsim.study.sphere import safe_set
    from vsim.study.spec import StudyError

    path = ROOT / "scenarios" / "paper001" / "sphere_roll170_kinematic.yaml"
    scenario = load_scenario(path)
    bare = scenario.controller.model_copy(update={"gains": {"law": "kinematic", "K": 2.0}})
    defaults = NFSphere.default_gains
    assert safe_set(bare) == safe_set(scenario.controller.model_copy(update={"gains": dict(defaults)}))
    assert safe_set(bare).lambda_max == defaults["lambda_max"]
    with pytest.raises(StudyError, match=r"controller.gains.epsilon: the safe set needs 0 < epsilon < lambda_min"):
        safe_set(load_scenario(path, ["controller.gains.lambda_min=0.00002"]).controller)
    with pytest.raises(StudyError, match=r"^controller.gains.theta: 14.3 rad; the safe set's cone needs 0 < theta < pi/2"):
        safe_set(load_scenario(path, ["controller.gains.theta=14.3"]).controller)  # old: "controller.gains: safe set: ..."


def test_a_study_trial_saved_holds_its_own_start_and_goal(tmp_path):
    """Old: vsim trial --trajectory saved the base scenario's start and goal beside a trajectory from the sampler's
    draw; run again from the file, the run was another one."""
    from vsim.cli import main
    from vsim.run.saved_run import load_run

    study = Path(__file__).resolve().parent.parent / "scenarios" / "studies" / "paper001_sphere.yaml"
    saved = tmp_path / "t.npz"
    argv = ["trial", str(study), "kinematic/nf_kinematic/sphere/estimate.rho_scale=1.0", "2", "--set", "duration_s=0.3"]
    assert main([*argv, "--trajectory", str(saved), "--quiet"]) == 0
    run = load_run(saved)
    (again,) = run_scenario(run.scenario, seeds=[run.seed])
    np.testing.assert_allclose(again.trajectory.target_in_camera, run.trajectory.target_in_camera, atol=1e-12)
    assert np.allclose(run.scenario.goal.target_in_camera.pose().matrix(), again.goal_pose.matrix(), atol=1e-12)
