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
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vsim.math.se3 import Pose, axis_angle_to_matrix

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


def _floats(vector) -> list[float]:
    return np.asarray(vector, dtype=float).tolist()


def _cross(a, b) -> tuple[float, float, float]:
    """a x b for 3-sequences of floats (numpy's call overhead dominates on 3-vectors)."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _skew_to_vector(m) -> tuple[float, float, float]:
    """S^{-1} of the skew part of the nested-list 3x3 matrix m (exact on so(3))."""
    return (0.5 * (m[2][1] - m[1][2]), 0.5 * (m[0][2] - m[2][0]), 0.5 * (m[1][0] - m[0][1]))


def eigenbasis(y_star: np.ndarray) -> np.ndarray:
    """U of eq. (24): columns n1 = y*/|y*|, S(n1) e1 and S(n1)^2 e1, normalized.

    When n1 is (nearly) parallel to e1 the construction breaks down; e2 replaces e1.
    """
    n1 = np.asarray(y_star, dtype=float) / np.linalg.norm(y_star)
    second = np.array(_cross(n1, (1.0, 0.0, 0.0)))
    if np.linalg.norm(second) < 1e-6:
        second = np.array(_cross(n1, (0.0, 1.0, 0.0)))
    second /= np.linalg.norm(second)
    third = np.array(_cross(n1, second))  # S(n1)^2 e1 / |S(n1)^2 e1|
    third /= np.linalg.norm(third)
    return np.column_stack([n1, second, third])


def attitude_weight_matrix(
    y_star: np.ndarray, eigenvalues: tuple[float, float, float] = PAPER_EIGENVALUES
) -> np.ndarray:
    """M = U diag(lambda1, lambda2, lambda3) U^T, eq. (24), with M y* = lambda1 y*."""
    lambda1, lambda2, lambda3 = (float(x) for x in eigenvalues)
    if not (lambda1 > lambda2 > lambda3 > 0.0):
        raise ValueError("M (24) needs eigenvalues lambda1 > lambda2 > lambda3 > 0")
    U = eigenbasis(y_star)
    return U @ np.diag([lambda1, lambda2, lambda3]) @ U.T


def image_error(alpha_y: np.ndarray, y_star: np.ndarray) -> float:
    """|alpha y - y*| = |p_e| / z*: the switching variable of (15)-(17)."""
    return math.dist(_floats(alpha_y), _floats(y_star))


def stage_one_twist(alpha_y: np.ndarray, y_star: np.ndarray, k1: float, k3: float) -> np.ndarray:
    """First stage: v = k1 (alpha y - y*) (15a), w = k3 S(y*) alpha y (16a)."""
    a, s = _floats(alpha_y), _floats(y_star)
    v = [k1 * (a[i] - s[i]) for i in range(3)]
    w = [k3 * c for c in _cross(s, a)]
    return np.array(v + w)


def _rotation_feedback(R_e: np.ndarray, M: np.ndarray, gain: float) -> list[float]:
    # R_e M - M R_e^T = RM - RM^T, whose S^{-1} is twice that of RM's skew part.
    return [2.0 * gain * c for c in _skew_to_vector((R_e @ M).tolist())]


def rotation_feedback(R_e: np.ndarray, M: np.ndarray, gain: float) -> np.ndarray:
    """w = k S^{-1}(R_e M - M R_e^T), eqs. (16b) and (20)."""
    return np.array(_rotation_feedback(R_e, M, gain))


def stage_two_twist(
    alpha_y: np.ndarray,
    y_star: np.ndarray,
    R_e: np.ndarray,
    M: np.ndarray,
    z_star_estimate: float,
    k2: float,
    k4: float,
) -> np.ndarray:
    """Second stage: v = k2 (alpha y - y*) - z^* S(w) alpha y (15b), w from (16b)."""
    a, s = _floats(alpha_y), _floats(y_star)
    w = _rotation_feedback(R_e, M, k4)
    w_cross_a = _cross(w, a)
    v = [k2 * (a[i] - s[i]) - z_star_estimate * w_cross_a[i] for i in range(3)]
    return np.array(v + w)


def depth_estimate_rate(alpha_y: np.ndarray, y_star: np.ndarray, w: np.ndarray, kz: float) -> float:
    """d z^*/dt = kz y*^T S(w) alpha y, eq. (17b)."""
    c = _cross(_floats(w), _floats(alpha_y))
    s = _floats(y_star)
    return float(kz * (s[0] * c[0] + s[1] * c[1] + s[2] * c[2]))


def rotation_lyapunov(R_e: np.ndarray) -> float:
    """V = tr(I - R_e) = 2 (1 - cos theta) (Lemma 7)."""
    return 3.0 - float(R_e[0, 0] + R_e[1, 1] + R_e[2, 2])


def rotation_lyapunov_rate(R_e: np.ndarray, M: np.ndarray, gain: float) -> float:
    """Lemma 7's closed form dV/dt = -k/2 V (4 - V) n^T P n, P = tr(M) I - M."""
    V = rotation_lyapunov(R_e)
    axis = np.array(_skew_to_vector(R_e.tolist()))
    norm = np.linalg.norm(axis)
    if norm < 1e-12:
        return 0.0
    n = axis / norm
    P = np.trace(M) * np.eye(3) - M
    return float(-0.5 * gain * V * (4.0 - V) * (n @ P @ n))


