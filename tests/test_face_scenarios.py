"""Paper 000's bundled cases (Figs. 2 and 5), the classical IBVS rotation failure, and the face study's parts.

Every run goes through the scenario loader and the runner, as ``vsim run`` does;
durations are shortened (``--set duration_s=...``) where the outcome is already
clear by then.
"""
import json
from pathlib import Path

import numpy as np
import pytest
import vsim  # noqa: F401  (before mujoco)
from vsim.cli import main
from vsim.controllers.base import Command
from vsim.math.face_chart import FaceChart
from vsim.math.se3 import Pose
from vsim.run.runner import Simulation, build_target, run_scenario, run_simulation
from vsim.run.sensors import build_sensor
from vsim.run.scenario import load_scenario
from vsim.study import face
from vsim.study.engine import execute, prepare
from vsim.study.spec import load_study as load_study_file
from vsim.vision.pnp import estimate_pose

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper000"
CLASSICAL = ROOT / "scenarios" / "classical"
FIG2_NF = PAPER / "fig2a_nf.yaml"
FIG2_NF_DAMPED = PAPER / "fig2a_nf_damped.yaml"
FIG2_IMAGE = PAPER / "fig2b_image_potential.yaml"
FIG2_OBSTACLE = PAPER / "fig2c_obstacle_potential.yaml"
FIG2_OBSTACLE_NF = PAPER / "fig2c_nf.yaml"
FIG5_IMAGE = PAPER / "fig5_image_potential.yaml"
FIG5_NF = PAPER / "fig5_nf.yaml"
STILL_SPEED = 1e-3  # m/s, |v| + rho |w|: the study's stall threshold


def run(path, *overrides):
    scenario = load_scenario(path, list(overrides))
    (result,) = run_scenario(scenario)
    return result, result.trajectory.arrays()


def load_study():
    return face


def rows():
    return face.study_rows()


def chart_of(path) -> FaceChart:
    scenario = load_scenario(path)
    return FaceChart.for_camera(scenario.camera.camera(), build_target(scenario).rho)


def speed(twist: np.ndarray, rho: float = 0.1) -> np.ndarray:
    return np.linalg.norm(twist[:, :3], axis=1) + rho * np.linalg.norm(twist[:, 3:], axis=1)


def assert_nf_converged_in_view(result, data):
    metrics = result.metrics
    assert metrics.termination == "converged"
    assert data["visible"].all() and data["in_image"].all() and data["unoccluded"].all()
    assert not metrics.features_lost and not metrics.self_occluded and metrics.min_fov_margin_px > 0.0
    assert (data["info_in_domain"] == 1.0).all()  # the pose never left V'


def same_start_and_goal(first, second):
    a, b = load_scenario(first), load_scenario(second)
    assert a.initial == b.initial and a.goal == b.goal
    return a


@pytest.mark.parametrize(
    "path", sorted(PAPER.glob("*.yaml")) + sorted(CLASSICAL.glob("*.yaml")), ids=lambda p: p.stem
)
def test_bundled_face_scenarios_describe_themselves_and_start_inside_v_prime(path):
    scenario = load_scenario(path)
    assert len(scenario.description) > 80  # says what the case is
    assert scenario.target.type == "polyhedron_face"
    if path.parent == PAPER:
        chart = chart_of(path)
        for state in (scenario.initial, scenario.goal):
            pose = state.target_in_camera.pose()
            assert chart.in_domain(chart.to_coords(pose)) and chart.facing(pose)


@pytest.mark.slow
def test_fig2_nf_kinematic_and_damped_converge_with_every_feature_in_view():
    same_start_and_goal(FIG2_NF, FIG2_IMAGE)
    same_start_and_goal(FIG2_NF, FIG2_NF_DAMPED)
    for path in (FIG2_NF, FIG2_NF_DAMPED):
        result, data = run(path)
        assert_nf_converged_in_view(result, data)
    assert result.trajectory.command_kind == "wrench"  # the damped law drove the second-order body


