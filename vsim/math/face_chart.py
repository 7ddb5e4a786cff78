"""Paper 000's chart of SE(3) for a polyhedron face, the maps b1, b2 and its navigation function.

The chart (Appendix B, eqs. 11-12) is ``h(q) = h1 h2 h3``: ``h1`` offsets the origin
by ``apex_offset`` (the paper's varrho) along the optical axis, ``h2`` places the
face centre at spherical coordinates ``(q1, q2, q3)`` about that apex and ``h3``
turns the face by the Euler angles ``(q4, q5, q6)``:

    T = varrho e3 + q1 u(q2, q3),  u = (sin q2 cos q3, sin q3, cos q2 cos q3),
    R = A(a, e) B(q4, q5, q6),     A(a, e) = Ry(a) Rx(-e),  B = Rx(-q4) Ry(-q5) Rz(-q6).

``A(q2, q3)`` is the paper's R2 (its third column is u) and ``B`` its R3 (the printed
factors are the transposes of the usual elementary rotations).

Corrections to the printed text, checked in tests/test_face_chart.py:

* The disk radius rho and the apex offset varrho differ. A body-centred sphere of
  radius rho lies inside the FOV pyramid for every centre in the cone with apex
  ``varrho e3`` when ``varrho sin(beta_min) >= rho`` (``varrho sin(beta)`` is the distance
  between a side plane and its shift), so ``apex_offset >= rho / sin(smallest half-FOV)``. With
  varrho = rho as printed, V' holds poses whose features leave the image.
* Table 1's alpha and gamma are half-angles: ``|q2| < alpha`` (horizontal half-FOV)
  and ``|q3| < gamma`` with ``tan gamma = cos alpha tan beta`` (beta the vertical
  half-FOV): gamma is the elevation of the image's corner ray, so the rectangle
  ``|q2| < alpha, |q3| < gamma`` lies inside the pyramid (``y/z = tan q3 / cos q2``).
* Facing (``T . r3 > 0``). With the printed ``A(q2, q3)`` the box ``|q4|, |q5| < pi/2``
  makes the face normal point at the cone apex, not at the camera, so the printed
  V' is not inside F. Two remedies, chosen by ``rotation_reference``:

  - ``'line_of_sight'`` (default): ``A(a, e)`` takes the angles of the line of sight
    from the pinhole, ``a = atan2(Tx, Tz)``, ``e = atan2(Ty, hypot(Tx, Tz))``.
    Then ``T . r3 = |T| cos q4 cos q5`` and the box ``|q4|, |q5| < pi/2`` is exactly
    the facing set: the chart covers all of ``W' n F`` (Proposition 1's V').
  - ``'apex'``: Appendix B verbatim (``a, e = q2, q3``) with ``|q4|, |q5| < q45_max``
    where ``cos^2 q45_max = sin psi_max``, ``cos psi_max = cos alpha cos gamma``: psi_max,
    the largest angle between the apex ray u and the optical axis, bounds the angle
    between u and T (T lies between e3 and u), and the angle between r3 and u is at
    most ``acos(cos q4 cos q5)``, so the smaller box implies facing.

``b1`` (eq. 4) scales the box onto ``(-1, 1)^5 x S^1``, using ``(q1 - s)/(q1 + s)``
with the length scale ``s = q1_scale`` (the paper's (q1 - 1)/(q1 + 1): s = 1 m); ``b2`` (eqs. 5-6) moves the
goal to the origin; the NF is eqs. (2)-(3) and ``phi_bar o h = phi o b2 o b1`` (eq. 7).

Velocities: with ``H = h(q)`` and the camera body twist ``xi = (v, w)``,
``dH/dt = -xi^ H`` gives ``w = -omega_s`` and ``v = -dT/dt - w x T``, where
``omega_s = vee(dR/dt R^T)``; hence ``xi = M(q) qdot`` with
``M = [[-J_T - hat(T) J_w], [-J_w]]`` (:meth:`FaceChart.twist_jacobian`). A generalized
force ``tau`` on q is the camera wrench ``F = M^-T tau`` (equal power: ``F . xi = tau . qdot``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vsim.math.se3 import Pose

ROTATION_REFERENCES = ("line_of_sight", "apex")

Vector3 = tuple[float, float, float]


def reference_rotation(a: float, e: float) -> np.ndarray:
    """``Ry(a) Rx(-e)``: the paper's R2, whose third column points at azimuth a, elevation e."""
    return np.array(_reference_rows(a, e))


