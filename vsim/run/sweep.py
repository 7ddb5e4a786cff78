"""Monte-Carlo sweeps: N seeded trials of a scenario in parallel processes, resumable.

Trial i uses seed ``seed + i`` (which draws its random initial and goal poses).
Each finished trial is appended to ``trials.jsonl`` at once, so an interrupted
sweep resumes where it stopped; a trial that raises is recorded with
``termination: error`` and the sweep goes on. Workers are started with the
``spawn`` method: no GL context or MuJoCo state is inherited from the parent.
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


def run_trial(scenario_path: str, overrides: list[str], seed: int, index: int) -> dict:
    """Run trial ``index`` with seed ``seed`` and return its JSON record (never raises)."""
    from vsim.run.runner import Simulation, run_simulation
    from vsim.run.scenario import load_scenario

    record: dict = {"trial": index, "seed": seed}
    try:
        scenario = load_scenario(scenario_path, [*overrides, f"seed={seed}"])
        simulation = Simulation(scenario)
        record["initial"] = _pose_record(simulation.initial_pose)
        record["goal"] = _pose_record(simulation.goal_pose)
        try:
            result = run_simulation(simulation)
        finally:
            simulation.close()
        record["metrics"] = result.metrics.to_dict()
    except Exception as error:  # recorded, the sweep goes on
        record["metrics"] = {"termination": "error", "converged": False}
        record["error"] = f"{type(error).__name__}: {error}"
        record["traceback"] = traceback.format_exc(limit=5)
    return record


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

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    finished = load_trials(out)
    _rewrite_trials(out / TRIALS_FILE, finished)  # drop a line an interruption cut short
    done = {t["trial"]: t for t in finished if t.get("trial", -1) < trials}
    todo = [i for i in range(trials) if i not in done]
    workers = workers or os.cpu_count() or 1
    bar = tqdm(total=trials, initial=len(done), disable=not progress, desc="trials")
    with open(out / TRIALS_FILE, "a") as sink:
        if workers == 1:
            for index in todo:
                _store(sink, done, run_trial(str(scenario_path), list(overrides), seed + index, index), bar)
        else:
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
                futures = [pool.submit(run_trial, str(scenario_path), list(overrides), seed + i, i) for i in todo]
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


def _store(sink, done: dict, record: dict, bar) -> None:
    sink.write(json.dumps(record) + "\n")
    sink.flush()
    done[record["trial"]] = record
    bar.update(1)
