"""The envs' task over N worlds: observations, rewards, episode ends and info of :class:`Episodes`.

:class:`ServoTask` is what both Gymnasium front ends step: the single env
(:class:`vsim.envs.servo_env.ServoEnv`) is N = 1 of it, the vector env
(:class:`vsim.envs.vector_env.ServoVectorEnv`) N. An env step is :meth:`ServoTask.start` for
the worlds that begin an episode, :meth:`ServoTask.actuate` for the others, then one
:meth:`ServoTask.observe` of every world, which returns every world's observation, reward,
ends and per-step info as arrays (:class:`Step`). A world's numbers do not depend on the
worlds beside it, so the vector env of N equals N single envs with the same seeds.
"""
from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np
from gymnasium import spaces

from vsim.envs.episodes import Episodes, Observation
from vsim.envs.features import FeatureLayout
from vsim.envs.rewards import RewardWeights, feature_error, rewards, true_points
from vsim.envs.views import Views
from vsim.math.se3 import Pose
from vsim.math.sphere_map import apparent_radius
from vsim.run.metrics import RunMetrics, border_margins
from vsim.run.scenario import Scenario
from vsim.run.termination import FAILURES, Termination
from vsim.targets import MarkedSphere

OBSERVATIONS = ("features", "image", "both")
BACKENDS = ("cpu", "warp")
#: The terminations that end an episode (terminated); a time limit truncates it.
ENDING = (Termination.CONVERGED, *FAILURES)
TERMINAL = np.array([t in ENDING for t in Termination])
#: The per-step info keys (one value per world), then the reward terms (absent on an episode's first observation).
STEP_INFO = ("time_s", "position_error_m", "rotation_error_deg", "visible_features", "min_fov_margin_px")
REWARD_INFO = ("feature_error", "reward_error", "reward_action", "reward_bonus", "reward_penalty")


class Step(NamedTuple):
    """Every world after an env step (rows: worlds)."""

    observation: np.ndarray | dict  # (N, ...) features rows, images, or both
    reward: np.ndarray  # (N,) 0 where an episode began
    terminated: np.ndarray  # (N,) bool
    truncated: np.ndarray  # (N,) bool
    termination: np.ndarray  # (N,) Termination codes
    info: dict[str, np.ndarray]  # STEP_INFO and REWARD_INFO keys, (N,) each
    observed: Observation


