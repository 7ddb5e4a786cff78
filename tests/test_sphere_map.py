"""Paper 001: camera map c and inverse (46), C (18), f (28)-(30), F (31), J = F C, (38)-(41)."""
import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math.se3 import Pose, rot_x, se3_exp, so3_exp, so3_log
from vsim.math.sphere_map import (
    PAPER_FROM_CAMERA_TWIST,
    SafeSet,
    approximate_sphere_image,
    camera_map,
    camera_map_inverse,
    image_jacobian,
    image_jacobian_camera,
    in_image_space,
    mark_distance,
    model_jacobian,
    model_map,
    model_map_inverse,
    sphere_jacobian,
    sphere_jacobian_camera,
    visibility,
)
from vsim.math.navigation import in_model_space
from vsim.sensing.analytic import AnalyticSensor
from vsim.targets import MarkedSphere

RHO = 0.1
SAFE = SafeSet(theta=0.25, lambda_min=0.04, lambda_max=0.27, epsilon=0.02)
STEP = 1e-6


def wrap(angle):
    return (angle + np.pi) % (2 * np.pi) - np.pi


def random_visible_pose(rng):
    """A pose in V with some margin: any rotation, the centre 1.2 to 10 radii away."""
    while True:
        R = so3_exp(rng.normal(size=3) * 2.0)
        d = rng.normal(size=3)
        d[2] = abs(d[2]) + 0.3
        d *= rng.uniform(1.2, 10.0) * RHO / np.linalg.norm(d)
        pose = Pose(R, d)
        if visibility(pose, RHO) > 0.02 * RHO:
            return pose


def random_z(rng, radius=0.97):
    def disk():
        angle, r = rng.uniform(0, 2 * np.pi), radius * np.sqrt(rng.uniform())
        return [r * np.cos(angle), r * np.sin(angle)]

    return np.array([*disk(), rng.uniform(-np.pi, np.pi), rng.uniform(-radius, radius), *disk()])


def image_velocity_fd(curve, step=STEP):
    """(xi, lambda_dot, s_dot) of a curve t -> (Q, lambda, s) by central differences."""
    Qp, lp, sp = curve(step)
    Qm, lm, sm = curve(-step)
    xi = so3_log(Qp @ Qm.T) / (2 * step)  # right trivialisation, eq. (17)
    return np.concatenate([xi, [(lp - lm) / (2 * step)], (sp - sm) / (2 * step)])


def relative_error(analytic, numeric):
    return np.linalg.norm(analytic - numeric) / np.linalg.norm(analytic)


def paper_motion(twist_omega_v, t, pose):
    """H(t) with Hdot H^-1 = [omega^ v] (paper eq. 15): exp(t xi^) H, se3_exp takes (v, omega)."""
    omega, v = twist_omega_v[:3], twist_omega_v[3:]
    return se3_exp(t * np.concatenate([v, omega])) @ pose


def camera_motion(camera_twist, t, pose):
    """dH/dt = -xi_cam^ H for the camera body twist xi_cam = (v, w)."""
    return se3_exp(-t * np.asarray(camera_twist)) @ pose


def tangent_basis(centre, rng):
    """A basis (7x6) of T_y Y in the identification (xi, lambda_dot, s_dot) of eq. (16)."""
    t1 = np.cross(centre, rng.normal(size=3))
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(centre, t1)
    basis = np.zeros((7, 6))
    basis[0:3, 0:3] = np.eye(3)
    basis[3, 3] = 1.0
    basis[4:7, 4] = t1
    basis[4:7, 5] = t2
    return basis


def test_inverse_camera_map_recovers_random_visible_poses():
    rng = np.random.default_rng(10)
    for _ in range(200):
        pose = random_visible_pose(rng)
        Q, radius, centre = camera_map(pose, RHO)
        assert np.allclose(Q.T @ Q, np.eye(3), atol=1e-12) and np.linalg.det(Q) > 0
        assert in_image_space(Q, radius, centre)  # Proposition I: c(V) in Y (13)
        back = camera_map_inverse(Q, radius, centre, RHO)
        assert np.max(np.abs(back.R - pose.R)) < 1e-9
        assert np.max(np.abs(back.d - pose.d)) < 1e-9
        assert mark_distance(Q, radius, centre, RHO) == pytest.approx(
            np.linalg.norm(pose.d - RHO * pose.R[:, 2]), rel=1e-9
        )


