"""Paper 001's controller nf_sphere: gains, signs of both laws, masks, worlds, and closed loops from 170 deg."""
import dataclasses

import numpy as np
import pytest

from vsim.camera import Camera
from vsim.controllers.base import ControllerError, Estimate, controller_class
from vsim.controllers.nf_sphere import NFSphere
from vsim.math.navigation import model_space_nf
from vsim.math.se3 import Pose, rot_x, rot_y, rot_z, se3_exp, so3_exp
from vsim.math.sphere_map import SafeSet, camera_map, camera_map_inverse, model_map, model_map_inverse
from vsim.measurement import Measurement
from vsim.sensing.analytic import AnalyticSensor, view_features
from vsim.targets import MarkedSphere, PointCloud, PolyhedronFace

CAMERA = Camera.from_fovy(640, 480, np.deg2rad(60.0))
SPHERE = MarkedSphere(radius=0.1)
CLOUD = PointCloud()
GOAL_POSE = Pose(rot_x(0.2), [0.03, -0.02, 0.5])
START_POSE = Pose(rot_z(np.deg2rad(170.0)), np.zeros(3)) @ GOAL_POSE  # 170 deg about the optical axis
MASS, INERTIA = 1.0, np.array([0.01, 0.01, 0.01])
STEP = 1e-6
INFO_KEYS = {"in_domain", "phi", "phi_v", "phi_alpha", "phi_zeta", "phi_u"}


def batch(pose: Pose) -> Pose:
    """A pose batch (n,) from one pose or a batch."""
    return pose if pose.R.ndim == 3 else pose[None]


def measure(sensor, poses, worlds=None):
    """The sensor's measurement of poses (n,) (of world 0 unless ``worlds`` says otherwise)."""
    poses = batch(poses)
    worlds = np.zeros(len(poses), dtype=int) if worlds is None else np.asarray(worlds)
    return sensor.measure(poses, view_features(sensor.camera, sensor.target, poses), np.zeros(len(poses)), worlds)


def sphere_measurement(poses, rho=0.1):
    """Measurements carrying only y = c(H), for poses whose features may leave the image."""
    poses = batch(poses)
    n = len(poses)
    return Measurement(
        np.zeros(n), np.zeros((n, 2, 2)), np.ones((n, 2), bool), np.zeros(n, int), sphere=camera_map(poses, rho)
    )


def make(target=SPHERE, provide_pose=False, goal=GOAL_POSE, **gains):
    sensor = AnalyticSensor(CAMERA, target, provide_pose=provide_pose)
    goal = batch(goal)
    controller = NFSphere(measure(sensor, goal, np.arange(len(goal))), Estimate(CAMERA, target), gains)
    return sensor, controller


def nf_value(controller, poses, world=0):
    z = model_map(*camera_map(batch(poses), controller.rho), controller.safe)
    return model_space_nf(z, controller.goal_z[world], controller.kappa)[0]


def random_safe_poses(controller, rng, count):
    v, u = rng.uniform(-0.5, 0.5, (count, 2)), rng.uniform(-0.5, 0.5, (count, 2))
    z = np.column_stack([v, rng.uniform(-3, 3, count), rng.uniform(-0.8, 0.8, count), u])
    return camera_map_inverse(*model_map_inverse(z, controller.safe), controller.rho)


def run_kinematic(sensor, controller, pose, dt, duration):
    """H <- exp(-dt xi^) H with the commanded camera twist; checks visibility every step."""
    pose, phis = batch(pose), []
    for _ in range(int(round(duration / dt))):
        measurement = measure(sensor, pose)
        assert measurement.all_visible.all()  # mark and arrow in the image and not occluded
        command = controller.step(measurement, np.zeros((len(pose), 6)))
        assert command.kind == "twist" and command.valid.all()
        phis.append(command.info["phi"])
        pose = se3_exp(-dt * command.value) @ pose
    return pose, np.array(phis)


