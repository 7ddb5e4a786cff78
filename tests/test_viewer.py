"""The viewer's parts that need no display (a recording stand-in for MuJoCo's passive viewer: ``lock()``,
``sync()``, ``is_running()``, ``close()``), the saved run's round trip, and ``vsim view`` without a display."""
import contextlib
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import vsim  # noqa: F401  (chooses the GL back end before mujoco is imported)

from vsim.cli import main
from vsim.envs.servo_env import ServoEnv
from vsim.run import viewer as views
from vsim.run.runner import Simulation, build_scene, build_target, run_simulation
from vsim.run.saved_run import FORMAT, load_run, save_run
from vsim.run.scenario import ScenarioError, load_scenario
from vsim.sim.scene import CAMERA_BODY
from vsim.sim.worlds import Worlds

ROOT = Path(__file__).resolve().parent.parent
QUICKSTART = ROOT / "scenarios" / "quickstart.yaml"


class FakeViewer:
    """Records what a passive viewer would show: the scene data's time and the camera body's pose in the world (4x4,
    as MuJoCo computed it from the state) at every sync. ``close_after``: the window closes after that many syncs."""

    def __init__(self, data, close_after: int | None = None):
        self.data = data
        self.close_after = close_after
        self.locked = False
        self.synced: list[tuple[float, np.ndarray]] = []
        self.writes_unlocked = 0
        self.closed = False

    @contextlib.contextmanager
    def lock(self):
        self.locked = True
        try:
            yield
        finally:
            self.locked = False

    def sync(self):
        assert not self.locked
        body = self.data.body(CAMERA_BODY)
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = body.xmat.reshape(3, 3), body.xpos
        self.synced.append((float(self.data.time), pose))

    def is_running(self) -> bool:
        return not self.closed and (self.close_after is None or len(self.synced) < self.close_after)

    def close(self):
        self.closed = True


class FakeClock:
    def __init__(self):
        self.now, self.slept = 100.0, []

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.slept.append(seconds)
        self.now += seconds


def short_quickstart(duration_s=0.3):
    return load_scenario(QUICKSTART, [f"duration_s={duration_s}"])


def test_show_writes_the_data_under_the_lock_then_syncs():
    order = []

    class Recording(FakeViewer):
        def sync(self):
            order.append("sync")

    viewer = Recording(None)
    views.show(viewer, lambda: order.append(("load", viewer.locked)))
    assert order == [("load", True), "sync"]


def test_closing_a_window_waits_for_the_viewers_thread():
    import threading

    asked = threading.Event()

    class Handle:
        def close(self):
            asked.set()

    drawing = threading.Thread(target=lambda: asked.wait(10) and time.sleep(0.05), daemon=True)
    drawing.start()
    window = views.Window(Handle(), [drawing])
    window.close()
    assert asked.is_set() and not drawing.is_alive()


def test_the_pacer_holds_simulated_time_to_wall_time():
    clock = FakeClock()
    pacer = views.Pacer(speed=2.0, clock=clock, sleep=clock.sleep)
    pacer.wait(0.0)
    clock.now += 0.1  # drawing took 0.1 s
    pacer.wait(1.0)  # due 0.5 s after the first frame at speed 2
    pacer.wait(1.2)
    assert np.allclose(clock.slept, [0.4, 0.1])
    pacer.restart()
    pacer.wait(0.0)
    assert len(clock.slept) == 2
    with pytest.raises(ValueError, match="speed"):
        views.Pacer(speed=0.0)


def test_a_live_run_shows_world_0_at_every_control_step():
    simulation = Simulation(short_quickstart())
    viewer = FakeViewer(simulation.scene.data)
    clock = FakeClock()
    (result,) = run_simulation(simulation, [views.LiveView(viewer, views.Pacer(clock=clock, sleep=clock.sleep))])
    trajectory = result.trajectory
    assert len(viewer.synced) == len(trajectory)
    assert np.array_equal([time for time, _ in viewer.synced], trajectory.time)
    assert np.allclose([pose for _, pose in viewer.synced], trajectory.camera_in_world, atol=1e-12)
    assert np.isclose(sum(clock.slept), trajectory.time[-1])  # paced to real time


def test_closing_the_window_stops_the_run():
    simulation = Simulation(short_quickstart())
    viewer = FakeViewer(simulation.scene.data, close_after=3)
    with pytest.raises(views.ViewerClosed, match="closed at t = 0.03 s"):
        run_simulation(simulation, [views.LiveView(viewer, views.Pacer(speed=1000.0))])


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    scenario = short_quickstart(0.5)
    (result,) = run_simulation(Simulation(scenario))
    path = save_run(tmp_path_factory.mktemp("saved") / "run.npz", scenario, result.seed, result.trajectory)
    return scenario, result, path


