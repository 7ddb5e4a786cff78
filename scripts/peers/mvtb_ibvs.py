"""Runs inside the Machine Vision Toolbox's own virtual environment (see scripts/bench.py).

The 4-point IBVS case of the toolbox's documentation: CentralCamera.Default,
mkgrid(2, side=0.5, pose=SE3.Tz(3)), camera start SE3(1, 1, -3) * SE3.Rz(0.6),
lambda 0.08, desired points 200 px around the principal point, depth from the
simulation. ``python mvtb_ibvs.py [steps_limit] [repeats]`` runs the servo
``repeats`` times and prints one JSON object: the best steps/s, iterations to the
toolbox's 0.5 px error norm, and the camera positions along the path.
"""
import json
import sys
import time

import numpy as np
from machinevisiontoolbox import IBVS, CentralCamera, mkgrid
from spatialmath import SE3


def make_servo():
    camera = CentralCamera.Default(pose=SE3(1, 1, -3) * SE3.Rz(0.6))
    points = mkgrid(2, side=0.5, pose=SE3.Tz(3))
    desired = 200 * np.array([[-1, -1, 1, 1], [-1, 1, 1, -1]]) + np.c_[camera.pp]
    return IBVS(camera, P=points, p_d=desired, lmbda=0.08, eterm=0.5, graphics=False), camera


def run_once(limit):
    servo, camera = make_servo()
    servo.init()
    positions = [camera.pose.t.tolist()]
    iterations = None
    start = time.perf_counter()
    for k in range(limit):
        status = servo.step(k)
        positions.append(camera.pose.t.tolist())
        if status == 1:
            iterations = k + 1
            break
    elapsed = time.perf_counter() - start
    return (len(positions) - 1) / elapsed, iterations, positions


def main():
    limit = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 1
    runs = [run_once(limit) for _ in range(repeats)]
    rate, iterations, positions = max(runs, key=lambda run: run[0])
    print(json.dumps({
        "steps_per_s": rate,
        "steps": len(positions) - 1,
        "iterations_to_tolerance": iterations,
        "positions": positions,
    }))


if __name__ == "__main__":
    main()
