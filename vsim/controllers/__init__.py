"""Built-in controllers; importing this package registers them by name."""
from vsim.controllers import ibvs  # noqa: F401
from vsim.controllers import image_potential  # noqa: F401
from vsim.controllers import nf_polyhedron  # noqa: F401
from vsim.controllers import nf_sphere  # noqa: F401
from vsim.controllers import pbvs  # noqa: F401
from vsim.controllers import two_stage_homography  # noqa: F401
from vsim.controllers.base import Command, Controller, ControllerError, Estimate, available_controllers

__all__ = ["Command", "Controller", "ControllerError", "Estimate", "available_controllers"]
