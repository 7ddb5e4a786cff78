"""A study made concrete: its conditions checked, each trial keyed, the table's columns, the batches.

A trial's **key** is a hash of what decides its run: its condition's scenario content (the resolved
scenario without name, description and seed), its sampler and referee with their parameters, its
index and seed. A folder's results are reused trial by trial through these keys, and a folder made by
other settings is told apart by :func:`difference` of the studies' identities.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass

from vsim.controllers.base import resolved_gains
from vsim.study.parts import METRIC_COLUMNS, part_params, type_name
from vsim.study.spec import MAX_TRIALS, Condition, Study, StudyError, check_distinct, conditions
from vsim.study.worker import POSE_FIELDS, SHARED_EXCLUDED, Batch, ConditionTask, TrialTask

FIXED = {"study": "string", "key": "string", "condition": "string", "trial": "int64", "seed": "int64",
         "part": "string", "base": "string"}
STATUS = {"status": "string", "error": "string", "run_s": "double", "node": "string", "worker": "int64",
          "attempt": "int64"}
POSES = {f"{which}_{name}": "double" for which in ("initial", "goal") for name in POSE_FIELDS}
BACKEND_COLUMNS = ("run_s", "node", "worker", "attempt", "wall_time_s")  # differ from one run to the next


def _value_type(values: list) -> str:
    present = [value for value in values if value is not None]
    if present and all(isinstance(value, bool) for value in present):
        return "bool"
    if present and all(isinstance(value, int) and not isinstance(value, bool) for value in present):
        return "int64"
    if present and all(isinstance(value, (int, float)) and not isinstance(value, bool) for value in present):
        return "double"
    return "string"


def trial_key(condition: Condition, index: int, seed: int) -> str:
    payload = {"scenario": condition.content, "sampler": condition.sampler, "referee": condition.referee,
               "trial": index, "seed": seed}
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:32]


@dataclass
class Plan:
    study: Study
    conditions: list[Condition]
    trials: list[TrialTask]
    columns: dict[str, str]  # name -> arrow type name, in table order
    report: dict

    @property
    def keys(self) -> list[str]:
        return [trial.key for trial in self.trials]

    def identity(self) -> dict:
        """What a folder's results were made with (not how many trials, nor where they ran): each condition's
        scenario, sampler and referee, the constant columns its rows carry (the axes' names and levels, a level's
        own columns) and the gains its controller ran with (its defaults filled in: a default changed in the
        code changes the results, not the trial keys)."""
        return {
            "study": self.study.name,
            "seed": self.study.seed,
            "conditions": {
                c.id: {"scenario": c.content, "sampler": c.sampler, "referee": c.referee, "columns": c.columns,
                       "gains": resolved_gains(c.scenario.controller)}
                for c in self.conditions
            },
        }

    def batches(self, todo: list[TrialTask], workers: int) -> list[Batch]:
        """The trials to run in batches of one Simulation's worth: trials whose conditions share a scenario but
        for start and goal, and a referee, in batches of at most the study's batch_size (fewer where the workers
        would otherwise wait); a rendered trial alone."""
        by_id = {c.id: c for c in self.conditions}
        groups: dict[str, list[TrialTask]] = {}
        for trial in todo:
            condition = by_id[trial.condition]
            shared = {k: v for k, v in condition.data.items() if k not in SHARED_EXCLUDED}
            groups.setdefault(json.dumps([shared, condition.referee], sort_keys=True, default=str), []).append(trial)
        batches = []
        for trials in groups.values():
            rendered = by_id[trials[0].condition].scenario.sensing.mode == "rendered"
            size = 1 if rendered else max(1, min(self.study.batch_size, math.ceil(len(trials) / max(1, workers))))
            for start in range(0, len(trials), size):
                chunk = trials[start : start + size]
                tasks = {t.condition: _task(by_id[t.condition]) for t in chunk}
                batches.append(Batch(len(batches), self.study.name, self.study.seed, tasks, chunk, rendered, columns=self.columns))
        return batches


def _task(condition: Condition) -> ConditionTask:
    return ConditionTask(condition.data, condition.sampler, condition.referee, condition.columns)


def make_plan(study: Study, only: list[str] = ()) -> Plan:
    """Every condition loaded and checked, its sampler's and referee's parameters validated, its trials keyed;
    ``only``: the condition ids to keep, each an id or a glob pattern of them (all when empty; an id holding a
    list value, ``KEY=[0, 1]``, is no character class). Raises StudyError."""
    from fnmatch import fnmatch

    every = conditions(study)
    found = [c for c in every if any(c.id == pattern or fnmatch(c.id, pattern) for pattern in only)] if only else every
    if not found:
        raise StudyError(f"--only {' '.join(only)}: no condition matches; they look like {every[0].id}")
    check_distinct(found)  # of the conditions that run: --set may make others alike
    samplers, referees, running = {}, {}, {c.id for c in found}
    for condition in every:  # the table's columns are the whole study's, so that --only runs share one table
        samplers[condition.id], _ = part_params("sampler", condition.sampler)
        referee, params = part_params("referee", condition.referee)
        referees[condition.id] = referee
        if condition.id in running:
            referee.check(params, condition.scenario)
    total = sum(c.trials for c in found)
    if total > MAX_TRIALS:
        raise StudyError(f"trials: {len(found):,} conditions x their trials are {total:,} trials; one sweep runs at most "
                         f"{MAX_TRIALS:,} (fewer trials, fewer conditions, or several sweeps with --only)")
    trials = [
        TrialTask(trial_key(c, index, study.seed + index), c.id, index, study.seed + index)
        for c in found for index in range(c.trials)
    ]
    columns = table_columns(every, samplers.values(), referees.values())
    report = report_spec(study, found, columns, referees[found[0].id])
    return Plan(study, found, trials, columns, report)


def table_columns(found: list[Condition], samplers, referees) -> dict[str, str]:
    """The table's columns in order: who (study, key, condition, trial, seed, part, base), the conditions'
    axis and level columns, the samplers' columns, the runner's metrics, the referees' columns, start and goal
    poses, and how the trial ran."""
    columns = dict(FIXED)
    reserved = {**FIXED, **POSES, **STATUS}
    for condition in found:
        for _, level in condition.levels:
            clash = next((name for name, _ in level.columns if name in reserved), None)
            if clash is not None:
                raise StudyError(f"grid: the axis or column '{clash}' has the name of a column vsim writes (the trial's "
                                 "study, key, condition, trial, seed, part, base, poses and status); rename it")
    for condition in found:
        given: dict[str, str] = {}  # column -> the axis whose level gives it
        for axis, level in condition.levels:
            for name, _ in level.columns:
                if name in given and given[name] != axis:
                    raise StudyError(f"grid: the column '{name}' is given by two axes ({given[name]} and {axis}) in "
                                     f"condition {condition.id}; rename one (the table would hold one of the two)")
                given[name] = axis
    values: dict[str, list] = {}
    for condition in found:
        for name, value in condition.columns.items():
            if name not in FIXED:
                values.setdefault(name, []).append(value)
    for name, seen in values.items():
        columns[name] = _value_type(seen)
    declared, by = {}, {}
    parts = [*(("sampler", cls) for cls in dict.fromkeys(samplers)), ("the runner's metrics", None),
             *(("referee", cls) for cls in dict.fromkeys(referees))]
    for part, cls in parts:
        owner = part if cls is None else f"{part} {cls.name}"
        for name in [] if cls is None else cls.columns:
            if name in reserved or (part == "sampler" and name in METRIC_COLUMNS):
                raise StudyError(f"{owner}: its column '{name}' has the name of a column vsim writes (the trial's study, "
                                 "key, condition, trial, seed, part, base, poses, status and, for a sampler, the "
                                 "runner's metrics); rename it")
        for name, kind in (METRIC_COLUMNS if cls is None else cls.columns).items():
            try:
                arrow = type_name(kind)
            except ValueError as error:
                raise StudyError(f"{owner}: column {name}: {error}") from None
            declared[name] = _merged(name, declared.get(name), arrow, by.get(name), owner)
            by[name] = owner
    for name in declared:
        if name in values:
            raise StudyError(f"grid: the axis or column '{name}' has the name of a result column; rename it")
    columns.update(declared)
    columns.update(POSES)
    columns.update(STATUS)
    return columns


def _merged(name: str, earlier: str | None, kind: str, earlier_by: str | None, by: str) -> str:
    """The type of a column two parts declare: the one they share, double for an int and a float; else a
    StudyError (a cell of one would not fit the other's)."""
    if earlier is None or earlier == kind:
        return kind
    if {earlier, kind} == {"int64", "double"}:
        return "double"
    raise StudyError(f"column {name}: {earlier_by} declares it {earlier} and {by} {kind}; give the two one type")


def report_spec(study: Study, found: list[Condition], columns: dict, referee) -> dict:
    """The study's report settings, the referee's defaults filling in; rows default to the condition columns
    that vary. Every named column must exist."""
    spec = {**referee.report, **(study.report or {})}
    if "rows" not in spec:
        varying = [name for name in found[0].columns if len({json.dumps(c.columns.get(name), default=str) for c in found}) > 1]
        spec["rows"] = varying or ["base"]
    named = [*spec.get("rows", []), *spec.get("counts", []), *spec.get("tally", []), *spec.get("median", [])]
    named += [*spec.get("per_level", {}).keys(), *spec.get("per_level", {}).values()]
    for name in named:
        if name not in columns:
            raise StudyError(f"report: '{name}' is not a column of the table; columns: {', '.join(columns)}")
    kinds = {"counts": ("bool",), "median": ("int64", "double"), "per_level": ("bool",)}
    for entry, accepted in kinds.items():
        given = spec.get(entry, [])
        for name in given.values() if isinstance(given, dict) else given:
            if columns[name] not in accepted:
                raise StudyError(f"report.{entry}: '{name}' is a {columns[name]} column; {entry} takes "
                                 f"{' or '.join(accepted)} columns")
    return spec


def difference(old: dict, new: dict) -> str | None:
    """The first setting in which two studies' identities differ, as 'field: A in the folder, B here'; None
    when the folder's results fit (the same study and seed, the conditions both hold made alike: a run of other
    conditions of the same study, --only, adds to the folder)."""
    for field in ("study", "seed"):
        if old.get(field) != new.get(field):
            return f"{field}: {_show(old.get(field))} in the folder, {_show(new.get(field))} here"
    earlier = {_made(made): cid for cid, made in old.get("conditions", {}).items()}
    for cid, made in new["conditions"].items():
        named = earlier.get(_made(made), cid)
        if named != cid:
            return f"condition {cid}: its trials are in the folder as condition {named} (a level or value relabelled)"
    shared = [cid for cid in new["conditions"] if cid in old.get("conditions", {})]
    for cid in shared:
        kept = old["conditions"][cid]  # a folder from before 2026-12-25 holds no columns nor gains: not compared there
        made = {key: value for key, value in new["conditions"][cid].items() if key not in LATER_IDENTITY or key in kept}
        found = _first_difference(kept, made, "")
        if found is not None:
            where, a, b = found
            return f"condition {cid}: {where}: {_show(a)} in the folder, {_show(b)} here"
    return None


#: The parts of a condition's identity a folder holds since 2026-12-25 (compared only where the folder has them).
LATER_IDENTITY = ("columns", "gains")


def _made(condition: dict) -> str:
    """What a condition's trials were made with (its identity but for the parts added later), as one comparable text."""
    return json.dumps({key: value for key, value in condition.items() if key not in LATER_IDENTITY}, sort_keys=True, default=str)


def _first_difference(a, b, where: str):
    if isinstance(a, dict) and isinstance(b, dict):
        for key in list(dict.fromkeys([*a, *b])):
            path = f"{where}.{key}" if where else str(key)
            if key not in a or key not in b:
                return path, a.get(key, "(unset)"), b.get(key, "(unset)")
            found = _first_difference(a[key], b[key], path)
            if found is not None:
                return found
        return None
    return None if a == b else (where, a, b)


def _show(value) -> str:
    return json.dumps(value, default=str) if not isinstance(value, str) else value
