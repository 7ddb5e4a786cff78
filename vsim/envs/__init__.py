"""Gymnasium environments for visual servoing (``vsim/Servo*-v0``).

``import vsim`` registers them (vsim/__init__.py calls :func:`register_envs`, which is
idempotent), so ``import vsim; gym.make("vsim/ServoFace-v0")`` works; in a process
that has not imported vsim (a vector-env worker), ``gym.make("vsim.envs:vsim/ServoFace-v0")``
imports it first. Registering imports only Gymnasium's registry: the environment
module (and so MuJoCo) is imported when an environment is made. Every id has a native vector
env too: ``gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")`` steps the N
envs as one batch (:class:`vsim.envs.vector_env.ServoVectorEnv`).

=======================  ===============================================================
id                       scenario
=======================  ===============================================================
``vsim/ServoFace-v0``     four-point polyhedron face (scenarios/env_face.yaml)
``vsim/ServoSphere-v0``   marked sphere (scenarios/env_sphere.yaml)
``vsim/ServoPyramid-v0``  truncated pyramid, eight corners (scenarios/env_pyramid.yaml)
``vsim/Servo-v0``         any scenario: ``gym.make("vsim/Servo-v0", scenario="path.yaml")``
=======================  ===============================================================
"""
from __future__ import annotations

ENTRY_POINT = "vsim.envs.servo_env:ServoEnv"
VECTOR_ENTRY_POINT = "vsim.envs.vector_env:ServoVectorEnv"

#: id -> default keyword arguments of :class:`vsim.envs.servo_env.ServoEnv`.
ENV_IDS: dict[str, dict] = {
    "vsim/ServoFace-v0": {"target": "polyhedron_face"},
    "vsim/ServoSphere-v0": {"target": "marked_sphere"},
    "vsim/ServoPyramid-v0": {"target": "truncated_pyramid"},
    "vsim/Servo-v0": {},
}


def register_envs() -> None:
    """Register the ``vsim/Servo*-v0`` environments with Gymnasium (again: no effect)."""
    from gymnasium.envs.registration import register, registry

    for env_id, kwargs in ENV_IDS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=ENTRY_POINT, vector_entry_point=VECTOR_ENTRY_POINT, kwargs=dict(kwargs))


def __getattr__(name: str):
    """``ServoEnv``, ``DEFAULT_SCENARIOS``, ``ControllerPolicy``... on first use (they import MuJoCo)."""
    if name == "ServoEnv":
        from vsim.envs.servo_env import ServoEnv

        return ServoEnv
    if name == "DEFAULT_SCENARIOS":
        from vsim.envs.scenarios import DEFAULT_SCENARIOS

        return DEFAULT_SCENARIOS
    if name == "ServoVectorEnv":
        from vsim.envs.vector_env import ServoVectorEnv

        return ServoVectorEnv
    if name in ("ControllerPolicy", "ModelPolicy", "evaluate", "summarize"):
        from vsim.envs import policies

        return getattr(policies, name)
    raise AttributeError(f"module 'vsim.envs' has no attribute '{name}'")


register_envs()

__all__ = [
    "ENV_IDS", "register_envs", "ServoEnv", "ServoVectorEnv", "DEFAULT_SCENARIOS", "ControllerPolicy", "ModelPolicy", "evaluate", "summarize",
]
