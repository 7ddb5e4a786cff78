"""vsim's benchmark: the standard visual-servoing test set and the paper reproductions, with a report.

1. The test set of scenarios/benchmark/suite.yaml (vsim.run.benchmark): every controller that fits
   a target, on rotations about the optical axis, translations along it, a far tilted start with a
   close goal, a general motion and a very close start, each under ideal and degraded sensing; the
   cells of one controller and sensing profile as one Simulation of a world per cell, these batches in
   a spawn process pool, each record appended to RESULTS/cells.jsonl as its batch finishes
   (``--resume`` keeps the finished cells and studies of an interrupted run).
2. The random-trial studies of papers 000, 001 and 002 (scripts/study_*.py, run as subprocesses one
   after the other, each with ``--workers``), with the analytic sensor and with the rendered pipeline;
   their JSON (or, for a script without ``--json``, its records and printed table) goes to
   RESULTS/studies/.
3. docs/benchmark.md (tables, settings, machine, command, date) and its figures in docs/benchmark/.

    python scripts/benchmark.py                 # the full suite (sized for ~30 min on 2 cores)
    python scripts/benchmark.py --quick         # a subset of roll angles, a few study trials (~3 min)
    python scripts/benchmark.py --list          # every cell id
    python scripts/benchmark.py --show face/ibvs/roll_090/degraded   # the `vsim run` command of a cell
    python scripts/benchmark.py --only 'face/ibvs/*' --no-studies --report /tmp/b.md --figures /tmp/b
"""
from __future__ import annotations

import argparse
import datetime
import json
import multiprocessing
import os
import platform
import shlex
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import vsim  # noqa: E402,F401  (chooses the GL back end before mujoco loads)
from vsim.run import benchmark as bench  # noqa: E402
from vsim.run.scenario import ScenarioError  # noqa: E402

CELLS_FILE = "cells.jsonl"
QUICK_ROLL_DEG = [90, 180]
# Longest cells first, so that the pool's last minutes are not one worker's long run.
TARGET_ORDER = {"pyramid": 0, "face": 1, "sphere": 2, "cloud": 3}


@dataclass(frozen=True)
class Study:
    name: str  # paper and sensing, e.g. "paper 000 face, analytic"
    script: str
    counts: tuple[str, ...]  # trial-count arguments of the full suite
    quick_counts: tuple[str, ...]
    rendered: bool


STUDIES = (  # the pyramid script's --rendered adds the rendered Sec. 4 runs to its analytic study
    Study("paper 000 (face NF), analytic", "scripts/study_face.py", ("--pairs", "200"), ("--pairs", "2"), False),
    Study("paper 000 (face NF), rendered", "scripts/study_face.py", ("--pairs", "20"), ("--pairs", "1"), True),
    Study("paper 001 (sphere NF), analytic", "scripts/study_sphere.py", ("--trials", "50", "--damped-trials", "30"), ("--trials", "1"), False),
    Study("paper 001 (sphere NF), rendered", "scripts/study_sphere.py", ("--trials", "10", "--damped-trials", "5"), ("--trials", "1"), True),
    Study("paper 002 (pyramid two-stage), analytic + rendered Sec. 4", "scripts/study_pyramid.py", ("--trials", "100"), ("--trials", "1"), True),
)


# -- the test set ---------------------------------------------------------------------------------


def run_cells(cells: list, workers: int, out: Path, resume: bool) -> list[dict]:
    from tqdm import tqdm

    path = out / CELLS_FILE
    done = {r["cell"]: r for r in _read_jsonl(path)} if resume else {}
    done = {cell.id: done[cell.id] for cell in cells if cell.id in done and done[cell.id]["command"] == cell.command()}
    groups: dict[tuple, list] = {}
    for cell in sorted((c for c in cells if c.id not in done), key=lambda c: TARGET_ORDER.get(c.target, 9)):
        groups.setdefault(cell.group, []).append(cell)
    path.write_text("".join(json.dumps(r) + "\n" for r in done.values()))
    bar = tqdm(total=len(cells), initial=len(done), desc="cells", unit="cell", file=sys.stderr)
    with open(path, "a") as sink:
        if workers == 1:
            for group in groups.values():
                _store(sink, done, bench.run_cells(group), bar)
        else:
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
                for future in as_completed([pool.submit(bench.run_cells, group) for group in groups.values()]):
                    _store(sink, done, future.result(), bar)
    bar.close()
    return [done[cell.id] for cell in cells]


