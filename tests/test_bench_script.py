"""scripts/bench.py's parts on small inputs: they run on main's modules (its study timing once imported a
function from scripts/study_face.py that issue 18's thin wrapper no longer holds, and no test saw it)."""
import pytest
from conftest import SCRIPTS, load_script


def test_the_study_timing_runs_the_face_row_batched_and_alone_with_the_same_outcomes(monkeypatch):
    monkeypatch.syspath_prepend(str(SCRIPTS))  # bench.py imports its sibling scripts, as when it is run
    figures = load_script("bench").bench_study(1, pairs=2)
    assert figures["pairs"] == 2 and figures["same_outcomes"] and figures["identical"]
    assert figures["batched_trials_per_s"] > 0.0 and figures["single_trials_per_s"] > 0.0


def test_the_ibvs_timing_runs_the_damped_body_and_the_kinematic_rows(monkeypatch):
    monkeypatch.syspath_prepend(str(SCRIPTS))
    bench = load_script("bench")
    figures = bench.bench_ibvs(1, None, duration_s=0.1)
    for name in ("single", "batched_cpu", "mujoco", "mujoco_single", "kinematic_single", "kinematic_batched_cpu"):
        assert figures[name] > 0.0, name
    assert figures["toolbox"] is None  # no peer asked for
    (_, _, in_mujoco, (result,)) = bench.loop_rates(bench.MVTB_SCENARIO, [*bench.KINEMATIC_10MS, "duration_s=0.1"])
    assert in_mujoco == 0.0 and result.metrics.steps == 11  # the kinematic rows step no physics: 0 s .. 0.1 s
    assert figures["mujoco_single"] > figures["single"]  # the physics is a part of the loop's time


def test_the_env_timing_gives_the_physics_alone_as_more_steps_and_leaves_the_env_as_it_was(monkeypatch):
    pytest.importorskip("gymnasium")
    monkeypatch.syspath_prepend(str(SCRIPTS))
    import gymnasium as gym

    bench_env = load_script("bench_env")
    env = gym.make("vsim/ServoFace-v0", observation="features")
    try:
        physics, everything = bench_env.physics_rate(env, 0.05), bench_env.single_rate(env, 0.05)
        assert physics > everything > 0.0
        assert "step" not in vars(env.unwrapped.episodes.worlds)  # the timing wrapper is gone
    finally:
        env.close()


def test_train_rl_refuses_bad_options_before_it_trains_or_writes(tmp_path):
    """Old: an unknown env, --minutes 0 or an unwritable --out was a traceback, the last only after training; a
    registered env id the script cannot run (CartPole-v1, vsim/Servo-v0 without a scenario) passed the check; a
    --seed numpy cannot take was SB3's traceback after the output folder was made."""
    import subprocess
    import sys

    seeds = "accepted: a whole number 0 to 2^32 - 1 (SB3 seeds numpy's global generator with it)"
    cases = {
        ("--env", "nope"): "error: --env nope: not one of vsim's servo envs; accepted: face, sphere, pyramid or "
        "vsim/ServoFace-v0, vsim/ServoSphere-v0, vsim/ServoPyramid-v0",
        ("--env", "CartPole-v1"): "error: --env CartPole-v1: not one of vsim's servo envs; accepted: face, sphere, "
        "pyramid or vsim/ServoFace-v0, vsim/ServoSphere-v0, vsim/ServoPyramid-v0",  # old: accepted, then a traceback
        ("--minutes", "0"): "error: --minutes 0: accepted: a number of minutes above 0",
        ("--eval-episodes", "0"): "error: --eval-episodes 0: accepted: 1 or more",
        ("--out", "/dev/null/x"): "error: --out /dev/null/x: /dev/null is a device, not a directory",  # vsim's own check
        ("--seed", "4294967296"): f"error: --seed 4294967296: {seeds}",  # old: SB3's traceback, an empty --out made
        ("--seed", "-1"): f"error: --seed -1: {seeds}",
    }
    for argv, expected in cases.items():
        done = subprocess.run([sys.executable, str(SCRIPTS / "train_rl.py"), *argv], cwd=tmp_path, capture_output=True, text=True)
        assert done.returncode == 2 and done.stderr == expected + "\n", (argv, done.stderr)
    assert list(tmp_path.iterdir()) == []


