"""Paper 001 Sec. II from an image: y = (Q, lambda, s) of the marked sphere.

The sphere is matte orange against the grey backdrop; its mark and arrow are printed black on it
(vsim.targets.MarkedSphere).

* Silhouette. The sphere's pixels are those of its colour (on HSV: saturated, and of some chroma, so that
  its shade stays orange however the camera's gamma darkens it); the silhouette is the largest outer contour
  of them (``cv2.findContours``), filled (``cv2.drawContours``), so the printed marks inside it count as
  sphere; a print that reaches the limb notches it (its edge points there are outliers the circle fit
  drops). Frame to frame it is looked for in the box around its last silhouette (grown by a quarter of its
  size and 8 px), in the whole image when it is not found there or reaches a side of the box within the image.
* Outline. The edge points are the midpoints between each inside and outside pixel pair of the filled
  silhouette along rows and columns (the 0.5 level of the bilinearly interpolated mask): for the fast,
  aliased render the true edge lies anywhere between the two pixel centres, so the midpoint is unbiased.
  A silhouette cut by the image's border gives the part of the outline in view (the border is no edge); it
  is read while that part goes round at least half of its circle (``max_outline_gap_deg``).
* Circle on the image sphere. Back-projected to unit rays r_i with the camera *estimate*, the outline
  is the circle {r : s . r = sqrt(1 - lambda^2)}, a plane section of the image sphere (eq. 6: lambda =
  rho / ||d||, s = d / ||d||). The plane is fitted by total least squares (s the normal minimising the
  scatter of s . r_i about its mean), with outliers rejected and refit; an outline whose inliers scatter
  more than ``max_outline_rms_px`` about their circle is no circle, and y is not read.
* Mark and arrow. The dark pixels near the silhouette's convex hull, on the sphere or beyond its limb no farther
  than a print can float (the prints are flat stickers in the tangent plane at b; dark against the backdrop's
  own brightness, so that the camera's exposure and gamma move both alike), in connected blobs (``cv2.connectedComponentsWithStats``);
  the two largest are the mark and the arrow, told apart by their widths across the line through both (the
  arrow is twice as wide; their areas must differ as the prints' do), each located by its darkness-weighted
  centroid (``cv2.moments``). q1 = pi(b) is the ray of the mark's centroid (eq. 10). Both prints are thin bars on
  the tangent line of the sphere at b along e2, so the arrow bar's centroid lies on the image of the
  arrow's line: its ray is that of a point p = b + t a, and q2 = Gamma_q1 pi(p) / |.| by eq. (5), needing
  neither lambda nor s (:func:`vsim.math.sphere_map.mark_arrow_frame`); q3 = q1 x q2 (eq. 11). A centroid is the
  image of the print's centre only as far as perspective keeps the print's shape: within 0.9 px of the projected
  feature from 0.45 m out, 2.6 px at 0.3-0.45 m, 8 px at 0.2-0.3 m (an arrow bar reaching past the limb, seen
  close; paper 001's starts are 0.4-1.0 m away).
* Without an image (the analytic sensor under calibration error),
  :func:`sphere_through_estimate` reads y the same way from the exact outline and marks.

:func:`sphere_features`, :func:`fit_circle` and :func:`sphere_through_estimate` work over a
leading batch axis (one row per view); :class:`SphereMeter` measures one image.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np

from vsim.camera import Camera
from vsim.math.sphere_map import SphereImage, mark_arrow_frame, masked_image
from vsim.targets import MarkedSphere

OUTLINE_POINTS = 64  # points of the exact outline imaged for sphere_through_estimate


@dataclass(frozen=True)
class OutlineSettings:
    min_saturation: int = 100  # HSV (OpenCV's 0-255 scale): the orange sphere, lit or in shade
    #: The sphere's pixels have at least this chroma, max - min of R, G, B (= S V / 255): colour, not brightness,
    #: so that a gamma under 1, which darkens the shaded side, keeps it orange. Over 40 of scripts/study_vision.py's
    #: sphere poses its 0.1st percentile is 62 under the scene's lights, 30 at gamma 0.6; the black ink's is 0, and
    #: image noise 3 gives it a chroma of 20 (the range of three noisy channels) in 1.3e-5 of its pixels.
    min_chroma: int = 20
    min_points: int = 40  # fewer edge points: no fit
    #: The outline's inlier points must go round its circle with no gap wider than this (deg, about the circle's
    #: centre s): a sphere cut by the image's border is read from the arc in view while that arc is at least half
    #: the circle (a shorter arc leaves lambda and s ill-determined); a print notches the outline by far less.
    max_outline_gap_deg: float = 180.0
    outlier_px: float = 1.0  # residuals beyond max(this, 3 sigma) (px, on the image plane) are dropped
    #: The inliers' RMS distance from their circle (px) is at most this, or the outline is no circle: a disc's
    #: pixel edge scatters 0.23-0.31 px about it (30 poses at 0.12-1.4 m); a camera 0.19 m from the sphere, its
    #: prints cutting into the limb, gave 41 px with every point an inlier (the 3-sigma bound widens with the
    #: scatter), and lambda 0.250 for 0.526, read as measured.
    max_outline_rms_px: float = 1.0
    min_print_area: int = 2  # px: a smaller dark blob is not a print
    #: The printed arrow covers 2.9 times the mark's area (vsim.targets: 0.58 by 0.16 rho against 0.4 by 0.08, along
    #: by across the tangent), a ratio any view of their common tangent plane keeps up to perspective (median 2.9,
    #: 1st percentile 2.2 over scripts/study_vision.py's poses, seeds 0 and 1); two blobs nearer in size are not the
    #: two prints (an edge-on arrow broken up).
    min_arrow_to_mark_area: float = 1.5
    #: The mark b lies on the sphere's visible face, so its image is inside the outline: a "mark" farther out than
    #: this (px) is a piece of the arrow, which floats off the sphere (an edge-on view).
    mark_off_outline_px: float = 1.5
    #: Ink is darker than this fraction of the median HSV value of the backdrop around the sphere: under the scene's
    #: lights the black print renders at 0.14 of it, under exposures 0.5-2 and gammas 1-2.2 at most 0.40 (gamma
    #: lifts the dark), and the backdrop's darkest texture at 0.6 of it or more.
    ink_fraction: float = 0.5
    #: A print lies in the image of the sphere print_extent rho about the centre (:func:`print_float_off`: beyond the
    #: outline by 0.21 of its image radius for the default arrow far off, 2.1 at lambda 0.8; 0.29 at most measured
    #: over 400 of scripts/study_vision.py's poses): a blob reaching farther than this many times that, plus
    #: float_off_px, is no print (the sphere's shadow on the backdrop, which a gamma under 1 darkens to ink).
    float_off_factor: float = 2.0
    float_off_px: float = 3.0
    #: A third blob of ink of at least this fraction of the second largest's area could be either print (the mark
    #: covers a third of the arrow): the view is ambiguous, and not read. Over scripts/study_vision.py's sphere
    #: poses a third blob is never seen but under a lens (2-3 px beside prints of 30 px and more) and a gamma with
    #: shadows (the shadow's crescent beside the limb: 0.3-0.85 of the second).
    ambiguous_fraction: float = 0.2


@dataclass(frozen=True)
class CircleFit:
    """The outline's circle on the image sphere: lambda, s, and the fit's quality."""

    radius: float  # lambda
    centre: np.ndarray  # s
    rms: float  # rms angular distance (rad) of the inlier rays from the fitted circle
    inliers: int
    gap: float  # the widest angle (rad) about s between consecutive inlier rays: 2 pi less the arc they cover


def circle_basis(centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (..., 3) completing the unit vectors ``centre`` (..., 3) to right-handed orthonormal
    frames: the plane of a circle about s."""
    helper = np.eye(3)[np.argmin(np.abs(centre), axis=-1)]  # the axis least along s
    first = np.cross(centre, helper)
    first /= np.linalg.norm(first, axis=-1, keepdims=True)
    return first, np.cross(centre, first)


