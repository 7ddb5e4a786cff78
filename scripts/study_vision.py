"""Accuracy of the rendered camera against the analytic sensor, over random visible poses.

For each target at 640x480 (45 deg vertical field of view), ``--poses`` random
poses drawn as scenarios draw them (``RandomPoseSpec`` defaults: 0.6-1.4 m,
within half the image, tilt up to 30 deg, every feature 20 px inside the
image; the marked sphere also wholly in view). Noise-free fast renders; each pose is a
world of one scene (vsim.sim.worlds), all measured in one call of the rendered sensor.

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

PnP (targets of 4 or more points): vsim.vision.pnp on the detected pixels against
the true pose: translation error (mm) and rotation error (deg), median and p99.

Sphere (marked_sphere): angular errors of s, q1, q2 (mrad) and the relative
error of lambda against c(H), and how often y could not be measured.

Homography (truncated_pyramid, paper 002): the desired view is rendered at
``GOAL`` and each random pose is the current view; vsim.vision.homography's R_e
and alpha = z/z* against the true relative pose (R R*^T, d_z / d*_z), noise-free
and with 3 px Gaussian pixel noise on the current view (seeded; the goal
noise-free, as the sensor settings deliver it).

Run: ``python scripts/study_vision.py`` (``--poses 200 --seed 0``).
"""
from __future__ import annotations

import argparse
from collections import Counter

import vsim  # noqa: F401  (chooses the GL back end before mujoco is imported)
import cv2
import numpy as np

from vsim.camera import Camera
from vsim.math.se3 import Pose, rot_x, rot_y
from vsim.math.sphere_map import camera_map
from vsim.run.sampling import sample_pose
from vsim.run.scenario import RandomPoseSpec
from vsim.sensing.analytic import AnalyticSensor, sphere_in_fov
from vsim.sensing.rendered import RenderedSensor
from vsim.sim.scene import Scene
from vsim.sim.worlds import Worlds
from vsim.targets import Target, make_target
from vsim.vision.homography import HomographyReconstructor, rotation_distance
from vsim.vision.pnp import estimate_pose

CAMERA = Camera.from_fovy(640, 480, np.deg2rad(45.0))
TARGETS = ["polyhedron_face", "truncated_pyramid", "point_cloud", "marked_sphere"]
MIN_RADIUS_PX = 4.0
GOAL = Pose(rot_x(0.2) @ rot_y(-0.15), [0.02, -0.03, 1.0])  # the homography's desired view
NOISE_PX = 3.0


def draw_poses(target: Target, count: int, rng: np.random.Generator) -> Pose:
    """``count`` poses (a batch) drawn as scenarios draw them (the marked sphere's also wholly in view)."""
    spec = RandomPoseSpec()
    poses = []
    while len(poses) < count:
        pose = sample_pose(spec, CAMERA, target, rng)
        if target.kind != "marked_sphere" or sphere_in_fov(CAMERA, pose, target.rho):
            poses.append(pose)
    return Pose.stack(poses)


def rendered_worlds(target: Target, poses: Pose) -> Worlds:
    """One world per pose (n,) of a scene of ``target``, at rest."""
    worlds = Worlds(Scene(target, CAMERA), len(poses))
    worlds.reset(poses)
    return worlds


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
    """Detections (n, P, 2) nearer another feature's projection (truth (n, P, 2), NaN where not visible) than their own."""
    distances = np.linalg.norm(detected[:, :, None] - truth[:, None], axis=-1)  # (n, detected, true)
    nearest = np.argmin(np.where(np.isnan(distances), np.inf, distances), axis=-1)
    return int((found & (nearest != np.arange(detected.shape[1]))).sum())


def study_detector(kind: str, count: int, rng: np.random.Generator) -> dict:
    target = make_target(kind)
    poses = draw_poses(target, count, rng)
    worlds = rendered_worlds(target, poses)
    state = worlds.truth(worlds.all)
    truth = AnalyticSensor(CAMERA, target).measure(state.target_in_camera, state.view, state.time, state.worlds)
    marker_ids = [worlds.scene.model.geom(f"marker_{k}").id for k in range(target.num_features)]
    blobs, missed = [], Counter()
    with RenderedSensor(worlds, CAMERA) as sensor:
        measured = sensor.measure(state)
        status = measured.extras["status"]
        radius_px = CAMERA.fx * target.marker_radius / state.view.depth
        lost = truth.visible & ~measured.visible & (radius_px >= MIN_RADIUS_PX)
        for world in worlds.all:
            worlds.load(world)
            segmentation = sensor.renderer.segmentation()
            blobs.append(blob_centroids(segmentation, marker_ids))
            for k in np.flatnonzero(lost[world]):
                cause = "behind another marker" if overlapped(segmentation, marker_ids, k) else "in the clear"
                missed[f"{status[world, k]} ({cause})"] += 1
        indistinguishable = int((~sensor.detector.distinguishable).sum())
    blobs = np.stack(blobs)
    both = measured.visible & truth.visible
    pnp = np.empty((0, 2))
    if target.num_features >= 4:
        pnp = pose_errors(*estimate_pose(measured.pixels, measured.visible, target.points, CAMERA), poses)
    return dict(
        errors=np.linalg.norm(measured.pixels - truth.pixels, axis=-1)[both],
        blob_bias=np.linalg.norm(blobs - truth.pixels, axis=-1)[both],
        detector=np.linalg.norm(measured.pixels - blobs, axis=-1)[both],
        false=false_correspondences(measured.pixels, measured.visible, truth.pixels),
        extra=int((measured.visible & ~truth.visible).sum()), missed=missed,
        statuses=Counter(status[truth.visible].tolist()), indistinguishable=indistinguishable,
        pnp=pnp,
    )


