import numpy as np
import pytest

from vsim.camera import Camera
from vsim.controllers.base import ControllerError, Estimate, available_controllers
from vsim.controllers.ibvs import IBVS, PixelNormalizer, interaction_matrix
from vsim.controllers.image_potential import ImagePotential, ImagePotentialObstacle, Triangles
from vsim.controllers.nf_polyhedron import NavigationFunctionPolyhedron
from vsim.controllers.pbvs import PBVS, camera_error, pbvs_gradient
from vsim.math.projection import point_interaction_matrix
from vsim.math.se3 import Pose, rot_x, rot_y, rot_z, se3_exp
from vsim.measurement import Measurement
from vsim.sensing.analytic import AnalyticSensor
from vsim.targets import MarkedSphere, PointCloud, PolyhedronFace, TruncatedPyramid
from vsim.vision.pnp import estimate_pose, is_coplanar

CAMERA = Camera.from_focal_mm(640, 480, 8.0, (0.011, 0.01), (320.0, 240.0))
FACE = PolyhedronFace()
GOAL = Pose(np.eye(3), [0.0, 0.0, 0.7])
FAR_START = Pose(rot_z(2.6) @ rot_x(0.5) @ rot_y(-0.4), [0.25, -0.15, 1.6])


def sensor(target=FACE, provide_pose=True, camera=CAMERA):
    return AnalyticSensor(camera, target, provide_pose=provide_pose)


def build(cls, gains=None, target=FACE, goal=GOAL, provide_pose=True):
    return cls(sensor(target, provide_pose).measure(goal), Estimate(CAMERA, target), gains or {})


def run_kinematic(controller, start, dt, steps, target=FACE, provide_pose=True):
    """H <- exp(-dt xi^) H with the analytic sensor; returns poses, measurements, commands."""
    view = sensor(target, provide_pose)
    H, poses, measurements, commands = start, [], [], []
    for _ in range(steps):
        measurement = view.measure(H)
        command = controller.step(measurement, np.zeros(6))
        assert command.kind == "twist"
        poses.append(H)
        measurements.append(measurement)
        commands.append(command)
        H = se3_exp(-dt * command.value) @ H
    poses.append(H)
    return poses, measurements, commands


def random_pose(rng, max_angle=0.8):
    w = rng.normal(size=3)
    w *= rng.uniform(0, max_angle) / np.linalg.norm(w)
    return Pose(se3_exp(np.concatenate([np.zeros(3), w])).R, [*rng.uniform(-0.1, 0.1, 2), rng.uniform(0.7, 1.5)])


# --- PnP -----------------------------------------------------------------------------


@pytest.mark.parametrize("target", [FACE, TruncatedPyramid(), PointCloud()], ids=lambda t: t.kind)
def test_pnp_round_trip_on_analytic_pixels(target):
    rng = np.random.default_rng(0)
    view = sensor(target, provide_pose=False)
    checked = 0
    while checked < 40:
        H = random_pose(rng)
        measurement = view.measure(H)
        if measurement.visible.sum() < 4:
            continue
        checked += 1
        estimate = estimate_pose(measurement.pixels, measurement.visible, target.points, CAMERA)
        translation, rotation = H.distance_to(estimate)
        assert translation < 1e-6 and rotation < 1e-6


def test_pnp_uses_the_camera_estimate_including_skew():
    skewed = Camera(640, 480, 700.0, 720.0, 310.0, 250.0, skew=15.0)
    H = Pose(rot_x(0.3) @ rot_y(-0.2), [0.05, -0.02, 0.9])
    measurement = sensor(FACE, False, skewed).measure(H)
    estimate = estimate_pose(measurement.pixels, measurement.visible, FACE.points, skewed)
    assert max(H.distance_to(estimate)) < 1e-6
    biased = estimate_pose(measurement.pixels, measurement.visible, FACE.points, CAMERA)
    assert max(H.distance_to(biased)) > 1e-3


def test_pnp_needs_four_points_and_detects_coplanarity():
    measurement = sensor(FACE, False).measure(GOAL)
    visible = measurement.visible.copy()
    visible[0] = False
    assert estimate_pose(measurement.pixels, visible, FACE.points, CAMERA) is None
    assert is_coplanar(FACE.points) and not is_coplanar(TruncatedPyramid().points)
    assert is_coplanar(TruncatedPyramid().points[:4])


