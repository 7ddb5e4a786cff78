"""The envs' scenarios: the built-in ones of the registered ids, and the env's keyword overrides of a scenario."""
from __future__ import annotations

from pathlib import Path

from vsim.run.scenario import Scenario, ScenarioError, load_scenario, load_scenario_data, parse_scenario

#: The registered environments' scenarios: each target's bundled scenarios/env_*.yaml, the file a user opens.
SCENARIO_NAMES = {"polyhedron_face": "env_face", "marked_sphere": "env_sphere", "truncated_pyramid": "env_pyramid"}
DEFAULT_SCENARIOS: dict[str, dict] = {target: load_scenario_data(name) for target, name in SCENARIO_NAMES.items()}


def scenario_from(scenario, target: str | None) -> Scenario:
    if scenario is None:
        if target not in DEFAULT_SCENARIOS:
            raise ValueError(
                "scenario: give a scenario (YAML path, mapping or Scenario) or a target with a built-in "
                f"scenario, one of: {', '.join(DEFAULT_SCENARIOS)} (got target={target!r})"
            )
        return parse_scenario(DEFAULT_SCENARIOS[target])
    if isinstance(scenario, (str, Path)):
        scenario = load_scenario(scenario)
    elif isinstance(scenario, dict):
        scenario = parse_scenario(scenario)
    elif not isinstance(scenario, Scenario):
        raise TypeError(f"scenario: expected a YAML path, a mapping or a Scenario, got {type(scenario).__name__}")
    if target is not None and scenario.target.type != target:
        raise ValueError(f"target: '{target}' does not match the scenario's target '{scenario.target.type}'")
    return scenario


def env_scenario(scenario, target, frame_skip, control_hz, physics_dt, duration_s) -> Scenario:
    """The scenario with the env's keyword overrides (numbers, checked by the caller) applied, validated by the
    schema; an error on a field a keyword set names that keyword."""
    data = scenario_from(scenario, target).model_dump(mode="json", exclude_none=True)
    dynamics = data["dynamics"]
    keywords: dict[str, str] = {}  # the scenario's field -> the keyword that set it, as an error names it
    if physics_dt is not None:
        dynamics["dt"], keywords["dynamics.dt"] = physics_dt, "physics_dt"
    if frame_skip is not None and control_hz is not None:
        raise ValueError("frame_skip, control_hz: give at most one of them")
    if frame_skip is not None:
        dynamics["control_period_steps"], keywords["dynamics.control_period_steps"] = frame_skip, "frame_skip"
    if control_hz is not None:
        steps = dynamics["control_period_steps"] = _steps_per_control(control_hz, dynamics["dt"])
        keywords["dynamics.control_period_steps"] = f"control_hz {control_hz:g} Hz, {steps} steps of {dynamics['dt']:g} s"
    if duration_s is not None:
        data["duration_s"] = duration_s  # the keyword is the field's name: its errors name it already
    try:
        return parse_scenario(data)
    except ScenarioError as error:
        raise ValueError(_named_by_keyword(str(error), keywords)) from None


def _named_by_keyword(message: str, keywords: dict[str, str]) -> str:
    """A schema error ``field: problem`` on a field an env keyword set, as ``keyword (the scenario's field): problem``
    (the user gave the keyword, not the YAML field); an error on another field where keywords set the loop (a
    frame rate or an exposure checked against the control period) says which they were."""
    field, separator, problem = message.partition(": ")
    keyword = keywords.get(field)
    if separator and keyword is not None:
        return f"{keyword} (the scenario's {field}): {problem}"
    if separator and keywords and field.startswith("sensing."):
        return f"{message} (with the env's {', '.join(keywords.values())})"
    return message


def _steps_per_control(control_hz: float, dt: float) -> int:
    steps = 1.0 / (control_hz * dt) if control_hz > 0 else 0.0
    if round(steps) < 1 or abs(steps - round(steps)) > 1e-6:
        raise ValueError(f"control_hz: {control_hz} Hz is not a whole number of physics steps of {dt} s")
    return int(round(steps))
