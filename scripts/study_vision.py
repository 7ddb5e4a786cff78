"""The rendered camera against the analytic sensor over each target's standard workspace.

For each target, ``--poses`` (200) poses drawn over the standard tests' distances and tilts
(the tests of scenarios/studies/benchmark.yaml: the nearest and farthest start or goal, the largest tilt), seeded:
the target at a distance in [near, far] along a ray through a random image point, turned by a tilt in [0, max] off
that line of sight (about a random axis across it) and a roll in [-180, 180] deg about it, kept where the analytic
sensor sees every feature with at least 10 px margin (and, for the marked sphere, its whole outline in view). The
tilt is measured from the line of sight as the tests' is: their targets sit on the optical axis, turned about a
camera axis, so the largest tilt is the most oblique view they give (a tilt about a camera axis at an image
corner would add the ray's angle, up to 27 deg in a 45 deg camera, and show a face tilted 75 deg nearly edge-on).
Each pose is rendered noise-free by the target's camera (fast settings, the scene's lights, no
shadows) and measured by the rendered sensor from the whole image (no tracking): the tags by OpenCV's
ArUco detector, the sphere's outline by its colour and its prints by their black ink.

Printed targets: every feature found (share of features over all poses, and by tilt band; the marked sphere
also by its mark's viewing angle, the angle between the print's normal and its own line of sight, which
reaches 90 deg at the sphere's limb), and the
found features' pixel error against the analytic projection (median, p99, max). Then why features were
missed, from the ground truth of each pose (the projected tag corners and MuJoCo's segmentation image,
which the sensor never sees): a feature's tag is *clipped* when part of it lies within ArUco's 3 px border
(TAG_BORDER_PX) of the image's edge (a feature 10 px inside the image may carry a tag that reaches out of it:
the pyramid's base vertices sit beside their tags), *occluded* when another surface hides over 1% of its
inside (the point cloud's nearer plates seen obliquely), else in view; the features in view are counted
by the tag's resolution, the image pixels across one of its cells along its shortest side (a face seen at
70 deg squeezes its tags' cells to 2 px and fewer). Marked sphere: its mark
and arrow found, their pixel errors, and y's errors against c(H): lambda (relative), s, q1, q2 (mrad).

``--effects``: the same poses measured again under each of the camera's effects (EFFECTS: shadows, image noise,
exposure, gamma, both a gamma and shadows or noise, radial distortion; the noise seeded by pose), the share of features found and the pixel error
under each (against the ideal projection: the sensor undistorts what it measures).

Run: ``python scripts/study_vision.py [--poses 200] [--seed 0] [--only polyhedron_face] [--effects] [--json out.json]``.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import NamedTuple

import vsim  # noqa: F401  (chooses the GL back end before mujoco is imported)
import cv2
import numpy as np

from vsim.camera import Camera
from vsim.cli import ScriptParser
from vsim.run.atomic import write_text
from vsim.math.se3 import Pose, axis_angle_to_matrix, rot_z, so3_exp
from vsim.math.sphere_map import camera_map
from vsim.prints import TAG_CELLS
from vsim.sensing.analytic import sphere_in_fov, view_features
from vsim.sensing.effects import ImageEffects
from vsim.sensing.rendered import RenderedSensor
from vsim.sim.render import CameraRenderer
from vsim.sim.scene import Scene
from vsim.sim.worlds import Worlds
from vsim.targets import Target, make_target
from vsim.vision.fiducials import TAG_BORDER_PX, TagLayout

MARGIN_PX = 10.0
TILT_BANDS_DEG = (0.0, 30.0, 45.0, 60.0, 75.0)
#: Bands of the marked sphere's mark's viewing angle: between its print's normal and the line of sight to it.
VIEW_BANDS_DEG = (0.0, 30.0, 45.0, 60.0, 75.0, 90.0)
#: A tag is occluded when less than this share of its inside (its projection less a pixel all round) shows it.
UNOCCLUDED_SHARE = 0.99
#: Bands of a tag's resolution: image pixels per cell along its shortest projected side.
CELL_BANDS_PX = (0.0, 2.0, 3.0, 4.0, np.inf)
#: --effects: (label, the camera's effects, the scene's shadow map on).
EFFECTS = (
    ("shadows", ImageEffects(), True),
    ("image noise 3", ImageEffects(noise=3.0), False),
    ("exposure 0.5", ImageEffects(exposure=0.5), False),
    ("exposure 2", ImageEffects(exposure=2.0), False),
    ("gamma 0.6", ImageEffects(gamma=0.6), False),
    ("shadows, gamma 0.6", ImageEffects(gamma=0.6), True),
    ("gamma 2.2", ImageEffects(gamma=2.2), False),
    ("gamma 2.2, noise 3", ImageEffects(gamma=2.2, noise=3.0), False),
    ("distortion -0.2, 0.05", ImageEffects(distortion=(-0.2, 0.05)), False),
)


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
        turn = axis_angle_to_matrix(np.array([np.cos(heading), np.sin(heading), 0.0]), tilt) @ rot_z(rng.uniform(-np.pi, np.pi))
        pixel = rng.uniform([0.0, 0.0], [camera.width, camera.height])
        ray = camera.pixel_to_ray(pixel)
        R = line_of_sight(ray) @ turn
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


def line_of_sight(ray: np.ndarray) -> np.ndarray:
    """The smallest rotation taking the optical axis e3 to the unit ``ray``: about e3 x ray by the angle between
    them (so3_exp of that rotation vector, |e3 x ray| = sin(angle); np.sinc keeps it finite on the axis)."""
    angle = np.arccos(np.clip(ray[2], -1.0, 1.0))
    return so3_exp(np.cross([0.0, 0.0, 1.0], ray) / np.sinc(angle / np.pi))


def measure(
    space: Workspace, target: Target, poses: Pose, effects: ImageEffects = ImageEffects(), shadows: bool = False
) -> tuple[object, float]:
    """The rendered sensor's measurement of every pose (one world each, measured from the whole image; the
    image noise seeded by the pose's index), and the seconds per image."""
    worlds = Worlds(Scene(target, space.camera), len(poses))
    worlds.reset(poses)
    with RenderedSensor(worlds, space.camera, effects=effects, seeds=np.arange(len(poses)), shadows=shadows) as sensor:
        sensor.measure(worlds.truth(worlds.all[:1]))  # the GL context and the textures
        sensor.reset()
        started = time.perf_counter()
        measurement = sensor.measure(worlds.truth(worlds.all))
        return measurement, (time.perf_counter() - started) / len(poses)


