"""Reference policies for :class:`~vsim.envs.servo_env.ServoEnv`, and their evaluation on fixed seeds.

:class:`ControllerPolicy` wraps any vsim controller: it is built from the env's goal
measurement and the scenario's estimate at each new episode, steps on the env's
measurement (``env.unwrapped.measurement``, or one rebuilt from the features
observation) and the camera twist, and its command becomes the env's normalised
action (:meth:`ServoEnv.action_from_command`). :class:`ModelPolicy` wraps a
stable-baselines3 model. :func:`evaluate` runs either on a list of seeds and
returns each episode's :class:`~vsim.run.metrics.RunMetrics` as a dict, so
classical and learned policies are scored on the same numbers.
"""
from __future__ import annotations

import math
from collections import Counter
from typing import Any, Callable, Iterable

import numpy as np

from vsim.controllers.base import Command, Controller, controller_class
from vsim.measurement import Measurement

SOURCES = ("measurement", "observation")


class ControllerPolicy:
    """A vsim controller as a policy: observation -> normalised action for one ServoEnv.

    Args:
        env: the env (a wrapper is fine; its ``unwrapped`` is used).
        controller: controller name; None takes the scenario's ``controller.type``.
        gains: gains changed from the scenario's when ``controller`` is its type (None: the scenario's as they
            are; e.g. the sphere env's safe set, which fits its camera, stays), else from the defaults.
        source: ``"measurement"`` steps on ``env.unwrapped.measurement`` (the sensor's full
            output, e.g. the sphere image or the pose); ``"observation"`` rebuilds the
            measurement, the goal and the twist from the features observation alone.
    """

    def __init__(self, env, controller: str | None = None, gains: dict | None = None, source: str = "measurement"):
        self.env = env.unwrapped
        spec = self.env.scenario.controller
        self.name = controller or spec.type
        self.gains = {**(spec.gains if self.name == spec.type else {}), **(gains or {})}
        if source not in SOURCES:
            raise ValueError(f"source: unknown value '{source}'; accepted: {', '.join(SOURCES)}")
        if source == "observation" and self.env.observation_mode == "image":
            raise ValueError("source: 'observation' needs the features observation (observation='features' or 'both')")
        self.source = source
        self.controller_cls = controller_class(self.name)
        self.controller: Controller | None = None
        self.last_command: Command | None = None
        self._episode = None

    def reset(self, observation=None) -> None:
        """Build the controller for the current episode's goal."""
        env = self.env
        goal = env.goal_measurement if self.source == "measurement" else self._from_observation(observation)[1]
        self.controller = self.controller_cls(goal, env.estimate, dict(self.gains))
        self.controller.check_camera(env.episodes.camera)
        self.controller.reset()
        self._episode = env.episode

    def __call__(self, observation) -> np.ndarray:
        if self._episode != self.env.episode:
            self.reset(observation)
        if self.source == "measurement":
            measurement, twist = self.env.measurement, self.env.camera_twist
        else:
            measurement, _, twist = self._from_observation(observation)
        command = self.controller.step(measurement, twist)
        self.last_command = command.speed_limited(self.env.scenario.controller.max_speed, self.env.target.rho)
        return self.env.action_from_command(self.last_command)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """stable-baselines3's policy signature: (action, state)."""
        return self(observation), state

    def _from_observation(self, observation) -> tuple[Measurement, Measurement, np.ndarray]:
        features = observation["features"] if isinstance(observation, dict) else observation
        return self.env.measurement_from_features(features)


class ModelPolicy:
    """A stable-baselines3 model (anything with ``predict(obs, deterministic=...)``) as a policy."""

    def __init__(self, model, deterministic: bool = True):
        self.model = model
        self.deterministic = deterministic

    def __call__(self, observation) -> np.ndarray:
        action, _ = self.model.predict(observation, deterministic=self.deterministic)
        return action


def run_episode(env, policy: Callable[[Any], np.ndarray], seed: int) -> dict:
    """One episode from ``reset(seed=seed)``: the last step's metrics, plus return and step count."""
    observation, _ = env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        observation, reward, terminated, truncated, info = env.step(policy(observation))
        total += reward
        steps += 1
        if terminated or truncated:
            return {"seed": int(seed), "return": float(total), "env_steps": steps, **info["metrics"]}


def evaluate(env, policy: Callable[[Any], np.ndarray], seeds: Iterable[int]) -> list[dict]:
    """:func:`run_episode` on every seed (the same seeds give every policy the same initial and goal poses)."""
    return [run_episode(env, policy, seed) for seed in seeds]


def summarize(episodes: list[dict]) -> dict:
    """Success rate, mean final errors, feature-loss rate, mean return and the count of each termination."""
    count = len(episodes)
    if count == 0:
        return {"episodes": 0}

    def mean(key: str) -> float:
        return float(np.mean([episode[key] for episode in episodes]))

    times = [e["time_to_converge_s"] for e in episodes if e["time_to_converge_s"] is not None]
    return {
        "episodes": count,
        "success_rate": sum(bool(e["converged"]) for e in episodes) / count,
        "mean_final_position_error_m": mean("final_position_error_m"),
        "mean_final_rotation_error_deg": mean("final_rotation_error_deg"),
        "feature_loss_rate": sum(bool(e["features_lost"]) for e in episodes) / count,
        "mean_time_to_converge_s": float(np.mean(times)) if times else math.nan,
        "mean_return": mean("return"),
        "terminations": dict(Counter(e["termination"] for e in episodes)),
    }
