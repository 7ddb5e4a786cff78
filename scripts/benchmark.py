"""vsim's benchmark: the standard visual-servoing test set and the paper reproductions, with a report.

Every part is a study file of scenarios/studies/ run by the study engine (as ``vsim sweep`` runs it), each into
a folder of its own under ``--out`` (a rerun resumes it):

1. The test set, benchmark.yaml: every controller that fits a target, on rotations about the optical axis,
   axial moves, a tilted start, a general move and a close start, ideal and degraded sensing
   (vsim.run.benchmark: the referee's outcome classes, tables, figures).
2. The papers' studies: paper000_face(_rendered).yaml, paper001_sphere(_rendered).yaml,
   paper002_pyramid.yaml, paper002_sec4(_rendered).yaml (their samplers and referees in vsim/study/).
3. docs/benchmark.md (tables, settings, machine, command, date) and its figures in docs/benchmark/.

    python scripts/benchmark.py                 # the full suite (sized for ~30 min on 2 cores)
    python scripts/benchmark.py --quick         # of the rolls only 90 and 180 deg, a few study trials (~3 min)
    python scripts/benchmark.py --list          # every cell id
    python scripts/benchmark.py --show face/ibvs/roll_090/degraded   # the `vsim run` command of a cell
    python scripts/benchmark.py --only 'face/ibvs/*' --no-studies --report /tmp/b.md --figures /tmp/b

A partial run (``--quick``, ``--only`` or ``--no-studies``) writes its results, report and figures under
runs/benchmark-partial/ by default: only a full run replaces docs/benchmark.md and docs/benchmark/. Every output
is checked before anything runs (exit status 2 and one ``error:`` line).
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import vsim  # noqa: E402,F401  (chooses the GL back end before mujoco loads)
from vsim.cli import CliError, writable_dir, writable_file  # noqa: E402
from vsim.run import benchmark as bench  # noqa: E402
from vsim.run.atomic import write_text  # noqa: E402
from vsim.run.scenario import ScenarioError  # noqa: E402
from vsim.study import report as study_report  # noqa: E402
from vsim.study.engine import execute, prepare  # noqa: E402
from vsim.study.spec import Interrupted, conditions, load_study, read_yaml  # noqa: E402

STUDIES_DIR = ROOT / "scenarios" / "studies"
QUICK_ROLL = ("roll_090", "roll_180")


@dataclass(frozen=True)
class Paper:
    name: str  # paper and sensing, e.g. "paper 000 (face NF), analytic"
    files: tuple[str, ...]  # study files under scenarios/studies/
    quick_trials: int  # trials a condition in --quick mode (the Sec. 4 files hold one each anyway)


PAPERS = (
    Paper("paper 000 (face NF), analytic", ("paper000_face",), 2),
    Paper("paper 000 (face NF), rendered", ("paper000_face_rendered",), 1),
    Paper("paper 001 (sphere NF), analytic", ("paper001_sphere",), 1),
    Paper("paper 001 (sphere NF), rendered", ("paper001_sphere_rendered",), 1),
    Paper("paper 002 (pyramid two-stage), analytic + rendered Sec. 4",
          ("paper002_pyramid", "paper002_sec4", "paper002_sec4_rendered"), 1),
)


def run_study(path: Path, out: Path, workers: int, backend: str, trials: int | None = None, only=()) -> dict:
    """One study file through the engine into ``out``: its rows, summary, command and wall time."""
    started = time.perf_counter()
    study = load_study(path, trials=trials)
    outcome = execute(prepare(study, out, only=list(only)), backend=backend, workers=workers)
    frame, manifest, _ = study_report.load_table(out)
    words = ["vsim", "sweep", os.path.relpath(path, ROOT), "--out", os.path.relpath(out, ROOT)]
    words += ["--trials", str(trials)] if trials else []
    return {
        "file": path.stem, "rows": outcome.rows, "summary": study_report.summarize(frame, manifest["report"]),
        "command": " ".join(shlex.quote(word) for word in words), "wall_s": time.perf_counter() - started,
    }


# -- the report -----------------------------------------------------------------------------------


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        names = [line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines() if line.startswith("model name")]
        cpu = names[0] if names else cpu
    except OSError:
        pass
    import mujoco
    import numpy

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (
        f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}; Python {platform.python_version()}, "
        f"MuJoCo {mujoco.__version__}, NumPy {numpy.__version__}; load average at the end {load:.1f}"
    )


def family_lines(families: dict, records: list[dict], angles: list[float], figures: Path, report: Path) -> list[str]:
    lines = []
    for family, title in families.items():
        mine = [r for r in records if r["family"] == family]
        if not mine:
            continue
        lines += [f"## Test family: {title}", ""]
        if family == bench.ROLL_FAMILY:
            lines += bench.roll_table(mine, angles) + [""]
            figure = figures / "roll_outcomes.png"
            bench.roll_figure(mine, angles, figure)
            lines += [f"![roll outcomes]({os.path.relpath(figure, report.parent)})", "", "<details><summary>every metric of the roll cells</summary>", ""]
            lines += bench.family_table(mine) + ["", "</details>", ""]
        else:
            lines += bench.family_table(mine) + [""]
    return lines



def headline_lines(records: list[dict], papers: list[dict]) -> list[str]:
    lines = ["## Headline", ""]
    for sensing, counts in bench.success_counts(records).items():
        fails = ", ".join(f"{bench.OUTCOME_LABELS.get(k, k)} {v}" for k, v in sorted(counts.items()) if k not in ("cells", "ok"))
        lines.append(f"* {sensing}: **{counts.get('ok', 0)} of {counts['cells']} cells ok**" + (f" ({fails})" if fails else ""))
    by_controller: dict[str, list[int]] = {}
    for record in records:
        tally = by_controller.setdefault(f"{record['target']}/{record['controller']}", [0, 0])
        tally[0] += record["outcome"] == "ok"
        tally[1] += 1
    if by_controller:
        lines.append("* ok per controller (both sensings): " + ", ".join(f"{k} {ok}/{n}" for k, (ok, n) in by_controller.items()))
    for paper in papers:
        lines.append(f"* {paper['name']}: {paper_headline(paper)}")
    return lines + [""]


def paper_headline(paper: dict) -> str:
    """Successes (or convergences) over every row of the paper's studies, and the wall time."""
    parts = []
    for study in paper["studies"]:
        rows, ran = study["summary"], sum(row["n"] - row["errors"] for row in study["summary"])
        flag = next((name for name in ("success", "converged") if rows and name in rows[0]), None)
        count = sum(row[flag] for row in rows) if flag else 0
        parts.append(f"{study['file']}: {count} of {ran} runs {flag or 'ran'} over {len(rows)} rows"
                     + (f", {sum(row['errors'] for row in rows)} errors" if any(row["errors"] for row in rows) else ""))
    return "; ".join(parts + [f"{sum(study['wall_s'] for study in paper['studies']):.0f} s"])