def _reference_rows(a: float, e: float) -> tuple[Vector3, Vector3, Vector3]:
    ca, sa, ce, se = math.cos(a), math.sin(a), math.cos(e), math.sin(e)
    return (ca, -sa * se, sa * ce), (0.0, ce, se), (-sa, -ca * se, ca * ce)


def euler_rotation(q4: float, q5: float, q6: float) -> np.ndarray:
    """The paper's R3 = Rx(-q4) Ry(-q5) Rz(-q6)."""
    c4, s4, c5, s5 = math.cos(q4), math.sin(q4), math.cos(q5), math.sin(q5)
    c6, s6 = math.cos(q6), math.sin(q6)
    return np.array(
        [
            [c5 * c6, c5 * s6, -s5],
            [s4 * s5 * c6 - c4 * s6, s4 * s5 * s6 + c4 * c6, s4 * c5],
            [c4 * s5 * c6 + s4 * s6, c4 * s5 * s6 - s4 * c6, c4 * c5],
        ]
    )


def _euler_angles(B: np.ndarray) -> Vector3:
    """Inverse of :func:`euler_rotation` (for cos q5 > 0)."""
    b = B.tolist()
    q4 = math.atan2(b[1][2], b[2][2])
    q5 = math.atan2(-b[0][2], math.hypot(b[1][2], b[2][2]))
    q6 = math.atan2(b[0][1], b[0][0])
    return q4, q5, q6


def _line_of_sight_angles(tx: float, ty: float, tz: float) -> tuple[float, float]:
    return math.atan2(tx, tz), math.atan2(ty, math.hypot(tx, tz))


def _line_of_sight_gradients(tx: float, ty: float, tz: float) -> tuple[Vector3, Vector3]:
    """Gradients w.r.t. T of a = atan2(Tx, Tz) and e = atan2(Ty, hypot(Tx, Tz))."""
    rxz2 = tx * tx + tz * tz
    rxz = math.sqrt(rxz2)
    r2 = rxz2 + ty * ty
    return (tz / rxz2, 0.0, -tx / rxz2), (-ty * tx / (rxz * r2), rxz / r2, -ty * tz / (rxz * r2))


def _dot(u: Vector3, v: Vector3) -> float:
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


