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

import math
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


def _finite(vector: np.ndarray) -> bool:
    """Every entry finite (plain floats: np.all(np.isfinite(...)) costs ~2 us on a 3-vector)."""
    return all(map(math.isfinite, vector.ravel().tolist()))


def _in_front(model_points: np.ndarray, rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray | None:
    """The rotation matrix of ``rvec`` when every model point lies in front of the camera, else None."""
    R, _ = cv2.Rodrigues(rvec)
    r20, r21, r22 = R[2].tolist()
    tz = float(tvec[2, 0])
    in_front = all(r20 * a + r21 * b + r22 * c + tz > 0.0 for a, b, c in model_points.tolist())
    return R if in_front else None


def _initial_solution(model_points: np.ndarray, normalized: np.ndarray):
    """IPPE (coplanar) or SQPnP; SQPnP also when IPPE gives NaN (an exactly fronto-parallel plane)."""
    if is_coplanar(model_points):
        found = _ippe_first(model_points, normalized) or _best_in_front(model_points, normalized, cv2.SOLVEPNP_IPPE)
        if found is not None:
            return found
    return _best_in_front(model_points, normalized, cv2.SOLVEPNP_SQPNP)


def _ippe_first(model_points: np.ndarray, normalized: np.ndarray):
    """IPPE's better solution, as solvePnPGeneric ranks it, when it is finite and in front; else None.

    cv2.solvePnP returns that solution without reprojecting both (solvePnPGeneric's errors):
    its RMS error is computed here, in plain floats, for this one.
    """
    ok, rvec, tvec = cv2.solvePnP(model_points, normalized, _IDENTITY_K, None, flags=cv2.SOLVEPNP_IPPE)
    if not (ok and _finite(rvec) and _finite(tvec)):
        return None
    R = _in_front(model_points, rvec, tvec)
    return None if R is None else (rvec, tvec, _rms_error(model_points, normalized, R, tvec), R)


def _rms_error(model_points: np.ndarray, normalized: np.ndarray, R: np.ndarray, tvec: np.ndarray) -> float:
    """RMS over coordinates of the normalized reprojection error (solvePnPGeneric's reprojectionError)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    t0, t1, t2 = tvec.ravel().tolist()
    total = 0.0
    for (a, b, c), (u, v) in zip(model_points.tolist(), normalized.tolist()):
        z = r20 * a + r21 * b + r22 * c + t2
        du = (r00 * a + r01 * b + r02 * c + t0) / z - u
        dv = (r10 * a + r11 * b + r12 * c + t1) / z - v
        total += du * du + dv * dv
    return math.sqrt(total / (2 * len(normalized)))


def _best_in_front(model_points: np.ndarray, normalized: np.ndarray, flags: int):
    count, rvecs, tvecs, errors = cv2.solvePnPGeneric(model_points, normalized, _IDENTITY_K, None, flags=flags)
    # Solutions come sorted by reprojection error; keep the best finite one in front of the camera.
    for rvec, tvec, error in zip(rvecs[:count], tvecs[:count], np.ravel(errors)[:count].tolist()):
        if _finite(rvec) and _finite(tvec):
            R = _in_front(model_points, rvec, tvec)
            if R is not None:
                return rvec, tvec, error, R
    return None


def estimate_pose(
    pixels: np.ndarray, visible: np.ndarray, model_points: np.ndarray, camera: Camera
) -> Pose | None:
    """Target pose in the camera frame from its visible features; None below 4 points or on failure."""
    visible = np.asarray(visible, dtype=bool)
    if np.count_nonzero(visible) < MIN_POINTS:
        return None
    model = np.ascontiguousarray(np.asarray(model_points, dtype=float)[visible])
    normalized = _normalized(np.asarray(pixels, dtype=float)[visible], camera)
    try:
        initial = _initial_solution(model, normalized)
        if initial is None:
            return None
        rvec, tvec, rms, R = initial
        if rms > EXACT_RMS:
            ok, rvec, tvec = cv2.solvePnP(
                model, normalized, _IDENTITY_K, None, rvec.copy(), tvec.copy(),
                useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE,
            )
            if not (ok and _finite(rvec) and _finite(tvec)):
                return None
            R, _ = cv2.Rodrigues(rvec)
    except cv2.error:
        return None
    return Pose(R, tvec.ravel())


def _normalized(pixels: np.ndarray, camera: Camera) -> np.ndarray:
    """Camera.pixel_to_normalized (the same arithmetic, bit for bit) into one contiguous (N, 2) array."""
    offset = pixels - (camera.cx, camera.cy)
    out = np.empty_like(offset)
    out[:, 1] = offset[:, 1] / camera.fy
    out[:, 0] = (offset[:, 0] - camera.skew * out[:, 1]) / camera.fx
    return out


def measured_pose(measurement: Measurement, camera: Camera, model_points: np.ndarray) -> Pose | None:
    """The sensor's pose when it provides one, else PnP with the controller's camera and model."""
    if measurement.target_in_camera is not None:
        return measurement.target_in_camera
    return estimate_pose(measurement.pixels, measurement.visible, model_points, camera)