def run_damped(sensor, controller, pose, dt, duration):
    """Newton-Euler of the camera body in its own frame, semi-implicit Euler, wrench from the controller."""
    pose = batch(pose)
    twist = np.zeros((len(pose), 6))
    energies = []
    for _ in range(int(round(duration / dt))):
        measurement = measure(sensor, pose)
        assert measurement.all_visible.all()
        command = controller.step(measurement, twist)
        assert command.kind == "wrench" and command.valid.all()
        v, w = twist[:, :3], twist[:, 3:]
        kinetic = 0.5 * (MASS * np.sum(v * v, axis=1) + np.sum(w * INERTIA * w, axis=1))
        energies.append(kinetic + controller.gains["K"] * command.info["phi"])
        force, torque = command.value[:, :3], command.value[:, 3:]
        acceleration = np.concatenate(
            [force / MASS - np.cross(w, v), (torque - np.cross(w, INERTIA * w)) / INERTIA], axis=1
        )
        twist = twist + dt * acceleration
        pose = se3_exp(-dt * twist) @ pose
    return pose, np.array(energies)


def test_registered_under_its_name_for_both_targets():
    assert controller_class("nf_sphere") is NFSphere
    assert NFSphere.targets == ("marked_sphere", "point_cloud")
    face = Measurement(np.zeros(1), np.zeros((1, 4, 2)), np.ones((1, 4), bool), np.zeros(1, int))
    with pytest.raises(ControllerError, match="does not fit target 'polyhedron_face'"):
        NFSphere(face, Estimate(CAMERA, PolyhedronFace()))


@pytest.mark.parametrize(
    "gains, message",
    [
        ({"law": "pid"}, "gains.law"),
        ({"measurement": "magic"}, "gains.measurement"),
        ({"K": 0.0}, "gains.K"),
        ({"B": -1.0}, "gains.B"),
        ({"kappa_alpha": -1.0}, "gains.kappa_alpha"),
        ({"theta": 1.7}, "theta"),
        ({"epsilon": 0.05}, "epsilon < lambda_min"),
        ({"gain": 1.0}, "unknown gain"),
        ({"lambda_max": 0.15}, "outside the safe set"),
    ],
)
def test_bad_gains_and_goals_are_refused(gains, message):
    with pytest.raises(ControllerError, match=message):
        make(**gains)


def test_goal_without_sphere_features_is_refused():
    sensor = AnalyticSensor(CAMERA, SPHERE)
    hidden = Pose(rot_x(np.pi), [0.0, 0.0, 0.5])
    with pytest.raises(ControllerError, match="no sphere image"):
        NFSphere(measure(sensor, hidden), Estimate(CAMERA, SPHERE))
    with pytest.raises(ControllerError, match="no sphere image"):  # one world of two
        NFSphere(measure(sensor, Pose.stack([GOAL_POSE, hidden]), [0, 1]), Estimate(CAMERA, SPHERE))


def test_output_kind_follows_the_law():
    assert make()[1].output == "twist"
    assert make(law="damped")[1].output == "wrench"


def test_zero_command_at_the_goal():
    for law in ("kinematic", "damped"):
        sensor, controller = make(law=law)
        command = controller.step(measure(sensor, GOAL_POSE), np.zeros((1, 6)))
        assert command.valid[0] and command.info["phi"][0] == 0.0 and command.info["in_domain"][0] == 1.0
        assert np.allclose(command.value, 0.0, atol=1e-12)
        assert set(command.info) == INFO_KEYS and all(value.shape == (1,) for value in command.info.values())


def test_kinematic_twist_descends_the_gradient_in_model_space():
    """z_dot along dH/dt = -xi^ H (central differences) equals -K grad phi_tilde: eq. (42)."""
    rng = np.random.default_rng(30)
    _, controller = make(K=2.5, kappa_v=0.7, kappa_u=1.8)
    poses = random_safe_poses(controller, rng, 20)
    command = controller.step(sphere_measurement(poses), np.zeros((20, 6)))
    assert command.valid.all()
    z = model_map(*camera_map(poses, 0.1), controller.safe)
    gradient = model_space_nf(z, controller.goal_z[0], controller.kappa)[1]

    def z_after(t):
        return model_map(*camera_map(se3_exp(-t * command.value) @ poses, 0.1), controller.safe)

    z_dot = z_after(STEP) - z_after(-STEP)
    z_dot[:, 2] = (z_dot[:, 2] + np.pi) % (2 * np.pi) - np.pi
    assert np.allclose(z_dot / (2 * STEP), -2.5 * gradient, rtol=1e-6, atol=1e-7)


