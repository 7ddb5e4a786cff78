"""Paper 000's chart h, its inverse, M(q), b1, b2 and the NF (vsim/math/face_chart.py), over batches of
coordinates and poses: closed forms, round trips, finite differences and batch consistency."""
import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math.face_chart import (
    FaceChart,
    FaceNavigationFunction,
    b2,
    b2_derivative,
    euler_angles,
    euler_rotation,
    nf_gradient,
    nf_value,
    reference_rotation,
    spherical_angle_gradients,
    spherical_angles,
)
from vsim.math.se3 import Pose, rot_x, rot_y, rot_z, se3_exp, so3_exp, vee
from vsim.sensing.analytic import sphere_in_fov
from vsim.targets import PolyhedronFace

CAMERA = Camera.from_focal_mm(640, 480, 8.0, (0.011, 0.01), (320.0, 240.0))
TARGET = PolyhedronFace()
REFERENCES = ["line_of_sight", "apex"]


def make_chart(reference="line_of_sight", **options):
    return FaceChart.for_camera(CAMERA, TARGET.rho, rotation_reference=reference, **options)


def random_domain_coords(chart, rng, n, shrink=0.999):
    q = np.empty((n, 6))
    q[:, 0] = rng.uniform(0.01, 2.0, n)
    q[:, 1:5] = rng.uniform(-1, 1, (n, 4)) * np.array(chart.half_widths) * shrink
    q[:, 5] = rng.uniform(-np.pi, np.pi, n)
    return q


def random_poses(rng, n, spread=0.5, depth=1.0):
    """Poses with uniformly random rotations (|w| up to about pi and beyond) and translations about depth e3."""
    return Pose(so3_exp(rng.normal(size=(n, 3))), rng.normal(size=(n, 3)) * spread + [0.0, 0.0, depth])


def assert_poses_close(A, B, atol=1e-9):
    assert np.allclose(A.R, B.R, atol=atol) and np.allclose(A.d, B.d, atol=atol)


def central_difference(f, x, eps):
    """Columns d f / d x_j (..., m, k) of f: (..., k) -> (..., m) by central differences."""
    columns = [(f(x + eps * e) - f(x - eps * e)) / (2 * eps) for e in np.eye(x.shape[-1])]
    return np.stack(columns, axis=-1)


# --- the chart and its inverse -------------------------------------------------------------------


def test_elementary_rotations_match_the_printed_matrices():
    rng = np.random.default_rng(0)
    q2, q3, q4, q5, q6 = rng.uniform(-1.5, 1.5, (5, 20))
    c2, s2, c3, s3 = np.cos(q2), np.sin(q2), np.cos(q3), np.sin(q3)
    printed_R2 = np.stack(
        [np.stack(row, -1) for row in ([c2, -s2 * s3, s2 * c3], [0 * c2, c3, s3], [-s2, -c2 * s3, c2 * c3])], -2
    )
    assert np.allclose(reference_rotation(q2, q3), printed_R2)
    assert np.allclose(reference_rotation(q2, q3), rot_y(q2) @ rot_x(-q3))
    assert np.allclose(euler_rotation(q4, q5, q6), rot_x(-q4) @ rot_y(-q5) @ rot_z(-q6))
    assert np.allclose(np.stack(euler_angles(euler_rotation(q4, q5, q6))), [q4, q5, q6])  # |q5| < pi/2 here


def test_apex_chart_is_h1_h2_h3_verbatim():
    chart = make_chart("apex")
    q = np.array([0.4, 0.2, -0.1, 0.3, -0.2, 1.0])
    c2, s2, c3, s3 = np.cos(q[1]), np.sin(q[1]), np.cos(q[2]), np.sin(q[2])
    h1 = Pose(np.eye(3), [0, 0, chart.apex_offset])
    h2 = Pose(reference_rotation(q[1], q[2]), q[0] * np.array([s2 * c3, s3, c2 * c3]))
    h3 = Pose(euler_rotation(*q[3:]), np.zeros(3))
    assert_poses_close(chart.from_coords(q), h1 @ h2 @ h3, atol=1e-12)


@pytest.mark.parametrize("reference", REFERENCES)
def test_chart_inverse_round_trips(reference):
    chart = make_chart(reference)
    rng = np.random.default_rng(1)
    q = random_domain_coords(chart, rng, 300)
    assert np.allclose(chart.to_coords(chart.from_coords(q)), q, atol=1e-9)
    H = random_poses(rng, 300)
    assert_poses_close(chart.from_coords(chart.to_coords(H)), H)


