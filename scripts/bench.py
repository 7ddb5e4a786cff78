"""vsim's speed figures, each measured side by side with its reference in one run, printed with its target.

    python scripts/bench.py [--quick] [--json runs/bench.json] [--no-peer]

1. One simulation: the analytic IBVS loop (sense, control, record, 10 MuJoCo physics steps of the damped
   camera body per control step) on the Machine Vision Toolbox's 4-point case
   (scenarios/classical/mvtb_ibvs_4points.yaml), control steps/s, against the toolbox's own
   ``IBVS.step`` loop on the same case (run in its own virtual environment, build/mvtb-venv, created
   with pip if absent). Target: >= 3x the toolbox.
2. The same case batched: N = 256 simulations in lockstep, control steps per CPU second (per core: the
   loop's CPU time, all threads), against the toolbox (target >= 15x) and against the MuJoCo steps alone
   of the same loop (the CPU time of its physics steps, ``Worlds.step``: the physics floor; target >= 0.7x).
   Item 1 prints the one simulation's physics floor beside it: the most its loop could reach.
   Beside items 1 and 2 (no target of their own): the same case in vsim's kinematic mode, the toolbox's
   own model (the camera follows each twist exactly, one pose update per 10 ms control step, no physics),
   and the physics of N bodies alone two ways: vsim's (the bodies in one MuJoCo model) and ``mujoco.rollout``
   of N one-body models (the way the worlds were stepped before 2026-12-24).
3. Paper 000's NF kinematic study row (scripts/study_face.py, 200 pairs) batched (one Simulation of all
   pairs) against the same trials one at a time, trials per CPU second on one core. Target >= 5x, the
   same outcomes.
4. Controller compute time per ``step`` call, every controller (scripts/bench_controllers.py): median
   <= 1 ms at N = 1 and <= 10 us per simulation at N = 256 for the law (OpenCV's cost per view beside it).
5. Rendered loop: the quickstart scenario with the rendered camera (640x480, render + detect + control
   + physics every control step), frames/s, against bare ``mujoco.Renderer`` frames of the same scene,
   size and path.
6. Env: ``vsim/ServoFace-v0`` features-mode steps/s against Gymnasium's ``InvertedPendulum-v5``, and the
   env's MuJoCo steps alone (its ``Worlds.step`` time) as env steps/s: the most it could reach.
7. Cross-check with the toolbox: the IBVS case in vsim's kinematic mode, one 0.1 s control step per
   toolbox step, camera paths compared step by step; once with the toolbox as shipped and once with its
   first-order camera update replaced by the exponential map.

Each pair is measured in interleaved rounds (5 by default) after an untimed warm-up, and the best round
of each is kept, so that load from other processes and the machine's drift hurt both sides alike.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import vsim  # noqa: F401  (chooses the GL back end before mujoco is imported)
import mujoco

from vsim.math.se3 import Pose
from vsim.run.atomic import write_text
from vsim.run.plots import goal_pixels
from vsim.run.runner import Simulation, run_simulation
from vsim.run.scenario import load_scenario
from vsim.sim.render import eye_option, mujoco_renderer, render_settings
from vsim.sim.scene import CAMERA_NAME

from bench_controllers import controller_timings, print_rows  # noqa: E402  (scripts/, beside this file)

ROOT = Path(__file__).resolve().parent.parent
MVTB_SCENARIO = ROOT / "scenarios" / "classical" / "mvtb_ibvs_4points.yaml"
QUICKSTART = ROOT / "scenarios" / "quickstart.yaml"
PEER_VENV = ROOT / "build" / "mvtb-venv"
PEER_SCRIPT = ROOT / "scripts" / "peers" / "mvtb_ibvs.py"
PEER_PACKAGE = "machinevision-toolbox-python"
BATCH = 256
#: The toolbox's model in vsim: the kinematic plant at the damped case's control rate (10 ms).
KINEMATIC_10MS = ["dynamics.mode=kinematic", "dynamics.dt=0.01", "dynamics.control_period_steps=1"]

TARGETS = {
    "single_vs_toolbox": 3.0,
    "batched_vs_toolbox": 15.0,
    "batched_vs_mujoco": 0.7,
    "study_batched_vs_single": 5.0,
    "controller_single_us": 1000.0,
    "controller_per_simulation_us": 10.0,
    "rendered_vs_bare": 0.6,
    "env_vs_pendulum": 1.0,
}


def loop_rates(path: Path, overrides: list[str], count: int = 1) -> tuple[float, float, float, list]:
    """Control steps per wall second and per CPU second of ``count`` simulations of the scenario in one batch
    (convergence does not stop them; timed over the runner's loop and the metrics after it), the CPU seconds of
    that loop spent stepping MuJoCo (``Worlds.step``), and the results."""
    scenario = load_scenario(path, ["termination.stop_on_convergence=false", *overrides])
    simulation = Simulation(scenario, seeds=[scenario.seed] * count)
    in_mujoco = [0.0]
    step = simulation.worlds.step

    def timed_step(*args, **kwargs):
        started = time.process_time()
        step(*args, **kwargs)
        in_mujoco[0] += time.process_time() - started

    simulation.worlds.step = timed_step
    try:
        wall, cpu = time.perf_counter(), time.process_time()
        results = run_simulation(simulation)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    finally:
        simulation.close()
    steps = sum(result.metrics.steps for result in results)
    return steps / wall, steps / cpu, in_mujoco[0], results


def stepping_rates(count: int, periods: int = 100) -> tuple[float, float]:
    """Control periods (10 physics steps of one damped camera body) per CPU second, ``count`` bodies of the toolbox's
    case from its start, each pushed by a wrench: vsim's stepping (``Worlds.step``, the bodies in one MuJoCo model)
    and, beside it, ``mujoco.rollout`` of ``count`` copies of the scene's one-body model driven by its six motors."""
    from mujoco import rollout

    simulation = Simulation(load_scenario(MVTB_SCENARIO), seeds=list(range(count)))
    try:
        worlds, scene = simulation.worlds, simulation.scene
        steps = simulation.scenario.dynamics.control_period_steps
        wrench = np.tile([0.05, -0.02, 0.1, 0.001, 0.002, -0.001], (count, 1))
        start = worlds.states.copy()
        worlds.step(worlds.all, wrench, steps)  # warm-up: the stepping models are made on first use
        cpu = time.process_time()
        for _ in range(periods):
            worlds.step(worlds.all, wrench, steps)
        ours = periods * count / (time.process_time() - cpu)
        controls = np.zeros((count, steps, scene.model.nu))
        controls[:, :, scene.wrench_actuators] = wrench[:, None, :]
        runner, data = rollout.Rollout(nthread=0), [mujoco.MjData(scene.model)]
        out = np.empty((count, steps, scene.state_size))
        cpu = time.process_time()
        for _ in range(periods):
            runner.rollout([scene.model] * count, data, start, controls, nstep=steps, state=out, skip_checks=True)
        return ours, periods * count / (time.process_time() - cpu)
    finally:
        simulation.close()


def ensure_peer_venv() -> Path:
    """The toolbox's interpreter, installing it into build/mvtb-venv on first use."""
    python = PEER_VENV / "bin" / "python"
    if not python.exists():
        print(f"installing {PEER_PACKAGE} into {PEER_VENV} (first run only) ...", flush=True)
        subprocess.run([sys.executable, "-m", "venv", str(PEER_VENV)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "-q", PEER_PACKAGE], check=True)
    return python


def peer_rate(python: Path, repeats: int, timed_steps: int = 2000, exponential: bool = False) -> dict:
    command = [str(python), str(PEER_SCRIPT), str(timed_steps), str(repeats)]
    if exponential:
        command.append("--exponential-update")
    return json.loads(subprocess.run(command, check=True, capture_output=True, text=True).stdout)


def bench_ibvs(rounds: int, python: Path | None, duration_s: float) -> dict:
    """Items 1 and 2: one simulation, N = BATCH (with the CPU time its MuJoCo steps took), the toolbox;
    interleaved rounds."""
    figures = {
        "single": [], "batched_cpu": [], "batched_wall": [], "mujoco": [], "toolbox": [],
        "kinematic_single": [], "kinematic_batched_cpu": [], "stepping": [], "stepping_rollout": [], "toolbox_cpu": [],
        "mujoco_single": [],
    }
    overrides = [f"duration_s={duration_s}"]
    kinematic = [*KINEMATIC_10MS, *overrides]
    loop_rates(MVTB_SCENARIO, ["duration_s=0.2"])  # warm-up: OpenCV, numpy and MuJoCo load their code
    for _ in range(rounds):
        single, _, in_mujoco, results = loop_rates(MVTB_SCENARIO, overrides)
        figures["single"].append(single)
        figures["mujoco_single"].append(sum(result.metrics.steps for result in results) / in_mujoco)
        wall, cpu, in_mujoco, batch = loop_rates(MVTB_SCENARIO, overrides, BATCH)
        figures["batched_wall"].append(wall)
        figures["batched_cpu"].append(cpu)
        figures["mujoco"].append(sum(result.metrics.steps for result in batch) / in_mujoco)
        figures["kinematic_single"].append(loop_rates(MVTB_SCENARIO, kinematic)[0])
        figures["kinematic_batched_cpu"].append(loop_rates(MVTB_SCENARIO, kinematic, BATCH)[1])
        stepping, stepping_rollout = stepping_rates(BATCH)
        figures["stepping"].append(stepping)
        figures["stepping_rollout"].append(stepping_rollout)
        if python is not None:
            peer = peer_rate(python, 1)
            figures["toolbox"].append(peer["steps_per_s"])
            figures["toolbox_cpu"].append(peer["steps_per_cpu_s"])
    best = {name: max(rates) if rates else None for name, rates in figures.items()}
    best["batched_vs_mujoco"] = max(cpu / floor for cpu, floor in zip(figures["batched_cpu"], figures["mujoco"]))
    result = results[0]
    best.update(
        rounds=figures,
        converged_s=result.metrics.time_to_converge_s,
        final_camera_in_world=result.trajectory.camera_in_world[-1][:3, 3].tolist(),
    )
    if python is not None:
        best["toolbox_iterations_to_tolerance"] = peer["iterations_to_tolerance"]
        best["toolbox_final_camera_position"] = peer["positions"][-1]
    return best


def bench_study(rounds: int, pairs: int) -> dict:
    """Item 3: the NF kinematic row of paper 000's study, batched and one trial at a time (vsim.study.face)."""
    from vsim.study.face import batched_against_one_at_a_time

    best = None
    for _ in range(rounds):
        figures = batched_against_one_at_a_time(pairs=pairs)
        if best is None or figures["batched_trials_per_s"] / figures["single_trials_per_s"] > best["ratio"]:
            best = {**figures, "ratio": figures["batched_trials_per_s"] / figures["single_trials_per_s"]}
    return best


def bare_render_rate(simulation: Simulation, poses: Pose, repeats: int = 1) -> float:
    """Frames/s of bare mujoco.Renderer on the run's scene, size and settings, along ``poses``."""
    camera, scene = simulation.camera, simulation.scene
    renderer = mujoco_renderer(scene.model, camera.width, camera.height, render_settings(simulation.target))
    option = eye_option()
    states = scene.states_at(poses)
    try:
        started = time.perf_counter()
        for _ in range(repeats):
            for state in states:
                data = scene.load(state)
                renderer.update_scene(data, camera=CAMERA_NAME, scene_option=option)
                renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
                renderer.render()
        return repeats * len(states) / (time.perf_counter() - started)
    finally:
        renderer.close()


def bench_rendered(rounds: int, duration_s: float) -> dict:
    overrides = ["sensing.mode=rendered", f"duration_s={duration_s}"]
    ours, bare = [], []
    loop_rates(QUICKSTART, [*overrides[:1], "duration_s=0.2"])
    for _ in range(rounds):
        rate, _, _, (result,) = loop_rates(QUICKSTART, overrides)
        ours.append(rate)
        simulation = Simulation(load_scenario(QUICKSTART, overrides))
        try:
            bare.append(bare_render_rate(simulation, Pose.from_matrix(result.trajectory.target_in_camera)))
        finally:
            simulation.close()
    camera = result.scenario.camera.camera()
    return {
        "size": f"{camera.width}x{camera.height}", "frames": result.metrics.steps, "vsim_frames_per_s": max(ours),
        "bare_frames_per_s": max(bare), "ratio": max(ours) / max(bare), "converged": result.metrics.converged,
    }


def bench_env(rounds: int, seconds: float) -> dict:
    import gymnasium as gym

    from bench_env import PENDULUM, physics_rate, single_rate

    ours, pendulum, physics = [], [], []
    env = gym.make("vsim/ServoFace-v0", observation="features")
    reference = gym.make(PENDULUM)
    try:
        for _ in range(rounds):
            ours.append(single_rate(env, seconds))
            pendulum.append(single_rate(reference, seconds))
            physics.append(physics_rate(env, seconds))
    finally:
        env.close()
        reference.close()
    return {
        "vsim_steps_per_s": max(ours), "pendulum_steps_per_s": max(pendulum), "ratio": max(ours) / max(pendulum),
        "vsim_mujoco_steps_per_s": max(physics),
    }


def pixel_error_norms(trajectory, goal: np.ndarray) -> np.ndarray:
    """|s - s*| over the 4 points' 8 pixel coordinates at each recorded step, as the toolbox's eterm measures it."""
    pixels = trajectory.true_pixels
    return np.linalg.norm((pixels - goal).reshape(len(pixels), -1), axis=1)


def bench_crosscheck(python: Path) -> dict:
    """Item 7: vsim's kinematic IBVS, one control step per toolbox step (0.1 s at k 0.8/s is the toolbox's lambda
    0.08), against the toolbox's camera path, step by step, both as shipped (its first-order SE3.Delta update) and
    with the exponential update vsim's kinematic plant uses."""
    overrides = ["dynamics.mode=kinematic", "dynamics.dt=0.1", "dynamics.control_period_steps=1", "duration_s=15"]
    (result,) = loop_rates(MVTB_SCENARIO, overrides)[3]
    errors = pixel_error_norms(result.trajectory, goal_pixels(result))
    path = result.trajectory.camera_in_world[:, :3, 3]  # the toolbox's world is vsim's target frame moved by SE3.Tz(3)
    below = np.flatnonzero(errors < 0.5)
    figures = {"vsim_steps_to_tolerance": int(below[0]) + 1 if below.size else None}
    for update, exponential in (("toolbox", False), ("exponential", True)):
        peer = peer_rate(python, 1, timed_steps=len(path) - 1, exponential=exponential)
        peer_path = np.asarray(peer["positions"]) - [0.0, 0.0, 3.0]
        steps = min(len(path), len(peer_path))
        gaps = np.linalg.norm(path[:steps] - peer_path[:steps], axis=1)
        figures[update] = {
            "largest_gap_m": float(gaps.max()), "largest_gap_step": int(gaps.argmax()),
            "gap_after_10_steps_m": float(gaps[10:].max()), "compared_steps": steps,
            "steps_to_tolerance": peer["iterations_to_tolerance"],
        }
    return figures


def verdict(value: float | None, target: float, higher_is_better: bool = True) -> str:
    if value is None or value != value:
        return "not measured"
    met = value >= target if higher_is_better else value <= target
    return f"target {'>=' if higher_is_better else '<='} {target:g}: {'met' if met else 'NOT met'}"


def report(figures: dict) -> None:
    ibvs = figures["ibvs"]
    toolbox, toolbox_cpu = ibvs["toolbox"], ibvs["toolbox_cpu"]
    print("\n1-2. analytic IBVS, the toolbox's 4-point case (control steps/s, best round; batched: per CPU second)")
    print(f"   vsim, one simulation (damped body, 10 physics steps/step) {ibvs['single']:10.0f}")
    print(f"   MuJoCo steps alone of the one simulation (Worlds.step)   {ibvs['mujoco_single']:10.0f}  (per CPU s: its most)")
    print(f"   vsim, {BATCH} simulations batched, per core                {ibvs['batched_cpu']:10.0f}  ({ibvs['batched_wall']:.0f} per wall s)")
    print(f"   MuJoCo steps alone of the batched loop (Worlds.step)     {ibvs['mujoco']:10.0f}")
    print(f"   physics alone, {BATCH} bodies: vsim's stepping (one model)    {ibvs['stepping']:10.0f}  (control periods per CPU s)")
    print(f"   physics alone, {BATCH} bodies: mujoco.rollout, one model each {ibvs['stepping_rollout']:10.0f}  "
          f"(vsim's {ibvs['stepping'] / ibvs['stepping_rollout']:.1f}x)")
    print(f"   vsim kinematic (the toolbox's model), one simulation      {ibvs['kinematic_single']:10.0f}")
    print(f"   vsim kinematic, {BATCH} simulations batched, per core       {ibvs['kinematic_batched_cpu']:10.0f}")
    if toolbox:
        print(f"   Machine Vision Toolbox IBVS.step                         {toolbox:10.0f}  ({toolbox_cpu:.0f} per CPU s)")
        print(f"   one simulation / toolbox  {ibvs['single'] / toolbox:6.2f}  ({verdict(ibvs['single'] / toolbox, TARGETS['single_vs_toolbox'])}; per wall s); "
              f"its MuJoCo steps alone / toolbox {ibvs['mujoco_single'] / toolbox_cpu:.2f} (per CPU s)")
        print(f"   batched / toolbox         {ibvs['batched_cpu'] / toolbox_cpu:6.2f}  "
              f"({verdict(ibvs['batched_cpu'] / toolbox_cpu, TARGETS['batched_vs_toolbox'])}; per CPU s, both)")
        print(f"   kinematic: one / toolbox {ibvs['kinematic_single'] / toolbox:6.2f}, batched / toolbox "
              f"{ibvs['kinematic_batched_cpu'] / toolbox_cpu:6.2f} (like for like with the toolbox; the targets are the damped body's)")
        print(f"   cross-check: final camera position vsim {np.round(ibvs['final_camera_in_world'], 4).tolist()}, toolbox "
              f"{np.round(np.asarray(ibvs['toolbox_final_camera_position']) - [0, 0, 3], 4).tolist()} (its grid frame shifted to z = 0)")
    else:
        print("   one simulation / toolbox, batched / toolbox: not measured (--no-peer)")
    print(f"   batched / MuJoCo alone    {ibvs['batched_vs_mujoco']:6.2f}  ({verdict(ibvs['batched_vs_mujoco'], TARGETS['batched_vs_mujoco'])})")
    study = figures["study"]
    print(f"\n3. paper 000's NF kinematic study row, {study['pairs']} pairs, one core (trials per CPU second)")
    print(f"   batched (one simulation of all pairs)  {study['batched_trials_per_s']:8.1f}")
    print(f"   one trial at a time                    {study['single_trials_per_s']:8.1f}")
    print(f"   ratio {study['ratio']:.2f}  ({verdict(study['ratio'], TARGETS['study_batched_vs_single'])}); "
          f"same outcomes: {study['same_outcomes']} ({study['successes']} of {study['pairs']} successes)")
    print("\n4. controller compute time per call (median over valid calls, CPU time)")
    print_rows(figures["controllers"])
    rendered = figures["rendered"]
    print(f"\n5. rendered loop, quickstart at {rendered['size']} (frames/s, best round)")
    print(f"   vsim render + detect + control + physics  {rendered['vsim_frames_per_s']:8.1f}")
    print(f"   bare mujoco.Renderer, same scene and path {rendered['bare_frames_per_s']:8.1f}")
    print(f"   ratio {rendered['ratio']:.3f}  ({verdict(rendered['ratio'], TARGETS['rendered_vs_bare'])}); converged: {rendered['converged']}")
    env = figures["env"]
    print("\n6. Gymnasium env steps/s (single env, random actions, best round)")
    print(f"   vsim/ServoFace-v0, features  {env['vsim_steps_per_s']:10.0f}")
    print(f"   InvertedPendulum-v5          {env['pendulum_steps_per_s']:10.0f}")
    print(f"   vsim's MuJoCo steps alone    {env['vsim_mujoco_steps_per_s']:10.0f}  (its most: "
          f"{env['vsim_mujoco_steps_per_s'] / env['pendulum_steps_per_s']:.2f}x the pendulum)")
    print(f"   ratio {env['ratio']:.2f}  ({verdict(env['ratio'], TARGETS['env_vs_pendulum'])})")
    if "crosscheck" in figures:
        check = figures["crosscheck"]
        print("\n7. cross-check: vsim kinematic IBVS (0.1 s steps) against the toolbox, step by step")
        for update, label in (("toolbox", "as shipped, SE3.Delta (first order)"), ("exponential", "SE3.Exp (vsim's plant)")):
            row = check[update]
            print(f"   {label:<36s} largest gap {row['largest_gap_m'] * 1e3:9.3g} mm at step {row['largest_gap_step']:3d}, "
                  f"{row['gap_after_10_steps_m'] * 1e3:9.3g} mm after step 10; steps to 0.5 px: {row['steps_to_tolerance']}")
        print(f"   vsim: under 0.5 px after {check['vsim_steps_to_tolerance']} steps")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one round each, shorter runs")
    parser.add_argument("--rounds", type=int, default=None, help="rounds per pair (default 5, 1 with --quick)")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures to this JSON file")
    parser.add_argument("--no-peer", action="store_true", help="skip the Machine Vision Toolbox comparison")
    args = parser.parse_args()
    if args.rounds is not None and args.rounds < 1:
        parser.error(f"--rounds {args.rounds}: accepted: 1 or more")
    rounds = args.rounds or (1 if args.quick else 5)
    started = time.perf_counter()
    print(f"vsim bench: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.2f} at start")
    python = None if args.no_peer else ensure_peer_venv()
    figures = {
        "ibvs": bench_ibvs(rounds, python, duration_s=2.0 if args.quick else 6.0),
        "study": bench_study(1 if args.quick else min(rounds, 2), pairs=40 if args.quick else 200),
        "controllers": controller_timings(repeats=2 if args.quick else 5, steps=50 if args.quick else 200),
        "rendered": bench_rendered(rounds, duration_s=2.0 if args.quick else 6.0),
        "env": bench_env(rounds, seconds=0.5 if args.quick else 2.0),
    }
    if python is not None:
        figures["crosscheck"] = bench_crosscheck(python)
    figures["load_average_end"] = os.getloadavg()[0]
    report(figures)
    print(f"\nload average {figures['load_average_end']:.2f} at the end; {time.perf_counter() - started:.0f} s in all")
    if args.json is not None:
        write_text(args.json, json.dumps(figures, indent=2, default=float))


if __name__ == "__main__":
    main()
