"""The benchmark study (scenarios/studies/benchmark.yaml): its cells, run as `vsim run` would, and its tables."""
import json
import shlex
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vsim.cli import main
from vsim.run import benchmark as bench
from vsim.study.engine import execute, prepare
from vsim.study.plan import make_plan
from vsim.study.spec import conditions, load_study
from vsim.study.worker import run_batch


def test_the_study_holds_every_family_for_every_controller():
    cells = conditions(load_study(bench.STUDY_PATH))
    ids = [c.id for c in cells]
    assert len(ids) == len(set(ids)) == 360
    for angle in (30, 60, 90, 120, 150, 170, 180):
        assert f"face/nf_kinematic/roll_{angle:03d}/degraded" in ids
    assert {c.columns["family"] for c in cells if c.id.startswith("pyramid/two_stage/")} == {
        "roll", "axial", "tilt", "general", "close"
    }
    tuned = next(c for c in cells if c.id == "face/nf_damped/roll_090/degraded").scenario.controller.gains
    assert (tuned["k"], tuned["b"], tuned["b_angular"]) == (2.0, 2.0, 5.0)  # the base's retuning, last
    assert next(c for c in cells if c.id == "face/nf_damped/roll_090/ideal").scenario.controller.gains["k"] == 4.0


def test_a_cell_runs_as_its_vsim_run_command_and_gives_its_table_row(tmp_path):
    study = load_study(bench.STUDY_PATH)
    prepared = prepare(study, tmp_path, only=["face/nf_kinematic/retreat/ideal"])
    (row,) = bench.cell_records(execute(prepared, workers=1).rows)
    assert row["outcome"] == "ok" and row["family"] == "axial", row
    (condition,) = prepared.plan.conditions
    words = shlex.split(bench.cell_command(condition, row["seed"]))
    assert words[:3] == ["vsim", "run", "scenarios/paper000/fig2a_nf.yaml"]
    assert main([*words[1:], "--quiet", "--metrics", str(tmp_path / "m.json")]) == 0
    by_cli = json.loads((tmp_path / "m.json").read_text())
    assert by_cli["time_to_converge_s"] == row["time_to_converge_s"]
    cells = bench.family_table([row])[-1].split(" | ")
    assert cells[:5] == ["| face", "nf_kinematic", "retreat", "ideal", "ok"]
    assert cells[5] == f"{row['time_to_converge_s']:.1f}"
    assert cells[10] == "0.0"  # no time with a feature unseen


def test_a_start_out_of_view_is_refused_before_anything_runs(tmp_path, capsys):
    """Changed on purpose (issue 18): a cell whose start shows too few features is bad input, not a row."""
    argv = ["sweep", str(bench.STUDY_PATH), "--only", "face/ibvs/roll_090/ideal", "--out", str(tmp_path / "never"),
            "--set", "initial.target_in_camera.position=[0.0, 0.0, -0.5]", "--quiet"]
    assert main(argv) == 2
    error = capsys.readouterr().err
    assert error.startswith("error: condition face/ibvs/roll_090/ideal") and "behind the camera" in error
    assert not (tmp_path / "never").exists()


def test_roll_table_marks_failures_and_counts_the_passes():
    records = [
        {"target": "face", "controller": "ibvs", "sensing": "ideal", "test": "roll_090", "outcome": "ok",
         "time_to_converge_s": 4.2},
        {"target": "face", "controller": "ibvs", "sensing": "ideal", "test": "roll_180", "outcome": "diverged"},
    ]
    row = bench.roll_table(records, [90, 180])[-1]
    assert row == "| face | ibvs | ideal | ok 4.2 s | **diverged** | 1/2 |"


def test_the_figures_say_what_ran_and_how_fast(tmp_path, monkeypatch):
    """The roll figure writes tenths under 10 s (old: a convergence in 0.4 s read 0), and the success figure draws
    no bar for a controller and sensing that never ran (old: 0%, as if every test failed)."""
    from matplotlib.figure import Figure

    drawn = []
    monkeypatch.setattr(Figure, "savefig", lambda figure, path, **kwargs: (drawn.append(figure), Path(path).write_bytes(b"")))
    records = [
        {"target": "face", "controller": "ibvs", "sensing": "ideal", "test": "roll_090", "family": "roll", "outcome": "ok",
         "time_to_converge_s": 0.4},
        {"target": "face", "controller": "ibvs", "sensing": "degraded", "test": "roll_090", "family": "roll",
         "outcome": "ok", "time_to_converge_s": 12.3},
        {"target": "face", "controller": "pbvs", "sensing": "ideal", "test": "roll_090", "family": "roll", "outcome": "ok",
         "time_to_converge_s": 3.0},
    ]
    bench.roll_figure(records, [90], tmp_path / "roll.png")
    texts = sorted(text.get_text() for ax in drawn[0].axes for text in ax.texts)
    assert texts == ["0.4", "12", "3.0"]
    bench.success_rate_figure(records, tmp_path / "success.png")
    widths = [patch.get_width() for patch in drawn[1].axes[0].patches]
    assert widths[:2] == [1.0, 1.0] and widths[2] == 1.0 and np.isnan(widths[3])  # ideal: ibvs, pbvs; degraded: ibvs, pbvs