@pytest.mark.parametrize("reference", REFERENCES)
def test_batches_equal_rows_and_single_poses(reference):
    """Every batched map on n rows equals the same map on each row alone (batch (1,) and one pose, shape ())."""
    chart = make_chart(reference)
    rng = np.random.default_rng(12)
    q = random_domain_coords(chart, rng, 6)
    H = chart.from_coords(q)
    M = chart.twist_jacobian(q)
    nf = FaceNavigationFunction(chart, chart.from_coords(random_domain_coords(chart, rng, 1, shrink=0.5)[0]))
    value, gradient, model_point = nf.evaluate(q)
    for i in range(len(q)):
        for row in (q[i : i + 1], q[i]):
            assert_poses_close(chart.from_coords(row), H[i] if row.ndim == 1 else H[i : i + 1], atol=0)
            assert np.array_equal(chart.twist_jacobian(row), M[i] if row.ndim == 1 else M[i : i + 1])
            single = nf.evaluate(row)
            assert np.allclose(single[0], value[i], rtol=1e-15, atol=0)
            assert np.allclose(single[1], gradient[i], rtol=1e-14, atol=1e-300)
            assert np.allclose(single[2], model_point[i], rtol=1e-15, atol=0)
        assert np.array_equal(chart.to_coords(H[i]), chart.to_coords(H[i : i + 1])[0])
    assert np.allclose(chart.to_coords(H), q, atol=1e-9) and chart.in_domain(q).shape == (6,)


def test_gamma_is_the_elevation_of_the_image_corner_ray():
    chart = make_chart()
    horizontal, vertical = CAMERA.half_fov()
    assert chart.alpha == pytest.approx(horizontal)
    # The apex ray at q2 = alpha, q3 = gamma hits the pyramid's corner edge: x/z = tan(alpha), y/z = tan(beta).
    u = chart.from_coords([1.0, chart.alpha, chart.gamma, 0, 0, 0]).d - [0, 0, chart.apex_offset]
    assert u[0] / u[2] == pytest.approx(np.tan(horizontal))
    assert u[1] / u[2] == pytest.approx(np.tan(vertical))
    assert chart.gamma < vertical


def features_in_view_for_random_rotations(chart, q, rng, rotations=10):
    """(n,) True where the features are in the FOV for each of ``rotations`` random rotations about T(q)."""
    translation = np.repeat(chart.from_coords(q).d, rotations, axis=0)
    poses = Pose(so3_exp(rng.normal(size=(len(translation), 3))), translation)
    in_view = np.all(CAMERA.project_in_front(poses.apply(TARGET.points))[2], axis=-1)
    return in_view.reshape(len(q), rotations).all(axis=1)


def test_minimal_apex_offset_keeps_features_in_view_and_the_printed_offset_does_not():
    rng = np.random.default_rng(2)
    safe = make_chart()
    assert safe.apex_offset == pytest.approx(TARGET.rho / np.sin(min(CAMERA.half_fov())))
    q = random_domain_coords(safe, rng, 300)
    # The rho-sphere about T inside the FOV pyramid: every rotation keeps the features in view.
    assert sphere_in_fov(CAMERA, safe.from_coords(q), TARGET.rho).all()
    assert features_in_view_for_random_rotations(safe, q, rng).all()
    printed = make_chart(apex_offset=TARGET.rho)  # varrho = rho, as the text reads
    corner = np.array([[0.05, 0.999 * printed.alpha, 0.999 * printed.gamma, 0, 0, 0]])
    assert not sphere_in_fov(CAMERA, printed.from_coords(corner), TARGET.rho)[0]
    assert not features_in_view_for_random_rotations(printed, corner, rng, rotations=200)[0]


def test_apex_reference_range_implies_facing_but_full_range_does_not():
    rng = np.random.default_rng(3)
    chart = make_chart("apex")
    assert chart.q45_max < np.pi / 2
    assert chart.facing(chart.from_coords(random_domain_coords(chart, rng, 2000))).all()
    full = [0.02, 0.99 * chart.alpha, 0.99 * chart.gamma, 1.5, 0.0, 0.0]  # inside the printed box
    assert not chart.facing(chart.from_coords(full))


def test_line_of_sight_range_is_exactly_the_facing_set():
    rng = np.random.default_rng(4)
    chart = make_chart("line_of_sight")
    H = random_poses(rng, 2000, spread=0.3)
    q = chart.to_coords(H)
    in_euler_box = np.all(np.abs(q[:, 3:5]) < np.pi / 2, axis=1)
    assert np.array_equal(in_euler_box, chart.facing(H)) and np.array_equal(in_euler_box, TARGET.unoccluded(H).all(axis=-1))
    assert 0.2 < in_euler_box.mean() < 0.8  # both sides are well sampled


