"""MuJoCo's interactive viewer on vsim's scenes: a live run, a saved run, an env's episodes.

The viewer is MuJoCo's passive one (``mujoco.viewer.launch_passive``): vsim keeps stepping the
worlds and, at each control step, loads world 0's state into the scene's ``MjData`` under the
viewer's lock and calls ``sync()`` (:func:`show`); the window renders from its own copy in between.
The scene is the model vsim steps, camera body, target and cameras included; the viewer shows the
camera body's shell (hidden when rendering through the eye) and the eye's frustum. Runs are paced to
real time (:class:`Pacer`; ``speed`` scales it). A window needs a display: :func:`display_problem`
says why there is none (no ``DISPLAY`` / ``WAYLAND_DISPLAY``, GLFW cannot open it, macOS without
``mjpython``) before anything is launched, since ``launch_passive`` would otherwise wait forever
for a viewer whose thread failed.

Everything here but :func:`open_viewer` takes any object with ``lock()``, ``sync()`` and
``is_running()``, so it is tested without a display.
"""
from __future__ import annotations

import functools
import os
import subprocess
import sys
import threading
import time
from typing import Callable

import numpy as np

from vsim.math.se3 import Pose
from vsim.run.trajectory import Trajectory
from vsim.sim.scene import CAMERA_SHELL_GROUP, Scene
from vsim.sim.worlds import Worlds


class ViewerClosed(Exception):
    """The viewer's window was closed while a run was shown in it."""


def display_problem() -> str | None:
    """Why no viewer window can open here (one line), or None when one can."""
    if sys.platform == "darwin":
        import mujoco.viewer

        if mujoco.viewer._MJPYTHON is None:  # noqa: SLF001 (MuJoCo's own test for mjpython)
            return "on macOS MuJoCo's viewer runs under mjpython: run `mjpython -m vsim view ...`"
        return None
    display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    if not display:
        return "no display: neither DISPLAY nor WAYLAND_DISPLAY is set (vsim run --video writes an mp4 instead)"
    return None if _glfw_opens(display) else f"GLFW cannot open the display {display}"


@functools.lru_cache(maxsize=4)
def _glfw_opens(display: str) -> bool:
    """Whether GLFW can initialize on ``display``, tried in a child process: GLFW is process-wide state that a
    viewer's thread owns once it runs, so this process neither initializes nor terminates it here."""
    probe = "import sys, glfw; glfw.ERROR_REPORTING = 'ignore'; sys.exit(0 if glfw.init() else 1)"
    try:
        return subprocess.run([sys.executable, "-c", probe], capture_output=True, timeout=30).returncode == 0
    except subprocess.TimeoutExpired:
        return False


def open_viewer(scene: Scene) -> "Window":
    """MuJoCo's passive viewer on ``scene.model`` and ``scene.data`` (check :func:`display_problem` first)."""
    import mujoco
    import mujoco.viewer

    before = set(threading.enumerate())
    handle = mujoco.viewer.launch_passive(scene.model, scene.data)
    window = Window(handle, [thread for thread in threading.enumerate() if thread not in before])
    with handle.lock():  # the moving camera body is what a run is about: its shell (hidden from the eye) and its frustum
        handle.opt.geomgroup[CAMERA_SHELL_GROUP] = 1
        handle.opt.flags[mujoco.mjtVisFlag.mjVIS_CAMERA] = 1
    return window


class Window:
    """MuJoCo's passive viewer (``lock``, ``sync``, ``is_running`` as its handle's) and the thread that draws it.
    :meth:`close` asks the window to close and waits for that thread: a process that exits while MuJoCo's daemon
    thread is still taking its window down crashes (a segmentation fault at exit, seen on Xvfb)."""

    def __init__(self, handle, threads: list[threading.Thread]):
        self.handle, self.threads = handle, threads

    def lock(self):
        return self.handle.lock()

    def sync(self) -> None:
        self.handle.sync()

    def is_running(self) -> bool:
        return self.handle.is_running()

    def close(self, timeout_s: float = 10.0) -> None:
        self.handle.close()
        for thread in self.threads:
            thread.join(timeout_s)


def show(viewer, load: Callable[[], object]) -> None:
    """One frame: ``load()`` writes the scene's MjData (under the viewer's lock), then the viewer syncs to it."""
    with viewer.lock():
        load()
    viewer.sync()


class Pacer:
    """Waits so that simulated time ``t`` is shown at wall time start + (t - t0) / speed."""

    def __init__(self, speed: float = 1.0, clock: Callable[[], float] = time.perf_counter, sleep: Callable[[float], None] = time.sleep):
        if not 0.0 < speed < np.inf:
            raise ValueError(f"speed: must be positive and finite, got {speed}")
        self.speed, self.clock, self.sleep = speed, clock, sleep
        self._origin: tuple[float, float] | None = None  # (sim time, wall time) of the first frame

    def restart(self) -> None:
        """The next frame starts the clock again (a new episode, whose time starts again)."""
        self._origin = None

    def wait(self, sim_time: float) -> None:
        now = self.clock()
        if self._origin is None:
            self._origin = (sim_time, now)
            return
        due = self._origin[1] + (sim_time - self._origin[0]) / self.speed
        if due > now:
            self.sleep(due - now)


class LiveView:
    """A run observer that shows world 0 in ``viewer`` at every control step, paced to real time."""

    def __init__(self, viewer, pacer: Pacer | None = None):
        self.viewer = viewer
        self.pacer = pacer or Pacer()

    def on_step(self, simulation, step) -> None:
        record = step.row(0)
        if not len(record.worlds):
            return
        if not self.viewer.is_running():
            raise ViewerClosed(f"the viewer was closed at t = {float(record.time[0]):.2f} s")
        self.pacer.wait(float(record.time[0]))
        show(self.viewer, lambda: simulation.worlds.load(0))

    def close(self) -> None:
        pass


def trajectory_states(scene: Scene, trajectory: Trajectory) -> np.ndarray:
    """The scene's MuJoCo states (steps, state_size) of a recorded trajectory: its time, the camera body's
    pose and twist at each control step, everything else at rest (set through :class:`Worlds`, which knows
    the camera body's joints)."""
    worlds = Worlds(scene, len(trajectory))
    worlds.set_pose(worlds.all, Pose.from_matrix(trajectory.camera_in_world), trajectory.time)
    worlds.set_twist(worlds.all, trajectory.twist)
    return worlds.states


def replay(viewer, scene: Scene, trajectory: Trajectory, pacer: Pacer | None = None) -> int:
    """Show a recorded trajectory's states in ``viewer`` at their times until its end or until the viewer is
    closed; the number of states shown."""
    pacer = pacer or Pacer()
    shown = 0
    for state, sim_time in zip(trajectory_states(scene, trajectory), trajectory.time):
        if not viewer.is_running():
            break
        pacer.wait(float(sim_time))
        show(viewer, lambda state=state: scene.load(state))
        shown += 1
    return shown


def wait_closed(viewer, poll_s: float = 0.1, sleep: Callable[[float], None] = time.sleep) -> None:
    """Return once the viewer's window has been closed."""
    while viewer.is_running():
        sleep(poll_s)
