"""SO(3) and SE(3) in numpy, over any leading batch shape: hat/vee, exp/log, quaternions, poses.

Every function takes arrays whose last axes are the object (a 3-vector ``(..., 3)``, a rotation
``(..., 3, 3)``, a quaternion ``(..., 4)``, a twist ``(..., 6)``) and any leading axes: one pose is
a batch of shape ``()``, N poses a batch of shape ``(N,)``. Branches (small angles, angles near pi)
are masks, evaluated for every element.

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

import numpy as np

SMALL_ANGLE = 1e-8  # below it, exp and log use their series
SERIES_ANGLE = 0.1  # below it, (t - sin t)/t^3 takes its series to t^6 (the rest under t^8 / 4e7: 2e-15 of it)
NEAR_PI = 1e-6  # within it of pi, log takes the axis from the symmetric part
#: How far a given transform may be from a rigid one (|R^T R - I|, |det R - 1|) and still be taken as one.
RIGID_TOLERANCE = 1e-6


def _floats(array) -> np.ndarray:
    return np.asarray(array, dtype=float)


_NEXT, _AFTER_NEXT = np.array([1, 2, 0]), np.array([2, 0, 1])
_EYE = np.eye(3)
_EYE.setflags(write=False)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis of (broadcast) arrays (..., 3): (a_y b_z - a_z b_y, a_z b_x - a_x b_z, a_x b_y - a_y b_x)
    (np.cross moves axes around: several times slower on small batches)."""
    a, b = _floats(a), _floats(b)
    return a[..., _NEXT] * b[..., _AFTER_NEXT] - a[..., _AFTER_NEXT] * b[..., _NEXT]


def hat(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrices (..., 3, 3) with ``hat(w) @ x == cross(w, x)``."""
    w = _floats(w)
    out = np.zeros(w.shape + (3,))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


def vee(omega_hat: np.ndarray) -> np.ndarray:
    """Inverse of :func:`hat`: the vector of the skew part of (..., 3, 3)."""
    m = _floats(omega_hat)
    return 0.5 * np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1)


def _norm(v: np.ndarray) -> np.ndarray:
    return np.sqrt((v * v).sum(axis=-1))


def _exp_coefficients(theta: np.ndarray, third: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """sin(t)/t, (1 - cos t)/t^2 and (``third``, else None) (t - sin t)/t^3, with their series' first terms below
    SMALL_ANGLE. (1 - cos t)/t^2 is written 2 sin^2(t/2)/t^2, which 1 - cos t loses to cancellation below
    ~1e-4 (all of it at 1e-8); (t - sin t)/t^3 takes its series below SERIES_ANGLE, where t - sin t cancels."""
    small = theta < SMALL_ANGLE
    safe = np.where(small, 1.0, theta)
    sin = np.sin(safe)
    a = np.where(small, 1.0, sin / safe)
    half_sinc = np.sin(0.5 * safe) / safe
    b = np.where(small, 0.5, 2.0 * half_sinc * half_sinc)
    if not third:
        return a, b, None
    squared = theta * theta
    series = 1.0 / 6.0 - squared / 120.0 + squared**2 / 5040.0 - squared**3 / 362880.0  # (t - sin t)/t^3
    c = np.where(theta < SERIES_ANGLE, series, (safe - sin) / safe**3)
    return a, b, c


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: R = I + sin(t)/t K + (1 - cos t)/t^2 K^2, K = hat(w), t = |w|."""
    w = _floats(w)
    K = hat(w)
    a, b, _ = _exp_coefficients(_norm(w), third=False)
    return _EYE + a[..., None, None] * K + b[..., None, None] * (K @ K)


def left_jacobian(w: np.ndarray) -> np.ndarray:
    """SO(3)'s left Jacobian V(w) = I + (1 - cos t)/t^2 K + (t - sin t)/t^3 K^2 (se3_exp's translation)."""
    w = _floats(w)
    K = hat(w)
    _, b, c = _exp_coefficients(_norm(w))
    return _EYE + b[..., None, None] * K + c[..., None, None] * (K @ K)


def rotation_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Geodesic angle (rad, in [0, pi]) between rotations (..., 3, 3): acos((tr(a^T b) - 1) / 2), tr(a^T b) = sum a * b.
    acos of the trace loses the smallest angles (it reads 0 below about 2e-8 rad and is 1% off at 1e-7): the
    metrics' tolerances are far above that. It is kept for matrices that are rotations only nearly (paper 002's
    decompositions, a few 1e-4 off orthonormal): their scale moves the trace, not the skew part that an atan2 of
    vee reads as an angle (tried: paper 002's choice rule then took other candidates)."""
    return np.arccos(np.clip(0.5 * (np.sum(_floats(a) * _floats(b), axis=(-2, -1)) - 1.0), -1.0, 1.0))


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Geodesic angle of ``R`` from the identity, in [0, pi]."""
    return rotation_distance(_EYE, R)


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vectors ``w`` with ``so3_exp(w) == R`` and ``|w| <= pi``.

    With s = vee(R) = sin(theta) u and c = (tr R - 1) / 2 = cos(theta): theta = atan2(|s|, c)
    (accurate at every angle, where acos(c) is not near 0 and pi) and w = theta s / |s|; its series
    (1 + theta^2 / 6) s below SMALL_ANGLE; within NEAR_PI of pi, where s vanishes, the axis comes from
    the symmetric part (R + R^T) / 4 + I / 2 = u u^T + (1 + cos theta) / 2 (I - u u^T) (its largest column,
    normalised), its sign from s.
    """
    R = _floats(R)
    skew = vee(R)
    sin_theta = _norm(skew)
    theta = np.arctan2(sin_theta, 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0))
    small = theta < SMALL_ANGLE
    near_pi = np.pi - theta < NEAR_PI
    scale = np.where(small, 1.0 + theta**2 / 6.0, theta / np.where(small | near_pi, 1.0, sin_theta))
    general = scale[..., None] * skew
    symmetric = 0.25 * (R + np.swapaxes(R, -1, -2)) + 0.5 * np.eye(3)
    diagonal = np.diagonal(symmetric, axis1=-2, axis2=-1)
    column = np.argmax(diagonal, axis=-1)[..., None, None]
    axis = np.take_along_axis(symmetric, column, axis=-2)[..., 0, :]
    axis = axis / np.maximum(_norm(axis), 1e-300)[..., None]
    sign = np.where((skew * axis).sum(axis=-1) < 0.0, -1.0, 1.0)
    return np.where(near_pi[..., None], (sign * theta)[..., None] * axis, general)


