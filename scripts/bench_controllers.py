"""Controller compute time per ``step`` call, for every registered controller and measurement variant.

Each variant is a bundled scenario (scenarios/, with the overrides listed in
VARIANTS), built exactly as the runner builds it (:class:`vsim.run.runner.Simulation`:
sensor, goal measurement, controller estimate and gains). The closed loop then runs
``--steps`` control steps (measurement -> controller -> plant, as
:func:`vsim.run.runner.run_simulation`, without the recording) and keeps every
(measurement, camera twist) the controller was handed: poses along its own path (or
along the path that a variant's ``path`` scenario flies), analytic sensor with exact
pixels or issue 9's 3 px noise and 25% focal error. The timing replays that sequence:
each round resets the controller and times each ``step`` call (round r of every variant
runs before round r + 1 of any), in wall time
(``perf_counter_ns``) and in this thread's CPU time (``thread_time_ns``, which leaves
out the time spent waiting while other processes ran). Each figure is the median or
99th percentile over the valid calls of a round, minimum over rounds (robust to other
load). Every replayed command must equal the recorded one. ``ok``: wall-time median
under TARGET_US (issue 9).

Run: ``python scripts/bench_controllers.py [--repeats 5] [--steps 300] [--only TEXT]``.
``controller_timings(repeats=...)`` returns the rows as dicts (for scripts/bench.py).
"""
from __future__ import annotations

import argparse
import gc
import math
import os
import platform
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import vsim  # noqa: F401  (chooses the GL back end before mujoco is imported)
from vsim.controllers.base import available_controllers
from vsim.run.runner import Simulation
from vsim.run.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"
TARGET_US = 200.0


@dataclass(frozen=True)
class Variant:
    label: str  # what the row measures
    scenario: str  # path under scenarios/: the timed controller and its configuration
    overrides: tuple[str, ...] = ()  # vsim run --set style, applied to both scenarios
    path: str | None = None  # a scenario with the same setup whose controller flies the path instead


NOISY = ("sensing.noise_px=3.0", "estimate.focal_error=0.25")
#: Fig. 2c's start and goal flown by the NF (fig2c_obstacle_potential.yaml's own first command
#: throws the camera out of the chart's domain at once, leaving one valid call to time).
FIG2C_PATH = "paper000/fig2c_nf.yaml"

#: Every controller in each measurement variant the bundled scenarios use. two_stage_homography
#: gets a new frame at every control step (rate_hz null): at 10 frames/s most calls would
#: return the held command and the median would time a dictionary lookup.
VARIANTS = (
    Variant("ibvs, pose provided", "classical/ibvs_rot90.yaml"),
    Variant("ibvs, PnP (4 coplanar)", "quickstart.yaml"),
    Variant("ibvs, PnP (8, pyramid)", "env_pyramid.yaml"),
    Variant("pbvs, pose provided", "classical/pbvs_face.yaml"),
    Variant("pbvs, PnP", "classical/pbvs_face.yaml", ("sensing.provide_pose=false",)),
    Variant("nf_polyhedron kinematic, pose provided", "paper000/fig2a_nf.yaml"),
    Variant("nf_polyhedron damped, pose provided", "paper000/fig2a_nf_damped.yaml"),
    Variant("nf_polyhedron kinematic, PnP", "env_face.yaml"),
    Variant("nf_polyhedron damped, PnP", "paper000/fig2a_nf_damped.yaml", ("sensing.provide_pose=false",)),
    Variant("image_potential, pose provided", "paper000/fig2b_image_potential.yaml"),
    Variant("image_potential, PnP", "paper000/fig2b_image_potential.yaml", ("sensing.provide_pose=false",)),
    Variant("image_potential_obstacle, pose provided", "paper000/fig2c_obstacle_potential.yaml", path=FIG2C_PATH),
    Variant(
        "image_potential_obstacle, PnP",
        "paper000/fig2c_obstacle_potential.yaml",
        ("sensing.provide_pose=false",),
        path=FIG2C_PATH,
    ),
    Variant("nf_sphere kinematic, exact sphere", "paper001/sphere_roll170_kinematic.yaml"),
    Variant("nf_sphere damped, exact sphere", "paper001/sphere_roll170_damped.yaml"),
    Variant("nf_sphere kinematic, cloud approximation", "paper001/cloud_approximation_kinematic.yaml"),
    Variant("nf_sphere kinematic, cloud PnP", "paper001/cloud_pnp_kinematic.yaml"),
    Variant("two_stage_homography, 3 px noise, 25% focal", "paper002/cunha2011_sec4.yaml", ("sensing.rate_hz=null",)),
    Variant("two_stage_homography, ideal", "paper002/cunha2011_sec4_ideal.yaml", ("sensing.rate_hz=null",)),
    # Issue 9's degraded sensing (3 px noise, 25% focal error): PnP then refines (Levenberg-Marquardt).
    Variant("ibvs, PnP, noisy", "quickstart.yaml", NOISY),
    Variant("ibvs, PnP (8, pyramid), noisy", "env_pyramid.yaml", NOISY),
    Variant("pbvs, PnP, noisy", "classical/pbvs_face.yaml", ("sensing.provide_pose=false", *NOISY)),
    Variant("nf_polyhedron kinematic, PnP, noisy", "env_face.yaml", NOISY),
    Variant("nf_polyhedron damped, PnP, noisy", "paper000/fig2a_nf_damped.yaml", ("sensing.provide_pose=false", *NOISY)),
    Variant("image_potential, PnP, noisy", "paper000/fig2b_image_potential.yaml", ("sensing.provide_pose=false", *NOISY)),
    Variant(
        "image_potential_obstacle, PnP, noisy",
        "paper000/fig2c_obstacle_potential.yaml",
        ("sensing.provide_pose=false", *NOISY),
        path=FIG2C_PATH,
    ),
    Variant("nf_sphere kinematic, exact sphere, noisy", "paper001/sphere_roll170_kinematic.yaml", NOISY),
    Variant("nf_sphere kinematic, cloud approximation, noisy", "paper001/cloud_approximation_kinematic.yaml", NOISY),
    Variant("nf_sphere kinematic, cloud PnP, noisy", "paper001/cloud_pnp_kinematic.yaml", NOISY),
)