class BlindFrames:
    """The scenario's sensor with no feature seen in the frames taken at ``times`` (s): a detector that found no tag."""

    def __init__(self, simulation, times):
        self.sensor, self.times = build_sensor(simulation), np.asarray(times)

    def __getattr__(self, name):
        return getattr(self.sensor, name)

    def measure(self, truth):
        measurement = self.sensor.measure(truth)
        blind = np.isclose(measurement.time[:, None], self.times).any(axis=1)
        visible = measurement.visible & ~blind[:, None]
        return measurement.replace(visible=visible, pixels=np.where(visible[..., None], measurement.pixels, np.nan))


def test_an_nf_run_goes_on_through_frames_without_a_pose():
    """No tag found for three frames: the NF commands zero (no pose, not known to be outside V') and acts again."""
    scenario = load_scenario(FIG2_NF, ["sensing.provide_pose=false", "duration_s=12"])
    blind = [0.05, 0.06, 0.07]
    simulation = Simulation(scenario, sensor_factory=lambda sim: BlindFrames(sim, blind))
    (result,) = run_simulation(simulation)
    data = result.trajectory.arrays()
    frames = np.isin(np.round(data["time"], 6), blind)
    assert frames.sum() == 3 and not data["valid"][frames].any() and np.all(data["command"][frames] == 0.0)
    assert np.isnan(data["info_in_domain"][frames]).all() and (data["info_in_domain"][~frames] == 1.0).all()
    assert data["valid"][~frames].all() and result.metrics.termination == "converged"


def test_fig2b_image_potential_self_occludes():
    result, data = run(FIG2_IMAGE, "duration_s=3")  # occluded after 0.5 s
    unoccluded = data["unoccluded"].all(axis=1)
    assert not unoccluded.all()  # the face turned away from the pinhole: T . r3 <= 0
    assert unoccluded[0] and not result.metrics.converged
    facing = data["info_facing"]
    assert facing[0] == 1.0 and (facing == 0.0).any()  # the law's own pose estimate saw it too


def test_fig2c_obstacle_potential_stops_in_a_local_minimum_where_the_nf_converges():
    """Under the study's guard (its stop and classes; the scenario caps the twist at 0.5 m/s, a time
    reparametrization of the kinematic flow: without it the 10 ms explicit step of (10)'s steep gradient diverges)."""
    study = load_study()
    same_start_and_goal(FIG2_OBSTACLE, FIG2_OBSTACLE_NF)
    [(result, guard)] = study.run_guarded(load_scenario(FIG2_OBSTACLE))
    classes = study.classify(result, guard, chart_of(FIG2_OBSTACLE))
    assert guard.reason == "still" and classes["stalled"] and not classes["converged"]
    assert classes["at_twin"]  # at the goal's flipped-tilt twin
    assert not (classes["left_fov"] or classes["self_occluded"] or classes["hit_camera"] or classes["blew_up"])
    assert result.trajectory.arrays()["visible"].all()
    assert classes["final_rotation_error_deg"] > 30.0
    assert_nf_converged_in_view(*run(FIG2_OBSTACLE_NF))


def test_speed_limit_scales_a_fast_twist_down_to_it_along_its_own_direction():
    fast, slow = np.array([0.3, -0.4, 0.0, 2.0, 0.0, 0.0]), np.array([0.01, 0.0, 0.0, 0.0, 0.1, 0.0])  # 0.7, 0.02 m/s
    twist = Command.of("twist", np.array([fast, slow, [np.nan] * 6]), np.array([True, True, True]), k=[1.0, 1.0, 1.0])
    limited = twist.speed_limited(0.5, 0.1)
    assert np.allclose(limited.value[0], fast * 0.5 / 0.7) and np.array_equal(limited.value[1], slow)
    assert np.isnan(limited.value[2]).all()  # a command MuJoCo will refuse stays refused
    assert np.allclose(limited.info["command_speed"][:2], [0.7, 0.02]) and limited.info["k"].tolist() == [1.0] * 3
    assert limited.info["speed_limited"].tolist() == [1.0, 0.0, 0.0]
    wrench = Command.of("wrench", np.array([fast]), np.array([True]))
    assert wrench.speed_limited(0.5, 0.1) is wrench and twist.speed_limited(None, 0.1) is twist