def axis_angle_to_matrix(axis: np.ndarray, angle) -> np.ndarray:
    """The rotation by ``angle`` (rad) about ``axis`` (any non-zero length)."""
    axis = _floats(axis)
    norm = _norm(axis)
    if np.any(norm < 1e-12):
        raise ValueError("rotation axis must be non-zero")
    return so3_exp(axis / norm[..., None] * np.asarray(angle, dtype=float)[..., None])


#: The rotation of a quaternion q = (w, x, y, z), entry by entry, as quadratic forms in q:
#: R_ij = sum c q_a q_b / |q|^2 over the terms (c, a, b) of entry (i, j).
_ROTATION_TERMS = {
    (0, 0): [(1, "w", "w"), (1, "x", "x"), (-1, "y", "y"), (-1, "z", "z")],
    (0, 1): [(2, "x", "y"), (-2, "w", "z")],
    (0, 2): [(2, "x", "z"), (2, "w", "y")],
    (1, 0): [(2, "x", "y"), (2, "w", "z")],
    (1, 1): [(1, "w", "w"), (-1, "x", "x"), (1, "y", "y"), (-1, "z", "z")],
    (1, 2): [(2, "y", "z"), (-2, "w", "x")],
    (2, 0): [(2, "x", "z"), (-2, "w", "y")],
    (2, 1): [(2, "y", "z"), (2, "w", "x")],
    (2, 2): [(1, "w", "w"), (-1, "x", "x"), (-1, "y", "y"), (1, "z", "z")],
}


def _quadratic_forms() -> np.ndarray:
    """(16, 9): row 4 a + b, column 3 i + j holds the coefficient of q_a q_b in R_ij."""
    forms = np.zeros((4, 4, 3, 3))
    for (i, j), terms in _ROTATION_TERMS.items():
        for coefficient, a, b in terms:
            forms["wxyz".index(a), "wxyz".index(b), i, j] += coefficient
    return forms.reshape(16, 9)


_QUADRATIC_FORMS = _quadratic_forms()


