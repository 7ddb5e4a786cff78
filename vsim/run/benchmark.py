"""The standard visual-servoing benchmark: cells built from scenarios/benchmark/suite.yaml, their runs, their rows.

A cell is one (target, controller, test, sensing) combination: the controller's
base scenario with ``KEY=VALUE`` overrides, exactly what ``vsim run BASE --set
KEY=VALUE ...`` loads (:meth:`Cell.command` prints that command). The cells of one
controller under one sensing profile differ only in their start and goal
(:attr:`Cell.group`): :func:`run_cells` runs them as one Simulation of a world per cell
(each world runs as it would alone), :func:`run_cell` one cell; neither raises: a start
from which the target cannot be seen is recorded as ``not_in_view``, an exception as
``error``. :func:`outcome` classes a record; only ``ok`` (converged with every feature
seen at every step) is a success.
"""
from __future__ import annotations

import json
import shlex
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import yaml

from vsim.math.se3 import Pose
from vsim.resources import scenarios_dir
from vsim.run.scenario import ScenarioError

SCENARIOS = scenarios_dir()
SUITE_PATH = SCENARIOS / "benchmark" / "suite.yaml"
ROLL_FAMILY = "roll"
SUITE_KEYS = ("common", "sensing", "families", "roll_deg", "targets")
TARGET_KEYS = ("controllers", "goal", "tests")
POSE_OVERRIDES = ("initial.target_in_camera=", "goal.target_in_camera=")

OUTCOME_LABELS = {
    "ok": "ok",
    "view_lost": "FAIL view lost (converged)",
    "time_limit": "FAIL not converged",
    "diverged": "FAIL diverged",
    "left_safe_set": "FAIL left safe set",
    "features_lost": "FAIL features lost",
    "invalid_command": "FAIL invalid command (MuJoCo refused it)",
    "inactive": "FAIL no command (start outside the law's domain)",
    "not_in_view": "start not in view",
    "error": "ERROR",
}


@dataclass(frozen=True)
class Cell:
    target: str
    controller: str
    test: str
    family: str
    sensing: str
    base: str  # the controller's base scenario, relative to scenarios/
    overrides: tuple[str, ...]  # KEY=VALUE, applied in order as by ``vsim run --set``

    @property
    def id(self) -> str:
        return f"{self.target}/{self.controller}/{self.test}/{self.sensing}"

    @property
    def group(self) -> tuple:
        """The base and the overrides but the start and the goal: cells of one group share a scenario."""
        return self.base, tuple(item for item in self.overrides if not item.startswith(POSE_OVERRIDES))

    def command(self) -> str:
        """The ``vsim run`` command line (from the repository root) that runs this cell."""
        words = ["vsim", "run", f"scenarios/{self.base}"]
        for item in self.overrides:
            words += ["--set", item]
        return " ".join(shlex.quote(word) for word in words)


def load_suite(path: Path = SUITE_PATH) -> dict:
    """The suite mapping, checked for the keys :func:`build_cells` reads."""
    try:
        suite = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as error:
        raise ScenarioError(f"{path}: cannot read the suite ({type(error).__name__}); expected a YAML mapping") from None
    missing = [key for key in SUITE_KEYS if key not in (suite or {})]
    if missing:
        raise ScenarioError(f"{path}: missing top-level field {missing[0]}; a suite holds: {', '.join(SUITE_KEYS)}")
    for name, target in suite["targets"].items():
        lacking = [key for key in TARGET_KEYS if key not in target]
        if lacking:
            raise ScenarioError(f"{path}: targets.{name}.{lacking[0]}: missing; a target holds: {', '.join(TARGET_KEYS)}")
        for test, spec in target["tests"].items():
            if spec.get("family") not in suite["families"]:
                raise ScenarioError(
                    f"{path}: targets.{name}.tests.{test}.family: must be one of {', '.join(suite['families'])}"
                )
    return suite


def _setting(key: str, value) -> str:
    return f"{key}={json.dumps(value)}"  # JSON is YAML: vsim's --set parses it back to the same value


def _settings(mapping: dict) -> list[str]:
    return [_setting(key, value) for key, value in (mapping or {}).items()]


def roll_test_name(angle_deg: float) -> str:
    return f"roll_{int(round(angle_deg)):03d}"


