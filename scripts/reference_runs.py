"""The reference runs: every bundled scenario, run and recorded, to compare code before and after a change.

    python scripts/reference_runs.py --out /tmp/before.npz            # record
    python scripts/reference_runs.py --out /tmp/after.npz --compare /tmp/before.npz

For each scenario under scenarios/ (the study files of scenarios/studies/ excepted) it keeps the recorded true
poses, twists, commands and measured pixels of every control step, and the run's metrics. With
``--compare`` it prints, per scenario, the largest difference of each array (same step count needed),
the metrics that changed, and exits 1 when a trajectory differs by more than ``--tolerance``.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from vsim.cli import ScriptParser
from vsim.run.atomic import atomic_output

ROOT = Path(__file__).resolve().parents[1]
ARRAYS = ("time", "target_in_camera", "twist", "command", "measured_pixels")
TIMING = ("wall_time_s",)


def scenario_paths() -> list[Path]:
    return sorted(p for p in (ROOT / "scenarios").glob("**/*.yaml") if "studies" not in p.parts)


def record(paths: list[Path]) -> dict[str, np.ndarray]:
    from vsim.run.runner import run_scenario
    from vsim.run.scenario import load_scenario

    out: dict[str, np.ndarray] = {}
    for path in paths:
        name = str(path.relative_to(ROOT / "scenarios"))
        (result,) = run_scenario(load_scenario(path))
        arrays = result.trajectory.arrays()
        for key in ARRAYS:
            out[f"{name}::{key}"] = np.asarray(arrays[key], dtype=float)
        metrics = {k: v for k, v in result.metrics.to_dict().items() if k not in TIMING}
        out[f"{name}::metrics"] = np.array(json.dumps(metrics))
        print(f"{name:<48} {metrics['termination']:<14} {metrics['steps']:>6} steps", flush=True)
    return out


def compare(new: dict, old: dict, tolerance: float) -> bool:
    names = sorted({key.split("::")[0] for key in old})
    same = True
    for name in names:
        if f"{name}::time" not in new:
            print(f"{name:<48} missing from the new record")
            same = False
            continue
        gaps = []
        for key in ARRAYS:
            a, b = new[f"{name}::{key}"], old[f"{name}::{key}"]
            if a.shape != b.shape:
                gaps.append(f"{key}: shape {a.shape} vs {b.shape}")
                same = False
                continue
            both_nan = np.isnan(a) & np.isnan(b)
            gap = float(np.max(np.where(both_nan, 0.0, np.abs(a - b)), initial=0.0))
            if not np.isfinite(gap) or gap > tolerance:
                same = False
            gaps.append(f"{key} {gap:.1e}")
        new_metrics = json.loads(str(new[f"{name}::metrics"]))
        old_metrics = json.loads(str(old[f"{name}::metrics"]))
        moved = [
            f"{k}: {old_metrics[k]} -> {new_metrics.get(k)}" for k in old_metrics
            if _differs(old_metrics[k], new_metrics.get(k), tolerance)
        ]
        print(f"{name:<48} " + ", ".join(gaps) + ("" if not moved else "\n    metrics moved: " + "; ".join(moved)))
    return same


def _differs(a, b, tolerance: float) -> bool:
    if a == b:
        return False
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return not (abs(a - b) <= tolerance * max(1.0, abs(a)) or (a != a and b != b))
    return True


def main() -> int:
    parser = ScriptParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="npz file to write the record to")
    parser.add_argument("--compare", help="an earlier record to compare with")
    parser.add_argument("--tolerance", type=float, default=1e-6)
    parser.add_argument("--only", action="append", default=[], help="substring of the scenario paths to run")
    args = parser.parse_args()
    parser.output_file(args.out, "--out")
    paths = [p for p in scenario_paths() if not args.only or any(s in str(p) for s in args.only)]
    new = record(paths)
    with atomic_output(args.out) as temporary, open(temporary, "wb") as handle:  # a handle: numpy adds no suffix
        np.savez_compressed(handle, **new)
    if args.compare:
        with np.load(args.compare) as old:
            old = {k: old[k] for k in old.files if not args.only or any(s in k for s in args.only)}
        return 0 if compare(new, old, args.tolerance) else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
