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

Where y comes from:

* ``marked_sphere``: ``measurement.sphere`` (the analytic sensor fills it from the
  exact camera map c(H); a rendered pipeline from an outline fit);
* ``point_cloud``, ``measurement: approximation``: eqs. (38)-(41) from the rays
  of the feature pixels (mark = feature 0, arrow = feature 1, all features needed);
* ``point_cloud``, ``measurement: pnp``: the pose H of the cloud (the sensor's
  ``target_in_camera`` when it gives one, else PnP with the controller's camera
  and model) and then the exact c(H) of the cloud's bounding sphere of radius rho.

rho is the estimate ``estimate.target.rho``. Outside the safe set (26) the NF is
undefined: the controller returns a zero command with info['valid'] = 0.

The per-step arithmetic is compiled (vsim/controllers/_sphere_kernels.py); its readable
reference, which the tests compare it with, is vsim/math/sphere_map.py and vsim/math/navigation.py.
"""
from __future__ import annotations

import numpy as np

from vsim.controllers import _sphere_kernels as kernels
from vsim.controllers.base import Command, Controller, ControllerError, Estimate, register
from vsim.math.sphere_map import SafeSet, SphereImage, model_map
from vsim.measurement import Measurement

_LAWS = ("kinematic", "damped")
_MEASUREMENTS = ("approximation", "pnp")


@register
class NFSphere(Controller):
    name = "nf_sphere"
    description = (
        "navigation function on the image space of a marked sphere, kinematic or damped "
        "(Cowan & Chang 2005)"
    )
    targets = ("marked_sphere", "point_cloud")
    output = "twist"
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

    def __init__(self, goal: Measurement, estimate: Estimate, gains: dict | None = None):
        super().__init__(goal, estimate, gains)
        g = self.gains
        _check_choice("law", g["law"], _LAWS)
        _check_choice("measurement", g["measurement"], _MEASUREMENTS)
        for key in ("K", "kappa_v", "kappa_alpha", "kappa_zeta", "kappa_u"):
            if not g[key] > 0.0:
                raise ControllerError(f"controller.gains.{key}: must be > 0, got {g[key]}")
        for key in ("B", "B_angular"):
            if not g[key] >= 0.0:
                raise ControllerError(f"controller.gains.{key}: must be >= 0, got {g[key]}")
        try:
            self.safe = SafeSet(g["theta"], g["lambda_min"], g["lambda_max"], g["epsilon"])
        except ValueError as error:
            raise ControllerError(f"controller.gains: {error}") from error
        self.output = "wrench" if g["law"] == "damped" else "twist"
        self.rho = float(estimate.target.rho)
        self.kappa = tuple(float(g[key]) for key in ("kappa_v", "kappa_alpha", "kappa_zeta", "kappa_u"))
        self.damping = np.array([g["B"]] * 3 + [g["B_angular"]] * 3, dtype=float)
        self._safe = tuple(float(v) for v in (g["theta"], g["lambda_min"], g["lambda_max"], g["epsilon"]))
        camera = estimate.camera
        self._intrinsics = tuple(float(v) for v in (camera.fx, camera.fy, camera.cx, camera.cy, camera.skew))
        self._pose_estimator = None
        self.goal_image = self._goal_image(goal)
        self.goal_z = model_map(*self.goal_image, self.safe)

    def _goal_image(self, goal: Measurement) -> SphereImage:
        image = self.image(goal)
        if image is None:
            raise ControllerError(
                "controller 'nf_sphere': the goal measurement gives no sphere image y "
                "(features missing or pose not reconstructable)"
            )
        z = model_map(*image, self.safe)
        inside = z[0] ** 2 + z[1] ** 2 < 1.0 and abs(z[3]) < 1.0 and z[4] ** 2 + z[5] ** 2 < 1.0
        if not (self.safe.contains(*image) and inside):
            raise ControllerError(
                f"controller 'nf_sphere': the goal lies outside the safe set (26) "
                f"(lambda = {image[1]:.3f}, s.e3 = {image[2][2]:.3f}); adjust "
                f"theta, lambda_min, lambda_max, epsilon"
            )
        return image

    def image(self, measurement: Measurement) -> SphereImage | None:
        """The sphere image y = (Q, lambda, s) this controller reads off a measurement."""
        if self.estimate.target.kind == "marked_sphere":
            sphere = measurement.sphere
            if sphere is None:
                return None
            Q = np.asarray(sphere.Q, dtype=float)
            return Q, float(sphere.radius), np.asarray(sphere.centre, dtype=float)
        if self.gains["measurement"] == "pnp":
            return self._bounding_sphere_image(measurement)
        if not measurement.all_visible:
            return None
        pixels = np.asarray(measurement.pixels, dtype=float)
        return kernels.sphere_image_from_rays(pixels, self._intrinsics, 0, 1)  # eqs. (38)-(41)

    def _bounding_sphere_image(self, measurement: Measurement) -> SphereImage | None:
        """c(H) of the bounding sphere (radius rho, mark -rho e3, arrow e2) at the cloud's pose."""
        pose = measurement.target_in_camera
        if pose is None:
            pose = self._estimate_pose(measurement)
        if pose is None:
            return None
        visible, Q, radius, centre = kernels.sphere_image_from_pose(pose.R, pose.d, self.rho)
        return (Q, radius, centre) if visible else None

    def _estimate_pose(self, measurement: Measurement):
        if self._pose_estimator is None:
            try:
                from vsim.vision.pnp import estimate_pose
            except ImportError as error:
                raise ControllerError(
                    "controller.gains.measurement: 'pnp' needs vsim.vision.pnp.estimate_pose "
                    "(or a sensor that provides target_in_camera)"
                ) from error
            self._pose_estimator = estimate_pose
        return self._pose_estimator(
            measurement.pixels, measurement.visible, self.estimate.target.points, self.estimate.camera
        )

    def step(self, measurement: Measurement, camera_twist: np.ndarray) -> Command:
        image = self.image(measurement)
        if image is None:
            return self._invalid()
        Q, radius, centre = image
        status, value, phi, parts = kernels.sphere_law(
            Q, radius, centre, self.rho, self._safe, self.goal_z, self.kappa, float(self.gains["K"]),
            self.output == "wrench", self.damping, np.asarray(camera_twist, dtype=float),
        )
        if status == kernels.OUTSIDE_SAFE_SET:
            return self._invalid()
        if status == kernels.SINGULAR:
            return self._invalid(in_safe_set=1.0)
        phi_v, phi_alpha, phi_zeta, phi_u = parts.tolist()
        info = {
            "valid": 1.0,
            "in_safe_set": 1.0,
            "phi": phi,
            "phi_v": phi_v,
            "phi_alpha": phi_alpha,
            "phi_zeta": phi_zeta,
            "phi_u": phi_u,
        }
        return Command(self.output, value, info)

    def _invalid(self, in_safe_set: float = 0.0) -> Command:
        return Command(self.output, np.zeros(6), {"valid": 0.0, "in_safe_set": in_safe_set})


def _check_choice(key: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ControllerError(
            f"controller.gains.{key}: unknown value '{value}'; accepted: {', '.join(choices)}"
        )