def test_damped_wrench_is_the_pulled_back_covector_plus_damping():
    """wrench . xi = -K dphi/dt along dH/dt = -xi^ H (eq. 24), and the damping is -B xi."""
    rng = np.random.default_rng(31)
    _, controller = make(law="damped", K=1.7, B=3.0, B_angular=0.3)
    poses = random_safe_poses(controller, rng, 20)
    twists = rng.normal(size=(20, 6))
    measurement = sphere_measurement(poses)
    at_rest = controller.step(measurement, np.zeros((20, 6))).value
    moving = controller.step(measurement, twists).value
    assert np.allclose(moving - at_rest, -np.array([3.0] * 3 + [0.3] * 3) * twists)
    ahead = nf_value(controller, se3_exp(-STEP * twists) @ poses)
    behind = nf_value(controller, se3_exp(STEP * twists) @ poses)
    phi_rate = (ahead - behind) / (2 * STEP)
    assert np.allclose(np.sum(at_rest * twists, axis=1), -1.7 * phi_rate, rtol=1e-5, atol=1e-9)


def test_invalid_rows_without_features_or_outside_the_safe_set():
    """Zero command, valid False and NaN phis on those rows only; in_domain 0 outside the safe set, NaN where y is
    not measured (the mark hidden: the law cannot tell)."""
    for law, kind in (("kinematic", "twist"), ("damped", "wrench")):
        sensor, controller = make(law=law)
        poses = Pose.stack(
            [GOAL_POSE, Pose(rot_x(np.pi), [0.0, 0.0, 0.5]), Pose(np.eye(3), [0.0, 0.0, 0.3]), START_POSE]
        )  # goal, mark hidden, lambda = 0.33 > lambda_max, 170 deg (inside)
        measurement = sphere_measurement(poses)
        command = controller.step(measurement, np.ones((4, 6)))
        expected = np.array([True, False, False, True])
        assert command.kind == kind
        assert np.array_equal(command.valid, expected)
        assert np.array_equal(command.info["in_domain"], [1.0, np.nan, 0.0, 1.0], equal_nan=True)
        assert np.all(command.value[~expected] == 0.0) and np.all(np.abs(command.value[3]) > 0.0)
        for key in INFO_KEYS - {"in_domain"}:
            assert np.array_equal(np.isnan(command.info[key]), ~expected)
        no_sphere = controller.step(measurement.replace(sphere=None), np.ones((4, 6)))
        assert not no_sphere.valid.any() and np.all(no_sphere.value == 0.0) and np.isnan(no_sphere.info["in_domain"]).all()


def test_a_batch_of_rows_is_each_row_on_its_own():
    rng = np.random.default_rng(32)
    for law in ("kinematic", "damped"):
        _, controller = make(law=law, K=1.3)
        poses = random_safe_poses(controller, rng, 8)
        poses = Pose.stack([*(poses[i] for i in range(8)), Pose(rot_x(np.pi), [0.0, 0.0, 0.5])])
        twists = rng.normal(size=(9, 6))
        whole = controller.step(sphere_measurement(poses), twists)
        for i in range(9):
            row = controller.step(sphere_measurement(poses[i : i + 1]), twists[i : i + 1])
            assert np.allclose(whole.value[i], row.value[0], rtol=1e-13, atol=1e-15)
            assert whole.valid[i] == row.valid[0]
            for key in INFO_KEYS:
                assert np.allclose(whole.info[key][i], row.info[key][0], rtol=1e-14, equal_nan=True)


