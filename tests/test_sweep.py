"""vsim sweep on the study engine: tables, grids, seeds, resume, and each way the old sweep lost or misreported work.

Every failure the old sweep showed (issue 18) is reproduced here as a new user would meet it and answered:
a rerun into a folder made by other settings, a worker killed, the main process killed or sent SIGTERM,
records in the folder that are not this study's, and a start no trial can use.
"""
import json
import math
import re
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import yaml

from vsim.camera import Camera
from vsim.cli import main
from vsim.run import sampling
from vsim.run.atomic import temporary_path
from vsim.run.scenario import RandomPoseSpec
from vsim.study import results
from vsim.study.engine import execute, prepare
from vsim.study.plan import BACKEND_COLUMNS
from vsim.study.spec import StudyError, load_study
from vsim.targets import PolyhedronFace

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "sweep_face_ibvs.yaml"
QUICKSTART = ROOT / "scenarios" / "quickstart.yaml"
SHORT = ["--set", "duration_s=1.0"]
LONG = ["--set", "duration_s=6", "--set", "termination.stop_on_convergence=false"]  # ~0.5-1 s a trial alone


def sweep(*argv) -> int:
    return main(["sweep", str(SCENARIO), "--quiet", *argv])


def table(out: Path) -> pd.DataFrame:
    return pd.read_parquet(out / "trials.parquet").sort_values(["condition", "trial"]).reset_index(drop=True)


def same_trials(a: pd.DataFrame, b: pd.DataFrame) -> bool:
    drop = [c for c in BACKEND_COLUMNS if c in a]
    return a.drop(columns=drop).equals(b.drop(columns=drop))


def test_a_grid_sweep_writes_one_flat_row_per_trial_readable_by_pandas(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["sweep", str(SCENARIO), "--trials", "3", "--workers", "1", "--out", str(out), *SHORT,
                 "--grid", "controller.gains.k=0.5,2", "--grid", "sensing.noise_px=0,3"]) == 0
    printed = capsys.readouterr().out
    frame = pd.read_parquet(out / "trials.parquet")  # the one line of pandas
    assert len(frame) == 12 and frame["key"].is_unique
    for column in ("study", "controller.gains.k", "sensing.noise_px", "seed", "termination", "final_position_error_m",
                   "initial_x", "initial_qw", "goal_z", "status"):
        assert column in frame
    assert sorted(frame["controller.gains.k"].unique()) == [0.5, 2.0]
    assert (frame.groupby("trial")["seed"].nunique() == 1).all()  # every condition's trial i has seed i
    assert frame[frame.trial == 0]["initial_x"].nunique() == 1  # ... and so the same start
    assert frame[frame.trial == 1]["initial_x"].iloc[0] != frame[frame.trial == 0]["initial_x"].iloc[0]
    summary = json.loads((out / "summary.json").read_text())
    assert [(row["controller.gains.k"], row["sensing.noise_px"], row["n"]) for row in summary] == [
        (0.5, 0, 3), (0.5, 3, 3), (2, 0, 3), (2, 3, 3)]
    assert "controller.gains.k" in printed and "12 of 12 trials finished" in printed


def test_a_trial_is_the_scenario_run_with_its_seed(tmp_path):
    """Trial i with seed S + i is exactly ``vsim run SCENARIO --set seed=S+i``."""
    from vsim.run.runner import run_scenario
    from vsim.run.scenario import load_scenario

    assert sweep("--trials", "2", "--seed", "5", "--workers", "1", "--out", str(tmp_path), *SHORT) == 0
    row = table(tmp_path).iloc[1]
    (alone,) = run_scenario(load_scenario(SCENARIO, ["duration_s=1.0", "seed=6"]))
    assert row["seed"] == 6
    for key, value in alone.metrics.to_dict().items():
        if key != "wall_time_s":
            assert (pd.isna(row[key]) if value is None else row[key] == value), key


def test_workers_and_batches_give_the_same_trials(tmp_path):
    assert sweep("--trials", "4", "--workers", "1", "--out", str(tmp_path / "one"), *SHORT) == 0
    assert sweep("--trials", "4", "--workers", "2", "--batch-size", "1", "--out", str(tmp_path / "two"), *SHORT) == 0
    one, two = table(tmp_path / "one"), table(tmp_path / "two")
    assert same_trials(one, two)
    assert two["worker"].nunique() == 2 and one["worker"].nunique() == 1


def test_resume_runs_only_the_missing_trials(tmp_path):
    study = load_study(SCENARIO, cli_set=["duration_s=1.0"], trials=2)
    first = execute(prepare(study, tmp_path), workers=1)
    assert first.ran == 2
    more = load_study(SCENARIO, cli_set=["duration_s=1.0"], trials=4)
    second = execute(prepare(more, tmp_path), workers=1)
    assert (second.reused, second.ran) == (2, 2)
    assert sorted(table(tmp_path)["trial"]) == [0, 1, 2, 3]


# -- the failures of the old sweep, each reproduced and answered ----------------------------------------


@pytest.mark.parametrize("change, named", [
    (["--seed", "7"], "seed: 0 in the folder, 7 here"),
    (["--set", "controller.gains.k=3"], "scenario.controller.gains.k: 1.0 in the folder, 3.0 here"),
    (["--other-scenario"], "study: sweep_face_ibvs in the folder, quickstart here"),
])
def test_a_rerun_with_other_settings_exits_2_naming_the_difference(tmp_path, capsys, change, named):
    """Old: ran nothing and reported the old summary as the new one. Now: exit 2 naming the difference, the folder
    untouched; with --force the old results are set aside and a new table is started."""
    out = tmp_path / "out"
    assert sweep("--trials", "2", "--workers", "1", "--out", str(out), *SHORT) == 0
    before = sorted(p.name for p in (out / "trials.parquet").iterdir())
    capsys.readouterr()
    scenario = QUICKSTART if change == ["--other-scenario"] else SCENARIO
    argv = ["sweep", str(scenario), "--trials", "2", "--workers", "1", "--out", str(out), "--quiet", *SHORT]
    argv += [] if change == ["--other-scenario"] else change
    assert main(argv) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and error.startswith("error: --out") and named in error and "--force" in error
    assert sorted(p.name for p in (out / "trials.parquet").iterdir()) == before
    assert main([*argv, "--force"]) == 0
    fresh = tmp_path / "fresh"
    assert main([*argv[:argv.index("--out") + 1], str(fresh), *argv[argv.index("--out") + 2:]]) == 0
    assert same_trials(table(out), table(fresh))  # the new table holds the new settings' trials only
    assert json.loads((out / "summary.json").read_text()) == json.loads((fresh / "summary.json").read_text())
    assert (out / "superseded" / "1" / "trials.parquet").is_dir()  # the old table, kept aside


@pytest.mark.slow
def test_a_killed_worker_is_recorded_and_its_trials_run_again_while_the_others_go_on(tmp_path):
    """Old: one worker killed aborted the sweep with a BrokenProcessPool traceback and lost the trials in flight."""
    study = load_study(SCENARIO, cli_set=LONG[1::2], trials=6)
    study.batch_size = 2
    killed = []

    def kill_the_first(kind, **details):
        if kind == "submitted" and not killed:
            worker = next(w for w in details["executor"].pool if w.batch is details["batch"])
            os.kill(worker.process.pid, signal.SIGKILL)
            killed.append(worker.process.pid)

    outcome = execute(prepare(study, tmp_path / "out"), workers=2, on_event=kill_the_first)
    frame = table(tmp_path / "out")
    assert len(frame) == 6 and frame["key"].is_unique and (frame["status"] == "ok").all()
    assert outcome.ran == 6 and frame["attempt"].tolist().count(1) == 2  # the lost batch's two trials, again
    events = [json.loads(line) for line in (tmp_path / "out" / "events.jsonl").read_text().splitlines()]
    (lost,) = [e for e in events if e["event"] == "worker_lost"]
    assert f"worker {killed[0]} died (signal SIGKILL)" == lost["reason"] and len(lost["trials"]) == 2
    execute(prepare(load_study(SCENARIO, cli_set=LONG[1::2], trials=6), tmp_path / "again"), workers=1)
    assert same_trials(frame, table(tmp_path / "again"))


