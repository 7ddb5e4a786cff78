"""PnP and the homography reconstruction on rendered, detected views, against the true poses.

A few seeded random poses each (scripts/study_vision.py has the 200-pose figures).
"""
import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math.se3 import Pose, rot_x, rot_y
from vsim.run.sampling import sample_pose
from vsim.run.scenario import RandomPoseSpec
from vsim.sensing.rendered import RenderedSensor
from vsim.sim.scene import Scene
from vsim.targets import MarkedSphere, PointCloud, PolyhedronFace, TruncatedPyramid
from vsim.vision.homography import HomographyReconstructor, rotation_distance
from vsim.vision.pnp import estimate_pose

CAMERA = Camera.from_fovy(640, 480, np.deg2rad(45.0))
GOAL = Pose(rot_x(0.2) @ rot_y(-0.15), [0.02, -0.03, 1.0])


def random_poses(target, count: int, seed: int) -> list[Pose]:
    rng = np.random.default_rng(seed)
    return [sample_pose(RandomPoseSpec(), CAMERA, target, rng) for _ in range(count)]


@pytest.mark.parametrize("target", [PolyhedronFace(), TruncatedPyramid(), PointCloud()], ids=lambda t: t.kind)
def test_pnp_on_rendered_detections_recovers_the_pose(target):
    scene = Scene(target, CAMERA)
    translation, rotation = [], []
    with RenderedSensor(scene, CAMERA) as sensor:
        for pose in random_poses(target, 5, seed=11):
            scene.reset(pose)
            measured = sensor.measure(scene, 0.0)
            estimate = estimate_pose(measured.pixels, measured.visible, target.points, CAMERA)
            assert estimate is not None
            translation.append(np.linalg.norm(estimate.d - pose.d))
            rotation.append(np.degrees(rotation_distance(estimate.R, pose.R)))
    assert np.median(translation) < 2e-3 and max(translation) < 10e-3  # m
    assert np.median(rotation) < 0.6 and max(rotation) < 3.0  # deg


def test_homography_on_rendered_views_recovers_R_e_and_alpha():
    """Noise-free renders of the truncated pyramid: R_e = R R*^T and alpha = z / z* (eq. 7)."""
    target = TruncatedPyramid()
    scene = Scene(target, CAMERA)
    rotation, alpha = [], []
    with RenderedSensor(scene, CAMERA) as sensor:
        scene.reset(GOAL)
        reconstructor = HomographyReconstructor(CAMERA, sensor.measure(scene, 0.0).pixels, target.points)
        for pose in random_poses(target, 8, seed=12):
            scene.reset(pose)
            reconstructor.reset()
            found = reconstructor.reconstruct(sensor.measure(scene, 0.0).pixels)
            assert found is not None
            rotation.append(np.degrees(rotation_distance(found.rotation, pose.R @ GOAL.R.T)))
            alpha.append(abs(found.alpha / (pose.d[2] / GOAL.d[2]) - 1.0))
    assert np.median(rotation) < 0.5 and max(rotation) < 2.0  # deg
    assert np.median(alpha) < 5e-3


@pytest.mark.parametrize("target", [MarkedSphere(), TruncatedPyramid()], ids=lambda t: t.kind)
def test_no_target_in_view_gives_all_features_missing_and_no_sphere(target):
    scene = Scene(target, CAMERA)
    with RenderedSensor(scene, CAMERA) as sensor:
        for pose in (Pose(rot_y(np.pi), [0.0, 0.0, -1.0]), Pose(np.eye(3), [3.0, 0.0, 1.0])):  # behind; aside
            scene.reset(pose)
            measured = sensor.measure(scene, 0.0)
            assert not measured.visible.any() and np.isnan(measured.pixels).all()
            assert measured.sphere is None
