"""Scenario schema, overrides, bundled scenarios, and the CLI's answers to bad input."""
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from vsim.cli import LIST_WIDTH, main
from vsim.run.scenario import ScenarioError, apply_overrides, dump_scenario, load_scenario, parse_scenario, parse_yaml

ROOT = Path(__file__).resolve().parent.parent
QUICKSTART = ROOT / "scenarios" / "quickstart.yaml"
BUNDLED = sorted(p for p in (ROOT / "scenarios").glob("**/*.yaml") if "studies" not in p.parts)  # studies/: study files


def quickstart_data() -> dict:
    return yaml.safe_load(QUICKSTART.read_text())


def test_schema_round_trip():
    scenario = load_scenario(QUICKSTART)
    again = parse_scenario(yaml.safe_load(dump_scenario(scenario)))
    assert again == scenario


@pytest.mark.parametrize("path", BUNDLED, ids=lambda p: str(p.relative_to(ROOT)))
def test_bundled_scenarios_validate(path):
    from vsim.run.runner import Simulation

    Simulation(load_scenario(path)).close()


def test_set_overrides_parse_values_as_yaml():
    data = apply_overrides(quickstart_data(), ["controller.type=pbvs", "duration_s=3.5", "sensing.noise_px=2", "camera.principal=[300, 200]"])
    scenario = parse_scenario(data)
    assert scenario.controller.type == "pbvs" and scenario.duration_s == 3.5
    assert scenario.sensing.noise_px == 2.0 and scenario.camera.principal == [300.0, 200.0]


def test_numbers_read_as_yaml_1_2_does_in_files_and_overrides(tmp_path):
    """Old: PyYAML's YAML 1.1 read camera.width=0640 as octal (416), duration_s=1:30 as base 60 (90) and 1_0 as 10.
    Now YAML 1.2's core schema: a leading zero is decimal, 0o and 0x are octal and hexadecimal, the rest is text."""
    data = apply_overrides(quickstart_data(), ["camera.width=0640", "camera.height=0x1e0", "dynamics.control_period_steps=0o12"])
    scenario = parse_scenario(data)
    assert (scenario.camera.width, scenario.camera.height, scenario.dynamics.control_period_steps) == (640, 480, 10)
    for text in ("1:30", "1_0", "1:30.5", "1_0.5", "0b101"):
        assert apply_overrides({}, [f"duration_s={text}"]) == {"duration_s": text}
    path = tmp_path / "s.yaml"
    path.write_text(QUICKSTART.read_text().replace("duration_s: 10\n", "duration_s: 1:30\n"))
    with pytest.raises(ScenarioError, match="duration_s: expected a number, got the string '1:30'"):
        load_scenario(path)


@pytest.mark.parametrize("initial", [
    {"random": {"distance": [0.6, 1.0]}, "require_all_visible": False},  # a draw has every feature in view anyway
    {"target_in_camera": {"position": [0.0, 0.0, 0.8]}, "require_all_visible": False},  # every feature in view
])
def test_a_start_allowed_a_feature_out_runs_where_none_is_out(initial):
    """Only a start that has a feature out is refused with stop_on_feature_loss (it would end at its first step)."""
    from vsim.run.runner import Simulation

    simulation = Simulation(parse_scenario({**quickstart_data(), "initial": initial, "duration_s": 0.1}))
    simulation.close()


def test_a_word_gain_read_as_a_yaml_boolean_is_the_word():
    """IBVS's depth gain takes the word true: YAML reads it as a boolean, and vsim as the word."""
    from vsim.run.runner import Simulation

    scenario = parse_scenario(apply_overrides(quickstart_data(), ["controller.type=ibvs", "controller.gains.depth=true"]))
    assert scenario.controller.gains["depth"] == "true"
    simulation = Simulation(scenario)
    try:
        assert simulation.controller.gains["depth"] == "true"
    finally:
        simulation.close()


def test_rotation_forms_agree():
    from vsim.run.scenario import RotationSpec

    by_axis = RotationSpec(axis=[0, 0, 1], angle_deg=90).matrix()
    by_quat = RotationSpec(quat_wxyz=[np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)]).matrix()
    by_rpy = RotationSpec(rpy_deg=[0, 0, 90]).matrix()
    assert np.allclose(by_axis, by_quat) and np.allclose(by_axis, by_rpy)