def test_pixel_normalizer_and_stacked_interaction_matrix():
    skewed = Camera(640, 480, 700.0, 720.0, 310.0, 250.0, skew=15.0)
    pixels = np.random.default_rng(1).uniform(0, 600, (5, 2))
    assert np.allclose(PixelNormalizer(skewed)(pixels), skewed.pixel_to_normalized(pixels))
    xy = np.array([[0.1, -0.2], [-0.3, 0.05]])
    depths = np.array([0.8, 1.3])
    expected = np.vstack([point_interaction_matrix(x, y, z) for (x, y), z in zip(xy, depths)])
    assert np.allclose(interaction_matrix(xy, depths), expected)


# --- nf_polyhedron -----------------------------------------------------------------------


def test_nf_kinematic_converges_from_far_keeping_every_feature_visible():
    controller = build(NavigationFunctionPolyhedron)
    poses, measurements, commands = run_kinematic(controller, FAR_START, dt=0.02, steps=1000)
    assert FAR_START.distance_to(GOAL)[0] > 0.9 and FAR_START.distance_to(GOAL)[1] > 2.5
    assert all(m.all_visible for m in measurements)
    assert all(FACE.facing(H) for H in poses)
    phi = np.array([c.info["phi"] for c in commands])
    assert phi[0] > 0.8 and np.all(np.diff(phi) <= 1e-12)
    translation, rotation = poses[-1].distance_to(GOAL)
    assert translation < 1e-5 and rotation < 1e-3


def test_nf_pnp_and_provided_pose_give_the_same_command():
    with_pose = build(NavigationFunctionPolyhedron)
    with_pnp = build(NavigationFunctionPolyhedron, provide_pose=False)
    H = Pose(rot_z(1.0) @ rot_x(0.3), [0.1, 0.05, 1.1])
    a = with_pose.step(sensor().measure(H), np.zeros(6))
    b = with_pnp.step(sensor(provide_pose=False).measure(H), np.zeros(6))
    assert np.allclose(a.value, b.value, atol=1e-6)


def test_nf_damped_wrench_pulls_back_the_gradient_and_dissipates():
    gains = {"law": "damped", "k": 1.5, "b": 2.0, "b_angular": 0.5}
    controller = build(NavigationFunctionPolyhedron, gains)
    assert controller.output == "wrench"
    H = Pose(rot_z(1.0) @ rot_x(0.3), [0.1, 0.05, 1.1])
    twist = np.array([0.05, -0.02, 0.1, 0.2, -0.1, 0.3])
    command = controller.step(sensor().measure(H), twist)
    assert command.kind == "wrench"
    q = controller.chart.to_coords(H)
    qdot = controller.chart.qdot_from_twist(q, twist)
    gradient = controller.nf.gradient_q(q)
    damping = np.repeat([2.0, 0.5], 3)
    # Power balance: F . xi = u . qdot with u = -k grad - M^T B M qdot.
    assert command.value @ twist == pytest.approx(-1.5 * gradient @ qdot - twist @ (damping * twist))
    at_rest = controller.step(sensor().measure(H), np.zeros(6))
    assert np.allclose(controller.chart.twist_jacobian(q).T @ at_rest.value, -1.5 * gradient)


def test_nf_damped_converges_on_a_rigid_body():
    controller = build(NavigationFunctionPolyhedron, {"law": "damped"})
    view = sensor()
    start = Pose(rot_z(1.2) @ rot_x(0.3), [0.1, -0.05, 1.0])
    H, twist, dt, mass, inertia = start, np.zeros(6), 0.002, 1.0, 0.01
    phi_start = controller.step(view.measure(H), twist).info["phi"]
    for i in range(4000):
        if i % 2 == 0:
            command = controller.step(view.measure(H), twist)
            assert command.info["valid"] == 1.0
            energy = command.info["phi"] + 0.5 * (mass * twist[:3] @ twist[:3] + inertia * twist[3:] @ twist[3:])
            assert energy <= phi_start + 1e-9
        v, w = twist[:3], twist[3:]
        twist = twist + dt * np.concatenate([command.value[:3] / mass - np.cross(w, v), command.value[3:] / inertia])
        H = se3_exp(-dt * twist) @ H
    translation, rotation = H.distance_to(GOAL)
    assert translation < 1e-3 and rotation < 1e-2


