"""A world's run does not depend on the worlds beside it: N seeded simulations stepped together give,
bit for bit, the runs each gives alone (the reason the laws avoid kernels whose rounding depends on the
batch's size or memory layout, such as one matrix product over the whole batch)."""
from pathlib import Path

import numpy as np
import pytest

import vsim  # noqa: F401  (before mujoco)
from vsim.math import se3
from vsim.math.se3 import Pose
from vsim.run.runner import Simulation, run_simulation, scenario_poses
from vsim.run.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
CASES = {
    "ibvs": ("quickstart.yaml", ["sensing.noise_px=0.3"]),
    "pbvs": ("classical/pbvs_face.yaml", ["sensing.noise_px=0.3"]),
    "nf_polyhedron": ("paper000/fig2a_nf.yaml", []),
    "image_potential": ("paper000/fig2b_image_potential.yaml", []),
    "image_potential_obstacle": ("paper000/fig2c_obstacle_potential.yaml", []),
    "nf_sphere": ("paper001/sphere_roll170_kinematic.yaml", []),
    "nf_sphere_cloud": ("paper001/cloud_pnp_kinematic.yaml", []),
    "two_stage_homography": ("paper002/cunha2011_sec4_ideal.yaml", []),
}
WORLDS = 16
RECORDED = ("target_in_camera", "twist", "command", "measured_pixels")


def perturbed_poses(scenario, simulation_like, rng):
    initial, goal = scenario_poses(scenario, simulation_like.camera, simulation_like.target, [scenario.seed])
    turns = se3.so3_exp(rng.normal(scale=0.03, size=(WORLDS, 3)))
    shifts = rng.normal(scale=0.01, size=(WORLDS, 3))
    initial = Pose(turns @ initial.R, initial.d + shifts)
    return initial, Pose.stack([goal[0]] * WORLDS)


@pytest.mark.parametrize("case", sorted(CASES))
def test_worlds_stepped_together_equal_each_world_alone(case):
    path, overrides = CASES[case]
    scenario = load_scenario(SCENARIOS / path, overrides + ["duration_s=1.5"])
    probe = Simulation(scenario)
    probe.close()
    initial, goal = perturbed_poses(scenario, probe, np.random.default_rng(5))
    seeds = list(range(7, 7 + WORLDS))
    together = Simulation(scenario, seeds, poses=(initial, goal))
    results = run_simulation(together)
    together.close()
    for world in (0, 5, WORLDS - 1):
        seed = seeds[world]
        alone = Simulation(scenario, [seed], poses=(initial[world : world + 1], goal[world : world + 1]))
        (result,) = run_simulation(alone)
        alone.close()
        batched, single = results[world].trajectory.arrays(), result.trajectory.arrays()
        assert len(single["time"]) > 10
        for key in RECORDED:
            assert np.array_equal(batched[key], single[key], equal_nan=True), (case, world, key)
        assert results[world].metrics.termination == result.metrics.termination


def test_trajectories_hold_only_the_steps_recorded():
    """Of 200 worlds 199 end at their first step (their target far off the image): the trajectories share one block
    of the rows recorded, not one of (steps x worlds) (a 1000-world batch of this kind grew by 327 MB)."""
    scenario = load_scenario(SCENARIOS / "quickstart.yaml", ["duration_s=3"])
    alone = Simulation(scenario)
    start, goal = alone.initial_pose[0], alone.goal_pose[0]
    alone.close()
    starts = Pose.stack([start] * 200)
    starts.d[1:, 0] = 5.0  # beyond the image: features lost at once
    results = run_simulation(Simulation(scenario, list(range(200)), poses=(starts, Pose.stack([goal] * 200))))
    recorded = sum(result.metrics.steps for result in results)
    assert results[0].metrics.steps > 100 and all(result.metrics.steps == 1 for result in results[1:])
    block = results[0].trajectory.time.base
    assert block is not None and block.size == recorded and results[7].trajectory.time.base is block


def test_records_joined_as_the_run_goes_give_the_same_trajectories(monkeypatch):
    """The recorder joins its step records every JOIN_EVERY steps (one world's records held 3.6 kB of Python objects
    a control step: 1.3 GB for an hour's run): joined every 7 steps, a batch whose worlds end at different steps
    (one at once) has the same trajectories, field by field, as the one joined never."""
    from vsim.run.trajectory import Recorder

    scenario = load_scenario(SCENARIOS / "quickstart.yaml", ["duration_s=0.6"])
    alone = Simulation(scenario)
    start, goal = alone.initial_pose[0], alone.goal_pose[0]
    alone.close()
    starts = Pose.stack([start, start, goal, start, start])  # world 2 starts at the goal: converged once held
    starts.d[1, 0] = 5.0  # world 1's features lost at once

    def trajectories(join_every):
        monkeypatch.setattr(Recorder, "JOIN_EVERY", join_every)
        return [r.trajectory for r in run_simulation(Simulation(scenario, list(range(5)), poses=(starts, Pose.stack([goal] * 5))))]

    joined, whole = trajectories(7), trajectories(10**9)
    assert len({len(t) for t in whole}) >= 3 and max(len(t) for t in whole) > 7 * 3
    for a, b in zip(joined, whole):
        assert a.arrays().keys() == b.arrays().keys()
        for key, value in b.arrays().items():
            assert value.dtype == a.arrays()[key].dtype and np.array_equal(a.arrays()[key], value, equal_nan=True), key
