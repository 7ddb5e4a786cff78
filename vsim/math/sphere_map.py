"""Paper 001's camera map of a marked sphere, its Jacobians, safe set and model space.

The target is a sphere of radius rho with a mark b = -rho e3 and an arrow
a = e2 tangent at b (body frame). For H = (R, d), the target in the camera
frame, the image is y = c(H) = (Q, lambda, s) (eqs. 6-12) with Q = [q1 q2 q3].
Here y is passed as three arguments ``(Q, radius, centre)``: the 3x3 rotation Q,
lambda and the unit 3-vector s.

Velocity conventions. The paper's velocities of H are the right (spatial)
trivialisation (eq. 15): Hdot H^-1 = [omega^ v; 0 0], ordered (omega, v).
:func:`image_jacobian` and :func:`sphere_jacobian` use that order. In vsim the
camera body moves with body twist xi_cam = (v_c, w_c) and dH/dt = -xi_cam^ H,
so (omega, v) = -(w_c, v_c) (paper eq. 19); the ``*_camera`` variants take the
camera twist directly. The image velocity is (xi, lambda_dot, s_dot) in R^7 with
xi = (Qdot Q^-1)^vee (eq. 17) and s_dot in T_s S^2 embedded in R^3.

The model space map f (28)-(29) sends the safe set (26) onto
Z = B x S^1 x [-1, 1] x B, z = (v1, v2, alpha, zeta, u1, u2).

The per-step functions work on Python floats internally: numpy's per-call
overhead dominates for 3-vectors, and controllers call these every step.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vsim.math.se3 import Pose

#: (omega, v) = PAPER_FROM_CAMERA_TWIST @ (v_c, w_c): eq. (19) in vsim's twist order.
PAPER_FROM_CAMERA_TWIST = np.block(
    [[np.zeros((3, 3)), -np.eye(3)], [-np.eye(3), np.zeros((3, 3))]]
)

SphereImage = tuple[np.ndarray, float, np.ndarray]  # (Q, lambda, s)


def _cross(a, b) -> list[float]:
    """Cross product of two 3-sequences of floats (np.cross is slow for single vectors)."""
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _dot(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _normalised(a) -> list[float]:
    norm = math.sqrt(_dot(a, a))
    return [a[0] / norm, a[1] / norm, a[2] / norm]


def _rotation(q1, q2) -> np.ndarray:
    """The rotation matrix with columns q1, q2 and q1 x q2 (eq. 11)."""
    q3 = _cross(q1, q2)
    return np.array([[q1[0], q2[0], q3[0]], [q1[1], q2[1], q3[1]], [q1[2], q2[2], q3[2]]])


def _columns(Q: np.ndarray) -> tuple[list[float], list[float], list[float]]:
    q1, q2, q3 = Q.T.tolist()
    return q1, q2, q3


def visibility(target_in_camera: Pose, rho: float) -> float:
    """Eq. (8): nu(H) = (d - rho r3) . r3; the mark is seen (H in V) iff nu > 0."""
    r3 = target_in_camera.R[:, 2].tolist()
    d = target_in_camera.d.tolist()
    return _dot(d, r3) - rho * _dot(r3, r3)


def camera_map(target_in_camera: Pose, rho: float) -> SphereImage:
    """Eqs. (6)-(12): c(H) = (Q, lambda, s) of the marked sphere; H must be visible (8)."""
    _, r2, r3 = target_in_camera.R.T.tolist()
    d = target_in_camera.d.tolist()
    mark = [d[i] - rho * r3[i] for i in range(3)]  # b = d - rho r3
    if _dot(mark, r3) <= 0.0:
        raise ValueError("camera_map: the mark is hidden (nu(H) <= 0, eq. 8): H is not in V")
    distance = math.sqrt(_dot(d, d))
    radius = rho / distance  # lambda, eq. (6)
    centre = np.array(d) / distance  # s, eq. (6)
    q1 = _normalised(mark)  # eq. (10)
    along = _dot(q1, r2)
    q2 = _normalised([r2[i] - along * q1[i] for i in range(3)])  # eq. (10): Gamma_q1 r2
    return _rotation(q1, q2), radius, centre


def in_image_space(Q: np.ndarray, radius: float, centre: np.ndarray) -> bool:
    """Eq. (13): y in Y, i.e. 0 < lambda < 1 and q1 . s > sqrt(1 - lambda^2)."""
    if not 0.0 < radius < 1.0:
        return False
    return float(Q[:, 0] @ centre) > math.sqrt(1.0 - radius * radius)


def _mark_geometry(q1, radius: float, s) -> tuple[float, float]:
    """cos(phi) = s . q1 and sqrt(lambda^2 - sin^2 phi) (Appendix I-C, eq. 44)."""
    q1_x_s = _cross(q1, s)
    root = math.sqrt(max(radius * radius - _dot(q1_x_s, q1_x_s), 0.0))
    return _dot(q1, s), root


def mark_distance(Q: np.ndarray, radius: float, centre: np.ndarray, rho: float) -> float:
    """Eq. (44): ||b||, the distance from the pinhole to the mark, from the image y."""
    cos_phi, root = _mark_geometry(Q[:, 0].tolist(), radius, centre.tolist())
    return rho / radius * (cos_phi - root)


def camera_map_inverse(Q: np.ndarray, radius: float, centre: np.ndarray, rho: float) -> Pose:
    """Eq. (46): H = c^-1(Q, lambda, s) for y in Y (13)."""
    q1, q2, _ = _columns(Q)
    s = centre.tolist()
    cos_phi, root = _mark_geometry(q1, radius, s)
    r3 = [(s[i] - (cos_phi - root) * q1[i]) / radius for i in range(3)]
    delta = _dot(r3, q2) / _dot(r3, q1)  # eq. (55)
    r2 = _normalised([q2[i] - delta * q1[i] for i in range(3)])
    r1 = _cross(r2, r3)
    R = np.array([[r1[0], r2[0], r3[0]], [r1[1], r2[1], r3[1]], [r1[2], r2[2], r3[2]]])
    return Pose(R, rho / radius * np.asarray(centre, dtype=float))


def _image_jacobian_blocks(Q: np.ndarray, radius: float, centre: np.ndarray, rho: float):
    """The rows of C(y) (18) split into omega columns and v columns (lists of 3 floats)."""
    q1, q2, q3 = _columns(Q)
    s0, s1, s2 = s = centre.tolist()
    cos_phi, root = _mark_geometry(q1, radius, s)
    inv_beta = radius / (rho * (cos_phi - root))  # 1 / ||b||, eq. (44)
    delta_b = _dot(s, q2) / root * inv_beta  # delta / ||b||, eq. (62)
    xi_v = [  # (delta q1 q3^T - q2 q3^T + q3 q2^T) / ||b||, eq. (63)
        [delta_b * q1[i] * q3[j] + inv_beta * (q3[i] * q2[j] - q2[i] * q3[j]) for j in range(3)]
        for i in range(3)
    ]
    k_lambda = -radius * radius / rho  # eq. (48)
    k_s = radius / rho  # eq. (49)
    omega_columns = [
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, 0.0],
        [0.0, s2, -s1],  # -s^ omega
        [-s2, 0.0, s0],
        [s1, -s0, 0.0],
    ]
    v_columns = [
        *xi_v,
        [k_lambda * s0, k_lambda * s1, k_lambda * s2],
        [k_s * (1.0 - s0 * s0), -k_s * s0 * s1, -k_s * s0 * s2],
        [-k_s * s1 * s0, k_s * (1.0 - s1 * s1), -k_s * s1 * s2],
        [-k_s * s2 * s0, -k_s * s2 * s1, k_s * (1.0 - s2 * s2)],
    ]
    return omega_columns, v_columns


def image_jacobian(Q: np.ndarray, radius: float, centre: np.ndarray, rho: float) -> np.ndarray:
    """Eq. (18): C(y), (xi, lambda_dot, s_dot) = C(y) (omega, v); 7x6, paper order (omega, v).

    Rows: xi = omega + (delta q1 q3^T - q2 q3^T + q3 q2^T) v / ||b|| (63),
    lambda_dot = -lambda^2 / rho s . v (48), s_dot = -s^ omega + lambda / rho (I - s s^T) v (49).
    """
    omega_columns, v_columns = _image_jacobian_blocks(Q, radius, centre, rho)
    return np.array([w + v for w, v in zip(omega_columns, v_columns)])


def image_jacobian_camera(Q: np.ndarray, radius: float, centre: np.ndarray, rho: float) -> np.ndarray:
    """C(y) for the camera body twist: (xi, lambda_dot, s_dot) = C_cam (v_c, w_c).

    C_cam = C PAPER_FROM_CAMERA_TWIST, i.e. columns (-C_v, -C_omega).
    """
    omega_columns, v_columns = _image_jacobian_blocks(Q, radius, centre, rho)
    return -np.array([v + w for w, v in zip(omega_columns, v_columns)])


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
            raise ValueError("safe set: theta must lie in (0, pi/2)")
        if not 0.0 < self.epsilon < self.lambda_min < self.lambda_max < 1.0:
            raise ValueError("safe set: need 0 < epsilon < lambda_min < lambda_max < 1")
        if self.mark_cone_angle() >= 0.5 * math.pi:
            raise ValueError("safe set: need theta + asin(lambda_max - epsilon) < pi/2")

    def contains(self, Q: np.ndarray, radius: float, centre: np.ndarray) -> bool:
        """y in Y_safe (26)."""
        if not self.lambda_min <= radius <= self.lambda_max:
            return False
        s = centre.tolist()
        if s[2] < math.cos(self.theta):
            return False
        margin = radius - self.epsilon
        return _dot(Q[:, 0].tolist(), s) >= math.sqrt(1.0 - margin * margin)

    def mark_cone_angle(self) -> float:
        """Largest angle between the mark q1 and the optical axis over Y_safe (rad)."""
        return self.theta + math.asin(self.lambda_max - self.epsilon)


def _centre_basis(s) -> tuple[list[float], list[float], float]:
    """Eq. (29): x1 = s x e2 / ||s x e2||, x2 = s x x1, and varsigma = ||s x e2||."""
    varsigma = math.sqrt(s[0] * s[0] + s[2] * s[2])
    x1 = [-s[2] / varsigma, 0.0, s[0] / varsigma]  # s x e2 = (-s3, 0, s1)
    return x1, _cross(s, x1), varsigma


def model_map(Q: np.ndarray, radius: float, centre: np.ndarray, safe: SafeSet) -> np.ndarray:
    """Eqs. (28)-(29): z = f(y) = (v1, v2, alpha, zeta, u1, u2) in Z."""
    q1, q2, _ = _columns(Q)
    s = centre.tolist()
    x1, x2, _ = _centre_basis(s)
    margin = radius - safe.epsilon
    sin_theta = math.sin(safe.theta)
    return np.array(
        [
            _dot(q1, x1) / margin,
            _dot(q1, x2) / margin,
            math.atan2(q2[1], q2[0]),
            (2.0 * radius - safe.lambda_max - safe.lambda_min) / (safe.lambda_max - safe.lambda_min),
            s[0] / sin_theta,
            s[1] / sin_theta,
        ]
    )


def model_map_inverse(z: np.ndarray, safe: SafeSet) -> SphereImage:
    """Eq. (30): y = f^-1(z) for z in Z."""
    v1, v2, alpha, zeta, u1, u2 = np.asarray(z, dtype=float).tolist()
    sin_theta = math.sin(safe.theta)
    s = [u1 * sin_theta, u2 * sin_theta, math.sqrt(1.0 - (u1 * u1 + u2 * u2) * sin_theta**2)]
    radius = 0.5 * ((safe.lambda_max - safe.lambda_min) * zeta + safe.lambda_max + safe.lambda_min)
    margin = radius - safe.epsilon
    x1, x2, _ = _centre_basis(s)
    along_s = math.sqrt(1.0 - (v1 * v1 + v2 * v2) * margin * margin)
    q1 = [v1 * margin * x1[i] + v2 * margin * x2[i] + along_s * s[i] for i in range(3)]
    c, sn = math.cos(alpha), math.sin(alpha)
    q2 = _normalised([c, sn, -(q1[0] * c + q1[1] * sn) / q1[2]])
    return _rotation(q1, q2), radius, np.array(s)


def model_jacobian(Q: np.ndarray, radius: float, centre: np.ndarray, safe: SafeSet) -> np.ndarray:
    """Eq. (31), derived again: F(y) = T_y f, z_dot = F(y) (xi, lambda_dot, s_dot); 6x7.

    With Qdot = xi^ Q, x1 = (s x e2)/varsigma, x2 = s x x1, m = lambda - epsilon:
      v1 row:    ((q1 x x1)/m, -(q1.x1)/m^2, (e2 x q1 + (q1.x1)(x1 x e2))/(m varsigma))
      v2 row:    ((q1 x x2)/m, -(q1.x2)/m^2,
                  (x1 x q1)/m + (e2 x (q1 x s) + (q1.x2)(x1 x e2))/(m varsigma))
      alpha row: ((q2 x (e3 x q2))/(q21^2 + q22^2), 0, 0)
      zeta row:  (0, 2/(lambda_max - lambda_min), 0)
      u rows:    (0, 0, csc(theta) e1) and (0, 0, csc(theta) e2)
    The s columns act on s_dot in T_s S^2 (they extend f off the sphere by the same formulas).
    """
    q1, q2, _ = _columns(Q)
    s = centre.tolist()
    x1, x2, varsigma = _centre_basis(s)
    m = radius - safe.epsilon
    a1, a2 = _dot(q1, x1), _dot(q1, x2)
    x1_x_e2 = (-x1[2], 0.0, x1[0])
    e2_x_q1 = (q1[2], 0.0, -q1[0])
    q1_x_s = _cross(q1, s)
    e2_x_q1_x_s = (q1_x_s[2], 0.0, -q1_x_s[0])
    x1_x_q1 = _cross(x1, q1)
    m_vs = m * varsigma
    v1_s = [(e2_x_q1[i] + a1 * x1_x_e2[i]) / m_vs for i in range(3)]
    v2_s = [x1_x_q1[i] / m + (e2_x_q1_x_s[i] + a2 * x1_x_e2[i]) / m_vs for i in range(3)]
    alpha_xi = _cross(q2, (-q2[1], q2[0], 0.0))  # q2 x (e3 x q2)
    alpha_scale = 1.0 / (q2[0] * q2[0] + q2[1] * q2[1])
    csc_theta = 1.0 / math.sin(safe.theta)
    return np.array(
        [
            [*(c / m for c in _cross(q1, x1)), -a1 / (m * m), *v1_s],
            [*(c / m for c in _cross(q1, x2)), -a2 / (m * m), *v2_s],
            [*(c * alpha_scale for c in alpha_xi), 0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 2.0 / (safe.lambda_max - safe.lambda_min), 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, csc_theta, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 0.0, csc_theta, 0.0],
        ]
    )


def sphere_jacobian(
    Q: np.ndarray, radius: float, centre: np.ndarray, rho: float, safe: SafeSet
) -> np.ndarray:
    """Eq. (32): J(y) = F(y) C(y), z_dot = J (omega, v); 6x6, paper order (omega, v)."""
    return model_jacobian(Q, radius, centre, safe) @ image_jacobian(Q, radius, centre, rho)


def sphere_jacobian_camera(
    Q: np.ndarray, radius: float, centre: np.ndarray, rho: float, safe: SafeSet
) -> np.ndarray:
    """J for the camera body twist: z_dot = J_cam (v_c, w_c), J_cam = F C_cam."""
    return model_jacobian(Q, radius, centre, safe) @ image_jacobian_camera(Q, radius, centre, rho)


def approximate_sphere_image(rays: np.ndarray, mark: int = 0, arrow: int = 1) -> SphereImage:
    """Eqs. (38)-(41): y from unit rays pi(p_i) (N, 3) of a point cloud.

    lambda is half the largest chord between two rays (38), s the normalised mean
    ray (39), and (q1, q2) = T^1 pi(p_mark, p_arrow - p_mark) (40)-(41), which
    needs only the rays: Gamma_q1 (p2 - p1) is parallel to Gamma_q1 pi(p2) (eq. 5).
    """
    rays = np.asarray(rays, dtype=float).tolist()
    smallest_cosine = min(_dot(a, b) for i, a in enumerate(rays) for b in rays[i + 1 :])
    radius = 0.5 * math.sqrt(max(2.0 - 2.0 * smallest_cosine, 0.0))  # |a - b|^2 = 2 - 2 a.b
    total = [sum(ray[k] for ray in rays) for k in range(3)]
    centre = np.array(_normalised(total))
    return mark_arrow_frame(rays[mark], rays[arrow]), radius, centre


def mark_arrow_frame(mark_ray, arrow_ray) -> np.ndarray:
    """Q = [q1 q2 q1 x q2] from a ray through the mark and one through a point on the arrow's line.

    Eqs. (10)-(11) with eq. (5): q1 = pi(b), and for any p = b + t a (t > 0),
    Gamma_q1 (p - b) = t Gamma_q1 a is parallel to Gamma_q1 pi(p), so q2 needs only the rays.
    """
    q1 = _normalised([float(v) for v in mark_ray])
    arrow = [float(v) for v in arrow_ray]
    along = _dot(q1, arrow)
    q2 = _normalised([arrow[i] - along * q1[i] for i in range(3)])
    return _rotation(q1, q2)
