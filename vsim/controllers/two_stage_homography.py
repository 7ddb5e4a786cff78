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
frames the measurement is held: a step whose row has the same ``measurement.time`` as
that world's previous one returns the same command; ``dt`` for (17b) is the time between
frames. A frame without a valid reconstruction idles the law: (17) is finished over dt,
the command is zero and not valid.

Each world (a row of the goal measurement) has its own goal ``y*``, ``M``, stage, ``z^*``
and its rate (vsim.math.two_stage.TwoStageLaw), last frame time and command, and the
decomposition's previous choice (step 3 of vision.homography's rule); :meth:`reset` forgets
those of some worlds.

The law uses only y, y*, R_e and alpha. The controller's target model
(``estimate.target.points``, both faces) serves only to pick the right one of the
homography's two decompositions (vision.homography, step 2 of the rule); a
uniformly scaled model gives the same choices.

Gains: k1..k4, kz (eqs. 15-17), lambda1 > lambda2 > lambda3 > 0 (M, eq. 24),
gamma (switching threshold, see DEFAULT_GAMMA), z_star_initial (z^*(t0)),
decomposition_margin_px (RMS reprojection gap that makes the model test decisive).
``info``: valid, stage (1 or 2), image_error |alpha y - y*|, z_star_estimate,
alpha, rotation_error (angle of the reconstructed R_e, rad), rotation_lyapunov
tr(I - R_e), decomposition_rule (RULE_CODES), model_gap_px; NaN where invalid
(but valid, stage and z_star_estimate).
"""
from __future__ import annotations

import numpy as np

from vsim.controllers.base import Command, Controller, ControllerError, Estimate, register
from vsim.math.se3 import rotation_angle
from vsim.math.two_stage import EigenvalueOrderError, TwoStageGains, TwoStageLaw, paper_sec4_poses, rotation_lyapunov
from vsim.measurement import Measurement
from vsim.vision.homography import RULES, HomographyReconstructor, Reconstruction

RULE_CODES = {rule: float(code) for code, rule in enumerate(RULES)}  # unique 0, model 1, continuity 2, first 3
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
        self.positive("decomposition_margin_px", allow_zero=True)
        pixels = np.asarray(goal.pixels, dtype=float)
        if pixels.shape[1:] != (8, 2) or not np.all(np.isfinite(pixels[:, :4])):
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
        try:  # the law checks its gains (15)-(17) and M's eigenvalues (24)
            self.law = TwoStageLaw(
                self.reconstructor.desired_centroid,
                TwoStageGains(g["k1"], g["k2"], g["k3"], g["k4"], g["kz"], g["gamma"]),
                (g["lambda1"], g["lambda2"], g["lambda3"]),
                g["z_star_initial"],
            )
        except EigenvalueOrderError as error:
            raise ControllerError(f"controller.gains.{self._blamed_eigenvalue()}: {error}") from None
        except ValueError as error:
            raise ControllerError(f"controller.gains.{error}") from None
        count = self.num_worlds
        self.previous_rotation = np.tile(np.eye(3), (count, 1, 1))  # the decomposition's last choice
        self.has_previous = np.zeros(count, dtype=bool)
        self.last_time = np.full(count, np.nan)  # of the last frame; NaN: none since the reset
        self.last_value = np.zeros((count, 6))
        self.last_valid = np.zeros(count, dtype=bool)
        self.last_info = {key: np.full(count, np.nan) for key in INFO_KEYS}
        self.reset()

    def _blamed_eigenvalue(self) -> str:
        """The lambda to name where M's eigenvalues are out of order: of the first pair out of order, the one given
        (not left at its default), the lower where both or neither were; lambda3 where only lambda3 <= 0."""
        g, defaults = self.gains, TwoStageHomography.default_gains
        pairs = (("lambda1", "lambda2"), ("lambda2", "lambda3"))
        upper, lower = next(((a, b) for a, b in pairs if not g[a] > g[b]), ("lambda3", "lambda3"))
        return lower if g[lower] != defaults[lower] or g[upper] == defaults[upper] else upper

    def reset(self, worlds: np.ndarray | None = None) -> None:
        rows = slice(None) if worlds is None else worlds
        self.law.reset(worlds)
        self.has_previous[rows] = False
        self.last_time[rows] = np.nan
        self.last_value[rows] = 0.0
        self.last_valid[rows] = False
        for values in self.last_info.values():
            values[rows] = np.nan

    def step(self, measurement: Measurement, camera_twist: np.ndarray) -> Command:
        worlds = measurement.worlds
        new_frame = ~(measurement.time == self.last_time[worlds])  # held frames keep their command
        if new_frame.any():
            self._update(measurement.select(new_frame))
        return Command(
            "twist", self.last_value[worlds], self.last_valid[worlds],
            {key: values[worlds] for key, values in self.last_info.items()},
        )

    def _update(self, measurement: Measurement) -> None:
        """Run the law on new frames and store each world's command."""
        worlds, time = measurement.worlds, measurement.time
        last = self.last_time[worlds]
        dt = np.where(np.isnan(last), 0.0, np.maximum(time - last, 0.0))
        self.last_time[worlds] = time
        found = self.reconstructor.reconstruct(
            measurement.pixels, worlds, self.previous_rotation[worlds], self.has_previous[worlds]
        )
        valid = found.valid
        self.previous_rotation[worlds[valid]] = found.rotation[valid]
        self.has_previous[worlds[valid]] = True
        alpha_y = np.where(valid[:, None], found.alpha_centroid, self.law.y_star[worlds])
        R_e = np.where(valid[:, None, None], found.rotation, np.eye(3))
        out = self.law.update(worlds, alpha_y, R_e, dt, valid)
        self.last_value[worlds], self.last_valid[worlds] = out.twist, valid  # the law's twist is 0 where idle
        for key, values in self._info(out, found, R_e).items():
            self.last_info[key][worlds] = values

    @staticmethod
    def _info(out, found: Reconstruction, R_e: np.ndarray) -> dict:
        valid = found.valid
        known = lambda values: np.where(valid, values, np.nan)  # noqa: E731
        return {
            "valid": valid.astype(float),
            "stage": out.stage.astype(float),
            "image_error": out.image_error,
            "z_star_estimate": out.z_star_estimate,
            "alpha": found.alpha,
            "rotation_error": known(rotation_angle(R_e)),
            "rotation_lyapunov": known(rotation_lyapunov(R_e)),  # tr(I - R_e) = 2 (1 - cos theta)
            "decomposition_rule": known(found.rule),
            "model_gap_px": found.model_gap,
        }
