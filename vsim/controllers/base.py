"""The controller interface, the registry that finds controllers by name, and what controllers share.

A controller is built from the goal measurement of each of N worlds (one row per world), the
controller's own parameter estimates and its gains. Each :meth:`Controller.step` takes the
current measurement of some of the worlds (``measurement.worlds`` says which) and their camera
bodies' own twists (proprioception, (n, 6)) and returns a :class:`Command` for them: body twists
(first-order laws) or body wrenches (second-order laws), in the camera frame (x right, y down,
z forward), ordered linear part first: ``(v, w)`` or ``(force, torque)``. Laws are written over
the rows; a row where a law cannot act (no pose, outside its domain) gets a zero command and
``valid`` False, a mask, not a branch.
"""
from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar, Literal, NamedTuple

import numpy as np

from vsim.camera import Camera
from vsim.math.se3 import Pose
from vsim.measurement import Measurement
from vsim.targets import Target
from vsim.vision.pnp import measured_pose

CommandKind = Literal["twist", "wrench"]
LAWS = ("kinematic", "damped")
POINT_TARGETS = ("polyhedron_face", "truncated_pyramid", "point_cloud")


@dataclass(frozen=True)
class Estimate:
    """The controller's view of the world: its camera intrinsics and target model."""

    camera: Camera
    target: Target


def twist_speed(twist: np.ndarray, rho: float) -> np.ndarray:
    """|v| + rho |w| of twists (..., 6) (m/s): a bound on how fast the twist moves a point rho from the origin
    of its frame (rho: the radius of the target's features about its origin)."""
    twist = np.asarray(twist, dtype=float)
    return np.linalg.norm(twist[..., :3], axis=-1) + rho * np.linalg.norm(twist[..., 3:], axis=-1)


class Command(NamedTuple):
    """The commands of n rows: ``value`` (n, 6) twist (v, w) or wrench (force, torque), camera frame; zero
    where ``valid`` (n,) is False; ``info``: the controller's internals for logs and plots, (n,) floats."""

    kind: CommandKind
    value: np.ndarray
    valid: np.ndarray
    info: dict

    @classmethod
    def of(cls, kind: CommandKind, value: np.ndarray, valid: np.ndarray, **info) -> "Command":
        """A command whose invalid rows are zeroed."""
        valid = np.asarray(valid, dtype=bool)
        value = np.where(valid[:, None], value, 0.0)
        return cls(kind, value, valid, {key: np.asarray(v, dtype=float) for key, v in info.items()})

    def speed_limited(self, max_speed: float | None, rho: float) -> "Command":
        """A twist command with each row whose speed |v| + rho |w| (:func:`twist_speed`) exceeds ``max_speed``
        scaled down to it, its direction kept: for a kinematic law a reparametrization of its flow's time, so
        that an explicit step stays short where a gradient is steep. Adds ``info`` ``command_speed`` (the law's
        own |v| + rho |w|) and ``speed_limited`` (1 where scaled). A wrench command, or ``max_speed`` None: the
        command as it is (the scenario's ``controller.max_speed``)."""
        if max_speed is None or self.kind != "twist":
            return self
        speed = twist_speed(self.value, rho)
        limited = speed > max_speed
        scale = np.where(limited, max_speed / np.maximum(speed, max_speed), 1.0)
        info = {**self.info, "command_speed": speed, "speed_limited": limited.astype(float)}
        return self._replace(value=self.value * scale[:, None], info=info)


class ControllerError(ValueError):
    """A controller cannot be built or run with what it was given."""


