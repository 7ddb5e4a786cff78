"""One batch of trials, run where an executor puts it (this process, a worker process, a Ray node).

A :class:`Batch` is self-contained (the resolved scenario of each of its conditions, not file paths), so a
node of a cluster needs vsim and nothing else. :func:`run_batch` draws each trial (its condition's
sampler), runs the trials that share a scenario (all but their start, goal and seed) as one Simulation of a
world per trial, scores each world (its referee) and returns one flat row per trial, in order. It never
raises: a group that fails is run again as its two halves (so the trials beside a faulty one stay batched: about
2 log2(n) runs, where n single runs took 5x the group's time), a trial that fails alone is a row with ``status: error``.
"""
from __future__ import annotations

import copy
import json
import math
import os
import socket
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vsim.math.se3 import Pose, matrix_to_quat
from vsim.run.scenario import apply_overrides, parse_scenario
from vsim.study.parts import Draw, TrialRef, flat, part_params, pose_field
from vsim.study.results import cell
from vsim.study.spec import CONTENT_EXCLUDED, StudyError, yaml_text

POSE_FIELDS = ("x", "y", "z", "qw", "qx", "qy", "qz")
SHARED_EXCLUDED = (*CONTENT_EXCLUDED, "initial", "goal")  # fields the worlds of one Simulation may differ in


@dataclass(frozen=True)
class TrialTask:
    key: str
    condition: str
    index: int
    seed: int
    attempt: int = 0  # 1: run again after its worker died


@dataclass
class ConditionTask:
    """What a worker needs of a condition: its scenario (resolved fields), sampler, referee and columns."""

    data: dict
    sampler: dict
    referee: dict
    columns: dict


@dataclass
class Batch:
    id: int
    study: str
    study_seed: int
    conditions: dict[str, ConditionTask]
    trials: list[TrialTask]
    rendered: bool = False
    columns: dict[str, str] = field(default_factory=dict)  # the table's columns: name -> arrow type name

    def split(self, attempt: int) -> list["Batch"]:
        """One batch per trial, each marked with ``attempt``."""
        return [
            Batch(self.id, self.study, self.study_seed, {t.condition: self.conditions[t.condition]},
                  [TrialTask(t.key, t.condition, t.index, t.seed, attempt)], self.rendered, columns=self.columns)
            for t in self.trials
        ]


def pose_columns(prefix: str, pose: Pose) -> dict:
    values = [*np.asarray(pose.d, dtype=float), *matrix_to_quat(pose.R)]
    return {f"{prefix}_{name}": float(value) for name, value in zip(POSE_FIELDS, values)}


def base_row(batch: Batch, trial: TrialTask, node: str) -> dict:
    return {
        "study": batch.study, "key": trial.key, "condition": trial.condition, "trial": trial.index,
        "seed": trial.seed, **batch.conditions[trial.condition].columns, "node": node, "worker": os.getpid(),
        "attempt": trial.attempt,
    }


def error_row(batch: Batch, trial: TrialTask, node: str, error: str, draw: Draw | None = None) -> dict:
    """A trial that could not run: status and termination ``error``, the error's text; its metrics empty."""
    row = {**(draw.columns if draw is not None else {}), **base_row(batch, trial, node),
           "status": "error", "termination": "error", "error": error}
    if draw is not None:
        row.update(pose_columns("initial", draw.initial))
        row.update(pose_columns("goal", draw.goal))
    return row


def describe(error: BaseException) -> str:
    """``Type: message (at file:line in function)``, the innermost frame of the error's traceback."""
    frames = traceback.extract_tb(error.__traceback__)
    where = f" (at {Path(frames[-1].filename).name}:{frames[-1].lineno} in {frames[-1].name})" if frames else ""
    return f"{type(error).__name__}: {error}{where}"


@dataclass
class _Drawn:
    trial: TrialTask
    draw: Draw
    data: dict  # the trial's scenario: its condition's, with the draw's own fields


def run_batch(batch: Batch, node: str | None = None) -> list[dict]:
    """The batch's rows, one per trial in order (never raises)."""
    node = node or socket.gethostname()
    rows: dict[str, dict] = {}
    samplers: dict = {}
    drawn: list[_Drawn] = []
    for trial in batch.trials:
        try:
            drawn.append(_draw(batch, trial, samplers))
        except Exception as error:  # recorded: the batch goes on
            rows[trial.key] = error_row(batch, trial, node, describe(error))
    for group in _groups(batch, drawn):
        rows.update(_run_group(batch, group, node))
    return [rows[trial.key] for trial in batch.trials]


