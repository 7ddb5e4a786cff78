"""Paper 002's homography reconstruction (6)-(7): R_e, alpha, the centroid image, the branch choice.

"Exact" tolerances are 1e-4 rad and 1e-5 relative: OpenCV 5's findHomography leaves
2-4e-5 px of residual on exact 4-point data (it rounds the points to float32: errors of ~5e-7
in H, up to 3e-5 rad in R_e).
"""
import cv2
import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math import two_stage as ts
from vsim.math.se3 import Pose, rotation_distance, so3_exp
from vsim.sensing.analytic import AnalyticSensor, view_features
from vsim.targets import TruncatedPyramid
from vsim.vision import homography as hg

CAMERA = Camera.from_focal_mm(640, 480, 8.0, (0.011, 0.01), (320.0, 240.0))
TARGET = TruncatedPyramid(**ts.PAPER_SEC4_TARGET)
SENSOR = AnalyticSensor(CAMERA, TARGET)
INITIAL, GOAL = ts.paper_sec4_poses()
E3 = np.array([0.0, 0.0, 1.0])


def random_units(rng, count):
    v = rng.normal(size=(count, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def stacked(pose: Pose, count: int) -> Pose:
    return Pose(np.broadcast_to(pose.R, (count, 3, 3)), np.broadcast_to(pose.d, (count, 3)))


def perturbed(rng, angles, offsets):
    """Poses (n,): the goal moved by random rotations of ``angles`` (n,) and random offsets of ``offsets`` (n,) m."""
    angles, offsets = np.asarray(angles, dtype=float), np.asarray(offsets, dtype=float)
    count = len(angles)
    return Pose(so3_exp(random_units(rng, count) * angles[:, None]) @ GOAL.R,
                GOAL.d + offsets[:, None] * random_units(rng, count))


def seen_pixels(poses: Pose, rng=None, noise=0.0):
    """The pixels (n, 8, 2) of poses (n,), NaN where not seen, with Gaussian noise of ``noise`` px."""
    view = view_features(CAMERA, TARGET, poses)
    pixels = view.pixels if rng is None else view.pixels + noise * rng.normal(size=view.pixels.shape)
    return np.where(view.visible[..., None], pixels, np.nan)


def reconstructor(camera=CAMERA, model=True, goal=GOAL):
    goal = goal if goal.R.ndim == 3 else stacked(goal, 1)
    return hg.HomographyReconstructor(camera, seen_pixels(goal), TARGET.points if model else None)


def reconstruct(rec, pixels, previous=None, has_previous=None, worlds=None):
    worlds = np.zeros(len(pixels), dtype=int) if worlds is None else worlds
    return rec.reconstruct(pixels, worlds, previous, has_previous)


def relative(pose: Pose, goal: Pose = GOAL):
    """(R_e = R R*^T, alpha = z / z*) of poses against the goal."""
    return pose.R @ np.swapaxes(goal.R, -1, -2), pose.d[..., 2] / goal.d[..., 2]


def true_homography(pose: Pose):
    """R_e + t n^T / d of eq. (6): p_j = H p_j* on the upper face (n, 3, 3)."""
    R_e, _ = relative(pose)
    t = pose.d - R_e @ GOAL.d
    n = GOAL.R @ E3  # the face's normal z_I in the desired camera frame
    return R_e + t[:, :, None] * n / (n @ GOAL.d)


def euclidean(source_px, target_px, rec_camera=CAMERA):
    """The Euclidean H (n, 3, 3) and its flags from pixels (n, 4, 2), desired centroid from the source."""
    K, K_inv = rec_camera.K, np.linalg.inv(rec_camera.K)
    centroid = hg.diagonal_intersection(hg.homogeneous_normalized(source_px, rec_camera))
    return hg.euclidean_homography(hg.pixel_homographies(source_px, target_px), K, K_inv, centroid)


def test_diagonal_intersection_is_the_image_of_the_centroid():
    rng = np.random.default_rng(1)
    poses = perturbed(rng, rng.uniform(0, 1.0, 50), rng.uniform(0, 0.4, 50))
    upper = CAMERA.project(poses.apply(TARGET.points[:4]))
    centroid = hg.diagonal_intersection(upper)
    assert np.allclose(centroid[:, :2], CAMERA.project(poses.d), atol=1e-9)
    assert np.all(centroid[:, 2] == 1.0)
    rays = hg.homogeneous_normalized(upper, CAMERA)
    assert np.allclose(hg.diagonal_intersection(rays)[:, :2], poses.d[:, :2] / poses.d[:, 2:])
    assert np.all(np.isnan(hg.diagonal_intersection(np.array([[0, 0], [1, 0], [2, 0], [3, 0]]))))


def test_homography_maps_the_desired_view_to_the_current_one():
    """Eq. (6) corrected: y_j = (z_j*/z_j) H y_j*, i.e. e3^T H y_j* = z_j / z_j*; H Euclidean (sigma_2 = 1)."""
    rng = np.random.default_rng(2)
    count = 30
    poses = perturbed(rng, rng.uniform(0, 2.0, count), rng.uniform(0, 0.5, count))
    desired_px = np.broadcast_to(CAMERA.project(GOAL.apply(TARGET.points[:4])), (count, 4, 2))
    desired_rays = hg.homogeneous_normalized(desired_px, CAMERA)
    depth_desired = GOAL.apply(TARGET.points[:4])[:, 2]
    current = poses.apply(TARGET.points[:4])
    H, found = euclidean(desired_px, CAMERA.project(current))
    assert found.all()
    assert np.allclose(np.linalg.svd(H, compute_uv=False)[:, 1], 1.0)
    assert np.allclose(H, true_homography(poses), atol=1e-4)
    transferred = np.einsum("nij,npj->npi", H, desired_rays)
    ratios = transferred[..., 2]
    assert np.allclose(ratios, current[..., 2] / depth_desired, rtol=1e-5)
    assert not np.allclose(ratios, depth_desired / current[..., 2], rtol=1e-3)  # as printed
    image = current[..., :2] / current[..., 2:]
    assert np.allclose(transferred[..., :2] / transferred[..., 2:], image, atol=1e-7)


def test_euclidean_scale_takes_the_sign_of_a_positive_depth_ratio():
    """G and -G, or any multiple of G, give the same Euclidean H with e3^T H y* > 0; no homography: NaN."""
    rng = np.random.default_rng(20)
    poses = perturbed(rng, rng.uniform(0, 1.0, 10), rng.uniform(0, 0.4, 10))
    desired_px = np.broadcast_to(CAMERA.project(GOAL.apply(TARGET.points[:4])), (10, 4, 2))
    G = hg.pixel_homographies(desired_px, CAMERA.project(poses.apply(TARGET.points[:4])))
    K, K_inv = CAMERA.K, np.linalg.inv(CAMERA.K)
    centroid = hg.diagonal_intersection(hg.homogeneous_normalized(desired_px, CAMERA))
    H, _ = hg.euclidean_homography(G, K, K_inv, centroid)
    scaled, found = hg.euclidean_homography(G * rng.choice([-3.0, -0.2, 0.5, 7.0], size=(10, 1, 1)), K, K_inv, centroid)
    assert found.all() and np.allclose(scaled, H, rtol=1e-12, atol=1e-12)
    assert np.all(np.einsum("ni,ni->n", H[:, 2], centroid) > 0.0)
    none, found = hg.euclidean_homography(np.full((1, 3, 3), np.nan), K, K_inv, centroid[:1])
    assert not found[0] and np.isnan(none).all()
    rank_one, found = hg.euclidean_homography(np.outer([1.0, 2.0, 1.0], [0.5, 0.0, 1.0])[None], K, K_inv, centroid[:1])
    assert not found[0] and np.isnan(rank_one).all()  # sigma_2 = 0: no Euclidean scale


def test_reverse_homography_decomposes_into_R_e_transpose():
    rng = np.random.default_rng(3)
    pose = perturbed(rng, [0.8], [0.3])
    R_e, _ = relative(pose)
    desired_px = CAMERA.project(GOAL.apply(TARGET.points[:4]))[None]
    current_px = CAMERA.project(pose.apply(TARGET.points[:4]))
    forward, _ = euclidean(desired_px, current_px)
    backward, _ = euclidean(current_px, desired_px)
    forward_candidates = hg.front_side(hg.opencv_decompositions(forward), hg.homogeneous_normalized(desired_px, CAMERA).sum(1))
    backward_candidates = hg.front_side(hg.opencv_decompositions(backward), hg.homogeneous_normalized(current_px, CAMERA).sum(1))
    assert forward_candidates.present.all() and backward_candidates.present.all()
    assert rotation_distance(forward_candidates.rotation[0], R_e).min() < 1e-4
    assert rotation_distance(backward_candidates.rotation[0], np.swapaxes(R_e, -1, -2)).min() < 1e-4
    assert rotation_distance(backward_candidates.rotation[0], R_e).min() > 0.5


def random_euclidean_homographies(rng, count, translation_scale):
    """H = R + t n^T (count, 3, 3) scaled to sigma_2 = 1, with the plane not between the two cameras, and their R."""
    R = so3_exp(random_units(rng, 4 * count) * rng.uniform(0, 3.0, (4 * count, 1)))
    t = rng.normal(size=(4 * count, 3)) * np.asarray(translation_scale).reshape(-1, 1)[: 4 * count]
    n = random_units(rng, 4 * count)
    real = 1.0 + np.einsum("ni,nji,nj->n", n, R, t) > 0.0  # 1 + n^T R^T t: the plane between the cameras is no view
    R, t, n = R[real][:count], t[real][:count], n[real][:count]
    H = R + t[:, :, None] * n[:, None, :]
    return H / np.linalg.svd(H, compute_uv=False)[:, 1, None, None], R


def test_svd_decomposition_matches_opencv_on_physical_homographies():
    """decompose_homography gives OpenCV's four (R, t, n), in OpenCV's twin pairs, wherever OpenCV's are finite;
    H = R + t n^T for each, and one of them is the true rotation."""
    rng = np.random.default_rng(7)
    H, R_true = random_euclidean_homographies(rng, 200, rng.uniform(0.01, 1.0, 800))
    ours = hg.decompose_homography(H)
    assert np.all(ours.count == 4)
    assert np.allclose(ours.rotation + ours.translation[..., :, None] * ours.normal[..., None, :], H[:, None], atol=1e-9)
    assert np.allclose(ours.rotation[:, 0::2], ours.rotation[:, 1::2]) and np.allclose(ours.normal[:, 0::2], -ours.normal[:, 1::2])
    for row in range(len(H)):
        _, rotations, translations, normals = cv2.decomposeHomographyMat(H[row], np.eye(3))
        assert len(rotations) == 4
        for Rc, tc, nc in zip(rotations, translations, normals):
            gaps = np.maximum.reduce([
                np.abs(ours.rotation[row] - Rc).max(axis=(1, 2)), np.abs(ours.translation[row] - tc.ravel()).max(axis=1),
                np.abs(ours.normal[row] - nc.ravel()).max(axis=1),
            ])
            assert gaps.min() < 1e-8
    assert np.all(np.abs(ours.rotation - R_true[:, None]).max(axis=(2, 3)).min(axis=1) < 1e-8)
    pure = hg.decompose_homography(so3_exp(random_units(rng, 5) * 2.0))  # a pure rotation: one solution, R = H
    assert np.all(pure.count == 1) and np.all(pure.translation[:, 0] == 0.0) and np.isnan(pure.rotation[:, 1:]).all()


def test_opencv_decompositions_fall_back_to_faugeras_where_not_finite(monkeypatch):
    """Rows where cv2.decomposeHomographyMat gives NaN get Faugeras' SVD form: the same solutions."""
    rng = np.random.default_rng(8)
    H, _ = random_euclidean_homographies(rng, 6, np.full(24, 0.5))
    expected = hg.opencv_decompositions(H)
    decompose = cv2.decomposeHomographyMat
    broken = {1, 4}

    def nan_in_some_rows(matrix, K):
        count, rotations, translations, normals = decompose(matrix, K)
        if any(np.array_equal(matrix, H[row]) for row in broken):
            normals = tuple(np.full_like(n, np.nan) for n in normals)
        return count, rotations, translations, normals

    monkeypatch.setattr(hg.cv2, "decomposeHomographyMat", nan_in_some_rows)
    got = hg.opencv_decompositions(H)
    assert np.isfinite(got.normal).all()
    for row in range(len(H)):
        for k in range(4):  # the same set of four (R, t, n), maybe in another order of the two rotations
            gaps = np.maximum(np.abs(got.rotation[row] - expected.rotation[row, k]).max(axis=(1, 2)),
                              np.abs(got.normal[row] - expected.normal[row, k]).max(axis=1))
            assert gaps.min() < 1e-8


def test_front_side_keeps_one_twin_per_rotation():
    """Step 1: of (t, n), (-t, -n) the twin with n^T sum y_j* > 0; neither when the plane holds the sum;
    a pure rotation is its single candidate."""
    R = np.broadcast_to(np.eye(3), (3, 4, 3, 3)).copy()
    t = np.arange(36.0).reshape(3, 4, 3)
    n = np.array([
        [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]],
        [[4.0, 0.0, -1.0], [-4.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0]],  # on the plane, and a split
        [[0.0, 0.0, 0.0], [np.nan, np.nan, np.nan], [np.nan, np.nan, np.nan], [np.nan, np.nan, np.nan]],
    ])
    ray_sum = np.array([[0.0, 0.0, 4.0], [1.0, 0.0, 4.0], [0.0, 0.0, 4.0]])
    kept = hg.front_side(hg.Decompositions(R, t, n, np.array([4, 4, 1])), ray_sum)
    assert kept.present.tolist() == [[True, True], [False, False], [True, False]]
    assert kept.translation[0, :, 0].tolist() == [0.0, 9.0]  # solutions 0 and 3
    assert kept.count.tolist() == [2, 0, 1]


def test_reprojection_rms_closed_forms():
    """Zero at the true pose; a uniform pixel offset (3, 4) gives 5 px; unseen points do not count;
    a seen point behind the camera makes the error infinite."""
    rng = np.random.default_rng(14)
    poses = perturbed(rng, rng.uniform(0, 1.0, 20), rng.uniform(0, 0.3, 20))
    R_e, _ = relative(poses)
    model = np.broadcast_to(TARGET.points @ GOAL.R.T, (20, 8, 3))
    pixels = CAMERA.project(poses.apply(TARGET.points))
    rotations = np.stack([R_e, so3_exp(random_units(rng, 20))], axis=1)
    rms = hg.reprojection_rms(rotations, model, poses.d, CAMERA, pixels)
    assert np.allclose(rms[:, 0], 0.0, atol=1e-9) and np.all(rms[:, 1] > 1.0)
    shifted = pixels + [3.0, 4.0]
    shifted[:, 5:] = np.nan  # unseen
    assert np.allclose(hg.reprojection_rms(rotations, model, poses.d, CAMERA, shifted)[:, 0], 5.0)
    behind = hg.reprojection_rms(rotations, model, poses.d * [1.0, 1.0, -1.0], CAMERA, pixels)
    assert np.all(np.isinf(behind))


def test_choice_rules_on_constructed_cases():
    """Unique, model (decisive gap), continuity (nearest to the previous), first (smaller residual, or the
    first without a model); of equal values the first wins, and inf - inf is not decisive."""
    a, b = np.eye(3), so3_exp([0.0, 0.0, 0.5])
    midway = so3_exp([0.0, 0.0, 0.25])
    cases = [  # (rotations, present, residuals, previous, has_previous, expected slot, expected rule)
        ([a, b], [True, False], [np.nan, np.nan], a, False, 0, hg.UNIQUE),
        ([a, b], [False, True], [np.nan, np.nan], a, False, 1, hg.UNIQUE),
        ([a, b], [True, True], [3.0, 1.0], a, True, 1, hg.MODEL),
        ([a, b], [True, True], [1.0, 3.0], b, True, 0, hg.MODEL),
        ([a, b], [True, True], [1.0, 1.2], b, True, 1, hg.CONTINUITY),  # gap under the 0.5 px margin
        ([a, b], [True, True], [3.0, 3.4], b, True, 1, hg.CONTINUITY),  # 3 px noise: both residuals near it
        ([a, b], [True, True], [0.11, 4e-5], a, True, 1, hg.MODEL),  # under the margin, over DECISIVE_RATIO
        ([a, b], [True, True], [0.0, 0.3], b, True, 0, hg.MODEL),
        ([a, b], [True, True], [0.0, 0.0], b, True, 1, hg.CONTINUITY),
        ([a, b], [True, True], [np.nan, np.nan], so3_exp([0, 0, 0.4]), True, 1, hg.CONTINUITY),
        ([a, b], [True, True], [np.nan, np.nan], midway, True, 0, hg.CONTINUITY),  # equal distances: the first
        ([b, a], [True, True], [np.nan, np.nan], midway, True, 0, hg.CONTINUITY),
        ([a, b], [True, True], [np.inf, np.inf], a, False, 0, hg.FIRST),
        ([a, b], [True, True], [1.2, 1.0], a, False, 1, hg.FIRST),
        ([a, b], [True, True], [np.nan, np.nan], b, False, 0, hg.FIRST),
        ([a, b], [True, True], [np.inf, 2.0], a, True, 1, hg.MODEL),
    ]
    rotations, present, residuals, previous, has_previous, slots, rules = (np.array(x) for x in zip(*cases))
    candidates = hg.Candidates(rotations, np.zeros((len(cases), 2, 3)), np.zeros((len(cases), 2, 3)), present)
    chosen, rule = hg.choose_candidates(candidates, residuals, 0.5, previous, has_previous)
    assert chosen.tolist() == slots.tolist()
    assert rule.tolist() == rules.tolist()


@pytest.mark.parametrize(
    "goal_depth, start_depth, tilt_deg",
    [(1.0, 1.932, 0.0), (1.0, 0.752, 0.0), (1.0, 2.0, 0.0), (1.0, 0.7, 0.0), (0.55, 2.2, 50.0), (0.55, 1.3, 20.0)],
)
def test_translation_along_the_axis_facing_the_camera_is_reconstructed(goal_depth, start_depth, tilt_deg):
    """Face fronto-parallel at the goal, the start on the same axis (tilted about y or not):
    t is parallel to R_e n, two singular values of H are 1, and OpenCV's closed form takes the
    square root of rounding-negative minors (NaN: no reconstruction, the controller stood still
    at 1.932 m and 0.752 m, and at the tilted start). Two decompositions merge there, so
    findHomography's ~5e-7 error in H becomes ~sqrt(5e-7) rad in R_e: 1e-3 rad tolerance."""
    goal = Pose(np.eye(3)[None], [[0.0, 0.0, goal_depth]])
    start = Pose(so3_exp([0.0, np.radians(tilt_deg), 0.0])[None], [[0.0, 0.0, start_depth]])
    rec = reconstruct(reconstructor(goal=goal), seen_pixels(start))
    assert rec.valid[0]
    assert rotation_distance(rec.rotation[0], start.R[0]) < 1e-3
    assert rec.alpha[0] == pytest.approx(start_depth / goal_depth, rel=1e-5)
    assert np.all(np.isfinite(rec.translation))


def test_desired_pose_from_the_goal_image():
    rec = reconstructor()
    assert rec.desired_depth[0] == pytest.approx(GOAL.d[2], rel=1e-9)
    assert np.allclose(rec.model_in_desired[0], TARGET.points @ GOAL.R.T, atol=1e-9)
    assert reconstructor(model=False).model_in_desired is None


def test_exact_reconstruction_of_R_e_and_alpha():
    rng = np.random.default_rng(4)
    poses = perturbed(rng, rng.uniform(0, 1.5, 200), rng.uniform(0, 0.6, 200))
    poses = Pose(np.concatenate([INITIAL.R[None], GOAL.R[None], poses.R]), np.concatenate([INITIAL.d[None], GOAL.d[None], poses.d]))
    pixels = seen_pixels(poses)
    seen = np.isfinite(pixels[:, :4]).all(axis=(1, 2))
    rec = reconstruct(reconstructor(), pixels)
    assert np.array_equal(rec.valid, seen) and seen.sum() > 80
    R_e, alpha = relative(poses[seen])
    assert np.all(rotation_distance(rec.rotation[seen], R_e) < 1e-4)
    assert np.allclose(rec.alpha[seen], alpha, rtol=1e-5)
    assert np.allclose(rec.alpha_centroid[seen], poses.d[seen] / GOAL.d[2], rtol=1e-5, atol=1e-7)  # alpha y = p / z*
    assert np.isnan(rec.rotation[~seen]).all() and np.all(rec.rule[~seen] == -1)


def test_reconstruction_is_the_same_on_a_batch_and_row_by_row_with_its_own_goal():
    """Worlds with different goals: each row against its own desired view, as the same row alone."""
    rng = np.random.default_rng(17)
    goals = perturbed(rng, rng.uniform(0, 0.3, 5), rng.uniform(0, 0.05, 5))
    rec = hg.HomographyReconstructor(CAMERA, seen_pixels(goals), TARGET.points)
    worlds = np.array([3, 0, 4, 4, 1, 2, 0])
    moves = Pose(so3_exp(random_units(rng, 7) * 0.3), 0.1 * random_units(rng, 7))
    poses = Pose(moves.R @ goals.R[worlds], goals.d[worlds] + moves.d)
    pixels = seen_pixels(poses, rng, 1.0)
    previous = so3_exp(random_units(rng, 7) * 0.2)
    has_previous = np.array([True, False, True, True, False, True, False])
    batch = rec.reconstruct(pixels, worlds, previous, has_previous)
    for row, world in enumerate(worlds):
        single = rec.reconstruct(pixels[row:row + 1], worlds[row:row + 1], previous[row:row + 1], has_previous[row:row + 1])
        for got, expected in zip(batch, single):
            if isinstance(got, hg.Candidates):
                for a, b in zip(got, expected):
                    np.testing.assert_array_equal(a[row:row + 1], b)
            else:
                np.testing.assert_array_equal(got[row:row + 1], expected)
    exact = rec.reconstruct(seen_pixels(poses), worlds)
    R_e = poses.R @ np.swapaxes(goals.R[worlds], -1, -2)
    assert np.all(rotation_distance(exact.rotation, R_e) < 1e-4)


def follow(rec, poses: Pose, rng=None, noise=0.0):
    """Reconstruct views of ``poses`` in order, each with the previous choice (step 3): the reconstructions."""
    previous, has_previous, out = np.eye(3)[None], np.zeros(1, dtype=bool), []
    for row in range(len(poses)):
        r = reconstruct(rec, seen_pixels(poses[row:row + 1], rng, noise), previous, has_previous)
        if r.valid[0]:
            previous, has_previous = r.rotation, np.ones(1, dtype=bool)
        out.append(r)
    return out


def noisy_errors(poses, rng, camera=CAMERA, noise=3.0):
    """(rotation error (deg), relative alpha error) of the chosen decomposition, per frame, in order."""
    found = follow(reconstructor(camera), poses, rng, noise)
    rotation, alpha = (np.concatenate(x) for x in zip(*[(r.rotation, r.alpha) for r in found]))
    R_e, true_alpha = relative(poses)
    return np.degrees(rotation_distance(rotation, R_e)), alpha / true_alpha - 1


def test_reconstruction_error_distribution_with_3px_noise():
    rng = np.random.default_rng(5)
    axis_in_plane = GOAL.R @ np.array([1.0, 0.0, 0.0])
    regimes = {
        "near goal (0.5 deg, 5 mm)": perturbed(rng, np.full(300, 0.01), np.full(300, 0.005)),
        "stage 2, 60 deg about an in-plane axis": stacked(Pose(so3_exp(axis_in_plane * np.radians(60)) @ GOAL.R, GOAL.d), 300),
        "Sec. 4 start (6.7 m)": stacked(INITIAL, 300),
    }
    print()
    for focal_error in (0.0, 0.25):
        camera = CAMERA.with_relative_error(focal=focal_error)
        for label, poses in regimes.items():
            rot, alpha = noisy_errors(poses, rng, camera)
            alpha = np.abs(alpha)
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
    axis = random_units(rng, 1)[0]
    scales = np.geomspace(0.5, 1e-4, 120)
    path = Pose(so3_exp(axis * scales[:, None]) @ GOAL.R, GOAL.d + 0.3 * scales[:, None] * np.array([1.0, -0.5, 0.4]))
    rec = reconstructor()
    exact = Pose(np.concatenate([path.R, GOAL.R[None]]), np.concatenate([path.d, GOAL.d[None]]))
    for pose, r in zip(exact, follow(rec, exact)):
        assert rotation_distance(r.rotation[0], relative(pose)[0]) < 1e-4
    noisy = Pose(np.tile(path.R, (3, 1, 1)), np.tile(path.d, (3, 1)))
    found = follow(rec, noisy, rng, 3.0)
    R_e, _ = relative(noisy)
    errors = np.degrees(rotation_distance(np.concatenate([r.candidates.rotation for r in found]), R_e[:, None]))
    chosen = np.degrees(rotation_distance(np.concatenate([r.rotation for r in found]), R_e))
    better = chosen <= np.nanmin(errors, axis=1) + 1e-9
    other = np.nanmax(errors, axis=1)
    print(
        f"\nnear convergence, 3 px: better candidate chosen in {100 * np.mean(better):.0f}% of frames; "
        f"chosen error median {np.median(chosen):.2f} deg, "
        f"95% {np.percentile(chosen, 95):.2f} deg; "
        f"other candidate median {np.median(other):.2f} deg"
    )
    assert np.mean(better) > 0.8
    assert np.percentile(chosen, 95) < 0.5 * np.percentile(other, 95)


def test_model_test_rejects_the_twin_that_reads_as_converged():
    """With p = p* and R_e about an axis in the feature plane, the homography's other
    decomposition is exactly R = I: a controller following it stops with R_e off.
    Continuity from that twin keeps it; the model test (X1 and X2) picks the truth."""
    R_e = so3_exp(GOAL.R @ np.array([0.6, 0.8, 0.0]) * np.radians(20))
    pixels = seen_pixels(Pose((R_e @ GOAL.R)[None], GOAL.d[None]))
    r = reconstruct(reconstructor(), pixels)
    assert rotation_distance(r.candidates.rotation[0], np.eye(3)).min() < 1e-4
    assert hg.RULES[r.rule[0]] == "model" and rotation_distance(r.rotation[0], R_e) < 1e-4
    assert r.model_gap[0] > 0.5
    stuck = reconstruct(reconstructor(model=False), pixels, np.eye(3)[None], np.ones(1, dtype=bool))
    assert hg.RULES[stuck.rule[0]] == "continuity" and rotation_distance(stuck.rotation[0], np.eye(3)) < 1e-4
    assert stuck.model_gap[0] == 0.0 and np.isnan(stuck.residuals).all()


def test_model_test_rejects_the_twin_near_the_goal_without_noise():
    """R_e of 0.3 deg about an axis in the feature plane at p = p*: the twins' RMS errors differ by less than the
    0.5 px margin, and continuity from the twin I would keep it (the noise-free closed loop stopped there,
    0.14 deg off the goal); the truth's error is float32's residue, so the ratio test decides for it."""
    R_e = so3_exp(GOAL.R @ np.array([0.6, 0.8, 0.0]) * np.radians(0.3))
    pixels = seen_pixels(Pose((R_e @ GOAL.R)[None], GOAL.d[None]))
    r = reconstruct(reconstructor(), pixels, np.eye(3)[None], np.ones(1, dtype=bool))
    assert rotation_distance(r.candidates.rotation[0], np.eye(3)).min() < 1e-6
    assert 0.0 < r.model_gap[0] < 0.5
    assert hg.RULES[r.rule[0]] == "model" and rotation_distance(r.rotation[0], R_e) < 1e-6


def test_reconstruct_falls_back_to_faugeras_where_opencvs_form_is_not_finite(monkeypatch):
    """Forced on ordinary views (every OpenCV decomposition NaN): the same exact R_e and alpha."""
    rng = np.random.default_rng(16)
    poses = perturbed(rng, rng.uniform(0, 1.0, 40), rng.uniform(0, 0.4, 40))
    pixels = seen_pixels(poses)
    expected = reconstruct(reconstructor(), pixels)
    decompose = cv2.decomposeHomographyMat

    def not_finite(matrix, K):
        count, rotations, translations, normals = decompose(matrix, K)
        return count, tuple(np.full_like(r, np.nan) for r in rotations), translations, normals

    monkeypatch.setattr(hg.cv2, "decomposeHomographyMat", not_finite)
    got = reconstruct(reconstructor(), pixels)
    assert np.array_equal(got.valid, expected.valid) and got.valid.sum() > 20
    R_e, alpha = relative(poses[got.valid])
    assert np.all(rotation_distance(got.rotation[got.valid], R_e) < 1e-4)
    assert np.allclose(got.alpha[got.valid], alpha, rtol=1e-5)
    assert np.array_equal(got.rule, expected.rule)


def test_degenerate_views_give_no_reconstruction():
    rec = reconstructor()
    pixels = np.repeat(seen_pixels(stacked(GOAL, 1)), 3, axis=0)
    pixels[1, 1] = np.nan
    pixels[2, :4] = [[100, 100], [200, 100], [300, 100], [400, 100]]  # collinear: no homography
    r = reconstruct(rec, pixels)
    assert r.valid.tolist() == [True, False, False]
    assert np.isnan(r.alpha[1:]).all() and np.isnan(r.homography[1:]).all()
    with pytest.raises(ValueError, match="upper face"):
        hg.HomographyReconstructor(CAMERA, pixels[1:2])
    with pytest.raises(ValueError, match="8 points"):
        hg.HomographyReconstructor(CAMERA, pixels[0])
    with pytest.raises(ValueError, match="current view"):
        reconstruct(rec, np.zeros((1, 3, 2)))
