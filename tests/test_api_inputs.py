"""The Python API refuses what it cannot run with an error naming the argument, before any world is stepped:
a single pose where a batch is needed, poses that are no rigid transforms, seeds that are not
seeds, a scenario changed after loading into one its whole-scenario checks refuse, a simulation run twice or from
a thread its GL context is not bound to; and what it returns is the caller's own."""
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math.se3 import Pose
from vsim.run.runner import Simulation, run_scenario, run_simulation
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


def test_a_simulation_runs_once(short):
    """Old: a second run_simulation went on from where the first ended (time 2 s at its start, the first run's frames
    in its latency queue) and reported the first run's start as its own."""
    simulation = Simulation(short)
    try:
        (first,) = run_simulation(simulation)
        with pytest.raises(RuntimeError, match="has run already"):
            run_simulation(simulation)
    finally:
        simulation.close()
    assert first.trajectory.time[0] == 0.0


def test_a_run_result_holds_its_own_poses(short):
    """Old: a RunResult's initial and goal poses were views of the Simulation's: editing one edited the other."""
    simulation = Simulation(short)
    try:
        (result,) = run_simulation(simulation)
    finally:
        simulation.close()
    result.goal_pose.d[2] += 1.0
    assert simulation.goal_pose.d[0, 2] == short.goal.target_in_camera.pose().d[2]


def _stacked(pose: Pose) -> Pose:
    return Pose.stack([pose])


@pytest.mark.parametrize(
    "initial, error, message",
    [
        (Pose(np.full((3, 3), np.nan), np.array([0.0, 0.0, 1.0])), ValueError, r"poses \(initial\) row 0: the transform must be finite"),
        (Pose(2.0 * np.eye(3), np.array([0.0, 0.0, 1.0])), ValueError, r"poses \(initial\) row 0: not a rigid transform"),
        (Pose(np.diag([1.0, 1.0, -1.0]), np.array([0.0, 0.0, 1.0])), ValueError, r"det R = -1"),
    ],
    ids=["NaN", "scaled", "reflection"],
)
def test_poses_given_to_a_simulation_are_rigid_transforms(short, initial, error, message):
    """Old: Simulation(poses=...) took any arrays: a NaN start ran one step and 'diverged', R = 2 I ran to the time
    limit, a goal of R = 2 I made a goal image of one state and scored against another."""
    goal = _stacked(short.goal.target_in_camera.pose())
    with pytest.raises(error, match=message):
        Simulation(short, poses=(_stacked(initial), goal))
    with pytest.raises(error, match=message.replace("initial", "goal")):
        Simulation(short, poses=(goal, _stacked(initial)))


@pytest.mark.parametrize("seeds, message", [(3, "expected a list of seeds"), ("7", "expected a list of seeds")])
def test_seeds_that_are_no_list_are_named(short, seeds, message):
    """Old: TypeError: 'int' object is not iterable; a string was read as its characters."""
    with pytest.raises(ScenarioError, match=f"^seeds: {message}"):
        Simulation(short, seeds=seeds)


def test_a_scenario_that_is_no_scenario_is_named():
    """Old: AttributeError: 'dict' object has no attribute 'model_dump'."""
    with pytest.raises(TypeError, match="^Simulation: scenario: expected a Scenario"):
        Simulation({"target": {"type": "polyhedron_face"}})


@pytest.mark.parametrize("rate", ["null", "50"])
def test_a_rendered_simulation_refuses_a_thread_other_than_its_renderer_s(rate):
    """Old: a Simulation built in one thread (its goal image rendered there) and run in another died in PyOpenGL's
    EGLError(EGL_BAD_ACCESS) from eglMakeCurrent. Refused there, it runs in its own thread as if it had not been
    tried (with a frame rate, the sensor's clock had moved on: no frame was due at its start, an AttributeError)."""
    from vsim.sim.render import RenderError

    overrides = ["duration_s=0.05", "sensing.mode=rendered", f"sensing.rate_hz={rate}"]
    simulation = Simulation(load_scenario("quickstart", overrides))
    try:
        with ThreadPoolExecutor(1) as pool:
            with pytest.raises(RenderError, match="made in thread .* EGL binds a context to its thread"):
                pool.submit(run_simulation, simulation).result()
        (result,) = run_simulation(simulation)  # in its own thread: it had not run
    finally:
        simulation.close()
    (fresh,) = run_scenario(load_scenario("quickstart", overrides))
    np.testing.assert_array_equal(result.trajectory.measured_pixels, fresh.trajectory.measured_pixels)
    np.testing.assert_array_equal(result.trajectory.measured_time, fresh.trajectory.measured_time)