def test_camera_map_of_inverse_is_identity_on_image_space():
    rng = np.random.default_rng(11)
    for _ in range(100):
        Q, radius, centre = model_map_inverse(random_z(rng), SAFE)
        Q2, radius2, centre2 = camera_map(camera_map_inverse(Q, radius, centre, RHO), RHO)
        assert np.allclose(Q2, Q, atol=1e-9) and radius2 == pytest.approx(radius, abs=1e-12)
        assert np.allclose(centre2, centre, atol=1e-12)


def test_camera_map_geometry_straight_ahead():
    """Identity rotation, centre on the axis: q1 = s = e3, q2 = r2 = e2, lambda = rho/|d|."""
    Q, radius, centre = camera_map(Pose(np.eye(3), [0.0, 0.0, 0.5]), RHO)
    assert np.allclose(Q, np.column_stack([[0, 0, 1.0], [0, 1.0, 0], [-1.0, 0, 0]]))
    assert radius == pytest.approx(0.2)
    assert np.allclose(centre, [0.0, 0.0, 1.0])


def test_camera_map_refuses_a_hidden_mark_and_visibility_matches_the_target():
    hidden = Pose(rot_x(np.pi), [0.0, 0.0, 0.5])  # mark on the far side
    assert visibility(hidden, RHO) < 0
    with pytest.raises(ValueError, match="hidden"):
        camera_map(hidden, RHO)
    rng = np.random.default_rng(12)
    target = MarkedSphere(radius=RHO)
    for _ in range(100):
        pose = Pose(so3_exp(rng.normal(size=3) * 2), [0.0, 0.0, rng.uniform(0.15, 1.0)])
        assert (visibility(pose, RHO) > 0) == bool(target.unoccluded(pose)[0])


def test_in_image_space_rejects_a_mark_beyond_the_outline():
    facing = np.column_stack([[0, 0, 1.0], [0, 1.0, 0], [-1.0, 0, 0]])  # q1 = e3
    Q = so3_exp([0.3, 0.0, 0.0]) @ facing  # q1 at 0.3 rad from s = e3; asin(0.2) < 0.3 < asin(0.35)
    assert not in_image_space(Q, 0.2, np.array([0.0, 0.0, 1.0]))
    assert in_image_space(Q, 0.35, np.array([0.0, 0.0, 1.0]))


def test_image_jacobian_against_finite_differences():
    rng = np.random.default_rng(13)
    for _ in range(30):
        pose = random_visible_pose(rng)
        y = camera_map(pose, RHO)
        numeric = np.column_stack(
            [image_velocity_fd(lambda t: camera_map(paper_motion(e, t, pose), RHO)) for e in np.eye(6)]
        )
        assert relative_error(image_jacobian(*y, RHO), numeric) <= 1e-6


def test_camera_twist_jacobian_signs():
    """C_cam xi_cam against differences along dH/dt = -xi_cam^ H, and two signs by hand."""
    rng = np.random.default_rng(14)
    for _ in range(10):
        pose = random_visible_pose(rng)
        y = camera_map(pose, RHO)
        numeric = np.column_stack(
            [image_velocity_fd(lambda t: camera_map(camera_motion(e, t, pose), RHO)) for e in np.eye(6)]
        )
        assert relative_error(image_jacobian_camera(*y, RHO), numeric) <= 1e-6
        assert np.allclose(image_jacobian_camera(*y, RHO), image_jacobian(*y, RHO) @ PAPER_FROM_CAMERA_TWIST)
    y = camera_map(Pose(np.eye(3), [0.0, 0.0, 0.5]), RHO)
    forward = image_jacobian_camera(*y, RHO) @ np.array([0, 0, 1.0, 0, 0, 0])
    assert forward[3] > 0  # the camera moves towards the sphere: lambda grows
    roll = image_jacobian_camera(*y, RHO) @ np.array([0, 0, 0, 0, 0, 1.0])
    assert roll[2] < 0  # the camera rolls about +z: the image turns about -z