def position_lyapunov(p_e: np.ndarray, z_star_error: float, z_star: float, kz: float) -> float:
    """V2 = z*/2 |p_e|^2 + z*^2/(2 kz) z~*^2 (proof of Lemma 5)."""
    return float(0.5 * z_star * (p_e @ p_e) + 0.5 * z_star**2 / kz * z_star_error**2)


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
                raise ValueError(f"two-stage gain {name} must be positive")


@dataclass(frozen=True)
class TwoStageOutput:
    twist: np.ndarray  # (v, w), camera body twist
    stage: int  # 1 or 2
    image_error: float  # |alpha y - y*|
    z_star_estimate: float  # z^* used in this command


class TwoStageLaw:
    """The switched law (15)-(17): stage 1 until |alpha y - y*| < gamma, then stage 2 for good.

    ``z^*`` integrates (17b) by forward Euler: the rate computed at one update is
    applied over the ``dt`` passed to the next. There is no switching back (Remark 6).
    """

    def __init__(
        self,
        y_star: np.ndarray,
        gains: TwoStageGains,
        eigenvalues: tuple[float, float, float] = PAPER_EIGENVALUES,
        z_star_initial: float = 1.5,
    ):
        if not z_star_initial > 0.0:
            raise ValueError("the initial depth estimate z_star_initial must be positive")
        self.y_star = np.asarray(y_star, dtype=float).reshape(3)
        self.gains = gains
        self.M = attitude_weight_matrix(self.y_star, eigenvalues)
        self.z_star_initial = float(z_star_initial)
        self.reset()

    def reset(self) -> None:
        self.stage = 1
        self.z_star_estimate = self.z_star_initial
        self._z_star_rate = 0.0

    def idle(self, dt: float) -> None:
        """A frame without a valid reconstruction: finish (17) over dt; the zero command that
        follows has w = 0, hence a zero rate."""
        self.z_star_estimate += max(dt, 0.0) * self._z_star_rate
        self._z_star_rate = 0.0

    def update(self, alpha_y: np.ndarray, R_e: np.ndarray, dt: float) -> TwoStageOutput:
        self.z_star_estimate += max(dt, 0.0) * self._z_star_rate  # (17) over the last interval
        error = image_error(alpha_y, self.y_star)
        if self.stage == 1 and error < self.gains.gamma:
            self.stage = 2
        g = self.gains
        if self.stage == 1:
            twist = stage_one_twist(alpha_y, self.y_star, g.k1, g.k3)
            self._z_star_rate = 0.0  # (17a)
        else:
            twist = stage_two_twist(
                alpha_y, self.y_star, R_e, self.M, self.z_star_estimate, g.k2, g.k4
            )
            self._z_star_rate = depth_estimate_rate(alpha_y, self.y_star, twist[3:], g.kz)
        return TwoStageOutput(twist, self.stage, error, self.z_star_estimate)


def paper_rot(angle: float, axis) -> np.ndarray:
    """The paper's rot(theta, n) = I + sin(theta) S(n) + (1 - cos(theta)) S(n)^2, n normalized."""
    return axis_angle_to_matrix(np.asarray(axis, dtype=float), angle)


def paper_sec4_poses() -> tuple[Pose, Pose]:
    """(initial, goal) target-in-camera poses (vsim's H = (R, p)) of paper 002 Sec. 4.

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
    return current.R @ goal.R.T


def feature_plane_height(target_in_camera: Pose) -> float:
    """n_pi^T ^I p with n_pi = -e3: the camera's height above the upper face's plane, eq. (10)."""
    camera_in_target = -target_in_camera.R.T @ target_in_camera.d
    return float(-camera_in_target[2])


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
