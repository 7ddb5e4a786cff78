"""Paper 000's controllers (nf_polyhedron, the image potentials (9) and (10)) and the point-feature baselines
(PnP, IBVS, PBVS) on batches of worlds, with the analytic sensor and kinematic or rigid-body updates."""
import numpy as np
import pytest

from vsim.camera import Camera
from vsim.controllers.base import ControllerError, Estimate, available_controllers
from vsim.controllers.ibvs import IBVS
from vsim.controllers.image_potential import (
    ImagePotential,
    ImagePotentialObstacle,
    Triangles,
    obstacle_potential,
    twist_gradient,
)
from vsim.controllers.nf_polyhedron import NavigationFunctionPolyhedron
from vsim.controllers.pbvs import PBVS, camera_error, pbvs_gradient
from vsim.math.projection import interaction_matrix, normalized_projection, point_interaction_matrix
from vsim.math.se3 import Pose, rot_x, rot_y, rot_z, se3_exp, so3_exp
from vsim.measurement import Measurement
from vsim.sensing.analytic import AnalyticSensor, view_features
from vsim.targets import MarkedSphere, PointCloud, PolyhedronFace, TruncatedPyramid
from vsim.vision.pnp import estimate_pose, is_coplanar

CAMERA = Camera.from_focal_mm(640, 480, 8.0, (0.011, 0.01), (320.0, 240.0))
FACE = PolyhedronFace()
GOAL = Pose(np.eye(3)[None], [[0.0, 0.0, 0.7]])
FAR_START = Pose(rot_z(2.6) @ rot_x(0.5) @ rot_y(-0.4), [0.25, -0.15, 1.6])
START = Pose(rot_z(1.0) @ rot_x(0.3), [0.1, 0.05, 1.1])
NEAR = Pose(rot_z(0.7) @ rot_x(0.3), [0.05, -0.04, 0.9])
TARGETS = [FACE, TruncatedPyramid(), PointCloud()]


def batch(*poses: Pose) -> Pose:
    """One batch (n,) of single poses (shape ()) and batches."""
    return Pose(np.concatenate([np.reshape(p.R, (-1, 3, 3)) for p in poses]), np.concatenate([np.reshape(p.d, (-1, 3)) for p in poses]))


def measure(poses: Pose, target=FACE, provide_pose=True, camera=CAMERA, worlds=None) -> Measurement:
    """The analytic measurement of the poses (n,), rows of worlds 0..n-1 unless ``worlds`` says otherwise."""
    poses = batch(poses)
    n = len(poses)
    worlds = np.arange(n) if worlds is None else np.asarray(worlds)
    return AnalyticSensor(camera, target, provide_pose).measure(poses, view_features(camera, target, poses), np.zeros(n), worlds)


def build(cls, gains=None, target=FACE, goal=GOAL, provide_pose=True):
    return cls(measure(goal, target, provide_pose), Estimate(CAMERA, target), gains or {})


def zero_twist(n=1):
    return np.zeros((n, 6))


def run_kinematic(controller, start, dt, steps, target=FACE, provide_pose=True):
    """H <- exp(-dt xi^) H for every world at once with the analytic sensor; returns poses, measurements, commands."""
    H, poses, measurements, commands = batch(start), [], [], []
    for _ in range(steps):
        measurement = measure(H, target, provide_pose)
        command = controller.step(measurement, zero_twist(len(H)))
        assert command.kind == "twist"
        poses.append(H)
        measurements.append(measurement)
        commands.append(command)
        H = se3_exp(-dt * command.value) @ H
    poses.append(H)
    return poses, measurements, commands


def random_poses(rng, n, max_angle=0.8):
    w = rng.normal(size=(n, 3))
    w *= (rng.uniform(0, max_angle, n) / np.linalg.norm(w, axis=1))[:, None]
    return Pose(so3_exp(w), np.column_stack([rng.uniform(-0.1, 0.1, (n, 2)), rng.uniform(0.7, 1.5, n)]))


def without_features(measurement: Measurement, hidden) -> Measurement:
    """The measurement with the features ``hidden`` ((n, P) mask) not seen."""
    visible = measurement.visible & ~np.asarray(hidden)
    return measurement.replace(visible=visible, pixels=np.where(visible[..., None], measurement.pixels, np.nan))


# --- PnP -----------------------------------------------------------------------------