def test_model_map_round_trips_and_boundaries():
    rng = np.random.default_rng(15)
    for _ in range(100):
        z = random_z(rng)
        y = model_map_inverse(z, SAFE)
        assert SAFE.contains(*y)
        z2 = model_map(*y, SAFE)
        assert np.allclose(wrap(z2 - z), 0.0, atol=1e-12)
        Q2, radius2, centre2 = model_map_inverse(z2, SAFE)
        assert np.allclose(Q2, y[0], atol=1e-12) and np.allclose(centre2, y[2], atol=1e-12)
        assert radius2 == pytest.approx(y[1], abs=1e-14)


def random_unit_near(axis, max_angle, rng):
    """A unit vector at a uniform random angle in [0, max_angle] from ``axis``."""
    normal = np.cross(axis, rng.normal(size=3))
    return so3_exp(normal / np.linalg.norm(normal) * rng.uniform(0, max_angle)) @ axis


def test_safe_set_is_the_preimage_of_the_model_space():
    """||u|| <= 1, ||v|| <= 1, |zeta| <= 1 iff the three conditions of (26), one by one."""
    rng = np.random.default_rng(16)
    for _ in range(500):
        centre = random_unit_near(np.array([0.0, 0.0, 1.0]), 1.5 * SAFE.theta, rng)
        radius = rng.uniform(SAFE.epsilon + 0.005, 1.3 * SAFE.lambda_max)
        q1 = random_unit_near(centre, 1.5 * np.arcsin(radius - SAFE.epsilon), rng)
        q2 = np.cross(q1, rng.normal(size=3))
        q2 /= np.linalg.norm(q2)
        Q = np.column_stack([q1, q2, np.cross(q1, q2)])
        z = model_map(Q, radius, centre, SAFE)
        assert (np.hypot(z[4], z[5]) <= 1.0) == (centre[2] >= np.cos(SAFE.theta))
        assert (np.hypot(z[0], z[1]) <= 1.0) == (q1 @ centre >= np.sqrt(1 - (radius - SAFE.epsilon) ** 2))
        assert (abs(z[3]) <= 1.0) == (SAFE.lambda_min <= radius <= SAFE.lambda_max)
        assert SAFE.contains(Q, radius, centre) == in_model_space(z)


def test_safe_set_conditions_one_by_one():
    Q, radius, centre = model_map_inverse(np.zeros(6), SAFE)
    assert SAFE.contains(Q, radius, centre)
    assert not SAFE.contains(Q, SAFE.lambda_max + 1e-6, centre)
    assert not SAFE.contains(Q, SAFE.lambda_min - 1e-6, centre)
    tilted = so3_exp([SAFE.theta + 1e-3, 0.0, 0.0])
    assert not SAFE.contains(tilted @ Q, radius, tilted @ centre)
    mark_out = so3_exp([np.arcsin(radius - SAFE.epsilon) + 1e-3, 0.0, 0.0])
    assert not SAFE.contains(mark_out @ Q, radius, centre)


def test_safe_set_parameters_are_checked():
    with pytest.raises(ValueError, match="theta"):
        SafeSet(1.6, 0.05, 0.3, 0.02)
    with pytest.raises(ValueError, match="epsilon < lambda_min"):
        SafeSet(0.3, 0.05, 0.3, 0.06)
    with pytest.raises(ValueError, match="asin"):
        SafeSet(1.4, 0.05, 0.5, 0.02)


def test_model_jacobian_against_finite_differences():
    rng = np.random.default_rng(17)
    for _ in range(30):
        Q, radius, centre = model_map_inverse(random_z(rng, 0.95), SAFE)
        basis = tangent_basis(centre, rng)

        def curve_z(direction, t):
            xi, rate, s_dot = direction[0:3], direction[3], direction[4:7]
            s = centre + t * s_dot
            return model_map(so3_exp(t * xi) @ Q, radius + t * rate, s / np.linalg.norm(s), SAFE)

        numeric = np.column_stack(
            [wrap(curve_z(b, STEP) - curve_z(b, -STEP)) / (2 * STEP) for b in basis.T]
        )
        assert relative_error(model_jacobian(Q, radius, centre, SAFE) @ basis, numeric) <= 1e-6


