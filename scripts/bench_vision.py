"""Frames per second of the rendered camera: bare mujoco.Renderer vs vsim's render + detect.

For each target and image size (320x240, 640x480) it times, on the same scene
with the same fast settings (no shadows, no multisampling, buffer sized to the
image, vsim's mesh tessellation):

* bare: ``mj_setState`` + kinematics, ``mujoco.Renderer.update_scene`` + ``render`` (what any
  MuJoCo user pays);
* vsim: :class:`vsim.sensing.rendered.RenderedSensor.measure` of one world whose state is set
  to each view in turn (load the state, render, detect the markers, for the marked sphere also
  measure the sphere, build the Measurement), markers and outline tracked from frame to frame
  as in a servo loop, and how many of its frames needed a search of the whole image;
* on stored frames (ms per frame): a search of the whole image for the markers
  (what the first frame, or a frame after a marker was lost, costs), and the
  tracked measurement alone (detection and, for the marked sphere, the sphere);
* the ratio vsim / bare fps, from wall time and from CPU time (all of this
  process's threads: robust to other load).

The camera moves a little between frames (a slow sweep of views, as a servo
run sees them) so that no image repeats. Bare and vsim frames are interleaved
in rounds so that machine load hits both alike; each figure is the median over
rounds. Run: ``python scripts/bench_vision.py`` (``--frames``, ``--rounds``,
``--targets``).
"""
from __future__ import annotations

import argparse
import os
import time

import vsim  # noqa: F401  (chooses the GL back end before mujoco is imported)
import mujoco
import numpy as np

from vsim.camera import Camera
from vsim.math.se3 import Pose, rot_x, rot_y
from vsim.sensing.rendered import RenderedSensor
from vsim.sim.render import eye_option, mujoco_renderer, render_settings
from vsim.sim.scene import CAMERA_NAME, Scene
from vsim.sim.worlds import Worlds
from vsim.targets import make_target

SIZES = [(320, 240), (640, 480)]
TARGETS = ["polyhedron_face", "truncated_pyramid", "point_cloud", "marked_sphere"]
TARGET_RATIO = 0.85


def poses(count: int) -> Pose:
    """A slow sweep of views of the target (about 0.8 m away, tilted up to ~0.3 rad), a batch (count,)."""
    angles = np.linspace(0.0, 2.0 * np.pi, count, endpoint=False)
    return Pose.stack(
        Pose(rot_x(0.25 * np.sin(a)) @ rot_y(0.25 * np.cos(a)), [0.03 * np.cos(a), 0.02 * np.sin(a), 0.8])
        for a in angles
    )


def per_frame(work, frames: int) -> tuple[float, float]:
    """(wall, CPU) seconds per frame of ``work()``; CPU time counts every thread of this process
    (llvmpipe's too), so it is what a frame costs whatever else the machine runs."""
    wall, cpu = time.perf_counter(), time.process_time()
    work()
    return (time.perf_counter() - wall) / frames, (time.process_time() - cpu) / frames


def time_bare(scene: Scene, renderer: mujoco.Renderer, states: np.ndarray) -> None:
    """Set each state (``mj_setState``, kinematics), render it."""
    option = eye_option()
    for state in states:
        mujoco.mj_setState(scene.model, scene.data, state, Scene.STATE)
        mujoco.mj_kinematics(scene.model, scene.data)
        mujoco.mj_camlight(scene.model, scene.data)
        renderer.update_scene(scene.data, camera=CAMERA_NAME, scene_option=option)
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        renderer.render()


def time_vsim(worlds: Worlds, sensor: RenderedSensor, states: np.ndarray) -> None:
    """World 0 at each state in turn (a servo run's frames), measured by the sensor."""
    truth = worlds.truth(np.array([0]))  # which world, and when: the sensor renders the world's current state
    for state in states:
        worlds.states[0] = state
        sensor.measure(truth)


def time_ms(work, repeats: int) -> float:
    start = time.perf_counter()
    for _ in range(repeats):
        work()
    return (time.perf_counter() - start) / repeats * 1e3


def bench(kind: str, width: int, height: int, frames: int, rounds: int) -> dict:
    camera = Camera.from_fovy(width, height, np.deg2rad(45.0))
    target = make_target(kind)
    scene = Scene(target, camera)
    worlds = Worlds(scene, 1)
    states = scene.states_at(poses(frames))
    bare_renderer = mujoco_renderer(scene.model, width, height, render_settings(target))
    sensor = RenderedSensor(worlds, camera, target)
    try:
        time_bare(scene, bare_renderer, states[:3])
        time_vsim(worlds, sensor, states[:3])
        stored = []
        for state in states:
            worlds.states[0] = state
            worlds.load(0)
            stored.append(sensor.renderer.frame().copy())
        bare, ours, search, tracked = [], [], [], []
        tracker = sensor.tracking(0).markers
        searches_before, frames_before = tracker.searches, tracker.frames
        for _ in range(rounds):
            bare.append(per_frame(lambda: time_bare(scene, bare_renderer, states), frames))
            ours.append(per_frame(lambda: time_vsim(worlds, sensor, states), frames))
            search.append(time_ms(lambda: [sensor.detector.detect(image) for image in stored], 1) / frames)
            tracked.append(time_ms(lambda: [sensor.measure_image(image, 0) for image in stored], 1) / frames)
        searched = tracker.searches - searches_before
        measured = tracker.frames - frames_before
    finally:
        bare_renderer.close()
        sensor.close()
    (bare_wall, bare_cpu), (vsim_wall, vsim_cpu) = np.median(bare, axis=0), np.median(ours, axis=0)
    return dict(
        bare=1.0 / bare_wall, vsim=1.0 / vsim_wall, search_ms=float(np.median(search)),
        tracked_ms=float(np.median(tracked)), searched=searched, measured=measured,
        ratio=bare_wall / vsim_wall, cpu_ratio=bare_cpu / vsim_cpu,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60, help="frames per round")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--targets", nargs="*", default=TARGETS)
    args = parser.parse_args()
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start")
    print(
        f"{'target':18s} {'size':>9s} {'bare fps':>9s} {'vsim fps':>9s} {'search ms':>10s} {'tracked ms':>10s} "
        f"{'searches':>9s} {'vsim/bare':>9s} {'(CPU time)':>10s} {'target':>7s}"
    )
    for width, height in SIZES:
        for kind in args.targets:
            r = bench(kind, width, height, args.frames, args.rounds)
            verdict = "met" if r["ratio"] >= TARGET_RATIO else "NOT met"
            print(
                f"{kind:18s} {width:4d}x{height:<4d} {r['bare']:9.1f} {r['vsim']:9.1f} {r['search_ms']:10.3f} "
                f"{r['tracked_ms']:10.3f} {r['searched']:>4d}/{r['measured']:<4d} {r['ratio']:9.3f} "
                f"{r['cpu_ratio']:10.3f} {verdict:>7s}"
            )
    print(
        f"target: vsim/bare >= {TARGET_RATIO} (wall time); 'searches': frames of the vsim loop that needed a search "
        "of the whole image; 'tracked ms': measurement of a frame with markers tracked (detection, sphere)"
    )
    print(f"load average {os.getloadavg()[0]:.2f} at the end (timings on a shared machine vary with it)")


if __name__ == "__main__":
    main()