def test_the_cells_of_a_group_run_as_one_simulation_as_each_would_alone():
    """Cells that differ only in start and goal (one controller, one sensing profile) as one Simulation of
    a world per cell: each row is the cell's own."""
    study = load_study(bench.STUDY_PATH, cli_set=["duration_s=4"])
    plan = make_plan(study, only=["face/pbvs/roll_090/degraded", "face/pbvs/tilt_y/degraded", "face/pbvs/close/degraded"])
    (batch,) = plan.batches(plan.trials, workers=1)
    together = run_batch(batch)
    alone = [row for single in batch.split(attempt=0) for row in run_batch(single)]
    assert [row["condition"] for row in together] == [c.id for c in plan.conditions]
    for a, b in zip(together, alone):
        for key, value in b.items():
            if key not in ("run_s", "wall_time_s", "worker"):
                assert a[key] == (pytest.approx(value, abs=1e-9) if isinstance(value, float) else value), key


def test_the_benchmarks_summary_counts_the_outcomes_per_controller_and_profile():
    from vsim.study.report import summarize

    rows = [
        {"part": "face", "base": "ibvs", "sensing": "ideal", "status": "ok", "outcome": "ok", "time_to_converge_s": 2.0},
        {"part": "face", "base": "ibvs", "sensing": "ideal", "status": "ok", "outcome": "diverged", "time_to_converge_s": None},
        {"part": "face", "base": "ibvs", "sensing": "degraded", "status": "error", "outcome": None, "time_to_converge_s": None},
    ]
    spec = make_plan(load_study(bench.STUDY_PATH), only=["face/ibvs/roll_090/*"]).report
    ideal, degraded = summarize(pd.DataFrame(rows), spec)
    assert ideal == {"part": "face", "base": "ibvs", "sensing": "ideal", "n": 2, "errors": 0,
                     "outcome": {"diverged": 1, "ok": 1}, "median time_to_converge_s": 2.0}
    assert degraded["errors"] == 1 and degraded["outcome"] == {}


def test_the_benchmark_script_runs_its_cells_through_the_engine_into_the_report(tmp_path):
    from conftest import load_script

    script = load_script("benchmark")
    report = tmp_path / "benchmark.md"
    assert script.main(["--only", "face/ibvs/roll_090/ideal", "face/ibvs/roll_180/ideal", "--no-studies", "--workers", "1",
                        "--out", str(tmp_path / "out"), "--report", str(report), "--figures", str(tmp_path / "fig")]) == 0
    text = report.read_text()
    assert "* ideal: **1 of 2 cells ok** (FAIL too far 1)" in text  # docs/benchmark.md's outcomes of these cells
    assert pd.read_parquet(tmp_path / "out" / "cells" / "trials.parquet")["condition"].nunique() == 2


def test_a_partial_benchmark_never_replaces_the_published_report_and_checks_its_outputs_first(tmp_path, capsys):
    """--quick, --only or --no-studies write under runs/benchmark-partial/ unless told (they replaced
    docs/benchmark.md with a 7-cell report); an output that cannot be written is one error line before anything
    runs (it was a traceback after the whole run)."""
    from conftest import load_script

    script = load_script("benchmark")
    full = script.parse_args([])
    assert full.report == script.ROOT / "docs" / "benchmark.md" and full.figures == script.ROOT / "docs" / "benchmark"
    for partial in (["--quick"], ["--only", "face/*"], ["--no-studies"]):
        args = script.parse_args(partial)
        assert args.out == script.ROOT / "runs" / "benchmark-partial", partial
        assert (args.report, args.figures) == (args.out / "benchmark.md", args.out / "figures")
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    code = script.main(["--only", "face/ibvs/roll_090/ideal", "--no-studies", "--out", str(tmp_path / "out"),
                        "--report", str(blocker / "x.md")])
    assert code == 2 and capsys.readouterr().err.startswith("error: --report")
    assert not (tmp_path / "out").exists()
    # the default report of a partial run, in an OUT not made yet (a fresh clone has no runs/): old, exit 2,
    # "directory .../runs/benchmark-partial does not exist"
    args = script.parse_args(["--quick", "--out", str(tmp_path / "runs" / "benchmark-partial")])
    script.check_outputs(args)
    assert not (tmp_path / "runs").exists()