def target_tests(suite: dict, target: dict, roll_deg: list[float] | None = None) -> dict[str, dict]:
    """Every test of a target: the roll family (the goal turned about the optical axis) and its own tests."""
    goal_position = target["goal"]["position"]
    tests = {
        roll_test_name(angle): {
            "family": ROLL_FAMILY,
            "start": {"position": goal_position, "rotation": {"axis": [0, 0, 1], "angle_deg": angle}},
        }
        for angle in (suite["roll_deg"] if roll_deg is None else roll_deg)
    }
    tests.update(target["tests"])
    return tests


def build_cells(suite: dict, roll_deg: list[float] | None = None) -> list[Cell]:
    """All cells, target by target, controller by controller, test by test, sensing by sensing."""
    cells = []
    for target_name, target in suite["targets"].items():
        tests = target_tests(suite, target, roll_deg)
        for controller, entry in target["controllers"].items():
            base, retuned = _controller_entry(entry)
            for test_name, test in tests.items():
                for sensing, profile in suite["sensing"].items():
                    overrides = [
                        *_settings(suite["common"]),
                        *_settings(target.get("overrides")),
                        _setting("initial.target_in_camera", test["start"]),
                        _setting("goal.target_in_camera", test.get("goal", target["goal"])),
                        *_settings(profile),
                        *_settings(retuned.get(sensing)),
                    ]
                    cells.append(Cell(target_name, controller, test_name, test["family"], sensing, base, tuple(overrides)))
    return cells


def _controller_entry(entry) -> tuple[str, dict]:
    """A controller's base scenario and its per-profile overrides: ``path`` or ``{base: path, <profile>: {...}}``."""
    if isinstance(entry, str):
        return entry, {}
    return entry["base"], {key: value for key, value in entry.items() if key != "base"}


def select_cells(cells: list[Cell], patterns: list[str]) -> list[Cell]:
    """The cells whose id matches one of the glob ``patterns`` (all when none); ScenarioError if none match."""
    from fnmatch import fnmatch

    if not patterns:
        return list(cells)
    chosen = [cell for cell in cells if any(fnmatch(cell.id, pattern) for pattern in patterns)]
    if not chosen:
        raise ScenarioError(f"--only {' '.join(patterns)}: no cell matches; cell ids look like face/ibvs/roll_090/ideal")
    return chosen


def start_out_of_view(scenario) -> str | None:
    """Why the target cannot be seen from the scenario's start (too few features in view), or None."""
    from vsim.run.runner import MIN_VISIBLE, build_target
    from vsim.sensing.analytic import view_features

    target = build_target(scenario)
    view = view_features(scenario.camera.camera(), target, scenario.initial.target_in_camera.pose())
    needed = target.num_features if scenario.initial.require_all_visible else MIN_VISIBLE
    seen = int(view.visible.sum())
    if seen >= needed:
        return None
    reasons = [
        reason for reason, fine in (
            ("behind the camera", view.in_front.all()), ("outside the image", view.in_image.all()),
            ("hidden by the body", view.unoccluded.all()),
        ) if not fine
    ]
    return f"{seen} of {target.num_features} features in view, {needed} needed ({', '.join(reasons)})"


def run_cell(cell: Cell) -> dict:
    """Run one cell and return its JSON record (never raises)."""
    return run_cells([cell])[0]


def run_cells(cells: list[Cell]) -> list[dict]:
    """Run cells of one :attr:`Cell.group` as one Simulation of a world per cell (its start, goal and seed), and
    return their JSON records in order (never raises). ``metrics.wall_time_s`` is the time from the start of
    the Simulation's run to the end of the cell's world."""
    from vsim.run.runner import Simulation, build_target, run_simulation, scenario_poses
    from vsim.run.scenario import load_scenario

    if len({cell.group for cell in cells}) > 1:
        raise ValueError("run_cells: the cells must share a base and every override but the start and the goal")
    records, running = [], []
    for cell in cells:
        record = {**{k: v for k, v in asdict(cell).items() if k != "overrides"}, "cell": cell.id, "command": cell.command()}
        try:
            scenario = load_scenario(SCENARIOS / cell.base, list(cell.overrides))
            unseen = start_out_of_view(scenario)
            if unseen is None:
                poses = scenario_poses(scenario, scenario.camera.camera(), build_target(scenario), scenario.seed)
                running.append((len(records), scenario, poses))
            else:
                record.update(outcome="not_in_view", detail=unseen)
        except Exception as error:  # recorded: the suite goes on and the table shows it
            record.update(error_record(error))
        records.append(record)
    if running:
        try:
            scenario = running[0][1]
            initial, goal = (Pose.stack([poses[k] for _, _, poses in running]) for k in (0, 1))
            simulation = Simulation(scenario, seeds=[s.seed for _, s, _ in running], poses=(initial, goal))
            try:
                results = run_simulation(simulation)
            finally:
                simulation.close()
            for (row, _, _), result in zip(running, results):
                metrics = result.metrics.to_dict()
                inactive = never_commanded(result.trajectory.valid)
                records[row].update(outcome=outcome(metrics, inactive), inactive=inactive, metrics=metrics)
        except Exception as error:  # recorded: the suite goes on and the table shows it
            for row, _, _ in running:
                records[row].update(error_record(error))
    return records


