"""Where vsim's bundled files are: the scenarios (YAML) and the assets (MJCF scenes, textures).

In a source checkout (and an editable install) they are the top-level folders ``scenarios/`` and
``assets/`` beside the ``vsim`` package. A wheel carries copies of both inside the package, as
``vsim/_data/scenarios`` and ``vsim/_data/assets`` (setup.py's build step copies whatever the two
folders hold, subfolders included). Code finds a bundled file through :func:`asset_path` or
:func:`scenarios_dir`, never through a path relative to its own source file.
"""
from __future__ import annotations

import functools
import hashlib
import subprocess
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
#: The folders a wheel carries under vsim/_data/ (setup.py copies them; :func:`data_dir` finds them).
DATA_FOLDERS = ("scenarios", "assets")
WHEEL_DATA = PACKAGE / "_data"
SCENARIO_SUFFIX = ".yaml"


def data_dir(folder: str) -> Path:
    """The bundled folder ``folder`` (``scenarios`` or ``assets``): the installed copy in a wheel, else the
    checkout's top-level folder (which may not exist yet: callers that need a file check it)."""
    if folder not in DATA_FOLDERS:
        raise ValueError(f"data_dir: unknown folder '{folder}'; accepted: {', '.join(DATA_FOLDERS)}")
    installed = WHEEL_DATA / folder
    return installed if installed.is_dir() else PACKAGE.parent / folder


def scenarios_dir() -> Path:
    return data_dir("scenarios")


def assets_dir() -> Path:
    return data_dir("assets")


def asset_path(name: str | Path) -> Path:
    """The bundled asset ``name``, relative to ``assets/`` (e.g. ``"polyhedron_face.xml"`` or
    ``"textures/aruco_4x4_0.png"``); FileNotFoundError naming the folder searched when it is not there."""
    path = assets_dir() / name
    if not path.is_file():
        raise FileNotFoundError(f"no bundled asset '{name}' in {assets_dir()}")
    return path


def bundled_scenarios() -> list[Path]:
    """Every bundled scenario file, sorted by its name relative to ``scenarios/``."""
    root = scenarios_dir()
    return sorted(root.glob(f"**/*{SCENARIO_SUFFIX}"), key=lambda path: path.relative_to(root).as_posix())


def scenario_name(path: Path) -> str:
    """A bundled scenario's name as ``vsim list`` shows it: ``scenarios/<path relative to scenarios/>``."""
    return f"scenarios/{path.relative_to(scenarios_dir()).as_posix()}"


def bundled_scenario(name: str | Path) -> Path | None:
    """The bundled scenario called ``name`` (``quickstart``, ``quickstart.yaml``, ``scenarios/paper000/fig5_nf``,
    ...), or None when there is none by that name."""
    text = Path(name).as_posix().removeprefix("./").removeprefix("scenarios/")
    if not text or text.startswith("/") or ".." in Path(text).parts:
        return None
    if not text.endswith(SCENARIO_SUFFIX):
        text += SCENARIO_SUFFIX
    path = scenarios_dir() / text
    try:
        return path if path.is_file() else None
    except OSError:  # a name too long for the file system
        return None


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """vsim's version and, in a git checkout, its commit, with ``-dirty.<hash>`` where the package (``vsim/``) has
    uncommitted changes or new files: the hash is of those, so two different edits of a law are two versions, and
    an edit outside the package (a README, a test) is none. What a study folder records of the code that ran its
    trials (asked of git once a process)."""
    from vsim import __version__

    if not (PACKAGE.parent / ".git").exists():
        return __version__
    try:
        described = _git("describe", "--always", "--abbrev=12").decode().strip()
        changes = _uncommitted_hash()
    except (OSError, subprocess.SubprocessError):
        return __version__
    return f"{__version__}+{described}" + (f"-dirty.{changes}" if changes else "")


def _git(*arguments: str) -> bytes:
    return subprocess.run(
        ["git", "-C", str(PACKAGE.parent), *arguments], capture_output=True, timeout=10, check=True,
    ).stdout


def _uncommitted_hash() -> str | None:
    """8 hex digits of the package's changes against the commit and of its files git does not track; None where it
    has none."""
    changes = _git("diff", "HEAD", "--binary", "--", PACKAGE.name)
    untracked = [name for name in _git("ls-files", "--others", "--exclude-standard", "-z", "--", PACKAGE.name).split(b"\0") if name]
    if not changes and not untracked:
        return None
    digest = hashlib.sha256(changes)
    for name in sorted(untracked):
        digest.update(name + b"\0" + (PACKAGE.parent / name.decode()).read_bytes())
    return digest.hexdigest()[:8]
