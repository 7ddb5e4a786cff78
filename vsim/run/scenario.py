"""The scenario schema: every field a YAML scenario may hold, its default, and its checks.

This module is the one place where defaults are documented. Angles in YAML are
in degrees and their fields end in ``_deg``; everything else is SI.

Every number must be finite and lie in its field's range, which each field below states; the ranges
are wide enough for any lab setup and keep every number away from where floating point overflows
(positions and distances up to 1 km, target sizes 1 mm to 10 m, masses 1 mg to 1000 t, angles up to
360 deg, focal lengths 1 to 10^6 px); a command can still ask MuJoCo for more than it takes (a stiff
velocity loop on a heavy body, :class:`DynamicsSpec`), and that run ends as invalid_command. A run may take at most
:data:`MAX_PHYSICS_STEPS` physics steps (``duration_s / dynamics.dt``, whole control periods), and a rendered
one render at most :data:`MAX_RENDERED_PIXELS` pixels (frames, times ``blur_samples`` where blurred, times the
image's size).
"""
from __future__ import annotations

import json
import math
import os
import re
import stat
import types
import typing
from dataclasses import replace
from pathlib import Path
from typing import Annotated, Any, Literal, Sequence, Union

import numpy as np
import yaml
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, field_validator, model_validator

from vsim.camera import Camera, widest_distorted_radius
from vsim.math.inertia import rigid_inertia
from vsim.math.se3 import Pose, axis_angle_to_matrix, quat_to_matrix, rpy_to_matrix
from vsim.resources import SCENARIO_SUFFIX, bundled_scenario, bundled_scenarios, scenarios_dir
from vsim.targets import PolyhedronFace

#: The most physics steps one run may take (about a minute of MuJoCo for one world on this machine).
MAX_PHYSICS_STEPS = 10_000_000
#: The most pixels a rendered run may render (frames x blur renders x width x height): half an hour of software
#: EGL at 640 x 480 (6e7 pixels/s here), an hour-long run at 30 frames/s.
MAX_RENDERED_PIXELS = 1e11
MAX_DISTANCE_M = 1000.0
MIN_SIZE_M, MAX_SIZE_M = 1e-3, 10.0
MAX_ANGLE_DEG = 360.0
MAX_FOCAL_PX = 1e6
MAX_DIRECTION = 1e6  # entries of an axis or a quaternion (of any norm)


#: The largest seed (numpy's generators take seeds of any size; the result tables store int64).
MAX_SEED = 2**63 - 1


class ScenarioError(ValueError):
    """Invalid scenario input; the message is one line naming the field and what is accepted."""


def checked_seeds(seeds: Sequence[int]) -> list[int]:
    """The worlds' seeds as ints; ScenarioError unless there is at least one and each is a whole number in
    [0, MAX_SEED]."""
    if isinstance(seeds, (str, bytes)) or not hasattr(seeds, "__iter__"):
        raise ScenarioError(f"seeds: expected a list of seeds (one world each), got {seeds!r}")
    seeds = list(seeds)
    if not seeds:
        raise ScenarioError("seeds: give at least one (one world each)")
    for seed in seeds:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed <= MAX_SEED:
            raise ScenarioError(f"seeds: {seed!r} is not a seed; accepted: whole numbers from 0 to {MAX_SEED}")
    return [int(seed) for seed in seeds]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _numbers_are_numbers(cls, data):
        """pydantic reads true as 1 and '2.5' as 2.5 for a number, and 1 or 'yes' as true for a boolean; YAML reads
        yes, no, on and off as booleans: a number (or a list of numbers) must be given as numbers, a boolean as one."""
        if isinstance(data, dict):
            for name, value in data.items():
                field = cls.model_fields.get(name)
                if field is not None:
                    _check_scalar(name, field.annotation, value)
                    if _is(field.annotation, lambda kind: kind is int) and isinstance(value, float) and value.is_integer():
                        data = {**data, name: int(value)}  # 1e30 for a seed: then its bounds, not a parse error, refuse it
        return data


def _check_scalar(name: str, annotation, value) -> None:
    """Refuse a boolean or a string where ``annotation`` is a number, or a list of them, and anything but a boolean
    where it is a boolean (the message starts with the field's name: :func:`_format_error` joins it to the path)."""
    if _is(annotation, _numeric) and isinstance(value, (bool, str)):
        raise ValueError(f"{name}: expected a number, got {_shown(value)}")
    if _is(annotation, _listed_numbers) and isinstance(value, list):
        for index, item in enumerate(value):
            if isinstance(item, (bool, str)):
                raise ValueError(f"{name}.{index}: expected a number, got {_shown(item)}")
    if _is(annotation, lambda kind: kind is bool) and value is not None and not isinstance(value, bool):
        raise ValueError(f"{name}: expected true or false, got {value!r}")


def _shown(value) -> str:
    if isinstance(value, bool):
        return f"{str(value).lower()} (YAML reads yes, no, on and off as booleans)"
    if value.strip().lower().lstrip("+-.") in ("inf", "infinity", "nan"):
        return f"the string {value!r} (a number must be finite)"
    return f"the string {value!r} (write a number without quotes)"


def _is(annotation, test) -> bool:
    """Whether a field's type passes ``test``, under Annotated and Optional (a union of it with None)."""
    origin = typing.get_origin(annotation)
    if origin is Annotated:
        return _is(typing.get_args(annotation)[0], test)
    if origin in (Union, types.UnionType):
        options = [arg for arg in typing.get_args(annotation) if arg is not type(None)]
        return len(options) == 1 and _is(options[0], test)
    return test(annotation)


