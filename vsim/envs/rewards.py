"""The envs' reward, over N worlds, from the true state (not the measurement).

Per step::

    reward = - error_weight * c(e) - action_cost_weight * mean(action**2)
             + convergence_bonus                 on the step that converges
             - (feature_loss_penalty + error_weight * c(e) * steps_left)   on feature loss, divergence, too far or a refused command

    c(e) = log(1 + e / ERROR_SCALE) / log(1 + ERROR_CAP / ERROR_SCALE)      in [0, 1]  (features.log_scale)

``e`` is the RMS, over the target's feature points (plus, for the marked sphere, its centre point
and the relative apparent-radius error ``lambda / lambda* - 1``), of the distance between the
current and goal normalised pixels, each distance capped at ``ERROR_CAP`` (points behind the
camera count the cap). The loss penalty charges the current error for every step the episode
would still have had until ``duration_s`` (a sooner time limit, a TimeLimit wrapper's or the vector env's
``max_episode_steps``, does not shorten it: the same reward either way), so ending an episode by losing the
features never pays. The cost c(e) is
bounded (a step costs at most ``error_weight``) and logarithmic in the error: halving the error
pays as much at 1 px as at 100 px, so a policy is paid to reach the last pixels that the success
tolerances ask for (``ERROR_SCALE`` is about one pixel on a 640-pixel-wide image).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsim.camera import Camera
from vsim.envs.features import ERROR_CAP, log_scale, normalised
from vsim.math.se3 import Pose
from vsim.run.termination import FAILURES, Termination


@dataclass(frozen=True)
class RewardWeights:
    error: float = 1.0
    action: float = 0.05
    bonus: float = 10.0
    loss: float = 10.0


def true_points(target_in_camera: Pose, pixels: np.ndarray, rho: float | None, camera: Camera) -> np.ndarray:
    """The normalised true points (n, K, 2) the error compares: the features' pixels (NaN behind the camera) and,
    for the marked sphere (``rho``), the pixel of its centre d."""
    points = normalised(pixels, camera)
    if rho is None:
        return points
    d = target_in_camera.d
    in_front = d[:, 2] > 1e-9
    centre = normalised(camera.project(np.where(in_front[:, None], d, [0.0, 0.0, 1.0])), camera)
    centre = np.where(in_front[:, None], centre, np.nan)
    return np.concatenate([points, centre[:, None]], axis=1)


def feature_error(points: np.ndarray, goal_points: np.ndarray, radius=None, goal_radius=None) -> np.ndarray:
    """e (n,): the RMS of the capped distances between current and goal points (n, K, 2) (NaN counts the cap),
    with the relative radius error |lambda / lambda* - 1| (capped) as one more term where radii are given."""
    offsets = points - goal_points
    squares = (offsets * offsets).sum(axis=-1)
    squares = np.where(squares <= ERROR_CAP**2, squares, ERROR_CAP**2)  # NaN (behind the camera) counts the cap
    terms = [squares]
    if radius is not None:
        terms.append(np.minimum(np.abs(radius / goal_radius - 1.0), ERROR_CAP)[:, None] ** 2)
    squares = np.concatenate(terms, axis=1)
    return np.sqrt(squares.mean(axis=1))


def error_cost(error: np.ndarray) -> np.ndarray:
    """c(e) in [0, 1]: the logarithmic cost of the feature error (1 at the cap), on the observation's scale."""
    return log_scale(error)


def rewards(
    weights: RewardWeights, error: np.ndarray, actions: np.ndarray, terminations: np.ndarray, steps_left: np.ndarray
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The rewards (n,) and their terms, named as in each step's ``info``."""
    cost = error_cost(error)
    reward_error = -weights.error * cost
    reward_action = -weights.action * np.mean(actions * actions, axis=1)
    bonus = np.where(terminations == Termination.CONVERGED, weights.bonus, 0.0)
    lost = np.isin(terminations, FAILURES)
    penalty = np.where(lost, -(weights.loss + weights.error * cost * steps_left), 0.0)
    terms = {"feature_error": error, "reward_error": reward_error, "reward_action": reward_action,
             "reward_bonus": bonus, "reward_penalty": penalty}
    return reward_error + reward_action + bonus + penalty, terms
