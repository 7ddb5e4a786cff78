"""A study: base scenarios x a grid of overrides x seeds, from a study file or the command line.

A study file (``scenarios/studies/*.yaml``) holds::

    name: my-study
    description: "what it asks"  # optional (default empty)
    seed: 0                      # trial i of every condition uses seed S + i (default 0; 0 to 2^63 - trials)
    trials: 50                   # trials per condition (default 1; a sweep runs at most 1,000,000)
    batch_size: 64               # trials at most in one Simulation (default 64; --batch-size)
    bases: {ibvs: ../sweep_face_ibvs.yaml}        # label: scenario file (relative to the study file, or a bundled name)
    set: {duration_s: 10}                         # overrides of every condition
    grid:                                         # the conditions: every combination of the axes' levels
      controller.gains.k: [0.5, 1, 2]             # an axis over one field: its values
      sensing:                                    # a named axis: each level sets several fields
        ideal: {sensing.noise_px: 0}
        noisy: {sensing.noise_px: 3, estimate.focal_error: 0.1}
    sampler: {name: scenario}    # who draws each trial's start and goal (vsim.study.parts)
    referee: {name: metrics}     # who scores each trial
    report: {rows: [controller.gains.k, sensing], counts: [converged], tally: [termination]}
            # also median: [time_to_converge_s] (the first has a figure), per_level: {COLUMN: FLAG};
            # default: the referee's report, its rows the condition columns that vary

or, instead of one ``bases`` / ``grid``, a list of ``parts`` (each its own bases, set, grid, trials,
sampler, referee; the top-level ones are their defaults, the top-level grid axes come first). A base
is a file path or ``{scenario: PATH, levels: {LEVEL: {KEY: VALUE}}}``: overrides applied last in the
conditions that hold that level (gains retuned for one sensing profile). A named level is a mapping of
overrides or ``{set: {...}, columns: {...}}`` (columns: extra constant table columns). A key
``sampler.X`` or ``referee.X`` sets a parameter of the trial's sampler or referee instead of a
scenario field. A top-level ``definitions`` entry is ignored (a place for YAML anchors).

Samplers: ``scenario`` (the scenario's own start and goal, drawn with the trial's seed), ``face_pairs``,
``sphere_safe_set``, ``pyramid_starts`` (the papers' draws). Referees: ``metrics`` (the run's metrics),
``face_guard``, ``sphere_safe_set``, ``pyramid_checks`` (the papers' outcome classes), ``benchmark`` (the
standard test set's). Or your own, ``module:Class`` (vsim.study.parts).

Overrides of one condition apply in this order: the study's ``set``, the part's, the grid levels in axis
order, the base's per-level overrides, and last the command line's ``--set``. A trial's seed (the study's
``seed`` or ``--seed``, plus the trial's index) replaces the scenario file's ``seed``; no override sets it. ``vsim sweep SCENARIO
--grid KEY=V1,V2 --trials N`` builds a one-base study of a scenario file the same way.
"""
from __future__ import annotations

import copy
import itertools
import json
import signal
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from pydantic import Field, ValidationError, field_validator

from vsim.resources import bundled_scenario
from vsim.run.scenario import (
    MAX_SEED, ScenarioError, apply_overrides, is_study_file, load_scenario_data, parse_scenario, parse_yaml, plain_name,
    scenario_file, Strict, validation_error_parts,
)

COMPONENTS = ("sampler", "referee")
#: The most trials one ``vsim sweep`` runs (its trial list and table are held in memory).
MAX_TRIALS = 1_000_000
CONTENT_EXCLUDED = ("name", "description", "seed")  # scenario fields that do not change a trial's run


class StudyError(ScenarioError):
    """Invalid study input; one line naming the field and what is accepted (exit status 2)."""


class Interrupted(BaseException):
    """SIGINT or SIGTERM: the workers were ended, the finished trials kept."""

    def __init__(self, signum: int, finished: int, total: int, out):
        self.signum, self.finished, self.total, self.out = signum, finished, total, out
        name = signal.Signals(signum).name
        super().__init__(
            f"{name}: stopped; {finished} of {total} trials finished and kept in {out} (run the same command to resume)"
        )


