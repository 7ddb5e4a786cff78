"""MuJoCo scene: the target fixed in the world and a free-floating camera body.

Frames. The world frame is the target's body frame (the target is fixed at the
origin, eye-in-hand servoing). The camera *body* frame is the OpenCV camera
frame (x right, y down, z forward), so body wrenches and twists are camera-frame
quantities. MuJoCo cameras look along their own -z with +y up; the MuJoCo
camera element sits in the body rotated by pi about x. That rotation
(:data:`MUJOCO_CAMERA_IN_BODY`) is the one place where the two conventions meet.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from vsim.camera import Camera
from vsim.math.se3 import Pose, matrix_to_quat, quat_to_matrix
from vsim.targets import Geom, Target

#: MuJoCo camera frame in the camera body (OpenCV) frame: a rotation by pi about x.
MUJOCO_CAMERA_IN_BODY = np.array([0.0, 1.0, 0.0, 0.0])
#: Geom group of the camera body's own shell: hidden when rendering through the camera.
CAMERA_SHELL_GROUP = 3
_SENSOR_PIXEL = 1e-5  # metres per pixel of the virtual sensor; only ratios matter

CAMERA_BODY = "camera"
CAMERA_NAME = "eye"
OVERVIEW_CAMERA = "overview"
WRENCH_SITE = "wrench_site"


@dataclass(frozen=True)
class BodyParams:
    """Mass properties and damping of the free-floating camera body."""

    mass: float = 1.0
    inertia: tuple[float, float, float] = (0.01, 0.01, 0.01)
    linear_damping: float = 2.0
    angular_damping: float = 0.02
    dt: float = 0.001
    gravity: bool = False


def _quat_from_z(axis: np.ndarray) -> np.ndarray:
    """A quaternion whose rotation takes e3 to ``axis``."""
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, axis)
    c = float(z @ axis)
    if np.linalg.norm(v) < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0]) if c > 0 else np.array([0.0, 1.0, 0.0, 0.0])
    q = np.array([1.0 + c, *v])
    return q / np.linalg.norm(q)


def set_intrinsics(mj_camera, camera: Camera) -> None:
    """Give a MuJoCo camera element the intrinsics K of ``camera`` (not only fovy).

    MuJoCo's principal offset is measured from the sensor centre with the
    opposite sign of OpenCV's (cx, cy), and MuJoCo pixel centres sit at half
    integers; both are checked by rendering in the tests.
    """
    if abs(camera.skew) > 0:
        raise ValueError("camera.skew: MuJoCo cameras cannot render skewed pixels; use 0")
    px = _SENSOR_PIXEL
    mj_camera.resolution = [camera.width, camera.height]
    mj_camera.sensor_size = [camera.width * px, camera.height * px]
    mj_camera.focal_length = [camera.fx * px, camera.fy * px]
    mj_camera.principal_length = [
        -(camera.cx + 0.5 - camera.width / 2.0) * px,
        -(camera.cy + 0.5 - camera.height / 2.0) * px,
    ]


def _add_geom(body, geom: Geom, spec: mujoco.MjSpec, index: int) -> None:
    kinds = {
        "box": mujoco.mjtGeom.mjGEOM_BOX,
        "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
        "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
        "mesh": mujoco.mjtGeom.mjGEOM_MESH,
    }
    kwargs = dict(
        type=kinds[geom.kind],
        pos=list(geom.pos),
        quat=list(_quat_from_z(geom.normal)),
        rgba=list(geom.rgba),
        contype=0,
        conaffinity=0,
    )
    if geom.kind == "mesh":
        mesh = spec.add_mesh(name=f"target_mesh_{index}")
        mesh.uservert = np.asarray(geom.vertices, dtype=float).ravel().tolist()
        kwargs["meshname"] = mesh.name
    else:
        kwargs["size"] = list(geom.size) + [0.0] * (3 - len(geom.size))
    if geom.marker is not None:
        material = spec.add_material(name=f"marker_{geom.marker}", rgba=list(geom.rgba), emission=1.0)
        material.specular = 0.0
        material.shininess = 0.0
        kwargs["material"] = material.name
        kwargs["name"] = f"marker_{geom.marker}"
    body.add_geom(**kwargs)


def build_spec(target: Target, camera: Camera, body: BodyParams = BodyParams()) -> mujoco.MjSpec:
    """The MJCF scene as an :class:`mujoco.MjSpec` (compile it, or save it with ``to_xml``)."""
    spec = mujoco.MjSpec()
    spec.modelname = f"vsim_{target.kind}"
    spec.option.timestep = body.dt
    spec.option.gravity = [0.0, 0.0, -9.81] if body.gravity else [0.0, 0.0, 0.0]
    spec.visual.headlight.ambient = [0.45, 0.45, 0.45]
    spec.visual.headlight.diffuse = [0.5, 0.5, 0.5]
    spec.visual.global_.offwidth = max(camera.width, 640)
    spec.visual.global_.offheight = max(camera.height, 480)
    spec.stat.extent = 2.0
    spec.stat.center = [0.0, 0.0, 0.0]

    target_body = spec.worldbody.add_body(name="target", mass=1.0, inertia=[1.0, 1.0, 1.0])
    target_body.explicitinertial = True  # a static body: its inertia is never used
    for index, geom in enumerate(target.geoms()):
        _add_geom(target_body, geom, spec, index)
    spec.worldbody.add_light(
        name="key", pos=[0.0, 0.0, -3.0], dir=[0.0, 0.0, 1.0], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    )
    spec.worldbody.add_camera(
        name=OVERVIEW_CAMERA, pos=[2.2, -1.6, -2.4], mode=mujoco.mjtCamLight.mjCAMLIGHT_TARGETBODY,
        targetbody="target", fovy=50.0,
    )

    cam_body = spec.worldbody.add_body(
        name=CAMERA_BODY, mass=body.mass, inertia=list(body.inertia), ipos=[0.0, 0.0, 0.0]
    )
    cam_body.explicitinertial = True
    cam_body.add_freejoint(name="camera_free")
    shell = 0.03
    cam_body.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX, size=[shell, shell, shell], pos=[0, 0, -shell],
        rgba=[0.2, 0.2, 0.25, 1.0], group=CAMERA_SHELL_GROUP, contype=0, conaffinity=0, mass=0.0,
    )
    cam_body.add_geom(
        type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.6 * shell, 0.5 * shell, 0], pos=[0, 0, 0.5 * shell],
        rgba=[0.1, 0.1, 0.1, 1.0], group=CAMERA_SHELL_GROUP, contype=0, conaffinity=0, mass=0.0,
    )
    eye = cam_body.add_camera(name=CAMERA_NAME, quat=list(MUJOCO_CAMERA_IN_BODY))
    set_intrinsics(eye, camera)
    _add_body_actuators(spec, cam_body)
    return spec


def _add_body_actuators(spec: mujoco.MjSpec, cam_body) -> None:
    """Six motors ``wrench_i`` on a site at the camera body origin, acting along the body axes: their
    controls are the body wrench (force, torque) in the camera frame, so MuJoCo holds a body-frame
    wrench through many physics steps by itself."""
    cam_body.add_site(name=WRENCH_SITE, pos=[0.0, 0.0, 0.0], quat=[1.0, 0.0, 0.0, 0.0], group=CAMERA_SHELL_GROUP)
    for axis in range(6):
        gear = [0.0] * 6
        gear[axis] = 1.0
        spec.add_actuator(
            name=f"wrench_{axis}", trntype=mujoco.mjtTrn.mjTRN_SITE, target=WRENCH_SITE, gear=gear,
            ctrllimited=mujoco.mjtLimited.mjLIMITED_FALSE,
        )


def skip_empty_constraint_phases(model: mujoco.MjModel) -> None:
    """Turn off MuJoCo's collision and constraint phases where the scene can have neither (no geom
    collides; no joint limit, equality, friction loss or tendon): the same physics, a faster mj_step."""
    if (
        model.geom_contype.any() or model.geom_conaffinity.any() or model.neq or model.ntendon
        or model.jnt_limited.any() or model.dof_frictionloss.any()
    ):
        return
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT) | int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)


class Scene:
    """A compiled scene and the conversions between the camera body's state and poses.

    The target is fixed at the world origin (the world frame is the target frame), so the camera
    body's pose in the world is the inverse of H = (R, d), the target in the camera. A state is
    MuJoCo's ``mjSTATE_FULLPHYSICS`` vector (time, qpos, qvel, ...); the conversions take the
    camera body's qpos (n, 7) and qvel (n, 6) rows. ``data`` is one MjData of the model, for
    rendering and viewing one world (:meth:`load`). MuJoCo's collision and constraint phases are
    off when the scene has nothing for them to find.
    """

    STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS

    def __init__(self, target: Target, camera: Camera, body: BodyParams = BodyParams()):
        self.target = target
        self.camera = camera
        self.body = body
        self.spec = build_spec(target, camera, body)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        joint = self.model.joint("camera_free")
        self.body_damping = np.repeat([float(body.linear_damping), float(body.angular_damping)], 3)
        self.camera_damping = self.model.dof_damping[int(joint.dofadr[0]) : int(joint.dofadr[0]) + 6]  # a view
        self.camera_damping[:] = self.body_damping
        first_wrench = self.model.actuator("wrench_0").id
        self.wrench_actuators = slice(first_wrench, first_wrench + 6)
        skip_empty_constraint_phases(self.model)
        self.state_size = mujoco.mj_stateSize(self.model, self.STATE)
        time_size = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_TIME)
        qpos_start = time_size + int(joint.qposadr[0])
        qvel_start = time_size + self.model.nq + int(joint.dofadr[0])
        self.qpos_columns = slice(qpos_start, qpos_start + 7)  # the camera body's qpos in a state
        self.qvel_columns = slice(qvel_start, qvel_start + 6)
        mujoco.mj_resetData(self.model, self.data)
        self.rest_state = np.empty(self.state_size)  # the state after mj_resetData
        mujoco.mj_getState(self.model, self.data, self.rest_state, self.STATE)

    def states_at(self, target_in_camera: Pose) -> np.ndarray:
        """States (n, state_size) at rest, at time 0, with the target at the poses (n,) in the camera."""
        states = np.tile(self.rest_state, (len(target_in_camera), 1))
        states[:, self.qpos_columns] = camera_qpos(target_in_camera.inverse())
        return states

    def load(self, state: np.ndarray) -> mujoco.MjData:
        """``data`` set to one world's state, its derived quantities computed (mj_forward)."""
        mujoco.mj_setState(self.model, self.data, state, self.STATE)
        mujoco.mj_forward(self.model, self.data)
        return self.data


