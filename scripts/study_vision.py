"""Accuracy of the rendered camera against the analytic sensor, over random visible poses.

For each target at 640x480 (45 deg vertical field of view), ``--poses`` random
poses drawn as scenarios draw them (``RandomPoseSpec`` defaults: 0.6-1.4 m,
within half the image, tilt up to 30 deg, every feature 20 px inside the
image; the marked sphere also wholly in view). Noise-free fast renders.

Detector (per feature the analytic sensor calls visible):

* centroid error |detected - projected| (px): median, 99th percentile, max;
* its two parts: the rendered blob's own centroid (from the segmentation, ground
  truth) against the projection of the feature point ("blob bias": perspective,
  the marker's shape, aliasing) and the detector against that blob centroid;
* false correspondences (a detection nearer another feature's projection), and
  detections of features the analytic sensor calls hidden;
* features of radius >= 4 px not found, by the detector's reason and whether
  their rendered blob touches another marker's (ground truth: the analytic
  sensor does not model markers hiding one another).

Sphere (marked_sphere): angular errors of s, q1, q2 (mrad) and the relative
error of lambda against c(H), and how often y could not be measured.

Run: ``python scripts/study_vision.py`` (``--poses 200 --seed 0``).
"""
from __future__ import annotations

import argparse
from collections import Counter

import vsim  # noqa: F401  (chooses the GL back end before mujoco is imported)
import cv2
import numpy as np

from vsim.camera import Camera
from vsim.math.sphere_map import camera_map
from vsim.run.sampling import sample_pose
from vsim.run.scenario import RandomPoseSpec
from vsim.sensing.analytic import AnalyticSensor, sphere_in_fov
from vsim.sensing.rendered import RenderedSensor
from vsim.sim.scene import Scene
from vsim.targets import Target, make_target

CAMERA = Camera.from_fovy(640, 480, np.deg2rad(45.0))
TARGETS = ["polyhedron_face", "truncated_pyramid", "point_cloud", "marked_sphere"]
MIN_RADIUS_PX = 4.0


def draw_poses(target: Target, count: int, rng: np.random.Generator) -> list:
    spec = RandomPoseSpec()
    poses = []
    while len(poses) < count:
        pose = sample_pose(spec, CAMERA, target, rng)
        if target.kind != "marked_sphere" or sphere_in_fov(CAMERA, pose, target.rho):
            poses.append(pose)
    return poses


def blob_centroids(segmentation: np.ndarray, marker_ids: list[int]) -> np.ndarray:
    centroids = np.full((len(marker_ids), 2), np.nan)
    for k, geom in enumerate(marker_ids):
        vs, us = np.nonzero(segmentation == geom)
        if len(us):
            centroids[k] = us.mean(), vs.mean()
    return centroids


def overlapped(segmentation: np.ndarray, marker_ids: list[int], k: int) -> bool:
    """Ground truth: marker k's rendered blob touches another marker's blob (or is hidden entirely)."""
    mask = (segmentation == marker_ids[k]).astype(np.uint8)
    if mask.sum() == 0:
        return True
    ring = cv2.dilate(mask, np.ones((3, 3), np.uint8)) > 0
    return bool(np.isin(segmentation[ring], [g for j, g in enumerate(marker_ids) if j != k]).any())


def false_correspondences(detected: np.ndarray, found: np.ndarray, truth: np.ndarray) -> int:
    count = 0
    for k in np.flatnonzero(found):
        distances = np.linalg.norm(truth - detected[k], axis=1)
        count += int(np.nanargmin(distances) != k)
    return count


def study_detector(kind: str, count: int, rng: np.random.Generator) -> dict:
    target = make_target(kind)
    scene = Scene(target, CAMERA)
    analytic = AnalyticSensor(CAMERA, target)
    marker_ids = [scene.model.geom(f"marker_{k}").id for k in range(target.num_features)]
    errors, blob_bias, detector_error, missed = [], [], [], Counter()
    false, extra, statuses = 0, 0, Counter()
    with RenderedSensor(scene, CAMERA) as sensor:
        for pose in draw_poses(target, count, rng):
            scene.reset(pose)
            measured = sensor.measure(scene, 0.0)
            truth = analytic.measure(pose)
            segmentation = sensor.renderer.segmentation()
            blobs = blob_centroids(segmentation, marker_ids)
            both = measured.visible & truth.visible
            errors.extend(np.linalg.norm(measured.pixels - truth.pixels, axis=1)[both])
            blob_bias.extend(np.linalg.norm(blobs - truth.pixels, axis=1)[both])
            detector_error.extend(np.linalg.norm(measured.pixels - blobs, axis=1)[both])
            false += false_correspondences(measured.pixels, measured.visible, truth.pixels)
            extra += int((measured.visible & ~truth.visible).sum())
            radius_px = CAMERA.fx * target.marker_radius / pose.apply(target.points)[:, 2]
            status = np.array(measured.extras["status"])
            statuses.update(status[truth.visible].tolist())
            for k in np.flatnonzero(truth.visible & ~measured.visible & (radius_px >= MIN_RADIUS_PX)):
                cause = "behind another marker" if overlapped(segmentation, marker_ids, k) else "in the clear"
                missed[f"{status[k]} ({cause})"] += 1
    indistinguishable = (~sensor.detector.distinguishable).sum()
    return dict(
        errors=np.array(errors), blob_bias=np.array(blob_bias), detector=np.array(detector_error),
        false=false, extra=extra, missed=missed, statuses=statuses, indistinguishable=int(indistinguishable),
    )


def angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.arctan2(np.linalg.norm(np.cross(a, b)), np.dot(a, b)))


def study_sphere(count: int, rng: np.random.Generator) -> dict:
    target = make_target("marked_sphere")
    scene = Scene(target, CAMERA)
    rows, unmeasured, chords = [], 0, []
    with RenderedSensor(scene, CAMERA) as sensor:
        for pose in draw_poses(target, count, rng):
            scene.reset(pose)
            y = sensor.measure(scene, 0.0).sphere
            if y is None:
                unmeasured += 1
                continue
            Q, radius, centre = camera_map(pose, target.radius)
            rows.append([angle(y.centre, centre), y.radius / radius - 1.0, angle(y.Q[:, 0], Q[:, 0]), angle(y.Q[:, 1], Q[:, 1])])
            marks = CAMERA.project(pose.apply(target.points))
            chords.append(np.linalg.norm(marks[1] - marks[0]))
    return dict(rows=np.array(rows), unmeasured=unmeasured, chords=np.array(chords))


def print_detector(kind: str, r: dict) -> None:
    e, b, d = r["errors"], r["blob_bias"], r["detector"]
    print(f"\n{kind}: {len(e)} feature views compared")
    if r["indistinguishable"]:
        print(f"  WARNING: {r['indistinguishable']} marker colours cannot be told apart under the scene lighting")
    print(f"  centroid error (px): median {np.median(e):.3f}  p99 {np.percentile(e, 99):.3f}  max {e.max():.3f}")
    print(f"  blob bias (px):      median {np.median(b):.3f}  p99 {np.percentile(b, 99):.3f}  (segmentation centroid vs projection)")
    print(f"  detector (px):       median {np.median(d):.3f}  p99 {np.percentile(d, 99):.3f}  (detected vs segmentation centroid)")
    print(f"  false correspondences: {r['false']}   found although hidden: {r['extra']}")
    missed = ", ".join(f"{k} {v}" for k, v in sorted(r["missed"].items())) or "none"
    print(f"  visible, radius >= {MIN_RADIUS_PX:.0f} px, not found: {missed}")
    print(f"  detector status of visible features: {dict(sorted(r['statuses'].items()))}")


def print_sphere(r: dict) -> None:
    rows = r["rows"]
    print(f"\nmarked_sphere y = (Q, lambda, s): {len(rows)} poses measured, {r['unmeasured']} not")
    for j, (name, scale, unit) in enumerate([("s", 1e3, "mrad"), ("lambda", 100.0, "%"), ("q1", 1e3, "mrad"), ("q2", 1e3, "mrad")]):
        values = np.abs(rows[:, j]) * scale
        extra = f"  mean {rows[:, j].mean() * scale:+.3f}" if name == "lambda" else ""
        print(f"  {name:6s} error ({unit}): median {np.median(values):.3f}  p90 {np.percentile(values, 90):.3f}  max {values.max():.3f}{extra}")
    print(f"  mark-to-arrow chord (px): median {np.median(r['chords']):.1f}  (q2 error ~ centroid error x sqrt(2) / chord)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--targets", nargs="*", default=TARGETS)
    args = parser.parse_args()
    print(f"camera {CAMERA.width}x{CAMERA.height}, fx = fy = {CAMERA.fx:.1f} px, {args.poses} poses per target, seed {args.seed}")
    for kind in args.targets:
        print_detector(kind, study_detector(kind, args.poses, np.random.default_rng(args.seed)))
    if "marked_sphere" in args.targets:
        print_sphere(study_sphere(args.poses, np.random.default_rng(args.seed)))


if __name__ == "__main__":
    main()
