"""MuJoCo scene: the target fixed in the world and a free-floating camera body.

Frames. The world frame is the target's body frame (the target is fixed at the
origin, eye-in-hand servoing). The camera *body* frame is the OpenCV camera
frame (x right, y down, z forward), so body wrenches and twists are camera-frame
quantities. MuJoCo cameras look along their own -z with +y up; the MuJoCo
camera element sits in the body rotated by pi about x. That rotation
(:data:`MUJOCO_CAMERA_IN_BODY`) is the one place where the two conventions meet.
"""
from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import mujoco
import numpy as np

from vsim.camera import Camera
from vsim.math.inertia import rigid_inertia
from vsim.math.se3 import Pose, matrix_to_quat, quat_to_matrix
from vsim.resources import asset_path, assets_dir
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


def written_inertia(inertia) -> list[float]:
    """Principal inertias at MuJoCo's 6 significant digits (as an MJCF file holds them) that still make a rigid
    body: rounding took a plate's [5.208333e-05, 1.333333e-04, 1.854166e-04] to 5.20833e-05 + 0.000133333 <
    0.000185417, which MuJoCo refuses to load; the largest is rounded down to the others' sum then."""
    written = [float(f"{value:.6g}") for value in inertia]
    largest = int(np.argmax(written))
    others = sum(value for axis, value in enumerate(written) if axis != largest)
    value = float(f"{min(written[largest], others):.6g}")
    while value > others:  # the sum rounded up: one unit of the 6th digit down
        value = float(f"{value - 10.0 ** (math.floor(math.log10(value)) - 5):.6g}")
    written[largest] = value
    return written


@dataclass(frozen=True)
class BodyParams:
    """Mass properties and damping of the free-floating camera body (no gravity: the camera floats, as a robot holding
    it would keep it; the scenes' files say gravity 0 too)."""

    mass: float = 1.0
    inertia: tuple[float, float, float] = (0.01, 0.01, 0.01)
    linear_damping: float = 2.0
    angular_damping: float = 0.02
    dt: float = 0.001

    def __post_init__(self):
        object.__setattr__(self, "inertia", tuple(rigid_inertia(self.inertia)))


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


#: Where the MJCF scenes live: assets/<target kind>.xml, with their textures in assets/textures/.
ASSET_DIR = assets_dir()
#: The backdrop: a textured wall this far behind the target (m), facing it, so the eye sees a lit scene
#: (and the marked sphere's outline has a background to stand out from).
BACKDROP_DISTANCE = 1.5
BACKDROP_HALF_SIZE = 12.0
_GEOM_TYPES = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "mesh": mujoco.mjtGeom.mjGEOM_MESH,
}
#: The camera body's joints: three slides along the world axes and a ball, so the MJCF states the
#: linear and the angular damping apart (a free joint has one damping for its six dofs); the qpos
#: (position, quaternion w x y z) and qvel (world linear, body angular velocity) are a free joint's.
SLIDE_JOINTS = ("camera_x", "camera_y", "camera_z")
BALL_JOINT = "camera_rotation"
#: A sheet's plate (Sheet.plate_vertices: the printed face's corners, then the back's): the printed face
#: wound to face away from the body, the back and the four sides; the print's texture coordinates on the
#: printed face (texel (0, 0) at its first corner), the back's at the image's corner (white paper).
_PLATE_FACES = (0, 2, 1, 0, 3, 2, 4, 5, 6, 4, 6, 7, 0, 1, 5, 0, 5, 4, 1, 2, 6, 1, 6, 5, 2, 3, 7, 2, 7, 6, 3, 0, 4, 3, 4, 7)
_PLATE_TEXCOORDS = (0, 0, 1, 0, 1, 1, 0, 1) + (0, 0) * 4


def asset_file(kind: str) -> Path:
    """The MJCF file of a target kind's scene (FileNotFoundError naming the folder where it is missing)."""
    return asset_path(f"{kind}.xml")


def scene_spec(target: Target, camera: Camera, body: BodyParams = BodyParams()) -> mujoco.MjSpec:
    """The scene of ``target`` as an :class:`mujoco.MjSpec`: its MJCF file in assets/, with the target's
    sizes and prints, the camera's intrinsics and the body's parameters set (:func:`configure`)."""
    spec = mujoco.MjSpec.from_file(str(asset_file(target.kind)))
    configure(spec, target, camera, body)
    return spec


