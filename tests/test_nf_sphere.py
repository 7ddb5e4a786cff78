"""Paper 001's controller nf_sphere: gains, signs of both laws, and closed loops from 170 deg."""
import importlib.util

import numpy as np
import pytest

from vsim.camera import Camera
from vsim.controllers.base import ControllerError, Estimate, controller_class
from vsim.controllers.nf_sphere import NFSphere
from vsim.math.navigation import model_space_nf
from vsim.math.se3 import Pose, rot_x, rot_z, se3_exp, so3_exp
from vsim.math.sphere_map import camera_map, camera_map_inverse, model_map, model_map_inverse
from vsim.measurement import Measurement, SphereFeatures
from vsim.sensing.analytic import AnalyticSensor
from vsim.targets import MarkedSphere, PointCloud, PolyhedronFace

CAMERA = Camera.from_fovy(640, 480, np.deg2rad(60.0))
SPHERE = MarkedSphere(radius=0.1)
CLOUD = PointCloud()
GOAL_POSE = Pose(rot_x(0.2), [0.03, -0.02, 0.5])
START_POSE = Pose(rot_z(np.deg2rad(170.0)), np.zeros(3)) @ GOAL_POSE  # 170 deg about the optical axis
MASS, INERTIA = 1.0, np.array([0.01, 0.01, 0.01])
STEP = 1e-6


def sphere_measurement(pose, rho=0.1):
    """A measurement carrying only y = c(H), for poses whose features may leave the image."""
    sphere = SphereFeatures(*camera_map(pose, rho))
    return Measurement(0.0, np.zeros((2, 2)), np.ones(2, dtype=bool), sphere=sphere)


def make(target=SPHERE, provide_pose=False, **gains):
    sensor = AnalyticSensor(CAMERA, target, provide_pose=provide_pose)
    controller = NFSphere(sensor.measure(GOAL_POSE), Estimate(CAMERA, target), gains)
    return sensor, controller


def nf_value(controller, pose):
    z = model_map(*camera_map(pose, controller.rho), controller.safe)
    return model_space_nf(z, controller.goal_z, controller.kappa)[0]


def random_safe_pose(controller, rng):
    v, u = rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.5, 0.5, 2)
    z = np.array([*v, rng.uniform(-3, 3), rng.uniform(-0.8, 0.8), *u])
    return camera_map_inverse(*model_map_inverse(z, controller.safe), controller.rho)


def run_kinematic(sensor, controller, pose, dt, duration):
    """H <- exp(-dt xi^) H with the commanded camera twist; checks visibility every step."""
    phis = []
    for _ in range(int(round(duration / dt))):
        measurement = sensor.measure(pose)
        assert measurement.all_visible  # mark and arrow in the image and not occluded
        command = controller.step(measurement, np.zeros(6))
        assert command.kind == "twist" and command.info["valid"] == 1.0
        phis.append(command.info["phi"])
        pose = se3_exp(-dt * command.value) @ pose
    return pose, np.array(phis)


def run_damped(sensor, controller, pose, dt, duration):
    """Newton-Euler of the camera body in its own frame, semi-implicit Euler, wrench from the controller."""
    twist = np.zeros(6)
    energies = []
    for _ in range(int(round(duration / dt))):
        measurement = sensor.measure(pose)
        assert measurement.all_visible
        command = controller.step(measurement, twist)
        assert command.kind == "wrench" and command.info["valid"] == 1.0
        v, w = twist[:3], twist[3:]
        kinetic = 0.5 * (MASS * v @ v + w @ (INERTIA * w))
        energies.append(kinetic + controller.gains["K"] * command.info["phi"])
        force, torque = command.value[:3], command.value[3:]
        acceleration = np.concatenate(
            [force / MASS - np.cross(w, v), (torque - np.cross(w, INERTIA * w)) / INERTIA]
        )
        twist = twist + dt * acceleration
        pose = se3_exp(-dt * twist) @ pose
    return pose, np.array(energies)