def test_each_row_uses_its_own_worlds_goal():
    goals = Pose.stack([GOAL_POSE, Pose(rot_z(0.5), [0.0, 0.02, 0.6]), Pose(rot_x(-0.1), [-0.02, 0.0, 0.45])])
    sensor, controller = make(goal=goals, K=2.0)
    assert controller.goal_z.shape == (3, 6)
    measurement = measure(sensor, Pose.stack([goals[2], goals[0], goals[1], goals[1]]), [2, 0, 1, 0])
    command = controller.step(measurement, np.zeros((4, 6)))
    assert command.valid.all()
    assert np.allclose(command.value[:3], 0.0, atol=1e-12) and np.all(command.info["phi"][:3] == 0.0)
    assert command.info["phi"][3] == pytest.approx(nf_value(controller, goals[1], world=0)[0], rel=1e-12)
    assert command.info["phi"][3] > 0.0 and np.linalg.norm(command.value[3]) > 0.0


def test_point_cloud_needs_every_feature_for_the_approximation():
    sensor, controller = make(CLOUD)
    measurement = measure(sensor, Pose.stack([GOAL_POSE, GOAL_POSE]))
    visible = measurement.visible.copy()
    visible[1, 3] = False
    partial = measurement.replace(visible=visible, pixels=np.where(visible[..., None], measurement.pixels, np.nan))
    command = controller.step(partial, np.zeros((2, 6)))
    assert np.array_equal(command.valid, [True, False]) and np.all(command.value[1] == 0.0)


def test_pnp_mode_uses_the_exact_map_of_the_bounding_sphere():
    sensor, controller = make(CLOUD, provide_pose=True, measurement="pnp")
    pose = Pose(so3_exp([0.1, -0.2, 1.0]), [0.02, 0.01, 0.55])
    command = controller.step(measure(sensor, pose), np.zeros((1, 6)))
    assert controller.rho == pytest.approx(CLOUD.rho)
    assert command.info["phi"][0] == pytest.approx(nf_value(controller, pose)[0], rel=1e-12)


def test_the_safe_sets_sphere_fits_the_cameras_field_of_view():
    """Paper 001 Fig. 2: lambda_max <= sin(psi - theta) keeps the whole sphere inside the FOV cone of half-angle psi
    (its points' rays at most psi off the axis, psi reached at the extreme); gains beyond it for the true camera are
    refused, naming lambda_max (the default gains, 0.27, fit the paper 001 scenarios' 70 deg camera, not a 45 deg
    one: sin(22.5 deg - 0.25) = 0.141, and 214 of 20,000 views of such a Y_safe had the mark or arrow out of the
    image). The paper's psi is the true field of view: an estimate's focal error does not refuse the gains."""
    theta, psi = 0.25, np.deg2rad(30.0)
    widest = SafeSet(theta, 0.04, 0.27, 0.02).widest_radius(psi)
    rng = np.random.default_rng(0)
    count = 2000
    tilt, heading = np.concatenate([[theta], rng.uniform(0.0, theta, count)]), rng.uniform(-np.pi, np.pi, count + 1)
    centre = np.column_stack([np.sin(tilt) * np.cos(heading), np.sin(tilt) * np.sin(heading), np.cos(tilt)])
    lam = np.concatenate([[widest], rng.uniform(0.04, widest, count)])
    surface = rng.normal(size=(4000, 3))
    surface /= np.linalg.norm(surface, axis=1, keepdims=True)
    points = centre[:, None, :] / lam[:, None, None] + surface[None]  # rho 1: the sphere at distance 1 / lambda
    off_axis = np.arccos(points[..., 2] / np.linalg.norm(points, axis=-1)).max(axis=1)
    assert off_axis.max() <= psi + 1e-9 and off_axis[0] == pytest.approx(psi, abs=2e-3)
    narrow = Camera.from_fovy(640, 480, np.deg2rad(45.0))
    far_goal = batch(Pose(rot_x(0.2), [0.03, -0.02, 0.6]))
    goal = AnalyticSensor(narrow, SPHERE).measure(far_goal, view_features(narrow, SPHERE, far_goal), np.zeros(1), np.zeros(1, int))
    with pytest.raises(ControllerError, match=r"controller.gains.lambda_max: 0.27 .* sin\(psi - theta\) = 0.14"):
        NFSphere(goal, Estimate(narrow, SPHERE), {}).check_camera(narrow)
    NFSphere(goal, Estimate(narrow, SPHERE), {"theta": 0.21, "lambda_max": 0.18}).check_camera(narrow)
    wide = Camera.from_fovy(640, 480, np.deg2rad(70.0))  # the paper 001 scenarios': with a 25% focal error
    believed = dataclasses.replace(wide, fx=1.25 * wide.fx, fy=1.25 * wide.fy)  # a 29.2 deg half-angle estimate
    NFSphere(goal, Estimate(believed, SPHERE), {}).check_camera(wide)


