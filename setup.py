"""The build step pyproject.toml cannot declare: the top-level data folders (scenarios/, assets/) copied into
the wheel's package as vsim/_data/<folder>, subfolders included, where vsim.resources finds them.

An editable install copies nothing: vsim.resources finds the checkout's folders in place.
"""
import runpy
import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
DATA_FOLDERS = runpy.run_path(str(ROOT / "vsim" / "resources.py"))["DATA_FOLDERS"]  # the one list of them


class BuildWithData(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return
        for folder in DATA_FOLDERS:
            source = ROOT / folder
            if source.is_dir():
                target = Path(self.build_lib) / "vsim" / "_data" / folder
                shutil.copytree(source, target, dirs_exist_ok=True, ignore=shutil.ignore_patterns(".*", "__pycache__"))


setup(cmdclass={"build_py": BuildWithData})