class _Strict(Strict):
    """A scenario's strictness: unknown fields refused, a number given as a number (not true, yes or "2")."""


class _BaseEntry(_Strict):
    scenario: str
    levels: dict[str, dict[str, Any]] = {}


class ReportModel(_Strict):
    """The summary table: one row per combination of ``rows``; ``counts`` of true values, ``tally`` of each
    value, ``median`` of numbers, ``per_level`` {column: boolean column}: trues/trials per level."""

    rows: list[str] | None = None
    counts: list[str] | None = None
    tally: list[str] | None = None
    median: list[str] | None = None
    per_level: dict[str, str] | None = None


class _PartModel(_Strict):
    name: str | None = None
    bases: str | list[str] | dict[str, str | _BaseEntry]
    set: dict[str, Any] = {}
    grid: dict[str, list[Any] | dict[str, Any]] = {}
    trials: int | None = Field(None, ge=1, le=MAX_TRIALS)
    sampler: dict[str, Any] | None = None
    referee: dict[str, Any] | None = None


class _StudyModel(_Strict):
    name: str
    description: str = ""
    seed: int = Field(0, ge=0, le=MAX_SEED)
    trials: int = Field(1, ge=1, le=MAX_TRIALS)
    batch_size: int = Field(64, ge=1)
    sampler: dict[str, Any] = {"name": "scenario"}
    referee: dict[str, Any] = {"name": "metrics"}
    set: dict[str, Any] = {}
    bases: str | list[str] | dict[str, str | _BaseEntry] | None = None
    grid: dict[str, list[Any] | dict[str, Any]] = {}
    parts: list[_PartModel] = []
    report: ReportModel | None = None
    definitions: Any = None

    @field_validator("name")
    @classmethod
    def _one_folder_name(cls, name: str) -> str:
        """The results' default folder is runs/NAME: one folder name, no separator, not . or .., and a plain name
        as a scenario's is (one line, no '$')."""
        if not name or name in (".", "..") or any(c in name for c in "/\\"):
            raise ValueError("must be one folder name (no /, not . or ..): the results go to runs/NAME")
        return plain_name(name)


def yaml_text(value) -> str:
    """``value`` as YAML flow text that reads back to the same value (floats exactly): the form of --set."""
    return yaml.safe_dump(value, default_flow_style=True, width=10**9, sort_keys=False).removesuffix("\n...\n").strip()


@dataclass(frozen=True)
class Level:
    """One level of an axis: its label, the overrides it applies (KEY, VALUE) and its table columns; ``named``:
    a level of a named axis (its label is its name), else a value of the axis' field."""

    label: str
    overrides: tuple[tuple[str, Any], ...]
    columns: tuple[tuple[str, Any], ...]
    named: bool = False


@dataclass(frozen=True)
class Axis:
    name: str
    levels: tuple[Level, ...]


@dataclass(frozen=True)
class Base:
    label: str
    path: Path
    levels: dict = field(default_factory=dict)  # level label -> {KEY: VALUE} applied last


@dataclass
class Part:
    name: str | None
    bases: list[Base]
    overrides: list[tuple[str, Any]]
    axes: list[Axis]
    trials: int
    sampler: dict
    referee: dict


@dataclass
class Study:
    name: str
    description: str
    seed: int
    parts: list[Part]
    batch_size: int = 64
    report: dict | None = None
    cli_set: list[str] = field(default_factory=list)  # --set KEY=VALUE, as typed