def test_registered_under_its_name_for_both_targets():
    assert controller_class("nf_sphere") is NFSphere
    assert NFSphere.targets == ("marked_sphere", "point_cloud")
    with pytest.raises(ControllerError, match="does not fit target 'polyhedron_face'"):
        NFSphere(Measurement(0.0, np.zeros((4, 2)), np.ones(4, bool)), Estimate(CAMERA, PolyhedronFace()))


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
    hidden = AnalyticSensor(CAMERA, SPHERE).measure(Pose(rot_x(np.pi), [0.0, 0.0, 0.5]))
    with pytest.raises(ControllerError, match="no sphere image"):
        NFSphere(hidden, Estimate(CAMERA, SPHERE))


def test_output_kind_follows_the_law():
    assert make()[1].output == "twist"
    assert make(law="damped")[1].output == "wrench"


def test_zero_command_at_the_goal():
    for law in ("kinematic", "damped"):
        sensor, controller = make(law=law)
        command = controller.step(sensor.measure(GOAL_POSE), np.zeros(6))
        assert command.info["valid"] == 1.0 and command.info["phi"] == 0.0
        assert np.allclose(command.value, 0.0, atol=1e-12)
        assert all(isinstance(value, float) for value in command.info.values())


def test_kinematic_twist_descends_the_gradient_in_model_space():
    """z_dot along dH/dt = -xi^ H (central differences) equals -K grad phi_tilde: eq. (42)."""
    rng = np.random.default_rng(30)
    _, controller = make(K=2.5, kappa_v=0.7, kappa_u=1.8)
    for _ in range(20):
        pose = random_safe_pose(controller, rng)
        command = controller.step(sphere_measurement(pose), np.zeros(6))
        z = model_map(*camera_map(pose, 0.1), controller.safe)
        gradient = model_space_nf(z, controller.goal_z, controller.kappa)[1]

        def z_after(t):
            return model_map(*camera_map(se3_exp(-t * command.value) @ pose, 0.1), controller.safe)

        z_dot = z_after(STEP) - z_after(-STEP)
        z_dot[2] = (z_dot[2] + np.pi) % (2 * np.pi) - np.pi
        assert np.allclose(z_dot / (2 * STEP), -2.5 * gradient, rtol=1e-6, atol=1e-7)


def test_damped_wrench_is_the_pulled_back_covector_plus_damping():
    """wrench . xi = -K dphi/dt along dH/dt = -xi^ H (eq. 24), and the damping is -B xi."""
    rng = np.random.default_rng(31)
    _, controller = make(law="damped", K=1.7, B=3.0, B_angular=0.3)
    for _ in range(20):
        pose = random_safe_pose(controller, rng)
        twist = rng.normal(size=6)
        measurement = sphere_measurement(pose)
        at_rest = controller.step(measurement, np.zeros(6)).value
        moving = controller.step(measurement, twist).value
        assert np.allclose(moving - at_rest, -np.array([3.0] * 3 + [0.3] * 3) * twist)
        ahead = nf_value(controller, se3_exp(-STEP * twist) @ pose)
        behind = nf_value(controller, se3_exp(STEP * twist) @ pose)
        phi_rate = (ahead - behind) / (2 * STEP)
        assert at_rest @ twist == pytest.approx(-1.7 * phi_rate, rel=1e-5, abs=1e-9)


def test_invalid_without_features_or_outside_the_safe_set():
    sensor, controller = make(law="damped")
    hidden = sensor.measure(Pose(rot_x(np.pi), [0.0, 0.0, 0.5]))
    too_close = sphere_measurement(Pose(np.eye(3), [0.0, 0.0, 0.3]))  # lambda = 0.33 > lambda_max
    for measurement in (hidden, too_close):
        command = controller.step(measurement, np.ones(6))
        assert command.info["valid"] == 0.0 and command.kind == "wrench"
        assert np.all(command.value == 0.0)


