"""Pinhole camera intrinsics, pixel <-> normalized coordinates, field-of-view tests.

The camera frame is OpenCV's: x right, y down, z forward (the optical axis).
The *true* camera renders the images; the controller holds a separate
:class:`Camera` built by :meth:`Camera.with_relative_error` (calibration error).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class Camera:
    """Intrinsics ``K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]`` and image size in pixels."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    skew: float = 0.0

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError("camera width and height must be positive")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError("camera focal lengths fx, fy must be positive")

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
        """Square pixels with the given full vertical field of view."""
        f = 0.5 * height / np.tan(0.5 * fovy_rad)
        cx, cy = principal if principal is not None else (width / 2.0, height / 2.0)
        return cls(width, height, f, f, float(cx), float(cy))

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, self.skew, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def with_relative_error(self, focal: float = 0.0, principal: float = 0.0) -> "Camera":
        """The controller's estimate: fx, fy scaled by (1 + focal), cx, cy by (1 + principal)."""
        return replace(
            self,
            fx=self.fx * (1.0 + focal),
            fy=self.fy * (1.0 + focal),
            cx=self.cx * (1.0 + principal),
            cy=self.cy * (1.0 + principal),
        )

    def project(self, points_in_camera: np.ndarray) -> np.ndarray:
        """Pixel coordinates (N, 2) of points (N, 3) in the camera frame."""
        p = np.atleast_2d(np.asarray(points_in_camera, dtype=float))
        normalized = p[:, :2] / p[:, 2:3]
        pixels = normalized * (self.fx, self.fy) + (self.cx, self.cy)
        if self.skew:
            pixels[:, 0] += self.skew * normalized[:, 1]
        return pixels

    def pixel_to_normalized(self, pixels: np.ndarray) -> np.ndarray:
        """(u, v) -> (x, y) on the plane z = 1 (inverse of K)."""
        uv = np.atleast_2d(np.asarray(pixels, dtype=float))
        y = (uv[:, 1] - self.cy) / self.fy
        x = (uv[:, 0] - self.cx - self.skew * y) / self.fx
        return np.column_stack([x, y])

    def normalized_to_pixel(self, normalized: np.ndarray) -> np.ndarray:
        xy = np.atleast_2d(np.asarray(normalized, dtype=float))
        return np.column_stack(
            [self.fx * xy[:, 0] + self.skew * xy[:, 1] + self.cx, self.fy * xy[:, 1] + self.cy]
        )

    def pixel_to_ray(self, pixels: np.ndarray) -> np.ndarray:
        """Unit rays (N, 3) through pixel centres (back-projection onto the image sphere)."""
        xy = self.pixel_to_normalized(pixels)
        rays = np.column_stack([xy, np.ones(len(xy))])
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)

    def in_image(self, pixels: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """True where a pixel lies inside the image, at least ``margin`` px from the border."""
        uv = np.atleast_2d(np.asarray(pixels, dtype=float))
        return ((uv >= margin) & (uv <= (self.width - margin, self.height - margin))).all(axis=1)

    def border_margin(self, pixels: np.ndarray) -> np.ndarray:
        """Signed distance (px) of each pixel to the image border: negative outside."""
        uv = np.atleast_2d(np.asarray(pixels, dtype=float))
        return np.min(
            np.column_stack([uv[:, 0], self.width - uv[:, 0], uv[:, 1], self.height - uv[:, 1]]),
            axis=1,
        )

    def in_fov(self, points_in_camera: np.ndarray) -> np.ndarray:
        """The FOV pyramid test: in front of the camera and projecting inside the image."""
        p = np.atleast_2d(np.asarray(points_in_camera, dtype=float))
        front = p[:, 2] > 1e-9
        inside = np.zeros(len(p), dtype=bool)
        inside[front] = self.in_image(self.project(p[front]))
        return inside

    def half_fov(self) -> tuple[float, float]:
        """Smallest horizontal and vertical half-angles (rad) of the FOV pyramid."""
        horizontal = min(np.arctan(self.cx / self.fx), np.arctan((self.width - self.cx) / self.fx))
        vertical = min(np.arctan(self.cy / self.fy), np.arctan((self.height - self.cy) / self.fy))
        return float(horizontal), float(vertical)

    def fovy(self) -> float:
        """Full vertical field of view (rad) for a centred principal point."""
        return float(2.0 * np.arctan(0.5 * self.height / self.fy))
