"""Printed fiducials in an image: OpenCV's ArUco detector, tag corners to feature pixels, tracking.

A printed target's features are points of its tags' planes (``vsim.prints``, ``Target.tag_features``).
:class:`TagDetector` finds the target's tags in a grey image with ``cv2.aruco.ArucoDetector`` (corners
refined to sub-pixel by ``cornerSubPix``), and :func:`feature_pixels` maps each feature's tag point through
the homography from its tag's plane to the image, fitted to the tag's four corners: exact for a flat tag
(a tag's centre is where its diagonals cross). A tag the detector does not find is a missing feature,
never a guess. A tag it decodes is taken as found, as on a camera's image: one partly hidden by the target's own
geometry (a grazing pyramid face, a near card of the cloud) or under heavy image noise (25-40 grey levels) can
still decode with a corner on the hiding edge or a neighbour's corner, its features 5-13 px off in the probes of
2026-12-25; no check across a sheet's tags drops it.

:class:`TagTracker` runs the detector on the region around the tags of the previous frame (grown by a
tag's size on each side) where every tag was found there, and on the whole image otherwise: it finds what a
search of the whole image finds.
"""
from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from vsim.prints import dictionary
from vsim.targets import Target

#: Sub-pixel corner refinement (cornerSubPix): a half window of half a tag cell, at most 8 px (OpenCV's
#: default, a third of a cell, leaves 0.25 px median error on rendered tags; half a cell 0.2 px; a whole
#: cell reaches into the tag's bits), stopping at 0.01 px or 50 iterations.
REFINE_WINDOW = 8
REFINE_WINDOW_CELLS = 0.5
REFINE_ACCURACY = 0.01
REFINE_ITERATIONS = 50


class TagLayout(NamedTuple):
    """Where each feature is printed: its tag (an index into ``ids``), the tag's corners in its own plane
    (T, 4, 2) (m, OpenCV's order) and the feature's point in that plane (P, 2)."""

    ids: np.ndarray  # (T,) the tags' ids
    corners: np.ndarray  # (T, 4, 2)
    feature_tag: np.ndarray  # (P,)
    feature_point: np.ndarray  # (P, 2)

    @classmethod
    def of(cls, target: Target) -> "TagLayout":
        tags, row_of = [], {}
        for sheet_index, sheet in enumerate(target.sheets):
            for tag_index, tag in enumerate(sheet.tags):
                row_of[(sheet_index, tag_index)] = len(tags)
                tags.append(tag)
        corners = np.array([tag.corners() - np.asarray(tag.centre) for tag in tags])
        feature_tag = np.array([row_of[(feature.sheet, feature.tag)] for feature in target.tag_features])
        feature_point = np.array([feature.uv for feature in target.tag_features], dtype=float)
        return cls(np.array([tag.id for tag in tags]), corners, feature_tag, feature_point)


def feature_tag_corners(target: Target) -> np.ndarray:
    """(P, 4, 3) the corners of the tag that carries each feature, in the target's frame ((P, 0, 3) unprinted)."""
    if not len(target.tag_corners):
        return np.zeros((target.num_features, 0, 3))
    return target.tag_corners[TagLayout.of(target).feature_tag]


def detector_parameters() -> cv2.aruco.DetectorParameters:
    parameters = cv2.aruco.DetectorParameters()
    parameters.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    parameters.cornerRefinementWinSize = REFINE_WINDOW
    parameters.relativeCornerRefinmentWinSize = REFINE_WINDOW_CELLS
    parameters.cornerRefinementMinAccuracy = REFINE_ACCURACY
    parameters.cornerRefinementMaxIterations = REFINE_ITERATIONS
    return parameters


#: The detector drops a candidate tag with a corner nearer than this to the image's edge (px: its parameters'
#: minDistanceToBorder, OpenCV's default 3): a tag cut by the border, or just inside it, is not read.
TAG_BORDER_PX = detector_parameters().minDistanceToBorder