def test_nf_outside_the_visible_set_returns_an_invalid_zero_command():
    controller = build(NavigationFunctionPolyhedron)
    turned_away = Pose(rot_y(2.0), [0.0, 0.0, 1.0])
    command = controller.step(Measurement(0.0, np.full((4, 2), np.nan), np.zeros(4, bool), turned_away), np.zeros(6))
    assert command.info["valid"] == 0.0 and np.all(command.value == 0.0)
    blind = build(NavigationFunctionPolyhedron, provide_pose=False)
    missing = Measurement(0.0, np.full((4, 2), np.nan), np.zeros(4, bool))
    assert blind.step(missing, np.zeros(6)).info["valid"] == 0.0


def test_face_controllers_reject_other_targets_and_unknown_options():
    for cls in (NavigationFunctionPolyhedron, ImagePotential, ImagePotentialObstacle):
        with pytest.raises(ControllerError):
            build(cls, target=PointCloud(), goal=Pose(np.eye(3), [0, 0, 1.0]))
    with pytest.raises(ControllerError, match="law"):
        build(NavigationFunctionPolyhedron, {"law": "fast"})
    with pytest.raises(ControllerError, match="outside"):
        build(NavigationFunctionPolyhedron, goal=Pose(np.eye(3), [0.0, 0.0, 0.3]))
    with pytest.raises(ControllerError, match="interaction"):
        build(IBVS, {"interaction": "both"})
    with pytest.raises(ControllerError):
        build(IBVS, target=MarkedSphere())
    with pytest.raises(ControllerError, match="law"):
        build(IBVS, {"law": "damped"})


def test_controllers_are_registered_by_name():
    names = available_controllers()
    for name in ("nf_polyhedron", "image_potential", "image_potential_obstacle", "ibvs", "pbvs"):
        assert name in names


# --- image potentials (eqs. 9, 10) ----------------------------------------------------------


def projected(H, target=FACE):
    points = H.apply(target.points)
    return points[:, :2] / points[:, 2:3]


@pytest.mark.parametrize("cls", [ImagePotential, ImagePotentialObstacle])
def test_image_potential_gradient_matches_finite_differences(cls):
    controller = build(cls, {"metric": "twist", "k": 1.0})
    rng = np.random.default_rng(2)
    H = Pose(rot_z(0.7) @ rot_x(0.3), [0.05, -0.04, 0.9])
    gradient = -controller.step(sensor().measure(H), np.zeros(6)).value  # xi = -k g
    for _ in range(5):
        direction = rng.normal(size=6)
        eps = 1e-6
        forward = controller.potential(projected(se3_exp(-eps * direction) @ H))[0]
        backward = controller.potential(projected(se3_exp(eps * direction) @ H))[0]
        assert gradient @ direction == pytest.approx((forward - backward) / (2 * eps), rel=1e-5)


def test_obstacle_feature_gradient_and_edge_on_blow_up():
    rng = np.random.default_rng(3)
    goal = projected(GOAL)
    triangles = Triangles(4)
    det, _ = triangles.determinants(goal)
    controller = build(ImagePotentialObstacle)
    s = goal + rng.normal(scale=0.02, size=goal.shape)
    value, gradient = controller.potential(s)
    numerical = np.zeros_like(s)
    for index in np.ndindex(s.shape):
        step = np.zeros_like(s)
        step[index] = 1e-7
        numerical[index] = (controller.potential(s + step)[0] - controller.potential(s - step)[0]) / 2e-7
    assert np.allclose(gradient, numerical, rtol=1e-5)
    assert len(triangles.triples) == 4 and np.all(np.abs(det) > 0)
    edge_on = projected(Pose(rot_y(1.5), [0.0, 0.0, 0.7]))
    assert controller.potential(edge_on)[0] > 1e3 * controller.potential(projected(Pose(rot_y(0.3), [0, 0, 0.7])))[0]


def test_image_potential_chart_metric_is_the_chart_gradient_law():
    chart_law = build(ImagePotential, {"metric": "chart"})
    twist_law = build(ImagePotential, {"metric": "twist"})
    H = Pose(rot_z(0.7) @ rot_x(0.3), [0.05, -0.04, 0.9])
    measurement = sensor().measure(H)
    M = chart_law.chart.twist_jacobian(chart_law.chart.to_coords(H))
    assert np.allclose(chart_law.step(measurement, np.zeros(6)).value,
                       M @ M.T @ twist_law.step(measurement, np.zeros(6)).value)