def _measured(scenario, count: int = 2):
    """A Simulation of ``count`` worlds and its first measurement of them all."""
    simulation = Simulation(scenario, seeds=[0] * count)
    simulation.close()
    truth = simulation.worlds.truth(simulation.worlds.all)
    return simulation, simulation.sensor.measure(truth), truth.twist


def test_a_controller_refuses_twists_that_are_not_one_per_measured_row(short):
    """Old: a (1, 6) twist was broadcast over every row (a damped law's command of row 1 made from row 0's twist)."""
    simulation, measurement, twist = _measured(load_scenario("paper000/fig2a_nf_damped", ["duration_s=0.05"]))
    with pytest.raises(ValueError, match=r"^nf_polyhedron.step: camera_twist: expected shape \(2, 6\).*got \(1, 6\)"):
        simulation.controller.step(measurement, twist[:1])
    foreign = measurement.replace(worlds=measurement.worlds + 5)
    with pytest.raises(ValueError, match="measurement.worlds: expected world indices from 0 to 1"):
        simulation.controller.step(foreign, twist)
    assert simulation.controller.step(measurement, twist).value.shape == (2, 6)


@pytest.mark.parametrize(
    "name",
    ["quickstart", "classical/pbvs_face", "paper000/fig2a_nf", "paper000/fig2b_image_potential",
     "paper000/fig2c_obstacle_potential", "paper001/sphere_roll170_kinematic", "paper001/cloud_pnp_kinematic",
     "paper002/cunha2011_sec4_ideal"],
)
def test_every_controller_steps_no_rows(name):
    """Every controller on no rows (Old: IBVS reshaped its (0, P, 2) error with -1 and failed)."""
    simulation, measurement, twist = _measured(load_scenario(name, ["duration_s=0.05"]), count=1)
    command = simulation.controller.step(measurement.select(np.array([], dtype=int)), twist[:0])
    assert command.value.shape == (0, 6) and command.valid.shape == (0,)


def test_a_controller_name_is_one_class_s():
    """Old: a class registered under a built-in's name replaced it, and its runs were tabled as the built-in's."""
    from vsim.controllers.base import ControllerError, controller_class, register
    from vsim.controllers.ibvs import IBVS

    class Mine(IBVS):
        name = "ibvs"

    with pytest.raises(ControllerError, match="^register: controller name 'ibvs' is vsim.controllers.ibvs.IBVS's"):
        register(Mine)
    assert controller_class("ibvs") is IBVS and register(IBVS) is IBVS


def test_a_camera_s_size_is_read_only():
    """Old: the cached (width, height) array was writable: editing it in place moved the camera's image bounds."""
    camera = Camera(640, 480, 500.0, 500.0, 319.5, 239.5)
    with pytest.raises(ValueError, match="read-only"):
        camera.size[0] = 10.0


def test_a_step_from_a_mixin_checks_its_arguments_too(short):
    """Old: only a step in the class's own body was wrapped; a mixin's step, first in the MRO, ran unchecked."""
    from vsim.controllers.base import Command
    from vsim.controllers.ibvs import IBVS

    class Still:
        def step(self, measurement, camera_twist):
            return Command.of("twist", np.zeros((len(measurement), 6)), np.ones(len(measurement), dtype=bool))

    class StillIBVS(Still, IBVS):
        name = "still_ibvs_test"

    simulation, measurement, twist = _measured(short)
    mine = StillIBVS(simulation.controller.goal, simulation.estimate, dict(short.controller.gains))
    with pytest.raises(ValueError, match=r"^still_ibvs_test.step: camera_twist: expected shape \(2, 6\)"):
        mine.step(measurement, twist[:1])
    assert mine.step(measurement, twist).value.shape == (2, 6)