def test_in_domain_is_table_1s_box():
    chart = make_chart("apex")
    inside = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 3.0])
    edges = np.array([[-1e-3, 0, 0, 0, 0, 0], [0, 1.001, 0, 0, 0, 0], [0, 0, -1.001, 0, 0, 0],
                      [0, 0, 0, 1.001, 0, 0], [0, 0, 0, 0, -1.001, 0]])
    q = inside + edges * np.array([1.0, *chart.half_widths, 1.0])
    q[0, 0] = -1e-3
    assert chart.in_domain(inside) and not chart.in_domain(q).any()
    assert chart.in_domain(inside + [0, 0, 0, 0, 0, 100.0])  # q6 is unbounded


# --- Jacobians ------------------------------------------------------------------------------------


def finite_difference_twist(chart, q, eps=1e-6):
    """Columns xi_j (n, 6, 6) with dH/dq_j = -xi_j^ H, from central differences of H = h(q):
    dH/dq_j H^-1 = [[dR R^T, dd - dR R^T d], [0, 0]] gives w_j = -vee(dR R^T), v_j = -(dd - dR R^T d)."""
    H = chart.from_coords(q)
    dR = central_difference(lambda x: chart.from_coords(x).R.reshape(-1, 9), q, eps).reshape(-1, 3, 3, 6)
    dd = central_difference(lambda x: chart.from_coords(x).d, q, eps)
    spin = np.einsum("nikj,nlk->njil", dR, H.R)  # dR_j R^T, (n, 6, 3, 3)
    w = -vee(spin)
    v = -(np.swapaxes(dd, 1, 2) - np.einsum("njil,nl->nji", spin, H.d))
    return np.swapaxes(np.concatenate([v, w], axis=-1), 1, 2)


@pytest.mark.parametrize("reference", REFERENCES)
def test_twist_jacobian_matches_finite_differences_of_the_chart(reference):
    chart = make_chart(reference)
    q = random_domain_coords(chart, np.random.default_rng(5), 30)
    assert np.allclose(chart.twist_jacobian(q), finite_difference_twist(chart, q), atol=1e-7)


def test_translation_and_angle_jacobians_match_finite_differences():
    chart = make_chart()
    rng = np.random.default_rng(13)
    q = random_domain_coords(chart, rng, 50)
    numerical = central_difference(lambda x: chart.translation(np.concatenate([x, q[:, 3:]], -1)), q[:, :3], 1e-6)
    assert np.allclose(chart.translation_jacobian(q), numerical, atol=1e-8)
    v = chart.translation(q)
    grad_a, grad_e = spherical_angle_gradients(v)
    numerical = central_difference(lambda x: np.stack(spherical_angles(x), -1), v, 1e-7)
    assert np.allclose(np.stack([grad_a, grad_e], -2), numerical, atol=1e-7)


@pytest.mark.parametrize("reference", REFERENCES)
def test_qdot_twist_and_wrench_maps_are_consistent(reference):
    chart = make_chart(reference)
    rng = np.random.default_rng(6)
    q = random_domain_coords(chart, rng, 50, shrink=0.95)
    qdot, force = rng.normal(size=(2, 50, 6))
    twist = np.einsum("nij,nj->ni", chart.twist_jacobian(q), qdot)
    assert np.allclose(np.linalg.solve(chart.twist_jacobian(q), twist[..., None])[..., 0], qdot)
    wrench = chart.wrench_from_generalized_force(q, force)
    assert np.allclose(np.sum(wrench * twist, -1), np.sum(force * qdot, -1))  # equal power
    # Moving the camera with that twist moves the target pose along dH/dt = -xi^ H.
    dt = 1e-6
    moved = se3_exp(-dt * twist) @ chart.from_coords(q)
    assert np.allclose((chart.to_coords(moved) - q) / dt, qdot, atol=1e-4)


def test_twist_jacobian_is_singular_at_the_euler_gimbal_lock_and_the_wrench_marks_it():
    chart = make_chart("apex")
    q = np.array([[0.5, 0.1, -0.1, 0.2, 0.3, 0.4], [0.5, 0.1, -0.1, 0.2, np.pi / 2, 0.4]])
    M = chart.twist_jacobian(q)
    assert abs(np.linalg.det(M[1])) < 1e-12 < abs(np.linalg.det(M[0]))
    wrench = chart.wrench_from_generalized_force(q, np.ones((2, 6)))
    assert np.isnan(wrench[1]).all() and np.allclose(wrench[0], np.linalg.solve(M[0].T, np.ones(6)))