def test_fig2c_as_vsim_run_runs_it_stays_in_view_and_stops_57_deg_from_the_goal_and_diverges_without_its_cap():
    """The scenario's own speed cap (controller.max_speed 0.5 m/s) is what lets (10)'s explicit steps follow its
    flow: capped, it ends in view about 57 deg from the goal; uncapped, its first step jumps past the camera."""
    result, data = run(FIG2_OBSTACLE)
    assert result.metrics.termination == "time_limit" and data["visible"].all()
    assert 50.0 < result.metrics.final_rotation_error_deg < 65.0
    assert speed(data["command"]).max() <= 0.5 + 1e-12 and data["info_speed_limited"].any()
    assert np.allclose(np.minimum(data["info_command_speed"], 0.5), speed(data["command"]))
    uncapped, _ = run(FIG2_OBSTACLE, "controller.max_speed=null")
    assert uncapped.metrics.termination == "diverged" and uncapped.metrics.steps <= 3


def test_fig5_image_potential_leaves_the_fov_from_a_close_start_where_the_nf_converges():
    """Under the study's guard, the twist capped by the scenario as for (10): (9) drives the face centre through
    the cone apex."""
    study = load_study()
    scenario = same_start_and_goal(FIG5_IMAGE, FIG5_NF)
    chart = chart_of(FIG5_IMAGE)
    start = chart.to_coords(scenario.initial.target_in_camera.pose())
    assert start[0] < 0.05 and scenario.initial.target_in_camera.pose().d[2] < 0.3  # very close
    [(result, guard)] = study.run_guarded(load_scenario(FIG5_IMAGE, ["duration_s=0.3"]))  # out after 0.05 s
    classes = study.classify(result, guard, chart)
    data = result.trajectory.arrays()
    assert data["in_image"].all(axis=1)[0] and classes["left_fov"] and not classes["converged"]
    assert not (classes["blew_up"] or classes["hit_camera"])  # a gradual exit, 5 mm a step at most
    q1 = [chart.to_coords(Pose.from_matrix(pose))[0] for pose in data["target_in_camera"]]
    assert min(q1) < 0.25 * start[0]  # through the apex
    assert result.metrics.min_fov_margin_px < -5.0
    nf_result, nf_data = run(FIG5_NF, "duration_s=5")
    assert_nf_converged_in_view(nf_result, nf_data)


def test_study_guard_treats_each_world_of_a_batch_as_the_world_alone():
    """A row's pairs as one Simulation of many worlds: the batched guard caps, stops and scores each world as
    it does that pair in a Simulation of its own (a stall, a loss of markers, a clean run, camera hits)."""
    study = load_study()
    scenarios = rows()
    view = study.chart_of(scenarios["IBVS"])
    for row, indices, expected in (
        ("IBVS", (3, 13, 16), (
            {"stalled": True, "termination": "stopped_by_referee", "guard": "still"},  # IBVS has no safe set to leave
            {"other": "lost markers"}, {"success": True, "termination": "converged"},
        )),
        ("(10) obstacle", (2, 16), ({"other": "camera hit", "termination": "stopped_by_referee", "guard": "hit"},) * 2),
    ):
        pairs = [study.draw_pair(*view, index, 0)[:2] for index in indices]
        batched = study.classify_pairs(scenarios[row], pairs)
        for pair, classes, outcome in zip(pairs, batched, expected):
            (alone,) = study.classify_pairs(scenarios[row], [pair])
            for key in (*study.COUNTED, "other", "termination", "guard", "capped_steps", "sim_time_s"):
                assert classes[key] == alone[key], (row, key)
            assert classes["final_position_error_m"] == pytest.approx(alone["final_position_error_m"], abs=1e-9)
            assert {key: classes[key] for key in outcome} == outcome
        assert batched[0]["capped_steps"] > 0  # the cap acted


