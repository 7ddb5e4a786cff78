"""Write assets/: the MJCF scene of each target kind with the default target, camera and body, and its
textures (the printed sheets and the backdrop).

    python scripts/write_assets.py

vsim loads these files and sets a scenario's parameters on them (vsim.sim.scene.scene_spec);
tests/test_assets.py checks that the files are what this script writes.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

import vsim  # noqa: F401  (chooses the GL back end before mujoco is imported)
from vsim.camera import Camera
from vsim.sim.scene import ASSET_DIR, BodyParams, configure, scene_skeleton, write_scene
from vsim.targets import TARGETS

#: The default camera of an asset (a scenario's camera replaces it): 640 x 480, fovy 45 deg.
DEFAULT_CAMERA = Camera.from_fovy(640, 480, np.deg2rad(45.0))


def backdrop_image(size: int = 512, seed: int = 0) -> np.ndarray:
    """A grey-blue wall: smooth seeded noise with a 1/f spectrum, periodic (so the tiles join without a
    seam), with no edge a tag detector could take for a tag."""
    rng = np.random.default_rng(seed)
    frequency = np.hypot(*np.meshgrid(np.fft.fftfreq(size), np.fft.fftfreq(size)))
    spectrum = np.fft.fft2(rng.normal(size=(size, size))) / np.maximum(frequency, 1.0 / size) ** 1.5
    spectrum[frequency > 0.08] = 0.0  # no detail finer than ~12 texels
    noise = np.real(np.fft.ifft2(spectrum))
    grey = 0.42 + 0.07 * noise / np.abs(noise).max()
    tint = np.array([0.9, 0.97, 1.08])  # RGB: a cool grey
    return np.clip(255.0 * grey[..., None] * tint, 0, 255).astype(np.uint8)


def write_assets(directory: Path = ASSET_DIR) -> list[Path]:
    """Write every asset into ``directory`` (its textures/ written afresh: no stale image stays)."""
    written = []
    (directory / "textures").mkdir(parents=True, exist_ok=True)
    for stale in (directory / "textures").glob("*.png"):
        stale.unlink()
    backdrop = directory / "textures" / "backdrop.png"
    cv2.imwrite(str(backdrop), cv2.cvtColor(backdrop_image(), cv2.COLOR_RGB2BGR))
    written.append(backdrop)
    for kind, target_class in TARGETS.items():
        target = target_class()
        spec = scene_skeleton(target)
        configure(spec, target, DEFAULT_CAMERA, BodyParams())
        spec.modelfiledir = str(directory)  # where its backdrop texture now is
        path = directory / f"{kind}.xml"
        write_scene(spec, path)
        written.append(path)
    return written


if __name__ == "__main__":
    import argparse

    argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split())).parse_args()  # --help: nothing written
    for path in write_assets():
        print(path)
