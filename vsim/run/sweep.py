"""Monte-Carlo sweeps: N seeded trials of a scenario in parallel processes, resumable.

Trial i uses seed ``seed + i`` (which draws its random initial and goal poses and its noise).
The trials are run in batches on the batched runner (one Simulation of many worlds, one world
per trial; with the rendered sensor, one trial at a time), the batches spread over the worker
processes. Each finished batch's trials are appended to ``trials.jsonl`` at once, so an
interrupted sweep resumes where it stopped; a batch that raises is run again trial by trial, a
trial that raises is recorded with ``termination: error`` and the sweep goes on. Workers are
started with the ``spawn`` method: no GL context or MuJoCo state is inherited from the parent.
"""
from __future__ import annotations

import json
import multiprocessing
import os
import traceback
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

TRIALS_FILE = "trials.jsonl"
SUMMARY_FILE = "summary.json"


BATCH_TRIALS = 64  # trials in one batch at most (the resume granularity)


def run_trials(scenario_path: str, overrides: list[str], seeds: list[int], indices: list[int]) -> list[dict]:
    """Run trials ``indices`` with ``seeds`` as one batch and return their JSON records (never raises): if
    the batch cannot be built or run, each trial is run alone so that only the faulty ones are errors."""
    if len(indices) > 1:
        try:
            return _batch_records(scenario_path, overrides, seeds, indices)
        except Exception:  # noqa: BLE001  (one faulty trial must not take the batch with it)
            pass
    records = []
    for seed, index in zip(seeds, indices):
        try:
            records += _batch_records(scenario_path, overrides, [seed], [index])
        except Exception as error:  # recorded, the sweep goes on
            records.append({
                "trial": index, "seed": seed, "metrics": {"termination": "error", "converged": False},
                "error": f"{type(error).__name__}: {error}", "traceback": traceback.format_exc(limit=5),
            })
    return records


def _batch_records(scenario_path: str, overrides: list[str], seeds: list[int], indices: list[int]) -> list[dict]:
    from vsim.run.runner import Simulation, run_simulation
    from vsim.run.scenario import load_scenario

    scenario = load_scenario(scenario_path, overrides)
    simulation = Simulation(scenario, seeds)
    try:
        results = run_simulation(simulation)
    finally:
        simulation.close()
    return [
        {
            "trial": index, "seed": seed, "initial": _pose_record(result.initial_pose),
            "goal": _pose_record(result.goal_pose), "metrics": result.metrics.to_dict(),
        }
        for index, seed, result in zip(indices, seeds, results)
    ]


def batches(todo: list[int], workers: int, batched: bool) -> list[list[int]]:
    """The trials to run, cut into batches: as many as the workers need to stay busy, BATCH_TRIALS at most
    (one trial a batch when ``batched`` is False)."""
    if not batched:
        return [[index] for index in todo]
    size = max(1, min(BATCH_TRIALS, -(-len(todo) // workers)))
    return [todo[start : start + size] for start in range(0, len(todo), size)]


def _pose_record(pose) -> dict:
    from vsim.math.se3 import matrix_to_quat

    return {"position": [float(v) for v in pose.d], "quat_wxyz": [float(v) for v in matrix_to_quat(pose.R)]}


def load_trials(out: Path) -> list[dict]:
    path = out / TRIALS_FILE
    if not path.exists():
        return []
    trials = []
    for line in path.read_text().splitlines():
        try:
            trials.append(json.loads(line))
        except json.JSONDecodeError:
            continue  # a line cut short by an interruption: that trial runs again
    return trials


def summarize(trials: list[dict]) -> dict:
    terminations = Counter(t["metrics"]["termination"] for t in trials)
    converged = sum(1 for t in trials if t["metrics"].get("converged"))
    times = [t["metrics"]["time_to_converge_s"] for t in trials if t["metrics"].get("time_to_converge_s") is not None]
    return {
        "trials": len(trials),
        "converged": converged,
        "success_rate": converged / len(trials) if trials else 0.0,
        "terminations": dict(sorted(terminations.items())),
        "features_lost": sum(1 for t in trials if t["metrics"].get("features_lost")),
        "mean_time_to_converge_s": sum(times) / len(times) if times else None,
    }


def run_sweep(scenario_path, overrides, trials: int, workers: int | None, seed: int, out: Path, progress: bool = True) -> dict:
    from tqdm import tqdm

    from vsim.run.scenario import load_scenario

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    finished = load_trials(out)
    _rewrite_trials(out / TRIALS_FILE, finished)  # drop a line an interruption cut short
    done = {t["trial"]: t for t in finished if t.get("trial", -1) < trials}
    todo = [i for i in range(trials) if i not in done]
    workers = workers or os.cpu_count() or 1
    scenario = load_scenario(scenario_path, list(overrides))
    jobs = [
        (str(scenario_path), list(overrides), [seed + i for i in batch], batch)
        for batch in batches(todo, workers, scenario.sensing.mode == "analytic")
    ]
    bar = tqdm(total=trials, initial=len(done), disable=not progress, desc="trials")
    with open(out / TRIALS_FILE, "a") as sink:
        if workers == 1:
            for job in jobs:
                _store(sink, done, run_trials(*job), bar)
        else:
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
                futures = [pool.submit(run_trials, *job) for job in jobs]
                for future in as_completed(futures):
                    _store(sink, done, future.result(), bar)
    bar.close()
    ordered = [done[i] for i in sorted(done)]
    summary = summarize(ordered)
    temporary = out / f".{SUMMARY_FILE}.tmp"
    temporary.write_text(json.dumps(summary, indent=2) + "\n")
    temporary.replace(out / SUMMARY_FILE)
    return summary


def _rewrite_trials(path: Path, finished: list[dict]) -> None:
    if not path.exists():
        return
    temporary = path.with_name(f".{path.name}.tmp")
    temporary.write_text("".join(json.dumps(trial) + "\n" for trial in finished))
    temporary.replace(path)


def _store(sink, done: dict, records: list[dict], bar) -> None:
    for record in records:
        sink.write(json.dumps(record) + "\n")
        done[record["trial"]] = record
    sink.flush()
    bar.update(len(records))
