import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math.face_chart import (
    FaceChart,
    FaceNavigationFunction,
    b2,
    b2_derivative,
    euler_rotation,
    nf_gradient,
    nf_value,
    reference_rotation,
)
from vsim.math.se3 import Pose, rot_x, rot_y, rot_z, se3_exp, se3_log, so3_exp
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


def random_rotation(rng):
    return se3_exp(np.concatenate([np.zeros(3), rng.normal(size=3)])).R


def assert_poses_close(A, B, atol=1e-9):
    assert np.allclose(A.R, B.R, atol=atol) and np.allclose(A.d, B.d, atol=atol)


def test_elementary_rotations_match_the_printed_matrices():
    rng = np.random.default_rng(0)
    q2, q3, q4, q5, q6 = rng.uniform(-1.5, 1.5, 5)
    c2, s2, c3, s3 = np.cos(q2), np.sin(q2), np.cos(q3), np.sin(q3)
    printed_R2 = np.array([[c2, -s2 * s3, s2 * c3], [0, c3, s3], [-s2, -c2 * s3, c2 * c3]])
    assert np.allclose(reference_rotation(q2, q3), printed_R2)
    assert np.allclose(euler_rotation(q4, q5, q6), rot_x(-q4) @ rot_y(-q5) @ rot_z(-q6))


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
    for q in random_domain_coords(chart, rng, 300):
        assert np.allclose(chart.to_coords(chart.from_coords(q)), q, atol=1e-9)
    for _ in range(300):
        d = rng.normal(size=3) * 0.5 + [0, 0, 1.0]
        H = Pose(random_rotation(rng), d)
        assert_poses_close(chart.from_coords(chart.to_coords(H)), H)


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
    translation = chart.from_coords(q).d
    return all(
        np.all(CAMERA.in_fov(Pose(random_rotation(rng), translation).apply(TARGET.points)))
        for _ in range(rotations)
    )


def test_minimal_apex_offset_keeps_features_in_view_and_the_printed_offset_does_not():
    rng = np.random.default_rng(2)
    safe = make_chart()
    assert safe.apex_offset == pytest.approx(TARGET.rho / np.sin(min(CAMERA.half_fov())))
    for q in random_domain_coords(safe, rng, 300):
        # The rho-sphere about T inside the FOV pyramid: every rotation keeps the features in view.
        assert sphere_in_fov(CAMERA, safe.from_coords(q), TARGET.rho)
        assert features_in_view_for_random_rotations(safe, q, rng)
    printed = make_chart(apex_offset=TARGET.rho)  # varrho = rho, as the text reads
    corner = np.array([0.05, 0.999 * printed.alpha, 0.999 * printed.gamma, 0, 0, 0])
    assert not sphere_in_fov(CAMERA, printed.from_coords(corner), TARGET.rho)
    assert not features_in_view_for_random_rotations(printed, corner, rng, rotations=200)


def test_apex_reference_range_implies_facing_but_full_range_does_not():
    rng = np.random.default_rng(3)
    chart = make_chart("apex")
    assert chart.q45_max < np.pi / 2
    for q in random_domain_coords(chart, rng, 2000):
        assert chart.facing(chart.from_coords(q))
    full = [0.02, 0.99 * chart.alpha, 0.99 * chart.gamma, 1.5, 0.0, 0.0]  # inside the printed box
    assert not chart.facing(chart.from_coords(full))


def test_line_of_sight_range_is_exactly_the_facing_set():
    rng = np.random.default_rng(4)
    chart = make_chart("line_of_sight")
    for _ in range(2000):
        H = Pose(random_rotation(rng), rng.normal(size=3) * 0.3 + [0, 0, 1.0])
        q = chart.to_coords(H)
        in_euler_box = abs(q[3]) < np.pi / 2 and abs(q[4]) < np.pi / 2
        assert in_euler_box == chart.facing(H) == TARGET.facing(H)


def finite_difference_twist(chart, q, eps=1e-6):
    """Columns xi_j with h(q + t e_j) ~ exp(-t xi_j^) h(q), by central differences."""
    H_inverse = chart.from_coords(q).inverse()
    columns = []
    for j in range(6):
        step = np.zeros(6)
        step[j] = eps
        forward = se3_log(chart.from_coords(q + step) @ H_inverse)
        backward = se3_log(chart.from_coords(q - step) @ H_inverse)
        columns.append(-(forward - backward) / (2 * eps))
    return np.column_stack(columns)


