"""Paper 002 (Cunha, Silvestre, Hespanha, Aguiar 2011): the two-stage law (15)-(17), M (24).

Notation (paper Sec. 2, which is vsim's convention): ``(p, R)`` is the feature
frame {I} in the camera frame {B}, ``p_cam = R x + p`` (vsim's ``H = (R, d)``);
``(p*, R*)`` is the goal. The camera's body twist ``(v, w)`` moves it as
``dp/dt = -v - w x p``, ``dR/dt = -S(w) R`` (eq. 1), which is vsim's
``dH/dt = -xi^ H``: the paper's ``(v, w)`` is vsim's camera twist, no sign change.

Errors ``p_e = p - p*``, ``R_e = R R*^T`` (eq. 2). The law sees only normalized
images (A = I): ``y = p / z``, ``y* = p* / z*`` as homogeneous 3-vectors, the depth
ratio ``alpha = z / z*`` (eq. 7), hence ``alpha y - y* = p_e / z*``, and ``R_e``.

Derivation fixes (checked numerically in tests/test_two_stage.py):

* Eq. (19b) reads ``z* dp_e/dt = -k2 p_e + z~* S(w) (p_e + p*)`` with the estimate
  *error* ``z~* = z^* - z*``; the paper prints the estimate ``z^*``. Only with
  ``z~*`` does ``V2 = z*/2 |p_e|^2 + z*^2/(2 kz) z~*^2`` give ``dV2/dt = -k2 |p_e|^2``.
* Eq. (6) is ``y_j = (z_j* / z_j) H y_j*``: the printed depth ratio is inverted
  (``p_j = H p_j*`` on the plane); see vsim.vision.homography.
* ``R_e = R R*^T`` maps desired-camera coordinates to current-camera ones, so the
  homography must map the desired view to the current one (the reverse gives R_e^T).
* Sec. 4's ``R(t0) = rot(2.71, ...)`` is the camera's attitude; in (p, R) terms it
  is the transpose (see :func:`paper_sec4_poses`).
* Sec. 4 prints X2 at z = -c, which with n_pi = -e3 puts the larger face on the
  camera's side; vsim's TruncatedPyramid has X2 at z = +c, behind the upper face.

The paper gives no switching threshold gamma; vsim.controllers.two_stage_homography
chooses it above the noise floor of |alpha y - y*|.

Every function works over leading batch axes: vectors ``(..., 3)``, rotations and
``M`` ``(..., 3, 3)``, twists ``(..., 6)``, scalars ``(...)``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from vsim.math.se3 import Pose, axis_angle_to_matrix, cross, vee

PAPER_EIGENVALUES = (0.8, 0.78, 0.75)

#: Sec. 4's gains, eigenvalues of M and initial depth estimate (switching threshold: our choice).
PAPER_SEC4_GAINS = {
    "k1": 0.5,
    "k2": 1.0,
    "k3": 0.1,
    "k4": 0.1,
    "kz": 1.0,
    "lambda1": PAPER_EIGENVALUES[0],
    "lambda2": PAPER_EIGENVALUES[1],
    "lambda3": PAPER_EIGENVALUES[2],
    "z_star_initial": 1.5,
}

#: Sec. 4's truncated pyramid (vsim.targets.TruncatedPyramid parameters).
PAPER_SEC4_TARGET = {"a1": 0.12, "b1": 0.12, "a2": 0.14, "b2": 0.14, "c": 0.04}

#: Sec. 4's camera, eq. (25), calibration error, image noise and frame rate.
PAPER_SEC4_CAMERA = {
    "width": 640,
    "height": 480,
    "focal_mm": 8.0,
    "pixel_mm": (0.011, 0.01),
    "principal": (320.0, 240.0),
    "focal_error": 0.25,
    "noise_px": 3.0,
    "frame_rate": 10.0,
}

#: Below this |S(n1) e1|, n1 is taken as parallel to e1 and e2 builds U (24) instead.
PARALLEL_TO_E1 = 1e-6

def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(a * b, axis=-1)


def eigenbasis(y_star: np.ndarray) -> np.ndarray:
    """U of eq. (24), (..., 3, 3): columns n1 = y*/|y*|, S(n1) e1 and S(n1)^2 e1, normalized.

    When n1 is (nearly) parallel to e1 the construction breaks down; e2 replaces e1 there.
    """
    n1 = _unit(np.asarray(y_star, dtype=float))
    second = cross(n1, [1.0, 0.0, 0.0])
    along_e1 = np.linalg.norm(second, axis=-1, keepdims=True) < PARALLEL_TO_E1
    second = _unit(np.where(along_e1, cross(n1, [0.0, 1.0, 0.0]), second))
    third = _unit(cross(n1, second))  # S(n1)^2 e1 / |S(n1)^2 e1|
    return np.stack([n1, second, third], axis=-1)


class EigenvalueOrderError(ValueError):
    """M's eigenvalues (24) not in the order lambda1 > lambda2 > lambda3 > 0."""