def _wait_for_a_part(out: Path, process, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not list((out / "trials.parquet").glob("part-*.parquet")):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "no trial finished in time"
        time.sleep(0.1)


@pytest.mark.slow
@pytest.mark.parametrize("how", ["SIGTERM", "SIGINT", "SIGKILL"])
def test_stopping_the_main_process_ends_its_workers_and_keeps_the_finished_trials(tmp_path, how):
    """Old: after the main process was killed (or sent SIGTERM) its workers lived on and kept the caller's pipes
    open. Now SIGINT/SIGTERM end the workers, keep every finished trial and exit with one line; after SIGKILL the
    workers end themselves, so the caller's pipes close."""
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "vsim", "sweep", str(SCENARIO), "--trials", "4", "--workers", "2",
            "--batch-size", "1", "--out", str(out), "--quiet", *LONG]
    process = subprocess.Popen(  # SIGINT as a terminal gives it, where the test runner was started with it ignored
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    _wait_for_a_part(out, process)
    process.send_signal(getattr(signal, how))
    stdout, stderr = process.communicate(timeout=30)  # returns only once every holder of the pipes is gone
    kept = pd.read_parquet(out / "trials.parquet")
    assert 1 <= len(kept) < 4 and kept["key"].is_unique
    if how != "SIGKILL":
        assert process.returncode == 128 + getattr(signal, how)
        assert stderr.count("\n") == 1 and stderr.startswith(f"error: {how}: stopped; {len(kept)} of 4 trials")
    assert sweep("--trials", "4", "--workers", "2", "--batch-size", "1", "--out", str(out), *LONG) == 0  # the resume
    assert len(pd.read_parquet(out / "trials.parquet")) == 4


def _write_bytes(path: Path, payload: bytes) -> None:
    path.write_bytes(payload)


def test_records_that_are_not_this_studys_are_set_aside_and_their_trials_run_again(tmp_path):
    """Old: a line of trials.jsonl that was valid JSON but no trial record (a list, a dict without metrics, a string
    trial number, bytes that are not UTF-8) stopped every later resume with a traceback. Now such files and rows
    are set aside (DIR/rejected/), the trials they held run again, and the table stays readable."""
    out = tmp_path / "out"
    base = ["--trials", "4", "--workers", "1", "--batch-size", "1", "--out", str(out), *SHORT]
    assert sweep(*base) == 0
    parts = sorted((out / "trials.parquet").glob("part-*.parquet"))
    assert len(parts) == 4
    _write_bytes(parts[0], b'[1, 2, 3]\n')  # a list
    _write_bytes(parts[1], b'{"trial": 1, "seed": 1}\n')  # a dict without metrics
    rows = pq.read_table(parts[2]).to_pylist()
    pq.write_table(pa.table({"key": [rows[0]["key"]], "trial": ["two"]}), parts[2])  # a string trial number
    no_metrics = pq.read_table(parts[3]).to_pylist()
    no_metrics[0]["termination"] = None  # a record of this table's columns, but no metrics
    manifest = results.read_manifest(out)
    pq.write_table(results.to_table(no_metrics, manifest["columns"]), parts[3])
    _write_bytes(out / "trials.parquet" / "part-000077.parquet", b"\xff\xfe\x00not utf-8")
    outcome = execute(prepare(load_study(SCENARIO, cli_set=["duration_s=1.0"], trials=4, seed=0), out), workers=1)
    assert (outcome.reused, outcome.ran) == (0, 4)
    assert len(outcome.problems) == 5 and len(list((out / "rejected").iterdir())) == 5
    assert sweep(*base[:-2], "--out", str(tmp_path / "fresh"), *SHORT) == 0
    assert same_trials(table(out), table(tmp_path / "fresh"))


def test_a_part_an_interruption_cut_short_is_cleared_and_nothing_runs_again(tmp_path):
    """A run killed while writing a part leaves the atomic writer's hidden temporary beside the parts: a resume
    reads past it (no problem reported, the finished trials kept) and removes it; the report ignores it too."""
    out = tmp_path / "out"
    base = ["--trials", "2", "--workers", "1", "--batch-size", "1", "--out", str(out), *SHORT]
    assert sweep(*base) == 0
    part = sorted((out / "trials.parquet").glob("part-*.parquet"))[0]
    cut = temporary_path(part)
    cut.write_bytes(part.read_bytes()[:100])  # half a parquet file
    outcome = execute(prepare(load_study(SCENARIO, cli_set=["duration_s=1.0"], trials=2, seed=0), out), workers=1)
    assert (outcome.reused, outcome.ran, outcome.problems) == (2, 0, []) and not cut.exists()
    assert len(table(out)) == 2


def test_a_folder_not_made_by_a_study_is_refused_unless_forced(tmp_path, capsys):
    (tmp_path / "trials.jsonl").write_text('[1, 2]\n{"trial": "1"}\n')  # the old sweep's file
    assert sweep("--trials", "1", "--out", str(tmp_path), *SHORT) == 2
    assert "holds files not made by a study (trials.jsonl)" in capsys.readouterr().err
    assert sweep("--trials", "1", "--workers", "1", "--out", str(tmp_path), "--force", *SHORT) == 0
    assert (tmp_path / "superseded" / "1" / "trials.jsonl").exists()


@pytest.mark.parametrize("argv, named", [
    ([str(QUICKSTART), "--set", "initial.target_in_camera.position=[0, 0, -1]"], "behind the camera"),
    ([str(SCENARIO), "--set", "initial.random.margin_px=400"], "random: margin_px 400 leaves no pixel of the 640x480 image; accepted: below 240"),
    ([str(SCENARIO), "--grid", "sensing.noise_px=0,-1"], "sensing.noise_px=-1"),
    ([str(SCENARIO), "--grid", "controller.gains.k=1,1.0"], "run the same trials"),
    ([str(SCENARIO), "--grid", "controller.gains.k"], "--grid controller.gains.k: expected KEY=V1,V2"),
    ([str(SCENARIO), "--set", "referee.name=nope"], "unknown referee 'nope'"),
    ([str(SCENARIO), "--seed", str(2**63 - 1)], "--seed 9223372036854775807: accepted: 0 to 9223372036854775805"),
    ([str(SCENARIO), "--set", "sampler.name=123"], "sampler.name: expected a name, got 123; accepted: face_pairs"),
    ([str(SCENARIO), "--set", "referee.name=collections:OrderedDict"], "collections:OrderedDict is not a referee"),
    ([str(SCENARIO), "--set", "sampler.name=[1"], "--set sampler.name=[1: the value is not valid YAML"),
    ([str(SCENARIO), "--grid", "controller.gains.k=1,2", "--grid", "controller.gains.k=3"], "--grid controller.gains.k: given twice"),
    ([str(SCENARIO), "--grid", "controller.gains.k=1,1"], "grid.controller.gains.k: the value 1 is given twice"),  # old: "labels without '/'"
    ([str(SCENARIO), "--set", "seed=7"], "--set seed=7: a trial's seed is the study's seed plus its index"),  # old: ignored
    ([str(SCENARIO), "--grid", "seed=1,2"], "grid.seed: a trial's seed is the study's seed plus its index"),
])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, argv, named, capsys):
    """Old: a start behind the camera, or a random-start region no draw satisfies, gave exit 0 and a folder of
    'termination: error' trials. Now every condition's scenario, the grid and a first draw are checked first.
    (In-process: tests/test_bad_input.py checks the one line in a real process.)"""
    out = tmp_path / "never"
    assert main(["sweep", *argv, "--trials", "3", "--out", str(out)]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and error.startswith("error: ") and named in error, error
    assert not out.exists()


STUDY_FILES_REFUSED = {
    "a name that is a path": ({"name": "../../elsewhere"}, "name: must be one folder name (no /, not . or ..)"),
    "a name with control characters": ({"name": "a\tb\nc"}, "name: control characters (a newline, a tab, ...) are not accepted"),
    "a name with a dollar": ({"name": "$x$"}, "name: '$' would be read by the plots as mathtext"),
    "a negative seed": ({"seed": -5}, "seed: Input should be greater than or equal to 0"),
    "trials given as true": ({"trials": True}, "trials: expected a number, got true (YAML reads yes, no, on and off as booleans)"),
    "a seed given as yes": ({"seed": True}, "seed: expected a number, got true"),
    "trials given as a string": ({"trials": "2"}, "trials: expected a number, got the string '2'"),
    "a batch size given as true": ({"batch_size": True}, "batch_size: expected a number, got true"),
    "a part's trials given as true": (
        {"bases": None, "parts": [{"name": "a", "bases": [str(SCENARIO)], "trials": True}]},
        "parts.0: trials: expected a number, got true",
    ),
    "seeds past 2^63 - 1": ({"seed": 2**63 - 2, "trials": 3}, "seed 9223372036854775806: accepted: 0 to 9223372036854775805"),
    "a base level no grid has": (
        {"bases": {"ibvs": {"scenario": str(SCENARIO), "levels": {"noisey": {"duration_s": 2}}}},
         "grid": {"sensing": {"noisy": {"sensing.noise_px": 1}}}},
        "bases.ibvs.levels: 'noisey' is no level of the grid; accepted: noisy",
    ),
}


@pytest.mark.parametrize("case", sorted(STUDY_FILES_REFUSED))
def test_a_study_file_with_a_bad_field_exits_2_naming_it(case, tmp_path, capsys):
    changes, named = STUDY_FILES_REFUSED[case]
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump({"name": "s", "bases": [str(SCENARIO)], **changes}))
    out = tmp_path / "never"
    assert main(["sweep", str(path), "--out", str(out)]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and error.startswith("error: ") and named in error, error
    assert not out.exists()


def test_a_bundled_study_runs_from_any_folder(tmp_path, monkeypatch):
    """Old: `vsim sweep scenarios/studies/...` outside a checkout found the bundled study but looked for its bases
    beside the path as typed."""
    monkeypatch.chdir(tmp_path)
    study = load_study("scenarios/studies/paper002_sec4.yaml")
    assert all(base.path.is_file() and base.path.parent == ROOT / "scenarios" / "paper002" for part in study.parts for base in part.bases)


def test_a_random_region_no_draw_satisfies_is_given_up_after_max_draws(monkeypatch):
    """A margin that leaves the image's central 20 x 20 px, where the face (over 50 px across at 1.4 m) never
    fits: the sampler gives up after MAX_DRAWS candidates (20 here) with one line saying what to change."""
    monkeypatch.setattr(sampling, "MAX_DRAWS", 20)
    camera = Camera.from_fovy(640, 480, np.deg2rad(45.0))
    with pytest.raises(sampling.SamplingError, match="no pose with every feature in view was found in 20 draws; widen"):
        sampling.sample_poses(RandomPoseSpec(margin_px=230.0), camera, PolyhedronFace(), [np.random.default_rng(0)])


def test_report_prints_the_summary_and_writes_its_figures(tmp_path, capsys):
    assert sweep("--trials", "2", "--workers", "1", "--out", str(tmp_path), *SHORT, "--grid", "controller.gains.k=0.5,2") == 0
    capsys.readouterr()
    assert main(["report", str(tmp_path)]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert printed[1].split()[:3] == ["controller.gains.k", "n", "errors"] and len(printed) == 4
    figures = sorted(p.name for p in (tmp_path / "plots").iterdir())
    assert figures == ["counts.png", "termination.png"]
    assert all((tmp_path / "plots" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for name in figures)
    assert main(["report", str(tmp_path / "trials.parquet")]) == 2  # not a study folder
    (tmp_path / "plots" / "counts.png").unlink()
    (tmp_path / "plots" / "counts.png").mkdir()
    capsys.readouterr()
    assert main(["report", str(tmp_path)]) == 2  # a figure's path that is a folder, found before anything is written
    assert "counts.png is a directory; refused" in capsys.readouterr().err


def test_an_empty_tally_is_drawn_without_a_warning(tmp_path):
    """Old: `vsim report` on a study whose tallied column held nothing (every trial a success) printed
    matplotlib's "No artists with labels found to put in legend" warning. Now the empty tally's figure has no
    legend and nothing is printed."""
    import warnings

    from vsim.study.report import write_plots

    summary = [{"n": 3, "errors": 0, "success": 3, "other": {}}]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        written = write_plots(pd.DataFrame({"success": [True] * 3}), summary, {"counts": ["success"], "tally": ["other"]}, tmp_path)
    assert sorted(path.name for path in written) == ["counts.png", "other.png"]


def test_the_figures_draw_labels_with_dollars_as_written(tmp_path):
    """Old: a base label or level such as `$\\badcmd{$` ran every trial, then crashed drawing the figures (and
    `vsim report` too): matplotlib read the tick labels, legends and titles as mathtext. Now they are plain text."""
    from vsim.study.report import write_plots

    odd = "$\\badcmd{$"
    frame = pd.DataFrame({"base": [odd] * 2, odd: [True, False], "t": [1.0, 2.0], "other": [odd, "b"]})
    summary = [{"base": odd, "n": 2, "errors": 0, odd: 1, "other": {odd: 1, "b": 1}}]
    spec = {"rows": ["base"], "counts": [odd], "tally": ["other"], "median": ["t"]}
    written = write_plots(frame, summary, spec, tmp_path)
    assert sorted(path.name for path in written) == ["counts.png", "other.png", "t.png"]


def test_the_readmes_study_of_three_lines_runs_as_written(tmp_path):
    readme = (ROOT / "README.md").read_text()
    block = readme[readme.index("## Studies"):].split("```yaml\n", 1)[1].split("```", 1)[0]
    assert len(block.strip().splitlines()) == 3
    path = tmp_path / "my-study.yaml"
    path.write_text(block.replace("../sweep_face_ibvs.yaml", str(SCENARIO)))
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--trials", "1", "--out", str(out), "--workers", "1", "--quiet", *SHORT]) == 0
    frame = table(out)
    assert len(frame) == 6 and frame["study"].eq("my-study").all()
    assert sorted(set(zip(frame["controller.gains.k"], frame["sensing.noise_px"]))) == [
        (0.5, 0), (0.5, 3), (1, 0), (1, 3), (2, 0), (2, 3)]


class _LosesEveryBatch:
    """An executor whose worker dies on every batch (the engine's side of a loss, without killing anything)."""

    workers = 1
    interruptible = True

    def __init__(self):
        self.queue, self.submitted = [], []

    free = property(lambda self: 0 if self.queue else 1)
    busy = property(lambda self: len(self.queue))

    def submit(self, batch):
        self.queue.append(batch)
        self.submitted.append([trial.attempt for trial in batch.trials])

    def wait(self):
        from vsim.study.executors import Finished

        return [Finished(self.queue.pop(0), None, "worker 1 died (signal SIGKILL)")]

    def close(self, cancel=False):
        self.queue.clear()


def test_a_trial_whose_worker_dies_twice_is_recorded_as_an_error_and_run_again_on_resume(tmp_path, monkeypatch, capsys):
    from vsim.study import engine

    lossy = _LosesEveryBatch()
    monkeypatch.setattr(engine, "make_executor", lambda *args: lossy)
    study = load_study(SCENARIO, cli_set=["duration_s=1.0"], trials=2)
    outcome = execute(prepare(study, tmp_path), workers=1)
    assert lossy.submitted == [[0, 0], [1], [1]]  # the batch, then each of its trials once more
    assert [row["status"] for row in outcome.rows] == ["error", "error"]
    assert all(row["error"] == "worker lost twice: worker 1 died (signal SIGKILL)" for row in outcome.rows)
    assert all(row["termination"] == "error" for row in outcome.rows)  # as the README says (old: None)
    assert main(["report", str(tmp_path)]) == 0  # the report counts them (old: its errors column was always 0)
    printed = capsys.readouterr().out.splitlines()
    assert "0 of 2 trials finished, 2 could not run" in printed[0]
    assert json.loads((tmp_path / "summary.json").read_text())[0]["errors"] == 2
    monkeypatch.undo()
    again = execute(prepare(load_study(SCENARIO, cli_set=["duration_s=1.0"], trials=2), tmp_path), workers=1)
    assert (again.reused, again.ran) == (0, 2) and all(row["status"] == "ok" for row in again.rows)


@pytest.mark.parametrize("argv, named", [
    (["--address", "127.0.0.1:6379"], "--address: only with --backend ray"),
    (["--backend", "ray"], "--backend ray: ray is not installed; pip install -e '.[ray]' in vsim's checkout (or pip install ray)"),
])
def test_a_backend_that_cannot_run_exits_2_and_writes_nothing(tmp_path, capsys, monkeypatch, argv, named):
    monkeypatch.setitem(sys.modules, "ray", None)  # as where ray is not installed
    out = tmp_path / "never"
    assert sweep("--trials", "1", "--out", str(out), *SHORT, *argv) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and error == f"error: {named}\n"
    assert not out.exists()


def test_a_folder_named_ray_is_no_ray(tmp_path, capsys, monkeypatch):
    """Old: with a folder ray/ on the path (Ray's /tmp/ray, python -m vsim from /tmp), `import ray` gave a namespace
    package and --backend ray was an AttributeError traceback."""
    import types

    monkeypatch.setitem(sys.modules, "ray", types.ModuleType("ray"))
    assert sweep("--trials", "1", "--out", str(tmp_path / "never"), *SHORT, "--backend", "ray") == 2
    assert capsys.readouterr().err.startswith("error: --backend ray: ray is not installed;")
    assert not (tmp_path / "never").exists()


def test_sweep_help_names_every_registered_sampler_and_referee(capsys):
    """`vsim sweep --help` prints vsim/study/spec.py's docstring, which lists the samplers and referees by name."""
    from vsim.study import parts

    assert main(["sweep", "--help"]) == 0
    help_text = capsys.readouterr().out
    parts._load_builtins()
    samplers, rest = help_text.split("Samplers: ")[1].split("Referees: ")
    referees = rest.split("Or your own")[0]
    assert set(re.findall(r"``(\w+)``", samplers)) == set(parts._SAMPLERS)
    assert set(re.findall(r"``(\w+)``", referees)) == set(parts._REFEREES)


def test_a_backend_error_is_the_only_line_even_with_the_progress_bar(tmp_path, capsys):
    """Old: the bar was drawn before the backend started, so its refusal came after the bar, mid-line."""
    out = tmp_path / "never"
    assert main(["sweep", str(SCENARIO), "--trials", "1", "--out", str(out), "--address", "127.0.0.1:6379"]) == 2
    assert capsys.readouterr().err == "error: --address: only with --backend ray\n"


def test_progress_to_a_log_is_plain_lines(tmp_path, capfd):
    """Old: with stderr a file or a pipe, tqdm redrew its bar there: one line of 22 carriage returns for 40 trials,
    which tail -f and grep cannot read. Now a plain line at most a minute apart, and at the end."""
    argv = ["sweep", str(SCENARIO), "--trials", "3", "--workers", "1", "--batch-size", "1", "--out", str(tmp_path / "out")]
    assert main([*argv, *SHORT]) == 0
    err = capfd.readouterr().err
    assert "\r" not in err and err.splitlines()[0].startswith("trials: 3/3 (")


def test_a_ray_address_nobody_answers_is_refused_at_once():
    """Ray retries such an address for minutes; the executor asks the port first."""
    from vsim.study.executors import _require_listening
    from vsim.study.spec import StudyError

    with pytest.raises(StudyError, match=r"--address 127.0.0.1:1: nothing answers there \(Connection refused\)"):
        _require_listening("127.0.0.1:1", "--address")
    _require_listening("auto", "--address")  # left to Ray


def test_ray_without_an_address_takes_ray_address_and_names_it(monkeypatch):
    """Old: with RAY_ADDRESS set, vsim passed num_cpus to a connection Ray refuses, and blamed '--address None'."""
    pytest.importorskip("ray")
    from vsim.study.executors import RayExecutor
    from vsim.study.spec import StudyError

    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:1")
    with pytest.raises(StudyError, match=r"^RAY_ADDRESS 127.0.0.1:1: nothing answers there"):
        RayExecutor(num_cpus=2)


def test_a_trial_errors_text_says_where_it_was_raised():
    from vsim.study.worker import describe

    def controller_step():
        raise RuntimeError("boom")

    try:
        controller_step()
    except RuntimeError as error:
        text = describe(error)
    assert text.startswith("RuntimeError: boom (at test_sweep.py:") and text.endswith(" in controller_step)")


def test_a_grid_that_gains_a_real_level_keeps_the_whole_number_trials(tmp_path):
    """Old: k=1,4 then k=1,4,2.5 set aside every finished part (its column int64, the study's now double) and ran
    them all again."""
    assert sweep("--trials", "1", "--workers", "1", "--out", str(tmp_path), *SHORT, "--grid", "controller.gains.k=1,4") == 0
    outcome = execute(prepare(load_study(SCENARIO, grid=["controller.gains.k=1,4,2.5"], cli_set=SHORT[1:], trials=1), tmp_path), workers=1)
    assert (outcome.reused, outcome.ran) == (2, 1) and not (tmp_path / "rejected").exists()
    assert sorted(table(tmp_path)["controller.gains.k"]) == [1.0, 2.5, 4.0]


def test_a_folder_records_the_code_that_ran_it_and_notes_another(tmp_path, capsys):
    from vsim.resources import code_version

    assert sweep("--trials", "1", "--workers", "1", "--out", str(tmp_path), *SHORT) == 0
    manifest = json.loads((tmp_path / "study.json").read_text())
    assert manifest["vsim"] == [code_version()]
    manifest["vsim"] = ["0.0.1+an-older-commit"]
    (tmp_path / "study.json").write_text(json.dumps(manifest))
    capsys.readouterr()
    assert sweep("--trials", "2", "--workers", "1", "--out", str(tmp_path), *SHORT) == 0
    assert "its trials were run by vsim 0.0.1+an-older-commit; this is vsim " in capsys.readouterr().err
    assert json.loads((tmp_path / "study.json").read_text())["vsim"] == ["0.0.1+an-older-commit", code_version()]


def test_two_different_uncommitted_edits_are_two_versions(tmp_path):
    """Old: any uncommitted change read '<commit>-dirty', so a study run with one edit of a law and resumed with
    another recorded one version and gave no note."""
    import shutil
    import subprocess
    import sys

    root = Path(__file__).resolve().parent.parent
    if shutil.which("git") is None or not (root / ".git").exists():
        pytest.skip("needs a git checkout")
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", str(root), str(clone)], check=True)

    def version() -> str:
        code = "from vsim.resources import code_version; print(code_version())"
        env = {**os.environ, "PYTHONPATH": str(clone)}
        done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, check=True)
        return done.stdout.strip()

    clean = version()
    (clone / "README.md").write_text((clone / "README.md").read_text() + "\nan edit outside the package\n")
    assert version() == clean  # old: -dirty.e3b0c442 (the hash of no change to the package)
    law = clone / "vsim" / "math" / "projection.py"
    law.write_text(law.read_text() + "\n# one edit\n")
    first = version()
    law.write_text(law.read_text() + "# another\n")
    second = version()
    assert "-dirty" not in clean and first.startswith(clean + "-dirty.") and second.startswith(clean + "-dirty.")
    assert first != second


def test_a_narrower_grid_or_only_keeps_the_folders_trials(tmp_path, capsys):
    """Old: --grid k=0.5,1,2 then --only '*k=1' typed the k column int64 from the one condition left, set every
    part file aside (double) and ran k=1 again; and after --only '*k=1', --only '*k=2' was refused as other
    settings though the folder held k=2's trials."""
    grid = ["--grid", "controller.gains.k=0.5,1,2"]
    base = ["--trials", "2", "--workers", "1", "--out", str(tmp_path), "--quiet", *SHORT, *grid]
    assert sweep(*base) == 0
    for only in ("*k=1", "*k=2", "*k=0.5"):
        outcome = execute(prepare(load_study(SCENARIO, grid=grid[1:], cli_set=SHORT[1:], trials=2), tmp_path, only=[only]), workers=1)
        assert (outcome.reused, outcome.ran) == (2, 0), only
    assert not (tmp_path / "rejected").exists() and len(table(tmp_path)) == 6
    narrower = load_study(SCENARIO, grid=["controller.gains.k=1,2"], cli_set=SHORT[1:], trials=2)
    outcome = execute(prepare(narrower, tmp_path), workers=1)
    assert (outcome.reused, outcome.ran) == (4, 0) and not (tmp_path / "rejected").exists()


def test_a_null_level_is_one_row_and_a_table_without_trials_draws_nothing(tmp_path):
    """Old: sensing.rate_hz=null,20 summarised as three rows of n=1 for null (each NaN its own key), and per level
    without the null level; a summary without rows drew empty figures with matplotlib's warnings."""
    import warnings

    from vsim.study.report import load_table, summarize, write_plots

    assert sweep("--trials", "2", "--workers", "1", "--out", str(tmp_path), *SHORT, "--grid", "sensing.rate_hz=null,20") == 0
    frame, manifest, _ = load_table(tmp_path)
    summary = summarize(frame, manifest["report"])
    assert [row["n"] for row in summary] == [2, 2]
    # old: the per-level count (pandas' groupby) dropped the null level's trials and named the other 20.0
    (whole,) = summarize(frame, {"per_level": {"sensing.rate_hz": "converged"}})
    assert {level: trials for level, (_, trials) in whole["converged by sensing.rate_hz"].items()} == {"null": 2, "20": 2}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert write_plots(frame.iloc[:0], [], manifest["report"], tmp_path / "empty") == []


def test_one_trial_of_a_sweep_runs_again_alone_with_the_tables_numbers(tmp_path, capsys):
    """`vsim trial` replays a row: the same draw, seed and referee, so its metrics are the table's, here with a
    video (old: no way to rerun a row, the --set values and the studies' own draws are not in it)."""
    grid = ["--grid", "controller.gains.k=0.5,2"]
    assert sweep("--trials", "2", "--workers", "1", "--out", str(tmp_path / "out"), *SHORT, *grid) == 0
    row = table(tmp_path / "out").set_index(["condition", "trial"]).loc[("sweep_face_ibvs/controller.gains.k=2", 1)]
    metrics, video = tmp_path / "trial.json", tmp_path / "trial.mp4"
    argv = ["trial", str(SCENARIO), "sweep_face_ibvs/controller.gains.k=2", "1", *SHORT, *grid, "--quiet"]
    assert main([*argv, "--metrics", str(metrics), "--video", str(video)]) == 0
    replayed = json.loads(metrics.read_text())
    assert replayed["key"] == row["key"] and video.stat().st_size > 0
    for name in ("final_position_error_m", "final_rotation_error_deg", "path_length_m", "steps", "termination"):
        assert replayed[name] == row[name], name
    capsys.readouterr()
    assert main(["trial", str(SCENARIO), "nope", "0", *SHORT]) == 2
    assert capsys.readouterr().err.startswith("error: CONDITION nope: not a condition of study sweep_face_ibvs; its conditions: ")


def test_the_readmes_own_study_runs_from_any_folder(tmp_path, monkeypatch):
    """Old: its base was a path relative to scenarios/studies/, so the three lines saved anywhere else failed."""
    readme = (ROOT / "README.md").read_text()
    block = re.search(r"A study of your own.*?```yaml\n(.*?)```", readme, re.S).group(1)
    (tmp_path / "my-study.yaml").write_text(block)
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", "my-study.yaml", "--trials", "1", "--workers", "1", "--quiet", "--only", "*k=0.5*noise_px=0*",
                 "--set", "duration_s=0.3"]) == 0
    assert len(pd.read_parquet(tmp_path / "runs" / "my-study" / "trials.parquet")) == 1


