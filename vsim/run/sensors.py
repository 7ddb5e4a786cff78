"""Build the sensor a scenario asks for, with the runner's calling convention.

Both modes go through :class:`~vsim.sensing.settings.SampledSensor` (frame rate,
latency, seeded pixel noise; the goal measurement is one noise-free frame):

* ``analytic``: exact projection with the true camera (ground truth);
* ``rendered``: the MuJoCo eye image, marker detection and, for the marked
  sphere, the outline fit, turned into rays with the controller's camera estimate.
"""
from __future__ import annotations

from vsim.measurement import Measurement
from vsim.run.scenario import Scenario
from vsim.sensing.analytic import AnalyticSensor
from vsim.sensing.settings import SampledSensor, SensorSettings


class AnalyticSensorAdapter:
    """The analytic sensor with the runner's calling convention: ``measure(scene, time)``."""

    def __init__(self, simulation):
        spec = simulation.scenario.sensing
        self.sensor = AnalyticSensor(simulation.camera, simulation.target, provide_pose=spec.provide_pose)

    def goal_measurement(self, scene) -> Measurement:
        return self.sensor.measure(scene.target_in_camera(), scene.time)

    def measure(self, scene, time: float) -> Measurement:
        return self.sensor.measure(scene.target_in_camera(), time, scene.true_view())


def sensor_factory_for(scenario: Scenario):
    def build(simulation):
        spec = scenario.sensing
        if spec.mode == "rendered":
            from vsim.sensing.rendered import RenderedSensor

            camera = simulation.estimate.camera
            sensor = RenderedSensor(simulation.scene, camera, simulation.target, provide_pose=spec.provide_pose)
        else:
            camera = simulation.camera
            sensor = AnalyticSensorAdapter(simulation)
        settings = SensorSettings.from_spec(spec, seed=scenario.seed)
        return SampledSensor(sensor, settings, camera=camera, target=simulation.target)

    return build
