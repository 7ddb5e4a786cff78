"""What a real camera does to the rendered image: motion blur, lens distortion, exposure, gamma, noise.

The renderer draws the ideal pinhole image at the camera's exact intrinsics K. :class:`ImageEffects`
turns it into the camera's image, in the order light takes:

* motion blur: the average of ``blur_samples`` renders at the camera's poses over the exposure
  (``exposure_time_s`` before the frame's time, along the body's twist at the frame: pose(t - tau) =
  pose(t) exp(-tau xi)); the rendered sensor draws them (:meth:`ImageEffects.exposure_offsets`);
* radial lens distortion (k1, k2): the image a lens with OpenCV's model x_d = x (1 + k1 r^2 + k2 r^4)
  forms, by ``cv2.remap`` from the ideal image at each distorted pixel's undistorted position
  (``cv2.undistortPoints`` iterated to 1e-10, UNDISTORT_ITERATIONS at most, once per camera); a barrel lens (k1 < 0) sees beyond the pinhole
  image of the sensor, so the ideal image is rendered on a canvas wide enough for every distorted pixel
  (:attr:`Distortion.canvas`: the same focal lengths, the principal point moved with the canvas's corner;
  before 2026-12-24 the sensor's own, whose border pixels were repeated outward: a print near the border
  was smeared across the image's edge and read up to 21 px off); the measurement undoes it on the found points with
  ``cv2.undistortPoints`` (:meth:`Distortion.undistort`), as a calibrated camera's software does;
* exposure (a gain on the image's intensity) and gamma (I_out = I_in^(1 / gamma)), one lookup table;
* sensor noise: Gaussian, ``noise`` grey levels (0-255) standard deviation per pixel and channel, from the
  world's seed's image stream by the frame's index (``vsim.sensing.settings.noise_generator``), so the same
  seed gives the same image whatever the other worlds do.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import cv2
import numpy as np

from vsim.camera import Camera


@dataclass(frozen=True)
class ImageEffects:
    exposure: float = 1.0
    gamma: float = 1.0
    noise: float = 0.0
    exposure_time_s: float = 0.0
    blur_samples: int = 5
    distortion: tuple[float, float] = (0.0, 0.0)

    @classmethod
    def from_spec(cls, spec) -> "ImageEffects":
        """From a scenario's ``sensing`` section."""
        return cls(spec.exposure, spec.gamma, spec.image_noise, spec.exposure_time_s, spec.blur_samples, tuple(spec.distortion))

    @property
    def blurred(self) -> bool:
        return self.exposure_time_s > 0.0

    @property
    def distorted(self) -> bool:
        return any(k != 0.0 for k in self.distortion)

    def exposure_offsets(self) -> np.ndarray:
        """(K,) how long before the frame's time (s) each of the blur's renders is taken (0 without blur)."""
        if not self.blurred:
            return np.zeros(1)
        return np.linspace(0.0, self.exposure_time_s, self.blur_samples)

    def tone_table(self) -> np.ndarray | None:
        """The 256-entry lookup table of exposure and gamma (None when both are 1)."""
        if self.exposure == 1.0 and self.gamma == 1.0:
            return None
        levels = np.clip(self.exposure * np.arange(256) / 255.0, 0.0, 1.0) ** (1.0 / self.gamma)
        return np.round(255.0 * levels).astype(np.uint8)


#: cv2.undistortPoints' fixed-point iterations at most (it stops at 1e-10 first): strong barrel lenses that do not
#: fold need up to a few thousand in the image's corners ((-0.8, 0.3): 2.7 px off after 50, 1e-5 after 1000).
UNDISTORT_ITERATIONS = 10000


class Distortion:
    """Radial distortion (k1, k2) of a camera with intrinsics K: the canvas the ideal image is rendered on, the
    remap that makes the distorted image from it, and the undistortion of measured pixels."""

    def __init__(self, camera: Camera, k1: float, k2: float):
        self.camera = replace(camera, lens=(float(k1), float(k2)))
        self.K = camera.K
        self.coefficients = np.array([k1, k2, 0.0, 0.0, 0.0])

    @cached_property
    def _remap(self) -> tuple[Camera, np.ndarray, np.ndarray]:
        """(canvas, map_u, map_v): every distorted pixel's ideal position, on the canvas (made on first use: it
        undistorts the whole image, which undistorting measured points does not need)."""
        camera = self.camera
        u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))
        distorted = np.stack([u.ravel(), v.ravel()], axis=-1)
        ideal = self.undistort(distorted).reshape(camera.height, camera.width, 2)
        corner = np.minimum(np.floor(ideal.min(axis=(0, 1))) - 1.0, 0.0)  # a pixel beyond, for the bilinear taps
        far = np.maximum(np.ceil(ideal.max(axis=(0, 1))) + 1.0, camera.size - 1.0)
        width, height = (int(side) for side in far - corner + 1.0)
        canvas = Camera(width, height, camera.fx, camera.fy, float(camera.cx - corner[0]), float(camera.cy - corner[1]), 0.0)
        on_canvas = (ideal - corner).astype(np.float32)
        return canvas, on_canvas[..., 0], on_canvas[..., 1]

    @property
    def canvas(self) -> Camera:
        """The pinhole image the ideal render covers: the sensor's, grown to every distorted pixel's ideal position."""
        return self._remap[0]

    def apply(self, image: np.ndarray) -> np.ndarray:
        """The distorted image from the ideal one on :attr:`canvas`: each pixel takes it at its undistorted
        position (bilinear)."""
        _, map_u, map_v = self._remap
        return cv2.remap(image, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def distort(self, pixels: np.ndarray) -> np.ndarray:
        """(..., 2) where the lens forms ideal pixels ``pixels`` in the distorted image (NaN stays NaN):
        :meth:`vsim.camera.Camera.distort` of the camera with this lens."""
        return self.camera.distort(pixels)

    def undistort(self, pixels: np.ndarray) -> np.ndarray:
        """(..., 2) ideal pixels of distorted ones (NaN stays NaN)."""
        pixels = np.asarray(pixels, dtype=np.float64)
        flat = pixels.reshape(-1, 1, 2)
        finite = np.isfinite(flat).all(axis=-1)[:, 0]
        out = np.full(flat.shape, np.nan)
        if finite.any():
            criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, UNDISTORT_ITERATIONS, 1e-10)
            out[finite] = cv2.undistortPoints(flat[finite], self.K, self.coefficients, None, None, self.K, criteria)
        return out.reshape(pixels.shape)


def finish(image: np.ndarray, effects: ImageEffects, distortion: Distortion | None, rng: np.random.Generator | None) -> np.ndarray:
    """The camera's RGB image (uint8) from the ideal render (blur already averaged in): distortion, tone,
    noise."""
    if distortion is not None:
        image = distortion.apply(image)
    table = effects.tone_table()
    if table is not None:
        image = cv2.LUT(image, table)
    if effects.noise > 0.0 and rng is not None:
        noisy = image.astype(np.float32) + rng.normal(0.0, effects.noise, size=image.shape).astype(np.float32)
        image = np.clip(np.round(noisy), 0, 255).astype(np.uint8)
    return image
