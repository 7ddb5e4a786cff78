"""Paper 000's chart of SE(3) for a polyhedron face, the maps b1, b2 and its navigation function.

Every function works over a leading batch shape: coordinates ``q`` are arrays (..., 6), poses
:class:`~vsim.math.se3.Pose` batches of the same shape (one pose: shape ``()``), and the results
keep that shape.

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
  between a side plane and its shift), so ``apex_offset >= rho / sin(smallest half-FOV)``. The
  paper gives varrho no value; taken equal to rho, V' would hold poses whose features leave the image.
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
    the facing set. The chart's box is a part of ``W' n F`` (Proposition 1's V'), not all of it as
    the paper's Table 1 has it: ``|q3| < gamma`` (the corner ray's elevation) leaves out the cone's
    centres seen at elevations between gamma and beta near q2 = 0.
  - ``'apex'``: Appendix B verbatim (``a, e = q2, q3``) with ``|q4|, |q5| < q45_max``
    where ``cos^2 q45_max = sin psi_max``, ``cos psi_max = cos alpha cos gamma``: psi_max,
    the largest angle between the apex ray u and the optical axis, bounds the angle
    between u and T (T lies between e3 and u), and the angle between r3 and u is at
    most ``acos(cos q4 cos q5)``, so the smaller box implies facing.

``b1`` (eq. 4) scales the box onto ``(-1, 1)^5 x S^1``, using the paper's ``(q1 - 1)/(q1 + 1)`` (q1 in
metres: the length scale s = 1 m); ``b2`` (eqs. 5-6) moves the goal to the origin. The scale does not reach
the NF: with a = (q1 - s)/(q1 + s), Moebius' (a - a*)/(1 - a a*) is (q1 - q1*)/(q1 + q1*) for every s > 0
(tests/test_face_chart.py), so no choice of s changes a run, and vsim keeps the paper's; the NF is eqs. (2)-(3) and ``phi_bar o h = phi o b2 o b1`` (eq. 7).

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

from vsim.math.linear import least_squares
from vsim.math.navigation import sigma, sigma_derivative
from vsim.math.se3 import Pose, hat

ROTATION_REFERENCES = ("line_of_sight", "apex")
#: b1's length scale s (eq. 4, the paper's 1 m): it cancels in b2 o b1 (the module docstring).
Q1_SCALE_M = 1.0


def _matrix(rows) -> np.ndarray:
    """A batch of 3x3 matrices (..., 3, 3) from three rows of three arrays (...) of one shape."""
    entries = [entry for row in rows for entry in row]
    return np.stack(entries, axis=-1).reshape(np.shape(entries[0]) + (3, 3))


def reference_rotation(a, e) -> np.ndarray:
    """``Ry(a) Rx(-e)`` (..., 3, 3): the paper's R2, whose third column points at azimuth a, elevation e."""
    ca, sa, ce, se = np.cos(a), np.sin(a), np.cos(e), np.sin(e)
    return _matrix([(ca, -sa * se, sa * ce), (np.zeros_like(ca), ce, se), (-sa, -ca * se, ca * ce)])


def euler_rotation(q4, q5, q6) -> np.ndarray:
    """The paper's R3 = Rx(-q4) Ry(-q5) Rz(-q6) (..., 3, 3)."""
    c4, s4, c5, s5, c6, s6 = np.cos(q4), np.sin(q4), np.cos(q5), np.sin(q5), np.cos(q6), np.sin(q6)
    return _matrix(
        [
            (c5 * c6, c5 * s6, -s5),
            (s4 * s5 * c6 - c4 * s6, s4 * s5 * s6 + c4 * c6, s4 * c5),
            (c4 * s5 * c6 + s4 * s6, c4 * s5 * s6 - s4 * c6, c4 * c5),
        ]
    )