def widest_gap(rays: np.ndarray, centre: np.ndarray) -> float:
    """The widest angle (rad) about the unit vector ``centre`` between consecutive rays (M, 3) around it."""
    first, second = circle_basis(centre)
    around = np.sort(np.arctan2(rays @ second, rays @ first))
    return float(np.max(np.diff(around, append=around[0] + 2.0 * np.pi)))


def fit_circle(rays: np.ndarray, used: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Total least squares planes s . r = c to unit rays (n, M, 3): (s (n, 3), c (n,)) with |s| = 1, c >= 0.

    s is the eigenvector of the rays' scatter sum_i (r_i - m)(r_i - m)^T about their mean m with the
    smallest eigenvalue (np.linalg.eigh, batched), c = s . m. ``used`` (n, M) picks the rays each
    row fits (all by default). A row with a non-finite used ray gives NaN.
    """
    rays = np.asarray(rays, dtype=float)
    used = np.ones(rays.shape[:-1], dtype=bool) if used is None else np.asarray(used, dtype=bool)
    finite = np.all(np.isfinite(rays) | ~used[..., None], axis=(-2, -1))
    weights = used.astype(float)
    rays = np.where(used[..., None], rays, 0.0)
    mean = np.einsum("...m,...mi->...i", weights, rays) / np.sum(weights, axis=-1)[..., None]
    centred = (rays - mean[..., None, :]) * weights[..., None]
    scatter = np.einsum("...mi,...mj->...ij", centred, centred)
    scatter = np.where(finite[..., None, None], scatter, np.eye(3))  # eigh fails on NaN
    normal = np.linalg.eigh(scatter)[1][..., :, 0]  # eigenvalues in ascending order
    offset = np.einsum("...i,...i->...", normal, mean)
    sign = np.where(offset < 0.0, -1.0, 1.0)
    return np.where(finite[..., None], sign[..., None] * normal, np.nan), np.where(finite, sign * offset, np.nan)


def fit_image_circle(rays: np.ndarray, outlier: float, min_points: int = 3) -> CircleFit | None:
    """Eq. (6) from the outline's rays (M, 3): the plane s . r = sqrt(1 - lambda^2), refit without outliers.

    A residual s . r_i - sqrt(1 - lambda^2) is lambda times the ray's angular distance from the circle;
    rays farther than max(``outlier``, 3 sigma) rad (sigma = 1.2533 times the inliers' mean absolute
    distance) are dropped and the plane refit, until the inliers settle (at most 10 fits).
    """
    rays = np.asarray(rays, dtype=float)
    used = np.ones(len(rays), dtype=bool)
    for _ in range(10):
        if np.count_nonzero(used) < min_points:
            return None
        normal, offset = (field[0] for field in fit_circle(rays[None], used[None]))
        radius = float(np.sqrt(max(0.0, 1.0 - offset * offset)))
        distance = np.abs(rays @ normal - offset) / max(radius, 1e-12)
        sigma = 1.2533 * float(distance[used].mean())
        kept = distance <= max(outlier, 3.0 * sigma)
        if np.array_equal(kept, used):
            break
        used = kept
    rms = float(np.sqrt(np.mean(distance[used] ** 2)))
    return CircleFit(radius, normal, rms, int(np.count_nonzero(used)), widest_gap(rays[used], normal))


def sphere_features(
    mark_pixels: np.ndarray, arrow_pixels: np.ndarray, radius: np.ndarray, centre: np.ndarray, camera: Camera
) -> SphereImage:
    """y = (Q, lambda, s), eq. (12), per row: Q from the mark and arrow pixels (n, 2) through the camera
    (estimate), eqs. (5), (10)-(11); lambda (n,) and s (n, 3) as given.

    NaN rows where a pixel is missing or the two rays coincide (no arrow direction), and where lambda or
    s is NaN.
    """
    radius, centre = np.asarray(radius, dtype=float), np.asarray(centre, dtype=float)
    mark_ray, arrow_ray = camera.pixel_to_ray(mark_pixels), camera.pixel_to_ray(arrow_pixels)
    along = np.einsum("...i,...i->...", mark_ray, arrow_ray)
    distinct = 1.0 - along * along >= 1e-12  # |mark x arrow|^2 of unit rays; False for NaN
    with np.errstate(invalid="ignore", divide="ignore"):  # the rows without a direction, masked below
        Q = mark_arrow_frame(mark_ray, arrow_ray)
    measured = distinct & np.isfinite(radius) & np.all(np.isfinite(centre), axis=-1)
    return masked_image(SphereImage(Q, radius, centre), measured)


def sphere_through_estimate(
    sphere: SphereImage, pixels: np.ndarray, camera: Camera, estimate: Camera
) -> SphereImage:
    """Paper 001's y as the controller reads it: the exact outline (the circle s . r = sqrt(1 - lambda^2)
    on the image sphere, eq. (6)) and mark and arrow pixels (``pixels`` (n, P, 2), features 0 and 1),
    imaged with the true K and back-projected with the estimate.

    OUTLINE_POINTS rays on the circle, those in front of the camera (z > 1e-6), are projected with
    ``camera``, turned into rays with ``estimate`` and fitted by :func:`fit_circle`. The rows where
    ``sphere`` is not measured stay NaN.
    """
    measured = sphere.measured
    centre = np.where(measured[:, None], sphere.centre, [0.0, 0.0, 1.0])  # the unmeasured rows: any finite circle
    radius = np.where(measured, sphere.radius, 0.1)
    first, second = circle_basis(centre)
    angles = np.linspace(0.0, 2.0 * np.pi, OUTLINE_POINTS, endpoint=False)
    ring = np.cos(angles)[:, None] * first[:, None, :] + np.sin(angles)[:, None] * second[:, None, :]  # (n, M, 3)
    rays = (np.sqrt(1.0 - radius**2)[:, None] * centre)[:, None, :] + radius[:, None, None] * ring
    in_front = rays[..., 2] > 1e-6
    rays = np.where(in_front[..., None], rays, [0.0, 0.0, 1.0])  # the others are not fitted
    normal, offset = fit_circle(estimate.pixel_to_ray(camera.project(rays)), used=in_front)
    fitted = sphere_features(pixels[:, 0], pixels[:, 1], np.sqrt(np.maximum(0.0, 1.0 - offset**2)), normal, estimate)
    return masked_image(fitted, measured)


class SphereMeasurement(NamedTuple):
    """One image's reading of the marked sphere: the mark's and the arrow's pixels (2, 2) (NaN rows where
    not found) and y (one row, NaN where any part is missing)."""

    pixels: np.ndarray
    sphere: SphereImage


def sphere_coloured(hsv: np.ndarray, settings: OutlineSettings) -> np.ndarray:
    """uint8 mask (255) of the pixels of the sphere's colour (saturated, of min_chroma or more) in an HSV image."""
    saturated = hsv[..., 1] >= settings.min_saturation
    chroma = hsv[..., 1].astype(np.uint16) * hsv[..., 2] >= 255 * settings.min_chroma  # S V / 255 = max - min
    return (saturated & chroma).astype(np.uint8) * np.uint8(255)