def test_image_potential_descends_near_the_goal_and_stops_when_a_feature_is_lost():
    controller = build(ImagePotential, {"features": "measured", "metric": "twist"})
    start = Pose(rot_z(0.3) @ rot_x(0.1), [0.03, -0.02, 0.8])
    poses, _, commands = run_kinematic(controller, start, dt=0.05, steps=600)
    potential = np.array([c.info["potential"] for c in commands])
    assert np.all(np.diff(potential) <= 1e-12) and potential[-1] < 1e-3 * potential[0]
    # The transpose-gradient law is slow in its ill-conditioned directions, but it gets there.
    assert poses[-1].distance_to(GOAL)[0] < 2e-3 and poses[-1].distance_to(GOAL)[1] < 0.1
    measurement = sensor().measure(start)
    pixels = measurement.pixels.copy()
    pixels[2] = np.nan
    visible = measurement.visible.copy()
    visible[2] = False
    lost = Measurement(0.0, pixels, visible, start)
    assert controller.step(lost, np.zeros(6)).info["valid"] == 0.0
    reprojecting = build(ImagePotential, {"features": "reprojected"})
    assert reprojecting.step(lost, np.zeros(6)).info["valid"] == 1.0


def test_image_potential_damped_law():
    controller = build(ImagePotentialObstacle, {"law": "damped", "k": 2.0, "b": 3.0, "b_angular": 0.4})
    kinematic = build(ImagePotentialObstacle, {"metric": "twist", "k": 1.0})
    H = Pose(rot_z(0.7) @ rot_x(0.3), [0.05, -0.04, 0.9])
    twist = np.array([0.1, 0.0, -0.1, 0.2, 0.1, -0.3])
    gradient = -kinematic.step(sensor().measure(H), np.zeros(6)).value
    command = controller.step(sensor().measure(H), twist)
    assert command.kind == "wrench"
    assert np.allclose(command.value, -2.0 * gradient - np.repeat([3.0, 0.4], 3) * twist)


# --- IBVS --------------------------------------------------------------------------------


def test_ibvs_quarter_turn_about_the_optical_axis_converges_with_a_retreat():
    controller = build(IBVS, {"interaction": "current", "depth": "true"})
    start = Pose(rot_z(np.pi / 2), GOAL.d)
    poses, measurements, _ = run_kinematic(controller, start, dt=0.05, steps=400)
    depths = np.array([H.d[2] for H in poses])
    assert depths.max() > 1.3 * GOAL.d[2]  # the camera backs off (about 0.7 m -> 1.0 m) ...
    translation, rotation = poses[-1].distance_to(GOAL)
    assert translation < 1e-4 and rotation < 1e-4  # ... and still converges
    assert all(m.all_visible for m in measurements)


def test_ibvs_mean_interaction_turns_without_retreat():
    controller = build(IBVS, {"interaction": "mean"})
    poses, _, _ = run_kinematic(controller, Pose(rot_z(np.pi / 2), GOAL.d), dt=0.05, steps=400)
    assert max(H.d[2] for H in poses) < GOAL.d[2] + 1e-6
    assert max(poses[-1].distance_to(GOAL)) < 1e-3


def test_ibvs_half_turn_retreats_along_the_optical_axis_without_converging():
    controller = build(IBVS, {"interaction": "current"})
    start = Pose(rot_z(np.pi), GOAL.d)
    poses, _, commands = run_kinematic(controller, start, dt=0.01, steps=100)
    assert poses[-1].d[2] > 3.0 * GOAL.d[2]  # retreats far along the optical axis ...
    assert np.allclose([H.d[:2] for H in poses], 0.0, atol=1e-9)
    assert all(np.allclose(c.value[[0, 1, 3, 4, 5]], 0.0, atol=1e-9) for c in commands)  # only v_z
    assert poses[-1].distance_to(GOAL)[1] == pytest.approx(np.pi)  # ... without turning at all


@pytest.mark.parametrize("depth", ["fixed", "estimated"])
@pytest.mark.parametrize("target", [FACE, TruncatedPyramid(), PointCloud()], ids=lambda t: t.kind)
def test_ibvs_depth_options_converge_from_a_small_offset(depth, target):
    goal = Pose(np.eye(3), [0.0, 0.0, 1.0])
    controller = build(IBVS, {"depth": depth}, target=target, goal=goal, provide_pose=False)
    start = Pose(rot_z(0.3) @ rot_x(0.1), [0.03, -0.02, 1.1])
    poses, _, commands = run_kinematic(controller, start, dt=0.1, steps=200, target=target, provide_pose=False)
    assert all(c.info["valid"] == 1.0 for c in commands)
    assert max(poses[-1].distance_to(goal)) < 1e-3