def test_point_cloud_needs_every_feature_for_the_approximation():
    sensor, controller = make(CLOUD)
    measurement = sensor.measure(GOAL_POSE)
    assert controller.step(measurement, np.zeros(6)).info["valid"] == 1.0
    visible = measurement.visible.copy()
    visible[3] = False
    partial = Measurement(0.0, np.where(visible[:, None], measurement.pixels, np.nan), visible)
    assert controller.step(partial, np.zeros(6)).info["valid"] == 0.0


def test_pnp_mode_uses_the_exact_map_of_the_bounding_sphere():
    sensor, controller = make(CLOUD, provide_pose=True, measurement="pnp")
    pose = Pose(so3_exp([0.1, -0.2, 1.0]), [0.02, 0.01, 0.55])
    command = controller.step(sensor.measure(pose), np.zeros(6))
    assert controller.rho == pytest.approx(CLOUD.rho)
    assert command.info["phi"] == pytest.approx(nf_value(controller, pose), rel=1e-12)


def test_pnp_mode_without_a_given_pose_calls_the_pose_estimator():
    sensor, controller = make(CLOUD, provide_pose=True, measurement="pnp")
    measurement = AnalyticSensor(CAMERA, CLOUD).measure(START_POSE)
    if importlib.util.find_spec("vsim.vision.pnp") is None:
        with pytest.raises(ControllerError, match="estimate_pose"):
            controller.step(measurement, np.zeros(6))
    else:
        command = controller.step(measurement, np.zeros(6))
        assert command.info["valid"] == 1.0
        assert command.info["phi"] == pytest.approx(nf_value(controller, START_POSE), abs=1e-4)


def test_kinematic_loop_converges_from_170_degrees_about_the_optical_axis():
    sensor, controller = make(K=3.0)
    assert nf_value(controller, START_POSE) > 0.99
    pose, phis = run_kinematic(sensor, controller, START_POSE, dt=0.01, duration=10.0)
    assert np.all(np.diff(phis) <= 1e-12)  # phi_tilde decreases along the flow
    distance, angle = pose.distance_to(GOAL_POSE)
    assert distance < 1e-6 and angle < 1e-4


def test_damped_rigid_body_converges_from_170_degrees_about_the_optical_axis():
    sensor, controller = make(law="damped", K=1.0)
    pose, energies = run_damped(sensor, controller, START_POSE, dt=0.004, duration=8.0)
    assert np.all(np.diff(energies) <= 1e-9)  # kinetic energy + K phi_tilde never grows
    distance, angle = pose.distance_to(GOAL_POSE)
    assert distance < 1e-5 and angle < 1e-4


@pytest.mark.parametrize(
    "mode, provide_pose", [("approximation", False), ("pnp", True), ("pnp", False)]
)
def test_point_cloud_kinematic_loop_converges_from_170_degrees(mode, provide_pose):
    """pnp with provide_pose: the sensor's pose; without: vsim.vision.pnp.estimate_pose."""
    if mode == "pnp" and not provide_pose:
        pytest.importorskip("vsim.vision.pnp")
    sensor, controller = make(CLOUD, provide_pose=provide_pose, measurement=mode, K=3.0)
    pose, _ = run_kinematic(sensor, controller, START_POSE, dt=0.02, duration=16.0)
    distance, angle = pose.distance_to(GOAL_POSE)
    assert distance < 1e-4 and angle < 1e-3


@pytest.mark.parametrize("factor", [0.5, 2.0])
def test_kinematic_loop_tolerates_a_wrong_rho_estimate(factor):
    """Paper 001 Sec. V: rho off by a factor of two did not impair convergence."""
    sensor = AnalyticSensor(CAMERA, SPHERE)
    controller = NFSphere(sensor.measure(GOAL_POSE), Estimate(CAMERA, SPHERE.scaled(factor)), {"K": 3.0})
    assert controller.rho == pytest.approx(factor * SPHERE.radius)
    pose, _ = run_kinematic(sensor, controller, START_POSE, dt=0.02, duration=12.0)
    distance, angle = pose.distance_to(GOAL_POSE)
    assert distance < 1e-5 and angle < 1e-4


