"""Build the sensor a scenario asks for, with the runner's calling convention."""
from __future__ import annotations

from vsim.run.runner import AnalyticSensorAdapter
from vsim.run.scenario import Scenario, ScenarioError


def sensor_factory_for(scenario: Scenario):
    if scenario.sensing.mode == "rendered":
        raise ScenarioError("sensing.mode: rendered is not available yet; accepted: analytic")
    return AnalyticSensorAdapter