# --- PBVS --------------------------------------------------------------------------------


@pytest.mark.parametrize("error", ["camera", "target"])
def test_pbvs_gradient_matches_finite_differences(error):
    rng = np.random.default_rng(4)
    H = Pose(rot_z(2.0) @ rot_x(0.4), [0.1, -0.05, 1.2])

    def potential(pose):
        t, theta_u, _ = camera_error(pose, GOAL)
        translation = t if error == "camera" else pose.d - GOAL.d
        return 0.5 * (translation @ translation + theta_u @ theta_u)

    gradient = pbvs_gradient(H, GOAL, error)
    for _ in range(5):
        direction = rng.normal(size=6)
        eps = 1e-6
        numerical = (potential(se3_exp(-eps * direction) @ H) - potential(se3_exp(eps * direction) @ H)) / (2 * eps)
        assert gradient @ direction == pytest.approx(numerical, rel=1e-6)


def straightness(points):
    """Largest distance of the points from the chord between the first and the last."""
    start, end = points[0], points[-1]
    axis = (end - start) / np.linalg.norm(end - start)
    offsets = points - start
    return np.max(np.linalg.norm(offsets - np.outer(offsets @ axis, axis), axis=1))


@pytest.mark.parametrize("error", ["camera", "target"])
def test_pbvs_moves_the_camera_or_the_target_on_a_straight_line(error):
    controller = build(PBVS, {"error": error})
    start = Pose(rot_z(1.5) @ rot_x(0.3), [0.1, -0.05, 1.1])
    poses, _, _ = run_kinematic(controller, start, dt=0.05, steps=400)
    camera_path = straightness(np.array([(GOAL @ H.inverse()).d for H in poses]))
    target_path = straightness(np.array([H.d for H in poses]))
    # Straight up to the O(dt) error of holding each twist for dt, on paths about 0.4 m long.
    straight, curved = (camera_path, target_path) if error == "camera" else (target_path, camera_path)
    assert straight < 2e-3 and curved > 2e-2
    assert max(poses[-1].distance_to(GOAL)) < 1e-3


@pytest.mark.parametrize("target", [FACE, TruncatedPyramid(), PointCloud()], ids=lambda t: t.kind)
def test_pbvs_with_pnp_converges_on_every_point_target(target):
    controller = build(PBVS, target=target, provide_pose=False)
    start = Pose(rot_z(1.5) @ rot_x(0.3), [0.1, -0.05, 1.1])
    poses, _, commands = run_kinematic(controller, start, dt=0.1, steps=150, target=target, provide_pose=False)
    assert all(c.info["valid"] == 1.0 for c in commands)
    assert max(poses[-1].distance_to(GOAL)) < 1e-3


def test_pbvs_damped_law():
    damped = build(PBVS, {"law": "damped", "error": "target", "k": 2.0, "b": 1.0, "b_angular": 0.3})
    start = Pose(rot_z(1.5) @ rot_x(0.3), [0.1, -0.05, 1.1])
    twist = np.array([0.1, 0.0, -0.1, 0.2, 0.1, -0.3])
    command = damped.step(sensor().measure(start), twist)
    expected = -2.0 * pbvs_gradient(start, GOAL, "target") - np.repeat([1.0, 0.3], 3) * twist
    assert command.kind == "wrench" and np.allclose(command.value, expected)


@pytest.mark.parametrize("cls", [IBVS, PBVS, ImagePotential, ImagePotentialObstacle, NavigationFunctionPolyhedron])
def test_missing_features_give_an_invalid_zero_command(cls):
    controller = build(cls, provide_pose=False)
    measurement = sensor(provide_pose=False).measure(GOAL)
    visible = measurement.visible.copy()
    visible[1:] = False
    pixels = np.where(visible[:, None], measurement.pixels, np.nan)
    command = controller.step(Measurement(0.0, pixels, visible), np.zeros(6))
    assert command.info["valid"] == 0.0 and np.all(command.value == 0.0)
    assert all(isinstance(v, float) for v in command.info.values())