@pytest.mark.parametrize("effect", ["image_noise=3", "exposure=1.5", "gamma=2.2", "exposure_time_s=0.01", "distortion=[-0.1, 0]"])
def test_a_rendered_study_with_the_cameras_image_effects_passes_the_checks(effect, tmp_path):
    """The checks build each condition's scenario with the analytic sensor (no GL context in the parent): the
    image effects, which only the rendered sensor takes, are left out of that copy (they were refused)."""
    study = load_study(SCENARIO, cli_set=["sensing.mode=rendered", f"sensing.{effect}"], trials=1)
    assert prepare(study, tmp_path / "out").plan.conditions


def study_at(tmp_path, text: str):
    path = tmp_path / "study.yaml"
    path.write_text(text.replace("BASE", str(SCENARIO)))
    return path


REFUSED_STUDIES = {
    "two conditions of one id": (
        "name: s\nbases: {ibvs: BASE}\ngrid:\n  A: {'p/q': {controller.gains.k: 0.5}, p: {controller.gains.k: 1.0}}\n"
        "  B: {r: {sensing.noise_px: 0}, 'q/r': {sensing.noise_px: 1}}\n",
        "grid: two conditions are named ibvs/p/q/r (levels A: p/q, B: r and A: p, B: q/r)",
    ),
    "an axis named seed": (
        "name: s\nbases: {ibvs: BASE}\ngrid:\n  seed: {lo: {controller.gains.k: 0.5}, hi: {controller.gains.k: 1.0}}\n",
        "grid: the axis or column 'seed' has the name of a column vsim writes",
    ),
    "a level column named initial_x": (
        "name: s\nbases: {ibvs: BASE}\ngrid:\n  g: {a: {set: {controller.gains.k: 0.5}, columns: {initial_x: 1}}}\n",
        "grid: the axis or column 'initial_x' has the name of a column vsim writes",
    ),
    "two bases of one file name": (
        "name: s\nbases: [BASE, ../study/../BASE_again/sweep_face_ibvs.yaml]\n",
        "study.bases: two files are named sweep_face_ibvs (its label)",
    ),
    "more trials than a sweep holds": ("name: s\nbases: {ibvs: BASE}\ntrials: 99999999999\n", "trials: Input should be less than or equal to 1000000"),
    "a column beyond 64 bits": (
        "name: s\nbases: {ibvs: BASE}\ngrid:\n  g: {a: {set: {controller.gains.k: 0.5}, columns: {tag: 99999999999999999999}}}\n",
        "grid.g.a.columns.tag: 99999999999999999999 does not fit the table's 64-bit integers",
    ),
    "the median of a word": ("name: s\nbases: {ibvs: BASE}\nreport: {median: [termination]}\n", "report.median: 'termination' is a string column; median takes int64 or double columns"),
    "a seed in the study's set": ("name: s\nbases: {ibvs: BASE}\nset: {seed: 3}\n", "set.seed: a trial's seed is the study's seed plus"),
    "a seed in a level": (
        "name: s\nbases: {ibvs: BASE}\ngrid:\n  g: {a: {seed: 3}, b: {controller.gains.k: 2}}\n", "grid.g.a.seed: a trial's seed is"
    ),
    "a seed in a base's level": (
        "name: s\nbases: {ibvs: {scenario: BASE, levels: {a: {seed: 1}}}}\ngrid:\n  g: {a: {controller.gains.k: 2}}\n",
        "study.bases.ibvs.levels.a.seed: a trial's seed is",
    ),
    "a base file that is not there": ("name: s\nbases: {ibvs: no_such_file}\n", "bases.ibvs: file not found: "),  # old: "scenario: file ..."
    "a misspelt field of a base": (  # old: "a base is a scenario file (or a bundled name), ..."
        "name: s\nbases: {a: {scenaro: BASE}}\n", "bases.a.scenaro: unknown field; accepted: levels, scenario"
    ),
    "a count of a word": ("name: s\nbases: {ibvs: BASE}\nreport: {counts: [termination]}\n", "report.counts: 'termination' is a string column; counts takes bool columns"),
    "a level's misspelt columns": (  # old: read as overrides, "set: unknown field; accepted: camera, ..."
        "name: s\nbases: {ibvs: BASE}\ngrid:\n  s: {a: {set: {sensing.noise_px: 1}, column: {c: 1}}}\n",
        "grid.s.a.column: unknown key beside set and columns",
    ),
}