def test_at_twin_counts_stalls_only_not_slow_runs_near_the_goal():
    """(9) on study pair 6 is still creeping toward the goal at the time limit (1.3 mm, 7.4 deg off): near a goal
    of small tilt the twin lies within TWIN_TOL too, but a slow run is no stall at the twin."""
    study = load_study()
    scenario = rows()["(9) image"]
    pair = study.draw_pair(*study.chart_of(scenario), 6, 0)[:2]
    (classes,) = study.classify_pairs(scenario, [pair])
    assert not classes["converged"] and classes["other"] == "slow" and not classes["stalled"]
    position, rotation_deg = classes["twin_distance"]
    assert position < study.TWIN_TOL[0] and rotation_deg < study.TWIN_TOL[1]  # within the twin's tolerance
    assert not classes["at_twin"]


def test_damped_nf_period_keeps_the_goal_stable_where_5_ms_does_not():
    """Study pair 149 (the stiffest goal, near the cone apex): the held wrench destabilises it at 5 ms."""
    study = load_study()
    scenario = rows()["NF damped"]
    period = scenario.dynamics.dt * scenario.dynamics.control_period_steps
    goal = study.draw_pair(*study.chart_of(scenario), 149, 0)[1]
    assert study.held_wrench_radius(goal, 0.005, scenario) > 1.1
    assert study.held_wrench_radius(goal, period, scenario) < 1.0
    assert study.held_wrench_radius(load_scenario(FIG2_NF_DAMPED).goal.target_in_camera.pose(), period, scenario) < 1.0


def test_the_held_wrench_destabilises_the_first_study_goals_it_names():
    """scripts/study_face.py --held-wrench: of the first 30 goals, pairs 7 and 29 are unstable at 5 ms, none at 3 ms."""
    figures = load_study().held_wrench_unstable_goals((0.003, 0.005), pairs=30)
    assert figures["3 ms"]["unstable_pairs"] == [] and figures["3 ms"]["largest_radius"] < 1.0
    assert figures["5 ms"]["unstable_pairs"] == [7, 29]


def test_study_counts_a_blow_up_only_above_the_damped_energy_bound():
    """KE + k phi_bar never grows for the continuous damped law; twist laws are judged by finiteness only."""
    study = load_study()
    scenario = load_scenario(FIG2_NF_DAMPED)  # k 4, m 1 kg, J 0.01 kg m^2
    steps = 5
    twist = np.zeros((steps, 6))
    data = {"target_in_camera": np.tile(np.eye(4), (steps, 1, 1)), "twist": twist, "info_phi": np.full(steps, 0.5)}
    twist[1, 3] = 19.0  # 1.8 J < k phi(0) = 2 J
    assert study.first_blow_up(data, scenario, "wrench") is None
    twist[3, 3] = 21.0  # 2.2 J
    assert study.first_blow_up(data, scenario, "wrench") == 3
    assert study.first_blow_up(data, scenario, "twist") is None
    data["target_in_camera"][2, 0, 3] = np.nan
    assert study.first_blow_up(data, scenario, "twist") == 2


@pytest.mark.slow
def test_the_study_file_runs_its_rows_through_the_engine_as_the_parts_do_alone(tmp_path):
    """Two rows of scenarios/studies/paper000_face.yaml through vsim's study engine (one Simulation per row, the
    face_pairs sampler and the face_guard referee): each trial's row holds the classes of its pair."""
    import pandas as pd

    study = load_study_file(face.STUDY, trials=3)
    outcome = execute(prepare(study, tmp_path, only=["NF kinematic (8)", "(9) image"]), workers=1)
    assert outcome.ran == 6
    table = pd.read_parquet(tmp_path / "trials.parquet")
    scenarios = rows()
    view = face.chart_of(scenarios["NF kinematic (8)"])
    for row in ("NF kinematic (8)", "(9) image"):
        mine = table[table.base == row].sort_values("trial")
        pairs = [face.draw_pair(*view, index, 0)[:2] for index in range(3)]
        for (_, trial), classes in zip(mine.iterrows(), face.classify_pairs(scenarios[row], pairs)):
            for key in (*face.COUNTED, "termination", "guard", "capped_steps"):
                assert trial[key] == classes[key] or (classes[key] is None and pd.isna(trial[key])), (row, key)
            assert trial["other"] == classes["other"] or classes["other"] is None
    assert (table["rejected"] >= 0).all()


