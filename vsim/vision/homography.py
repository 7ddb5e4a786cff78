"""Paper 002's reconstruction (6)-(7): R_e and alpha = z/z* from the homography of the upper face.

The truncated pyramid (vsim.targets.TruncatedPyramid) gives 8 image points per
view: 0-3 are the upper face X1 (the plane z = 0 of the feature frame {I}, whose
origin is the face's centroid), 4-7 the larger face X2 at z = +c, behind it.
Every function works on a batch of views, one per row (n, ...).

Homography direction. With ``p_j = R_e p_j* + t`` (``R_e = R R*^T``,
``t = p - R_e p*``) and the plane ``n^T p_j* = d`` in the *desired* camera frame,
``p_j = H p_j*`` with ``H = R_e + t n^T / d``; in images ``y_j = (z_j*/z_j) H y_j*``
(the paper's eq. (6) prints the ratio upside down). So H maps the desired view to
the current one, ``cv2.findHomography(desired, current)``; the other direction
decomposes into ``R_e^T``. In pixels ``G = K H K^-1`` with the controller's K.

Scale and sign. The Euclidean ``R_e + t n^T/d`` has middle singular value 1, so H
is divided by sigma_2; its sign makes the depth ratio positive (points in front
of both cameras). The origin of {I} lies on the plane, so ``alpha = z/z* = e3^T H y*``
with y* the desired image of the centroid, and ``alpha y = H y*`` (eq. 7).

Centroid. X1 is a rectangle, so its centroid is where the diagonals x1-x3 and
x2-x4 cross; perspective keeps incidence, so its image y is where the image
diagonals cross (Sec. 4).

Decomposition. cv2.decomposeHomographyMat returns two rotations, each with (t, n)
and (-t, -n). Its closed form (Malis and Vargas) takes square roots of minors of
H^T H - I that vanish when a right singular vector of H for sigma = 1 has a zero
component, e.g. when t is parallel to R_e n (a pure translation along the optical
axis with the face facing the camera, with or without a tilt about x or y): rounding
makes them negative and every output NaN, which left the controller standing still.
There :func:`decompose_homography` (Faugeras' SVD form, the same four solutions
elsewhere, tests/test_homography.py) takes over.

Choosing among the decompositions. The rule, in order:

1. Orientation: of each twin keep the one that puts the desired upper points
   in front of the plane's camera side, ``sum_j n^T y_j* > 0``.
2. Consistency with the target model, X2 included (paper Sec. 4 applies the
   planar reconstruction to the pairs (Y1, X1) and (Y2, X2)): the desired pose
   (R*, p*) is solved once from the goal image (PnP on the seen points, vsim.vision.pnp);
   each candidate implies the current pose ``(R_e R*, alpha z* y)``, and the one
   whose implied pose reprojects the seen model points (both faces) with the
   smaller RMS error wins, if the two RMS errors differ by more than ``margin_px``
   or the larger is over DECISIVE_RATIO times the smaller.
3. Continuity: otherwise the rotation nearest (geodesic angle) to the previous
   choice wins; without a previous choice, the smaller RMS error (or, without
   a model, the first candidate).

Why not the simpler tests. With 3 px noise the decomposition is ill-conditioned
near convergence: noise in the perspective row of H turns into a spurious
``t n^T`` (|t/d| of 0.1-0.5 at the goal) with a normal almost orthogonal to the
optical axis, while the wrong twin gets a normal close to the true one. "All
points in front of both cameras" then keeps the wrong rotation in most frames, a
normal prior likewise, and the image-only X2 test (distance of the X2 points to
their epipolar lines) decides right in only 50-70% of frames because c = 0.04 m
gives a few pixels of parallax. Continuity alone follows the wrong branch once
noise swaps the two where they come close, and the closed loop settles where that
branch reads R_e = I: with p = p* and R_e about an axis in the feature plane, the
twin of R_e is exactly I; the Sec. 4 runs ended 15-30 deg off. The model test
picks right in 80-95% of frames and, when wrong, mostly between candidates a few
degrees apart; being memoryless, it cannot lock in (tests/test_homography.py).
Continuity still decides where the model test does not, and with the margin alone
it locked in without noise: near the goal the twins are a fraction of a degree
apart (RMS gap 0.08 px at 0.1 deg, 0.8 px at 1 deg), so below 0.6 deg step 3
chose, and once it held the twin I the camera stopped 0.14 deg off the goal for
good (paper002_pyramid, ideal J trial 0), though the true candidate reprojected to
4e-5 px against the twin's 0.11 px. The ratio test makes such a gap decisive:
noise gives both candidates about its own RMS error (2.5-3.5 px at 3 px), far
from a ratio of 2.

Computation. The two OpenCV calls run per view (:func:`pixel_homographies`,
:func:`opencv_decompositions`); the rest (scaling, centroid, side test, the rule) runs over
the rows, its branches as masks. ``cv2.findHomography`` converts the points to float32:
on exact 4-point data it leaves 2-4e-5 px of residual (errors of ~5e-7 in H, up to 3e-5 rad
in R_e) where the view is well conditioned (paper 002's Sec. 4 start, views near the goal: 4.5e-6 rad);
a far, oblique view of a small face is not (6.7e-3 rad at 6.1 m with the face 14 px across, its exact H
nearly singular; a float64 DLT leaves 8.6e-5 rad there): far less than a pixel of noise costs such a view.
"""
from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from vsim.camera import IN_FRONT_DEPTH, Camera
from vsim.math.se3 import cross, rotation_distance
from vsim.vision.pnp import estimate_pose