def test_the_field_of_view_check_reads_the_lens():
    """Under a lens psi is where the lens forms the rays (Camera.inscribed_half_angle: the vertical edge ray's
    distorted radius tan(psi) (1 + k1 tan^2 psi) is the nearest edge's, 239.5 / fy, closed form): a pincushion lens
    (k1 1.0) narrows the 45 deg camera to 20.0 deg and refuses the sphere env's lambda_max 0.18; a barrel lens
    (k1 -0.3) widens it, and lambda_max 0.2 is taken (the pinhole's psi refused it, and took 0.18 under k1 1.0)."""
    narrow = Camera.from_fovy(640, 480, np.deg2rad(45.0))
    for k1 in (1.0, 0.3, -0.3):
        lensed = dataclasses.replace(narrow, lens=(k1, 0.0))
        t = np.tan(lensed.inscribed_half_angle())
        assert t * (1.0 + k1 * t * t) == pytest.approx(239.5 / narrow.fy, abs=1e-9)  # the bottom edge, 479.5 - cy
    far_goal = batch(Pose(rot_x(0.2), [0.03, -0.02, 0.6]))
    goal = AnalyticSensor(narrow, SPHERE).measure(far_goal, view_features(narrow, SPHERE, far_goal), np.zeros(1), np.zeros(1, int))
    env_gains = NFSphere(goal, Estimate(narrow, SPHERE), {"theta": 0.21, "lambda_max": 0.18})
    env_gains.check_camera(narrow)
    with pytest.raises(ControllerError, match="lambda_max: 0.18"):
        env_gains.check_camera(dataclasses.replace(narrow, lens=(1.0, 0.0)))
    wider = NFSphere(goal, Estimate(narrow, SPHERE), {"theta": 0.21, "lambda_max": 0.2})
    with pytest.raises(ControllerError):
        wider.check_camera(narrow)
    wider.check_camera(dataclasses.replace(narrow, lens=(-0.3, 0.0)))


def test_pnp_mode_a_known_pose_with_the_bounding_spheres_mark_hidden_is_outside_the_domain():
    """Turned 100 deg about y the bounding sphere's mark faces away (nu <= 0, no y), but the pose is known: outside
    V, which holds Y_safe, so in_domain 0 (the runner ends it as left_safe_set; it was NaN, and the run stood still
    to the time limit); a row without a pose stays NaN."""
    sensor, controller = make(CLOUD, provide_pose=True, measurement="pnp")
    turned = Pose(rot_y(np.deg2rad(100.0)), [0.0, 0.0, 0.6])
    assert not np.isfinite(camera_map(batch(turned), controller.rho).radius).any()
    measurement = measure(sensor, Pose.stack([turned, START_POSE]), [0, 0])
    command = controller.step(measurement, np.zeros((2, 6)))
    assert np.array_equal(command.info["in_domain"], [0.0, 1.0]) and np.array_equal(command.valid, [False, True])
    unposed = measurement.replace(target_in_camera=None, pixels=np.full_like(measurement.pixels, np.nan),
                                  visible=np.zeros_like(measurement.visible))
    assert np.isnan(controller.step(unposed, np.zeros((2, 6))).info["in_domain"]).all()