def write_yaml(tmp_path, data) -> Path:
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def edited(change) -> dict:
    data = quickstart_data()
    change(data)
    return data


INVALID = {
    "unknown top-level field": (edited(lambda d: d.update(durration_s=3)), "durration_s: unknown field; accepted:"),
    "unknown nested field": (edited(lambda d: d["camera"].update(focl_mm=8)), "camera.focl_mm: unknown field; accepted: cx, cy"),
    "wrong type": (edited(lambda d: d.update(duration_s="long")), "duration_s: expected a number, got the string 'long' (write a number without quotes)"),
    "unknown controller": (edited(lambda d: d["controller"].update(type="magic")), "controller.type: unknown controller 'magic'; accepted:"),
    "controller does not fit target": (edited(lambda d: d["controller"].update(type="nf_sphere", gains={})), "controller.type: 'nf_sphere' does not fit target 'polyhedron_face'"),
    "target behind the camera": (
        edited(lambda d: d["initial"]["target_in_camera"].update(position=[0, 0, -1])),
        "initial.target_in_camera: the target is not fully visible from this pose",
    ),
    "target out of the image": (
        edited(lambda d: d["goal"]["target_in_camera"].update(position=[2, 0, 1])),
        "goal.target_in_camera: the target is not fully visible",
    ),
    "too few features with a start allowed some out": (
        edited(lambda d: (d["initial"].update(require_all_visible=False, target_in_camera={"position": [0.9, 0, 1]}),
                          d.update(termination={"stop_on_feature_loss": False}))),
        "initial.target_in_camera: too few features are in view from this pose (features ",
    ),
    "a start with a feature out that the loss rule ends": (
        edited(lambda d: (d.update(target={"type": "polyhedron_face", "feature_radius": 0.1, "num_points": 8, "half_x": 0.15, "half_y": 0.15}),
                          d["initial"].update(require_all_visible=False, target_in_camera={"position": [0.47, 0, 1.0]}))),
        "start out of view, and termination.stop_on_feature_loss: true ends the run at its first step (features_lost)",
    ),
    "lambdas out of order, the second given": (
        edited(lambda d: d.update(target={"type": "truncated_pyramid"}, controller={"type": "two_stage_homography", "gains": {"lambda2": 0.9}})),
        "controller.gains.lambda2: M (24) needs lambda1 > lambda2 > lambda3 > 0",
    ),
    "lambdas out of order, the first and third given": (
        edited(lambda d: d.update(target={"type": "truncated_pyramid"}, controller={"type": "two_stage_homography", "gains": {"lambda1": 0.9, "lambda3": 0.85}})),
        "controller.gains.lambda3: M (24) needs lambda1 > lambda2 > lambda3 > 0",
    ),
    "a two-stage gain not positive": (
        edited(lambda d: d.update(target={"type": "truncated_pyramid"}, controller={"type": "two_stage_homography", "gains": {"z_star_initial": 0}})),
        "controller.gains.z_star_initial: must be > 0, got 0",
    ),
    "unknown target type": (edited(lambda d: d.update(target={"type": "cube"})), "target: unknown target type; accepted: marked_sphere"),
    "two rotation forms": (
        edited(lambda d: d["initial"]["target_in_camera"].update(rotation={"axis": [0, 0, 1], "angle_deg": 3, "rpy_deg": [0, 0, 0]})),
        "initial.target_in_camera.rotation: give exactly one of axis + angle_deg, quat_wxyz, rpy_deg",
    ),
    "unknown gain": (edited(lambda d: d["controller"].update(gains={"lamda": 1})), "controller.gains.lamda: unknown gain for 'ibvs'; accepted:"),
    "gain not a number": (edited(lambda d: d["controller"].update(gains={"k": "abc"})), "controller.gains.k: must be a number, got 'abc'"),
    "gain a bool": (edited(lambda d: d["controller"].update(gains={"k": True})), "controller.gains.k: must be a number, got 'true'"),
    "word gain a bool": (
        edited(lambda d: d["controller"].update(gains={"interaction": False})),
        "controller.gains.interaction: unknown value 'false' for 'ibvs'; accepted: current, desired, mean",
    ),
    "negative mass": (edited(lambda d: d["dynamics"].update(mass=-1)), "dynamics.mass: Input should be greater than or equal to 0.000001"),
    "wrong sensing mode": (edited(lambda d: d["sensing"].update(mode="lidar")), "sensing.mode: Input should be 'analytic' or 'rendered'"),
    "top level is a list": ([1, 2, 3], "must hold a mapping of fields at the top level"),
}