@pytest.mark.parametrize("target", TARGETS, ids=lambda t: t.kind)
def test_pnp_round_trip_on_analytic_pixels(target):
    H = random_poses(np.random.default_rng(0), 80)
    measurement = measure(H, target, provide_pose=False)
    enough = measurement.visible.sum(axis=-1) >= 4
    assert enough.sum() >= 40
    estimate, solved = estimate_pose(measurement.pixels, measurement.visible, target.points, CAMERA)
    assert np.all(solved == enough)
    translation, rotation = H[enough].distance_to(estimate[enough])
    assert translation.max() < 1e-6 and rotation.max() < 1e-6


def test_pnp_uses_the_camera_estimate_including_skew():
    skewed = Camera(640, 480, 700.0, 720.0, 310.0, 250.0, skew=15.0)
    H = Pose(rot_x(0.3) @ rot_y(-0.2), [0.05, -0.02, 0.9])
    measurement = measure(H, FACE, False, skewed)
    estimate, _ = estimate_pose(measurement.pixels, measurement.visible, FACE.points, skewed)
    assert max(batch(H).distance_to(estimate)) < 1e-6
    biased, _ = estimate_pose(measurement.pixels, measurement.visible, FACE.points, CAMERA)
    assert max(batch(H).distance_to(biased)) > 1e-3


def test_pnp_needs_four_points_and_detects_coplanarity():
    measurement = without_features(measure(GOAL, FACE, False), [[True, False, False, False]])
    _, solved = estimate_pose(measurement.pixels, measurement.visible, FACE.points, CAMERA)
    assert not solved.any()
    assert is_coplanar(FACE.points) and not is_coplanar(TruncatedPyramid().points)
    assert is_coplanar(TruncatedPyramid().points[:4])


def test_stacked_interaction_matrix_rows_and_the_feature_velocity():
    rng = np.random.default_rng(1)
    xy = rng.uniform(-0.3, 0.3, (3, 2, 2))
    depths = rng.uniform(0.5, 1.5, (3, 2))
    L = interaction_matrix(xy, depths)
    assert L.shape == (3, 4, 6)
    assert np.allclose(L[:, 2:4], point_interaction_matrix(xy[:, 1], depths[:, 1]))
    # ds/dt = L xi for points fixed in the world while the camera moves with body twist xi.
    points = np.concatenate([xy * depths[..., None], depths[..., None]], axis=-1)
    twist = rng.normal(size=(3, 6))
    dt = 1e-7
    moved = se3_exp(-dt * twist).apply(points)
    rate = (normalized_projection(moved) - xy) / dt
    assert np.allclose(rate.reshape(3, -1), np.einsum("nij,nj->ni", L, twist), atol=1e-5)


# --- nf_polyhedron -----------------------------------------------------------------------


def test_nf_kinematic_converges_from_far_keeping_every_feature_visible():
    controller = build(NavigationFunctionPolyhedron)
    poses, measurements, commands = run_kinematic(controller, FAR_START, dt=0.02, steps=1000)
    start = batch(FAR_START)
    assert start.distance_to(GOAL)[0][0] > 0.9 and start.distance_to(GOAL)[1][0] > 2.5
    assert all(m.all_visible.all() for m in measurements)
    assert all(FACE.unoccluded(H).all() for H in poses)
    phi = np.array([c.info["phi"][0] for c in commands])
    assert phi[0] > 0.8 and np.all(np.diff(phi) <= 1e-12)
    translation, rotation = poses[-1].distance_to(GOAL)
    assert translation[0] < 1e-5 and rotation[0] < 1e-3


@pytest.mark.parametrize("num_points", [4, 6])
def test_the_charts_visible_set_keeps_every_printed_tag_in_the_image(num_points):
    """Proposition 1's disk is the model's print_radius: every pose of V' puts every corner of every printed tag
    in the image (a six-point face's centred tags reach 0.125 m, beyond rho 0.1: V' of rho put a tag corner out
    of a 45 deg camera's image in 4.7% of its poses). The four-point face's corner tags lie inside rho."""
    face = PolyhedronFace(num_points=num_points)
    controller = build(NavigationFunctionPolyhedron, target=face)
    assert (face.print_radius == face.rho) == (num_points == 4) and controller.chart.rho == face.print_radius
    rng = np.random.default_rng(0)
    half_widths = np.array(controller.chart.half_widths)
    count = 20000
    q = np.column_stack([rng.uniform(1e-3, 1.5, count), *(rng.uniform(-1, 1, (4, count)) * half_widths[:, None]),
                         rng.uniform(-np.pi, np.pi, count)])
    corners = controller.chart.from_coords(q).apply(face.tag_corners.reshape(-1, 3))
    assert (corners[..., 2] > 0).all() and CAMERA.in_image(CAMERA.project(corners)).all()