def configure(spec: mujoco.MjSpec, target: Target, camera: Camera, body: BodyParams = BodyParams()) -> None:
    """Set every parameter a scenario chooses on the named elements of a scene spec: the time step (and gravity
    off), the camera body's mass, inertia and joint damping, the eye's intrinsics and the target's
    geometry and prints. On an asset file with the defaults it changes nothing (tests/test_assets.py)."""
    spec.option.timestep = body.dt
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.visual.global_.offwidth = max(camera.width, 640)
    spec.visual.global_.offheight = max(camera.height, 480)
    camera_body = spec.body(CAMERA_BODY)
    camera_body.mass = body.mass
    camera_body.inertia = list(body.inertia)
    for name in SLIDE_JOINTS:
        spec.joint(name).damping = [body.linear_damping, 0.0, 0.0]
    spec.joint(BALL_JOINT).damping = [body.angular_damping, 0.0, 0.0]
    set_intrinsics(spec.camera(CAMERA_NAME), camera)
    for geom in target.geoms():
        if spec.geom(geom.name) is None:  # a print the file's default target has none of (a face of 5 to 8 points)
            _add_geom(spec, spec.body("target"), geom)
        _configure_geom(spec, geom)


def _configure_geom(spec: mujoco.MjSpec, geom: Geom) -> None:
    element = spec.geom(geom.name)
    element.type = _GEOM_TYPES[geom.kind]
    element.pos = list(geom.pos)
    element.quat = list(_quat_from_z(geom.normal))
    if geom.kind == "mesh":
        mesh = spec.mesh(geom.name)
        mesh.uservert = np.asarray(geom.vertices, dtype=float).ravel().tolist()
        if geom.sheet is not None:
            mesh.userface = list(_PLATE_FACES)
            mesh.usertexcoord = list(_PLATE_TEXCOORDS)
            image = geom.sheet.image()
            texture = spec.texture(geom.name)
            texture.file = ""
            texture.height, texture.width, texture.nchannel = image.shape
            texture.data = image.tobytes()
    else:
        element.size = list(geom.size) + [0.0] * (3 - len(geom.size))
    spec.material(geom.name).rgba = list(geom.rgba)


def scene_skeleton(target: Target) -> mujoco.MjSpec:
    """The named elements of a target's scene, their values unset: what an asset file holds before
    :func:`configure` fills the values in (scripts/write_assets.py writes assets/ from it)."""
    spec = mujoco.MjSpec()
    spec.modelname = f"vsim_{target.kind}"
    spec.compiler.texturedir = "textures"
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT) | int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    spec.visual.headlight.ambient = [0.3, 0.3, 0.3]
    spec.visual.headlight.diffuse = [0.25, 0.25, 0.25]
    spec.stat.extent = 2.0
    spec.stat.center = [0.0, 0.0, 0.0]
    spec.add_texture(
        name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.62, 0.68, 0.74], rgb2=[0.2, 0.22, 0.26], width=256, height=1536,
    )
    spec.add_texture(name="backdrop", type=mujoco.mjtTexture.mjTEXTURE_2D, file="backdrop.png")
    backdrop = spec.add_material(name="backdrop", texrepeat=[2.0, 2.0], texuniform=True, specular=0.0, shininess=0.0)
    backdrop.textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = "backdrop"
    world = spec.worldbody
    world.add_geom(
        name="backdrop", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[BACKDROP_HALF_SIZE, BACKDROP_HALF_SIZE, 0.1],
        pos=[0.0, 0.0, BACKDROP_DISTANCE], quat=[0.0, 1.0, 0.0, 0.0], material="backdrop", contype=0, conaffinity=0,
    )
    world.add_light(
        name="key", pos=[0.0, 0.0, -3.0], dir=[0.0, 0.0, 1.0], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        diffuse=[0.4, 0.4, 0.4], castshadow=True,
    )
    world.add_light(
        name="fill", pos=[-1.5, -2.0, -2.5], dir=[0.45, 0.6, 0.75], type=mujoco.mjtLightType.mjLIGHT_SPOT,
        diffuse=[0.2, 0.2, 0.2], cutoff=60.0, castshadow=False,
    )
    world.add_camera(
        name=OVERVIEW_CAMERA, pos=[2.2, -1.6, -2.4], mode=mujoco.mjtCamLight.mjCAMLIGHT_TARGETBODY,
        targetbody="target", fovy=50.0,
    )
    target_body = world.add_body(name="target", mass=1.0, inertia=[1.0, 1.0, 1.0])
    target_body.explicitinertial = True  # a static body: its inertia is never used
    for geom in target.geoms():
        _add_geom(spec, target_body, geom)
    _add_camera_body(spec)
    return spec


