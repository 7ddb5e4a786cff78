"""The study engine's speed, side by side in one run: one worker, two local processes and Ray with 2 CPUs on
the same 40-trial sweep, and the engine's own cost per trial beside the trial's run time.

    python scripts/bench_sweep.py [--trials 40] [--set KEY=VALUE ...]

The workload is scenarios/sweep_face_ibvs.yaml (IBVS, random start and goal) run for ``duration_s`` with
``termination.stop_on_convergence=false``, so every trial costs the same. Each backend runs the trials in
the same batches of 20 (one Simulation of a world per trial), so that a speed-up is the workers' and not a
batch size's (a bigger batch costs less a trial: one worker's time for one batch of 40 is printed too). Ray is
started once before the timings, and its two workers warmed by a 2-trial sweep (as a cluster in use is, before
``--address`` points at it; its start is printed apart). The local pool's time includes starting its workers.
Every backend must give the same rows. The engine's overhead is the one-worker sweep's wall time (checks,
draws, batches, the Parquet table, the manifest) less the trials' own run time (the time their Simulations
took, ``run_s`` summed), per trial, as a share of a trial's run time.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import pandas as pd

import vsim  # noqa: F401  (chooses the GL back end before mujoco loads)
from vsim.study.engine import execute, prepare
from vsim.study.plan import BACKEND_COLUMNS
from vsim.study.spec import load_study

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "sweep_face_ibvs.yaml"
WORKLOAD = ["duration_s=20", "termination.stop_on_convergence=false"]
BATCH = 20


def timed(trials: int, overrides: list[str], backend: str, workers: int | None, batch_size: int = BATCH) -> tuple[float, pd.DataFrame]:
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        study = load_study(SCENARIO, cli_set=overrides, trials=trials)
        study.batch_size = batch_size
        outcome = execute(prepare(study, Path(out)), backend=backend, workers=workers)
        wall = time.perf_counter() - start
    return wall, pd.DataFrame(outcome.rows)


def busy(frame: pd.DataFrame, wall: float) -> str:
    """The trials' run time summed over the wall time: how many ran at once, on average."""
    return f"{frame['run_s'].sum() / wall:.2f} trials running at once on average"


def trial_results(frame: pd.DataFrame) -> pd.DataFrame:
    return frame.drop(columns=[c for c in BACKEND_COLUMNS if c in frame]).sort_values("key").reset_index(drop=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=40)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="extra scenario overrides")
    args = parser.parse_args()
    overrides = WORKLOAD + args.set
    print(f"{args.trials} trials of {SCENARIO.name} ({', '.join(overrides)}); {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.1f} at the start")

    one, frame = timed(args.trials, overrides, "local", 1)
    one_batch, _ = timed(args.trials, overrides, "local", 1, batch_size=args.trials)
    pool, pool_frame = timed(args.trials, overrides, "local", 2)
    import logging

    import ray

    started = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.ERROR, log_to_driver=False)
    ray_start = time.perf_counter() - started
    try:
        timed(2, ["duration_s=0.5"], "ray", None, batch_size=1)  # each Ray worker imports vsim once, as on a cluster in use
        on_ray, ray_frame = timed(args.trials, overrides, "ray", None)
    finally:
        ray.shutdown()
    reference = trial_results(frame)
    for name, other in (("2 local processes", pool_frame), ("Ray", ray_frame)):
        pd.testing.assert_frame_equal(trial_results(other), reference, obj=name)
    run_s = float(frame["run_s"].sum())
    overhead = (one - run_s) / args.trials
    per_trial = run_s / args.trials
    print(f"  the same rows on every backend; {int((frame['status'] == 'ok').sum())} trials ran, "
          f"{int(frame['converged'].sum())} converged")
    print(f"  1 worker          : {one:7.2f} s                    ({busy(frame, one)})")
    print(f"  1 worker, 1 batch : {one_batch:7.2f} s   (all {args.trials} trials in one Simulation)")
    print(f"  2 local processes : {pool:7.2f} s   speed-up {one / pool:5.2f}x   ({busy(pool_frame, pool)}; "
          "the time includes starting the 2 workers)")
    print(f"  Ray, 2 CPUs       : {on_ray:7.2f} s   speed-up {one / on_ray:5.2f}x (target >= 1.8x)   ({busy(ray_frame, on_ray)}); "
          f"ray.init took {ray_start:.1f} s before, and a warm-up of 2 trials")
    print(f"  engine overhead   : {1000 * overhead:7.1f} ms a trial beside its {1000 * per_trial:.1f} ms run "
          f"= {100 * overhead / per_trial:.1f}% (target <= 5%)")
    print(f"  load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