def settings_lines(study_file: Path) -> list[str]:
    data = read_yaml(study_file)
    definitions = data.get("definitions", {})
    lines = ["## Settings", "", f"The test set is `{os.path.relpath(study_file, ROOT)}`. Sensing profiles (applied to every controller's base scenario):", ""]
    for name, profile in definitions.get("sensing", {}).items():
        lines.append(f"* **{name}**: " + ", ".join(f"`{k}: {json.dumps(v)}`" for k, v in profile.items()))
    lines += [
        "* every cell: " + ", ".join(f"`{k}: {json.dumps(v)}`" for k, v in data.get("set", {}).items()),
        "",
        "Outcome: **ok** = converged (position and rotation error under the tolerance, held) with every feature "
        "seen at every step; *view lost (converged)* = converged after some feature left the image or was hidden by the body (excursion 0 means hidden only); "
        "*not converged* = time limit; *no command* = the controller reported no valid command at any step (its start is outside the law's domain); *diverged* = a feature at or behind the camera (or a non-finite pose); *too far* = the target beyond `termination.max_distance` (5 m), from where a run may have come back (IBVS at 170 deg); "
        "*left safe set* = the controller reported its state outside its domain. Excursion = how far a feature got beyond the image border "
        "(`inf`: behind the camera); retreat = the largest distance along the optical axis beyond the start's and "
        "the goal's; view lost = time with some feature unseen; final = position (mm) / rotation (deg) error at the end.",
        "",
        "Controllers and their base scenarios (gains, plant and control period come from these files):",
        "",
    ]
    for part in data.get("parts", []):
        bases = []
        for name, entry in part["bases"].items():
            path, levels = (entry, {}) if isinstance(entry, str) else (entry["scenario"], entry.get("levels", {}))
            retuned = "".join(f"; in **{level}** cells " + ", ".join(f"`{k}: {json.dumps(v)}`" for k, v in values.items())
                              for level, values in levels.items())
            bases.append(f"{name} (`{os.path.relpath((study_file.parent / path).resolve(), ROOT)}`{retuned})")
        settings = dict(part.get("set", {}))
        goal = settings.pop("goal.target_in_camera", {}).get("position")
        settings.pop("duration_s", None)
        also = "".join(f"; `{key}: {json.dumps(value)}`" for key, value in settings.items())
        lines.append(f"* **{part['name']}**: goal {goal} m{also}; {', '.join(bases)}")
    lines += [
        "",
        "Rerun one cell: `python scripts/benchmark.py --show TARGET/CONTROLLER/TEST/SENSING` prints its "
        "`vsim run scenarios/... --set ...` command.",
        "",
    ]
    return lines


