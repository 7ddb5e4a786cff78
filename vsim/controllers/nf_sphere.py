"""Paper 001 (Cowan & Chang): navigation-function servoing in the image space of a marked sphere.

The measurement y = (Q, lambda, s) is mapped to the model space z = f(y) in
Z = B x S^1 x [-1, 1] x B (eqs. 28-29), where the NF phi_tilde of eq. (37) is
built. With J_cam the Jacobian z_dot = J_cam xi_cam for the camera body twist
xi_cam = (v, w) (J = F C of eq. 32, with (omega, v) = -(w, v) from eq. 19):

* ``law: kinematic`` (eq. 42): xi_cam = -K J_cam^-1 grad phi_tilde, so z_dot = -K grad phi_tilde;
* ``law: damped`` (eq. 24 plus damping): wrench = -K J_cam^T grad phi_tilde - B xi_cam,
  B = diag(B, B, B, B_angular, B_angular, B_angular). The energy
  0.5 xi^T M xi + K phi_tilde then never increases, so phi_tilde < 1 holds throughout.
  That argument needs a fresh y at every wrench update: between camera frames the
  potential force is held while the body moves. With the default body (1 kg, 0.01 kg m^2)
  and sphere_roll170_damped.yaml's K 8, B 2, B_angular 1.5, the stiffness at the goal is
  ~1170 N/m laterally and ~260 N m/rad in tilt, and the loop linearised there is unstable
  for a hold of 20 ms or more (spectral radius 1.05 at 20 ms, 19 at 0.1 s). At 10 frames/s
  K 1, B 5, B_angular 1.5 is stable (radius 0.97 per frame), about 8 times slower.

Where y comes from (one row per measured world):

* ``marked_sphere``: ``measurement.sphere`` (the analytic sensor fills it from the
  exact camera map c(H); a rendered pipeline from an outline fit);
* ``point_cloud``, ``measurement: approximation``: eqs. (38)-(41) from the rays
  of the feature pixels (mark = feature 0, arrow = feature 1, all features needed);
* ``point_cloud``, ``measurement: pnp``: the pose H of the cloud (the sensor's
  ``target_in_camera`` when it gives one, else PnP with the controller's camera
  and model) and then the exact c(H) of the cloud's bounding sphere of radius rho. The two sources
  differ where the model's scale is wrong (``estimate.rho_scale``): a given pose is the true H, so
  lambda = rho / |d| carries rho's error, where PnP with the scaled model scales d by the same
  factor and returns the true lambda (the error cancels: the studies' ``cloud_pnp`` rows, which
  give no pose, match the exact sphere's).

rho is the estimate ``estimate.target.rho``. Outside the safe set (26) the NF is
undefined: such a row gets a zero command, ``valid`` False and info ``in_domain`` 0 (the runner ends
its run as ``left_safe_set``, as nf_polyhedron's outside its chart); a row without a measured y gets
``in_domain`` NaN (the law cannot tell), but for ``measurement: pnp`` a known pose whose bounding sphere's
mark is hidden (nu <= 0, eq. 8: no y) is outside V, which holds Y_safe, so 0; a row of the kinematic law
whose J_cam is singular is invalid with ``in_domain`` 1. The phi entries of the info are NaN on the rows that are not valid.
"""
from __future__ import annotations

import math

import numpy as np

from vsim.camera import Camera
from vsim.controllers.base import LAWS, Command, Controller, ControllerError, Estimate, register
from vsim.math.navigation import model_space_nf
from vsim.math.sphere_map import (
    SafeSet,
    approximate_sphere_image,
    camera_map,
    masked_image,
    model_map,
    sphere_jacobian_camera,
)
from vsim.math.linear import least_squares
from vsim.math.sphere_map import SphereImage
from vsim.measurement import Measurement
from vsim.vision.pnp import measured_pose

def read_sphere_image(measurement: Measurement, estimate: Estimate, reading: str) -> tuple[SphereImage, np.ndarray]:
    """The sphere image y (n,) the law reads off a measurement through its ``estimate``, NaN rows where it has none,
    and (n,) where it can tell whether the view is in its domain: where y is measured, and for a point cloud read by
    ``pnp`` wherever the pose is known. The marked sphere's y is the sensor's; a point cloud's is its approximation
    (``reading`` 'approximation', eqs. 38-41) or c(H) of its bounding sphere (radius rho, mark -rho e3, arrow e2) at
    its PnP pose ('pnp'; NaN where the pose is unknown or the mark hidden, eq. 8). The one reading of y: the
    controller's, and the sphere study's sampler's (vsim.study.sphere) for the starts it draws inside Y_safe."""
    if estimate.target.kind == "marked_sphere":
        image = measurement.sphere if measurement.sphere is not None else SphereImage.missing(len(measurement))
        return image, image.measured
    if reading == "pnp":
        pose, known = measured_pose(measurement, estimate.camera, estimate.target)
        return masked_image(camera_map(pose, float(estimate.target.rho)), known), known
    rays = estimate.camera.pixel_to_ray(measurement.pixels)
    image = masked_image(approximate_sphere_image(rays), measurement.all_visible)  # eqs. (38)-(41)
    return image, image.measured


def _interior(z: np.ndarray) -> np.ndarray:
    """(n,) True where z lies in the open interior of Z: |v| < 1, |zeta| < 1, |u| < 1."""
    return (z[:, 0] ** 2 + z[:, 1] ** 2 < 1.0) & (np.abs(z[:, 3]) < 1.0) & (z[:, 4] ** 2 + z[:, 5] ** 2 < 1.0)