def _numeric(annotation) -> bool:
    """Whether a type is a number (int or float)."""
    return annotation in (int, float)


def _listed_numbers(annotation) -> bool:
    """Whether a type is a list or a tuple of numbers (under Annotated)."""
    return typing.get_origin(annotation) in (list, tuple) and _is(typing.get_args(annotation)[0], _numeric)


Position = Annotated[float, Field(ge=-MAX_DISTANCE_M, le=MAX_DISTANCE_M)]
Size = Annotated[float, Field(ge=MIN_SIZE_M, le=MAX_SIZE_M)]
Angle = Annotated[float, Field(ge=-MAX_ANGLE_DEG, le=MAX_ANGLE_DEG)]
Direction = Annotated[float, Field(ge=-MAX_DIRECTION, le=MAX_DIRECTION)]
Distance = Annotated[float, Field(gt=0.0, le=MAX_DISTANCE_M)]


def ordered_range(name: str, pair) -> None:
    """ValueError naming ``name`` unless the range ``pair`` runs from low to high."""
    low, high = pair
    if low > high:
        raise ValueError(f"{name}: [{low:g}, {high:g}] is a range from low to high; give [{high:g}, {low:g}]")


def _not_zero(name: str, vector: list[float] | None) -> None:
    if vector is not None and np.linalg.norm(vector) < 1.0 / MAX_DIRECTION:
        raise ValueError(f"{name} must be non-zero (norm at least {1.0 / MAX_DIRECTION:g})")


class RotationSpec(Strict):
    """One of: axis + angle_deg, quat_wxyz, rpy_deg (roll, pitch, yaw about fixed x, y, z). Angles within
    +-360 deg; axis and quaternion entries within +-1e6, of norm at least 1e-6 (any norm: they are normalized)."""

    axis: Annotated[list[Direction], Field(min_length=3, max_length=3)] | None = None
    angle_deg: Angle | None = None
    quat_wxyz: Annotated[list[Direction], Field(min_length=4, max_length=4)] | None = None
    rpy_deg: Annotated[list[Angle], Field(min_length=3, max_length=3)] | None = None

    @model_validator(mode="after")
    def _one_form(self) -> "RotationSpec":
        forms = [self.axis is not None or self.angle_deg is not None, self.quat_wxyz is not None, self.rpy_deg is not None]
        if sum(forms) > 1:
            raise ValueError("give exactly one of axis + angle_deg, quat_wxyz, rpy_deg")
        if forms[0] and (self.axis is None or self.angle_deg is None):
            raise ValueError("axis and angle_deg go together")
        _not_zero("axis", self.axis)
        _not_zero("quat_wxyz", self.quat_wxyz)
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
    """The target frame in the camera frame: position (m, each entry within +-1000) and rotation."""

    position: Annotated[list[Position], Field(min_length=3, max_length=3)]
    rotation: RotationSpec = RotationSpec()

    def pose(self) -> Pose:
        return Pose(self.rotation.matrix(), self.position)


class RandomPoseSpec(Strict):
    """Random poses, drawn until every feature is visible ``margin_px`` inside the image (with
    ``sensing.mode: rendered``, the whole printed tag that carries it as well: the detector reads no cut tag).

    The target sits at ``distance`` (m) along a ray within ``lateral_fraction`` of
    the image half-size, tilted by up to ``tilt_deg`` and rotated about the
    optical axis by ``roll_deg`` (a range). The rays spread alike to both sides of the optical axis, as far as
    the nearer image edge (:meth:`vsim.camera.Camera.half_fov`): under a principal point far off the image's centre
    they cover a band about it, not the whole image.
    """

    distance: Annotated[list[Distance], Field(min_length=2, max_length=2)] = [0.6, 1.4]
    lateral_fraction: float = Field(0.5, ge=0.0, le=1.0)
    tilt_deg: float = Field(30.0, ge=0.0, lt=90.0)
    roll_deg: Annotated[list[Angle], Field(min_length=2, max_length=2)] = [-180.0, 180.0]
    margin_px: float = Field(20.0, ge=0.0, le=4096.0)

    @model_validator(mode="after")
    def _ranges_in_order(self) -> "RandomPoseSpec":
        for name in ("distance", "roll_deg"):
            ordered_range(name, getattr(self, name))
        return self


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


# Target sizes (m) lie in [MIN_SIZE_M, MAX_SIZE_M].
class MarkedSphereSpec(Strict):
    """Paper 001's sphere: ``radius`` rho (m), its mark at -rho e3 and the arrow along e2 printed on it, reaching
    ``arrow_angle_deg`` about its centre (:class:`vsim.targets.MarkedSphere`)."""

    type: Literal["marked_sphere"]
    radius: Size = 0.1
    arrow_angle_deg: float = Field(34.4, gt=0, lt=90)  # the arrow reaches tan(angle) rho along the tangent at b