def test_nf_worlds_with_their_own_goals_converge_together():
    goals = batch(GOAL, Pose(rot_z(0.5) @ rot_x(0.2), [0.05, 0.02, 0.8]))
    controller = build(NavigationFunctionPolyhedron, goal=goals)
    poses, _, commands = run_kinematic(controller, batch(START, NEAR), dt=0.02, steps=600)
    translation, rotation = poses[-1].distance_to(goals)
    assert np.all(translation < 1e-5) and np.all(rotation < 1e-3)
    assert all(c.valid.all() for c in commands)


def test_nf_kinematic_twist_decreases_phi_to_first_order():
    """d phi_bar / dt = -k |D_q phi_bar|^2 when the camera moves with the commanded twist."""
    controller = build(NavigationFunctionPolyhedron, {"k": 1.3})
    H = random_poses(np.random.default_rng(2), 30, max_angle=1.0)
    command = controller.step(measure(H, provide_pose=True, worlds=np.zeros(30, int)), zero_twist(30))
    valid = command.valid
    assert valid.sum() > 15
    dt = 1e-7
    moved = se3_exp(-dt * command.value) @ H
    later = controller.step(measure(moved, provide_pose=True, worlds=np.zeros(30, int)), zero_twist(30))
    gradient = controller.nf.gradient(H, np.zeros(30, int))
    rate = (later.info["phi"] - command.info["phi"]) / dt
    assert np.all(rate[valid] < 0.0)
    assert np.allclose(rate[valid], -1.3 * np.sum(gradient[valid] ** 2, -1), rtol=1e-4, atol=1e-9)


def test_nf_pnp_and_provided_pose_give_the_same_command():
    with_pose = build(NavigationFunctionPolyhedron)
    with_pnp = build(NavigationFunctionPolyhedron, provide_pose=False)
    a = with_pose.step(measure(START), zero_twist())
    b = with_pnp.step(measure(START, provide_pose=False), zero_twist())
    assert np.allclose(a.value, b.value, atol=1e-6)


def test_nf_damped_wrench_pulls_back_the_gradient_and_dissipates():
    gains = {"law": "damped", "k": 1.5, "b": 2.0, "b_angular": 0.5}
    controller = build(NavigationFunctionPolyhedron, gains)
    assert controller.output == "wrench"
    twist = np.array([[0.05, -0.02, 0.1, 0.2, -0.1, 0.3]])
    command = controller.step(measure(START), twist)
    assert command.kind == "wrench" and command.valid[0]
    q = controller.chart.to_coords(batch(START))
    qdot = np.linalg.solve(controller.chart.twist_jacobian(q), twist[..., None])[..., 0]
    gradient = controller.nf.gradient_q(q)
    damping = np.repeat([2.0, 0.5], 3)
    # Power balance: F . xi = u . qdot with u = -k grad - M^T B M qdot.
    assert command.value[0] @ twist[0] == pytest.approx(-1.5 * gradient[0] @ qdot[0] - twist[0] @ (damping * twist[0]))
    at_rest = controller.step(measure(START), zero_twist())
    M = controller.chart.twist_jacobian(q)
    assert np.allclose(M[0].T @ at_rest.value[0], -1.5 * gradient[0])


def test_nf_damped_converges_on_a_rigid_body():
    controller = build(NavigationFunctionPolyhedron, {"law": "damped"})
    start = Pose(rot_z(1.2) @ rot_x(0.3), [0.1, -0.05, 1.0])
    H, twist, dt, mass, inertia = batch(start), zero_twist(), 0.002, 1.0, 0.01
    phi_start = controller.step(measure(H), twist).info["phi"][0]
    for i in range(4000):
        if i % 2 == 0:
            command = controller.step(measure(H), twist)
            assert command.valid[0] and command.info["in_domain"][0] == 1.0
            v, w = twist[0, :3], twist[0, 3:]
            energy = command.info["phi"][0] + 0.5 * (mass * v @ v + inertia * w @ w)
            assert energy <= phi_start + 1e-9
        v, w = twist[:, :3], twist[:, 3:]
        twist = twist + dt * np.concatenate([command.value[:, :3] / mass - np.cross(w, v), command.value[:, 3:] / inertia], 1)
        H = se3_exp(-dt * twist) @ H
    translation, rotation = H.distance_to(GOAL)
    assert translation[0] < 1e-3 and rotation[0] < 1e-2


