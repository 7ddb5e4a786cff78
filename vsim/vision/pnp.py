"""Pose from feature pixels (PnP) with OpenCV, and the pose a controller works with.

Per view (row), the seen pixels are first mapped to normalized coordinates with the
controller's own camera estimate (this handles skew, which OpenCV's camera matrix
ignores), then solved with identity intrinsics by OpenCV: ``SOLVEPNP_IPPE`` for coplanar
model points (of its two solutions, the better one that puts every point in front of the
camera; for one printed tag's corners, none where the two tie: :data:`AMBIGUITY_RATIO`),
``SOLVEPNP_SQPNP`` otherwise and where IPPE has no such solution (beside EPnP's start: the better refined pose of
the two where SQPnP's ends in a wrong minimum, :func:`_general_pose`), each refined to the least-squares
minimum of the reprojection error by ``cv2.solvePnPRefineVVS`` (virtual visual servoing: Gauss-Newton
steps through the points' interaction matrices).
``cv2.solvePnPRefineLM`` stops at a small relative decrease of the error, which on a face's
flat valley leaves the pose up to 6e-3 from the minimum under 1 px noise (the error's gradient
up to 7e-7); the Gauss-Newton steps end with a gradient below 1e-9. A row with fewer than 4
seen points, or whose solution puts a point behind the camera, has no pose.

:func:`measured_pose` is the pose a controller works with: the sensor's own, or PnP on the detected
tags' corners (a printed target seen by the rendered camera), or on the feature pixels.
"""
from __future__ import annotations

import functools

import cv2
import numpy as np

from vsim.camera import IN_FRONT_DEPTH, Camera
from vsim.math.se3 import Pose, rotation_distance
from vsim.measurement import Measurement
from vsim.targets import Target

MIN_POINTS = 4
#: One printed tag's view is ambiguous where its two IPPE poses lie AMBIGUOUS_DEG or more apart and reproject within
#: AMBIGUITY_RATIO of each other: both explain the image about as well, and nothing says which is true (over 150
#: random rendered poses of the face and the cloud, the two single-tag views whose pose was 121 and 145 deg off
#: had ratios 1.35 and 1.11; the right single-tag poses, but one, 1.5 and more, or their two poses close).
AMBIGUITY_RATIO = 1.5
AMBIGUOUS_DEG = 10.0
#: Coplanar: no point farther from the plane through the points than this fraction of their extent.
COPLANAR_TOLERANCE = 1e-6
#: Another general solution replaces SQPnP's first where its reprojection error is under this fraction of the first's.
BETTER_BY = 0.999
#: The refinement's stopping rule: at most 100 Gauss-Newton steps, or a step below 1e-14.
REFINE_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
_IDENTITY = np.eye(3)


def is_coplanar(points: np.ndarray) -> bool:
    """True when the points (P, 3) span a plane and none lies farther from their least-squares plane (the
    last right singular vector of the centred points) than COPLANAR_TOLERANCE times their largest distance
    from the centroid."""
    centred = np.asarray(points, dtype=float) - np.mean(points, axis=0)
    extent = float(np.max(np.linalg.norm(centred, axis=1), initial=0.0))
    if len(centred) < 3 or not extent > 0.0:
        return False
    _, singular, axes = np.linalg.svd(centred)
    heights = np.abs(centred @ axes[2])
    return bool(singular[1] > 1e-9 * extent and np.max(heights) <= COPLANAR_TOLERANCE * extent)


@functools.lru_cache(maxsize=1024)
def _coplanar_subset(model_bytes: bytes, seen_bytes: bytes) -> bool:
    """is_coplanar of the seen model points, once per model and set of seen points."""
    model = np.frombuffer(model_bytes).reshape(-1, 3)
    return is_coplanar(model[np.frombuffer(seen_bytes, dtype=bool)])


def _in_front(model: np.ndarray, rvec: np.ndarray, tvec: np.ndarray) -> bool:
    R = cv2.Rodrigues(rvec)[0]
    return float((model @ R[2]).min()) + float(tvec[2, 0]) > IN_FRONT_DEPTH


def _solve_view(
    model: np.ndarray, normalized: np.ndarray, coplanar: bool, unambiguous: bool = False
) -> tuple[np.ndarray, np.ndarray] | None:
    """(rvec, tvec) of one view from its seen model points (M, 3) and normalized pixels (M, 2), or None
    (the caller checks that the refined pose puts the points in front). With ``unambiguous``, a plane's view
    whose two IPPE poses both lie in front, AMBIGUOUS_DEG or more apart, and reproject about as well (the
    second's error under AMBIGUITY_RATIO times the first's) has no pose."""
    if coplanar:
        count, rvecs, tvecs, errors = cv2.solvePnPGeneric(model, normalized, _IDENTITY, None, flags=cv2.SOLVEPNP_IPPE)
        in_front = [
            (r, t, float(e)) for r, t, e in zip(rvecs[:count], tvecs[:count], np.ravel(errors)) if _in_front(model, r, t)
        ]
        if unambiguous and len(in_front) == 2 and _ambiguous(*in_front):
            return None
        if in_front:
            return _refined(model, normalized, in_front[0][:2])
    return _general_pose(model, normalized)


