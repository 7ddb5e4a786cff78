"""The controller interface and the registry that finds controllers by name.

A controller is built from the goal measurement, the controller's own parameter
estimates and its gains. Each :meth:`Controller.step` takes the current
measurement and the camera body's own twist (proprioception) and returns a
:class:`Command`: a body twist (first-order laws) or a body wrench
(second-order laws), both in the camera frame (x right, y down, z forward),
ordered linear part first: ``(v, w)`` or ``(force, torque)``.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np

from vsim.camera import Camera
from vsim.measurement import Measurement
from vsim.targets import Target

CommandKind = Literal["twist", "wrench"]


@dataclass(frozen=True)
class Estimate:
    """The controller's view of the world: its camera intrinsics and target model."""

    camera: Camera
    target: Target


@dataclass(frozen=True)
class Command:
    kind: CommandKind
    value: np.ndarray  # (6,) twist (v, w) or wrench (force, torque), camera frame
    info: dict = field(default_factory=dict)  # controller internals for logs and plots


class ControllerError(ValueError):
    """A controller cannot be built or run with what it was given."""


class Controller(ABC):
    """Base class. Subclasses set ``name``, ``targets``, ``default_gains`` and ``output``."""

    name: ClassVar[str]
    description: ClassVar[str]
    targets: ClassVar[tuple[str, ...]]  # target types this controller fits
    default_gains: ClassVar[dict[str, float]]
    output: ClassVar[CommandKind] = "twist"

    def __init__(self, goal: Measurement, estimate: Estimate, gains: dict | None = None):
        if estimate.target.kind not in self.targets:
            raise ControllerError(
                f"controller '{self.name}' does not fit target '{estimate.target.kind}'; "
                f"it accepts: {', '.join(self.targets)}"
            )
        self.goal = goal
        self.estimate = estimate
        self.gains = self._merge_gains(gains or {})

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
            default = cls.default_gains[key]
            if isinstance(default, str):
                merged[key] = str(value)
            else:
                merged[key] = _number(key, value)
        return merged

    def reset(self) -> None:
        """Forget internal state (adaptive estimates, stage) before a new run."""

    @abstractmethod
    def step(self, measurement: Measurement, camera_twist: np.ndarray) -> Command:
        """One control update from the current measurement and the body's own twist."""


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
    """Class decorator: make a controller findable by ``cls.name``."""
    _REGISTRY[cls.name] = cls
    return cls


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


def make_controller(name: str, goal: Measurement, estimate: Estimate, gains: dict | None = None):
    return controller_class(name)(goal, estimate, gains)


def _load_builtin() -> None:
    import vsim.controllers  # noqa: F401  (importing the package registers the built-ins)