def _store(sink, done: dict, records: list[dict], bar) -> None:
    for record in records:
        sink.write(json.dumps(record) + "\n")
        done[record["cell"]] = record
    sink.flush()
    bar.update(len(records))


def _read_jsonl(path: Path) -> list[dict]:
    if not path.exists():
        return []
    records = []
    for line in path.read_text().splitlines():
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            continue  # a line an interruption cut short: that cell runs again
    return records


# -- the studies ----------------------------------------------------------------------------------


def study_flags(script: str) -> str:
    """The script's --help text (which flags it takes)."""
    return subprocess.run([sys.executable, script, "--help"], cwd=ROOT, capture_output=True, text=True).stdout


def trial_counts(study: Study, quick: bool, scale: float) -> list[str]:
    """The study's trial-count arguments, the full ones times ``scale`` (at least 1 each)."""
    if quick:
        return list(study.quick_counts)
    flags, counts = study.counts[::2], study.counts[1::2]
    return [word for flag, count in zip(flags, counts) for word in (flag, str(max(1, round(int(count) * scale))))]


def run_study(study: Study, quick: bool, workers: int, out: Path, scale: float = 1.0, resume: bool = False) -> dict:
    """Run one study script; its record holds the command, wall time, exit status and what it wrote.

    The record is saved beside the study's output; with ``resume`` a saved record of the same command is kept.
    """
    stem = out / "studies" / f"{Path(study.script).stem}_{'rendered' if study.rendered else 'analytic'}"
    stem.parent.mkdir(parents=True, exist_ok=True)
    flags = study_flags(study.script)
    record = {"name": study.name, "script": study.script, "rendered": study.rendered}
    if study.rendered and "--rendered" not in flags:
        return {**record, "status": "unavailable", "detail": f"{study.script} has no --rendered flag yet"}
    args = [study.script, *trial_counts(study, quick, scale), "--workers", str(workers)]
    if study.rendered:
        args.append("--rendered")
    relative = Path(os.path.relpath(stem, ROOT))
    if "--json" in flags:
        args += ["--json", str(relative.with_suffix(".json"))]
    else:
        args += ["--records", str(relative.with_suffix(".jsonl"))]
    record["command"] = " ".join(shlex.quote(a) for a in ["python", *args])
    saved = stem.with_suffix(".record.json")
    if resume and saved.exists() and json.loads(saved.read_text()).get("command") == record["command"]:
        return json.loads(saved.read_text())
    started = time.perf_counter()
    completed = subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True)
    record["wall_s"] = time.perf_counter() - started
    stem.with_suffix(".log").write_text(completed.stdout + "\n--- stderr ---\n" + completed.stderr)
    record.update(returncode=completed.returncode, stdout=completed.stdout, status="ok" if completed.returncode == 0 else "failed")
    if completed.returncode != 0:
        record["detail"] = (completed.stderr.strip().splitlines() or ["no output"])[-1]
    if stem.with_suffix(".json").exists() and "--json" in flags:
        record["json"] = json.loads(stem.with_suffix(".json").read_text())
    saved.write_text(json.dumps(record) + "\n")
    return record


def run_studies(quick: bool, workers: int, out: Path, scale: float, resume: bool = False) -> list[dict]:
    from tqdm import tqdm

    results = []
    for study in tqdm(STUDIES, desc="studies", unit="study", file=sys.stderr):
        results.append(run_study(study, quick, workers, out, scale, resume))
    (out / "studies.json").write_text(json.dumps(results, indent=1) + "\n")
    return results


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