@dataclass
class Condition:
    """One combination of a base and a level of every axis: the scenario its trials run and how they are drawn
    and scored. ``content``: the scenario's fields that decide a run (the resolved scenario, without its name,
    description and seed)."""

    id: str
    part: str | None
    base: Base
    levels: tuple[tuple[str, Level], ...]  # (axis name, level)
    scenario: Any
    data: dict  # the resolved scenario, as JSON-ready fields
    content: dict
    sampler: dict  # {"name": ..., params}
    referee: dict
    trials: int
    overrides: list[str] = field(default_factory=list)  # the scenario's KEY=VALUE overrides, in the order applied

    @property
    def columns(self) -> dict:
        """The condition's constant table columns: part, base, one per axis (the level), a level's own."""
        columns = {"part": self.part, "base": self.base.label}
        for axis, level in self.levels:
            columns.update(dict(level.columns))
        return columns


# -- reading ----------------------------------------------------------------------------------


def _message(error: ValidationError, where: str) -> str:
    """One line: the field's path (without pydantic's names of the union's members), what is wrong, what is accepted."""
    first, parts, message = validation_error_parts(error, deepest=True)  # of a union's members, the one read furthest
    loc = ".".join(str(part) for part in parts)
    if first["type"] == "extra_forbidden":
        accepted = sorted(_BaseEntry.model_fields) if "bases" in parts else _study_fields(parts[:-1])
        message = "unknown field" + (f"; accepted: {', '.join(accepted)}" if accepted else "")
    elif len(parts) >= 2 and parts[-2] == "grid":
        message = "an axis' levels are a list (e.g. [0.5, 1, 2]) or a mapping of labelled levels"
    elif "bases" in parts:
        message = "a base is a scenario file (or a bundled name), a list of them, or a mapping of labels to files or {scenario, levels}"
    return f"{where}: {loc}: {message}" if loc else f"{where}: {message}"


def _study_fields(parent: list) -> list[str]:
    """The fields accepted where an unknown one was found: the study's, a part's, or a report's."""
    model = _StudyModel
    for part in parent:
        if part == "parts":
            model = _PartModel
        elif part == "report":
            model = ReportModel
        elif not isinstance(part, int):
            return []
    return sorted(model.model_fields)


def read_yaml(path: Path) -> Any:
    return load_scenario_data(path)  # file checks and YAML errors as one line


def load_study(
    path: str | Path, grid: list[str] = (), cli_set: list[str] = (), trials: int | None = None,
    seed: int | None = None,
) -> Study:
    """The study of ``path``: a study file, or a scenario file (then a one-base study named after it).
    ``grid`` (KEY=V1,V2 axes added to every part), ``cli_set`` (KEY=VALUE), ``trials`` and ``seed`` come
    from the command line and replace the file's."""
    path = scenario_file(Path(path))  # a bundled study's bases lie beside it, wherever it is run from
    data = read_yaml(path)
    if not is_study_file(data):
        if trials is None:
            raise StudyError(f"--trials: required with a scenario file ({path}); a study file gives its own")
        data = {"name": path.stem, "bases": {path.stem: path.name}}
    try:
        model = _StudyModel.model_validate(data)
    except ValidationError as error:
        raise StudyError(_message(error, f"study {path}")) from None
    study = _study(model, path.parent)
    extra_axes = _grid_axes(grid)
    for part in study.parts:
        part.axes = _merge_axes(part.axes, extra_axes)
        if trials is not None:
            part.trials = trials
        _check_base_levels(part)
    if trials is not None and trials < 1:
        raise StudyError(f"--trials {trials}: must be at least 1")
    if seed is not None:
        study.seed = seed
    _check_seeds(study, "--seed" if seed is not None else "seed")
    study.cli_set = list(cli_set)
    return study


def _check_base_levels(part: Part) -> None:
    """A base's per-level overrides must name levels of the part's grid (a misspelt one would never apply)."""
    labels = {level.label for axis in part.axes for level in axis.levels}
    for base in part.bases:
        unknown = sorted(set(base.levels) - labels)
        if unknown:
            raise StudyError(
                f"bases.{base.label}.levels: '{unknown[0]}' is no level of the grid; accepted: {', '.join(sorted(labels)) or 'none (no grid)'}"
            )


