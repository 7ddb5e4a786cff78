"""Run a study into a folder: check everything first, reuse what the folder holds, run the rest anywhere.

:func:`prepare` does every check before anything is written: each condition's scenario (schema, the
controller fitting the target, its gains), the grid, the sampler's and referee's parameters, a first draw
of every condition's start and goal (a start behind the camera, a random-start region no draw satisfies),
and the folder (a folder made by other settings: StudyError naming the difference, unless ``force``).
:func:`execute` then runs the trials the folder lacks, in batches on an executor, and appends each
finished batch to the table at once; a batch whose worker dies is run again trial by trial, once, while
the others go on (a trial whose worker dies twice is recorded as an error); SIGINT and SIGTERM end the
workers, keep every finished trial and raise :class:`Interrupted`.
"""
from __future__ import annotations

import copy
import json
import os
import signal
import threading
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from vsim.resources import code_version
from vsim.run.atomic import signals_deferred
from vsim.run.scenario import IMAGE_EFFECTS, ScenarioError, apply_overrides, parse_scenario
from vsim.study import results
from vsim.study.executors import InProcess, LocalPool, RayExecutor
from vsim.study.parts import Draw, TrialRef, part_params
from vsim.study.plan import Plan, difference, make_plan
from vsim.study.spec import Interrupted, Study, StudyError, yaml_text
from vsim.study.worker import SHARED_EXCLUDED, Batch, checked_cells, describe, error_row


@dataclass
class Prepared:
    plan: Plan
    out: Path
    force: bool
    set_aside: bool  # the folder holds other results that --force sets aside
    notes: list[str] = field(default_factory=list)
    versions: list[str] = field(default_factory=list)  # the vsim versions that ran the trials the folder keeps
    #: The conditions the folder's trials were made with (its study.json), kept in it beside this run's: a run of
    #: some of them (--only) leaves the others resumable.
    earlier_conditions: dict = field(default_factory=dict)


def prepare(study: Study, out: Path, force: bool = False, only: list[str] = ()) -> Prepared:
    """Every check of the study and the folder; nothing written. Raises StudyError (exit status 2)."""
    out = Path(out)
    plan = make_plan(study, only)
    check_draws(plan)
    if out.exists() and not out.is_dir():
        raise StudyError(f"--out {out}: exists and is not a directory")
    set_aside, manifest = False, None
    entries = sorted(path.name for path in out.iterdir() if path.name != results.LOCK) if out.is_dir() else []
    if entries:
        manifest = results.read_manifest(out)
        if manifest is None:
            found = ", ".join(entries[:4])
            why = f"holds files not made by a study ({found})"
        else:
            why = difference(manifest.get("identity", {}), plan.identity())
            why = None if why is None else f"holds results made with other settings ({why})"
        if why is not None:
            if not force:
                raise StudyError(f"--out {out}: {why}; use another --out, or --force to set them aside and start a new table")
            set_aside = True
    kept = not set_aside and manifest is not None
    earlier = manifest.get("vsim", []) if kept else []
    if kept:
        widen_to_folder(plan, manifest.get("columns", {}))
    prepared = Prepared(
        plan, out, force, set_aside, versions=earlier,
        earlier_conditions=manifest.get("identity", {}).get("conditions", {}) if kept else {},
    )
    if earlier and code_version() not in earlier:
        prepared.notes.append(
            f"--out {out}: its trials were run by vsim {', '.join(earlier)}; this is vsim {code_version()}, and the "
            "table will hold trials of both (another --out, or --force, for a table of one version)"
        )
    return prepared


def widen_to_folder(plan: Plan, folder_columns: dict[str, str]) -> None:
    """A grid column this run's conditions give whole numbers (int64) that the folder holds as real numbers (double:
    its earlier grid had a 0.5) stays double, so that its part files and their trials are kept (old: every part
    file was set aside and its trials run again)."""
    for name, kind in folder_columns.items():
        if plan.columns.get(name) == "int64" and kind == "double":
            plan.columns[name] = "double"


