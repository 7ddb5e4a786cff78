"""Random initial and goal poses for sweeps, drawn (seeded) until every feature is in view (and, for the rendered
camera, the whole tag that carries it: the detector reads no tag cut by the image's border).

Each candidate takes its random numbers from ``rng`` in a fixed order (distance, lateral x,
lateral y, roll: uniform; tilt axis: two normals; tilt angle: uniform), so a seed gives the same
poses everywhere.
"""
from __future__ import annotations

import math

import numpy as np

from vsim.camera import Camera
from vsim.math.se3 import Pose, rot_z, so3_exp
from vsim.run.scenario import ScenarioError
from vsim.sensing.analytic import view_features
from vsim.targets import Target
from vsim.vision.fiducials import TAG_BORDER_PX, feature_tag_corners

MAX_DRAWS = 10_000


class SamplingError(ScenarioError):
    pass


def _candidate_numbers(rng: np.random.Generator) -> np.ndarray:
    """One candidate's random numbers (7,) in their fixed order: distance, lateral x, lateral y, roll (uniform),
    the tilt axis (two normals), the tilt angle (uniform)."""
    return np.concatenate([rng.random(4), rng.normal(size=2), [rng.random()]])


def draw_candidates(spec, camera: Camera, rngs: list[np.random.Generator]) -> Pose:
    """A candidate pose from each generator (n,): the target at ``distance`` along a ray inside ``lateral_fraction``
    of the image half-size (the half-angles to the nearer edge, both sides of the optical axis alike), tilted by up
    to ``tilt_deg`` about a random axis in the image plane, rolled by ``roll_deg`` about the optical axis:
    R = exp(tilt [k]x) Rz(roll)."""
    u_distance, u_x, u_y, u_roll, axis_x, axis_y, u_tilt = np.array([_candidate_numbers(rng) for rng in rngs]).T
    distance = spec.distance[0] + (spec.distance[1] - spec.distance[0]) * u_distance
    tan_x, tan_y = (math.tan(angle) for angle in camera.half_fov())
    x = tan_x * spec.lateral_fraction * (2.0 * u_x - 1.0)
    y = tan_y * spec.lateral_fraction * (2.0 * u_y - 1.0)
    roll = np.radians(spec.roll_deg[0] + (spec.roll_deg[1] - spec.roll_deg[0]) * u_roll)
    axis = np.stack([axis_x, axis_y, np.zeros_like(axis_x)], axis=-1)
    tilt = np.radians(spec.tilt_deg * u_tilt)
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    unit_axis = np.divide(axis, norm, out=np.zeros_like(axis), where=norm > 0.0)
    scale = distance / np.sqrt(x * x + y * y + 1.0)
    return Pose(so3_exp(tilt[:, None] * unit_axis) @ rot_z(roll), np.stack([x * scale, y * scale, scale], axis=-1))


def in_view(
    poses: Pose, camera: Camera, target: Target, margin_px: float, tag_corners: np.ndarray | None = None
) -> np.ndarray:
    """(n,) every feature in front of the camera, at least ``margin_px`` inside the image, and not hidden by the body;
    given ``tag_corners`` (target frame, (..., 3): :func:`vsim.vision.fiducials.feature_tag_corners`), every one of
    them in front and TAG_BORDER_PX inside the image as well."""
    view = view_features(camera, target, poses)
    margins = camera.border_margin(view.pixels)
    seen = view.in_front.all(axis=-1) & (margins >= margin_px).all(axis=-1) & view.unoccluded.all(axis=-1)
    if tag_corners is None:
        return seen
    pixels, in_front, _ = camera.project_in_front(poses.apply(np.reshape(tag_corners, (-1, 3))))
    return seen & (in_front & camera.in_image(pixels, TAG_BORDER_PX)).all(axis=-1)


def sample_poses(
    spec, camera: Camera, target: Target, rngs: list[np.random.Generator], label: str = "random", whole_tags: bool = False
) -> Pose:
    """A pose from each generator (n,) with every feature visible at least ``spec.margin_px`` inside the image (and,
    with ``whole_tags``, the whole tag that carries it: :func:`in_view`): each generator's candidates drawn until
    one is in view (one candidate of every generator still drawing at a time). A margin that leaves no pixel of the
    image is refused at once; errors name ``label`` (the spec's field)."""
    deepest = float(camera.border_margin((camera.size - 1.0) / 2.0))  # the image centre's margin
    if spec.margin_px >= deepest:
        raise SamplingError(
            f"{label}: margin_px {spec.margin_px:g} leaves no pixel of the {camera.width}x{camera.height} image; "
            f"accepted: below {deepest:g}"
        )
    tag_corners = feature_tag_corners(target) if whole_tags else None
    poses = Pose.identity(len(rngs))
    drawing = np.arange(len(rngs))
    for _ in range(MAX_DRAWS):
        candidates = draw_candidates(spec, camera, [rngs[row] for row in drawing.tolist()])
        seen = in_view(candidates, camera, target, spec.margin_px, tag_corners)
        poses.R[drawing[seen]], poses.d[drawing[seen]] = candidates.R[seen], candidates.d[seen]
        drawing = drawing[~seen]
        if len(drawing) == 0:
            return poses
    raise SamplingError(
        f"{label}: no pose with every feature{' and its tag' if whole_tags else ''} in view was found in "
        f"{MAX_DRAWS} draws; widen distance or lower margin_px"
    )