class ServoTask:
    """Episodes of a scenario in N worlds with the envs' observation, reward and info.

    ``observation``: ``"features"`` | ``"image"`` | ``"both"``; ``action``: ``"wrench"`` | ``"twist"``
    with ``action_scale`` (6,) (a unit action's command); ``twist_scale`` (6,) scales the twist in the
    features; ``image_size`` (W, H) and ``goal_image`` the image observation; ``backend`` ``"cpu"`` or
    ``"warp"`` (:class:`Episodes`).
    """

    def __init__(
        self, scenario: Scenario, count: int, observation: str, action: str, action_scale: np.ndarray,
        twist_scale: np.ndarray, weights: RewardWeights, image_size: tuple[int, int], goal_image: bool,
        backend: str = "cpu",
    ):
        self.episodes = Episodes(scenario, count, action, action_scale, backend, images=observation != "features")
        self.scenario = scenario
        self.action = action
        self.backend = backend
        self.count = count
        self.observation_mode = observation
        self.weights = weights
        self.image_size = image_size
        self.goal_image = goal_image
        episodes = self.episodes
        self.camera, self.target = episodes.camera, episodes.target
        self.rho = self.target.rho if isinstance(self.target, MarkedSphere) else None
        self.layout = FeatureLayout(self.camera, self.target.num_features, self.rho is not None, twist_scale)
        self.goal_part = np.zeros((count, self.layout.goal_size))
        self.goal_points = np.zeros((count, self.target.num_features + (self.rho is not None), 2))
        self.goal_radius = np.ones(count)
        width, height = image_size
        self.goal_images = np.zeros((count, height, width, 3), dtype=np.uint8) if self.goal_image else None
        self.views: Views | None = None
        self.actions = np.zeros((count, 6))
        self.started = np.zeros(count, dtype=bool)  # began an episode since the last observation

    # -- spaces ----------------------------------------------------------------------------------
    def image_space(self) -> spaces.Box:
        width, height = self.image_size
        return spaces.Box(0, 255, (height, width, 6 if self.goal_image else 3), np.uint8)

    def observation_space(self) -> spaces.Space:
        """One world's observation space."""
        if self.observation_mode == "features":
            return self.layout.space()
        if self.observation_mode == "image":
            return self.image_space()
        return spaces.Dict({"features": self.layout.space(), "image": self.image_space()})

    # -- a step ----------------------------------------------------------------------------------
    def start(self, worlds: np.ndarray, initial: Pose, goal: Pose, noise_seeds: np.ndarray) -> None:
        """New episodes in ``worlds`` from the poses (n,) with these noise seeds; their goal rows noted."""
        episodes = self.episodes
        episodes.start(worlds, initial, goal, noise_seeds)
        goal_pose = episodes.goal_pose[worlds]
        self.goal_part[worlds] = self.layout.goal_part(episodes.goal.select(worlds))
        self.goal_points[worlds] = self._true_points(goal_pose, self.camera.project(goal_pose.apply(self.target.points)))
        if self.rho is not None:
            self.goal_radius[worlds] = apparent_radius(goal_pose, self.rho)
        if self.goal_images is not None:
            taken = [episodes.goal_images.get(world) for world in worlds.tolist()]
            missing = any(image is None for image in taken)  # the analytic sensor takes no image
            self.goal_images[worlds] = self._render_at(worlds, goal_pose) if missing else self._scaled(taken)
        self.actions[worlds] = 0.0
        self.started[worlds] = True

    def actuate(self, worlds: np.ndarray, actions: np.ndarray) -> None:
        """One env step of ``worlds`` with unit actions (n, 6), clipped to [-1, 1]."""
        self.episodes.actuate(worlds, actions)
        self.actions[worlds] = actions

    def observe(self, worlds: np.ndarray | None = None) -> Step:
        """Worlds ``worlds`` (all by default) now: observation, reward, ends and info, one row per world (the reward
        terms of the worlds that began an episode are zeros)."""
        episodes = self.episodes
        every = worlds is None
        worlds = episodes.worlds.all if every else worlds
        observed = episodes.observe(None if every else worlds)
        truth = observed.truth
        rows = slice(None) if every else worlds
        steps_left = episodes.duration_steps - episodes.steps[rows]
        goal_points = self.goal_points[rows]
        radii = (apparent_radius(truth.target_in_camera, self.rho), self.goal_radius[rows]) if self.rho is not None else ()
        error = feature_error(self._true_points(truth.target_in_camera, truth.view.pixels), goal_points, *radii)
        reward, terms = rewards(self.weights, error, self.actions[rows], observed.termination, steps_left)
        moved = ~self.started[rows]
        info = {
            "time_s": truth.time,
            "position_error_m": observed.position_error,
            "rotation_error_deg": observed.rotation_error_deg,
            "visible_features": truth.view.visible.sum(axis=1),
            "min_fov_margin_px": border_margins(self.camera, truth.view.pixels).min(axis=1),
            **{key: np.where(moved, value, 0.0) for key, value in terms.items()},
        }
        self.started[rows] = False
        return Step(
            self._observation(observed, worlds, rows), np.where(moved, reward, 0.0), TERMINAL[observed.termination],
            observed.truncated, observed.termination, info, observed,
        )

    def result(self, world: int, termination: Termination, wall_time: float) -> RunMetrics:
        return self.episodes.result(world, termination, wall_time)

    def episode_info(self, world: int, termination: Termination, wall_time: float) -> dict:
        """The last step's extra info: ``termination``, ``is_success`` and the episode's ``metrics``."""
        metrics = self.result(world, termination, wall_time)
        return {"termination": metrics.termination, "is_success": bool(metrics.converged), "metrics": metrics.to_dict()}

    # -- views -----------------------------------------------------------------------------------
    def views_now(self) -> Views:
        if self.views is None:
            self.views = Views(self.episodes.worlds)
        return self.views

    def images(self, worlds: np.ndarray) -> np.ndarray:
        """The image observations of ``worlds`` (n, H, W, 3 or 6), the goal views stacked on the channels if asked:
        the images of the frames the sensor delivered, as its camera took them, scaled to image_size (a rendered
        sensor), else the eye's views now (the analytic sensor takes no image)."""
        taken = self.episodes.sensor.images(worlds)
        images = self.views_now().eyes(worlds, self.image_size) if taken is None else self._scaled(taken)
        if self.goal_images is not None:
            images = np.concatenate([images, self.goal_images[worlds]], axis=3)
        return images

    def close(self) -> None:
        if self.views is not None:
            self.views.close()
            self.views = None
        self.episodes.close()

    # -- pieces ----------------------------------------------------------------------------------
    def _scaled(self, images: list[np.ndarray]) -> np.ndarray:
        """Camera images scaled to image_size (n, H, W, 3) by OpenCV's area interpolation: to a smaller size each
        output pixel is the mean of those it covers (as the eye's views are made from their finer renders); to a
        larger one it interpolates."""
        return np.stack([cv2.resize(image, self.image_size, interpolation=cv2.INTER_AREA) for image in images])

    def _true_points(self, pose: Pose, pixels: np.ndarray) -> np.ndarray:
        return true_points(pose, pixels, self.rho, self.camera)

    def _observation(self, observed: Observation, worlds: np.ndarray, rows):
        if self.observation_mode == "features":
            return self._features(observed, rows)
        images = self.images(worlds)
        if self.observation_mode == "image":
            return images
        return {"features": self._features(observed, rows), "image": images}

    def _features(self, observed: Observation, rows) -> np.ndarray:
        return self.layout.rows(observed.measurement, self.goal_part[rows], observed.truth.twist)

    def _render_at(self, worlds: np.ndarray, target_in_camera: Pose) -> np.ndarray:
        """The eye views (n, H, W, 3) with the target at the poses (n,) (the worlds are put there and back)."""
        states = self.episodes.worlds.states[worlds].copy()
        self.episodes.worlds.reset(target_in_camera, worlds)
        try:
            return self.views_now().eyes(worlds, self.image_size)
        finally:
            self.episodes.worlds.states[worlds] = states
