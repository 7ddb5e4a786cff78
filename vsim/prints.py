"""What is printed on a target: flat sheets carrying fiducial tags, as a lab would print and stick them.

A :class:`Sheet` is a flat rectangle of white paper in the target's body frame (a centre, two in-plane
unit axes, a width and a height), drawn as a thin textured plate; it carries :class:`Tag` s from one
ArUco dictionary (:data:`DICTIONARY`), one id per tag. Each feature point of a printed target is a
known point of one tag's plane (:class:`TagFeature`): the tag's centre, one of its corners, or any
point of that plane (a vertex of the truncated pyramid beside its tag). A detector finds the tag's four
corners in the image; the homography from the tag's plane to the image (exact: the tag is flat) gives
the feature's pixel (``vsim.vision.fiducials``).

Tag coordinates (u, v) are in metres in the tag's plane, from its centre, along the sheet's axes; the
tag's corners, in OpenCV's order (the order ``cv2.aruco`` reports them: top-left, top-right,
bottom-right, bottom-left of the printed image), are (-s/2, -s/2), (s/2, -s/2), (s/2, s/2), (-s/2, s/2)
for a tag of side s, u along the sheet's x axis and v along its y axis. A sheet's image has its row 0 at
v = -height/2 and its column 0 at u = -width/2 (texture coordinates (0, 0) there).

The dictionary is ArUco's 4x4 (50 ids): a tag is 6 cells across (a black border cell on each side of its
4 x 4 bits), the fewest of OpenCV's dictionaries, so the tag is read from the fewest pixels (about 14
px across seen square on, 20 at 45 deg, 24 at 60 deg with MuJoCo's aliased render); each tag keeps a
quiet zone of one white cell around it on its sheet.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

DICTIONARY = cv2.aruco.DICT_4X4_50
#: Cells across a tag (4 bits + a black border cell on each side), and the white quiet zone it keeps.
TAG_CELLS = 6
QUIET_CELLS = 1
#: Texture resolution: pixels per tag cell.
PIXELS_PER_CELL = 16
#: A sheet's plate is this thick (m); its printed side is its front, in the sheet's plane.
SHEET_THICKNESS = 0.001


def dictionary() -> cv2.aruco.Dictionary:
    return cv2.aruco.getPredefinedDictionary(DICTIONARY)


def quiet_zone(side: float) -> float:
    """The white margin a tag of side ``side`` keeps around it (one cell)."""
    return side * QUIET_CELLS / TAG_CELLS


@dataclass(frozen=True)
class Tag:
    """One fiducial: its id, side (m, black border included) and centre (u, v) on its sheet (m)."""

    id: int
    side: float
    centre: tuple[float, float]

    def corners(self) -> np.ndarray:
        """(4, 2) its corners in sheet coordinates, in OpenCV's order."""
        h = self.side / 2.0
        return np.asarray(self.centre) + np.array([[-h, -h], [h, -h], [h, h], [-h, h]])


@dataclass(frozen=True)
class Sheet:
    """A printed rectangle: ``centre`` (3,), axes ``x_axis``, ``y_axis`` (3,) in the body frame, its front
    (printed side) facing ``x_axis`` x ``y_axis`` ... away from the body, i.e. towards -(x_axis x y_axis)
    being inside: the plate extends from its printed plane along x_axis x y_axis, into the body."""

    name: str
    centre: tuple[float, float, float]
    x_axis: tuple[float, float, float]
    y_axis: tuple[float, float, float]
    width: float
    height: float
    tags: tuple[Tag, ...]

    @property
    def normal_into_body(self) -> np.ndarray:
        return np.cross(self.x_axis, self.y_axis)

    def to_body(self, uv: np.ndarray) -> np.ndarray:
        """(..., 3) body-frame points of sheet coordinates (..., 2)."""
        uv = np.asarray(uv, dtype=float)
        return np.asarray(self.centre) + uv[..., :1] * np.asarray(self.x_axis) + uv[..., 1:] * np.asarray(self.y_axis)

    def plate_vertices(self) -> np.ndarray:
        """(8, 3) the plate's corners: the printed face (in the sheet's plane) first, then the back."""
        w, h = self.width / 2.0, self.height / 2.0
        face = self.to_body(np.array([[-w, -h], [w, -h], [w, h], [-w, h]]))
        return np.concatenate([face, face + SHEET_THICKNESS * self.normal_into_body])

    def texture_size(self) -> tuple[int, int]:
        """(width, height) in pixels of the sheet's image: PIXELS_PER_CELL per cell of its smallest tag."""
        per_metre = PIXELS_PER_CELL * TAG_CELLS / min(tag.side for tag in self.tags)
        return max(1, math.ceil(self.width * per_metre - 1e-6)), max(1, math.ceil(self.height * per_metre - 1e-6))

    def image(self) -> np.ndarray:
        """(H, W, 3) uint8: white paper with the tags printed where they sit (row 0 at v = -height/2).

        Each texel's grey level is the share of its area that black cells cover, computed exactly
        (a cell and a texel are both axis-aligned rectangles: the covered area is the product of their
        overlaps along u and along v), so the tags' edges sit where they are, to a fraction of a texel.
        """
        width_px, height_px = self.texture_size()
        u_edges = np.linspace(-self.width / 2.0, self.width / 2.0, width_px + 1)
        v_edges = np.linspace(-self.height / 2.0, self.height / 2.0, height_px + 1)
        black = np.zeros((height_px, width_px))
        for tag in self.tags:
            dark = 1.0 - cv2.aruco.generateImageMarker(dictionary(), tag.id, TAG_CELLS, borderBits=1) / 255.0
            left, top = np.asarray(tag.centre) - tag.side / 2.0
            cells = np.arange(TAG_CELLS + 1) * (tag.side / TAG_CELLS)
            black += _overlaps(v_edges, top + cells) @ dark @ _overlaps(u_edges, left + cells).T
        grey = np.round(255.0 * (1.0 - np.clip(black, 0.0, 1.0))).astype(np.uint8)
        return np.repeat(grey[:, :, None], 3, axis=2)


def _overlaps(texel_edges: np.ndarray, cell_edges: np.ndarray) -> np.ndarray:
    """(texels, cells): the share of each texel interval that each cell interval covers (1-D)."""
    low = np.maximum(texel_edges[:-1, None], cell_edges[None, :-1])
    high = np.minimum(texel_edges[1:, None], cell_edges[None, 1:])
    return np.clip(high - low, 0.0, None) / np.diff(texel_edges)[:, None]


@dataclass(frozen=True)
class TagFeature:
    """A feature point printed as the point ``uv`` (m, tag coordinates) of tag ``tag`` on sheet ``sheet``."""

    sheet: int
    tag: int
    uv: tuple[float, float]


def largest_tag(spacing: float, margin: float) -> float:
    """The largest tag side whose quiet zone keeps ``spacing`` (m, centre to centre, Chebyshev) to the next
    tag's black border and ``margin`` (m, centre to the sheet's edge) to the edge:
    s + q <= spacing and s / 2 + q <= margin, with q = s / TAG_CELLS."""
    q = QUIET_CELLS / TAG_CELLS
    return float(min(spacing / (1.0 + q), margin / (0.5 + q)))
