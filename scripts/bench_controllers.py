"""Controller compute time per ``step`` call, for every registered controller and measurement variant, at one
simulation and at 256 in one batch.

Each variant is a bundled scenario (scenarios/, with the overrides listed in VARIANTS), built and
run exactly as the runner runs it (:class:`vsim.run.runner.Simulation`, ``run_simulation``) for
``--steps`` control steps, keeping every (measurement, camera twist) the controller was handed:
poses along its own path, analytic sensor with exact pixels or 3 px noise and 25% focal error. The timing
replays that sequence:

* N = 1: the controller itself, each call timed (median over the valid calls), in a replay of its own;
* N = 256: a controller built from the goal repeated in 256 worlds, each call given the recorded
  measurement repeated in 256 rows, in a second replay; the figure is the median call time over 256.

Each round resets the controllers; round r of every variant runs before round r + 1 of any, and
each figure is the minimum over rounds (robust to other load). Times are this thread's CPU time
(``thread_time_ns``). Where the controller calls OpenCV per view (PnP; the two-stage homography),
the batched call's OpenCV time is measured apart (the same calls on the same rows) and the law's
own time per simulation is the rest. Targets (issue 16): median <= 1 ms at N = 1, and <= 10 us per
simulation at N = 256 for the law (OpenCV's cost per view is reported beside it).

Run: ``python scripts/bench_controllers.py [--repeats 5] [--steps 200] [--only TEXT]``.
``controller_timings(repeats=...)`` returns the rows as dicts (for scripts/bench.py).
"""
from __future__ import annotations

import argparse
import gc
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import vsim  # noqa: F401  (chooses the GL back end before mujoco is imported)
from vsim.controllers.base import available_controllers
from vsim.measurement import Measurement
from vsim.run.runner import Simulation, run_simulation
from vsim.run.scenario import load_scenario
from vsim.vision.homography import opencv_decompositions, pixel_homographies
from vsim.vision.pnp import measured_pose

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"
TARGET_SINGLE_US = 1000.0
TARGET_PER_SIMULATION_US = 10.0
BATCH = 256


@dataclass(frozen=True)
class Variant:
    label: str  # what the row measures
    scenario: str  # path under scenarios/: the timed controller and its configuration
    overrides: tuple[str, ...] = ()  # vsim run --set style


NOISY = ("sensing.noise_px=3.0", "estimate.focal_error=0.25")

#: Every controller in each measurement variant the bundled scenarios use. two_stage_homography
#: gets a new frame at every control step (rate_hz null): at 10 frames/s most calls would
#: return the held command.
VARIANTS = (
    Variant("ibvs, pose provided", "classical/ibvs_rot90.yaml"),
    Variant("ibvs, PnP (4 coplanar)", "quickstart.yaml"),
    Variant("ibvs, PnP (8, pyramid)", "env_pyramid.yaml"),
    Variant("ibvs, L(s*, Z*) (interaction desired)", "quickstart.yaml", ("controller.gains.interaction=desired",)),
    Variant("pbvs, pose provided", "classical/pbvs_face.yaml"),
    Variant("pbvs, PnP", "classical/pbvs_face.yaml", ("sensing.provide_pose=false",)),
    Variant("nf_polyhedron kinematic, pose provided", "paper000/fig2a_nf.yaml"),
    Variant("nf_polyhedron damped, pose provided", "paper000/fig2a_nf_damped.yaml"),
    Variant("nf_polyhedron kinematic, PnP", "env_face.yaml"),
    Variant("nf_polyhedron damped, PnP", "paper000/fig2a_nf_damped.yaml", ("sensing.provide_pose=false",)),
    Variant("image_potential, pose provided", "paper000/fig2b_image_potential.yaml"),
    Variant("image_potential, PnP", "paper000/fig2b_image_potential.yaml", ("sensing.provide_pose=false",)),
    Variant("image_potential_obstacle, pose provided", "paper000/fig2c_obstacle_potential.yaml"),
    Variant("image_potential_obstacle, PnP", "paper000/fig2c_obstacle_potential.yaml", ("sensing.provide_pose=false",)),
    Variant("nf_sphere kinematic, exact sphere", "paper001/sphere_roll170_kinematic.yaml"),
    Variant("nf_sphere damped, exact sphere", "paper001/sphere_roll170_damped.yaml"),
    Variant("nf_sphere kinematic, cloud approximation", "paper001/cloud_approximation_kinematic.yaml"),
    Variant("nf_sphere kinematic, cloud PnP", "paper001/cloud_pnp_kinematic.yaml"),
    Variant("two_stage_homography, 3 px noise, 25% focal", "paper002/cunha2011_sec4.yaml", ("sensing.rate_hz=null",)),
    Variant("two_stage_homography, ideal", "paper002/cunha2011_sec4_ideal.yaml", ("sensing.rate_hz=null",)),
    Variant("ibvs, PnP, noisy", "quickstart.yaml", NOISY),
    Variant("ibvs, PnP (8, pyramid), noisy", "env_pyramid.yaml", NOISY),
    Variant("pbvs, PnP, noisy", "classical/pbvs_face.yaml", ("sensing.provide_pose=false", *NOISY)),
    Variant("nf_polyhedron kinematic, PnP, noisy", "env_face.yaml", NOISY),
    Variant("nf_polyhedron damped, PnP, noisy", "paper000/fig2a_nf_damped.yaml", ("sensing.provide_pose=false", *NOISY)),
    Variant("image_potential, PnP, noisy", "paper000/fig2b_image_potential.yaml", ("sensing.provide_pose=false", *NOISY)),
    Variant(
        "image_potential_obstacle, PnP, noisy", "paper000/fig2c_obstacle_potential.yaml", ("sensing.provide_pose=false", *NOISY)
    ),
    Variant("nf_sphere kinematic, exact sphere, noisy", "paper001/sphere_roll170_kinematic.yaml", NOISY),
    Variant("nf_sphere kinematic, cloud approximation, noisy", "paper001/cloud_approximation_kinematic.yaml", NOISY),
    Variant("nf_sphere kinematic, cloud PnP, noisy", "paper001/cloud_pnp_kinematic.yaml", NOISY),
)