def test_a_saved_run_reads_back_bit_for_bit(saved):
    scenario, result, path = saved
    again = load_run(path)
    assert again.scenario == scenario and again.seed == result.seed
    assert again.trajectory.command_kind == result.trajectory.command_kind
    original, loaded = result.trajectory.arrays(), again.trajectory.arrays()
    assert sorted(original) == sorted(loaded) and any(key.startswith("info_") for key in loaded)
    for key, value in original.items():
        np.testing.assert_array_equal(loaded[key], value, err_msg=key)
        assert loaded[key].dtype == value.dtype
    assert os.listdir(path.parent) == ["run.npz"]


def test_the_states_of_a_saved_run_are_its_poses_and_twists(saved):
    scenario, result, path = saved
    trajectory = load_run(path).trajectory
    scene = build_scene(scenario, scenario.camera.camera(), build_target(scenario))
    worlds = Worlds(scene, len(trajectory))
    worlds.states[:] = views.trajectory_states(scene, trajectory)
    truth = worlds.truth(worlds.all)
    assert np.allclose(truth.target_in_camera.matrix(), trajectory.target_in_camera, atol=1e-12)
    assert np.allclose(truth.twist, trajectory.twist, atol=1e-12) and np.array_equal(truth.time, trajectory.time)


def test_a_replay_shows_every_saved_state_until_the_window_closes(saved):
    scenario, result, path = saved
    run = load_run(path)
    scene = build_scene(run.scenario, run.scenario.camera.camera(), build_target(run.scenario))
    viewer = FakeViewer(scene.data)
    clock = FakeClock()
    assert views.replay(viewer, scene, run.trajectory, views.Pacer(clock=clock, sleep=clock.sleep)) == len(run.trajectory)
    assert np.allclose([pose for _, pose in viewer.synced], run.trajectory.camera_in_world, atol=1e-12)
    assert np.array_equal([time for time, _ in viewer.synced], run.trajectory.time)
    closing = FakeViewer(scene.data, close_after=4)
    assert views.replay(closing, scene, run.trajectory, views.Pacer(speed=1000.0)) == 4


def test_a_file_that_is_not_a_saved_run(tmp_path):
    (tmp_path / "text.npz").write_text("not a zip")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    for name in ("text.npz", "other.npz", "missing.npz"):
        with pytest.raises(ScenarioError, match="not a saved vsim run.*vsim run --trajectory RUN.npz"):
            load_run(tmp_path / name)
    assert FORMAT == "vsim-run-2"


def test_a_run_saved_before_frame_times_were_recorded_reads_with_them_unknown(saved, tmp_path):
    """vsim-run-1 files (before 2026-12-25) have no measured_time: read back with NaN there, the rest as saved."""
    scenario, result, path = saved
    with np.load(path) as archive:
        arrays = {key: archive[key] for key in archive.files if key != "measured_time"}
    np.savez(tmp_path / "old.npz", **{**arrays, "format": np.array("vsim-run-1")})
    old = load_run(tmp_path / "old.npz").trajectory
    assert np.isnan(old.measured_time).all() and old.measured_time.shape == (len(result.trajectory),)
    np.testing.assert_array_equal(old.measured_pixels, result.trajectory.measured_pixels)
    np.savez(tmp_path / "lacking.npz", **{**arrays, "format": np.array(FORMAT)})
    with pytest.raises(ScenarioError, match="not of format vsim-run-2"):
        load_run(tmp_path / "lacking.npz")


@pytest.mark.parametrize("seed", [-1, True, 7.9, 2**64], ids=str)
def test_a_seed_that_is_no_seed_is_neither_saved_nor_read_back(saved, tmp_path, seed):
    """Old: save_run(seed=-1) wrote a run whose seed no run accepts, True was saved as 1 and 7.9 as 7; load_run read
    back any integer."""
    scenario, result, path = saved
    with pytest.raises(ScenarioError, match="^seeds: "):
        save_run(tmp_path / "bad.npz", scenario, seed, result.trajectory)
    assert not os.listdir(tmp_path)
    with np.load(path) as archive:
        arrays = {key: archive[key] for key in archive.files}
    np.savez(tmp_path / "negative.npz", **{**arrays, "seed": np.array("-1")})
    with pytest.raises(ScenarioError, match="its seed is not a seed"):
        load_run(tmp_path / "negative.npz")