def quat_to_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (w, x, y, z) (..., 4) of any norm: the quadratic forms of
    _ROTATION_TERMS (MuJoCo's mju_quat2Mat for unit quaternions) over |q|^2."""
    q = _floats(q_wxyz)
    batch = q.shape[:-1]
    outer = (q[..., :, None] * q[..., None, :]).reshape(batch + (16,))
    # einsum, not a matrix product: BLAS's blocking (and so its rounding) depends on the batch size
    forms = np.einsum("...a,ab->...b", outer, _QUADRATIC_FORMS)
    return forms.reshape(batch + (3, 3)) / (q * q).sum(axis=-1)[..., None, None]


#: Shepperd's method, row by row: the sums 1 + tr R, 1 + R_00 - R_11 - R_22, ... as (first + second) + third
#: of R's flattened diagonal entries (the signs applied to second and third), ...
_ROOT_TERMS = (np.array([0, 0, 4, 8]), np.array([4, 4, 0, 0]), np.array([8, 8, 8, 4]), np.array([1.0, -1.0, -1.0, -1.0]))
#: ... the off-diagonal pairs R_21 - R_12, R_02 - R_20, R_10 - R_01, R_01 + R_10, R_02 + R_20, R_12 + R_21, ...
_PAIR_TERMS = (np.array([7, 2, 3, 1, 2, 5]), np.array([5, 6, 1, 3, 6, 7]), np.array([-1.0, -1.0, -1.0, 1.0, 1.0, 1.0]))
#: ... and, for each case, the quaternion (w, x, y, z) as entries of (pairs / s, s / 4).
_CASE_ENTRIES = np.array([[6, 0, 1, 2], [0, 6, 3, 4], [1, 3, 6, 5], [2, 4, 5, 6]])
_DIAGONAL_LAST_FIRST = np.array([8, 4, 0])  # R_22, R_11, R_00: argmax finds the last of equal diagonal entries


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z) with w >= 0, by Shepperd's method: where tr R > 0 w comes from a square root,
    else the component of the largest diagonal entry (the last of equal ones) does, as s / 4 with s = 2 sqrt(1 + tr R)
    or 2 sqrt(1 + 2 R_ii - tr R); the others are the off-diagonal sums or differences over s."""
    R = _floats(R)
    batch = R.shape[:-2]
    flat = R.reshape(-1, 9)
    rows = np.arange(len(flat))
    first, second, third, signs = _ROOT_TERMS
    sums = (flat[:, first] + flat[:, second] * signs) + flat[:, third] * signs
    case = np.where(sums[:, 0] > 0, 0, 3 - np.argmax(flat[:, _DIAGONAL_LAST_FIRST], axis=-1))
    s = 2.0 * np.sqrt(np.maximum(1.0 + sums[rows, case], 1e-300))[:, None]
    left, right, pair_signs = _PAIR_TERMS
    entries = np.concatenate([(flat[:, left] + flat[:, right] * pair_signs) / s, 0.25 * s], axis=-1)
    q = entries[rows[:, None], _CASE_ENTRIES[case]]
    q = q / _norm(q)[:, None]
    return np.where(q[:, :1] < 0.0, -q, q).reshape(batch + (4,))


def _about_axis(axis: int, angle) -> np.ndarray:
    """The rotation by ``angle`` (rad, any batch shape) about coordinate axis ``axis``: exp(angle e_axis)."""
    return so3_exp(np.asarray(angle, dtype=float)[..., None] * _EYE[axis])


def rot_x(angle) -> np.ndarray:
    return _about_axis(0, angle)


def rot_y(angle) -> np.ndarray:
    return _about_axis(1, angle)


def rot_z(angle) -> np.ndarray:
    return _about_axis(2, angle)


def rpy_to_matrix(roll, pitch, yaw) -> np.ndarray:
    """``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (fixed-axis X-Y-Z roll, pitch, yaw)."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


