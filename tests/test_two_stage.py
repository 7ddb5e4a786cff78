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
from vsim.controllers.two_stage_homography import INFO_KEYS, RULE_CODES, TwoStageHomography
from vsim.math import two_stage as ts
from vsim.math.se3 import Pose, hat, rotation_angle, se3_exp, so3_exp, so3_log
from vsim.measurement import Measurement
from vsim.sensing.analytic import AnalyticSensor, view_features
from vsim.targets import MarkedSphere, TruncatedPyramid

Y_STAR = np.array([0.05, 0.06, 1.0])


def paper_camera() -> Camera:
    c = ts.PAPER_SEC4_CAMERA
    return Camera.from_focal_mm(c["width"], c["height"], c["focal_mm"], c["pixel_mm"], c["principal"])


def random_units(rng, count):
    v = rng.normal(size=(count, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_cross_is_numpys():
    rng = np.random.default_rng(9)
    a, b = rng.normal(size=(7, 3)), rng.normal(size=(5, 1, 3))
    assert np.allclose(ts.cross(a, b), np.cross(a, b), rtol=1e-15, atol=1e-15)
    assert np.array_equal(ts.cross([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]), [0.0, 0.0, 1.0])


# --- M (24) ---------------------------------------------------------------------------


def test_attitude_weight_matrix_eigenstructure():
    rng = np.random.default_rng(0)
    y_star = np.vstack([Y_STAR, rng.normal(size=(20, 3))])
    M = ts.attitude_weight_matrix(y_star, (0.8, 0.78, 0.75))
    U = ts.eigenbasis(y_star)
    n1 = y_star / np.linalg.norm(y_star, axis=1, keepdims=True)
    e1 = np.array([1.0, 0.0, 0.0])
    S_e1, S2_e1 = hat(n1) @ e1, hat(n1) @ hat(n1) @ e1
    assert np.allclose(np.swapaxes(U, 1, 2) @ U, np.eye(3), atol=1e-12)
    assert np.allclose(U[:, :, 0], n1)
    assert np.allclose(U[:, :, 1], S_e1 / np.linalg.norm(S_e1, axis=1, keepdims=True))
    assert np.allclose(U[:, :, 2], S2_e1 / np.linalg.norm(S2_e1, axis=1, keepdims=True))
    assert np.allclose(M, np.swapaxes(M, 1, 2))
    assert np.allclose(np.einsum("nij,nj->ni", M, y_star), 0.8 * y_star)  # y* is the lambda1 eigenvector
    values, vectors = np.linalg.eigh(M)
    assert np.allclose(values, [0.75, 0.78, 0.8])
    assert np.allclose(np.abs(np.einsum("ni,ni->n", vectors[:, :, 2], n1)), 1.0, atol=1e-10)


def test_attitude_weight_matrix_when_y_star_is_along_e1():
    M = ts.attitude_weight_matrix(np.array([2.0, 0.0, 0.0]))
    assert np.allclose(M @ [1.0, 0.0, 0.0], [0.8, 0.0, 0.0])
    assert np.allclose(np.linalg.eigvalsh(M), [0.75, 0.78, 0.8])


def test_attitude_weight_matrix_rejects_unordered_eigenvalues():
    with pytest.raises(ValueError):
        ts.attitude_weight_matrix(np.array([0.0, 0.0, 1.0]), (0.7, 0.8, 0.75))


# --- the rotation law (16b) on SO(3) ----------------------------------------------------


def test_lemma7_lyapunov_rate_matches_finite_difference():
    """dV/dt = -k/2 V (4 - V) n^T P n along dR_e/dt = -S(w) R_e (3b) with w from (20)."""
    rng = np.random.default_rng(2)
    M = ts.attitude_weight_matrix(Y_STAR)
    k, h = 0.7, 1e-6
    R_e = so3_exp(random_units(rng, 20) * rng.uniform(0.05, 3.0, size=(20, 1)))
    w = ts.rotation_feedback(R_e, M, k)
    forward = ts.rotation_lyapunov(so3_exp(-h * w) @ R_e)
    backward = ts.rotation_lyapunov(so3_exp(h * w) @ R_e)
    numeric = (forward - backward) / (2 * h)
    assert np.allclose(numeric, ts.rotation_lyapunov_rate(R_e, M, k), rtol=1e-6, atol=1e-9)
    assert np.all(numeric < 0.0)
    assert ts.rotation_lyapunov_rate(np.eye(3), M, k) == 0.0


@pytest.mark.parametrize("eigenvalues", [(1.0, 0.3, 0.1), (2.0, 1.0, 0.01)])
def test_lemma7_rate_for_anisotropic_weights_and_angles_near_pi(eigenvalues):
    """Lemma 7's rate as above, for weights far from the paper's nearly isotropic (0.8, 0.78, 0.75), random y*, and
    attitude errors up to pi - 1e-6 (the test above: the paper's M, one y*, angles up to 3.0)."""
    rng = np.random.default_rng(5)
    y_star = rng.normal(size=(60, 3)) + [0.0, 0.0, 2.0]
    M = ts.attitude_weight_matrix(y_star, eigenvalues)
    angles = np.concatenate([rng.uniform(0.0, np.pi, 40), np.pi - np.logspace(-6, -1, 20)])
    R_e = so3_exp(random_units(rng, 60) * angles[:, None])
    k, h = 0.7, 1e-7
    w = ts.rotation_feedback(R_e, M, k)
    numeric = (ts.rotation_lyapunov(so3_exp(-h * w) @ R_e) - ts.rotation_lyapunov(so3_exp(h * w) @ R_e)) / (2 * h)
    assert np.allclose(numeric, ts.rotation_lyapunov_rate(R_e, M, k), rtol=1e-5, atol=1e-8)


def integrate_rotation(R_e, M, gain, dt, steps):
    """R_e (n, 3, 3) under (20) for ``steps`` Euler steps on SO(3); the end and V (steps + 1, n)."""
    values = [ts.rotation_lyapunov(R_e)]
    for _ in range(steps):
        R_e = so3_exp(-dt * ts.rotation_feedback(R_e, M, gain)) @ R_e
        values.append(ts.rotation_lyapunov(R_e))
    return R_e, np.array(values)


def test_rotation_law_converges_from_any_angle_below_pi():
    rng = np.random.default_rng(3)
    M = ts.attitude_weight_matrix(Y_STAR)  # the paper's eigenvalues
    angles = np.array([0.1, 1.0, 2.0, 2.8, 3.0, np.pi - 0.05])
    R_end, V = integrate_rotation(so3_exp(random_units(rng, len(angles)) * angles[:, None]), M, 1.0, 0.05, 600)
    assert np.all(np.diff(V, axis=0) < 1e-12), "V = tr(I - R_e) increased"
    assert np.allclose(V[0], 2 * (1 - np.cos(angles)))
    assert np.all(rotation_angle(R_end) < 1e-4)


def test_rotation_axis_tends_to_the_lambda1_eigenvector():
    """Lemma 7: n(t) -> sign(n(0)^T n1) n1. With the paper's close eigenvalues (0.8, 0.78,
    0.75) the axis moves at rate ~k (lambda1 - lambda3) and barely turns before R_e
    converges; well separated eigenvalues show the attractor."""
    rng = np.random.default_rng(6)
    n1 = Y_STAR / np.linalg.norm(Y_STAR)
    M = ts.attitude_weight_matrix(Y_STAR, (1.0, 0.3, 0.1))
    angles, axes = np.array([0.5, 2.0, 3.0]), random_units(rng, 3)
    R_mid, _ = integrate_rotation(so3_exp(axes * angles[:, None]), M, 1.0, 0.05, 300)
    w = so3_log(R_mid)
    norm = np.linalg.norm(w, axis=1)
    assert np.all((1e-6 < norm) & (norm < angles))
    assert np.all((w / norm[:, None]) @ n1 * np.sign(axes @ n1) > 0.999)


# --- the position error system (19) and the (19b) fix --------------------------------


def kinematic_rates(p, twist):
    """Eq. (1a): dp/dt = -v - w x p, vsim's dH/dt = -xi^ H."""
    return -twist[..., :3] - np.cross(twist[..., 3:], p)


def test_stage_one_closed_loop_is_eq22():
    rng = np.random.default_rng(4)
    p_star = Y_STAR
    z_star = p_star[2]
    k1, k3 = 0.5, 0.1
    p = rng.normal(size=(10, 3)) + [0, 0, 4]
    alpha_y, y_star = p / z_star, p_star / z_star  # alpha y = p / z*, y* = p* / z*
    twist = ts.stage_one_twist(alpha_y, y_star, k1, k3)
    expected = -k1 / z_star * (p - p_star) - k3 / z_star**2 * np.einsum("nij,njk,k->ni", hat(p), hat(p), p_star)
    assert np.allclose(kinematic_rates(p, twist), expected)
    assert np.allclose(ts.image_error(alpha_y, y_star), np.linalg.norm(p - p_star, axis=1) / z_star)


def test_stage_two_position_loop_needs_the_estimate_error_in_19b():
    """z* dp_e/dt = -k2 p_e + z~* S(w) p (with z~* = z^* - z*, not z^* as printed), and
    V2 = z*/2 |p_e|^2 + z*^2/(2 kz) z~*^2 decreases as -k2 |p_e|^2 under (17b)."""
    rng = np.random.default_rng(5)
    p_star = Y_STAR
    z_star, k2, k4, kz = 1.0, 1.0, 0.1, 1.0
    y_star = p_star / z_star
    M = ts.attitude_weight_matrix(y_star)
    h = 1e-6
    p = p_star + 0.3 * rng.normal(size=(10, 3))
    R_e = so3_exp(random_units(rng, 10) * rng.uniform(0.2, 2.5, (10, 1)))
    z_hat = rng.uniform(0.5, 2.0, 10)
    twist = ts.stage_two_twist(p / z_star, y_star, R_e, M, z_hat, k2, k4)
    w = twist[:, 3:]
    p_e_rate = kinematic_rates(p, twist)
    fixed = -k2 * (p - p_star) + (z_hat - z_star)[:, None] * np.cross(w, p)
    printed = -k2 * (p - p_star) + z_hat[:, None] * np.cross(w, p)
    assert np.allclose(z_star * p_e_rate, fixed)
    assert not np.any(np.all(np.isclose(z_star * p_e_rate, printed, atol=1e-3), axis=1))
    z_rate = ts.depth_estimate_rate(p / z_star, y_star, w, kz)

    def V2(step):
        p_next = p + step * p_e_rate
        return ts.position_lyapunov(p_next - p_star, z_hat + step * z_rate - z_star, z_star, kz)

    numeric = (V2(h) - V2(-h)) / (2 * h)
    assert np.allclose(numeric, -k2 * np.sum((p - p_star) ** 2, axis=1), rtol=1e-5, atol=1e-10)


# --- the switching rule and the depth estimate -------------------------------------------


def test_switching_is_one_way_and_z_estimate_integrates_only_in_stage_two():
    law = ts.TwoStageLaw(Y_STAR[None], ts.TwoStageGains(gamma=0.1), z_star_initial=1.5)
    world, valid = np.array([0]), np.array([True])
    R_e = so3_exp([[0.0, 0.5, 0.0]])
    far, near = Y_STAR + [[0.5, 0.0, 0.0]], Y_STAR + [[0.05, 0.0, 0.0]]
    out = law.update(world, far, R_e, np.array([0.1]), valid)
    assert out.stage[0] == 1 and law.z_star_estimate[0] == 1.5
    assert np.allclose(out.twist, ts.stage_one_twist(far, Y_STAR, 0.5, 0.1))
    out = law.update(world, near, R_e, np.array([0.1]), valid)
    assert out.stage[0] == 2
    expected = ts.stage_two_twist(near, Y_STAR, R_e, law.M, 1.5, 1.0, 0.1)
    assert np.allclose(out.twist, expected)
    rate = ts.depth_estimate_rate(near, Y_STAR, expected[:, 3:], 1.0)
    out = law.update(world, far, R_e, np.array([0.2]), valid)  # far again: no switching back (Remark 6)
    assert out.stage[0] == 2
    assert law.z_star_estimate[0] == pytest.approx(1.5 + 0.2 * rate[0])  # forward Euler of (17b)
    law.reset()
    assert law.stage[0] == 1 and law.z_star_estimate[0] == 1.5


def test_law_idles_rows_without_a_reconstruction_and_keeps_worlds_apart():
    """Two worlds with their own goals: one in stage 2 adapting z^*, the other in stage 1; an invalid row
    finishes (17) over dt and idles (zero twist, zero rate, stage kept); reset of one world only."""
    goals = np.array([Y_STAR, [-0.1, 0.02, 1.0]])
    law = ts.TwoStageLaw(goals, ts.TwoStageGains(gamma=0.1), z_star_initial=1.5)
    R_e = so3_exp([[0.0, 0.5, 0.0], [0.3, 0.0, 0.0]])
    both, dt = np.array([0, 1]), np.array([0.1, 0.1])
    alpha_y = goals + [[0.05, 0.0, 0.0], [0.5, 0.0, 0.0]]
    out = law.update(both, alpha_y, R_e, dt, np.array([True, True]))
    assert out.stage.tolist() == [2, 1]
    alone = ts.TwoStageLaw(goals[:1], ts.TwoStageGains(gamma=0.1), z_star_initial=1.5)
    assert np.array_equal(alone.update(np.array([0]), alpha_y[:1], R_e[:1], dt[:1], np.array([True])).twist, out.twist[:1])
    rate = law.z_star_rate[0]
    assert rate != 0.0 and law.z_star_rate[1] == 0.0
    idle = law.update(both, np.full((2, 3), np.nan), np.full((2, 3, 3), np.nan), np.array([0.2, 0.2]), np.array([False, False]))
    assert np.all(idle.twist == 0.0) and np.isnan(idle.image_error).all() and idle.stage.tolist() == [2, 1]
    assert idle.z_star_estimate[0] == pytest.approx(1.5 + 0.2 * rate) and idle.z_star_estimate[1] == 1.5
    assert np.all(law.z_star_rate == 0.0)
    law.reset(np.array([0]))
    assert law.stage.tolist() == [1, 1] and law.z_star_estimate[0] == 1.5
    out = law.update(np.array([1]), goals[1:] + 0.01, R_e[1:], dt[1:], np.array([True]))
    assert out.stage.tolist() == [2] and law.stage.tolist() == [1, 2]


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

CAMERA = paper_camera()
TARGET = TruncatedPyramid(**ts.PAPER_SEC4_TARGET)
SENSOR = AnalyticSensor(CAMERA, TARGET)


def stacked(pose: Pose, count: int = 1) -> Pose:
    return Pose(np.broadcast_to(pose.R, (count, 3, 3)), np.broadcast_to(pose.d, (count, 3)))


def measure(poses: Pose, time, worlds=None) -> Measurement:
    worlds = np.arange(len(poses)) if worlds is None else np.asarray(worlds)
    return SENSOR.measure(poses, view_features(CAMERA, TARGET, poses), np.broadcast_to(time, len(poses)), worlds)


def make_controller(focal_error=0.0, gains=None, goals: Pose | None = None):
    goals = stacked(ts.paper_sec4_poses()[1]) if goals is None else goals
    estimate = Estimate(CAMERA.with_relative_error(focal=focal_error), TARGET)
    merged = dict(ts.PAPER_SEC4_GAINS)
    merged.update(gains or {})
    return TwoStageHomography(measure(goals, 0.0), estimate, merged)


def test_controller_rejects_bad_setups():
    target = TruncatedPyramid()
    goal = measure(stacked(ts.paper_sec4_poses()[1]), 0.0)
    assert available_controllers()["two_stage_homography"] is TwoStageHomography
    with pytest.raises(ControllerError, match="does not fit target"):
        TwoStageHomography(goal, Estimate(CAMERA, MarkedSphere()), {})
    with pytest.raises(ControllerError, match="controller.gains.k2"):
        TwoStageHomography(goal, Estimate(CAMERA, target), {"k2": -1.0})
    with pytest.raises(ControllerError, match="lambda1"):
        TwoStageHomography(goal, Estimate(CAMERA, target), {"lambda2": 0.9})
    with pytest.raises(ControllerError, match="decomposition_margin_px"):
        TwoStageHomography(goal, Estimate(CAMERA, target), {"decomposition_margin_px": -1.0})
    hidden = goal.replace(pixels=np.where(np.arange(8)[None, :, None] == 0, np.nan, goal.pixels))
    with pytest.raises(ControllerError, match="upper-face"):
        TwoStageHomography(hidden, Estimate(CAMERA, target), {})
    assert RULE_CODES == {"unique": 0.0, "model": 1.0, "continuity": 2.0, "first": 3.0}


def test_controller_step_holds_frames_and_reports_invalid_views():
    controller = make_controller()
    initial = stacked(ts.paper_sec4_poses()[0])
    first = controller.step(measure(initial, 0.0), np.zeros((1, 6)))
    assert first.kind == "twist" and first.value.shape == (1, 6)
    assert set(first.info) == set(INFO_KEYS)
    assert all(v.shape == (1,) and v.dtype == float for v in first.info.values())
    assert first.valid[0] and first.info["valid"][0] == 1.0 and first.info["stage"][0] == 1.0
    held = controller.step(measure(initial, 0.0), np.zeros((1, 6)))  # same frame: held
    assert np.array_equal(held.value, first.value) and held.info == first.info
    moved = stacked(Pose(so3_exp([0.1, 0.0, 0.0]) @ initial.R[0], initial.d[0]))
    assert np.array_equal(controller.step(measure(moved, 0.0), np.zeros((1, 6))).value, first.value)
    blind = measure(initial, 0.1)
    blind = blind.replace(pixels=np.where(np.arange(8)[None, :, None] == 2, np.nan, blind.pixels))
    blind_command = controller.step(blind, np.zeros((1, 6)))
    assert not blind_command.valid[0] and blind_command.info["valid"][0] == 0.0 and np.all(blind_command.value == 0.0)
    assert set(blind_command.info) == set(INFO_KEYS) and np.isnan(blind_command.info["alpha"][0])
    controller.reset()
    again = controller.step(measure(initial, 5.0), np.zeros((1, 6)))
    assert np.allclose(again.value, first.value)


def test_controller_worlds_with_their_own_goals_do_not_interact():
    """Two worlds, different goals and stages: the batch gives each world what a controller of that world
    alone gives, held rows and all; reset of one world leaves the other's stage, z^* and choice."""
    initial, goal = ts.paper_sec4_poses()
    goals = Pose(np.stack([goal.R, so3_exp([0.05, -0.1, 0.0]) @ goal.R]), np.stack([goal.d, goal.d + [0.02, 0.0, 0.1]]))
    controller = make_controller(goals=goals)
    alone = [make_controller(goals=goals[w:w + 1]) for w in range(2)]
    near = Pose(so3_exp([0.0, 0.2, 0.0]) @ goals.R[1], goals.d[1] + [0.03, 0.0, 0.0])
    poses = Pose(np.stack([initial.R, near.R]), np.stack([initial.d, near.d]))
    dt, twist = 0.05, np.zeros((2, 6))
    for k in range(41):
        rows = np.array([0, 1]) if k % 3 else np.array([1])  # world 0 skips some steps
        m = measure(poses[rows], 0.1 * (k // 2), rows)
        command = controller.step(m, twist[rows])
        for row, world in enumerate(rows):
            single = alone[world].step(measure(poses[world:world + 1], 0.1 * (k // 2), [0]), twist[:1])
            np.testing.assert_array_equal(command.value[row], single.value[0])
            for key in INFO_KEYS:
                np.testing.assert_array_equal(command.info[key][row], single.info[key][0])
        poses = Pose(poses.R.copy(), poses.d.copy())
        moved = se3_exp(-dt * command.value) @ poses[rows]
        poses.R[rows], poses.d[rows] = moved.R, moved.d
    assert command.info["stage"].tolist() == [1.0, 2.0]
    z_star, previous = controller.law.z_star_estimate.copy(), controller.previous_rotation.copy()
    assert z_star[1] != 1.5
    controller.reset(np.array([0]))
    assert controller.law.stage.tolist() == [1, 2] and controller.law.z_star_estimate[1] == z_star[1]
    assert np.array_equal(controller.previous_rotation[1], previous[1]) and controller.has_previous.tolist() == [False, True]
    assert np.isnan(controller.last_time[0]) and not np.isnan(controller.last_time[1])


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
    controller = make_controller(focal_error)
    rng = np.random.default_rng(seed)
    initial, goal = ts.paper_sec4_poses()
    pose = stacked(initial)
    steps_per_frame = int(round(frame_period / dt))
    switch_time, depths, heights, upper_in, last = None, [], [], [], []
    last_out = -1.0
    for k in range(int(round(duration / dt))):
        t = k * dt
        view = view_features(CAMERA, TARGET, pose)
        if k % steps_per_frame == 0:
            m = SENSOR.measure(pose, view, np.array([t]), np.array([0]))
            measurement = m.replace(pixels=m.pixels + noise_px * rng.normal(size=m.pixels.shape))
        command = controller.step(measurement, np.zeros((1, 6)))
        if switch_time is None and command.info["stage"][0] == 2.0:
            switch_time = t
        in_image = view.in_front[0] & view.in_image[0]
        depths.append(pose.d[0, 2])
        heights.append(ts.feature_plane_height(pose)[0])
        upper_in.append(in_image[:4].all())
        if not in_image.all():
            last_out = t
        if t >= duration - 20.0:
            distance, angle = pose.distance_to(goal)
            last.append((distance[0], np.degrees(angle[0])))
        pose = se3_exp(-dt * command.value) @ pose  # dH/dt = -xi^ H
    return Run(pose, goal, switch_time, min(depths), min(heights), all(upper_in), last_out, np.array(last))


def report(label, run):
    distance, angle = (float(x[0]) for x in run.final.distance_to(run.goal))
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


def test_pure_translation_along_the_axis_converges():
    """Goal and start fronto-parallel on the optical axis (two worlds: start at 2.0 m and 0.7 m): stage 1
    is v = k1 (alpha y - y*) along the axis (R_e = I, w = 0), stage 2 the same with k2. The homography
    decomposition used to return NaN on this path, and the controller stopped after one frame."""
    goals = stacked(Pose(np.eye(3), [0.0, 0.0, 1.0]), 2)
    controller = TwoStageHomography(measure(goals, 0.0), Estimate(CAMERA, TARGET), ts.PAPER_SEC4_GAINS)
    pose, dt = Pose(np.broadcast_to(np.eye(3), (2, 3, 3)), [[0.0, 0.0, 2.0], [0.0, 0.0, 0.7]]), 0.05
    for k in range(200):
        command = controller.step(measure(pose, k * dt), np.zeros((2, 6)))
        assert command.valid.all()
        pose = se3_exp(-dt * command.value) @ pose  # dH/dt = -xi^ H
    distance, angle = pose.distance_to(goals)
    assert np.all(command.info["stage"] == 2.0)
    assert np.all(distance < 1e-3) and np.all(angle < 1e-3)
