"""The scenario schema: every field a YAML scenario may hold, its default, and its checks.

This module is the one place where defaults are documented. Angles in YAML are
in degrees and their fields end in ``_deg``; everything else is SI.
"""
from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
import yaml
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, model_validator

from vsim.camera import Camera
from vsim.math.se3 import Pose, axis_angle_to_matrix, quat_to_matrix, rpy_to_matrix


class ScenarioError(ValueError):
    """Invalid scenario input; the message is one line naming the field and what is accepted."""


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]


class RotationSpec(Strict):
    """One of: axis + angle_deg, quat_wxyz, rpy_deg (roll, pitch, yaw about fixed x, y, z)."""

    axis: Vec3 | None = None
    angle_deg: float | None = None
    quat_wxyz: Annotated[list[float], Field(min_length=4, max_length=4)] | None = None
    rpy_deg: Vec3 | None = None

    @model_validator(mode="after")
    def _one_form(self) -> "RotationSpec":
        forms = [self.axis is not None or self.angle_deg is not None, self.quat_wxyz is not None, self.rpy_deg is not None]
        if sum(forms) > 1:
            raise ValueError("give exactly one of axis + angle_deg, quat_wxyz, rpy_deg")
        if forms[0] and (self.axis is None or self.angle_deg is None):
            raise ValueError("axis and angle_deg go together")
        if self.axis is not None and np.linalg.norm(self.axis) == 0:
            raise ValueError("axis must be non-zero")
        if self.quat_wxyz is not None and np.linalg.norm(self.quat_wxyz) == 0:
            raise ValueError("quat_wxyz must be non-zero")
        return self

    def matrix(self) -> np.ndarray:
        if self.axis is not None:
            return axis_angle_to_matrix(self.axis, np.deg2rad(self.angle_deg))
        if self.quat_wxyz is not None:
            return quat_to_matrix(self.quat_wxyz)
        if self.rpy_deg is not None:
            return rpy_to_matrix(*np.deg2rad(self.rpy_deg))
        return np.eye(3)


class PoseSpec(Strict):
    """The target frame in the camera frame: position (m) and rotation."""

    position: Vec3
    rotation: RotationSpec = RotationSpec()

    def pose(self) -> Pose:
        return Pose(self.rotation.matrix(), self.position)


class RandomPoseSpec(Strict):
    """Random poses, drawn until every feature is visible ``margin_px`` inside the image.

    The target sits at ``distance`` (m) along a ray within ``lateral_fraction`` of
    the image half-size, tilted by up to ``tilt_deg`` and rotated about the
    optical axis by ``roll_deg`` (a range).
    """

    distance: Annotated[list[float], Field(min_length=2, max_length=2)] = [0.6, 1.4]
    lateral_fraction: float = Field(0.5, ge=0.0, le=1.0)
    tilt_deg: float = Field(30.0, ge=0.0, lt=90.0)
    roll_deg: Annotated[list[float], Field(min_length=2, max_length=2)] = [-180.0, 180.0]
    margin_px: float = Field(20.0, ge=0.0)


class StateSpec(Strict):
    """A pose given or drawn. Every feature must be in view, unless ``require_all_visible``
    is false (a paper's start with a feature just outside the image): then four must be."""

    target_in_camera: PoseSpec | None = None
    random: RandomPoseSpec | None = None
    require_all_visible: bool = True

    @model_validator(mode="after")
    def _one_form(self) -> "StateSpec":
        if (self.target_in_camera is None) == (self.random is None):
            raise ValueError("give exactly one of target_in_camera, random")
        return self


class MarkedSphereSpec(Strict):
    type: Literal["marked_sphere"]
    radius: float = Field(0.1, gt=0)
    arrow_angle_deg: float = Field(34.4, gt=0, lt=90)  # the arrow reaches tan(angle) rho along the tangent at b


class PolyhedronFaceSpec(Strict):
    type: Literal["polyhedron_face"]
    feature_radius: float = Field(0.1, gt=0)
    num_points: int = Field(4, ge=4, le=8)
    half_x: float = Field(0.12, gt=0)
    half_y: float = Field(0.12, gt=0)
    depth: float = Field(0.1, gt=0)


class TruncatedPyramidSpec(Strict):
    type: Literal["truncated_pyramid"]
    a1: float = Field(0.12, gt=0)
    b1: float = Field(0.12, gt=0)
    a2: float = Field(0.14, gt=0)
    b2: float = Field(0.14, gt=0)
    c: float = Field(0.04, gt=0)


class PointCloudSpec(Strict):
    type: Literal["point_cloud"]
    delta_x: float = Field(0.5, ge=0)
    delta_z: float = Field(0.5, ge=0)
    scale: float = Field(0.1, gt=0)


_TARGET_SPECS = {
    "marked_sphere": MarkedSphereSpec,
    "polyhedron_face": PolyhedronFaceSpec,
    "truncated_pyramid": TruncatedPyramidSpec,
    "point_cloud": PointCloudSpec,
}
TargetSpec = Annotated[
    Union[MarkedSphereSpec, PolyhedronFaceSpec, TruncatedPyramidSpec, PointCloudSpec],
    Field(discriminator="type"),
]