@pytest.mark.parametrize("case", sorted(REFUSED_STUDIES))
def test_study_files_that_would_run_the_wrong_trials_or_fail_after_them_are_refused(case, tmp_path):
    from vsim.study.spec import StudyError

    text, expected = REFUSED_STUDIES[case]
    with pytest.raises(StudyError) as raised:
        prepare(load_study(study_at(tmp_path, text)), tmp_path / "out")
    assert expected in str(raised.value)
    assert not (tmp_path / "out").exists()


def test_a_relabelled_level_is_refused_on_resume_and_parts_run_apart_share_one_table(tmp_path):
    """Renaming a level left the folder's rows under the old labels (the table and `vsim trial` disagreed); the
    parts of one study run with --only one by one keep each other's trials (their columns differ)."""
    from vsim.study.spec import StudyError

    levels = "name: s\ntrials: 1\nset: {duration_s: 0.1}\nbases: {ibvs: BASE}\ngrid:\n  speed: {LO: {controller.gains.k: 0.5}}\n"
    execute(prepare(load_study(study_at(tmp_path, levels.replace("LO", "lo"))), tmp_path / "out"), workers=1)
    with pytest.raises(StudyError, match=r"condition ibvs/slow: its trials are in the folder as condition ibvs/lo"):
        prepare(load_study(study_at(tmp_path, levels.replace("LO", "slow"))), tmp_path / "out")
    parts = ("name: p\ntrials: 1\nset: {duration_s: 0.1}\nparts:\n  - {name: A, bases: {ibvs: BASE}, grid: {controller.gains.k: [0.5]}}\n"
             "  - {name: B, bases: {ibvs: BASE}, grid: {sensing.noise_px: [1]}}\n")
    path = study_at(tmp_path, parts)
    for only in ("A/*", "B/*"):
        execute(prepare(load_study(path), tmp_path / "parts", only=[only]), workers=1)
    rows, problems = results.load_rows(tmp_path / "parts", prepare(load_study(path), tmp_path / "parts").plan.columns)
    assert sorted(row["part"] for row in rows.values()) == ["A", "B"] and not problems
    assert not (tmp_path / "parts" / "rejected").exists()


