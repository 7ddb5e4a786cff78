"""PnP by OpenCV over a batch of views: exact poses on exact data, a least-squares minimum on noisy data."""
import cv2
import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math.se3 import Pose, so3_exp
from vsim.measurement import Measurement
from vsim.targets import PointCloud, PolyhedronFace, TruncatedPyramid
from vsim.vision.pnp import estimate_pose, is_coplanar, measured_pose

CAMERA = Camera(640, 480, 700.0, 720.0, 318.0, 244.0, skew=2.0)
TARGETS = [PolyhedronFace(), TruncatedPyramid(), PointCloud()]


def random_views(rng, count: int, distance: float = 1.0) -> Pose:
    w = rng.normal(size=(count, 3)) * 0.3
    return Pose(so3_exp(w), rng.normal(size=(count, 3)) * [0.05, 0.05, 0.1] + [0, 0, distance])


def pixels_of(poses: Pose, points: np.ndarray) -> np.ndarray:
    return CAMERA.project(poses.apply(points))


def reprojection_cost(pose: Pose, points: np.ndarray, pixels: np.ndarray) -> float:
    """Sum of squared errors in the normalized image plane (what the refinement minimises)."""
    normalized = CAMERA.pixel_to_normalized(pixels)
    camera_points = pose.apply(points)
    return float(np.sum((camera_points[..., :2] / camera_points[..., 2:] - normalized) ** 2))


@pytest.mark.parametrize("target", TARGETS, ids=lambda t: t.kind)
def test_exact_views_give_the_true_poses(target):
    poses = random_views(np.random.default_rng(0), 20)
    visible = np.ones((20, target.num_features), dtype=bool)
    estimate, solved = estimate_pose(pixels_of(poses, target.points), visible, target.points, CAMERA)
    assert solved.all()
    assert np.allclose(estimate.R, poses.R, atol=1e-8) and np.allclose(estimate.d, poses.d, atol=1e-8)


@pytest.mark.parametrize("target", TARGETS, ids=lambda t: t.kind)
def test_noisy_views_end_at_a_minimum_of_the_reprojection_error(target):
    """The refined pose is a stationary point: its cost does not drop along any small rotation or translation."""
    rng = np.random.default_rng(1)
    poses = random_views(rng, 5)
    pixels = pixels_of(poses, target.points) + rng.normal(size=(5, target.num_features, 2))
    estimate, solved = estimate_pose(pixels, np.ones(pixels.shape[:2], dtype=bool), target.points, CAMERA)
    assert solved.all()
    for row in range(5):
        best = reprojection_cost(estimate[row], target.points, pixels[row])
        for direction in np.vstack([np.eye(6), -np.eye(6)]):
            moved = Pose(so3_exp(1e-4 * direction[3:]) @ estimate.R[row], estimate.d[row] + 1e-4 * direction[:3])
            assert reprojection_cost(moved, target.points, pixels[row]) >= best - 1e-15
        assert np.allclose(estimate.d[row], poses.d[row], atol=0.05)


def test_random_partial_views_of_exact_pixels_give_the_true_pose():
    """400 random poses of the pyramid, then of the cloud, each point seen with probability 0.75, exact pixels: every
    view of 4 or more points is solved to the true pose. SQPnP alone ended one four-point view of each in a wrong
    minimum (65 and 171 deg off, 13-21 px of reprojection error), polished and reported as solved; EPnP's start,
    refined, is taken there."""
    camera = Camera.from_focal_mm(640, 480, 8.0, (0.011, 0.01), (320.0, 240.0))
    rng = np.random.default_rng(2)
    for target in (TruncatedPyramid(), PointCloud()):
        poses = Pose(so3_exp(rng.normal(size=(400, 3)) * 0.6), rng.normal(size=(400, 3)) * [0.1, 0.1, 0.2] + [0.0, 0.0, 1.2])
        seen = rng.random((400, len(target.points))) < 0.75
        found, solved = estimate_pose(camera.project(poses.apply(target.points)), seen, target.points, camera)
        assert np.array_equal(solved, seen.sum(axis=1) >= 4)
        translation, rotation = found[solved].distance_to(poses[solved])
        assert rotation.max() < 1e-6 and translation.max() < 1e-6, target.kind


def test_only_the_seen_points_count_and_fewer_than_four_give_no_pose():
    target = TruncatedPyramid()
    poses = random_views(np.random.default_rng(2), 3)
    pixels = pixels_of(poses, target.points)
    visible = np.ones((3, 8), dtype=bool)
    visible[0, [1, 6]] = False  # six seen: solved from them
    visible[1, :5] = False  # three seen: no pose
    pixels[0, [1, 6]] = [[1e6, -1e6], [np.nan, np.nan]]  # what is not seen is never read
    estimate, solved = estimate_pose(pixels, visible, target.points, CAMERA)
    assert solved.tolist() == [True, False, True]
    assert np.allclose(estimate.d[0], poses.d[0], atol=1e-8) and np.isnan(estimate.d[1]).all()


