"""Paper 001: camera map c and inverse (46), C (18), f (28)-(30), F (31), J = F C, (38)-(41), over batches."""
import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math.se3 import Pose, rot_x, se3_exp, so3_exp, so3_log
from vsim.math.sphere_map import (
    SafeSet,
    approximate_sphere_image,
    camera_map,
    camera_map_inverse,
    image_jacobian,
    image_jacobian_camera,
    mark_arrow_frame,
    mark_distance,
    model_jacobian,
    model_map,
    model_map_inverse,
    sphere_jacobian_camera,
    visibility,
)
from vsim.math.sphere_map import SphereImage
from vsim.sensing.analytic import AnalyticSensor, view_features
from vsim.targets import MarkedSphere

RHO = 0.1


def in_image_space(Q: np.ndarray, radius: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Eq. (13): y in Y (n,), i.e. 0 < lambda < 1 and q1 . s > sqrt(1 - lambda^2)."""
    cosine = np.sqrt(np.clip(1.0 - radius * radius, 0.0, None))
    return (radius > 0.0) & (radius < 1.0) & (np.sum(Q[..., :, 0] * centre, axis=-1) > cosine)


def in_model_space(z: np.ndarray) -> np.ndarray:
    """(n,) True where z lies in Z = B x S^1 x [-1, 1] x B (closed), eq. (27)."""
    return (z[..., 0] ** 2 + z[..., 1] ** 2 <= 1.0) & (np.abs(z[..., 3]) <= 1.0) & (z[..., 4] ** 2 + z[..., 5] ** 2 <= 1.0)


def sphere_jacobian(Q, radius, centre, rho, safe) -> np.ndarray:
    """Eq. (32): J(y) = F(y) C(y) (n, 6, 6), z_dot = J (omega, v) in the paper's order (omega, v)."""
    return model_jacobian(Q, radius, centre, safe) @ image_jacobian(Q, radius, centre, rho)
SAFE = SafeSet(theta=0.25, lambda_min=0.04, lambda_max=0.27, epsilon=0.02)
STEP = 1e-6


def wrap(angle):
    return (angle + np.pi) % (2 * np.pi) - np.pi


def random_visible_poses(rng, count):
    """Poses in V with some margin: any rotation, the centre 1.2 to 10 radii away."""
    R = so3_exp(rng.normal(size=(4 * count, 3)) * 2.0)
    d = rng.normal(size=(4 * count, 3))
    d[:, 2] = np.abs(d[:, 2]) + 0.3
    d *= rng.uniform(1.2, 10.0, (4 * count, 1)) * RHO / np.linalg.norm(d, axis=1, keepdims=True)
    poses = Pose(R, d)
    keep = np.flatnonzero(visibility(poses, RHO) > 0.02 * RHO)[:count]
    assert len(keep) == count
    return poses[keep]


def random_z(rng, count, radius=0.97):
    def disk():
        angle, r = rng.uniform(0, 2 * np.pi, count), radius * np.sqrt(rng.uniform(size=count))
        return np.column_stack([r * np.cos(angle), r * np.sin(angle)])

    return np.column_stack([disk(), rng.uniform(-np.pi, np.pi, count), rng.uniform(-radius, radius, count), disk()])


def image_velocity_fd(curve, step=STEP):
    """(xi, lambda_dot, s_dot) (n, 7) of curves t -> (Q, lambda, s) (n,) by central differences."""
    Qp, lp, sp = curve(step)
    Qm, lm, sm = curve(-step)
    xi = so3_log(Qp @ np.swapaxes(Qm, -1, -2)) / (2 * step)  # right trivialisation, eq. (17)
    return np.concatenate([xi, ((lp - lm) / (2 * step))[:, None], (sp - sm) / (2 * step)], axis=1)


def relative_error(analytic, numeric):
    """Per row: ||analytic - numeric|| / ||analytic|| (Frobenius over the trailing axes)."""
    axes = tuple(range(1, np.ndim(analytic)))
    return np.sqrt(np.sum((analytic - numeric) ** 2, axis=axes) / np.sum(analytic**2, axis=axes))


def paper_motion(twist_omega_v, t, pose):
    """H(t) with Hdot H^-1 = [omega^ v] (paper eq. 15): exp(t xi^) H, se3_exp takes (v, omega)."""
    twist = np.broadcast_to(twist_omega_v, (len(pose), 6))
    return se3_exp(t * np.concatenate([twist[:, 3:], twist[:, :3]], axis=1)) @ pose


def camera_motion(camera_twist, t, pose):
    """dH/dt = -xi_cam^ H for the camera body twist xi_cam = (v, w)."""
    return se3_exp(-t * np.broadcast_to(camera_twist, (len(pose), 6))) @ pose


def tangent_basis(centre, rng):
    """Bases (n, 7, 6) of T_y Y in the identification (xi, lambda_dot, s_dot) of eq. (16)."""
    t1 = np.cross(centre, rng.normal(size=centre.shape))
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(centre, t1)
    basis = np.zeros((len(centre), 7, 6))
    basis[:, 0:3, 0:3] = np.eye(3)
    basis[:, 3, 3] = 1.0
    basis[:, 4:7, 4] = t1
    basis[:, 4:7, 5] = t2
    return basis


def jacobian_fd(velocity_along):
    """Columns (n, k, 6) of velocities along each of the 6 unit twists."""
    return np.stack([velocity_along(e) for e in np.eye(6)], axis=-1)


def test_inverse_camera_map_recovers_random_visible_poses():
    rng = np.random.default_rng(10)
    poses = random_visible_poses(rng, 200)
    Q, radius, centre = camera_map(poses, RHO)
    assert np.allclose(np.swapaxes(Q, 1, 2) @ Q, np.eye(3), atol=1e-12) and np.all(np.linalg.det(Q) > 0)
    assert np.all(in_image_space(Q, radius, centre))  # Proposition I: c(V) in Y (13)
    back = camera_map_inverse(Q, radius, centre, RHO)
    assert np.max(np.abs(back.R - poses.R)) < 1e-9
    assert np.max(np.abs(back.d - poses.d)) < 1e-9
    mark = poses.d - RHO * poses.R[:, :, 2]
    assert np.allclose(mark_distance(Q, radius, centre, RHO), np.linalg.norm(mark, axis=1), rtol=1e-9, atol=0.0)


def test_camera_map_of_inverse_is_identity_on_image_space():
    rng = np.random.default_rng(11)
    Q, radius, centre = model_map_inverse(random_z(rng, 100), SAFE)
    Q2, radius2, centre2 = camera_map(camera_map_inverse(Q, radius, centre, RHO), RHO)
    assert np.allclose(Q2, Q, atol=1e-9) and np.allclose(radius2, radius, rtol=0.0, atol=1e-12)
    assert np.allclose(centre2, centre, atol=1e-12)


def test_camera_map_geometry_straight_ahead():
    """Identity rotation, centre on the axis: q1 = s = e3, q2 = r2 = e2, lambda = rho/|d|."""
    Q, radius, centre = camera_map(Pose(np.eye(3)[None], [[0.0, 0.0, 0.5]]), RHO)
    assert np.allclose(Q[0], np.column_stack([[0, 0, 1.0], [0, 1.0, 0], [-1.0, 0, 0]]))
    assert radius[0] == pytest.approx(0.2)
    assert np.allclose(centre[0], [0.0, 0.0, 1.0])


def test_camera_map_is_nan_where_the_mark_is_hidden_and_visibility_matches_the_target():
    poses = Pose.stack([Pose(rot_x(np.pi), [0.0, 0.0, 0.5]), Pose(np.eye(3), [0.0, 0.0, 0.5])])  # mark far, near
    nu = visibility(poses, RHO)
    assert nu[0] < 0 < nu[1]
    image = SphereImage(*camera_map(poses, RHO))
    assert np.array_equal(image.measured, [False, True])
    assert np.all(np.isnan(image.Q[0])) and np.all(np.isnan(image.centre[0]))
    rng = np.random.default_rng(12)
    target = MarkedSphere(radius=RHO)
    centres = np.column_stack([np.zeros((100, 2)), rng.uniform(0.15, 1.0, 100)])
    poses = Pose(so3_exp(rng.normal(size=(100, 3)) * 2), centres)
    assert np.array_equal(visibility(poses, RHO) > 0, target.unoccluded(poses)[:, 0])


def test_in_image_space_rejects_a_mark_beyond_the_outline():
    facing = np.column_stack([[0, 0, 1.0], [0, 1.0, 0], [-1.0, 0, 0]])  # q1 = e3
    Q = so3_exp([0.3, 0.0, 0.0]) @ facing  # q1 at 0.3 rad from s = e3; asin(0.2) < 0.3 < asin(0.35)
    inside = in_image_space(np.stack([Q, Q, Q, Q]), np.array([0.2, 0.35, 0.0, 1.0]), np.tile([0.0, 0.0, 1.0], (4, 1)))
    assert np.array_equal(inside, [False, True, False, False])


def test_image_jacobian_against_finite_differences():
    rng = np.random.default_rng(13)
    poses = random_visible_poses(rng, 30)
    y = camera_map(poses, RHO)
    numeric = jacobian_fd(lambda e: image_velocity_fd(lambda t: camera_map(paper_motion(e, t, poses), RHO)))
    assert np.all(relative_error(image_jacobian(*y, RHO), numeric) <= 1e-6)


def test_camera_twist_jacobian_signs():
    """C_cam xi_cam against differences along dH/dt = -xi_cam^ H, and two signs by hand."""
    rng = np.random.default_rng(14)
    poses = random_visible_poses(rng, 10)
    y = camera_map(poses, RHO)
    numeric = jacobian_fd(lambda e: image_velocity_fd(lambda t: camera_map(camera_motion(e, t, poses), RHO)))
    assert np.all(relative_error(image_jacobian_camera(*y, RHO), numeric) <= 1e-6)
    y = camera_map(Pose(np.eye(3)[None], [[0.0, 0.0, 0.5]]), RHO)
    forward = image_jacobian_camera(*y, RHO)[0] @ np.array([0, 0, 1.0, 0, 0, 0])
    assert forward[3] > 0  # the camera moves towards the sphere: lambda grows
    roll = image_jacobian_camera(*y, RHO)[0] @ np.array([0, 0, 0, 0, 0, 1.0])
    assert roll[2] < 0  # the camera rolls about +z: the image turns about -z


def test_model_map_round_trips_and_boundaries():
    rng = np.random.default_rng(15)
    z = random_z(rng, 100)
    y = model_map_inverse(z, SAFE)
    assert np.all(SAFE.contains(*y))
    z2 = model_map(*y, SAFE)
    assert np.allclose(wrap(z2 - z), 0.0, atol=1e-12)
    Q2, radius2, centre2 = model_map_inverse(z2, SAFE)
    assert np.allclose(Q2, y[0], atol=1e-12) and np.allclose(centre2, y[2], atol=1e-12)
    assert np.allclose(radius2, y[1], rtol=0.0, atol=1e-14)


def random_units_near(axes, max_angle, rng):
    """Unit vectors at uniform random angles in [0, max_angle] (n,) from ``axes`` (n, 3)."""
    normal = np.cross(axes, rng.normal(size=axes.shape))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return np.einsum("nij,nj->ni", so3_exp(normal * rng.uniform(0, max_angle)[:, None]), axes)


def test_safe_set_is_the_preimage_of_the_model_space():
    """||u|| <= 1, ||v|| <= 1, |zeta| <= 1 iff the three conditions of (26), one by one."""
    rng = np.random.default_rng(16)
    count = 500
    centre = random_units_near(np.tile([0.0, 0.0, 1.0], (count, 1)), np.full(count, 1.5 * SAFE.theta), rng)
    radius = rng.uniform(SAFE.epsilon + 0.005, 1.3 * SAFE.lambda_max, count)
    q1 = random_units_near(centre, 1.5 * np.arcsin(radius - SAFE.epsilon), rng)
    q2 = np.cross(q1, rng.normal(size=(count, 3)))
    q2 /= np.linalg.norm(q2, axis=1, keepdims=True)
    Q = np.stack([q1, q2, np.cross(q1, q2)], axis=-1)
    z = model_map(Q, radius, centre, SAFE)
    assert np.array_equal(np.hypot(z[:, 4], z[:, 5]) <= 1.0, centre[:, 2] >= np.cos(SAFE.theta))
    mark_inside = np.sum(q1 * centre, axis=1) >= np.sqrt(1 - (radius - SAFE.epsilon) ** 2)
    assert np.array_equal(np.hypot(z[:, 0], z[:, 1]) <= 1.0, mark_inside)
    assert np.array_equal(np.abs(z[:, 3]) <= 1.0, (SAFE.lambda_min <= radius) & (radius <= SAFE.lambda_max))
    assert np.array_equal(SAFE.contains(Q, radius, centre), in_model_space(z))


def test_safe_set_conditions_one_by_one():
    Q, radius, centre = model_map_inverse(np.zeros((1, 6)), SAFE)
    tilted = so3_exp([SAFE.theta + 1e-3, 0.0, 0.0])
    mark_out = so3_exp([np.arcsin(radius[0] - SAFE.epsilon) + 1e-3, 0.0, 0.0])
    rows = [
        (Q[0], radius[0], centre[0]),
        (Q[0], SAFE.lambda_max + 1e-6, centre[0]),
        (Q[0], SAFE.lambda_min - 1e-6, centre[0]),
        (tilted @ Q[0], radius[0], tilted @ centre[0]),
        (mark_out @ Q[0], radius[0], centre[0]),
        (Q[0], np.nan, centre[0]),
    ]
    Qs, radii, centres = (np.array(column) for column in zip(*rows))
    assert np.array_equal(SAFE.contains(Qs, radii, centres), [True, False, False, False, False, False])


def test_safe_set_parameters_are_checked():
    with pytest.raises(ValueError, match="theta"):
        SafeSet(1.6, 0.05, 0.3, 0.02)
    with pytest.raises(ValueError, match="epsilon < lambda_min"):
        SafeSet(0.3, 0.05, 0.3, 0.06)
    with pytest.raises(ValueError, match="asin"):
        SafeSet(1.4, 0.05, 0.5, 0.02)


def test_model_jacobian_against_finite_differences():
    rng = np.random.default_rng(17)
    Q, radius, centre = model_map_inverse(random_z(rng, 30, 0.95), SAFE)
    basis = tangent_basis(centre, rng)

    def z_along(direction, t):
        xi, rate, s_dot = direction[:, 0:3], direction[:, 3], direction[:, 4:7]
        s = centre + t * s_dot
        return model_map(so3_exp(t * xi) @ Q, radius + t * rate, s / np.linalg.norm(s, axis=1, keepdims=True), SAFE)

    numeric = np.stack(
        [wrap(z_along(basis[:, :, k], STEP) - z_along(basis[:, :, k], -STEP)) / (2 * STEP) for k in range(6)], axis=-1
    )
    assert np.all(relative_error(model_jacobian(Q, radius, centre, SAFE) @ basis, numeric) <= 1e-6)


def test_sphere_jacobian_against_finite_differences_of_f_after_c():
    rng = np.random.default_rng(18)
    y = model_map_inverse(random_z(rng, 30, 0.95), SAFE)
    poses = camera_map_inverse(*y, RHO)
    for motion, jacobian in (
        (paper_motion, sphere_jacobian(*y, RHO, SAFE)),
        (camera_motion, sphere_jacobian_camera(*y, RHO, SAFE)),
    ):
        def z_along(e, t):
            return model_map(*camera_map(motion(e, t, poses), RHO), SAFE)

        numeric = jacobian_fd(lambda e: wrap(z_along(e, STEP) - z_along(e, -STEP)) / (2 * STEP))
        assert np.all(relative_error(jacobian, numeric) <= 1e-6)


def test_sphere_jacobian_is_full_rank_on_the_safe_set():
    rng = np.random.default_rng(19)
    for radius in (0.5, 0.99, 1.0):
        y = model_map_inverse(random_z(rng, 100, radius), SAFE)
        singular = np.linalg.svd(sphere_jacobian(*y, RHO, SAFE), compute_uv=False)
        assert np.all(singular[:, -1] > 1e-3) and np.all(singular[:, -1] / singular[:, 0] > 1e-5)


def test_approximation_is_exact_on_a_sphere_outline():
    """Six symmetric outline points: lambda and s of (38)-(39) equal the sphere's (6)."""
    d = np.array([0.05, -0.03, 0.6])
    Q, radius, centre = camera_map(Pose(np.eye(3)[None], d[None]), RHO)
    half_angle = np.arcsin(radius[0])
    tangent = np.cross(centre[0], [1.0, 0.0, 0.0])
    tangent /= np.linalg.norm(tangent)
    axes = [so3_exp(centre[0] * k * np.pi / 3) @ tangent for k in range(6)]
    rays = np.array([so3_exp(axis * half_angle) @ centre[0] for axis in axes])
    Q_approx, radius_approx, centre_approx = approximate_sphere_image(rays[None])
    assert radius_approx[0] == pytest.approx(radius[0], rel=1e-12)
    assert np.allclose(centre_approx, centre, atol=1e-12)
    assert np.allclose(Q_approx[0].T @ Q_approx[0], np.eye(3), atol=1e-12)


def test_approximation_arrow_from_rays_equals_the_3d_construction():
    """(41) with depths, Gamma_q1 (p2 - p1), equals the ray-only construction; (38)-(39) by their definitions."""
    rng = np.random.default_rng(20)
    camera = Camera.from_fovy(640, 480, np.deg2rad(60))
    points = rng.normal(size=(20, 6, 3)) * 0.1 + [0.0, 0.0, 0.7]
    Q, radius, centre = approximate_sphere_image(camera.pixel_to_ray(camera.project(points)))
    q1 = points[:, 0] / np.linalg.norm(points[:, 0], axis=1, keepdims=True)
    arrow = points[:, 1] - points[:, 0]
    arrow -= np.sum(q1 * arrow, axis=1, keepdims=True) * q1
    assert np.allclose(Q[:, :, 0], q1) and np.allclose(Q[:, :, 1], arrow / np.linalg.norm(arrow, axis=1, keepdims=True))
    rays = points / np.linalg.norm(points, axis=2, keepdims=True)
    chords = np.linalg.norm(rays[:, :, None] - rays[:, None], axis=3)
    assert np.allclose(radius, chords.max(axis=(1, 2)) / 2, rtol=1e-12)
    mean = rays.mean(axis=1)
    assert np.allclose(centre, mean / np.linalg.norm(mean, axis=1, keepdims=True))


def test_mark_arrow_frame_is_a_rotation_from_the_mark_and_any_point_on_the_arrow_line():
    rng = np.random.default_rng(21)
    poses = random_visible_poses(rng, 50)
    mark = poses.d - RHO * poses.R[:, :, 2]
    along = mark + rng.uniform(0.1, 3.0, (50, 1)) * RHO * poses.R[:, :, 1]  # p = b + t a, t > 0
    Q = mark_arrow_frame(mark, along)
    assert np.allclose(Q, camera_map(poses, RHO)[0], atol=1e-12)


def test_analytic_sensor_fills_the_exact_sphere_features():
    camera = Camera.from_fovy(640, 480, np.deg2rad(60))
    target = MarkedSphere(radius=RHO)
    sensor = AnalyticSensor(camera, target)
    poses = Pose.stack([Pose(so3_exp([0.2, -0.3, 1.0]), [0.02, -0.03, 0.5]), Pose(rot_x(np.pi), [0.0, 0.0, 0.5])])
    measurement = sensor.measure(poses, view_features(camera, target, poses), np.zeros(2), np.arange(2))
    Q, radius, centre = camera_map(poses, RHO)
    assert np.array_equal(measurement.all_visible, [True, False])
    assert np.array_equal(measurement.sphere.measured, [True, False])
    assert np.allclose(measurement.sphere.Q[0], Q[0]) and measurement.sphere.radius[0] == radius[0]
    assert np.allclose(measurement.sphere.centre[0], centre[0])


def test_every_function_on_a_batch_equals_it_row_by_row():
    rng = np.random.default_rng(22)
    z = random_z(rng, 12, 0.95)
    y = model_map_inverse(z, SAFE)
    poses = camera_map_inverse(*y, RHO)
    rays = rng.normal(size=(12, 6, 3)) * 0.1 + [0.0, 0.0, 1.0]
    rays /= np.linalg.norm(rays, axis=2, keepdims=True)

    def outputs(rows):
        image = SphereImage(*y).select(rows)
        pose = poses[rows]
        back = camera_map_inverse(*image, RHO)
        return [
            visibility(pose, RHO), *camera_map(pose, RHO), back.R, back.d, mark_distance(*image, RHO),
            in_image_space(*image), image_jacobian(*image, RHO), image_jacobian_camera(*image, RHO),
            SAFE.contains(*image), model_map(*image, SAFE), *model_map_inverse(z[rows], SAFE),
            model_jacobian(*image, SAFE), sphere_jacobian(*image, RHO, SAFE), sphere_jacobian_camera(*image, RHO, SAFE),
            *approximate_sphere_image(rays[rows]),
        ]

    batch = outputs(slice(None))
    for i in range(12):
        for whole, row in zip(batch, outputs(slice(i, i + 1))):
            assert np.allclose(whole[i : i + 1], row, rtol=1e-13, atol=1e-15)