def test_report_on_a_study_json_without_its_fields_is_no_study_folder(tmp_path, capsys):
    """Old: a study.json that is not JSON, or without its fields, read as "no study.json made by vsim sweep"."""
    for text in (json.dumps({"format": results.FORMAT, "study": "x"}), "{bad"):
        (tmp_path / "study.json").write_text(text)
        assert main(["report", str(tmp_path)]) == 2
        assert capsys.readouterr().err == (f"error: report {tmp_path}: not a study folder (its study.json is not one vsim "
                                           "sweep wrote: not JSON, or without a study's fields)\n")


class _InterruptedInWait:
    """An executor like Ray's (its wait cannot be interrupted by an exception): a Ctrl-C arrives during the wait
    that returns a finished batch."""

    workers, interruptible = 1, False

    def __init__(self):
        self.queue = []

    free = property(lambda self: 0 if self.queue else 1)
    busy = property(lambda self: len(self.queue))

    def submit(self, batch):
        self.queue.append(batch)

    def wait(self):
        from vsim.study.executors import Finished
        from vsim.study.worker import run_batch

        batch = self.queue.pop(0)
        rows = run_batch(batch)
        os.kill(os.getpid(), signal.SIGINT)
        return [Finished(batch, rows)]

    def close(self, cancel=False):
        self.queue.clear()


def test_a_ctrl_c_during_a_wait_that_cannot_be_interrupted_keeps_what_the_wait_returned(tmp_path, monkeypatch):
    from vsim.study import engine
    from vsim.study.spec import Interrupted

    monkeypatch.setattr(engine, "make_executor", lambda *args: _InterruptedInWait())
    prepared = prepare(load_study(SCENARIO, cli_set=["duration_s=0.2"], trials=2), tmp_path / "out")
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # as where the test runner ignores SIGINT
    try:
        with pytest.raises(Interrupted):
            execute(prepared, workers=1)
    finally:
        signal.signal(signal.SIGINT, previous)
    rows, _ = results.load_rows(tmp_path / "out", prepared.plan.columns)
    assert len(rows) == 2  # the batch the wait returned, written before the stop (was: 0 kept)


def test_a_second_sweep_on_a_folder_being_written_is_refused(tmp_path):
    """Old: two sweeps on one --out (--only A and --only B in two terminals) each numbered their part files from
    the same last one; the later rename replaced the earlier's part, both reported every trial finished, and one's
    rows were gone."""
    out = tmp_path / "out"
    prepared = prepare(load_study(SCENARIO, cli_set=["duration_s=0.2"], trials=2), out)
    out.mkdir()
    with results.held_alone(out):  # another sweep writing to it
        with pytest.raises(StudyError, match=f"^--out {out}: another vsim sweep is writing to it; wait for it to end"):
            execute(prepared, workers=1)
        assert sorted(path.name for path in out.iterdir()) == [".lock"]  # nothing written
    again = prepare(load_study(SCENARIO, cli_set=["duration_s=0.2"], trials=2), out)  # the lock file alone is no result
    assert len(execute(again, workers=1).rows) == 2


