"""Wall time of ``vsim sweep`` on 1 and on 2 workers for the same 40 trials, and the speed-up.

    python scripts/bench_sweep.py [--trials 40] [--set KEY=VALUE ...]

Two workloads of scenarios/sweep_face_ibvs.yaml: ``analytic`` (as bundled: a trial is ~0.1 s of
computing, so starting the worker processes, ~1 s, is a large share of the 2-worker time) and
``rendered`` (``sensing.mode=rendered``: every control step renders and detects, ~1 s a trial,
the Monte-Carlo study of a rendered-camera servo). Both sweeps of a workload must give the same results.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from vsim.run.sweep import run_sweep

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "sweep_face_ibvs.yaml"


WORKLOADS = {"analytic": [], "rendered": ["sensing.mode=rendered"]}


def timed_sweep(trials: int, workers: int, overrides: list[str]) -> tuple[float, dict]:
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        summary = run_sweep(SCENARIO, overrides, trials=trials, workers=workers, seed=0, out=Path(out), progress=False)
        return time.perf_counter() - start, summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--trials", type=int, default=40)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="extra scenario overrides")
    args = parser.parse_args()
    for name, overrides in WORKLOADS.items():
        one, summary_one = timed_sweep(args.trials, 1, overrides + args.set)
        two, summary_two = timed_sweep(args.trials, 2, overrides + args.set)
        assert summary_one == summary_two, "the two sweeps must give the same results"
        print(f"{name}: {args.trials} trials, success rate {summary_one['success_rate']:.2f}")
        print(f"  1 worker : {one:7.2f} s")
        print(f"  2 workers: {two:7.2f} s")
        print(f"  speed-up : {one / two:7.2f}x (target >= 1.8x)")


if __name__ == "__main__":
    main()