@dataclass(frozen=True)
class FaceChart:
    """The chart h of Appendix B for a camera's FOV pyramid and a feature disk of radius rho.

    ``horizontal_half_fov`` / ``vertical_half_fov`` are the smallest half-angles of
    the pyramid (``Camera.half_fov()``); ``apex_offset`` defaults to the smallest
    conservative value ``rho / sin(min half-angle)``.
    """

    horizontal_half_fov: float
    vertical_half_fov: float
    rho: float
    apex_offset: float | None = None
    rotation_reference: str = "line_of_sight"
    q1_scale: float = 1.0
    alpha: float = field(init=False)
    gamma: float = field(init=False)
    q45_max: float = field(init=False)

    def __post_init__(self) -> None:
        if self.rotation_reference not in ROTATION_REFERENCES:
            raise ValueError(
                f"rotation_reference: unknown '{self.rotation_reference}'; "
                f"accepted: {', '.join(ROTATION_REFERENCES)}"
            )
        if self.rho <= 0 or self.q1_scale <= 0:
            raise ValueError("rho and q1_scale must be positive")
        alpha = float(self.horizontal_half_fov)
        gamma = math.atan(math.cos(alpha) * math.tan(self.vertical_half_fov))
        if self.apex_offset is None:
            object.__setattr__(self, "apex_offset", self.min_apex_offset)
        if self.apex_offset <= 0:
            raise ValueError("apex_offset must be positive")
        object.__setattr__(self, "apex_offset", float(self.apex_offset))
        object.__setattr__(self, "alpha", alpha)
        object.__setattr__(self, "gamma", gamma)
        object.__setattr__(self, "q45_max", self._euler_bound(alpha, gamma))

    @classmethod
    def for_camera(cls, camera, rho: float, **options) -> "FaceChart":
        """Chart for any object with ``half_fov() -> (horizontal, vertical)`` (a vsim Camera)."""
        horizontal, vertical = camera.half_fov()
        return cls(horizontal, vertical, rho, **options)

    @property
    def min_apex_offset(self) -> float:
        """Smallest varrho that keeps the rho-disk in the FOV for all of V'."""
        return self.rho / math.sin(min(self.horizontal_half_fov, self.vertical_half_fov))

    def _euler_bound(self, alpha: float, gamma: float) -> float:
        if self.rotation_reference == "line_of_sight":
            return 0.5 * math.pi
        sin_psi_max = math.sin(math.acos(math.cos(alpha) * math.cos(gamma)))
        return math.acos(math.sqrt(sin_psi_max))

    @property
    def half_widths(self) -> tuple[float, float, float, float]:
        """Table 1's bounds on |q2|, ..., |q5| (q1 ranges over (0, inf))."""
        return self.alpha, self.gamma, self.q45_max, self.q45_max

    # --- the chart and its inverse -------------------------------------------------

    def _translation(self, q1: float, q2: float, q3: float) -> Vector3:
        c3 = math.cos(q3)
        return q1 * math.sin(q2) * c3, q1 * math.sin(q3), q1 * math.cos(q2) * c3 + self.apex_offset

    def translation(self, q: np.ndarray) -> np.ndarray:
        """T(q) = varrho e3 + q1 u(q2, q3)."""
        return np.array(self._translation(float(q[0]), float(q[1]), float(q[2])))

    def _reference_angles(self, q2: float, q3: float, T: Vector3) -> tuple[float, float]:
        if self.rotation_reference == "apex":
            return q2, q3
        return _line_of_sight_angles(*T)

    def from_coords(self, q: np.ndarray) -> Pose:
        """h(q), eqs. (11)-(12)."""
        q1, q2, q3, q4, q5, q6 = np.asarray(q, dtype=float).tolist()
        T = self._translation(q1, q2, q3)
        a, e = self._reference_angles(q2, q3, T)
        return Pose(reference_rotation(a, e) @ euler_rotation(q4, q5, q6), T)

    def to_coords(self, H: Pose) -> np.ndarray:
        """h^-1(H) in closed form; q2, q4, q6 in (-pi, pi], q3, q5 in [-pi/2, pi/2]."""
        tx, ty, tz = H.d.tolist()
        px, py, pz = tx, ty, tz - self.apex_offset
        q1 = math.sqrt(px * px + py * py + pz * pz)
        q2 = math.atan2(px, pz)
        q3 = math.atan2(py, math.hypot(px, pz))
        a, e = self._reference_angles(q2, q3, (tx, ty, tz))
        q4, q5, q6 = _euler_angles(reference_rotation(a, e).T @ H.R)
        return np.array([q1, q2, q3, q4, q5, q6])

    def in_domain(self, q: np.ndarray) -> bool:
        """q inside Table 1's box (with the corrected gamma and the facing bound on q4, q5)."""
        _, q2, q3, q4, q5, _ = q.tolist()
        return (
            q[0] > 0.0
            and abs(q2) < self.alpha
            and abs(q3) < self.gamma
            and abs(q4) < self.q45_max
            and abs(q5) < self.q45_max
        )

    def facing(self, H: Pose) -> bool:
        """Paper 000's F: T . r3 > 0."""
        return bool(H.d @ H.R[:, 2] > 0.0)

    # --- velocities ---------------------------------------------------------------

    def twist_jacobian(self, q: np.ndarray) -> np.ndarray:
        """6x6 M(q) with camera body twist xi = (v, w) = M(q) qdot, from dH/dt = -xi^ H.

        Columns: v_j = -dT/dq_j - T x (J_w)_j and w_j = -(J_w)_j, with omega_s = J_w qdot
        the spatial angular velocity of R = A(a, e) B(q4, q5, q6):
        omega_s = a' e_y - e' Ry(a) e_x + A (-q4' e_x - q5' Rx(-q4) e_y - q6' Rx(-q4) Ry(-q5) e_z).
        """
        q1, q2, q3, q4, q5, _ = np.asarray(q, dtype=float).tolist()
        T = self._translation(q1, q2, q3)
        d_translation = self._translation_columns(q1, q2, q3)
        a, e = self._reference_angles(q2, q3, T)
        ca, sa = math.cos(a), math.sin(a)
        columns_w = [
            (-ca * de, da, sa * de) for da, de in zip(*self._angle_derivatives(T, d_translation))
        ]
        (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = _reference_rows(a, e)
        c4, s4, c5, s5 = math.cos(q4), math.sin(q4), math.cos(q5), math.sin(q5)
        for x, y, z in ((-1.0, 0.0, 0.0), (0.0, -c4, s4), (s5, -s4 * c5, -c4 * c5)):  # A @ axis
            columns_w.append((a00 * x + a01 * y + a02 * z, a10 * x + a11 * y + a12 * z, a20 * x + a21 * y + a22 * z))
        # Inlined arithmetic (plain floats, no helper calls): column j is (w_j x T - dT/dq_j, -w_j).
        tx, ty, tz = T
        rows = []
        for j, (wx, wy, wz) in enumerate(columns_w):
            vx, vy, vz = wy * tz - wz * ty, wz * tx - wx * tz, wx * ty - wy * tx
            if j < 3:
                dx, dy, dz = d_translation[j]
                vx, vy, vz = vx - dx, vy - dy, vz - dz
            rows.append((vx, vy, vz, -wx, -wy, -wz))
        return np.array(rows).T

    @staticmethod
    def _translation_columns(q1: float, q2: float, q3: float) -> list[Vector3]:
        """dT/dq1, dT/dq2, dT/dq3."""
        c2, s2, c3, s3 = math.cos(q2), math.sin(q2), math.cos(q3), math.sin(q3)
        return [
            (s2 * c3, s3, c2 * c3),
            (q1 * c2 * c3, 0.0, -q1 * s2 * c3),
            (-q1 * s2 * s3, q1 * c3, -q1 * c2 * s3),
        ]

    def _angle_derivatives(self, T: Vector3, d_translation: list[Vector3]) -> tuple[Vector3, Vector3]:
        """Derivatives of the reference angles (a, e) w.r.t. (q1, q2, q3)."""
        if self.rotation_reference == "apex":
            return (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
        grad_a, grad_e = _line_of_sight_gradients(*T)
        return (
            tuple(_dot(grad_a, column) for column in d_translation),
            tuple(_dot(grad_e, column) for column in d_translation),
        )

    def qdot_from_twist(self, q: np.ndarray, twist: np.ndarray) -> np.ndarray:
        return np.linalg.solve(self.twist_jacobian(q), twist)

    def wrench_from_generalized_force(self, q: np.ndarray, force: np.ndarray) -> np.ndarray:
        """The camera wrench F = M^-T tau doing the same work as tau on q (F . xi = tau . qdot)."""
        return np.linalg.solve(self.twist_jacobian(q).T, force)

    # --- b1 (eq. 4) ---------------------------------------------------------------

    def _b1(self, q: list[float]) -> list[float]:
        s = self.q1_scale
        return [(q[0] - s) / (q[0] + s), q[1] / self.alpha, q[2] / self.gamma,
                q[3] / self.q45_max, q[4] / self.q45_max, q[5]]

    def _b1_derivative(self, q: list[float]) -> list[float]:
        s = self.q1_scale
        return [2.0 * s / (q[0] + s) ** 2, 1.0 / self.alpha, 1.0 / self.gamma,
                1.0 / self.q45_max, 1.0 / self.q45_max, 1.0]

    def b1(self, q: np.ndarray) -> np.ndarray:
        """Eq. (4): (a1..a5, q6), with a in (-1, 1)^5 exactly on the chart's box."""
        return np.array(self._b1(np.asarray(q, dtype=float).tolist()))

    def b1_derivative(self, q: np.ndarray) -> np.ndarray:
        """Diagonal of D b1."""
        return np.array(self._b1_derivative(np.asarray(q, dtype=float).tolist()))


# --- b2 (eqs. 5-6) and the NF (eqs. 2-3) -----------------------------------------------


def wrap_angle(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _b2(a: list[float], a_star: list[float]) -> list[float]:
    x = [(ai - si) / (1.0 - ai * si) for ai, si in zip(a[:5], a_star[:5])]
    x.append(wrap_angle(a[5] - a_star[5]))
    return x


def _b2_derivative(a: list[float], a_star: list[float]) -> list[float]:
    d = [(1.0 - si * si) / (1.0 - ai * si) ** 2 for ai, si in zip(a[:5], a_star[:5])]
    d.append(1.0)
    return d


def b2(a: np.ndarray, a_star: np.ndarray) -> np.ndarray:
    """Eq. (5): Moebius warp (a - a*) / (1 - a a*) of each interval coordinate, a6 - a6* on S^1."""
    return np.array(_b2(np.asarray(a, dtype=float).tolist(), np.asarray(a_star, dtype=float).tolist()))


def b2_derivative(a: np.ndarray, a_star: np.ndarray) -> np.ndarray:
    """Diagonal of D b2: (1 - a*^2) / (1 - a a*)^2 on the intervals, 1 on the angle."""
    return np.array(
        _b2_derivative(np.asarray(a, dtype=float).tolist(), np.asarray(a_star, dtype=float).tolist())
    )


def _inside(x: list[float]) -> bool:
    return all(abs(xi) < 1.0 for xi in x[:5])


def _nf_tilde(x: list[float]) -> float:
    numerator = sum(xi * xi for xi in x[:5]) + 1.0 - math.cos(x[5])
    return numerator / math.prod(1.0 - xi * xi for xi in x[:5])


def _nf_value(x: list[float]) -> float:
    if not _inside(x):
        return 1.0
    tilde = _nf_tilde(x)
    return tilde / (1.0 + tilde)


def _nf_gradient(x: list[float]) -> list[float]:
    if not _inside(x):
        return [0.0] * 6
    one_minus = [1.0 - xi * xi for xi in x[:5]]
    denominator = math.prod(one_minus)
    tilde = (sum(xi * xi for xi in x[:5]) + 1.0 - math.cos(x[5])) / denominator
    scale = 1.0 / (1.0 + tilde) ** 2
    # d phi~/dx_i = 2 x_i / D + phi~ 2 x_i / (1 - x_i^2),  d phi~/d theta = sin(theta) / D
    gradient = [scale * 2.0 * xi * (1.0 / denominator + tilde / om) for xi, om in zip(x[:5], one_minus)]
    gradient.append(scale * math.sin(x[5]) / denominator)
    return gradient


def nf_tilde(x: np.ndarray) -> float:
    """Eq. (2) at a model point (x1..x5, theta) inside the box."""
    return _nf_tilde(np.asarray(x, dtype=float).tolist())


def nf_value(x: np.ndarray) -> float:
    """Eq. (3): phi = phi~ / (1 + phi~), equal to 1 on and outside the boundary ||x||_inf = 1."""
    return _nf_value(np.asarray(x, dtype=float).tolist())


def nf_gradient(x: np.ndarray) -> np.ndarray:
    """Gradient of eq. (3) w.r.t. (x1..x5, theta); zero on and outside the boundary."""
    return np.array(_nf_gradient(np.asarray(x, dtype=float).tolist()))


class FaceNavigationFunction:
    """phi_bar = phi o b2 o b1 o h^-1 (eq. 7) for a goal pose, with its q-gradient and laws."""

    def __init__(self, chart: FaceChart, goal: Pose):
        self.chart = chart
        self.goal = goal
        self.goal_coords = chart.to_coords(goal)
        if not chart.in_domain(self.goal_coords):
            raise ValueError("the goal pose lies outside the chart's visible set V'")
        self.goal_model = chart.b1(self.goal_coords)
        self._goal_model = self.goal_model.tolist()

    def model_point(self, q: np.ndarray) -> np.ndarray:
        """b2 o b1 (q): the point of D^5 x S^1, the goal at the origin (eq. 6)."""
        return np.array(_b2(self.chart._b1(np.asarray(q, dtype=float).tolist()), self._goal_model))

    def value_q(self, q: np.ndarray) -> float:
        """(phi_bar o h)(q); 1 outside the chart's box."""
        if not self.chart.in_domain(q):
            return 1.0
        return _nf_value(_b2(self.chart._b1(q.tolist()), self._goal_model))

    def gradient_q(self, q: np.ndarray) -> np.ndarray:
        """D_q(phi_bar o h)(q), exact chain rule through the diagonal maps b1, b2."""
        if not self.chart.in_domain(q):
            return np.zeros(6)
        q_list = q.tolist()
        a = self.chart._b1(q_list)
        d_phi = _nf_gradient(_b2(a, self._goal_model))
        d_b2 = _b2_derivative(a, self._goal_model)
        d_b1 = self.chart._b1_derivative(q_list)
        return np.array([g * u * w for g, u, w in zip(d_phi, d_b2, d_b1)])

    def evaluate(self, q: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """(value_q(q), gradient_q(q), model_point(q)) with b1 and b2 evaluated once."""
        q_list = q.tolist()
        a = self.chart._b1(q_list)
        x = _b2(a, self._goal_model)
        if not self.chart.in_domain(q):
            return 1.0, np.zeros(6), np.array(x)
        d_phi = _nf_gradient(x)
        d_b2 = _b2_derivative(a, self._goal_model)
        d_b1 = self.chart._b1_derivative(q_list)
        gradient = np.array([g * u * w for g, u, w in zip(d_phi, d_b2, d_b1)])
        return _nf_value(x), gradient, np.array(x)

    def value(self, H: Pose) -> float:
        return self.value_q(self.chart.to_coords(H))

    def gradient(self, H: Pose) -> np.ndarray:
        return self.gradient_q(self.chart.to_coords(H))

    def descent_twist(self, q: np.ndarray, gain: float, gradient: np.ndarray | None = None) -> np.ndarray:
        """Eq. (8) qdot = -k D_q(phi_bar o h), as the camera body twist M(q) qdot.

        ``gradient``: D_q(phi_bar o h)(q) when the caller has it already (from :meth:`evaluate`).
        """
        gradient = self.gradient_q(q) if gradient is None else gradient
        return self.chart.twist_jacobian(q) @ (-gain * gradient)

    def damped_wrench(
        self,
        q: np.ndarray,
        twist: np.ndarray,
        gain: float,
        twist_damping: np.ndarray,
        gradient: np.ndarray | None = None,
    ) -> np.ndarray:
        """Appendix A's u = -k D_q phi_bar - M^T B M qdot as the camera wrench F = M^-T u.

        With qdot = M^-1 xi this is F = -k M^-T D_q phi_bar - B xi; ``twist_damping``
        is the diagonal of B (or a scalar); ``gradient`` as in :meth:`descent_twist`.
        """
        gradient = self.gradient_q(q) if gradient is None else gradient
        return self.chart.wrench_from_generalized_force(q, -gain * gradient) - twist_damping * twist