@dataclass
class Recording:
    variant: Variant
    simulation: Simulation  # holds the timed controller
    inputs: list  # (measurement, camera twist) per control step
    commands: list  # the timed controller's command values (closed loop, or a first replay)
    valid: np.ndarray  # (calls,) bool: the command was valid (info['valid'] == 1)


def record(variant: Variant, steps: int) -> Recording:
    """Fly ``steps`` control steps and keep what the controller saw and answered."""
    scenario = load_scenario(SCENARIOS / variant.scenario, list(variant.overrides))
    timed = Simulation(scenario)
    flying = timed if variant.path is None else Simulation(load_scenario(SCENARIOS / variant.path, list(variant.overrides)))
    inputs, commands = fly(flying, steps)
    timed.close()
    if variant.path is not None:
        timed.controller.reset()
        commands = [timed.controller.step(measurement, twist) for measurement, twist in inputs]
    valid = np.array([command.info.get("valid", 1.0) == 1.0 for command in commands])
    values = [np.asarray(command.value, dtype=float) for command in commands]
    return Recording(variant, timed, inputs, values, valid)


def fly(sim: Simulation, steps: int) -> tuple[list, list]:
    """The closed loop of :func:`vsim.run.runner.run_simulation`, without the recording:
    (measurement, camera twist) and the command at each step."""
    scenario = sim.scenario
    period_steps = scenario.dynamics.control_period_steps
    inputs, commands = [], []
    try:
        for _ in range(steps):
            measurement = sim.sensor.measure(sim.scene, sim.scene.time)
            twist = sim.scene.camera_twist()
            command = sim.controller.step(measurement, twist)
            value = np.asarray(command.value, dtype=float)
            inputs.append((measurement, twist))
            commands.append(command)
            pose = sim.scene.target_in_camera()
            if not np.all(np.isfinite(value)) or np.linalg.norm(pose.d) > scenario.termination.max_distance:
                break
            sim.plant.execute(command.kind, value, period_steps)
    finally:
        sim.close()
    return inputs, commands


