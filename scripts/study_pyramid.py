"""Paper 002 (Cunha et al.): the two-stage homography law from random starts in the set J and in view, ideal
and noisy (scenarios/studies/paper002_pyramid.yaml), and Sec. 4's runs on the kinematic and the second-order
plant (paper002_sec4.yaml; with ``--rendered`` also paper002_sec4_rendered.yaml), each run by the study engine as
``vsim sweep`` runs it, into OUT/<study name>; the start sampler and the checks are vsim/study/pyramid.py.
Every other option goes to ``vsim sweep`` (--workers, --backend ray, --address, --seed, --quiet, ...).

    python scripts/study_pyramid.py --quick                  # 4 starts a set
    python scripts/study_pyramid.py [--trials 100] [--rendered] [--sec4-only] [--out runs/pyramid]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import vsim  # noqa: F401  (chooses the GL back end before mujoco loads)
from vsim.cli import ScriptParser, main as vsim_main

STUDIES = Path(__file__).resolve().parent.parent / "scenarios" / "studies"
QUICK_TRIALS = 4


def main(argv: list[str] | None = None) -> int:
    parser = ScriptParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=None, help="random starts a set (default: the study file's, 100)")
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_TRIALS} starts a set")
    parser.add_argument("--rendered", action="store_true", help="also Sec. 4 with the rendered camera")
    parser.add_argument("--sec4-only", action="store_true", help="only the Sec. 4 runs")
    parser.add_argument("--out", type=Path, default=Path("runs"), help="the studies' folders go under it")
    args, sweep = parser.parse_known_args(argv)
    trials = QUICK_TRIALS if args.quick else args.trials
    studies = [("paper002_pyramid", ["--trials", str(trials)] if trials is not None else [])] if not args.sec4_only else []
    studies += [("paper002_sec4", [])] + ([("paper002_sec4_rendered", [])] if args.rendered else [])
    for name, extra in studies:
        status = vsim_main(["sweep", str(STUDIES / f"{name}.yaml"), "--out", str(args.out / name), *extra, *sweep])
        if status != 0:
            return status
    return 0


if __name__ == "__main__":
    sys.exit(main())