def _controller_text(name: str, entry) -> str:
    """A controller's base scenario and, where a profile retunes it, the overrides (gains for a 10 Hz frame hold)."""
    base, retuned = bench._controller_entry(entry)
    extra = "".join(
        f"; in **{profile}** cells " + ", ".join(f"`{k}: {json.dumps(v)}`" for k, v in values.items())
        for profile, values in retuned.items()
    )
    return f"{name} (`scenarios/{base}`{extra})"


def settings_lines(suite: dict) -> list[str]:
    lines = ["## Settings", "", "Sensing profiles (applied to every controller's base scenario):", ""]
    for name, profile in suite["sensing"].items():
        lines.append(f"* **{name}**: " + ", ".join(f"`{k}: {json.dumps(v)}`" for k, v in profile.items()))
    lines += [
        "* every cell: " + ", ".join(f"`{k}: {json.dumps(v)}`" for k, v in suite["common"].items()),
        "",
        "Outcome: **ok** = converged (position and rotation error under the tolerance, held) with every feature "
        "seen at every step; *view lost (converged)* = converged after some feature left the image or was hidden by the body (excursion 0 means hidden only); "
        "*not converged* = time limit; *no command* = the controller reported no valid command at any step (its start is outside the law's domain); *diverged* = a feature behind the camera or the camera 5 m away; "
        "*left safe set* = the controller reported its state outside its domain; *start not in view* = too few "
        "features visible at the start, not run. Excursion = how far a feature got beyond the image border "
        "(`inf`: behind the camera); retreat = the largest distance along the optical axis beyond the start's and "
        "the goal's; view lost = time with some feature unseen; final = position (mm) / rotation (deg) error at the end.",
        "",
        "Controllers and their base scenarios (gains, plant and control period come from these files):",
        "",
    ]
    for target, spec in suite["targets"].items():
        bases = ", ".join(_controller_text(name, entry) for name, entry in spec["controllers"].items())
        lines.append(f"* **{target}**: {spec.get('description', '')}; goal {spec['goal']['position']} m; {bases}")
    lines += [
        "",
        "Rerun one cell: `python scripts/benchmark.py --show TARGET/CONTROLLER/TEST/SENSING` prints its "
        "`vsim run scenarios/... --set ...` command; every record in the results' cells.jsonl holds it too.",
        "",
    ]
    return lines


def headline_lines(records: list[dict], studies: list[dict]) -> list[str]:
    lines = ["## Headline", ""]
    for sensing, counts in bench.success_counts(records).items():
        fails = ", ".join(f"{bench.OUTCOME_LABELS.get(k, k)} {v}" for k, v in sorted(counts.items()) if k not in ("cells", "ok"))
        lines.append(f"* {sensing}: **{counts.get('ok', 0)} of {counts['cells']} cells ok**" + (f" ({fails})" if fails else ""))
    by_controller: dict[str, list[int]] = {}
    for record in records:
        tally = by_controller.setdefault(f"{record['target']}/{record['controller']}", [0, 0])
        tally[0] += record["outcome"] == "ok"
        tally[1] += 1
    lines.append("* ok per controller (both sensings): " + ", ".join(f"{k} {ok}/{n}" for k, (ok, n) in by_controller.items()))
    for study in studies:
        lines.append(f"* {study['name']}: {study_headline(study)}")
    return lines + [""]


def study_headline(study: dict) -> str:
    """Successes over all rows of the study's JSON (and the Sec. 4 runs' convergence), or why it did not run."""
    if study.get("status") != "ok":
        return f"**{study.get('status')}**: {study.get('detail', '')}"
    payload = study.get("json") or {}
    rows = [row for row in payload.get("rows", []) if "n" in row and "success" in row]
    parts = []
    if rows:
        total = sum(row["n"] for row in rows)
        parts.append(f"{sum(row['success'] for row in rows)} of {total} runs successful over {len(rows)} rows")
    for run in payload.get("sec4", []):
        label = "/".join(str(run.get(key)) for key in ("condition", "sensing", "plant"))
        parts.append(f"Sec. 4 {label} converged: {'yes' if run.get('converged') else '**no**'}")
    return "; ".join(parts + [f"{study['wall_s']:.0f} s"])