UPPER = slice(0, 4)
#: cv2.decomposeHomographyMat's test for a pure rotation (one solution, R = H, t = n = 0), on the
#: largest entry of H^T H - I; decompose_homography applies it to the spectral norm.
PURE_ROTATION_TOLERANCE = 1e-3
#: A homography whose middle singular value is not above this has no Euclidean scale.
MIN_SIGMA_2 = 1e-12
#: Reconstruction.rule: which step of the rule chose (the index of the name).
RULES = ("unique", "model", "continuity", "first")
UNIQUE, MODEL, CONTINUITY, FIRST = range(len(RULES))
#: Step 2 is decisive where the larger RMS error is over this many times the smaller (or past the margin).
DECISIVE_RATIO = 2.0
_IDENTITY = np.eye(3)


def homogeneous_normalized(pixels: np.ndarray, camera: Camera) -> np.ndarray:
    """Rows (x, y, 1) = K^-1 (u, v, 1) for pixels (..., 2) (``Camera.pixel_to_normalized``); NaN pixels stay NaN."""
    xy = camera.pixel_to_normalized(pixels)
    return np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)


def diagonal_intersection(quad: np.ndarray) -> np.ndarray:
    """Crossing (..., 3) = (x, y, 1) of the diagonals 0-2 and 1-3 of quadrilaterals (..., 4, 2 or 3).

    With q_i = (x_i, y_i, 1), the diagonals are the lines q0 x q2 and q1 x q3; they meet at
    their cross product. NaN where the diagonals are parallel, |(l x m)_3| <= 1e-12 |l x m|.
    """
    xy = np.asarray(quad, dtype=float)[..., :2]
    q = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
    crossing = cross(cross(q[..., 0, :], q[..., 2, :]), cross(q[..., 1, :], q[..., 3, :]))
    third = crossing[..., 2:]
    parallel = np.abs(third) <= 1e-12 * np.linalg.norm(crossing, axis=-1, keepdims=True)
    return np.where(parallel, np.nan, crossing / np.where(third == 0.0, 1.0, third))