def check_draws(plan: Plan) -> None:
    """A first draw of every condition's trials, and one Simulation (analytic sensor) per scenario they share:
    what would otherwise make every trial an error."""
    from vsim.run.runner import Simulation

    built = set()
    for condition in plan.conditions:
        cls, params = part_params("sampler", condition.sampler)
        try:
            sampler = cls(params, condition.scenario)
            draw = sampler.draw(TrialRef(0, plan.study.seed, plan.study.seed))
            if not isinstance(draw, Draw):
                raise StudyError(f"condition {condition.id}: sampler {cls.name}: draw returned {type(draw).__name__}; "
                                 "expected a vsim.study.parts.Draw")
            try:
                checked_cells(draw.columns, cls.columns, plan.columns, f"sampler {cls.name}")
            except ValueError as error:
                raise StudyError(f"condition {condition.id}: {error}") from None
            data = condition.data
            if draw.overrides:
                data = apply_overrides(copy.deepcopy(data), [f"{k}={yaml_text(v)}" for k, v in draw.overrides.items()])
            shared = json.dumps({k: v for k, v in data.items() if k not in SHARED_EXCLUDED}, sort_keys=True, default=str)
            if shared in built:
                continue
            built.add(shared)
            sensing = {key: value for key, value in data["sensing"].items() if key not in IMAGE_EFFECTS}
            analytic = parse_scenario({**data, "sensing": {**sensing, "mode": "analytic"}})  # no GL context here
            simulation = Simulation(analytic, seeds=[plan.study.seed], poses=(draw.initial[None], draw.goal[None]))
            simulation.close()
        except ScenarioError as error:
            raise StudyError(f"condition {condition.id}: {error}") from None
        except StudyError:
            raise
        except Exception as error:  # a sampler of the user's own that fails: one line, as its trials' rows would say
            raise StudyError(f"condition {condition.id}: sampler {cls.name} (its first draw): {describe(error)}") from None


def trial_batch(plan: Plan, condition: str, index: int) -> Batch:
    """The batch that runs trial ``index`` of condition ``condition`` alone (``vsim trial``); StudyError naming what
    the plan has instead."""
    ids = [c.id for c in plan.conditions]
    if condition not in ids:
        shown = ", ".join(ids[:3]) + (f" (+{len(ids) - 3} more)" if len(ids) > 3 else "")
        raise StudyError(f"CONDITION {condition}: not a condition of study {plan.study.name}; its conditions: {shown}")
    tasks = [trial for trial in plan.trials if trial.condition == condition and trial.index == index]
    if not tasks:
        raise StudyError(f"INDEX {index}: condition {condition} has no trial {index}")
    return plan.batches(tasks, 1)[0]


def make_executor(backend: str, workers: int | None, address: str | None):
    if backend == "ray":
        return RayExecutor(address=address, num_cpus=workers, max_in_flight=None)
    if backend != "local":
        raise StudyError(f"--backend {backend}: accepted: local, ray")
    if address is not None:
        raise StudyError("--address: only with --backend ray")
    workers = workers or os.cpu_count() or 1
    return InProcess() if workers == 1 else LocalPool(workers)


@dataclass
class Outcome:
    rows: list[dict]  # the plan's finished rows, in plan order
    ran: int  # trials run now
    reused: int  # trials the folder held
    problems: list[str]


def execute(
    prepared: Prepared, backend: str = "local", workers: int | None = None, address: str | None = None,
    on_event: Callable | None = None,
) -> Outcome:
    """Run what the folder lacks. ``on_event(kind, **details)``: 'reused', 'submitted' (batch, executor),
    'finished' (rows), 'lost' (batch, reason), for progress bars and tests."""
    plan, out = prepared.plan, prepared.out
    notify = on_event or (lambda kind, **details: None)
    executor = make_executor(backend, workers, address)  # before anything is written: it may refuse
    try:
        out.mkdir(parents=True, exist_ok=True)
        with results.held_alone(out):
            ran, reused, done, problems = _execute_held(prepared, executor, notify)
    except BaseException:
        executor.close(cancel=True)
        raise
    executor.close()
    rows = [done[key] for key in plan.keys if key in done]
    return Outcome(rows, ran, reused, problems)