@pytest.mark.parametrize("reference", REFERENCES)
def test_twist_jacobian_matches_finite_differences_of_the_chart(reference):
    chart = make_chart(reference)
    rng = np.random.default_rng(5)
    for q in random_domain_coords(chart, rng, 30):
        assert np.allclose(chart.twist_jacobian(q), finite_difference_twist(chart, q), atol=1e-7)


def test_qdot_twist_and_wrench_maps_are_consistent():
    chart = make_chart()
    rng = np.random.default_rng(6)
    q = random_domain_coords(chart, rng, 1)[0]
    qdot, force = rng.normal(size=(2, 6))
    twist = chart.twist_jacobian(q) @ qdot
    assert np.allclose(chart.qdot_from_twist(q, twist), qdot)
    wrench = chart.wrench_from_generalized_force(q, force)
    assert wrench @ twist == pytest.approx(force @ qdot)  # equal power
    # Moving the camera with that twist moves the target pose along dH/dt = -xi^ H.
    dt = 1e-6
    moved = se3_exp(-dt * twist) @ chart.from_coords(q)
    assert np.allclose((chart.to_coords(moved) - q) / dt, qdot, atol=1e-4)


def goal_nf(reference="line_of_sight"):
    chart = make_chart(reference)
    goal = chart.from_coords([0.35, 0.1, -0.05, 0.2, -0.1, 0.4])
    return chart, FaceNavigationFunction(chart, goal)


def numerical_gradient(f, q, eps=1e-6):
    gradient = np.zeros(6)
    for j in range(6):
        step = np.zeros(6)
        step[j] = eps
        gradient[j] = (f(q + step) - f(q - step)) / (2 * eps)
    return gradient


@pytest.mark.parametrize("reference", REFERENCES)
def test_nf_gradient_matches_finite_differences(reference):
    chart, nf = goal_nf(reference)
    rng = np.random.default_rng(7)
    for q in random_domain_coords(chart, rng, 100, shrink=0.95):
        expected = numerical_gradient(nf.value_q, q)
        assert np.allclose(nf.gradient_q(q), expected, rtol=1e-5, atol=1e-8)
        assert nf.value(chart.from_coords(q)) == pytest.approx(nf.value_q(q))


def test_b2_puts_the_goal_at_the_origin_and_its_derivative_is_exact():
    rng = np.random.default_rng(8)
    a_star = np.concatenate([rng.uniform(-0.9, 0.9, 5), [2.0]])
    assert np.allclose(b2(a_star, a_star), 0.0)
    a = np.concatenate([rng.uniform(-0.99, 0.99, 5), [-2.5]])
    x = b2(a, a_star)
    assert np.all(np.abs(x[:5]) < 1.0) and x[5] == pytest.approx(-4.5 + 2 * np.pi)
    edge = b2(np.array([0.999999] * 5 + [0.0]), a_star)
    assert np.allclose(edge[:5], 1.0, atol=1e-4)  # the boundary stays the boundary
    eps = 1e-7
    numerical = [(b2(a + eps * e, a_star) - b2(a - eps * e, a_star))[i] / (2 * eps) for i, e in enumerate(np.eye(6))]
    assert np.allclose(b2_derivative(a, a_star), numerical, rtol=1e-6)


def test_nf_tends_to_one_on_the_whole_boundary():
    chart, nf = goal_nf()
    q_inner = nf.goal_coords.copy()
    bounds = [(0, 1e-9), (0, 1e7)] + [
        (j, sign * (1 - 1e-9) * width) for j, width in zip(range(1, 5), chart.half_widths) for sign in (-1, 1)
    ]
    for index, value in bounds:
        q = q_inner.copy()
        q[index] = value
        assert nf.value_q(q) > 1 - 1e-6
    q[1] = 1.01 * chart.alpha
    assert nf.value_q(q) == 1.0 and np.all(nf.gradient_q(q) == 0.0)