def pose_errors(estimate: Pose, solved: np.ndarray, truth: Pose) -> np.ndarray:
    """(n, 2): translation error in mm and rotation error in deg; NaN where no pose was found."""
    translation = 1e3 * np.linalg.norm(estimate.d - truth.d, axis=-1)
    rotation = np.degrees(rotation_distance(estimate.R, truth.R))
    return np.where(solved[:, None], np.column_stack([translation, rotation]), np.nan)


def angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The angles between the rows of a and b (n, 3)."""
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.einsum("ni,ni->n", a, b))


def study_sphere(count: int, rng: np.random.Generator) -> dict:
    target = make_target("marked_sphere")
    poses = draw_poses(target, count, rng)
    worlds = rendered_worlds(target, poses)
    with RenderedSensor(worlds, CAMERA) as sensor:
        y = sensor.measure(worlds.truth(worlds.all)).sphere
    Q, radius, centre = camera_map(poses, target.radius)
    rows = np.column_stack([
        angles(y.centre, centre), y.radius / radius - 1.0, angles(y.Q[..., 0], Q[..., 0]), angles(y.Q[..., 1], Q[..., 1]),
    ])
    marks = CAMERA.project(poses.apply(target.points))
    measured = y.measured
    return dict(
        rows=rows[measured], unmeasured=int((~measured).sum()),
        chords=np.linalg.norm(marks[:, 1] - marks[:, 0], axis=-1)[measured],
    )


def study_homography(count: int, rng: np.random.Generator) -> dict:
    """Each pose alone against the goal (no continuity from an unrelated previous pose)."""
    target = make_target("truncated_pyramid")
    goal_worlds = rendered_worlds(target, Pose.stack([GOAL]))
    with RenderedSensor(goal_worlds, CAMERA) as sensor:
        desired = sensor.measure(goal_worlds.truth(goal_worlds.all))
    reconstructor = HomographyReconstructor(CAMERA, desired.pixels, target.points)
    noise_rng = np.random.default_rng(rng.integers(2**32))
    poses = draw_poses(target, count, rng)
    worlds = rendered_worlds(target, poses)
    with RenderedSensor(worlds, CAMERA) as sensor:
        current = sensor.measure(worlds.truth(worlds.all)).pixels
    noisy = current + NOISE_PX * noise_rng.standard_normal(current.shape)
    R_e, alpha = poses.R @ GOAL.R.T, poses.d[:, 2] / GOAL.d[2]
    columns, failed = [], Counter()
    for label, pixels in (("noise-free", current), ("3 px", noisy)):
        found = reconstructor.reconstruct(pixels, np.zeros(len(poses), dtype=int))
        failed[label] += int((~found.valid).sum())
        columns += [np.degrees(rotation_distance(found.rotation, R_e)), found.alpha / alpha - 1.0]  # NaN where not valid
    return dict(rows=np.column_stack(columns), failed=+failed)


def print_homography(r: dict) -> None:
    rows = r["rows"]
    print(f"\ntruncated_pyramid homography vs the true relative pose: {len(rows)} poses, "
          f"no reconstruction: {dict(r['failed']) or 'none'}")
    for j, label in enumerate(("noise-free", f"{NOISE_PX:g} px noise")):
        rotation, alpha = rows[:, 2 * j], np.abs(rows[:, 2 * j + 1]) * 100.0
        rotation, alpha = rotation[np.isfinite(rotation)], alpha[np.isfinite(alpha)]
        quantiles = "  ".join(f"p{q} {np.percentile(rotation, q):.3f}" for q in (50, 75, 90, 95, 99))
        print(f"  {label:14s} R_e error (deg): {quantiles}  max {rotation.max():.3f}")
        quantiles = "  ".join(f"p{q} {np.percentile(alpha, q):.3f}" for q in (50, 75, 90, 95, 99))
        print(f"  {label:14s} |alpha error| (%): {quantiles}  max {alpha.max():.3f}")


def print_pnp(kind: str, errors: np.ndarray) -> None:
    found = errors[np.isfinite(errors[:, 0])]
    print(f"  PnP ({len(found)} of {len(errors)} poses solved): translation (mm) median {np.median(found[:, 0]):.3f} "
          f"p99 {np.percentile(found[:, 0], 99):.3f};  rotation (deg) median {np.median(found[:, 1]):.4f} "
          f"p99 {np.percentile(found[:, 1], 99):.4f}")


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
    if len(r["pnp"]):
        print_pnp(kind, r["pnp"])


def print_sphere(r: dict) -> None:
    rows = r["rows"]
    print(f"\nmarked_sphere y = (Q, lambda, s): {len(rows)} poses measured, {r['unmeasured']} not")
    for j, (name, scale, unit) in enumerate([("s", 1e3, "mrad"), ("lambda", 100.0, "%"), ("q1", 1e3, "mrad"), ("q2", 1e3, "mrad")]):
        values = np.abs(rows[:, j]) * scale
        extra = f"  mean {rows[:, j].mean() * scale:+.3f}" if name == "lambda" else ""
        print(f"  {name:6s} error ({unit}): median {np.median(values):.3f}  p90 {np.percentile(values, 90):.3f}  max {values.max():.3f}{extra}")
    print(f"  mark-to-arrow chord (px): median {np.median(r['chords']):.1f}  (q2 error ~ centroid error across the arrow / chord)")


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
    if "truncated_pyramid" in args.targets:
        print_homography(study_homography(args.poses, np.random.default_rng(args.seed)))


if __name__ == "__main__":
    main()
