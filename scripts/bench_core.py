"""Physics steps/s for the camera body alone and with each target, and analytic-sensor calls/s.

    python scripts/bench_core.py [--seconds 1.0]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

import vsim  # noqa: F401  (chooses the GL back end before mujoco is imported)
from vsim.camera import Camera
from vsim.math.se3 import Pose, rot_z
from vsim.sensing.analytic import AnalyticSensor
from vsim.sim.plant import Plant
from vsim.sim.scene import Scene
from vsim.targets import MarkedSphere, PointCloud, PolyhedronFace, TruncatedPyramid


def rate(function, seconds: float) -> float:
    count, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(100):
            function()
        count += 100
    return count / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=1.0)
    args = parser.parse_args()
    camera = Camera.from_fovy(640, 480, np.deg2rad(45.0))
    pose = Pose(rot_z(0.3), [0.05, -0.02, 1.0])
    wrench = np.array([0.1, 0.0, -0.05, 0.0, 0.001, 0.002])

    print(f"{'case':<34} {'rate':>14}")
    bare = Scene(PointCloud(scale=1e-3), camera)  # negligible target geometry: the body alone
    bare.reset(pose)
    plant = Plant(bare)
    print(f"{'physics, camera body alone':<34} {rate(lambda: plant.apply_wrench(wrench), args.seconds):>10.0f} steps/s")
    for target in (MarkedSphere(), PolyhedronFace(), TruncatedPyramid(), PointCloud()):
        scene = Scene(target, camera)
        scene.reset(pose)
        plant = Plant(scene)
        steps = rate(lambda: plant.apply_wrench(wrench), args.seconds)
        print(f"{'physics, with ' + target.kind:<34} {steps:>10.0f} steps/s")
    for target in (MarkedSphere(), PolyhedronFace(), TruncatedPyramid(), PointCloud()):
        sensor = AnalyticSensor(camera, target)
        calls = rate(lambda: sensor.measure(pose, 0.0), args.seconds)
        print(f"{'analytic sensor, ' + target.kind:<34} {calls:>10.0f} calls/s")


if __name__ == "__main__":
    main()