def attitude_weight_matrix(
    y_star: np.ndarray, eigenvalues: tuple[float, float, float] = PAPER_EIGENVALUES
) -> np.ndarray:
    """M = U diag(lambda1, lambda2, lambda3) U^T, eq. (24), with M y* = lambda1 y*; (..., 3, 3)."""
    lambdas = np.asarray(eigenvalues, dtype=float)
    if not (lambdas[0] > lambdas[1] > lambdas[2] > 0.0):
        raise EigenvalueOrderError(
            f"M (24) needs lambda1 > lambda2 > lambda3 > 0, got {lambdas[0]:g}, {lambdas[1]:g}, {lambdas[2]:g}"
        )
    U = eigenbasis(y_star)
    return np.einsum("...ik,k,...jk->...ij", U, lambdas, U)


def image_error(alpha_y: np.ndarray, y_star: np.ndarray) -> np.ndarray:
    """|alpha y - y*| = |p_e| / z*: the switching variable of (15)-(17)."""
    return np.linalg.norm(np.asarray(alpha_y, dtype=float) - y_star, axis=-1)


def stage_one_twist(alpha_y: np.ndarray, y_star: np.ndarray, k1: float, k3: float) -> np.ndarray:
    """First stage: v = k1 (alpha y - y*) (15a), w = k3 S(y*) alpha y (16a)."""
    alpha_y = np.asarray(alpha_y, dtype=float)
    return np.concatenate([k1 * (alpha_y - y_star), k3 * cross(y_star, alpha_y)], axis=-1)


def rotation_feedback(R_e: np.ndarray, M: np.ndarray, gain) -> np.ndarray:
    """w = k S^{-1}(R_e M - M R_e^T), eqs. (16b) and (20)."""
    R_e_M = R_e @ M
    return np.asarray(gain)[..., None] * vee(R_e_M - np.swapaxes(R_e_M, -1, -2))  # M R_e^T = (R_e M)^T


def stage_two_twist(
    alpha_y: np.ndarray,
    y_star: np.ndarray,
    R_e: np.ndarray,
    M: np.ndarray,
    z_star_estimate,
    k2: float,
    k4: float,
) -> np.ndarray:
    """Second stage: v = k2 (alpha y - y*) - z^* S(w) alpha y (15b), w from (16b)."""
    alpha_y = np.asarray(alpha_y, dtype=float)
    w = rotation_feedback(R_e, M, k4)
    v = k2 * (alpha_y - y_star) - np.asarray(z_star_estimate)[..., None] * cross(w, alpha_y)
    return np.concatenate([v, w], axis=-1)


def depth_estimate_rate(alpha_y: np.ndarray, y_star: np.ndarray, w: np.ndarray, kz: float) -> np.ndarray:
    """d z^*/dt = kz y*^T S(w) alpha y, eq. (17b)."""
    return kz * _dot(y_star, cross(w, alpha_y))