def test_sphere_jacobian_against_finite_differences_of_f_after_c():
    rng = np.random.default_rng(18)
    for _ in range(30):
        y = model_map_inverse(random_z(rng, 0.95), SAFE)
        pose = camera_map_inverse(*y, RHO)

        def z_along(motion, e, t):
            return model_map(*camera_map(motion(e, t, pose), RHO), SAFE)

        for motion, jacobian in (
            (paper_motion, sphere_jacobian(*y, RHO, SAFE)),
            (camera_motion, sphere_jacobian_camera(*y, RHO, SAFE)),
        ):
            numeric = np.column_stack(
                [wrap(z_along(motion, e, STEP) - z_along(motion, e, -STEP)) / (2 * STEP) for e in np.eye(6)]
            )
            assert relative_error(jacobian, numeric) <= 1e-6


def test_sphere_jacobian_is_full_rank_on_the_safe_set():
    rng = np.random.default_rng(19)
    for radius in (0.5, 0.99, 1.0):
        for _ in range(100):
            y = model_map_inverse(random_z(rng, radius), SAFE)
            singular = np.linalg.svd(sphere_jacobian(*y, RHO, SAFE), compute_uv=False)
            assert singular[-1] > 1e-3 and singular[-1] / singular[0] > 1e-5


def test_approximation_is_exact_on_a_sphere_outline():
    """Six symmetric outline points: lambda and s of (38)-(39) equal the sphere's (6)."""
    d = np.array([0.05, -0.03, 0.6])
    Q, radius, centre = camera_map(Pose(np.eye(3), d), RHO)
    half_angle = np.arcsin(radius)
    tangent = np.cross(centre, [1.0, 0.0, 0.0])
    tangent /= np.linalg.norm(tangent)
    rays = []
    for k in range(6):
        axis = so3_exp(centre * k * np.pi / 3) @ tangent
        rays.append(so3_exp(axis * half_angle) @ centre)
    Q_approx, radius_approx, centre_approx = approximate_sphere_image(np.array(rays))
    assert radius_approx == pytest.approx(radius, rel=1e-12)
    assert np.allclose(centre_approx, centre, atol=1e-12)
    assert np.allclose(Q_approx.T @ Q_approx, np.eye(3), atol=1e-12)


def test_approximation_arrow_from_rays_equals_the_3d_construction():
    """(41) with depths, Gamma_q1 (p2 - p1), equals the ray-only construction."""
    rng = np.random.default_rng(20)
    camera = Camera.from_fovy(640, 480, np.deg2rad(60))
    points = rng.normal(size=(6, 3)) * 0.1 + [0.0, 0.0, 0.7]
    Q, radius, centre = approximate_sphere_image(camera.pixel_to_ray(camera.project(points)))
    q1 = points[0] / np.linalg.norm(points[0])
    arrow = (np.eye(3) - np.outer(q1, q1)) @ (points[1] - points[0])
    assert np.allclose(Q[:, 0], q1) and np.allclose(Q[:, 1], arrow / np.linalg.norm(arrow))
    rays = points / np.linalg.norm(points, axis=1, keepdims=True)
    chords = np.linalg.norm(rays[:, None] - rays[None], axis=2)
    assert radius == pytest.approx(chords.max() / 2)
    assert np.allclose(centre, rays.mean(axis=0) / np.linalg.norm(rays.mean(axis=0)))


def test_analytic_sensor_fills_the_exact_sphere_features():
    camera = Camera.from_fovy(640, 480, np.deg2rad(60))
    target = MarkedSphere(radius=RHO)
    sensor = AnalyticSensor(camera, target)
    pose = Pose(so3_exp([0.2, -0.3, 1.0]), [0.02, -0.03, 0.5])
    measurement = sensor.measure(pose)
    Q, radius, centre = camera_map(pose, RHO)
    assert measurement.all_visible
    assert np.allclose(measurement.sphere.Q, Q) and measurement.sphere.radius == radius
    assert np.allclose(measurement.sphere.centre, centre)
    assert sensor.measure(Pose(rot_x(np.pi), [0.0, 0.0, 0.5])).sphere is None
