"""Pose from feature pixels (PnP) with OpenCV, and the pose a controller works with.

The pixels are first mapped to normalized coordinates with the controller's own
camera estimate (this handles skew, which OpenCV's camera matrix ignores), then
solved with identity intrinsics: SOLVEPNP_IPPE for coplanar model points, SQPNP
otherwise, each refined by OpenCV's iterative Levenberg-Marquardt (SOLVEPNP_ITERATIVE
from that guess; solvePnPRefineLM gives the same result several times slower). The
refinement is skipped when the first solution already reprojects exactly (RMS below
``EXACT_RMS`` in normalized units, about 1e-9 px): it could not move.
"""
from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from vsim.camera import Camera
from vsim.math.se3 import Pose
from vsim.measurement import Measurement

MIN_POINTS = 4
_IDENTITY_K = np.eye(3)
_COPLANAR_TOLERANCE = 1e-6
EXACT_RMS = 1e-12


def is_coplanar(points: np.ndarray) -> bool:
    """True when the points' smallest principal extent is negligible against the largest."""
    points = np.ascontiguousarray(points, dtype=float)
    return _coplanar_bytes(points.tobytes(), len(points))


@lru_cache(maxsize=256)
def _coplanar_bytes(buffer: bytes, count: int) -> bool:
    points = np.frombuffer(buffer).reshape(count, 3)
    singular = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    return bool(singular[-1] <= _COPLANAR_TOLERANCE * max(singular[0], 1e-12))


def _in_front(model_points: np.ndarray, rvec: np.ndarray, tvec: np.ndarray) -> bool:
    R, _ = cv2.Rodrigues(rvec)
    return bool(np.all(model_points @ R[2] + tvec[2, 0] > 0.0))


def _initial_solution(model_points: np.ndarray, normalized: np.ndarray):
    flags = cv2.SOLVEPNP_IPPE if is_coplanar(model_points) else cv2.SOLVEPNP_SQPNP
    count, rvecs, tvecs, errors = cv2.solvePnPGeneric(model_points, normalized, _IDENTITY_K, None, flags=flags)
    # Solutions come sorted by reprojection error; keep the best one in front of the camera.
    for rvec, tvec, error in zip(rvecs[:count], tvecs[:count], np.ravel(errors)[:count]):
        if _in_front(model_points, rvec, tvec):
            return rvec, tvec, float(error)
    return None


def estimate_pose(
    pixels: np.ndarray, visible: np.ndarray, model_points: np.ndarray, camera: Camera
) -> Pose | None:
    """Target pose in the camera frame from its visible features; None below 4 points or on failure."""
    visible = np.asarray(visible, dtype=bool)
    if int(visible.sum()) < MIN_POINTS:
        return None
    model = np.ascontiguousarray(np.asarray(model_points, dtype=float)[visible])
    normalized = np.ascontiguousarray(camera.pixel_to_normalized(np.asarray(pixels)[visible]))
    try:
        initial = _initial_solution(model, normalized)
        if initial is None:
            return None
        rvec, tvec, rms = initial
        if rms > EXACT_RMS:
            ok, rvec, tvec = cv2.solvePnP(
                model, normalized, _IDENTITY_K, None, rvec.copy(), tvec.copy(),
                useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE,
            )
            if not ok:
                return None
    except cv2.error:
        return None
    if not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
        return None
    R, _ = cv2.Rodrigues(rvec)
    return Pose(R, tvec.ravel())


def measured_pose(measurement: Measurement, camera: Camera, model_points: np.ndarray) -> Pose | None:
    """The sensor's pose when it provides one, else PnP with the controller's camera and model."""
    if measurement.target_in_camera is not None:
        return measurement.target_in_camera
    return estimate_pose(measurement.pixels, measurement.visible, model_points, camera)
