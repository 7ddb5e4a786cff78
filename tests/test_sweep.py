import json
from pathlib import Path

from vsim.cli import main
from vsim.run.sweep import TRIALS_FILE, load_trials, run_sweep

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "sweep_face_ibvs.yaml"
SHORT = ["duration_s=1.0"]


def test_sweep_writes_one_line_per_trial_and_a_summary(tmp_path):
    assert main(["sweep", str(SCENARIO), "--trials", "3", "--workers", "1", "--out", str(tmp_path), "--quiet", *sum((["--set", s] for s in SHORT), [])]) == 0
    trials = load_trials(tmp_path)
    assert sorted(t["trial"] for t in trials) == [0, 1, 2]
    assert all("initial" in t and "goal" in t and "termination" in t["metrics"] for t in trials)
    assert trials[0]["initial"] != trials[1]["initial"]  # each trial draws its own poses
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["trials"] == 3 and sum(summary["terminations"].values()) == 3


def test_same_seed_same_trials(tmp_path):
    first = run_sweep(SCENARIO, SHORT, trials=2, workers=1, seed=7, out=tmp_path / "a", progress=False)
    second = run_sweep(SCENARIO, SHORT, trials=2, workers=1, seed=7, out=tmp_path / "b", progress=False)
    strip = lambda trials: [{k: v for k, v in t.items() if k != "metrics"} | {"err": t["metrics"]["final_position_error_m"]} for t in trials]
    assert strip(load_trials(tmp_path / "a")) == strip(load_trials(tmp_path / "b"))
    assert first == second


def test_interrupted_sweep_resumes_without_repeating_finished_trials(tmp_path):
    run_sweep(SCENARIO, SHORT, trials=2, workers=1, seed=0, out=tmp_path, progress=False)
    lines = (tmp_path / TRIALS_FILE).read_text().splitlines()
    # An interruption mid-write leaves a cut line: that trial must run again.
    (tmp_path / TRIALS_FILE).write_text(lines[0] + "\n" + lines[1][:20])
    run_sweep(SCENARIO, SHORT, trials=4, workers=1, seed=0, out=tmp_path, progress=False)
    trials = load_trials(tmp_path)
    indices = [t["trial"] for t in trials]
    assert sorted(indices) == [0, 1, 2, 3]
    assert indices.count(0) == 1  # trial 0 was not run again


def test_a_trial_that_raises_is_recorded_and_the_sweep_goes_on(tmp_path, monkeypatch):
    """A trial whose random pose cannot be drawn is an error; its batch is run again trial by trial, the others
    are recorded as they ran."""
    import vsim.run.runner as runner
    from vsim.run.sampling import SamplingError

    drawn = runner.sample_pose

    def failing(spec, camera, target, rng):
        if rng.bit_generator.seed_seq.entropy == 1:  # the trial with seed 1
            raise SamplingError("random: no pose found (on purpose)")
        return drawn(spec, camera, target, rng)

    monkeypatch.setattr(runner, "sample_pose", failing)
    summary = run_sweep(SCENARIO, SHORT, trials=3, workers=1, seed=0, out=tmp_path, progress=False)
    trials = sorted(load_trials(tmp_path), key=lambda t: t["trial"])
    assert [t["metrics"]["termination"] == "error" for t in trials] == [False, True, False]
    assert "on purpose" in trials[1]["error"]
    assert summary["terminations"].get("error") == 1


def test_parallel_sweep_matches_serial(tmp_path):
    serial = run_sweep(SCENARIO, SHORT, trials=2, workers=1, seed=3, out=tmp_path / "s", progress=False)
    parallel = run_sweep(SCENARIO, SHORT, trials=2, workers=2, seed=3, out=tmp_path / "p", progress=False)
    assert serial == parallel