# --- b1, b2 and the NF ----------------------------------------------------------------------------


def goal_nf(reference="line_of_sight"):
    chart = make_chart(reference)
    goal = chart.from_coords([0.35, 0.1, -0.05, 0.2, -0.1, 0.4])
    return chart, FaceNavigationFunction(chart, goal)


@pytest.mark.parametrize("reference", REFERENCES)
def test_nf_gradient_matches_finite_differences(reference):
    chart, nf = goal_nf(reference)
    q = random_domain_coords(chart, np.random.default_rng(7), 100, shrink=0.95)
    expected = central_difference(lambda x: nf.value_q(x)[..., None], q, 1e-6)[..., 0, :]
    assert np.allclose(nf.gradient_q(q), expected, rtol=1e-5, atol=1e-8)
    assert np.allclose(nf.value(chart.from_coords(q)), nf.value_q(q))


@pytest.mark.parametrize("scale", [1.0, 0.05, 0.8, 7.0])
def test_b2_of_b1_is_free_of_b1s_length_scale(scale, monkeypatch):
    """(a - a*)/(1 - a a*) with a = (q1 - s)/(q1 + s) is (q1 - q1*)/(q1 + q1*): no scale s reaches the NF."""
    from vsim.math import face_chart

    monkeypatch.setattr(face_chart, "Q1_SCALE_M", scale)
    chart = make_chart()
    rng = np.random.default_rng(16)
    q, goal = random_domain_coords(chart, rng, 20), random_domain_coords(chart, rng, 1)[0]
    assert not np.allclose(chart.b1(q)[:, 0], (q[:, 0] - 1.0) / (q[:, 0] + 1.0)) or scale == 1.0  # the scale acted
    warped = b2(chart.b1(q), chart.b1(goal))
    assert np.allclose(warped[:, 0], (q[:, 0] - goal[0]) / (q[:, 0] + goal[0]), rtol=1e-12, atol=1e-15)


def test_b1_derivative_matches_finite_differences():
    chart = make_chart()
    q = random_domain_coords(chart, np.random.default_rng(15), 20)
    numerical = central_difference(chart.b1, q, 1e-7)
    assert np.allclose(numerical, np.eye(6) * chart.b1_derivative(q)[:, None, :], rtol=1e-6, atol=1e-9)
    assert np.all(np.abs(chart.b1(q)[:, :5]) < 1.0)


def test_b2_puts_the_goal_at_the_origin_and_its_derivative_is_exact():
    rng = np.random.default_rng(8)
    a_star = np.concatenate([rng.uniform(-0.9, 0.9, 5), [2.0]])
    assert np.allclose(b2(a_star, a_star), 0.0)
    a = np.concatenate([rng.uniform(-0.99, 0.99, 5), [-2.5]])
    x = b2(a, a_star)
    assert np.all(np.abs(x[:5]) < 1.0) and x[5] == pytest.approx(-4.5 + 2 * np.pi)
    edge = b2(np.array([0.999999] * 5 + [0.0]), a_star)
    assert np.allclose(edge[:5], 1.0, atol=1e-4)  # the boundary stays the boundary
    numerical = central_difference(lambda v: b2(v, a_star), a, 1e-7)
    assert np.allclose(numerical, np.diag(b2_derivative(a, a_star)), rtol=1e-6, atol=1e-9)


def test_nf_tends_to_one_on_the_whole_boundary():
    chart, nf = goal_nf()
    bounds = [(0, 1e-9), (0, 1e7)] + [
        (j, sign * (1 - 1e-9) * width) for j, width in zip(range(1, 5), chart.half_widths) for sign in (-1, 1)
    ]
    q = np.repeat(nf.goal_coords[None], len(bounds), axis=0)
    for row, (index, value) in enumerate(bounds):
        q[row, index] = value
    assert np.all(nf.value_q(q) > 1 - 1e-6)
    outside = nf.goal_coords.copy()
    outside[1] = 1.01 * chart.alpha
    value, gradient, model_point = nf.evaluate(outside)
    assert value == 1.0 and np.all(gradient == 0.0) and np.isnan(model_point).all()


def numerical_hessian(gradient, q, eps=1e-5):
    H = central_difference(gradient, q, eps)
    return 0.5 * (H + np.swapaxes(H, -1, -2))


