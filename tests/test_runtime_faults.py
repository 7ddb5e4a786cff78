"""Commands MuJoCo refuses end the run truthfully as ``invalid_command``: MuJoCo never sees them (or stops
the world on them), prints nothing, and writes no MUJOCO_LOG.TXT; the other worlds go on as if alone."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import vsim  # noqa: F401  (chooses the GL back end before mujoco is imported)
import mujoco

from vsim.camera import Camera
from vsim.controllers.base import Command, Controller, register
from vsim.math.se3 import Pose
from vsim.run.runner import run_scenario
from vsim.run.scenario import parse_scenario
from vsim.run.termination import FAILURES, Termination
from vsim.sim.plant import MAX_VALUE, Plant, accepted, mujoco_log_off
from vsim.sim.scene import BodyParams, Scene
from vsim.sim.worlds import Worlds
from vsim.targets import make_target

ROOT = Path(__file__).resolve().parent.parent
QUICKSTART = ROOT / "scenarios" / "quickstart.yaml"


def worlds_of(count: int, body: BodyParams = BodyParams(), mode: str = "second_order") -> tuple[Worlds, Plant]:
    scene = Scene(make_target("polyhedron_face"), Camera.from_fovy(64, 48, 0.8), body)
    worlds = Worlds(scene, count)
    worlds.reset(Pose(np.tile(np.eye(3), (count, 1, 1)), np.tile([0.0, 0.0, 1.0], (count, 1))))
    return worlds, Plant(worlds, mode)


def test_invalid_command_is_a_termination():
    assert Termination.INVALID_COMMAND.label == "invalid_command" and Termination.INVALID_COMMAND in FAILURES


def test_the_acceptance_rule_is_mujocos():
    assert MAX_VALUE == 1e10
    rows = np.array([[1e10, 0, 0], [-1e10, 0, 0], [1.0000001e10, 0, 0], [np.nan, 0, 0], [0, np.inf, 0], [0, 0, 0]])
    assert accepted(rows).tolist() == [True, True, False, False, False, True]


def test_a_huge_gain_ends_the_run_as_invalid_command_silently(tmp_path):
    """Gains of 1e6 make IBVS command twists whose inner-loop wrench MuJoCo refuses: before, the camera froze (MuJoCo
    zeroed the controls, warned on every step and wrote MUJOCO_LOG.TXT) and the run reported time_limit."""
    done = subprocess.run(
        [sys.executable, "-m", "vsim", "run", str(QUICKSTART), "--set", "controller.gains.k=1e6", "--metrics", "m.json",
         "--quiet"], cwd=tmp_path, capture_output=True, text=True, timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert done.stderr == "" and done.stdout == ""
    metrics = json.loads((tmp_path / "m.json").read_text())
    assert metrics["termination"] == "invalid_command" and not metrics["converged"]
    assert metrics["steps"] == 1  # the first command is refused: the camera never moved
    assert sorted(os.listdir(tmp_path)) == ["m.json"]


def test_a_refused_world_is_not_stepped_and_the_others_step_as_alone(tmp_path, capfd, monkeypatch):
    monkeypatch.chdir(tmp_path)
    worlds, plant = worlds_of(4)
    alone, alone_plant = worlds_of(1)
    before = worlds.states.copy()
    wrenches = np.array([[0.1, 0, 0, 0, 0, 0], [np.nan, 0, 0, 0, 0, 0], [2e10, 0, 0, 0, 0, 0], [0, 0.2, 0, 0, 0, 0.001]])
    stepped = plant.apply_wrench(worlds.all, wrenches, 10)
    assert stepped.tolist() == [True, False, False, True]
    assert np.array_equal(worlds.states[[1, 2]], before[[1, 2]])
    assert alone_plant.apply_wrench(alone.all, wrenches[[3]], 10).tolist() == [True]
    assert np.array_equal(alone.states[0], worlds.states[3])
    assert capfd.readouterr() == ("", "") and not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_a_world_mujoco_stops_part_way_is_reported(tmp_path, capfd, monkeypatch):
    """A wrench MuJoCo accepts (1e5 N) on a 1 mg body: an acceleration of 1e11 > mjMAXVAL, so MuJoCo resets the
    data (every body of the stepping model); the world keeps its state from before the step, its time falls
    short, the plant says so, the other world steps as alone, nothing is printed."""
    monkeypatch.chdir(tmp_path)
    body = BodyParams(mass=1e-6, inertia=(1e-9, 1e-9, 1e-9))
    worlds, plant = worlds_of(2, body)
    alone, alone_plant = worlds_of(1, body)
    before = worlds.states.copy()
    wrenches = np.array([[1e5, 0, 0, 0, 0, 0], [1e-3, 0, 0, 0, 0, 0]])
    stepped = plant.apply_wrench(worlds.all, wrenches, 10)
    assert stepped.tolist() == [False, True]
    assert np.array_equal(worlds.states[0], before[0])
    assert alone_plant.apply_wrench(alone.all, wrenches[[1]], 10).tolist() == [True]
    assert np.array_equal(worlds.states[1], alone.states[0])
    assert capfd.readouterr() == ("", "") and not (tmp_path / "MUJOCO_LOG.TXT").exists()


@pytest.mark.parametrize("mode", ["second_order", "kinematic"])
def test_a_twist_beyond_mujocos_bound_is_refused_before_any_overflow(mode, capfd):
    worlds, plant = worlds_of(2, mode=mode)
    with np.errstate(all="raise"):  # the feed-forward of a 1e300 twist would overflow
        stepped = plant.track_twist(worlds.all, np.array([[1e300, 0, 0, 0, 0, 1e300], [0.01, 0, 0, 0, 0, 0.01]]), 5)
    assert stepped.tolist() == [False, True]
    assert worlds.time(worlds.all)[0] == 0.0 and worlds.time(worlds.all)[1] > 0.0
    assert capfd.readouterr() == ("", "")


def test_mujocos_log_settings_are_restored():
    before = mujoco.MjLogConfig.get()
    with mujoco_log_off():
        inside = mujoco.MjLogConfig.get()
        assert not inside.logto_console and not inside.logto_file
    after = mujoco.MjLogConfig.get()
    assert (after.logto_console, after.logto_file, after.logfile) == (before.logto_console, before.logto_file, before.logfile)


@register
class FaultTestNaN(Controller):
    """Test-only: a small twist, then NaN from ``nan_at`` seconds on."""

    name = "test_fault_nan"
    description = "NaN after a while (tests only)"
    targets = ("polyhedron_face",)
    default_gains = {"nan_at": 0.1}

    def step(self, measurement, camera_twist):
        twist = np.where(measurement.time[:, None] >= self.gains["nan_at"], np.nan, 0.01)
        return Command.of("twist", np.broadcast_to(twist, (len(measurement), 6)).copy(), np.ones(len(measurement), dtype=bool))


@pytest.mark.parametrize("mode", ["second_order", "kinematic"])
def test_a_non_finite_command_ends_the_run_as_invalid_command(mode):
    scenario = parse_scenario({
        "target": {"type": "polyhedron_face"}, "controller": {"type": "test_fault_nan"},
        "initial": {"target_in_camera": {"position": [0.0, 0.0, 1.0]}}, "goal": {"target_in_camera": {"position": [0.0, 0.0, 0.8]}},
        "dynamics": {"mode": mode}, "duration_s": 1.0,
    })
    (result,) = run_scenario(scenario)
    assert result.metrics.termination == "invalid_command"
    command = result.trajectory.command
    assert np.isnan(command[-1]).all() and np.isfinite(command[:-1]).all() and len(command) > 5
