"""The scene's state <-> pose conversions, N worlds stepped as bodies of one MuJoCo model, and the plant's three modes."""
import mujoco
import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math.se3 import Pose, axis_angle_to_matrix, rot_x, rot_z, se3_exp
from vsim.sensing.analytic import view_features
from vsim.sim.plant import Plant
from vsim.sim.scene import BodyParams, Scene
from vsim.sim.worlds import BODIES_PER_MODEL, BodyBatch, Worlds
from vsim.targets import MarkedSphere, PointCloud, PolyhedronFace, TruncatedPyramid

CAMERA = Camera.from_focal_mm(640, 480, 8.0, (0.011, 0.01), (320.0, 240.0))
ALL_TARGETS = [MarkedSphere(), PolyhedronFace(), TruncatedPyramid(), PointCloud()]


def random_poses(rng, count, distance=2.0) -> Pose:
    axes = rng.normal(size=(count, 3))
    return Pose(axis_angle_to_matrix(axes, rng.uniform(0, np.pi, count)), rng.normal(size=(count, 3)) + [0, 0, distance])


def worlds_at(poses: Pose, target=PolyhedronFace(), body=BodyParams()) -> Worlds:
    worlds = Worlds(Scene(target, CAMERA, body), len(poses))
    worlds.reset(poses)
    return worlds


def one(pose: Pose) -> Pose:
    return Pose(pose.R[None], pose.d[None])


@pytest.mark.parametrize("target", ALL_TARGETS, ids=lambda t: t.kind)
def test_place_cameras_then_read_the_poses_and_the_view_back(target):
    poses = random_poses(np.random.default_rng(0), 20)
    worlds = worlds_at(poses, target)
    truth = worlds.truth(worlds.all)
    assert np.allclose(truth.target_in_camera.R, poses.R, atol=1e-12)
    assert np.allclose(truth.target_in_camera.d, poses.d, atol=1e-12)
    assert np.allclose((truth.camera_in_world @ truth.target_in_camera).matrix(), np.eye(4), atol=1e-12)
    expected = view_features(CAMERA, target, poses)
    assert np.array_equal(truth.view.visible, expected.visible)
    assert np.allclose(truth.view.depth, expected.depth, atol=1e-12)
    assert np.array_equal(truth.time, np.zeros(20)) and not truth.twist.any()


def test_the_state_is_mujocos_camera_body():
    """The qpos the worlds hold puts MuJoCo's camera body where the pose says: checked with MuJoCo's own kinematics."""
    pose = random_poses(np.random.default_rng(1), 1)
    worlds = worlds_at(pose)
    data = worlds.load(0)
    body = worlds.scene.model.body("camera").id
    camera_in_world = pose.inverse()
    assert np.allclose(data.xpos[body], camera_in_world.d[0], atol=1e-12)
    assert np.allclose(data.xmat[body].reshape(3, 3), camera_in_world.R[0], atol=1e-12)


def test_twist_read_back_is_in_the_body_frame():
    worlds = worlds_at(random_poses(np.random.default_rng(1), 3))
    twists = np.random.default_rng(2).normal(size=(3, 6))
    worlds.set_twist(worlds.all, twists)
    assert np.allclose(worlds.truth(worlds.all).twist, twists)
    world_velocity = worlds.qvel(worlds.all)[:, :3]
    assert np.allclose(np.einsum("nij,nj->ni", worlds.camera_pose(worlds.all).R, twists[:, :3]), world_velocity)


def test_worlds_stepped_together_equal_each_stepped_alone_and_mujocos_motors():
    """Bit for bit alone and among others; against the scene's six site motors driven by MuJoCo itself (which
    hold the wrench in the body frame as its site transmission computes J^T w), to rounding."""
    poses = random_poses(np.random.default_rng(3), 5)
    wrenches = np.random.default_rng(4).normal(size=(5, 6)) * [0.5, 0.5, 0.5, 0.01, 0.01, 0.01]
    together = worlds_at(poses)
    Plant(together).apply_wrench(together.all, wrenches, steps=40)
    for world in range(5):
        alone = worlds_at(poses[[world]])
        Plant(alone).apply_wrench(alone.all, wrenches[[world]], steps=40)
        assert np.array_equal(alone.states[0], together.states[world])
    scene = together.scene
    data = mujoco.MjData(scene.model)
    mujoco.mj_setState(scene.model, data, scene.states_at(poses[[2]])[0], Scene.STATE)
    data.ctrl[scene.wrench_actuators] = wrenches[2]
    mujoco.mj_step(scene.model, data, nstep=40)
    state = np.empty(scene.state_size)
    mujoco.mj_getState(scene.model, data, state, Scene.STATE)
    assert state[0] == together.states[2, 0]  # the same clock
    assert np.abs(state - together.states[2]).max() < 1e-14