def test_nf_invalid_rows_are_zero_and_leave_the_valid_rows_unchanged():
    """A batch of worlds: in V', turned away (outside V'), and one without a pose (PnP on hidden features): zero
    commands; only the pose outside V' reports in_domain 0 (the runner's left_safe_set), the unknown one NaN."""
    turned_away = Pose(rot_y(2.0), [0.0, 0.0, 1.0])
    for law in ("kinematic", "damped"):
        with_pose = build(NavigationFunctionPolyhedron, {"law": law})
        twist = np.tile([0.05, -0.02, 0.1, 0.2, -0.1, 0.3], (2, 1))
        command = with_pose.step(measure(batch(START, turned_away), worlds=[0, 0]), twist)
        alone = with_pose.step(measure(START), twist[:1])
        assert np.array_equal(command.valid, [True, False]) and np.array_equal(command.info["in_domain"], [1.0, 0.0])
        assert np.allclose(command.value[0], alone.value[0], rtol=1e-14, atol=1e-300)
        assert np.all(command.value[1] == 0.0) and np.isnan(command.info["phi"][1])
        assert np.array_equal(command.info["facing"], [1.0, 0.0])
        blind = build(NavigationFunctionPolyhedron, {"law": law}, provide_pose=False)
        measurement = measure(batch(START, START), provide_pose=False, worlds=[0, 0])
        measurement = without_features(measurement, [[False] * 4, [True] * 4])
        command = blind.step(measurement, twist)
        assert np.array_equal(command.valid, [True, False])
        assert command.info["in_domain"][0] == 1.0 and np.isnan(command.info["in_domain"][1])  # not known to be outside
        assert np.all(command.value[1] == 0.0) and np.isnan(command.info["facing"][1])


def assert_rows_alone(controller, H: Pose, worlds: np.ndarray, twist: np.ndarray, rtol: float):
    """The command for a batch of views, row by row the command for each view alone (value and info)."""
    command = controller.step(measure(H, worlds=worlds), twist)
    for row in range(len(worlds)):
        alone = controller.step(measure(H[row : row + 1], worlds=worlds[row : row + 1]), twist[row : row + 1])
        assert alone.valid[0] == command.valid[row]
        assert np.allclose(alone.value[0], command.value[row], rtol=rtol, atol=1e-15)
        for key, value in command.info.items():
            assert np.allclose(alone.info[key][0], value[row], rtol=1e-13, equal_nan=True)
    return command


def test_nf_batch_equals_rows():
    controller = build(NavigationFunctionPolyhedron, {"law": "damped"}, goal=batch(GOAL, Pose(rot_z(0.3), [0.0, 0.05, 0.8])))
    H = random_poses(np.random.default_rng(3), 8)
    worlds = np.array([0, 1, 1, 0, 1, 0, 0, 1])
    twist = np.random.default_rng(4).normal(size=(8, 6))
    command = assert_rows_alone(controller, H, worlds, twist, rtol=1e-13)
    assert command.valid.sum() >= 4


def test_face_controllers_reject_other_targets_and_unknown_options():
    for cls in (NavigationFunctionPolyhedron, ImagePotential, ImagePotentialObstacle):
        with pytest.raises(ControllerError):
            build(cls, target=PointCloud(), goal=Pose(np.eye(3)[None], [[0, 0, 1.0]]))
        with pytest.raises(ControllerError, match="rotation_reference"):
            build(cls, {"rotation_reference": "pinhole"})
        with pytest.raises(ControllerError, match=r"controller.gains.apex_margin: must be > 0, got 0.0"):
            build(cls, {"apex_margin": 0.0})
        with pytest.raises(ControllerError, match=r"controller.gains.k: must be > 0, got -5"):
            build(cls, {"k": -5})
        with pytest.raises(ControllerError, match=r"controller.gains.b_angular: must be >= 0, got -0.1"):
            build(cls, {"b_angular": -0.1})
    with pytest.raises(ControllerError, match="law"):
        build(NavigationFunctionPolyhedron, {"law": "fast"})
    with pytest.raises(ControllerError, match="outside"):
        build(NavigationFunctionPolyhedron, goal=Pose(np.eye(3)[None], [[0.0, 0.0, 0.3]]))
    with pytest.raises(ControllerError, match="metric"):
        build(ImagePotential, {"metric": "euclidean"})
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
    return normalized_projection(batch(H).apply(target.points))