def replay_trial(batch: Batch, observers: list) -> tuple[dict, object]:
    """The batch's one trial run alone as :func:`run_batch` runs it (its draw, scenario, seed and referee),
    watched by ``observers`` (a video): its row, as the table has it, and its RunResult, whose scenario has the
    trial's own start and goal (a sampler's draw, as a scenario file holds a pose: what ``vsim trial
    --trajectory`` saves). Raises what the run raises; a draw whose columns cannot be the table's cells (the
    table's row: an error) is a StudyError."""
    (trial,) = batch.trials
    try:
        item = _draw(batch, trial, {})
    except ValueError as error:
        raise StudyError(f"INDEX {trial.index}: {error} (the table's row of this trial is an error)") from None
    started = time.perf_counter()
    (result,), (score,) = _simulate(batch, [item], observers)
    row = _scored_row(batch, item, result, score, socket.gethostname(), time.perf_counter() - started, _referee_class(batch, item))
    data = result.scenario.model_dump()
    for name, pose in (("initial", result.initial_pose), ("goal", result.goal_pose)):
        data[name] = {**data[name], "target_in_camera": pose_field(pose), "random": None}
    result.scenario = parse_scenario(data)
    return row, result


def _draw(batch: Batch, trial: TrialTask, samplers: dict) -> _Drawn:
    """A trial's draw and scenario (its condition's, with the draw's own fields); ``samplers`` caches the
    conditions' samplers."""
    condition = batch.conditions[trial.condition]
    if trial.condition not in samplers:
        cls, params = part_params("sampler", condition.sampler)
        samplers[trial.condition] = cls(params, parse_scenario(condition.data))
    sampler = samplers[trial.condition]
    draw = sampler.draw(TrialRef(trial.index, trial.seed, batch.study_seed))
    draw.columns = checked_cells(draw.columns, type(sampler).columns, batch.columns, f"sampler {sampler.name}")
    data = condition.data
    if draw.overrides:
        data = apply_overrides(copy.deepcopy(data), [f"{k}={yaml_text(v)}" for k, v in draw.overrides.items()])
    return _Drawn(trial, draw, data)


def _groups(batch: Batch, drawn: list[_Drawn]) -> list[list[_Drawn]]:
    """The trials that can share one Simulation: the same scenario but for start, goal and seed, the same
    referee, the analytic sensor (a rendered trial runs alone)."""
    groups: dict[str, list[_Drawn]] = {}
    for k, item in enumerate(drawn):
        shared = {key: value for key, value in item.data.items() if key not in SHARED_EXCLUDED}
        referee = batch.conditions[item.trial.condition].referee
        alone = shared.get("sensing", {}).get("mode") == "rendered"
        groups.setdefault(str(k) if alone else json.dumps([shared, referee], sort_keys=True, default=str), []).append(item)
    return list(groups.values())


def _run_group(batch: Batch, group: list[_Drawn], node: str) -> dict[str, dict]:
    """The group's rows, by key: one Simulation of them all, or, where it fails, :func:`_run_halves`."""
    try:
        return _group_rows(batch, group, node)
    except Exception as error:  # noqa: BLE001  (one faulty trial must not take its group with it)
        if len(group) == 1:
            item = group[0]
            return {item.trial.key: error_row(batch, item.trial, node, describe(error), item.draw)}
        return _run_halves(batch, group, node)


