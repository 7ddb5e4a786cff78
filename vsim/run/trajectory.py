"""What a run records at each control step, for N worlds at once, and each world's trajectory after it.

:class:`Recorder` keeps one :class:`StepRecord` per control step, holding the rows of the worlds
still running; :meth:`Recorder.trajectories` turns them into one :class:`Trajectory` per world,
its fields stacked over that world's steps. :class:`EpisodeLog` does the same for worlds whose
episodes start and end on their own (the envs), keeping each world's columns as it goes.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import NamedTuple

import numpy as np

from vsim.controllers.base import Command
from vsim.measurement import Measurement


class StepRecord(NamedTuple):
    """One control step of the running worlds (rows)."""

    worlds: np.ndarray  # (n,)
    time: np.ndarray  # (n,)
    target_in_camera: np.ndarray  # (n, 4, 4) true poses
    camera_in_world: np.ndarray  # (n, 4, 4)
    twist: np.ndarray  # (n, 6) camera body twist (v, w)
    command: np.ndarray  # (n, 6) as the controller gave it
    valid: np.ndarray  # (n,) whether the controller could act
    measured_pixels: np.ndarray  # (n, P, 2), NaN where missing
    measured_time: np.ndarray  # (n,) when the frame the controller was handed was taken (earlier: a held or late frame)
    true_pixels: np.ndarray  # (n, P, 2) exact projection, NaN behind the camera
    visible: np.ndarray  # (n, P) truly visible
    in_image: np.ndarray  # (n, P)
    unoccluded: np.ndarray  # (n, P)
    depth: np.ndarray  # (n, P) feature depths
    info: dict  # controller internals, (n,) per key

    @classmethod
    def of(cls, truth, measurement: Measurement, command: Command) -> "StepRecord":
        view = truth.view
        return cls(
            truth.worlds, truth.time, truth.target_in_camera.matrix(), truth.camera_in_world.matrix(), truth.twist,
            np.asarray(command.value, dtype=float), command.valid, measurement.pixels, measurement.time, view.pixels,
            view.visible, view.in_image, view.unoccluded, view.depth, command.info,
        )

    def row(self, world: int) -> "StepRecord":
        """This step's record of one world (rows of one), e.g. for a video of world 0."""
        return self.select(np.flatnonzero(self.worlds == world))

    def select(self, rows) -> "StepRecord":
        return StepRecord(*(value[rows] for value in self[:-1]), {k: v[rows] for k, v in self.info.items()})


