"""The named parts a study file refers to: samplers (each trial's start and goal) and referees (its score).

A **sampler** is built for a condition's trials in each batch a worker runs (``Sampler(params, scenario)``:
more than once a condition, so a draw must depend on its params, scenario and :class:`TrialRef` alone, never on
the draws before it) and draws trial by trial (:meth:`Sampler.draw` of a :class:`TrialRef`): a :class:`Draw`
holds the trial's initial and goal pose,
the scenario fields the trial sets for itself (a geometry of its own: such a trial runs in a simulation
of its own), the columns it records and, where a study keeps an older convention, the seed of its
noise. The default, ``scenario``, gives the scenario's own poses (its random ones drawn from the
trial's seed), exactly as ``vsim run --set seed=S`` does.

A **referee** is built once per simulation (``Referee(params, simulation, draws)``): it may wrap the
simulation's controller (``simulation.controller`` replaced by one that calls it; a command whose ``info`` has
``referee_stop`` above 0.5 in a world ends that run as ``stopped_by_referee``, :mod:`vsim.study.face`'s guard
and :mod:`vsim.study.sphere`'s referee do so) and scores each world's run (:meth:`Referee.score`) as flat
columns beside the runner's metrics. The default, ``metrics``, adds none.

Both declare their ``columns`` ({name: bool | int | float | str, or that | None}; a cell may be None) and only
those are written: a column may not take the name of one vsim writes (study, key, condition, trial, seed, part,
base, the poses, status; a sampler's none of the runner's metrics either), and a referee's column named as a
metric must hold the metric's own value (else the trial is an error row). And their parameters (a pydantic model,
``Params``), and a referee its default report. A study file names them (``sampler: {name: face_pairs,
...}``), or names a class of its own by import path (``referee: {name: mypackage.module:MyReferee}``).
"""
from __future__ import annotations

import importlib
import types
import typing
from dataclasses import dataclass, field
from typing import Any, ClassVar

from pydantic import ConfigDict, ValidationError

from vsim.math.se3 import Pose, matrix_to_quat
from vsim.run.metrics import RunMetrics
from vsim.run.runner import build_target, scenario_poses
from vsim.run.scenario import PoseSpec, Strict, named_field_path, validation_error_parts
from vsim.study.spec import StudyError

MODULES = ("vsim.study.face", "vsim.study.sphere", "vsim.study.pyramid", "vsim.run.benchmark")  # built-in parts
METRIC_COLUMNS = {name: kind for name, kind in RunMetrics.__annotations__.items()}


class Params(Strict):
    """A part's parameters (none by default); subclasses declare theirs as fields with defaults and their ranges.
    Checked as a scenario's fields are: finite numbers, given as numbers (not true or "2")."""

    model_config = ConfigDict(frozen=True, validate_assignment=False)


@dataclass(frozen=True)
class TrialRef:
    """Which trial: its index in its condition, its seed (the study's seed + index) and the study's seed."""

    index: int
    seed: int
    study_seed: int


@dataclass
class Draw:
    initial: Pose  # batch shape ()
    goal: Pose
    overrides: dict = field(default_factory=dict)  # scenario fields of this trial alone, {KEY: VALUE}
    columns: dict = field(default_factory=dict)
    noise_seed: int | None = None  # the seed of the trial's sensor noise (default: the trial's seed)


class Sampler:
    name: ClassVar[str]
    columns: ClassVar[dict[str, type]] = {}
    Params: ClassVar[type[Params]] = Params

    def __init__(self, params: Params, scenario):
        self.params = params
        self.scenario = scenario

    def draw(self, trial: TrialRef) -> Draw:
        raise NotImplementedError


class Referee:
    name: ClassVar[str]
    columns: ClassVar[dict[str, type]] = {}
    Params: ClassVar[type[Params]] = Params
    report: ClassVar[dict] = {"counts": ["converged", "features_lost"], "tally": ["termination"],
                              "median": ["time_to_converge_s"]}

    def __init__(self, params: Params, simulation, draws: list[Draw]):
        self.params = params
        self.simulation = simulation
        self.draws = draws

    @classmethod
    def check(cls, params: Params, scenario) -> None:
        """Raise StudyError if the scenario cannot be scored this way (called once per condition)."""

    def score(self, world: int, result) -> dict:
        return {}


_SAMPLERS: dict[str, type[Sampler]] = {}
_REFEREES: dict[str, type[Referee]] = {}


def register_sampler(cls: type[Sampler]) -> type[Sampler]:
    _SAMPLERS[cls.name] = cls
    return cls


def register_referee(cls: type[Referee]) -> type[Referee]:
    _REFEREES[cls.name] = cls
    return cls


def _load_builtins() -> None:
    for module in MODULES:
        importlib.import_module(module)