def test_compiled_point_system_equals_the_stacked_interaction_matrix_of_the_seen_features():
    from vsim.controllers._kernels import point_system

    skewed = Camera(640, 480, 700.0, 720.0, 310.0, 250.0, skew=15.0)
    rng = np.random.default_rng(3)
    model = rng.uniform(-0.2, 0.2, (6, 3))
    pose = Pose(rot_z(0.3), [0.05, -0.02, 1.1])
    pixels = rng.uniform(0, 600, (6, 2))
    pixels[2] = np.nan
    visible = np.array([True, True, False, True, True, True])
    goal = rng.uniform(-0.3, 0.3, (6, 2))
    normalize = PixelNormalizer(skewed)
    count, least_depth, error, error_norm, L = point_system(
        pixels, visible, goal, model, pose.R[2], pose.d[2], normalize.offset, normalize.matrix_t
    )
    normalized = skewed.pixel_to_normalized(pixels[visible])
    depths = pose.apply(model[visible])[:, 2]
    expected_error = (normalized - goal[visible]).ravel()
    assert count == 5 and least_depth == pytest.approx(depths.min(), abs=1e-15)
    assert np.allclose(error.ravel(), expected_error, atol=1e-14) and error.shape == (10, 1)
    assert error_norm == pytest.approx(np.linalg.norm(expected_error), rel=1e-14)
    expected = np.vstack([point_interaction_matrix(x, y, z) for (x, y), z in zip(normalized, depths)])
    assert np.allclose(L, expected, atol=1e-13)


def test_compiled_least_squares_equals_lstsq_and_declines_a_rank_deficient_system():
    from vsim._linalg import least_squares

    rng = np.random.default_rng(5)
    for rows in (6, 8, 12):
        A, b = rng.normal(size=(rows, 6)), rng.normal(size=(rows, 1))
        out = np.empty(6)
        assert least_squares(A, b, out)
        assert np.allclose(out, np.linalg.lstsq(A, b[:, 0], rcond=None)[0], atol=1e-12)
    badly_scaled = rng.normal(size=(8, 6)) * [1e-4, 1e-4, 1e-4, 1.0, 1.0, 1.0]  # far points: small 1/Z columns
    out = np.empty(6)
    assert least_squares(badly_scaled, b[:8], out)
    expected = np.linalg.lstsq(badly_scaled, b[:8, 0], rcond=None)[0]
    assert np.allclose(out, expected, rtol=1e-9, atol=0)
    deficient = rng.normal(size=(8, 6))
    deficient[:, 5] = deficient[:, 0] - 2.0 * deficient[:, 3]
    assert not least_squares(deficient, rng.normal(size=(8, 1)), np.empty(6))
    assert not least_squares(rng.normal(size=(4, 6)), rng.normal(size=(4, 1)), np.empty(6))


@pytest.mark.parametrize("interaction", ["current", "desired", "mean"])
def test_ibvs_twist_equals_the_pseudo_inverse_law_with_a_feature_missing(interaction):
    """v = -k L^+ (s - s*) from the compiled step against numpy's pinv on the same L."""
    goal = sensor(PolyhedronFace(num_points=5), True).measure(GOAL)
    controller = IBVS(goal, Estimate(CAMERA, PolyhedronFace(num_points=5)), {"k": 0.7, "interaction": interaction})
    pose = Pose(rot_z(0.4) @ rot_x(0.1), [0.05, -0.03, 1.3])
    measurement = sensor(PolyhedronFace(num_points=5), True).measure(pose)
    visible = measurement.visible.copy()
    visible[1] = False
    pixels = np.where(visible[:, None], measurement.pixels, np.nan)
    seen = Measurement(0.0, pixels, visible, pose)
    command = controller.step(seen, np.zeros(6))
    normalized = CAMERA.pixel_to_normalized(pixels[visible])
    current = interaction_matrix(normalized, pose.apply(controller.model_points[visible])[:, 2])
    desired = controller.goal_interaction[np.repeat(visible, 2)]
    L = {"current": current, "desired": desired, "mean": 0.5 * (current + desired)}[interaction]
    error = (normalized - controller.goal_normalized[visible]).ravel()
    assert command.info["visible_features"] == 4
    assert np.allclose(command.value, -0.7 * np.linalg.pinv(L) @ error, atol=1e-12)