def family_lines(suite: dict, records: list[dict], angles: list[float], figures: Path, report: Path) -> list[str]:
    lines = []
    for family, title in suite["families"].items():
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


def study_lines(studies: list[dict]) -> list[str]:
    lines = [
        "## Paper reproductions",
        "",
        "The random-trial studies of the controller issues, run by their own scripts (their outcome classes "
        "and tolerances are the scripts'; see each script's docstring).",
        "",
    ]
    for study in studies:
        lines += [f"### {study['name']}", ""]
        if study.get("command"):
            lines += [f"`{study['command']}`" + (f" ({study['wall_s']:.0f} s)" if "wall_s" in study else ""), ""]
        if study.get("status") != "ok":
            lines += [f"**{study.get('status')}**: {study.get('detail', '')}", ""]
            if not study.get("stdout"):
                continue
        if "json" in study:
            lines += study_json_lines(study["json"])
        else:
            lines += ["```", *study["stdout"].rstrip().splitlines(), "```", ""]
    return lines


def study_json_lines(payload: dict) -> list[str]:
    """A study's JSON: its result tables first, its settings folded away below them."""
    results = {k: v for k, v in payload.items() if k not in ("study", "settings")}
    lines = json_tables(results)
    if "settings" in payload:
        import yaml

        text = yaml.safe_dump(payload["settings"], sort_keys=False, default_flow_style=None, width=110).rstrip()
        lines += ["<details><summary>settings</summary>", "", "```yaml", *text.splitlines(), "```", "", "</details>", ""]
    return lines


def json_tables(payload, title: str = "") -> list[str]:
    """Markdown tables of a study's JSON: each list of flat mappings a table, each flat mapping a key/value table."""
    lines: list[str] = []
    if isinstance(payload, list) and payload and all(isinstance(row, dict) for row in payload):
        if len(payload) > 60:
            return [f"{title}: {len(payload)} records (in the raw JSON)", ""]
        header = list(dict.fromkeys(key for row in payload for key in row if _flat(row[key])))
        lines += ([f"**{title}**", ""] if title else []) + bench.markdown_table(header, [[_cell(row.get(k)) for k in header] for row in payload]) + [""]
    elif isinstance(payload, dict):
        flat = {k: v for k, v in payload.items() if _flat(v)}
        if flat:
            lines += ([f"**{title}**", ""] if title else []) + bench.markdown_table(["field", "value"], [[k, _cell(v)] for k, v in flat.items()]) + [""]
        for key, value in payload.items():
            if not _flat(value):
                lines += json_tables(value, f"{title}.{key}" if title else key)
    return lines


def _flat(value) -> bool:
    """A value one table cell shows: a scalar, a short list of numbers, a small mapping of scalars."""
    if value is None or isinstance(value, (str, int, float, bool)):
        return True
    if isinstance(value, list):
        return len(value) <= 8 and all(isinstance(v, (int, float)) for v in value)
    return isinstance(value, dict) and len(value) <= 8 and all(isinstance(v, (str, int, float, bool)) or v is None for v in value.values())


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return "[" + ", ".join(_cell(v) for v in value) + "]"
    if isinstance(value, dict):
        return ", ".join(f"{k} {_cell(v)}" for k, v in value.items()) or "-"
    return "-" if value is None else str(value)


