"""The rendered camera against the analytic sensor over each target's standard workspace.

For each target, ``--poses`` (200) poses drawn over the standard tests' distances and tilts
(scenarios/benchmark/suite.yaml: the nearest and farthest start or goal, the largest tilt), seeded: the
target turned by a tilt in [0, max] about a random axis in the image plane and a roll in [-180, 180]
deg, at a distance in [near, far] along a ray through a random image point, kept where the analytic
sensor sees every feature with at least 10 px margin (and, for the marked sphere, its whole outline in
view). Each pose is rendered noise-free by the target's camera (fast settings, the scene's lights, no
shadows) and measured by the rendered sensor from the whole image (no tracking): the tags by OpenCV's
ArUco detector, the sphere's prints and outline by colour.

Printed targets: every feature found (share of features over all poses, and by tilt band), and the
found features' pixel error against the analytic projection (median, p99, max). Marked sphere: its mark
and arrow found, their pixel errors, and y's errors against c(H): lambda (relative), s, q1, q2 (mrad).

Run: ``python scripts/study_vision.py [--poses 200] [--seed 0] [--only polyhedron_face] [--json out.json]``.
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass

import vsim  # noqa: F401  (chooses the GL back end before mujoco is imported)
import numpy as np

from vsim.camera import Camera
from vsim.math.se3 import Pose, axis_angle_to_matrix, rot_z
from vsim.math.sphere_map import camera_map
from vsim.sensing.analytic import sphere_in_fov, view_features
from vsim.sensing.rendered import RenderedSensor
from vsim.sim.scene import Scene
from vsim.sim.worlds import Worlds
from vsim.targets import Target, make_target

MARGIN_PX = 10.0
TILT_BANDS_DEG = (0.0, 30.0, 45.0, 60.0, 75.0)


@dataclass(frozen=True)
class Workspace:
    """A target's standard workspace: its camera, and the distances and largest tilt of its tests."""

    target: str
    camera: Camera
    near: float
    far: float
    max_tilt_deg: float


FOVY_45 = Camera.from_fovy(640, 480, np.deg2rad(45.0))
FOVY_70 = Camera.from_fovy(640, 480, np.deg2rad(70.0))
PAPER_002 = Camera(640, 480, 8.0 / 0.011, 8.0 / 0.01, 320.0, 240.0, 0.0)  # 8 mm lens, 11 x 10 um pixels
WORKSPACES = (
    Workspace("polyhedron_face", FOVY_45, 0.27, 1.5, 75.0),
    Workspace("truncated_pyramid", PAPER_002, 0.5, 2.2, 50.0),
    Workspace("point_cloud", FOVY_70, 0.38, 1.2, 60.0),
    Workspace("marked_sphere", FOVY_70, 0.38, 1.2, 60.0),
)


def draw_poses(space: Workspace, target: Target, count: int, rng: np.random.Generator) -> tuple[Pose, np.ndarray]:
    """``count`` poses over the workspace where the analytic sensor sees every feature, and their tilts (deg)."""
    poses, tilts = [], []
    camera = space.camera
    while len(poses) < count:
        tilt = rng.uniform(0.0, np.deg2rad(space.max_tilt_deg))
        heading = rng.uniform(-np.pi, np.pi)
        R = axis_angle_to_matrix(np.array([np.cos(heading), np.sin(heading), 0.0]), tilt) @ rot_z(rng.uniform(-np.pi, np.pi))
        pixel = rng.uniform([0.0, 0.0], [camera.width, camera.height])
        ray = camera.pixel_to_ray(pixel)
        pose = Pose.stack([Pose(R, rng.uniform(space.near, space.far) * ray / ray[2])])
        view = view_features(camera, target, pose)
        inside = camera.in_image(view.pixels, MARGIN_PX) & view.unoccluded & view.in_front
        if not inside.all():
            continue
        if target.kind == "marked_sphere" and not sphere_in_fov(camera, pose, target.rho)[0]:
            continue
        poses.append(pose[0])
        tilts.append(np.rad2deg(tilt))
    return Pose.stack(poses), np.array(tilts)


def measure(space: Workspace, target: Target, poses: Pose) -> tuple[object, float]:
    """The rendered sensor's measurement of every pose (one world each, measured from the whole image), and
    the seconds per image."""
    worlds = Worlds(Scene(target, space.camera), len(poses))
    worlds.reset(poses)
    with RenderedSensor(worlds, space.camera) as sensor:
        sensor.measure(worlds.truth(worlds.all[:1]))  # the GL context and the textures
        sensor.reset()
        started = time.perf_counter()
        measurement = sensor.measure(worlds.truth(worlds.all))
        return measurement, (time.perf_counter() - started) / len(poses)


