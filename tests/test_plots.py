"""Run figures: non-empty PNGs, and the numbers they show agree with the run's metrics."""
import math

import imageio.v2 as imageio
import numpy as np
import pytest

from vsim.controllers.base import Command, Controller, register
from vsim.run.plots import (
    RUN_PLOTS,
    controller_internals,
    goal_pixels,
    plot_controller_internals,
    pose_errors,
    write_run_plots,
)
from vsim.run.runner import Simulation, run_simulation
from vsim.run.scenario import parse_scenario


@register
class PlotsTestTwist(Controller):
    """Test-only: a constant camera twist, reporting two internals unless told to report none."""

    name = "test_plots_constant_twist"
    description = "constant twist (tests only)"
    targets = ("polyhedron_face",)
    default_gains = {"report": 1.0}

    def step(self, measurement, camera_twist):
        time = measurement.time
        info = {"nf": 1.0 / (1.0 + time), "stage": (time > 0.5).astype(float)} if self.gains["report"] else {}
        twist = np.tile([0.03, -0.02, 0.1, 0.05, 0.0, 0.3], (len(measurement), 1))
        return Command.of("twist", twist, time < 0.9, **info)


def run(report: float = 1.0):
    scenario = parse_scenario({
        "name": "plots_test",
        "target": {"type": "polyhedron_face"},
        "controller": {"type": "test_plots_constant_twist", "gains": {"report": report}},
        "initial": {"target_in_camera": {"position": [0.05, 0.02, 1.0], "rotation": {"axis": [0, 0, 1], "angle_deg": 20}}},
        "goal": {"target_in_camera": {"position": [0.0, 0.0, 0.8], "rotation": {"axis": [1, 0, 0], "angle_deg": 10}}},
        "dynamics": {"mode": "kinematic"},
        "duration_s": 1.0,
    })
    sim = Simulation(scenario)
    (result,) = run_simulation(sim)
    return sim, result


@pytest.fixture(scope="module")
def simulated():
    return run()


def assert_is_a_figure_png(path):
    assert path.is_file() and path.stat().st_size > 5000
    image = imageio.imread(path)
    assert image.ndim == 3 and image.shape[0] > 200 and image.shape[1] > 200
    assert image[..., :3].std() > 5  # something is drawn


def test_run_plots_are_written_as_pngs(simulated, tmp_path):
    _, result = simulated
    paths = write_run_plots(result, tmp_path / "plots")
    assert [path.stem for path in paths] == list(RUN_PLOTS)
    for path in paths:
        assert_is_a_figure_png(path)


def test_internals_figure_is_left_out_when_the_controller_reports_none(simulated):
    _, result = simulated
    internals = controller_internals(result)
    assert sorted(internals) == ["nf", "stage", "valid"]
    assert np.array_equal(internals["valid"], (result.trajectory.time < 0.9).astype(float))
    assert plot_controller_internals(result) is not None
    _, quiet = run(report=0.0)
    assert controller_internals(quiet) == {} and plot_controller_internals(quiet) is None


def test_goal_marks_are_the_goal_measurement(simulated):
    sim, result = simulated
    np.testing.assert_allclose(goal_pixels(result), sim.controller.goal.pixels[0], atol=1e-9)


def test_plotted_pose_errors_agree_with_the_metrics(simulated):
    _, result = simulated
    errors = pose_errors(result)
    assert errors["position_norm"][-1] == pytest.approx(result.metrics.final_position_error_m, rel=1e-9)
    assert errors["rotation_norm"][-1] == pytest.approx(result.metrics.final_rotation_error_deg, rel=1e-6)
    assert errors["rotation_norm"][0] == pytest.approx(math.degrees(np.arccos((np.trace(
        result.initial_pose.R @ result.goal_pose.R.T) - 1) / 2)), rel=1e-6)


def test_visibility_bands_cover_each_unseen_step_until_the_next():
    """A step's state lasts until the next step: a feature hidden at one step is a band one period wide (old:
    fill_between's where= drew it from that step to itself, no band; a longer stretch lost its last period)."""
    from copy import deepcopy

    from vsim.run.plots import plot_visibility

    _, result = run()
    result = deepcopy(result)
    trajectory, time = result.trajectory, result.trajectory.time
    trajectory.visible[:] = True
    trajectory.visible[50, 0] = False  # one step
    trajectory.visible[70:72, 1] = False  # two steps
    trajectory.measured_pixels[80, 2] = np.nan
    axes = plot_visibility(result).axes[0]
    spans = sorted((patch.get_x(), patch.get_x() + patch.get_width(), patch.get_facecolor()[1] < 0.1)
                   for patch in axes.patches)
    period = time[1] - time[0]
    assert [(round(a, 9), round(b, 9), red) for a, b, red in spans] == [
        (round(time[50], 9), round(time[50] + period, 9), True),  # not visible: the red band
        (round(time[70], 9), round(time[72], 9), True),
        (round(time[80], 9), round(time[81], 9), False),  # not measured: the orange one
    ]


def test_the_image_trajectories_legend_is_off_the_axes(simulated):
    """Old: the legend (loc="best") sat inside the axes, where it could cover the image's middle and a goal star."""
    from vsim.run.plots import plot_image_trajectories

    _, result = simulated
    figure = plot_image_trajectories(result)
    figure.canvas.draw()
    (axes,) = figure.axes
    (legend,) = [legend for legend in (axes.get_legend(), *figure.legends) if legend is not None]
    assert not legend.get_window_extent().overlaps(axes.get_window_extent())
    assert len(legend.get_texts()) == len(axes.get_legend_handles_labels()[1])  # every entry kept


def test_under_a_lens_the_image_border_is_drawn_where_the_lens_forms_the_edge():
    """The trajectories are ideal pixels; a barrel lens's image reaches beyond the pinhole rectangle at its corners
    (the rectangle was drawn, so features the camera saw were plotted outside the border)."""
    from vsim.run.plots import plot_image_trajectories
    from vsim.run.scenario import load_scenario

    scenario = load_scenario("scenarios/quickstart.yaml", ["sensing.mode=rendered", "sensing.distortion=[-0.3, 0.05]", "duration_s=0.05"])
    (result,) = run_simulation(Simulation(scenario))
    figure = plot_image_trajectories(result)
    (border,) = [line for line in figure.axes[0].lines if line.get_label() == "image border (through the lens)"]
    u, v = border.get_xdata(), border.get_ydata()
    assert u.min() < -40 and u.max() > 680 and v.min() < -20 and v.max() > 500  # the corners, beyond 640 x 480
