"""Bad input, as a new user would give it: every case exits 2 with one ``error:`` line naming the field and
what is accepted, prints no Python warning, and writes nothing (no file, no folder, no MUJOCO_LOG.TXT)."""
import os
import stat
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
import yaml

from vsim.cli import main
from vsim.run.atomic import TEMPORARY_NAME_EXTRA
from vsim.run.scenario import MAX_PHYSICS_STEPS, MAX_YAML_DEPTH, load_scenario

ROOT = Path(__file__).resolve().parent.parent
QUICKSTART = ROOT / "scenarios" / "quickstart.yaml"


def refused(argv, tmp_path, capsys, monkeypatch) -> str:
    """Run ``vsim argv`` in ``tmp_path`` with every warning an error; the one error line, after checking that
    the exit status is 2 and that ``tmp_path`` holds what it held before."""
    monkeypatch.chdir(tmp_path)
    before = sorted(os.listdir(tmp_path))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        status = main([str(word) for word in argv])
    err = capsys.readouterr().err
    assert status == 2, err
    assert err.count("\n") == 1 and err.startswith("error: "), err
    assert sorted(os.listdir(tmp_path)) == before, "something was written"
    return err


def quickstart_with(tmp_path, **changes) -> Path:
    data = yaml.safe_load(QUICKSTART.read_text())
    data.update(changes)
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


# -- the scenario file ----------------------------------------------------------------------------
def test_a_file_that_is_not_utf8_text(tmp_path, capsys, monkeypatch):
    path = tmp_path / "binary.yaml"
    path.write_bytes(b"name: \xff\xfe\x00 binary")
    assert "is not UTF-8 text (byte 6); save it as UTF-8" in refused(["run", path], tmp_path, capsys, monkeypatch)


def test_a_directory(tmp_path, capsys, monkeypatch):
    (tmp_path / "folder.yaml").mkdir()
    assert "folder.yaml is a directory; give a scenario YAML file" in refused(["run", "folder.yaml"], tmp_path, capsys, monkeypatch)


def test_a_fifo_is_refused_not_waited_on(tmp_path, capsys, monkeypatch):
    os.mkfifo(tmp_path / "pipe.yaml")
    assert "pipe.yaml is a FIFO; give a scenario YAML file" in refused(["run", "pipe.yaml"], tmp_path, capsys, monkeypatch)


def test_a_device(tmp_path, capsys, monkeypatch):
    assert "/dev/null is a character device" in refused(["run", "/dev/null"], tmp_path, capsys, monkeypatch)


def test_a_file_the_user_cannot_read(tmp_path, capsys, monkeypatch):
    """As root every file is readable, so the refusal of the open is stood in for."""
    path = quickstart_with(tmp_path)
    real_open = os.open

    def denied(name, flags, *args, **kwargs):
        if Path(name) == path:
            raise PermissionError(13, "Permission denied", str(name))
        return real_open(name, flags, *args, **kwargs)

    monkeypatch.setattr(os, "open", denied)
    assert "permission denied; the file must be readable by you" in refused(["run", path], tmp_path, capsys, monkeypatch)


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads every file")
def test_a_file_without_read_permission(tmp_path, capsys, monkeypatch):
    path = quickstart_with(tmp_path)
    path.chmod(0)
    assert "permission denied" in refused(["run", path], tmp_path, capsys, monkeypatch)


def test_a_name_too_long_for_the_file_system(tmp_path, capsys, monkeypatch):
    assert "cannot be opened (File name too long)" in refused(["run", "x" * 300 + ".yaml"], tmp_path, capsys, monkeypatch)


@pytest.mark.parametrize("style", ["flow", "block"])
def test_yaml_nested_hundreds_of_levels_deep(style, tmp_path, capsys, monkeypatch):
    path = tmp_path / "deep.yaml"
    if style == "flow":
        path.write_text("name: " + "[" * 500 + "]" * 500 + "\n")
    else:
        path.write_text("".join("  " * level + f"k{level}:\n" for level in range(400)) + "  " * 400 + "1\n")
    err = refused(["run", path], tmp_path, capsys, monkeypatch)
    assert f"nested deeper than {MAX_YAML_DEPTH} levels" in err


