"""N worlds on MuJoCo Warp: the camera bodies as Warp worlds, stepped and rendered as one batch.

The ``warp`` extra (``pip install mujoco-warp``). :class:`WarpWorlds` is
:class:`~vsim.sim.worlds.Worlds` with its physics on a Warp device: the scene's model is put on the
device once (``mujoco_warp.put_model``), the N world states are N Warp worlds
(``make_data(nworld=N)``), and a control period is ``mujoco_warp.step`` of every world at once.
The host keeps each world's state row (float64) as the CPU backend does, so everything above the
physics (sensors, laws, rewards, metrics) is the same numpy code over the same rows: a step
uploads the rows (``set_state``), steps them on the device and reads them back (``get_state``),
two transfers of N x 14 numbers.

The features are placed in the camera on the device, by MuJoCo itself: the device model is the scene's
with a site at each of the target's feature points and a ``framepos`` sensor of it in the eye camera's
frame, so :meth:`WarpWorlds.truth` reads the points (N x P x 3) from MuJoCo Warp's sensor data, turns
them from MuJoCo's camera axes into vsim's (the eye's pose in the body, vsim.sim.scene) and projects them
by the camera's one projection (``Camera.project_in_front``: K, the ideal pixels the host's truth holds too);
the visibility flags, FOV and self-occlusion, stay the host's (vsim.sensing.analytic). MuJoCo's own
``camprojection`` sensor is not used: it puts the principal point at the sensor's centre whatever the
eye's intrinsics say (MuJoCo 4.2; 39.6 px off along x for a camera with cx 281.9 in a 643 px image), where
its renderer draws it where they say. MuJoCo Warp computes in float32, so a world's states agree with
the CPU backend's to float32 rounding, a gap that grows with the run (tests/test_warp_backend.py states the
tolerances of its short runs: 2e-7 in reward over 24 env steps; random wrenches over 200 steps of 4 envs
reached 1.8e-5 in reward and 3.5e-5 in the features, every termination the same); time is
kept on the host, in float64, as MuJoCo C advances it, so frame clocks and the convergence hold
count the same steps on both backends.

:meth:`WarpWorlds.eye_images` renders every world's eye camera with MuJoCo Warp's batched
ray-traced renderer (``create_render_context`` / ``render`` / ``get_rgb``) at any image size, the
camera's whole field of view drawn into it as MuJoCo's renderer draws it (:func:`eye_stretched_to`). Warp runs on the first CUDA
device when there is one, else on the CPU device (slowly: each of ``step``'s kernels is a
CPU loop), which is how the suite tests it.
"""
from __future__ import annotations

import copy

import mujoco
import numpy as np

from vsim.math.se3 import quat_to_matrix
from vsim.sim.scene import CAMERA_NAME, CAMERA_SHELL_GROUP, MUJOCO_CAMERA_IN_BODY, Scene
from vsim.sim.worlds import TrueState, Worlds

try:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # no banner, no line per compiled kernel
    import mujoco_warp as mjw
except ImportError as error:  # pragma: no cover - the extra is missing
    raise ImportError("backend='warp' needs MuJoCo Warp: pip install -e '.[warp]' in vsim's checkout (or pip install mujoco-warp)") from error

_STATE = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
#: The geom groups the eye sees: every group but the camera body's own shell.
EYE_GROUPS = [group for group in range(6) if group != CAMERA_SHELL_GROUP]


def warp_device() -> str:
    """The Warp device the worlds live on: the first CUDA device, else the CPU."""
    wp.init()
    return str(wp.get_preferred_device())


