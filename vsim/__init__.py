"""vsim: visual servoing with a rendered camera in MuJoCo.

Importing any part of vsim imports this file first, so this is the one place that
chooses the OpenGL back end: ``MUJOCO_GL=egl`` unless the user already set it.
It must happen before ``mujoco`` is imported anywhere.

It also registers the Gymnasium environments (``vsim/ServoFace-v0``, ...; see
:mod:`vsim.envs`), the way Gymnasium 1.x plugins do (Gymnasium 1.x no longer loads
``gymnasium.envs`` entry points): only Gymnasium's registry is imported here
(about 50 ms on top of numpy); MuJoCo and the env module load when an env is made.
"""
import os
import sys
import warnings

if "mujoco" in sys.modules and "MUJOCO_GL" not in os.environ:
    warnings.warn(
        "mujoco was imported before vsim with MUJOCO_GL unset, so MuJoCo chose its default OpenGL back end (GLFW, "
        "which needs a display) and vsim's offscreen rendering will fail; import vsim before mujoco, or set "
        "MUJOCO_GL=egl in the environment",
        RuntimeWarning,
        stacklevel=2,
    )
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"

from vsim.envs import register_envs  # noqa: E402  (after MUJOCO_GL is chosen)

register_envs()