def error_record(error: Exception) -> dict:
    return {"outcome": "error", "detail": f"{type(error).__name__}: {error}", "traceback": traceback.format_exc(limit=5)}


def never_commanded(valid: np.ndarray) -> bool:
    """True when the controller reported no valid command at any control step (``valid`` (steps,) all False)."""
    return len(valid) > 0 and not np.any(valid)


def outcome(metrics: dict, inactive: bool = False) -> str:
    """ok, view_lost (converged but a feature was unseen at some step), inactive or the run's termination."""
    if metrics["converged"]:
        return "view_lost" if metrics["features_lost"] else "ok"
    return "inactive" if inactive else metrics["termination"]


# -- tables ---------------------------------------------------------------------------------------


METRIC_COLUMNS = (
    ("outcome", None),
    ("t conv (s)", "time_to_converge_s"),
    ("excursion (px)", "max_fov_excursion_px"),
    ("path (m)", "path_length_m"),
    ("retreat (m)", "max_retreat_m"),
    ("min depth (m)", "min_depth_m"),
    ("view lost (s)", "visibility_lost_s"),
    ("final (mm / deg)", None),
)


def _number(value, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def metric_cells(record: dict) -> list[str]:
    """The table cells of one record, in METRIC_COLUMNS order; a run that did not happen shows why."""
    label = OUTCOME_LABELS.get(record["outcome"], record["outcome"])
    metrics = record.get("metrics")
    if metrics is None:
        return [f"{label}: {record.get('detail', '')}", *["-"] * (len(METRIC_COLUMNS) - 1)]
    final = f"{metrics['final_position_error_m'] * 1000:.1f} / {metrics['final_rotation_error_deg']:.1f}"
    return [
        f"**{label}**" if record["outcome"] != "ok" else label,
        _number(metrics["time_to_converge_s"], 1),
        _number(metrics["max_fov_excursion_px"], 0),
        _number(metrics["path_length_m"], 2),
        _number(metrics["max_retreat_m"], 2),
        _number(metrics["min_depth_m"], 3),
        _number(metrics.get("visibility_lost_s"), 1),
        final,
    ]


def markdown_table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
    lines += ["| " + " | ".join(str(cell).replace("|", "/") for cell in row) + " |" for row in rows]
    return lines


def family_table(records: list[dict]) -> list[str]:
    """Every metric of every record, one row per (target, controller, test, sensing)."""
    header = ["target", "controller", "test", "sensing", *(name for name, _ in METRIC_COLUMNS)]
    rows = [[r["target"], r["controller"], r["test"], r["sensing"], *metric_cells(r)] for r in records]
    return markdown_table(header, rows)


def roll_cell(record: dict | None) -> str:
    if record is None:
        return "-"
    if record["outcome"] == "ok":
        return f"ok {record['metrics']['time_to_converge_s']:.1f} s"
    return f"**{OUTCOME_LABELS.get(record['outcome'], record['outcome']).removeprefix('FAIL ')}**"


def roll_table(records: list[dict], angles: list[float]) -> list[str]:
    """Outcome (and time to converge) per controller and sensing, one column per roll angle."""
    by_key = {(r["target"], r["controller"], r["sensing"], r["test"]): r for r in records}
    keys = list(dict.fromkeys((r["target"], r["controller"], r["sensing"]) for r in records))
    header = ["target", "controller", "sensing", *(f"{angle:g} deg" for angle in angles), "ok"]
    rows = []
    for key in keys:
        cells = [by_key.get((*key, roll_test_name(angle))) for angle in angles]
        ok = sum(1 for c in cells if c is not None and c["outcome"] == "ok")
        rows.append([*key, *(roll_cell(c) for c in cells), f"{ok}/{sum(c is not None for c in cells)}"])
    return markdown_table(header, rows)


def success_counts(records: list[dict]) -> dict[str, dict[str, int]]:
    """Per sensing profile: cells run, ok, and each failing outcome's count."""
    counts: dict[str, dict[str, int]] = {}
    for record in records:
        row = counts.setdefault(record["sensing"], {"cells": 0})
        row["cells"] += 1
        row[record["outcome"]] = row.get(record["outcome"], 0) + 1
    return counts


# -- figures --------------------------------------------------------------------------------------

OUTCOME_COLOURS = {
    "ok": "#2ca02c", "view_lost": "#ffbf00", "time_limit": "#d62728", "diverged": "#7f0000",
    "left_safe_set": "#9467bd", "features_lost": "#ff7f0e", "inactive": "#8c564b", "not_in_view": "#bbbbbb", "error": "#000000",
    "invalid_command": "#e377c2",
}


def roll_figure(records: list[dict], angles: list[float], path: Path) -> None:
    """Success vs roll angle: one row per controller, ideal and degraded side by side, coloured by outcome."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    sensings = list(dict.fromkeys(r["sensing"] for r in records))
    rows = list(dict.fromkeys(f"{r['target']}/{r['controller']}" for r in records))
    by_key = {(f"{r['target']}/{r['controller']}", r["sensing"], r["test"]): r for r in records}
    figure = Figure(figsize=(3.0 + 2.6 * len(sensings), 0.8 + 0.28 * len(rows)), layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(1, len(sensings), sharey=True, squeeze=False)[0]
    for ax, sensing in zip(axes, sensings):
        for i, row in enumerate(rows):
            for j, angle in enumerate(angles):
                record = by_key.get((row, sensing, roll_test_name(angle)))
                if record is None:
                    continue
                ax.add_patch(_square(j, i, OUTCOME_COLOURS.get(record["outcome"], "#000000")))
                if record["outcome"] == "ok":
                    ax.text(j, i, f"{record['metrics']['time_to_converge_s']:.0f}", ha="center", va="center", fontsize=6)
        ax.set_xlim(-0.5, len(angles) - 0.5)
        ax.set_ylim(len(rows) - 0.5, -0.5)
        ax.set_xticks(range(len(angles)), [f"{a:g}" for a in angles], fontsize=7)
        ax.set_yticks(range(len(rows)), rows, fontsize=7)
        ax.set_xlabel("rotation about the optical axis (deg)", fontsize=7)
        ax.set_title(sensing, fontsize=8)
    present = [o for o in OUTCOME_COLOURS if any(r["outcome"] == o for r in records)]
    figure.legend(
        handles=[Patch(color=OUTCOME_COLOURS[o], label=OUTCOME_LABELS[o]) for o in present],
        loc="outside lower center", ncols=min(4, len(present)), fontsize=6, frameon=False,
    )
    figure.suptitle("roll tests: outcome (number = seconds to converge)", fontsize=8)
    figure.savefig(path, dpi=100)


def _square(x: float, y: float, colour: str):
    from matplotlib.patches import Rectangle

    return Rectangle((x - 0.45, y - 0.45), 0.9, 0.9, color=colour)


def success_rate_figure(records: list[dict], path: Path) -> None:
    """Share of ok cells per controller over the whole suite, ideal vs degraded."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    sensings = list(dict.fromkeys(r["sensing"] for r in records))
    rows = list(dict.fromkeys(f"{r['target']}/{r['controller']}" for r in records))
    figure = Figure(figsize=(6.0, 0.8 + 0.25 * len(rows)), layout="constrained")
    FigureCanvasAgg(figure)
    ax = figure.subplots()
    height = 0.8 / max(1, len(sensings))
    for k, sensing in enumerate(sensings):
        shares = []
        for row in rows:
            mine = [r for r in records if f"{r['target']}/{r['controller']}" == row and r["sensing"] == sensing]
            shares.append(sum(r["outcome"] == "ok" for r in mine) / len(mine) if mine else 0.0)
        ax.barh([i + (k - (len(sensings) - 1) / 2) * height for i in range(len(rows))], shares, height, label=sensing)
    ax.set_yticks(range(len(rows)), rows, fontsize=7)
    ax.set_ylim(len(rows) - 0.5, -0.5)
    ax.set_xlim(0, 1)
    ax.set_xlabel("share of the suite's tests passed (ok)", fontsize=7)
    ax.tick_params(axis="x", labelsize=7)
    ax.legend(fontsize=7)
    figure.savefig(path, dpi=100)