def test_worlds_in_several_models_step_as_alone():
    """More worlds than one stepping model holds: each model's bodies step as alone, bit for bit."""
    count = BODIES_PER_MODEL + 2
    poses = random_poses(np.random.default_rng(6), count)
    wrenches = np.random.default_rng(7).normal(size=(count, 6)) * [0.5, 0.5, 0.5, 0.01, 0.01, 0.01]
    together = worlds_at(poses)
    some = np.array([0, 5, BODIES_PER_MODEL, count - 1])
    Plant(together).apply_wrench(some, wrenches[some], steps=20)
    for world in some:
        alone = worlds_at(poses[[world]])
        Plant(alone).apply_wrench(alone.all, wrenches[[world]], steps=20)
        assert np.array_equal(alone.states[0], together.states[world])
    assert np.array_equal(together.time(together.all) > 0, np.isin(together.all, some))


def test_an_rk4_scene_is_refused():
    """mj_step1 / mj_step2 integrate RK4 by Euler: a scene set to RK4 is refused, not stepped otherwise."""
    scene = Scene(PolyhedronFace(), CAMERA)
    scene.spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    with pytest.raises(ValueError, match="RK4"):
        BodyBatch(scene, 1)


def test_a_subset_of_worlds_steps_and_the_others_stand_still():
    worlds = worlds_at(random_poses(np.random.default_rng(5), 4))
    before = worlds.states.copy()
    Plant(worlds).apply_wrench(np.array([1, 3]), np.ones((2, 6)) * 0.1, steps=10)
    assert np.array_equal(worlds.states[[0, 2]], before[[0, 2]])
    assert np.allclose(worlds.time(worlds.all), [0.0, 0.01, 0.0, 0.01])


def test_constant_wrench_matches_newton_euler():
    body = BodyParams(mass=2.0, inertia=(0.02, 0.03, 0.04), linear_damping=0.0, angular_damping=0.0)
    start = one(Pose(rot_x(0.3), [0.1, 0.0, 1.0]))
    worlds = worlds_at(start, body=body)
    force = np.array([0.4, -0.2, 0.6])
    Plant(worlds).apply_wrench(worlds.all, np.concatenate([force, np.zeros(3)])[None], steps=1000)
    # m a = F: after 1 s from rest, v = F t / m in the (non-rotating) body frame.
    twist = worlds.truth(worlds.all).twist[0]
    assert np.allclose(twist[:3], force / body.mass, atol=1e-6) and np.allclose(twist[3:], 0.0, atol=1e-12)
    worlds.reset(start)
    torque = np.array([0.0, 0.0, 0.02])  # about a principal axis: no gyroscopic coupling
    Plant(worlds).apply_wrench(worlds.all, np.concatenate([np.zeros(3), torque])[None], steps=1000)
    # I alpha = tau: w = tau t / I.
    assert np.allclose(worlds.truth(worlds.all).twist[0, 3:], torque / np.array(body.inertia), atol=1e-6)
    assert np.isclose(worlds.time(worlds.all)[0], 1.0)


def test_instantaneous_acceleration_is_wrench_over_mass_and_inertia():
    body = BodyParams(mass=1.5, inertia=(0.01, 0.02, 0.03), linear_damping=0.0, angular_damping=0.0)
    worlds = worlds_at(one(Pose(axis_angle_to_matrix([1, 2, 3], 0.7), [0.0, 0.1, 1.2])), body=body)
    wrench = np.array([0.3, 0.1, -0.2, 0.01, -0.02, 0.005])
    data = worlds.load(0)
    data.ctrl[worlds.scene.wrench_actuators] = wrench
    mujoco.mj_forward(worlds.scene.model, data)
    R = worlds.camera_pose(worlds.all).R[0]
    assert np.allclose(R.T @ data.qacc[:3], wrench[:3] / body.mass, atol=1e-9)
    assert np.allclose(data.qacc[3:], wrench[3:] / np.array(body.inertia), atol=1e-9)


@pytest.mark.parametrize("mass,damping", [(1.0, 2.0), (3.0, 1.5)])
def test_damping_decays_with_time_constant_m_over_b(mass, damping):
    body = BodyParams(mass=mass, linear_damping=damping)
    worlds = worlds_at(one(Pose(np.eye(3), [0, 0, 1.0])), body=body)
    worlds.set_twist(worlds.all, np.array([[1.0, 0, 0, 0, 0, 0]]))
    tau = mass / damping
    Plant(worlds).apply_wrench(worlds.all, np.zeros((1, 6)), steps=int(round(tau / body.dt)))
    # After one time constant the speed is 1/e of the start, within 1 %.
    assert abs(worlds.truth(worlds.all).twist[0, 0] - np.exp(-1.0)) / np.exp(-1.0) < 0.01


def test_kinematic_mode_follows_constant_twists_exactly():
    starts = Pose(np.stack([rot_x(0.2), rot_z(-0.4)]), [[0.05, -0.1, 1.5], [0.0, 0.2, 0.9]])
    worlds = worlds_at(starts, TruncatedPyramid())
    camera_start = worlds.camera_pose(worlds.all)
    twists = np.array([[0.1, -0.05, 0.2, 0.3, -0.2, 0.4], [0.0, 0.0, -0.1, 0.0, 1e-10, 0.0]])
    plant = Plant(worlds, mode="kinematic")
    for _ in range(10):
        plant.track_twist(worlds.all, twists, steps=50)
    expected = camera_start @ se3_exp(twists * 0.5)
    got = worlds.camera_pose(worlds.all)
    assert np.allclose(got.R, expected.R, atol=1e-12) and np.allclose(got.d, expected.d, atol=1e-12)
    assert np.allclose(worlds.truth(worlds.all).twist, twists, atol=1e-15)
    assert np.allclose(worlds.time(worlds.all), 0.5)


