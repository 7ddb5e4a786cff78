"""Compiled per-step arithmetic of paper 000's face controllers (nf_polyhedron, the image potentials).

The readable reference is vsim/math/face_chart.py (the chart h^-1, b1, b2, the NF (2)-(3) and
M(q)); these functions repeat its equations in one compiled call per step, and
tests/test_face_chart.py checks them against it. A chart is passed as the tuple
``chart = (apex_offset, line_of_sight, alpha, gamma, q45_max, q1_scale)`` (:func:`chart_parameters`),
``line_of_sight`` 1.0 for the 'line_of_sight' rotation reference, 0.0 for 'apex'.

Compiled with numba on first use and cached on disk (``cache=True``).
"""
from __future__ import annotations

import math

import numba
import numpy as np

from vsim._linalg import least_squares

OUTSIDE_DOMAIN, SOLVED, SINGULAR = range(3)  # face_nf_law's status


def chart_parameters(chart) -> tuple[float, float, float, float, float, float]:
    """The tuple the kernels take for a :class:`vsim.math.face_chart.FaceChart`."""
    line_of_sight = 1.0 if chart.rotation_reference == "line_of_sight" else 0.0
    return (
        float(chart.apex_offset), line_of_sight, float(chart.alpha), float(chart.gamma),
        float(chart.q45_max), float(chart.q1_scale),
    )


@numba.njit(cache=True, nogil=True)
def _reference_angles(q2, q3, tx, ty, tz, chart):  # pragma: no cover (compiled)
    """(a, e) of A(a, e): the apex angles (q2, q3), or the line of sight's azimuth and elevation."""
    if chart[1] == 0.0:
        return q2, q3
    return math.atan2(tx, tz), math.atan2(ty, math.hypot(tx, tz))


@numba.njit(cache=True, nogil=True)
def _reference_rotation(a, e):  # pragma: no cover (compiled)
    """A(a, e) = Ry(a) Rx(-e)."""
    ca, sa, ce, se = math.cos(a), math.sin(a), math.cos(e), math.sin(e)
    A = np.empty((3, 3))
    A[0, 0], A[0, 1], A[0, 2] = ca, -sa * se, sa * ce
    A[1, 0], A[1, 1], A[1, 2] = 0.0, ce, se
    A[2, 0], A[2, 1], A[2, 2] = -sa, -ca * se, ca * ce
    return A


@numba.njit(cache=True, nogil=True)
def chart_coords(R, d, chart):  # pragma: no cover (compiled)
    """FaceChart.to_coords: q = h^-1(H) in closed form."""
    tx, ty, tz = d[0], d[1], d[2]
    px, py, pz = tx, ty, tz - chart[0]
    q = np.empty(6)
    q[0] = math.sqrt(px * px + py * py + pz * pz)
    q[1] = math.atan2(px, pz)
    q[2] = math.atan2(py, math.hypot(px, pz))
    a, e = _reference_angles(q[1], q[2], tx, ty, tz, chart)
    A = _reference_rotation(a, e)
    B = np.empty((3, 3))  # A^T R
    for i in range(3):
        for j in range(3):
            B[i, j] = A[0, i] * R[0, j] + A[1, i] * R[1, j] + A[2, i] * R[2, j]
    q[3] = math.atan2(B[1, 2], B[2, 2])
    q[4] = math.atan2(-B[0, 2], math.hypot(B[1, 2], B[2, 2]))
    q[5] = math.atan2(B[0, 1], B[0, 0])
    return q


@numba.njit(cache=True, nogil=True)
def in_domain(q, chart):  # pragma: no cover (compiled)
    """FaceChart.in_domain: q inside Table 1's box."""
    alpha, gamma, q45 = chart[2], chart[3], chart[4]
    return q[0] > 0.0 and abs(q[1]) < alpha and abs(q[2]) < gamma and abs(q[3]) < q45 and abs(q[4]) < q45


