"""The native vector env as a stable-baselines3 ``VecEnv`` (the ``rl`` extra).

stable-baselines3 steps its own ``VecEnv`` API (``step_async`` / ``step_wait``, a list of info
dicts, the last observation of an ended episode in ``info["terminal_observation"]``), not
Gymnasium's ``VectorEnv``. :class:`VectorEnvAdapter` turns a
:class:`~vsim.envs.vector_env.ServoVectorEnv` made with ``autoreset_mode=SAME_STEP`` (the
autoreset SB3 expects) into one, so SB3 trains on the batched env directly: the N envs
are one batch of worlds, in one process. Each env's info holds what SB3 reads: ``is_success``
and ``TimeLimit.truncated`` on an episode's last step, with ``terminal_observation``. SB3's per-env reset
options (``set_options``: a dict for every env, or one per env) reach the vector env's reset stacked over the
envs: every env's dict names the same keys, ``initial`` and ``goal`` one pose each (a 4x4 matrix or a Pose; None,
for every env, to draw it).
``render()`` and SB3's video recorder take each env's frame from the vector env's ``rgb_array`` render.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from vsim.math.se3 import Pose


class VectorEnvAdapter(VecEnv):
    """A Gymnasium vector env with SAME_STEP autoreset as an SB3 VecEnv."""

    def __init__(self, env):
        if env.metadata.get("autoreset_mode") is not AutoresetMode.SAME_STEP:
            raise ValueError("VectorEnvAdapter: make the vector env with autoreset_mode=AutoresetMode.SAME_STEP")
        self.env = env
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self):
        seeds = None if all(seed is None for seed in self._seeds) else self._seeds
        options = self._stacked_options()
        self._reset_seeds()
        self._reset_options()
        observations, _ = self.env.reset(seed=seeds, options=options)
        return observations

    def _stacked_options(self) -> dict | None:
        """The envs' reset options as the vector env's: each key's values stacked over the envs."""
        keys = {frozenset(options) for options in self._options}
        if keys == {frozenset()}:
            return None
        if len(keys) > 1:
            raise ValueError("VectorEnvAdapter.set_options: give every env the same keys (the vector env resets them together)")
        stacked = {}
        for key in self._options[0]:
            values = [options[key] for options in self._options]
            if all(value is None for value in values):
                continue  # None: drawn, as the single env takes it
            if any(value is None for value in values):
                raise ValueError(f"VectorEnvAdapter.set_options: '{key}' given for some envs and None for others; "
                                 "give it for every env or for none")
            stacked[key] = np.stack([value.matrix() if isinstance(value, Pose) else np.asarray(value, dtype=float) for value in values])
        return stacked or None

    def get_images(self) -> list[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            return [None] * self.num_envs
        return list(self.env.render())

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        observations, rewards, terminated, truncated, info = self.env.step(self._actions)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if dones.any():
            final_obs, final_info = info["final_obs"], info["final_info"]
            for world in np.flatnonzero(dones).tolist():
                infos[world] = {
                    "terminal_observation": final_obs[world],
                    "TimeLimit.truncated": bool(truncated[world] and not terminated[world]),
                    "is_success": bool(final_info["is_success"][world]),
                }
        return observations, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.env, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        method = getattr(self.env, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