def _add_geom(spec: mujoco.MjSpec, body, geom: Geom) -> None:
    material = spec.add_material(name=geom.name, specular=0.0, shininess=0.0)
    if geom.sheet is not None:
        spec.add_texture(name=geom.name, type=mujoco.mjtTexture.mjTEXTURE_2D, file=f"{spec.modelname[5:]}_{geom.name}.png")
        material.textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = geom.name
    kwargs = dict(name=geom.name, material=geom.name, contype=0, conaffinity=0)
    if geom.kind == "mesh":
        spec.add_mesh(name=geom.name, inertia=mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL)
        kwargs["meshname"] = geom.name
    body.add_geom(**kwargs)


def _add_camera_body(spec: mujoco.MjSpec) -> None:
    """The free-floating camera body: its joints, its shell (hidden from its own eye), the eye, and six
    motors on a site at its origin acting along its axes: their controls are the body wrench (force,
    torque) in the camera frame, which MuJoCo holds through many physics steps by itself."""
    camera_body = spec.worldbody.add_body(name=CAMERA_BODY, ipos=[0.0, 0.0, 0.0])
    camera_body.explicitinertial = True
    for name, axis in zip(SLIDE_JOINTS, np.eye(3)):
        camera_body.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=list(axis))
    camera_body.add_joint(name=BALL_JOINT, type=mujoco.mjtJoint.mjJNT_BALL)
    shell = 0.03
    camera_body.add_geom(
        name="camera_box", type=mujoco.mjtGeom.mjGEOM_BOX, size=[shell, shell, shell], pos=[0, 0, -shell],
        rgba=[0.2, 0.2, 0.25, 1.0], group=CAMERA_SHELL_GROUP, contype=0, conaffinity=0, mass=0.0,
    )
    camera_body.add_geom(
        name="camera_lens", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.6 * shell, 0.5 * shell, 0],
        pos=[0, 0, 0.5 * shell], rgba=[0.1, 0.1, 0.1, 1.0], group=CAMERA_SHELL_GROUP, contype=0, conaffinity=0, mass=0.0,
    )
    camera_body.add_camera(name=CAMERA_NAME, quat=list(MUJOCO_CAMERA_IN_BODY))
    camera_body.add_site(name=WRENCH_SITE, pos=[0.0, 0.0, 0.0], quat=[1.0, 0.0, 0.0, 0.0], group=CAMERA_SHELL_GROUP)
    for axis in range(6):
        gear = [0.0] * 6
        gear[axis] = 1.0
        spec.add_actuator(
            name=f"wrench_{axis}", trntype=mujoco.mjtTrn.mjTRN_SITE, target=WRENCH_SITE, gear=gear,
            ctrllimited=mujoco.mjtLimited.mjLIMITED_FALSE,
        )


def scene_files(spec: mujoco.MjSpec) -> tuple[str, dict[str, bytes]]:
    """A scene spec as MJCF text and its 2-D textures, PNG files by name, for the ``textures/`` folder beside
    the file (those :func:`configure` set as pixel data, and those read from files). MuJoCo reads the textures
    back as it writes the text: they are written to a scratch folder for it first. ``spec`` is left as it was
    (a copy of it points at the files). MuJoCo writes numbers to 6 significant digits: the camera body's inertias
    are given it as it will write them, rounded so that they still make a rigid body (:func:`written_inertia`), and
    the text is compiled once before it is returned."""
    source = Path(spec.modelfiledir) / spec.compiler.texturedir
    spec = spec.copy()
    camera_body = spec.body(CAMERA_BODY)
    camera_body.inertia = written_inertia(camera_body.inertia)
    textures: dict[str, bytes] = {}
    for texture in spec.textures:
        if texture.type == mujoco.mjtTexture.mjTEXTURE_2D and len(texture.data):
            image = np.frombuffer(bytes(texture.data), dtype=np.uint8).reshape(texture.height, texture.width, texture.nchannel)
            name = f"{spec.modelname[5:]}_{texture.name}.png"
            textures[name] = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))[1].tobytes()
            texture.data = b""
            texture.file = name
        elif texture.file and spec.modelfiledir:
            textures[texture.file] = (source / texture.file).read_bytes()
    with tempfile.TemporaryDirectory(prefix="vsim-scene-") as scratch:
        folder = Path(scratch) / spec.compiler.texturedir
        folder.mkdir()
        for name, data in textures.items():
            (folder / name).write_bytes(data)
        spec.modelfiledir = scratch
        text = spec.to_xml()
        (Path(scratch) / "scene.xml").write_text(text)
        mujoco.MjModel.from_xml_path(str(Path(scratch) / "scene.xml"))  # ValueError (MuJoCo's) if it would not load
        return text, textures


