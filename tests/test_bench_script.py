"""scripts/bench.py's parts on small inputs: they run on main's modules (its study timing once imported a
function from scripts/study_face.py that issue 18's thin wrapper no longer holds, and no test saw it)."""
from conftest import SCRIPTS, load_script


def test_the_study_timing_runs_the_face_row_batched_and_alone_with_the_same_outcomes(monkeypatch):
    monkeypatch.syspath_prepend(str(SCRIPTS))  # bench.py imports its sibling scripts, as when it is run
    figures = load_script("bench").bench_study(1, pairs=2)
    assert figures["pairs"] == 2 and figures["same_outcomes"] and figures["identical"]
    assert figures["batched_trials_per_s"] > 0.0 and figures["single_trials_per_s"] > 0.0
