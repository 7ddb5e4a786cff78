"""The native vector env: N servo envs stepped as one batch of worlds.

``gym.make_vec("vsim/ServoFace-v0", num_envs=N, vectorization_mode="vector_entry_point")`` (the
registered ids' ``vector_entry_point``) builds a :class:`ServoVectorEnv`: one
:class:`~vsim.envs.task.ServoTask` of N worlds (the single env's task, with N rows), so every env
step is one batched law of the sensor, one MuJoCo stepping of every world's camera body (or one MuJoCo
Warp step), one batched reward. It takes :class:`~vsim.envs.servo_env.ServoEnv`'s keyword arguments
and gives the numbers of N single envs reset with the same seeds:

* ``reset(seed=s)`` seeds env i with ``s + i`` (a list gives each its own; None draws fresh
  entropy), as :class:`gymnasium.vector.SyncVectorEnv` does; each env draws its poses (and its
  noise seed) from its own generator, as the single env does from ``np_random``;
* autoreset as Gymnasium 1.x specifies (``autoreset_mode``, :class:`gymnasium.vector.AutoresetMode`):
  ``NEXT_STEP`` (the default: the step after an episode ends resets that env, returning its first
  observation with reward 0 and no end), ``SAME_STEP`` (the ended env is reset within the step; its
  last observation and info are in ``info["final_obs"]`` and ``info["final_info"]``) or ``DISABLED``
  (``reset(options={"reset_mask": mask})`` resets some envs);
* ``info`` as Gymnasium's vector envs lay it out: one array per key with its ``_key`` mask of the
  envs that report it (the reward terms are missing from an env's first observation; ``termination``,
  ``is_success`` and ``metrics`` come on an episode's last step).
"""
from __future__ import annotations

import inspect
import time as wallclock

import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from vsim.envs.draws import EpisodeDraws
from vsim.envs.servo_env import (
    OPTION_KEYS, ServoEnv, build_task, checked_actions, checked_options, checked_pose, checked_seed, checked_size,
    checked_whole,
)
from vsim.envs.task import REWARD_INFO, STEP_INFO
from vsim.math.se3 import Pose
from vsim.run.termination import Termination

_ENV_ARGUMENTS = inspect.signature(ServoEnv.__init__)
_RENDERING = ("render_mode", "render_size")