def _run_halves(batch: Batch, group: list[_Drawn], node: str) -> dict[str, dict]:
    """A failed group's rows: each half again as one Simulation; a half that fails is split in its turn, unless both
    failed (a fault throughout: then each of their trials alone). One faulty trial of n costs about 2 log2(n) runs
    and its neighbours stay batched; trial by trial, a group of 64 took 5x its time."""
    rows, failed = {}, []
    for half in (group[: len(group) // 2], group[len(group) // 2 :]):
        try:
            rows.update(_group_rows(batch, half, node))
        except Exception as error:  # noqa: BLE001
            failed.append((half, error))
    for half, error in failed:
        if len(half) == 1:
            item = half[0]
            rows[item.trial.key] = error_row(batch, item.trial, node, describe(error), item.draw)
        elif len(failed) == 2:
            rows.update({key: row for item in half for key, row in _run_group(batch, [item], node).items()})
        else:
            rows.update(_run_halves(batch, half, node))
    return rows


def _group_rows(batch: Batch, group: list[_Drawn], node: str) -> dict[str, dict]:
    """The group's rows, by key, from one Simulation of them all (raises what it raises); a trial whose referee
    values its columns cannot hold is an error row."""
    started = time.perf_counter()
    results, scores = _simulate(batch, group)
    run_s = (time.perf_counter() - started) / len(group)
    referee = _referee_class(batch, group[0])  # one a group: its trials share it
    return {item.trial.key: _scored_row(batch, item, result, score, node, run_s, referee)
            for item, result, score in zip(group, results, scores)}


def _referee_class(batch: Batch, item: _Drawn):
    return part_params("referee", batch.conditions[item.trial.condition].referee)[0]


def _scored_row(batch: Batch, item: _Drawn, result, score: dict, node: str, run_s: float, referee) -> dict:
    """A finished trial's row, or its error row where its referee's values (``referee``: its class) cannot be the
    table's cells, or restate one of the runner's metrics with another value."""
    try:
        score = checked_cells(score, referee.columns, batch.columns, f"referee {referee.name}")
        metrics = result.metrics.to_dict()
        for name in score.keys() & metrics.keys():
            if score[name] != metrics[name] and not (_is_nan(score[name]) and _is_nan(metrics[name])):
                raise ValueError(f"referee {referee.name} column {name}: {score[name]!r} is not the runner's {name} "
                                 f"({metrics[name]!r}); a result of the referee's own takes a name of its own")
    except ValueError as error:
        return error_row(batch, item.trial, node, str(error), item.draw)
    return _row(batch, item, result, score, node, run_s)


def _is_nan(value) -> bool:
    return isinstance(value, float) and math.isnan(value)


def checked_cells(values: dict, declared, columns: dict[str, str], part: str) -> dict:
    """A sampler's or referee's values of the columns it ``declared`` as the table's cells (numpy scalars as Python
    values), each checked against its column's type (``columns``, the plan's): ValueError naming the first its
    column cannot hold as it is (NaN or 2.7 in an int column, "no" in a bool one). Checked in the worker, so that
    the trial is an error row (cast when the part was written, in the sweep's process, a bad value stopped the
    whole sweep, on every resume). Values of no column the part declared are its own and are not written (a
    ``key`` or ``trial`` it returned replaced the trial's own: every row one key, and every resume ran them
    all again)."""
    cells = {name: flat(value) for name, value in values.items() if name in declared}
    for name, value in cells.items():
        try:
            cell(value, columns[name])
        except ValueError as error:
            raise ValueError(f"{part} column {name}: {error}") from None
    return cells


def _simulate(batch: Batch, group: list[_Drawn], observers: list = ()) -> tuple[list, list[dict]]:
    """The group's trials as one Simulation (a world each, its referee): their RunResults and scores."""
    from vsim.run.runner import Simulation, run_simulation

    scenario = parse_scenario(group[0].data)
    cls, params = part_params("referee", batch.conditions[group[0].trial.condition].referee)
    draws = [item.draw for item in group]
    poses = Pose.stack([d.initial for d in draws]), Pose.stack([d.goal for d in draws])
    seeds = [item.trial.seed if item.draw.noise_seed is None else item.draw.noise_seed for item in group]
    simulation = Simulation(scenario, seeds=seeds, poses=poses)
    try:
        referee = cls(params, simulation, draws)
        results = run_simulation(simulation, list(observers))
        return results, [referee.score(world, result) for world, result in enumerate(results)]
    finally:
        simulation.close()


def _row(batch: Batch, item: _Drawn, result, score: dict, node: str, run_s: float) -> dict:
    """A finished trial's row of the table."""
    row = {**item.draw.columns, **result.metrics.to_dict(), **score, **base_row(batch, item.trial, node)}
    row.update(pose_columns("initial", item.draw.initial))
    row.update(pose_columns("goal", item.draw.goal))
    row.update(status="ok", error=None, run_s=run_s)
    return row