def camera_qpos(camera_in_world: Pose) -> np.ndarray:
    """The camera bodies' qpos (n, 7) (position, quaternion w x y z) at poses (n,) in the world. With the
    target at the world origin, the camera at H (the target in the camera) is at H^-1 = (R^T, -R^T d)."""
    return np.concatenate([camera_in_world.d, matrix_to_quat(camera_in_world.R)], axis=-1)


def camera_in_world(qpos: np.ndarray) -> Pose:
    """The camera bodies' poses in the world from their qpos (n, 7)."""
    return Pose(quat_to_matrix(qpos[..., 3:]), qpos[..., :3])


def body_twist(camera_in_world: Pose, qvel: np.ndarray) -> np.ndarray:
    """The camera bodies' twists (v, w) in their own frames (n, 6): a free joint's qvel holds the linear
    velocity in the world and the angular velocity in the body, so v = R^T v_world."""
    v = np.einsum("...ji,...j->...i", camera_in_world.R, qvel[..., :3])
    return np.concatenate([v, qvel[..., 3:]], axis=-1)


def joint_velocity(qpos: np.ndarray, twist: np.ndarray) -> np.ndarray:
    """The free joint's qvel (n, 6) for body twists (n, 6): (R v, w)."""
    R = quat_to_matrix(qpos[..., 3:])
    return np.concatenate([np.einsum("...ij,...j->...i", R, twist[..., :3]), twist[..., 3:]], axis=-1)