def test_ibvs_180_deg_about_the_optical_axis_retreats_without_converging():
    """Until the target is termination.max_distance (20 m) away: too_far, near the continuous law's escape time ln 2 / k."""
    result, data = run(CLASSICAL / "ibvs_rot180.yaml")
    metrics = result.metrics
    assert not metrics.converged and metrics.termination == "too_far"
    assert metrics.sim_time_s == pytest.approx(np.log(2.0), abs=0.02)
    poses = data["target_in_camera"]
    depth = poses[:, 2, 3]
    assert depth[-1] > 5.0 and np.all(np.diff(depth) > 0.0)  # backs away along the optical axis
    np.testing.assert_allclose(poses[:, :2, 3], 0.0, atol=1e-9)  # on the axis
    np.testing.assert_allclose(data["twist"][1:, 3:], 0.0, atol=1e-9)  # and never turns
    assert metrics.final_rotation_error_deg == pytest.approx(180.0, abs=1e-6)
    assert metrics.max_retreat_m > 5.0


def test_ibvs_90_deg_converges_with_a_measurable_retreat():
    result, data = run(CLASSICAL / "ibvs_rot90.yaml")
    metrics = result.metrics
    assert metrics.converged and data["visible"].all()
    assert metrics.max_retreat_m > 0.1  # the camera backs off by more than 10 cm (0.29 m) before it returns
    assert data["target_in_camera"][-1, 2, 3] == pytest.approx(0.7, abs=0.005)


def test_pbvs_face_converges_on_a_straight_line():
    result, data = run(CLASSICAL / "pbvs_face.yaml")
    assert result.metrics.converged and data["visible"].all()
    camera = data["camera_in_world"][:, :3, 3]
    chord = np.linalg.norm(camera[-1] - camera[0])
    assert result.metrics.path_length_m == pytest.approx(chord, rel=1e-3)


def test_pnp_recovers_an_exactly_fronto_parallel_face():
    """IPPE returns NaN for an exactly fronto-parallel square; PnP falls back to SQPnP."""
    scenario = load_scenario(FIG2_NF)
    camera, target = scenario.camera.camera(), build_target(scenario)
    pose = Pose(np.eye(3)[None], np.array([[0.0, 0.0, 0.7]]))
    pixels = camera.project(pose.apply(target.points))
    found, solved = estimate_pose(pixels, np.ones((1, 4), dtype=bool), target.points, camera)
    assert solved.all()
    np.testing.assert_allclose(found.d, pose.d, atol=1e-9)
    np.testing.assert_allclose(found.R, pose.R, atol=1e-9)


def test_cli_runs_a_paper000_scenario(tmp_path):
    metrics_path = tmp_path / "m.json"
    assert main(["run", str(FIG2_OBSTACLE_NF), "--metrics", str(metrics_path), "--quiet"]) == 0
    metrics = json.loads(metrics_path.read_text())
    assert metrics["converged"] and not metrics["features_lost"]


def test_study_draws_pairs_inside_v_prime():
    study = load_study()
    chart, camera, target = study.chart_of(rows()["NF kinematic (8)"])
    for index in range(20):
        initial, goal, _ = study.draw_pair(chart, camera, target, index, 0)
        for pose in (initial, goal):
            assert study.in_visible_set(chart, camera, target, pose)
        assert chart.to_coords(goal)[0] <= study.GOAL_BOX.q1[1] + 1e-9