def numerical_hessian(gradient, q, eps=1e-5):
    H = np.column_stack([(gradient(q + eps * e) - gradient(q - eps * e)) / (2 * eps) for e in np.eye(6)])
    return 0.5 * (H + H.T)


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


def test_nf_gradient_is_nonzero_at_random_model_points():
    _, nf = goal_nf()
    rng = np.random.default_rng(9)
    x = rng.uniform(-0.95, 0.95, (500, 6))
    x[:, 5] = rng.uniform(-np.pi, np.pi, 500)
    norms = [np.linalg.norm(nf_gradient(point)) for point in x]
    assert min(norms) > 1e-4


def test_descent_twist_decreases_the_nf():
    chart, nf = goal_nf()
    rng = np.random.default_rng(10)
    for q in random_domain_coords(chart, rng, 20, shrink=0.9):
        H = chart.from_coords(q)
        twist = nf.descent_twist(q, gain=1.0)
        moved = se3_exp(-1e-5 * twist) @ H
        assert nf.value(moved) < nf.value(H)


def test_goal_outside_the_visible_set_is_rejected():
    chart = make_chart()
    with pytest.raises(ValueError):
        FaceNavigationFunction(chart, Pose(rot_y(np.pi), [0, 0, 1.0]))  # face turned away


@pytest.mark.parametrize("reference", ["line_of_sight", "apex"])
def test_compiled_chart_and_laws_equal_the_reference(reference):
    """vsim/controllers/_face_kernels.py against FaceChart / FaceNavigationFunction on random poses:
    h^-1, the box, the NF with its q-gradient and model point, M(q), both laws and the chart metric."""
    from vsim.controllers import _face_kernels as kernels

    chart = FaceChart(0.5, 0.4, 0.1, rotation_reference=reference, q1_scale=0.8)
    parameters = kernels.chart_parameters(chart)
    nf = FaceNavigationFunction(chart, Pose(np.eye(3), [0.0, 0.0, 0.7]))
    rng = np.random.default_rng(11)
    damping = np.array([2.0, 2.0, 2.0, 0.6, 0.6, 0.6])
    inside = 0
    for _ in range(2000):
        pose = Pose(so3_exp(rng.normal(size=3) * 0.6), [rng.normal() * 0.2, rng.normal() * 0.2, 0.4 + rng.random()])
        q = chart.to_coords(pose)
        compiled_q = kernels.chart_coords(pose.R, pose.d, parameters)
        assert np.allclose(compiled_q, q, atol=1e-14)
        assert kernels.in_domain(compiled_q, parameters) == chart.in_domain(q)
        value, gradient, model_point = nf.evaluate(q)
        compiled_value, compiled_gradient, compiled_point = kernels.nf_evaluate(compiled_q, nf.goal_model, parameters)
        assert compiled_value == pytest.approx(value, abs=1e-14)
        assert np.allclose(compiled_gradient, gradient, atol=1e-13) and np.allclose(compiled_point, model_point, atol=1e-14)
        M = chart.twist_jacobian(q)
        assert np.allclose(kernels.twist_jacobian(compiled_q, parameters), M, atol=1e-14)
        twist, g = rng.normal(size=6), rng.normal(size=6)
        assert np.allclose(kernels.chart_metric_twist(pose.R, pose.d, parameters, g, 1.3), M @ (-1.3 * (M.T @ g)), atol=1e-12)
        status, command, phi, theta_error, facing = kernels.face_nf_law(
            pose.R, pose.d, parameters, nf.goal_model, 1.3, False, damping, twist
        )
        assert facing == chart.facing(pose)
        if not chart.in_domain(q):
            assert status == kernels.OUTSIDE_DOMAIN and not np.any(command)
            continue
        inside += 1
        assert status == kernels.SOLVED and phi == pytest.approx(value, abs=1e-14)
        assert theta_error == pytest.approx(model_point[5], abs=1e-14)
        assert np.allclose(command, nf.descent_twist(q, 1.3, gradient), atol=1e-12)
        status, command, _, _, _ = kernels.face_nf_law(pose.R, pose.d, parameters, nf.goal_model, 1.3, True, damping, twist)
        expected = nf.damped_wrench(q, twist, 1.3, damping, gradient)
        assert np.allclose(command, expected, rtol=1e-10, atol=1e-10)
    assert inside > 500