@pytest.mark.parametrize("case", sorted(INVALID), ids=str)
def test_invalid_scenarios_exit_2_with_one_clear_line(case, tmp_path, capsys):
    data, expected = INVALID[case]
    metrics = tmp_path / "m.json"
    status = main(["run", str(write_yaml(tmp_path, data)), "--metrics", str(metrics), "--quiet"])
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("\n") == 1 and err.startswith("error: "), err
    assert expected in err, err
    assert not metrics.exists()


@pytest.mark.parametrize(
    "argv,expected",
    [
        (["run", "missing.yaml"], "scenario: file not found: missing.yaml"),
        (["run", str(QUICKSTART), "--metrics", "/nonexistent-dir/m.json"], "--metrics /nonexistent-dir/m.json: directory /nonexistent-dir does not exist"),
        (["run", str(QUICKSTART), "--video", "out.avi"], "--video out.avi: only .mp4 files are written"),
        (["run", str(QUICKSTART), "--set", "duration_s"], "--set duration_s: expected KEY=VALUE"),
        (["run", str(QUICKSTART), "--set", "controller.type=magic"], "controller.type: unknown controller 'magic'"),
        (["run", str(QUICKSTART), "--bogus"], "vsim run: unrecognized arguments: --bogus (vsim run --help lists its options)"),
        (["run", str(QUICKSTART), "--set", "controller=ibvs"], "controller: expected a mapping of fields (gains, max_speed, type)"),
        (["run", str(QUICKSTART), "--video", "v.mp4", "--video-fps", "0"], "--video-fps 0: accepted: 1 to 240 frames per second"),
        (["sweep", str(QUICKSTART), "--trials", "0", "--out", "x"], "--trials 0: accepted: 1 to 1,000,000"),
        (["sweep", str(QUICKSTART), "--trials", "1000000000", "--out", "x"], "--trials 1000000000: accepted: 1 to 1,000,000"),
        (["sweep", str(QUICKSTART), "--trials", "2", "--seed", "-1", "--out", "x"], "--seed -1: accepted: 0 to 9223372036854775806"),
        (["sweep", str(QUICKSTART), "--trials", "1", "--seed", str(2**63), "--out", "x"], "--seed 9223372036854775808: accepted: 0 to 9223372036854775807"),
        (["frobnicate"], "invalid choice: 'frobnicate'"),
    ],
)
def test_bad_command_lines_exit_2_with_one_clear_line(argv, expected, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    status = main(argv)
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and err.startswith("error: "), err
    assert expected in err, err
    assert list(tmp_path.iterdir()) == []


def test_invalid_yaml_syntax(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text("name: [unclosed\n")
    assert main(["run", str(path)]) == 2
    assert "is not valid YAML (line" in capsys.readouterr().err


def test_list_names_targets_controllers_and_scenarios(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("marked_sphere", "polyhedron_face", "truncated_pyramid", "point_cloud", "ibvs", "scenarios/quickstart.yaml"):
        assert name in out
    scenarios, studies = out.split("studies (vsim sweep NAME):\n")
    assert "scenarios/studies/" not in scenarios  # old: the study files were listed as scenarios, which run refuses
    assert "scenarios/studies/benchmark.yaml" in studies and "quickstart" not in studies
    rows = [line for line in out.splitlines() if line.startswith("  scenarios/")]
    starts = {len(line) - len(line[2:].split(None, 1)[1]) for line in rows}
    assert len(starts) == 1  # the descriptions in one column, after the longest name (they overflowed it)
    start = starts.pop()
    widest = max(len(line) - start for line in rows)
    assert 80 < widest <= LIST_WIDTH  # each shortened (a 1,500-character description was printed whole)
    # each controller's default gains below it (old: named nowhere but in its module and an unknown gain's error)
    assert "  ibvs " in out and "default gains (controller.gains): k 0.5, law kinematic, interaction current, depth true\n" in out


def test_the_run_summary_says_when_the_sensor_missed_features_in_view(tmp_path, capsys):
    """Old: it printed 'features lost False' (the true view) alone while a noisy rendered image hid features from
    the detector for most of the run (unmeasured_s in the JSON only)."""
    metrics_path = tmp_path / "m.json"
    sets = ["sensing.mode=rendered", "sensing.image_noise=90", "duration_s=0.3"]
    assert main(["run", str(QUICKSTART), "--metrics", str(metrics_path), *[f"--set={s}" for s in sets]]) == 0
    metrics = json.loads(metrics_path.read_text())
    assert metrics["features_unmeasured"] and metrics["unmeasured_s"] > 0.0 and not metrics["features_lost"]
    out = capsys.readouterr().out
    assert f"  features unmeasured      True ({metrics['unmeasured_s']:.2f} s)\n" in out
    assert "  features lost            False\n" in out
    # IBVS cannot act on a frame missing a tag: those control periods are the controller's idle time
    trajectory_path = tmp_path / "t.npz"
    assert main(["run", str(QUICKSTART), "--quiet", "--trajectory", str(trajectory_path), *[f"--set={s}" for s in sets]]) == 0
    from vsim.run.saved_run import load_run

    trajectory = load_run(trajectory_path).trajectory
    idle_periods = int((~trajectory.valid[:-1]).sum())  # quickstart's control period: 10 ms
    assert idle_periods >= 2 and metrics["controller_idle_s"] == pytest.approx(0.01 * idle_periods)
    assert f"  controller idle          {0.01 * idle_periods:.2f} s\n" in out


def test_run_writes_metrics_of_a_known_run(tmp_path):
    metrics_path = tmp_path / "m.json"
    assert main(["run", str(QUICKSTART), "--metrics", str(metrics_path), "--quiet"]) == 0
    metrics = json.loads(metrics_path.read_text())
    assert metrics["converged"] and metrics["termination"] == "converged"
    assert metrics["final_position_error_m"] < 1e-3 and metrics["final_rotation_error_deg"] < 0.1
    assert metrics["min_fov_margin_px"] > 0 and not metrics["features_lost"]
    assert metrics["steps"] > 10 and 0 < metrics["time_to_converge_s"] < 10


def test_a_run_ended_by_a_lost_feature_has_no_time_to_converge_though_it_ended_inside_the_tolerances(tmp_path, capsys):
    """Old: 'NOT converged' over 'time to converge 2.59 s' (its last stretch held the loose tolerances), and the
    median time to converge of a study counted it."""
    metrics_path = tmp_path / "m.json"
    assert main(["run", str(QUICKSTART), "--metrics", str(metrics_path), "--quiet", "--set", "sensing.latency_frames=40",
                 "--set", "controller.gains.k=3", "--set", "termination.stop_on_convergence=false", "--set",
                 "success.position_tol=0.5", "--set", "success.rotation_tol_deg=60", "--set", "success.hold_s=0.1"]) == 0
    metrics = json.loads(metrics_path.read_text())
    assert metrics["termination"] == "features_lost" and not metrics["converged"]
    assert metrics["final_position_error_m"] < 0.5 and metrics["time_to_converge_s"] is None


def test_the_metrics_json_is_strict_json_a_margin_behind_the_camera_null(tmp_path):
    """A feature behind the camera has a margin of -inf: Python's json wrote -Infinity, which JSON.parse refuses."""
    metrics_path = tmp_path / "m.json"
    assert main(["run", str(QUICKSTART), "--metrics", str(metrics_path), "--quiet", "--set",
                 "goal.target_in_camera.position=[0,0,0.3]", "--set", "controller.gains.k=30", "--set",
                 "dynamics.linear_damping=0.01", "--set", "termination.stop_on_feature_loss=false"]) == 0
    text = metrics_path.read_text()
    metrics = json.loads(text, parse_constant=lambda word: pytest.fail(f"{word} in the JSON"))
    assert metrics["min_fov_margin_px"] is None and metrics["max_fov_excursion_px"] is None


def test_metrics_to_stdout_with_the_summary_on_stderr(tmp_path, monkeypatch, capsys):
    """Old: --metrics - wrote a file named '-' (and /dev/stdout is refused as a link): no way to pipe them to jq."""
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(QUICKSTART), "--set", "duration_s=0.05", "--metrics", "-"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["scenario"] == "quickstart" and captured.err.startswith("quickstart: NOT converged\n")
    assert not list(tmp_path.iterdir())


def test_a_folder_with_a_bundled_scenario_s_name_does_not_hide_it(tmp_path, monkeypatch, capsys):
    """Old: after --plots quickstart, vsim run quickstart said 'quickstart is a directory; give a scenario YAML file'."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "quickstart").mkdir()
    assert main(["run", "quickstart", "--set", "duration_s=0.01", "--quiet"]) == 0
    (tmp_path / "mine").mkdir()
    assert main(["run", "mine", "--quiet"]) == 2
    assert capsys.readouterr().err == "error: scenario: mine is a directory; give a scenario YAML file\n"


def test_run_takes_a_seed_as_sweep_and_trial_do(tmp_path):
    """Old: vsim run --seed 3 was 'unrecognized arguments' (sweep and trial take --seed; run needed --set seed=3)."""
    scenario = ROOT / "scenarios" / "paper001" / "sphere_random_kinematic.yaml"
    for flags, name in ((["--seed", "3"], "a.json"), (["--set", "seed=3"], "b.json"), ([], "c.json")):
        assert main(["run", str(scenario), "--set", "duration_s=0.1", *flags, "--metrics", str(tmp_path / name), "--quiet"]) == 0
    a, b, c = ({k: v for k, v in json.loads((tmp_path / name).read_text()).items() if k != "wall_time_s"} for name in ("a.json", "b.json", "c.json"))
    assert a == b and a["final_position_error_m"] != c["final_position_error_m"]  # the seed's own random start


@pytest.mark.parametrize("flags, message", [
    (["--seed", "3", "--set", "seed=1"], "error: --seed 3: the scenario's seed is also given by --set seed=...; give it once\n"),
    (["--seed", "-1"], "error: --seed -1: accepted: whole numbers from 0 to 9223372036854775807\n"),
])
def test_a_seed_given_twice_or_that_is_none_is_refused(flags, message, capsys):
    assert main(["run", "quickstart", *flags, "--quiet"]) == 2
    assert capsys.readouterr().err == message


def test_the_readmes_scenario_runs_as_written(tmp_path):
    readme = (ROOT / "README.md").read_text()
    block = readme[readme.index("A scenario, its sections written out"):].split("```yaml\n", 1)[1].split("```", 1)[0]
    path = tmp_path / "my-scenario.yaml"
    path.write_text(block)
    assert main(["run", str(path), "--set", "duration_s=0.2", "--quiet"]) == 0


def test_the_video_options_set_its_rate_and_panels(tmp_path):
    import imageio.v2 as imageio

    path = tmp_path / "eye.mp4"
    assert main(["run", str(QUICKSTART), "--set", "duration_s=0.5", "--video", str(path), "--video-fps", "10",
                 "--video-eye-only", "--quiet"]) == 0
    with imageio.get_reader(path) as reader:
        assert reader.get_meta_data()["fps"] == 10 and reader.count_frames() == 6 and reader.get_data(0).shape == (480, 640, 3)


@pytest.mark.parametrize("name", ["0o17", "1e3", "+1e2", "0640", "yes", "1:30"])
def test_a_dumped_scenario_reads_back_the_same(name):
    """dump_scenario writes what the YAML 1.2 loader reads back: a name it would read as a number is quoted
    (PyYAML's YAML 1.1 dumper left 0o17 and 1e3 plain, and a saved run of such a scenario could not be loaded)."""
    scenario = load_scenario(QUICKSTART).model_copy(update={"name": name})
    assert parse_scenario(parse_yaml(dump_scenario(scenario))) == scenario
