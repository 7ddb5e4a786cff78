"""A study's folder: the trial table as a Parquet dataset, written batch by batch, and what made it.

::

    DIR/study.json          what the results were made with (identity), the trials' keys, columns, report
    DIR/trials.parquet/     one part file per finished batch: ``pandas.read_parquet("DIR/trials.parquet")``
    DIR/summary.json        the summary table of the last run
    DIR/events.jsonl        what happened on the way (workers lost, records set aside, interruptions)
    DIR/rejected/           files of the dataset that were not this study's records, set aside on resume
    DIR/.lock               held by the sweep writing to the folder (:func:`held_alone`), so a second is refused

Every file is written to a temporary name and renamed into place, so an interruption leaves either the
whole part or none of it. :func:`load_rows` reads the dataset back, trusting nothing: a file that is not
Parquet, holds other columns or other types, or a row without a key, a status or (finished) a
termination, is set aside (``repair``) or skipped, and its trials run again.
"""
from __future__ import annotations

import json
import math
import numbers
import os
import re
import stat
import shutil
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vsim.run.atomic import atomic_output, is_temporary, write_text
from vsim.study.spec import StudyError, yaml_text

try:
    import fcntl
except ImportError:  # pragma: no cover - not a POSIX system: no lock
    fcntl = None

DATASET = "trials.parquet"
MANIFEST = "study.json"
SUMMARY = "summary.json"
EVENTS = "events.jsonl"
REJECTED = "rejected"
SUPERSEDED = "superseded"
LOCK = ".lock"
FORMAT = "vsim-study/1"
#: The fields of study.json that reading a folder needs, and their JSON kinds.
MANIFEST_FIELDS = {"study": str, "identity": dict, "keys": list, "columns": dict, "report": dict}
PART = re.compile(r"part-(\d+)\.parquet")
ARROW = {"bool": pa.bool_(), "int64": pa.int64(), "double": pa.float64(), "string": pa.string()}


def schema(columns: dict[str, str]) -> pa.Schema:
    return pa.schema([pa.field(name, ARROW[kind]) for name, kind in columns.items()])


def cell(value, kind: str):
    """``value`` as a cell of a column of arrow type ``kind`` (None: null); ValueError where the column cannot hold
    it as it is (a cast would change it: NaN or 2.7 as an int64, "no" or 1 as a bool, True as a number)."""
    if value is None:
        return None
    if kind == "string":
        return value if isinstance(value, str) else yaml_text(value)
    if isinstance(value, (bool, np.bool_)):
        if kind == "bool":
            return bool(value)
        raise ValueError(f"{value!r} is true or false, not a number")
    if kind == "bool":
        raise ValueError(f"{value!r} is not true or false")
    if not isinstance(value, numbers.Real):
        raise ValueError(f"{value!r} is not a number")
    if kind == "double":
        return float(value)
    if not isinstance(value, numbers.Integral) and not (math.isfinite(value) and float(value).is_integer()):
        raise ValueError(f"{value!r} is not a whole number")
    if not -(2**63) <= int(value) < 2**63:
        raise ValueError(f"{value!r} is beyond a 64-bit integer")
    return int(value)


def to_table(rows: list[dict], columns: dict[str, str]) -> pa.Table:
    """Rows as a table of exactly ``columns`` (a missing value is null, values cast to the column's type)."""
    data = {name: [cell(row.get(name), kind) for row in rows] for name, kind in columns.items()}
    return pa.table(data, schema=schema(columns))


def _parts(dataset: Path) -> list[Path]:
    return sorted(path for path in dataset.iterdir() if PART.fullmatch(path.name)) if dataset.is_dir() else []


class Writer:
    """Appends finished rows to the dataset, one part file per call (atomically)."""

    def __init__(self, out: Path, columns: dict[str, str]):
        self.dataset = Path(out) / DATASET
        self.dataset.mkdir(parents=True, exist_ok=True)
        self.columns = columns
        numbers = [int(PART.fullmatch(path.name).group(1)) for path in _parts(self.dataset)]
        self.next = max(numbers, default=0) + 1

    def write(self, rows: list[dict]) -> Path:
        path = self.dataset / f"part-{self.next:06d}.parquet"
        _write_part(path, rows, self.columns)
        self.next += 1
        return path


