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
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from vsim.camera import Camera
from vsim.math.sphere_map import mark_arrow_frame
from vsim.measurement import SphereFeatures
from vsim.vision.detect import sample


@dataclass(frozen=True)
class OutlineSettings:
    threshold: int = 12  # grey level (0-255) above the black background
    min_points: int = 40  # fewer edge points: no fit
    outlier_px: float = 1.0  # residuals beyond max(this, 3 sigma) (px, on the image plane) are dropped
    stride: int | None = None  # coarse pass step; None: width // 160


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


def grey(image: np.ndarray) -> np.ndarray:
    """The grey level of an RGB or RGBA image (any strides), (H, W) uint8."""
    code = cv2.COLOR_RGBA2GRAY if image.shape[2] == 4 else cv2.COLOR_RGB2GRAY
    return cv2.cvtColor(np.ascontiguousarray(image), code)


def silhouette_in_box(
    image: np.ndarray, box: tuple[int, int, int, int], threshold: int, stride: int
) -> tuple[np.ndarray, tuple[int, int, int, int]] | None:
    """The bright mask (uint8 0/255) inside ``box``, the box grown by ``stride`` while the mask
    reaches one of its sides. None when the mask reaches the image border (the silhouette is cut)."""
    height, width = image.shape[:2]
    x0, y0, x1, y1 = box
    for _ in range(16):
        inside = cv2.compare(grey(image[y0:y1, x0:x1]), threshold, cv2.CMP_GT)
        reaches = (inside[:, 0].any(), inside[0].any(), inside[:, -1].any(), inside[-1].any())
        at_border = (x0 == 0, y0 == 0, x1 == width, y1 == height)
        if any(r and b for r, b in zip(reaches, at_border)):
            return None
        if not any(reaches):
            return inside, (x0, y0, x1, y1)
        x0 = max(0, x0 - stride) if reaches[0] else x0
        y0 = max(0, y0 - stride) if reaches[1] else y0
        x1 = min(width, x1 + stride) if reaches[2] else x1
        y1 = min(height, y1 + stride) if reaches[3] else y1
    return None