class WarpWorlds(Worlds):
    """N copies of a scene's state, stepped as MuJoCo Warp worlds on one device (rows of ``states`` on the host)."""

    def __init__(self, scene: Scene, count: int):
        super().__init__(scene, count)
        self.device = warp_device()
        self.host_model = feature_model(scene)
        with wp.ScopedDevice(self.device):
            self.model = mjw.put_model(self.host_model)
            self.data = mjw.make_data(self.host_model, nworld=count)
            self._device_states = wp.zeros((count, scene.state_size), dtype=float)
        self._damping = scene.model.dof_damping.copy()  # what the device model holds
        self._contexts: dict[tuple[int, int], tuple] = {}

    def step(self, worlds: np.ndarray, wrench: np.ndarray, steps: int) -> None:
        """Advance ``worlds`` by ``steps`` physics steps on the device, the camera bodies' wrenches (n, 6) held in their
        own frames by the scene's six motors (a Warp world holds one camera body, so their site transmission costs what
        it costs one body). Every Warp world steps (the others' results are dropped); time advances on the
        host, as in MuJoCo C. A world whose last step's acceleration is not finite or beyond mjMAXVAL (or whose state
        is not finite), where MuJoCo C stops a world, keeps its state from before the call, as on the CPU backend."""
        controls = np.zeros((self.count, self.scene.model.nu), dtype=np.float32)
        controls[worlds, self.scene.wrench_actuators] = wrench
        with wp.ScopedDevice(self.device):
            self._sync_damping()
            self._upload(self.states)
            self.data.ctrl.assign(controls)
            for _ in range(steps):
                mjw.step(self.model, self.data)
            moved = self._download()
            accelerations = self.data.qacc.numpy()  # the last step's: one transfer, not one a step
        bad = ~((np.abs(accelerations) <= mujoco.mjMAXVAL).all(axis=1) & np.isfinite(moved).all(axis=1))
        time = self.states[worlds, 0]
        for _ in range(steps):
            time = time + self.scene.model.opt.timestep
        keep = ~bad[worlds]  # a world MuJoCo C would stop keeps its state from before the call (Worlds.step)
        self.states[worlds[keep]] = moved[worlds[keep]]
        self.states[worlds[keep], 0] = time[keep]

    def truth(self, worlds: np.ndarray) -> TrueState:
        """The true state of ``worlds``, the features' pixels the projection of the points MuJoCo Warp's sensors
        place in the camera (NaN behind it)."""
        truth = super().truth(worlds)
        with wp.ScopedDevice(self.device):
            self._upload(self.states)
            mjw.fwd_position(self.model, self.data)
            mjw.sensor_pos(self.model, self.data)
            sensed = self.data.sensordata.numpy()[worlds].astype(float)
        pixels, _, _ = self.scene.camera.project_in_front(sensed_points_in_camera(sensed))
        return truth._replace(view=truth.view._replace(pixels=pixels))

    def eye_images(self, worlds: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        """The eye views of ``worlds`` (n, height, width, 3) uint8, every world rendered in one batch."""
        width, height = size
        with wp.ScopedDevice(self.device):
            context, rgb = self._context(size)
            self._upload(self.states)
            mjw.kinematics(self.model, self.data)
            mjw.camlight(self.model, self.data)
            mjw.refit_bvh(self.model, self.data, context)
            mjw.render(self.model, self.data, context)
            mjw.get_rgb(context, 0, rgb)
            images = rgb.numpy()
        return np.rint(images[worlds] * 255.0).astype(np.uint8).reshape(len(worlds), height, width, 3)

    # -- pieces ----------------------------------------------------------------------------------
    def _upload(self, states: np.ndarray) -> None:
        self._device_states.assign(states.astype(np.float32))
        mjw.set_state(self.model, self.data, self._device_states, _STATE)

    def _download(self) -> np.ndarray:
        mjw.get_state(self.model, self.data, self._device_states, _STATE)
        return self._device_states.numpy().astype(float)

    def _sync_damping(self) -> None:
        """The device model's joint damping set to the host model's (the plant's velocity loop changes it)."""
        damping = self.scene.model.dof_damping
        if not np.array_equal(damping, self._damping):
            self.model.dof_damping.assign(damping.astype(np.float32).reshape(self.model.dof_damping.shape))
            self._damping = damping.copy()

    def _context(self, size: tuple[int, int]) -> tuple:
        """The render context of the eye camera at ``size`` (made on first use) and its RGB output array."""
        if size not in self._contexts:
            width, height = size
            context = mjw.create_render_context(
                eye_stretched_to(self.host_model, size), nworld=self.count, cam_res=(width, height), render_rgb=True,
                render_depth=False,
                use_shadows=False, enabled_geom_groups=EYE_GROUPS, cam_active=[CAMERA_NAME],
            )
            self._contexts[size] = (context, wp.zeros((self.count, height, width), dtype=wp.vec3))
        return self._contexts[size]


def eye_stretched_to(model: mujoco.MjModel, size: tuple[int, int]) -> mujoco.MjModel:
    """A copy of ``model`` whose eye sensor has the aspect of an image ``size`` (width, height), its field of view
    kept (the sensor's width, focal length and principal offset along x scaled alike). MuJoCo's OpenGL renderer
    draws the whole sensor into an image of any aspect, stretched to it; MuJoCo Warp's crops the sensor to the
    image's aspect (an 84 x 84 image of a 4:3 eye showed its middle 480 x 480 pixels, 4/3 too wide). Its rays
    are made from the model when the render context is."""
    stretched = copy.copy(model)
    eye = stretched.camera(CAMERA_NAME).id
    width, height = size
    sensor_width, sensor_height = stretched.cam_sensorsize[eye]
    stretch = (width / height) / (sensor_width / sensor_height)
    stretched.cam_sensorsize[eye, 0] *= stretch
    stretched.cam_intrinsic[eye, [0, 2]] *= stretch  # fx and the principal offset along x, as lengths on the sensor
    return stretched


def feature_model(scene: Scene) -> mujoco.MjModel:
    """The scene's model with MuJoCo's placement of each feature point in the eye camera: a site per point (in the
    world frame, which is the target frame: the target is fixed at the origin) and a framepos sensor of it in the
    eye camera's frame (its data: the points (x, y, z) in MuJoCo's camera axes, in order,
    :func:`sensed_points_in_camera`). Sites and sensors add no state; the joint damping and disabled phases are the
    scene model's."""
    spec = scene.spec.copy()
    for index, point in enumerate(np.asarray(scene.target.points, dtype=float).tolist()):
        site = f"feature_{index}"
        spec.worldbody.add_site(name=site, pos=point)
        spec.add_sensor(
            name=f"{site}_in_eye", type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=site, reftype=mujoco.mjtObj.mjOBJ_CAMERA, refname=CAMERA_NAME,
        )
    model = spec.compile()
    model.dof_damping[:] = scene.model.dof_damping
    model.opt.disableflags = scene.model.opt.disableflags
    if mujoco.mj_stateSize(model, _STATE) != scene.state_size or model.nu != scene.model.nu:
        raise ValueError("feature_model: the sites and sensors changed the scene's state")
    return model


def sensed_points_in_camera(sensordata: np.ndarray) -> np.ndarray:
    """feature_model's sensor data (n, 3P) as the points (n, P, 3) in vsim's camera frame (x right, y down, z
    forward): MuJoCo's eye axes turned by the eye's orientation in the camera body, whose frame is vsim's."""
    in_eye = sensordata.reshape(len(sensordata), -1, 3)
    return in_eye @ quat_to_matrix(MUJOCO_CAMERA_IN_BODY).T
