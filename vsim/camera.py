"""Pinhole camera intrinsics, pixel <-> normalized coordinates, field-of-view tests.

The camera frame is OpenCV's: x right, y down, z forward (the optical axis).
The *true* camera renders the images; the controller holds a separate
:class:`Camera` built by :meth:`Camera.with_relative_error` (calibration error).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np


IN_FRONT_DEPTH = 1e-9  # m: a point at this depth or less (behind the camera) is not in front


def _as_rows(values) -> np.ndarray:
    """``values`` as a float array of rows (one row for a single vector): np.atleast_2d, cheaper on 2-D input."""
    array = np.asarray(values, dtype=float)
    return array if array.ndim == 2 else np.atleast_2d(array)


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

    @cached_property
    def _float_intrinsics(self) -> tuple[float, ...]:
        """fx, fy, cx, cy, skew, width, height as Python floats (numpy scalars would make float arithmetic slow)."""
        return tuple(float(value) for value in (self.fx, self.fy, self.cx, self.cy, self.skew, self.width, self.height))

    @cached_property
    def _focal(self) -> np.ndarray:
        """(fx, fy) as an array, made once: numpy converts a tuple operand anew at every call."""
        return np.array([self.fx, self.fy], dtype=float)

    @cached_property
    def _principal(self) -> np.ndarray:
        return np.array([self.cx, self.cy], dtype=float)

    @cached_property
    def _size(self) -> np.ndarray:
        return np.array([self.width, self.height], dtype=float)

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
        p = _as_rows(points_in_camera)
        normalized = p[:, :2] / p[:, 2:3]
        pixels = normalized * self._focal + self._principal
        if self.skew:
            pixels[:, 0] += self.skew * normalized[:, 1]
        return pixels

    def project_in_front(self, points_in_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixels (N, 2), in-front and in-image flags (N,) of points (N, 3); NaN pixels behind the camera.

        A point is in front at a depth above 1e-9; its pixel and flag are :meth:`project`'s and
        :meth:`in_image`'s bit for bit (the same IEEE operations in the same order), computed
        in plain floats: for a target's few features, a fraction of the cost of their numpy calls.
        """
        fx, fy, cx, cy, skew, width, height = self._float_intrinsics
        pixels, in_front, in_image = [], [], []
        for x, y, z in np.asarray(points_in_camera, dtype=float).tolist():
            front = z > IN_FRONT_DEPTH
            u = v = math.nan
            if front:
                nx, ny = x / z, y / z
                u, v = nx * fx + cx, ny * fy + cy
                if skew:
                    u += skew * ny
            pixels += (u, v)
            in_front.append(front)
            in_image.append(front and 0.0 <= u <= width and 0.0 <= v <= height)
        return np.array(pixels).reshape(-1, 2), np.array(in_front, dtype=bool), np.array(in_image, dtype=bool)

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
        uv = np.asarray(pixels, dtype=float).reshape(-1, 2)
        rays = np.empty((len(uv), 3))
        rays[:, 1] = (uv[:, 1] - self.cy) / self.fy
        rays[:, 0] = (uv[:, 0] - self.cx - self.skew * rays[:, 1]) / self.fx
        rays[:, 2] = 1.0
        rays /= np.sqrt(np.einsum("ij,ij->i", rays, rays))[:, None]
        return rays

    def in_image(self, pixels: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """True where a pixel lies inside the image, at least ``margin`` px from the border."""
        uv = _as_rows(pixels)
        inside = (uv >= margin) & (uv <= (self._size - margin if margin else self._size))
        return inside[:, 0] & inside[:, 1]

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
