"""SO(3)/SE(3) over batches: closed forms, series, MuJoCo's quaternion conversions, and row-by-row equality."""
import mujoco
import numpy as np
import pytest

from vsim.math import se3


def random_rotation_vectors(rng, n, max_angle=np.pi - 1e-3):
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return axes * rng.uniform(0.0, max_angle, size=(n, 1))


def matrix_exponential(A: np.ndarray) -> np.ndarray:
    """exp(A) of a small square matrix by its power series (no SciPy)."""
    series, term = np.eye(len(A)), np.eye(len(A))
    for k in range(1, 40):
        term = term @ A / k
        series = series + term
    return series


def test_hat_vee_round_trip_and_cross_product():
    rng = np.random.default_rng(0)
    w, x = rng.normal(size=(2, 50, 3))
    assert np.allclose(se3.vee(se3.hat(w)), w)
    assert np.allclose((se3.hat(w) @ x[..., None])[..., 0], np.cross(w, x))


def test_so3_exp_is_the_matrix_exponential_and_log_inverts_it():
    rng = np.random.default_rng(1)
    w = np.vstack([random_rotation_vectors(rng, 200), [[0.0, 0.0, 0.0], [1e-9, 0.0, 0.0]]])
    R = se3.so3_exp(w)
    for row in (0, 57, 200, 201):
        assert np.allclose(R[row], matrix_exponential(se3.hat(w[row])), atol=1e-12)
    assert np.allclose(np.swapaxes(R, 1, 2) @ R, np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    np.testing.assert_allclose(se3.so3_log(R), w, rtol=0, atol=1e-12)


def test_so3_log_at_and_near_pi():
    """Within NEAR_PI of pi the axis comes from the symmetric part; the log is as accurate there as beside it
    (the rotation vectors against the ones exponentiated, 1e-10 rad and less on both sides of the switch)."""
    axes = np.array([[1.0, 0, 0], [1.0, 2.0, -0.5], [0.3, -0.5, 0.8], [-0.2, 0.1, -0.97]])
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    for gap in (1e-9, 1e-7, 5e-7, 9.9e-7, 1.01e-6, 1e-5):
        w = axes * (np.pi - gap)
        np.testing.assert_allclose(se3.so3_log(se3.so3_exp(w)), w, rtol=0, atol=1e-10, err_msg=f"pi - {gap}")
    at_pi = se3.so3_log(se3.so3_exp(axes * np.pi))  # u pi or -u pi: the same rotation
    np.testing.assert_allclose(np.abs((at_pi * axes).sum(axis=1)), np.pi, rtol=1e-15)
    np.testing.assert_allclose(se3.so3_exp(at_pi), se3.so3_exp(axes * np.pi), rtol=0, atol=1e-15)


def test_rotation_angle_is_the_angle_exponentiated_down_to_acos_limits():
    """The geodesic angle against the angle exponentiated, from 1e-6 rad to pi (acos of the trace: 1e-10 rad
    absolute, 4e-5 relative at 1e-6 rad; below 2e-8 rad it reads 0, as its docstring says)."""
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    angles = np.array([1e-6, 1e-4, 0.3, 2.0, np.pi - 1e-4, np.pi])
    np.testing.assert_allclose(se3.rotation_angle(se3.so3_exp(axis * angles[:, None])), angles, rtol=0, atol=1e-10)
    assert se3.rotation_angle(se3.so3_exp(axis * 1e-8)) < 2e-8


def test_se3_exp_is_the_matrix_exponential_of_the_twist():
    rng = np.random.default_rng(2)
    twists = np.hstack([rng.normal(size=(20, 3)), random_rotation_vectors(rng, 20, 3.0)])
    twists[0, 3:] = 0.0  # a pure translation: the small-angle series
    poses = se3.se3_exp(twists)
    for row in range(20):
        xi_hat = np.zeros((4, 4))
        xi_hat[:3, :3] = se3.hat(twists[row, 3:])
        xi_hat[:3, 3] = twists[row, :3]
        assert np.allclose(poses[row].matrix(), matrix_exponential(xi_hat), atol=1e-12)


@pytest.mark.parametrize("angle", [1e-8, 3e-8, 1e-7, 1e-6, 1e-5, 1e-3, 0.05, 0.1])
def test_se3_exp_of_a_small_turn_keeps_its_translation_to_round_off(angle):
    """A unit x velocity turning about z by ``angle``: d = (sin t / t, (1 - cos t)/t, (t - sin t)/t^2 . 0) by the
    closed form, here through the series (exact to 1e-17 at these angles). Old: (1 - cos t)/t^2 cancelled to 0 at
    1e-8 (d_y 0 for 5e-9) and lost 1% at 3e-8."""
    d = se3.se3_exp(np.array([[1.0, 0.0, 0.0, 0.0, 0.0, angle]])).d[0]
    t2 = angle * angle
    expected_y = angle * (0.5 - t2 / 24.0 + t2 * t2 / 720.0 - t2**3 / 40320.0)  # (1 - cos t)/t
    expected_x = 1.0 - t2 / 6.0 + t2 * t2 / 120.0 - t2**3 / 5040.0  # sin t / t
    assert d[1] == pytest.approx(expected_y, rel=1e-14) and d[0] == pytest.approx(expected_x, rel=1e-14)
    twist = np.array([[0.3, -0.2, 0.5, angle, -0.5 * angle, 0.7 * angle]])  # the third coefficient: v off the axis
    xi_hat = np.zeros((4, 4))
    xi_hat[:3, :3], xi_hat[:3, 3] = se3.hat(twist[0, 3:]), twist[0, :3]
    assert np.allclose(se3.se3_exp(twist)[0].matrix(), matrix_exponential(xi_hat), rtol=0, atol=1e-15)


def test_quaternions_are_mujocos():
    rng = np.random.default_rng(3)
    # Shepperd's four cases among them: tr R > 0, and R_xx, R_yy or R_zz the largest (turns of 3 rad about x, y, z)
    R = np.concatenate([se3.so3_exp(random_rotation_vectors(rng, 100)), se3.so3_exp(3.0 * np.eye(3) + 0.01)])
    q = se3.matrix_to_quat(R)
    assert np.all(q[:, 0] >= 0.0) and np.allclose(np.linalg.norm(q, axis=1), 1.0)
    assert np.argmax(np.abs(q[-3:]), axis=1).tolist() == [1, 2, 3]
    for row in range(len(R)):
        expected = np.empty(4)
        mujoco.mju_mat2Quat(expected, R[row].ravel())
        assert np.allclose(q[row], expected * np.sign(expected[0]), atol=1e-12)
        matrix = np.empty(9)
        mujoco.mju_quat2Mat(matrix, q[row])
        assert np.allclose(se3.quat_to_matrix(q[row]), matrix.reshape(3, 3), atol=1e-12)
    assert np.allclose(se3.quat_to_matrix(q), R, atol=1e-12)
    assert np.allclose(se3.quat_to_matrix(3.0 * q), R, atol=1e-12)  # normalised first


def test_quaternion_convention_is_wxyz():
    q = np.array([np.cos(0.25), 0.0, 0.0, np.sin(0.25)])  # 0.5 rad about z
    assert np.allclose(se3.quat_to_matrix(q), se3.rot_z(0.5))


def test_pose_algebra_is_that_of_homogeneous_matrices():
    rng = np.random.default_rng(4)
    A = se3.se3_exp(rng.normal(size=(10, 6)))
    B = se3.se3_exp(rng.normal(size=(10, 6)))
    assert np.allclose((A @ B).matrix(), A.matrix() @ B.matrix())
    assert np.allclose((A @ A.inverse()).matrix(), np.eye(4), atol=1e-12)
    points = rng.normal(size=(5, 3))
    homogeneous = np.hstack([points, np.ones((5, 1))])
    assert np.allclose(A.apply(points), np.einsum("nij,pj->npi", A.matrix(), homogeneous)[..., :3])
    assert np.allclose(A[3].apply(points), A.apply(points)[3])
    assert len(A) == 10 and A[2:5].batch_shape == (3,) and se3.Pose.stack([A[1], A[7]]).batch_shape == (2,)


def test_batches_equal_rows():
    rng = np.random.default_rng(5)
    w = random_rotation_vectors(rng, 8)
    R = se3.so3_exp(w)
    for row in range(8):
        assert np.array_equal(se3.so3_exp(w[row]), R[row])
        assert np.array_equal(se3.so3_log(R[row]), se3.so3_log(R)[row])
        assert np.array_equal(se3.matrix_to_quat(R[row]), se3.matrix_to_quat(R)[row])


def test_rpy_matches_fixed_axis_composition():
    assert np.allclose(se3.rpy_to_matrix(0.1, 0.2, 0.3), se3.rot_z(0.3) @ se3.rot_y(0.2) @ se3.rot_x(0.1))
    assert np.allclose(se3.rot_x(0.4), [[1, 0, 0], [0, np.cos(0.4), -np.sin(0.4)], [0, np.sin(0.4), np.cos(0.4)]])


def test_axis_must_be_nonzero():
    with pytest.raises(ValueError, match="non-zero"):
        se3.axis_angle_to_matrix([0, 0, 0], 1.0)


def test_pose_distance_is_the_translation_and_the_angle_of_the_relative_rotation():
    rng = np.random.default_rng(6)
    a = se3.Pose(se3.so3_exp(random_rotation_vectors(rng, 50)), rng.normal(size=(50, 3)))
    b = se3.Pose(se3.so3_exp(random_rotation_vectors(rng, 50)), rng.normal(size=(50, 3)))
    translation, rotation = a.distance_to(b)
    np.testing.assert_allclose(translation, np.linalg.norm(a.d - b.d, axis=1), rtol=1e-14)
    np.testing.assert_allclose(rotation, np.linalg.norm(se3.so3_log(np.swapaxes(a.R, 1, 2) @ b.R), axis=1), rtol=0, atol=1e-7)


def test_pose_where_takes_each_pose_from_one_side_by_the_mask():
    rng = np.random.default_rng(8)
    a = se3.Pose(se3.so3_exp(random_rotation_vectors(rng, 4)), rng.normal(size=(4, 3)))
    b = se3.Pose.identity(4)
    mixed = a.where(np.array([True, False, True, False]), b)
    assert np.array_equal(mixed.matrix()[[0, 2]], a.matrix()[[0, 2]]) and np.array_equal(mixed.matrix()[[1, 3]], b.matrix()[[1, 3]])
    unknown = se3.Pose(np.full((2, 3, 3), np.nan), np.full((2, 3), np.nan))
    assert np.isfinite(unknown.where(np.zeros(2, bool), b[:2]).matrix()).all()


def test_left_jacobian_matches_finite_differences_of_exp():
    """exp(w + h d) exp(w)^T = exp(h J_l(w) d) to first order, from tiny angles through the series switch (0.1) to
    pi - 1e-6 (it was checked only through se3_exp's translation)."""
    rng = np.random.default_rng(9)
    angles = np.array([1e-9, 1e-7, 1e-4, 0.05, 0.0999, 0.1001, 1.0, 2.5, np.pi - 1e-3, np.pi - 1e-6])
    axes = rng.normal(size=(len(angles), 3))
    w = axes / np.linalg.norm(axes, axis=1, keepdims=True) * angles[:, None]
    d = rng.normal(size=(len(angles), 3))
    h = 1e-6
    numeric = se3.vee((se3.so3_exp(w + h * d) - se3.so3_exp(w - h * d)) @ np.swapaxes(se3.so3_exp(w), 1, 2)) / (2 * h)
    assert np.allclose(numeric, np.einsum("nij,nj->ni", se3.left_jacobian(w), d), atol=1e-8)