class TagViews(NamedTuple):
    """Each feature's tag as the camera sees it, per pose (n, P): wholly inside the image's border, unhidden,
    and its resolution (px per cell along its shortest projected side)."""

    inside: np.ndarray
    unoccluded: np.ndarray
    pixels_per_cell: np.ndarray


def tag_views(space: Workspace, target: Target, poses: Pose) -> TagViews:
    """The ground truth of the features' tags: their projected corners and the segmentation image."""
    scene, layout = Scene(target, space.camera), TagLayout.of(target)
    worlds = Worlds(scene, len(poses))
    worlds.reset(poses)
    tags = [sheet for sheet in target.sheets for _ in sheet.tags]  # the sheet of each tag, in the layout's order
    projected = space.camera.project(poses.apply(target.tag_corners.reshape(-1, 3))).reshape(len(poses), len(tags), 4, 2)
    inside = space.camera.in_image(projected.reshape(len(poses), -1, 2), TAG_BORDER_PX).reshape(len(poses), len(tags), 4).all(-1)
    sides = np.linalg.norm(projected - np.roll(projected, 1, axis=2), axis=-1).min(axis=-1)
    shown = np.zeros((len(poses), len(tags)))
    geom_ids = [scene.model.geom(sheet.name).id for sheet in tags]
    with CameraRenderer(scene) as renderer:
        for pose in range(len(poses)):
            worlds.load(pose)
            segmentation = renderer.segmentation()
            for row, geom in enumerate(geom_ids):
                area = np.zeros(segmentation.shape, np.uint8)
                cv2.fillConvexPoly(area, np.round(16 * projected[pose, row]).astype(np.int32), 1, shift=4)
                inner = cv2.erode(area, np.ones((3, 3), np.uint8)) > 0
                shown[pose, row] = (segmentation[inner] == geom).mean() if inner.any() else 0.0
    feature = layout.feature_tag
    return TagViews(inside[:, feature], shown[:, feature] >= UNOCCLUDED_SHARE, sides[:, feature] / TAG_CELLS)