class CameraSpec(Strict):
    """Image size and one of: focal_mm + pixel_mm, fx + fy, fovy_deg. ``principal`` defaults to the centre."""

    width: int = Field(640, gt=0, le=4096)
    height: int = Field(480, gt=0, le=4096)
    focal_mm: float | None = Field(None, gt=0)
    pixel_mm: Annotated[list[float], Field(min_length=2, max_length=2)] | None = None
    fx: float | None = Field(None, gt=0)
    fy: float | None = Field(None, gt=0)
    cx: float | None = None
    cy: float | None = None
    fovy_deg: float | None = Field(None, gt=0, lt=180)
    principal: Annotated[list[float], Field(min_length=2, max_length=2)] | None = None

    @model_validator(mode="after")
    def _one_form(self) -> "CameraSpec":
        forms = [self.focal_mm is not None, self.fx is not None or self.fy is not None, self.fovy_deg is not None]
        if sum(forms) > 1:
            raise ValueError("give exactly one of focal_mm + pixel_mm, fx + fy, fovy_deg")
        if forms[0] and self.pixel_mm is None:
            raise ValueError("focal_mm needs pixel_mm")
        if forms[1] and (self.fx is None or self.fy is None):
            raise ValueError("fx and fy go together")
        if self.pixel_mm is not None and min(self.pixel_mm) <= 0:
            raise ValueError("pixel_mm must be positive")
        return self

    def camera(self) -> Camera:
        principal = tuple(self.principal) if self.principal is not None else None
        if self.cx is not None or self.cy is not None:
            principal = (self.cx if self.cx is not None else self.width / 2, self.cy if self.cy is not None else self.height / 2)
        if self.focal_mm is not None:
            return Camera.from_focal_mm(self.width, self.height, self.focal_mm, tuple(self.pixel_mm), principal)
        if self.fx is not None:
            cx, cy = principal if principal is not None else (self.width / 2, self.height / 2)
            return Camera(self.width, self.height, self.fx, self.fy, float(cx), float(cy))
        fovy = np.deg2rad(self.fovy_deg if self.fovy_deg is not None else 45.0)
        return Camera.from_fovy(self.width, self.height, fovy, principal)


class EstimateSpec(Strict):
    """The controller's view of the world: relative errors of its intrinsics and target size."""

    focal_error: float = Field(0.0, gt=-1.0)
    principal_error: float = Field(0.0, gt=-1.0)
    rho_scale: float = Field(1.0, gt=0.0)


class SensingSpec(Strict):
    """``analytic`` (exact projection) or ``rendered`` (MuJoCo image + OpenCV detection).

    ``rate_hz`` null means a new frame at every control step; ``noise_px`` is Gaussian noise on the
    measured pixels (either mode); ``provide_pose`` hands pose-based controllers the true pose (the
    papers' ideal sensor). The rendered camera's own effects (vsim.sensing.effects): ``exposure`` (gain)
    and ``gamma``, ``image_noise`` (grey levels per pixel), motion blur over ``exposure_time_s``
    (``blur_samples`` renders), radial ``distortion`` [k1, k2] (undone on the measured points) and
    ``shadows``.
    """

    mode: Literal["analytic", "rendered"] = "analytic"
    rate_hz: float | None = Field(None, gt=0)
    noise_px: float = Field(0.0, ge=0)
    latency_frames: int = Field(0, ge=0)
    provide_pose: bool = False
    exposure: float = Field(1.0, gt=0, le=100)
    gamma: float = Field(1.0, gt=0, le=10)
    image_noise: float = Field(0.0, ge=0, le=255)
    exposure_time_s: float = Field(0.0, ge=0, le=1.0)
    blur_samples: int = Field(5, ge=2, le=64)
    distortion: Annotated[list[float], Field(min_length=2, max_length=2)] = [0.0, 0.0]
    shadows: bool = False

    @model_validator(mode="after")
    def _camera_effects_need_an_image(self) -> "SensingSpec":
        changed = [name for name in _IMAGE_EFFECTS if getattr(self, name) != SensingSpec.model_fields[name].default]
        if changed and self.mode != "rendered":
            raise ValueError(f"{changed[0]} acts on the rendered image; set sensing.mode: rendered to use it")
        if any(abs(k) > 1.0 for k in self.distortion):
            raise ValueError("distortion: [k1, k2] each in [-1, 1]")
        return self


#: The sensing fields that act on the rendered image only.
_IMAGE_EFFECTS = ("exposure", "gamma", "image_noise", "exposure_time_s", "blur_samples", "distortion", "shadows")


