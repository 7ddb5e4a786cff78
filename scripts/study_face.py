"""Paper 000 Sec. 3 (Cowan, Lopes, Koditschek): random initial/goal pairs inside V', six controllers.

The study is scenarios/studies/paper000_face.yaml (with ``--rendered``: paper000_face_rendered.yaml), run by the
study engine as ``vsim sweep`` runs it; the pairs' sampler, the run guard and the outcome classes are
vsim/study/face.py. Every other option goes to ``vsim sweep`` (--workers, --backend ray, --address, --out,
--only, --seed, --quiet, ...).

    python scripts/study_face.py --quick                       # 2 pairs a row
    python scripts/study_face.py [--trials 200] [--rendered] [--workers 2] [--out runs/face]
    python scripts/study_face.py --compare-batched [--trials 200]   # one row batched and one pair at a time, timed
    python scripts/study_face.py --search fig2 [--candidates 100]   # pairs showing Fig. 2's (or Fig. 5's) case
    python scripts/study_face.py --held-wrench [--trials 200]  # the goals the damped NF's held wrench destabilises
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import vsim  # noqa: F401  (chooses the GL back end before mujoco loads)
from vsim.cli import ScriptParser, main as vsim_main

STUDIES = Path(__file__).resolve().parent.parent / "scenarios" / "studies"
QUICK_TRIALS = 2
HELD_WRENCH_PERIODS_S = (0.002, 0.003, 0.004, 0.005)


def main(argv: list[str] | None = None) -> int:
    parser = ScriptParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=None, help="pairs a row (default: the study file's, 200)")
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_TRIALS} pairs a row")
    parser.add_argument("--rendered", action="store_true", help="the rendered camera's study")
    parser.add_argument("--compare-batched", action="store_true", help="time one row batched and one pair at a time")
    parser.add_argument("--search", choices=("fig2", "fig5"), default=None, help="look for a Fig. 2 or Fig. 5 case")
    parser.add_argument("--candidates", type=int, default=100, help="pairs tried by --search")
    parser.add_argument(
        "--held-wrench", action="store_true",
        help="at control periods of 2-5 ms, the study goals where the NF damped loop with the wrench held is unstable",
    )
    args, sweep = parser.parse_known_args(argv)
    if args.compare_batched or args.search or args.held_wrench:
        from vsim.study import face

        if sweep or args.rendered or args.quick:
            parser.error(f"{' '.join(sweep) or ('--rendered' if args.rendered else '--quick')}: not an option of "
                         "--search, --held-wrench or --compare-batched (they take --trials and --candidates)")
        if args.held_wrench:
            print(json.dumps(face.held_wrench_unstable_goals(HELD_WRENCH_PERIODS_S, pairs=args.trials or 200), indent=1))
        elif args.compare_batched:
            print(json.dumps(face.batched_against_one_at_a_time(pairs=args.trials or 200), indent=1))
        else:
            found = face.search_candidates(face.SearchSpec(args.search, tuple(range(args.candidates)), 0))
            print(json.dumps([record for record in found if record["match"]], indent=1))
        return 0
    trials = QUICK_TRIALS if args.quick else args.trials
    study = STUDIES / ("paper000_face_rendered.yaml" if args.rendered else "paper000_face.yaml")
    return vsim_main(["sweep", str(study), *(["--trials", str(trials)] if trials is not None else []), *sweep])


if __name__ == "__main__":
    sys.exit(main())
