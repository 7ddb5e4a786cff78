"""The benchmark's cells: built from the suite, run as `vsim run` would, and shown in the tables."""
import json
import shlex

import pytest

from vsim.cli import main
from vsim.run import benchmark as bench


def cell(cell_id: str) -> bench.Cell:
    return next(c for c in bench.build_cells(bench.load_suite()) if c.id == cell_id)


def test_suite_holds_every_family_for_every_controller():
    cells = bench.build_cells(bench.load_suite())
    ids = {c.id for c in cells}
    assert len(ids) == len(cells)
    for angle in (30, 60, 90, 120, 150, 170, 180):
        assert f"face/nf_kinematic/roll_{angle:03d}/degraded" in ids
    assert {c.family for c in cells if c.target == "pyramid" and c.controller == "two_stage"} == {
        "roll", "axial", "tilt", "general", "close"
    }


def test_a_cell_runs_as_its_vsim_run_command_and_gives_its_table_row(tmp_path):
    retreat = cell("face/nf_kinematic/retreat/ideal")
    record = bench.run_cell(retreat)
    assert record["outcome"] == "ok", record
    words = shlex.split(record["command"])
    assert words[:2] == ["vsim", "run"]
    assert main([*words[1:], "--quiet", "--metrics", str(tmp_path / "m.json")]) == 0
    by_cli = json.loads((tmp_path / "m.json").read_text())
    assert by_cli["time_to_converge_s"] == record["metrics"]["time_to_converge_s"]
    row = bench.family_table([record])[-1].split(" | ")
    assert row[:5] == ["| face", "nf_kinematic", "retreat", "ideal", "ok"]
    assert row[5] == f"{record['metrics']['time_to_converge_s']:.1f}"
    assert row[10] == "0.0"  # no time with a feature unseen


def test_a_start_out_of_view_is_a_visible_row_not_a_crash():
    suite = bench.load_suite()
    suite["targets"] = {"face": suite["targets"]["face"]}
    suite["targets"]["face"]["controllers"] = {"ibvs": "classical/ibvs_rot90.yaml"}
    suite["targets"]["face"]["tests"] = {"behind": {"family": "close", "start": {"position": [0.0, 0.0, -0.5]}}}
    hidden = next(c for c in bench.build_cells(suite, roll_deg=[]) if c.sensing == "ideal")
    record = bench.run_cell(hidden)
    assert record["outcome"] == "not_in_view" and "behind the camera" in record["detail"]
    row = bench.family_table([record])[-1]
    assert "start not in view: 0 of 4 features in view" in row


def test_roll_table_marks_failures_and_counts_the_passes():
    records = [
        {"target": "face", "controller": "ibvs", "sensing": "ideal", "test": "roll_090", "outcome": "ok",
         "metrics": {"time_to_converge_s": 4.2}},
        {"target": "face", "controller": "ibvs", "sensing": "ideal", "test": "roll_180", "outcome": "diverged"},
    ]
    row = bench.roll_table(records, [90, 180])[-1]
    assert row == "| face | ibvs | ideal | ok 4.2 s | **diverged** | 1/2 |"


def test_the_cells_of_a_group_run_as_one_simulation_as_each_would_alone():
    """Cells that differ only in start and goal (one controller, one sensing profile) as one Simulation of
    a world per cell, a start out of view among them: each record is the cell's own."""
    suite = bench.load_suite()
    suite["targets"] = {"face": suite["targets"]["face"]}
    suite["targets"]["face"]["controllers"] = {"pbvs": "classical/pbvs_face.yaml"}
    suite["targets"]["face"]["tests"]["behind"] = {"family": "close", "start": {"position": [0.0, 0.0, -0.5]}}
    suite["targets"]["face"]["overrides"] = {"duration_s": 4}
    cells = [c for c in bench.build_cells(suite, roll_deg=[90]) if c.sensing == "degraded"]
    chosen = [c for c in cells if c.test in ("roll_090", "behind", "tilt_y")]
    assert len({c.group for c in chosen}) == 1
    batched = bench.run_cells(chosen)
    assert [r["cell"] for r in batched] == [c.id for c in chosen]
    for record, cell in zip(batched, chosen):
        alone = bench.run_cell(cell)
        assert record["outcome"] == alone["outcome"]
        for key, value in alone.get("metrics", {}).items():
            if key != "wall_time_s":
                assert record["metrics"][key] == (pytest.approx(value, abs=1e-9) if isinstance(value, float) else value)
    assert batched[2]["outcome"] == "not_in_view"
