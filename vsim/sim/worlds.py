"""N worlds of one scene, stepped together: the camera bodies' states and their physics in MuJoCo.

A world is one copy of the scene's state (MuJoCo's ``mjSTATE_FULLPHYSICS``: time, qpos, qvel).
:class:`Worlds` holds N of them as rows of one array. The true state of the target and the camera
(:class:`TrueState`) is read from those rows.

MuJoCo steps them as one model holding many camera bodies (:class:`BodyBatch`: the scene's model with
its camera body repeated, MjSpec), up to :data:`BODIES_PER_MODEL` a model: the bodies share MuJoCo's
fixed cost of a step, which N models of one body each (``mujoco.rollout``) pay N times (here 2.7 us a
body and step that way, 0.4 us in a model of 128 bodies). Nothing couples the bodies (no contact, no
constraint, each its own tree), so a world stepped among others gives the numbers it gives alone, bit
for bit (tests/test_scene_dynamics.py).
"""
from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from vsim.math.se3 import Pose
from vsim.sensing.analytic import FeatureView, view_features
from vsim.sim.scene import CAMERA_BODY, Scene, body_twist, camera_in_world, camera_qpos, joint_velocity

#: The most camera bodies one stepping model holds: MuJoCo's compile time grows faster than the body count
#: (0.05 s for 128 bodies, 5 s for 1,024 here), its step time per body is flat beyond about 100.
BODIES_PER_MODEL = 128
#: MuJoCo's warnings that reset a whole MjData (a NaN or huge qpos, qvel or qacc): one body's would reset all.
_RESETTING = np.array([mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC], dtype=int)


class TrueState(NamedTuple):
    """The simulator's truth of some worlds (rows): what sensors, metrics and termination read."""

    worlds: np.ndarray  # (n,) world indices
    time: np.ndarray  # (n,)
    target_in_camera: Pose  # (n,) H = (R, d)
    camera_in_world: Pose  # (n,)
    twist: np.ndarray  # (n, 6) the camera bodies' own twists (v, w)
    view: FeatureView  # the exact view of the target's features, (n, P)

    def select(self, rows) -> "TrueState":
        return TrueState(
            self.worlds[rows], self.time[rows], self.target_in_camera[rows], self.camera_in_world[rows],
            self.twist[rows], self.view.select(rows),
        )


