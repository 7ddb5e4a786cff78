"""Pose from feature pixels (PnP), and the pose a controller works with.

The pixels are first mapped to normalized coordinates with the controller's own
camera estimate (this handles skew, which OpenCV's camera matrix ignores), then
solved with identity intrinsics: IPPE for coplanar model points, OpenCV's SQPnP
otherwise (and where IPPE has no solution in front of the camera), each refined by
Levenberg-Marquardt on the reprojection error, run to convergence. IPPE and the
refinement are compiled (vsim/vision/_pnp_kernels.py; tests/test_pnp.py checks them
against OpenCV's SOLVEPNP_IPPE and SOLVEPNP_ITERATIVE). The refinement is skipped
when the first solution already reprojects exactly (RMS below ``EXACT_RMS`` in
normalized units, about 1e-9 px): it could not move. (From SQPnP's solution the
refinement stops at once where its first step is below the kernels' STEP_TOLERANCE.)
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from vsim.camera import Camera
from vsim.math.se3 import Pose
from vsim.measurement import Measurement
from vsim.vision import _pnp_kernels as kernels

MIN_POINTS = 4
_IDENTITY_K = np.eye(3)
#: Coplanar: no point farther from the plane through the points than this fraction of their extent.
COPLANAR_TOLERANCE = 1e-6
EXACT_RMS = 1e-12


def is_coplanar(points: np.ndarray) -> bool:
    """True when every point lies within COPLANAR_TOLERANCE of the points' extent from one plane
    (the rule :func:`estimate_pose` chooses IPPE by); False for fewer than three non-collinear points."""
    return bool(kernels.plane_frame(np.asarray(points, dtype=float), COPLANAR_TOLERANCE)[2])


def _finite(vector: np.ndarray) -> bool:
    """Every entry finite (plain floats: np.all(np.isfinite(...)) costs ~2 us on a 3-vector)."""
    return all(map(math.isfinite, vector.ravel().tolist()))


def _in_front(model_points: np.ndarray, rvec: np.ndarray, tvec: np.ndarray):
    """(R, t) when finite with every model point in front of the camera, else None."""
    if not (_finite(rvec) and _finite(tvec)):
        return None
    R, _ = cv2.Rodrigues(rvec)
    t = tvec.ravel().copy()
    return (R, t) if np.all(model_points @ R[2] + t[2] > 0.0) else None


def _sqpnp_in_front(model_points: np.ndarray, normalized: np.ndarray):
    """SQPnP's best solution with every model point in front of the camera, as (R, t), or None.

    cv2.solvePnP returns its best; only where that one is unusable are the others asked for."""
    ok, rvec, tvec = cv2.solvePnP(model_points, normalized, _IDENTITY_K, None, flags=cv2.SOLVEPNP_SQPNP)
    best = _in_front(model_points, rvec, tvec) if ok else None
    if best is not None:
        return best
    count, rvecs, tvecs, _ = cv2.solvePnPGeneric(model_points, normalized, _IDENTITY_K, None, flags=cv2.SOLVEPNP_SQPNP)
    for rvec, tvec in zip(rvecs[:count], tvecs[:count]):  # sorted by reprojection error
        found = _in_front(model_points, rvec, tvec)
        if found is not None:
            return found
    return None


def estimate_pose(
    pixels: np.ndarray, visible: np.ndarray, model_points: np.ndarray, camera: Camera
) -> Pose | None:
    """Target pose in the camera frame from its visible features; None below 4 points or on failure."""
    intrinsics = (float(camera.fx), float(camera.fy), float(camera.cx), float(camera.cy), float(camera.skew))
    status, R, t, model, normalized = kernels.seen_pose(
        np.asarray(pixels, dtype=float), np.asarray(visible, dtype=bool), np.asarray(model_points, dtype=float),
        intrinsics, COPLANAR_TOLERANCE, EXACT_RMS,
    )
    if status == kernels.TOO_FEW:
        return None
    if status != kernels.SOLVED:
        try:
            initial = _sqpnp_in_front(model, normalized)
        except cv2.error:
            return None
        if initial is None:
            return None
        R, t = initial
        if not kernels.refine_pose(model, normalized, R, t) < math.inf:
            return None
    return Pose(R, t)


def measured_pose(measurement: Measurement, camera: Camera, model_points: np.ndarray) -> Pose | None:
    """The sensor's pose when it provides one, else PnP with the controller's camera and model."""
    if measurement.target_in_camera is not None:
        return measurement.target_in_camera
    return estimate_pose(measurement.pixels, measurement.visible, model_points, camera)