def test_duplicate_keys_in_a_file_and_in_an_override(tmp_path, capsys, monkeypatch):
    path = tmp_path / "dup.yaml"
    path.write_text(QUICKSTART.read_text() + "seed: 3\n")
    err = refused(["run", path], tmp_path, capsys, monkeypatch)
    assert "line 18: duplicate key 'seed' (first on line 3); give each field once" in err
    err = refused(["run", QUICKSTART, "--set", "camera={width: 320, width: 640}"], tmp_path, capsys, monkeypatch)
    assert "--set camera={width: 320, width: 640}: duplicate key 'width'" in err


def test_merge_keys_are_not_duplicates(tmp_path):
    """YAML's merge key fills in fields; a field given beside it wins, as in PyYAML."""
    path = tmp_path / "merged.yaml"
    path.write_text(QUICKSTART.read_text().replace("seed: 0\n", "") + "<<: {seed: 5, duration_s: 3}\n")
    scenario = load_scenario(path)
    assert scenario.seed == 5 and scenario.duration_s == 10


def test_a_bundled_scenario_runs_by_name_from_any_folder(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert load_scenario("quickstart") == load_scenario("scenarios/quickstart.yaml") == load_scenario(QUICKSTART)
    assert load_scenario("paper000/fig5_nf").name == load_scenario(ROOT / "scenarios" / "paper000" / "fig5_nf.yaml").name
    (tmp_path / "quickstart.yaml").write_text(QUICKSTART.read_text().replace("name: quickstart", "name: mine"))
    assert load_scenario("quickstart.yaml").name == "mine"  # a file of that name comes first
    assert "file not found: nothere (vsim list shows the bundled scenarios)" in refused(["run", "nothere"], tmp_path, capsys, monkeypatch)
    # old: the name a run prints (its name: field, paper000-fig2a-nf) was not found, with no hint
    assert "file not found: paper000-fig2a-nf (did you mean paper000/fig2a_nf? vsim list" in refused(
        ["run", "paper000-fig2a-nf"], tmp_path, capsys, monkeypatch)
    assert "file not found: paper000_face (did you mean studies/paper000_face? vsim list" in refused(
        ["sweep", "paper000_face"], tmp_path, capsys, monkeypatch)


def test_version(capsys):
    """vsim's version as a study folder records it (old: the package's version alone, which a resume's note about
    the code that ran a folder's trials could not be matched with)."""
    from vsim import __version__
    from vsim.resources import code_version

    assert main(["--version"]) == 0
    assert capsys.readouterr().out == f"vsim {code_version()}\n" and code_version().startswith(__version__)


# -- numbers --------------------------------------------------------------------------------------
NUMBERS = {
    "infinite rate": ("sensing.rate_hz=.inf", "sensing.rate_hz: Input should be a finite number"),
    "infinite noise": ("sensing.noise_px=.inf", "sensing.noise_px: Input should be a finite number"),
    "NaN noise": ("sensing.noise_px=.nan", "sensing.noise_px: Input should be a finite number"),
    "infinite gain": ("controller.gains.k=.inf", "controller.gains.k: must be a finite number within +-1e+09, got inf"),
    "huge gain": ("controller.gains.k=1e300", "controller.gains.k: must be a finite number within +-1e+09"),
    "huge size": ("target.feature_radius=1e308", "target.feature_radius: Input should be less than or equal to 10"),
    "tiny size": ("target.feature_radius=1e-300", "target.feature_radius: Input should be greater than or equal to 0.001"),
    "a name YAML reads as a number": ("name=123", "name: expected text; YAML read the value as a number: put the text in quotes"),  # old: "Input should be a valid string"
    "a name YAML reads as a boolean": ("name=yes", "name: expected text; YAML read the value as a boolean (yes, no, on, off, true and false are)"),
    "a one-pixel image": ("camera.width=1", "camera.width: Input should be greater than or equal to 2"),  # old: a principal point error
    # old: the tags overhung the box (accepted); five features off the face: "printed tags -117 mm across"
    "features off the face": ("target.feature_radius=0.3", "target.feature_radius: 0.3 m puts features beyond the face's edges (half_x 0.12 m, half_y 0.12 m); accepted: below 0.1697 m"),
    "cards off the face": ("target.feature_radius=0.16", "target.feature_radius: 0.16 m puts the tags' cards beyond the face's edges"),
    "five features off the face": ("target={type: polyhedron_face, num_points: 5, feature_radius: 0.2}", "target.feature_radius: 0.2 m puts features beyond the face's edges"),
    "huge angle": ("initial.target_in_camera.rotation.angle_deg=1e308", "initial.target_in_camera.rotation.angle_deg: Input should be less than or equal to 360"),
    "huge position": ("initial.target_in_camera.position=[0, 0, 1e308]", "initial.target_in_camera.position.2: Input should be less than or equal to 1000"),
    "huge axis": ("initial.target_in_camera.rotation.axis=[1e200, 0, 0]", "rotation.axis.0: Input should be less than or equal to 1000000"),
    "vanishing quaternion": ("initial.target_in_camera.rotation={quat_wxyz: [1e-300, 0, 0, 0]}", "quat_wxyz must be non-zero"),
    "negative seed": ("seed=-1", "seed: Input should be greater than or equal to 0"),
    "huge seed": ("seed=1e30", "seed: Input should be less than or equal to 9223372036854775807"),
    "tiny mass": ("dynamics.mass=1e-300", "dynamics.mass: Input should be greater than or equal to 0.000001"),
    "tiny inertia": ("dynamics.inertia=[1e-300, 1e-300, 1e-300]", "dynamics.inertia.0: Input should be greater than or equal to 0.000000001"),
    "inertia no body has": ("dynamics.inertia=[1, 1, 5]", "dynamics.inertia: principal inertias [1.0, 1.0, 5.0] are not a rigid body's"),
    "infinite damping": ("dynamics.linear_damping=.inf", "dynamics.linear_damping: Input should be a finite number"),
    "huge loop gain": ("dynamics.velocity_loop_gain=1e308", "dynamics.velocity_loop_gain: Input should be less than or equal to 1000000"),
    "NaN fovy": ("camera.fovy_deg=.nan", "camera.fovy_deg: Input should be a finite number"),
    "needle fovy": ("camera.fovy_deg=1e-9", "camera: fovy_deg gives focal lengths of 2.75e+13 to 2.75e+13 px; accepted: 1 to 1e+06 px"),
    "principal off the image": ("camera.principal=[1000, 0]", "camera: principal point cx = 1000 px is not inside the image (its edges at -0.5 and 639.5 px); accepted: more than -0.5 and less than 639.5"),
    "principal on the image's edge": ("camera.principal=[639.5, 240]", "camera: principal point cx = 639.5 px is not inside the image (its edges at -0.5 and 639.5 px); accepted: more than -0.5 and less than 639.5"),
    "infinite principal": ("camera.principal=[.inf, 0]", "camera.principal.0: Input should be a finite number"),
    "huge estimate": ("estimate.rho_scale=1e308", "estimate.rho_scale: Input should be less than or equal to 100"),
    "infinite tolerance": ("success.position_tol=.inf", "success.position_tol: Input should be a finite number"),
    "infinite hold": ("success.hold_s=.inf", "success.hold_s: Input should be a finite number"),
    "infinite distance": ("termination.max_distance=.inf", "termination.max_distance: Input should be a finite number"),
    "NaN duration": ("duration_s=.nan", "duration_s: Input should be a finite number"),
    "endless time step": ("dynamics.dt=1e-9", f"dynamics.dt: a run of duration_s 10 s at dt 1e-09 s takes 1e+10 physics steps; at most {MAX_PHYSICS_STEPS:,} are accepted"),
    "denormal time step": ("dynamics.dt=1e-320", "takes inf physics steps"),
    "endless control period": ("dynamics.control_period_steps=1000000000", "dynamics.control_period_steps: Input should be less than or equal to 10000"),
    "face too small to print": ("target.feature_radius=0.001", "target: a polyhedron_face of these sizes has printed tags 0 mm across; accepted: sizes that leave every tag at least 1 mm"),
    "mathtext name": ("name=$x^2$", "name: '$' would be read by the plots as mathtext; use a name without '$'"),
    "name of two lines": ("name=\"a\\nb\"", "name: control characters (a newline, a tab, ...) are not accepted"),
    "a yes for a duration": ("duration_s=yes", "duration_s: expected a number, got true (YAML reads yes, no, on and off as booleans)"),
    "an on for a latency": ("sensing.latency_frames=on", "sensing.latency_frames: expected a number, got true"),
    "a quoted number": ("sensing.noise_px='2.5'", "sensing.noise_px: expected a number, got the string '2.5' (write a number without quotes)"),
    "an entry of a list": ("initial.target_in_camera.position[0]=0.2", "initial.target_in_camera.position[0]: unknown field; accepted: position, rotation"),
    "a quoted number in a list": ("initial.target_in_camera.position=[0, '0.1', 1]", "initial.target_in_camera.position.1: expected a number, got the string '0.1'"),
    "a 1 for a boolean": ("sensing.provide_pose=1", "sensing.provide_pose: expected true or false, got 1"),
    "a pyramid upside down": ("target={type: truncated_pyramid, a1: 0.2}", "target.a1: 0.2 m must be below a2, 0.14 m"),
    "a negative IBVS gain": ("controller.gains.k=-5", "controller.gains.k: must be > 0, got -5"),
    "a start beyond the stop distance": ("initial.target_in_camera.position=[0, 0, 100]", "initial.target_in_camera.position: the target 100 m away is beyond termination.max_distance (20 m), where a run stops as too_far"),
    "a reversed distance range": ("initial={random: {distance: [1.4, 0.6]}}", "initial.random.distance: [1.4, 0.6] is a range from low to high; give [0.6, 1.4]"),
    "a lens that folds the image": ("sensing={mode: rendered, distortion: [-0.35, 0]}", "sensing.distortion: [-0.35, 0] folds the image: the lens's radial map turns back at a normalised radius of 0.651, inside the image's corners (0.692)"),
    "blur samples without an exposure": ("sensing={mode: rendered, blur_samples: 10}", "sensing.blur_samples: needs sensing.exposure_time_s above 0 (its renders are spread over the exposure)"),
    "frames faster than the loop": ("sensing.rate_hz=250", "sensing.rate_hz: 250 Hz is above the control rate, 100 Hz"),
    "an exposure longer than a frame": ("sensing={mode: rendered, exposure_time_s: 0.3}", "sensing.exposure_time_s: 0.3 s is longer than a frame (0.01 s: the control period): a camera exposes a frame within its frame interval; accepted: 0 to 0.01"),
    "an exposure longer than a sampled frame": ("sensing={mode: rendered, rate_hz: 20, exposure_time_s: 0.06}", "sensing.exposure_time_s: 0.06 s is longer than a frame (0.05 s: 1 / sensing.rate_hz)"),
    "a negative PBVS damping": ("controller={type: pbvs, gains: {b: -1}}", "controller.gains.b: must be >= 0, got -1"),
    "two principal points": ("camera={fovy_deg: 45, principal: [330, 230], cx: 300, cy: 240}", "camera: give the principal point once"),
    "cx alone": ("camera={fovy_deg: 45, cx: 300}", "camera: cx and cy go together"),
    "pixel_mm without focal_mm": ("camera={fovy_deg: 45, pixel_mm: [0.011, 0.01]}", "camera: pixel_mm goes with focal_mm"),
    "a list for a gain": ("controller.gains.k=[1, 2]", "controller.gains.k: must be a number or a word, got [1, 2]"),
    "a null gain": ("controller.gains.k=null", "controller.gains.k: must be a number or a word, got null"),
    "a list for an upper-case gain": ("controller={type: nf_sphere, gains: {K: [1, 2]}}", "controller.gains.K: must be a number or a word, got [1, 2]"),
    "an unquoted inf": ("duration_s=inf", "duration_s: expected a number, got the string 'inf' (a number must be finite)"),
    "a mapping not closed": ("controller.gains={k: 2", "--set controller.gains={k: 2: the value is not a valid YAML list or mapping"),
}


@pytest.mark.parametrize("case", sorted(NUMBERS), ids=str)
def test_numbers_that_overflow_or_never_finish(case, tmp_path, capsys, monkeypatch):
    override, expected = NUMBERS[case]
    err = refused(["run", QUICKSTART, "--set", override, "--metrics", "m.json", "--plots", "figs"], tmp_path, capsys, monkeypatch)
    assert expected in err, err


@pytest.mark.parametrize("settings, expected", [
    (["sensing.exposure_time_s=0.01", "sensing.blur_samples=64", "duration_s=3600"],
     "sensing: a rendered run of duration_s 3600 s renders 23,040,064 images of 640 x 480 px (360,001 frames x blur_samples 64)"),
    (["camera.width=4096", "camera.height=4096", "duration_s=100"],
     "sensing: a rendered run of duration_s 100 s renders 10,001 images of 4096 x 4096 px (10,001 frames): 1.68e+11 pixels"),
], ids=["an hour blurred 64 times", "100 s of 4096 x 4096 frames"])
def test_a_rendered_run_of_weeks_is_refused(settings, expected, tmp_path, capsys, monkeypatch):
    """Old: only physics steps were bounded; these, every field in its range, would have rendered for weeks."""
    overrides = [item for setting in ["sensing.mode=rendered", *settings] for item in ("--set", setting)]
    err = refused(["run", QUICKSTART, *overrides, "--metrics", "m.json"], tmp_path, capsys, monkeypatch)
    assert expected in err and "at most 1e+11 are accepted" in err, err


def test_no_python_warning_reaches_the_terminal(tmp_path):
    """The same in a real process: stderr is the one error line (no RuntimeWarning before it)."""
    for override in ("target.feature_radius=1e308", "initial.target_in_camera.rotation.angle_deg=1e308", "controller.gains.k=.inf"):
        done = subprocess.run(
            [sys.executable, "-m", "vsim", "run", str(QUICKSTART), "--set", override], cwd=tmp_path, capture_output=True,
            text=True, timeout=120,
        )
        assert done.returncode == 2 and done.stderr.count("\n") == 1 and done.stderr.startswith("error: "), done.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("text, expected", [
    ("name: s\ngird: {}\nbases: {q: q.yaml}\n", "gird: unknown field; accepted: bases, batch_size,"),
    ("name: s\nparts: [{bases: {q: q.yaml}, gird: 1}]\n", "parts.0.gird: unknown field; accepted: bases, grid, name,"),
    ("name: s\ngrid: {controller.gains.k: 1}\nbases: {q: q.yaml}\n", "grid.controller.gains.k: an axis' levels are a list"),
    ("name: s\nbases: {ibvs: {scenario: q.yaml, foo: 1}}\n", "bases.ibvs.foo: unknown field; accepted: levels, scenario"),
    ("name: s\nbases: 5\n", "bases: a base is a scenario file (or a bundled name), a list of them, or a mapping"),
])
def test_study_file_errors_name_what_is_accepted(text, expected, tmp_path, capsys, monkeypatch):
    """Old: an unknown field without the accepted ones, and pydantic's union members in the path (.list[any])."""
    (tmp_path / "q.yaml").write_text(QUICKSTART.read_text())
    (tmp_path / "s.yaml").write_text(text)
    err = refused(["sweep", "s.yaml", "--trials", "1"], tmp_path, capsys, monkeypatch)
    assert expected in err and "[any]" not in err


# -- output paths ---------------------------------------------------------------------------------
@pytest.mark.parametrize("flag", ["--metrics", "--video", "--plots", "--trajectory"])
def test_outputs_that_are_devices_fifos_or_symlinks_are_refused_never_replaced(flag, tmp_path, capsys, monkeypatch):
    suffix = {"--metrics": ".json", "--video": ".mp4", "--plots": "", "--trajectory": ".npz"}[flag]
    fifo, link, regular = tmp_path / f"fifo{suffix}", tmp_path / f"link{suffix}", tmp_path / f"regular{suffix}"
    os.mkfifo(fifo)
    regular.write_text("mine")
    link.symlink_to(regular)
    for target, kind in ((fifo, "a FIFO"), (link, "a symbolic link"), ("/dev/null", "a device")):
        err = refused(["run", QUICKSTART, flag, target], tmp_path, capsys, monkeypatch)
        assert f"{flag} {target}: is {kind}; refused" in err, err
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and link.is_symlink() and regular.read_text() == "mine"


def test_a_file_output_that_is_a_directory_and_a_folder_output_that_is_a_file(tmp_path, capsys, monkeypatch):
    (tmp_path / "taken.json").mkdir()
    (tmp_path / "figs").write_text("a file")
    assert "--metrics taken.json: is a directory; refused" in refused(["run", QUICKSTART, "--metrics", "taken.json"], tmp_path, capsys, monkeypatch)
    assert "--plots figs: is a regular file; refused (give a directory)" in refused(["run", QUICKSTART, "--plots", "figs"], tmp_path, capsys, monkeypatch)
    err = refused(["run", QUICKSTART, "--plots", "figs/sub"], tmp_path, capsys, monkeypatch)
    assert f"--plots figs/sub: {tmp_path / 'figs'} is a regular file, not a directory" in err


def test_paths_the_system_cannot_follow_or_that_name_nothing(tmp_path, capsys, monkeypatch):
    """Old: ``new/../m.json`` passed the checks (it reads as m.json) and failed with a traceback after the run
    (the system follows '..' only out of a folder that exists); an empty path was ignored; two outputs on one path
    left only the last."""
    for flag, target in (("--metrics", "new/../m.json"), ("--trajectory", "new/../t.npz"), ("--plots", "new/../../figs")):
        err = refused(["run", QUICKSTART, flag, target], tmp_path, capsys, monkeypatch)
        assert f"{flag} {target}: {tmp_path / 'new'} is not an existing directory, so the '..' after it leads nowhere" in err
    assert "--metrics: the path is empty" in refused(["run", QUICKSTART, "--metrics", ""], tmp_path, capsys, monkeypatch)
    err = refused(["run", QUICKSTART, "--video", "same.mp4", "--metrics", "same.mp4"], tmp_path, capsys, monkeypatch)
    assert "--video same.mp4: the same path as --metrics; give each output its own path" in err


def test_a_file_that_is_not_a_saved_run_is_named_so(tmp_path, capsys, monkeypatch):
    """Old: a text file named .npz was read as a pickle, and numpy's advice to allow pickles was printed."""
    (tmp_path / "fake.npz").write_text("x")
    err = refused(["view", "fake.npz"], tmp_path, capsys, monkeypatch)
    assert err == "error: fake.npz: not a saved vsim run (not an .npz archive); write one with vsim run --trajectory RUN.npz\n"


def test_a_study_file_given_to_run_is_named_as_one(tmp_path, capsys, monkeypatch):
    study = ROOT / "scenarios" / "studies" / "paper002_sec4.yaml"
    err = refused(["run", study], tmp_path, capsys, monkeypatch)
    assert "is a study file (it has parts and no target), not a scenario; run it with vsim sweep" in err


def test_a_study_file_with_its_bases_misspelt_is_read_as_a_study(tmp_path, capsys, monkeypatch):
    """Old: `base:` made it a scenario file ("--trials: required with a scenario file", or "target: Field required")."""
    (tmp_path / "s.yaml").write_text("name: s\nbase: {ibvs: sweep_face_ibvs}\ntrials: 2\n")
    err = refused(["sweep", "s.yaml", "--out", "out"], tmp_path, capsys, monkeypatch)
    assert err.startswith("error: study s.yaml: base: unknown field; accepted: bases, batch_size,")


def test_export_refuses_a_textures_folder_that_is_a_file(tmp_path, capsys, monkeypatch):
    (tmp_path / "textures").write_text("a file")
    err = refused(["export", QUICKSTART, "scene.xml"], tmp_path, capsys, monkeypatch)
    assert "OUT scene.xml: its textures go to textures, which is a regular file" in err


def test_export_refuses_a_start_a_run_refuses(tmp_path, capsys, monkeypatch):
    """Old: the model of a scenario `vsim run` refuses (the target behind the camera) was written."""
    behind = "initial.target_in_camera.position=[0,0,-1]"
    ran = refused(["run", QUICKSTART, "--set", behind], tmp_path, capsys, monkeypatch)
    exported = refused(["export", QUICKSTART, "scene.xml", "--set", behind], tmp_path, capsys, monkeypatch)
    assert exported == ran and exported.startswith("error: initial.target_in_camera: the target is not fully visible")


def test_a_saved_run_needs_the_npz_suffix(tmp_path, capsys, monkeypatch):
    err = refused(["run", QUICKSTART, "--trajectory", "run.txt"], tmp_path, capsys, monkeypatch)
    assert "--trajectory run.txt: a saved run is a .npz file; give a name ending in .npz" in err


def test_a_plot_inside_the_folder_that_is_a_fifo_is_refused(tmp_path, capsys, monkeypatch):
    (tmp_path / "figs").mkdir()
    os.mkfifo(tmp_path / "figs" / "pose_errors.png")
    err = refused(["run", QUICKSTART, "--plots", "figs"], tmp_path, capsys, monkeypatch)
    assert "figs/pose_errors.png is a FIFO; refused" in err


def test_names_too_long_for_the_file_system(tmp_path, capsys, monkeypatch):
    longest = os.pathconf(tmp_path, "PC_NAME_MAX") - TEMPORARY_NAME_EXTRA
    err = refused(["run", QUICKSTART, "--metrics", "m" * (longest - 4) + "x.json"], tmp_path, capsys, monkeypatch)
    assert f"the name is longer than {longest} bytes" in err
    err = refused(["run", QUICKSTART, "--plots", "p" * 300 + "/figs"], tmp_path, capsys, monkeypatch)
    assert "is longer than 255 bytes, the file system's limit" in err


def test_outputs_that_cannot_be_written_are_found_before_the_run(tmp_path, capsys, monkeypatch):
    """A folder where files cannot be created (as root: a read-only file system, stood in for here) is found by
    creating and removing a probe file before the run, not by the write after it."""
    import tempfile

    def read_only(*args, **kwargs):
        raise OSError(30, "Read-only file system")

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    ran = []
    monkeypatch.setattr("vsim.run.runner.run_simulation", lambda *args: ran.append(args))
    for flag, target in (("--metrics", "m.json"), ("--video", "v.mp4"), ("--plots", "new/figs"), ("--trajectory", "t.npz")):
        err = refused(["run", QUICKSTART, flag, target], tmp_path, capsys, monkeypatch)
        assert f"{flag} {target}: cannot write in " in err and "(Read-only file system)" in err, err
    assert ran == []


def test_an_existing_regular_output_file_is_replaced(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "m.json").write_text("old")
    assert main(["run", str(QUICKSTART), "--set", "duration_s=0.2", "--metrics", "m.json", "--quiet"]) == 0
    assert '"scenario": "quickstart"' in (tmp_path / "m.json").read_text()
    assert sorted(os.listdir(tmp_path)) == ["m.json"]  # no probe, no temporary file left


@pytest.mark.parametrize("outputs", [
    ["--metrics", "same", "--plots", "same"],
    ["--plots", "x.npz", "--trajectory", "x.npz"],
    ["--plots", "v.mp4", "--video", "v.mp4"],
    ["--metrics", "figs/commands.png", "--plots", "figs"],  # a file the figures' folder will hold
    ["--metrics", "scenario.yaml"],  # the input itself
], ids=["metrics-plots", "plots-trajectory", "plots-video", "a-figure", "the-input"])
def test_outputs_on_one_path_or_on_the_input_are_refused_before_the_run(outputs, tmp_path, capsys, monkeypatch):
    """Old: the plots folder was compared with no other output and no output with the input: the run went on
    and ended with a traceback after writing, or replaced the scenario file with the metrics."""
    scenario = quickstart_with(tmp_path, duration_s=0.2)
    (tmp_path / "figs").mkdir()
    text = scenario.read_text()
    err = refused(["run", scenario.name, *outputs], tmp_path, capsys, monkeypatch)
    assert "give each output its own path" in err
    assert scenario.read_text() == text and not any((tmp_path / "figs").iterdir())


def test_an_output_on_a_bundled_input_named_by_its_name_is_refused(tmp_path, capsys, monkeypatch):
    """Old: ``vsim run quickstart --metrics scenarios/quickstart.yaml`` replaced the bundled file with the metrics."""
    bundled = ROOT / "scenarios" / "quickstart.yaml"
    text = bundled.read_text()
    err = refused(["run", "quickstart", "--set", "duration_s=0.05", "--metrics", bundled], tmp_path, capsys, monkeypatch)
    assert "the input SCENARIO" in err and bundled.read_text() == text


def test_a_trial_index_beyond_the_sweeps_bound_is_refused(tmp_path, capsys, monkeypatch):
    """Old: no bound; index 2e9 built a table of 2e9 trials, past 4 GB of memory."""
    err = refused(["trial", ROOT / "scenarios" / "sweep_face_ibvs.yaml", "sweep_face_ibvs", "2000000000"],
                  tmp_path, capsys, monkeypatch)
    assert "INDEX 2000000000: a trial index, 0 to 999,999" in err


@pytest.mark.parametrize("name", ["study.json", "trials.parquet/figures"])
def test_sweep_figures_on_the_files_the_study_keeps_are_refused_before_it_runs(name, tmp_path, capsys, monkeypatch):
    """Old: --plots OUT/study.json was checked before the study wrote study.json; every trial ran, then a traceback."""
    scenario = quickstart_with(tmp_path, duration_s=0.2)
    err = refused(["sweep", scenario.name, "--trials", "1", "--workers", "1", "--out", "o", "--plots", f"o/{name}"],
                  tmp_path, capsys, monkeypatch)
    assert "is where the study keeps its" in err


def test_a_newline_in_a_path_stays_in_one_error_line(tmp_path, capsys, monkeypatch):
    err = refused(["run", QUICKSTART, "--metrics", "no\ndir/x.json"], tmp_path, capsys, monkeypatch)
    assert "no\\ndir" in err


def test_a_stdout_that_cannot_be_written_is_one_error_line(tmp_path):
    """Old: a traceback (OSError: No space left on device) when stdout was /dev/full."""
    with open("/dev/full", "w") as full:
        done = subprocess.run([sys.executable, "-m", "vsim", "run", str(QUICKSTART), "--set", "duration_s=0.05"],
                              stdout=full, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    assert done.returncode == 1 and done.stderr == "error: [Errno 28] No space left on device\n", done.stderr


@pytest.mark.parametrize("how", ["sigint", "sigterm"])
def test_a_run_stopped_part_way_writes_no_video_and_leaves_no_temporary(how, tmp_path, capsys, monkeypatch):
    """Old: Ctrl-C left the frames so far under the video's final name, SIGTERM its temporary file beside it."""
    import signal

    from vsim.run.video import VideoRecorder

    monkeypatch.chdir(tmp_path)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    steps = []
    on_step = VideoRecorder.on_step

    def stopping(self, sim, step):
        on_step(self, sim, step)
        steps.append(1)
        if len(steps) == 15:
            os.kill(os.getpid(), signal.SIGINT if how == "sigint" else signal.SIGTERM)

    monkeypatch.setattr(VideoRecorder, "on_step", stopping)
    try:
        status = main(["run", str(QUICKSTART), "--set", "duration_s=1", "--video", "v.mp4", "--metrics", "m.json"])
    finally:
        signal.signal(signal.SIGINT, previous)
    err = capsys.readouterr().err
    assert status == (130 if how == "sigint" else 128 + signal.SIGTERM), err
    assert err in ("error: interrupted\n", "error: SIGTERM: stopped\n")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("how", ["sigint", "sigterm"])
def test_a_signal_while_the_outputs_are_written_stops_after_the_whole_set(how, tmp_path, capsys, monkeypatch):
    """Old: SIGTERM or Ctrl-C while vsim run wrote its outputs left a part of them (the video, the metrics and one
    figure of six, no saved run). Now the signal waits until every output is written, then the command stops."""
    import signal

    from vsim.run import plots
    from vsim.run.plots import run_plot_files

    monkeypatch.chdir(tmp_path)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    save_figure = plots.save_figure
    saved = []

    def stopping(figure, path, dpi):
        saved.append(path)
        if len(saved) == 2:
            os.kill(os.getpid(), signal.SIGINT if how == "sigint" else signal.SIGTERM)
        return save_figure(figure, path, dpi)

    monkeypatch.setattr(plots, "save_figure", stopping)
    try:
        status = main(["run", str(QUICKSTART), "--set", "duration_s=1", "--metrics", "m.json", "--plots", "figs",
                       "--trajectory", "t.npz"])
    finally:
        signal.signal(signal.SIGINT, previous)
    err = capsys.readouterr().err
    assert status == (130 if how == "sigint" else 128 + signal.SIGTERM), err
    figures = sorted(path.name for path in run_plot_files("figs"))
    assert sorted(os.listdir(tmp_path)) == ["figs", "m.json", "t.npz"] and sorted(os.listdir("figs")) == figures


def test_a_view_sqpnp_cannot_take_is_solved_by_epnp_instead_of_a_traceback():
    """SQPnP asserts on model points within ~3 mm of each other (a 1 mm point cloud, which the schema accepts): no
    traceback, and EPnP's start, refined, gives the true pose (before EPnP was tried, that view had no pose)."""
    import numpy as np

    from vsim.camera import Camera
    from vsim.vision.pnp import estimate_pose

    camera = Camera.from_fovy(640, 480, 0.8)
    model = np.random.default_rng(0).normal(size=(8, 3)) * 1e-3
    pose, solved = estimate_pose(camera.project(model + [0.0, 0.0, 1.0])[None], np.ones((1, 8), dtype=bool), model, camera)
    assert solved.tolist() == [True]
    np.testing.assert_allclose(pose.d[0], [0.0, 0.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(pose.R[0], np.eye(3), atol=1e-9)


@pytest.mark.parametrize("script, arguments", [
    ("study_vision.py", ["--poses", "1", "--only", "polyhedron_face", "--json", "{blocked}/x.json"]),
    ("target_pictures.py", ["--out", "{blocked}/x"]),
    ("reference_runs.py", ["--out", "{blocked}/x.npz", "--only", "quickstart"]),
])
def test_the_scripts_check_their_outputs_before_they_run(tmp_path, script, arguments):
    """An output a script cannot write (under a file) is one error line and exit status 2 before anything runs,
    as vsim's own (vsim.cli.ScriptParser); it was a traceback, some after the whole run."""
    blocked = tmp_path / "a_file"
    blocked.write_text("")
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / script), *(a.format(blocked=blocked) for a in arguments)],
                          capture_output=True, text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and done.stderr.startswith("error: --")
    assert sorted(path.name for path in tmp_path.iterdir()) == ["a_file"]