@register
class NFSphere(Controller):
    name = "nf_sphere"
    description = (
        "navigation function on the image space of a marked sphere, kinematic or damped "
        "(Cowan & Chang 2005)"
    )
    targets = ("marked_sphere", "point_cloud")
    default_gains = {
        "law": "kinematic",  # 'kinematic' (camera twist, eq. 42) | 'damped' (wrench)
        "measurement": "approximation",  # point_cloud only: 'approximation' (38-41) | 'pnp'
        "K": 1.0,  # NF gain (1/s for the kinematic law, N m per unit of phi for the damped)
        "B": 4.0,  # damped law: linear damping (N s/m)
        "B_angular": 0.2,  # damped law: angular damping (N m s/rad)
        "kappa_v": 1.0,  # eq. (37) gains for v (mark in the disc), alpha, zeta, u
        "kappa_alpha": 1.0,
        "kappa_zeta": 1.0,
        "kappa_u": 1.0,
        "theta": 0.25,  # eq. (26): cone half-angle (rad) for the centre s
        "lambda_min": 0.04,  # eq. (26): smallest projected radius (farthest)
        "lambda_max": 0.27,  # eq. (26): largest projected radius (closest)
        "epsilon": 0.02,  # eq. (26): margin of the mark from the projected outline
    }

    MEASUREMENTS = ("approximation", "pnp")
    KAPPAS = ("kappa_v", "kappa_alpha", "kappa_zeta", "kappa_u")

    def __init__(self, goal: Measurement, estimate: Estimate, gains: dict | None = None):
        super().__init__(goal, estimate, gains)
        self.law = self.choice("law", LAWS)
        self.measurement = self.choice("measurement", self.MEASUREMENTS)
        self.positive("K", *self.KAPPAS)
        g = self.gains
        try:
            self.safe = SafeSet(g["theta"], g["lambda_min"], g["lambda_max"], g["epsilon"])
        except ValueError as error:
            raise ControllerError(f"controller.gains.{error}") from error
        self.output = "wrench" if self.law == "damped" else "twist"
        self.rho = float(estimate.target.rho)
        self.kappa = np.array([g[key] for key in self.KAPPAS])
        self.damping = self.twist_damping("B", "B_angular")
        self.goal_image = self._goal_image()  # y* (N,)
        self.goal_z = model_map(*self.goal_image, self.safe)  # z* = f(y*) (N, 6)

    def check_camera(self, camera: Camera) -> None:
        """Fig. 2: Y_safe keeps the whole sphere in the true field of view, lambda_max <= sin(psi - theta), psi the
        half-angle of the widest cone the camera images (the paper's psi is the true FOV angle; under a lens,
        where the lens forms the rays: :meth:`vsim.camera.Camera.inscribed_half_angle`)."""
        half_angle = camera.inscribed_half_angle()
        widest = self.safe.widest_radius(half_angle)
        if self.safe.lambda_max > widest:
            raise ControllerError(
                f"controller.gains.lambda_max: {self.safe.lambda_max:g} keeps the sphere's image in the camera's field "
                f"of view (half-angle {math.degrees(half_angle):.1f} deg) only up to sin(psi - theta) = {widest:.3f} "
                f"(paper 001 Fig. 2); accepted: lambda_max <= {max(widest, 0.0):.3f}, or a smaller theta"
            )

    def _goal_image(self) -> SphereImage:
        """y* of every world; a ControllerError where one is missing or not inside the safe set."""
        image = self.image(self.goal)
        if not image.measured.all():
            raise ControllerError(
                "controller 'nf_sphere': the goal measurement gives no sphere image y "
                "(features missing or pose not reconstructable)"
            )
        inside = self.safe.contains(*image) & _interior(model_map(*image, self.safe))
        if not inside.all():
            world = int(np.argmin(inside))
            raise ControllerError(
                f"controller 'nf_sphere': the goal lies outside the safe set (26) "
                f"(lambda = {image.radius[world]:.3f}, s.e3 = {image.centre[world, 2]:.3f}); adjust "
                f"theta, lambda_min, lambda_max, epsilon"
            )
        return image

    def image(self, measurement: Measurement) -> SphereImage:
        """The sphere image y = (Q, lambda, s) (n,) this controller reads off a measurement, NaN rows where
        it has none."""
        return self.read(measurement)[0]

    def read(self, measurement: Measurement) -> tuple[SphereImage, np.ndarray]:
        """y (n,) as :meth:`image`, and (n,) where the law can tell whether the view is in its domain
        (:func:`read_sphere_image`)."""
        return read_sphere_image(measurement, self.estimate, self.measurement)

    def step(self, measurement: Measurement, camera_twist: np.ndarray) -> Command:
        worlds = measurement.worlds
        image, told = self.read(measurement)
        in_safe_set = self.safe.contains(*image)
        # The rows outside the safe set are evaluated at their goal's y*, a point of the safe set where every
        # formula is defined; Command.of zeroes their command.
        y = masked_image(image, in_safe_set, fill=self.goal_image.select(worlds))
        z = model_map(*y, self.safe)
        phi, gradient, parts = model_space_nf(z, self.goal_z[worlds], self.kappa)
        jacobian = sphere_jacobian_camera(*y, self.rho, self.safe)
        K = self.gains["K"]
        if self.law == "damped":
            value = -K * np.einsum("nij,ni->nj", jacobian, gradient) - self.damping * camera_twist  # J^T grad, eq. (24)
            valid = in_safe_set
        else:
            descent, solved = least_squares(jacobian, gradient)  # J^-1 grad, eq. (42); J singular: not solved
            value, valid = -K * descent, in_safe_set & solved
        phis = np.where(valid[:, None], np.column_stack([phi, parts]), np.nan)
        info = dict(zip(("phi", "phi_v", "phi_alpha", "phi_zeta", "phi_u"), phis.T))
        in_domain = np.where(told, in_safe_set, np.nan)
        return Command.of(self.output, value, valid, in_domain=in_domain, **info)
