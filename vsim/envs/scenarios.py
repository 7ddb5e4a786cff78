"""The envs' scenarios: the built-in ones of the registered ids, and the env's keyword overrides of a scenario."""
from __future__ import annotations

from pathlib import Path

from vsim.run.scenario import Scenario, ScenarioError, load_scenario, parse_scenario

_COMMON = {
    "seed": 0,
    "camera": {"width": 640, "height": 480, "fovy_deg": 45.0},
    "sensing": {"mode": "analytic"},
    "dynamics": {
        "mode": "second_order", "mass": 1.0, "inertia": [0.01, 0.01, 0.01], "linear_damping": 2.0,
        "angular_damping": 0.02, "dt": 0.025, "control_period_steps": 2, "velocity_loop_gain": 20.0,
    },
    "duration_s": 10.0,
    "success": {"position_tol": 0.01, "rotation_tol_deg": 1.0, "hold_s": 0.25},
    "termination": {"stop_on_feature_loss": True, "stop_on_convergence": True, "max_distance": 5.0},
}
_GOAL_VIEW = {
    "distance": [0.6, 0.9], "lateral_fraction": 0.2, "tilt_deg": 10.0, "roll_deg": [-20.0, 20.0], "margin_px": 60.0,
}


def _random_view(distance: list[float], lateral_fraction: float, tilt_deg: float) -> dict:
    return {
        "distance": distance, "lateral_fraction": lateral_fraction, "tilt_deg": tilt_deg,
        "roll_deg": [-90.0, 90.0], "margin_px": 40.0,
    }


#: The registered environments' scenarios; scenarios/env_*.yaml hold the same (a test checks it).
DEFAULT_SCENARIOS: dict[str, dict] = {
    "polyhedron_face": {
        "name": "env_face",
        "description": "Gymnasium env: four-point face, random initial and goal views, wrench-driven camera body",
        **_COMMON,
        "target": {"type": "polyhedron_face", "feature_radius": 0.1},
        "controller": {"type": "nf_polyhedron", "gains": {"k": 1.0}},
        "initial": {"random": _random_view([0.7, 1.2], 0.4, 25.0)},
        "goal": {"random": _GOAL_VIEW},
    },
    "marked_sphere": {
        "name": "env_sphere",
        "description": (
            "Gymnasium env: marked sphere, random views inside nf_sphere's safe set, wrench-driven camera body"
        ),
        **_COMMON,
        "target": {"type": "marked_sphere", "radius": 0.1, "arrow_angle_deg": 34.4},
        "controller": {"type": "nf_sphere", "gains": {"K": 1.0}},
        "initial": {"random": _random_view([0.6, 1.2], 0.3, 25.0)},
        "goal": {"random": {**_GOAL_VIEW, "distance": [0.5, 0.8]}},
    },
    "truncated_pyramid": {
        "name": "env_pyramid",
        "description": "Gymnasium env: truncated pyramid (eight corners), random views, wrench-driven camera body",
        **_COMMON,
        "target": {"type": "truncated_pyramid"},
        "controller": {"type": "ibvs", "gains": {"k": 0.5}},
        "initial": {"random": _random_view([0.7, 1.2], 0.4, 20.0)},
        "goal": {"random": _GOAL_VIEW},
    },
}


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
    schema."""
    data = scenario_from(scenario, target).model_dump(mode="json", exclude_none=True)
    dynamics = data["dynamics"]
    if physics_dt is not None:
        dynamics["dt"] = physics_dt
    if frame_skip is not None and control_hz is not None:
        raise ValueError("frame_skip, control_hz: give at most one of them")
    if frame_skip is not None:
        dynamics["control_period_steps"] = frame_skip
    if control_hz is not None:
        dynamics["control_period_steps"] = _steps_per_control(control_hz, dynamics["dt"])
    if duration_s is not None:
        data["duration_s"] = duration_s
    try:
        return parse_scenario(data)
    except ScenarioError as error:
        raise ValueError(str(error)) from None


def _steps_per_control(control_hz: float, dt: float) -> int:
    steps = 1.0 / (control_hz * dt) if control_hz > 0 else 0.0
    if round(steps) < 1 or abs(steps - round(steps)) > 1e-6:
        raise ValueError(f"control_hz: {control_hz} Hz is not a whole number of physics steps of {dt} s")
    return int(round(steps))
