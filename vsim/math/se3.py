"""SO(3) and SE(3) in numpy: hat/vee, exp/log, axis-angle, quaternions, poses.

Conventions (used throughout vsim):

* A pose ``H = (R, d)`` maps body coordinates to reference coordinates,
  ``p_ref = R @ p_body + d``. In vsim the reference is the camera frame and the
  body is the target, as in the papers: ``H`` is the target frame in the camera frame.
* A twist is a 6-vector ``(v, w)``: linear part first, angular part second,
  both expressed in the moving (body) frame unless a name says otherwise.
* Quaternions are ``(w, x, y, z)``, as in MuJoCo.
"""
from __future__ import annotations

from dataclasses import dataclass

import math
import operator

import numpy as np

_EPS = 1e-12
_IDENTITY_3 = np.eye(3)  # read-only constants: cheaper than a new np.eye
_IDENTITY_3.setflags(write=False)
_IDENTITY_4 = np.eye(4)  # copied by Pose.matrix
_IDENTITY_4.setflags(write=False)


def hat(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix with ``hat(w) @ x == cross(w, x)``."""
    wx, wy, wz = np.asarray(w, dtype=float).tolist()
    return np.array([[0.0, -wz, wy], [wz, 0.0, -wx], [-wy, wx, 0.0]])


def vee(omega_hat: np.ndarray) -> np.ndarray:
    """Inverse of :func:`hat` (the skew part of the argument)."""
    m = np.asarray(omega_hat, dtype=float)
    return 0.5 * np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: rotation by angle ``|w|`` about ``w / |w|``."""
    return _so3_exp(*_angle_and_hat(w))


def _angle_and_hat(w: np.ndarray) -> tuple[float, np.ndarray]:
    """|w| (np.linalg.norm's: the square root of the dot product) and hat(w)."""
    w = np.asarray(w, dtype=float)
    return math.sqrt(w @ w), hat(w)


def _so3_exp(theta: float, K: np.ndarray) -> np.ndarray:
    if theta < 1e-8:
        return _IDENTITY_3 + K + 0.5 * K @ K
    return _IDENTITY_3 + np.sin(theta) / theta * K + (1.0 - np.cos(theta)) / theta**2 * K @ K


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector ``w`` with ``so3_exp(w) == R`` and ``|w| <= pi``."""
    R = np.asarray(R, dtype=float)
    cos_theta = np.clip(0.5 * (np.trace(R) - 1.0), -1.0, 1.0)
    theta = float(np.arccos(cos_theta))
    if theta < 1e-8:
        return 0.5 * (1.0 + theta**2 / 6.0) * vee(R - R.T)
    if np.pi - theta < 1e-6:
        # Near pi: axis from the symmetric part, sign from the skew part.
        B = 0.5 * (R + np.eye(3))
        axis = np.sqrt(np.clip(np.diag(B), 0.0, None))
        k = int(np.argmax(axis))
        axis = B[k] / max(axis[k], _EPS)
        axis /= np.linalg.norm(axis)
        skew = vee(R - R.T)
        if skew @ axis < 0:
            axis = -axis
        return theta * axis
    return theta / (2.0 * np.sin(theta)) * vee(R - R.T)


def rotation_angle(R: np.ndarray) -> float:
    """Geodesic angle of ``R`` from the identity, in [0, pi]."""
    return float(np.arccos(np.clip(0.5 * (np.trace(R) - 1.0), -1.0, 1.0)))


def axis_angle_to_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=float)
    norm = np.linalg.norm(axis)
    if norm < _EPS:
        raise ValueError("rotation axis must be non-zero")
    return so3_exp(axis / norm * angle)


def matrix_to_axis_angle(R: np.ndarray) -> tuple[np.ndarray, float]:
    w = so3_log(R)
    angle = float(np.linalg.norm(w))
    if angle < _EPS:
        return np.array([0.0, 0.0, 1.0]), 0.0
    return w / angle, angle


def quat_to_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(q_wxyz, dtype=float) / np.linalg.norm(q_wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) with w >= 0 (Shepperd's method).

    The entries are read as Python floats (numpy scalars make each operation a slow numpy
    call); the norm is numpy's (a dot product), so the result is the same bit for bit.
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(R, dtype=float).tolist()
    trace = r00 + r11 + r22
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = [0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s]
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        q = [(r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s]
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        q = [(r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        q = [(r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s]
    q = np.array(q)
    q /= math.sqrt(q @ q)
    return q if q[0] >= 0 else -q


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (fixed-axis X-Y-Z roll, pitch, yaw)."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix (SVD), for cleaning up accumulated round-off."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.linalg.det(U @ Vt)])
    return U @ D @ Vt


def _left_jacobian(w: np.ndarray) -> np.ndarray:
    return _left_jacobian_of(*_angle_and_hat(w))


def _left_jacobian_of(theta: float, K: np.ndarray) -> np.ndarray:
    if theta < 1e-8:
        return _IDENTITY_3 + 0.5 * K + K @ K / 6.0
    return (
        _IDENTITY_3
        + (1.0 - np.cos(theta)) / theta**2 * K
        + (theta - np.sin(theta)) / theta**3 * K @ K
    )


@dataclass(frozen=True)
class Pose:
    """A rigid transformation ``H = (R, d)``: ``p_ref = R p_body + d``."""

    R: np.ndarray
    d: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "R", np.array(self.R, dtype=float).reshape(3, 3))
        object.__setattr__(self, "d", np.array(self.d, dtype=float).reshape(3))

    @classmethod
    def identity(cls) -> "Pose":
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def _owning(cls, R: np.ndarray, d: np.ndarray) -> "Pose":
        """A pose that takes ownership of fresh float arrays R (3, 3) and d (3,): no copies, for hot paths."""
        pose = object.__new__(cls)
        object.__setattr__(pose, "R", R)
        object.__setattr__(pose, "d", d)
        return pose

    @classmethod
    def from_matrix(cls, T: np.ndarray) -> "Pose":
        T = np.asarray(T, dtype=float)
        return cls(T[:3, :3], T[:3, 3])

    def matrix(self) -> np.ndarray:
        T = _IDENTITY_4.copy()
        T[:3, :3] = self.R
        T[:3, 3] = self.d
        return T

    def __matmul__(self, other: "Pose") -> "Pose":
        return Pose._owning(self.R @ other.R, self.R @ other.d + self.d)

    def inverse(self) -> "Pose":
        return Pose._owning(self.R.T.copy(), -(self.d @ self.R))

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform points given as rows of an (N, 3) array (or one 3-vector)."""
        points = np.asarray(points, dtype=float)
        return points @ self.R.T + self.d

    def distance_to(self, other: "Pose") -> tuple[float, float]:
        """Translation distance (m) and rotation angle (rad) between two poses (:func:`pose_distance`)."""
        return pose_distance(self.R.ravel().tolist(), self.d.tolist(), other.R.ravel().tolist(), other.d.tolist())


def pose_distance(rotation_a, position_a, rotation_b, position_b) -> tuple[float, float]:
    """Translation distance (m) and rotation angle (rad) between poses given as plain floats: rotations
    row-major (9), positions (3). Plain floats: numpy calls on 3-vectors cost more than the arithmetic
    (the runner and the env check this at every step)."""
    (x, y, z), (ox, oy, oz) = position_a, position_b
    trace = sum(map(operator.mul, rotation_a, rotation_b))  # tr(R1^T R2) = sum of R1 * R2
    cosine = 0.5 * (trace - 1.0)
    return math.sqrt((x - ox) ** 2 + (y - oy) ** 2 + (z - oz) ** 2), math.acos(min(1.0, max(-1.0, cosine)))


def se3_exp(twist: np.ndarray) -> Pose:
    """Exponential of a twist ``(v, w)``: the motion after unit time at that body twist."""
    twist = np.asarray(twist, dtype=float)
    theta, K = _angle_and_hat(twist[3:])
    return Pose._owning(_so3_exp(theta, K), _left_jacobian_of(theta, K) @ twist[:3])


def se3_log(pose: Pose) -> np.ndarray:
    """Inverse of :func:`se3_exp` for rotation angles below pi."""
    w = so3_log(pose.R)
    v = np.linalg.solve(_left_jacobian(w), pose.d)
    return np.concatenate([v, w])


def adjoint(pose: Pose) -> np.ndarray:
    """6x6 adjoint for twists ordered ``(v, w)``: maps a body twist to the reference frame."""
    Ad = np.zeros((6, 6))
    Ad[:3, :3] = pose.R
    Ad[:3, 3:] = hat(pose.d) @ pose.R
    Ad[3:, 3:] = pose.R
    return Ad