class DynamicsSpec(Strict):
    """``second_order`` (damped rigid body) or ``kinematic`` (exact twist following)."""

    mode: Literal["second_order", "kinematic"] = "second_order"
    mass: float = Field(1.0, gt=0)
    inertia: Vec3 = [0.01, 0.01, 0.01]
    linear_damping: float = Field(2.0, ge=0)
    angular_damping: float = Field(0.02, ge=0)
    dt: float = Field(0.001, gt=0, le=0.1)
    control_period_steps: int = Field(10, ge=1)
    velocity_loop_gain: float = Field(20.0, gt=0)

    @model_validator(mode="after")
    def _positive_inertia(self) -> "DynamicsSpec":
        if min(self.inertia) <= 0:
            raise ValueError("inertia entries must be positive")
        return self


def _not_a_bool(value):
    """Gains are numbers or words: YAML's yes/no/true/false would otherwise pass as 1.0 and 0.0."""
    if isinstance(value, bool):
        raise ValueError(f"must be a number, got {value}")
    return value


class ControllerSpec(Strict):
    type: str
    gains: dict[str, Annotated[float | str, BeforeValidator(_not_a_bool)]] = {}


class SuccessSpec(Strict):
    """Converged when both errors stay under tolerance for ``hold_s`` seconds."""

    position_tol: float = Field(0.01, gt=0)
    rotation_tol_deg: float = Field(1.0, gt=0)
    hold_s: float = Field(0.5, ge=0)


class TerminationSpec(Strict):
    stop_on_feature_loss: bool = True
    stop_on_convergence: bool = True
    max_distance: float = Field(20.0, gt=0)


class Scenario(Strict):
    name: str = "scenario"
    description: str = ""
    seed: int = 0
    target: TargetSpec
    camera: CameraSpec = CameraSpec()
    estimate: EstimateSpec = EstimateSpec()
    sensing: SensingSpec = SensingSpec()
    dynamics: DynamicsSpec = DynamicsSpec()
    controller: ControllerSpec
    initial: StateSpec
    goal: StateSpec
    duration_s: float = Field(20.0, gt=0, le=3600)
    success: SuccessSpec = SuccessSpec()
    termination: TerminationSpec = TerminationSpec()


def _format_error(error: ValidationError) -> str:
    first = error.errors()[0]
    loc = [part for part in first["loc"] if part not in _TARGET_SPECS]
    path = ".".join(str(part) for part in loc)
    message = first["msg"].removeprefix("Value error, ")
    if first["type"] == "extra_forbidden":
        parent = tuple(first["loc"][:-1])
        message = "unknown field"
        accepted = _accepted_fields(parent)
        if accepted:
            message += f"; accepted: {', '.join(accepted)}"
    if first["type"] == "union_tag_invalid":
        message = "unknown target type; accepted: marked_sphere, polyhedron_face, truncated_pyramid, point_cloud"
    return f"{path}: {message}" if path else message


def _accepted_fields(parent_loc: tuple) -> list[str]:
    model: Any = Scenario
    for part in parent_loc:
        if isinstance(part, int) or model is None:
            return []
        field = model.model_fields.get(part) if hasattr(model, "model_fields") else None
        if field is None:
            if part in _TARGET_SPECS:
                model = _TARGET_SPECS[part]
                continue
            return []
        model = _model_of(field.annotation)
    return sorted(model.model_fields) if model is not None and hasattr(model, "model_fields") else []


def _model_of(annotation) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in getattr(annotation, "__args__", ()):
        found = _model_of(arg)
        if found is not None:
            return found
    return None


def parse_scenario(data: Any) -> Scenario:
    if not isinstance(data, dict):
        raise ScenarioError("scenario: expected a mapping of fields at the top level")
    try:
        return Scenario.model_validate(data)
    except ValidationError as error:
        raise ScenarioError(_format_error(error)) from None


def _parse_override_value(text: str) -> Any:
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """Apply ``key.sub=value`` overrides (values parsed as YAML) to a raw scenario mapping."""
    for item in overrides:
        if "=" not in item:
            raise ScenarioError(f"--set {item}: expected KEY=VALUE, e.g. controller.type=ibvs")
        key, value = item.split("=", 1)
        parts = key.strip().split(".")
        if not all(parts):
            raise ScenarioError(f"--set {item}: empty field name in '{key}'")
        node = data
        for part in parts[:-1]:
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            if not isinstance(child, dict):
                raise ScenarioError(f"--set {item}: '{part}' is not a mapping of fields")
            node = child
        node[parts[-1]] = _parse_override_value(value)
    return data


def load_scenario_data(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"scenario: file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        raise ScenarioError(f"scenario: {path} is not valid YAML{where}") from None
    if not isinstance(data, dict):
        raise ScenarioError(f"scenario: {path} must hold a mapping of fields at the top level")
    return data


def load_scenario(path: str | Path, overrides: list[str] | None = None) -> Scenario:
    return parse_scenario(apply_overrides(load_scenario_data(path), list(overrides or [])))


def dump_scenario(scenario: Scenario) -> str:
    return yaml.safe_dump(scenario.model_dump(mode="json", exclude_none=True), sort_keys=False)
