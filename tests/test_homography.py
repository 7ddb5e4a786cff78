"""Paper 002's homography reconstruction (6)-(7): R_e, alpha, the centroid image, the branch choice.

"Exact" tolerances are 1e-4 rad and 1e-5 relative: OpenCV 5's findHomography leaves
2-4e-5 px of residual on exact 4-point data (errors of ~5e-7 in H, up to 3e-5 rad in R_e).
"""
import cv2
import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math import two_stage as ts
from vsim.math.se3 import Pose, so3_exp
from vsim.sensing.analytic import AnalyticSensor
from vsim.targets import TruncatedPyramid
from vsim.vision import homography as hg

CAMERA = Camera.from_focal_mm(640, 480, 8.0, (0.011, 0.01), (320.0, 240.0))
TARGET = TruncatedPyramid(**ts.PAPER_SEC4_TARGET)
SENSOR = AnalyticSensor(CAMERA, TARGET)
INITIAL, GOAL = ts.paper_sec4_poses()
E3 = np.array([0.0, 0.0, 1.0])


def random_unit(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def perturbed(rng, angle, offset):
    """The goal moved by a random rotation of ``angle`` and a random offset of ``offset`` m."""
    return Pose(so3_exp(random_unit(rng) * angle) @ GOAL.R, GOAL.d + offset * random_unit(rng))


def seen_pixels(pose, rng=None, noise=0.0):
    m = SENSOR.measure(pose)
    pixels = m.pixels if rng is None else m.pixels + noise * rng.normal(size=m.pixels.shape)
    return np.where(m.visible[:, None], pixels, np.nan)


def reconstructor(camera=CAMERA, model=True):
    return hg.HomographyReconstructor(camera, seen_pixels(GOAL), TARGET.points if model else None)


def true_homography(pose):
    """R_e + t n^T / d of eq. (6): p_j = H p_j* on the upper face."""
    R_e = pose.R @ GOAL.R.T
    t = pose.d - R_e @ GOAL.d
    n = GOAL.R @ E3  # the face's normal z_I in the desired camera frame
    return R_e + np.outer(t, n) / (n @ GOAL.d)


def test_middle_singular_value_matches_svd():
    rng = np.random.default_rng(0)
    cases = [rng.normal(size=(3, 3)) * rng.uniform(0.01, 100) for _ in range(300)]
    cases += [np.eye(3) + s * rng.normal(size=(3, 3)) for s in (1e-2, 1e-5, 1e-9) for _ in range(100)]
    cases += [np.diag([3.0, 2.0, 1.0]), np.eye(3), so3_exp([0.3, -1.0, 2.0])]
    for A in cases:
        assert hg.middle_singular_value(A) == pytest.approx(np.linalg.svd(A, compute_uv=False)[1], rel=1e-9)
    assert hg.middle_singular_value(np.diag([3.0, 1.0, 1.0])) == pytest.approx(1.0, rel=1e-7)  # double root


def test_diagonal_intersection_is_the_image_of_the_centroid():
    rng = np.random.default_rng(1)
    for _ in range(50):
        pose = perturbed(rng, rng.uniform(0, 1.0), rng.uniform(0, 0.4))
        upper = CAMERA.project(pose.apply(TARGET.points[:4]))
        centroid = hg.diagonal_intersection(upper)
        assert np.allclose(centroid[:2], CAMERA.project(pose.d)[0], atol=1e-9)
        assert centroid[2] == 1.0
        rays = hg.homogeneous_normalized(upper, np.linalg.inv(CAMERA.K))
        assert np.allclose(hg.diagonal_intersection(rays)[:2], pose.d[:2] / pose.d[2])
    assert np.all(np.isnan(hg.diagonal_intersection([[0, 0], [1, 0], [2, 0], [3, 0]])))


def test_homography_maps_the_desired_view_to_the_current_one():
    """Eq. (6) corrected: y_j = (z_j*/z_j) H y_j*, i.e. e3^T H y_j* = z_j / z_j*."""
    rng = np.random.default_rng(2)
    K_inv = np.linalg.inv(CAMERA.K)
    desired_px = CAMERA.project(GOAL.apply(TARGET.points[:4]))
    desired_rays = hg.homogeneous_normalized(desired_px, K_inv)
    depth_desired = GOAL.apply(TARGET.points[:4])[:, 2]
    for _ in range(30):
        pose = perturbed(rng, rng.uniform(0, 2.0), rng.uniform(0, 0.5))
        current = pose.apply(TARGET.points[:4])
        H = hg.euclidean_homography(desired_px, CAMERA.project(current), CAMERA.K)
        assert np.allclose(H, true_homography(pose), atol=1e-4)
        ratios = (desired_rays @ H.T)[:, 2]
        assert np.allclose(ratios, current[:, 2] / depth_desired, rtol=1e-5)
        assert not np.allclose(ratios, depth_desired / current[:, 2], rtol=1e-3)  # as printed
        transferred = desired_rays @ H.T
        image = current[:, :2] / current[:, 2:]
        assert np.allclose(transferred[:, :2] / transferred[:, 2:], image, atol=1e-7)


def test_reverse_homography_decomposes_into_R_e_transpose():
    rng = np.random.default_rng(3)
    pose = perturbed(rng, 0.8, 0.3)
    R_e = pose.R @ GOAL.R.T
    desired_px = CAMERA.project(GOAL.apply(TARGET.points[:4]))
    current_px = CAMERA.project(pose.apply(TARGET.points[:4]))
    forward = hg.euclidean_homography(desired_px, current_px, CAMERA.K)
    backward = hg.euclidean_homography(current_px, desired_px, CAMERA.K)
    rays = hg.homogeneous_normalized(desired_px, np.linalg.inv(CAMERA.K))
    forward_candidates = hg.decomposition_candidates(forward, rays)
    forward_errors = [hg.rotation_distance(c.rotation, R_e) for c in forward_candidates]
    backward_rays = hg.homogeneous_normalized(current_px, np.linalg.inv(CAMERA.K))
    backward_candidates = hg.decomposition_candidates(backward, backward_rays)
    assert min(forward_errors) < 1e-4
    assert min(hg.rotation_distance(c.rotation, R_e.T) for c in backward_candidates) < 1e-4
    assert min(hg.rotation_distance(c.rotation, R_e) for c in backward_candidates) > 0.5


def test_svd_decomposition_matches_opencv_on_physical_homographies():
    """decompose_homography gives OpenCV's four (R, t, n) wherever OpenCV's are finite."""
    rng = np.random.default_rng(7)
    checked = 0
    while checked < 200:
        R = so3_exp(random_unit(rng) * rng.uniform(0, 3.0))
        t, n = rng.normal(size=3) * rng.uniform(0.01, 1.0), random_unit(rng)
        if 1.0 + n @ R.T @ t <= 0.0:  # the plane between the two cameras: not a real view
            continue
        H = R + np.outer(t, n)
        H /= np.linalg.svd(H, compute_uv=False)[1]
        _, rotations, translations, normals = cv2.decomposeHomographyMat(H, np.eye(3))
        ours = hg.decompose_homography(H)
        assert len(ours) == len(rotations) == 4
        for Rc, tc, nc in zip(rotations, translations, normals):
            gaps = [
                max(np.abs(s.rotation - Rc).max(), np.abs(s.translation - tc.ravel()).max(),
                    np.abs(s.normal - nc.ravel()).max())
                for s in ours
            ]
            assert min(gaps) < 1e-8
        assert any(np.abs(s.rotation - R).max() < 1e-8 for s in ours)
        checked += 1


@pytest.mark.parametrize(
    "goal_depth, start_depth, tilt_deg",
    [(1.0, 1.932, 0.0), (1.0, 0.752, 0.0), (1.0, 2.0, 0.0), (1.0, 0.7, 0.0), (0.55, 2.2, 50.0), (0.55, 1.3, 20.0)],
)
def test_translation_along_the_axis_facing_the_camera_is_reconstructed(goal_depth, start_depth, tilt_deg):
    """Face fronto-parallel at the goal, the start on the same axis (tilted about y or not):
    t is parallel to R_e n, two singular values of H are 1, and OpenCV's closed form took the
    square root of rounding-negative minors (NaN: no reconstruction, the controller stood still
    at 1.932 m and 0.752 m, and at the tilted start). Two decompositions merge there, so
    findHomography's ~5e-7 error in H becomes ~sqrt(5e-7) rad in R_e: 1e-3 rad tolerance."""
    goal = Pose(np.eye(3), [0.0, 0.0, goal_depth])
    start = Pose(so3_exp([0.0, np.radians(tilt_deg), 0.0]), [0.0, 0.0, start_depth])
    desired = np.where(SENSOR.measure(goal).visible[:, None], SENSOR.measure(goal).pixels, np.nan)
    rec = hg.HomographyReconstructor(CAMERA, desired, TARGET.points).reconstruct(seen_pixels(start))
    assert rec is not None
    assert hg.rotation_distance(rec.rotation, start.R) < 1e-3
    assert rec.alpha == pytest.approx(start_depth / goal_depth, rel=1e-5)
    assert np.all(np.isfinite(rec.solution.translation))


def test_desired_pose_from_the_goal_image():
    rec = reconstructor()
    assert rec.desired_depth == pytest.approx(GOAL.d[2], rel=1e-9)
    assert np.allclose(rec.model_in_desired, TARGET.points @ GOAL.R.T, atol=1e-9)
    assert reconstructor(model=False).model_in_desired is None


def test_exact_reconstruction_of_R_e_and_alpha():
    rng = np.random.default_rng(4)
    poses = [INITIAL, GOAL] + [perturbed(rng, rng.uniform(0, 1.5), rng.uniform(0, 0.6)) for _ in range(200)]
    checked = 0
    for pose in poses:
        pixels = seen_pixels(pose)
        if not np.all(np.isfinite(pixels[:4])):
            continue
        rec = reconstructor().reconstruct(pixels)
        R_e = pose.R @ GOAL.R.T
        assert hg.rotation_distance(rec.rotation, R_e) < 1e-4
        assert rec.alpha == pytest.approx(pose.d[2] / GOAL.d[2], rel=1e-5)
        assert np.allclose(rec.alpha_centroid, pose.d / GOAL.d[2], rtol=1e-5, atol=1e-7)  # alpha y = p / z*
        checked += 1
    assert checked > 80


def noisy_errors(poses, rng, camera=CAMERA, noise=3.0):
    """(rotation error (deg), relative alpha error) of the chosen decomposition, per frame."""
    rec = reconstructor(camera)
    out = []
    for pose in poses:
        r = rec.reconstruct(seen_pixels(pose, rng, noise))
        R_e = pose.R @ GOAL.R.T
        out.append((np.degrees(hg.rotation_distance(r.rotation, R_e)), r.alpha / (pose.d[2] / GOAL.d[2]) - 1))
    return np.array(out)


def test_reconstruction_error_distribution_with_3px_noise():
    rng = np.random.default_rng(5)
    axis_in_plane = GOAL.R @ np.array([1.0, 0.0, 0.0])
    regimes = {
        "near goal (0.5 deg, 5 mm)": [perturbed(rng, 0.01, 0.005) for _ in range(300)],
        "stage 2, 60 deg about an in-plane axis": [
            Pose(so3_exp(axis_in_plane * np.radians(60)) @ GOAL.R, GOAL.d) for _ in range(300)
        ],
        "Sec. 4 start (6.7 m)": [INITIAL] * 300,
    }
    print()
    for focal_error in (0.0, 0.25):
        camera = CAMERA.with_relative_error(focal=focal_error)
        for label, poses in regimes.items():
            errors = noisy_errors(poses, rng, camera)
            rot, alpha = errors[:, 0], np.abs(errors[:, 1])
            print(
                f"K error {focal_error:.0%}, {label}: R_e error median {np.median(rot):.2f} deg, "
                f"95% {np.percentile(rot, 95):.2f} deg; |alpha error| median {100 * np.median(alpha):.2f}%, "
                f"95% {100 * np.percentile(alpha, 95):.2f}%"
            )
            if label.startswith("near"):
                assert np.median(rot) < 3.0 and np.percentile(alpha, 95) < 0.05
            if label.startswith("stage 2") and focal_error == 0.0:
                assert np.median(rot) < 15.0 and np.percentile(alpha, 95) < 0.2


def test_branch_choice_is_stable_near_convergence():
    """Poses converging to the goal: without noise the choice is exact down to R_e = I; with
    3 px noise the chosen rotation is the better candidate in most frames, and the errors
    stay at the noise level instead of jumping to the other branch (10-30 deg away)."""
    rng = np.random.default_rng(6)
    axis = random_unit(rng)
    scales = np.geomspace(0.5, 1e-4, 120)
    path = [Pose(so3_exp(axis * s) @ GOAL.R, GOAL.d + 0.3 * s * np.array([1.0, -0.5, 0.4])) for s in scales]
    rec = reconstructor()
    for pose in path + [GOAL]:
        r = rec.reconstruct(seen_pixels(pose))
        assert hg.rotation_distance(r.rotation, pose.R @ GOAL.R.T) < 1e-4
    rec.reset()
    better, chosen_errors, other_errors = [], [], []
    for pose in path * 3:
        r = rec.reconstruct(seen_pixels(pose, rng, 3.0))
        R_e = pose.R @ GOAL.R.T
        errors = [np.degrees(hg.rotation_distance(c.rotation, R_e)) for c in r.candidates]
        chosen = np.degrees(hg.rotation_distance(r.rotation, R_e))
        better.append(chosen <= min(errors) + 1e-9)
        chosen_errors.append(chosen)
        other_errors.append(max(errors))
    print(
        f"\nnear convergence, 3 px: better candidate chosen in {100 * np.mean(better):.0f}% of frames; "
        f"chosen error median {np.median(chosen_errors):.2f} deg, "
        f"95% {np.percentile(chosen_errors, 95):.2f} deg; "
        f"other candidate median {np.median(other_errors):.2f} deg"
    )
    assert np.mean(better) > 0.8
    assert np.percentile(chosen_errors, 95) < 0.5 * np.percentile(other_errors, 95)


def test_model_test_rejects_the_twin_that_reads_as_converged():
    """With p = p* and R_e about an axis in the feature plane, the homography's other
    decomposition is exactly R = I: a controller following it stops with R_e off.
    Continuity from that twin keeps it; the model test (X1 and X2) picks the truth."""
    R_e = so3_exp(GOAL.R @ np.array([0.6, 0.8, 0.0]) * np.radians(20))
    pose = Pose(R_e @ GOAL.R, GOAL.d)
    pixels = seen_pixels(pose)
    rec = reconstructor()
    r = rec.reconstruct(pixels)
    assert min(hg.rotation_distance(c.rotation, np.eye(3)) for c in r.candidates) < 1e-4
    assert r.rule == "model" and hg.rotation_distance(r.rotation, R_e) < 1e-4
    model_free = reconstructor(model=False)
    model_free.previous_rotation = np.eye(3)
    stuck = model_free.reconstruct(pixels)
    assert stuck.rule == "continuity" and hg.rotation_distance(stuck.rotation, np.eye(3)) < 1e-4
    model_free.reset()
    assert model_free.previous_rotation is None


def test_degenerate_views_give_no_reconstruction():
    rec = reconstructor()
    pixels = seen_pixels(GOAL)
    pixels[1] = np.nan
    assert rec.reconstruct(pixels) is None
    collinear = seen_pixels(GOAL)
    collinear[:4] = [[100, 100], [200, 100], [300, 100], [400, 100]]
    assert rec.reconstruct(collinear) is None
    with pytest.raises(ValueError, match="upper face"):
        hg.HomographyReconstructor(CAMERA, pixels)
