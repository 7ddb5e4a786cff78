"""Wall time of ``vsim sweep`` on 1 and on 2 workers for the same 40 trials, and the speed-up.

    python scripts/bench_sweep.py [--trials 40]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from vsim.run.sweep import run_sweep

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "sweep_face_ibvs.yaml"


def timed_sweep(trials: int, workers: int) -> tuple[float, dict]:
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        summary = run_sweep(SCENARIO, [], trials=trials, workers=workers, seed=0, out=Path(out), progress=False)
        return time.perf_counter() - start, summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--trials", type=int, default=40)
    args = parser.parse_args()
    one, summary_one = timed_sweep(args.trials, 1)
    two, summary_two = timed_sweep(args.trials, 2)
    assert summary_one == summary_two, "the two sweeps must give the same results"
    print(f"trials: {args.trials}, success rate {summary_one['success_rate']:.2f}")
    print(f"1 worker : {one:7.2f} s")
    print(f"2 workers: {two:7.2f} s")
    print(f"speed-up : {one / two:7.2f}x (target >= 1.8x)")


if __name__ == "__main__":
    main()
