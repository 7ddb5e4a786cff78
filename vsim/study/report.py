"""A study's summary table and figures, from its trial table (``vsim report DIR``).

The summary has one row per combination of the report's ``rows`` columns (in the order the trials
appear): ``n`` trials, ``errors`` (trials that could not run), then over the trials that ran: ``counts``
(how many are true; - where no trial holds the column), ``tally`` (how many hold each value), ``median`` (of the values present) and
``per_level`` (for {column: boolean}: trues / trials at each level of the column, a null level as null).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from vsim.run.atomic import save_figure
from vsim.study import results
from vsim.study.spec import StudyError


def study_manifest(out: Path) -> dict:
    """The folder's study.json; StudyError where vsim sweep made none."""
    manifest = results.read_manifest(Path(out))
    if manifest is None and (Path(out) / results.MANIFEST).exists():
        raise StudyError(f"report {out}: not a study folder (its {results.MANIFEST} is not one vsim sweep wrote: "
                         "not JSON, or without a study's fields)")
    if manifest is None:
        raise StudyError(f"report {out}: not a study folder (no {results.MANIFEST} made by vsim sweep)")
    return manifest


def load_table(out: Path):
    """(DataFrame of the folder's trials of its last plan that finished or could not run, in plan order; its
    manifest; a line per problem met in its table)."""
    import pandas as pd

    manifest = study_manifest(out)
    rows, problems = results.load_rows(Path(out), manifest["columns"], repair=False, with_errors=True)
    ordered = [rows[key] for key in manifest["keys"] if key in rows]
    return pd.DataFrame(ordered, columns=list(manifest["columns"])), manifest, problems


def summarize(frame, spec: dict) -> list[dict]:
    """The summary rows of a trial table (see the module docstring)."""
    keys = spec.get("rows", [])
    summary = []
    for values, positions in _positions(frame, keys).items():
        group = frame.iloc[positions]
        ran = group[group["status"] == "ok"]
        row = {**dict(zip(keys, values)), "n": len(group), "errors": int((group["status"] != "ok").sum())}
        for name in spec.get("counts", []):  # None where no trial holds the column (a part whose referee writes none)
            row[name] = _count(ran[name])
        for name in spec.get("tally", []):
            counts = ran[name].dropna().value_counts()
            row[name] = {str(k): int(v) for k, v in sorted(counts.items(), key=lambda kv: str(kv[0]))}
        for name in spec.get("median", []):
            present = ran[name].dropna()
            row[f"median {name}"] = float(np.median(present)) if len(present) else None
        for level_column, flag in (spec.get("per_level") or {}).items():
            row[f"{flag} by {level_column}"] = {
                _level_text(level): [_count(ran.iloc[positions][flag]), len(positions)]
                for (level,), positions in _positions(ran, [level_column]).items()
            }
        summary.append(row)
    return summary


def _count(values) -> int | None:
    """How many of a flag column's values are true; None where none is present."""
    return int(values.fillna(False).astype(bool).sum()) if values.notna().any() else None


def _level_text(level) -> str:
    """A level's name in a per-level count: null for a null level, a whole number without '.0' (a number column
    with a null level is read as floats)."""
    if level is None:
        return "null"
    if isinstance(level, float) and level.is_integer():
        return str(int(level))
    return str(level)


def _text(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, dict):
        parts = [f"{k} {_text(v[0])}/{v[1]}" if isinstance(v, list) else f"{k} {v}" for k, v in value.items()]
        return ", ".join(parts) or "-"
    return str(value)


def format_table(summary: list[dict]) -> list[str]:
    """The summary as aligned text, one line per row under a header."""
    if not summary:
        return ["(no finished trials)"]
    header = list(dict.fromkeys(key for row in summary for key in row))
    cells = [[_text(row.get(key)) for key in header] for row in summary]
    widths = [max(len(name), *(len(line[k]) for line in cells)) for k, name in enumerate(header)]
    lines = ["  ".join(name.ljust(width) for name, width in zip(header, widths))]
    lines += ["  ".join(cell.ljust(width) for cell, width in zip(line, widths)) for line in cells]
    return lines


