import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math.se3 import Pose, axis_angle_to_matrix, rot_x, rot_y
from vsim.sensing.analytic import AnalyticSensor, sphere_in_fov, view_features
from vsim.targets import MarkedSphere, PointCloud, PolyhedronFace, TruncatedPyramid, make_target

CAMERA = Camera(640, 480, 800.0, 800.0, 320.0, 240.0)


def test_focal_and_pixel_size_give_paper_002_intrinsics():
    camera = Camera.from_focal_mm(640, 480, 8.0, (0.011, 0.01), (320.0, 240.0))
    assert np.isclose(camera.fx, 8.0 / 0.011) and np.isclose(camera.fy, 800.0)
    assert camera.fx != camera.fy


def test_fovy_constructor_round_trip():
    camera = Camera.from_fovy(640, 480, np.deg2rad(45.0))
    assert np.isclose(camera.fovy(), np.deg2rad(45.0))


def test_pixel_normalized_round_trip_with_skew():
    camera = Camera(640, 480, 700.0, 650.0, 300.0, 250.0, skew=3.0)
    pixels = np.array([[10.0, 20.0], [600.0, 400.0], [320.5, 240.25]])
    assert np.allclose(camera.normalized_to_pixel(camera.pixel_to_normalized(pixels)), pixels)
    points = np.array([[0.1, -0.2, 1.0], [0.3, 0.1, 2.0]])
    rays = camera.pixel_to_ray(camera.project(points))
    assert np.allclose(rays, points / np.linalg.norm(points, axis=1, keepdims=True))


def test_calibration_error_is_relative_per_parameter():
    estimate = CAMERA.with_relative_error(focal=0.25)
    assert np.isclose(estimate.fx, 1000.0) and np.isclose(estimate.fy, 1000.0)
    assert estimate.cx == CAMERA.cx and CAMERA.fx == 800.0


def test_fov_pyramid_test():
    inside = [[0.0, 0.0, 1.0], [0.39, 0.29, 1.0]]
    outside = [[0.41, 0.0, 1.0], [0.0, -0.31, 1.0], [0.0, 0.0, -1.0]]
    assert CAMERA.project_in_front(np.array(inside))[2].all()
    assert not CAMERA.project_in_front(np.array(outside))[2].any()


def test_sphere_in_fov_uses_the_whole_sphere():
    assert sphere_in_fov(CAMERA, Pose(np.eye(3), [0, 0, 1.0]), 0.1)
    assert not sphere_in_fov(CAMERA, Pose(np.eye(3), [0.35, 0, 1.0]), 0.1)


@pytest.mark.parametrize("kind", ["marked_sphere", "polyhedron_face", "truncated_pyramid", "point_cloud"])
def test_every_target_is_fully_visible_straight_ahead(kind):
    target = make_target(kind)
    view = view_features(CAMERA, target, Pose(np.eye(3), [0.0, 0.0, 1.0]))
    assert view.visible.all()
    # rho bounds every feature; the marked sphere's rho is the sphere's radius (paper 001), and its
    # arrow runs on the tangent at b out to tan(arrow_angle) rho
    bound = target.rho / np.cos(target.arrow_angle) if kind == "marked_sphere" else target.rho
    assert bound >= np.linalg.norm(target.points, axis=1).max() - 1e-12
    assert len(set(map(tuple, target.colours))) == target.num_features


def test_behind_camera_is_not_visible():
    pose = Pose(np.eye(3)[None], [[0, 0, -1.0]])
    measurement = AnalyticSensor(CAMERA, PolyhedronFace()).measure(
        pose, view_features(CAMERA, PolyhedronFace(), pose), np.zeros(1), np.arange(1)
    )
    assert not measurement.visible.any() and np.isnan(measurement.pixels).all()


def test_out_of_image_is_not_visible():
    view = view_features(CAMERA, PolyhedronFace(), Pose(np.eye(3), [0.38, 0.0, 1.0]))
    assert view.in_front.all() and view.unoccluded.all()
    assert list(view.in_image) == [False, True, True, False]