def _execute_held(prepared: Prepared, executor, notify) -> tuple[int, int, dict, list]:
    """:func:`execute`'s work once the folder is held: (trials run, reused, rows by key, problems set aside)."""
    plan, out = prepared.plan, prepared.out
    if prepared.set_aside:
        moved = results.set_aside_folder(out)
        prepared.notes.append(f"--force: the earlier contents of {out} are now in {moved}")
    done, problems = results.load_rows(out, plan.columns, repair=True)
    identity = plan.identity()
    identity["conditions"] = {**prepared.earlier_conditions, **identity["conditions"]}
    results.write_manifest(out, {
        "study": plan.study.name, "description": plan.study.description, "identity": identity,
        "keys": plan.keys, "columns": plan.columns, "report": plan.report,
        "vsim": list(dict.fromkeys([*prepared.versions, code_version()])),  # every version that ran trials here
    })
    for problem in problems:
        results.log_event(out, "set_aside", detail=problem)
    planned = set(plan.keys)
    reused = sum(key in done for key in planned)
    notify("reused", count=reused, total=len(plan.trials))
    todo = [trial for trial in plan.trials if trial.key not in done]
    writer = results.Writer(out, plan.columns)
    return _run(plan, executor, todo, writer, done, out, notify), reused, done, problems


class _Signals:
    """SIGINT and SIGTERM raise Interrupted, except inside :meth:`deferred` (the batches a wait returned being
    written; a wait an exception cannot interrupt, Ray's): there they wait for the outermost block's end
    (``vsim.run.atomic.signals_deferred``). A signal the process ignores (SIG_IGN: SIGINT in a shell's background
    job) stays ignored."""

    SIGNUMS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, stop: Callable[[int], BaseException]):
        self.stop, self.previous = stop, {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for signum in self.SIGNUMS:
                if signal.getsignal(signum) is not signal.SIG_IGN:
                    self.previous[signum] = signal.signal(signum, self.handle)
        return self

    def handle(self, signum, frame):
        raise self.stop(signum)

    def deferred(self, defer: bool = True):
        """A block in which a signal waits for the block's end (``defer`` False: a block that may be interrupted)."""
        return signals_deferred(self.SIGNUMS) if defer else nullcontext()

    def __exit__(self, *exc):
        for signum, handler in self.previous.items():
            signal.signal(signum, handler)
        return False


def _run(plan: Plan, executor, todo, writer, done: dict, out: Path, notify) -> int:
    queue = plan.batches(todo, executor.workers)
    total = len(plan.trials)
    ran = 0

    def stop(signum):
        finished = sum(key in done for key in set(plan.keys))
        results.log_event(out, "interrupted", signal=signal.Signals(signum).name, finished=finished)
        return Interrupted(signum, finished, total, out)

    with _Signals(stop) as signals:
        while queue or executor.busy:
            while queue and executor.free:
                batch = queue.pop(0)
                executor.submit(batch)
                notify("submitted", batch=batch, executor=executor)
            with signals.deferred(not executor.interruptible):
                events = executor.wait()
                with signals.deferred():  # what the wait returned is written before a stop
                    for event in events:
                        if event.rows is None:
                            queue = _after_loss(event, out, notify, writer, done) + queue
                            continue
                        writer.write(event.rows)
                        for row in event.rows:
                            done[row["key"]] = row
                        ran += len(event.rows)
                        notify("finished", rows=event.rows)
    return ran


def _after_loss(event, out: Path, notify, writer, done: dict) -> list:
    """A lost batch: its trials again one by one (once); a trial lost on its second run is an error row (written in
    the caller's deferral of signals)."""
    batch = event.batch
    results.log_event(out, "worker_lost", batch=batch.id, trials=[t.key for t in batch.trials], reason=event.reason)
    notify("lost", batch=batch, reason=event.reason)
    if all(trial.attempt == 0 for trial in batch.trials):
        return batch.split(attempt=1)
    rows = [error_row(batch, trial, "-", f"worker lost twice: {event.reason}") for trial in batch.trials]
    writer.write(rows)
    for row in rows:
        done[row["key"]] = row
    notify("finished", rows=rows)
    return []
