"""The ``vsim`` command: ``run``, ``view``, ``export``, ``sweep``, ``report`` and ``list`` (and ``--version``).

Invalid input exits with status 2 and one line ``error: ...`` naming the field
and what is accepted; nothing is written in that case.
"""
from __future__ import annotations

import argparse
import errno
import os
import signal
import stat
import sys
import tempfile
import textwrap
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import NamedTuple

from vsim.run.atomic import TEMPORARY_NAME_EXTRA, atomic_output, json_text, signals_deferred, write_text
from vsim.run.scenario import ScenarioError
from vsim.study import spec as study_spec
from vsim.study.spec import MAX_TRIALS, Interrupted


class CliError(Exception):
    """Bad command-line input: printed as one line, exit status 2."""


class Stopped(BaseException):
    """SIGTERM or SIGHUP: the command stops as on Ctrl-C (its temporary files removed, no output half written)."""

    def __init__(self, signum: int):
        self.signum = signum
        super().__init__(f"{signal.Signals(signum).name}: stopped")


@contextmanager
def _stopped_by_signals():
    """SIGTERM and SIGHUP raise :class:`Stopped` inside the block (``vsim sweep`` sets its own, which keep the
    finished trials); where they cannot be set (not the main thread), the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum, frame):
        raise Stopped(signum)

    previous = {signum: signal.signal(signum, stop) for signum in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _one_line(message: str) -> str:
    """The message with control characters (a newline in a path) written as escapes, so it stays one line."""
    return "".join(c if c.isprintable() else ascii(c)[1:-1] for c in message)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        raise CliError(f"{self.prog}: {message}")


#: ``vsim list`` shortens a bundled scenario's description to this many characters.
LIST_WIDTH = 110

_KINDS = {
    stat.S_IFREG: "a regular file", stat.S_IFDIR: "a directory", stat.S_IFIFO: "a FIFO", stat.S_IFSOCK: "a socket", stat.S_IFCHR: "a device",
    stat.S_IFBLK: "a device", stat.S_IFLNK: "a symbolic link",
}


def _kind(path: Path, flag: str) -> int | None:
    """The file type of ``path`` itself (a symbolic link is not followed), None where nothing can be there (no such
    file, a file above it, a name too long: :func:`_check_names` says which)."""
    try:
        return stat.S_IFMT(os.lstat(path).st_mode)
    except OSError as error:
        if error.errno in (errno.ENOENT, errno.ENOTDIR, errno.ENAMETOOLONG):
            return None
        raise CliError(f"{flag} {path}: {error.strerror}") from None


def _check_names(flag: str, path: Path, existing: Path) -> None:
    """Every name in ``path`` below ``existing`` (and the temporary name of its last one) fits the file system."""
    try:
        name_max = os.pathconf(existing, "PC_NAME_MAX")
        path_max = os.pathconf(existing, "PC_PATH_MAX")
    except (OSError, ValueError):
        name_max, path_max = 255, 4096
    for part in Path(os.path.abspath(path)).relative_to(os.path.abspath(existing)).parts:
        if len(os.fsencode(part)) > name_max:
            raise CliError(f"{flag} {path}: the name '{part[:40]}...' is longer than {name_max} bytes, the file system's limit")
    if len(os.fsencode(path.name)) + TEMPORARY_NAME_EXTRA > name_max:
        raise CliError(
            f"{flag} {path}: the name is longer than {name_max - TEMPORARY_NAME_EXTRA} bytes "
            f"(the file system's limit, {name_max}, less the temporary name's {TEMPORARY_NAME_EXTRA})"
        )
    if len(os.fsencode(os.path.abspath(path))) + TEMPORARY_NAME_EXTRA >= path_max:
        raise CliError(f"{flag} {path}: the path is longer than the file system's limit of {path_max} bytes")


def _probe_writable(flag: str, path: Path, directory: Path) -> None:
    """Create and remove a file in ``directory``: the one test of writability that holds for every user and
    file system (a read-only mount, root's files); nothing is left behind."""
    try:
        descriptor, probe = tempfile.mkstemp(dir=directory, prefix=".vsim-probe-")
    except OSError as error:
        raise CliError(f"{flag} {path}: cannot write in {directory} ({error.strerror})") from None
    os.close(descriptor)
    os.unlink(probe)


def _nearest_existing(flag: str, path: Path) -> Path:
    """The nearest folder above ``path`` that exists: it must be a directory (and not a symbolic link's target)."""
    for parent in path.absolute().parents:
        kind = _kind(parent, flag)
        if kind is None:
            continue
        if kind != stat.S_IFDIR and not parent.is_dir():
            raise CliError(f"{flag} {path}: {parent} is {_KINDS.get(kind, 'something else')}, not a directory")
        return parent
    return Path("/")


def _followable(flag: str, path: str) -> Path:
    """``path``, not empty, in which every '..' follows a folder that exists: the system follows '..' only out of
    a real folder, so ``new/../m.json`` cannot be written, though it reads as m.json."""
    if not path:
        raise CliError(f"{flag}: the path is empty; give a file or folder name")
    parts = Path(path).absolute().parts
    for index, part in enumerate(parts):
        if part == ".." and not Path(*parts[:index]).is_dir():
            raise CliError(f"{flag} {path}: {Path(*parts[:index])} is not an existing directory, so the '..' after it leads nowhere")
    return Path(path)


def _distinct_outputs(paths: dict[str, Path | None], inputs: dict[str, Path] | None = None) -> None:
    """No two outputs on one path (the last written would replace the other; a folder's files count as its own),
    and none on an input (``inputs``: what the command reads)."""
    seen: dict[Path, str] = {path.resolve(): flag for flag, path in (inputs or {}).items()}
    for flag, path in paths.items():
        if path is None:
            continue
        resolved = path.resolve()
        if resolved in seen:
            what = "the input" if seen[resolved] in (inputs or {}) else "the same path as"
            raise CliError(f"{flag} {path}: {what} {seen[resolved]}; give each output its own path")
        seen[resolved] = flag


def writable_file(path: str, flag: str) -> Path:
    """An output file: a new path or an existing regular file (replaced atomically), in an existing directory
    that can be written, with names the file system takes. A directory, a device, a FIFO, a socket or a
    symbolic link there is refused, never replaced."""
    target = _followable(flag, path)
    kind = _kind(target, flag)
    if kind is not None and kind != stat.S_IFREG:
        raise CliError(f"{flag} {path}: is {_KINDS.get(kind, 'not a regular file')}; refused (give a new file path or a regular file)")
    existing = _nearest_existing(flag, target)
    _check_names(flag, target, existing)
    if existing != Path(os.path.abspath(target.parent)):
        raise CliError(f"{flag} {path}: directory {target.parent} does not exist")
    _probe_writable(flag, target, existing)
    return target


def writable_dir(path: str, flag: str, files: tuple[Path, ...] = ()) -> Path:
    """An output folder: an existing directory (not a symbolic link) or a new one (made after the run, in an
    existing directory that can be written). ``files``: the names it will hold; any of them that exists must be
    a regular file (it is replaced atomically)."""
    target = _followable(flag, path)
    kind = _kind(target, flag)
    if kind is not None and kind != stat.S_IFDIR:
        raise CliError(f"{flag} {path}: is {_KINDS.get(kind, 'not a directory')}; refused (give a directory)")
    existing = target if kind is not None else _nearest_existing(flag, target)
    _check_names(flag, target / (files[0].name if files else "x"), existing)
    _probe_writable(flag, target, existing)
    for name in files:
        file_kind = _kind(target / name.name, flag)
        if file_kind is not None and file_kind != stat.S_IFREG:
            raise CliError(f"{flag} {path}: {target / name.name} is {_KINDS.get(file_kind, 'not a regular file')}; refused")
    return target


class ScriptParser(argparse.ArgumentParser):
    """The scripts' argument parser: bad input is one ``error:`` line and exit status 2 (no usage dump), and their
    output paths are checked as vsim's own before anything runs."""

    def error(self, message: str):
        self.exit(2, f"error: {_one_line(message)}\n")

    def output_file(self, path, flag: str) -> Path:
        try:
            return writable_file(str(path), flag)
        except CliError as error:
            self.error(str(error))

    def output_dir(self, path, flag: str) -> Path:
        try:
            return writable_dir(str(path), flag)
        except CliError as error:
            self.error(str(error))


def write_json_atomic(path: Path, payload) -> None:
    """Strict JSON (:func:`vsim.run.atomic.json_text`: a margin of -inf, a feature behind the camera, is null)."""
    write_text(path, json_text(payload, 2))


def _print_metrics(name: str, metrics: dict, file=None) -> None:
    rows = [
        ("termination", metrics["termination"]),
        ("time to converge", "-" if metrics["time_to_converge_s"] is None else f"{metrics['time_to_converge_s']:.2f} s"),
        ("final position error", f"{metrics['final_position_error_m'] * 1000:.3f} mm"),
        ("final rotation error", f"{metrics['final_rotation_error_deg']:.3f} deg"),
        ("min FOV margin", f"{metrics['min_fov_margin_px']:.1f} px"),
        ("features lost", metrics["features_lost"]),
        ("features unmeasured", f"{metrics['features_unmeasured']} ({metrics['unmeasured_s']:.2f} s)"),
        ("controller idle", f"{metrics['controller_idle_s']:.2f} s"),
        ("min depth", f"{metrics['min_depth_m']:.3f} m"),
        ("path length", f"{metrics['path_length_m']:.3f} m"),
        ("max retreat", f"{metrics['max_retreat_m']:.3f} m"),
        ("steps / sim time / wall", f"{metrics['steps']} / {metrics['sim_time_s']:.2f} s / {metrics['wall_time_s']:.2f} s"),
    ]
    if metrics["termination"] == "stopped_by_referee":  # vsim trial of a study whose referee ends its runs
        headline = "stopped by its study's referee (its columns say why)"
    else:
        headline = "converged" if metrics["converged"] else "NOT converged"
    print(f"{name}: {headline}", file=file)
    for label, value in rows:
        print(f"  {label:<24} {value}", file=file)


class RunOutputs(NamedTuple):
    """The checked output paths of one run (``vsim run``, ``vsim trial``): None where not asked for; ``--metrics -``
    writes the metrics to stdout (``metrics_to_stdout``), the run's summary then to stderr."""

    metrics: Path | None
    video: Path | None
    plots: Path | None
    trajectory: Path | None
    metrics_to_stdout: bool = False

    @property
    def summary(self):
        """Where the run's summary is printed: stdout, unless the metrics' JSON goes there."""
        return sys.stderr if self.metrics_to_stdout else sys.stdout


def _run_outputs(args, inputs: dict[str, str]) -> RunOutputs:
    """``--metrics``, ``--video`` (with ``--video-fps``), ``--plots`` and ``--trajectory`` checked before the run:
    each where it can be written, no two on one path (the figures' files included) and none on an input."""
    metrics_path = writable_file(args.metrics, "--metrics") if args.metrics not in (None, "-") else None
    video_path = writable_file(args.video, "--video") if args.video is not None else None
    if video_path is not None and video_path.suffix.lower() != ".mp4":
        raise CliError(f"--video {args.video}: only .mp4 files are written")
    if not 1.0 <= args.video_fps <= 240.0:
        raise CliError(f"--video-fps {args.video_fps:g}: accepted: 1 to 240 frames per second")
    plots_dir = _plots_dir(args.plots) if args.plots is not None else None
    trajectory_path = _trajectory_file(args.trajectory) if args.trajectory is not None else None
    outputs = {"--metrics": metrics_path, "--video": video_path, "--trajectory": trajectory_path, "--plots": plots_dir}
    if plots_dir is not None:
        from vsim.run.plots import run_plot_files

        outputs.update({f"--plots (its {path.name})": path for path in run_plot_files(plots_dir)})
    _distinct_outputs(outputs, _input_files(inputs))
    return RunOutputs(metrics_path, video_path, plots_dir, trajectory_path, args.metrics == "-")


def _input_files(inputs: dict[str, str]) -> dict[str, Path]:
    """The files a command reads ({flag: path as typed}), a bundled scenario's name as its file."""
    from vsim.run.scenario import scenario_file

    read = {flag: scenario_file(Path(path)) for flag, path in inputs.items()}
    return {flag: path for flag, path in read.items() if os.path.isfile(path)}


@contextmanager
def _videos(outputs: RunOutputs, args):
    """The run's video recorder (none without ``--video``): its finished file is left under its temporary name for
    :func:`_write_outputs` to rename with the other outputs, and removed on the way out where the command stopped
    before that."""
    videos = []
    if outputs.video is not None:
        from vsim.run.video import VideoRecorder

        videos.append(VideoRecorder(
            outputs.video, fps=args.video_fps, overview=not args.video_eye_only, keep_partial=False,
            commit_on_close=False,
        ))
    try:
        yield videos
    finally:
        for video in videos:
            video.discard()


@contextmanager
def _video_errors(args):
    """A video that cannot be written as one ``error: --video`` line."""
    from vsim.run.video import VideoError

    try:
        yield
    except VideoError as error:
        raise CliError(f"--video {args.video}: {error}") from None


def _write_outputs(outputs: RunOutputs, scenario, result, metrics: dict, videos: list) -> None:
    """The run's metrics (``metrics``: what the JSON holds), figures and saved run, each written atomically, and
    its finished video renamed into place last: all of them, as Ctrl-C, SIGTERM and SIGHUP are held back until the
    last is done (then the command stops)."""
    with signals_deferred((signal.SIGINT, signal.SIGTERM, signal.SIGHUP)):
        _write_each_output(outputs, scenario, result, metrics)
        for video in videos:
            video.commit()


def _write_each_output(outputs: RunOutputs, scenario, result, metrics: dict) -> None:
    if outputs.metrics is not None:
        write_json_atomic(outputs.metrics, metrics)
    if outputs.metrics_to_stdout:
        sys.stdout.write(json_text(metrics, 2) + "\n")
    if outputs.plots is not None:
        from vsim.run.plots import write_run_plots

        outputs.plots.mkdir(parents=True, exist_ok=True)
        write_run_plots(result, outputs.plots)
    if outputs.trajectory is not None:
        from vsim.run.saved_run import save_run

        save_run(outputs.trajectory, scenario, result.seed, result.trajectory)


def _overrides(args) -> list[str]:
    """The command's ``--set`` overrides, ``--seed S`` last as ``seed=S`` (CliError for both, or a seed that is none)."""
    if args.seed is None:
        return list(args.set)
    from vsim.run.scenario import MAX_SEED, checked_seeds

    if any(item.partition("=")[0].strip() == "seed" for item in args.set):
        raise CliError(f"--seed {args.seed}: the scenario's seed is also given by --set seed=...; give it once")
    try:
        checked_seeds([args.seed])
    except ScenarioError:
        raise CliError(f"--seed {args.seed}: accepted: whole numbers from 0 to {MAX_SEED}") from None
    return [*args.set, f"seed={args.seed}"]


def cmd_run(args) -> int:
    from vsim.run.runner import Simulation, run_simulation
    from vsim.run.scenario import load_scenario

    outputs = _run_outputs(args, {"SCENARIO": args.scenario})
    scenario = load_scenario(args.scenario, _overrides(args))
    simulation = Simulation(scenario)
    with _videos(outputs, args) as videos:
        try:
            with _video_errors(args):
                (result,) = run_simulation(simulation, videos)
        finally:
            simulation.close()
        metrics = result.metrics.to_dict()
        _write_outputs(outputs, scenario, result, {"scenario": scenario.name, **metrics}, videos)
    if not args.quiet:
        _print_metrics(scenario.name, metrics, outputs.summary)
    return 0


def cmd_trial(args) -> int:
    from vsim.study.engine import trial_batch
    from vsim.study.plan import make_plan
    from vsim.study.spec import load_study
    from vsim.study.worker import replay_trial

    if not 0 <= args.index < MAX_TRIALS:
        raise CliError(f"INDEX {args.index}: a trial index, 0 to {MAX_TRIALS - 1:,} (the table's trial column)")
    outputs = _run_outputs(args, {"STUDY": args.study})
    study = load_study(args.study, grid=args.grid, cli_set=args.set, trials=args.index + 1, seed=args.seed)
    plan = make_plan(study)
    batch = trial_batch(plan, args.condition, args.index)
    with _videos(outputs, args) as videos:
        with _video_errors(args):
            row, result = replay_trial(batch, videos)
        scenario = result.scenario
        _write_outputs(outputs, scenario, result, {key: value for key, value in row.items() if key not in ("node", "worker")}, videos)
    if not args.quiet:
        summary = outputs.summary
        print(f"{study.name}, {args.condition}, trial {args.index} (seed {row['seed']}, key {row['key']}):", file=summary)
        _print_metrics(scenario.name, result.metrics.to_dict(), summary)
        _print_verdict(plan, args.condition, row, summary)
    return 0


def _print_verdict(plan, condition: str, row: dict, file=None) -> None:
    """The study's referee's columns of the trial's row (its verdict: a referee that ends a run at its own
    tolerance says it converged where the run's metrics, at the scenario's, may not)."""
    from vsim.study.parts import part_params

    spec = next(c for c in plan.conditions if c.id == condition).referee
    referee, _ = part_params("referee", spec)
    if row["status"] == "error":  # its values could not be the table's cells: the table's row is an error
        print(f"referee {referee.name}: error: {row['error']}", file=file)
    elif referee.columns:
        print(f"referee {referee.name}:", file=file)
        for name in referee.columns:
            print(f"  {name:<24} {_cell_text(name, row.get(name))}", file=file)


#: A column's unit by its name's ending (the table's convention: SI, angles in degrees).
_UNITS = {"_m": "m", "_s": "s", "_deg": "deg", "_px": "px", "_mps": "m/s"}


def _cell_text(name: str, value) -> str:
    """A referee's cell as the metrics are shown: None as -, a real number to 4 digits with its column's unit."""
    if value is None:
        return "-"
    if isinstance(value, float):
        unit = next((unit for ending, unit in _UNITS.items() if name.endswith(ending)), "")
        return f"{value:.4g} {unit}".rstrip()
    return str(value)


def cmd_export(args) -> int:
    from vsim.run.runner import build_target, scenario_spec, start_state
    from vsim.run.scenario import load_scenario
    from vsim.sim.render import render_settings, set_render_settings
    from vsim.sim.scene import add_keyframe, scene_files

    out = writable_file(args.out, "OUT")
    if out.suffix.lower() != ".xml":
        raise CliError(f"OUT {args.out}: an MJCF file ending in .xml")
    scenario = load_scenario(args.scenario, _overrides(args))
    start, command = start_state(scenario)  # the checks vsim run makes of the start and goal
    spec = scenario_spec(scenario)
    set_render_settings(spec, render_settings(build_target(scenario), shadows=scenario.sensing.shadows))
    add_keyframe(spec, START_KEY, start)
    xml, textures = scene_files(spec)
    folder = out.parent / spec.compiler.texturedir
    kind = _kind(folder, "OUT")
    if kind is not None and kind != stat.S_IFDIR:
        raise CliError(f"OUT {args.out}: its textures go to {folder}, which is {_KINDS.get(kind, 'not a directory')}; give another folder")
    folder = writable_dir(str(folder), "OUT", tuple(Path(name) for name in textures))
    outputs = {"OUT": out, **{f"OUT (its texture {name})": folder / name for name in textures}}
    _distinct_outputs(outputs, {**_input_files({"SCENARIO": args.scenario}), **_scene_inputs(spec)})
    folder.mkdir(exist_ok=True)
    for name, data in textures.items():
        with atomic_output(folder / name) as temporary:
            temporary.write_bytes(data)
    write_text(out, xml)
    if not args.quiet:
        print(f"{out}: the model of {scenario.name} (textures in {folder})")
        _note_effects_not_exported(scenario)
        if scenario.dynamics.mode == "kinematic":
            print("note: dynamics.mode kinematic: the run moves the camera body along its twists, not by MuJoCo's "
                  "dynamics; the file holds the body the second-order plant steps", file=sys.stderr)
        elif command == "twist":
            gain = scenario.dynamics.velocity_loop_gain
            print(
                f"note: the run tracks its controller's twists by a velocity loop (dynamics.velocity_loop_gain {gain:g}/s) "
                "that adds mass x gain (inertia x gain) to the joint damping while it steps; the file holds the body's "
                "own damping (its motors' wrenches drive it as vsim's wrench plant does)", file=sys.stderr,
            )
    return 0


def _scene_inputs(spec) -> dict[str, Path]:
    """The files vsim reads scenes from (the MJCF files in the spec's assets folder and the textures it reads),
    named for an error line: an export over one would replace a scene every later run loads."""
    folder = Path(spec.modelfiledir)
    textures = [folder / spec.compiler.texturedir / texture.file for texture in spec.textures if texture.file]
    return {
        **{f"{path} (a scene vsim loads)": path for path in folder.glob("*.xml")},
        **{f"{path} (a texture vsim's scenes read)": path for path in textures},
    }


#: The exported model's keyframe of the run's start.
START_KEY = "initial"

#: The rendered camera's image effects an exported model carries (set_render_settings writes them into it).
EXPORTED_EFFECTS = ("shadows",)


#: The sensor's settings beside its image effects that change what it measures (its frames, noise, delay; no MJCF holds them).
SENSOR_SETTINGS = ("rate_hz", "noise_px", "latency_frames")


def _note_effects_not_exported(scenario) -> None:
    """Notes naming the scenario's image effects the MJCF cannot carry (vsim applies them to MuJoCo's image) and its
    sensor's settings (vsim's sensor applies them to what it measures)."""
    dropped = [f"sensing.{name}" for name in scenario.sensing.image_effects() if name not in EXPORTED_EFFECTS]
    if dropped:
        print(
            f"note: the MJCF cannot carry {', '.join(dropped)} (vsim applies them to MuJoCo's image): MuJoCo's "
            "render of the file is the camera's ideal pinhole image", file=sys.stderr,
        )
    sensing, default = scenario.sensing, type(scenario.sensing)()
    settings = [f"sensing.{name} {getattr(sensing, name)}" for name in SENSOR_SETTINGS if getattr(sensing, name) != getattr(default, name)]
    if settings:
        print(f"note: the run's sensor ({', '.join(settings)}) is vsim's, not the MJCF's: the file holds the scene it looks at",
              file=sys.stderr)


def _study_plots_dir(path: str, flag: str, spec: dict, out: Path) -> Path:
    """The figures' folder, where it can be written and not on the files the study keeps in ``out``."""
    from vsim.study import results
    from vsim.study.report import plot_names

    plots = writable_dir(path, flag, tuple(Path(name) for name in plot_names(spec)))
    kept = (results.DATASET, results.MANIFEST, results.SUMMARY, results.EVENTS, results.REJECTED, results.SUPERSEDED)
    for name in kept:
        if plots.resolve().is_relative_to((out / name).resolve()):
            raise CliError(f"{flag} {path}: {out / name} is where the study keeps its {name}; give the figures another folder")
    return plots


def _plots_dir(path: str) -> Path:
    from vsim.run.plots import run_plot_files

    return writable_dir(path, "--plots", tuple(run_plot_files(path)))


def _trajectory_file(path: str) -> Path:
    from vsim.run.saved_run import SUFFIX

    target = writable_file(path, "--trajectory")
    if target.suffix != SUFFIX:
        raise CliError(f"--trajectory {path}: a saved run is a {SUFFIX} file; give a name ending in {SUFFIX}")
    return target


def cmd_view(args) -> int:
    """MuJoCo's viewer on a live run of a scenario, or on a run saved by ``vsim run --trajectory``."""
    from vsim.run import viewer as views
    from vsim.run.saved_run import SUFFIX, load_run
    from vsim.run.scenario import load_scenario

    if not 0.0 < args.speed <= 1000.0:
        raise CliError(f"--speed {args.speed}: accepted: more than 0, at most 1000 (1 is real time)")
    saved = args.source.endswith(SUFFIX)
    if saved and (args.set or args.seed is not None):
        flag = "--set" if args.set else "--seed"
        raise CliError(f"{flag}: {args.source} is a saved run, replayed as recorded; {flag} applies to scenario files")
    source = load_run(args.source) if saved else load_scenario(args.source, _overrides(args))
    problem = views.display_problem()
    if problem is not None:
        raise CliError(f"vsim view: {problem}")
    return _view_saved(source, args.speed, views) if saved else _view_live(source, args.speed, views)


def _view_live(scenario, speed: float, views) -> int:
    from vsim.run.runner import Simulation, run_simulation

    simulation = Simulation(scenario)
    viewer = views.open_viewer(simulation.scene)
    try:
        (result,) = run_simulation(simulation, [views.LiveView(viewer, views.Pacer(speed))])
        _print_metrics(scenario.name, result.metrics.to_dict())
        views.wait_closed(viewer)
    except views.ViewerClosed as closed:
        print(f"{scenario.name}: stopped, {closed}")
    finally:
        viewer.close()
        simulation.close()
    return 0


def _view_saved(saved, speed: float, views) -> int:
    from vsim.run.runner import build_scene, build_target

    scene = build_scene(saved.scenario, saved.scenario.camera.camera(), build_target(saved.scenario))
    viewer = views.open_viewer(scene)
    try:
        views.replay(viewer, scene, saved.trajectory, views.Pacer(speed))
        views.wait_closed(viewer)
    finally:
        viewer.close()
    return 0


def cmd_sweep(args) -> int:
    from vsim.study.engine import execute, prepare
    from vsim.study.spec import load_study

    if args.trials is not None and not 1 <= args.trials <= MAX_TRIALS:
        raise CliError(f"--trials {args.trials}: accepted: 1 to {MAX_TRIALS:,} (a larger study is several sweeps, --seed apart)")
    if args.workers is not None and args.workers < 1:
        raise CliError(f"--workers {args.workers}: must be at least 1")
    if args.batch_size is not None and args.batch_size < 1:
        raise CliError(f"--batch-size {args.batch_size}: must be at least 1")
    study = load_study(args.study, grid=args.grid, cli_set=args.set, trials=args.trials, seed=args.seed)
    if args.batch_size is not None:
        study.batch_size = args.batch_size
    out = writable_dir(str(Path("runs") / study.name) if args.out is None else args.out, "--out")
    prepared = prepare(study, out, force=args.force, only=args.only)  # every check; nothing written yet
    plots_dir = _study_plots_dir(args.plots, "--plots", prepared.plan.report, out) if args.plots is not None else None
    bar = _progress_bar(len(prepared.plan.trials), quiet=args.quiet)
    try:
        outcome = execute(prepared, backend=args.backend, workers=args.workers, address=args.address, on_event=bar)
    finally:
        bar.close()  # an error's line starts a line of its own
    for note in prepared.notes + outcome.problems:
        print(f"note: {note}", file=sys.stderr)
    failed = [row for row in outcome.rows if row["status"] == "error"]
    if failed:  # the table's error column has each; the first here, so that a sweep of failures says why
        first = failed[0]
        print(f"note: {len(failed)} trial(s) could not run; the first, {first['condition']} trial {first['trial']}: "
              f"{first['error']}", file=sys.stderr)
    _report(out, plots_dir, quiet=args.quiet)
    return 0


class _progress_bar:
    """tqdm over the trials, fed by the engine's events; shown from the first (once the backend has started, so an
    error before it is the only line printed). Where stderr is no terminal (a log file, a pipe), a plain line
    instead, at most one a minute and at the end: tqdm's redrawn bar is one line of carriage returns there."""

    LOG_EVERY_S = 60.0

    def __init__(self, total: int, quiet: bool):
        self.total, self.quiet, self.bar = total, quiet, None
        self.terminal = sys.stderr.isatty()
        self.done, self.started, self.logged = 0, time.monotonic(), time.monotonic()

    def __call__(self, kind: str, **details) -> None:
        if self.bar is None and self.terminal:
            from tqdm import tqdm

            self.bar = tqdm(total=self.total, disable=self.quiet, desc="trials", unit="trial", file=sys.stderr)
        count = details["count"] if kind == "reused" else len(details["rows"]) if kind == "finished" else 0
        self.done += count
        if self.bar is not None:
            self.bar.update(count)
        elif count and not self.quiet and (self.done == self.total or time.monotonic() - self.logged >= self.LOG_EVERY_S):
            self.logged = time.monotonic()
            print(f"trials: {self.done}/{self.total} ({self.logged - self.started:.0f} s)", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _report(out: Path, plots_dir: Path | None, quiet: bool, write_summary: bool = True) -> None:
    from vsim.study import report, results

    frame, manifest, problems = report.load_table(out)
    summary = report.summarize(frame, manifest["report"])
    if write_summary:
        write_text(out / results.SUMMARY, json_text(summary, 1))
    if plots_dir is not None and not report.write_plots(frame, summary, manifest["report"], plots_dir):
        print(f"note: {out}: no trial has finished, so no figures were written to {plots_dir}", file=sys.stderr)
    if not quiet:
        failed = int((frame["status"] != "ok").sum())
        could_not = f", {failed} could not run" if failed else ""
        print(f"{manifest['study']}: {len(frame) - failed} of {len(manifest['keys'])} trials finished{could_not} ({out})")
        for line in report.format_table(summary):
            print(line)
        for problem in problems:
            print(f"note: {problem}", file=sys.stderr)


def cmd_report(args) -> int:
    from vsim.study import report

    out = Path(args.dir)
    if not out.is_dir():
        raise CliError(f"report {args.dir}: not a directory")
    manifest = report.study_manifest(out)
    try:
        _probe_writable("DIR", out, out)
        writable = True
    except CliError:  # a results folder one may only read (a read-only share): the table, and nothing written there
        writable = False
    if writable or args.plots is not None:
        plots_dir = _study_plots_dir(str(out / "plots") if args.plots is None else args.plots, "--plots", manifest["report"], out)
    else:
        plots_dir = None
    from vsim.study.results import being_written

    if being_written(out):
        print(f"note: a sweep is writing {out} now; this report is of the trials it has finished so far", file=sys.stderr)
    if not writable:
        figures = "" if args.plots is not None else " nor its figures (give --plots DIR to write them elsewhere)"
        print(f"note: {out} cannot be written: its summary.json is not updated{figures}", file=sys.stderr)
    _report(out, plots_dir, quiet=False, write_summary=writable)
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
        gains = ", ".join(f"{key} {value:g}" if isinstance(value, float) else f"{key} {value}" for key, value in cls.default_gains.items())
        print(f"  {'':<26} default gains (controller.gains): {gains or 'none'}")
    bundled = _bundled_scenarios()
    width = max(len(name) for name, _, _ in bundled)
    print("scenarios (vsim run NAME):")
    for name, description, study in bundled:
        if not study:
            print(f"  {name:<{width}}  {description}")
    print("studies (vsim sweep NAME):")
    for name, description, study in bundled:
        if study:
            print(f"  {name:<{width}}  {description}")
    return 0


def _bundled_scenarios() -> list[tuple[str, str, bool]]:
    """(name, its description shortened to LIST_WIDTH characters, whether it is a study file) of every bundled scenario and study file
    (``vsim run NAME`` runs a scenario from any folder, ``vsim sweep NAME`` a study)."""
    from vsim.resources import bundled_scenarios, scenario_name
    from vsim.run.scenario import is_study_file, load_scenario_data

    found = []
    for path in bundled_scenarios():
        try:
            data = load_scenario_data(path)
        except ScenarioError:
            data = {}
        description = textwrap.shorten(str(data.get("description", "")), width=LIST_WIDTH, placeholder=" ...")
        found.append((scenario_name(path), description, is_study_file(data)))
    return found


def _add_run_outputs(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--metrics", metavar="PATH", help="write the run metrics as JSON (- for stdout; the summary then goes to stderr)")
    parser.add_argument("--video", metavar="PATH", help="write an mp4 of the camera view and an external view")
    parser.add_argument("--video-fps", type=float, default=30.0, metavar="FPS",
                        help="the video's frame rate, 1 to 240 (default 30; it plays in real time)")
    parser.add_argument("--video-eye-only", action="store_true", help="the video shows the camera view alone")
    parser.add_argument("--plots", metavar="DIR", help="write PNG figures of the run")
    parser.add_argument("--trajectory", metavar="PATH.npz", help="save the run (scenario and trajectory) for vsim view")
    parser.add_argument("--quiet", action="store_true", help="print nothing")


class _Version(argparse.Action):
    """``--version``: vsim's version as a study folder records it (with its commit in a git checkout), asked of git
    only when the option is given."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS,
                         help="print vsim's version (and its commit, as study folders record it) and exit")

    def __call__(self, parser, namespace, values, option_string=None):
        from vsim.resources import code_version

        print(f"vsim {code_version()}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="vsim", description="Visual-servoing simulator with a rendered camera in MuJoCo.")
    parser.add_argument("--version", action=_Version)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="run one scenario headless")
    run.add_argument("scenario", help="scenario YAML file, or a bundled scenario's name (vsim list)")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a field, e.g. controller.type=ibvs (repeatable; a field set twice takes the last)")
    run.add_argument("--seed", type=int, default=None, help="the scenario's seed (its random poses and noise), as --set seed=S")
    _add_run_outputs(run)
    run.set_defaults(func=cmd_run)

    view = sub.add_parser("view", help="MuJoCo's viewer on a live run, or on a run saved with --trajectory")
    view.add_argument("source", help="scenario YAML file or bundled name, or a saved run (.npz)")
    view.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a scenario field")
    view.add_argument("--seed", type=int, default=None, help="the scenario's seed, as --set seed=S (not for a saved run)")
    view.add_argument("--speed", type=float, default=1.0, help="playback speed (default 1: real time)")
    view.set_defaults(func=cmd_view)

    export = sub.add_parser(
        "export", help="write the MJCF model a scenario steps, with its camera's render settings (python -m mujoco.viewer "
        "--mjcf OUT opens it; numbers to MuJoCo's 6 significant digits)",
        description="Write the MJCF model a scenario steps, with its camera's render settings (python -m mujoco.viewer "
        "--mjcf OUT opens it; numbers to MuJoCo's 6 significant digits) and a keyframe 'initial' of the run's start "
        "(a random start: the scenario seed's draw; the viewer's Load key shows it), after the checks vsim run makes "
        "of the start and goal. MuJoCo's render of the file is the camera's "
        "ideal pinhole image (with the scenario's shadows): the rendered camera's image effects (sensing.distortion, "
        "gamma, exposure, image_noise, exposure_time_s) are vsim's work on that image, which the MJCF cannot carry; "
        "a note names those the scenario sets. Nor can it carry the plant's control: a controller's twists are tracked "
        "by a velocity loop that adds to the joint damping while the run steps, and the kinematic mode moves the body "
        "without dynamics (a note says so); its motors' wrenches drive the file's body as vsim's wrench plant does.",
    )
    export.add_argument("scenario", help="scenario YAML file, or a bundled scenario's name (vsim list)")
    export.add_argument("out", metavar="OUT", help="the .xml file to write (its textures go to textures/ beside it)")
    export.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a field")
    export.add_argument("--seed", type=int, default=None, help="the scenario's seed (its random start), as --set seed=S")
    export.add_argument("--quiet", action="store_true", help="print nothing")
    export.set_defaults(func=cmd_export)

    trial = sub.add_parser(
        "trial", help="run one trial of a study again, alone, as the sweep ran it (its row is the table's), "
        "with a video, figures or its saved run",
    )
    trial.add_argument("study", help="the study file or scenario file the sweep ran")
    trial.add_argument("condition", help="the trial's condition id (the table's condition column)")
    trial.add_argument("index", type=int, help="the trial's index (the table's trial column)")
    trial.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2", help="as given to vsim sweep")
    trial.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="as given to vsim sweep")
    trial.add_argument("--seed", type=int, default=None, help="as given to vsim sweep")
    _add_run_outputs(trial)
    trial.set_defaults(func=cmd_trial)

    sweep = sub.add_parser(
        "sweep", help="run a study (a study file, or a scenario over --grid and seeds) into a table",
        description=study_spec.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sweep.add_argument("study", help="study file (scenarios/studies/*.yaml) or scenario file")
    sweep.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2", help="an axis of conditions, e.g. controller.gains.k=0.5,1,2")
    sweep.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a field of every condition")
    sweep.add_argument("--trials", type=int, default=None,
                       help="trials per condition (required for a scenario file; default for a study file: its trials)")
    sweep.add_argument("--seed", type=int, default=None, help="trial i uses seed S + i, in place of the scenario's seed (default: the study's, 0)")
    sweep.add_argument("--out", default=None, metavar="DIR", help="results folder (default runs/<study name>)")
    sweep.add_argument("--backend", choices=("local", "ray"), default="local",
                       help="local processes (default) or a Ray cluster (the ray extra)")
    sweep.add_argument("--workers", type=int, default=None, help="local processes (default: all cores) or Ray CPUs")
    sweep.add_argument("--address", default=None, help="with --backend ray: an existing cluster, e.g. HEAD:6379")
    sweep.add_argument("--batch-size", type=int, default=None, help="trials in one simulation at most (default 64; each keeps its trajectory, "
                       "about 1 kB a control step, until its batch ends)")
    sweep.add_argument("--only", action="append", default=[], metavar="ID|GLOB", help="conditions whose id is ID or matches the glob pattern")
    sweep.add_argument("--force", action="store_true", help="set aside results made with other settings")
    sweep.add_argument("--plots", metavar="DIR", help="write the summary figures")
    sweep.add_argument("--quiet", action="store_true", help="no progress and no summary table (errors and notes still)")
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
        args, unknown = build_parser().parse_known_args(argv)
        if unknown:
            raise CliError(f"vsim {args.command}: unrecognized arguments: {' '.join(unknown)} (vsim {args.command} --help lists its options)")
        if args.command == "sweep":
            return args.func(args)
        with _stopped_by_signals():
            return args.func(args)
    except (CliError, ScenarioError) as error:
        print(f"error: {_one_line(str(error))}", file=sys.stderr)
        return 2
    except SystemExit as done:  # --help, --version
        return done.code or 0
    except Interrupted as stop:
        print(f"error: {stop}", file=sys.stderr)
        return 128 + stop.signum
    except Stopped as stop:
        print(f"error: {stop}", file=sys.stderr)
        return 128 + stop.signum
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout went away (``vsim run ... | head``): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as error:  # the system refused a write the checks could not foresee (a full disk, stdout on one)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        print(f"error: {_one_line(str(error))}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