def add_keyframe(spec: mujoco.MjSpec, name: str, state: np.ndarray) -> None:
    """A keyframe ``name`` in ``spec`` holding ``state``, a state (``Scene.STATE``) of its model: MuJoCo's viewer
    loads it with Load key, ``mj_resetDataKeyframe`` in code. It replaces a keyframe of that name (one a scene's
    MJCF file brings along)."""
    for key in [key for key in spec.keys if key.name == name]:
        spec.delete(key)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_setState(model, data, state, Scene.STATE)
    spec.add_key(name=name, time=data.time, qpos=data.qpos, qvel=data.qvel, act=data.act, ctrl=data.ctrl)


def write_scene(spec: mujoco.MjSpec, path: Path) -> None:
    """Write a scene spec as MJCF to ``path``, its textures beside it in ``textures/`` (:func:`scene_files`)."""
    path = Path(path)
    xml, textures = scene_files(spec)
    folder = path.parent / spec.compiler.texturedir
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in textures.items():
        (folder / name).write_bytes(data)
    path.write_text(xml)


class Scene:
    """A compiled scene and the conversions between the camera body's state and poses.

    The target is fixed at the world origin (the world frame is the target frame), so the camera
    body's pose in the world is the inverse of H = (R, d), the target in the camera. A state is
    MuJoCo's ``mjSTATE_FULLPHYSICS`` vector (time, qpos, qvel, ...); the conversions take the
    camera body's qpos (n, 7) and qvel (n, 6) rows. ``data`` is one MjData of the model, for
    rendering and viewing one world (:meth:`load`). The model is the target's MJCF file in
    assets/ with the scenario's parameters set (:func:`scene_spec`); its collision and constraint
    phases are off (the MJCF says so: nothing in the scene collides).
    """

    STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS

    def __init__(self, target: Target, camera: Camera, body: BodyParams = BodyParams()):
        self.target = target
        self.camera = camera
        self.body = body
        self.spec = scene_spec(target, camera, body)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        joint = self.model.joint(SLIDE_JOINTS[0])  # the first of the camera body's four joints: 7 qpos, 6 dofs
        self.body_damping = np.repeat([float(body.linear_damping), float(body.angular_damping)], 3)
        self.camera_damping = self.model.dof_damping[int(joint.dofadr[0]) : int(joint.dofadr[0]) + 6]  # a view
        first_wrench = self.model.actuator("wrench_0").id
        self.wrench_actuators = slice(first_wrench, first_wrench + 6)
        self.state_size = mujoco.mj_stateSize(self.model, self.STATE)
        time_size = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_TIME)
        qpos_start = time_size + int(joint.qposadr[0])
        qvel_start = time_size + self.model.nq + int(joint.dofadr[0])
        self.qpos_columns = slice(qpos_start, qpos_start + 7)  # the camera body's qpos in a state
        self.qvel_columns = slice(qvel_start, qvel_start + 6)
        mujoco.mj_resetData(self.model, self.data)
        self.rest_state = np.empty(self.state_size)  # the state after mj_resetData
        mujoco.mj_getState(self.model, self.data, self.rest_state, self.STATE)

    def eye_model(self, camera: Camera) -> mujoco.MjModel:
        """The scene's model with its eye rendering the pinhole image of ``camera`` (its intrinsics), all else
        the same: a lens with distortion sees beyond the sensor's pinhole image (vsim.sensing.effects)."""
        spec = self.spec.copy()
        set_intrinsics(spec.camera(CAMERA_NAME), camera)
        return spec.compile()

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
    """The camera bodies' twists (v, w) in their own frames (n, 6): the joints' qvel holds the linear
    velocity in the world (the slides) and the angular velocity in the body (the ball), so v = R^T v_world."""
    v = np.einsum("...ji,...j->...i", camera_in_world.R, qvel[..., :3])
    return np.concatenate([v, qvel[..., 3:]], axis=-1)


def joint_velocity(qpos: np.ndarray, twist: np.ndarray) -> np.ndarray:
    """The camera joints' qvel (n, 6) for body twists (n, 6): (R v, w)."""
    R = quat_to_matrix(qpos[..., 3:])
    return np.concatenate([np.einsum("...ij,...j->...i", R, twist[..., :3]), twist[..., 3:]], axis=-1)