def write_report(path: Path, suite: dict, records: list[dict], studies: list[dict], angles: list[float], context: dict) -> None:
    figures = context["figures"]
    figures.mkdir(parents=True, exist_ok=True)
    lines = [
        "# vsim benchmark",
        "",
        f"Produced by `{context['command']}` on {context['date']} ({'quick' if context['quick'] else 'full'} mode, "
        f"{context['workers']} workers): test set {context['cells_s']:.0f} s, studies {context['studies_s']:.0f} s, "
        f"total {context['total_s']:.0f} s wall.",
        "",
        f"Machine: {machine()}.",
        "",
        f"Raw results: `{context['out']}` (cells.jsonl, studies/).",
        "",
        *headline_lines(records, studies),
        *settings_lines(suite),
        *family_lines(suite, records, angles, figures, path),
    ]
    if records:
        figure = figures / "success_by_controller.png"
        bench.success_rate_figure(records, figure)
        lines += ["## Share of tests passed per controller", "", f"![success by controller]({os.path.relpath(figure, path.parent)})", ""]
    lines += study_lines(studies)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.tmp")
    temporary.write_text("\n".join(lines) + "\n")
    temporary.replace(path)


# -- main -----------------------------------------------------------------------------------------


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help=f"roll angles {QUICK_ROLL_DEG} only and a few study trials")
    parser.add_argument("--workers", type=int, default=2, help="processes for the cells and for each study (default 2)")
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "benchmark", help="raw results directory")
    parser.add_argument("--report", type=Path, default=ROOT / "docs" / "benchmark.md")
    parser.add_argument("--figures", type=Path, default=ROOT / "docs" / "benchmark")
    parser.add_argument("--suite", type=Path, default=bench.SUITE_PATH)
    parser.add_argument("--only", nargs="+", default=[], metavar="GLOB", help="cells whose id matches, e.g. 'face/ibvs/*'")
    parser.add_argument("--no-studies", action="store_true", help="skip the paper reproductions")
    parser.add_argument("--study-scale", type=float, default=1.0, metavar="F", help="full mode: study trial counts times F")
    parser.add_argument("--resume", action="store_true", help="keep the finished cells of RESULTS/cells.jsonl and the finished studies")
    parser.add_argument("--list", action="store_true", help="print every cell id and exit")
    parser.add_argument("--show", metavar="CELL", help="print the vsim run command of one cell and exit")
    args = parser.parse_args(argv)
    if args.workers < 1:
        parser.error(f"--workers {args.workers}: must be at least 1")
    if not args.study_scale > 0:
        parser.error(f"--study-scale {args.study_scale}: must be positive")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        suite = bench.load_suite(args.suite)
        angles = QUICK_ROLL_DEG if args.quick else suite["roll_deg"]
        every_cell = bench.build_cells(suite, None if args.list or args.show else angles)
        if args.list or args.show:
            return show(every_cell, args.show)
        cells = bench.select_cells(every_cell, args.only)
    except ScenarioError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    records = run_cells(cells, args.workers, args.out, args.resume)
    cells_s = time.perf_counter() - started
    studies = [] if args.no_studies else run_studies(args.quick, args.workers, args.out, args.study_scale, args.resume)
    total_s = time.perf_counter() - started
    context = {
        "command": " ".join(["python scripts/benchmark.py", *(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))]),
        "date": datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z"),
        "quick": args.quick, "workers": args.workers, "cells_s": cells_s, "studies_s": total_s - cells_s,
        "total_s": total_s, "out": os.path.relpath(args.out, ROOT), "figures": args.figures,
    }
    (args.out / "run.json").write_text(json.dumps({k: str(v) for k, v in context.items()}, indent=1) + "\n")
    write_report(args.report, suite, records, studies, angles, context)
    ok = sum(r["outcome"] == "ok" for r in records)
    print(f"{ok} of {len(records)} cells ok; test set {cells_s:.0f} s, studies {total_s - cells_s:.0f} s; report {args.report}")
    return 0


def show(cells: list, cell_id: str | None) -> int:
    if cell_id is None:
        for cell in cells:
            print(cell.id)
        return 0
    match = [cell for cell in cells if cell.id == cell_id]
    if not match:
        print(f"error: --show {cell_id}: no such cell; `--list` prints them (e.g. face/ibvs/roll_090/ideal)", file=sys.stderr)
        return 2
    print(match[0].command())
    return 0


if __name__ == "__main__":
    sys.exit(main())
