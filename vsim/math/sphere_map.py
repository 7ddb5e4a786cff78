"""Paper 001's camera map of a marked sphere, its Jacobians, safe set and model space.

The target is a sphere of radius rho with a mark b = -rho e3 and an arrow
a = e2 tangent at b (body frame). For H = (R, d), the target in the camera
frame, the image is y = c(H) = (Q, lambda, s) (eqs. 6-12) with Q = [q1 q2 q3].
Here y is passed as three arrays ``(Q, radius, centre)``: the rotations Q (n, 3, 3),
lambda (n,) and the unit vectors s (n, 3); the functions that give a y return a
:class:`SphereImage`, which unpacks into them. Every function works over a
leading batch axis (any leading shape, in fact): one row per pose or image, no branch per row;
a row where y is not defined is NaN.

Velocity conventions. The paper's velocities of H are the right (spatial)
trivialisation (eq. 15): Hdot H^-1 = [omega^ v; 0 0], ordered (omega, v).
:func:`image_jacobian` and :func:`sphere_jacobian` use that order. In vsim the
camera body moves with body twist xi_cam = (v_c, w_c) and dH/dt = -xi_cam^ H,
so (omega, v) = -(w_c, v_c) (paper eq. 19); the ``*_camera`` variants take the
camera twist directly. The image velocity is (xi, lambda_dot, s_dot) in R^7 with
xi = (Qdot Q^-1)^vee (eq. 17) and s_dot in T_s S^2 embedded in R^3.

The model space map f (28)-(29) sends the safe set (26) onto
Z = B x S^1 x [-1, 1] x B, z = (v1, v2, alpha, zeta, u1, u2).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from vsim.math.se3 import Pose, cross, hat

#: (omega, v) = PAPER_FROM_CAMERA_TWIST @ (v_c, w_c): eq. (19) in vsim's twist order.
PAPER_FROM_CAMERA_TWIST = np.block(
    [[np.zeros((3, 3)), -np.eye(3)], [-np.eye(3), np.zeros((3, 3))]]
)

_E2 = np.array([0.0, 1.0, 0.0])
_E3 = np.array([0.0, 0.0, 1.0])


class SphereImage(NamedTuple):
    """Paper 001's image of the marked sphere, y = (Q, lambda, s), eq. (12), per row; NaN where not measured."""

    Q: np.ndarray  # (N, 3, 3) rotation built from the mark q1 and the arrow q2, eq. (11)
    radius: np.ndarray  # (N,) lambda: projected radius on the image sphere, eq. (6)
    centre: np.ndarray  # (N, 3) s: projected centre on the image sphere, eq. (6)

    @classmethod
    def missing(cls, count: int) -> "SphereImage":
        return cls(np.full((count, 3, 3), np.nan), np.full(count, np.nan), np.full((count, 3), np.nan))

    @property
    def measured(self) -> np.ndarray:
        """(N,) True where y was measured."""
        return np.isfinite(self.radius)

    def select(self, rows) -> "SphereImage":
        return SphereImage(self.Q[rows], self.radius[rows], self.centre[rows])


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a . b over the last axis (a sum, not einsum: einsum's rounding depends on the inputs' memory layout)."""
    return (a * b).sum(axis=-1)


def _unit(a: np.ndarray) -> np.ndarray:
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def _outer(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., :, None] * b[..., None, :]


def _scaled(values: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """values (...) times vectors (..., 3)."""
    return values[..., None] * vectors


def _rotation(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """The rotation matrices with columns q1, q2 and q1 x q2 (eq. 11)."""
    return np.stack([q1, q2, cross(q1, q2)], axis=-1)


def masked_image(image, keep: np.ndarray, fill=None) -> SphereImage:
    """The rows of y = (Q, lambda, s) where ``keep`` (n,) is True; elsewhere those of ``fill`` (a y of as
    many rows), NaN rows by default."""
    Q, radius, centre = image
    fill_Q, fill_radius, fill_centre = (np.nan, np.nan, np.nan) if fill is None else fill
    return SphereImage(
        np.where(keep[..., None, None], Q, fill_Q),
        np.where(keep, radius, fill_radius),
        np.where(keep[..., None], centre, fill_centre),
    )


def visibility(target_in_camera: Pose, rho: float) -> np.ndarray:
    """Eq. (8): nu(H) = (d - rho r3) . r3 (n,); the mark is seen (H in V) iff nu > 0."""
    r3 = target_in_camera.R[..., :, 2]
    return _dot(target_in_camera.d, r3) - rho * _dot(r3, r3)


def camera_map(target_in_camera: Pose, rho: float) -> SphereImage:
    """Eqs. (6)-(12): c(H) = (Q, lambda, s) of the marked sphere at poses H (n,).

    lambda = rho / ||d||, s = d / ||d|| (6); q1 = pi(b), b = d - rho r3, and q2 = Gamma_q1 r2
    normalised (10), q3 = q1 x q2 (11). c is defined on V (eq. 8): rows where the mark is
    hidden (nu(H) <= 0) are NaN.
    """
    R, d = target_in_camera.R, target_in_camera.d
    mark = d - rho * R[..., :, 2]  # b = d - rho r3
    radius = apparent_radius(target_in_camera, rho)
    image = SphereImage(mark_arrow_frame(mark, R[..., :, 1]), radius, d * (radius / rho)[..., None])
    return masked_image(image, visibility(target_in_camera, rho) > 0.0)


def apparent_radius(target_in_camera: Pose, rho: float) -> np.ndarray:
    """Eq. (6): lambda = rho / ||d|| (n,), the sine of the sphere's angular radius seen from the pinhole."""
    return rho / np.linalg.norm(target_in_camera.d, axis=-1)