class TagDetector:
    """The tags of one target in grey images: (T, 4, 2) corners in the layout's tag order, NaN where a
    tag is not found (a tag found twice counts as not found: the id does not say which is which)."""

    def __init__(self, layout: TagLayout):
        self.layout = layout
        self._detector = cv2.aruco.ArucoDetector(dictionary(), detector_parameters())
        self._region_detector = cv2.aruco.ArucoDetector(dictionary(), detector_parameters())
        self._row = {int(tag_id): row for row, tag_id in enumerate(layout.ids)}

    def corners(self, grey: np.ndarray, region: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """The tags' corners (T, 4, 2) in full-image pixels, looked for in ``region`` (x0, y0, x1, y1) or the
        whole image. In a region the tag size limits, rates of the searched image's larger side in OpenCV
        (min/maxMarkerPerimeterRate), are scaled to the whole image's, so a region takes the tags the image takes."""
        x0, y0, x1, y1 = region if region is not None else (0, 0, grey.shape[1], grey.shape[0])
        detector = self._detector
        if region is not None:
            detector = self._region_detector
            scale = max(grey.shape[:2]) / max(x1 - x0, y1 - y0)
            parameters = detector_parameters()
            parameters.minMarkerPerimeterRate *= scale
            parameters.maxMarkerPerimeterRate *= scale
            detector.setDetectorParameters(parameters)
        found, ids, _ = detector.detectMarkers(np.ascontiguousarray(grey[y0:y1, x0:x1]))
        corners = np.full((len(self.layout.ids), 4, 2), np.nan)
        if ids is None:
            return corners
        ids = ids.ravel()
        for tag_id, tag_corners in zip(ids, found):
            row = self._row.get(int(tag_id))
            if row is not None and np.count_nonzero(ids == tag_id) == 1:
                corners[row] = tag_corners[0] + (x0, y0)
        return corners


#: The least area (px^2) of a triangle of a found tag's corners: below it they are taken to lie on a line.
MIN_CORNER_TRIANGLE_PX2 = 0.5


def corner_triangles(corners: np.ndarray) -> np.ndarray:
    """(..., 4) the areas of the four triangles of each quad's corners (..., 4, 2), each corner left out in turn
    (NaN where a corner is)."""
    triangles = []
    for left_out in range(4):
        a, b, c = (corners[..., i, :] for i in range(4) if i != left_out)
        ab, ac = b - a, c - a
        triangles.append(0.5 * np.abs(ab[..., 0] * ac[..., 1] - ab[..., 1] * ac[..., 0]))
    return np.stack(triangles, axis=-1)


def tag_homographies(layout: TagLayout, corners: np.ndarray) -> np.ndarray:
    """(..., T, 3, 3) the homographies from each tag's plane (m, from its centre) to the image, from its four
    corners (..., T, 4, 2): the direct linear transform with h33 = 1 (8 equations, 8 unknowns), NaN where a
    corner is missing or three of them lie on a line (a triangle of them under MIN_CORNER_TRIANGLE_PX2: no
    homography takes a square there)."""
    corners = np.asarray(corners, dtype=float)
    x, y = np.broadcast_to(layout.corners[..., 0], corners.shape[:-1]), np.broadcast_to(layout.corners[..., 1], corners.shape[:-1])
    u, v = corners[..., 0], corners[..., 1]
    one, zero = np.ones_like(u), np.zeros_like(u)
    rows_u = np.stack([x, y, one, zero, zero, zero, -u * x, -u * y], axis=-1)  # u (h31 x + h32 y + 1) = h11 x + h12 y + h13
    rows_v = np.stack([zero, zero, zero, x, y, one, -v * x, -v * y], axis=-1)
    A = np.concatenate([rows_u, rows_v], axis=-2)  # (..., T, 8, 8)
    b = np.concatenate([u, v], axis=-1)  # (..., T, 8)
    finite = np.isfinite(b).all(axis=-1) & (corner_triangles(corners) >= MIN_CORNER_TRIANGLE_PX2).all(axis=-1)
    h = np.linalg.solve(np.where(finite[..., None, None], A, np.eye(8)), np.where(finite[..., None], b, 0.0)[..., None])[..., 0]
    H = np.concatenate([h, np.ones(h.shape[:-1] + (1,))], axis=-1).reshape(h.shape[:-1] + (3, 3))
    return np.where(finite[..., None, None], H, np.nan)


def feature_pixels(layout: TagLayout, corners: np.ndarray) -> np.ndarray:
    """(..., P, 2) each feature's pixel: its tag's homography at its point (NaN where the tag is missing)."""
    H = tag_homographies(layout, corners)[..., layout.feature_tag, :, :]  # (..., P, 3, 3)
    point = np.concatenate([layout.feature_point, np.ones((len(layout.feature_point), 1))], axis=-1)
    image = (H * point[:, None, :]).sum(axis=-1)  # H p, row by row
    return image[..., :2] / image[..., 2:]


class TagTracker:
    """One camera's tags frame to frame: where every tag was found in the last frame, the detector on the region
    around them (grown by the largest tag's extent on every side, at least ``margin_px``, and by OpenCV's border
    rule, TAG_BORDER_PX, which the detector applies at the region's edge as at the image's); on the whole image
    when a tag of the last frame's region is not found there (lost) and after a frame in which some tag was not
    found (out of view, hidden, too small). A tag can only be beyond the region after it moved more than a tag's
    extent in one frame, and then it is lost: the tracker finds what a search of the whole image finds."""

    def __init__(self, detector: TagDetector, margin_px: int = 16):
        self.detector = detector
        self.margin_px = margin_px
        self.reset()

    def reset(self) -> None:
        self._region: tuple[int, int, int, int] | None = None

    def corners(self, grey: np.ndarray) -> np.ndarray:
        if self._region is not None:
            corners = self.detector.corners(grey, self._region)
            if np.isfinite(corners).all():
                self._follow(corners, grey.shape)
                return corners
        corners = self.detector.corners(grey)
        self._follow(corners, grey.shape)
        return corners

    def _follow(self, corners: np.ndarray, shape: tuple[int, ...]) -> None:
        """The next frame's region: around the tags where every one was found, grown by the largest tag's extent
        and the border rule; else none (the next frame is searched whole)."""
        if not np.isfinite(corners).all():
            self._region = None
            return
        low, high = corners.reshape(-1, 2).min(axis=0), corners.reshape(-1, 2).max(axis=0)
        grow = max(self.margin_px, float((corners.max(axis=1) - corners.min(axis=1)).max())) + TAG_BORDER_PX
        x0, y0 = np.floor(low - grow).astype(int)
        x1, y1 = np.ceil(high + grow).astype(int) + 1
        self._region = (max(0, x0), max(0, y0), min(shape[1], x1), min(shape[0], y1))
