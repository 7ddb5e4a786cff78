"""A run saved to disk (``vsim run --trajectory run.npz``) and read back (``vsim view run.npz``).

The file is one numpy ``.npz`` archive (no pickles): ``format`` (:data:`FORMAT`), ``scenario`` (the
scenario as YAML, overrides applied: it rebuilds the exact scene), ``seed``, ``command_kind``, every
:class:`~vsim.run.trajectory.Trajectory` array under its field's name and each controller-internal
series as ``info_<key>``. :func:`load_run` gives back the same scenario and trajectory, bit for bit.
It is written atomically (:mod:`vsim.run.atomic`). A file of the format before (``vsim-run-1``, without
``measured_time``) is read with each frame's time unknown (NaN).
"""
from __future__ import annotations

import os
import stat
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import yaml

from vsim.run.atomic import atomic_output
from vsim.run.scenario import (
    FILE_KINDS, MAX_SEED, Scenario, ScenarioError, checked_seeds, dump_scenario, parse_scenario, parse_yaml,
)
from vsim.run.runner import build_target
from vsim.run.trajectory import Trajectory

FORMAT = "vsim-run-2"
#: The arrays each earlier format lacks, read as NaN: vsim-run-1 did not record when each measured frame was taken.
_EARLIER_FORMATS = {"vsim-run-1": ("measured_time",)}
SUFFIX = ".npz"
_INFO = "info_"
_FIELDS = ("scenario", "seed", "command_kind")
_ARRAYS = tuple(f.name for f in fields(Trajectory) if f.name not in ("info", "command_kind"))


@dataclass
class SavedRun:
    scenario: Scenario
    seed: int
    trajectory: Trajectory


def save_run(path: str | Path, scenario: Scenario, seed: int, trajectory: Trajectory) -> Path:
    """Write one world's run to ``path`` (an ``.npz`` file), atomically; ScenarioError for a seed that is no seed."""
    path = Path(path)
    (seed,) = checked_seeds([seed])
    arrays = {
        "format": np.array(FORMAT), "scenario": np.array(dump_scenario(scenario)), "seed": np.array(str(seed)),
        "command_kind": np.array(trajectory.command_kind), **trajectory.arrays(),
    }
    with atomic_output(path) as temporary:
        with open(temporary, "wb") as stream:  # a file object: np.savez would append .npz to the temporary name
            np.savez_compressed(stream, **arrays)
    return path


def load_run(path: str | Path) -> SavedRun:
    """The run saved at ``path``; ScenarioError (one line) if it is not a file :func:`save_run` wrote. Opened
    without blocking, so a FIFO is refused, never waited on."""
    path = Path(path)
    stream = _open_regular(path)
    if not zipfile.is_zipfile(stream):  # np.load would read it as a pickle, and say so
        stream.close()
        raise _not_a_run(path, "not an .npz archive")
    stream.seek(0)
    try:
        with stream, np.load(stream, allow_pickle=False) as archive:
            stored = {key: archive[key] for key in archive.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        raise _not_a_run(path, str(error)) from None
    written_as = str(stored.get("format", ""))
    lacking = _EARLIER_FORMATS.get(written_as, ())
    if (written_as != FORMAT and not lacking) or any(
        name not in stored for name in (*_ARRAYS, *_FIELDS) if name not in lacking
    ):
        raise _not_a_run(path, f"not of format {FORMAT}")
    steps = stored["time"].shape[0] if stored["time"].ndim else -1
    stored.update({name: np.full(max(steps, 0), np.nan) for name in lacking})
    try:
        scenario = parse_scenario(parse_yaml(str(stored["scenario"])))
        features = build_target(scenario).num_features
    except yaml.YAMLError as error:
        raise _not_a_run(path, f"its scenario is not YAML: {error}") from None
    except ScenarioError as error:  # a scenario another vsim wrote (a field this one does not know), or none
        raise ScenarioError(f"{path}: its scenario is not one this vsim runs (written by another version?): {error}") from None
    shapes = {
        "time": (steps,), "camera_in_world": (steps, 4, 4), "target_in_camera": (steps, 4, 4), "twist": (steps, 6),
        "command": (steps, 6), "valid": (steps,), "measured_time": (steps,), "measured_pixels": (steps, features, 2),
        "true_pixels": (steps, features, 2), **{name: (steps, features) for name in ("visible", "in_image", "unoccluded", "depth")},
    }
    info = [key for key in stored if key.startswith(_INFO)]
    wrong = [name for name, shape in shapes.items() if stored[name].shape != shape]  # every array of a Trajectory
    wrong += [key for key in info if stored[key].shape[:1] != (steps,)]
    if wrong:
        raise _not_a_run(path, f"its arrays ({', '.join(wrong)}) are not shaped as a run of its scenario (a row a step, {features} features)")
    not_numbers = [name for name in (*shapes, *info) if stored[name].dtype.kind not in "biuf"]
    if not_numbers:
        raise _not_a_run(path, f"its arrays ({', '.join(not_numbers)}) do not hold numbers")
    if str(stored["command_kind"]) not in ("twist", "wrench"):
        raise _not_a_run(path, f"its command kind {str(stored['command_kind'])!r} is neither twist nor wrench")
    try:
        (seed,) = checked_seeds([int(str(stored["seed"]))])
    except ValueError:  # not a number, or a ScenarioError
        raise _not_a_run(path, f"its seed is not a seed (whole numbers from 0 to {MAX_SEED})") from None
    trajectory = Trajectory(
        **{name: stored[name] for name in _ARRAYS},
        info={key.removeprefix(_INFO): value for key, value in stored.items() if key.startswith(_INFO)},
        command_kind=str(stored["command_kind"]),
    )
    return SavedRun(scenario, seed, trajectory)


def _open_regular(path: Path):
    """``path`` opened for reading if it is a regular file (a symbolic link to one is followed); else ScenarioError."""
    try:
        descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as error:
        raise _not_a_run(path, f"cannot be opened: {error.strerror}") from None
    kind = stat.S_IFMT(os.fstat(descriptor).st_mode)
    if kind != stat.S_IFREG:
        os.close(descriptor)
        raise _not_a_run(path, f"it is {FILE_KINDS.get(kind, 'not a regular file')}")
    return os.fdopen(descriptor, "rb")


def _not_a_run(path: Path, reason: str) -> ScenarioError:
    reason = " ".join(reason.split())  # one line
    return ScenarioError(f"{path}: not a saved vsim run ({reason}); write one with vsim run --trajectory RUN.npz")
