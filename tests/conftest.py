# Import vsim before any test module imports mujoco: vsim chooses the GL back end (EGL).
import importlib.util
import sys
from pathlib import Path

import vsim  # noqa: F401  (chooses the GL back end first)

SCRIPTS = Path(__file__).resolve().parent.parent / "scripts"


def load_script(name: str):
    """scripts/<name>.py as a module, loaded once (registered first: its dataclasses look their module up)."""
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


def pytest_collection_modifyitems(items):
    """The slow tests first (a stable sort), so that pytest-xdist's workers share out the short ones last and
    finish together, rather than one worker starting a 13 s test as the other runs out of tests."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
