"""The Python API refuses what it cannot run with an error naming the argument, before any world is stepped:
a single pose where a batch is needed, seeds that are not seeds, and a scenario changed after loading into one
its whole-scenario checks refuse."""
import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math.se3 import Pose
from vsim.run.runner import Simulation, run_scenario
from vsim.run.scenario import ScenarioError, load_scenario


@pytest.fixture
def short():
    return load_scenario("quickstart", ["duration_s=0.05"])


def test_a_single_pose_has_no_length_and_is_not_a_batch_of_poses(short):
    """Old: len() of a single pose was 3, so Simulation(poses=...) stepped three worlds and failed in the metrics."""
    initial, goal = short.initial.target_in_camera.pose(), short.goal.target_in_camera.pose()
    with pytest.raises(TypeError, match="Pose.stack"):
        len(initial)
    with pytest.raises(ValueError, match="each a Pose batch"):
        Simulation(short, poses=(initial, goal))
    simulation = Simulation(short, poses=(Pose.stack([initial]), Pose.stack([goal])))
    simulation.close()
    assert len(simulation.initial_pose) == simulation.count == 1


@pytest.mark.parametrize("seeds", [[], [-1], [2**64], [1.5], [True]], ids=str)
def test_seeds_that_are_not_seeds_are_named(short, seeds):
    """Old: numpy's errors from deep inside ('need at least one array to stack', an OverflowError)."""
    with pytest.raises(ScenarioError, match="^seeds: "):
        run_scenario(short, seeds=seeds)


def test_numpy_seeds_are_seeds(short):
    (result,) = run_scenario(short, seeds=np.array([7]))
    assert result.seed == 7


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda s: setattr(s.termination, "max_distance", 0.5), "beyond termination.max_distance"),
        (lambda s: setattr(s.sensing, "rate_hz", 1e5), "above the control rate"),
    ],
)
def test_a_scenario_changed_after_loading_gets_its_whole_scenario_checks(short, change, message):
    """Assigning to a section checks that field alone; the checks across sections (a start beyond the stop
    distance, frames faster than the loop) ran only at loading: the run diverged at once, or ran 1e5 Hz as 100."""
    change(short)
    with pytest.raises(ScenarioError, match=message):
        Simulation(short)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: Camera(640, 480, float("nan"), 500.0, 320.0, 240.0), "fx must be a finite number"),
        (lambda: Camera(640, 480, 500.0, 500.0, float("inf"), 240.0), "cx must be a finite number"),
        (lambda: Camera(640.5, 480, 500.0, 500.0, 320.0, 240.0), "whole numbers of pixels"),
        (lambda: Camera.from_fovy(640, 480, 0.0), r"fovy must lie in \(0, pi\)"),
        (lambda: Camera.from_fovy(640, 480, np.pi), r"fovy must lie in \(0, pi\)"),
    ],
)
def test_a_camera_that_cannot_image_is_refused(make, message):
    """Old: a NaN focal length made a camera (NaN pixels, a MuJoCo eye of NaN focal length); fovy 0 divided by 0."""
    with pytest.raises(ValueError, match=message):
        make()