def miss_summary(found: np.ndarray, views: TagViews) -> dict:
    """Shares of the features whose tags are clipped, occluded, and in view; the share of those in view found,
    by resolution band."""
    clipped = ~views.inside
    occluded = views.inside & ~views.unoccluded
    in_view = views.inside & views.unoccluded
    bands = {}
    for low, high in zip(CELL_BANDS_PX[:-1], CELL_BANDS_PX[1:]):
        rows = in_view & (views.pixels_per_cell >= low) & (views.pixels_per_cell < high)
        if rows.any():
            bands[f"{low:.0f}-{high:.0f}" if np.isfinite(high) else f">={low:.0f}"] = {
                "features": int(rows.sum()), "found": float(found[rows].mean())}
    return {
        "clipped": float(clipped.mean()), "clipped_found": float(found[clipped].mean()) if clipped.any() else None,
        "occluded": float(occluded.mean()), "occluded_found": float(found[occluded].mean()) if occluded.any() else None,
        "in_view": float(in_view.mean()), "in_view_found": float(found[in_view].mean()) if in_view.any() else None,
        "by_resolution": bands,
    }


def error_summary(errors: np.ndarray) -> dict:
    if not len(errors):
        return {"median": None, "p99": None, "max": None}
    return {"median": float(np.median(errors)), "p99": float(np.percentile(errors, 99)), "max": float(errors.max())}


