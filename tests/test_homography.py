"""Paper 002's homography reconstruction (6)-(7): R_e, alpha, the centroid image, the branch choice.

"Exact" tolerances are 1e-4 rad and 1e-5 relative: OpenCV 5's findHomography leaves
2-4e-5 px of residual on exact 4-point data (it rounds the points to float32: errors of ~5e-7
in H, up to 3e-5 rad in R_e). The compiled reconstruction (vsim.vision._homography_kernels)
reproduces that rounding; its tests compare it with the readable reference functions.
"""
import cv2
import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math import two_stage as ts
from vsim.math.se3 import Pose, so3_exp
from vsim.sensing.analytic import AnalyticSensor
from vsim.targets import TruncatedPyramid
from vsim.vision import _homography_kernels as hk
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


# --- the compiled reconstruction (vsim.vision._homography_kernels) against the reference functions ---


def normalized_dlt(source, target):
    """OpenCV's 4-point DLT system for float32-rounded points, solved by numpy: (G with g33 = 1, cond of
    the normalized 8 x 8 system). OpenCV solves it through the eigenvectors of L^T L, to ~eps cond^2."""
    src, dst = (np.asarray(p, dtype=np.float32).astype(float) for p in (source, target))
    (sc, ss), (tc, ts_) = [(p.mean(axis=0), 4 / np.abs(p - p.mean(axis=0)).sum(axis=0)) for p in (src, dst)]
    X, x = (src - sc) * ss, (dst - tc) * ts_
    A = np.zeros((8, 8))
    A[0::2, 0:2], A[0::2, 2], A[1::2, 3:5], A[1::2, 5] = X, 1.0, X, 1.0
    A[0::2, 6:8], A[1::2, 6:8] = -x[:, :1] * X, -x[:, 1:] * X
    Hn = np.append(np.linalg.solve(A, x.ravel()), 1.0).reshape(3, 3)
    T_source = np.array([[ss[0], 0, -ss[0] * sc[0]], [0, ss[1], -ss[1] * sc[1]], [0, 0, 1]])
    T_target_inv = np.array([[1 / ts_[0], 0, tc[0]], [0, 1 / ts_[1], tc[1]], [0, 0, 1]])
    G = T_target_inv @ Hn @ T_source
    return G / G[2, 2], np.linalg.cond(A)


def random_quadrilaterals(rng, count):
    """(source, target) pairs of (4, 2) pixel quadrilaterals: general ones, ones with three points
    nearly collinear, a few pixels across, and the upper face seen from random poses."""
    desired = CAMERA.project(GOAL.apply(TARGET.points[:4]))
    for k in range(count):
        kind = k % 4
        source = rng.uniform(0, 640, (4, 2))
        if kind == 0:
            target = source + rng.normal(0, 50, (4, 2))
        elif kind == 1:
            source[2] = 0.5 * (source[0] + source[1]) + rng.normal(0, rng.choice([1e-2, 1e-1, 1.0, 5.0]), 2)
            target = 1.3 * source + rng.normal(0, 5, (4, 2))
        elif kind == 2:
            centre, size = rng.uniform(100, 500, 2), rng.uniform(2, 20)
            source = centre + size * rng.normal(size=(4, 2))
            target = centre + 30 + 1.2 * size * rng.normal(size=(4, 2))
        else:
            source = desired
            target = CAMERA.project(perturbed(rng, rng.uniform(0, 1.2), rng.uniform(0, 0.5)).apply(TARGET.points[:4]))
        yield np.ascontiguousarray(source), np.ascontiguousarray(target)