def test_train_rl_without_stable_baselines3_says_what_to_install_and_writes_nothing(tmp_path, monkeypatch, capsys):
    """Old: a ModuleNotFoundError traceback (torch), exit 1, after it had made runs/rl_face_ppo/."""
    import importlib.util
    import sys

    train_rl = load_script("train_rl")
    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name in ("torch", "stable_baselines3") else find_spec(name, *a))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["train_rl.py", "--minutes", "0.1"])
    with pytest.raises(SystemExit) as stop:
        train_rl.main()
    assert stop.value.code == 2
    assert capsys.readouterr().err == (
        "error: torch and stable_baselines3 not installed: pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu, "
        "then pip install -e '.[rl]' in vsim's checkout\n")
    assert list(tmp_path.iterdir()) == []


def test_train_rl_curve_ends_with_one_point_per_sample():
    """Old: when the callback's last point was taken at the step training stopped, the final record took the same
    sample again (curve.json's last two points equal, printed twice); the end of training adds a point only when the
    model stepped since."""
    pytest.importorskip("stable_baselines3")
    from types import SimpleNamespace

    curve = load_script("train_rl").LearningCurve(60.0)
    curve.started, curve.cpu_started = 0.0, 0.0
    model = SimpleNamespace(num_timesteps=100, ep_info_buffer=[{"r": -1.0}], ep_success_buffer=[True])
    curve.record(model, 15.0)  # the callback's point
    curve.finish(model, 15.1)
    assert [point["env_steps"] for point in curve.points] == [100]
    model.num_timesteps = 104
    curve.finish(model, 16.0)
    assert [point["env_steps"] for point in curve.points] == [100, 104]


def test_the_study_scripts_refuse_what_they_would_drop_or_rewrite(tmp_path):
    """study_face.py --trials 0 ran the whole 200-pair study (a falsy --trials was left out), and its analysis modes
    dropped a --seed or an unknown flag without a word: each is one error line, exit status 2, nothing written."""
    import subprocess
    import sys

    cases = {
        ("study_face.py", "--trials", "0"): "error: --trials 0: accepted: 1 to 1,000,000",
        ("study_sphere.py", "--trials", "0"): "error: --trials 0: accepted: 1 to 1,000,000",
        ("study_face.py", "--search", "fig5", "--seed", "7"): "error: --seed 7: not an option of --search",
    }
    for (script, *argv), expected in cases.items():
        done = subprocess.run([sys.executable, str(SCRIPTS / script), *argv], cwd=tmp_path, capture_output=True, text=True)
        assert done.returncode == 2 and done.stderr.startswith(expected) and done.stderr.count("\n") == 1, (argv, done.stderr)
    assert list(tmp_path.iterdir()) == []


def test_bench_env_refuses_bad_options_in_one_line(tmp_path):
    """Old: --sizes 1,abc was int()'s traceback, --sizes 0 and --seconds -1 ran, and --backend warp without
    MuJoCo Warp was an ImportError traceback (exit 1)."""
    import importlib.util
    import subprocess
    import sys

    cases = {
        ("--sizes", "1,abc"): "error: --sizes 1,abc: accepted: whole numbers of envs, 1 or more, separated by commas (1,4,16)",
        ("--sizes", "4,0"): "error: --sizes 0: accepted: 1 or more",
        ("--seconds", "-1"): "error: --seconds -1: accepted: a number of seconds above 0",
        ("--rounds", "0"): "error: --rounds 0: accepted: 1 or more",
    }
    if importlib.util.find_spec("mujoco_warp") is None:
        cases[("--backend", "warp")] = ("error: --backend warp: MuJoCo Warp is not installed; pip install -e '.[warp]' in "
                                        "vsim's checkout (or pip install mujoco-warp)")
    for argv, expected in cases.items():
        done = subprocess.run([sys.executable, str(SCRIPTS / "bench_env.py"), *argv], cwd=tmp_path, capture_output=True, text=True)
        assert done.returncode == 2 and done.stderr == expected + "\n", (argv, done.stderr)