@dataclass(frozen=True)
class Pose:
    """Rigid transformations ``H = (R, d)``: ``p_ref = R p_body + d``; R (..., 3, 3), d (..., 3).

    The leading axes are the batch: ``Pose(np.eye(3), np.zeros(3))`` is one pose, a Pose of
    ``R`` (N, 3, 3) and ``d`` (N, 3) holds N of them; indexing (``poses[i]``, ``poses[mask]``) picks some.
    """

    R: np.ndarray
    d: np.ndarray

    def __post_init__(self) -> None:
        R, d = _floats(self.R), _floats(self.d)
        if R.shape[-2:] != (3, 3) or d.shape[-1:] != (3,) or R.shape[:-2] != d.shape[:-1]:
            raise ValueError(f"Pose: R must be (..., 3, 3) and d (..., 3) with the same batch; got {R.shape}, {d.shape}")
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "d", d)

    @classmethod
    def identity(cls, *batch: int) -> "Pose":
        return cls(np.broadcast_to(np.eye(3), batch + (3, 3)).copy(), np.zeros(batch + (3,)))

    @classmethod
    def from_matrix(cls, T: np.ndarray) -> "Pose":
        T = _floats(T)
        return cls(T[..., :3, :3], T[..., :3, 3])

    @classmethod
    def stack(cls, poses) -> "Pose":
        """One batch of the given poses."""
        poses = list(poses)
        return cls(np.stack([p.R for p in poses]), np.stack([p.d for p in poses]))

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.d.shape[:-1]

    def __len__(self) -> int:
        """The batch's size (N of (N,)); a single pose has none (Pose.stack([pose]) is a batch of one)."""
        if self.d.ndim < 2:
            raise TypeError("a single Pose has no length: Pose.stack([pose]) makes a batch of one")
        return self.d.shape[0]

    def __getitem__(self, index) -> "Pose":
        return Pose(self.R[index], self.d[index])

    def copy(self) -> "Pose":
        """The same poses in arrays of their own (indexing gives views of these)."""
        return Pose(self.R.copy(), self.d.copy())

    def matrix(self) -> np.ndarray:
        T = np.zeros(self.batch_shape + (4, 4))
        T[..., :3, :3] = self.R
        T[..., :3, 3] = self.d
        T[..., 3, 3] = 1.0
        return T

    def __matmul__(self, other: "Pose") -> "Pose":
        return Pose(self.R @ other.R, self.apply_to_vectors(other.d) + self.d)

    def inverse(self) -> "Pose":
        Rt = np.swapaxes(self.R, -1, -2)
        return Pose(Rt, -np.einsum("...ij,...j->...i", Rt, self.d))

    def where(self, mask: np.ndarray, other: "Pose") -> "Pose":
        """This pose where ``mask`` (of the batch's shape), else ``other``, pose by pose: keeps unknown (NaN) poses
        out of the arithmetic."""
        mask = np.asarray(mask, dtype=bool)
        return Pose(np.where(mask[..., None, None], self.R, other.R), np.where(mask[..., None], self.d, other.d))

    def apply_to_vectors(self, vectors: np.ndarray) -> np.ndarray:
        """R v for vectors (..., 3) (a direction: no translation)."""
        return np.einsum("...ij,...j->...i", self.R, _floats(vectors))

    def apply(self, points: np.ndarray) -> np.ndarray:
        """R p + d for points given as rows: (P, 3) for every pose, or (..., P, 3) against the batch; (..., P, 3)."""
        points = _floats(points)
        if points.ndim == 2:  # the same points under every pose: one matrix product for the whole batch
            rotated = (self.R.reshape(-1, 3) @ points.T).reshape(self.batch_shape + (3, len(points)))
            return np.swapaxes(rotated, -1, -2) + self.d[..., None, :]
        return np.einsum("...ij,...pj->...pi", self.R, points) + self.d[..., None, :]

    def rigid_problem(self) -> str | None:
        """None if every transform is finite and rigid (R orthonormal with det +1, within RIGID_TOLERANCE), else
        what is wrong with the first that is not (its row first, for a batch)."""
        R, d = self.R.reshape(-1, 3, 3), self.d.reshape(-1, 3)
        finite = np.isfinite(R).all(axis=(1, 2)) & np.isfinite(d).all(axis=1)
        R = np.where(finite[:, None, None], R, _EYE)  # a transform that is not finite is told so, and no NaN goes on
        orthonormal = np.abs(np.swapaxes(R, 1, 2) @ R - _EYE).max(axis=(1, 2), initial=0.0)
        det = np.linalg.det(R)
        bad = np.flatnonzero(~finite | (orthonormal > RIGID_TOLERANCE) | (np.abs(det - 1.0) > RIGID_TOLERANCE))
        if not len(bad):
            return None
        row = int(bad[0])
        where = f"row {row}: " if self.batch_shape else ""
        if not finite[row]:
            return f"{where}the transform must be finite"
        return (f"{where}not a rigid transform (|R^T R - I| = {orthonormal[row]:.2g}, det R = {det[row]:.6g}); accepted: "
                "a rotation (orthonormal, det +1) and a translation")

    def distance_to(self, other: "Pose") -> tuple[np.ndarray, np.ndarray]:
        """Translation distance (m) and rotation angle (rad) between two (batches of) poses."""
        return pose_distance(self, other)


def pose_distance(a: Pose, b: Pose) -> tuple[np.ndarray, np.ndarray]:
    """|d_a - d_b| and the angle of R_a^T R_b (:func:`rotation_distance`)."""
    return _norm(a.d - b.d), rotation_distance(a.R, b.R)


def se3_exp(twist: np.ndarray) -> Pose:
    """Exponential of twists ``(v, w)`` (..., 6): (so3_exp(w), V(w) v), the motion after unit time."""
    twist = _floats(twist)
    v, w = twist[..., :3], twist[..., 3:]
    return Pose(so3_exp(w), np.einsum("...ij,...j->...i", left_jacobian(w), v))
