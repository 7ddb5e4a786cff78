"""The camera bodies' dynamics: damped rigid bodies driven by a wrench, or kinematic.

* ``second_order``: MuJoCo integrates ``M dv/dt = wrench - damping * v`` (plus the
  gyroscopic term) for each free camera body. A controller that outputs a twist
  drives it through a damped velocity-tracking inner loop (:meth:`Plant.track_twist`).
* ``kinematic``: the bodies follow the commanded twists exactly, integrated on
  SE(3) by the exponential map, as in the papers' kinematic laws.

Every method acts on some worlds of a :class:`~vsim.sim.worlds.Worlds` at once (rows ``ids``).

Commands MuJoCo refuses. MuJoCo takes no control, velocity or acceleration that is not finite or
beyond ``mujoco.mjMAXVAL`` (1e10): it zeroes the controls (the body coasts) or resets the world,
and prints a warning (to stderr and MUJOCO_LOG.TXT). The plant steps no world whose command, or
the controls it makes, MuJoCo would refuse, steps the others with MuJoCo's log output off, and
reports which worlds MuJoCo stopped part way (such a world keeps its state from before the step,
so its time falls short: vsim.sim.worlds); every stepping method returns ``(n,)`` True where the world went
through all its steps. The runner ends the others as ``invalid_command``.
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import mujoco
import numpy as np

from vsim.math.se3 import cross, se3_exp
from vsim.sim.worlds import Worlds

MODES = ("second_order", "kinematic")
#: MuJoCo's bound on any control, velocity or acceleration (mju_isBad: not finite, or beyond it, is refused).
MAX_VALUE = mujoco.mjMAXVAL


def accepted(values: np.ndarray) -> np.ndarray:
    """(n,) the rows (n, k) whose entries are all finite and within MAX_VALUE: what MuJoCo accepts."""
    return (np.abs(values) <= MAX_VALUE).all(axis=1)  # NaN compares False


@contextmanager
def mujoco_log_off():
    """MuJoCo's default log handler prints nothing inside the block: no warning on stderr, no MUJOCO_LOG.TXT in
    the working folder (the plant tells a stopped world from its time instead)."""
    previous = mujoco.MjLogConfig.get()
    quiet = mujoco.MjLogConfig.get()
    quiet.logto_console = False
    quiet.logto_file = False
    quiet.set()
    try:
        yield
    finally:
        previous.set()


@dataclass(frozen=True)
class VelocityLoop:
    """Inner loop gains (1/s): wrench = M k (v_cmd - v) + D v_cmd + (m w_cmd x v_cmd, w_cmd x I w_cmd)."""

    linear_gain: float = 20.0
    angular_gain: float = 20.0


class Plant:
    def __init__(self, worlds: Worlds, mode: str = "second_order", loop: VelocityLoop = VelocityLoop()):
        if mode not in MODES:
            raise ValueError(f"dynamics.mode: unknown mode '{mode}'; accepted: {', '.join(MODES)}")
        self.worlds = worlds
        self.mode = mode
        self.loop = loop
        body = worlds.scene.body
        self.mass = float(body.mass)
        self.inertia = np.asarray(body.inertia, dtype=float)
        self.loop_gains = np.concatenate([np.full(3, body.mass * loop.linear_gain), self.inertia * loop.angular_gain])

    @property
    def dt(self) -> float:
        return self.worlds.scene.body.dt

    def execute(self, ids: np.ndarray, kind: str, value: np.ndarray, steps: int) -> np.ndarray:
        """Carry out commands (n, 6) for ``steps`` physics steps: wrenches held, else twists tracked. (n,) True
        where the world went through every step (False: MuJoCo refuses its command, or stopped it)."""
        if kind == "wrench":
            return self.apply_wrench(ids, value, steps)
        return self.track_twist(ids, value, steps)

    def apply_wrench(self, ids: np.ndarray, wrench: np.ndarray, steps: int = 1) -> np.ndarray:
        """Hold body wrenches (force, torque) (n, 6), camera frame, for ``steps`` physics steps: the generalized
        force of six motors on a site at the body origin acting along the body axes (vsim.sim.worlds). (n,) True
        where stepped."""
        if self.mode == "kinematic":
            raise ValueError("a wrench cannot drive the kinematic plant; use a twist command")
        return self._step(ids, np.asarray(wrench, dtype=float), steps)

    def track_twist(self, ids: np.ndarray, twist: np.ndarray, steps: int = 1) -> np.ndarray:
        """Follow commanded body twists (n, 6) for ``steps`` physics steps (either mode). (n,) True where stepped.

        On the second-order plant the feedback M k (v_cmd - v) acts at every physics step, plus the
        feed-forward that holds the commanded twist against damping and the body's rotation, so in
        continuous time the twist settles on the command exactly; MuJoCo's semi-implicit Euler step takes
        the body-frame force at the step's starting orientation, so a turning body's settles about
        dt (w x v) off it, whatever the gain (0.5 m/s turning at 1 rad/s: 12.5 mm/s sideways, 2.5%, at the
        envs' 25 ms; 0.1% at 1 ms). MuJoCo integrates the feedback's -M k v implicitly, as
        extra joint damping (the free joint's linear damping is isotropic, M k too, and its angular
        velocity is in the body frame, so joint damping is body-frame damping); M k v_cmd rides on
        the wrench motors with the feed-forward.
        """
        twist = np.asarray(twist, dtype=float)
        ok = accepted(twist)  # a twist beyond MuJoCo's bound is refused before any arithmetic can overflow
        if self.mode == "kinematic":
            self.follow_twist(ids[ok], twist[ok], steps * self.dt)
            return ok
        twist = np.where(ok[:, None], twist, 0.0)
        wrench = self.feed_forward(twist) + self.loop_gains * twist
        wrench[~ok] = np.nan
        scene = self.worlds.scene
        scene.camera_damping[:] = scene.body_damping + self.loop_gains
        try:
            return self._step(ids, wrench, steps)
        finally:
            scene.camera_damping[:] = scene.body_damping

    def _step(self, ids: np.ndarray, wrench: np.ndarray, steps: int) -> np.ndarray:
        """The worlds whose wrench MuJoCo accepts, stepped with MuJoCo's log off; (n,) True where every step was
        taken (a world MuJoCo stopped ends short of its time)."""
        ok = accepted(wrench)
        stepped = ids[ok]
        if len(stepped):
            start = self.worlds.time(stepped)
            with mujoco_log_off():
                self.worlds.step(stepped, wrench[ok], steps)
            ok[ok] = np.abs(self.worlds.time(stepped) - start - steps * self.dt) < 0.5 * self.dt
        return ok

    def tracking_wrench(self, twist_cmd: np.ndarray, twist: np.ndarray) -> np.ndarray:
        """The inner loop's wrench (n, 6): feedback on the twist error plus :meth:`feed_forward`."""
        return self.loop_gains * (twist_cmd - twist) + self.feed_forward(twist_cmd)

    def feed_forward(self, twist: np.ndarray) -> np.ndarray:
        """D v + (m w x v, w x I w) at body twists (v, w) (n, 6): the wrench that holds each twist against
        the damping and the body's rotation (Newton-Euler in the body frame at constant v, w)."""
        v, w = twist[:, :3], twist[:, 3:]
        scene = self.worlds.scene
        force = scene.body_damping[:3] * v + self.mass * cross(w, v)
        torque = scene.body_damping[3:] * w + cross(w, self.inertia * w)
        return np.concatenate([force, torque], axis=1)

    def follow_twist(self, ids: np.ndarray, twist: np.ndarray, duration: float) -> None:
        """Move the camera bodies along constant body twists for ``duration``: pose <- pose exp(duration xi),
        the twist's flow, with the twist as the body's velocity; the worlds' time advances."""
        worlds = self.worlds
        moved = worlds.camera_pose(ids) @ se3_exp(duration * twist)
        worlds.set_pose(ids, moved, worlds.time(ids) + duration)
        worlds.set_twist(ids, twist)
