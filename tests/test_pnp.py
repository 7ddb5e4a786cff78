"""The compiled PnP (vsim/vision/_pnp_kernels.py) against OpenCV, finite differences and the truth."""
import cv2
import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math.se3 import Pose
from vsim.targets import PointCloud, PolyhedronFace, TruncatedPyramid
from vsim.vision import _pnp_kernels as kernels
from vsim.vision.pnp import estimate_pose, is_coplanar

SQUARE = np.array([[-0.1, -0.1, 0.0], [0.1, -0.1, 0.0], [0.1, 0.1, 0.0], [-0.1, 0.1, 0.0]])


def rotation(rng, scale):
    matrix, _ = cv2.Rodrigues(rng.normal(size=3) * scale)
    return matrix


def planar_cases(count, noise, seed=0, points=SQUARE):
    """(model, normalized image points, true R, true t): a plane in any orientation, off the model origin,
    seen from in front; ``noise`` in normalized units."""
    rng = np.random.default_rng(seed)
    while count:
        R = rotation(rng, 0.6)
        t = np.array([rng.normal() * 0.1, rng.normal() * 0.1, 0.5 + rng.random()])
        model = points @ rotation(rng, 2.0).T + rng.normal(size=3) * 0.05
        in_camera = model @ R.T + t
        if np.any(in_camera[:, 2] < 0.2):
            continue
        image = in_camera[:, :2] / in_camera[:, 2:] + rng.normal(size=(len(model), 2)) * noise
        count -= 1
        yield np.ascontiguousarray(model), np.ascontiguousarray(image), R, t


def perturbed(R, t, k, amount):
    """(exp([w]x) R, t + dt) for the step ``amount`` along parameter k of (dt, w): the refinement's own update."""
    delta = np.zeros(6)
    delta[k] = amount
    moved = np.empty((3, 3))
    kernels.rotate_by(delta[3:], R, moved)
    return moved, t + delta[:3]


def cost(model, image, R, t):
    in_camera = model @ R.T + t
    return float(((in_camera[:, :2] / in_camera[:, 2:] - image) ** 2).sum())


def test_ippe_is_exact_on_exact_data_and_matches_opencv():
    for model, image, R, t in planar_cases(100, 0.0):
        R_found, t_found = np.eye(3), np.zeros(3)
        rms = kernels.ippe_pose(model, image, R_found, t_found)
        assert rms < 1e-12
        assert np.allclose(R_found, R, atol=1e-9) and np.allclose(t_found, t, atol=1e-9)
        assert np.allclose(R_found.T @ R_found, np.eye(3), atol=1e-12) and np.linalg.det(R_found) > 0
        ok, rvec, tvec = cv2.solvePnP(model, image, np.eye(3), None, flags=cv2.SOLVEPNP_IPPE)
        assert np.allclose(cv2.Rodrigues(rvec)[0], R_found, atol=1e-8)


def test_ippe_on_noisy_data_gives_opencvs_solution():
    """Same homography and the same two-fold choice: OpenCV's IPPE solution to rounding, where it is in front."""
    compared = 0
    for model, image, _, _ in planar_cases(100, 0.003, seed=1):
        R_found, t_found = np.eye(3), np.zeros(3)
        if kernels.ippe_pose(model, image, R_found, t_found) == np.inf:
            continue  # neither solution in front: estimate_pose falls back to SQPnP
        ok, rvec, tvec = cv2.solvePnP(model, image, np.eye(3), None, flags=cv2.SOLVEPNP_IPPE)
        assert np.allclose(cv2.Rodrigues(rvec)[0], R_found, atol=1e-8)
        assert np.allclose(tvec.ravel(), t_found, atol=1e-8)
        compared += 1
    assert compared > 90


def test_residual_jacobian_equals_finite_differences():
    model, image, R, t = next(planar_cases(1, 0.003, seed=2, points=TruncatedPyramid().points))
    jacobian = np.empty((2 * len(model), 6))
    kernels.residual_jacobian(model, R, t, jacobian)
    residual = np.empty((2 * len(model), 1))
    step = 1e-6
    for k in range(6):
        columns = []
        for sign in (1.0, -1.0):
            kernels.residuals(model, image, *perturbed(R, t, k, sign * step), residual)
            columns.append(residual[:, 0].copy())
        assert np.allclose((columns[0] - columns[1]) / (2 * step), jacobian[:, k], atol=1e-7)