def _check_seeds(study: Study, where: str) -> None:
    """Trial i of a condition uses seed S + i: S from 0 and S + trials - 1 at most MAX_SEED."""
    trials = max(part.trials for part in study.parts)
    last = MAX_SEED - (trials - 1)
    if not 0 <= study.seed <= last:
        raise StudyError(f"{where} {study.seed}: accepted: 0 to {last} (trial i of {trials} uses seed S + i, at most {MAX_SEED})")


def _grid_axes(items: list[str]) -> list[Axis]:
    """The --grid axes, each key at most once."""
    axes = [grid_axis(item) for item in items]
    names = [axis.name for axis in axes]
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise StudyError(f"--grid {repeated[0]}: given twice; give each key once, all its values in one --grid KEY=V1,V2")
    return axes


def _study(model: _StudyModel, root: Path) -> Study:
    if model.bases is not None and model.parts:
        raise StudyError("study: give either bases (one part) or parts, not both")
    if model.bases is None and not model.parts:
        raise StudyError("study: bases: missing; give the scenario files the study runs")
    top_axes = [_axis(name, levels) for name, levels in model.grid.items()]
    models = model.parts or [_PartModel(bases=model.bases)]
    parts = []
    for k, part in enumerate(models):
        where = f"parts[{k}]" if model.parts else "study"
        parts.append(Part(
            name=part.name,
            bases=_bases(part.bases, root, where),
            overrides=[*_overrides(model.set, "set"), *_overrides(part.set, f"{where}.set")],
            axes=_merge_axes(top_axes, [_axis(name, levels) for name, levels in part.grid.items()]),
            trials=part.trials or model.trials,
            sampler=_component(part.sampler or model.sampler, f"{where}.sampler"),
            referee=_component(part.referee or model.referee, f"{where}.referee"),
        ))
    names = [part.name for part in parts]
    if model.parts and (None in names or len(set(names)) != len(names)):
        raise StudyError("parts: give every part a name of its own (the table's 'part' column)")
    report = model.report.model_dump(exclude_none=True) if model.report is not None else None
    return Study(model.name, model.description, model.seed, parts, model.batch_size, report)


def _items(mapping: dict) -> list[tuple[str, Any]]:
    return [(str(key), value) for key, value in (mapping or {}).items()]


def _overrides(mapping: dict, where: str) -> list[tuple[str, Any]]:
    """The overrides of a ``set``, a level or a base's level; ``seed`` is refused (:func:`_no_seed`)."""
    items = _items(mapping)
    for key, _ in items:
        _no_seed(key, f"{where}.{key}")
    return items


def _no_seed(key: str, where: str) -> None:
    """A sweep's trials take the seeds S + i: an override of the scenario's seed would be ignored."""
    if key.strip() == "seed":
        raise StudyError(f"{where}: a trial's seed is the study's seed plus its index, which replaces the scenario's; "
                         "give the first with --seed S (or the study file's seed:), not as an override")


def _component(spec: dict, where: str) -> dict:
    if not isinstance(spec.get("name"), str):
        raise StudyError(f"{where}: name: missing; e.g. {{name: scenario}}")
    return dict(spec)


def _bases(entry, root: Path, where: str) -> list[Base]:
    if isinstance(entry, str):
        entry = [entry]
    if isinstance(entry, list):
        stems = [Path(path).stem for path in entry]
        repeated = sorted({stem for stem in stems if stems.count(stem) > 1})
        if repeated:
            raise StudyError(f"{where}.bases: two files are named {repeated[0]} (its label); give them labels of their "
                             f"own as a mapping, e.g. {{{repeated[0]}_a: ..., {repeated[0]}_b: ...}}")
        entry = dict(zip(stems, entry))
    if not entry:
        raise StudyError(f"{where}.bases: empty; give at least one scenario file")
    bases = []
    for label, value in entry.items():
        path, levels = (value, {}) if isinstance(value, str) else (value.scenario, value.levels)
        for level, overrides in levels.items():
            _overrides(overrides, f"{where}.bases.{label}.levels.{level}")
        bases.append(Base(str(label), _base_file(root, path), dict(levels)))
    return bases