def test_a_changed_column_or_renamed_axis_is_refused_and_a_folder_without_columns_resumes(tmp_path):
    """Old: a level's column relabelled (two_px -> three_px) was accepted and the rows kept the old label; an axis
    renamed, or a column added, set every part file aside with a note and ran every trial again. A folder written
    before the identity held the columns resumes as it did."""
    levels = ("name: s\ntrials: 1\nset: {duration_s: 0.1}\nbases: {ibvs: BASE}\ngrid:\n  AXIS:\n"
              "    noisy: {set: {sensing.noise_px: 2}, columns: {noise_label: LABEL}}\n")
    made = levels.replace("AXIS", "sensing").replace("LABEL", "two_px")
    execute(prepare(load_study(study_at(tmp_path, made)), tmp_path / "out"), workers=1)
    for axis, label, where in (("sensing", "three_px", "columns.noise_label: two_px in the folder, three_px here"),
                               ("noise", "two_px", "columns.sensing: noisy in the folder, (unset) here")):
        with pytest.raises(StudyError, match=re.escape(f"condition ibvs/noisy: {where}")):
            prepare(load_study(study_at(tmp_path, levels.replace("AXIS", axis).replace("LABEL", label))), tmp_path / "out")
    manifest = json.loads((tmp_path / "out" / "study.json").read_text())
    for condition in manifest["identity"]["conditions"].values():
        del condition["columns"], condition["gains"]
    (tmp_path / "out" / "study.json").write_text(json.dumps(manifest))
    again = execute(prepare(load_study(study_at(tmp_path, made)), tmp_path / "out"), workers=1)
    assert (again.reused, again.ran) == (1, 0) and not (tmp_path / "out" / "rejected").exists()


def test_a_changed_default_gain_is_refused_on_resume(tmp_path, monkeypatch):
    """Old: the trial keys hash the gains as the file writes them; a controller's default changed in the code (the
    study's runs now other runs) was resumed, every old row reused."""
    from vsim.controllers.ibvs import IBVS

    study = load_study(SCENARIO, cli_set=["duration_s=0.1", "controller.gains={}"], trials=1)
    execute(prepare(study, tmp_path / "out"), workers=1)
    monkeypatch.setattr(IBVS, "default_gains", {**IBVS.default_gains, "k": 0.25})
    with pytest.raises(StudyError, match=r"condition \S+: gains.k: 0.5 in the folder, 0.25 here"):
        prepare(load_study(SCENARIO, cli_set=["duration_s=0.1", "controller.gains={}"], trials=1), tmp_path / "out")


def study_with_parts(tmp_path, monkeypatch, modules: dict[str, str], body: str, duration_s: float = 0.1) -> Path:
    """A study file under tmp_path whose samplers or referees (``module:Class``) come from ``modules`` ({name:
    source}, written beside it, on this process's path and its workers'); ``body`` its YAML after its name and
    duration, BASES standing for the face IBVS base."""
    for name, source in modules.items():
        (tmp_path / f"{name}.py").write_text(source)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    study = tmp_path / "study.yaml"
    study.write_text(f"name: parts\nset: {{duration_s: {duration_s}}}\n" + body.replace("BASES", f"bases: {{ibvs: {SCENARIO}}}"))
    return study


def counted_runs(monkeypatch) -> list[int]:
    """The sizes of the groups the worker simulates from now on, in order."""
    from vsim.study import worker

    runs, simulate = [], worker._simulate
    monkeypatch.setattr(worker, "_simulate", lambda batch, group, *a: runs.append(len(group)) or simulate(batch, group, *a))
    return runs


BAD_CELLS = """
import math
from vsim.study.parts import Referee

class Cells(Referee):
    name = "cells"
    columns = {"hits": int, "flag": bool}

    def score(self, world, result):
        case = result.seed % 4
        return {"hits": {0: 3, 1: 2.7, 2: math.nan, 3: 4}[case], "flag": "no" if case == 3 else True}
"""


def test_a_referee_value_its_column_cannot_hold_is_that_trials_error(tmp_path, monkeypatch):
    """Old: the values were cast to the columns' types when the part was written, in the sweep's own process:
    int(nan) stopped the whole sweep with a traceback (and again on every resume), 2.7 was stored as 2 and "no"
    as True. Now the trial is an error row naming the column and the value; the others are as they were."""
    study = study_with_parts(tmp_path, monkeypatch, {"badcells": BAD_CELLS}, "BASES\nreferee: {name: 'badcells:Cells'}\n", 0.3)
    outcome = execute(prepare(load_study(study, trials=8), tmp_path / "out"), workers=1)
    errors = {row["seed"] % 4: row["error"] for row in outcome.rows if row["status"] == "error"}
    assert errors == {
        1: "referee cells column hits: 2.7 is not a whole number",
        2: "referee cells column hits: nan is not a whole number",
        3: "referee cells column flag: 'no' is not true or false",
    }
    kept = [row for row in outcome.rows if row["seed"] % 4 == 0]
    assert len(outcome.rows) == 8 and len(kept) == 2 and all(row["hits"] == 3 and row["flag"] is True for row in kept)


FAILING_REFEREE = """
from vsim.study.parts import Referee

class FailsOnSeed5(Referee):
    name = "fails_on_seed_5"

    def score(self, world, result):
        if result.seed == 5:
            raise RuntimeError("seed 5")
        return {}
"""


def test_the_trials_beside_a_failing_one_stay_batched(tmp_path, monkeypatch):
    """Old: a group of 16 with one faulty trial was run again trial by trial (16 more runs, 5x the group's time at
    64); now as halves, recursively (8 runs more here), and the other trials' rows are those of a clean run."""
    study = study_with_parts(tmp_path, monkeypatch, {"failing": FAILING_REFEREE}, "BASES\nreferee: {name: 'failing:FailsOnSeed5'}\n", 0.3)
    runs = counted_runs(monkeypatch)
    outcome = execute(prepare(load_study(study, trials=16), tmp_path / "out"), workers=1)
    assert runs == [16, 8, 8, 4, 4, 2, 2, 1, 1]  # seed 5 is trial 5: 0-15; 0-7, 8-15; 0-3, 4-7; 4-5, 6-7; 4, 5
    assert [row["seed"] for row in outcome.rows if row["status"] == "error"] == [5]
    clean = execute(prepare(load_study(SCENARIO, cli_set=["duration_s=0.3"], trials=16), tmp_path / "clean"), workers=1)
    for failed, row in zip(outcome.rows, clean.rows):
        if failed["seed"] != 5:
            assert failed["final_position_error_m"] == row["final_position_error_m"] and failed["steps"] == row["steps"]


def test_a_trial_that_fails_again_on_each_resume_leaves_no_copies(tmp_path, monkeypatch):
    """Old: every resume copied each part file holding an error row into rejected/ (4 copies after one resume, 12
    after three), and a repeated record was reported as a trial to run again."""
    study = study_with_parts(tmp_path, monkeypatch, {"failing": FAILING_REFEREE}, "BASES\nreferee: {name: 'failing:FailsOnSeed5'}\n", 0.1)
    out = tmp_path / "out"
    execute(prepare(load_study(study, trials=6), out), workers=1)
    for _ in range(2):
        again = execute(prepare(load_study(study, trials=6), out), workers=1)
        assert (again.reused, again.ran) == (5, 1) and not (out / "rejected").exists()
        assert len(again.problems) == 1 and again.problems[0].endswith(": 1 trial(s) that could not run (run again)")
    part = next(path for path in sorted((out / "trials.parquet").glob("part-*.parquet")) if "ok" in pq.read_table(path).column("status").to_pylist())
    (out / "trials.parquet" / "part-000099.parquet").write_bytes(part.read_bytes())
    rows, problems = results.load_rows(out, prepare(load_study(study, trials=6), out).plan.columns)
    assert problems[-1] == f"part-000099.parquet: {len(pq.read_table(part))} repeated record(s) of trials the folder holds (dropped)"
    assert len(rows) == 5 and len(problems) == 2  # the failing trial's error row, and the repeats


ALL_FAIL = """
from vsim.study.parts import Referee

class AlwaysFails(Referee):
    name = "always_fails"

    def score(self, world, result):
        raise RuntimeError("a referee bug")
"""


def test_a_group_that_fails_throughout_runs_its_trials_alone_after_one_split(tmp_path, monkeypatch):
    """Halving a group whose every trial fails ran 2n - 1 groups (127 for 64, 3x the time of trial by trial); once
    both halves fail, each trial runs alone: n + 3 runs."""
    study = study_with_parts(tmp_path, monkeypatch, {"allfail": ALL_FAIL}, "BASES\nreferee: {name: 'allfail:AlwaysFails'}\n")
    runs = counted_runs(monkeypatch)
    outcome = execute(prepare(load_study(study, trials=8), tmp_path / "out"), workers=1)
    assert runs == [8, 4, 4, 1, 1, 1, 1, 1, 1, 1, 1]
    assert all(row["status"] == "error" and row["error"].startswith("RuntimeError: a referee bug") for row in outcome.rows)


