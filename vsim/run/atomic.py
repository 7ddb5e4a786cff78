"""Outputs written atomically: to a temporary name beside the final one, renamed to it once complete.

A run killed part way (SIGKILL, a power cut) leaves at most a hidden temporary file
``.<stem>.<token>.tmp<suffix>`` beside the final name, never a partial or empty file under the final
name; a run that fails with an exception removes its temporary file. The temporary name keeps the
final suffix, since the writers (ffmpeg, matplotlib) choose the format by it.
"""
from __future__ import annotations

import json
import math
import os
import re
import secrets
import signal
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

_TOKEN_BYTES = 4


@contextmanager
def signals_deferred(signums: tuple[int, ...] = (signal.SIGINT,)):
    """Hold back the signals ``signums`` (Ctrl-C, SIGINT, by default) inside the block, so that what it writes is
    written whole; the first that came is re-raised to its previous handler at the block's end.

    A recording handler stands in for the block (Python runs signal handlers in
    the main thread, whichever thread the signal reached). Outside the main
    thread the block runs unprotected, and so does a signal under a handler set from C; an ignored
    signal (SIG_IGN: SIGINT in a shell's background job) stays ignored.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signum: signal.getsignal(signum) for signum in signums}
    held = {signum: handler for signum, handler in previous.items() if handler not in (None, signal.SIG_IGN)}
    caught: list[int] = []
    for signum in held:  # an ignored signal stays ignored: re-raised it would do nothing, and hide a later one
        signal.signal(signum, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        for signum, handler in held.items():
            signal.signal(signum, handler)
        if caught:
            signal.raise_signal(caught[0])


def temporary_path(final: str | Path) -> Path:
    """A fresh temporary path beside ``final``, with the same suffix."""
    final = Path(final)
    return final.with_name(f".{final.stem}.{secrets.token_hex(_TOKEN_BYTES)}.tmp{final.suffix}")


def is_temporary(path: str | Path) -> bool:
    """True for a name :func:`temporary_path` makes (``.<stem>.<token>.tmp<suffix>``): what an interrupted
    :func:`atomic_output` leaves behind."""
    return _TEMPORARY_NAME.fullmatch(Path(path).name) is not None


_TEMPORARY_NAME = re.compile(rf"\..+\.[0-9a-f]{{{2 * _TOKEN_BYTES}}}\.tmp(\.[^.]*)?")

#: The characters a temporary name adds to the final name (a final name must leave room for them).
TEMPORARY_NAME_EXTRA = len(temporary_path("x").name) - 1


@contextmanager
def atomic_output(final: str | Path) -> Iterator[Path]:
    """Yield a temporary path to write ``final``'s content to; when the block ends normally it replaces
    ``final`` (one rename), when it raises it is removed."""
    final = Path(final)
    temporary = temporary_path(final)
    try:
        yield temporary
        os.replace(temporary, final)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def save_figure(figure, path: str | Path, dpi: int) -> Path:
    """Save the matplotlib ``figure`` as the PNG ``path`` at ``dpi``, atomically (a killed run leaves no empty PNG
    under that name)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as temporary:
        figure.savefig(temporary, dpi=dpi, format="png")
    return path


def write_text(path: str | Path, text: str) -> Path:
    """``text`` as the file ``path``, atomically (its folder made if missing)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as temporary:
        temporary.write_text(text)
    return path


def json_text(value, indent: int | None = 2) -> str:
    """``value`` as strict JSON (RFC 8259, which has no Infinity or NaN: Python's json writes them, and JavaScript's
    JSON.parse refuses them): a float that is not finite is null; other values json cannot write are str()."""
    def finite(item):
        if isinstance(item, float) and not math.isfinite(item):
            return None
        if isinstance(item, dict):
            return {key: finite(entry) for key, entry in item.items()}
        if isinstance(item, (list, tuple)):
            return [finite(entry) for entry in item]
        return item

    return json.dumps(finite(value), indent=indent, allow_nan=False, default=str) + "\n"