@dataclass
class Trajectory:
    """One world's run: every StepRecord field stacked over its control steps (first axis: the step)."""

    time: np.ndarray
    target_in_camera: np.ndarray
    camera_in_world: np.ndarray
    twist: np.ndarray
    command: np.ndarray
    valid: np.ndarray
    measured_pixels: np.ndarray
    measured_time: np.ndarray
    true_pixels: np.ndarray
    visible: np.ndarray
    in_image: np.ndarray
    unoccluded: np.ndarray
    depth: np.ndarray
    info: dict = field(default_factory=dict)  # one (steps,) array per key
    command_kind: str = "twist"

    def __len__(self) -> int:
        return len(self.time)

    def arrays(self) -> dict[str, np.ndarray]:
        """The fields by name, the info keys as ``info_<key>``."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("info", "command_kind")}
        out.update({f"info_{key}": value for key, value in self.info.items()})
        return out


class Recorder:
    """The StepRecords of a run of N worlds, every JOIN_EVERY of them joined into one record of all their rows (in
    step order): a record's arrays cost about 3 kB of Python objects a step for one world, against the 0.5 kB of
    numbers they hold (1.3 GB for an hour's run at 100 Hz)."""

    JOIN_EVERY = 1024

    def __init__(self, count: int, command_kind: str):
        self.count = count
        self.command_kind = command_kind
        self.steps: list[StepRecord] = []
        self._unjoined = 0  # the last records, each one step's

    def append(self, step: StepRecord) -> None:
        self.steps.append(step)
        self._unjoined += 1
        if self._unjoined == self.JOIN_EVERY:
            self.steps[-self._unjoined :] = [_joined(self.steps[-self._unjoined :])]
            self._unjoined = 0

    def trajectories(self) -> list[Trajectory]:
        """Each world's Trajectory, in world order: the records joined into one in place first, so that their parts
        are freed before the rows are put in world order (two copies of the run's data at the peak, not three)."""
        if len(self.steps) > 1:
            self.steps, self._unjoined = [_joined(self.steps)], 0
        return _trajectories(self.steps[0], self.count, self.command_kind)


class EpisodeLog:
    """The StepRecords of N worlds whose episodes start on their own (the envs), kept as each world's columns:
    every field as (world, step of its episode, ...), grown as episodes get longer, so a world's episode is
    a slice of them (no search through the steps when it ends). A step may hold some of the worlds."""

    def __init__(self, count: int, command_kind: str):
        self.count = count
        self.command_kind = command_kind
        self.length = np.zeros(count, dtype=np.int64)  # steps of each world's current episode
        self.columns: dict[str, np.ndarray] = {}
        self.info: dict[str, np.ndarray] = {}

    def begin(self, worlds: np.ndarray) -> None:
        """Episodes of ``worlds`` start with the next step."""
        self.length[worlds] = 0

    def append(self, step: StepRecord) -> None:
        worlds = step.worlds
        at = self.length[worlds]
        capacity = next(iter(self.columns.values())).shape[1] if self.columns else 0
        if len(at) and at.max() >= capacity:
            self._grow(step, max(64, 2 * capacity))
        for name, column in self.columns.items():
            column[worlds, at] = getattr(step, name)
        for key, value in step.info.items():
            if key not in self.info:
                self.info[key] = np.full(self.columns["time"].shape[:2], np.nan)
            self.info[key][worlds, at] = value
        self.length[worlds] = at + 1

    def trajectory(self, world: int) -> Trajectory:
        """World ``world``'s current episode so far (copies: the log goes on)."""
        steps = int(self.length[world])
        return Trajectory(
            **{name: column[world, :steps].copy() for name, column in self.columns.items()},
            info={key: column[world, :steps].copy() for key, column in self.info.items()},
            command_kind=self.command_kind,
        )

    def _grow(self, step: StepRecord, capacity: int) -> None:
        """Room for ``capacity`` steps per world (the fields' shapes from ``step``)."""
        for name in StepRecord._fields:
            if name in ("worlds", "info"):
                continue
            value = getattr(step, name)
            grown = np.zeros((self.count, capacity) + value.shape[1:], dtype=value.dtype)
            if name in self.columns:
                grown[:, : self.columns[name].shape[1]] = self.columns[name]
            self.columns[name] = grown
        for key, column in self.info.items():
            grown = np.full((self.count, capacity), np.nan)
            grown[:, : column.shape[1]] = column
            self.info[key] = grown


def _trajectories(rows: StepRecord, count: int, command_kind: str) -> list[Trajectory]:
    """The Trajectory of each of ``count`` worlds from the rows of its StepRecords in step order (one record), in
    which each world takes part from the first step until its run ends (worlds stop; none starts late). Each
    field's recorded rows are put in world order once (stable: each world's in step order), as many rows as were
    recorded; a trajectory is a slice of that (a (steps x worlds) layout cost memory for every world at every
    step, ended or not; so a trajectory kept alone keeps its batch's block: copy its arrays to keep them alone)."""
    order = np.argsort(rows.worlds, kind="stable")
    bounds = np.concatenate([[0], np.cumsum(np.bincount(rows.worlds, minlength=count))])
    columns = {name: getattr(rows, name)[order] for name in StepRecord._fields if name not in ("worlds", "info")}
    info = {key: column[order] for key, column in rows.info.items()}
    return [
        Trajectory(
            **{name: column[bounds[world] : bounds[world + 1]] for name, column in columns.items()},
            info={key: column[bounds[world] : bounds[world + 1]] for key, column in info.items()},
            command_kind=command_kind,
        )
        for world in range(count)
    ]


def _joined(steps: list[StepRecord]) -> StepRecord:
    """One record of the rows of ``steps`` in their order (an info key some lack NaN there)."""
    keys = list(dict.fromkeys(key for step in steps for key in step.info))
    return StepRecord(
        *(np.concatenate([getattr(step, name) for step in steps]) for name in StepRecord._fields[:-1]),
        {key: np.concatenate([_info_column(step, key) for step in steps]) for key in keys},
    )


def _info_column(step: StepRecord, key: str) -> np.ndarray:
    value = step.info.get(key)
    return np.full(len(step.worlds), np.nan) if value is None else np.asarray(value, dtype=float)