TWO_TYPES = """
import numpy as np
from vsim.study.parts import Referee, ScenarioSampler

class Half(Referee):
    name = "half"
    columns = {"score": float}

    def score(self, world, result):
        return {"score": 0.5}

class Whole(Referee):
    name = "whole"
    columns = {"score": int}

    def score(self, world, result):
        return {"score": 1}

class Flagged(Referee):
    name = "flagged"
    columns = {"score": bool}

class ArrayColumn(ScenarioSampler):
    name = "array_column"
    columns = {"spread": float}

    def draw(self, trial):
        draw = super().draw(trial)
        draw.columns = {"spread": np.asarray(0.25 * trial.index)}
        return draw
"""


def test_a_column_two_parts_declare_takes_one_type_or_is_refused(tmp_path, monkeypatch):
    """Old: the table's type was the last part's (0.5 of a float column declared int by another part stored as 0;
    with the cells checked against each part's own type, the write stopped the sweep)."""
    study = study_with_parts(tmp_path, monkeypatch, {"twotypes": TWO_TYPES}, "parts:\n  - {name: a, BASES, referee: {name: 'twotypes:Half'}}\n  - {name: b, BASES, referee: {name: 'twotypes:Whole'}}\n")
    outcome = execute(prepare(load_study(study, trials=1), tmp_path / "out"), workers=1)
    assert sorted(row["score"] for row in outcome.rows) == [0.5, 1.0]  # int and float: double
    study = study_with_parts(tmp_path, monkeypatch, {"twotypes": TWO_TYPES}, "parts:\n  - {name: a, BASES, referee: {name: 'twotypes:Half'}}\n  - {name: b, BASES, referee: {name: 'twotypes:Flagged'}}\n")
    with pytest.raises(StudyError, match="^column score: referee half declares it double and referee flagged bool; give the two one type$"):
        prepare(load_study(study, trials=1), tmp_path / "refused")


def test_a_sampler_column_of_numpy_zero_d_arrays_is_written_as_numbers(tmp_path, monkeypatch):
    """Old: np.asarray(x) passed the check (of its flattened value) and the unflattened array stopped the write."""
    study = study_with_parts(tmp_path, monkeypatch, {"twotypes": TWO_TYPES}, "BASES\nsampler: {name: 'twotypes:ArrayColumn'}\n")
    outcome = execute(prepare(load_study(study, trials=3), tmp_path / "out"), workers=1)
    assert [row["spread"] for row in outcome.rows] == [0.0, 0.25, 0.5]


BAD_DRAWS = """
from vsim.study.parts import ScenarioSampler

class Count(ScenarioSampler):
    name = "count"
    columns = {"count": int}

    def draw(self, trial):
        draw = super().draw(trial)
        draw.columns = {"count": 2.7 if trial.index == 1 else trial.index}
        return draw
"""


def test_vsim_trial_says_what_the_table_holds_of_a_trial_whose_cells_it_refused(tmp_path, monkeypatch, capsys):
    """Old: vsim trial of a trial whose sampler column was 2.7 (an int column) was a ValueError traceback, and of
    one whose referee values the table refused printed them as an ok row (the table's row: an error)."""
    study = study_with_parts(tmp_path, monkeypatch, {"baddraws": BAD_DRAWS, "badcells": BAD_CELLS},
                             "BASES\nsampler: {name: 'baddraws:Count'}\nreferee: {name: 'badcells:Cells'}\n")
    assert main(["trial", str(study), "ibvs", "1", "--quiet"]) == 2
    assert capsys.readouterr().err == ("error: INDEX 1: sampler count column count: 2.7 is not a whole number (the table's "
                                       "row of this trial is an error)\n")
    assert main(["trial", str(study), "ibvs", "2"]) == 0  # seed 2: the referee's hits NaN
    assert "referee cells: error: referee cells column hits: nan is not a whole number\n" in capsys.readouterr().out


@pytest.mark.parametrize("make, why", [
    (lambda path: path.mkdir(), "cannot be opened (Is a directory)"), (os.mkfifo, "cannot be opened (No such device or address)"),
    (lambda path: path.symlink_to("/etc/hostname"), "cannot be opened (Too many levels of symbolic links)"),
])
def test_a_lock_that_is_not_a_file_is_refused_not_followed_or_waited_on(tmp_path, capsys, make, why):
    """Old: a directory .lock was an OSError line (exit 1), a FIFO hung the sweep, a link was followed."""
    out = tmp_path / "out"
    out.mkdir()
    make(out / ".lock")
    assert sweep("--trials", "1", "--out", str(out), *SHORT) == 2
    assert capsys.readouterr().err == f"error: --out {out}: its .lock {why}; remove it\n"
    assert sorted(path.name for path in out.iterdir()) == [".lock"]


def test_a_report_of_a_folder_being_written_says_so(tmp_path, capsys):
    out = tmp_path / "out"
    assert sweep("--trials", "2", "--out", str(out), *SHORT) == 0
    capsys.readouterr()
    with results.held_alone(out):  # a sweep writing to it
        assert main(["report", str(out)]) == 0
        captured = capsys.readouterr()  # the note on stderr (old: on stdout, in the table piped on)
        assert captured.err.startswith(f"note: a sweep is writing {out} now; this report is of the trials it")
        assert "note:" not in captured.out
    assert main(["report", str(out)]) == 0
    assert "note: a sweep is writing" not in capsys.readouterr().err


def test_a_report_of_a_folder_that_cannot_be_written_prints_its_table_and_writes_nothing_there(tmp_path, monkeypatch, capsys):
    """A results folder one may only read (a read-only mount: root writes anywhere here, so the probe is made to
    fail). Old: exit 1 naming a hidden temporary file (summary.json written first), or exit 2 naming --plots, a
    flag not given."""
    import vsim.cli as cli

    out = tmp_path / "out"
    assert sweep("--trials", "2", "--out", str(out), *SHORT) == 0
    (out / "summary.json").unlink()
    probe = cli._probe_writable

    def read_only(flag, path, directory):
        if Path(directory).resolve() == out.resolve():
            raise cli.CliError(f"{flag} {path}: cannot write in {directory} (Read-only file system)")
        probe(flag, path, directory)

    monkeypatch.setattr(cli, "_probe_writable", read_only)
    capsys.readouterr()
    assert main(["report", str(out)]) == 0
    printed = capsys.readouterr()
    assert printed.out.splitlines()[1].split()[:3] == ["base", "n", "errors"]
    assert printed.err == (f"note: {out} cannot be written: its summary.json is not updated nor its figures (give "
                           "--plots DIR to write them elsewhere)\n")
    assert not (out / "summary.json").exists() and not (out / "plots").exists()
    assert main(["report", str(out), "--plots", str(tmp_path / "figures")]) == 0
    assert (tmp_path / "figures" / "counts.png").exists() and not (out / "summary.json").exists()


def test_a_sweep_leaves_an_ignored_ctrl_c_ignored(tmp_path, monkeypatch):
    """A shell's background job has SIGINT ignored. Old: the sweep's run loop installed its own handler whatever
    the signal's was, so a Ctrl-C meant for the shell stopped the sweep once its trials had started (and not
    before)."""
    from vsim.study import engine

    monkeypatch.setattr(engine, "make_executor", lambda *args: _InterruptedInWait())
    prepared = prepare(load_study(SCENARIO, cli_set=["duration_s=0.2"], trials=2), tmp_path / "out")
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        outcome = execute(prepared, workers=1)
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)
    assert len(outcome.rows) == 2


SAMPLER_PARAMS_REFUSED = [
    ("paper002_pyramid", "sampler.distance_m=[7.5, 1.5]", "sampler.distance_m: [7.5, 1.5] is a range from low to high; give [1.5, 7.5]"),
    ("paper002_pyramid", "sampler.distance_m=[.nan, 2]", "sampler.distance_m.0: Input should be a finite number"),
    ("paper002_pyramid", "sampler.distance_m=[1000, 2000]", "sampler.distance_m.1: Input should be less than or equal to 1000"),
    ("paper002_pyramid", "sampler.margin_px=-100", "sampler.margin_px: Input should be greater than or equal to 0"),
    ("paper002_pyramid", "sampler.margin_px=true", "sampler.margin_px: expected a number, got true"),
    ("paper000_face", "sampler.goal_box={q1: [0.5, 0.15], reach: 0.5}", "sampler.goal_box.q1: [0.5, 0.15] is a range from low"),
    ("paper000_face", "sampler.goal_box={q1: [0.15, 0.5], reach: -1}", "sampler.goal_box.reach: Input should be greater than or equal to 0"),
    ("paper001_sphere", "referee.position_tol_fraction=.nan", "referee.position_tol_fraction: Input should be a finite number"),
]


