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

os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"

from vsim.envs import register_envs  # noqa: E402  (after MUJOCO_GL is chosen)

register_envs()