class PolyhedronFaceSpec(Strict):
    """Paper 000's face: ``num_points`` features on a circle of radius ``feature_radius`` (m) in the face z = 0 of a
    box ``2 half_x`` by ``2 half_y`` (m), ``depth`` (m) deep behind it (:class:`vsim.targets.PolyhedronFace`);
    every feature and the card of its printed tag lie on the face."""

    type: Literal["polyhedron_face"]
    feature_radius: Size = 0.1
    num_points: int = Field(4, ge=4, le=8)
    half_x: Size = 0.12
    half_y: Size = 0.12
    depth: Size = 0.1

    @model_validator(mode="after")
    def _prints_lie_on_the_face(self) -> "PolyhedronFaceSpec":
        """Every feature inside the face (2 half_x by 2 half_y), and every card that carries a tag on it."""
        face = self._face(self.feature_radius)
        half = np.array([self.half_x, self.half_y])
        features = np.abs(face.points[:, :2]).max(axis=0)
        if (features >= half).any():
            limit = math.floor(float(np.min(half / features * self.feature_radius)) * 1e4) / 1e4  # to 0.1 mm, down
            raise ValueError(
                f"feature_radius: {self.feature_radius:g} m puts features beyond the face's edges (half_x {self.half_x:g} m, "
                f"half_y {self.half_y:g} m); accepted: below {limit:g} m for this face, or a larger half_x, half_y"
            )
        cards = _card_reach(face)
        if (cards > half + 1e-12).any():
            fits, over = 0.0, self.feature_radius  # the largest radius whose cards lie on the face, by bisection
            for _ in range(40):
                middle = 0.5 * (fits + over)
                fits, over = (middle, over) if (_card_reach(self._face(middle)) <= half + 1e-12).all() else (fits, middle)
            limit = math.floor(fits * 1e4) / 1e4
            raise ValueError(
                f"feature_radius: {self.feature_radius:g} m puts the tags' cards beyond the face's edges (they reach "
                f"{cards[0]:.4g} m, {cards[1]:.4g} m from its centre; half_x {self.half_x:g} m, half_y {self.half_y:g} m); "
                f"accepted: {limit:g} m or less for this face, or a larger half_x, half_y"
            )
        return self

    def _face(self, feature_radius: float) -> PolyhedronFace:
        """This face with features on a circle of radius ``feature_radius``."""
        return PolyhedronFace(feature_radius, self.num_points, self.half_x, self.half_y, self.depth)


def _card_reach(face: PolyhedronFace) -> np.ndarray:
    """How far (x, y) the cards of a face's printed tags reach from its centre."""
    return np.abs(np.concatenate([sheet.plate_vertices()[:4, :2] for sheet in face.sheets])).max(axis=0)


class TruncatedPyramidSpec(Strict):
    """Paper 002's frustum: its 8 vertices (+-a1, +-b1, 0) on the upper face and (+-a2, +-b2, c) on the larger one
    behind it (m; :class:`vsim.targets.TruncatedPyramid`)."""

    type: Literal["truncated_pyramid"]
    a1: Size = 0.12
    b1: Size = 0.12
    a2: Size = 0.14
    b2: Size = 0.14
    c: Size = 0.04

    @model_validator(mode="after")
    def _upper_face_is_the_smaller(self) -> "TruncatedPyramidSpec":
        for upper, lower in (("a1", "a2"), ("b1", "b2")):
            if not getattr(self, upper) < getattr(self, lower):
                raise ValueError(
                    f"{upper}: {getattr(self, upper):g} m must be below {lower}, {getattr(self, lower):g} m (the upper "
                    f"face, at z = 0, is the frustum's smaller one)"
                )
        return self


class PointCloudSpec(Strict):
    """Paper 001 eq. (43)'s six points, ``scale`` (m) times [[0, 0, -dx, -dx, dx, dx], [-1/2, 1/2, -1, 1, 1, -1],
    [-dz, -dz, 0, 0, 0, 0]]: ``delta_x`` and ``delta_z`` are ratios (no unit; :class:`vsim.targets.PointCloud`)."""

    type: Literal["point_cloud"]
    delta_x: float = Field(0.5, ge=0, le=MAX_SIZE_M)
    delta_z: float = Field(0.5, ge=0, le=MAX_SIZE_M)
    scale: Size = 0.1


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
    """Image size (px) and one of: focal_mm + pixel_mm, fx + fy (px), fovy_deg (none: fovy_deg 45). ``principal``
    (or cx and cy, not both forms; px) defaults to (width / 2, height / 2), OpenCV's habit, half a pixel right of
    and below the image's centre ((width - 1) / 2, (height - 1) / 2 with pixel centres at whole numbers), and must
    lie inside the image; the focal lengths in pixels they give must lie in [1, 1e6]."""

    width: int = Field(640, ge=2, le=4096)  # 2 at least: the default principal point (w / 2) inside the image
    height: int = Field(480, ge=2, le=4096)
    focal_mm: float | None = Field(None, gt=0, le=1e4)
    pixel_mm: Annotated[list[Annotated[float, Field(gt=0, le=1e3)]], Field(min_length=2, max_length=2)] | None = None
    fx: float | None = Field(None, ge=1.0, le=MAX_FOCAL_PX)
    fy: float | None = Field(None, ge=1.0, le=MAX_FOCAL_PX)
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
        if self.pixel_mm is not None and not forms[0]:
            raise ValueError("pixel_mm goes with focal_mm (the focal length in mm); without it, give fx + fy or fovy_deg alone")
        if (self.cx is None) != (self.cy is None):
            raise ValueError("cx and cy go together (or give principal: [cx, cy])")
        if self.cx is not None and self.principal is not None:
            raise ValueError("give the principal point once: principal: [cx, cy], or cx and cy")
        camera = self.camera()
        for name, value, size in (("cx", camera.cx, self.width), ("cy", camera.cy, self.height)):
            if not -0.5 < value < size - 0.5:  # pixel centres at 0 .. size - 1: the image's edges half a pixel beyond
                raise ValueError(f"principal point {name} = {value:g} px is not inside the image (its edges at -0.5 and "
                                 f"{size - 0.5:g} px); accepted: more than -0.5 and less than {size - 0.5:g}")
        focal = min(camera.fx, camera.fy), max(camera.fx, camera.fy)
        if focal[0] < 1.0 or focal[1] > MAX_FOCAL_PX:
            given = ["focal_mm / pixel_mm", "fx, fy", "fovy_deg"][forms.index(True)] if any(forms) else "fovy_deg"
            raise ValueError(
                f"{given} gives focal lengths of {focal[0]:.3g} to {focal[1]:.3g} px; accepted: 1 to {MAX_FOCAL_PX:g} px"
            )
        return self

    def camera(self) -> Camera:
        principal = tuple(self.principal) if self.principal is not None else None
        if self.cx is not None and self.cy is not None:
            principal = (self.cx, self.cy)
        if self.focal_mm is not None:
            return Camera.from_focal_mm(self.width, self.height, self.focal_mm, tuple(self.pixel_mm), principal)
        if self.fx is not None:
            cx, cy = principal if principal is not None else (self.width / 2, self.height / 2)
            return Camera(self.width, self.height, self.fx, self.fy, float(cx), float(cy))
        fovy = np.deg2rad(self.fovy_deg if self.fovy_deg is not None else 45.0)
        return Camera.from_fovy(self.width, self.height, fovy, principal)


