"""Runs inside the Machine Vision Toolbox's own virtual environment (see scripts/bench.py).

The 4-point IBVS case of the toolbox's documentation: CentralCamera.Default,
mkgrid(2, side=0.5, pose=SE3.Tz(3)), camera start SE3(1, 1, -3) * SE3.Rz(0.6),
lambda 0.08, desired points 200 px around the principal point, depth from the
simulation.

    python mvtb_ibvs.py [timed_steps] [repeats] [--exponential-update]

runs the servo once to the toolbox's 0.5 px error norm (iterations and the
camera path), then ``repeats`` times for ``timed_steps`` steps each without
stopping at convergence (the steady-state cost of a step, as vsim's loop is
timed), and prints one JSON object with the best steps per wall second and per CPU second.

The toolbox moves the camera by ``SE3.Delta(v)``, the first-order motion
trnorm(I + [w]x, v). ``--exponential-update`` replaces it by the exponential map
``SE3.Exp(v)``, the flow of the constant twist v over one step, which is how
vsim's kinematic plant moves the camera; everything else stays the toolbox's.
"""
import json
import sys
import time

import numpy as np
from machinevisiontoolbox import IBVS, CentralCamera, mkgrid
from spatialmath import SE3

VISUAL_SERVO = sys.modules[IBVS.__module__]  # the module whose SE3.Delta moves the camera


class ExponentialSE3(SE3):
    """SE3 whose Delta is the exponential map of the twist (v, w)."""

    @classmethod
    def Delta(cls, d):
        return SE3.Exp(np.asarray(d, dtype=float))


def make_servo(eterm):
    camera = CentralCamera.Default(pose=SE3(1, 1, -3) * SE3.Rz(0.6))
    points = mkgrid(2, side=0.5, pose=SE3.Tz(3))
    desired = 200 * np.array([[-1, -1, 1, 1], [-1, 1, 1, -1]]) + np.c_[camera.pp]
    return IBVS(camera, P=points, p_d=desired, lmbda=0.08, eterm=eterm, graphics=False), camera


def run_once(limit, eterm=0.5):
    servo, camera = make_servo(eterm)
    servo.init()
    positions = [camera.pose.t.tolist()]
    iterations = None
    start, cpu_start = time.perf_counter(), time.process_time()
    for k in range(limit):
        status = servo.step(k)
        positions.append(camera.pose.t.tolist())
        if status == 1:
            iterations = k + 1
            break
    elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu_start
    return (len(positions) - 1) / elapsed, (len(positions) - 1) / cpu, iterations, positions


def main():
    arguments = [a for a in sys.argv[1:] if not a.startswith("--")]
    exponential = "--exponential-update" in sys.argv[1:]
    timed_steps = int(arguments[0]) if arguments else 2000
    repeats = int(arguments[1]) if len(arguments) > 1 else 1
    if exponential:
        VISUAL_SERVO.SE3 = ExponentialSE3
    _, _, iterations, positions = run_once(timed_steps)
    timed = [run_once(timed_steps, eterm=-1.0)[:2] for _ in range(repeats)]
    print(json.dumps({
        "update": "exponential" if exponential else "toolbox",
        "steps_per_s": max(wall for wall, _ in timed),
        "steps_per_cpu_s": max(cpu for _, cpu in timed),
        "timed_steps": timed_steps,
        "iterations_to_tolerance": iterations,
        "positions": positions,
    }))


if __name__ == "__main__":
    main()