@pytest.mark.parametrize(
    "text, message",
    [
        ("name: [unclosed", "not a saved vsim run \\(its scenario is not YAML: while parsing"),
        ("name: a\nname: b\n", "not a saved vsim run \\(its scenario is not YAML: duplicate key 'name'"),
        ("future_field: 3\n", "its scenario is not one this vsim runs \\(written by another version\\?\\): future_field: unknown"),
    ],
    ids=["not YAML", "a duplicate key", "a newer vsim's field"],
)
def test_a_saved_run_whose_scenario_this_vsim_cannot_read_is_named(saved, tmp_path, text, message):
    """Old: a traceback (yaml's ParserError, YamlInputError) and exit 1; a newer field named without the file."""
    scenario, result, path = saved
    with np.load(path) as archive:
        arrays = {key: archive[key] for key in archive.files}
    body = text if text.startswith("name") else str(arrays["scenario"]) + "\n" + text
    np.savez(tmp_path / "odd.npz", **{**arrays, "scenario": np.array(body)})
    with pytest.raises(ScenarioError, match=f"^{tmp_path / 'odd.npz'}: {message}"):
        load_run(tmp_path / "odd.npz")


def test_run_saves_a_trajectory_that_view_replays(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(QUICKSTART), "--set", "duration_s=0.2", "--trajectory", "t.npz", "--quiet"]) == 0
    steps = len(load_run("t.npz").trajectory)
    opened = []

    def open_fake(scene):  # the user closes the window once the last state is shown
        opened.append(FakeViewer(scene.data, close_after=steps))
        return opened[-1]

    monkeypatch.setattr(views, "display_problem", lambda: None)
    monkeypatch.setattr(views, "open_viewer", open_fake)
    assert main(["view", "t.npz", "--speed", "1000"]) == 0
    assert len(opened[0].synced) == steps == 21 and opened[0].closed
    assert main(["view", "quickstart", "--set", "duration_s=0.2", "--speed", "1000"]) == 0
    assert len(opened[1].synced) == steps and opened[1].closed
    assert "termination              time_limit" in capsys.readouterr().out
    assert sorted(os.listdir(tmp_path)) == ["t.npz"]