def test_goal_is_a_nondegenerate_minimum_and_the_antipode_a_saddle():
    chart, nf = goal_nf()
    goal = nf.goal_coords
    assert nf.value_q(goal) == 0.0
    assert np.allclose(nf.gradient_q(goal), 0.0, atol=1e-14)
    assert np.all(np.linalg.eigvalsh(numerical_hessian(nf.gradient_q, goal)) > 1e-3)
    saddle = goal + [0, 0, 0, 0, 0, np.pi]
    assert np.allclose(nf.gradient_q(saddle), 0.0, atol=1e-12)
    eigenvalues = np.linalg.eigvalsh(numerical_hessian(nf.gradient_q, saddle))
    assert eigenvalues.min() < -1e-3 and np.sum(eigenvalues > 1e-3) == 5
    assert nf_value(nf.model_point(saddle)) == pytest.approx(2 / 3)  # phi~ = 2 at (0, pi)


def test_nf_gradient_matches_finite_differences_in_the_model_space_and_vanishes_only_at_the_critical_points():
    rng = np.random.default_rng(9)
    x = rng.uniform(-0.95, 0.95, (500, 6))
    x[:, 5] = rng.uniform(-np.pi, np.pi, 500)
    assert np.linalg.norm(nf_gradient(x), axis=1).min() > 1e-4
    numerical = central_difference(lambda v: nf_value(v)[..., None], x[:50], 1e-7)[..., 0, :]
    assert np.allclose(nf_gradient(x[:50]), numerical, rtol=1e-5, atol=1e-8)
    outside = x[:3].copy()
    outside[:, 2] = [1.0, -1.0, 3.0]
    assert np.all(nf_value(outside) == 1.0) and np.all(nf_gradient(outside) == 0.0)


def test_descent_twist_decreases_the_nf():
    chart, nf = goal_nf()
    q = random_domain_coords(chart, np.random.default_rng(10), 20, shrink=0.9)
    H = chart.from_coords(q)
    twist = nf.descent_twist(q, gain=1.0)
    moved = se3_exp(-1e-5 * twist) @ H
    assert np.all(nf.value(moved) < nf.value(H))
    # To first order: d phi_bar / dt = -k |D_q phi_bar|^2 along qdot = -k D_q phi_bar.
    dt = 1e-7
    rate = (nf.value(se3_exp(-dt * twist) @ H) - nf.value(H)) / dt
    assert np.allclose(rate, -np.sum(nf.gradient_q(q) ** 2, -1), rtol=1e-4, atol=1e-9)


def test_damped_wrench_balances_power_and_damps_the_twist():
    chart, nf = goal_nf("apex")
    rng = np.random.default_rng(16)
    q = random_domain_coords(chart, rng, 40, shrink=0.9)
    twist = rng.normal(size=(40, 6))
    damping = np.repeat([2.0, 0.5], 3)
    wrench = nf.damped_wrench(q, twist, 1.5, damping)
    qdot = np.linalg.solve(chart.twist_jacobian(q), twist[..., None])[..., 0]
    # F . xi = u . qdot with u = -k D_q phi_bar - M^T B M qdot.
    expected = -1.5 * np.sum(nf.gradient_q(q) * qdot, -1) - np.sum(twist * damping * twist, -1)
    assert np.allclose(np.sum(wrench * twist, -1), expected)


def test_per_world_goals_are_indexed_by_worlds():
    chart = make_chart()
    rng = np.random.default_rng(17)
    goals = chart.from_coords(random_domain_coords(chart, rng, 3, shrink=0.5))
    nf = FaceNavigationFunction(chart, goals)
    assert nf.goal_model.shape == (3, 6)
    q = random_domain_coords(chart, rng, 5, shrink=0.9)
    worlds = np.array([2, 0, 2, 1, 0])
    value, gradient, model_point = nf.evaluate(q, worlds)
    for row, world in enumerate(worlds):
        alone = FaceNavigationFunction(chart, goals[world]).evaluate(q[row])
        assert np.allclose(alone[0], value[row], rtol=1e-15) and np.allclose(alone[1], gradient[row], rtol=1e-14)
        assert np.allclose(alone[2], model_point[row], rtol=1e-15)
    assert np.allclose(nf.value_q(nf.goal_coords), 0.0)  # without worlds: one row per goal


def test_goal_outside_the_visible_set_is_rejected():
    chart = make_chart()
    with pytest.raises(ValueError, match="outside"):
        FaceNavigationFunction(chart, Pose(rot_y(np.pi), [0, 0, 1.0]))  # face turned away
    inside = chart.from_coords([0.35, 0.1, -0.05, 0.2, -0.1, 0.4])
    with pytest.raises(ValueError, match="outside"):  # one goal of two outside
        FaceNavigationFunction(chart, Pose.stack([inside, Pose(rot_y(np.pi), [0, 0, 1.0])]))
