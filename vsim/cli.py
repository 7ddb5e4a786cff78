"""The ``vsim`` command: ``run``, ``sweep``, ``report`` and ``list``.

Invalid input exits with status 2 and one line ``error: ...`` naming the field
and what is accepted; nothing is written in that case.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from vsim.run.scenario import ScenarioError
from vsim.study.spec import Interrupted


class CliError(Exception):
    """Bad command-line input: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        raise CliError(f"{self.prog}: {message}")


def _writable_file(path: str, flag: str) -> Path:
    target = Path(path)
    parent = target.parent if str(target.parent) else Path(".")
    if target.is_dir():
        raise CliError(f"{flag} {path}: is a directory; give a file path")
    if not parent.is_dir():
        raise CliError(f"{flag} {path}: directory {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise CliError(f"{flag} {path}: directory {parent} is not writable")
    return target


def _writable_dir(path: str, flag: str) -> Path:
    target = Path(path)
    if target.exists() and not target.is_dir():
        raise CliError(f"{flag} {path}: exists and is not a directory")
    existing = target if target.exists() else next((p for p in target.parents if p.exists()), Path("."))
    if not os.access(existing, os.W_OK):
        raise CliError(f"{flag} {path}: {existing} is not writable")
    return target


def write_json_atomic(path: Path, payload) -> None:
    temporary = path.with_name(f".{path.name}.tmp")
    temporary.write_text(json.dumps(payload, indent=2) + "\n")
    temporary.replace(path)


def _print_metrics(name: str, metrics: dict) -> None:
    rows = [
        ("termination", metrics["termination"]),
        ("time to converge", "-" if metrics["time_to_converge_s"] is None else f"{metrics['time_to_converge_s']:.2f} s"),
        ("final position error", f"{metrics['final_position_error_m'] * 1000:.3f} mm"),
        ("final rotation error", f"{metrics['final_rotation_error_deg']:.3f} deg"),
        ("min FOV margin", f"{metrics['min_fov_margin_px']:.1f} px"),
        ("features lost", metrics["features_lost"]),
        ("min depth", f"{metrics['min_depth_m']:.3f} m"),
        ("path length", f"{metrics['path_length_m']:.3f} m"),
        ("max retreat", f"{metrics['max_retreat_m']:.3f} m"),
        ("steps / sim time / wall", f"{metrics['steps']} / {metrics['sim_time_s']:.2f} s / {metrics['wall_time_s']:.2f} s"),
    ]
    print(f"{name}: {'converged' if metrics['converged'] else 'NOT converged'}")
    for label, value in rows:
        print(f"  {label:<24} {value}")


def cmd_run(args) -> int:
    from vsim.run.runner import Simulation, run_simulation
    from vsim.run.scenario import load_scenario
    from vsim.run.video import VideoError

    metrics_path = _writable_file(args.metrics, "--metrics") if args.metrics else None
    video_path = _writable_file(args.video, "--video") if args.video else None
    if video_path is not None and video_path.suffix.lower() != ".mp4":
        raise CliError(f"--video {args.video}: only .mp4 files are written")
    plots_dir = _writable_dir(args.plots, "--plots") if args.plots else None
    scenario = load_scenario(args.scenario, args.set)
    simulation = Simulation(scenario)
    observers = []
    if video_path is not None:
        from vsim.run.video import VideoRecorder

        observers.append(VideoRecorder(video_path))
    try:
        (result,) = run_simulation(simulation, observers)
    except VideoError as error:
        raise CliError(f"--video {args.video}: {error}") from None
    finally:
        simulation.close()
    metrics = result.metrics.to_dict()
    if metrics_path is not None:
        write_json_atomic(metrics_path, {"scenario": scenario.name, **metrics})
    if plots_dir is not None:
        from vsim.run.plots import write_run_plots

        plots_dir.mkdir(parents=True, exist_ok=True)
        write_run_plots(result, plots_dir)
    if not args.quiet:
        _print_metrics(scenario.name, metrics)
    return 0


def cmd_sweep(args) -> int:
    from vsim.study.engine import execute, prepare
    from vsim.study.spec import load_study

    if args.trials is not None and args.trials < 1:
        raise CliError(f"--trials {args.trials}: must be at least 1")
    if args.workers is not None and args.workers < 1:
        raise CliError(f"--workers {args.workers}: must be at least 1")
    if args.batch_size is not None and args.batch_size < 1:
        raise CliError(f"--batch-size {args.batch_size}: must be at least 1")
    study = load_study(args.study, grid=args.grid, cli_set=args.set, trials=args.trials, seed=args.seed)
    if args.batch_size is not None:
        study.batch_size = args.batch_size
    out = _writable_dir(args.out or str(Path("runs") / study.name), "--out")
    plots_dir = _writable_dir(args.plots, "--plots") if args.plots else None
    prepared = prepare(study, out, force=args.force, only=args.only)  # every check; nothing written yet
    bar = _progress_bar(len(prepared.plan.trials), quiet=args.quiet)
    outcome = execute(prepared, backend=args.backend, workers=args.workers, address=args.address, on_event=bar)
    bar.close()
    for note in prepared.notes + outcome.problems:
        print(f"note: {note}", file=sys.stderr)
    _report(out, plots_dir, quiet=args.quiet)
    return 0


class _progress_bar:
    """tqdm over the trials, fed by the engine's events."""

    def __init__(self, total: int, quiet: bool):
        from tqdm import tqdm

        self.bar = tqdm(total=total, disable=quiet, desc="trials", unit="trial", file=sys.stderr)

    def __call__(self, kind: str, **details) -> None:
        if kind == "reused":
            self.bar.update(details["count"])
        elif kind == "finished":
            self.bar.update(len(details["rows"]))

    def close(self) -> None:
        self.bar.close()


def _report(out: Path, plots_dir: Path | None, quiet: bool) -> None:
    from vsim.study import report, results

    frame, manifest = report.load_table(out)
    summary = report.summarize(frame, manifest["report"])
    results.write_atomic(out / results.SUMMARY, json.dumps(summary, indent=1, default=str) + "\n")
    if plots_dir is not None:
        report.write_plots(frame, summary, manifest["report"], plots_dir)
    if not quiet:
        print(f"{manifest['study']}: {len(frame)} of {len(manifest['keys'])} trials finished ({out})")
        for line in report.format_table(summary):
            print(line)


def cmd_report(args) -> int:
    out = Path(args.dir)
    if not out.is_dir():
        raise CliError(f"report {args.dir}: not a directory")
    plots_dir = _writable_dir(args.plots, "--plots") if args.plots else out / "plots"
    _report(out, plots_dir, quiet=False)
    return 0


def cmd_list(args) -> int:
    from vsim.controllers.base import available_controllers
    from vsim.targets import TARGETS

    print("targets:")
    for name, cls in TARGETS.items():
        print(f"  {name:<26} {cls().description}")
    print("controllers:")
    for name, cls in available_controllers().items():
        print(f"  {name:<26} {cls.description} [targets: {', '.join(cls.targets)}]")
    print("scenarios:")
    for path, description in _bundled_scenarios():
        print(f"  {path:<26} {description}")
    return 0


def _bundled_scenarios() -> list[tuple[str, str]]:
    import yaml

    root = Path(__file__).resolve().parent.parent / "scenarios"
    found = []
    for path in sorted(root.glob("**/*.yaml")):
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError:
            data = {}
        found.append((str(path.relative_to(root.parent)), str(data.get("description", "")).strip().splitlines()[0] if data.get("description") else ""))
    return found


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="vsim", description="Visual-servoing simulator with a rendered camera in MuJoCo.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="run one scenario headless")
    run.add_argument("scenario", help="scenario YAML file")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a field, e.g. controller.type=ibvs")
    run.add_argument("--metrics", metavar="PATH", help="write the run metrics as JSON")
    run.add_argument("--video", metavar="PATH", help="write an mp4 of the camera view and an external view")
    run.add_argument("--plots", metavar="DIR", help="write PNG figures of the run")
    run.add_argument("--quiet", action="store_true", help="print nothing")
    run.set_defaults(func=cmd_run)

    sweep = sub.add_parser("sweep", help="run a study (a study file, or a scenario over --grid and seeds) into a table")
    sweep.add_argument("study", help="study file (scenarios/studies/*.yaml) or scenario file")
    sweep.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2", help="an axis of conditions, e.g. controller.gains.k=0.5,1,2")
    sweep.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a field of every condition")
    sweep.add_argument("--trials", type=int, default=None, help="trials per condition (required for a scenario file)")
    sweep.add_argument("--seed", type=int, default=None, help="trial i uses seed S + i (default: the study's, 0)")
    sweep.add_argument("--out", default=None, metavar="DIR", help="results folder (default runs/<study name>)")
    sweep.add_argument("--backend", choices=("local", "ray"), default="local")
    sweep.add_argument("--workers", type=int, default=None, help="local processes (default: all cores) or Ray CPUs")
    sweep.add_argument("--address", default=None, help="with --backend ray: an existing cluster, e.g. HEAD:6379")
    sweep.add_argument("--batch-size", type=int, default=None, help="trials in one simulation at most (default 64)")
    sweep.add_argument("--only", action="append", default=[], metavar="GLOB", help="conditions whose id matches")
    sweep.add_argument("--force", action="store_true", help="set aside results made with other settings")
    sweep.add_argument("--plots", metavar="DIR", help="write the summary figures")
    sweep.add_argument("--quiet", action="store_true")
    sweep.set_defaults(func=cmd_sweep)

    report = sub.add_parser("report", help="print a study folder's summary table and write its figures")
    report.add_argument("dir", help="a folder written by vsim sweep")
    report.add_argument("--plots", metavar="DIR", help="where the figures go (default DIR/plots)")
    report.set_defaults(func=cmd_report)

    listing = sub.add_parser("list", help="list targets, controllers and bundled scenarios")
    listing.set_defaults(func=cmd_list)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except (CliError, ScenarioError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except Interrupted as stop:
        print(f"error: {stop}", file=sys.stderr)
        return 128 + stop.signum
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout went away (``vsim run ... | head``): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
