"""Build the sensor a scenario asks for, with the runner's calling convention.

Both modes go through :class:`~vsim.sensing.settings.SampledSensor` (frame rate,
latency, seeded pixel noise; the goal measurement is one noise-free frame):

* ``analytic``: exact projection with the true camera (ground truth); the marked
  sphere's y = (Q, lambda, s) is then read, as a camera would, from the exact
  image of its outline and marks back-projected with the controller's camera
  estimate (with no calibration error, that is c(H) itself);
* ``rendered``: the MuJoCo eye image, marker detection and, for the marked
  sphere, the outline fit, turned into rays with the controller's camera estimate.
"""
from __future__ import annotations

import numpy as np

from vsim.camera import Camera
from vsim.measurement import Measurement, SphereFeatures
from vsim.run.scenario import Scenario
from vsim.sensing.analytic import AnalyticSensor
from vsim.sensing.settings import SampledSensor, SensorSettings
from vsim.vision.sphere_fit import fit_circle, sphere_features

OUTLINE_POINTS = 64  # points of the exact outline imaged for the sphere fit under calibration error


class AnalyticSensorAdapter:
    """The analytic sensor with the runner's calling convention: ``measure(scene, time)``."""

    def __init__(self, simulation):
        spec = simulation.scenario.sensing
        self.sensor = AnalyticSensor(simulation.camera, simulation.target, provide_pose=spec.provide_pose)
        self.camera = simulation.camera
        self.estimate = simulation.estimate.camera
        self._calibrated = self.estimate == self.camera  # then y = c(H) exactly, as the sensor gives it

    def goal_measurement(self, scene) -> Measurement:
        return self._through_estimate(self.sensor.measure(scene.target_in_camera(), scene.time))

    def measure(self, scene, time: float) -> Measurement:
        pose, view = scene.true_state()
        return self._through_estimate(self.sensor.measure(pose, time, view))

    def _through_estimate(self, measurement: Measurement) -> Measurement:
        sphere = measurement.sphere
        if sphere is None or self._calibrated:
            return measurement
        seen = sphere_through_estimate(sphere, measurement.pixels, self.camera, self.estimate)
        m = measurement
        return Measurement(m.time, m.pixels, m.visible, m.target_in_camera, seen, m.extras)


def sphere_through_estimate(
    sphere: SphereFeatures, pixels: np.ndarray, camera: Camera, estimate: Camera
) -> SphereFeatures | None:
    """Paper 001's y as the controller reads it: the exact outline (the circle s . r = sqrt(1 - lambda^2)
    on the image sphere, eq. (6)) and mark and arrow pixels, imaged with the true K and
    back-projected with the estimate."""
    centre, radius = sphere.centre, sphere.radius
    helper = np.eye(3)[int(np.argmin(np.abs(centre)))]
    first = np.cross(centre, helper)
    first /= np.linalg.norm(first)
    second = np.cross(centre, first)
    angles = np.linspace(0.0, 2.0 * np.pi, OUTLINE_POINTS, endpoint=False)
    rays = np.sqrt(1.0 - radius**2) * centre + radius * (np.outer(np.cos(angles), first) + np.outer(np.sin(angles), second))
    rays = rays[rays[:, 2] > 1e-6]
    normal, offset = fit_circle(estimate.pixel_to_ray(camera.project(rays)))
    return sphere_features(pixels[0], pixels[1], float(np.sqrt(max(0.0, 1.0 - offset**2))), normal, estimate)


def sensor_factory_for(scenario: Scenario):
    def build(simulation):
        spec = scenario.sensing
        camera = simulation.estimate.camera  # the camera that turns the sensor's pixels into rays
        if spec.mode == "rendered":
            from vsim.sensing.rendered import RenderedSensor

            sensor = RenderedSensor(simulation.scene, camera, simulation.target, provide_pose=spec.provide_pose)
        else:
            sensor = AnalyticSensorAdapter(simulation)
        settings = SensorSettings.from_spec(spec, seed=scenario.seed)
        return SampledSensor(sensor, settings, camera=camera, target=simulation.target)

    return build