def outline_pixels(image: np.ndarray, settings: OutlineSettings = OutlineSettings()) -> np.ndarray | None:
    """Sub-pixel edge points (M, 2) of the sphere's silhouette in an RGB or RGBA image (any strides),
    or None when it is cut by the border.

    The midpoints between each inside and outside pixel pair along rows and
    columns. A silhouette that reaches the image border, or none, gives None:
    the circle would be fitted to a biased arc.
    """
    stride = settings.stride or max(1, image.shape[1] // 160)
    box = silhouette_box(image, settings.threshold, stride)
    if box is None:
        return None
    found = silhouette_in_box(image, box, settings.threshold, stride)
    if found is None:
        return None
    inside, (x0, y0, _, _) = found
    along_rows = cv2.findNonZero(cv2.bitwise_xor(inside[:, 1:], inside[:, :-1]))
    along_columns = cv2.findNonZero(cv2.bitwise_xor(inside[1:, :], inside[:-1, :]))
    if along_rows is None or along_columns is None:
        return None
    points = np.vstack([along_rows.reshape(-1, 2) + (x0 + 0.5, y0), along_columns.reshape(-1, 2) + (x0, y0 + 0.5)])
    return points.astype(float)


def fit_circle(rays: np.ndarray) -> tuple[np.ndarray, float]:
    """Total least squares plane s . r = c to unit rays (M, 3): (s, c) with |s| = 1, s . mean > 0."""
    total = rays.sum(axis=0)
    mean = total / len(rays)
    scatter = rays.T @ rays - np.outer(total, mean)  # sum of (r - mean)(r - mean)^T
    normal = np.linalg.eigh(scatter)[1][:, 0]
    offset = float(normal @ mean)
    return (normal, offset) if offset >= 0.0 else (-normal, -offset)


def fit_image_circle(rays: np.ndarray, outlier: float, min_points: int = 3) -> CircleFit | None:
    """Eq. (6) from the outline: the plane s . r = sqrt(1 - lambda^2), refit without outliers.

    A residual s . r_i - sqrt(1 - lambda^2) is lambda times the ray's angular
    distance from the circle; rays farther than max(``outlier``, 3 sigma) rad
    (sigma = 1.2533 times the inliers' mean absolute distance) are dropped and
    the plane refit, until the inliers settle. (Sums, not np.mean: a few numpy
    calls per pass cost more than the arithmetic on a few hundred rays.)
    """
    keep = None
    chosen = rays
    for _ in range(4):
        if len(chosen) < max(min_points, 3):
            return None
        centre, offset = fit_circle(chosen)
        if not 0.0 < offset < 1.0:
            return None
        distance = (rays @ centre - offset) / math.sqrt(1.0 - offset * offset)  # rad from the circle
        magnitude = np.abs(distance)
        mean_magnitude = float(magnitude.sum() if keep is None else magnitude[keep].sum()) / len(chosen)
        settled = magnitude <= max(outlier, 3.0 * 1.2533 * mean_magnitude)  # Gaussian: E|x| = 0.80 sigma
        if (keep is None and settled.all()) or (keep is not None and np.array_equal(settled, keep)):
            break
        keep = settled
        chosen = rays[keep]
    inliers = distance if keep is None else distance[keep]
    rms = math.sqrt(float(inliers @ inliers) / len(inliers))
    return CircleFit(math.sqrt(1.0 - offset * offset), centre, rms, len(inliers))


def measure_circle(image: np.ndarray, camera: Camera, settings: OutlineSettings = OutlineSettings()) -> CircleFit | None:
    """lambda and s of the sphere in the image (None when its outline is not fully seen)."""
    points = outline_pixels(image, settings)
    if points is None or len(points) < settings.min_points:
        return None
    rays = camera.pixel_to_ray(points)
    outlier = settings.outlier_px / max(camera.fx, camera.fy)
    return fit_image_circle(rays, outlier, settings.min_points)


def sphere_features(
    mark_pixel: np.ndarray, arrow_pixel: np.ndarray, radius: float, centre: np.ndarray, camera: Camera
) -> SphereFeatures | None:
    """y = (Q, lambda, s), eq. (12): Q from the mark and arrow pixels (camera estimate), eqs. (5), (10)-(11).

    None when a pixel is missing or the two rays coincide (no arrow direction).
    """
    if not (np.all(np.isfinite(mark_pixel)) and np.all(np.isfinite(arrow_pixel))):
        return None
    mark_ray, arrow_ray = camera.pixel_to_ray(np.array([mark_pixel, arrow_pixel], dtype=float))
    along = float(mark_ray @ arrow_ray)
    if 1.0 - along * along < 1e-12:  # |mark x arrow|^2 of unit rays: (nearly) the same ray
        return None
    Q = mark_arrow_frame(mark_ray, arrow_ray)
    return SphereFeatures(Q=Q, radius=float(radius), centre=np.asarray(centre, dtype=float))


@dataclass
class SphereMeter:
    """Measures y of a marked sphere in images, with the controller's camera estimate."""

    camera: Camera
    settings: OutlineSettings = OutlineSettings()

    def measure(self, image: np.ndarray, mark_pixel: np.ndarray, arrow_pixel: np.ndarray) -> SphereFeatures | None:
        """y from the image's sphere outline and the detected mark and arrow pixels (None if any is missing)."""
        if not (np.all(np.isfinite(mark_pixel)) and np.all(np.isfinite(arrow_pixel))):
            return None
        circle = measure_circle(image, self.camera, self.settings)
        if circle is None:
            return None
        return sphere_features(mark_pixel, arrow_pixel, circle.radius, circle.centre, self.camera)