def rotation_lyapunov(R_e: np.ndarray) -> np.ndarray:
    """V = tr(I - R_e) = 2 (1 - cos theta) (Lemma 7)."""
    return 3.0 - np.trace(R_e, axis1=-2, axis2=-1)


def rotation_lyapunov_rate(R_e: np.ndarray, M: np.ndarray, gain: float) -> np.ndarray:
    """Lemma 7's closed form dV/dt = -k/2 V (4 - V) n^T P n, P = tr(M) I - M (0 where R_e = I)."""
    V = rotation_lyapunov(R_e)
    axis = vee(R_e)  # sin(theta) n
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    n = axis / np.where(norm < 1e-12, 1.0, norm)
    P = np.trace(M, axis1=-2, axis2=-1)[..., None, None] * np.eye(3) - M
    return -0.5 * gain * V * (4.0 - V) * np.einsum("...i,...ij,...j->...", n, P, n)


def position_lyapunov(p_e: np.ndarray, z_star_error, z_star, kz: float) -> np.ndarray:
    """V2 = z*/2 |p_e|^2 + z*^2/(2 kz) z~*^2 (proof of Lemma 5)."""
    return 0.5 * z_star * _dot(p_e, p_e) + 0.5 * np.square(z_star) / kz * np.square(z_star_error)