def part_class(kind: str, name: str):
    """The sampler or referee class ``name`` (``kind``: 'sampler' or 'referee'): registered, or ``module:Class``."""
    registry, base = (_SAMPLERS, Sampler) if kind == "sampler" else (_REFEREES, Referee)
    if not isinstance(name, str):
        _load_builtins()
        raise StudyError(f"{kind}.name: expected a name, got {name!r}; accepted: {', '.join(sorted(registry))} or module:Class")
    if ":" in name:
        module, _, attribute = name.partition(":")
        try:
            found = getattr(importlib.import_module(module), attribute)
        except (ImportError, AttributeError, ValueError) as error:
            raise StudyError(f"{kind}.name: cannot import {name} ({type(error).__name__}: {error})") from None
        if not (isinstance(found, type) and issubclass(found, base)):
            raise StudyError(f"{kind}.name: {name} is not a {kind} (a subclass of vsim.study.parts.{base.__name__})")
        return found
    if name not in registry:
        _load_builtins()
    if name not in registry:
        raise StudyError(f"{kind}.name: unknown {kind} '{name}'; accepted: {', '.join(sorted(registry))} or module:Class")
    return registry[name]


def part_params(kind: str, spec: dict):
    """(class, validated Params) of a sampler or referee spec {name, params...}."""
    cls = part_class(kind, spec["name"])
    values = {key: value for key, value in spec.items() if key != "name"}
    try:
        return cls, cls.Params.model_validate(values)
    except ValidationError as error:
        first, loc, message = validation_error_parts(error)
        where, message = named_field_path(first["loc"], [kind, *loc], message, cls.Params)
        message = "unknown parameter" if first["type"] == "extra_forbidden" else message
        accepted = ", ".join(cls.Params.model_fields) or "none"
        raise StudyError(f"{where}: {message} (the {cls.name} {kind} takes: {accepted})") from None


# -- the defaults ---------------------------------------------------------------------------------


@register_sampler
class ScenarioSampler(Sampler):
    """The scenario's own initial and goal: given poses as they are, random ones drawn from the trial's seed
    (initial first), each checked in view."""

    name = "scenario"

    def __init__(self, params, scenario):
        super().__init__(params, scenario)
        self.camera = scenario.sensor_camera()
        self.target = build_target(scenario)

    def draw(self, trial: TrialRef) -> Draw:
        initial, goal = scenario_poses(self.scenario, self.camera, self.target, [trial.seed])
        return Draw(initial[0], goal[0])


@register_referee
class MetricsReferee(Referee):
    """The runner's metrics as they are."""

    name = "metrics"


def pose_field(pose: Pose, position_digits: int | None = None, quat_digits: int | None = None) -> dict:
    """A pose as a scenario file holds it (position, rotation quat_wxyz), rounded where digits are given."""
    position, quat = [float(v) for v in pose.d], [float(v) for v in matrix_to_quat(pose.R)]
    if position_digits is not None:
        position = [round(v, position_digits) for v in position]
    if quat_digits is not None:
        quat = [round(v, quat_digits) for v in quat]
    return {"position": position, "rotation": {"quat_wxyz": quat}}


def scenario_pose(pose: Pose, position_digits: int | None = None, quat_digits: int | None = None) -> Pose:
    """The pose as a scenario file holds it (:func:`pose_field`) and the loader reads it back: what a trial drawn
    into a scenario file runs. StudyError where no scenario holds it (a position beyond the positions' range)."""
    field = pose_field(pose, position_digits, quat_digits)
    try:
        return PoseSpec.model_validate(field).pose()
    except ValidationError as error:
        _, loc, message = validation_error_parts(error)
        raise StudyError(f"sampler: drew a pose no scenario holds, {'.'.join(map(str, loc))} {field['position']}: "
                         f"{message}; draw nearer poses (the sampler's distances)") from None


#: The arrow type of each Python type a column is declared as.
TYPES = {bool: "bool", int: "int64", float: "double", str: "string"}


def type_name(kind) -> str:
    """The arrow type name of a declared column type (bool, int, float or str; ``float | None`` as float: any cell may
    be None; or its annotation string); ValueError for another."""
    if isinstance(kind, str):
        kind = {"bool": bool, "int": int, "float": float, "str": str}.get(kind.split("|")[0].strip(), str)
    union = typing.get_origin(kind) in (typing.Union, types.UnionType)
    options = [arg for arg in typing.get_args(kind) if arg is not type(None)] if union else [kind]
    if len(options) != 1 or options[0] not in TYPES:
        raise ValueError(f"type {kind!r} is not a column type; accepted: bool, int, float, str (any of them | None)")
    return TYPES[options[0]]


def flat(value) -> Any:
    """A numpy scalar as the Python value a table cell holds."""
    return value.item() if hasattr(value, "item") else value