class Silhouette(NamedTuple):
    """The sphere in an HSV image: its colour's mask (255 where coloured), and its largest region filled (uint8
    masks, 1 inside), as seen (the outline: a print reaching the limb notches it) and as its convex hull (where
    the prints are looked for)."""

    coloured: np.ndarray
    filled: np.ndarray
    hull: np.ndarray


def silhouette(hsv: np.ndarray, settings: OutlineSettings) -> Silhouette | None:
    """The sphere's :class:`Silhouette` in an HSV image; None when nothing has its colour."""
    coloured = sphere_coloured(hsv, settings)
    contours, _ = cv2.findContours(coloured, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    largest = max(contours, key=cv2.contourArea)
    filled, hull = np.zeros(coloured.shape, dtype=np.uint8), np.zeros(coloured.shape, dtype=np.uint8)
    cv2.drawContours(filled, [largest], -1, 1, thickness=cv2.FILLED)
    cv2.drawContours(hull, [cv2.convexHull(largest)], -1, 1, thickness=cv2.FILLED)
    return Silhouette(coloured, filled, hull)


def edge_points(inside: np.ndarray) -> np.ndarray:
    """(M, 2) the midpoints (u, v) between each inside and outside pixel pair of a mask, along rows and
    along columns (pixel centres at integer coordinates)."""
    rows, columns = np.nonzero(inside[:, 1:] != inside[:, :-1])
    along_rows = np.column_stack([columns + 0.5, rows])
    rows, columns = np.nonzero(inside[1:, :] != inside[:-1, :])
    along_columns = np.column_stack([columns, rows + 0.5])
    return np.concatenate([along_rows, along_columns]).astype(float)


def print_float_off(radius_px: float, focal_px: float, print_extent: float) -> float:
    """How far (px) beyond a sphere's outline, of image radius ``radius_px``, its prints can reach: the sphere of
    ``print_extent`` times its radius about its centre images to angular radius asin(lambda print_extent), the
    outline to asin(lambda), lambda = sin(atan(radius_px / focal_px)) (a sphere on the optical axis); inf where the
    larger sphere holds the camera."""
    outline = math.atan(radius_px / focal_px)
    reach = math.sin(outline) * print_extent
    if reach >= 1.0:
        return math.inf
    return focal_px * (math.tan(math.asin(reach)) - math.tan(outline))


def print_blobs(
    hsv: np.ndarray, coloured: np.ndarray, hull: np.ndarray, settings: OutlineSettings, print_extent: float,
    focal_px: float,
) -> np.ndarray | None:
    """The mark's and the arrow's pixels (2, 2) among the printed blobs: the connected pixels that are not the
    sphere's colour inside the silhouette's hull (a print's blurred edge too) or ink-dark anywhere (HSV value
    under ink_fraction of the backdrop's median around the sphere), those blobs holding ink within the sphere's
    image radius (half the larger side of the hull's box) of the hull (the limb's own fringe holds none) and
    reaching no farther from it than a print can float (:func:`print_float_off` of the target's ``print_extent``
    and the camera's ``focal_px``, times the settings' float_off_factor, plus float_off_px). Both
    prints are flat stickers in the tangent plane at b, which the sphere never hides while they face the camera
    (eq. 8); seen obliquely, near the limb, either lies partly or wholly beyond the outline, against the
    backdrop. The two largest such blobs are the mark and the arrow (the wider across the line through both);
    None when there are fewer than two of min_print_area pixels (the prints run together or are squeezed out
    of sight), when a third could be either (ambiguous_fraction), when either reaches the edge of the image
    region looked at (a print cut there is not read whole), when the arrow's blob is not min_arrow_to_mark_area times the mark's, or when the mark's centroid lies more
    than mark_off_outline_px outside the hull. ``coloured`` is the image's :func:`sphere_coloured` mask."""
    value, foreign = hsv[..., 2], coloured == 0
    reach = 0.5 * max(cv2.boundingRect(hull)[2:])
    off_hull = cv2.distanceTransform((hull == 0).astype(np.uint8), cv2.DIST_L2, 3)  # px to the hull, 0 inside
    near = off_hull <= reach
    backdrop = value[near & foreign & (hull == 0)]
    if not len(backdrop):
        return None
    dark = foreign & (value < settings.ink_fraction * np.median(backdrop))
    printed = (dark | ((hull > 0) & foreign)).astype(np.uint8)  # on the sphere a print's blurred edge counts
    _, labels, stats, _ = cv2.connectedComponentsWithStats(printed, connectivity=8)
    candidates = np.unique(labels[near & dark])  # the blobs with ink: the limb's own fringe has none
    reaches = np.zeros(len(stats))
    np.maximum.at(reaches, labels[printed > 0], off_hull[printed > 0])  # each blob's farthest pixel from the hull
    float_off = settings.float_off_factor * print_float_off(reach, focal_px, print_extent) + settings.float_off_px
    candidates = candidates[reaches[candidates] <= float_off]
    ranked = candidates[np.argsort(stats[candidates, cv2.CC_STAT_AREA])[::-1]]
    blobs = ranked[:2]
    if len(blobs) < 2 or stats[blobs[1], cv2.CC_STAT_AREA] < settings.min_print_area:
        return None
    if len(ranked) > 2 and stats[ranked[2], cv2.CC_STAT_AREA] >= settings.ambiguous_fraction * stats[blobs[1], cv2.CC_STAT_AREA]:
        return None
    left, top, width, height = stats[blobs, :4].T
    if np.any((left == 0) | (top == 0) | (left + width == hull.shape[1]) | (top + height == hull.shape[0])):
        return None
    darkness = 255.0 - value.astype(float)
    centroids, spreads = [], []
    for blob in blobs:
        x, y, w, h = stats[blob, :4]
        weight = np.where(labels[y : y + h, x : x + w] == blob, darkness[y : y + h, x : x + w], 0.0)
        moments = cv2.moments(weight)
        centroids.append(np.array([moments["m10"], moments["m01"]]) / moments["m00"] + (x, y))
        spreads.append(np.array([[moments["mu20"], moments["mu11"]], [moments["mu11"], moments["mu02"]]]) / moments["m00"])
    line = centroids[1] - centroids[0]
    across = np.array([-line[1], line[0]]) / max(float(np.linalg.norm(line)), 1e-12)
    widths = [float(across @ spread @ across) for spread in spreads]  # each blob's spread across the line
    mark, arrow = (0, 1) if widths[0] < widths[1] else (1, 0)
    areas = stats[blobs, cv2.CC_STAT_AREA]
    if areas[arrow] < settings.min_arrow_to_mark_area * areas[mark]:
        return None
    u, v = np.clip(np.round(centroids[mark]).astype(int), 0, np.array(hull.shape[::-1]) - 1)
    if off_hull[v, u] > settings.mark_off_outline_px:
        return None
    return np.array([centroids[mark], centroids[arrow]])


class SphereMeter:
    """Measures the marked sphere in one camera's images, frame to frame, with the controller's camera
    estimate: the silhouette looked for around its last box (grown by a quarter of its size and 8 px), in
    the whole image when it is not found there, reaches a side of the box within the image, or its prints are
    not read there (an arrow beyond the limb can reach past the box); :meth:`reset` forgets it.
    ``undistort`` maps the image's pixels (..., 2) to ideal ones (a lens with distortion) before any is
    read; ``print_extent`` is the sphere's (:attr:`vsim.targets.MarkedSphere.print_extent`)."""

    def __init__(
        self, camera: Camera, settings: OutlineSettings = OutlineSettings(), undistort=None,
        print_extent: float = MarkedSphere().print_extent,
    ):
        self.camera = camera
        self.settings = settings
        self.print_extent = print_extent
        self.undistort = undistort if undistort is not None else (lambda pixels: pixels)
        self._box: tuple[int, int, int, int] | None = None

    def reset(self) -> None:
        self._box = None

    def measure(self, image: np.ndarray) -> SphereMeasurement:
        """The mark's and arrow's pixels and y from an RGB(A) image."""
        return self._read(cv2.cvtColor(np.ascontiguousarray(image[..., :3]), cv2.COLOR_RGB2HSV))

    def _read(self, hsv: np.ndarray) -> SphereMeasurement:
        missing = SphereMeasurement(np.full((2, 2), np.nan), SphereImage.missing(1))
        found = self._silhouette(hsv)
        if found is None:
            return missing
        sphere, hsv_box, (x0, y0) = found
        focal = max(self.camera.fx, self.camera.fy)
        prints = print_blobs(hsv_box, sphere.coloured, sphere.hull, self.settings, self.print_extent, focal)
        if prints is None:
            if hsv_box.shape == hsv.shape:
                return missing
            self._box = None  # a print may reach past the tracked box: the whole image
            return self._read(hsv)
        pixels = self.undistort(prints + (x0, y0))
        points = edge_points(sphere.filled)
        if len(points) < self.settings.min_points:
            return missing._replace(pixels=pixels)
        circle = fit_image_circle(
            self.camera.pixel_to_ray(self.undistort(points + (x0, y0))),
            self.settings.outlier_px / max(self.camera.fx, self.camera.fy), self.settings.min_points,
        )
        if (
            circle is None or circle.gap > np.deg2rad(self.settings.max_outline_gap_deg)
            or circle.rms * focal > self.settings.max_outline_rms_px
        ):
            return missing._replace(pixels=pixels)
        y = sphere_features(pixels[:1], pixels[1:], np.array([circle.radius]), circle.centre[None], self.camera)
        return SphereMeasurement(pixels, y)

    def _silhouette(self, hsv: np.ndarray) -> tuple[Silhouette, np.ndarray, tuple[int, int]] | None:
        """(the :class:`Silhouette`, the HSV image in its box, (x0, y0)) of the box it was found in; None when
        none is found. One that reaches a side of the tracked box inside the image is looked for in the whole
        image; one cut by the image's border is read from the outline in view (``max_outline_gap_deg``)."""
        height, width = hsv.shape[:2]
        for box in ([self._box] if self._box is not None else []) + [(0, 0, width, height)]:
            x0, y0, x1, y1 = box
            found = silhouette(hsv[y0:y1, x0:x1], self.settings)
            if found is None:
                continue
            x, y, w, h = cv2.boundingRect(found.hull)
            left, top, right, bottom = x0 + x, y0 + y, x0 + x + w, y0 + y + h
            if (0 < left == x0) or (0 < top == y0) or (right == x1 < width) or (bottom == y1 < height):
                continue  # reaches the tracked box's side: look at the whole image
            self._box = self._grown((left, top, w, h), width, height)
            return found, hsv[y0:y1, x0:x1], (x0, y0)
        self._box = None
        return None

    @staticmethod
    def _grown(rect: tuple[int, int, int, int], width: int, height: int) -> tuple[int, int, int, int]:
        x, y, w, h = rect
        grow = max(8, (max(w, h) + 3) // 4)
        return max(0, x - grow), max(0, y - grow), min(width, x + w + grow), min(height, y + h + grow)
