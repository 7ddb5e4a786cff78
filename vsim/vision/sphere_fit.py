"""Paper 001 Sec. II from an image: y = (Q, lambda, s) of the marked sphere.

* Outline. The sphere is light grey on a black background. Its silhouette (grey
  level above ``threshold``) is found around the blob seen in a coarse pass; the
  edge points are the midpoints between each inside and outside pixel pair along
  rows and columns (the 0.5 level of the bilinearly interpolated mask): for the
  fast, aliased render the true edge lies anywhere between the two pixel
  centres, so the midpoint is unbiased. (In an anti-aliased render the grey
  fringe counts as inside and lambda comes out ~0.6% large: measure with the
  fast settings.)
* Circle on the image sphere. Back-projected to unit rays r_i with the camera
  *estimate*, the outline is the circle {r : s . r = sqrt(1 - lambda^2)}, a plane
  section of the image sphere (eq. 6: lambda = rho / ||d||, s = d / ||d||). The
  plane is fitted by total least squares (s the normal minimising the scatter of
  s . r_i about its mean), with outliers (a mark on the limb) rejected and refit.
* Mark and arrow. q1 = pi(b) is the ray of the mark's centroid (eq. 10). Both
  markers are thin bars on the tangent line of the sphere at b along e2
  (vsim.targets.MarkedSphere), so the arrow bar's centroid lies on the image of
  the arrow's line: its ray is that of a point p = b + t a, and q2 =
  Gamma_q1 pi(p) / |.| by eq. (5), needing neither lambda nor s
  (:func:`vsim.math.sphere_map.mark_arrow_frame`); q3 = q1 x q2 (eq. 11). q2's
  error is the centroids' error across the arrow over the chord between them:
  a bar's, set by its long edges, is about 0.02 px, half a disc's or less.
  (Where the arrow reaches past the outline, its edge points there are the
  outliers the circle fit drops.)
* Without an image (the analytic sensor under calibration error),
  :func:`sphere_through_estimate` reads y the same way from the exact outline and marks.

:func:`sphere_features`, :func:`fit_circle` and :func:`sphere_through_estimate` work over a
leading batch axis (one row per view); the outline search and :class:`SphereMeter` take one image.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vsim.camera import Camera
from vsim.math.sphere_map import mark_arrow_frame, masked_image
from vsim.math.sphere_map import SphereImage
from vsim.vision.detect import compiled, sample

OUTLINE_POINTS = 64  # points of the exact outline imaged for sphere_through_estimate


@dataclass(frozen=True)
class OutlineSettings:
    threshold: int = 12  # grey level (0-255) above the black background
    min_points: int = 40  # fewer edge points: no fit
    outlier_px: float = 1.0  # residuals beyond max(this, 3 sigma) (px, on the image plane) are dropped
    stride: int | None = None  # coarse pass step; None: width // 160

    def coarse_stride(self, width: int) -> int:
        """The coarse pass's step for an image ``width`` px wide."""
        return self.stride or max(1, width // 160)


@dataclass(frozen=True)
class CircleFit:
    """The outline's circle on the image sphere: lambda, s, and the fit's quality."""

    radius: float  # lambda
    centre: np.ndarray  # s
    rms: float  # rms angular distance (rad) of the inlier rays from the fitted circle
    inliers: int


def silhouette_box(image: np.ndarray, threshold: int, stride: int) -> tuple[int, int, int, int] | None:
    """Full-resolution box (x0, y0, x1, y1) around everything bright in the coarse image.

    The marked sphere's scene holds nothing else bright: the box is the sphere's.
    """
    height, width = image.shape[:2]
    small = sample(image, stride)
    x, y, w, h = cv2.boundingRect(cv2.compare(cv2.cvtColor(small, cv2.COLOR_RGB2GRAY), threshold, cv2.CMP_GT))
    if w == 0 or h == 0:
        return None
    return (
        max(0, (x - 1) * stride),
        max(0, (y - 1) * stride),
        min(width, (x + w + 1) * stride),
        min(height, (y + h + 1) * stride),
    )


def silhouette_in_box(
    image: np.ndarray, box: tuple[int, int, int, int], threshold: int, stride: int
) -> tuple[int, tuple[int, int, int, int], np.ndarray] | None:
    """The bright silhouette seen from ``box``, the box grown by ``stride`` while the silhouette
    reaches one of its sides: (bright pixel count, their bounding box, sub-pixel edge points (M, 2),
    empty when there is no edge along rows or none along columns). None when it reaches the image
    border (the silhouette is cut). One compiled call (:func:`vsim.vision._kernels.grown_silhouette`)."""
    kernels = compiled()
    x0, y0, x1, y1 = box
    settled, count, found, points = kernels.grown_silhouette(kernels.packed_words(image), x0, y0, x1, y1, threshold, stride)
    return (count, found, points) if settled else None


def outline_pixels(image: np.ndarray, settings: OutlineSettings = OutlineSettings()) -> np.ndarray | None:
    """Sub-pixel edge points (M, 2) of the sphere's silhouette in an RGB or RGBA image (any strides),
    or None when it is cut by the border.

    The midpoints between each inside and outside pixel pair along rows and
    columns. A silhouette that reaches the image border, or none, gives None:
    the circle would be fitted to a biased arc.
    """
    stride = settings.coarse_stride(image.shape[1])
    box = silhouette_box(image, settings.threshold, stride)
    if box is None:
        return None
    found = silhouette_in_box(image, box, settings.threshold, stride)
    return None if found is None or not len(found[2]) else found[2]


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
    """Eq. (6) from the outline: the plane s . r = sqrt(1 - lambda^2), refit without outliers.

    A residual s . r_i - sqrt(1 - lambda^2) is lambda times the ray's angular
    distance from the circle; rays farther than max(``outlier``, 3 sigma) rad
    (sigma = 1.2533 times the inliers' mean absolute distance) are dropped and
    the plane refit, until the inliers settle. One compiled call
    (:func:`vsim.vision._kernels.fit_ray_circle`, its plane fit :func:`fit_circle`'s
    to rounding), where numpy and OpenCV calls on a few hundred rays cost tens of
    microseconds a pass.
    """
    rays = np.ascontiguousarray(rays, dtype=float)
    fitted, radius, centre, rms, inliers = compiled().fit_ray_circle(rays, float(outlier), int(min_points))
    return CircleFit(radius, centre, rms, inliers) if fitted else None


def measure_circle(image: np.ndarray, camera: Camera, settings: OutlineSettings = OutlineSettings()) -> CircleFit | None:
    """lambda and s of the sphere in the image (None when its outline is not fully seen)."""
    return circle_from_outline(outline_pixels(image, settings), camera, settings)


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
    helper = np.eye(3)[np.argmin(np.abs(centre), axis=-1)]  # the axis least along s
    first = np.cross(centre, helper)
    first /= np.linalg.norm(first, axis=-1, keepdims=True)
    second = np.cross(centre, first)
    angles = np.linspace(0.0, 2.0 * np.pi, OUTLINE_POINTS, endpoint=False)
    ring = np.cos(angles)[:, None] * first[:, None, :] + np.sin(angles)[:, None] * second[:, None, :]  # (n, M, 3)
    rays = (np.sqrt(1.0 - radius**2)[:, None] * centre)[:, None, :] + radius[:, None, None] * ring
    in_front = rays[..., 2] > 1e-6
    rays = np.where(in_front[..., None], rays, [0.0, 0.0, 1.0])  # the others are not fitted
    normal, offset = fit_circle(estimate.pixel_to_ray(camera.project(rays)), used=in_front)
    fitted = sphere_features(pixels[:, 0], pixels[:, 1], np.sqrt(np.maximum(0.0, 1.0 - offset**2)), normal, estimate)
    return masked_image(fitted, measured)


def circle_from_outline(points: np.ndarray | None, camera: Camera, settings: OutlineSettings) -> CircleFit | None:
    """lambda and s from the outline's edge points (None when there are too few): their rays and
    :func:`fit_image_circle`'s fit in one compiled call (:func:`vsim.vision._kernels.fit_pixel_circle`)."""
    if points is None or len(points) < settings.min_points:
        return None
    outlier = settings.outlier_px / max(camera.fx, camera.fy)
    fitted, radius, centre, rms, inliers = compiled().fit_pixel_circle(
        points, camera.fx, camera.fy, camera.cx, camera.cy, camera.skew, outlier, settings.min_points
    )
    return CircleFit(radius, centre, rms, inliers) if fitted else None


class SphereMeter:
    """Measures y of a marked sphere in images, with the controller's camera estimate.

    Frame to frame, the silhouette is looked for in a window around where it was
    (moved by its last displacement, widened by an eighth of its size), grown
    while the silhouette reaches a side: the same mask as a search of the whole
    image, without the coarse pass. An empty window, or no silhouette in the
    previous image, means a full search. :meth:`reset` forgets the last one.
    """

    def __init__(self, camera: Camera, settings: OutlineSettings = OutlineSettings()):
        self.camera = camera
        self.settings = settings
        self._last: np.ndarray | None = None  # (1, 4) int64: the last silhouette box
        self._before = _NO_BOX  # the one before it

    def reset(self) -> None:
        self._last, self._before = None, _NO_BOX

    def measure(self, image: np.ndarray, mark_pixel: np.ndarray, arrow_pixel: np.ndarray) -> SphereImage:
        """y (one row) from the image's sphere outline and the detected mark and arrow pixels (2,); a NaN row
        if any is missing."""
        mark_pixel, arrow_pixel = np.reshape(mark_pixel, (1, 2)), np.reshape(arrow_pixel, (1, 2))
        if not (np.all(np.isfinite(mark_pixel)) and np.all(np.isfinite(arrow_pixel))):
            self.reset()
            return SphereImage.missing(1)
        circle = self._circle(image)
        if circle is None:
            return SphereImage.missing(1)
        radius, centre = np.array([circle[0]]), np.reshape(circle[1], (1, 3))
        return sphere_features(mark_pixel, arrow_pixel, radius, centre, self.camera)

    def _circle(self, image: np.ndarray) -> tuple[float, np.ndarray] | None:
        """lambda and s of the outline (None when not fully seen): tracked from the last silhouette box
        in one compiled call (:func:`vsim.vision._kernels.tracked_circle`) where it can be, else from a
        search of the image."""
        if self._last is not None:
            camera, settings = self.camera, self.settings
            tracked, box, fitted, radius, centre = compiled().tracked_circle(
                compiled().packed_words(image), self._last, self._before, settings.threshold,
                camera.fx, camera.fy, camera.cx, camera.cy, camera.skew,
                settings.outlier_px / max(camera.fx, camera.fy), settings.min_points,
            )
            if tracked:
                self._follow(box)
                return (radius, centre) if fitted else None
        circle = circle_from_outline(self._searched_outline(image), self.camera, self.settings)
        return None if circle is None else (circle.radius, circle.centre)

    def _searched_outline(self, image: np.ndarray) -> np.ndarray | None:
        """The outline's edge points from a search of the whole image (None when not fully seen)."""
        threshold = self.settings.threshold
        stride = self.settings.coarse_stride(image.shape[1])
        box = silhouette_box(image, threshold, stride)
        found = None if box is None else silhouette_in_box(image, box, threshold, stride)
        if found is None or found[0] == 0:
            self.reset()
        else:
            self._follow(found[1])
        return None if found is None or not len(found[2]) else found[2]

    def _follow(self, box: tuple[int, int, int, int]) -> None:
        """Make ``box`` the last silhouette box (the last one the one before)."""
        self._before = _NO_BOX if self._last is None else self._last
        self._last = np.array([box], dtype=np.int64)


#: The silhouette box before the first one: none known.
_NO_BOX = np.full((1, 4), -1, dtype=np.int64)