@pytest.mark.parametrize("cls", [ImagePotential, ImagePotentialObstacle])
def test_image_potential_gradient_matches_finite_differences(cls):
    """g = L^T grad_s V against central differences of V along camera twists."""
    controller = build(cls, {"metric": "twist", "k": 1.0})
    directions = np.random.default_rng(2).normal(size=(5, 6))
    gradient = -controller.step(measure(NEAR), zero_twist()).value[0]  # xi = -k g
    eps = 1e-6
    H = batch(*[NEAR] * 5)
    forward = controller.potential(projected(se3_exp(-eps * directions) @ H), np.zeros(5, int))[0]
    backward = controller.potential(projected(se3_exp(eps * directions) @ H), np.zeros(5, int))[0]
    assert np.allclose(directions @ gradient, (forward - backward) / (2 * eps), rtol=1e-5)


def test_obstacle_feature_gradient_and_edge_on_blow_up():
    rng = np.random.default_rng(3)
    goal = projected(GOAL)
    triangles = Triangles(4)
    det, _ = triangles.determinants(goal)
    controller = build(ImagePotentialObstacle)
    s = goal + rng.normal(scale=0.02, size=(3,) + goal.shape[1:])
    value, gradient = controller.potential(s, np.zeros(3, int))
    steps = np.eye(8).reshape(8, 4, 2) * 1e-7
    forward = controller.potential(s[:, None] + steps, np.zeros((3, 8), int))[0]
    backward = controller.potential(s[:, None] - steps, np.zeros((3, 8), int))[0]
    assert np.allclose(gradient.reshape(3, 8), (forward - backward) / 2e-7, rtol=1e-5)
    assert len(triangles.triples) == 4 and np.all(np.abs(det) > 0)
    edge_on = controller.potential(projected(Pose(rot_y(1.5), [0.0, 0.0, 0.7])))[0]
    assert edge_on > 1e3 * controller.potential(projected(Pose(rot_y(0.3), [0, 0, 0.7])))[0]


def test_obstacle_potential_is_infinite_on_collinear_features_and_the_law_invalid_there():
    collinear = np.array([[[0.0, 0.0], [0.1, 0.1], [0.2, 0.2], [0.3, 0.3]]])
    goal = projected(GOAL)
    value, gradient = obstacle_potential(collinear, goal, Triangles(4), np.ones(1))
    assert value[0] == np.inf and np.isnan(gradient).all()
    controller = build(ImagePotentialObstacle, {"features": "measured", "metric": "twist", "depth": "fixed"})
    pixels = np.concatenate([CAMERA.normalized_to_pixel(collinear), measure(NEAR).pixels])
    measurement = Measurement(np.zeros(2), pixels, np.ones((2, 4), bool), np.zeros(2, int))
    command = controller.step(measurement, zero_twist(2))
    assert np.array_equal(command.valid, [False, True]) and np.all(command.value[0] == 0.0)
    assert np.isnan(command.info["potential"][0]) and np.isfinite(command.info["potential"][1])


def test_twist_gradient_is_the_rate_of_the_potential_along_a_camera_twist():
    """g . xi = d/dt (grad_s V . s) with s the projections of fixed points seen by a camera moving with xi
    (dP/dt = -v - w x P: the points carried by se3_exp(-t xi)), by central differences."""
    rng = np.random.default_rng(18)
    points = np.concatenate([rng.uniform(-0.4, 0.4, (3, 4, 2)), rng.uniform(0.5, 2.0, (3, 4, 1))], axis=-1)
    feature_gradient, twist = rng.normal(size=(3, 4, 2)), rng.normal(size=(3, 6))
    gradient = twist_gradient(points[..., :2] / points[..., 2:], points[..., 2], feature_gradient)

    def weighted_features(t):
        moved = np.stack([se3_exp(-t * twist[row]).apply(points[row]) for row in range(3)])
        return np.sum(feature_gradient * moved[..., :2] / moved[..., 2:], axis=(-2, -1))

    eps = 1e-6
    rate = (weighted_features(eps) - weighted_features(-eps)) / (2 * eps)
    np.testing.assert_allclose(np.sum(gradient * twist, -1), rate, rtol=1e-7, atol=1e-9)


