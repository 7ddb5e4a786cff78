"""Paper 002's two-stage visual servo (Cunha, Silvestre, Hespanha, Aguiar 2011), eqs. (15)-(17).

From the 8 image points of the truncated pyramid the controller reconstructs,
with its own (possibly wrong) intrinsics, the rotation ``R_e = R R*^T`` and the
depth ratio ``alpha = z/z*`` of the upper face's homography, and the image ``y``
of the face's centroid (vsim.vision.homography). Stage 1 drives ``alpha y`` to
``y*`` while turning the camera toward the target; once ``|alpha y - y*| < gamma``
stage 2 converges in position and attitude, with ``M`` from eq. (24) making the
rotation axis tend to ``y*``, and adapts the depth estimate ``z^*`` by (17b).

The law is kinematic: it returns the camera body twist ``(v, w)`` (the paper's
velocities are the camera's own, ``dH/dt = -xi^ H``, no sign change). Between
frames the measurement is held: a step with the same ``measurement.time`` as the
previous one returns the same command; ``dt`` for (17b) is the time between frames.

The law uses only y, y*, R_e and alpha. The controller's target model
(``estimate.target.points``, both faces) serves only to pick the right one of the
homography's two decompositions (vision.homography, step 2 of the rule); a
uniformly scaled model gives the same choices.

Gains: k1..k4, kz (eqs. 15-17), lambda1 > lambda2 > lambda3 > 0 (M, eq. 24),
gamma (switching threshold, see DEFAULT_GAMMA), z_star_initial (z^*(t0)),
decomposition_margin_px (RMS reprojection gap that makes the model test decisive).
``info``: valid, stage (1 or 2), image_error |alpha y - y*|, z_star_estimate,
alpha, rotation_error (angle of the reconstructed R_e, rad), rotation_lyapunov
tr(I - R_e), decomposition_rule (RULE_CODES), model_gap_px; NaN where invalid.
"""
from __future__ import annotations

import math

import numpy as np

from vsim.controllers.base import Command, Controller, ControllerError, Estimate, register
from vsim.math.two_stage import TwoStageGains, TwoStageLaw, paper_sec4_poses, rotation_lyapunov
from vsim.measurement import Measurement
from vsim.vision.homography import HomographyReconstructor

RULE_CODES = {"unique": 0.0, "model": 1.0, "continuity": 2.0, "first": 3.0}
INFO_KEYS = (
    "valid",
    "stage",
    "image_error",
    "z_star_estimate",
    "alpha",
    "rotation_error",
    "rotation_lyapunov",
    "decomposition_rule",
    "model_gap_px",
)

#: Switching threshold on |alpha y - y*| = |p_e| / z* (the paper gives none). At the goal,
#: with 3 px noise, f = 8 mm and 0.011 x 0.01 mm pixels, the reconstructed value has median
#: 0.011, 95% quantile 0.033, 99.9% quantile 0.054 (exact or 25% wrong K): gamma = 0.1 is
#: about twice the 99.9% quantile, so stage 1 hands over once |p_e| < ~0.1 z*.
DEFAULT_GAMMA = 0.1

__all__ = ["DEFAULT_GAMMA", "INFO_KEYS", "RULE_CODES", "TwoStageHomography", "paper_sec4_poses"]


@register
class TwoStageHomography(Controller):
    name = "two_stage_homography"
    description = (
        "paper 002: two-stage kinematic law (15)-(17), M from (24), on the homography "
        "reconstruction (R_e, alpha) of the truncated pyramid's upper face, adaptive z*"
    )
    targets = ("truncated_pyramid",)
    output = "twist"
    default_gains = {
        "k1": 0.5,
        "k2": 1.0,
        "k3": 0.1,
        "k4": 0.1,
        "kz": 1.0,
        "lambda1": 0.8,
        "lambda2": 0.78,
        "lambda3": 0.75,
        "gamma": DEFAULT_GAMMA,
        "z_star_initial": 1.5,
        "decomposition_margin_px": 0.5,
    }

    def __init__(self, goal: Measurement, estimate: Estimate, gains: dict | None = None):
        super().__init__(goal, estimate, gains)
        g = self.gains
        self._check_gains(g)
        pixels = np.asarray(goal.pixels, dtype=float)
        if pixels.shape != (8, 2) or not np.all(np.isfinite(pixels[:4])):
            raise ControllerError(
                f"controller '{self.name}': the goal measurement must show the 4 upper-face "
                "points of the truncated pyramid (pixels of shape (8, 2))"
            )
        try:
            self.reconstructor = HomographyReconstructor(
                estimate.camera, pixels, estimate.target.points, margin_px=g["decomposition_margin_px"]
            )
        except ValueError as error:
            raise ControllerError(f"controller '{self.name}': {error}") from error
        self.law = TwoStageLaw(
            self.reconstructor.desired_centroid,
            TwoStageGains(g["k1"], g["k2"], g["k3"], g["k4"], g["kz"], g["gamma"]),
            (g["lambda1"], g["lambda2"], g["lambda3"]),
            g["z_star_initial"],
        )
        self.reset()

    @staticmethod
    def _check_gains(g: dict) -> None:
        for name in ("k1", "k2", "k3", "k4", "kz", "gamma", "z_star_initial"):
            if not g[name] > 0.0:
                raise ControllerError(f"controller.gains.{name}: must be positive, got {g[name]}")
        if g["decomposition_margin_px"] < 0.0:
            raise ControllerError("controller.gains.decomposition_margin_px: must not be negative")
        if not g["lambda1"] > g["lambda2"] > g["lambda3"] > 0.0:
            raise ControllerError(
                "controller.gains.lambda1: M (24) needs lambda1 > lambda2 > lambda3 > 0, got "
                f"{g['lambda1']}, {g['lambda2']}, {g['lambda3']}"
            )

    def reset(self) -> None:
        self.law.reset()
        self.reconstructor.reset()
        self._last_time: float | None = None
        self._last_command: Command | None = None

    def step(self, measurement: Measurement, camera_twist: np.ndarray) -> Command:
        time = float(measurement.time)
        if self._last_command is not None and time == self._last_time:
            return self._last_command
        dt = 0.0 if self._last_time is None else max(time - self._last_time, 0.0)
        self._last_time = time
        reconstruction = self.reconstructor.reconstruct(measurement.pixels)
        if reconstruction is None:
            self.law.idle(dt)
            command = Command("twist", np.zeros(6), self._info_invalid())
        else:
            out = self.law.update(reconstruction.alpha_centroid, reconstruction.rotation, dt)
            command = Command("twist", out.twist, self._info(out, reconstruction))
        self._last_command = command
        return command

    def _info_invalid(self) -> dict:
        info = dict.fromkeys(INFO_KEYS, math.nan)
        info.update(valid=0.0, stage=float(self.law.stage), z_star_estimate=float(self.law.z_star_estimate))
        return info

    def _info(self, out, reconstruction) -> dict:
        residuals = reconstruction.residuals
        lyapunov = rotation_lyapunov(reconstruction.rotation)  # tr(I - R_e) = 2 (1 - cos theta)
        return {
            "valid": 1.0,
            "stage": float(out.stage),
            "image_error": out.image_error,
            "z_star_estimate": out.z_star_estimate,
            "alpha": reconstruction.alpha,
            "rotation_error": math.acos(max(-1.0, min(1.0, 1.0 - 0.5 * lyapunov))),
            "rotation_lyapunov": lyapunov,
            "decomposition_rule": RULE_CODES[reconstruction.rule],
            "model_gap_px": float(abs(residuals[0] - residuals[1])) if len(residuals) == 2 else 0.0,
        }