class Recorded:
    """A controller wrapper that keeps every (measurement, twist) handed to it and the command's validity."""

    def __init__(self, controller):
        self.controller = controller
        self.output = controller.output
        self.inputs: list[tuple[Measurement, np.ndarray]] = []
        self.valid: list[bool] = []

    def step(self, measurement, camera_twist):
        command = self.controller.step(measurement, camera_twist)
        self.inputs.append((measurement, camera_twist))
        self.valid.append(bool(command.valid[0]))
        return command

    def reset(self, worlds=None) -> None:
        self.controller.reset(worlds)


@dataclass
class Recording:
    variant: Variant
    single: object  # the timed controller (one world)
    batched: object  # the same controller built for BATCH worlds
    inputs: list  # (measurement, camera twist) per control step
    valid: np.ndarray  # (calls,) bool: the command was valid
    opencv: str | None  # 'pnp' or 'homography': what OpenCV does per view in its step


def tiled(measurement: Measurement, count: int) -> Measurement:
    """The measurement of one world repeated in ``count`` worlds."""
    rows = measurement.select(np.zeros(count, dtype=np.int64))
    return rows.replace(worlds=np.arange(count))


def opencv_work(scenario, controller) -> str | None:
    """What OpenCV does per view in the controller's step: 'pnp' (no pose from the sensor, a pose-based law),
    'homography' (the two-stage law), or nothing."""
    kind, gains = scenario.controller.type, scenario.controller.gains
    if kind == "two_stage_homography":
        return "homography"
    if scenario.sensing.provide_pose:
        return None
    if kind == "nf_sphere":
        return "pnp" if gains.get("measurement") == "pnp" and scenario.target.type == "point_cloud" else None
    if kind == "ibvs" and not controller.needs_pose:
        return None
    return "pnp"


def record(variant: Variant, steps: int) -> Recording:
    """Fly ``steps`` control steps on the runner and keep what the controller saw, and whether it could act."""
    base = load_scenario(SCENARIOS / variant.scenario, list(variant.overrides))
    period = base.dynamics.control_period_steps * base.dynamics.dt
    overrides = [*variant.overrides, f"duration_s={steps * period}", "termination.stop_on_convergence=false"]
    scenario = load_scenario(SCENARIOS / variant.scenario, overrides)
    timed = Simulation(scenario)
    recorded = Recorded(timed.controller)
    timed.controller = recorded
    run_simulation(timed)
    timed.controller = recorded.controller
    inputs = recorded.inputs[:steps]
    timed.controller.reset()
    valid = np.array([bool(timed.controller.step(m, t).valid[0]) for m, t in inputs])
    batched = type(timed.controller)(tiled(timed.controller.goal, BATCH), timed.estimate, dict(scenario.controller.gains))
    return Recording(variant, timed.controller, batched, inputs, valid, opencv_work(scenario, timed.controller))


def opencv_part(recording: Recording, measurement: Measurement) -> None:
    """The OpenCV calls of one batched step, alone: PnP of every row, or the homography and its decomposition."""
    controller = recording.batched
    if recording.opencv == "pnp":
        measured_pose(measurement, controller.estimate.camera, controller.estimate.target)
    elif recording.opencv == "homography":
        reconstructor = controller.reconstructor
        homographies = pixel_homographies(reconstructor.desired_upper_px[measurement.worlds], measurement.pixels[:, :4])
        opencv_decompositions(np.where(np.isfinite(homographies), homographies, np.eye(3)))