class EstimateSpec(Strict):
    """The controller's view of the world: relative errors of its intrinsics (-1 to 10) and target size (0.01 to 100).

    ``focal_error`` scales both focal lengths fx, fy by (1 + e); ``principal_error`` scales cx, cy (their distances
    from the image's corner: 0.1 moves the principal point of a 640x480 image by 32 px and 24 px). Only the
    controller's model of the camera changes (its normalized features, its PnP); the sensor's lens undistortion
    uses the true K and coefficients (a lens calibrated exactly)."""

    focal_error: float = Field(0.0, gt=-1.0, le=10.0)
    principal_error: float = Field(0.0, gt=-1.0, le=10.0)
    rho_scale: float = Field(1.0, ge=0.01, le=100.0)


class SensingSpec(Strict):
    """``analytic`` (exact projection) or ``rendered`` (MuJoCo image + OpenCV detection).

    ``rate_hz`` null means a new frame at every control step (a frame is held until the next is due);
    ``latency_frames`` delivers each frame that many camera frames late (at ``rate_hz``, not control steps; the
    first frame stands in until the delay has filled); ``noise_px`` is the standard deviation (px) of Gaussian
    noise on each coordinate of the measured pixels and tag corners (either mode); ``provide_pose`` hands
    pose-based controllers the true pose (the papers' ideal sensor). The rendered camera's own effects
    (vsim.sensing.effects): ``exposure`` (gain) and ``gamma``, ``image_noise`` (grey levels per pixel), motion
    blur over ``exposure_time_s`` (at most a frame: 1 / ``rate_hz``, or the control period; ``blur_samples``
    renders), radial ``distortion`` [k1, k2] (undone on the measured points) and ``shadows``.
    """

    mode: Literal["analytic", "rendered"] = "analytic"
    rate_hz: float | None = Field(None, gt=0, le=1e6)
    noise_px: float = Field(0.0, ge=0, le=1e4)
    latency_frames: int = Field(0, ge=0, le=1000)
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
        changed = self.image_effects()
        if changed and self.mode != "rendered":
            raise ValueError(f"{changed[0]} acts on the rendered image; set sensing.mode: rendered to use it")
        if any(abs(k) > 1.0 for k in self.distortion):
            raise ValueError("distortion: [k1, k2] each in [-1, 1]")
        if "blur_samples" in changed and self.exposure_time_s == 0.0:
            raise ValueError("blur_samples: needs sensing.exposure_time_s above 0 (its renders are spread over the exposure)")
        return self

    @property
    def noisy(self) -> bool:
        """Whether its measurements draw random numbers: pixel noise, or image noise on the rendered image."""
        return self.noise_px > 0 or self.image_noise > 0

    def image_effects(self) -> list[str]:
        """The image effects this sensing sets: the fields of IMAGE_EFFECTS off their defaults, in that order."""
        return [name for name in IMAGE_EFFECTS if getattr(self, name) != SensingSpec.model_fields[name].default]


#: The sensing fields that act on the rendered image only.
IMAGE_EFFECTS = ("exposure", "gamma", "image_noise", "exposure_time_s", "blur_samples", "distortion", "shadows")


class DynamicsSpec(Strict):
    """``second_order`` (damped rigid body) or ``kinematic`` (exact twist following).

    Mass 1e-6 to 1e6 kg, principal inertias 1e-9 to 1e6 kg m^2 (each at most the sum of the other two,
    as MuJoCo requires), damping up to 1e6, at most 10,000 physics steps per control period. The velocity
    loop pushes with mass x velocity_loop_gain (inertia x gain) per unit of twist error: a command that asks
    MuJoCo for more than 1e10 (1e6 kg at gain 1e6 and 0.01 m/s) ends the run as invalid_command.
    """

    mode: Literal["second_order", "kinematic"] = "second_order"
    mass: float = Field(1.0, ge=1e-6, le=1e6)
    inertia: Annotated[list[Annotated[float, Field(ge=1e-9, le=1e6)]], Field(min_length=3, max_length=3)] = [0.01, 0.01, 0.01]
    linear_damping: float = Field(2.0, ge=0, le=1e6)
    angular_damping: float = Field(0.02, ge=0, le=1e6)
    dt: float = Field(0.001, gt=0, le=0.1)
    control_period_steps: int = Field(10, ge=1, le=10_000)
    velocity_loop_gain: float = Field(20.0, gt=0, le=1e6)

    @field_validator("inertia")
    @classmethod
    def _rigid_body_inertia(cls, inertia: list[float]) -> list[float]:
        rigid_inertia(inertia)  # ValueError where they are not a rigid body's (beyond rounding)
        return inertia


