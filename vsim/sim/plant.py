"""The camera body's dynamics: damped rigid body driven by a wrench, or kinematic.

* ``second_order``: MuJoCo integrates ``M dv/dt = wrench - damping * v`` (plus the
  gyroscopic term) for the free camera body. A controller that outputs a twist
  drives it through a damped velocity-tracking inner loop
  (:meth:`Plant.track_twist`).
* ``kinematic``: the body follows the commanded twist exactly, integrated on
  SE(3) by the exponential map, as in the papers' kinematic laws.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from vsim.math.se3 import se3_exp
from vsim.sim.scene import Scene


@dataclass(frozen=True)
class VelocityLoop:
    """Inner loop gains (1/s): wrench = M k (v_cmd - v) + D v_cmd + (m w x v, w x I w)."""

    linear_gain: float = 20.0
    angular_gain: float = 20.0


class Plant:
    def __init__(self, scene: Scene, mode: str = "second_order", loop: VelocityLoop = VelocityLoop()):
        if mode not in ("second_order", "kinematic"):
            raise ValueError(f"dynamics.mode: unknown mode '{mode}'; accepted: second_order, kinematic")
        self.scene = scene
        self.mode = mode
        self.loop = loop
        body = scene.body
        self._mass = body.mass
        self._inertia = np.asarray(body.inertia, dtype=float)
        self._damping = np.array([body.linear_damping] * 3 + [body.angular_damping] * 3)

    @property
    def dt(self) -> float:
        return self.scene.body.dt

    def apply_wrench(self, wrench: np.ndarray, steps: int = 1) -> None:
        """Hold a body wrench (camera frame) for ``steps`` physics steps."""
        if self.mode == "kinematic":
            raise ValueError("a wrench cannot drive the kinematic plant; use a twist command")
        for _ in range(steps):
            self.scene.set_body_wrench(wrench)
            mujoco.mj_step(self.scene.model, self.scene.data)
        self.scene.set_body_wrench(np.zeros(6))

    def track_twist(self, twist: np.ndarray, steps: int = 1) -> None:
        """Follow a commanded body twist for ``steps`` physics steps (either mode)."""
        twist = np.asarray(twist, dtype=float)
        if self.mode == "kinematic":
            self._move_kinematic(twist, steps)
            return
        for _ in range(steps):
            self.scene.set_body_wrench(self.tracking_wrench(twist, self.scene.camera_twist()))
            mujoco.mj_step(self.scene.model, self.scene.data)
        self.scene.set_body_wrench(np.zeros(6))

    def tracking_wrench(self, twist_cmd: np.ndarray, twist: np.ndarray) -> np.ndarray:
        """The inner loop's wrench: feedback on the twist error, damping, Coriolis and gyroscopic feed-forward."""
        v, w = twist[:3], twist[3:]
        force = (
            self._mass * self.loop.linear_gain * (twist_cmd[:3] - v)
            + self._damping[:3] * twist_cmd[:3]
            + self._mass * np.cross(w, v)
        )
        torque = (
            self._inertia * self.loop.angular_gain * (twist_cmd[3:] - w)
            + self._damping[3:] * twist_cmd[3:]
            + np.cross(w, self._inertia * w)
        )
        return np.concatenate([force, torque])

    def _move_kinematic(self, twist: np.ndarray, steps: int) -> None:
        scene = self.scene
        step_motion = se3_exp(twist * self.dt)
        camera_in_world = scene.camera_in_world()
        for _ in range(steps):
            camera_in_world = camera_in_world @ step_motion
        scene.set_camera_in_world(camera_in_world)
        scene.set_camera_twist(twist)
        scene.data.time += steps * self.dt
        mujoco.mj_forward(scene.model, scene.data)
