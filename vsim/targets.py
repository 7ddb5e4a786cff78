"""The four targets: feature points in the body frame, bounding radius, self-occlusion, looks.

Each target knows its feature points ``points`` (N, 3) in its own body frame, a
label and a display colour per feature (for plots and videos), the radius ``rho`` of a sphere
about the body origin that contains every feature, which features a camera can
see without the body itself in the way (:meth:`Target.unoccluded`, from the
body's :class:`OccludingPlanes`), how it looks as a lab would make it (:meth:`Target.geoms`: its body
and the sheets printed with fiducial tags that carry the face's, the pyramid's and the point cloud's
features, or the marked sphere's printed mark and arrow; turned into MuJoCo geometry by
``vsim.sim.scene``), and which tag point each feature is (:attr:`Target.tag_features`,
``vsim.prints``). Lengths are in metres.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from vsim.math.se3 import Pose
from vsim.prints import SHEET_THICKNESS, Sheet, Tag, TagFeature, largest_tag, quiet_zone

#: Feature display colours (RGB, 0-255) for plots and videos.
FEATURE_COLOURS = np.array(
    [
        [255, 0, 0],
        [0, 255, 0],
        [0, 0, 255],
        [255, 255, 0],
        [255, 0, 255],
        [0, 255, 255],
        [255, 64, 0],
        [64, 0, 255],
    ],
    dtype=np.uint8,
)
BODY_RGBA = (0.55, 0.55, 0.6, 1.0)
#: The pyramid's body: white card, as its printed sheets.
CARD_RGBA = (0.92, 0.92, 0.9, 1.0)
#: The marked sphere: matte orange (its outline is found by colour), its mark and arrow printed black.
SPHERE_RGBA = (0.95, 0.55, 0.15, 1.0)
INK_RGBA = (0.05, 0.05, 0.05, 1.0)


@dataclass(frozen=True)
class Geom:
    """A drawing primitive in the target's body frame (MuJoCo sizes and conventions), named.

    ``kind`` is 'box', 'sphere', 'cylinder' or 'mesh'; ``normal`` orients a
    cylinder's axis; ``vertices`` is for meshes; ``sheet`` is the printed sheet a
    textured plate draws (its vertices are the plate's, ``Sheet.plate_vertices``).
    """

    name: str
    kind: str
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    rgba: tuple[float, float, float, float] = BODY_RGBA
    vertices: np.ndarray | None = None
    sheet: Sheet | None = None


def tag_sheet(name: str, centre: tuple[float, float, float], tag_id: int, side: float) -> Sheet:
    """A card facing the body's -z carrying one tag of id ``tag_id`` centred on ``centre``, with its quiet zone.

    One card per tag keeps every cell edge on a texel edge of the card's texture at each of the GPU's
    mipmap levels down to a texel per cell (:meth:`Sheet.texture_size`): tags sharing one texture sit at
    offsets that are no whole number of cells, and the mipmaps' averages then shift some of their edges by
    up to a texel (0.3 px at 1 m for the face's tags, measured).
    """
    card = side + 2.0 * quiet_zone(side)
    return Sheet(name, centre, (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), card, card, (Tag(tag_id, side, (0.0, 0.0)),))


def sheet_geom(sheet: Sheet) -> Geom:
    """The thin white plate that carries ``sheet``'s print."""
    return Geom(sheet.name, "mesh", (), rgba=(1.0, 1.0, 1.0, 1.0), vertices=sheet.plate_vertices(), sheet=sheet)


@dataclass(frozen=True)
class OccludingPlanes:
    """A convex body's self-occlusion of its features, as planes of its surface.

    Plane j passes through ``points[j]`` with outward unit normal ``normals[j]`` and
    holds the features where ``incidence[j]`` is True. A feature on no plane is
    never hidden; a feature on some planes is seen iff the camera's pinhole c lies
    more than ``offsets[j]`` outside one of them: (c - points[j]) . normals[j] >
    offsets[j] (body frame).
    """

    points: np.ndarray  # (P, 3)
    normals: np.ndarray  # (P, 3)
    offsets: np.ndarray  # (P,)
    incidence: np.ndarray  # (P, N) bool

    @classmethod
    def single(cls, normal, offset: float, num_features: int) -> "OccludingPlanes":
        """One plane through the body origin holding every feature."""
        return cls(
            _read_only(np.zeros((1, 3))),
            _read_only(np.array([normal], dtype=float)),
            _read_only(np.array([offset], dtype=float)),
            _read_only(np.ones((1, num_features), dtype=bool)),
        )

    @classmethod
    def none(cls, num_features: int) -> "OccludingPlanes":
        """Nothing hides any feature."""
        empty = _read_only(np.zeros((0, 3)))
        return cls(empty, empty, _read_only(np.zeros(0)), _read_only(np.zeros((0, num_features), dtype=bool)))

    @cached_property
    def levels(self) -> np.ndarray:
        """(P,) points[j] . normals[j] + offsets[j]: the pinhole c is outside plane j iff c . normals[j] > this."""
        return np.sum(self.points * self.normals, axis=1) + self.offsets

    @cached_property
    def _incidence(self) -> np.ndarray:
        return self.incidence.astype(float)

    @cached_property
    def never_hidden(self) -> np.ndarray:
        """(N,) the features on no plane."""
        return ~self.incidence.any(axis=0)

    def unoccluded(self, target_in_camera: Pose) -> np.ndarray:
        """(..., N) True where no plane of the body hides the feature from the camera pinhole."""
        camera_in_body = -np.einsum("...ji,...j->...i", target_in_camera.R, target_in_camera.d)  # -R^T d
        outside = (camera_in_body @ self.normals.T > self.levels).astype(float)  # (..., planes)
        return self.never_hidden | (outside @ self._incidence > 0.0)


class Target(ABC):
    kind: str
    description: str

    @property
    @abstractmethod
    def points(self) -> np.ndarray:
        """Feature points (N, 3) in the body frame."""

    @property
    def num_features(self) -> int:
        return len(self.points)

    @property
    def labels(self) -> list[str]:
        return [f"p{i}" for i in range(self.num_features)]

    @property
    def colours(self) -> np.ndarray:
        """(N, 3) uint8: each feature's display colour (plots, videos)."""
        return FEATURE_COLOURS[np.arange(self.num_features) % len(FEATURE_COLOURS)]

    @property
    def sheets(self) -> tuple[Sheet, ...]:
        """The printed sheets carrying the features' tags (none for the marked sphere)."""
        return ()

    @property
    def tag_features(self) -> tuple[TagFeature, ...]:
        """Which tag point each feature is, in feature order (empty for the marked sphere)."""
        return ()

    @cached_property
    def tag_corners(self) -> np.ndarray:
        """(T, 4, 3) every printed tag's corners in the body frame, tags in sheet order, corners in OpenCV's
        order (the rows of ``vsim.vision.fiducials.TagLayout``); (0, 4, 3) for the marked sphere."""
        corners = [sheet.to_body(tag.corners()) for sheet in self.sheets for tag in sheet.tags]
        return _read_only(np.array(corners, dtype=float).reshape(-1, 4, 3))

    @cached_property
    def rho(self) -> float:
        """Radius of a sphere about the body origin containing every feature. The sphere model's centre is the
        body origin (c(H)'s d), so this is the largest |p_i|, not paper 001 Sec. V's smallest sphere containing
        the points (centred elsewhere): for the cloud delta_x 0.2, delta_z 1 it is 1.118 scale against 1.025
        (9% larger), well inside the 2x error in rho the paper's law tolerates."""
        return float(np.max(np.linalg.norm(self.points, axis=1)))

    @property
    def print_radius(self) -> float:
        """Radius of a sphere about the body origin containing every feature and every corner of its printed tags:
        what a rendered camera must see of the target. rho where the tags lie inside it (the four-point face's
        corner tags), more where a tag is centred on its feature."""
        corners = self.tag_corners.reshape(-1, 3)
        return max(self.rho, float(np.max(np.linalg.norm(corners, axis=1)))) if len(corners) else self.rho

    @property
    @abstractmethod
    def occluding_planes(self) -> OccludingPlanes:
        """The planes of the body that can hide its features."""

    def unoccluded(self, target_in_camera: Pose) -> np.ndarray:
        """(N,) True where the body itself does not hide the feature from the camera pinhole."""
        return self.occluding_planes.unoccluded(target_in_camera)

    @abstractmethod
    def geoms(self) -> list[Geom]:
        """Body and marker primitives in the body frame."""

    @abstractmethod
    def scaled(self, factor: float) -> "Target":
        """The same target with every length scaled (for a controller's wrong size estimate)."""


def _read_only(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


def _chebyshev_spacing(points: np.ndarray) -> float:
    """The smallest max(|dx|, |dy|) between two of the points (P, 2): how close two axis-aligned squares
    centred on them may get."""
    gaps = np.abs(points[:, None, :] - points[None, :, :]).max(axis=-1)
    return float(gaps[~np.eye(len(points), dtype=bool)].min())


def _millimetres(length: float) -> float:
    """``length`` (m) rounded down to a whole millimetre (a printable size)."""
    return math.floor(length * 1000.0 + 1e-9) / 1000.0


#: The marked sphere's printed mark and arrow along the tangent at b, as fractions of the arrow's reach
#: tan(arrow_angle) rho: the mark a dash over [-0.2, 0.2], the arrow a bar over [0.42, 1]; the arrow
#: twice as wide as the dash (how the detector tells them apart: widths across the same line shrink
#: alike when seen obliquely), covering 2.9 times its area (how it tells two prints from a broken-up one).
_DASH_HALF_LENGTH, _ARROW_START = 0.2, 0.42
_DASH_HALF_WIDTH, _ARROW_HALF_WIDTH = 0.04, 0.08  # in units of rho
_BAR_HALF_THICKNESS = 2e-4  # in units of rho: a thin bar, as a thick one's side faces bias its centroid


class TagPerFeature(Target):
    """A target whose every feature is a point of a printed tag of its own: tag ``index`` on a card of its own
    (:func:`tag_sheet`, side ``tag_side``), the card in the feature's plane z, its centre at the feature plus
    ``_tag_offsets`` (N, 2) along x and y (each subclass says where and why)."""

    tag_side: float
    _tag_offsets: np.ndarray

    @cached_property
    def sheets(self) -> tuple[Sheet, ...]:
        centres = self.points.copy()
        centres[:, :2] += self._tag_offsets
        return tuple(tag_sheet(f"print_{index}", tuple(map(float, centre)), index, self.tag_side) for index, centre in enumerate(centres))

    @cached_property
    def tag_features(self) -> tuple[TagFeature, ...]:
        """Each feature as the point of its tag's plane ``-_tag_offsets`` from the tag's centre."""
        return tuple(TagFeature(index, 0, tuple(map(float, -offset))) for index, offset in enumerate(self._tag_offsets))


@dataclass(frozen=True)
class MarkedSphere(Target):
    """Paper 001 Sec. II: sphere of radius rho, mark b = -rho e3, arrow a = e2 at b.

    The sphere is matte orange; the mark and the arrow are printed black, on the tangent line
    {b + t rho e2} of the sphere at b, as thin flat bars in the tangent plane (stickers): the mark is a
    short dash centred on b,
    the arrow a longer bar from it out to t = tan(``arrow_angle``) (the arrow's
    reach as the angle it subtends at the sphere's centre); the arrow's feature
    point is the bar's centre. So the chord from the mark to the arrow point is
    along e2, and eq. (5) gives q2 = Gamma_q1 pi(arrow point) exactly, and the
    sphere never hides either marker while the mark's tangent plane faces the
    camera (eq. 8). Bars, not discs: the across-the-arrow centroid error of a
    bar is half a disc's or less (its long edges average the pixel steps), and q2
    is that error over the chord. The arrow floats off
    the sphere (up to rho (sqrt(1 + tan^2) - 1) at its tip); ``rho`` is the
    sphere's radius, the paper's rho, not a bound on the arrow.
    """

    radius: float = 0.1
    arrow_angle: float = 0.6
    kind: str = field(default="marked_sphere", init=False)
    description: str = field(
        default="sphere of radius rho with a mark at -rho e3 and an arrow along e2 (paper 001)",
        init=False,
    )

    @property
    def arrow_reach(self) -> float:
        """tan(arrow_angle): where the arrow ends along the tangent at b, in units of rho."""
        return float(np.tan(self.arrow_angle))

    @property
    def print_extent(self) -> float:
        """The farthest point of the prints from the sphere's centre, in units of rho: the arrow's far corners,
        sqrt(1 + tan^2 + w^2) (w its half width); the prints lie within the sphere of this radius about it."""
        return float(np.sqrt(1.0 + self.arrow_reach**2 + _ARROW_HALF_WIDTH**2))

    @cached_property
    def points(self) -> np.ndarray:
        """The mark b and the arrow bar's centre, on the tangent at b along e2."""
        arrow_centre = 0.5 * (_ARROW_START + 1.0) * self.arrow_reach
        return _read_only(self.radius * np.array([[0.0, 0.0, -1.0], [0.0, arrow_centre, -1.0]]))

    @property
    def labels(self) -> list[str]:
        return ["mark", "arrow"]

    @property
    def rho(self) -> float:
        return self.radius

    @cached_property
    def occluding_planes(self) -> OccludingPlanes:
        """Both markers are seen iff the mark's outward normal faces the camera (eq. 8, nu > 0): they lie
        in the tangent plane at b = -rho e3, which the sphere stays behind: c . (-e3) > rho."""
        return OccludingPlanes.single((0.0, 0.0, -1.0), self.radius, self.num_features)

    def geoms(self) -> list[Geom]:
        body = Geom("sphere", "sphere", (self.radius,), rgba=SPHERE_RGBA)
        reach = self.arrow_reach
        bars = {
            "mark": (-_DASH_HALF_LENGTH * reach, _DASH_HALF_LENGTH * reach, _DASH_HALF_WIDTH),
            "arrow": (_ARROW_START * reach, reach, _ARROW_HALF_WIDTH),
        }
        prints = [Geom(name, "mesh", (), vertices=self._tangent_bar(*bar), rgba=INK_RGBA) for name, bar in bars.items()]
        return [body, *prints]

    def _tangent_bar(self, start: float, end: float, half_width: float) -> np.ndarray:
        """Corners of a thin bar over [start, end] rho along e2, ``half_width`` rho to each side, on the
        tangent plane at b, its underside 0.01 mm above b (the sphere curves away from it everywhere else)."""
        r = self.radius
        underside = -r * (1.0 + 0.5e-4)
        z = (underside, underside - 2.0 * _BAR_HALF_THICKNESS * r)
        return np.array(
            [[x, y, h] for x in (-half_width * r, half_width * r) for y in (start * r, end * r) for h in z]
        )

    def scaled(self, factor: float) -> "MarkedSphere":
        return MarkedSphere(radius=self.radius * factor, arrow_angle=self.arrow_angle)


@dataclass(frozen=True)
class PolyhedronFace(TagPerFeature):
    """Paper 000: N >= 4 coplanar features on one face of a box, body z-axis into the body.

    The features lie on a circle of radius ``feature_radius`` in the face z = 0,
    evenly from 45 deg (angles pi/4 + 2 pi k / N from +x toward +y; for N = 4, the
    corners of an axis-aligned square of half-diagonal ``feature_radius``). The box is ``2 half_x`` by ``2 half_y``
    and ``depth`` deep, behind the face (z > 0).
    """

    feature_radius: float = 0.1
    num_points: int = 4
    half_x: float = 0.12
    half_y: float = 0.12
    depth: float = 0.1
    kind: str = field(default="polyhedron_face", init=False)
    description: str = field(
        default="coplanar features on one face of a box, z into the body (paper 000)", init=False
    )

    def __post_init__(self) -> None:
        if self.num_points < 4:
            raise ValueError("polyhedron_face needs num_points >= 4")

    @cached_property
    def points(self) -> np.ndarray:
        angles = np.pi / 4 + 2 * np.pi * np.arange(self.num_points) / self.num_points
        r = self.feature_radius
        return _read_only(np.column_stack([r * np.cos(angles), r * np.sin(angles), np.zeros(self.num_points)]))

    @property
    def face_normal(self) -> np.ndarray:
        """Outward normal of the feature face, in the body frame."""
        return np.array([0.0, 0.0, -1.0])

    @cached_property
    def occluding_planes(self) -> OccludingPlanes:
        """The feature face: every feature is seen iff the pinhole is outside it, paper 000's facing condition
        T . r3 > 0 (:meth:`vsim.math.face_chart.FaceChart.facing`), 1e-9 m clear of the plane."""
        return OccludingPlanes.single(self.face_normal, 1e-9, self.num_features)

    @property
    def corner_tags(self) -> bool:
        """Four features (the corners of a square): each is the outer corner of a tag that lies inside the
        square, so the tags are in the image wherever the features are (the image is convex). Otherwise
        each feature is a tag's centre."""
        return self.num_points == 4

    @cached_property
    def tag_side(self) -> float:
        """The printed tags' side, the largest that keeps a quiet zone between tags (and, centred tags, to
        the face's edges), rounded down to a millimetre: 0.065 m for the default face's corner tags."""
        if self.corner_tags:
            return _millimetres(float(np.abs(self.points[0, 0])) / (1.0 + 0.5 * quiet_zone(1.0)))
        margin = np.min(np.minimum(self.half_x - np.abs(self.points[:, 0]), self.half_y - np.abs(self.points[:, 1])))
        return _millimetres(largest_tag(_chebyshev_spacing(self.points[:, :2]), float(margin)))

    @cached_property
    def _tag_offsets(self) -> np.ndarray:
        """(N, 2) each tag's centre minus its feature: half a side inwards along x and y for corner tags."""
        if self.corner_tags:
            return -np.sign(self.points[:, :2]) * self.tag_side / 2.0
        return np.zeros((self.num_points, 2))

    def geoms(self) -> list[Geom]:
        """The white box behind the face (its front half a card's thickness behind the printed plane) and the
        tags' cards."""
        front = 0.5 * SHEET_THICKNESS
        box = Geom("body", "box", (self.half_x, self.half_y, (self.depth - front) / 2), (0.0, 0.0, (self.depth + front) / 2), rgba=CARD_RGBA)
        return [box, *map(sheet_geom, self.sheets)]

    def scaled(self, factor: float) -> "PolyhedronFace":
        return PolyhedronFace(
            self.feature_radius * factor,
            self.num_points,
            self.half_x * factor,
            self.half_y * factor,
            self.depth * factor,
        )


@dataclass(frozen=True)
class TruncatedPyramid(TagPerFeature):
    """Paper 002 Sec. 4: the 8 vertices of a frustum; frame at the upper face's centroid.

    X1 = (+-a1, +-b1, 0) is the upper (smaller) face, X2 = (+-a2, +-b2, c) the
    larger one. The paper prints -c for X2, which puts the larger face on the
    camera side; vsim puts it behind the upper face (z into the body, away from
    the camera), so the frustum is seen from its small end.
    """

    a1: float = 0.12
    b1: float = 0.12
    a2: float = 0.14
    b2: float = 0.14
    c: float = 0.04
    kind: str = field(default="truncated_pyramid", init=False)
    description: str = field(
        default="8 vertices of a truncated pyramid, upper face at z = 0 (paper 002)", init=False
    )

    def __post_init__(self) -> None:
        if not (0 < self.a1 < self.a2 and 0 < self.b1 < self.b2 and self.c > 0):
            raise ValueError("truncated_pyramid needs 0 < a1 < a2, 0 < b1 < b2 and c > 0")

    @cached_property
    def points(self) -> np.ndarray:
        signs_x = np.array([1.0, 1.0, -1.0, -1.0])
        signs_y = np.array([1.0, -1.0, -1.0, 1.0])
        upper = np.column_stack([self.a1 * signs_x, self.b1 * signs_y, np.zeros(4)])
        lower = np.column_stack([self.a2 * signs_x, self.b2 * signs_y, np.full(4, self.c)])
        return _read_only(np.vstack([upper, lower]))

    @property
    def labels(self) -> list[str]:
        return [f"x1_{i}" for i in range(4)] + [f"x2_{i}" for i in range(4)]

    @cached_property
    def _faces(self) -> list[tuple[np.ndarray, np.ndarray, list[int]]]:
        """(point on face, outward normal, vertex indices) for the 6 faces."""
        pts = self.points
        centroid = pts.mean(axis=0)
        faces = [[0, 1, 2, 3], [4, 5, 6, 7]] + [[i, (i + 1) % 4, 4 + (i + 1) % 4, 4 + i] for i in range(4)]
        out = []
        for idx in faces:
            a, b, c = pts[idx[0]], pts[idx[1]], pts[idx[2]]
            n = np.cross(b - a, c - a)
            n /= np.linalg.norm(n)
            if n @ (a - centroid) < 0:
                n = -n
            out.append((a, n, idx))
        return out

    @cached_property
    def occluding_planes(self) -> OccludingPlanes:
        """A vertex of a convex body is seen iff one of its incident faces has the pinhole on its outer side."""
        incidence = np.zeros((len(self._faces), self.num_features), dtype=bool)
        for row, (_, _, idx) in zip(incidence, self._faces):
            row[idx] = True
        return OccludingPlanes(
            _read_only(np.array([point for point, _, _ in self._faces])),
            _read_only(np.array([normal for _, normal, _ in self._faces])),
            _read_only(np.zeros(len(self._faces))),
            _read_only(incidence),
        )

    @cached_property
    def tag_side(self) -> float:
        """The printed tags' side: four fit on the upper face, each in its quarter with a quiet zone to the
        face's edges and between neighbours (s + 1.5 s / 6 <= min(a1, b1)): 0.096 m for paper 002's pyramid."""
        return _millimetres(min(self.a1, self.b1) / (1.0 + 1.5 * quiet_zone(1.0)))

    @cached_property
    def _tag_offsets(self) -> np.ndarray:
        """(8, 2) each feature's tag centre minus the feature (x, y). X1's tags lie inside the upper face, a
        quiet zone in from its edges (the card's side faces beyond an edge are no quiet zone), X2's on the
        base board diagonally outside the frustum's foot, a quiet zone out from it; each vertex is the
        point a quiet zone beyond its tag's corner nearest to it, along x and y (the homography of the
        tag's plane carries it there exactly)."""
        inset = self.tag_side / 2.0 + quiet_zone(self.tag_side)
        outward = np.sign(self.points[:, :2])
        return np.concatenate([-outward[:4], outward[4:]]) * inset

    def body_vertices(self) -> np.ndarray:
        """The drawn frustum: its vertices, the upper face sunk half a sheet's thickness into the printed
        sheet's plate (so the sheet, not the body, shows there)."""
        lift = np.zeros((8, 3))
        lift[:4, 2] = 0.5 * SHEET_THICKNESS
        return np.asarray(self.points) + lift

    def geoms(self) -> list[Geom]:
        body = Geom("body", "mesh", (), rgba=CARD_RGBA, vertices=self.body_vertices())
        return [body, self.base_board(), *map(sheet_geom, self.sheets)]

    def base_board(self) -> Geom:
        """The white board under the frustum that carries X2's cards, its face half a card's thickness behind
        X2's plane, reaching a quiet zone beyond the cards."""
        reach = self.tag_side + 2.0 * quiet_zone(self.tag_side)
        half = (self.a2 + reach + quiet_zone(self.tag_side), self.b2 + reach + quiet_zone(self.tag_side), 0.5 * SHEET_THICKNESS)
        return Geom("board", "box", half, (0.0, 0.0, self.c + SHEET_THICKNESS), rgba=CARD_RGBA)

    def scaled(self, factor: float) -> "TruncatedPyramid":
        return TruncatedPyramid(*(factor * v for v in (self.a1, self.b1, self.a2, self.b2, self.c)))


@dataclass(frozen=True)
class PointCloud(TagPerFeature):
    """Paper 001 eq. (43): six isolated points, scaled by ``scale`` metres.

    P = scale * [[0, 0, -dx, -dx, dx, dx], [-1/2, 1/2, -1, 1, 1, -1], [-dz, -dz, 0, 0, 0, 0]].
    Each point is a point of a tag printed on a small card facing the camera side (-z), floating free; the
    analytic sensor lets nothing occlude them (a nearer card can hide part of a farther tag seen
    obliquely: the rendered camera then misses that tag). The cards are laid out to keep the two nearer
    ones (the first two points, dz nearer) off the four farther tags (:attr:`_tag_offsets`).
    """

    delta_x: float = 0.5
    delta_z: float = 0.5
    scale: float = 0.1
    kind: str = field(default="point_cloud", init=False)
    description: str = field(
        default="six free points of paper 001 eq. (43) with delta_x, delta_z", init=False
    )

    @cached_property
    def points(self) -> np.ndarray:
        dx, dz = self.delta_x, self.delta_z
        P = np.array(
            [
                [0.0, 0.0, -dx, -dx, dx, dx],
                [-0.5, 0.5, -1.0, 1.0, 1.0, -1.0],
                [-dz, -dz, 0.0, 0.0, 0.0, 0.0],
            ]
        )
        return _read_only(self.scale * P.T)

    @cached_property
    def occluding_planes(self) -> OccludingPlanes:
        return OccludingPlanes.none(self.num_features)

    @cached_property
    def tag_side(self) -> float:
        """The printed tags' side: at most half the scale, and short enough that the farther pairs, 2 dx
        scale apart along x, keep a quiet zone between their cards, s (1 + 2 q) <= 2 dx scale; in whole
        6 mm, so that its quiet zone and the cards' offsets (:attr:`_tag_offsets`) are whole millimetres
        (0.048 m for the default cloud), or whole millimetres below 6 mm."""
        largest = min(self.scale / 2.0, 2.0 * self.delta_x * self.scale / (1.0 + 2.0 * quiet_zone(1.0)))
        return 6e-3 * math.floor(largest / 6e-3 + 1e-9) if largest >= 6e-3 else _millimetres(largest)

    @cached_property
    def _tag_offsets(self) -> np.ndarray:
        """(6, 2) each tag's centre minus its point, along y. The nearer pair's tags move two quiet zones (a
        third of a side) towards each other, or less where their cards would overlap, and the farther tags a
        quiet zone outwards: seen square on, a nearer card of the default cloud clears the black of the
        farther tags beside it by 18 mm along y, where centred tags of the former 0.042 m side cleared them
        by 1 mm (a nearer card hid a corner of a farther tag once the view was 5 deg off the cloud's axis).
        Every point stays inside its tag, at most a third of a side from its centre."""
        quiet = quiet_zone(self.tag_side)
        y = self.points[:, 1]
        nearer = np.arange(self.num_features) < 2
        towards_axis = np.minimum(2.0 * quiet, np.abs(y) - (0.5 * self.tag_side + quiet))
        shift_y = np.sign(y) * np.where(nearer, -towards_axis, quiet)
        return np.stack([np.zeros_like(shift_y), shift_y], axis=-1)

    def geoms(self) -> list[Geom]:
        return list(map(sheet_geom, self.sheets))

    def scaled(self, factor: float) -> "PointCloud":
        return PointCloud(self.delta_x, self.delta_z, self.scale * factor)


TARGETS: dict[str, type[Target]] = {
    "marked_sphere": MarkedSphere,
    "polyhedron_face": PolyhedronFace,
    "truncated_pyramid": TruncatedPyramid,
    "point_cloud": PointCloud,
}


def make_target(kind: str, **params) -> Target:
    if kind not in TARGETS:
        raise ValueError(f"target.type: unknown target '{kind}'; accepted: {', '.join(TARGETS)}")
    return TARGETS[kind](**params)
