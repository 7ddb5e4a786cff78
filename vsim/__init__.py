"""vsim: visual servoing with a rendered camera in MuJoCo.

Importing any part of vsim imports this file first, so this is the one place that
chooses the OpenGL back end: ``MUJOCO_GL=egl`` unless the user already set it.
It must happen before ``mujoco`` is imported anywhere.
"""
import os

os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
