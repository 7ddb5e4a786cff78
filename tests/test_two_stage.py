"""Paper 002's two-stage law (15)-(17), M (24), and the controller two_stage_homography.

The closed-loop checks integrate the kinematics H <- exp(-dt xi^) H (vsim's camera
twist convention) with AnalyticSensor measurements at 10 frames/s held between
frames, from the paper's Sec. 4 initial condition.
"""
from dataclasses import dataclass

import numpy as np
import pytest

from vsim.camera import Camera
from vsim.controllers.base import ControllerError, Estimate, available_controllers
from vsim.controllers.two_stage_homography import INFO_KEYS, TwoStageHomography
from vsim.math import two_stage as ts
from vsim.math.se3 import Pose, hat, rotation_angle, se3_exp, so3_exp, so3_log
from vsim.measurement import Measurement
from vsim.sensing.analytic import AnalyticSensor, view_features
from vsim.targets import MarkedSphere, TruncatedPyramid


def paper_camera() -> Camera:
    c = ts.PAPER_SEC4_CAMERA
    return Camera.from_focal_mm(c["width"], c["height"], c["focal_mm"], c["pixel_mm"], c["principal"])


def random_unit(rng, n=None):
    v = rng.normal(size=(3,) if n is None else (n, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# --- M (24) ---------------------------------------------------------------------------


def test_attitude_weight_matrix_eigenstructure():
    rng = np.random.default_rng(0)
    eigenvalues = (0.8, 0.78, 0.75)
    for y_star in [np.array([0.05, 0.06, 1.0]), *rng.normal(size=(20, 3))]:
        M = ts.attitude_weight_matrix(y_star, eigenvalues)
        U = ts.eigenbasis(y_star)
        n1 = y_star / np.linalg.norm(y_star)
        assert np.allclose(U.T @ U, np.eye(3), atol=1e-12)
        assert np.allclose(U[:, 0], n1)
        e1 = np.array([1.0, 0.0, 0.0])
        assert np.allclose(U[:, 1], hat(n1) @ e1 / np.linalg.norm(hat(n1) @ e1))
        assert np.allclose(U[:, 2], hat(n1) @ hat(n1) @ e1 / np.linalg.norm(hat(n1) @ hat(n1) @ e1))
        assert np.allclose(M, M.T)
        assert np.allclose(M @ y_star, 0.8 * y_star)  # y* is the lambda1 eigenvector
        values, vectors = np.linalg.eigh(M)
        assert np.allclose(values, [0.75, 0.78, 0.8])
        assert abs(abs(vectors[:, 2] @ n1) - 1.0) < 1e-10


def test_attitude_weight_matrix_when_y_star_is_along_e1():
    M = ts.attitude_weight_matrix(np.array([2.0, 0.0, 0.0]))
    assert np.allclose(M @ [1.0, 0.0, 0.0], [0.8, 0.0, 0.0])
    assert np.allclose(np.linalg.eigvalsh(M), [0.75, 0.78, 0.8])


def test_attitude_weight_matrix_rejects_unordered_eigenvalues():
    with pytest.raises(ValueError):
        ts.attitude_weight_matrix(np.array([0.0, 0.0, 1.0]), (0.7, 0.8, 0.75))


# --- the rotation law (16b) on SO(3) ----------------------------------------------------


def test_rotation_feedback_is_vee_of_the_skew_matrix():
    rng = np.random.default_rng(1)
    M = ts.attitude_weight_matrix(rng.normal(size=3))
    for w in random_unit(rng, 10) * 2.5:
        R_e = so3_exp(w)
        skew = R_e @ M - M @ R_e.T
        assert np.allclose(hat(ts.rotation_feedback(R_e, M, 0.3)), 0.3 * skew)


def test_lemma7_lyapunov_rate_matches_finite_difference():
    """dV/dt = -k/2 V (4 - V) n^T P n along dR_e/dt = -S(w) R_e (3b) with w from (20)."""
    rng = np.random.default_rng(2)
    M = ts.attitude_weight_matrix(np.array([0.05, 0.06, 1.0]))
    k, h = 0.7, 1e-6
    for w0 in random_unit(rng, 20) * rng.uniform(0.05, 3.0, size=(20, 1)):
        R_e = so3_exp(w0)
        w = ts.rotation_feedback(R_e, M, k)
        forward = ts.rotation_lyapunov(so3_exp(-h * w) @ R_e)
        backward = ts.rotation_lyapunov(so3_exp(h * w) @ R_e)
        numeric = (forward - backward) / (2 * h)
        assert numeric == pytest.approx(ts.rotation_lyapunov_rate(R_e, M, k), rel=1e-6, abs=1e-9)
        assert numeric < 0.0


def integrate_rotation(R_e, M, gain, dt, steps):
    values = [ts.rotation_lyapunov(R_e)]
    for _ in range(steps):
        R_e = so3_exp(-dt * ts.rotation_feedback(R_e, M, gain)) @ R_e
        values.append(ts.rotation_lyapunov(R_e))
    return R_e, np.array(values)


def test_rotation_law_converges_from_any_angle_below_pi():
    rng = np.random.default_rng(3)
    M = ts.attitude_weight_matrix(np.array([0.05, 0.06, 1.0]))  # the paper's eigenvalues
    angles = [0.1, 1.0, 2.0, 2.8, 3.0, np.pi - 0.05]
    for angle, axis in zip(angles, random_unit(rng, len(angles))):
        R_end, V = integrate_rotation(so3_exp(axis * angle), M, 1.0, 0.05, 600)
        assert np.all(np.diff(V) < 1e-12), f"V = tr(I - R_e) increased from {angle:.2f} rad"
        assert V[0] == pytest.approx(2 * (1 - np.cos(angle)))
        assert rotation_angle(R_end) < 1e-4


def test_rotation_axis_tends_to_the_lambda1_eigenvector():
    """Lemma 7: n(t) -> sign(n(0)^T n1) n1. With the paper's close eigenvalues (0.8, 0.78,
    0.75) the axis moves at rate ~k (lambda1 - lambda3) and barely turns before R_e
    converges; well separated eigenvalues show the attractor."""
    rng = np.random.default_rng(6)
    y_star = np.array([0.05, 0.06, 1.0])
    n1 = y_star / np.linalg.norm(y_star)
    M = ts.attitude_weight_matrix(y_star, (1.0, 0.3, 0.1))
    for angle, axis in zip([0.5, 2.0, 3.0], random_unit(rng, 3)):
        R_mid, _ = integrate_rotation(so3_exp(axis * angle), M, 1.0, 0.05, 300)
        w = so3_log(R_mid)
        assert 1e-6 < np.linalg.norm(w) < angle
        assert (w / np.linalg.norm(w)) @ (np.sign(axis @ n1) * n1) > 0.999


# --- the position error system (19) and the (19b) fix --------------------------------


def kinematic_rates(p, twist):
    """Eq. (1a): dp/dt = -v - w x p, vsim's dH/dt = -xi^ H."""
    return -twist[:3] - np.cross(twist[3:], p)


def test_stage_one_closed_loop_is_eq22():
    rng = np.random.default_rng(4)
    p_star = np.array([0.05, 0.06, 1.0])
    z_star = p_star[2]
    k1, k3 = 0.5, 0.1
    for p in rng.normal(size=(10, 3)) + [0, 0, 4]:
        alpha_y, y_star = p / z_star, p_star / z_star  # alpha y = p / z*, y* = p* / z*
        twist = ts.stage_one_twist(alpha_y, y_star, k1, k3)
        expected = -k1 / z_star * (p - p_star) - k3 / z_star**2 * hat(p) @ hat(p) @ p_star
        assert np.allclose(kinematic_rates(p, twist), expected)
        assert ts.image_error(alpha_y, y_star) == pytest.approx(np.linalg.norm(p - p_star) / z_star)


def test_stage_two_position_loop_needs_the_estimate_error_in_19b():
    """z* dp_e/dt = -k2 p_e + z~* S(w) p (with z~* = z^* - z*, not z^* as printed), and
    V2 = z*/2 |p_e|^2 + z*^2/(2 kz) z~*^2 decreases as -k2 |p_e|^2 under (17b)."""
    rng = np.random.default_rng(5)
    p_star = np.array([0.05, 0.06, 1.0])
    z_star, k2, k4, kz = 1.0, 1.0, 0.1, 1.0
    y_star = p_star / z_star
    M = ts.attitude_weight_matrix(y_star)
    h = 1e-6
    for _ in range(10):
        p = p_star + 0.3 * rng.normal(size=3)
        R_e = so3_exp(random_unit(rng) * rng.uniform(0.2, 2.5))
        z_hat = rng.uniform(0.5, 2.0)
        twist = ts.stage_two_twist(p / z_star, y_star, R_e, M, z_hat, k2, k4)
        w = twist[3:]
        p_e_rate = kinematic_rates(p, twist)
        fixed = -k2 * (p - p_star) + (z_hat - z_star) * np.cross(w, p)
        printed = -k2 * (p - p_star) + z_hat * np.cross(w, p)
        assert np.allclose(z_star * p_e_rate, fixed)
        assert not np.allclose(z_star * p_e_rate, printed, atol=1e-3)
        z_rate = ts.depth_estimate_rate(p / z_star, y_star, w, kz)

        def V2(step):
            p_next = p + step * p_e_rate
            return ts.position_lyapunov(p_next - p_star, z_hat + step * z_rate - z_star, z_star, kz)

        numeric = (V2(h) - V2(-h)) / (2 * h)
        assert numeric == pytest.approx(-k2 * np.sum((p - p_star) ** 2), rel=1e-5, abs=1e-10)


# --- the switching rule and the depth estimate -------------------------------------------


def test_switching_is_one_way_and_z_estimate_integrates_only_in_stage_two():
    y_star = np.array([0.05, 0.06, 1.0])
    law = ts.TwoStageLaw(y_star, ts.TwoStageGains(gamma=0.1), z_star_initial=1.5)
    R_e = so3_exp([0.0, 0.5, 0.0])
    far = y_star + [0.5, 0.0, 0.0]
    out = law.update(far, R_e, 0.1)
    assert out.stage == 1 and law.z_star_estimate == 1.5
    assert np.allclose(out.twist, ts.stage_one_twist(far, y_star, 0.5, 0.1))
    near = y_star + [0.05, 0.0, 0.0]
    out = law.update(near, R_e, 0.1)
    assert out.stage == 2
    expected = ts.stage_two_twist(near, y_star, R_e, law.M, 1.5, 1.0, 0.1)
    assert np.allclose(out.twist, expected)
    rate = ts.depth_estimate_rate(near, y_star, expected[3:], 1.0)
    out = law.update(far, R_e, 0.2)  # far again: no switching back (Remark 6)
    assert out.stage == 2
    assert law.z_star_estimate == pytest.approx(1.5 + 0.2 * rate)  # forward Euler of (17b)
    law.reset()
    assert law.stage == 1 and law.z_star_estimate == 1.5


# --- Sec. 4 poses ---------------------------------------------------------------------------


def test_paper_sec4_poses():
    initial, goal = ts.paper_sec4_poses()
    p_e = initial.d - goal.d
    theta_e = np.degrees(rotation_angle(ts.rotation_error(initial, goal)))
    camera_at_goal = -goal.R.T @ goal.d
    print(f"\nSec. 4: p_e(t0) = {np.round(p_e, 2)} m, theta_e(t0) = {theta_e:.1f} deg, "
          f"^I p* = {np.round(camera_at_goal, 2)}")
    assert np.allclose(p_e, [-2.59, -1.86, 5.73], atol=0.15)
    assert theta_e == pytest.approx(159.0, abs=1.0)
    assert np.allclose(camera_at_goal, [-0.29, 0.23, -0.93], atol=0.03)
    assert np.allclose(-initial.R.T @ initial.d, [-4.5, 4.5, -3.8])
    assert ts.feature_plane_height(initial) == pytest.approx(3.8)


# --- the controller ------------------------------------------------------------------------


def make_controller(focal_error=0.0, gains=None):
    camera = paper_camera()
    target = TruncatedPyramid(**ts.PAPER_SEC4_TARGET)
    _, goal_pose = ts.paper_sec4_poses()
    goal = AnalyticSensor(camera, target).measure(goal_pose)
    estimate = Estimate(camera.with_relative_error(focal=focal_error), target)
    merged = {k: v for k, v in ts.PAPER_SEC4_GAINS.items()}
    merged.update(gains or {})
    return TwoStageHomography(goal, estimate, merged), camera, target


def test_controller_rejects_bad_setups():
    camera = paper_camera()
    target = TruncatedPyramid()
    _, goal_pose = ts.paper_sec4_poses()
    goal = AnalyticSensor(camera, target).measure(goal_pose)
    assert available_controllers()["two_stage_homography"] is TwoStageHomography
    with pytest.raises(ControllerError, match="does not fit target"):
        TwoStageHomography(goal, Estimate(camera, MarkedSphere()), {})
    with pytest.raises(ControllerError, match="controller.gains.k2"):
        TwoStageHomography(goal, Estimate(camera, target), {"k2": -1.0})
    with pytest.raises(ControllerError, match="lambda1"):
        TwoStageHomography(goal, Estimate(camera, target), {"lambda2": 0.9})
    hidden = Measurement(0.0, np.where(np.arange(8)[:, None] == 0, np.nan, goal.pixels), goal.visible)
    with pytest.raises(ControllerError, match="upper-face"):
        TwoStageHomography(hidden, Estimate(camera, target), {})


def test_controller_step_holds_frames_and_reports_invalid_views():
    controller, camera, target = make_controller()
    initial, _ = ts.paper_sec4_poses()
    sensor = AnalyticSensor(camera, target)
    first = controller.step(sensor.measure(initial, 0.0), np.zeros(6))
    assert first.kind == "twist" and first.value.shape == (6,)
    assert set(first.info) == set(INFO_KEYS)
    assert all(type(v) is float for v in first.info.values())
    assert first.info["valid"] == 1.0 and first.info["stage"] == 1.0
    assert controller.step(sensor.measure(initial, 0.0), np.zeros(6)) is first  # same frame, held
    pixels = sensor.measure(initial, 0.1).pixels.copy()
    pixels[2] = np.nan
    blind = controller.step(Measurement(0.1, pixels, np.isfinite(pixels[:, 0])), np.zeros(6))
    assert blind.info["valid"] == 0.0 and np.all(blind.value == 0.0)
    assert set(blind.info) == set(INFO_KEYS)
    controller.reset()
    again = controller.step(sensor.measure(initial, 5.0), np.zeros(6))
    assert np.allclose(again.value, first.value)


@dataclass
class Run:
    final: Pose
    goal: Pose
    switch_time: float
    min_depth: float
    min_height: float
    upper_always_in_image: bool
    last_time_some_point_out: float  # -1 when all 8 stayed in the image
    last_errors: np.ndarray  # (k, 2): position (m), angle (deg) over the last 20 s


def simulate_sec4(focal_error=0.0, noise_px=0.0, seed=0, duration=100.0, dt=0.05, frame_period=0.1):
    controller, camera, target = make_controller(focal_error)
    sensor = AnalyticSensor(camera, target)
    rng = np.random.default_rng(seed)
    pose, goal = ts.paper_sec4_poses()
    steps_per_frame = int(round(frame_period / dt))
    switch_time, depths, heights, upper_in, last = None, [], [], [], []
    last_out = -1.0
    for k in range(int(round(duration / dt))):
        t = k * dt
        if k % steps_per_frame == 0:
            m = sensor.measure(pose, t)
            noisy = m.pixels + noise_px * rng.normal(size=m.pixels.shape)
            measurement = Measurement(t, noisy, m.visible)
        command = controller.step(measurement, np.zeros(6))
        if switch_time is None and command.info["stage"] == 2.0:
            switch_time = t
        view = view_features(camera, target, pose)
        in_image = view.in_front & view.in_image
        depths.append(pose.d[2])
        heights.append(ts.feature_plane_height(pose))
        upper_in.append(in_image[:4].all())
        if not in_image.all():
            last_out = t
        if t >= duration - 20.0:
            distance, angle = pose.distance_to(goal)
            last.append((distance, np.degrees(angle)))
        pose = se3_exp(-dt * command.value) @ pose  # dH/dt = -xi^ H
    return Run(pose, goal, switch_time, min(depths), min(heights), all(upper_in), last_out, np.array(last))


def report(label, run):
    distance, angle = run.final.distance_to(run.goal)
    last_mm, last_deg = 1000 * run.last_errors[:, 0].mean(), run.last_errors[:, 1].mean()
    out = run.last_time_some_point_out
    eight = "always" if out < 0 else f"yes from the step after t = {out:.2f} s"
    print(
        f"\n{label}: final |p_e| = {1000 * distance:.3f} mm, theta_e = {np.degrees(angle):.4f} deg; "
        f"last 20 s mean {last_mm:.1f} mm / {last_deg:.2f} deg; "
        f"switch at t = {run.switch_time:.1f} s; min depth z = {run.min_depth:.3f} m; "
        f"min height above the feature plane = {run.min_height:.3f} m; upper 4 always in image: "
        f"{run.upper_always_in_image}; all 8 in image: {eight}"
    )
    return distance, np.degrees(angle)


def test_sec4_converges_noise_free_with_exact_intrinsics():
    run = simulate_sec4()
    distance, angle = report("Sec. 4, exact K, no noise", run)
    assert distance < 1e-3 and angle < 0.1
    assert run.min_depth > 0.5 and run.min_height > 0.3
    assert run.upper_always_in_image
    assert 5.0 < run.switch_time < 15.0


def test_sec4_converges_with_25_percent_focal_error_and_3px_noise():
    run = simulate_sec4(focal_error=0.25, noise_px=3.0, seed=0)
    distance, angle = report("Sec. 4, K 25% wrong, 3 px noise", run)
    assert run.last_errors[:, 0].mean() < 0.02 and run.last_errors[:, 1].mean() < 5.0
    assert distance < 0.04 and angle < 6.0
    assert run.min_depth > 0.5 and run.min_height > 0.3
    assert run.upper_always_in_image


@pytest.mark.parametrize("start_depth", [2.0, 0.7])
def test_pure_translation_along_the_axis_converges(start_depth):
    """Goal and start fronto-parallel on the optical axis: stage 1 is v = k1 (alpha y - y*)
    along the axis (R_e = I, w = 0), stage 2 the same with k2. The homography decomposition
    used to return NaN on this path, and the controller stopped after one frame."""
    camera = paper_camera()
    target = TruncatedPyramid(**ts.PAPER_SEC4_TARGET)
    sensor = AnalyticSensor(camera, target)
    goal_pose = Pose(np.eye(3), [0.0, 0.0, 1.0])
    controller = TwoStageHomography(sensor.measure(goal_pose), Estimate(camera, target), ts.PAPER_SEC4_GAINS)
    pose, dt = Pose(np.eye(3), [0.0, 0.0, start_depth]), 0.05
    for k in range(200):
        command = controller.step(sensor.measure(pose, k * dt), np.zeros(6))
        assert command.info["valid"] == 1.0
        pose = se3_exp(-dt * command.value) @ pose  # dH/dt = -xi^ H
    distance, angle = pose.distance_to(goal_pose)
    assert command.info["stage"] == 2.0
    assert distance < 1e-3 and angle < 1e-3