def euler_angles(B: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`euler_rotation` (for cos q5 > 0): q4, q5 from the third column, q6 from the first row."""
    q4 = np.arctan2(B[..., 1, 2], B[..., 2, 2])
    q5 = np.arctan2(-B[..., 0, 2], np.hypot(B[..., 1, 2], B[..., 2, 2]))
    q6 = np.arctan2(B[..., 0, 1], B[..., 0, 0])
    return q4, q5, q6


def spherical_angles(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth atan2(vx, vz) and elevation atan2(vy, hypot(vx, vz)) of vectors (..., 3): v = |v| u(a, e)."""
    return np.arctan2(v[..., 0], v[..., 2]), np.arctan2(v[..., 1], np.hypot(v[..., 0], v[..., 2]))


def spherical_angle_gradients(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gradients (..., 3) w.r.t. v of the azimuth and the elevation of :func:`spherical_angles`:

    d a = (vz, 0, -vx) / rxz^2,  d e = (-vy vx / (rxz r^2), rxz / r^2, -vy vz / (rxz r^2)),
    rxz = hypot(vx, vz), r = |v|.
    """
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    rxz2 = vx * vx + vz * vz
    rxz = np.sqrt(rxz2)
    r2 = rxz2 + vy * vy
    grad_a = np.stack([vz / rxz2, np.zeros_like(vx), -vx / rxz2], axis=-1)
    grad_e = np.stack([-vy * vx / (rxz * r2), rxz / r2, -vy * vz / (rxz * r2)], axis=-1)
    return grad_a, grad_e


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
    alpha: float = field(init=False)
    gamma: float = field(init=False)
    q45_max: float = field(init=False)

    def __post_init__(self) -> None:
        if self.rotation_reference not in ROTATION_REFERENCES:
            raise ValueError(
                f"rotation_reference: unknown '{self.rotation_reference}'; "
                f"accepted: {', '.join(ROTATION_REFERENCES)}"
            )
        if self.rho <= 0:
            raise ValueError("rho must be positive")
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

    @property
    def apex(self) -> np.ndarray:
        """varrho e3, the cone's apex (h1's translation)."""
        return np.array([0.0, 0.0, self.apex_offset])

    # --- the chart and its inverse -------------------------------------------------

    def translation(self, q: np.ndarray) -> np.ndarray:
        """T(q) = varrho e3 + q1 u(q2, q3), (..., 3)."""
        q = np.asarray(q, dtype=float)
        q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2]
        u = np.stack([np.sin(q2) * np.cos(q3), np.sin(q3), np.cos(q2) * np.cos(q3)], axis=-1)
        return self.apex + q1[..., None] * u

    def translation_jacobian(self, q: np.ndarray) -> np.ndarray:
        """dT/d(q1, q2, q3) (..., 3, 3), column j the derivative w.r.t. q_(j+1)."""
        q = np.asarray(q, dtype=float)
        q1, c2, s2, c3, s3 = q[..., 0], np.cos(q[..., 1]), np.sin(q[..., 1]), np.cos(q[..., 2]), np.sin(q[..., 2])
        return _matrix(
            [
                (s2 * c3, q1 * c2 * c3, -q1 * s2 * s3),
                (s3, np.zeros_like(q1), q1 * c3),
                (c2 * c3, -q1 * s2 * c3, -q1 * c2 * s3),
            ]
        )

    def reference_angles(self, q2: np.ndarray, q3: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(a, e) of A(a, e): the apex angles (q2, q3), or the line of sight's azimuth and elevation (of T)."""
        if self.rotation_reference == "apex":
            return q2, q3
        return spherical_angles(T)

    def reference_angle_derivatives(self, T: np.ndarray, dT: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Derivatives (..., 3) of the reference angles (a, e) w.r.t. (q1, q2, q3); ``dT`` the translation Jacobian."""
        if self.rotation_reference == "apex":
            unit = np.broadcast_to(np.eye(3), dT.shape)
            return unit[..., 1], unit[..., 2]
        grad_a, grad_e = spherical_angle_gradients(T)
        return np.einsum("...i,...ij->...j", grad_a, dT), np.einsum("...i,...ij->...j", grad_e, dT)

    def from_coords(self, q: np.ndarray) -> Pose:
        """h(q), eqs. (11)-(12)."""
        q = np.asarray(q, dtype=float)
        T = self.translation(q)
        a, e = self.reference_angles(q[..., 1], q[..., 2], T)
        return Pose(reference_rotation(a, e) @ euler_rotation(q[..., 3], q[..., 4], q[..., 5]), T)

    def to_coords(self, pose: Pose) -> np.ndarray:
        """h^-1(H) (..., 6) in closed form; q2, q4, q6 in (-pi, pi], q3, q5 in [-pi/2, pi/2].

        q1, q2, q3 are the spherical coordinates of T - varrho e3; (q4, q5, q6) the Euler
        angles of B = A(a, e)^T R.
        """
        offset = pose.d - self.apex
        q1 = np.sqrt(np.sum(offset * offset, axis=-1))
        q2, q3 = spherical_angles(offset)
        a, e = self.reference_angles(q2, q3, pose.d)
        q4, q5, q6 = euler_angles(np.swapaxes(reference_rotation(a, e), -1, -2) @ pose.R)
        return np.stack([q1, q2, q3, q4, q5, q6], axis=-1)

    def in_domain(self, q: np.ndarray) -> np.ndarray:
        """True (...) where q lies inside Table 1's box (with the corrected gamma and the facing bound on q4, q5)."""
        q = np.asarray(q, dtype=float)
        return (q[..., 0] > 0.0) & np.all(np.abs(q[..., 1:5]) < np.array(self.half_widths), axis=-1)

    def facing(self, pose: Pose) -> np.ndarray:
        """Paper 000's F: T . r3 > 0, (...) bool."""
        return np.sum(pose.d * pose.R[..., :, 2], axis=-1) > 0.0

    # --- velocities ---------------------------------------------------------------

    def twist_jacobian(self, q: np.ndarray) -> np.ndarray:
        """M(q) (..., 6, 6) with camera body twist xi = (v, w) = M(q) qdot, from dH/dt = -xi^ H.

        Columns: v_j = -dT/dq_j - T x (J_w)_j and w_j = -(J_w)_j, with omega_s = J_w qdot
        the spatial angular velocity of R = A(a, e) B(q4, q5, q6):
        omega_s = a' e_y - e' Ry(a) e_x + A (-q4' e_x - q5' Rx(-q4) e_y - q6' Rx(-q4) Ry(-q5) e_z),
        where Ry(a) e_x = (cos a, 0, -sin a) and a', e' depend on q1..q3 only.
        """
        q = np.asarray(q, dtype=float)
        T = self.translation(q)
        dT = self.translation_jacobian(q)
        a, e = self.reference_angles(q[..., 1], q[..., 2], T)
        da, de = self.reference_angle_derivatives(T, dT)
        zero = np.zeros_like(a)
        # a' e_y - e' Ry(a) e_x, per q1..q3: column j = da_j e_y + de_j (-cos a, 0, sin a) (outer products).
        e_y = np.array([0.0, 1.0, 0.0])
        minus_elevation_axis = np.stack([-np.cos(a), zero, np.sin(a)], axis=-1)
        reference_columns = np.einsum("i,...j->...ij", e_y, da) + np.einsum("...i,...j->...ij", minus_elevation_axis, de)
        c4, s4, c5, s5 = np.cos(q[..., 3]), np.sin(q[..., 3]), np.cos(q[..., 4]), np.sin(q[..., 4])
        # -e_x, -Rx(-q4) e_y, -Rx(-q4) Ry(-q5) e_z as columns.
        euler_axes = _matrix([(-1.0 + zero, zero, s5), (zero, -c4, -s4 * c5), (zero, s4, -c4 * c5)])
        J_w = np.concatenate([reference_columns, reference_rotation(a, e) @ euler_axes], axis=-1)
        J_T = np.concatenate([dT, np.zeros_like(dT)], axis=-1)
        return np.concatenate([-J_T - hat(T) @ J_w, -J_w], axis=-2)

    def wrench_from_generalized_force(self, q: np.ndarray, force: np.ndarray) -> np.ndarray:
        """The camera wrench F = M^-T tau (..., 6) doing the same work as tau on q (F . xi = tau . qdot);
        NaN where M(q) is numerically singular (:func:`vsim.math.linear.least_squares`' rank test)."""
        wrench, full_rank = least_squares(np.swapaxes(self.twist_jacobian(q), -1, -2), force)
        return np.where(full_rank[..., None], wrench, np.nan)

    # --- b1 (eq. 4) ---------------------------------------------------------------

    @property
    def _box_scale(self) -> np.ndarray:
        """1 / (alpha, gamma, q45_max, q45_max): b1 on q2..q5."""
        return 1.0 / np.array(self.half_widths)

    def b1(self, q: np.ndarray) -> np.ndarray:
        """Eq. (4): (a1..a5, q6) (..., 6), with a in (-1, 1)^5 exactly on the chart's box."""
        q = np.asarray(q, dtype=float)
        s = Q1_SCALE_M
        a1 = (q[..., :1] - s) / (q[..., :1] + s)
        return np.concatenate([a1, q[..., 1:5] * self._box_scale, q[..., 5:]], axis=-1)

    def b1_derivative(self, q: np.ndarray) -> np.ndarray:
        """Diagonal of D b1, (..., 6): 2 s / (q1 + s)^2, the box's scales, 1."""
        q = np.asarray(q, dtype=float)
        s = Q1_SCALE_M
        d1 = 2.0 * s / (q[..., :1] + s) ** 2
        rest = np.broadcast_to(np.concatenate([self._box_scale, [1.0]]), q.shape[:-1] + (5,))
        return np.concatenate([d1, rest], axis=-1)


# --- b2 (eqs. 5-6) and the NF (eqs. 2-3) -----------------------------------------------


def wrap_angle(angle):
    """The angle in [-pi, pi)."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def b2(a: np.ndarray, a_star: np.ndarray) -> np.ndarray:
    """Eq. (5): Moebius warp (a - a*) / (1 - a a*) of each interval coordinate, a6 - a6* on S^1; (..., 6)."""
    a, a_star = np.asarray(a, dtype=float), np.asarray(a_star, dtype=float)
    intervals = (a[..., :5] - a_star[..., :5]) / (1.0 - a[..., :5] * a_star[..., :5])
    return np.concatenate([intervals, wrap_angle(a[..., 5:] - a_star[..., 5:])], axis=-1)


def b2_derivative(a: np.ndarray, a_star: np.ndarray) -> np.ndarray:
    """Diagonal of D b2 (..., 6): (1 - a*^2) / (1 - a a*)^2 on the intervals, 1 on the angle."""
    a, a_star = np.asarray(a, dtype=float), np.asarray(a_star, dtype=float)
    intervals = (1.0 - a_star[..., :5] ** 2) / (1.0 - a[..., :5] * a_star[..., :5]) ** 2
    return np.concatenate([intervals, np.ones_like(intervals[..., :1])], axis=-1)


def inside_box(x: np.ndarray) -> np.ndarray:
    """True (...) where the model point (x1..x5, theta) lies in D^5 x S^1: ||x||_inf < 1."""
    return np.all(np.abs(np.asarray(x, dtype=float)[..., :5]) < 1.0, axis=-1)


def nf_tilde(x: np.ndarray) -> np.ndarray:
    """Eq. (2) at model points (x1..x5, theta) (..., 6) inside the box: (|x|^2 + 1 - cos theta) / prod (1 - x_i^2)."""
    x = np.asarray(x, dtype=float)
    squares = x[..., :5] ** 2
    return (np.sum(squares, axis=-1) + 1.0 - np.cos(x[..., 5])) / np.prod(1.0 - squares, axis=-1)


def nf_value(x: np.ndarray) -> np.ndarray:
    """Eq. (3): phi = sigma(phi~) = phi~ / (1 + phi~), equal to 1 on and outside the boundary ||x||_inf = 1; (...)."""
    inside = inside_box(x)
    tilde = nf_tilde(np.where(inside[..., None], x, 0.0))
    return np.where(inside, sigma(tilde), 1.0)


def nf_gradient(x: np.ndarray) -> np.ndarray:
    """Gradient (..., 6) of eq. (3) w.r.t. (x1..x5, theta); zero on and outside the boundary.

    d phi / d phi~ = sigma'(phi~) = 1 / (1 + phi~)^2 and, with D = prod (1 - x_i^2),
    d phi~/dx_i = 2 x_i / D + phi~ 2 x_i / (1 - x_i^2),  d phi~/d theta = sin(theta) / D.
    """
    inside = inside_box(x)
    x = np.where(inside[..., None], x, 0.0)
    one_minus = 1.0 - x[..., :5] ** 2
    denominator = np.prod(one_minus, axis=-1)[..., None]
    tilde = nf_tilde(x)[..., None]
    weight = sigma_derivative(tilde)
    intervals = weight * 2.0 * x[..., :5] * (1.0 / denominator + tilde / one_minus)
    angle = weight * np.sin(x[..., 5:]) / denominator
    return np.where(inside[..., None], np.concatenate([intervals, angle], axis=-1), 0.0)


class FaceNavigationFunction:
    """phi_bar = phi o b2 o b1 o h^-1 (eq. 7) for goal poses (one per world), with its q-gradient and laws.

    ``goal``: a Pose batch (N,) (or one pose). Methods take coordinates q (..., 6) and ``worlds``,
    the goal row of each q (an index array); without ``worlds`` the goals broadcast against q
    (one goal, or q with one row per goal).
    """

    def __init__(self, chart: FaceChart, goal: Pose):
        self.chart = chart
        self.goal = goal
        self.goal_coords = chart.to_coords(goal)
        if not np.all(chart.in_domain(self.goal_coords)):
            raise ValueError("the goal pose lies outside the chart's visible set V'")
        self.goal_model = chart.b1(self.goal_coords)  # a* = b1(h^-1(H*)), eq. (6)

    def _goal_rows(self, worlds) -> tuple[np.ndarray, np.ndarray]:
        """(goal coordinates, goal model points) of the rows ``worlds`` (all goals when None)."""
        if worlds is None:
            return self.goal_coords, self.goal_model
        return self.goal_coords[worlds], self.goal_model[worlds]

    def model_point(self, q: np.ndarray, worlds=None) -> np.ndarray:
        """b2 o b1 (q) (..., 6): the point of D^5 x S^1, the goal at the origin (eq. 6)."""
        return b2(self.chart.b1(q), self._goal_rows(worlds)[1])

    def evaluate(self, q: np.ndarray, worlds=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(phi_bar o h)(q) (...), its gradient D_q (..., 6) and the model point b2(b1(q)) (..., 6).

        Outside the chart's box: value 1, zero gradient, NaN model point (b1 and b2 are evaluated
        at the goal there instead, so that nothing divides by zero). The gradient is the exact chain
        rule through the diagonal maps: D phi * D b2 * D b1.
        """
        q = np.asarray(q, dtype=float)
        goal_coords, goal_model = self._goal_rows(worlds)
        in_domain = self.chart.in_domain(q)
        q = np.where(in_domain[..., None], q, goal_coords)
        a = self.chart.b1(q)
        x = b2(a, goal_model)
        gradient = nf_gradient(x) * b2_derivative(a, goal_model) * self.chart.b1_derivative(q)
        return (
            np.where(in_domain, nf_value(x), 1.0),
            np.where(in_domain[..., None], gradient, 0.0),
            np.where(in_domain[..., None], x, np.nan),
        )

    def value_q(self, q: np.ndarray, worlds=None) -> np.ndarray:
        """(phi_bar o h)(q); 1 outside the chart's box."""
        return self.evaluate(q, worlds)[0]

    def gradient_q(self, q: np.ndarray, worlds=None) -> np.ndarray:
        """D_q(phi_bar o h)(q); zero outside the chart's box."""
        return self.evaluate(q, worlds)[1]

    def value(self, pose: Pose, worlds=None) -> np.ndarray:
        return self.value_q(self.chart.to_coords(pose), worlds)

    def gradient(self, pose: Pose, worlds=None) -> np.ndarray:
        return self.gradient_q(self.chart.to_coords(pose), worlds)

    def descent_twist(self, q: np.ndarray, gain: float, worlds=None, gradient: np.ndarray | None = None) -> np.ndarray:
        """Eq. (8) qdot = -k D_q(phi_bar o h), as the camera body twist M(q) qdot (..., 6).

        ``gradient``: D_q(phi_bar o h)(q) when the caller has it already (from :meth:`evaluate`).
        """
        gradient = self.gradient_q(q, worlds) if gradient is None else gradient
        return np.einsum("...ij,...j->...i", self.chart.twist_jacobian(q), -gain * gradient)

    def damped_wrench(
        self,
        q: np.ndarray,
        twist: np.ndarray,
        gain: float,
        twist_damping: np.ndarray,
        worlds=None,
        gradient: np.ndarray | None = None,
    ) -> np.ndarray:
        """Appendix A's u = -(k/2) D phi - b qdot, here u = -k D_q phi_bar - M^T B M qdot (``gain`` k is the
        paper's k/2), as the camera wrench F = M^-T u (..., 6).

        With qdot = M^-1 xi this is F = -k M^-T D_q phi_bar - B xi; ``twist_damping``
        is the diagonal of B (or a scalar); ``gradient`` as in :meth:`descent_twist`.
        NaN where M(q) is numerically singular.
        """
        gradient = self.gradient_q(q, worlds) if gradient is None else gradient
        return self.chart.wrench_from_generalized_force(q, -gain * gradient) - twist_damping * np.asarray(twist)