def test_ibvs_falls_back_to_the_minimum_norm_solution_when_L_is_rank_deficient():
    """Two features at one pixel and one depth give L two equal row pairs (rank 4 with 3 features):
    QR declines and the law is numpy's pinv solution, the minimum-norm one."""
    face = PolyhedronFace(num_points=5)
    goal = sensor(face, True).measure(GOAL)
    controller = IBVS(goal, Estimate(CAMERA, face), {"k": 0.6})
    pose = Pose(np.eye(3), [0.02, -0.01, 0.9])  # face parallel to the image: every depth 0.9
    measurement = sensor(face, True).measure(pose)
    visible = np.array([True, True, False, True, False])
    pixels = np.where(visible[:, None], measurement.pixels, np.nan)
    pixels[3] = pixels[0]
    command = controller.step(Measurement(0.0, pixels, visible, pose), np.zeros(6))
    normalized = CAMERA.pixel_to_normalized(pixels[visible])
    L = interaction_matrix(normalized, np.full(3, 0.9))
    assert np.linalg.matrix_rank(L) == 4
    error = (normalized - controller.goal_normalized[visible]).ravel()
    assert command.info["valid"] == 1.0
    assert np.allclose(command.value, -0.6 * np.linalg.pinv(L) @ error, atol=1e-12)


def test_compiled_potentials_and_twist_gradient_equal_the_reference():
    """potential_twist_gradient against eq. (9) / eq. (10) in numpy and L^T from interaction_matrix."""
    from vsim.controllers._kernels import potential_twist_gradient
    from vsim.controllers.image_potential import image_error_potential, obstacle_potential

    rng = np.random.default_rng(12)
    triangles = Triangles(4)
    triples = np.ascontiguousarray(triangles.triples, dtype=np.int64)
    goal = projected(GOAL)
    for _ in range(200):
        s = goal + rng.normal(scale=0.05, size=goal.shape)
        depths = rng.uniform(0.3, 2.0, size=4)
        L = interaction_matrix(s, depths)
        value, gradient = image_error_potential(s, goal)
        compiled_value, g = potential_twist_gradient(s, depths, goal, np.zeros((0, 3), np.int64), 1.0)
        assert compiled_value == pytest.approx(value, rel=1e-14) and np.allclose(g, L.T @ gradient.ravel(), atol=1e-12)
        value, gradient = obstacle_potential(s, goal, triangles, 0.37)
        compiled_value, g = potential_twist_gradient(s, depths, goal, triples, 0.37)
        assert compiled_value == pytest.approx(value, rel=1e-12)
        assert np.allclose(g, L.T @ gradient.ravel(), rtol=1e-10, atol=1e-12)
    collinear = np.array([[0.0, 0.0], [0.1, 0.1], [0.2, 0.2], [0.3, 0.3]])
    assert potential_twist_gradient(collinear, np.ones(4), goal, triples, 1.0)[0] == np.inf


def test_compiled_pbvs_law_equals_the_reference():
    """pbvs_law against pbvs_twist / pbvs_gradient / Pose.distance_to, and rotation_log against so3_log
    near 0, in general and near pi."""
    from vsim.controllers._kernels import pbvs_law, rotation_log
    from vsim.controllers.pbvs import pbvs_twist
    from vsim.math.se3 import so3_exp, so3_log

    rng = np.random.default_rng(13)
    for angle in (0.0, 1e-9, 1e-4, 1.0, 3.0, np.pi - 1e-7, np.pi):
        axis = rng.normal(size=3)
        R = so3_exp(angle * axis / np.linalg.norm(axis))
        assert np.allclose(rotation_log(R), so3_log(R), atol=1e-12)
    damping = np.array([2.0, 2.0, 2.0, 0.6, 0.6, 0.6])
    for _ in range(200):
        pose = Pose(so3_exp(rng.normal(size=3)), rng.normal(size=3) * 0.3 + [0.0, 0.0, 1.0])
        twist = rng.normal(size=6)
        for error in ("camera", "target"):
            command, translation, rotation = pbvs_law(
                pose.R, pose.d, GOAL.R, GOAL.d, error == "camera", 0.7, False, damping, twist
            )
            assert np.allclose(command, 0.7 * pbvs_twist(pose, GOAL, error), atol=1e-12)
            assert (translation, rotation) == pytest.approx(pose.distance_to(GOAL), abs=1e-12)
            command, _, _ = pbvs_law(pose.R, pose.d, GOAL.R, GOAL.d, error == "camera", 0.7, True, damping, twist)
            assert np.allclose(command, -0.7 * pbvs_gradient(pose, GOAL, error) - damping * twist, atol=1e-12)