def test_velocity_loop_tracks_a_commanded_twist():
    worlds = worlds_at(one(Pose(np.eye(3), [0, 0, 1.0])))
    twist = np.array([[0.05, -0.02, 0.1, 0.2, -0.1, 0.3]])
    Plant(worlds).track_twist(worlds.all, twist, steps=500)
    assert np.allclose(worlds.truth(worlds.all).twist, twist, atol=1e-4)


def test_velocity_loop_feedback_acts_in_the_body_frame_of_an_anisotropic_body():
    """The loop's -K v is joint damping: body-frame only if the free joint's angular dofs are body-frame
    (with an anisotropic K, a world-frame damping would settle on another twist)."""
    body = BodyParams(mass=2.0, inertia=(0.02, 0.03, 0.045), linear_damping=1.0, angular_damping=0.05)
    worlds = worlds_at(one(Pose(rot_z(0.7) @ rot_x(0.5), [0.1, 0.0, 1.0])), body=body)
    twist = np.array([[0.04, -0.03, 0.02, 0.3, -0.2, 0.25]])
    Plant(worlds).track_twist(worlds.all, twist, steps=600)
    assert np.allclose(worlds.truth(worlds.all).twist, twist, atol=1e-5)
    assert np.array_equal(worlds.scene.camera_damping, worlds.scene.body_damping)


def test_feed_forward_holds_a_twist_against_damping_and_rotation():
    """At the commanded twist the loop's feedback vanishes: the feed-forward alone must keep v and w constant,
    i.e. make MuJoCo's acceleration of the free body zero."""
    body = BodyParams(mass=2.0, inertia=(0.02, 0.03, 0.045), linear_damping=1.0, angular_damping=0.05)
    worlds = worlds_at(one(Pose(rot_z(0.7), [0.1, 0.0, 1.0])), body=body)
    twist = np.array([[0.04, -0.03, 0.02, 0.3, -0.2, 0.25]])
    worlds.set_twist(worlds.all, twist)
    data = worlds.load(0)
    data.ctrl[worlds.scene.wrench_actuators] = Plant(worlds).feed_forward(twist)[0]
    mujoco.mj_forward(worlds.scene.model, data)
    R = worlds.camera_pose(worlds.all).R[0]
    body_linear_acceleration = R.T @ data.qacc[:3] + np.cross(twist[0, :3], twist[0, 3:])  # d(R^T v_world)/dt
    assert np.allclose(body_linear_acceleration, 0.0, atol=1e-12) and np.allclose(data.qacc[3:], 0.0, atol=1e-12)


def test_kinematic_plant_refuses_a_wrench():
    worlds = worlds_at(one(Pose(np.eye(3), [0, 0, 1.0])))
    with pytest.raises(ValueError, match="kinematic"):
        Plant(worlds, mode="kinematic").apply_wrench(worlds.all, np.zeros((1, 6)))


def test_velocity_servo_lets_go_after_tracking():
    body = BodyParams(mass=1.0, linear_damping=2.0)
    worlds = worlds_at(one(Pose(np.eye(3), [0, 0, 1.0])), body=body)
    plant = Plant(worlds)
    plant.track_twist(worlds.all, np.array([[0.1, 0.0, 0.0, 0.0, 0.0, 0.0]]), steps=300)
    start = worlds.truth(worlds.all).twist[0, 0]
    tau = body.mass / body.linear_damping
    plant.apply_wrench(worlds.all, np.zeros((1, 6)), steps=int(round(tau / body.dt)))
    assert np.isclose(worlds.truth(worlds.all).twist[0, 0], start * np.exp(-1.0), rtol=2e-3)


def test_a_body_takes_a_plates_rounded_inertia_and_refuses_one_no_rigid_body_has():
    """Iz = Ix + Iy over by rounding (a thin plate) is the sum, as MuJoCo needs; beyond rounding it is refused (the
    first version of that clamp made (1, 0.01, 0.01) a body 50 times lighter about x, without a word)."""
    plate = (0.25 * 0.05**2 / 12, 0.25 * 0.08**2 / 12, 0.25 * (0.05**2 + 0.08**2) / 12)
    assert plate[2] > plate[0] + plate[1]  # in floating point
    body = BodyParams(inertia=plate)
    assert body.inertia[2] == plate[0] + plate[1] and body.inertia[:2] == plate[:2]
    assert BodyParams(inertia=(0.02, 0.03, 0.045)).inertia == (0.02, 0.03, 0.045)
    with pytest.raises(ValueError, match=r"principal inertias \[1.0, 0.01, 0.01\] are not a rigid body's"):
        BodyParams(inertia=(1.0, 0.01, 0.01))