def test_image_potential_chart_metric_is_the_chart_gradient_law():
    chart_law = build(ImagePotential, {"metric": "chart"})
    twist_law = build(ImagePotential, {"metric": "twist"})
    measurement = measure(NEAR)
    M = chart_law.chart.twist_jacobian(chart_law.chart.to_coords(batch(NEAR)))[0]
    assert np.allclose(chart_law.step(measurement, zero_twist()).value[0],
                       M @ M.T @ twist_law.step(measurement, zero_twist()).value[0])


def test_image_potential_descends_near_the_goal_and_stops_when_a_feature_is_lost():
    controller = build(ImagePotential, {"features": "measured", "metric": "twist"})
    start = Pose(rot_z(0.3) @ rot_x(0.1), [0.03, -0.02, 0.8])
    poses, _, commands = run_kinematic(controller, start, dt=0.05, steps=600)
    potential = np.array([c.info["potential"][0] for c in commands])
    assert np.all(np.diff(potential) <= 1e-12) and potential[-1] < 1e-3 * potential[0]
    # The transpose-gradient law is slow in its ill-conditioned directions, but it gets there.
    translation, rotation = poses[-1].distance_to(GOAL)
    assert translation[0] < 2e-3 and rotation[0] < 0.1
    lost = without_features(measure(batch(start, start), worlds=[0, 0]), [[False, False, True, False], [False] * 4])
    command = controller.step(lost, zero_twist(2))
    assert np.array_equal(command.valid, [False, True]) and np.all(command.value[0] == 0.0)
    assert np.allclose(command.value[1], controller.step(measure(start), zero_twist()).value[0], rtol=1e-14)
    reprojecting = build(ImagePotential, {"features": "reprojected"})
    assert reprojecting.step(lost, zero_twist(2)).valid.all()


def test_image_potential_damped_law():
    controller = build(ImagePotentialObstacle, {"law": "damped", "k": 2.0, "b": 3.0, "b_angular": 0.4})
    kinematic = build(ImagePotentialObstacle, {"metric": "twist", "k": 1.0})
    twist = np.array([[0.1, 0.0, -0.1, 0.2, 0.1, -0.3]])
    gradient = -kinematic.step(measure(NEAR), zero_twist()).value
    command = controller.step(measure(NEAR), twist)
    assert command.kind == "wrench"
    assert np.allclose(command.value, -2.0 * gradient - np.repeat([3.0, 0.4], 3) * twist)


@pytest.mark.parametrize("cls", [ImagePotential, ImagePotentialObstacle])
@pytest.mark.parametrize(
    "gains",
    [{}, {"features": "reprojected"}, {"depth": "fixed", "metric": "twist"}, {"law": "damped"}],
    ids=["chart", "reprojected", "fixed-twist", "damped"],
)
def test_image_potential_batch_equals_rows_with_per_world_goals(cls, gains):
    goals = batch(GOAL, Pose(rot_z(0.3), [0.0, 0.05, 0.8]))
    controller = build(cls, gains, goal=goals)
    H = random_poses(np.random.default_rng(5), 6, max_angle=0.5)
    worlds = np.array([1, 0, 0, 1, 1, 0])
    twist = np.random.default_rng(6).normal(size=(6, 6))
    command = assert_rows_alone(controller, H, worlds, twist, rtol=1e-12)
    assert command.valid.sum() >= 3


# --- IBVS --------------------------------------------------------------------------------


def test_ibvs_quarter_turn_about_the_optical_axis_converges_with_a_retreat():
    controller = build(IBVS, {"interaction": "current", "depth": "true"})
    start = Pose(rot_z(np.pi / 2), GOAL.d[0])
    poses, measurements, _ = run_kinematic(controller, start, dt=0.05, steps=400)
    depths = np.array([H.d[0, 2] for H in poses])
    assert depths.max() > 1.3 * GOAL.d[0, 2]  # the camera backs off (about 0.7 m -> 1.0 m) ...
    translation, rotation = poses[-1].distance_to(GOAL)
    assert translation[0] < 1e-4 and rotation[0] < 1e-4  # ... and still converges
    assert all(m.all_visible.all() for m in measurements)


def test_ibvs_mean_interaction_turns_without_retreat():
    controller = build(IBVS, {"interaction": "mean"})
    poses, _, _ = run_kinematic(controller, Pose(rot_z(np.pi / 2), GOAL.d[0]), dt=0.05, steps=400)
    assert max(H.d[0, 2] for H in poses) < GOAL.d[0, 2] + 1e-6
    assert max(d[0] for d in poses[-1].distance_to(GOAL)) < 1e-3