def paper_lines(papers: list[dict]) -> list[str]:
    lines = [
        "## Paper reproductions",
        "",
        "The random-trial studies of the controller issues, each a study file run by the study engine (their samplers, "
        "referees, outcome classes and tolerances: vsim/study/face.py, sphere.py, pyramid.py).",
        "",
    ]
    for paper in papers:
        lines += [f"### {paper['name']}", ""]
        for study in paper["studies"]:
            lines += [f"`{study['command']}` ({study['wall_s']:.0f} s)", ""]
            summary = study["summary"]
            if summary:
                header = list(dict.fromkeys(key for row in summary for key in row))
                lines += bench.markdown_table(header, [[study_report._text(row.get(k)) for k in header] for row in summary])
                lines.append("")
    return lines


def write_report(path: Path, study_file: Path, records: list[dict], papers: list[dict], angles: list[float], context: dict) -> None:
    figures = context["figures"]
    figures.mkdir(parents=True, exist_ok=True)
    families = read_yaml(study_file).get("definitions", {}).get("families", {})
    lines = [
        "# vsim benchmark",
        "",
        f"Produced by `{context['command']}` on {context['date']} ({'quick' if context['quick'] else 'full'} mode, "
        f"{context['workers']} workers): test set {context['cells_s']:.0f} s, studies {context['studies_s']:.0f} s, "
        f"total {context['total_s']:.0f} s wall.",
        "",
        f"Machine: {machine()}.",
        "",
        f"Raw results: `{context['out']}` (a study folder each: `vsim report DIR`, `pandas.read_parquet(\"DIR/trials.parquet\")`).",
        "",
        *headline_lines(records, papers),
        *settings_lines(study_file),
        *family_lines(families, records, angles, figures, path),
    ]
    if records:
        figure = figures / "success_by_controller.png"
        bench.success_rate_figure(records, figure)
        lines += ["## Share of tests passed per controller", "", f"![success by controller]({os.path.relpath(figure, path.parent)})", ""]
    lines += paper_lines(papers)
    write_text(path, "\n".join(lines) + "\n")


# -- main -----------------------------------------------------------------------------------------


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true",
                        help=f"of the roll tests only {', '.join(QUICK_ROLL)} (the other tests all), and a few study trials")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2), or Ray CPUs")
    parser.add_argument("--backend", choices=("local", "ray"), default="local")
    parser.add_argument("--out", type=Path, help="raw results directory (default runs/benchmark; a partial run's "
                        "runs/benchmark-partial)")
    parser.add_argument("--report", type=Path, help="the report (default docs/benchmark.md; a partial run's OUT/benchmark.md)")
    parser.add_argument("--figures", type=Path, help="its figures (default docs/benchmark; a partial run's OUT/figures)")
    parser.add_argument("--study", type=Path, default=bench.STUDY_PATH, help="the test set's study file")
    parser.add_argument("--only", nargs="+", default=[], metavar="GLOB", help="cells whose id matches, e.g. 'face/ibvs/*'")
    parser.add_argument("--no-studies", action="store_true", help="skip the paper reproductions")
    parser.add_argument("--list", action="store_true", help="print every cell id and exit")
    parser.add_argument("--show", metavar="CELL", help="print the vsim run command of one cell and exit")
    args = parser.parse_args(argv)
    if args.workers < 1:
        parser.error(f"--workers {args.workers}: must be at least 1")
    partial = args.quick or bool(args.only) or args.no_studies  # never replaces the published report
    args.out = args.out or ROOT / "runs" / ("benchmark-partial" if partial else "benchmark")
    args.report = args.report or (args.out / "benchmark.md" if partial else ROOT / "docs" / "benchmark.md")
    args.figures = args.figures or (args.out / "figures" if partial else ROOT / "docs" / "benchmark")
    return args