@pytest.mark.parametrize("display", [None, ":99"])
def test_view_without_a_display_exits_2_with_one_line(display, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if display is None:
        monkeypatch.delenv("DISPLAY", raising=False)
    else:
        monkeypatch.setenv("DISPLAY", display)  # no X server there
    assert main(["view", "quickstart"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: vsim view: ")
    assert ("neither DISPLAY nor WAYLAND_DISPLAY is set" if display is None else "GLFW cannot open the display :99") in err
    assert os.listdir(tmp_path) == []


def test_human_render_mode_needs_a_display(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(ValueError, match="render_mode: 'human' opens MuJoCo's viewer, which cannot open here: no display"):
        ServoEnv(target="polyhedron_face", render_mode="human")


def test_human_render_mode_shows_every_reset_and_step(monkeypatch):
    opened = []

    def open_fake(scene):
        opened.append(FakeViewer(scene.data))
        return opened[-1]

    monkeypatch.setattr(views, "display_problem", lambda: None)
    monkeypatch.setattr(views, "open_viewer", open_fake)
    env = ServoEnv(target="polyhedron_face", render_mode="human", duration_s=0.2)
    env.reset(seed=1)
    times = [0.0]
    for _ in range(3):
        env.step(np.zeros(6, dtype=np.float32))
        times.append(float(env.episodes.worlds.time(np.zeros(1, dtype=int))[0]))
    assert env.render() is None
    (viewer,) = opened
    assert np.allclose([time for time, _ in viewer.synced], times)
    assert np.allclose(viewer.synced[-1][1], env.episodes.worlds.camera_pose(np.zeros(1, dtype=int)).matrix()[0], atol=1e-12)
    viewer.close_after = len(viewer.synced)  # the user closes the window: the episode goes on, unshown
    env.step(np.zeros(6, dtype=np.float32))
    assert len(viewer.synced) == len(times)
    env.close()
    assert viewer.closed


REAL_VIEWER = """
import sys
import numpy as np
from vsim.cli import main
from vsim.envs.servo_env import ServoEnv
from vsim.run import viewer as views

assert views.display_problem() is None, views.display_problem()
closed = []
views.wait_closed = lambda viewer: closed.append(viewer.is_running())  # the user closes the window at once
assert main(["run", "quickstart", "--set", "duration_s=0.3", "--trajectory", "t.npz", "--quiet"]) == 0
assert main(["view", "t.npz", "--speed", "20"]) == 0
assert main(["view", "quickstart", "--set", "duration_s=0.3", "--speed", "20"]) == 0
assert closed == [True, True], closed  # the window was still open when the run had been shown
env = ServoEnv(target="polyhedron_face", render_mode="human", duration_s=0.2)
env.reset(seed=0)
for _ in range(3):
    env.step(np.zeros(6, dtype=np.float32))
viewer = env._viewer
assert viewer.is_running()
from vsim.sim.scene import CAMERA_SHELL_GROUP
assert viewer.handle.opt.geomgroup[CAMERA_SHELL_GROUP] == 1  # the camera body, hidden from the eye, is seen here
env.close()
assert not viewer.is_running()
print("shown")
"""


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("xvfb-run") is None, reason="needs Xvfb (xvfb-run) for a display")
def test_the_real_viewer_on_a_virtual_display(tmp_path):
    """MuJoCo's own passive viewer (no stand-in) on a virtual X display: a saved run, a live run, the env's human
    mode, each window closed again (about 15 s: software GL)."""
    done = subprocess.run(
        ["xvfb-run", "-a", "-s", "-screen 0 1280x1024x24", sys.executable, "-c", REAL_VIEWER], cwd=tmp_path,
        capture_output=True, text=True, timeout=300,
    )
    assert done.returncode == 0 and done.stdout.endswith("shown\n"), done.stdout + done.stderr
    assert "termination              time_limit" in done.stdout
    assert sorted(os.listdir(tmp_path)) == ["t.npz"]


def test_bad_view_input_exits_2_with_one_line_before_any_window(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    os.mkfifo(tmp_path / "pipe.npz")
    (tmp_path / "folder.npz").mkdir()
    (tmp_path / "text.npz").write_text("not a zip")
    opened = []
    monkeypatch.setattr(views, "display_problem", lambda: None)
    monkeypatch.setattr(views, "open_viewer", lambda scene: opened.append(scene))
    cases = {
        ("quickstart", "--speed", "0"): "--speed 0.0: accepted: more than 0, at most 1000",
        ("quickstart", "--speed", "nan"): "--speed nan: accepted",
        ("quickstart", "--speed", "1e9"): "--speed 1000000000.0: accepted",
        ("t.npz", "--set", "seed=1"): "--set: t.npz is a saved run, replayed as recorded",
        ("pipe.npz",): "pipe.npz: not a saved vsim run (it is a FIFO)",
        ("folder.npz",): "folder.npz: not a saved vsim run (it is a directory)",
        ("missing.npz",): "missing.npz: not a saved vsim run (cannot be opened: No such file or directory)",
        ("text.npz",): "text.npz: not a saved vsim run (",
        ("quickstart", "--set", "controller.type=nope"): "controller.type",
    }
    before = sorted(os.listdir(tmp_path))
    for argv, expected in cases.items():
        assert main(["view", *argv]) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("error: ") and expected in err, err
    assert opened == [] and sorted(os.listdir(tmp_path)) == before


def test_a_saved_run_with_arrays_of_the_wrong_shape_is_refused(saved, tmp_path):
    scenario, result, path = saved
    with np.load(path) as archive:
        arrays = dict(archive)
    arrays["twist"] = arrays["twist"][:-1]
    np.savez(tmp_path / "cut.npz", **arrays)
    with pytest.raises(ScenarioError, match=r"cut.npz: not a saved vsim run \(its arrays \(twist\) are not shaped as a run of its scenario \(a row a step, 4 features\)\)"):
        load_run(tmp_path / "cut.npz")


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda a: {**a, "camera_in_world": a["camera_in_world"].astype(str)}, r"its arrays \(camera_in_world\) do not hold numbers"),
        (lambda a: {**a, "measured_pixels": a["measured_pixels"][:, :2]}, r"its arrays \(measured_pixels\) are not shaped as a run of its scenario \(a row a step, 4 features\)"),
        (lambda a: {**a, "info_x": np.zeros(3)}, r"its arrays \(info_x\) are not shaped"),
        (lambda a: {**a, "command_kind": np.array("bogus")}, "its command kind 'bogus' is neither twist nor wrench"),
    ],
    ids=["text poses", "two features of four", "a short info series", "an unknown command kind"],
)
def test_a_saved_run_at_odds_with_itself_is_refused(saved, tmp_path, change, message):
    """Old: each of these loaded, and replayed."""
    scenario, result, path = saved
    with np.load(path) as archive:
        arrays = {key: archive[key] for key in archive.files}
    np.savez(tmp_path / "odd.npz", **change(arrays))
    with pytest.raises(ScenarioError, match=f"odd.npz: not a saved vsim run \\({message}"):
        load_run(tmp_path / "odd.npz")