def test_ibvs_half_turn_retreats_along_the_optical_axis_without_converging():
    controller = build(IBVS, {"interaction": "current"})
    poses, _, commands = run_kinematic(controller, Pose(rot_z(np.pi), GOAL.d[0]), dt=0.01, steps=100)
    assert poses[-1].d[0, 2] > 3.0 * GOAL.d[0, 2]  # retreats far along the optical axis ...
    assert np.allclose([H.d[0, :2] for H in poses], 0.0, atol=1e-9)
    assert all(np.allclose(c.value[0, [0, 1, 3, 4, 5]], 0.0, atol=1e-9) for c in commands)  # only v_z
    assert poses[-1].distance_to(GOAL)[1][0] == pytest.approx(np.pi)  # ... without turning at all


@pytest.mark.parametrize("depth", ["fixed", "estimated"])
@pytest.mark.parametrize("target", TARGETS, ids=lambda t: t.kind)
def test_ibvs_depth_options_converge_from_a_small_offset(depth, target):
    goal = Pose(np.eye(3)[None], [[0.0, 0.0, 1.0]])
    controller = build(IBVS, {"depth": depth}, target=target, goal=goal, provide_pose=False)
    start = Pose(rot_z(0.3) @ rot_x(0.1), [0.03, -0.02, 1.1])
    poses, _, commands = run_kinematic(controller, start, dt=0.1, steps=200, target=target, provide_pose=False)
    assert all(c.valid.all() for c in commands)
    assert max(d[0] for d in poses[-1].distance_to(goal)) < 1e-3


@pytest.mark.parametrize("interaction", ["current", "desired", "mean"])
def test_ibvs_twist_equals_the_pseudo_inverse_law_with_a_feature_missing(interaction):
    """v = -k L^+ (s - s*) of the seen features against numpy's pinv on the same L."""
    face = PolyhedronFace(num_points=5)
    controller = IBVS(measure(GOAL, face), Estimate(CAMERA, face), {"k": 0.7, "interaction": interaction})
    pose = Pose(rot_z(0.4) @ rot_x(0.1), [0.05, -0.03, 1.3])
    hidden = np.array([[False, True, False, False, False]])
    seen = without_features(measure(pose, face), hidden)
    command = controller.step(seen, zero_twist())
    visible = ~hidden[0]
    normalized = CAMERA.pixel_to_normalized(seen.pixels[0, visible])
    current = interaction_matrix(normalized, batch(pose).apply(controller.model_points[visible])[0, :, 2])
    desired = controller.goal_interaction[0][np.repeat(visible, 2)]
    L = {"current": current, "desired": desired, "mean": 0.5 * (current + desired)}[interaction]
    error = (normalized - controller.goal_normalized[0, visible]).ravel()
    assert command.info["visible_features"][0] == 4
    assert np.allclose(command.value[0], -0.7 * np.linalg.pinv(L) @ error, atol=1e-12)


def test_ibvs_falls_back_to_the_minimum_norm_solution_when_L_is_rank_deficient():
    """Two features at one pixel and one depth give L two equal row pairs (rank 4 with 3 features):
    QR declines and the law is numpy's pinv solution, the minimum-norm one."""
    face = PolyhedronFace(num_points=5)
    controller = IBVS(measure(GOAL, face), Estimate(CAMERA, face), {"k": 0.6})
    pose = Pose(np.eye(3), [0.02, -0.01, 0.9])  # face parallel to the image: every depth 0.9
    measurement = without_features(measure(pose, face), [[False, False, True, False, True]])
    pixels = measurement.pixels.copy()
    pixels[0, 3] = pixels[0, 0]
    command = controller.step(measurement.replace(pixels=pixels), zero_twist())
    visible = measurement.visible[0]
    normalized = CAMERA.pixel_to_normalized(pixels[0, visible])
    L = interaction_matrix(normalized, np.full(3, 0.9))
    assert np.linalg.matrix_rank(L) == 4
    error = (normalized - controller.goal_normalized[0, visible]).ravel()
    assert command.valid[0]
    assert np.allclose(command.value[0], -0.6 * np.linalg.pinv(L) @ error, atol=1e-12)


# --- PBVS --------------------------------------------------------------------------------


