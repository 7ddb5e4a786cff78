"""Paper 000's navigation-function controller for coplanar features on a polyhedron face.

The pose (the sensor's, else PnP with the controller's camera and target model)
is mapped through the chart q = h^-1(H) of :mod:`vsim.math.face_chart`; the NF
phi_bar = phi o b2 o b1 (eq. 7) is built around the goal pose, and the laws are:

* ``law='kinematic'``: eq. (8), qdot = -k D_q(phi_bar o h), sent as the camera body
  twist xi = M(q) qdot.
* ``law='damped'``: Appendix A's u = -k D_q phi_bar - D qdot with the damping matrix
  D = M^T B M, B = diag(b I3, b_angular I3); as a camera body wrench (equal power,
  F . xi = u . qdot) this is F = M^-T u = -k M^-T D_q phi_bar - B xi, where qdot =
  M^-1 xi comes from the camera twist handed to :meth:`step`. Damping the twist
  rather than qdot with b I lets b_angular match the camera's small rotational
  inertia; D is positive definite, so phi_bar plus the kinetic energy still decreases.

With vsim's default camera body (m = 1 kg, J = 0.01 kg m^2) the damped defaults need
a control period of 10 ms or less: held for 20 ms, the wrench destabilises the fast
modes in which camera rotation moves q2, q3 (about 70 and 110 rad/s). The kinematic
law held between camera frames has the same limit: at a 0.7 m goal its linearisation
d(xi)/d(displacement) has eigenvalues down to -16.5 k (1/s, a tilt mode), so a frame
held for T is stable only for 16.5 k T < 2: k < 1.2 at 10 frames/s (k 2 is not).

Poses outside the chart's visible set V' (after estimation errors or too long a
kinematic step) give a zero command with ``info['valid'] = 0``.

The step's chart, NF and law are compiled (vsim/controllers/_face_kernels.py), from the
readable reference :mod:`vsim.math.face_chart`, which the tests compare them with.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from vsim.controllers import _face_kernels as kernels
from vsim.controllers.base import Command, Controller, ControllerError, Estimate, register
from vsim.controllers.ibvs import LAWS, gain_choice, goal_pose, invalid_command, twist_damping
from vsim.math.face_chart import ROTATION_REFERENCES, FaceChart, FaceNavigationFunction
from vsim.measurement import Measurement
from vsim.vision.pnp import measured_pose


def face_chart(controller: str, estimate: Estimate, gains: dict) -> FaceChart:
    """The chart for the controller's camera estimate and the target model's feature disk."""
    reference = gain_choice(controller, gains, "rotation_reference", ROTATION_REFERENCES)
    if gains["apex_margin"] <= 0.0 or gains["q1_scale"] <= 0.0:
        raise ControllerError(f"controller '{controller}': apex_margin and q1_scale must be positive")
    chart = FaceChart.for_camera(
        estimate.camera, estimate.target.rho, rotation_reference=reference, q1_scale=gains["q1_scale"]
    )
    return replace(chart, apex_offset=gains["apex_margin"] * chart.min_apex_offset)


@register
class NavigationFunctionPolyhedron(Controller):
    name = "nf_polyhedron"
    description = "paper 000: navigation function on the visible set V' ~ D^5 x S^1 of a face, eq. (8)"
    targets = ("polyhedron_face",)
    default_gains = {
        "k": 1.0,
        "b": 2.0,
        "b_angular": 0.6,
        "law": "kinematic",
        "rotation_reference": "line_of_sight",
        "apex_margin": 1.0,
        "q1_scale": 1.0,
    }

    def __init__(self, goal: Measurement, estimate: Estimate, gains: dict | None = None):
        super().__init__(goal, estimate, gains)
        self.law = gain_choice(self.name, self.gains, "law", LAWS)
        self.output = "wrench" if self.law == "damped" else "twist"
        self.chart = face_chart(self.name, estimate, self.gains)
        self.model_points = estimate.target.points
        try:
            self.nf = FaceNavigationFunction(self.chart, goal_pose(self.name, goal, estimate))
        except ValueError as error:
            raise ControllerError(f"controller '{self.name}': {error}") from error
        self.damping = twist_damping(self.gains).astype(float)
        self._chart = kernels.chart_parameters(self.chart)

    def step(self, measurement: Measurement, camera_twist: np.ndarray) -> Command:
        pose = measured_pose(measurement, self.estimate.camera, self.model_points)
        if pose is None:
            return invalid_command(self.output, in_domain=0.0)
        status, value, phi, theta_error, facing = kernels.face_nf_law(  # eq. (8) or Appendix A
            pose.R, pose.d, self._chart, self.nf.goal_model, float(self.gains["k"]), self.law == "damped",
            self.damping, np.asarray(camera_twist, dtype=float),
        )
        if status != kernels.SOLVED:
            return invalid_command(self.output, in_domain=float(status == kernels.SINGULAR), facing=facing)
        info = {"valid": 1.0, "in_domain": 1.0, "facing": float(facing), "phi": phi, "theta_error": theta_error}
        return Command(self.output, value, info)