def test_compiled_sphere_law_equals_the_math_reference():
    """vsim/controllers/_sphere_kernels.py against sphere_map / navigation on random visible poses:
    c(H), the safe set, f(y), phi_tilde with its gradient, J_cam and both laws."""
    from vsim.controllers import _sphere_kernels as kernels
    from vsim.math.sphere_map import SafeSet, sphere_jacobian_camera, visibility

    rng = np.random.default_rng(7)
    safe = SafeSet(0.25, 0.04, 0.27, 0.02)
    safe_tuple = (0.25, 0.04, 0.27, 0.02)
    kappa = (1.0, 2.0, 3.0, 4.0)
    rho, checked = 0.1, 0
    for _ in range(3000):
        pose = Pose(so3_exp(rng.normal(size=3)), [rng.normal() * 0.1, rng.normal() * 0.1, 0.5 + rng.random()])
        visible, Q, radius, centre = kernels.sphere_image_from_pose(pose.R, pose.d, rho)
        assert visible == (visibility(pose, rho) > 0.0)
        if not visible:
            continue
        y = camera_map(pose, rho)
        assert np.allclose(Q, y[0], atol=1e-14) and radius == pytest.approx(y[1], rel=1e-14)
        assert np.allclose(centre, y[2], atol=1e-14)
        assert kernels.in_safe_set(Q, radius, centre, safe_tuple) == safe.contains(*y)
        if not safe.contains(*y):
            continue
        z = model_map(*y, safe)
        assert np.allclose(kernels.model_point(Q, radius, centre, safe_tuple), z, atol=1e-13)
        goal = 0.3 * z
        phi, gradient, parts = model_space_nf(z, goal, kappa)
        value, compiled_gradient, compiled_parts = kernels.model_space_potential(z, goal, kappa)
        assert value == pytest.approx(phi, abs=1e-14) and np.allclose(compiled_gradient, gradient, atol=1e-13)
        assert np.allclose(compiled_parts, parts, atol=1e-14)
        jacobian = sphere_jacobian_camera(*y, rho, safe)
        assert np.allclose(kernels.sphere_jacobian_camera(Q, radius, centre, rho, safe_tuple), jacobian, rtol=1e-12, atol=1e-12)
        twist = rng.normal(size=6)
        damping = np.array([4.0, 4.0, 4.0, 0.2, 0.2, 0.2])
        for damped, expected in (
            (False, -1.5 * np.linalg.solve(jacobian, gradient)),
            (True, -1.5 * jacobian.T @ gradient - damping * twist),
        ):
            status, command, _, _ = kernels.sphere_law(Q, radius, centre, rho, safe_tuple, goal, kappa, 1.5, damped, damping, twist)
            assert status == kernels.SOLVED
            assert np.allclose(command, expected, rtol=1e-9, atol=1e-12)
        checked += 1
    assert checked > 500


def test_compiled_cloud_approximation_equals_the_reference():
    """Eqs. (38)-(41) from pixels in one compiled call equal approximate_sphere_image(pixel_to_ray(...))."""
    from vsim.controllers import _sphere_kernels as kernels
    from vsim.math.sphere_map import approximate_sphere_image

    skewed = Camera(640, 480, 700.0, 720.0, 310.0, 250.0, skew=15.0)
    intrinsics = (700.0, 720.0, 310.0, 250.0, 15.0)
    rng = np.random.default_rng(8)
    for _ in range(50):
        pixels = rng.uniform(0.0, 600.0, size=(len(CLOUD.points), 2))
        Q, radius, centre = approximate_sphere_image(skewed.pixel_to_ray(pixels))
        compiled_Q, compiled_radius, compiled_centre = kernels.sphere_image_from_rays(pixels, intrinsics, 0, 1)
        assert np.allclose(compiled_Q, Q, atol=1e-14) and compiled_radius == pytest.approx(radius, rel=1e-13)
        assert np.allclose(compiled_centre, centre, atol=1e-14)