def pixel_homographies(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """G (n, 3, 3) with target ~ G source, ``cv2.findHomography(source, target, 0)`` per view of the
    (n, 4, 2) pixels; NaN where OpenCV finds none (or a row is not finite)."""
    source, target = (np.ascontiguousarray(p, dtype=float) for p in (source, target))
    G = np.full((len(source), 3, 3), np.nan)
    for row in np.flatnonzero(np.isfinite(source).all(axis=(1, 2)) & np.isfinite(target).all(axis=(1, 2))):
        found, _ = cv2.findHomography(source[row], target[row], 0)
        if found is not None:
            G[row] = found
    return G


def euclidean_homography(
    G: np.ndarray, K: np.ndarray, K_inv: np.ndarray, desired_centroid: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(H (n, 3, 3), found (n,)): H = K^-1 G K / (+-sigma_2), current ~ H desired in normalized coordinates.

    Dividing by the middle singular value sigma_2 makes H Euclidean; the sign makes the depth
    ratio e3^T H y* at the desired centroid y* (n, 3) (the diagonals' crossing, inside the face)
    positive. Not found (H NaN) where G is NaN or sigma_2 <= MIN_SIGMA_2.
    """
    finite = np.isfinite(G).all(axis=(1, 2))
    H = K_inv @ np.where(finite[:, None, None], G, _IDENTITY) @ K
    squares = np.linalg.eigvalsh(np.swapaxes(H, 1, 2) @ H)  # sigma^2, ascending: the eigenvalues of H^T H
    sigma_2 = np.sqrt(np.maximum(squares[:, 1], 0.0))
    found = finite & (sigma_2 > MIN_SIGMA_2)
    sign = np.where(np.einsum("ni,ni->n", H[:, 2], desired_centroid) < 0.0, -1.0, 1.0)
    scale = np.where(found, sign * sigma_2, np.nan)
    return H / scale[:, None, None], found


class Decompositions(NamedTuple):
    """Up to 4 solutions H = R + t n^T (t already divided by d) per row, NaN beyond ``count``."""

    rotation: np.ndarray  # (n, 4, 3, 3) R_e = R R*^T
    translation: np.ndarray  # (n, 4, 3) t / d, t = p - R_e p*, current camera frame
    normal: np.ndarray  # (n, 4, 3) n: unit normal of the plane in the desired camera frame, n^T p_j* = d
    count: np.ndarray  # (n,) 4, or 1 for a pure rotation (R = H, t = n = 0)


def _pure_rotation(H: np.ndarray, pure: np.ndarray, solutions: Decompositions) -> Decompositions:
    """``solutions`` with the rows ``pure`` replaced by the single solution (H, 0, 0)."""
    rotation, translation, normal = (field.copy() for field in solutions[:3])
    for field, first in ((rotation, H[pure]), (translation, 0.0), (normal, 0.0)):
        field[pure] = np.nan
        field[pure, 0] = first
    return Decompositions(rotation, translation, normal, np.where(pure, 1, 4))


def decompose_homography(H: np.ndarray) -> Decompositions:
    """All (R, t/d, n) with H = R + t n^T, for Euclidean H (n, 3, 3) (sigma_2 = 1).

    Faugeras' SVD form (Ma, Soatto, Kosecka, Sastry, An Invitation to 3-D Vision,
    Sec. 5.3.3): with H^T H = V diag(s1^2, 1, s3^2) V^T and
    ``u = (sqrt(1 - s3^2) v1 +- sqrt(s1^2 - 1) v3) / sqrt(s1^2 - s3^2)``, the rotation maps
    the orthonormal frame (v2, u, n = v2 x u) to (H v2, H u, H v2 x H u), so
    ``R = H v2 v2^T + H u u^T + (H v2 x H u) n^T`` and ``t = H n - R n``. Four solutions, in
    OpenCV's order: the two rotations each with (t, n) and (-t, -n); when s1 or s3 is 1 (t
    parallel to R n) the two rotations coincide. Near a pure rotation, |H^T H - I| (spectral
    norm) under PURE_ROTATION_TOLERANCE, one solution R = H, t = n = 0.
    """
    H = np.asarray(H, dtype=float)
    _, singular, Vt = np.linalg.svd(H)
    s1, s3 = singular[:, 0] ** 2, singular[:, 2] ** 2
    pure = np.maximum(s1 - 1.0, 1.0 - s3) < PURE_ROTATION_TOLERANCE
    v1, v2, v3 = Vt[:, 0], Vt[:, 1], Vt[:, 2]
    a, b = np.sqrt(np.maximum(1.0 - s3, 0.0)), np.sqrt(np.maximum(s1 - 1.0, 0.0))
    scale = 1.0 / np.sqrt(np.where(pure, 1.0, s1 - s3))
    signs = np.array([1.0, -1.0])[None, :, None]
    u = (a[:, None, None] * v1[:, None] + signs * b[:, None, None] * v3[:, None]) * scale[:, None, None]  # (n, 2, 3)
    v2 = np.broadcast_to(v2[:, None], u.shape)
    normal = cross(v2, u)
    Hv2, Hu = np.einsum("nij,nkj->nki", H, v2), np.einsum("nij,nkj->nki", H, u)
    third = cross(Hv2, Hu)  # = R n
    R = (Hv2[..., :, None] * v2[..., None, :] + Hu[..., :, None] * u[..., None, :]
         + third[..., :, None] * normal[..., None, :])
    t = np.einsum("nij,nkj->nki", H, normal) - third
    twins = [0, 0, 1, 1]
    flip = np.array([1.0, -1.0, 1.0, -1.0])[None, :, None]
    solutions = Decompositions(R[:, twins], flip * t[:, twins], flip * normal[:, twins], np.full(len(H), 4))
    return _pure_rotation(H, pure, solutions)


def opencv_decompositions(H: np.ndarray) -> Decompositions:
    """``cv2.decomposeHomographyMat(H, I)`` per row of Euclidean H (n, 3, 3) (Malis and Vargas' closed
    form); :func:`decompose_homography` in the rows where any of OpenCV's outputs is not finite."""
    count = len(H)
    rotation = np.full((count, 4, 3, 3), np.nan)
    translation, normal = np.full((count, 4, 3, 1), np.nan), np.full((count, 4, 3, 1), np.nan)  # OpenCV's columns
    solutions = np.zeros(count, dtype=int)
    for row in range(count):
        found, rotations, translations, normals = cv2.decomposeHomographyMat(H[row], _IDENTITY)
        rotation[row, :found], translation[row, :found], normal[row, :found] = rotations, translations, normals
        solutions[row] = found
    translation, normal = translation[..., 0], normal[..., 0]
    out = Decompositions(rotation, translation, normal, solutions)
    finite = np.isfinite(rotation).all(axis=(2, 3)) & np.isfinite(translation).all(axis=2) & np.isfinite(normal).all(axis=2)
    broken = np.any(~finite & (np.arange(4) < solutions[:, None]), axis=1)
    if broken.any():  # OpenCV's NaN case (t parallel to R n)
        faugeras = decompose_homography(H[broken])
        for field, replacement in zip(out, faugeras):
            field[broken] = replacement
    return out


class Candidates(NamedTuple):
    """The decompositions that pass step 1, one slot per rotation (n, 2, ...), ``present`` (n, 2)."""

    rotation: np.ndarray  # (n, 2, 3, 3)
    translation: np.ndarray  # (n, 2, 3)
    normal: np.ndarray  # (n, 2, 3)
    present: np.ndarray  # (n, 2) bool

    @property
    def count(self) -> np.ndarray:
        return np.count_nonzero(self.present, axis=1)


def front_side(decompositions: Decompositions, ray_sum: np.ndarray) -> Candidates:
    """Step 1 of the rule: of each (t, n), (-t, -n) twin the one with ``n^T sum_j y_j* > 0``.

    ``ray_sum`` (n, 3) is the sum of the desired upper points' rays (on the camera side of the
    plane); a twin with the plane through that sum has neither. A pure rotation (count 1) is
    its one candidate, in the first slot.
    """
    sides = np.einsum("nkj,nj->nk", decompositions.normal, ray_sum)  # (n, 4)
    first_in_front = sides[:, 0::2] > 0.0
    pick = np.where(first_in_front, [0, 2], [1, 3])
    present = first_in_front | (sides[:, 1::2] > 0.0)
    single = decompositions.count == 1
    pick = np.where(single[:, None], [0, 1], pick)
    present = np.where(single[:, None], [True, False], present)
    rows = np.arange(len(pick))[:, None]
    return Candidates(*(field[rows, pick] for field in decompositions[:3]), present)


def reprojection_rms(
    rotations: np.ndarray, model_in_desired: np.ndarray, position: np.ndarray, camera: Camera, pixels: np.ndarray
) -> np.ndarray:
    """Step 2: RMS pixel errors (n, k) of the model under the current poses that candidates imply.

    ``model_in_desired`` (n, P, 3) holds the model points rotated into the desired camera's
    axes, ``X R*^T``; a candidate R_e of ``rotations`` (n, k, 3, 3) implies the current points
    ``R_e X R*^T + p`` with ``p = alpha z* y`` (``position`` (n, 3)), projected by the
    controller's ``camera``. Only the seen points count (finite ``pixels`` (n, P, 2)); one of
    them behind the camera (z <= IN_FRONT_DEPTH) makes the error infinite.
    """
    points = model_in_desired[:, None] @ np.swapaxes(rotations, -1, -2) + position[:, None, None, :]  # (n, k, P, 3)
    seen = np.isfinite(pixels[..., 0])[:, None, :]  # (n, 1, P)
    depth = np.where(seen, points[..., 2], 1.0)
    behind = np.any(depth <= IN_FRONT_DEPTH, axis=-1)
    safe = np.concatenate([points[..., :2], np.where(depth > IN_FRONT_DEPTH, depth, 1.0)[..., None]], axis=-1)
    squared = np.sum((camera.project(safe) - pixels[:, None]) ** 2, axis=-1)
    mean = np.sum(np.where(seen, squared, 0.0), axis=-1) / np.maximum(np.count_nonzero(seen, axis=-1), 1)
    return np.where(behind, np.inf, np.sqrt(mean))


def choose_candidates(
    candidates: Candidates,
    residuals: np.ndarray,
    margin_px: float,
    previous: np.ndarray,
    has_previous: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Steps 2-3 of the rule: the chosen slot (n,) and the step that chose it (n,), an index into RULES.

    One candidate: UNIQUE. Two: MODEL, the smaller of step 2's ``residuals`` (n, 2) (NaN
    without a model), if they differ by more than ``margin_px`` or the larger is over DECISIVE_RATIO
    times the smaller; else CONTINUITY, the rotation
    nearest to ``previous`` (n, 3, 3) where ``has_previous``; else FIRST, the smaller residual
    (the first candidate without a model). Of two equal values the first wins (as does a NaN).
    """
    two = candidates.count == 2
    first, second = residuals[:, 0], residuals[:, 1]
    larger, smaller = np.maximum(first, second), np.minimum(first, second)
    decisive = (larger > smaller + margin_px) | (larger > DECISIVE_RATIO * smaller)  # inf against inf, or NaN: not
    by_model = np.where(second < first, 1, 0)
    safe_rotation = np.where(candidates.present[..., None, None], candidates.rotation, _IDENTITY)
    distance = rotation_distance(safe_rotation, previous[:, None])
    by_continuity = np.where(distance[:, 1] < distance[:, 0], 1, 0)
    only = np.where(candidates.present[:, 0], 0, 1)
    rule = np.where(~two, UNIQUE, np.where(decisive, MODEL, np.where(has_previous, CONTINUITY, FIRST)))
    chosen = np.where(rule == UNIQUE, only, np.where(rule == CONTINUITY, by_continuity, by_model))
    return chosen, rule


class Reconstruction(NamedTuple):
    """The reconstruction of n views; rotation to model_gap NaN (rule -1) where not ``valid``."""

    valid: np.ndarray  # (n,) upper face seen, a homography, a centroid, alpha > 0 and a candidate
    rotation: np.ndarray  # (n, 3, 3) R_e = R R*^T, the chosen candidate's
    translation: np.ndarray  # (n, 3) its t / d
    normal: np.ndarray  # (n, 3) its n
    alpha: np.ndarray  # (n,) z / z*, eq. (7)
    centroid: np.ndarray  # (n, 3) y: (x, y, 1), current image of the upper face's centroid
    homography: np.ndarray  # (n, 3, 3) Euclidean H, current ~ H desired, sigma_2 = 1
    candidates: Candidates  # after step 1
    chosen: np.ndarray  # (n,) the chosen slot of candidates
    rule: np.ndarray  # (n,) int: which step chose, RULES[rule]
    residuals: np.ndarray  # (n, 2) step 2's RMS reprojection errors (px), NaN where step 2 did not run
    model_gap: np.ndarray  # (n,) |residuals[0] - residuals[1]| where step 2 ran, 0 where it did not

    @property
    def alpha_centroid(self) -> np.ndarray:
        """alpha y = H y* = p / z* (n, 3), the variable of the control law."""
        return self.alpha[:, None] * self.centroid


class HomographyReconstructor:
    """R_e and alpha of current views against the desired ones of N worlds, with the controller's camera.

    ``desired_pixels`` is (N, 8, 2): per world the 4 upper points (required) and the 4 lower
    ones (NaN where not seen). ``model_points`` (8, 3), the controller's model of the target in
    its body frame, enables step 2 of the rule; ``margin_px`` is the RMS difference that makes it
    decisive. The reconstructor holds no state: the previous choice (step 3) is the caller's.
    """

    def __init__(
        self,
        camera: Camera,
        desired_pixels: np.ndarray,
        model_points: np.ndarray | None = None,
        margin_px: float = 0.5,
    ):
        desired = np.asarray(desired_pixels, dtype=float)
        if desired.ndim != 3 or desired.shape[1:] != (8, 2):
            raise ValueError("the desired view must hold the 8 points of the truncated pyramid")
        if not np.all(np.isfinite(desired[:, UPPER])):
            raise ValueError("the desired view must show the 4 points of the upper face")
        self.camera = camera
        self.K = camera.K
        self.K_inv = np.linalg.inv(self.K)
        self.margin_px = float(margin_px)
        self.desired_upper_px = np.ascontiguousarray(desired[:, UPPER])
        self.desired_upper = homogeneous_normalized(self.desired_upper_px, camera)  # (N, 4, 3)
        self.desired_centroid = diagonal_intersection(self.desired_upper)  # y*, (N, 3)
        self.ray_sum = self.desired_upper.sum(axis=1)  # step 1's side test: n^T sum_j y_j* > 0
        self.model_in_desired, self.desired_depth = self._desired_model(model_points, desired, camera)

    @staticmethod
    def _desired_model(model_points, desired, camera) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The model rotated into each desired camera's axes, X R*^T (N, 8, 3), and z* (N,) (step 2), or Nones.

        The desired poses (R*, p*) come from PnP on the goal images (vsim.vision.pnp).
        """
        if model_points is None:
            return None, None
        model = np.asarray(model_points, dtype=float)
        if model.shape != (8, 3):
            raise ValueError("the target model must hold the 8 points of the truncated pyramid")
        goal, solved = estimate_pose(desired, np.isfinite(desired[..., 0]), model, camera)
        if not solved.all():
            raise ValueError("the desired pose cannot be solved from the goal image")
        return np.einsum("nij,pj->npi", goal.R, model), goal.d[:, 2]

    def reconstruct(
        self,
        current_pixels: np.ndarray,
        worlds: np.ndarray,
        previous: np.ndarray | None = None,
        has_previous: np.ndarray | None = None,
    ) -> Reconstruction:
        """The reconstructions of current views (n, 8, 2) of ``worlds`` (n,), with the previous choices
        ``previous`` (n, 3, 3) where ``has_previous`` (n,) (none by default) for step 3.

        Not valid where the upper face is not fully seen, OpenCV finds no homography, the
        diagonals are parallel, alpha <= 0, or no decomposition passes step 1.
        """
        current = np.asarray(current_pixels, dtype=float)
        if current.ndim != 3 or current.shape[2] != 2 or current.shape[1] < 4:
            raise ValueError("the current view must hold the pyramid's image points, (8, 2)")
        worlds = np.asarray(worlds)
        count = len(current)
        previous = np.broadcast_to(_IDENTITY, (count, 3, 3)) if previous is None else previous
        has_previous = np.zeros(count, dtype=bool) if has_previous is None else has_previous
        desired_centroid = self.desired_centroid[worlds]
        upper = current[:, UPPER]
        H, found = euclidean_homography(
            pixel_homographies(self.desired_upper_px[worlds], upper), self.K, self.K_inv, desired_centroid
        )
        crossing = diagonal_intersection(upper) @ self.K_inv.T  # K^-1 maps lines to lines
        centroid = crossing / crossing[:, 2:]
        alpha = np.einsum("ni,ni->n", H[:, 2], desired_centroid)  # e3^T H y*
        solved = found & np.isfinite(centroid[:, 0]) & (alpha > 0.0)
        candidates = self._candidates(H, solved, worlds)
        residuals = self._residuals(candidates, worlds, (alpha[:, None] * centroid), current)
        chosen, rule = choose_candidates(candidates, residuals, self.margin_px, previous, has_previous)
        return self._assemble(candidates.present.any(axis=1), H, centroid, alpha, candidates, chosen, rule, residuals)

    def _candidates(self, H: np.ndarray, solved: np.ndarray, worlds: np.ndarray) -> Candidates:
        """Step 1's candidates of the ``solved`` rows (none elsewhere)."""
        rows = np.flatnonzero(solved)
        solutions = opencv_decompositions(H[rows])
        kept = front_side(solutions, self.ray_sum[worlds[rows]])
        count = len(H)
        out = Candidates(
            np.full((count, 2, 3, 3), np.nan), np.full((count, 2, 3), np.nan), np.full((count, 2, 3), np.nan),
            np.zeros((count, 2), dtype=bool),
        )
        for field, values in zip(out, kept):
            field[rows] = values
        return out

    def _residuals(
        self, candidates: Candidates, worlds: np.ndarray, alpha_centroid: np.ndarray, current: np.ndarray
    ) -> np.ndarray:
        """Step 2's RMS errors (n, 2) where there are two candidates and a model, NaN elsewhere."""
        count = len(worlds)
        if self.model_in_desired is None:
            return np.full((count, 2), np.nan)
        two = candidates.count == 2
        position = self.desired_depth[worlds, None] * alpha_centroid  # p = z* (alpha y)
        safe_rotation = np.where(two[:, None, None, None], candidates.rotation, _IDENTITY)
        safe_position = np.where(two[:, None], position, [0.0, 0.0, 1.0])
        points = min(current.shape[1], self.model_in_desired.shape[1])
        rms = reprojection_rms(
            safe_rotation, self.model_in_desired[worlds, :points], safe_position, self.camera, current[:, :points]
        )
        return np.where(two[:, None], rms, np.nan)

    @staticmethod
    def _assemble(valid, H, centroid, alpha, candidates, chosen, rule, residuals) -> Reconstruction:
        rows = np.arange(len(chosen))
        pick = lambda field: field[rows, chosen]  # noqa: E731
        where = lambda values: np.where(valid.reshape((-1,) + (1,) * (values.ndim - 1)), values, np.nan)  # noqa: E731
        tested = ~np.isnan(residuals[:, 0])  # step 2's errors are finite or infinite where it ran
        with np.errstate(invalid="ignore"):  # two infinite errors: a NaN gap
            gap = np.where(tested, np.abs(residuals[:, 0] - residuals[:, 1]), 0.0)
        return Reconstruction(
            valid, where(pick(candidates.rotation)), where(pick(candidates.translation)), where(pick(candidates.normal)),
            where(alpha), where(centroid), where(H), candidates, chosen, np.where(valid, rule, -1), residuals, where(gap),
        )