@pytest.mark.parametrize("error", ["camera", "target"])
def test_pbvs_gradient_matches_finite_differences(error):
    directions = np.random.default_rng(4).normal(size=(5, 6))
    H = Pose(rot_z(2.0) @ rot_x(0.4), [0.1, -0.05, 1.2])
    goal = batch(*[GOAL] * 5)

    def potential(pose):
        t, theta_u, _ = camera_error(pose, goal)
        translation = t if error == "camera" else pose.d - goal.d
        return 0.5 * (np.sum(translation**2, -1) + np.sum(theta_u**2, -1))

    gradient = pbvs_gradient(batch(H), GOAL, error)[0]
    eps = 1e-6
    H = batch(*[H] * 5)
    numerical = (potential(se3_exp(-eps * directions) @ H) - potential(se3_exp(eps * directions) @ H)) / (2 * eps)
    assert np.allclose(directions @ gradient, numerical, rtol=1e-6)


@pytest.mark.parametrize("error", ["camera", "target"])
def test_pbvs_gradient_and_law_at_random_poses_and_goals(error):
    """The gradient above at 100 random poses against 100 random goals (rotations up to 0.98 pi, not only R* = I),
    and the kinematic law's error e = (t, theta u) decaying as de/dt = -e (k = 1) along its own twist."""
    from vsim.controllers.pbvs import pbvs_twist

    rng = np.random.default_rng(11)
    poses, goals = random_poses(rng, 100, max_angle=0.98 * np.pi), random_poses(rng, 100, max_angle=0.98 * np.pi)
    directions, eps = rng.normal(size=(100, 6)), 1e-6

    def error_of(pose):
        t, theta_u, _ = camera_error(pose, goals)
        return np.concatenate([t if error == "camera" else pose.d - goals.d, theta_u], axis=-1)

    def potential(pose):
        return 0.5 * np.sum(error_of(pose) ** 2, axis=-1)

    numerical = (potential(se3_exp(-eps * directions) @ poses) - potential(se3_exp(eps * directions) @ poses)) / (2 * eps)
    gradient = pbvs_gradient(poses, goals, error)
    assert np.allclose(np.sum(gradient * directions, axis=-1), numerical, rtol=1e-6, atol=1e-8)
    twist = pbvs_twist(poses, goals, error)
    rate = (error_of(se3_exp(-eps * twist) @ poses) - error_of(se3_exp(eps * twist) @ poses)) / (2 * eps)
    assert np.allclose(rate, -error_of(poses), atol=1e-7)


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
    camera_path = straightness(np.array([(GOAL @ H.inverse()).d[0] for H in poses]))
    target_path = straightness(np.array([H.d[0] for H in poses]))
    # Straight up to the O(dt) error of holding each twist for dt, on paths about 0.4 m long.
    straight, curved = (camera_path, target_path) if error == "camera" else (target_path, camera_path)
    assert straight < 2e-3 and curved > 2e-2
    assert max(d[0] for d in poses[-1].distance_to(GOAL)) < 1e-3


@pytest.mark.parametrize("target", TARGETS, ids=lambda t: t.kind)
def test_pbvs_with_pnp_converges_on_every_point_target(target):
    controller = build(PBVS, target=target, provide_pose=False)
    start = Pose(rot_z(1.5) @ rot_x(0.3), [0.1, -0.05, 1.1])
    poses, _, commands = run_kinematic(controller, start, dt=0.1, steps=150, target=target, provide_pose=False)
    assert all(c.valid.all() for c in commands)
    assert max(d[0] for d in poses[-1].distance_to(GOAL)) < 1e-3


def test_pbvs_damped_law():
    damped = build(PBVS, {"law": "damped", "error": "target", "k": 2.0, "b": 1.0, "b_angular": 0.3})
    start = Pose(rot_z(1.5) @ rot_x(0.3), [0.1, -0.05, 1.1])
    twist = np.array([[0.1, 0.0, -0.1, 0.2, 0.1, -0.3]])
    command = damped.step(measure(start), twist)
    expected = -2.0 * pbvs_gradient(batch(start), GOAL, "target") - np.repeat([1.0, 0.3], 3) * twist
    assert command.kind == "wrench" and np.allclose(command.value, expected)


@pytest.mark.parametrize("cls", [IBVS, PBVS, ImagePotential, ImagePotentialObstacle, NavigationFunctionPolyhedron])
def test_missing_features_give_an_invalid_zero_command(cls):
    controller = build(cls, provide_pose=False)
    measurement = without_features(measure(GOAL, provide_pose=False), [[False, True, True, True]])
    command = controller.step(measurement, zero_twist())
    assert not command.valid[0] and np.all(command.value == 0.0)
    assert all(value.shape == (1,) and value.dtype == float for value in command.info.values())