MAX_GAIN = 1e9


def _gain(value):
    """Gains are numbers (finite, within +-MAX_GAIN) or words. A YAML boolean is the word ``true`` or ``false`` (an
    IBVS ``depth: true`` is the word; pydantic would pass True as 1.0), so that the controller, which knows its
    gains, takes the word or names what it accepts; words that read as numbers (YAML 1.1 takes ``1e6`` or
    ``inf`` for text) are numbers to the controllers. The controller checks each gain's own range."""
    if isinstance(value, bool):
        return str(value).lower()
    if not isinstance(value, (int, float, str)):
        raise ValueError(f"must be a number or a word, got {json.dumps(value, default=str)}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        return value
    if not abs(number) <= MAX_GAIN:
        raise ValueError(f"must be a finite number within +-{MAX_GAIN:g}, got {value}")
    return value


class ControllerSpec(Strict):
    """The law (``type``), its ``gains``, and ``max_speed`` (m/s, default none): a twist command whose
    |v| + rho |w| (rho: the radius of the target's features about its origin) exceeds it is scaled down to it,
    its direction kept (``Command.speed_limited``); wrench commands are not limited."""

    type: str
    gains: dict[str, Annotated[float | str, BeforeValidator(_gain)]] = {}
    max_speed: float | None = Field(None, gt=0, le=MAX_GAIN)


class SuccessSpec(Strict):
    """Converged when both errors stay under tolerance for ``hold_s`` seconds."""

    position_tol: float = Field(0.01, gt=0, le=MAX_DISTANCE_M)
    rotation_tol_deg: float = Field(1.0, gt=0, le=180.0)
    hold_s: float = Field(0.5, ge=0, le=3600.0)


class TerminationSpec(Strict):
    """What ends a run before ``duration_s`` (:func:`vsim.run.termination.check_termination`): with
    ``stop_on_feature_loss``, a feature that is not truly visible (outside the image, behind the camera or hidden
    by the target itself: the true view, whatever the sensor made of it) ends it as ``features_lost``; with
    ``stop_on_convergence``, the pose errors held inside ``success``'s tolerances for ``success.hold_s`` end it as
    ``converged`` (without it the run goes on to ``duration_s``, and its metrics still say whether it converged);
    the target farther than ``max_distance`` (m) from the camera ends it as ``too_far``."""

    stop_on_feature_loss: bool = True
    stop_on_convergence: bool = True
    max_distance: float = Field(20.0, gt=0, le=MAX_DISTANCE_M)


def plain_name(name: str) -> str:
    """``name`` if it is one line of text without '$' (a scenario's or a study's name), else ValueError saying why."""
    if "$" in name:
        raise ValueError("'$' would be read by the plots as mathtext; use a name without '$'")
    if any(ord(char) < 32 or ord(char) == 127 for char in name):
        raise ValueError("control characters (a newline, a tab, ...) are not accepted; use one line of text")
    return name


def control_step_count(duration_s: float, dt: float, control_period_steps: int) -> int:
    """Control steps of a run: t = 0, one period, ... up to the first at or after duration_s (a period that does not
    divide duration_s ends the run up to one period past it)."""
    period = control_period_steps * dt
    return int(math.ceil(duration_s / period - 1e-9)) + 1


class Scenario(Strict):
    """``name``: at most 100 characters, no control characters and no '$' (the plots would read it as mathtext);
    ``seed``: 0 to 2^63 - 1."""

    name: str = Field("scenario", min_length=1, max_length=100)
    description: str = ""
    seed: int = Field(0, ge=0, le=MAX_SEED)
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

    @field_validator("name")
    @classmethod
    def _plain_name(cls, name: str) -> str:
        return plain_name(name)

    def sensor_camera(self) -> Camera:
        """The camera the sensor has: the scenario's intrinsics and, for the rendered sensor, the lens of
        ``sensing.distortion``, which decides what is in view (the truth's visibility, the start checks, the random
        poses' margins, features_lost and the FOV metrics: :class:`vsim.camera.Camera`)."""
        camera = self.camera.camera()
        if self.sensing.mode == "rendered" and any(self.sensing.distortion):
            camera = replace(camera, lens=(float(self.sensing.distortion[0]), float(self.sensing.distortion[1])))
        return camera

    @model_validator(mode="after")
    def _sensing_fits_the_loop_and_the_lens(self) -> "Scenario":
        control_hz = 1.0 / (self.dynamics.dt * self.dynamics.control_period_steps)
        rate = self.sensing.rate_hz
        if rate is not None and rate > control_hz * (1.0 + 1e-9):
            raise ValueError(
                f"sensing.rate_hz: {rate:g} Hz is above the control rate, {control_hz:g} Hz (a frame is taken at most once "
                f"a control step); accepted: up to {control_hz:g}, or null for a frame every step"
            )
        frame_s = 1.0 / (control_hz if rate is None else rate)
        if self.sensing.exposure_time_s > frame_s * (1.0 + 1e-9):
            raise ValueError(
                f"sensing.exposure_time_s: {self.sensing.exposure_time_s:g} s is longer than a frame ({frame_s:g} s: "
                f"{'the control period' if rate is None else '1 / sensing.rate_hz'}): a camera exposes a frame within "
                f"its frame interval; accepted: 0 to {frame_s:g}"
            )
        k1, k2 = self.sensing.distortion
        camera = self.camera.camera()
        corner_radius = float(np.linalg.norm(camera.pixel_to_normalized(camera.image_corners), axis=-1).max())
        widest = widest_distorted_radius(k1, k2)
        if widest < corner_radius:
            raise ValueError(
                f"sensing.distortion: [{k1:g}, {k2:g}] folds the image: the lens's radial map turns back at a normalised "
                f"radius of {widest:.3g}, inside the image's corners ({corner_radius:.3g}); accepted: coefficients whose "
                "map keeps growing over the image (a weaker k1 < 0, or a k2 > 0)"
            )
        return self

    @model_validator(mode="after")
    def _poses_within_reach(self) -> "Scenario":
        """A start or goal farther than termination.max_distance would end the run as too_far at once."""
        limit = self.termination.max_distance
        for which in ("initial", "goal"):
            state = getattr(self, which)
            if state.target_in_camera is not None:
                distance = float(np.linalg.norm(state.target_in_camera.position))
                field = f"{which}.target_in_camera.position"
            else:
                distance, field = state.random.distance[1], f"{which}.random.distance"
            if distance > limit:
                raise ValueError(
                    f"{field}: the target {distance:g} m away is beyond termination.max_distance ({limit:g} m), where a "
                    "run stops as too_far; bring it nearer or raise termination.max_distance"
                )
        return self

    @model_validator(mode="after")
    def _bounded_run(self) -> "Scenario":
        dyn = self.dynamics
        steps = self.duration_s / dyn.dt  # a float: no overflow for any dt > 0
        if steps > MAX_PHYSICS_STEPS or (
            control_step_count(self.duration_s, dyn.dt, dyn.control_period_steps) * dyn.control_period_steps > MAX_PHYSICS_STEPS
        ):
            raise ValueError(
                f"dynamics.dt: a run of duration_s {self.duration_s:g} s at dt {dyn.dt:g} s takes {steps:.3g} physics steps; "
                f"at most {MAX_PHYSICS_STEPS:,} are accepted (raise dynamics.dt or lower duration_s)"
            )
        if self.sensing.mode == "rendered":
            controls = control_step_count(self.duration_s, dyn.dt, dyn.control_period_steps)
            rate = self.sensing.rate_hz
            frames = controls if rate is None else min(controls, math.floor(self.duration_s * rate) + 1)
            renders = frames * (self.sensing.blur_samples if self.sensing.exposure_time_s > 0 else 1)
            pixels = renders * self.camera.width * self.camera.height
            if pixels > MAX_RENDERED_PIXELS:
                raise ValueError(
                    f"sensing: a rendered run of duration_s {self.duration_s:g} s renders {renders:,} images of "
                    f"{self.camera.width} x {self.camera.height} px ({frames:,} frames"
                    f"{f' x blur_samples {self.sensing.blur_samples}' if renders > frames else ''}): {pixels:.3g} pixels; "
                    f"at most {MAX_RENDERED_PIXELS:.0e} are accepted (lower duration_s, sensing.rate_hz, "
                    "sensing.blur_samples or the image's size)"
                )
        return self


def validation_error_parts(error: ValidationError, deepest: bool = False) -> tuple[dict, list, str]:
    """(the error entry, its field path without pydantic's names of union members, its message without pydantic's
    'Value error, ') of a validation error's first entry, or (``deepest``) of the one read furthest: the one
    message every schema's one-line error starts from (scenarios, study files, samplers' and referees' params). Of
    the deepest, an unknown field comes first: a misspelt field is also a missing one."""
    entries = error.errors()
    first = max(entries, key=lambda entry: (len(entry["loc"]), entry["type"] == "extra_forbidden")) if deepest else entries[0]
    return first, [part for part in first["loc"] if not union_member(part)], first["msg"].removeprefix("Value error, ")


def _format_error(error: ValidationError) -> str:
    first, loc, message = validation_error_parts(error)
    path, message = named_field_path(first["loc"], [part for part in loc if part not in _TARGET_SPECS], message)
    if first["type"] == "extra_forbidden":
        parent = tuple(first["loc"][:-1])
        message = "unknown field"
        accepted = _accepted_fields(parent)
        if accepted:
            message += f"; accepted: {', '.join(accepted)}"
    if first["type"] == "model_type":  # "a valid dictionary or instance of ControllerSpec": the class is ours
        accepted = _accepted_fields(tuple(first["loc"]))
        message = "expected a mapping of fields" + (f" ({', '.join(accepted)})" if accepted else "")
    if first["type"] == "union_tag_invalid":
        message = "unknown target type; accepted: marked_sphere, polyhedron_face, truncated_pyramid, point_cloud"
    if first["type"] == "string_type":  # YAML read the text as a number, a boolean, a date, null, ...
        message = (f"expected text; YAML read the value as {_yaml_kind(first['input'])}: put the text in quotes "
                   f"(\"...\" in a file, {path or 'FIELD'}='\"...\"' with --set)")
    return f"{path}: {message}" if path else message


def _yaml_kind(value) -> str:
    """What YAML made of a value, in words (for a field that wanted text)."""
    if isinstance(value, bool):
        return "a boolean (yes, no, on, off, true and false are)"
    if isinstance(value, (int, float)):
        return "a number"
    if value is None:
        return "null (an empty value, ~ and null are)"
    kinds = {"date": "a date", "datetime": "a date and time", "list": "a list", "dict": "a mapping"}
    return kinds.get(type(value).__name__, type(value).__name__)


def named_field_path(loc, path: list, message: str, root: type[BaseModel] | None = None) -> tuple[str, str]:
    """(the field path as text, the message): a model's own check that names its field at the start of its message
    (``distance: [2, 1] is a range ...``) has that field joined to ``path``. ``loc``: the error's raw location in
    ``root`` (default the Scenario)."""
    text = ".".join(str(part) for part in path)
    named = re.match(r"([a-z_][a-z0-9_]*)(\.\d+)?: ", message)
    if named and named.group(1) in _accepted_fields(tuple(loc), root or Scenario):
        return ".".join(filter(None, [text, named.group(0)[:-2]])), message[named.end():]
    return text, message


def union_member(part) -> bool:
    """pydantic's name of a union's member in an error's path (``float``, ``str``, ``list[any]``, a private model's
    class name such as ``_BaseEntry``), not a field's or a gain's (``K`` is nf_sphere's), nor an unknown key such
    as ``position[0]``."""
    return isinstance(part, str) and (
        part in ("float", "int", "str", "bool", "none") or _TYPE_NAME.match(part) is not None or part.startswith("_")
    )


_TYPE_NAME = re.compile(r"(list|tuple|dict|set|frozenset|union|nullable|function-[a-z]+|constrained-[a-z]+)\[")


def _accepted_fields(parent_loc: tuple, root: type[BaseModel] | None = None) -> list[str]:
    model: Any = root or Scenario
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


def _parse_override_value(item: str, text: str) -> Any:
    """A ``--set`` value parsed as YAML (with the scenario files' checks); text that is not YAML stays text, unless
    it opens a YAML list or mapping ([ or {): then it was meant as one, and is refused."""
    try:
        return parse_yaml(text)
    except YamlInputError as error:
        raise ScenarioError(f"--set {item}: {error.problem}") from None
    except yaml.YAMLError as error:
        if text.lstrip()[:1] in ("[", "{"):
            problem = getattr(error, "problem", None) or "not valid YAML"
            raise ScenarioError(f"--set {item}: the value is not a valid YAML list or mapping ({problem})") from None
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
        node[parts[-1]] = _parse_override_value(item, value)
    return data


def load_scenario_data(path: str | Path, studies: bool = True) -> dict:
    """The raw mapping of a scenario file (or, ``studies``, a study file): ``path``, or the bundled one of that name
    where no such file exists (``vsim run quickstart``); checked as :func:`read_scenario_text` and
    :func:`parse_yaml` say."""
    path = scenario_file(Path(path))
    try:
        data = parse_yaml(read_scenario_text(path, studies))
    except YamlInputError as error:
        raise ScenarioError(f"scenario: {path} line {error.line}: {error.problem}") from None
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        raise ScenarioError(f"scenario: {path} is not valid YAML{where}") from None
    if not isinstance(data, dict):
        raise ScenarioError(f"scenario: {path} must hold a mapping of fields at the top level")
    return data


def scenario_file(path: Path) -> Path:
    """``path`` where something is there (a file, or anything :func:`read_scenario_text` refuses) but a directory
    with a bundled scenario's name (``--plots quickstart`` made one: no scenario is a directory), else the bundled
    scenario of that name, else ``path`` (which then reads as not found)."""
    try:
        kind = stat.S_IFMT(path.lstat().st_mode)
    except OSError:
        return bundled_scenario(path) or path
    return (bundled_scenario(path) or path) if kind == stat.S_IFDIR else path


#: The largest scenario file read (scenario files are a few kB).
MAX_SCENARIO_BYTES = 1 << 20
FILE_KINDS = {
    stat.S_IFDIR: "a directory", stat.S_IFIFO: "a FIFO", stat.S_IFSOCK: "a socket", stat.S_IFCHR: "a character device",
    stat.S_IFBLK: "a block device",
}


def _closest_bundled(path: Path, studies: bool) -> str:
    """'did you mean NAME? ' for the bundled scenario (with ``studies``, or study) whose name is closest to ``path``'s
    (a scenario's own ``name:`` field, paper000-fig2a-nf, is its file's path with dashes: paper000/fig2a_nf), else
    '' (also for a path into a folder of the user's own, my/quickstart.yaml)."""
    import difflib

    root = scenarios_dir()
    found = [found.relative_to(root) for found in bundled_scenarios()]
    folders = {"scenarios", *(part for name in found for part in name.parts[:-1])}
    if path.is_absolute() or not set(path.parts[:-1]) <= folders:
        return ""
    names = [name.with_suffix("").as_posix() for name in found if studies or name.parts[0] != "studies"]
    flat = {re.sub(r"[/_-]", "-", name): name for name in names}
    typed = re.sub(r"[/_-]", "-", path.as_posix().removeprefix("scenarios/").removesuffix(SCENARIO_SUFFIX))
    close = difflib.get_close_matches(typed, list(flat), n=1, cutoff=0.75)
    return f"did you mean {flat[close[0]]}? " if close else ""


def read_scenario_text(path: Path, studies: bool = True) -> str:
    """The text of a scenario file; ScenarioError unless it is a readable regular file of UTF-8 text of at most
    MAX_SCENARIO_BYTES (one not found: the closest bundled name, a study's only with ``studies``). Opened without
    blocking, so a FIFO is refused, never waited on."""
    try:
        descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except FileNotFoundError:
        hint = _closest_bundled(path, studies)
        raise ScenarioError(f"scenario: file not found: {path} ({hint}vsim list shows the bundled scenarios)") from None
    except PermissionError:
        raise ScenarioError(f"scenario: {path}: permission denied; the file must be readable by you") from None
    except OSError as error:
        raise ScenarioError(f"scenario: {path}: cannot be opened ({error.strerror}); give a scenario YAML file") from None
    kind = stat.S_IFMT(os.fstat(descriptor).st_mode)
    if kind != stat.S_IFREG:
        os.close(descriptor)
        raise ScenarioError(f"scenario: {path} is {FILE_KINDS.get(kind, 'not a regular file')}; give a scenario YAML file")
    with os.fdopen(descriptor, "rb") as stream:
        try:
            content = stream.read(MAX_SCENARIO_BYTES + 1)
        except OSError as error:
            raise ScenarioError(f"scenario: {path}: cannot be read ({error.strerror})") from None
    if len(content) > MAX_SCENARIO_BYTES:
        raise ScenarioError(f"scenario: {path} is larger than {MAX_SCENARIO_BYTES} bytes; a scenario file is a few kB of YAML")
    try:
        return content.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        raise ScenarioError(f"scenario: {path} is not UTF-8 text (byte {error.start}); save it as UTF-8") from None


#: YAML nesting accepted: the schema's deepest field (initial.target_in_camera.rotation.axis[i]) is 6 levels down.
MAX_YAML_DEPTH = 16


class YamlInputError(yaml.YAMLError):
    """YAML that parses but that a scenario refuses: a duplicate key, nesting deeper than MAX_YAML_DEPTH."""

    def __init__(self, problem: str, mark):
        super().__init__(problem)
        self.problem = problem
        self.line = mark.line + 1


class _ScenarioLoader(yaml.SafeLoader):
    """PyYAML's safe loader that refuses duplicate keys (it would keep the last silently) and nesting deeper
    than MAX_YAML_DEPTH (it would recurse until Python's limit)."""

    def __init__(self, stream):
        super().__init__(stream)
        self.depth = 0

    def compose_node(self, parent, index):
        self.depth += 1
        try:
            if self.depth > MAX_YAML_DEPTH:
                raise YamlInputError(
                    f"nested deeper than {MAX_YAML_DEPTH} levels; a scenario's deepest field is 6 levels down",
                    self.peek_event().start_mark,
                )
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            first_line: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    seen = first_line.get(key)
                except TypeError:  # an unhashable key: SafeConstructor's own error names it
                    continue
                if seen is not None:
                    raise YamlInputError(f"duplicate key '{key}' (first on line {seen}); give each field once", key_node.start_mark)
                first_line[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)


#: Numbers as YAML 1.2's core schema reads them, in files and in --set: integers in decimal (0640 is 640), 0o
#: octal or 0x hexadecimal; floats with an optional exponent (1e-3, 2.5E6), .inf and .nan. PyYAML's YAML 1.1
#: read 0640 as octal (416), 1:30 as base 60 (90), 1_000 as 1000, and 1e-3 as a string.
_INT, _FLOAT = "tag:yaml.org,2002:int", "tag:yaml.org,2002:float"
_ScenarioLoader.yaml_implicit_resolvers = {
    first: [(tag, pattern) for tag, pattern in resolvers if tag not in (_INT, _FLOAT)]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_ScenarioLoader.add_implicit_resolver(_INT, re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$"), list("-+0123456789"))
_ScenarioLoader.add_implicit_resolver(
    _FLOAT,
    re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"),
    list("-+0123456789."),
)


def _core_int(loader: _ScenarioLoader, node) -> int:
    """A YAML 1.2 core-schema integer: decimal, 0o octal or 0x hexadecimal."""
    text = loader.construct_scalar(node)
    base = {"0o": 8, "0x": 16}.get(text[:2], 10)
    return int(text[2:] if base != 10 else text, base)


_ScenarioLoader.add_constructor(_INT, _core_int)


def parse_yaml(text: str) -> Any:
    """YAML text as Python data, with :class:`_ScenarioLoader`'s checks (YamlInputError, else yaml.YAMLError)."""
    loader = _ScenarioLoader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def load_scenario(path: str | Path, overrides: list[str] | None = None) -> Scenario:
    data = load_scenario_data(path, studies=False)
    if is_study_file(data):
        found = next(name for name in STUDY_ONLY_FIELDS if name in data)
        raise ScenarioError(f"scenario: {path} is a study file (it has {found}{'' if 'target' in data else ' and no target'}), "
                            "not a scenario; run it with vsim sweep")
    return parse_scenario(apply_overrides(data, list(overrides or [])))


#: Fields only a study file has: a file without a target that holds one is a study file (its missing ``bases``,
#: say misspelt ``base``, then reads as the study's own error).
STUDY_ONLY_FIELDS = ("bases", "parts", "base", "grid", "trials", "batch_size", "sampler", "referee", "report")


def is_study_file(data) -> bool:
    """A study file holds ``bases`` or ``parts`` (or, without a target, another field only studies have); a scenario
    file holds a target and a controller."""
    if not isinstance(data, dict):
        return False
    return "bases" in data or "parts" in data or ("target" not in data and any(name in data for name in STUDY_ONLY_FIELDS))


class _ScenarioDumper(yaml.SafeDumper):
    """YAML written as :class:`_ScenarioLoader` reads it back: a string its numbers' resolvers would read as a
    number (0o17, 1e3) is quoted."""


_ScenarioDumper.yaml_implicit_resolvers = {first: list(resolvers) for first, resolvers in _ScenarioLoader.yaml_implicit_resolvers.items()}


def dump_scenario(scenario: Scenario) -> str:
    """The scenario as YAML text that :func:`parse_yaml` reads back as the same scenario."""
    return yaml.dump(scenario.model_dump(mode="json", exclude_none=True), Dumper=_ScenarioDumper, sort_keys=False)