def test_a_view_of_the_face_from_behind_has_no_pose_in_front():
    """Mirror-image pixels (the face seen from behind) still fit a pose, but only one that puts points behind the
    camera or turns the face away; the estimate never returns a point behind the camera."""
    face = PolyhedronFace()
    poses = random_views(np.random.default_rng(3), 10)
    estimate, solved = estimate_pose(pixels_of(poses, face.points), np.ones((10, 4), bool), face.points, CAMERA)
    points = estimate.apply(face.points)[solved]
    assert solved.all() and (points[..., 2] > 0).all()


def test_the_ippe_start_is_opencvs():
    """On a noise-free view the coplanar path gives cv2.SOLVEPNP_IPPE's pose (the refinement cannot move it)."""
    face = PolyhedronFace()
    pose = random_views(np.random.default_rng(4), 1)
    pixels = pixels_of(pose, face.points)[0]
    _, rvec, tvec = cv2.solvePnP(face.points, CAMERA.pixel_to_normalized(pixels), np.eye(3), None, flags=cv2.SOLVEPNP_IPPE)
    estimate, _ = estimate_pose(pixels[None], np.ones((1, 4), bool), face.points, CAMERA)
    assert np.allclose(estimate.R[0], cv2.Rodrigues(rvec)[0], atol=1e-9) and np.allclose(estimate.d[0], tvec.ravel(), atol=1e-9)


def test_coplanarity_rule_on_the_targets():
    assert is_coplanar(PolyhedronFace().points) and is_coplanar(TruncatedPyramid().points[:4])
    assert not is_coplanar(TruncatedPyramid().points) and not is_coplanar(PointCloud().points)
    assert not is_coplanar(np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]]))  # collinear
    assert is_coplanar(PointCloud(delta_z=0.0).points)


def test_measured_pose_passes_the_sensors_pose_through():
    face = PolyhedronFace()
    poses = random_views(np.random.default_rng(5), 2)
    measurement = Measurement(
        np.zeros(2), np.full((2, 4, 2), np.nan), np.zeros((2, 4), bool), np.arange(2), target_in_camera=poses
    )
    pose, known = measured_pose(measurement, CAMERA, face)
    assert pose is poses and known.all()


@pytest.mark.parametrize("target", TARGETS, ids=lambda t: t.kind)
def test_the_tags_corners_are_the_printed_layout(target):
    """Target.tag_corners, tag by tag: squares of the tag's side about its centre, and each feature the tag
    point its TagFeature names (a face's corner tag: its outer corner; a cloud's tag: its centre)."""
    corners = target.tag_corners
    tags = [(sheet, tag) for sheet in target.sheets for tag in sheet.tags]
    assert corners.shape == (len(tags), 4, 3)
    for (sheet, tag), square in zip(tags, corners):
        sides = np.linalg.norm(square - np.roll(square, 1, axis=0), axis=-1)
        np.testing.assert_allclose(sides, tag.side, rtol=1e-12)
        np.testing.assert_allclose(square.mean(axis=0), sheet.to_body(np.asarray(tag.centre)), atol=1e-15)
    for point, feature in zip(target.points, target.tag_features):
        sheet = target.sheets[feature.sheet]
        tag = sheet.tags[feature.tag]
        np.testing.assert_allclose(sheet.to_body(np.asarray(tag.centre) + feature.uv), point, atol=1e-15)


@pytest.mark.parametrize("target", TARGETS, ids=lambda t: t.kind)
def test_measured_pose_takes_the_tags_corners_where_the_sensor_gives_them(target):
    """With tag corners in the measurement, PnP runs on them: one tag's four exact corners give the true
    pose though no feature was seen; without corners, PnP on the features (none seen: no pose)."""
    poses = random_views(np.random.default_rng(6), 3)
    corners = pixels_of(poses, target.tag_corners.reshape(-1, 3)).reshape(3, -1, 4, 2)
    corners[:, 1:] = np.nan  # only the first tag found
    features = np.full((3, target.num_features, 2), np.nan)
    seen = np.zeros((3, target.num_features), dtype=bool)
    measurement = Measurement(np.zeros(3), features, seen, np.arange(3), tag_corners=corners)
    pose, known = measured_pose(measurement, CAMERA, target)
    assert known.all()
    np.testing.assert_allclose(pose.R, poses.R, atol=1e-8)
    np.testing.assert_allclose(pose.d, poses.d, atol=1e-8)
    _, known = measured_pose(measurement.replace(tag_corners=None), CAMERA, target)
    assert not known.any()