class Worlds:
    """N copies of a scene's state, rows of ``states`` (N, state_size)."""

    def __init__(self, scene: Scene, count: int):
        if count < 1:
            raise ValueError("Worlds: need at least one world")
        self.scene = scene
        self.count = count
        self.states = np.tile(scene.rest_state, (count, 1))
        self._batches: list[BodyBatch | None] = [None] * -(-count // BODIES_PER_MODEL)  # made on first use

    @property
    def all(self) -> np.ndarray:
        return np.arange(self.count)

    def time(self, worlds: np.ndarray) -> np.ndarray:
        return self.states[worlds, 0]

    def qpos(self, worlds: np.ndarray) -> np.ndarray:
        return self.states[worlds, self.scene.qpos_columns]

    def qvel(self, worlds: np.ndarray) -> np.ndarray:
        return self.states[worlds, self.scene.qvel_columns]

    def reset(self, target_in_camera: Pose, worlds: np.ndarray | None = None) -> None:
        """Worlds (all by default) at rest at time 0, the target at the poses (n,) in the camera."""
        worlds = self.all if worlds is None else worlds
        self.states[worlds] = self.scene.states_at(target_in_camera)

    def camera_pose(self, worlds: np.ndarray) -> Pose:
        """The camera bodies' poses (n,) in the world."""
        return camera_in_world(self.qpos(worlds))

    def truth(self, worlds: np.ndarray) -> TrueState:
        qpos, qvel = self.qpos(worlds), self.qvel(worlds)
        camera = camera_in_world(qpos)
        target = camera.inverse()
        view = view_features(self.scene.camera, self.scene.target, target)
        return TrueState(worlds, self.time(worlds), target, camera, body_twist(camera, qvel), view)

    def set_twist(self, worlds: np.ndarray, twist: np.ndarray) -> None:
        """Give the camera bodies of ``worlds`` the body twists (n, 6)."""
        self.states[worlds, self.scene.qvel_columns] = joint_velocity(self.qpos(worlds), twist)

    def set_pose(self, worlds: np.ndarray, camera_pose: Pose, time: np.ndarray) -> None:
        """Place the camera bodies of ``worlds`` at the poses (n,) in the world, at ``time``."""
        self.states[worlds, self.scene.qpos_columns] = camera_qpos(camera_pose)
        self.states[worlds, 0] = time

    def step(self, worlds: np.ndarray, wrench: np.ndarray, steps: int) -> None:
        """Advance ``worlds`` by ``steps`` physics steps, each camera body pushed by its wrench (force, torque) (n, 6)
        held in its own frame. A world MuJoCo stops part way (it warns of a NaN or huge qpos, qvel or qacc) keeps
        its state from before the call, so its time falls short."""
        wrench = np.asarray(wrench, dtype=float)
        batch_of, body_of = np.divmod(np.asarray(worlds), BODIES_PER_MODEL)
        for batch in range(len(self._batches)):
            rows = batch_of == batch
            if rows.any():
                chosen = worlds[rows]
                self.states[chosen] = self._batch(batch).step(self.states[chosen], body_of[rows], wrench[rows], steps)

    def _batch(self, index: int) -> "BodyBatch":
        if self._batches[index] is None:
            bodies = min(BODIES_PER_MODEL, self.count - index * BODIES_PER_MODEL)
            self._batches[index] = BodyBatch(self.scene, bodies)
        return self._batches[index]

    def load(self, world: int) -> mujoco.MjData:
        """The scene's MjData set to one world's state (for rendering and viewing)."""
        return self.scene.load(self.states[world])


class BodyBatch:
    """Camera bodies of many worlds in one MjData: the scene's model with its camera body repeated ``count`` times.

    The scene's six wrench motors (a site at the body's origin, vsim.sim.scene) are left out: MuJoCo's site
    transmission costs O(nv) a motor, so 6N of them would cost O(N^2) a step. Their generalized force
    J^T w is set as ``qfrc_applied`` at every physics step instead, after MuJoCo's positions (``mj_step1``)
    and before its accelerations (``mj_step2``, the two halves of ``mj_step``): the slides' axes are the
    world's, so they take R f (R: the body's orientation at that step), and the ball's dofs are the body's
    own axes, so it takes the torque as it is (tests/test_scene_dynamics.py checks it against the motors).
    The copies carry the body, its inertia and its joints; what MuJoCo's dynamics does not read is left out
    (the shell's massless geoms, the site, the eye: a third of a step's time). The bodies no world uses in a
    call stand still at the scene's rest pose.
    """

    def __init__(self, scene: Scene, count: int):
        spec = scene.spec.copy()
        for motor in list(spec.actuators):
            spec.delete(motor)
        camera = spec.body(CAMERA_BODY)
        for part in [*camera.geoms, *camera.sites, *camera.cameras]:  # its shell (no mass), the site and the eye
            spec.delete(part)
        spec.copy_during_attach = True
        for copy in range(1, count):
            spec.worldbody.add_frame().attach_body(camera, f"world_{copy}_", "")
        self.model = spec.compile()
        if (self.model.nq, self.model.nv) != (7 * count, 6 * count):
            raise ValueError("BodyBatch: the scene has joints besides the camera body's")
        if self.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4:  # mj_step2 would integrate it by Euler
            raise ValueError("BodyBatch: the scene's integrator is RK4; vsim steps Euler, implicit or implicitfast")
        self.scene = scene
        self.data = mujoco.MjData(self.model)
        first = self.model.body(CAMERA_BODY).id  # the copies follow it: ids first .. first + count - 1
        self.rest_qpos = scene.rest_state[scene.qpos_columns]
        self.qpos = self.data.qpos.reshape(count, 7)
        self.qvel = self.data.qvel.reshape(count, 6)
        self.damping = self.model.dof_damping.reshape(count, 6)
        self.applied = self.data.qfrc_applied.reshape(count, 6)
        self.orientation = self.data.xmat[first : first + count].reshape(count, 3, 3)
        self.force = np.zeros((count, 3))  # each body's force in its own frame
        self.slide_force = self.applied[:, :3, None]  # where R f goes
        self.warnings = self.data.warning.number  # MuJoCo's warning counts (a view)
        self.timestep = float(self.model.opt.timestep)

    def step(self, states: np.ndarray, bodies: np.ndarray, wrench: np.ndarray, steps: int) -> np.ndarray:
        """The worlds' states (n, state_size) after ``steps`` physics steps as the bodies ``bodies`` of this batch
        (see :meth:`Worlds.step`); a world MuJoCo stops keeps its row of ``states``."""
        moved = self._advance(states, bodies, wrench, steps)
        if moved is None:  # MuJoCo reset the whole MjData: each world again alone, to find the one it stopped
            moved = states.copy()
            for row in range(len(states)):
                alone = self._advance(states[[row]], bodies[[row]], wrench[[row]], steps)
                if alone is not None:
                    moved[row] = alone[0]
        return moved

    def _advance(self, states: np.ndarray, bodies: np.ndarray, wrench: np.ndarray, steps: int) -> np.ndarray | None:
        """The states (n, state_size) after ``steps`` physics steps of the bodies, or None if MuJoCo warned."""
        scene = self.scene
        self.qpos[:] = self.rest_qpos
        self.qvel[:] = 0.0
        self.qpos[bodies] = states[:, scene.qpos_columns]
        self.qvel[bodies] = states[:, scene.qvel_columns]
        self.damping[:] = scene.camera_damping  # the plant's velocity loop changes it
        self.force[:] = 0.0
        self.force[bodies] = wrench[:, :3]
        self.applied[:] = 0.0
        self.applied[bodies, 3:] = wrench[:, 3:]
        self.warnings[_RESETTING] = 0
        model, data, orientation, force, slide_force = self.model, self.data, self.orientation, self.force[..., None], self.slide_force
        for _ in range(steps):
            mujoco.mj_step1(model, data)
            np.matmul(orientation, force, out=slide_force)  # J^T w: R f on the slides
            mujoco.mj_step2(model, data)
        if self.warnings[_RESETTING].any():
            return None
        time = states[:, 0].copy()
        for _ in range(steps):
            time += self.timestep  # each world's own clock, advanced as MuJoCo advances its time
        moved = states.copy()
        moved[:, 0] = time
        moved[:, scene.qpos_columns] = self.qpos[bodies]
        moved[:, scene.qvel_columns] = self.qvel[bodies]
        return moved