def _base_file(root: Path, path: str) -> Path:
    """A base's scenario file: ``path`` relative to the study file's folder ``root``, else the bundled scenario of
    that name (``bases: {ibvs: sweep_face_ibvs}`` from a study file anywhere), else the first (not found)."""
    beside = root / path
    return (beside if beside.exists() else bundled_scenario(path) or beside).resolve()


def _axis(name: str, levels) -> Axis:
    where = f"grid.{name}"
    if isinstance(levels, list):
        _no_seed(name, where)
        if not levels:
            raise StudyError(f"{where}: no values; give at least one")
        found = tuple(_value_level(name, value) for value in levels)
        labels = [level.label for level in found]
        repeated = next((label for label in labels if labels.count(label) > 1), None)
        if repeated is not None:
            raise StudyError(f"{where}: the value {repeated} is given twice; give each value once")
        return Axis(name, found)
    if not levels:
        raise StudyError(f"{where}: no levels; give at least one")
    return Axis(name, tuple(_named_level(name, str(label), value) for label, value in levels.items()))


def _value_level(key: str, value) -> Level:
    column = value if isinstance(value, (bool, int, float, str)) or value is None else yaml_text(value)
    return Level(yaml_text(value), ((key, value),), ((key, column),))


def _named_level(axis: str, label: str, value) -> Level:
    where = f"grid.{axis}.{label}"
    if not isinstance(value, dict):
        raise StudyError(f"{where}: expected a mapping of overrides (KEY: VALUE) or {{set: ..., columns: ...}}")
    if value and set(value) <= {"set", "columns"}:
        overrides, columns = value.get("set") or {}, value.get("columns") or {}
    elif "set" in value or "columns" in value:  # {set: ..., column: ...}: a misspelt key, not a scenario field
        other = next(key for key in value if key not in ("set", "columns"))
        raise StudyError(f"{where}.{other}: unknown key beside set and columns; a level is {{set: ..., columns: ...}}, "
                         "or a mapping of overrides (KEY: VALUE) without them")
    else:
        overrides, columns = value, {}
    for name, column in columns.items():
        if not isinstance(column, (bool, int, float, str)):
            raise StudyError(f"{where}.columns.{name}: must be a number, a word or a boolean")
        if isinstance(column, int) and not -2**63 <= column < 2**63:
            raise StudyError(f"{where}.columns.{name}: {column} does not fit the table's 64-bit integers")
    return Level(label, tuple(_overrides(overrides, where)), ((axis, label), *_items(columns)), named=True)


def grid_axis(item: str) -> Axis:
    """``KEY=V1,V2,...`` of ``--grid``: the values read as one YAML list (so ``[1,2]`` stays one value)."""
    key, sep, text = item.partition("=")
    if not sep or not key.strip() or not text.strip():
        raise StudyError(f"--grid {item}: expected KEY=V1,V2,..., e.g. controller.gains.k=0.5,1,2")
    try:
        values = parse_yaml(f"[{text}]")
    except yaml.YAMLError:
        raise StudyError(f"--grid {item}: the values are not a comma-separated list") from None
    return _axis(key.strip(), values)


def _merge_axes(axes: list[Axis], extra: list[Axis]) -> list[Axis]:
    """``axes`` with each of ``extra`` added, or replacing the axis of the same name."""
    merged = {axis.name: axis for axis in axes}
    merged.update({axis.name: axis for axis in extra})
    return list(merged.values())


# -- the conditions ------------------------------------------------------------------------------


def conditions(study: Study) -> list[Condition]:
    """Every condition of every part, in order (part, base, then the axes' levels, the last axis fastest);
    each scenario loaded, overridden and checked (StudyError names the condition and the field)."""
    found = []
    raw = {}
    for part in study.parts:
        for base in part.bases:
            if base.path not in raw:
                raw[base.path] = _base_data(part, base)
            for levels in itertools.product(*(axis.levels for axis in part.axes)):
                found.append(_condition(study, part, base, raw[base.path], tuple(zip((a.name for a in part.axes), levels))))
    return found