def found_and_errors(measurement, projected: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The features found (n, P) and the found ones' pixel errors against their projections (n, P, 2)."""
    found = np.isfinite(measurement.pixels).all(axis=-1)
    return found, np.linalg.norm(measurement.pixels - projected, axis=-1)[found]


def under_effects(space: Workspace, target: Target, poses: Pose, projected: np.ndarray) -> dict:
    """Per entry of EFFECTS: the share of features found and the found ones' pixel errors."""
    table = {}
    for label, effects, shadows in EFFECTS:
        found, errors = found_and_errors(measure(space, target, poses, effects, shadows)[0], projected)
        table[label] = {"found": float(found.mean()), "pixel_error_px": error_summary(errors)}
    return table


def study_target(space: Workspace, count: int, seed: int, effects: bool = False) -> dict:
    target = make_target(space.target)
    poses, tilts = draw_poses(space, target, count, np.random.default_rng(seed))
    measurement, seconds = measure(space, target, poses)
    projected = space.camera.project(poses.apply(target.points))
    found, errors = found_and_errors(measurement, projected)  # (n, P), (found,)
    bands = found_by_band(tilts, found, [edge for edge in TILT_BANDS_DEG if edge <= space.max_tilt_deg + 1e-9])
    views = viewing_angles(poses, target.points[0]) if target.kind == "marked_sphere" else None  # at its mark
    result = {
        "target": space.target, "camera": f"{space.camera.width}x{space.camera.height} fx {space.camera.fx:.0f}",
        "distance_m": [space.near, space.far], "max_tilt_deg": space.max_tilt_deg, "poses": len(poses),
        "features": int(found.size), "found": float(found.mean()), "all_found_poses": float(found.all(axis=1).mean()),
        "pixel_error_px": error_summary(errors), "by_tilt": bands,
        "seconds_per_image": seconds,
    }
    if target.kind == "marked_sphere":
        result["by_mark_view_angle"] = found_by_band(views, found, VIEW_BANDS_DEG)
        result["sphere"] = sphere_errors(measurement.sphere, camera_map(poses, target.radius))
    else:
        result["misses"] = miss_summary(found, tag_views(space, target, poses))
    if effects:
        result["effects"] = under_effects(space, target, poses, projected)
    return result


def found_by_band(values: np.ndarray, found: np.ndarray, edges) -> dict:
    """For each band [low, high) of ``edges`` holding some of the poses' ``values`` (n,): its poses and the share of
    their features found (``found`` (n, P))."""
    bands = {}
    for low, high in zip(edges[:-1], edges[1:]):
        rows = (values >= low) & (values < high)
        if rows.any():
            bands[f"{low:.0f}-{high:.0f}"] = {"poses": int(rows.sum()), "found": float(found[rows].mean())}
    return bands


def viewing_angles(poses: Pose, point=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(n,) degrees between the target's z axis and the line of sight from the pinhole to ``point`` (target
    frame; its origin by default): at the origin of the poses :func:`draw_poses` draws, their tilt. At the marked
    sphere's mark b = -rho e3, whose outward normal is -e3, it is the angle between the print's normal and its
    line of sight: 90 deg at the sphere's limb."""
    seen_at = poses.apply(np.asarray(point, dtype=float)[None])[:, 0]
    sight = seen_at / np.linalg.norm(seen_at, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip((poses.R[..., :, 2] * sight).sum(axis=-1), -1.0, 1.0)))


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
    for band, figures in result.get("by_mark_view_angle", {}).items():
        print(f"    its mark seen {band:>6s} deg off its line of sight: {figures['poses']:4d} poses, {100 * figures['found']:6.2f}% found")
    if "misses" in result:
        misses = result["misses"]
        share = lambda value: "-" if value is None else f"{100 * value:.1f}%"  # noqa: E731
        print(f"  tags clipped     {share(misses['clipped'])} of features (found {share(misses['clipped_found'])}); "
              f"occluded {share(misses['occluded'])} (found {share(misses['occluded_found'])}); "
              f"in view {share(misses['in_view'])} (found {share(misses['in_view_found'])})")
        for band, figures in misses["by_resolution"].items():
            print(f"    in view, {band:>4s} px/cell: {figures['features']:5d} features, {100 * figures['found']:6.2f}% found")
    if "sphere" in result:
        sphere = result["sphere"]
        print(f"  y measured       {100 * sphere['measured']:.1f}% of poses")
        for name, unit in (("lambda_rel", ""), ("s_mrad", " mrad"), ("q1_mrad", " mrad"), ("q2_mrad", " mrad")):
            figures = sphere[name]
            print(f"    {name:10s} median {figures['median']:.4f}  p99 {figures['p99']:.4f}  max {figures['max']:.4f}{unit}")
    for label, figures in result.get("effects", {}).items():
        pixel = figures["pixel_error_px"]
        errors = "" if pixel["median"] is None else f"  pixel error median {pixel['median']:.3f}  p99 {pixel['p99']:.3f}  max {pixel['max']:.3f} px"
        print(f"  under {label:22s} {100 * figures['found']:6.2f}% found{errors}")


def main() -> None:
    parser = ScriptParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=200, help="poses drawn per target (default 200; 30 for a quick look)")
    parser.add_argument("--seed", type=int, default=0, help="the poses' seed (default 0)")
    parser.add_argument("--only", nargs="*", default=None, help="targets to study (default: all four)")
    parser.add_argument("--effects", action="store_true", help="also measure the poses under each of the camera's effects")
    parser.add_argument("--json", default=None, help="also write the table as JSON here")
    args = parser.parse_args()
    if args.poses < 1:
        parser.error(f"--poses {args.poses}: accepted: 1 or more")
    unknown = sorted(set(args.only or ()) - {space.target for space in WORKSPACES})
    if unknown:
        parser.error(f"--only {unknown[0]}: accepted: {', '.join(space.target for space in WORKSPACES)}")
    if args.json:
        parser.output_file(args.json, "--json")
    results = []
    for space in WORKSPACES:
        if args.only and space.target not in args.only:
            continue
        result = study_target(space, args.poses, args.seed, args.effects)
        report(result)
        results.append(result)
    if args.json:
        write_text(args.json, json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
