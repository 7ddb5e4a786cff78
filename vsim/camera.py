"""Pinhole camera intrinsics, pixel <-> normalized coordinates, field-of-view tests.

The camera frame is OpenCV's: x right, y down, z forward (the optical axis).
The *true* camera renders the images; the controller holds a separate
:class:`Camera` built by :meth:`Camera.with_relative_error` (calibration error).
Every method takes points, pixels or rays as the last axis of arrays of any leading shape
(one point ``(3,)``, a target's ``(P, 3)``, N worlds' ``(N, P, 3)``).

Pixel coordinates are OpenCV's: pixel (column u, row v) has its centre at (u, v), so the image covers
[-0.5, width - 0.5] x [-0.5, height - 0.5] (:data:`PIXEL_HALF`); MuJoCo's render is set to the same (vsim.sim.scene,
tests/test_camera_render.py) and every FOV test and border margin here is against those edges.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from vsim.math.projection import normalized_projection

IN_FRONT_DEPTH = 1e-9  # m: a point at this depth or less (behind the camera) is not in front
#: A pixel's half width: the image's edges lie this far outside its first and last pixels' centres.
PIXEL_HALF = 0.5


def _floats(values) -> np.ndarray:
    return np.asarray(values, dtype=float)


def lens_turning_radius(k1: float, k2: float) -> float:
    """The ideal radius r (normalised coordinates) at which the radial map r (1 + k1 r^2 + k2 r^4) turns back, where
    its slope 1 + 3 k1 r^2 + 5 k2 r^4 first reaches 0; inf where it never does. The lens forms no image of the
    directions beyond it (the map would fold them back inside: two directions at one pixel).

    The slope's roots in x = r^2, of 5 k2 x^2 + 3 k1 x + 1, as x = 2 / (-3 k1 -+ sqrt(9 k1^2 - 20 k2)): the form
    that holds as k2 goes to 0 (x = -1 / (3 k1)) and for coefficients too small to divide by."""
    a, b = 5.0 * k2, 3.0 * k1
    discriminant = b * b - 4.0 * a
    if discriminant < 0.0:
        return float("inf")
    with np.errstate(divide="ignore", over="ignore"):
        roots = 2.0 / (-b - np.array([1.0, -1.0]) * np.sqrt(discriminant))
    turns = roots[np.isfinite(roots) & (roots > 0.0)]
    return float(np.sqrt(turns.min())) if len(turns) else float("inf")


def widest_distorted_radius(k1: float, k2: float) -> float:
    """The largest distorted radius the lens forms (normalised coordinates): the map's value at
    :func:`lens_turning_radius`; inf where it never turns back. An image reaching beyond it is folded."""
    r = lens_turning_radius(k1, k2)
    if not math.isfinite(r):
        return float("inf")
    r2 = r * r
    return float(r * (1.0 + k1 * r2 + k2 * r2 * r2))


@dataclass(frozen=True)
class Camera:
    """Intrinsics ``K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]``, image size in pixels and the lens's radial
    distortion ``(k1, k2)`` (none by default).

    Pixels are ideal (pinhole) pixels everywhere: projections, measurements (a lens's sensor undistorts what it
    finds) and the controllers' features. The lens says only where an ideal pixel is formed in the image
    (:meth:`distort`): :meth:`in_image` and :meth:`border_margin` judge that position, so a point the lens forms
    beyond the image's edge is out of view, and one a barrel lens brings in from beyond the pinhole image is in.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    skew: float = 0.0
    lens: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if int(self.width) != self.width or int(self.height) != self.height or self.width <= 0 or self.height <= 0:
            raise ValueError(f"camera width and height must be whole numbers of pixels > 0, got {self.width} x {self.height}")
        for name in ("fx", "fy", "cx", "cy", "skew"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"camera {name} must be a finite number, got {getattr(self, name)}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"camera focal lengths fx, fy must be positive, got {self.fx}, {self.fy}")

    @classmethod
    def from_focal_mm(
        cls,
        width: int,
        height: int,
        focal_mm: float,
        pixel_mm: tuple[float, float],
        principal: tuple[float, float] | None = None,
    ) -> "Camera":
        """Paper 002 eq. (25): fx = f / sx, fy = f / sy, from the focal length and pixel size."""
        sx, sy = pixel_mm
        cx, cy = principal if principal is not None else (width / 2.0, height / 2.0)
        return cls(width, height, focal_mm / sx, focal_mm / sy, float(cx), float(cy))

    @classmethod
    def from_fovy(
        cls, width: int, height: int, fovy_rad: float, principal: tuple[float, float] | None = None
    ) -> "Camera":
        """Square pixels with the given full vertical field of view (radians, in (0, pi))."""
        if not 0.0 < fovy_rad < math.pi:
            raise ValueError(f"camera fovy must lie in (0, pi) rad, got {fovy_rad}")
        f = 0.5 * height / math.tan(0.5 * fovy_rad)
        cx, cy = principal if principal is not None else (width / 2.0, height / 2.0)
        return cls(width, height, f, f, float(cx), float(cy))

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, self.skew, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @cached_property
    def size(self) -> np.ndarray:
        """(width, height) as floats (read-only: the camera's, cached)."""
        size = np.array([float(self.width), float(self.height)])
        size.setflags(write=False)
        return size

    def with_relative_error(self, focal: float = 0.0, principal: float = 0.0) -> "Camera":
        """The controller's estimate: fx, fy scaled by (1 + focal), cx, cy by (1 + principal)."""
        return replace(
            self,
            fx=self.fx * (1.0 + focal),
            fy=self.fy * (1.0 + focal),
            cx=self.cx * (1.0 + principal),
            cy=self.cy * (1.0 + principal),
        )

    @cached_property
    def _pixels_from_normalized(self) -> np.ndarray:
        """The 2x2 part of K, transposed: (u, v) = (x, y) @ this + (cx, cy)."""
        return np.array([[self.fx, 0.0], [self.skew, self.fy]])

    @cached_property
    def _principal(self) -> np.ndarray:
        return np.array([self.cx, self.cy])

    def normalized_to_pixel(self, normalized: np.ndarray) -> np.ndarray:
        """(x, y) on the plane z = 1 -> (u, v) = (fx x + skew y + cx, fy y + cy)."""
        return _floats(normalized) @ self._pixels_from_normalized + self._principal

    @cached_property
    def _normalized_from_pixels(self) -> np.ndarray:
        """The inverse of the 2x2 part of K, transposed: (x, y) = ((u, v) - (cx, cy)) @ this."""
        return np.linalg.inv(self._pixels_from_normalized)

    def pixel_to_normalized(self, pixels: np.ndarray) -> np.ndarray:
        """(u, v) -> (x, y) on the plane z = 1 (inverse of K)."""
        return (_floats(pixels) - self._principal) @ self._normalized_from_pixels

    def project(self, points_in_camera: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) of points (..., 3) in the camera frame (no test of the depth)."""
        return self.normalized_to_pixel(normalized_projection(points_in_camera))

    def project_in_front(self, points_in_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixels (..., 2), NaN for points not in front (depth <= IN_FRONT_DEPTH), and the in-front and
        in-image flags (...)."""
        p = _floats(points_in_camera)
        in_front = p[..., 2] > IN_FRONT_DEPTH
        pixels = self.normalized_to_pixel(normalized_projection(np.where(in_front[..., None], p, np.nan)))
        return pixels, in_front, in_front & self.in_image(pixels)

    def pixel_to_ray(self, pixels: np.ndarray) -> np.ndarray:
        """Unit rays (..., 3) through pixels (back-projection onto the image sphere)."""
        xy = self.pixel_to_normalized(pixels)
        rays = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
        return rays / np.sqrt((rays * rays).sum(axis=-1, keepdims=True))

    def distort(self, pixels: np.ndarray) -> np.ndarray:
        """(..., 2) where the lens forms ideal pixels: x_d = x (1 + k1 r^2 + k2 r^4) in normalised coordinates, r^2 =
        x^2 + y^2 (OpenCV's radial model), NaN for directions at or beyond :func:`lens_turning_radius` (the lens
        forms no image of them); the pixels themselves without a lens."""
        k1, k2 = self.lens
        if k1 == 0.0 and k2 == 0.0:
            return _floats(pixels)
        xy = self.pixel_to_normalized(pixels)
        r2 = (xy * xy).sum(axis=-1, keepdims=True)
        formed = np.where(r2 < lens_turning_radius(k1, k2) ** 2, 1.0 + k1 * r2 + k2 * r2 * r2, np.nan)
        return self.normalized_to_pixel(xy * formed)

    def in_image(self, pixels: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """True where an ideal pixel is formed inside the image, at least ``margin`` px from the border (NaN: False)."""
        return self.border_margin(pixels) >= margin

    def border_margin(self, pixels: np.ndarray) -> np.ndarray:
        """Signed distance (px) to the image's edge of where each ideal pixel is formed (:meth:`distort`), min(u +
        1/2, width - 1/2 - u, v + 1/2, height - 1/2 - v): negative outside, -inf for a direction the lens forms no
        image of, NaN for NaN pixels."""
        uv = self.distort(pixels)
        margin = np.minimum(uv + PIXEL_HALF, self.size - PIXEL_HALF - uv).min(axis=-1)
        if self.lens == (0.0, 0.0):
            return margin
        return np.where(np.isnan(margin) & np.isfinite(_floats(pixels)).all(axis=-1), -np.inf, margin)

    @cached_property
    def image_corners(self) -> np.ndarray:
        """(4, 2) the image's outer corners (its edges, not its corner pixels' centres), clockwise from top-left."""
        low, high = -PIXEL_HALF, self.size - PIXEL_HALF
        corners = np.array([[low, low], [high[0], low], [high[0], high[1]], [low, high[1]]])
        corners.setflags(write=False)
        return corners

    def half_fov(self) -> tuple[float, float]:
        """Smallest horizontal and vertical half-angles (rad) of the FOV pyramid (to the image's edges)."""
        left, top = self.cx + PIXEL_HALF, self.cy + PIXEL_HALF
        right, bottom = self.width - PIXEL_HALF - self.cx, self.height - PIXEL_HALF - self.cy
        horizontal = min(math.atan(left / self.fx), math.atan(right / self.fx))
        vertical = min(math.atan(top / self.fy), math.atan(bottom / self.fy))
        return horizontal, vertical

    def inscribed_half_angle(self, rays: int = 720) -> float:
        """Half-angle (rad) of the widest cone about the optical axis whose every ray is formed inside the image: the
        smaller of :meth:`half_fov` for a pinhole; under a lens, the largest cone whose ``rays`` rays round its edge
        :meth:`in_image` takes (bisection to 1e-12 rad: a radial lens moves a ray's pixel along its radius, so a
        cone in view holds the narrower ones)."""
        pinhole = min(self.half_fov())
        if self.lens == (0.0, 0.0):
            return pinhole
        around = np.linspace(0.0, 2.0 * np.pi, rays, endpoint=False)
        low, high = 0.0, 0.5 * np.pi
        while high - low > 1e-12:
            angle = 0.5 * (low + high)
            edge = np.column_stack([np.sin(angle) * np.cos(around), np.sin(angle) * np.sin(around), np.full(rays, np.cos(angle))])
            low, high = (angle, high) if self.in_image(self.project(edge)).all() else (low, angle)
        return low

    def fovy(self) -> float:
        """Full vertical field of view (rad) for a centred principal point."""
        return 2.0 * math.atan(0.5 * self.height / self.fy)