def test_compiled_four_point_homography_is_opencvs():
    """cv2.findHomography(method 0) on 4 pairs: float32 points, OpenCV's normalization, the exact
    solution up to OpenCV's eigen rounding (~eps cond^2; 1e-11 for a well-shaped quadrilateral)."""
    rng = np.random.default_rng(10)
    out = np.empty((3, 3))
    ill_conditioned = 0
    for source, target in random_quadrilaterals(rng, 400):
        expected, _ = cv2.findHomography(source, target, 0)
        assert hk.four_point_homography(source, target, out)
        solved, cond = normalized_dlt(source, target)
        scale = np.abs(expected).max()
        assert np.abs(out - solved).max() <= (1e-14 * cond + 1e-14) * np.abs(solved).max()
        assert np.abs(out - expected).max() <= (1e-15 * cond**2 + 1e-12) * scale
        if cond < 100:
            assert np.abs(out - expected).max() <= 1e-11 * scale
        ill_conditioned += cond > 1e3
    assert ill_conditioned > 20
    # without the float32 rounding the difference would be ~1e-7 (OpenCV 5 leaves 2-4e-5 px on exact data)
    source, target = next(random_quadrilaterals(np.random.default_rng(11), 1))
    expected, _ = cv2.findHomography(source, target, 0)
    unrounded = np.append(np.linalg.solve(
        np.array([[*p, 1, 0, 0, 0, -q[0] * p[0], -q[0] * p[1]] for p, q in zip(source, target)]
                 + [[0, 0, 0, *p, 1, -q[1] * p[0], -q[1] * p[1]] for p, q in zip(source, target)]),
        np.concatenate([target[:, 0], target[:, 1]])), 1.0).reshape(3, 3)
    assert hk.four_point_homography(source, target, out)
    assert np.abs(out - expected).max() < 1e-3 * np.abs(out - unrounded).max()
    # degenerate: on an axis-parallel line OpenCV finds none; three collinear points: the same rank-1 G
    line = np.array([[100.0, 100.0], [200.0, 100.0], [300.0, 100.0], [400.0, 100.0]])
    assert cv2.findHomography(line, line + 5.0, 0)[0] is None
    assert not hk.four_point_homography(line, line + 5.0, out)
    collinear = np.array([[100.0, 100.0], [200.0, 150.0], [300.0, 200.0], [120.0, 300.0]])
    target = collinear + rng.normal(0, 3, (4, 2))
    assert hk.four_point_homography(collinear, target, out)
    assert np.allclose(out, cv2.findHomography(collinear, target, 0)[0], rtol=1e-9, atol=1e-9)
    assert np.linalg.svd(out, compute_uv=False)[1] < 1e-12 * np.abs(out).max()


def test_compiled_middle_singular_value_and_diagonal_intersection_are_the_references():
    rng = np.random.default_rng(12)
    cases = [rng.normal(size=(3, 3)) * rng.uniform(0.01, 100) for _ in range(300)]
    cases += [np.eye(3) + s * rng.normal(size=(3, 3)) for s in (1e-2, 1e-5, 1e-9) for _ in range(100)]
    cases += [np.diag([3.0, 2.0, 1.0]), np.eye(3), so3_exp([0.3, -1.0, 2.0]), np.diag([3.0, 1.0, 1.0])]
    for A in cases:
        singular = np.linalg.svd(A, compute_uv=False)
        compiled, reference = hk.middle_singular_value(A), hg.middle_singular_value(A)
        # the closed form's own rounding: ~eps (s1/s2)^2 relative (3 q - largest - smallest cancels)
        assert compiled == pytest.approx(reference, rel=1e-14 * (singular[0] / singular[1]) ** 2 + 1e-14)
        assert compiled == pytest.approx(singular[1], rel=1e-7)
    out = np.empty(3)
    for source, target in random_quadrilaterals(rng, 200):
        for quad in (source, target, hg.homogeneous_normalized(target, np.linalg.inv(CAMERA.K))):
            expected = hg.diagonal_intersection(quad)
            assert hk.diagonal_intersection(quad, out) == np.isfinite(expected[0])
            assert np.allclose(out, expected, rtol=1e-12, atol=0.0, equal_nan=True)
    parallel = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    assert not hk.diagonal_intersection(parallel, out) and np.all(np.isnan(out))


def random_euclidean_homography(rng, translation_scale):
    while True:
        R = so3_exp(random_unit(rng) * rng.uniform(0, 3.0))
        t, n = rng.normal(size=3) * translation_scale, random_unit(rng)
        if 1.0 + n @ R.T @ t > 0.0:  # the plane not between the two cameras
            H = R + np.outer(t, n)
            return H / hg.middle_singular_value(H)


def compiled_candidates(H, rays):
    rotations, translations, normals = np.zeros((4, 3, 3)), np.zeros((4, 3)), np.zeros((4, 3))
    count = hk.inria_decomposition(H, rotations, translations, normals)
    kept = hk.keep_front_side(rotations, translations, normals, count, rays.sum(axis=0))
    return count, kept, rotations[:max(kept, 0)], translations[:max(kept, 0)], normals[:max(kept, 0)]