def test_face_turned_away_is_occluded():
    face = PolyhedronFace()
    facing = Pose(rot_y(0.3), [0, 0, 1.0])
    away = Pose(rot_y(np.pi), [0, 0, 1.0])
    assert face.unoccluded(facing).all() and not face.unoccluded(away).any()
    # Edge-on: the camera lies in the face plane.
    edge_on = Pose(rot_y(np.pi / 2), [0, 0, 1.0])
    assert not face.unoccluded(edge_on).any()


def test_mark_over_the_sphere_horizon_is_hidden():
    sphere = MarkedSphere(radius=0.1)
    assert sphere.unoccluded(Pose(np.eye(3), [0, 0, 1.0])).all()
    # Rotate the mark (at -rho e3, facing the camera) by 100 deg about x: past the horizon.
    behind = Pose(rot_x(np.deg2rad(100.0)), [0, 0, 1.0])
    assert not sphere.unoccluded(behind)[0]
    # 80 deg is short of the horizon (which sits at acos(rho/|d|) ~ 84 deg from the camera ray).
    assert sphere.unoccluded(Pose(rot_x(np.deg2rad(80.0)), [0, 0, 1.0]))[0]


def test_pyramid_lower_vertices_hidden_when_seen_from_below():
    pyramid = TruncatedPyramid()
    from_above = Pose(np.eye(3), [0, 0, 1.0])
    assert pyramid.unoccluded(from_above).all()
    from_below = Pose(rot_x(np.pi), [0, 0, 1.0])  # the large face towards the camera
    visible = pyramid.unoccluded(from_below)
    assert visible[4:].all() and not visible[:4].any()


def test_point_cloud_matches_paper_001_eq_43():
    cloud = PointCloud(delta_x=0.2, delta_z=1.0, scale=1.0)
    expected = np.array(
        [[0, 0, -0.2, -0.2, 0.2, 0.2], [-0.5, 0.5, -1, 1, 1, -1], [-1.0, -1.0, 0, 0, 0, 0]]
    ).T
    assert np.allclose(cloud.points, expected)


def test_unknown_target_names_the_accepted_ones():
    with pytest.raises(ValueError, match="accepted: marked_sphere, polyhedron_face"):
        make_target("cube")


@pytest.mark.parametrize("skew", [0.0, 3.5])
def test_view_features_projects_as_the_camera_does(skew):
    camera = Camera(640, 480, 500.0, 520.0, 320.0, 240.0, skew)
    target = PointCloud()
    rng = np.random.default_rng(3)
    poses = Pose(
        np.stack([rot_x(rng.uniform(-3, 3)) @ rot_y(rng.uniform(-3, 3)) for _ in range(50)]),
        rng.normal(size=(50, 3)) * [0.3, 0.3, 0.5],
    )
    view = view_features(camera, target, poses)
    points = np.einsum("nij,pj->npi", poses.R, target.points) + poses.d[:, None]
    front = points[..., 2] > 1e-9
    assert front.any() and not front.all()
    assert np.array_equal(view.in_front, front) and np.allclose(view.depth, points[..., 2], atol=1e-15)
    assert np.isnan(view.pixels[~front]).all() and not view.in_image[~front].any()
    x, y = points[front, 0] / points[front, 2], points[front, 1] / points[front, 2]
    expected = np.column_stack([camera.fx * x + skew * y + camera.cx, camera.fy * y + camera.cy])  # K (x, y, 1)
    assert np.allclose(view.pixels[front], expected, atol=1e-9)
    inside = (expected >= 0).all(axis=1) & (expected[:, 0] <= 640) & (expected[:, 1] <= 480)
    assert np.array_equal(view.in_image[front], inside)


@pytest.mark.parametrize(
    "target", [PolyhedronFace(), MarkedSphere(), TruncatedPyramid(), PointCloud()], ids=lambda target: target.kind
)
def test_a_batch_of_poses_is_seen_as_each_pose_alone(target):
    rng = np.random.default_rng(11)
    axes = rng.normal(size=(300, 3))
    poses = Pose(axis_angle_to_matrix(axes, rng.uniform(0, np.pi, 300)), rng.normal(0, 0.5, (300, 3)))
    batch = target.unoccluded(poses)
    assert batch.shape == (300, target.num_features)
    for row in range(0, 300, 17):
        assert np.array_equal(target.unoccluded(poses[row]), batch[row])
    assert (~batch.all(axis=1)).sum() > 30 or target.kind == "point_cloud"
