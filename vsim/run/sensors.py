"""Build the sensor a scenario asks for.

Both modes go through :class:`~vsim.sensing.settings.SampledSensor` (frame rate,
latency, seeded pixel noise, per world; the goal measurement is one noise-free frame):

* ``analytic``: exact projection with the true camera (ground truth); the marked
  sphere's y = (Q, lambda, s) is then read, as a camera would, from the exact
  image of its outline and marks back-projected with the controller's camera
  estimate (with no calibration error, that is c(H) itself);
* ``rendered``: the MuJoCo eye image of each world as its camera takes it (blur, distortion,
  exposure, gamma, noise), the printed tags found by OpenCV's ArUco detector or, for the marked
  sphere, its prints and outline, turned into rays with the controller's camera estimate.
"""
from __future__ import annotations

import numpy as np

from vsim.camera import Camera
from vsim.measurement import Measurement
from vsim.sensing.analytic import AnalyticSensor
from vsim.sensing.settings import SampledSensor, SensorSettings
from vsim.vision.sphere_fit import sphere_through_estimate


class AnalyticSensorAdapter:
    """The analytic sensor on a TrueState, with the sphere's y read through the controller's camera estimate."""

    def __init__(self, camera: Camera, estimate: Camera, target, provide_pose: bool = False):
        self.sensor = AnalyticSensor(camera, target, provide_pose=provide_pose)
        self.camera = camera
        self.estimate = estimate

    def measure(self, truth) -> Measurement:
        return self.measure_at(truth.target_in_camera, truth.view, truth.time, truth.worlds)

    def measure_at(self, target_in_camera, view, time: np.ndarray, worlds: np.ndarray) -> Measurement:
        """The measurement of rows ``worlds`` at poses (n,) with their exact ``view`` (a TrueState's fields)."""
        measurement = self.sensor.measure(target_in_camera, view, time, worlds)
        if measurement.sphere is None or self.estimate == self.camera:  # then y = c(H) exactly
            return measurement
        sphere = sphere_through_estimate(measurement.sphere, measurement.pixels, self.camera, self.estimate)
        return measurement.replace(sphere=sphere)


def build_sensor(simulation, analytic: bool = False) -> SampledSensor:
    """The scenario's sensor for a :class:`~vsim.run.runner.Simulation` (its worlds' seeds seed the noise);
    ``analytic``: the analytic one whatever the scenario's mode (no GL context is made)."""
    spec = simulation.scenario.sensing
    estimate = simulation.estimate.camera  # the camera that turns the sensor's pixels into rays
    if spec.mode == "rendered" and not analytic:
        from vsim.sensing.effects import ImageEffects
        from vsim.sensing.rendered import RenderedSensor

        sensor = RenderedSensor(
            simulation.worlds, estimate, simulation.target, effects=ImageEffects.from_spec(spec), seeds=simulation.seeds,
            shadows=spec.shadows, provide_pose=spec.provide_pose,
        )
    else:
        sensor = AnalyticSensorAdapter(simulation.camera, estimate, simulation.target, provide_pose=spec.provide_pose)
    return SampledSensor(sensor, SensorSettings.from_spec(spec), simulation.seeds, camera=estimate)