def mark_arrow_frame(mark_ray: np.ndarray, arrow_ray: np.ndarray) -> np.ndarray:
    """Q = [q1 q2 q1 x q2] (n, 3, 3) from rays (n, 3) through the mark and through a point on the arrow's line.

    Eqs. (10)-(11) with eq. (5): q1 = pi(b), and for any p = b + t a (t > 0),
    Gamma_q1 (p - b) = t Gamma_q1 a is parallel to Gamma_q1 pi(p), so q2 needs only the rays.
    """
    q1 = _unit(mark_ray)
    return _rotation(q1, _unit(arrow_ray - _scaled(_dot(q1, arrow_ray), q1)))


def _mark_geometry(q1: np.ndarray, radius: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cos(phi) = s . q1 and sqrt(lambda^2 - sin^2 phi) (Appendix I-C, eq. 44)."""
    q1_x_s = cross(q1, s)
    return _dot(q1, s), np.sqrt(np.maximum(radius * radius - _dot(q1_x_s, q1_x_s), 0.0))


def mark_distance(Q: np.ndarray, radius: np.ndarray, centre: np.ndarray, rho: float) -> np.ndarray:
    """Eq. (44): ||b|| (n,), the distance from the pinhole to the mark, from the image y."""
    return _distance_to_mark(*_mark_geometry(Q[..., :, 0], radius, centre), radius, rho)


def _distance_to_mark(cos_phi: np.ndarray, root: np.ndarray, radius: np.ndarray, rho: float) -> np.ndarray:
    """Eq. (44): ||b|| = rho / lambda (cos phi - sqrt(lambda^2 - sin^2 phi)), phi the angle between q1 and s."""
    return rho / radius * (cos_phi - root)


def camera_map_inverse(Q: np.ndarray, radius: np.ndarray, centre: np.ndarray, rho: float) -> Pose:
    """Eq. (46): H = c^-1(Q, lambda, s) (n,) for y in Y (13).

    d = rho / lambda s; b = ||b|| q1 with ||b|| of (44), so r3 = (d - b) / rho =
    (s - (cos phi - root) q1) / lambda; r2 lies in the plane of q1 and q2, at
    r2 = (q2 - delta q1) / ||.||, delta = (r3 . q2) / (r3 . q1) making it orthogonal to r3 (55);
    r1 = r2 x r3.
    """
    q1, q2 = Q[..., :, 0], Q[..., :, 1]
    d = _scaled(rho / radius, centre)
    r3 = (d - _scaled(mark_distance(Q, radius, centre, rho), q1)) / rho  # (d - b) / rho, b = ||b|| q1
    delta = _dot(r3, q2) / _dot(r3, q1)  # eq. (55)
    r2 = _unit(q2 - _scaled(delta, q1))
    R = np.stack([cross(r2, r3), r2, r3], axis=-1)
    return Pose(R, d)


def _image_jacobian_blocks(
    Q: np.ndarray, radius: np.ndarray, centre: np.ndarray, rho: float
) -> tuple[np.ndarray, np.ndarray]:
    """C(y) (18) split into its omega columns and its v columns, (n, 7, 3) each."""
    q1, q2, q3 = Q[..., :, 0], Q[..., :, 1], Q[..., :, 2]
    s = centre
    cos_phi, root = _mark_geometry(q1, radius, s)
    inv_beta = 1.0 / _distance_to_mark(cos_phi, root, radius, rho)  # 1 / ||b||, eq. (44)
    delta_b = _dot(s, q2) / root * inv_beta  # delta / ||b||, eq. (62)
    xi_v = (  # (delta q1 q3^T - q2 q3^T + q3 q2^T) / ||b||, eq. (63)
        delta_b[..., None, None] * _outer(q1, q3) + inv_beta[..., None, None] * (_outer(q3, q2) - _outer(q2, q3))
    )
    lambda_v = _scaled(-radius * radius / rho, s)[..., None, :]  # eq. (48)
    s_v = (radius / rho)[..., None, None] * (np.eye(3) - _outer(s, s))  # eq. (49)
    identity = np.broadcast_to(np.eye(3), xi_v.shape)
    omega_columns = np.concatenate([identity, np.zeros_like(lambda_v), -hat(s)], axis=-2)  # xi = omega + ...; -s^ omega
    v_columns = np.concatenate([xi_v, lambda_v, s_v], axis=-2)
    return omega_columns, v_columns


def image_jacobian(Q: np.ndarray, radius: np.ndarray, centre: np.ndarray, rho: float) -> np.ndarray:
    """Eq. (18): C(y) (n, 7, 6), (xi, lambda_dot, s_dot) = C(y) (omega, v) in paper order (omega, v).

    Rows: xi = omega + (delta q1 q3^T - q2 q3^T + q3 q2^T) v / ||b|| (63),
    lambda_dot = -lambda^2 / rho s . v (48), s_dot = -s^ omega + lambda / rho (I - s s^T) v (49).
    """
    return np.concatenate(_image_jacobian_blocks(Q, radius, centre, rho), axis=-1)


def image_jacobian_camera(Q: np.ndarray, radius: np.ndarray, centre: np.ndarray, rho: float) -> np.ndarray:
    """C(y) for the camera body twist: (xi, lambda_dot, s_dot) = C_cam (v_c, w_c), (n, 7, 6).

    C_cam = C PAPER_FROM_CAMERA_TWIST, i.e. columns (-C_v, -C_omega).
    """
    omega_columns, v_columns = _image_jacobian_blocks(Q, radius, centre, rho)
    return -np.concatenate([v_columns, omega_columns], axis=-1)


@dataclass(frozen=True)
class SafeSet:
    """Eq. (26): Y_safe = {lambda in [lambda_min, lambda_max], s . e3 >= cos theta,
    q1 . s >= sqrt(1 - (lambda - epsilon)^2)}.

    Besides the paper's 0 < theta < pi/2 and 0 < epsilon < lambda_min < lambda_max < 1,
    the inverse f^-1 (30) divides by q1 . e3, so the mark must stay in front of
    the camera: theta + asin(lambda_max - epsilon) < pi/2 is required as well.
    """

    theta: float
    lambda_min: float
    lambda_max: float
    epsilon: float

    def __post_init__(self) -> None:
        if not 0.0 < self.theta < 0.5 * math.pi:
            raise ValueError(f"theta: {self.theta:g} rad; the safe set's cone needs 0 < theta < pi/2 (radians)")
        if not 0.0 < self.epsilon < self.lambda_min < self.lambda_max < 1.0:
            culprit = ("epsilon" if not 0.0 < self.epsilon < self.lambda_min else
                       "lambda_max" if self.lambda_max >= 1.0 else "lambda_min")
            raise ValueError(
                f"{culprit}: the safe set needs 0 < epsilon < lambda_min < lambda_max < 1; got epsilon {self.epsilon:g}, "
                f"lambda_min {self.lambda_min:g}, lambda_max {self.lambda_max:g}"
            )
        if self.mark_cone_angle() >= 0.5 * math.pi:
            raise ValueError(
                f"theta: the safe set needs theta + asin(lambda_max - epsilon) < pi/2; got {self.mark_cone_angle():.4g} rad "
                "(a smaller theta or lambda_max)"
            )

    def contains(self, Q: np.ndarray, radius: np.ndarray, centre: np.ndarray) -> np.ndarray:
        """y in Y_safe (26), (n,) bool; False for NaN rows."""
        margin = radius - self.epsilon
        mark_inside = _dot(Q[..., :, 0], centre) >= np.sqrt(np.clip(1.0 - margin * margin, 0.0, None))
        radius_inside = (self.lambda_min <= radius) & (radius <= self.lambda_max)
        return radius_inside & (centre[..., 2] >= math.cos(self.theta)) & mark_inside

    def mark_cone_angle(self) -> float:
        """Largest angle between the mark q1 and the optical axis over Y_safe (rad)."""
        return self.theta + math.asin(self.lambda_max - self.epsilon)

    def widest_radius(self, half_angle: float) -> float:
        """Fig. 2: the largest lambda_max for which the sphere's whole image stays inside a field of view cone of
        ``half_angle`` (rad), sin(psi - theta): its outline's angular radius asin(lambda) plus its centre's angle
        (at most theta) reach at most psi. Not positive where theta >= psi."""
        return math.sin(half_angle - self.theta)


def _centre_basis(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. (29): x1 = s x e2 / ||s x e2||, x2 = s x x1, and varsigma = ||s x e2||."""
    varsigma = np.sqrt(s[..., 0] * s[..., 0] + s[..., 2] * s[..., 2])
    x1 = _scaled(1.0 / varsigma, np.stack([-s[..., 2], np.zeros_like(varsigma), s[..., 0]], axis=-1))  # s x e2
    return x1, cross(s, x1), varsigma


def model_map(Q: np.ndarray, radius: np.ndarray, centre: np.ndarray, safe: SafeSet) -> np.ndarray:
    """Eqs. (28)-(29): z = f(y) = (v1, v2, alpha, zeta, u1, u2) in Z, (n, 6).

    v = (q1 . x1, q1 . x2) / (lambda - epsilon), alpha = atan2(q22, q21),
    zeta = (2 lambda - lambda_max - lambda_min) / (lambda_max - lambda_min), u = (s1, s2) / sin(theta).
    """
    q1, q2 = Q[..., :, 0], Q[..., :, 1]
    x1, x2, _ = _centre_basis(centre)
    margin = radius - safe.epsilon
    span = safe.lambda_max - safe.lambda_min
    return np.stack(
        [
            _dot(q1, x1) / margin,
            _dot(q1, x2) / margin,
            np.arctan2(q2[..., 1], q2[..., 0]),
            (2.0 * radius - safe.lambda_max - safe.lambda_min) / span,
            centre[..., 0] / math.sin(safe.theta),
            centre[..., 1] / math.sin(safe.theta),
        ],
        axis=-1,
    )


def model_map_inverse(z: np.ndarray, safe: SafeSet) -> SphereImage:
    """Eq. (30): y = f^-1(z) for z (n, 6) in Z.

    s = (u sin theta, sqrt(1 - |u|^2 sin^2 theta)), lambda from zeta, q1 = (lambda - epsilon)
    (v1 x1 + v2 x2) + sqrt(1 - |v|^2 (lambda - epsilon)^2) s, and q2 the unit vector orthogonal
    to q1 whose (1, 2) components point along alpha: (cos a, sin a, -(q11 cos a + q12 sin a) / q13).
    """
    z = np.asarray(z, dtype=float)
    v1, v2, alpha, zeta, u1, u2 = np.moveaxis(z, -1, 0)
    sin_theta = math.sin(safe.theta)
    s = np.stack([u1 * sin_theta, u2 * sin_theta, np.sqrt(1.0 - (u1 * u1 + u2 * u2) * sin_theta**2)], axis=-1)
    radius = 0.5 * ((safe.lambda_max - safe.lambda_min) * zeta + safe.lambda_max + safe.lambda_min)
    margin = radius - safe.epsilon
    x1, x2, _ = _centre_basis(s)
    along_s = np.sqrt(1.0 - (v1 * v1 + v2 * v2) * margin * margin)
    q1 = _scaled(v1 * margin, x1) + _scaled(v2 * margin, x2) + _scaled(along_s, s)
    cos_alpha, sin_alpha = np.cos(alpha), np.sin(alpha)
    q2_z = -(q1[..., 0] * cos_alpha + q1[..., 1] * sin_alpha) / q1[..., 2]  # q1 . q2 = 0
    q2 = _unit(np.stack([cos_alpha, sin_alpha, q2_z], axis=-1))
    return SphereImage(_rotation(q1, q2), radius, s)


def model_jacobian(Q: np.ndarray, radius: np.ndarray, centre: np.ndarray, safe: SafeSet) -> np.ndarray:
    """Eq. (31), derived again: F(y) = T_y f (n, 6, 7), z_dot = F(y) (xi, lambda_dot, s_dot).

    With Qdot = xi^ Q, x1 = (s x e2)/varsigma, x2 = s x x1, m = lambda - epsilon:
      v1 row:    ((q1 x x1)/m, -(q1.x1)/m^2, (e2 x q1 + (q1.x1)(x1 x e2))/(m varsigma))
      v2 row:    ((q1 x x2)/m, -(q1.x2)/m^2,
                  (x1 x q1)/m + (e2 x (q1 x s) + (q1.x2)(x1 x e2))/(m varsigma))
      alpha row: ((q2 x (e3 x q2))/(q21^2 + q22^2), 0, 0)
      zeta row:  (0, 2/(lambda_max - lambda_min), 0)
      u rows:    (0, 0, csc(theta) e1) and (0, 0, csc(theta) e2)
    The print's u rows read "cos theta e1^T"; u = (s1, s2) / sin(theta) (28), theta the safe cone's constant angle,
    has du/ds = csc(theta) (e1, e2)^T exactly, which the finite-difference test checks: the print's cos is csc.
    The s columns act on s_dot in T_s S^2 (they extend f off the sphere by the same formulas).
    """
    q1, q2 = Q[..., :, 0], Q[..., :, 1]
    s = centre
    x1, x2, varsigma = _centre_basis(s)
    m = radius - safe.epsilon
    a1, a2 = _dot(q1, x1), _dot(q1, x2)
    q1_x_x1, q1_x_x2, q1_x_s = np.moveaxis(cross(q1[..., None, :], np.stack([x1, x2, s], axis=-2)), -2, 0)
    e2_x_q1, e2_x_q1_x_s, e2_x_x1 = np.moveaxis(cross(_E2, np.stack([q1, q1_x_s, x1], axis=-2)), -2, 0)
    m_varsigma = m * varsigma
    v1_s = _scaled(1.0 / m_varsigma, e2_x_q1 - _scaled(a1, e2_x_x1))  # x1 x e2 = -e2 x x1
    v2_s = _scaled(-1.0 / m, q1_x_x1) + _scaled(1.0 / m_varsigma, e2_x_q1_x_s - _scaled(a2, e2_x_x1))
    alpha_xi = _scaled(1.0 / (q2[..., 0] ** 2 + q2[..., 1] ** 2), cross(q2, cross(_E3, q2)))
    F = np.zeros(np.shape(radius) + (6, 7))
    F[..., 0, 0:3] = _scaled(1.0 / m, q1_x_x1)
    F[..., 0, 3] = -a1 / (m * m)
    F[..., 0, 4:7] = v1_s
    F[..., 1, 0:3] = _scaled(1.0 / m, q1_x_x2)
    F[..., 1, 3] = -a2 / (m * m)
    F[..., 1, 4:7] = v2_s
    F[..., 2, 0:3] = alpha_xi
    F[..., 3, 3] = 2.0 / (safe.lambda_max - safe.lambda_min)
    F[..., 4, 4] = F[..., 5, 5] = 1.0 / math.sin(safe.theta)
    return F


def sphere_jacobian_camera(
    Q: np.ndarray, radius: np.ndarray, centre: np.ndarray, rho: float, safe: SafeSet
) -> np.ndarray:
    """J for the camera body twist: z_dot = J_cam (v_c, w_c), J_cam = F C_cam (n, 6, 6)."""
    return model_jacobian(Q, radius, centre, safe) @ image_jacobian_camera(Q, radius, centre, rho)


@functools.cache
def _pairs(count: int) -> tuple[np.ndarray, np.ndarray]:
    """The index pairs (i, j), i < j, of ``count`` items."""
    return np.triu_indices(count, k=1)


def approximate_sphere_image(rays: np.ndarray, mark: int = 0, arrow: int = 1) -> SphereImage:
    """Eqs. (38)-(41): y from the unit rays pi(p_i) (n, P, 3) of a point cloud.

    lambda is half the largest chord between two rays (38) (|a - b|^2 = 2 - 2 a . b for unit rays),
    s the normalised mean ray (39), and (q1, q2) = T^1 pi(p_mark, p_arrow - p_mark) (40)-(41),
    which needs only the rays: Gamma_q1 (p2 - p1) is parallel to Gamma_q1 pi(p2) (eq. 5).
    """
    rays = np.asarray(rays, dtype=float)
    first, second = _pairs(rays.shape[-2])
    cosines = (rays @ np.swapaxes(rays, -1, -2))[..., first, second]
    radius = 0.5 * np.sqrt(np.maximum(2.0 - 2.0 * np.min(cosines, axis=-1), 0.0))
    centre = _unit(np.sum(rays, axis=-2))
    return SphereImage(mark_arrow_frame(rays[..., mark, :], rays[..., arrow, :]), radius, centre)