def time_round(recording: Recording) -> tuple[np.ndarray, np.ndarray]:
    """Wall and CPU (this thread) microseconds of each step call of one replay.

    CPU time leaves out the time the thread waited while other processes ran (a loaded
    machine); raises if a command differs from the recorded one.
    """
    controller = recording.simulation.controller
    controller.reset()
    wall_clock, cpu_clock = time.perf_counter_ns, time.thread_time_ns
    wall = np.empty(len(recording.inputs))
    cpu = np.empty(len(recording.inputs))
    gc.collect()
    for k, (measurement, twist) in enumerate(recording.inputs):
        cpu_start = cpu_clock()
        wall_start = wall_clock()
        command = controller.step(measurement, twist)
        wall[k] = wall_clock() - wall_start
        cpu[k] = cpu_clock() - cpu_start
        if not np.array_equal(np.asarray(command.value, dtype=float), recording.commands[k], equal_nan=True):
            raise RuntimeError(f"{recording.variant.label}: step {k} differs from the recorded command")
    return wall * 1e-3, cpu * 1e-3


def machine() -> str:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return f"{model}, {os.cpu_count()} CPUs, load {load:.1f}, Python {platform.python_version()}, numpy {np.__version__}"


def controller_timings(repeats: int = 5, steps: int = 300, only: str | None = None) -> list[dict]:
    """One row per variant (see VARIANTS), each figure the minimum over ``repeats`` rounds.

    Keys: controller, label, scenario, calls, valid_calls, median_us and p99_us (wall time per
    call), cpu_median_us and cpu_p99_us (thread CPU time per call), target_us, ok (median <
    target). The figures are over the valid calls (a zero command for an unusable frame
    costs a few microseconds and would hide the real cost); NaN when there are none.
    """
    recordings = [record(variant, steps) for variant in VARIANTS if only is None or only in variant.label]
    # Round r of every variant before round r + 1 of any: a slow spell of the machine then costs a variant
    # one round, not all of them.
    rounds_of = [[] for _ in recordings]
    for _ in range(repeats):
        for recording, rounds in zip(recordings, rounds_of):
            rounds.append(time_round(recording))
    rows = []
    for recording, rounds in zip(recordings, rounds_of):
        variant = recording.variant
        valid = recording.valid
        figures = {
            name: min(float(np.percentile(times[index][valid], q)) if valid.any() else math.nan for times in rounds)
            for name, index, q in (("median_us", 0, 50), ("p99_us", 0, 99), ("cpu_median_us", 1, 50), ("cpu_p99_us", 1, 99))
        }
        rows.append(
            {
                "controller": recording.simulation.scenario.controller.type,
                "label": variant.label,
                "scenario": variant.scenario
                + "".join(f" --set {o}" for o in variant.overrides)
                + (f" (path flown by {variant.path})" if variant.path else ""),
                "calls": len(recording.inputs),
                "valid_calls": int(valid.sum()),
                **figures,
                "target_us": TARGET_US,
                "ok": bool(figures["median_us"] < TARGET_US),
            }
        )
    return rows


def uncovered_controllers() -> list[str]:
    """Registered controllers with no variant (a new controller needs a row here)."""
    covered = {variant_controller(v) for v in VARIANTS}
    return [name for name in available_controllers() if name not in covered]


def variant_controller(variant: Variant) -> str:
    return load_scenario(SCENARIOS / variant.scenario, list(variant.overrides)).controller.type


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5, help="timed replays per variant (min over rounds)")
    parser.add_argument("--steps", type=int, default=300, help="closed-loop control steps recorded per variant")
    parser.add_argument("--only", default=None, help="run only variants whose label contains this")
    args = parser.parse_args()
    print(f"machine: {machine()}")
    print(f"{args.repeats} rounds, up to {args.steps} calls each; figures are min over rounds; target < {TARGET_US:.0f} us")
    rows = controller_timings(args.repeats, args.steps, args.only)
    width = max(len(row["label"]) for row in rows)
    print(f"{'':<{width}}  {'':>9}  {'wall time (us)':^19}  {'CPU time (us)':^19}")
    print(f"{'variant':<{width}}  {'valid/all':>9}  {'median':>9}  {'p99':>8}  {'median':>9}  {'p99':>8}  target")
    for row in rows:
        verdict = "ok" if row["ok"] else "OVER"
        calls = f"{row['valid_calls']}/{row['calls']}"
        print(
            f"{row['label']:<{width}}  {calls:>9}  {row['median_us']:>9.1f}  {row['p99_us']:>8.1f}  "
            f"{row['cpu_median_us']:>9.1f}  {row['cpu_p99_us']:>8.1f}  {verdict}"
        )
    missing = uncovered_controllers()
    if missing and args.only is None:
        print(f"controllers without a variant: {', '.join(missing)}")


if __name__ == "__main__":
    main()