def test_compiled_decomposition_is_opencvs_with_the_side_filter():
    """inria_decomposition = cv2.decomposeHomographyMat(H, I), same solutions in the same order (to the
    last bit given OpenCV's sigma_2 rescaling, which H, already Euclidean, leaves out), and
    keep_front_side = decomposition_candidates' step 1; a pure rotation gives one solution, t = n = 0."""
    rng = np.random.default_rng(13)
    rays = hg.homogeneous_normalized(CAMERA.project(GOAL.apply(TARGET.points[:4])), np.linalg.inv(CAMERA.K))
    homographies = [random_euclidean_homography(rng, s) for s in (1.0, 0.1, 1e-2, 3e-3) for _ in range(100)]
    homographies += [random_euclidean_homography(rng, 1e-4) for _ in range(20)]  # inside the rotation test
    homographies += [so3_exp(random_unit(rng) * rng.uniform(0, 3)) for _ in range(20)] + [np.eye(3)]
    counts = {1: 0, 4: 0}
    for H in homographies:
        random_rays = np.c_[rng.normal(0, 0.3, (4, 2)), np.ones(4)]
        _, rotations, translations, normals = cv2.decomposeHomographyMat(H, np.eye(3))
        for scaled in (H, H * (1.0 / cv2.SVDecomp(H)[0][1, 0])):  # cv2 divides by its SVD's sigma_2
            tolerance = 1e-9 if scaled is H else 1e-12
            R, t, n = np.zeros((4, 3, 3)), np.zeros((4, 3)), np.zeros((4, 3))
            count = hk.inria_decomposition(np.ascontiguousarray(scaled), R, t, n)
            assert count == len(rotations)
            for k in range(count):
                assert np.abs(R[k] - rotations[k]).max() < tolerance
                assert np.abs(t[k] - translations[k].ravel()).max() < tolerance
                assert np.abs(n[k] - normals[k].ravel()).max() < tolerance
        counts[count] += 1
        for desired_rays in (rays, random_rays):
            expected = hg.decomposition_candidates(H, desired_rays)
            _, kept, R, t, n = compiled_candidates(H, desired_rays)
            assert kept == len(expected)
            for k, solution in enumerate(expected):
                assert np.abs(R[k] - solution.rotation).max() < 1e-9
                assert np.abs(t[k] - solution.translation).max() < 1e-9
                assert np.abs(n[k] - solution.normal).max() < 1e-9
    assert counts[1] > 30 and counts[4] > 300
    # OpenCV's NaN case: any non-finite side asks the caller for Faugeras' form
    R, t, n = np.zeros((4, 3, 3)), np.zeros((4, 3)), np.zeros((4, 3))
    n[:] = [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [np.nan, 0.0, 1.0], [0.0, 0.0, -1.0]]
    assert hk.keep_front_side(R, t, n, 4, rays.sum(axis=0)) == -1
    n[2] = [0.0, 0.0, 1.0]
    assert hk.keep_front_side(R, t, n, 4, rays.sum(axis=0)) == 2 and np.all(n[:2, 2] == 1.0)
    ray_sum = np.array([1.0, 0.0, 4.0])
    n[:] = [[4.0, 0.0, -1.0], [-4.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]  # on the plane: dropped
    t[:, 0] = range(4)
    assert hk.keep_front_side(R, t, n, 4, ray_sum) == 1 and t[0, 0] == 3.0


def test_compiled_choice_keeps_the_first_of_equals():
    """As Python's min: a later value wins only when strictly smaller; inf - inf gaps are not decisive."""
    rotations = np.array([np.eye(3), so3_exp([0.0, 0.0, 0.5])])
    model = TARGET.points @ GOAL.R.T
    pixels = CAMERA.project(GOAL.apply(TARGET.points))
    behind = np.array([0.0, 0.0, -1.0])  # alpha y with z* > 0: every point behind, both errors infinite
    no_model = np.empty((0, 3))
    args = (CAMERA.K, pixels, 0.5)
    assert hk.choose_candidate(rotations, 2, model, 1.0, behind, *args, np.eye(3), False)[:2] == (0, hk.FIRST)
    midway = so3_exp([0.0, 0.0, 0.25])
    assert hk.choose_candidate(rotations, 2, no_model, np.nan, behind, *args, midway, True)[:2] == (0, hk.CONTINUITY)
    assert hk.choose_candidate(rotations[::-1].copy(), 2, no_model, np.nan, behind, *args, midway, True)[:2] == (
        0, hk.CONTINUITY)
    assert hk.choose_candidate(rotations, 2, no_model, np.nan, behind, *args, np.eye(3), False)[:2] == (0, hk.FIRST)
    assert hk.choose_candidate(rotations, 1, model, 1.0, behind, *args, np.eye(3), False)[:2] == (0, hk.UNIQUE)
    for values in ([np.nan, 1.0, 1.0], [2.0, np.nan, 2.0], [3.0, 1.0, 1.0], [np.inf, np.inf], [1.0, np.nan, 0.5]):
        assert hk._argmin(np.array(values), len(values)) == min(range(len(values)), key=values.__getitem__)


def test_compiled_reprojection_rms_and_rotation_distance_are_the_references():
    rng = np.random.default_rng(14)
    model = TARGET.points @ GOAL.R.T
    behind = 0
    for trial in range(300):
        rotations = np.array([so3_exp(random_unit(rng) * rng.uniform(0, 3.0)) for _ in range(2)])
        position = GOAL.d + rng.normal(0, 0.3 if trial % 3 else 1.5, 3)  # some put points behind the camera
        pixels = CAMERA.project(GOAL.apply(TARGET.points)) + rng.normal(0, 20, (8, 2))
        pixels[4:][rng.random(4) < 0.5] = np.nan  # the lower face partly hidden
        seen = [i for i in range(8) if np.isfinite(pixels[i, 0])]
        expected = hg.reprojection_rms(
            list(rotations), [tuple(model[i]) for i in seen], tuple(position), CAMERA.K,
            [tuple(pixels[i]) for i in seen],
        )
        out = np.empty(2)
        hk.reprojection_rms(rotations, 2, model, position, CAMERA.K, pixels, out)
        assert np.allclose(out, expected, rtol=1e-12, atol=0.0)  # inf where a point is behind, in both
        behind += np.isinf(out).sum()
        assert hk.rotation_distance(rotations[0], rotations[1]) == pytest.approx(
            hg.rotation_distance(rotations[0], rotations[1]), rel=1e-9, abs=1e-7
        )
    assert 10 < behind < 500
    assert hk.rotation_distance(np.eye(3), np.eye(3)) == 0.0


def reference_reconstruction(rec, pixels, previous, decompose=None):
    """The reconstruction as the readable functions compute it (reconstruct before it was compiled),
    with ``previous`` the previous choice; ``decompose`` replaces OpenCV's decomposition (step 1 kept)."""
    current = np.asarray(pixels, dtype=float)
    upper = current[hg.UPPER]
    if not np.isfinite(upper.sum()):
        return None
    H = hg.euclidean_homography(rec.desired_upper_px, upper, rec.K, rec.K_inv, rec.desired_centroid)
    if H is None:
        return None
    centroid = rec.K_inv @ hg.diagonal_intersection(upper)
    centroid /= centroid[2]
    alpha = float(H[2] @ rec.desired_centroid)
    if not (np.isfinite(centroid[0]) and alpha > 0.0):
        return None
    if decompose is None:
        candidates = hg.decomposition_candidates(H, rec.desired_upper)
    else:
        ray_sum = rec.desired_upper.sum(axis=0)
        candidates = decompose(H)
        candidates = candidates if len(candidates) == 1 else [c for c in candidates if c.normal @ ray_sum > 0.0]
    if not candidates:
        return None
    index, rule, residuals = 0, "unique", ()
    if len(candidates) > 1:
        argmin = lambda values: min(range(len(values)), key=values.__getitem__)  # noqa: E731
        rule = None
        if rec.model_in_desired is not None:
            seen = [i for i in range(len(current)) if np.isfinite(current[i, 0])]
            residuals = tuple(hg.reprojection_rms(
                [c.rotation for c in candidates], [tuple(rec.model_in_desired[i]) for i in seen],
                tuple((rec.desired_depth * (alpha * centroid)).tolist()), rec.K, [tuple(current[i]) for i in seen],
            ))
            if abs(residuals[0] - residuals[1]) > rec.margin_px:
                index, rule = argmin(residuals), "model"
        if rule is None and previous is not None:
            index, rule = argmin([hg.rotation_distance(c.rotation, previous) for c in candidates]), "continuity"
        if rule is None:
            index, rule = (argmin(residuals) if residuals else 0), "first"
    chosen = candidates[index]
    return hg.Reconstruction(chosen.rotation, alpha, centroid, H, chosen, tuple(candidates), rule, residuals)


def assert_same_reconstruction(got, expected, atol=1e-8, residual_atol=1e-7):
    assert (got is None) == (expected is None)
    if got is None:
        return
    assert got.rule == expected.rule and len(got.candidates) == len(expected.candidates)
    assert got.alpha == pytest.approx(expected.alpha, rel=atol)
    assert np.abs(got.homography - expected.homography).max() < atol * np.abs(expected.homography).max()
    assert np.abs(got.centroid - expected.centroid).max() < atol
    for a, b in zip(got.candidates, expected.candidates):
        for x, y in ((a.rotation, b.rotation), (a.translation, b.translation), (a.normal, b.normal)):
            assert np.abs(x - y).max() < atol
    assert np.allclose(got.residuals, expected.residuals, rtol=0.0, atol=residual_atol)
    assert any(got.solution is c for c in got.candidates)
    assert np.array_equal(got.rotation, got.solution.rotation)


def test_reconstruct_is_the_reference_pipeline():
    """Sequences of views (exact, 3 px noise, 25% focal error, with and without the model, near the goal
    and far), degenerate ones included: the same candidates in the same order, the same rule."""
    rng = np.random.default_rng(15)
    axis = random_unit(rng)
    offset = 0.3 * np.array([1.0, -0.5, 0.4])
    near = [Pose(so3_exp(axis * s) @ GOAL.R, GOAL.d + s * offset) for s in np.geomspace(0.5, 1e-4, 40)]
    poses = [INITIAL, GOAL] + [perturbed(rng, rng.uniform(0, 1.5), rng.uniform(0, 0.6)) for _ in range(120)] + near
    rules = set()
    compared = 0
    for camera in (CAMERA, CAMERA.with_relative_error(focal=0.25)):
        for model in (True, False):
            rec = reconstructor(camera, model)
            for noise in (0.0, 3.0):
                previous = None
                for pose in poses:
                    pixels = seen_pixels(pose, rng, noise)
                    expected = reference_reconstruction(rec, pixels, previous)
                    got = rec.reconstruct(pixels)
                    assert_same_reconstruction(got, expected)
                    if got is not None:
                        previous = expected.rotation
                        assert rec.previous_rotation is got.rotation
                        rules.add(got.rule)
                        compared += 1
                rec.reset()
    assert rules == {"unique", "model", "continuity", "first"} and compared > 700
    rec = reconstructor()
    for pixels in (seen_pixels(GOAL), seen_pixels(INITIAL)):
        broken = pixels.copy()
        broken[2] = np.nan
        assert rec.reconstruct(broken) is None
        collinear = pixels.copy()
        collinear[:4] = [[100, 100], [200, 150], [300, 200], [400, 250]]
        assert rec.reconstruct(collinear) is None and reference_reconstruction(rec, collinear, None) is None
    with pytest.raises(ValueError, match="current view"):
        rec.reconstruct(np.zeros((3, 2)))


def test_reconstruct_falls_back_to_faugeras_where_opencvs_form_is_not_finite(monkeypatch):
    """Where the closed form's sides are not finite, reconstruct decomposes H with decompose_homography
    and applies steps 1-3 to its solutions, as the reference does. Forced here on ordinary views."""
    rng = np.random.default_rng(16)
    compiled = hg._kernels.reconstruct_upper_face

    def not_finite(*args):
        return (hk.NOT_FINITE,) + compiled(*args)[1:]

    monkeypatch.setattr(hg._kernels, "reconstruct_upper_face", not_finite)
    for model in (True, False):
        rec = reconstructor(model=model)
        previous = None
        for pose in [GOAL] + [perturbed(rng, rng.uniform(0, 1.0), rng.uniform(0, 0.4)) for _ in range(60)]:
            pixels = seen_pixels(pose, rng, 1.0)
            expected = reference_reconstruction(rec, pixels, previous, hg.decompose_homography)
            got = rec.reconstruct(pixels)
            assert_same_reconstruction(got, expected)
            previous = previous if expected is None else expected.rotation


@pytest.mark.parametrize("goal_depth, start_depth, tilt_deg", [(1.0, 1.932, 0.0), (1.0, 0.752, 0.0), (0.55, 2.2, 50.0)])
def test_reconstruct_near_t_parallel_to_R_n_is_the_reference_within_its_conditioning(goal_depth, start_depth, tilt_deg):
    """Where two decompositions merge (t parallel to R n) they move as the square root of H's rounding:
    there compiled and reference (which may or may not take OpenCV's NaN branch, by the last bits)
    agree to ~1e-5 rad, each within 1e-3 rad of the truth (test above)."""
    goal = Pose(np.eye(3), [0.0, 0.0, goal_depth])
    start = Pose(so3_exp([0.0, np.radians(tilt_deg), 0.0]), [0.0, 0.0, start_depth])
    desired = np.where(SENSOR.measure(goal).visible[:, None], SENSOR.measure(goal).pixels, np.nan)
    rec = hg.HomographyReconstructor(CAMERA, desired, TARGET.points)
    pixels = seen_pixels(start)
    expected = reference_reconstruction(rec, pixels, None)
    assert_same_reconstruction(rec.reconstruct(pixels), expected, atol=1e-4, residual_atol=3e-3)
