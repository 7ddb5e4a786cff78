"""The standard visual-servoing benchmark: its outcome classes (the ``benchmark`` referee), tables and figures.

The test set is the study ``scenarios/studies/benchmark.yaml``: a condition (a cell) is one (target,
controller, test, sensing) combination, the controller's base scenario with overrides, exactly what ``vsim
run BASE --set KEY=VALUE ...`` loads (:func:`cell_command`); the cells of one controller under one sensing
profile differ only in their start and goal and run as one Simulation of a world per cell. The referee
classes each run (:func:`outcome`); only ``ok`` (converged with every feature seen at every step) is a
success. The tables and figures take the study's rows as :func:`cell_records` makes them.
"""
from __future__ import annotations

import shlex
from pathlib import Path

import numpy as np

from vsim.resources import scenarios_dir
from vsim.run.atomic import save_figure
from vsim.study.parts import Referee, register_referee

STUDY_PATH = scenarios_dir() / "studies" / "benchmark.yaml"
ROLL_FAMILY = "roll"

OUTCOME_LABELS = {
    "ok": "ok",
    "view_lost": "FAIL view lost (converged)",
    "time_limit": "FAIL not converged",
    "diverged": "FAIL diverged",
    "too_far": "FAIL too far",
    "left_safe_set": "FAIL left safe set",
    "features_lost": "FAIL features lost",
    "invalid_command": "FAIL invalid command (MuJoCo refused it)",
    "inactive": "FAIL no command (start outside the law's domain)",
    "error": "ERROR",
}


def roll_test_name(angle_deg: float) -> str:
    """The roll family's test at ``angle_deg`` about the optical axis (roll_030, ...)."""
    return f"roll_{int(round(angle_deg)):03d}"


def never_commanded(valid: np.ndarray) -> bool:
    """True when the controller reported no valid command at any control step (``valid`` (steps,) all False)."""
    return len(valid) > 0 and not np.any(valid)


def outcome(metrics: dict, inactive: bool = False) -> str:
    """ok, view_lost (converged but a feature was unseen at some step), inactive or the run's termination."""
    if metrics["converged"]:
        return "view_lost" if metrics["features_lost"] else "ok"
    return "inactive" if inactive else metrics["termination"]


@register_referee
class BenchmarkReferee(Referee):
    """The benchmark's outcome of each run (:func:`outcome`) and whether the controller never acted."""

    name = "benchmark"
    columns = {"outcome": str, "inactive": bool}
    report = {"tally": ["outcome"], "median": ["time_to_converge_s"]}

    def score(self, world: int, result) -> dict:
        inactive = never_commanded(result.trajectory.valid)
        return {"outcome": outcome(result.metrics.to_dict(), inactive), "inactive": inactive}


def cell_records(rows: list[dict]) -> list[dict]:
    """The study's rows as the tables take them: ``target`` (the part), ``controller`` (the base), ``test``,
    ``sensing``, ``family``, the outcome ('error' for a trial that could not run) and the metrics."""
    return [
        {**row, "target": row["part"], "controller": row["base"], "cell": row["condition"],
         "outcome": row["outcome"] if row.get("status") == "ok" else "error"}
        for row in rows
    ]


def cell_command(condition, seed: int) -> str:
    """The ``vsim run`` command line (from the repository root) that runs a cell: its base and overrides."""
    words = ["vsim", "run", str(Path(condition.base.path).relative_to(scenarios_dir().parent))]
    for item in [*(item for item in condition.overrides if not item.startswith("seed=")), f"seed={seed}"]:
        words += ["--set", item]
    return " ".join(shlex.quote(word) for word in words)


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
    return "-" if value is None or value != value else f"{value:.{digits}f}"


def metric_cells(record: dict) -> list[str]:
    """The table cells of one record, in METRIC_COLUMNS order; a run that did not happen shows why."""
    label = OUTCOME_LABELS.get(record["outcome"], record["outcome"])
    if record.get("status") != "ok":
        return [f"{label}: {record.get('error', '')}", *["-"] * (len(METRIC_COLUMNS) - 1)]
    final = f"{record['final_position_error_m'] * 1000:.1f} / {record['final_rotation_error_deg']:.1f}"
    return [
        f"**{label}**" if record["outcome"] != "ok" else label,
        _number(record["time_to_converge_s"], 1),
        _number(record["max_fov_excursion_px"], 0),
        _number(record["path_length_m"], 2),
        _number(record["max_retreat_m"], 2),
        _number(record["min_depth_m"], 3),
        _number(record.get("visibility_lost_s"), 1),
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
        return f"ok {record['time_to_converge_s']:.1f} s"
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
    "left_safe_set": "#9467bd", "features_lost": "#ff7f0e", "inactive": "#8c564b", "error": "#000000",
    "invalid_command": "#e377c2", "too_far": "#bcbd22",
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
                    seconds = record["time_to_converge_s"]
                    ax.text(j, i, f"{seconds:.1f}" if seconds < 9.95 else f"{seconds:.0f}", ha="center", va="center", fontsize=6)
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
    save_figure(figure, path, 100)


def _square(x: float, y: float, colour: str):
    from matplotlib.patches import Rectangle

    return Rectangle((x - 0.45, y - 0.45), 0.9, 0.9, color=colour)


def success_rate_figure(records: list[dict], path: Path) -> None:
    """Share of ok cells per controller over the whole suite, ideal vs degraded (no bar where none ran)."""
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
            shares.append(sum(r["outcome"] == "ok" for r in mine) / len(mine) if mine else np.nan)  # not run: no bar
        ax.barh([i + (k - (len(sensings) - 1) / 2) * height for i in range(len(rows))], shares, height, label=sensing)
    ax.set_yticks(range(len(rows)), rows, fontsize=7)
    ax.set_ylim(len(rows) - 0.5, -0.5)
    ax.set_xlim(0, 1)
    ax.set_xlabel("share of the suite's tests passed (ok)", fontsize=7)
    ax.tick_params(axis="x", labelsize=7)
    ax.legend(fontsize=7)
    save_figure(figure, path, 100)