def _write_part(path: Path, rows: list[dict], columns: dict[str, str]) -> None:
    """A part file written atomically (:func:`vsim.run.atomic.atomic_output`; :func:`load_rows` clears the
    temporary an interruption leaves)."""
    with atomic_output(path) as temporary:
        pq.write_table(to_table(rows, columns), temporary)


def _legacy_temporary(path: Path) -> bool:
    """``.NAME.tmp``: the name the parts were written under before they went through atomic_output."""
    return path.name.startswith(".") and path.name.endswith(".tmp")


def well_formed(row: dict) -> bool:
    """A record of a trial: a key, a status, and for a finished trial its termination."""
    if not isinstance(row.get("key"), str) or not row["key"] or row.get("status") not in ("ok", "error"):
        return False
    return row["status"] != "ok" or isinstance(row.get("termination"), str)


def load_rows(
    out: Path, columns: dict[str, str], repair: bool = False, with_errors: bool = False,
) -> tuple[dict[str, dict], list[str]]:
    """The finished rows of the folder's dataset by key, and a line per problem met. With ``repair``, files that
    are not this study's records move to DIR/rejected/, and rows that are not finished records (errors,
    malformed rows, repeats) are dropped from their part files (rewritten atomically; a copy of the file as it was
    goes to DIR/rejected/ where a row was malformed): their trials run again (a repeat's trial has its record).
    With ``with_errors`` (a report's view), the record of a trial that could not run is kept too (status
    ``error``) where the trial has no finished record."""
    dataset = Path(out) / DATASET
    if not dataset.is_dir():
        return {}, []
    expected = schema(columns)
    rows: dict[str, dict] = {}
    failed: dict[str, dict] = {}
    problems: list[str] = []
    for path in sorted(dataset.iterdir()):
        if is_temporary(path) or _legacy_temporary(path):  # an atomic write an interruption cut short
            if repair:
                path.unlink(missing_ok=True)
            continue
        why = _foreign(path, expected)
        if why is not None:
            problems.append(f"{path.name}: {why}")
            if repair:
                _set_aside(out, path)
            continue
        table = pq.read_table(path)
        widened = any(table.schema.field(field.name).type != field.type for field in expected)
        kept, errors, repeats, malformed = [], 0, 0, 0
        for row in table.to_pylist():
            if not well_formed(row):
                malformed += 1
            elif row["status"] == "ok" and row["key"] not in rows:
                rows[row["key"]] = row
                kept.append(row)
            elif row["status"] == "ok":
                repeats += 1
            elif with_errors:
                failed.setdefault(row["key"], row)
            else:
                errors += 1
        dropped = errors + repeats + malformed
        if widened and repair and not dropped:
            _write_part(path, kept, columns)  # the same rows, each whole-number column now real
        for count, what in ((errors, "trial(s) that could not run (run again)"),
                            (repeats, "repeated record(s) of trials the folder holds (dropped)"),
                            (malformed, "row(s) that are not trial records (their trials run again)")):
            if count:
                problems.append(f"{path.name}: {count} {what}")
        if dropped and repair:
            if malformed:  # what no row of the table keeps: the file as it was, in rejected/
                _set_aside(out, path, copy=True)
            if kept:
                _write_part(path, kept, columns)
            else:
                path.unlink()
    for key, row in failed.items():
        rows.setdefault(key, row)
    return rows, problems


