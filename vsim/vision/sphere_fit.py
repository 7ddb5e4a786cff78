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
* Mark and arrow. q1 = pi(b) is the ray of the mark's centroid (eq. 10). The
  arrow a = e2 at b (eq. 9) is recovered from the second mark, drawn
  ``arrow_angle`` from b towards +e2 along the great circle: in units of rho the
  sphere's centre is c = s / lambda, each mark is where its ray first meets the
  unit sphere about c, r3 = c - b, and the arrow mark p = c + sin(alpha) r2 -
  cos(alpha) r3 gives r2. Eq. (5)'s two-point chord p - b is *not* along e2
  (it tilts by alpha / 2 into r3), hence this correction. Q then follows from
  q1 and r2 by eqs. (10)-(11): :func:`vsim.math.sphere_map.camera_map` of the
  pose (R = [r2 x r3, r2, r3], d = c) reconstructed in units of rho, which
  reproduces the measured lambda and s exactly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from vsim.camera import Camera
from vsim.math.se3 import Pose
from vsim.math.sphere_map import camera_map
from vsim.measurement import SphereFeatures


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
    rows, cols = height // stride, width // stride
    small = cv2.resize(image[: rows * stride, : cols * stride], (cols, rows), interpolation=cv2.INTER_NEAREST)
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
) -> tuple[np.ndarray, tuple[int, int, int, int]] | None:
    """The bright mask (uint8 0/255) inside ``box``, the box grown by ``stride`` while the mask
    reaches one of its sides. None when the mask reaches the image border (the silhouette is cut)."""
    height, width = image.shape[:2]
    x0, y0, x1, y1 = box
    for _ in range(16):
        inside = cv2.compare(cv2.cvtColor(image[y0:y1, x0:x1], cv2.COLOR_RGB2GRAY), threshold, cv2.CMP_GT)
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
    """Sub-pixel edge points (M, 2) of the sphere's silhouette, or None when it is cut by the border.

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
    mean = rays.mean(axis=0)
    scatter = rays.T @ rays - len(rays) * np.outer(mean, mean)  # sum of (r - mean)(r - mean)^T
    normal = np.linalg.eigh(scatter)[1][:, 0]
    if normal @ mean < 0:
        normal = -normal
    return normal, float(normal @ mean)


def fit_image_circle(rays: np.ndarray, outlier: float, min_points: int = 3) -> CircleFit | None:
    """Eq. (6) from the outline: the plane s . r = sqrt(1 - lambda^2), refit without outliers.

    A residual s . r_i - sqrt(1 - lambda^2) is lambda times the ray's angular
    distance from the circle; rays farther than max(``outlier``, 3 sigma) rad
    (sigma = 1.2533 times the inliers' mean absolute distance) are dropped and
    the plane refit, until the inliers settle.
    """
    keep = None
    chosen = rays
    for _ in range(4):
        if len(chosen) < max(min_points, 3):
            return None
        centre, offset = fit_circle(chosen)
        if not 0.0 < offset < 1.0:
            return None
        distance = (rays @ centre - offset) / np.sqrt(1.0 - offset * offset)  # rad from the circle
        magnitude = np.abs(distance)
        sigma = 1.2533 * float((magnitude if keep is None else magnitude[keep]).mean())  # Gaussian: E|x| = 0.80 sigma
        settled = magnitude <= max(outlier, 3.0 * sigma)
        if (keep is None and settled.all()) or (keep is not None and np.array_equal(settled, keep)):
            break
        keep = settled
        chosen = rays[keep]
    inliers = distance if keep is None else distance[keep]
    rms = float(np.sqrt(np.mean(inliers**2)))
    return CircleFit(float(np.sqrt(1.0 - offset * offset)), centre, rms, len(inliers))


def measure_circle(image: np.ndarray, camera: Camera, settings: OutlineSettings = OutlineSettings()) -> CircleFit | None:
    """lambda and s of the sphere in the image (None when its outline is not fully seen)."""
    points = outline_pixels(image, settings)
    if points is None or len(points) < settings.min_points:
        return None
    rays = camera.pixel_to_ray(points)
    outlier = settings.outlier_px / max(camera.fx, camera.fy)
    return fit_image_circle(rays, outlier, settings.min_points)


def _dot(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b) -> list[float]:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _first_hit(ray, centre) -> list[float] | None:
    """Where the unit ray first meets the unit sphere about ``centre`` (None if it misses by > 1e-3)."""
    along = _dot(ray, centre)
    discriminant = along * along - _dot(centre, centre) + 1.0
    if discriminant < -1e-3:
        return None
    depth = along - math.sqrt(max(discriminant, 0.0))
    return [depth * ray[0], depth * ray[1], depth * ray[2]]


def reconstruct_pose(
    mark_ray: np.ndarray, arrow_ray: np.ndarray, radius: float, centre: np.ndarray, arrow_angle: float
) -> Pose | None:
    """The sphere's pose in units of rho from lambda, s and the rays of the mark and the arrow mark.

    Centre c = s / lambda; b and p are the rays' first hits on the unit sphere
    about c; r3 = c - b (b = -rho e3 in the body); r2 from p = c + sin(alpha) r2
    - cos(alpha) r3, made orthogonal to r3. None when a ray misses the sphere or
    the mark is not in front of it. (Python floats: numpy's overhead dominates for 3-vectors.)
    """
    c = [float(v) / radius for v in centre]
    mark = _first_hit([float(v) for v in mark_ray], c)
    arrow = _first_hit([float(v) for v in arrow_ray], c)
    if mark is None or arrow is None:
        return None
    r3 = [c[i] - mark[i] for i in range(3)]
    norm3 = math.sqrt(_dot(r3, r3))
    r3 = [v / norm3 for v in r3]
    cos_alpha = math.cos(arrow_angle)
    r2 = [arrow[i] - c[i] + cos_alpha * r3[i] for i in range(3)]
    along = _dot(r2, r3)
    r2 = [r2[i] - along * r3[i] for i in range(3)]
    norm2 = math.sqrt(_dot(r2, r2))
    if norm2 < 1e-9 or _dot(mark, r3) <= 0.0:
        return None
    r2 = [v / norm2 for v in r2]
    r1 = _cross(r2, r3)
    return Pose(np.array([r1, r2, r3]).T, np.array(c))


def sphere_features(
    mark_pixel: np.ndarray,
    arrow_pixel: np.ndarray,
    radius: float,
    centre: np.ndarray,
    camera: Camera,
    arrow_angle: float,
) -> SphereFeatures | None:
    """y = (Q, lambda, s), eq. (12), from lambda, s and the mark and arrow pixels (camera estimate)."""
    if not (np.all(np.isfinite(mark_pixel)) and np.all(np.isfinite(arrow_pixel))):
        return None
    mark_ray, arrow_ray = camera.pixel_to_ray(np.array([mark_pixel, arrow_pixel], dtype=float))
    pose = reconstruct_pose(mark_ray, arrow_ray, radius, centre, arrow_angle)
    if pose is None:
        return None
    try:
        Q, fitted_radius, fitted_centre = camera_map(pose, 1.0)
    except ValueError:
        return None
    return SphereFeatures(Q=Q, radius=float(fitted_radius), centre=np.asarray(fitted_centre, dtype=float))


@dataclass
class SphereMeter:
    """Measures y of a marked sphere in images, with the controller's camera estimate."""

    camera: Camera
    arrow_angle: float
    settings: OutlineSettings = OutlineSettings()

    def measure(self, image: np.ndarray, mark_pixel: np.ndarray, arrow_pixel: np.ndarray) -> SphereFeatures | None:
        """y from the image's sphere outline and the detected mark and arrow pixels (None if any is missing)."""
        if not (np.all(np.isfinite(mark_pixel)) and np.all(np.isfinite(arrow_pixel))):
            return None
        circle = measure_circle(image, self.camera, self.settings)
        if circle is None:
            return None
        return sphere_features(mark_pixel, arrow_pixel, circle.radius, circle.centre, self.camera, self.arrow_angle)