def error_summary(errors: np.ndarray) -> dict:
    if not len(errors):
        return {"median": None, "p99": None, "max": None}
    return {"median": float(np.median(errors)), "p99": float(np.percentile(errors, 99)), "max": float(errors.max())}


def study_target(space: Workspace, count: int, seed: int) -> dict:
    target = make_target(space.target)
    poses, tilts = draw_poses(space, target, count, np.random.default_rng(seed))
    measurement, seconds = measure(space, target, poses)
    projected = space.camera.project(poses.apply(target.points))
    found = np.isfinite(measurement.pixels).all(axis=-1)  # (n, P)
    errors = np.linalg.norm(measurement.pixels - projected, axis=-1)[found]
    bands = {}
    for low, high in zip(TILT_BANDS_DEG[:-1], TILT_BANDS_DEG[1:]):
        rows = (tilts >= low) & (tilts < high)
        if rows.any() and high <= space.max_tilt_deg + 1e-9:
            bands[f"{low:.0f}-{high:.0f}"] = {"poses": int(rows.sum()), "found": float(found[rows].mean())}
    result = {
        "target": space.target, "camera": f"{space.camera.width}x{space.camera.height} fx {space.camera.fx:.0f}",
        "distance_m": [space.near, space.far], "max_tilt_deg": space.max_tilt_deg, "poses": len(poses),
        "features": int(found.size), "found": float(found.mean()), "all_found_poses": float(found.all(axis=1).mean()),
        "pixel_error_px": error_summary(errors), "by_tilt": bands, "seconds_per_image": seconds,
    }
    if target.kind == "marked_sphere":
        result["sphere"] = sphere_errors(measurement.sphere, camera_map(poses, target.radius))
    return result


def sphere_errors(measured, exact) -> dict:
    rows = measured.measured
    angle = lambda a, b: np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), (a * b).sum(-1))  # noqa: E731
    return {
        "measured": float(rows.mean()),
        "lambda_rel": error_summary(np.abs(measured.radius[rows] / exact.radius[rows] - 1.0)),
        "s_mrad": error_summary(1e3 * angle(measured.centre[rows], exact.centre[rows])),
        "q1_mrad": error_summary(1e3 * angle(measured.Q[rows, :, 0], exact.Q[rows, :, 0])),
        "q2_mrad": error_summary(1e3 * angle(measured.Q[rows, :, 1], exact.Q[rows, :, 1])),
    }


def report(result: dict) -> None:
    pixel = result["pixel_error_px"]
    print(f"\n{result['target']}  ({result['camera']}, {result['distance_m'][0]}-{result['distance_m'][1]} m, "
          f"tilt 0-{result['max_tilt_deg']:.0f} deg, {result['poses']} poses, {1e3 * result['seconds_per_image']:.1f} ms/image)")
    verdict = "met" if result["found"] >= 0.99 else "NOT met"
    print(f"  features found   {100 * result['found']:6.2f}% of {result['features']}  (target >= 99%: {verdict}); "
          f"every feature of a pose: {100 * result['all_found_poses']:.1f}% of poses")
    if pixel["median"] is not None:
        met = pixel["median"] <= 0.3 and pixel["p99"] <= 1.5
        print(f"  pixel error      median {pixel['median']:.3f}  p99 {pixel['p99']:.3f}  max {pixel['max']:.3f} px  "
              f"(target median <= 0.3, p99 <= 1.5: {'met' if met else 'NOT met'})")
    for band, figures in result["by_tilt"].items():
        print(f"    tilt {band:>5s} deg: {figures['poses']:4d} poses, {100 * figures['found']:6.2f}% found")
    if "sphere" in result:
        sphere = result["sphere"]
        print(f"  y measured       {100 * sphere['measured']:.1f}% of poses")
        for name, unit in (("lambda_rel", ""), ("s_mrad", " mrad"), ("q1_mrad", " mrad"), ("q2_mrad", " mrad")):
            figures = sphere[name]
            print(f"    {name:10s} median {figures['median']:.4f}  p99 {figures['p99']:.4f}  max {figures['max']:.4f}{unit}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--only", nargs="*", default=None, help="targets to study (default: all four)")
    parser.add_argument("--json", default=None, help="also write the table as JSON here")
    args = parser.parse_args()
    results = []
    for space in WORKSPACES:
        if args.only and space.target not in args.only:
            continue
        result = study_target(space, args.poses, args.seed)
        report(result)
        results.append(result)
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(results, handle, indent=2)


if __name__ == "__main__":
    main()