def _foreign(path: Path, expected: pa.Schema) -> str | None:
    """Why ``path`` is not a part file of this study's table, or None."""
    if not path.is_file() or not PART.fullmatch(path.name):
        return "not a part file of the table (part-NNNNNN.parquet)"
    try:
        found = pq.read_schema(path)
    except Exception as error:  # noqa: BLE001  (any unreadable file is set aside)
        return f"not a Parquet file ({type(error).__name__})"
    if found.names != expected.names:
        missing = [name for name in expected.names if name not in found.names]
        extra = [name for name in found.names if name not in expected.names]
        return f"other columns (missing {', '.join(missing[:4]) or '-'}; extra {', '.join(extra[:4]) or '-'})"
    for field in expected:
        if found.field(field.name).type != field.type and not _widened(found.field(field.name).type, field.type):
            return f"column {field.name} is {found.field(field.name).type}, expected {field.type}"
    try:
        pq.read_metadata(path)
    except Exception as error:  # noqa: BLE001
        return f"unreadable ({type(error).__name__})"
    return None


def _widened(found: pa.DataType, expected: pa.DataType) -> bool:
    """A whole-number column that the study now reads as a real one (a grid axis of 1, 4 given a level 2.5): its
    part files are kept and rewritten with the real type, so that the table's files agree."""
    return pa.types.is_integer(found) and pa.types.is_floating(expected)


def _set_aside(out: Path, path: Path, copy: bool = False) -> None:
    rejected = Path(out) / REJECTED
    rejected.mkdir(exist_ok=True)
    target = rejected / f"{time.strftime('%Y%m%d-%H%M%S')}-{path.name}"
    if copy:
        shutil.copy2(path, target)
    else:
        shutil.move(str(path), target)


def read_manifest(out: Path) -> dict | None:
    """The folder's study.json, or None if it has none or it is not one (unreadable, other format, or without the
    fields a study writes in their kinds)."""
    path = Path(out) / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        return None
    whole = all(isinstance(manifest.get(name), kind) for name, kind in MANIFEST_FIELDS.items())
    return manifest if whole and all(isinstance(key, str) for key in manifest["keys"]) else None


def write_manifest(out: Path, manifest: dict) -> None:
    write_text(Path(out) / MANIFEST, json.dumps({"format": FORMAT, **manifest}, indent=1, default=str) + "\n")


def log_event(out: Path, kind: str, **details) -> None:
    with open(Path(out) / EVENTS, "a") as sink:
        sink.write(json.dumps({"time": time.strftime("%Y-%m-%dT%H:%M:%S"), "event": kind, **details}, default=str) + "\n")


@contextmanager
def held_alone(out: Path):
    """The study folder ``out`` held by this process while the block runs: an exclusive lock on out/.lock (the
    system's advisory lock, dropped when the process ends, however it ends). A second sweep on the folder is a
    StudyError: two writers each numbered their parts from the same last one and the later replaced the
    earlier's (both reported every trial finished; one's rows were lost)."""
    path = Path(out) / LOCK
    try:  # a new or regular file, never followed (a link), never waited on (a FIFO)
        descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK, 0o644)
    except OSError as error:
        raise StudyError(f"--out {out}: its {LOCK} cannot be opened ({error.strerror}); remove it") from None
    try:
        if not stat.S_ISREG(os.fstat(descriptor).st_mode):
            raise StudyError(f"--out {out}: its {LOCK} is not a regular file; remove it")
        if fcntl is not None:
            try:
                fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise StudyError(
                    f"--out {out}: another vsim sweep is writing to it; wait for it to end, or give another --out"
                ) from None
        yield
    finally:
        os.close(descriptor)


def being_written(out: Path) -> bool:
    """Whether a sweep holds the folder now (:func:`held_alone`'s lock; a folder without a lock file is not)."""
    if fcntl is None:  # pragma: no cover - not a POSIX system
        return False
    try:
        descriptor = os.open(Path(out) / LOCK, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError:
        return False
    try:
        fcntl.flock(descriptor, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(descriptor)


def set_aside_folder(out: Path) -> Path:
    """Move everything in ``out`` into out/superseded/N/ (the first free N); returns that folder."""
    root = Path(out) / SUPERSEDED
    root.mkdir(exist_ok=True)
    number = 1 + max((int(p.name) for p in root.iterdir() if p.name.isdigit()), default=0)
    target = root / str(number)
    target.mkdir()
    for path in Path(out).iterdir():
        if path.name not in (SUPERSEDED, LOCK):
            shutil.move(str(path), target / path.name)
    return target