def test_pnp_mode_without_a_given_pose_estimates_it():
    _, controller = make(CLOUD, provide_pose=True, measurement="pnp")
    measurement = measure(AnalyticSensor(CAMERA, CLOUD), START_POSE)
    assert measurement.target_in_camera is None
    command = controller.step(measurement, np.zeros((1, 6)))
    assert command.valid[0]
    assert command.info["phi"][0] == pytest.approx(nf_value(controller, START_POSE)[0], abs=1e-4)


@pytest.mark.parametrize("rho_scale", [1.0, 0.5])
def test_pnp_mode_given_pose_carries_the_model_scale_error_where_pnp_cancels_it(rho_scale):
    """With the model scaled by rho_scale, a given (true) pose gives lambda = rho_scale lambda_true; PnP with the
    scaled model scales d by rho_scale too, and returns lambda_true (the controller's docstring)."""
    pose = Pose(rot_x(0.1) @ rot_z(0.5), [0.02, 0.01, 0.6])
    estimate = Estimate(CAMERA, CLOUD.scaled(rho_scale))
    goal = batch(GOAL_POSE)
    images = []
    for provide_pose in (True, False):
        sensor = AnalyticSensor(CAMERA, CLOUD, provide_pose=provide_pose)
        controller = NFSphere(measure(sensor, goal), estimate, {"measurement": "pnp"})
        images.append(controller.image(measure(sensor, pose)))
    true_lambda = camera_map(batch(pose), CLOUD.rho).radius[0]
    given, estimated = images
    assert given.radius[0] == pytest.approx(rho_scale * true_lambda, rel=1e-12)
    assert estimated.radius[0] == pytest.approx(true_lambda, rel=1e-6)


def test_kinematic_loop_converges_from_170_degrees_about_the_optical_axis():
    sensor, controller = make(K=3.0)
    assert nf_value(controller, START_POSE)[0] > 0.99
    pose, phis = run_kinematic(sensor, controller, START_POSE, dt=0.01, duration=10.0)
    assert np.all(np.diff(phis, axis=0) <= 1e-12)  # phi_tilde decreases along the flow
    distance, angle = pose.distance_to(batch(GOAL_POSE))
    assert distance[0] < 1e-6 and angle[0] < 1e-4


def test_damped_rigid_body_converges_from_170_degrees_about_the_optical_axis():
    sensor, controller = make(law="damped", K=1.0)
    pose, energies = run_damped(sensor, controller, START_POSE, dt=0.004, duration=8.0)
    assert np.all(np.diff(energies, axis=0) <= 1e-9)  # kinetic energy + K phi_tilde never grows
    distance, angle = pose.distance_to(batch(GOAL_POSE))
    assert distance[0] < 1e-5 and angle[0] < 1e-4


@pytest.mark.parametrize("mode, provide_pose", [("approximation", False), ("pnp", True), ("pnp", False)])
def test_point_cloud_kinematic_loop_converges_from_170_degrees(mode, provide_pose):
    """pnp with provide_pose: the sensor's pose; without: vsim.vision.pnp.estimate_pose."""
    sensor, controller = make(CLOUD, provide_pose=provide_pose, measurement=mode, K=3.0)
    pose, _ = run_kinematic(sensor, controller, START_POSE, dt=0.02, duration=16.0)
    distance, angle = pose.distance_to(batch(GOAL_POSE))
    assert distance[0] < 1e-4 and angle[0] < 1e-3


@pytest.mark.parametrize("factor", [0.5, 2.0])
def test_kinematic_loop_tolerates_a_wrong_rho_estimate(factor):
    """Paper 001 Sec. V: rho off by a factor of two did not impair convergence."""
    sensor = AnalyticSensor(CAMERA, SPHERE)
    controller = NFSphere(measure(sensor, GOAL_POSE), Estimate(CAMERA, SPHERE.scaled(factor)), {"K": 3.0})
    assert controller.rho == pytest.approx(factor * SPHERE.radius)
    pose, _ = run_kinematic(sensor, controller, START_POSE, dt=0.02, duration=12.0)
    distance, angle = pose.distance_to(batch(GOAL_POSE))
    assert distance[0] < 1e-5 and angle[0] < 1e-4