def time_round(recording: Recording) -> dict[str, np.ndarray]:
    """CPU microseconds (this thread) of each step call of one replay at N = 1, then of one at N = BATCH (and
    OpenCV's part of each batched call): each replay a loop of its own calls, as a run makes them (a batched call
    between two single ones would leave the single one a cold cache: 30-40% slower)."""
    clock = time.thread_time_ns
    single, batched = recording.single, recording.batched
    single.reset()
    batched.reset()
    times = {"single": [], "batch": [], "opencv": []}
    gc.collect()
    for measurement, twist in recording.inputs:
        start = clock()
        single.step(measurement, twist)
        times["single"].append(clock() - start)
    gc.collect()
    for measurement, twist in recording.inputs:
        rows, twists = tiled(measurement, BATCH), np.repeat(twist, BATCH, axis=0)
        start = clock()
        batched.step(rows, twists)
        times["batch"].append(clock() - start)
        start = clock()
        opencv_part(recording, rows)
        times["opencv"].append(clock() - start if recording.opencv else 0)
    times = {name: np.array(values) * 1e-3 for name, values in times.items()}
    times["law"] = times["batch"] - times["opencv"]  # each batched call less its own OpenCV part
    return times


def controller_timings(repeats: int = 5, steps: int = 200, only: str | None = None) -> list[dict]:
    """One row per variant (see VARIANTS), each figure the minimum over ``repeats`` rounds of the median over the
    valid calls: ``single_us`` (N = 1), ``batch_us`` (N = BATCH, per call), ``per_simulation_us`` (batch / BATCH),
    ``opencv_per_view_us`` and ``law_per_simulation_us`` (the median over the calls of each one's time less its own
    OpenCV part, 0 where that is within the timing's noise), the verdicts ``single_ok``, ``batch_ok``."""
    recordings = [record(variant, steps) for variant in VARIANTS if only is None or only in variant.label]
    rounds_of = [[] for _ in recordings]
    for _ in range(repeats):
        for recording, rounds in zip(recordings, rounds_of):
            rounds.append(time_round(recording))
    rows = []
    for recording, rounds in zip(recordings, rounds_of):
        valid = recording.valid

        def best(name: str) -> float:
            return min(float(np.median(times[name][valid])) if valid.any() else math.nan for times in rounds)

        single, batch, opencv, law = best("single"), best("batch"), best("opencv"), best("law")
        if law < -0.05 * batch:  # far beyond the timing's noise: the OpenCV part timed is work the step does not do
            raise RuntimeError(f"{recording.variant.label}: its OpenCV part ({opencv:.0f} us) took longer than its whole "
                               f"step ({batch:.0f} us): opencv_work names work the step does not do")
        law = max(law, 0.0) / BATCH  # a law within the noise of OpenCV's time: 0
        rows.append({
            "controller": recording.single.name,
            "label": recording.variant.label,
            "calls": len(recording.inputs),
            "valid_calls": int(valid.sum()),
            "single_us": single,
            "batch_us": batch,
            "per_simulation_us": batch / BATCH,
            "opencv_per_view_us": opencv / BATCH,
            "law_per_simulation_us": law,
            "single_ok": bool(single <= TARGET_SINGLE_US),
            "batch_ok": bool(law <= TARGET_PER_SIMULATION_US),
        })
    return rows


def uncovered_controllers() -> list[str]:
    """Registered controllers with no variant (a new controller needs a row here)."""
    covered = {load_scenario(SCENARIOS / v.scenario, list(v.overrides)).controller.type for v in VARIANTS}
    return [name for name in available_controllers() if name not in covered]


def print_rows(rows: list[dict]) -> None:
    width = max(len(row["label"]) for row in rows)
    print("medians of CPU time per call over the calls whose command is valid; targets: N=1 us <= "
          f"{TARGET_SINGLE_US:g}, law us/sim <= {TARGET_PER_SIMULATION_US:g} (the N=256 call less OpenCV's per view)")
    print(f"{'variant':<{width}}  {'valid':>7}  {'N=1 us':>8}  {'N=256 us/sim':>12}  {'OpenCV us/view':>14}  "
          f"{'law us/sim':>10}  verdict")
    for row in rows:
        over = [name for name, ok in (("N=1", row["single_ok"]), ("law", row["batch_ok"])) if not ok]
        verdict = "ok" if not over else " and ".join(over) + " OVER"
        print(
            f"{row['label']:<{width}}  {row['valid_calls']:>3}/{row['calls']:<3}  {row['single_us']:8.1f}  "
            f"{row['per_simulation_us']:12.2f}  {row['opencv_per_view_us']:14.2f}  {row['law_per_simulation_us']:10.2f}  {verdict}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5, help="timed replays per variant (min over rounds)")
    parser.add_argument("--steps", type=int, default=200, help="closed-loop control steps recorded per variant")
    parser.add_argument("--only", default=None, help="run only variants whose label contains this")
    args = parser.parse_args()
    rows = controller_timings(args.repeats, args.steps, args.only)
    print_rows(rows)
    missing = uncovered_controllers()
    if missing and args.only is None:
        print(f"controllers without a variant: {', '.join(missing)}")


if __name__ == "__main__":
    main()