class Controller(ABC):
    """Base class. Subclasses set ``name``, ``targets``, ``default_gains`` and ``output``.

    ``goal`` has one row per world; per-world data (goal poses, adaptive estimates) are arrays
    indexed by ``measurement.worlds`` in :meth:`step`.
    """

    name: ClassVar[str]
    description: ClassVar[str]
    targets: ClassVar[tuple[str, ...]]  # target types this controller fits
    default_gains: ClassVar[dict[str, float | str]]
    output: CommandKind = "twist"

    def __init_subclass__(cls, **kwargs):
        """A subclass's ``step`` (its own, or a mixin's before the base's) checks its arguments before its law runs
        (:func:`_checked_step`)."""
        super().__init_subclass__(**kwargs)
        step = cls.step
        if not getattr(step, "__isabstractmethod__", False) and not getattr(step, "checks_arguments", False):
            cls.step = _checked_step(step)

    def __init__(self, goal: Measurement, estimate: Estimate, gains: dict | None = None):
        if estimate.target.kind not in self.targets:
            raise ControllerError(
                f"controller '{self.name}' does not fit target '{estimate.target.kind}'; "
                f"it accepts: {', '.join(self.targets)}"
            )
        self.goal = goal
        self.estimate = estimate
        self.gains = self._merge_gains(gains or {})
        self.num_worlds = len(goal)

    @classmethod
    def _merge_gains(cls, gains: dict) -> dict:
        unknown = sorted(set(gains) - set(cls.default_gains))
        if unknown:
            raise ControllerError(
                f"controller.gains.{unknown[0]}: unknown gain for '{cls.name}'; "
                f"accepted: {', '.join(sorted(cls.default_gains)) or 'none'}"
            )
        merged = dict(cls.default_gains)
        for key, value in gains.items():
            merged[key] = str(value) if isinstance(cls.default_gains[key], str) else _number(key, value)
        return merged

    def choice(self, key: str, options: tuple[str, ...]) -> str:
        """The string gain ``key`` if it is one of ``options``, else a ControllerError."""
        value = self.gains[key]
        if value not in options:
            raise ControllerError(
                f"controller.gains.{key}: unknown value '{value}' for '{self.name}'; accepted: {', '.join(options)}"
            )
        return value

    def positive(self, *keys: str, allow_zero: bool = False) -> None:
        """A ControllerError naming the first of the gains ``keys`` that is not > 0 (>= 0 with ``allow_zero``)."""
        for key in keys:
            value = self.gains[key]
            if not (value >= 0.0 if allow_zero else value > 0.0):
                raise ControllerError(f"controller.gains.{key}: must be {'>=' if allow_zero else '>'} 0, got {value}")

    def check_camera(self, camera: Camera) -> None:
        """A ControllerError where the gains do not suit the true ``camera`` (the camera the sensor has, which the
        controller's estimate may get wrong); none by default. The runner and the envs' policies call it."""

    def twist_damping(self, linear: str = "b", angular: str = "b_angular") -> np.ndarray:
        """Diagonal (6,) of B in a damped law's ``- B xi``: gain ``linear`` on v, ``angular`` on w (each >= 0)."""
        self.positive(linear, angular, allow_zero=True)
        return np.repeat([float(self.gains[linear]), float(self.gains[angular])], 3)

    def goal_pose(self) -> Pose:
        """The goal poses (N,): the goal measurement's, else PnP on it (vsim.vision.pnp.measured_pose); ControllerError
        if any is missing."""
        poses, known = measured_pose(self.goal, self.estimate.camera, self.estimate.target)
        if not known.all():
            raise ControllerError(
                f"controller '{self.name}': the goal pose cannot be reconstructed "
                "(fewer than 4 goal features or tag corners seen, and no pose in the goal measurement)"
            )
        return poses

    def require_all_visible_goal(self) -> None:
        """ControllerError naming the features the sensor missed in the first goal view that misses any."""
        unseen = ~self.goal.visible
        if unseen.any():
            row = int(np.argmax(unseen.any(axis=-1)))
            labels = ", ".join(label for label, missed in zip(self.estimate.target.labels, unseen[row]) if missed)
            raise ControllerError(
                f"goal: controller '{self.name}' needs every feature seen in the goal view; the sensor misses "
                f"{labels} there (world {int(self.goal.worlds[row])}): choose a goal where it sees them all"
            )

    def reset(self, worlds: np.ndarray | None = None) -> None:
        """Forget internal state (adaptive estimates, stage) of ``worlds`` (all by default) before a new run."""

    @abstractmethod
    def step(self, measurement: Measurement, camera_twist: np.ndarray) -> Command:
        """One control update of the measured rows from their measurement and the bodies' own twists (n, 6)."""


def _checked_step(step):
    """``step`` behind a check of its arguments: ValueError unless the twists are one row (6,) per measured row and
    the measured worlds are the controller's (numpy would broadcast a (1, 6) twist over every row, silently)."""

    @functools.wraps(step)
    def checked(self, measurement: Measurement, camera_twist: np.ndarray) -> Command:
        twist = np.asarray(camera_twist, dtype=float)
        if twist.shape != (len(measurement), 6):
            raise ValueError(
                f"{self.name}.step: camera_twist: expected shape ({len(measurement)}, 6), a twist per measured row; "
                f"got {twist.shape}"
            )
        worlds = np.asarray(measurement.worlds)
        if len(worlds) and not (worlds.min() >= 0 and worlds.max() < self.num_worlds):
            raise ValueError(
                f"{self.name}.step: measurement.worlds: expected world indices from 0 to {self.num_worlds - 1} (the goal's "
                f"rows); got {worlds.min()} to {worlds.max()}"
            )
        return step(self, measurement, twist)

    checked.checks_arguments = True
    return checked


def _number(key: str, value) -> float:
    """A numeric gain as a float; ControllerError naming the gain for anything else (a bool included)."""
    try:
        if isinstance(value, bool):
            raise TypeError
        return float(value)
    except (TypeError, ValueError):
        raise ControllerError(f"controller.gains.{key}: must be a number, got {value!r}") from None


_REGISTRY: dict[str, type[Controller]] = {}


def register(cls: type[Controller]) -> type[Controller]:
    """Class decorator: make a controller findable by ``cls.name``; ControllerError where another class (not this
    one, nor the same class of a module imported again) has the name."""
    known = _REGISTRY.get(cls.name)
    if known is not None and (known.__module__, known.__qualname__) != (cls.__module__, cls.__qualname__):
        raise ControllerError(
            f"register: controller name '{cls.name}' is {known.__module__}.{known.__qualname__}'s; give "
            f"{cls.__module__}.{cls.__qualname__} a name of its own"
        )
    _REGISTRY[cls.name] = cls
    return cls


def resolved_gains(spec) -> dict:
    """The gains a controller of ``spec`` (a scenario's ``controller``: type and gains) runs with: its defaults, with
    the given ones in their place (ControllerError naming an unknown gain)."""
    return controller_class(spec.type)._merge_gains(dict(spec.gains))


def controller_class(name: str) -> type[Controller]:
    _load_builtin()
    if name not in _REGISTRY:
        raise ControllerError(
            f"controller.type: unknown controller '{name}'; accepted: {', '.join(sorted(_REGISTRY))}"
        )
    return _REGISTRY[name]


def available_controllers() -> dict[str, type[Controller]]:
    _load_builtin()
    return dict(sorted(_REGISTRY.items()))


def _load_builtin() -> None:
    import vsim.controllers  # noqa: F401  (importing the package registers the built-ins)