def _refined(model: np.ndarray, normalized: np.ndarray, start) -> tuple[np.ndarray, np.ndarray]:
    return cv2.solvePnPRefineVVS(model, normalized, _IDENTITY, None, *start, REFINE_CRITERIA)


def _general_pose(model: np.ndarray, normalized: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """SQPnP's first solution (what ``cv2.solvePnP`` returns), refined; then each other start, SQPnP's or EPnP's, whose
    own reprojection error is under BETTER_BY times the refined first's, refined in turn, and kept where it puts the
    points in front and reprojects materially better (or the first does not put them in front). SQPnP alone can end
    in a wrong minimum (four non-coplanar points seen: 65-171 deg off, 13-21 px on exact pixels), rank its right
    solution second (nearly coplanar points), or assert (points within ~3 mm of each other). None without one."""
    starts = []
    for flag in (cv2.SOLVEPNP_SQPNP, cv2.SOLVEPNP_EPNP):
        try:
            count, rvecs, tvecs, _ = cv2.solvePnPGeneric(model, normalized, _IDENTITY, None, flags=flag)
        except cv2.error:
            continue
        starts += list(zip(rvecs[:count], tvecs[:count]))
    best, best_error, best_front = None, np.inf, False
    for start in starts:
        if best is not None and best_front and not _reprojection_error(model, normalized, *start) < BETTER_BY * best_error:
            continue  # it starts no better than the best ends
        pose = _refined(model, normalized, start)
        error, front = _reprojection_error(model, normalized, *pose), _in_front(model, *pose)
        if best is None or (front and (not best_front or error < BETTER_BY * best_error - 1e-12)):
            best, best_error, best_front = pose, error, front
    return best


def _reprojection_error(model: np.ndarray, normalized: np.ndarray, rvec: np.ndarray, tvec: np.ndarray) -> float:
    """RMS distance (normalized units) of the pose's projections of the model points from their pixels."""
    projected = cv2.projectPoints(model, rvec, tvec, _IDENTITY, None)[0][:, 0]
    return float(np.sqrt(np.mean(np.sum((projected - normalized) ** 2, axis=-1))))


def _ambiguous(first: tuple, second: tuple) -> bool:
    """Whether two IPPE poses (rvec, tvec, reprojection error), the better first, tie: far apart, about as good."""
    apart = np.degrees(rotation_distance(cv2.Rodrigues(first[0])[0], cv2.Rodrigues(second[0])[0]))
    return bool(apart >= AMBIGUOUS_DEG and second[2] < AMBIGUITY_RATIO * first[2])


def estimate_pose(
    pixels: np.ndarray, visible: np.ndarray, model_points: np.ndarray, camera: Camera, unambiguous: bool = False
) -> tuple[Pose, np.ndarray]:
    """Target poses in the camera frame from each row's visible features (pixels (N, P, 2), visible (N, P));
    (poses (N,), solved (N,) bool), the pose NaN where not solved (with ``unambiguous``, also where the view of
    four points, one tag's corners, has two poses far apart that reproject about as well: :func:`_solve_view`)."""
    pixels = np.asarray(pixels, dtype=float)
    normalized = camera.pixel_to_normalized(pixels)
    model_points = np.ascontiguousarray(model_points, dtype=float)
    visible = np.asarray(visible, dtype=bool)
    count = len(pixels)
    R, d = np.full((count, 3, 3), np.nan), np.full((count, 3), np.nan)
    for row in np.flatnonzero(visible.sum(axis=1) >= MIN_POINTS):
        seen = visible[row]
        coplanar = _coplanar_subset(model_points.tobytes(), seen.tobytes())
        solution = _solve_view(  # the ambiguity test on the views of one tag alone (four corners)
            np.ascontiguousarray(model_points[seen]), np.ascontiguousarray(normalized[row, seen]), coplanar,
            unambiguous and seen.sum() == 4,
        )
        if solution is not None:
            R[row] = cv2.Rodrigues(solution[0])[0]
            d[row] = solution[1][:, 0]
    depth = model_points @ R[:, 2, :, None] + d[:, None, 2:]  # (N, P, 1) the model points' depths in the camera
    solved = np.isfinite(d[:, 0]) & (np.where(visible, depth[..., 0], np.inf).min(axis=1) > IN_FRONT_DEPTH)
    R[~solved], d[~solved] = np.nan, np.nan
    return Pose(R, d), solved


def measured_pose(measurement: Measurement, camera: Camera, target: Target) -> tuple[Pose, np.ndarray]:
    """The sensor's poses when it provides them, else PnP with the controller's camera and target model:
    on every corner of the printed tags found where the sensor detected tags (one tag's four corners
    suffice, as for a marker board, unless its view is ambiguous: a small or far tag's two planar poses
    reproject about as well, and the wrong one was taken up to 146 deg off), else on the feature pixels;
    (poses (N,), known (N,) bool)."""
    if measurement.target_in_camera is not None:
        return measurement.target_in_camera, np.ones(len(measurement), dtype=bool)
    if measurement.tag_corners is not None:
        corners = measurement.tag_corners.reshape(len(measurement), -1, 2)
        return estimate_pose(
            corners, np.isfinite(corners).all(axis=-1), target.tag_corners.reshape(-1, 3), camera, unambiguous=True
        )
    return estimate_pose(measurement.pixels, measurement.visible, target.points, camera)
