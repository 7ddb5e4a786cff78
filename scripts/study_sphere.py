"""Paper 001 Sec. V: nf_sphere from random starts inside Y_safe, on the marked sphere and the point cloud, the
kinematic and the damped plant, rho estimated x1, x0.5, x2.

The study is scenarios/studies/paper001_sphere.yaml (with ``--rendered``: paper001_sphere_rendered.yaml, the
exact-sphere rows from the rendered image), run by the study engine as ``vsim sweep`` runs it; the safe-set
sampler and the referee are vsim/study/sphere.py. Every other option goes to ``vsim sweep`` (--workers,
--backend ray, --address, --out, --only, --seed, --quiet, ...).

    python scripts/study_sphere.py --quick                   # 3 trials a row (one of each kind)
    python scripts/study_sphere.py [--trials 50] [--rendered] [--workers 2] [--out runs/sphere]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import vsim  # noqa: F401  (chooses the GL back end before mujoco loads)
from vsim.cli import ScriptParser, main as vsim_main

STUDIES = Path(__file__).resolve().parent.parent / "scenarios" / "studies"
QUICK_TRIALS = 3


def main(argv: list[str] | None = None) -> int:
    parser = ScriptParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=None, help="trials a row (default: the study file's parts')")
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_TRIALS} trials a row")
    parser.add_argument("--rendered", action="store_true", help="the rendered camera's study")
    args, sweep = parser.parse_known_args(argv)
    trials = QUICK_TRIALS if args.quick else args.trials
    study = STUDIES / ("paper001_sphere_rendered.yaml" if args.rendered else "paper001_sphere.yaml")
    return vsim_main(["sweep", str(study), *(["--trials", str(trials)] if trials is not None else []), *sweep])


if __name__ == "__main__":
    sys.exit(main())