@pytest.mark.parametrize("study, item, named", SAMPLER_PARAMS_REFUSED)
def test_a_samplers_or_referees_parameter_out_of_range_is_refused_naming_it(study, item, named):
    """Old: a reversed or non-finite range crashed numpy (a traceback), a distance past 1000 m failed pydantic's
    PoseSpec in the first draw, a negative margin or reach and a NaN tolerance ran. Now each is a parameter's error."""
    from vsim.study.plan import make_plan
    from vsim.study.spec import StudyError

    with pytest.raises(StudyError) as raised:
        make_plan(load_study(ROOT / "scenarios" / "studies" / f"{study}.yaml", cli_set=[item], trials=1))
    assert str(raised.value).startswith(named), raised.value


def test_a_drawn_pose_no_scenario_holds_is_a_study_error():
    from vsim.math.se3 import Pose
    from vsim.study.parts import scenario_pose
    from vsim.study.spec import StudyError

    with pytest.raises(StudyError, match=r"sampler: drew a pose no scenario holds, position.0 \[2000.0, 0.0, 1.0\]"):
        scenario_pose(Pose(np.eye(3), np.array([2000.0, 0.0, 1.0])))


def test_only_takes_a_condition_id_holding_a_list_as_it_is():
    """Old: --only with the id of a list-valued level, KEY=[0, 0, 1], matched nothing: fnmatch read [0, 0, 1] as a
    character class. Now an id is taken as it is, and a glob pattern still matches."""
    from vsim.study.plan import make_plan

    grid = ["initial.target_in_camera.position=[0,0,1],[0,0,1.1]"]
    study = load_study(QUICKSTART, grid=grid, cli_set=["duration_s=0.1"], trials=1)
    exact = "quickstart/initial.target_in_camera.position=[0, 0, 1]"
    assert [c.id for c in make_plan(study, only=[exact]).conditions] == [exact]
    assert len(make_plan(study, only=["quickstart/*"]).conditions) == 2


@pytest.mark.parametrize("value, kind, expected", [
    (3.0, "int64", 3), (np.int64(2), "int64", 2), (np.float32(1.5), "double", 1.5), (np.bool_(True), "bool", True),
    (None, "int64", None), (float("nan"), "double", "nan"),
    (True, "int64", "True is true or false, not a number"), (1, "bool", "1 is not true or false"),
    ("2", "double", "'2' is not a number"), (float("inf"), "int64", "inf is not a whole number"),
    (2**70, "int64", f"{2**70} is beyond a 64-bit integer"),
])
def test_a_table_cell_holds_a_value_as_it_is_or_refuses_it(value, kind, expected):
    if isinstance(expected, str) and expected != "nan":
        with pytest.raises(ValueError, match=f"^{re.escape(expected)}$"):
            results.cell(value, kind)
    else:
        held = results.cell(value, kind)
        assert (math.isnan(held) if expected == "nan" else held == expected and type(held) is type(expected))


LOUD_PARTS = """
from vsim.study.parts import Referee, Sampler, Draw, register_sampler

class Overwrites(Referee):
    name = "overwrites"
    columns = {"mine": float}

    def score(self, world, result):
        return {"mine": 1.5, "key": "mine", "trial": 99, "undeclared": 3}

class Restates(Referee):
    name = "restates"
    columns = {"converged": bool}

    def score(self, world, result):
        return {"converged": True}

class Reserved(Referee):
    name = "reserved"
    columns = {"seed": int}

class Optional(Referee):
    name = "optional"
    columns = {"maybe": float | None}

    def score(self, world, result):
        return {"maybe": None}

class Numpy(Referee):
    name = "numpy"
    import numpy
    columns = {"bad": numpy.float64}

class TupleDraw(Sampler):
    name = "tuple_draw"

    def draw(self, trial):
        return (1, 2)

class FailingDraw(Sampler):
    name = "failing_draw"

    def draw(self, trial):
        raise ValueError("no start for you")
"""


def test_a_part_writes_only_its_own_columns_and_none_of_vsims(tmp_path, monkeypatch):
    """Old: a referee returning key and trial overwrote the trial's own (every row one key, every resume ran them all
    again), one declaring seed or condition wrote them, one declaring converged replaced the runner's metric, a
    column type | None or a numpy type was a KeyError traceback, a sampler whose draw failed or returned no Draw a
    traceback."""
    study = study_with_parts(tmp_path, monkeypatch, {"loud": LOUD_PARTS}, "BASES\nreferee: {name: 'loud:Overwrites'}\n")
    outcome = execute(prepare(load_study(study, trials=2), tmp_path / "out"), workers=1)
    assert [(row["key"] != "mine", row["trial"], row["mine"]) for row in outcome.rows] == [(True, 0, 1.5), (True, 1, 1.5)]
    again = execute(prepare(load_study(study, trials=2), tmp_path / "out"), workers=1)
    assert (again.reused, again.ran) == (2, 0)
    restated = study_with_parts(tmp_path, monkeypatch, {"loud": LOUD_PARTS}, "BASES\nreferee: {name: 'loud:Restates'}\n")
    rows = execute(prepare(load_study(restated, trials=1), tmp_path / "restated"), workers=1).rows
    assert rows[0]["status"] == "error" and "referee restates column converged: True is not the runner's converged (False)" in rows[0]["error"]
    optional = study_with_parts(tmp_path, monkeypatch, {"loud": LOUD_PARTS}, "BASES\nreferee: {name: 'loud:Optional'}\n")
    assert execute(prepare(load_study(optional, trials=1), tmp_path / "optional"), workers=1).rows[0]["maybe"] is None
    refused = {
        "referee: {name: 'loud:Reserved'}": "referee reserved: its column 'seed' has the name of a column vsim writes",
        "referee: {name: 'loud:Numpy'}": "referee numpy: column bad: type <class 'numpy.float64'> is not a column type; accepted: bool, int",
        "sampler: {name: 'loud:TupleDraw'}": "sampler tuple_draw: draw returned tuple; expected a vsim.study.parts.Draw",
        "sampler: {name: 'loud:FailingDraw'}": "sampler failing_draw (its first draw): ValueError: no start for you",
    }
    for part, message in refused.items():
        path = study_with_parts(tmp_path, monkeypatch, {"loud": LOUD_PARTS}, f"BASES\n{part}\n")
        with pytest.raises(StudyError, match=re.escape(message)):
            prepare(load_study(path, trials=1), tmp_path / "never")
    assert not (tmp_path / "never").exists()


def test_a_level_column_may_not_be_another_axis_and_trials_are_capped_per_sweep(tmp_path):
    """Old: a level's column named as another axis replaced that axis's value in every row (k 7 where k 1 and 2 ran);
    the cap of a million trials held per condition, so three conditions of a million planned for minutes."""
    clash = ("name: s\ntrials: 1\nset: {duration_s: 0.1}\nbases: {ibvs: BASE}\ngrid:\n  controller.gains.k: [1, 2]\n"
             "  s: {a: {set: {sensing.noise_px: 0}, columns: {controller.gains.k: 7}}}\n")
    with pytest.raises(StudyError, match=r"grid: the column 'controller.gains.k' is given by two axes \(controller.gains.k and s\)"):
        prepare(load_study(study_at(tmp_path, clash)), tmp_path / "out")
    many = "name: s\ntrials: 400000\nset: {duration_s: 0.1}\nbases: {ibvs: BASE}\ngrid:\n  controller.gains.k: [1, 2, 3]\n"
    with pytest.raises(StudyError, match=r"^trials: 3 conditions x their trials are 1,200,000 trials; one sweep runs at most 1,000,000"):
        prepare(load_study(study_at(tmp_path, many)), tmp_path / "out")


def test_a_count_of_a_column_no_trial_holds_is_no_count():
    """Old: counts and per_level filled a column no trial of the row holds with False: 0 (and a share of 0 drawn),
    read as "false in every trial" for a part whose referee writes no such column."""
    from vsim.study.report import format_table, summarize

    frame = pd.DataFrame({"part": ["plain", "plain", "custom", "custom"], "status": ["ok"] * 4,
                          "flag": [None, None, True, False], "level": ["a", "b", "a", "b"]})
    summary = summarize(frame, {"rows": ["part"], "counts": ["flag"], "per_level": {"level": "flag"}})
    assert [row["flag"] for row in summary] == [None, 1]
    assert summary[0]["flag by level"] == {"a": [None, 1], "b": [None, 1]}
    assert format_table(summary)[1].split()[3:] == ["-", "a", "-/1,", "b", "-/1"]


def test_a_sweep_whose_trials_could_not_run_says_why(tmp_path, monkeypatch, capsys):
    """Old: '0 of 2 trials finished, 2 could not run' and nothing more (a referee importable in the parent but not in
    the workers made every row an error, each row's error clear but shown nowhere)."""
    study = study_with_parts(tmp_path, monkeypatch, {"allfail": ALL_FAIL}, "BASES\nreferee: {name: 'allfail:AlwaysFails'}\n")
    assert main(["sweep", str(study), "--trials", "2", "--workers", "1", "--out", str(tmp_path / "out"), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "note: 2 trial(s) could not run; the first, " in err and "RuntimeError: a referee bug" in err