def _label(row: dict, keys: list[str]) -> str:
    return " / ".join(_text(row[key]) for key in keys) or "all"


COUNTS_PLOT = "counts.png"


def _plot_name(column: str) -> str:
    """The figure file of a tally or median column."""
    return f"{column}.png"


def plot_names(spec: dict) -> list[str]:
    """The files :func:`write_plots` may write for a report spec."""
    names = [COUNTS_PLOT] if spec.get("counts") else []
    names += [_plot_name(name) for name in spec.get("tally", [])]
    return names + [_plot_name(name) for name in spec.get("median", [])[:1]]


def write_plots(frame, summary: list[dict], spec: dict, directory: Path) -> list[Path]:
    """PNG figures of the summary: the share of each count per row, the tally per row, the spread of the
    first median column per row. Returns the paths written: none for a summary without rows (no trial has
    finished; old: empty figures and matplotlib's warnings). Every text is drawn as written (a label with '$' is
    no mathtext)."""
    if not summary:
        return []
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    keys = spec.get("rows", [])
    labels = [_label(row, keys) for row in summary]
    written = []

    def figure(title: str):
        fig = Figure(figsize=(7.0, 1.2 + 0.3 * len(summary)), layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.subplots()
        ax.set_title(title, fontsize=9, parse_math=False)
        ax.set_yticks(range(len(labels)), labels, fontsize=7, parse_math=False)
        ax.set_ylim(len(labels) - 0.5, -0.5)
        return fig, ax

    counts = spec.get("counts", [])
    if counts:
        fig, ax = figure("share of the trials that ran")
        height = 0.8 / len(counts)
        for k, name in enumerate(counts):
            shares = [np.nan if row[name] is None else row[name] / max(1, row["n"] - row["errors"]) for row in summary]
            ax.barh([i + (k - (len(counts) - 1) / 2) * height for i in range(len(summary))], shares, height, label=name)
        ax.set_xlim(0, 1)
        _legend(ax)
        written.append(save_figure(fig, directory / COUNTS_PLOT, 100))
    for name in spec.get("tally", []):
        fig, ax = figure(f"{name} per row")
        values = list(dict.fromkeys(value for row in summary for value in row[name]))
        left = np.zeros(len(summary))
        for value in values:
            widths = np.array([row[name].get(value, 0) for row in summary], dtype=float)
            ax.barh(range(len(summary)), widths, left=left, label=value)
            left += widths
        ax.set_xlabel("trials", fontsize=7)
        if values:  # a tally of no trials (every run succeeded) has no bars to name
            _legend(ax)
        written.append(save_figure(fig, directory / _plot_name(name), 100))
    medians = spec.get("median", [])
    if medians:
        name = medians[0]
        groups = _positions(frame, keys)
        data = [frame.iloc[positions][name].dropna().to_numpy(dtype=float) for positions in groups.values()]
        if any(len(values) for values in data):
            fig, ax = figure(f"{name} per row")
            ax.boxplot([values if len(values) else [np.nan] for values in data], orientation="horizontal",
                       positions=range(len(data)), widths=0.6)
            ax.set_yticks(range(len(labels)), labels, fontsize=7, parse_math=False)
            ax.set_xlabel(name, fontsize=7, parse_math=False)
            written.append(save_figure(fig, directory / _plot_name(name), 100))
    return written


def _legend(ax) -> None:
    """The axes' legend, its entries (the study's labels and values) drawn as written, not as mathtext."""
    for text in ax.legend(fontsize=7).get_texts():
        text.set_parse_math(False)


def _positions(frame, keys: list[str]) -> dict[tuple, list[int]]:
    """The rows of each summary row, by its key values; a missing value (a null level: None, or NaN in a number
    column, which is not equal to itself) is one key, None (old: each NaN trial made a row of its own)."""
    groups: dict[tuple, list[int]] = {}
    for position, values in enumerate(frame[keys].itertuples(index=False, name=None) if keys else [()] * len(frame)):
        key = tuple(None if isinstance(value, float) and math.isnan(value) else value for value in values)
        groups.setdefault(key, []).append(position)
    return groups