def _base_data(part: Part, base: Base) -> dict:
    """The raw mapping of a base's scenario file; StudyError naming the base where it cannot be read."""
    try:
        return read_yaml(base.path)
    except ScenarioError as error:
        where = f"bases.{base.label}" + (f" (part {part.name})" if part.name else "")
        raise StudyError(f"{where}: {str(error).removeprefix('scenario: ')}") from None


def condition_id(part: Part, base: Base, levels) -> str:
    """``part/base/level/...``: a named level by its label, a value as ``KEY=VALUE``."""
    words = ([part.name] if part.name else []) + [base.label]
    words += [level.label if level.named else f"{axis}={level.label}" for axis, level in levels]
    return "/".join(words)


def _condition(study: Study, part: Part, base: Base, data: dict, levels) -> Condition:
    cid = condition_id(part, base, levels)
    items = list(part.overrides)
    for _, level in levels:
        items += list(level.overrides)
    for _, level in levels:
        items += _items(base.levels.get(level.label, {}))
    items += [_cli_item(item) for item in study.cli_set]
    components = {name: dict(getattr(part, name)) for name in COMPONENTS}
    scenario_items = []
    for key, value in items:
        head, _, rest = key.partition(".")
        if head in COMPONENTS and rest:
            if rest == "name":
                components[head] = {"name": value}
            else:
                components[head][rest] = value
        else:
            scenario_items.append(f"{key}={value if isinstance(value, _Raw) else yaml_text(value)}")
    try:
        resolved = apply_overrides(_copy(data), scenario_items)
        scenario = parse_scenario(resolved)
    except ScenarioError as error:
        raise StudyError(f"condition {cid} ({base.path.name}): {error}") from None
    dumped = scenario.model_dump(mode="json")
    content = {key: value for key, value in dumped.items() if key not in CONTENT_EXCLUDED}
    return Condition(cid, part.name, base, levels, scenario, dumped, content, components["sampler"],
                     components["referee"], part.trials, scenario_items)


class _Raw(str):
    """A --set value as typed: the scenario loader parses it (as ``vsim run --set`` does)."""


def _cli_item(item: str) -> tuple[str, Any]:
    key, sep, value = item.partition("=")
    if not sep or not key.strip():
        raise StudyError(f"--set {item}: expected KEY=VALUE, e.g. controller.type=ibvs")
    _no_seed(key, f"--set {item}")
    head = key.strip().partition(".")[0]
    if head in COMPONENTS:
        try:
            return key.strip(), parse_yaml(value) if value.strip() else value
        except yaml.YAMLError:
            raise StudyError(f"--set {item}: the value is not valid YAML") from None
    return key.strip(), _Raw(value)


def _copy(data):
    return copy.deepcopy(data)


def _level_labels(condition: Condition) -> str:
    return ", ".join(f"{axis}: {level.label}" for axis, level in condition.levels) or condition.base.label


def check_distinct(found: list[Condition]) -> None:
    """StudyError if two of the conditions share an id (the table's and ``vsim trial``'s name for it: labels with a
    '/' can make two alike) or run the same trials."""
    ids = {}
    for condition in found:
        if condition.id in ids:
            raise StudyError(
                f"grid: two conditions are named {condition.id} (levels {ids[condition.id]} and "
                f"{_level_labels(condition)}); give the levels labels without '/' that tell them apart"
            )
        ids[condition.id] = _level_labels(condition)
    seen = {}
    for condition in found:
        signature = json.dumps([condition.content, condition.sampler, condition.referee], sort_keys=True, default=str)
        if signature in seen:
            raise StudyError(
                f"grid: conditions {seen[signature]} and {condition.id} run the same trials (their overrides "
                "give the same scenario); give each level a setting of its own"
            )
        seen[signature] = condition.id
