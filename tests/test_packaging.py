"""The wheel carries scenarios/ and assets/ as package data: built (sdist, then the wheel from it, as
``python -m build`` does, with the build-system's requirements from the test extra instead of a fresh
isolated environment for each step: 3 s instead of 11; the README's install builds vsim in an isolated
one), installed without --editable into a fresh virtual environment and run from another folder,
``vsim list`` and a bundled scenario work; vsim.resources finds the files in a checkout and in an
installed wheel alike."""
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from vsim import resources

ROOT = Path(__file__).resolve().parent.parent
SOURCES = ("vsim", "scenarios", "assets", "pyproject.toml", "setup.py", "MANIFEST.in", "README.md")


def run(command, cwd, timeout=600) -> str:
    env = {key: value for key, value in os.environ.items() if key not in ("PYTHONPATH", "VIRTUAL_ENV")}
    done = subprocess.run([str(word) for word in command], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, f"{command}\n{done.stdout}\n{done.stderr}"
    return done.stdout


def build_and_install(base: Path) -> tuple[Path, Path, Path]:
    """(venv, site-packages, wheel) of the project built from a copy of the checkout (with a stand-in assets/
    folder: MJCF and a texture in a subfolder) and installed into a fresh venv."""
    source = base / "source"
    source.mkdir()
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, source / name, ignore=shutil.ignore_patterns("__pycache__", "_data"))
        elif (ROOT / name).exists():
            shutil.copy2(ROOT / name, source / name)
    (source / "assets" / "textures").mkdir(parents=True, exist_ok=True)
    (source / "assets" / "stand_in_scene.xml").write_text("<mujoco/>\n")
    (source / "assets" / "textures" / "stand_in.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    run([sys.executable, "-m", "build", "--no-isolation", "--outdir", base / "dist", source], cwd=base)
    (wheel,) = (base / "dist").glob("vsim-*.whl")
    venv = base / "venv"
    run([sys.executable, "-m", "venv", "--without-pip", venv], cwd=base)
    site = Path(run([venv / "bin" / "python", "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], cwd=base).strip())
    # the dependencies (mujoco, numpy, ...) come from this test environment, not from the index; vsim itself does not:
    # a path a .pth file adds is not a site directory, so this environment's editable install of vsim stays out
    paths = dict.fromkeys([sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]])
    (site / "_test_environment.pth").write_text("\n".join(paths) + "\n")
    run([sys.executable, "-m", "pip", "--python", venv / "bin" / "python", "install", "--no-deps", "--no-index", "-q", wheel], cwd=base)
    return venv, site, wheel


@pytest.mark.slow
def test_an_installed_wheel_lists_and_runs_bundled_scenarios_from_another_folder(tmp_path):
    """One test, so the wheel is built once."""
    venv, site, wheel = build_and_install(tmp_path)
    names = set(zipfile.ZipFile(wheel).namelist())
    scenarios = {f"vsim/_data/scenarios/{path.relative_to(ROOT / 'scenarios').as_posix()}" for path in (ROOT / "scenarios").rglob("*.yaml")}
    assert scenarios and scenarios <= names
    assert {"vsim/_data/assets/stand_in_scene.xml", "vsim/_data/assets/textures/stand_in.png"} <= names
    assets = {f"vsim/_data/assets/{path.relative_to(ROOT / 'assets').as_posix()}" for path in (ROOT / "assets").rglob("*")
              if path.is_file() and not path.name.startswith(".")}
    assert assets <= names, sorted(assets - names)  # every MJCF scene and texture of the checkout

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    where = run([venv / "bin" / "python", "-c", "import vsim, vsim.resources as r; print(vsim.__file__); print(r.scenarios_dir()); "
                 "print(r.asset_path('textures/stand_in.png'))"], cwd=elsewhere).split()
    assert all(Path(path).is_relative_to(site / "vsim") for path in where), where
    from vsim import __version__

    assert run([venv / "bin" / "vsim", "--version"], cwd=elsewhere) == f"vsim {__version__}\n"
    listing = run([venv / "bin" / "vsim", "list"], cwd=elsewhere)
    for path in (ROOT / "scenarios").rglob("*.yaml"):
        assert f"scenarios/{path.relative_to(ROOT / 'scenarios').as_posix()}" in listing
    run([venv / "bin" / "vsim", "run", "quickstart", "--metrics", "m.json", "--quiet"], cwd=elsewhere)
    assert json.loads((elsewhere / "m.json").read_text())["termination"] == "converged"
    assert sorted(os.listdir(elsewhere)) == ["m.json"]


def test_resources_prefer_the_installed_copy_and_fall_back_to_the_checkout(tmp_path, monkeypatch):
    assert resources.scenarios_dir() == ROOT / "scenarios" and resources.assets_dir() == ROOT / "assets"
    monkeypatch.setattr(resources, "WHEEL_DATA", tmp_path)
    (tmp_path / "scenarios" / "sub").mkdir(parents=True)
    (tmp_path / "scenarios" / "sub" / "mine.yaml").write_text("name: mine\n")
    (tmp_path / "assets").mkdir()
    (tmp_path / "assets" / "scene.xml").write_text("<mujoco/>\n")
    assert resources.scenarios_dir() == tmp_path / "scenarios"
    assert resources.bundled_scenarios() == [tmp_path / "scenarios" / "sub" / "mine.yaml"]
    assert resources.scenario_name(resources.bundled_scenarios()[0]) == "scenarios/sub/mine.yaml"
    assert resources.asset_path("scene.xml") == tmp_path / "assets" / "scene.xml"
    with pytest.raises(FileNotFoundError, match="no bundled asset 'missing.xml'"):
        resources.asset_path("missing.xml")
    with pytest.raises(ValueError, match="unknown folder"):
        resources.data_dir("models")


@pytest.mark.parametrize("name", ["quickstart", "quickstart.yaml", "scenarios/quickstart.yaml", "./scenarios/quickstart"])
def test_a_bundled_scenario_by_its_names(name):
    assert resources.bundled_scenario(name) == ROOT / "scenarios" / "quickstart.yaml"


@pytest.mark.parametrize("name", ["", "missing", "../pyproject.toml", "/etc/passwd", "x" * 300])
def test_names_that_are_no_bundled_scenario(name):
    assert resources.bundled_scenario(name) is None


@pytest.mark.parametrize("order, warned", [("import mujoco, vsim", True), ("import vsim, mujoco", False)])
def test_mujoco_imported_first_without_a_gl_back_end_is_named(order, warned):
    """MuJoCo picks its OpenGL back end when imported: imported before vsim with MUJOCO_GL unset it picks GLFW,
    and vsim's rendering later failed with 'an OpenGL platform library has not been loaded'; now the import
    says why and what to do."""
    env = {key: value for key, value in os.environ.items() if key != "MUJOCO_GL"}
    done = subprocess.run([sys.executable, "-c", order], env=env, capture_output=True, text=True, check=True)
    assert ("import vsim before mujoco" in done.stderr) == warned, done.stderr
