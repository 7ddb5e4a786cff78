import numpy as np
import pytest

from vsim.math import se3
from vsim.math.projection import spherical_projection, spherical_projection_jacobian


def random_rotation_vectors(rng, n, max_angle=np.pi - 1e-3):
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return axes * rng.uniform(0.0, max_angle, size=(n, 1))


def test_hat_vee_round_trip_and_cross_product():
    rng = np.random.default_rng(0)
    w, x = rng.normal(size=(2, 3))
    assert np.allclose(se3.vee(se3.hat(w)), w)
    assert np.allclose(se3.hat(w) @ x, np.cross(w, x))


def test_so3_exp_log_round_trip():
    rng = np.random.default_rng(1)
    for w in random_rotation_vectors(rng, 200):
        R = se3.so3_exp(w)
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.isclose(np.linalg.det(R), 1.0)
        assert np.allclose(se3.so3_log(R), w, atol=1e-9)


def test_so3_log_at_and_near_pi():
    for axis in (np.array([1.0, 0, 0]), np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])):
        for angle in (np.pi, np.pi - 1e-7):
            R = se3.so3_exp(axis * angle)
            assert np.allclose(se3.so3_exp(se3.so3_log(R)), R, atol=1e-7)


def test_se3_exp_log_round_trip():
    rng = np.random.default_rng(2)
    for w in random_rotation_vectors(rng, 100, max_angle=3.0):
        twist = np.concatenate([rng.normal(size=3), w])
        assert np.allclose(se3.se3_log(se3.se3_exp(twist)), twist, atol=1e-9)


def test_se3_exp_matches_matrix_exponential_series():
    twist = np.array([0.3, -0.2, 0.5, 0.4, -0.7, 0.2])
    xi_hat = np.zeros((4, 4))
    xi_hat[:3, :3] = se3.hat(twist[3:])
    xi_hat[:3, 3] = twist[:3]
    series, term = np.eye(4), np.eye(4)
    for k in range(1, 30):
        term = term @ xi_hat / k
        series = series + term
    assert np.allclose(se3.se3_exp(twist).matrix(), series, atol=1e-12)


def test_quaternion_and_axis_angle_round_trips():
    rng = np.random.default_rng(3)
    for w in random_rotation_vectors(rng, 100):
        R = se3.so3_exp(w)
        assert np.allclose(se3.quat_to_matrix(se3.matrix_to_quat(R)), R, atol=1e-12)
        axis, angle = se3.matrix_to_axis_angle(R)
        assert np.allclose(se3.axis_angle_to_matrix(axis, angle), R, atol=1e-9)


def test_quaternion_convention_is_wxyz():
    q = np.array([np.cos(0.25), 0.0, 0.0, np.sin(0.25)])  # 0.5 rad about z
    assert np.allclose(se3.quat_to_matrix(q), se3.rot_z(0.5))


def test_pose_composition_inverse_and_adjoint():
    rng = np.random.default_rng(4)
    A = se3.se3_exp(rng.normal(size=6))
    B = se3.se3_exp(rng.normal(size=6))
    assert np.allclose((A @ B).matrix(), A.matrix() @ B.matrix())
    assert np.allclose((A @ A.inverse()).matrix(), np.eye(4), atol=1e-12)
    twist = rng.normal(size=6)
    lhs = (A @ se3.se3_exp(1e-7 * twist) @ A.inverse()).matrix() - np.eye(4)
    rhs_twist = se3.adjoint(A) @ twist * 1e-7
    assert np.allclose(lhs[:3, 3], rhs_twist[:3], atol=1e-12)
    assert np.allclose(se3.vee(lhs[:3, :3]), rhs_twist[3:], atol=1e-12)


def test_rpy_matches_fixed_axis_composition():
    assert np.allclose(se3.rpy_to_matrix(0.1, 0.2, 0.3), se3.rot_z(0.3) @ se3.rot_y(0.2) @ se3.rot_x(0.1))


def test_spherical_projection_jacobian_by_finite_differences():
    p = np.array([0.3, -0.2, 1.4])
    J = spherical_projection_jacobian(p)
    h = 1e-6
    numeric = np.column_stack(
        [(spherical_projection(p + h * e) - spherical_projection(p - h * e)) / (2 * h) for e in np.eye(3)]
    )
    assert np.allclose(J, numeric, atol=1e-8)


def test_axis_must_be_nonzero():
    with pytest.raises(ValueError, match="non-zero"):
        se3.axis_angle_to_matrix([0, 0, 0], 1.0)


def test_pose_distance_equals_the_matrix_formulas():
    rng = np.random.default_rng(4)
    for _ in range(50):
        a = se3.Pose(se3.so3_exp(rng.normal(size=3)), rng.normal(size=3))
        b = se3.Pose(se3.so3_exp(rng.normal(size=3)), rng.normal(size=3))
        translation, rotation = a.distance_to(b)
        assert translation == pytest.approx(np.linalg.norm(a.d - b.d), rel=1e-14)
        assert rotation == pytest.approx(np.linalg.norm(se3.so3_log(a.R.T @ b.R)), abs=1e-7)