class ServoVectorEnv(VectorEnv, EzPickle):
    """``num_envs`` servo envs as one batch (the module docstring says how it resets, seeds and reports).

    Args:
        num_envs: N, the number of envs (worlds).
        autoreset_mode: an :class:`~gymnasium.vector.AutoresetMode` (or its value); NEXT_STEP by default.
        render_mode: None or ``"rgb_array"`` (:meth:`render`: each env's overview and eye view, side by side).
        max_episode_steps: None, or a limit sooner than ``duration_s``'s (``gym.make_vec`` passes it on): an episode
            reaching it is truncated, its last info's ``termination`` ``time_limit``, as at ``duration_s``; the
            rewards are those of single envs under gym.make's TimeLimit (the loss penalty counts to ``duration_s``).
        **kwargs: :class:`~vsim.envs.servo_env.ServoEnv`'s keyword arguments (``scenario``, ``target``,
            ``observation``, ``action``, ``backend``, ...), with its defaults.
    """

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self, num_envs: int = 1, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        max_episode_steps: int | None = None, **kwargs,
    ):
        EzPickle.__init__(self, num_envs=num_envs, autoreset_mode=autoreset_mode, max_episode_steps=max_episode_steps, **kwargs)
        num_envs = checked_whole("num_envs", num_envs)
        try:
            arguments = _ENV_ARGUMENTS.bind_partial(**kwargs)
        except TypeError as error:
            raise TypeError(f"ServoVectorEnv: {error}") from None
        arguments.apply_defaults()
        arguments = dict(arguments.arguments)
        render_mode, render_size = (arguments.pop(key) for key in _RENDERING)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: unknown mode '{render_mode}'; accepted: rgb_array or None")
        self.render_mode = render_mode
        self.render_size = checked_size("render_size", render_size)
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        self.num_envs = num_envs
        self.task = build_task(self.num_envs, **arguments)
        episodes = self.task.episodes
        self.scenario = self.task.scenario
        self.dt = episodes.dt
        if max_episode_steps is not None:  # as gym.make's TimeLimit on a single env: the sooner of it and duration_s
            episodes.max_episode_steps = min(episodes.max_episode_steps, checked_whole("max_episode_steps", max_episode_steps))
        self.max_episode_steps = episodes.max_episode_steps
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode, "render_fps": 1.0 / self.dt}
        self.single_observation_space = self.task.observation_space()
        self.single_action_space = spaces.Box(-1.0, 1.0, (6,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._draws = EpisodeDraws(episodes, self.num_envs, noisy=self.scenario.sensing.noisy)
        self._observation = None
        self._pending = np.zeros(self.num_envs, dtype=bool)  # ended: reset by the next step (NEXT_STEP)
        self._ready = False
        self._wall = np.zeros(self.num_envs)

    # -- the Gymnasium vector API ----------------------------------------------------------------
    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        """Reset every env (``options["reset_mask"]``: those it marks); ``options`` may fix the ``initial`` and
        ``goal`` poses of the envs reset (a Pose (n,) or (n, 4, 4) matrices, n the envs reset)."""
        options = dict(checked_options(options, (*OPTION_KEYS, "reset_mask")))
        mask = options.pop("reset_mask", None)
        if mask is None:
            worlds = np.arange(self.num_envs)
        else:
            mask = np.asarray(mask)
            if mask.shape != (self.num_envs,) or mask.dtype != np.bool_ or not mask.any():
                raise ValueError(f"options['reset_mask']: expected a bool array of shape ({self.num_envs},) with a True")
            if not self._ready:
                raise RuntimeError("ServoVectorEnv.reset: reset every env once before a reset_mask")
            worlds = np.flatnonzero(mask)
        seeds = _seeds(seed, self.num_envs)
        if isinstance(seed, (int, np.integer)):
            super().reset(seed=int(seed))  # the base's np_random, as Gymnasium's vector envs seed it
        self._start(worlds, [seeds[i] for i in worlds.tolist()], options)
        step = self.task.observe(None if mask is None else worlds)
        self._store(worlds, step.observation)
        self._pending[worlds] = False
        self._ready = True
        infos: dict = {}
        every = np.zeros(self.num_envs, dtype=bool)
        every[worlds] = True
        for key in STEP_INFO:
            _put(infos, key, step.info[key], worlds, every, self.num_envs)
        return self._copy(), infos

    def step(self, actions):
        if not self._ready:
            raise RuntimeError("ServoVectorEnv.step: call reset() first")
        started = wallclock.perf_counter()
        actions = checked_actions(actions, (self.num_envs, 6), "ServoVectorEnv.step")
        resetting = self._pending.copy()
        if self.autoreset_mode is AutoresetMode.DISABLED and resetting.any():
            raise RuntimeError(
                f"ServoVectorEnv.step: envs {np.flatnonzero(resetting).tolist()} have ended; with autoreset_mode "
                "DISABLED reset them with reset(options={'reset_mask': mask})"
            )
        begin, move = np.flatnonzero(resetting), np.flatnonzero(~resetting)
        if len(begin):
            self._start(begin, [None] * len(begin), {})
        if len(move):
            self.task.actuate(move, actions[move])
        step = self.task.observe()
        self._wall[move] += wallclock.perf_counter() - started
        self._observation = step.observation
        ended = step.terminated | step.truncated
        infos = self._infos(step, ~resetting)
        self._episode_ends(infos, step, np.flatnonzero(ended))
        rewards, terminated, truncated = step.reward, step.terminated, step.truncated
        if self.autoreset_mode is AutoresetMode.SAME_STEP and ended.any():
            infos = self._reset_within(infos, np.flatnonzero(ended))
        else:
            self._pending = ended
        return self._copy(), rewards, terminated, truncated, infos

    def render(self) -> tuple[np.ndarray, ...] | None:
        """``rgb_array``: each env's overview and eye view side by side, (H, 2 W, 3) at ``render_size``."""
        if self.render_mode != "rgb_array":
            return None
        if not self._ready:
            raise RuntimeError("ServoVectorEnv.render: call reset() first")
        views = self.task.views_now()
        return tuple(
            np.concatenate([views.overview(world, self.render_size), views.eye(world, self.render_size)], axis=1)
            for world in range(self.num_envs)
        )

    def close_extras(self, **kwargs) -> None:
        self.task.close()

    # -- pieces ------------------------------------------------------------------------------------
    def _start(self, worlds: np.ndarray, seeds: list, options: dict) -> None:
        """New episodes in ``worlds``: each env's generator (re)seeded where its seed is given, its poses
        (unless ``options`` fix them) and its noise seed drawn from it, as the single env does
        (:class:`~vsim.envs.draws.EpisodeDraws` draws them ahead, for every env at once)."""
        fixed = {key: self._option_poses(options, key, len(worlds)) for key in OPTION_KEYS}
        rows = worlds.tolist()
        for world, seed in zip(rows, seeds):
            if seed is not None or not self._draws.seeded(world):
                self._draws.seed(world, seed)
        if fixed["initial"] is None and fixed["goal"] is None:
            initial, goal, noise_seeds = self._draws.take(rows)
        else:
            initial, goal, noise_seeds = self._draws.draw(rows, fixed["initial"], fixed["goal"])
        self.task.start(worlds, initial, goal, noise_seeds)
        self._wall[worlds] = 0.0

    def _option_poses(self, options: dict, which: str, count: int) -> Pose | None:
        """``options[which]``: ``count`` poses (a Pose (n,) or matrices (n, 4, 4)), each checked as the single env
        checks its one (:func:`~vsim.envs.servo_env.checked_pose`), or None."""
        value = options.get(which)
        if value is None:
            return None
        label = f"options['{which}']"
        try:
            matrices = value.matrix() if isinstance(value, Pose) else np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{label}: expected a Pose (n,) or (n, 4, 4) matrices, got {type(value).__name__}") from None
        if matrices.shape != (count, 4, 4):
            raise ValueError(f"{label}: expected {count} poses (one per env reset) as a Pose or (n, 4, 4) matrices, "
                             f"got shape {matrices.shape}")
        return Pose.stack(checked_pose(matrix, f"{label}[{row}]", self.task, which) for row, matrix in enumerate(matrices))

    def _infos(self, step, moved: np.ndarray) -> dict:
        """The step's info: every env's per-step values, the reward terms of the envs that moved."""
        infos: dict = {}
        every = np.ones(self.num_envs, dtype=bool)
        for key in STEP_INFO:
            infos[key], infos[f"_{key}"] = step.info[key], every.copy()
        for key in REWARD_INFO if moved.any() else ():
            infos[key], infos[f"_{key}"] = step.info[key], moved.copy()
        return infos

    def _episode_ends(self, infos: dict, step, ended: np.ndarray) -> None:
        """``termination``, ``is_success`` and ``metrics`` of the envs whose episodes ended."""
        for world in ended.tolist():
            code = Termination(int(step.termination[world])) if step.terminated[world] else Termination.TIME_LIMIT
            self._add_info(infos, self.task.episode_info(world, code, self._wall[world]), world)

    def _reset_within(self, infos: dict, ended: np.ndarray) -> dict:
        """SAME_STEP: the ended envs' last observation and info go to ``final_obs`` / ``final_info``; they are reset
        now, their first observation and info in the step's place."""
        out: dict = {}
        for world in ended.tolist():
            self._add_info(out, {"final_obs": _row(self._observation, world), "final_info": _info_row(infos, world)}, world)
        self._start(ended, [None] * len(ended), {})
        step = self.task.observe(ended)
        self._store(ended, step.observation)
        going = np.ones(self.num_envs, dtype=bool)
        going[ended] = False
        for key in STEP_INFO:
            _put(out, key, step.info[key], ended, np.ones(self.num_envs, dtype=bool), self.num_envs, base=infos[key])
        for key in REWARD_INFO if going.any() else ():
            out[key], out[f"_{key}"] = np.where(going, infos[key], 0.0), going
        return out

    def _store(self, worlds: np.ndarray, observation) -> None:
        if self._observation is None or len(worlds) == self.num_envs:
            self._observation = observation
        elif isinstance(observation, dict):
            for key, value in observation.items():
                self._observation[key][worlds] = value
        else:
            self._observation[worlds] = observation

    def _copy(self):
        if isinstance(self._observation, dict):
            return {key: value.copy() for key, value in self._observation.items()}
        return self._observation.copy()


def _autoreset_mode(mode) -> AutoresetMode:
    try:
        return AutoresetMode(mode)
    except ValueError:
        accepted = ", ".join(repr(member.value) for member in AutoresetMode)
        raise ValueError(f"autoreset_mode: unknown mode {mode!r}; accepted: an AutoresetMode or {accepted}") from None


def _seeds(seed, count: int) -> list:
    if seed is None:
        return [None] * count
    if isinstance(seed, (int, np.integer)):
        checked_seed(seed)
        return [checked_seed(int(seed) + i, f"seed (env {i}'s, seed + {i})") for i in range(count)]
    if not isinstance(seed, (list, tuple, np.ndarray)):
        raise ValueError(f"seed: expected None, an int or a list of num_envs={count} ints, got {type(seed).__name__}")
    seeds = list(seed)
    if len(seeds) != count:
        raise ValueError(f"seed: a list of seeds must have num_envs={count} entries, got {len(seeds)}")
    return [checked_seed(s, f"seed {i}") for i, s in enumerate(seeds)]


def _put(infos: dict, key: str, values: np.ndarray, worlds: np.ndarray, mask: np.ndarray, count: int, base=None) -> None:
    """``infos[key]`` with ``values`` (n,) at ``worlds``, zeros (or ``base``) elsewhere, and its mask."""
    out = np.zeros(count, dtype=values.dtype) if base is None else base.copy()
    out[worlds] = values
    infos[key], infos[f"_{key}"] = out, mask.copy()


def _row(observation, world: int):
    if isinstance(observation, dict):
        return {key: value[world].copy() for key, value in observation.items()}
    return observation[world].copy()


def _info_row(infos: dict, world: int) -> dict:
    """One env's info from a vector info (the keys its masks mark), as the single env gives it."""
    row = {}
    for key, value in infos.items():
        if key.startswith("_") or not infos[f"_{key}"][world]:
            continue
        item = _info_row(value, world) if isinstance(value, dict) else value[world]
        row[key] = item.item() if isinstance(item, np.generic) else item  # Python numbers, as the single env's
    return row