@numba.njit(cache=True, nogil=True)
def _wrap_angle(angle):  # pragma: no cover (compiled)
    """face_chart.wrap_angle: (angle + pi) mod 2 pi - pi (numba's float % is Python's)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@numba.njit(cache=True, nogil=True)
def nf_evaluate(q, goal_model, chart):  # pragma: no cover (compiled)
    """FaceNavigationFunction.evaluate: (phi_bar, D_q phi_bar (6,), the model point b2(b1(q)) (6,)).

    b1 (eq. 4), b2 (eqs. 5-6), the NF (2)-(3) and the chain rule through the diagonal maps; value 1 and
    a zero gradient outside the chart's box or the NF's."""
    alpha, gamma, q45, scale = chart[2], chart[3], chart[4], chart[5]
    a = np.array([(q[0] - scale) / (q[0] + scale), q[1] / alpha, q[2] / gamma, q[3] / q45, q[4] / q45, q[5]])
    d_b1 = np.array([2.0 * scale / (q[0] + scale) ** 2, 1.0 / alpha, 1.0 / gamma, 1.0 / q45, 1.0 / q45, 1.0])
    x = np.empty(6)
    d_b2 = np.ones(6)
    for i in range(5):
        star = goal_model[i]
        x[i] = (a[i] - star) / (1.0 - a[i] * star)
        d_b2[i] = (1.0 - star * star) / (1.0 - a[i] * star) ** 2
    x[5] = _wrap_angle(a[5] - goal_model[5])
    gradient = np.zeros(6)
    if not in_domain(q, chart):
        return 1.0, gradient, x
    for i in range(5):
        if not abs(x[i]) < 1.0:
            return 1.0, gradient, x
    denominator = 1.0
    squares = 0.0
    for i in range(5):
        denominator *= 1.0 - x[i] * x[i]
        squares += x[i] * x[i]
    tilde = (squares + 1.0 - math.cos(x[5])) / denominator  # eq. (2)
    weight = 1.0 / (1.0 + tilde) ** 2
    for i in range(5):  # d phi~/dx_i = 2 x_i / D + phi~ 2 x_i / (1 - x_i^2)
        gradient[i] = weight * 2.0 * x[i] * (1.0 / denominator + tilde / (1.0 - x[i] * x[i])) * d_b2[i] * d_b1[i]
    gradient[5] = weight * math.sin(x[5]) / denominator * d_b2[5] * d_b1[5]
    return tilde / (1.0 + tilde), gradient, x  # eq. (3)


@numba.njit(cache=True, nogil=True)
def twist_jacobian(q, chart):  # pragma: no cover (compiled)
    """FaceChart.twist_jacobian: M(q) (6, 6), xi = M qdot; column j is (w_j x T - dT/dq_j, -w_j)."""
    q1, q2, q3, q4, q5 = q[0], q[1], q[2], q[3], q[4]
    c2, s2, c3, s3 = math.cos(q2), math.sin(q2), math.cos(q3), math.sin(q3)
    T = np.array([q1 * s2 * c3, q1 * s3, q1 * c2 * c3 + chart[0]])
    d_translation = np.array(
        [[s2 * c3, s3, c2 * c3], [q1 * c2 * c3, 0.0, -q1 * s2 * c3], [-q1 * s2 * s3, q1 * c3, -q1 * c2 * s3]]
    )
    a, e = _reference_angles(q2, q3, T[0], T[1], T[2], chart)
    da, de = np.zeros(3), np.zeros(3)
    if chart[1] == 0.0:
        da[1], de[2] = 1.0, 1.0
    else:
        tx, ty, tz = T[0], T[1], T[2]
        rxz2 = tx * tx + tz * tz
        rxz = math.sqrt(rxz2)
        r2 = rxz2 + ty * ty
        grad_a = (tz / rxz2, 0.0, -tx / rxz2)
        grad_e = (-ty * tx / (rxz * r2), rxz / r2, -ty * tz / (rxz * r2))
        for j in range(3):
            da[j] = grad_a[0] * d_translation[j, 0] + grad_a[1] * d_translation[j, 1] + grad_a[2] * d_translation[j, 2]
            de[j] = grad_e[0] * d_translation[j, 0] + grad_e[1] * d_translation[j, 1] + grad_e[2] * d_translation[j, 2]
    ca, sa = math.cos(a), math.sin(a)
    w = np.empty((6, 3))
    for j in range(3):
        w[j, 0], w[j, 1], w[j, 2] = -ca * de[j], da[j], sa * de[j]
    A = _reference_rotation(a, e)
    c4, s4, c5, s5 = math.cos(q4), math.sin(q4), math.cos(q5), math.sin(q5)
    axes = np.array([[-1.0, 0.0, 0.0], [0.0, -c4, s4], [s5, -s4 * c5, -c4 * c5]])
    for j in range(3):
        for i in range(3):
            w[3 + j, i] = A[i, 0] * axes[j, 0] + A[i, 1] * axes[j, 1] + A[i, 2] * axes[j, 2]
    M = np.empty((6, 6))
    for j in range(6):
        wx, wy, wz = w[j, 0], w[j, 1], w[j, 2]
        vx, vy, vz = wy * T[2] - wz * T[1], wz * T[0] - wx * T[2], wx * T[1] - wy * T[0]
        if j < 3:
            vx, vy, vz = vx - d_translation[j, 0], vy - d_translation[j, 1], vz - d_translation[j, 2]
        M[0, j], M[1, j], M[2, j], M[3, j], M[4, j], M[5, j] = vx, vy, vz, -wx, -wy, -wz
    return M


@numba.njit(cache=True, nogil=True)
def _times(M, vector, transpose):  # pragma: no cover (compiled)
    out = np.zeros(6)
    for i in range(6):
        for j in range(6):
            out[i] += (M[j, i] if transpose else M[i, j]) * vector[j]
    return out


@numba.njit(cache=True, nogil=True)
def face_nf_law(R, d, chart, goal_model, gain, damped, damping, twist):  # pragma: no cover (compiled)
    """nf_polyhedron's step from the pose H = (R, d): (status, command (6,), phi_bar, theta error, facing).

    Kinematic, eq. (8): xi = M (-gain D_q phi_bar). Damped (Appendix A): F = M^-T (-gain D_q phi_bar) - B xi,
    ``damping`` the diagonal of B. Status OUTSIDE_DOMAIN (q not in V'), SINGULAR (M^T not invertible)
    or SOLVED; facing is T . r3 > 0."""
    facing = d[0] * R[0, 2] + d[1] * R[1, 2] + d[2] * R[2, 2] > 0.0
    command = np.zeros(6)
    q = chart_coords(R, d, chart)
    if not in_domain(q, chart):
        return OUTSIDE_DOMAIN, command, math.nan, math.nan, facing
    phi, gradient, model_point = nf_evaluate(q, goal_model, chart)
    M = twist_jacobian(q, chart)
    for i in range(6):
        gradient[i] *= -gain
    if not damped:
        return SOLVED, _times(M, gradient, False), phi, model_point[5], facing
    transposed = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            transposed[i, j] = M[j, i]
    wrench = np.empty(6)
    if not least_squares(transposed, gradient.reshape(6, 1), wrench):
        return SINGULAR, command, phi, model_point[5], facing
    for i in range(6):
        command[i] = wrench[i] - damping[i] * twist[i]
    return SOLVED, command, phi, model_point[5], facing


@numba.njit(cache=True, nogil=True)
def chart_metric_twist(R, d, chart, gradient, gain):  # pragma: no cover (compiled)
    """The image potentials' chart metric: xi = M (-gain M^T g) for the twist gradient g (6,) at H = (R, d)."""
    M = twist_jacobian(chart_coords(R, d, chart), chart)
    pulled = _times(M, gradient, True)
    for i in range(6):
        pulled[i] *= -gain
    return _times(M, pulled, False)
