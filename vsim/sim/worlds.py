"""N worlds of one scene, stepped together: the camera bodies' states and MuJoCo's rollout.

A world is one copy of the scene's state (MuJoCo's ``mjSTATE_FULLPHYSICS``: time, qpos, qvel).
:class:`Worlds` holds N of them as rows of one array and advances any subset with
``mujoco.rollout`` (one call for all of them, MuJoCo's own ``mj_step`` per world and step), so
one world stepped alone and the same world stepped among others give the same numbers. The true
state of the target and the camera (:class:`TrueState`) is read from those rows.
"""
from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np
from mujoco import rollout

from vsim.math.se3 import Pose
from vsim.sensing.analytic import FeatureView, view_features
from vsim.sim.scene import Scene, body_twist, camera_in_world, camera_qpos, joint_velocity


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
        self._rollout = rollout.Rollout(nthread=0)
        self._data = [mujoco.MjData(scene.model)]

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

    def step(self, worlds: np.ndarray, control: np.ndarray, steps: int) -> None:
        """Advance ``worlds`` by ``steps`` physics steps, MuJoCo's controls held at ``control`` (n, nu)."""
        model = self.scene.model
        count = len(worlds)
        controls = np.repeat(np.asarray(control, dtype=float)[:, None, :], steps, axis=1)  # held for every step
        initial = np.ascontiguousarray(self.states[worlds])
        out = np.empty((count, steps, self.scene.state_size))
        self._rollout.rollout(
            [model] * count, self._data, initial, controls, nstep=steps, state=out, skip_checks=True,
        )
        self.states[worlds] = out[:, -1]

    def load(self, world: int) -> mujoco.MjData:
        """The scene's MjData set to one world's state (for rendering and viewing)."""
        return self.scene.load(self.states[world])