def check_outputs(args) -> None:
    """Every output path as the CLI checks its own (CliError: its one line), before anything runs."""
    writable_dir(str(args.out), "--out")
    if args.report.parent.absolute() == args.out.absolute():  # a partial run's OUT/benchmark.md: OUT is made by the run
        writable_dir(str(args.out), "--out", (Path(args.report.name),))
    else:
        writable_file(str(args.report), "--report")
    writable_dir(str(args.figures), "--figures")


def chosen_cells(every: list, only: list[str], quick: bool) -> list[str]:
    """The ids of the cells to run: those matching ``only`` (all when empty), in --quick mode only QUICK_ROLL's rolls."""
    from fnmatch import fnmatch

    chosen = [c for c in every if not only or any(fnmatch(c.id, pattern) for pattern in only)]
    if quick:
        chosen = [c for c in chosen if c.columns.get("family") != bench.ROLL_FAMILY or c.columns["test"] in QUICK_ROLL]
    if not chosen:
        raise ScenarioError(f"--only {' '.join(only)}: no cell matches; `--list` prints them (e.g. face/ibvs/roll_090/ideal)")
    return [c.id for c in chosen]


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        study = load_study(args.study)
        every = conditions(study)
        if args.list or args.show:
            return show(every, args.show, study.seed)
        cells = chosen_cells(every, args.only, args.quick)
        check_outputs(args)
        return run(args, sys.argv[1:] if argv is None else argv, every, cells)
    except (ScenarioError, CliError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except Interrupted as stop:  # the finished trials are kept: a rerun resumes them
        print(f"error: {stop}", file=sys.stderr)
        return 128 + stop.signum


def run(args, argv: list[str], every: list, cells: list[str]) -> int:
    """The chosen cells and the papers' studies, then the report (``argv``: the command line it records)."""
    angles = sorted({int(c.columns["test"][5:]) for c in every if c.id in set(cells) and c.columns.get("family") == bench.ROLL_FAMILY})
    started = time.perf_counter()
    test_set = run_study(args.study, args.out / "cells", args.workers, args.backend, only=cells)
    records = bench.cell_records(test_set["rows"])
    cells_s = time.perf_counter() - started
    papers = []
    for paper in () if args.no_studies else PAPERS:
        trials = paper.quick_trials if args.quick else None
        studies = [run_study(STUDIES_DIR / f"{name}.yaml", args.out / "studies" / name, args.workers, args.backend, trials)
                   for name in paper.files]
        papers.append({"name": paper.name, "studies": studies})
    total_s = time.perf_counter() - started
    context = {
        "command": " ".join(["python scripts/benchmark.py", *(shlex.quote(a) for a in argv)]),
        "date": datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z"),
        "quick": args.quick, "workers": args.workers, "cells_s": cells_s, "studies_s": total_s - cells_s,
        "total_s": total_s, "out": os.path.relpath(args.out, ROOT), "figures": args.figures,
    }
    write_report(args.report, args.study, records, papers, angles, context)
    ok = sum(r["outcome"] == "ok" for r in records)
    print(f"{ok} of {len(records)} cells ok; test set {cells_s:.0f} s, studies {total_s - cells_s:.0f} s; report {args.report}")
    return 0


def show(every: list, cell_id: str | None, seed: int) -> int:
    if cell_id is None:
        for condition in every:
            print(condition.id)
        return 0
    match = [condition for condition in every if condition.id == cell_id]
    if not match:
        print(f"error: --show {cell_id}: no such cell; `--list` prints them (e.g. face/ibvs/roll_090/ideal)", file=sys.stderr)
        return 2
    print(bench.cell_command(match[0], seed))
    return 0


if __name__ == "__main__":
    sys.exit(main())