@dataclass(frozen=True)
class TwoStageGains:
    k1: float = 0.5
    k2: float = 1.0
    k3: float = 0.1
    k4: float = 0.1
    kz: float = 1.0
    gamma: float = 0.1  # switching threshold on |alpha y - y*| (the paper gives none)

    def __post_init__(self) -> None:
        for name in ("k1", "k2", "k3", "k4", "kz", "gamma"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")


class TwoStageOutput(NamedTuple):
    """One update of n rows."""

    twist: np.ndarray  # (n, 6) (v, w), camera body twist; zero where the row idled
    stage: np.ndarray  # (n,) int, 1 or 2
    image_error: np.ndarray  # (n,) |alpha y - y*|, NaN where the row idled
    z_star_estimate: np.ndarray  # (n,) z^* used in this command


class TwoStageLaw:
    """The switched law (15)-(17) of N worlds: stage 1 until |alpha y - y*| < gamma, then stage 2 for good.

    Each world has its own goal ``y*`` (rows of ``y_star`` (N, 3)), its ``M`` (24), stage,
    estimate ``z^*`` and that estimate's rate. ``z^*`` integrates (17b) by forward Euler: the
    rate computed at one update is applied over the ``dt`` passed to the next. There is no
    switching back (Remark 6).
    """

    def __init__(
        self,
        y_star: np.ndarray,
        gains: TwoStageGains,
        eigenvalues: tuple[float, float, float] = PAPER_EIGENVALUES,
        z_star_initial: float = 1.5,
    ):
        if not z_star_initial > 0.0:
            raise ValueError(f"z_star_initial: must be > 0, got {z_star_initial}")
        self.y_star = np.asarray(y_star, dtype=float).reshape(-1, 3)
        self.gains = gains
        self.M = attitude_weight_matrix(self.y_star, eigenvalues)
        self.z_star_initial = float(z_star_initial)
        count = len(self.y_star)
        self.stage = np.ones(count, dtype=int)
        self.z_star_estimate = np.full(count, self.z_star_initial)
        self.z_star_rate = np.zeros(count)

    def reset(self, worlds: np.ndarray | None = None) -> None:
        """Back to stage 1 and z^*(t0) in ``worlds`` (all by default)."""
        rows = slice(None) if worlds is None else worlds
        self.stage[rows] = 1
        self.z_star_estimate[rows] = self.z_star_initial
        self.z_star_rate[rows] = 0.0

    def update(
        self, worlds: np.ndarray, alpha_y: np.ndarray, R_e: np.ndarray, dt: np.ndarray, valid: np.ndarray
    ) -> TwoStageOutput:
        """One update of rows ``worlds`` from alpha y (n, 3) and R_e (n, 3, 3), ``dt`` (n,) after the last one.

        Rows that are not ``valid`` (no reconstruction) idle: they finish (17) over dt and get a
        zero command, whose w = 0 makes the next rate zero; their stage stays.
        """
        g = self.gains
        y_star, M = self.y_star[worlds], self.M[worlds]
        z_star = self.z_star_estimate[worlds] + np.maximum(dt, 0.0) * self.z_star_rate[worlds]  # (17) over dt
        error = np.where(valid, image_error(alpha_y, y_star), np.nan)
        stage = np.where(valid & (error < g.gamma), 2, self.stage[worlds])
        first = stage_one_twist(alpha_y, y_star, g.k1, g.k3)
        second = stage_two_twist(alpha_y, y_star, R_e, M, z_star, g.k2, g.k4)
        twist = np.where(~valid[:, None], 0.0, np.where(stage[:, None] == 1, first, second))
        rate = depth_estimate_rate(alpha_y, y_star, twist[:, 3:], g.kz)  # (17b); (17a) in stage 1, 0 when idle
        self.stage[worlds], self.z_star_estimate[worlds] = stage, z_star
        self.z_star_rate[worlds] = np.where(valid & (stage == 2), rate, 0.0)
        return TwoStageOutput(twist, stage, error, z_star)


def paper_rot(angle: float, axis) -> np.ndarray:
    """The paper's rot(theta, n) = I + sin(theta) S(n) + (1 - cos(theta)) S(n)^2, n normalized."""
    return axis_angle_to_matrix(np.asarray(axis, dtype=float), angle)


def paper_sec4_poses() -> tuple[Pose, Pose]:
    """(initial, goal) target-in-camera poses (vsim's H = (R, p), batch shape ()) of paper 002 Sec. 4.

    Goal: p* = [0.05 0.06 1], R* = rot(-0.4, [0.77 0.63 -0.1]), so that the camera
    sits at ^I p* = -R*^T p* = [-0.29 0.25 -0.93] in the feature frame. Start: the
    camera at ^I p(t0) = [-4.5 4.5 -3.8] with attitude rot(2.71, [0.22 -0.39 0.89]);
    the printed rotation is the camera's attitude in {I}, so R(t0) is its transpose
    and p(t0) = -R(t0) ^I p(t0). This gives p_e(t0) = [-2.61 -1.90 5.71] and
    theta_e(t0) = 159.5 deg, the paper's [-2.59 -1.86 5.73] and 159 deg up to its
    rounding of the axes (taking R(t0) as printed gives 152 deg instead).
    """
    goal_R = paper_rot(-0.4, [0.77, 0.63, -0.1])
    goal = Pose(goal_R, [0.05, 0.06, 1.0])
    initial_R = paper_rot(2.71, [0.22, -0.39, 0.89]).T
    camera_in_target = np.array([-4.5, 4.5, -3.8])
    initial = Pose(initial_R, -initial_R @ camera_in_target)
    return initial, goal


def rotation_error(current: Pose, goal: Pose) -> np.ndarray:
    """R_e = R R*^T, eq. (2)."""
    return current.R @ np.swapaxes(goal.R, -1, -2)


def feature_plane_height(target_in_camera: Pose) -> np.ndarray:
    """n_pi^T ^I p with n_pi = -e3: the camera's height above the upper face's plane, eq. (10)."""
    return -target_in_camera.inverse().d[..., 2]


__all__ = [
    "PAPER_EIGENVALUES",
    "PAPER_SEC4_CAMERA",
    "PAPER_SEC4_GAINS",
    "PAPER_SEC4_TARGET",
    "TwoStageGains",
    "TwoStageLaw",
    "TwoStageOutput",
    "attitude_weight_matrix",
    "depth_estimate_rate",
    "eigenbasis",
    "feature_plane_height",
    "image_error",
    "paper_rot",
    "paper_sec4_poses",
    "position_lyapunov",
    "rotation_error",
    "rotation_feedback",
    "rotation_lyapunov",
    "rotation_lyapunov_rate",
    "stage_one_twist",
    "stage_two_twist",
]