def test_rotate_by_is_the_exponential_map():
    rng = np.random.default_rng(3)
    for scale in (1e-10, 1e-3, 1.0, 3.0):
        w = rng.normal(size=3) * scale
        R = rotation(rng, 1.0)
        out = np.empty((3, 3))
        kernels.rotate_by(w, R, out)
        assert np.allclose(out, cv2.Rodrigues(w)[0] @ R, atol=1e-14)


def test_damped_step_solves_the_damped_normal_equations():
    rng = np.random.default_rng(4)
    jacobian = rng.normal(size=(16, 6))
    normal, gradient = jacobian.T @ jacobian, rng.normal(size=6)
    for damping in (0.0, 1e-3, 10.0):
        step = np.empty(6)
        assert kernels.damped_step(normal, gradient, damping, step)
        expected = np.linalg.solve(normal + damping * np.diag(np.diag(normal)), -gradient)
        assert np.allclose(step, expected, rtol=1e-10)
    rank_deficient = jacobian[:, :5] @ rng.normal(size=(5, 6))
    assert not kernels.damped_step(rank_deficient.T @ rank_deficient, gradient, 0.0, np.empty(6))


@pytest.mark.parametrize("points", [SQUARE, TruncatedPyramid().points, PointCloud().points], ids=["square", "pyramid", "cloud"])
def test_refinement_reaches_the_minimum_opencv_approaches(points):
    """From OpenCV's own start, the refinement ends no higher than SOLVEPNP_ITERATIVE and where the
    gradient of the cost (central differences on the manifold) vanishes."""
    flags = cv2.SOLVEPNP_IPPE if is_coplanar(points) else cv2.SOLVEPNP_SQPNP
    checked = 0
    for model, image, _, _ in planar_cases(60, 0.003, seed=5, points=points):
        ok, rvec, tvec = cv2.solvePnP(model, image, np.eye(3), None, flags=flags)
        R, t = cv2.Rodrigues(rvec)[0], tvec.ravel().copy()
        if not np.all(model @ R[2] + t[2] > 0):
            continue
        ok, rvec_cv, tvec_cv = cv2.solvePnP(
            model, image, np.eye(3), None, rvec.copy(), tvec.copy(), useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE
        )
        rms = kernels.refine_pose(model, image, R, t)
        refined_cost = cost(model, image, R, t)
        assert rms == pytest.approx(np.sqrt(refined_cost / (2 * len(model))), rel=1e-12)
        assert refined_cost <= cost(model, image, cv2.Rodrigues(rvec_cv)[0], tvec_cv.ravel()) * (1 + 1e-9)
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
        step = 1e-6
        for k in range(6):
            costs = [cost(model, image, *perturbed(R, t, k, sign * step)) for sign in (1.0, -1.0)]
            assert abs(costs[0] - costs[1]) / (2 * step) < 1e-9  # at OpenCV's own end: 1.1e-9 to 2.4e-8
        checked += 1
    assert checked > 50


def test_coplanarity_rule_on_the_targets():
    assert is_coplanar(PolyhedronFace().points) and is_coplanar(TruncatedPyramid().points[:4])
    assert not is_coplanar(TruncatedPyramid().points) and not is_coplanar(PointCloud().points)
    assert not is_coplanar(np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]]))  # collinear
    lifted = PolyhedronFace().points.copy()
    lifted[0, 2] += 1e-3
    assert not is_coplanar(lifted)


def test_estimate_pose_falls_back_to_sqpnp_where_ippe_has_nothing_in_front():
    """A plane seen nearly edge-on with noise: IPPE's solutions put a point behind the camera (OpenCV's
    too), SQPnP's refined pose is returned instead, in front and close to the truth."""
    camera = Camera(640, 480, 500.0, 500.0, 320.0, 240.0)
    for model, image, R, t in planar_cases(300, 0.003, seed=0):
        if kernels.ippe_pose(model, image, np.eye(3), np.zeros(3)) < np.inf:
            continue
        pixels = image * 500.0 + (320.0, 240.0)
        estimate = estimate_pose(pixels, np.ones(len(model), bool), model, camera)
        assert estimate is not None
        assert np.all(model @ estimate.R[2] + estimate.d[2] > 0)
        assert max(Pose(R, t).distance_to(estimate)) < 0.2
        return
    pytest.fail("no edge-on case in the sample")
