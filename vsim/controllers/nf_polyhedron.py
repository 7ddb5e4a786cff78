"""Paper 000's navigation-function controller for coplanar features on a polyhedron face.

The pose (the sensor's, else PnP with the controller's camera and target model)
is mapped through the chart q = h^-1(H) of :mod:`vsim.math.face_chart`; the NF
phi_bar = phi o b2 o b1 (eq. 7) is built around each world's goal pose, and the laws are:

* ``law='kinematic'``: eq. (8), qdot = -k D_q(phi_bar o h), sent as the camera body
  twist xi = M(q) qdot.
* ``law='damped'``: Appendix A's u = -(k/2) D_x phi - b xdot, written u = -k D_q phi_bar - D qdot
  (vsim's k is the paper's k/2) with the damping matrix
  D = M^T B M, B = diag(b I3, b_angular I3); as a camera body wrench (equal power,
  F . xi = u . qdot) this is F = M^-T u = -k M^-T D_q phi_bar - B xi, where qdot =
  M^-1 xi comes from the camera twist handed to :meth:`step`. Damping the twist
  rather than qdot with b I lets b_angular match the camera's small rotational
  inertia; D is positive definite, so phi_bar plus the kinetic energy still decreases.

With vsim's default camera body (m = 1 kg, J = 0.01 kg m^2) the period the damped defaults
allow depends on the goal (the spectral radius of the loop linearised there, the wrench held
one period: ``vsim.study.face.held_wrench_radius``): 5 ms keeps every one of paper 000's 200
study goals stable, at 10 ms 18 of them are unstable (the nearest: pair 149, 0.43 m, radius
1.16) and at 20 ms 119, where fig2a's goal 0.61 m away stays stable up to 20 ms (0.992). The kinematic
law held between camera frames has the same limit: at a 0.7 m goal its linearisation
d(xi)/d(displacement) has eigenvalues down to -16.5 k (1/s, a tilt mode), so a frame
held for T is stable only for 16.5 k T < 2: k < 1.2 at 10 frames/s (k 2 is not).

A row whose pose lies outside the chart's visible set V' (after estimation errors or too
long a kinematic step) gets a zero command, ``valid`` False and ``info['in_domain']`` 0 (the
runner ends such a run as 'left_safe_set'). A row without a pose (no tag found, too few
features for PnP) gets a zero command, ``valid`` False and ``in_domain`` NaN: the law cannot
act on that frame, but nothing says the camera left V', so the run goes on, as IBVS and PBVS
runs do, and the next frame with a pose acts again. A damped row where M(q) is numerically
singular (M^-T does not exist) is invalid with ``in_domain`` 1.
Info per row: ``in_domain``, ``facing`` (T . r3 > 0; NaN without a pose), ``phi``
(phi_bar) and ``theta_error`` (the model point's angle q6 - q6*), both NaN where not valid.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from vsim.controllers.base import LAWS, Command, Controller, ControllerError, Estimate, register
from vsim.math.face_chart import ROTATION_REFERENCES, FaceChart, FaceNavigationFunction
from vsim.measurement import Measurement
from vsim.vision.pnp import measured_pose


def face_chart(controller: Controller) -> FaceChart:
    """The chart for the controller's camera estimate and its target model's disk (Proposition 1's radius: the
    model's print_radius, which holds its printed tags too, so that V' keeps them in the image), from the gains
    ``rotation_reference`` and ``apex_margin`` (varrho = apex_margin times the least safe offset)."""
    gains = controller.gains
    reference = controller.choice("rotation_reference", ROTATION_REFERENCES)
    controller.positive("apex_margin")
    estimate = controller.estimate
    chart = FaceChart.for_camera(estimate.camera, estimate.target.print_radius, rotation_reference=reference)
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
    }

    def __init__(self, goal: Measurement, estimate: Estimate, gains: dict | None = None):
        super().__init__(goal, estimate, gains)
        self.law = self.choice("law", LAWS)
        self.output = "wrench" if self.law == "damped" else "twist"
        self.positive("k")
        self.chart = face_chart(self)
        self.goal_in_camera = self.goal_pose()
        try:
            self.nf = FaceNavigationFunction(self.chart, self.goal_in_camera)
        except ValueError as error:
            raise ControllerError(f"controller '{self.name}': {error}") from error
        self.damping = self.twist_damping()

    def step(self, measurement: Measurement, camera_twist: np.ndarray) -> Command:
        worlds = measurement.worlds
        pose, known = measured_pose(measurement, self.estimate.camera, self.estimate.target)
        pose = pose.where(known, self.goal_in_camera[worlds])
        q = self.chart.to_coords(pose)  # h^-1(H)
        in_domain = self.chart.in_domain(q)  # the goal's q, inside, where the pose is unknown
        acting = known & in_domain
        q = np.where(acting[:, None], q, self.nf.goal_coords[worlds])  # M(q) only inside the box
        phi, gradient, model_point = self.nf.evaluate(q, worlds)
        k = self.gains["k"]
        if self.law == "damped":  # Appendix A: F = -k M^-T D_q phi_bar - B xi
            value = self.nf.damped_wrench(q, camera_twist, k, self.damping, worlds, gradient)
            valid = acting & np.all(np.isfinite(value), axis=-1)
        else:  # eq. (8): xi = M(q) (-k D_q phi_bar)
            value = self.nf.descent_twist(q, k, worlds, gradient)
            valid = acting
        return Command.of(
            self.output, value, valid,
            in_domain=np.where(known, in_domain, np.nan),
            facing=np.where(known, self.chart.facing(pose), np.nan),
            phi=np.where(valid, phi, np.nan),
            theta_error=np.where(valid, model_point[:, 5], np.nan),
        )
