"""Paper 002's reconstruction (6)-(7): R_e and alpha = z/z* from the homography of the upper face.

The truncated pyramid (vsim.targets.TruncatedPyramid) gives 8 image points per
view: 0-3 are the upper face X1 (the plane z = 0 of the feature frame {I}, whose
origin is the face's centroid), 4-7 the larger face X2 at z = +c, behind it.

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
   smaller RMS error wins, if the two RMS errors differ by more than ``margin_px``.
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

Computation. :meth:`HomographyReconstructor.reconstruct` runs compiled, in one call
(vsim/vision/_homography_kernels.py): cv2.findHomography's 4-point solution (float32 points,
OpenCV's normalization, solved exactly), the Euclidean scaling, the centroid,
cv2.decomposeHomographyMat's closed form and steps 1-3 of the rule, with the same results
(to the last bits; the kernels' docstring says where those differ). The functions below
(:func:`euclidean_homography`, :func:`middle_singular_value`, :func:`diagonal_intersection`,
:func:`decomposition_candidates`, :func:`reprojection_rms`, :func:`rotation_distance`) are the
readable reference, on OpenCV, that tests/test_homography.py holds the compiled code to;
:func:`decompose_homography` also serves OpenCV's NaN case.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from vsim.camera import Camera
from vsim.vision import _homography_kernels as _kernels
from vsim.vision.pnp import estimate_pose

UPPER = slice(0, 4)

Vector = tuple[float, float, float]
_IDENTITY = np.eye(3)
PURE_ROTATION_TOLERANCE = _kernels.PURE_ROTATION_TOLERANCE  # as cv2.decomposeHomographyMat
RULES = ("unique", "model", "continuity", "first")  # Reconstruction.rule, by _kernels' rule code


def _dot(a: Vector, b: Vector) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a: Vector, b: Vector) -> Vector:
    # Plain floats: numpy's per-call overhead dominates on 3-vectors (np.cross ~ 50 us).
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _mat_vec(rows: list[list[float]], v) -> Vector:
    return (_dot(rows[0], v), _dot(rows[1], v), _dot(rows[2], v))


def homogeneous_normalized(pixels: np.ndarray, K_inv: np.ndarray) -> np.ndarray:
    """Rows (x, y, 1) = K^-1 (u, v, 1) for pixels (N, 2); NaN rows stay NaN."""
    uv = np.asarray(pixels, dtype=float)
    rays = np.ones((len(uv), 3))
    rays[:, :2] = uv @ K_inv[:2, :2].T + K_inv[:2, 2]
    return rays


def diagonal_intersection(quad: np.ndarray) -> np.ndarray:
    """Crossing of the diagonals 0-2 and 1-3 of a quadrilateral, as (x, y, 1).

    ``quad`` is (4, 2) image points or (4, 3) homogeneous ones (last coordinate 1).
    Returns NaNs when the diagonals are parallel (a degenerate quadrilateral).
    """
    q = [(float(r[0]), float(r[1]), 1.0) for r in np.asarray(quad, dtype=float).tolist()]
    crossing = _cross(_cross(q[0], q[2]), _cross(q[1], q[3]))
    if abs(crossing[2]) <= 1e-12 * math.sqrt(_dot(crossing, crossing)):
        return np.full(3, np.nan)
    return np.array([crossing[0] / crossing[2], crossing[1] / crossing[2], 1.0])


def euclidean_homography(
    desired_pixels: np.ndarray,
    current_pixels: np.ndarray,
    K: np.ndarray,
    K_inv: np.ndarray | None = None,
    desired_centroid: np.ndarray | None = None,
) -> np.ndarray | None:
    """H with current ~ H desired in normalized coordinates, sigma_2(H) = 1, positive depth ratios.

    ``desired_pixels`` and ``current_pixels`` are the (4, 2) upper-face points,
    ``K`` the controller's intrinsics. The sign makes the depth ratio at the
    desired centroid (the diagonals' crossing, inside the face) positive.
    Returns None when OpenCV finds no homography.
    """
    G, _ = cv2.findHomography(
        np.asarray(desired_pixels, dtype=np.float64), np.asarray(current_pixels, dtype=np.float64), 0
    )
    if G is None:
        return None
    K_inv = np.linalg.inv(K) if K_inv is None else K_inv
    if desired_centroid is None:
        desired_centroid = diagonal_intersection(homogeneous_normalized(desired_pixels, K_inv))
    H = K_inv @ G @ K
    sigma_2 = middle_singular_value(H)
    if not sigma_2 > 1e-12:
        return None
    if float(H[2] @ desired_centroid) < 0.0:  # depth ratio z/z* = e3^T H y* must be positive
        sigma_2 = -sigma_2
    return H / sigma_2


def middle_singular_value(A: np.ndarray) -> float:
    """sigma_2 of a 3x3 matrix, from the eigenvalues of S = A^T A in closed form (no SVD call).

    Smith's trigonometric solution (Comm. ACM 4(4), 1961): with q = tr(S)/3,
    B = (S - q I)/p and p = sqrt(tr((S - q I)^2)/6), the eigenvalues are
    q + 2 p cos(phi + 2 pi k/3), phi = acos(det(B)/2)/3. Forming B from S keeps the
    precision near a triple root (A close to a rotation), where the plain cubic loses it.
    """
    (s00, s01, s02), (_, s11, s12), (_, _, s22) = (A.T @ A).tolist()
    q = (s00 + s11 + s22) / 3.0
    d0, d1, d2 = s00 - q, s11 - q, s22 - q
    p = math.sqrt((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * (s01 * s01 + s02 * s02 + s12 * s12)) / 6.0)
    if p < 1e-300:
        return math.sqrt(max(q, 0.0))
    det_b = d0 * (d1 * d2 - s12 * s12) - s01 * (s01 * d2 - s12 * s02) + s02 * (s01 * s12 - d1 * s02)
    det_b /= p**3
    phi = math.acos(max(-1.0, min(1.0, 0.5 * det_b))) / 3.0
    largest = q + 2.0 * p * math.cos(phi)
    smallest = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    return math.sqrt(max(3.0 * q - largest - smallest, 0.0))


@dataclass(frozen=True)
class HomographySolution:
    """One decomposition H = R_e + t n^T (t already divided by d)."""

    rotation: np.ndarray  # R_e = R R*^T
    translation: np.ndarray  # t / d, t = p - R_e p*, current camera frame
    normal: np.ndarray  # n: unit normal of the plane in the desired camera frame, n^T p_j* = d


def decompose_homography(H: np.ndarray) -> list[HomographySolution]:
    """All (R, t/d, n) with H = R + t n^T, for a Euclidean H (sigma_2 = 1).

    Faugeras' SVD form (Ma, Soatto, Kosecka, Sastry, An Invitation to 3-D Vision,
    Sec. 5.3.3): with H^T H = V diag(s1^2, 1, s3^2) V^T and
    ``u = (sqrt(1 - s3^2) v1 +- sqrt(s1^2 - 1) v3) / sqrt(s1^2 - s3^2)``, the rotation maps
    the orthonormal frame (v2, u, n = v2 x u) to (H v2, H u, H v2 x H u), so
    ``R = H v2 v2^T + H u u^T + (H v2 x H u) n^T`` and ``t = H n - R n``. Four solutions,
    the two rotations each with (t, n) and (-t, -n); when s1 or s3 is 1 (t parallel to
    R n) the two rotations coincide. Near a pure rotation, |H^T H - I| (spectral norm) under
    PURE_ROTATION_TOLERANCE (OpenCV's threshold, there on the largest entry), one
    solution R = H, t = n = 0.
    """
    singular, _, vt = cv2.SVDecomp(H)
    s1, s3 = float(singular[0, 0]) ** 2, float(singular[2, 0]) ** 2
    if max(s1 - 1.0, 1.0 - s3) < PURE_ROTATION_TOLERANCE:
        return [HomographySolution(H, np.zeros(3), np.zeros(3))]
    (v1, v2, v3), rows = vt.tolist(), H.tolist()
    a, b = math.sqrt(max(1.0 - s3, 0.0)), math.sqrt(max(s1 - 1.0, 0.0))
    scale = 1.0 / math.sqrt(s1 - s3)
    Hv2 = _mat_vec(rows, v2)
    out = []
    for sign in (1.0, -1.0):
        u = tuple((a * v1[i] + sign * b * v3[i]) * scale for i in range(3))
        n = _cross(v2, u)
        Hu = _mat_vec(rows, u)
        third = _cross(Hv2, Hu)  # = R n
        R = np.array([[Hv2[i] * v2[j] + Hu[i] * u[j] + third[i] * n[j] for j in range(3)] for i in range(3)])
        Hn = _mat_vec(rows, n)
        t = np.array([Hn[0] - third[0], Hn[1] - third[1], Hn[2] - third[2]])
        n = np.array(n)
        out += [HomographySolution(R, t, n), HomographySolution(R, -t, -n)]
    return out


def decomposition_candidates(H: np.ndarray, desired_rays: np.ndarray) -> list[HomographySolution]:
    """The homography's decompositions, one solution per rotation: step 1 of the rule.

    cv2.decomposeHomographyMat(H, I) (fast, closed form); where its output is not finite,
    :func:`decompose_homography`. Of each (t, n), (-t, -n) twin the one with
    ``sum_j n^T y_j* > 0`` is kept (``desired_rays`` (4, 3): the desired upper points on
    the camera side of the plane). A pure rotation (t = 0) comes back as one solution with n = 0.
    """
    _, rotations, translations, normals = cv2.decomposeHomographyMat(H, _IDENTITY)
    if len(rotations) == 1:
        return [HomographySolution(rotations[0], translations[0].ravel(), normals[0].ravel())]
    ray_sum = np.asarray(desired_rays, dtype=float).sum(axis=0).tolist()
    sides = [_dot(n.ravel().tolist(), ray_sum) for n in normals]
    if not math.isfinite(sum(sides)):  # OpenCV's NaN case (t parallel to R n)
        solutions = decompose_homography(H)
        if len(solutions) == 1:
            return solutions
        return [s for s in solutions if _dot(s.normal.tolist(), ray_sum) > 0.0]
    return [
        HomographySolution(R, t.ravel(), n.ravel())
        for R, t, n, side in zip(rotations, translations, normals, sides)
        if side > 0.0
    ]


def rotation_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Geodesic angle between two rotations (rad)."""
    trace = float(np.vdot(a, b))  # tr(a^T b)
    return math.acos(max(-1.0, min(1.0, 0.5 * (trace - 1.0))))


def reprojection_rms(
    rotations: list[np.ndarray],
    model_in_desired: list[Vector],
    position: Vector,
    K: np.ndarray,
    pixels: list[tuple[float, float]],
) -> list[float]:
    """Step 2, per candidate: RMS pixel error of the model under the implied current pose.

    ``model_in_desired`` holds the seen model points rotated into the desired
    camera's axes, ``X R*^T``; a candidate R_e implies the current points
    ``R_e X R*^T + p`` with ``p = alpha z* y`` (``position``). ``pixels`` are the
    matching measurements; a point behind the camera makes the error infinite.
    Plain floats: 8 points are too few for numpy to pay off.
    """
    fx, skew, cx = K[0].tolist()
    fy, cy = float(K[1, 1]), float(K[1, 2])
    p0, p1, p2 = position
    out = []
    for R in rotations:
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
        total = 0.0
        for (a, b, c), (u, v) in zip(model_in_desired, pixels):
            z = r20 * a + r21 * b + r22 * c + p2
            if z <= 1e-9:  # a model point behind the camera: this candidate is impossible
                total = math.inf
                break
            x = (r00 * a + r01 * b + r02 * c + p0) / z
            y = (r10 * a + r11 * b + r12 * c + p1) / z
            du = fx * x + skew * y + cx - u
            dv = fy * y + cy - v
            total += du * du + dv * dv
        out.append(math.sqrt(total / len(pixels)))
    return out


@dataclass(frozen=True)
class Reconstruction:
    rotation: np.ndarray  # R_e = R R*^T
    alpha: float  # z / z*, eq. (7)
    centroid: np.ndarray  # y: (x, y, 1), current image of the upper face's centroid
    homography: np.ndarray  # Euclidean H, current ~ H desired, sigma_2 = 1
    solution: HomographySolution
    candidates: tuple[HomographySolution, ...]  # after step 1
    rule: str  # which step chose: 'unique', 'model', 'continuity', 'first'
    residuals: tuple[float, ...]  # step 2's RMS reprojection errors (px), per candidate

    @property
    def alpha_centroid(self) -> np.ndarray:
        """alpha y = H y* = p / z*, the variable of the control law."""
        return self.alpha * self.centroid


class HomographyReconstructor:
    """R_e and alpha from the current view, against the desired one, with the controller's K.

    ``desired_pixels`` is (8, 2): the 4 upper points (required) and the 4 lower
    ones (NaN where not seen). ``model_points`` (8, 3), the controller's model of
    the target in its body frame, enables step 2 of the rule; ``margin_px`` is the
    RMS difference that makes it decisive. The previous choice (step 3) is kept
    until :meth:`reset`.

    :meth:`reconstruct` runs compiled (vsim.vision._homography_kernels, one call): the same
    arithmetic as :func:`euclidean_homography`, :func:`diagonal_intersection`,
    :func:`decomposition_candidates`, :func:`reprojection_rms` and :func:`rotation_distance`,
    which stay as the readable reference that tests/test_homography.py compares it against.
    """

    def __init__(
        self,
        camera: Camera,
        desired_pixels: np.ndarray,
        model_points: np.ndarray | None = None,
        margin_px: float = 0.5,
    ):
        desired = np.asarray(desired_pixels, dtype=float)
        if desired.shape != (8, 2):
            raise ValueError("the desired view must hold the 8 points of the truncated pyramid")
        if not np.all(np.isfinite(desired[UPPER])):
            raise ValueError("the desired view must show the 4 points of the upper face")
        self.K = np.ascontiguousarray(camera.K, dtype=float)
        self.K_inv = np.linalg.inv(self.K)
        self.margin_px = float(margin_px)
        rays = homogeneous_normalized(desired, self.K_inv)
        self.desired_upper_px = np.ascontiguousarray(desired[UPPER])
        self.desired_upper = rays[UPPER]
        self.desired_centroid = np.empty(3)
        _kernels.diagonal_intersection(self.desired_upper, self.desired_centroid)
        self._ray_sum = self.desired_upper.sum(axis=0)  # step 1's side test: n^T sum_j y_j* > 0
        self.model_in_desired, self.desired_depth = self._desired_model(model_points, desired, camera)
        self._model_rows = np.empty((0, 3)) if self.model_in_desired is None else self.model_in_desired
        self.reset()

    @staticmethod
    def _desired_model(model_points, desired, camera) -> tuple[np.ndarray | None, float]:
        """The model (8, 3) rotated into the desired camera's axes, X R*^T, and z* (step 2), or (None, nan).

        The desired pose (R*, p*) comes from PnP on the goal image (vsim.vision.pnp).
        """
        if model_points is None:
            return None, math.nan
        model = np.asarray(model_points, dtype=float)
        if model.shape != (8, 3):
            raise ValueError("the target model must hold the 8 points of the truncated pyramid")
        goal = estimate_pose(desired, np.isfinite(desired[:, 0]), model, camera)
        if goal is None:
            raise ValueError("the desired pose cannot be solved from the goal image")
        return np.ascontiguousarray(model @ goal.R.T), float(goal.d[2])

    def reset(self) -> None:
        self.previous_rotation: np.ndarray | None = None

    def reconstruct(self, current_pixels: np.ndarray) -> Reconstruction | None:
        """None when the upper face is not fully seen or the homography is degenerate."""
        current = np.ascontiguousarray(current_pixels, dtype=float)
        if current.ndim != 2 or current.shape[1] != 2 or current.shape[0] < 4:
            raise ValueError("the current view must hold the pyramid's image points, (8, 2)")
        previous = self.previous_rotation
        has_previous = previous is not None
        previous = np.ascontiguousarray(previous, dtype=float) if has_previous else _IDENTITY
        status, H, centroid, alpha, rotations, translations, normals, count, index, rule, residuals = (
            _kernels.reconstruct_upper_face(
                current, self.desired_upper_px, self.K, self.K_inv, self.desired_centroid, self._ray_sum,
                self._model_rows, self.desired_depth, self.margin_px, previous, has_previous,
            )
        )
        if status == _kernels.NOT_FINITE:  # OpenCV's NaN case: Faugeras' SVD form decomposes H
            solutions = decompose_homography(H)
            rotations = np.array([s.rotation for s in solutions])
            translations = np.array([s.translation for s in solutions])
            normals = np.array([s.normal for s in solutions])
            count = _kernels.keep_front_side(rotations, translations, normals, len(solutions), self._ray_sum)
            if count > 0:
                index, rule, residuals = _kernels.choose_candidate(
                    rotations, count, self._model_rows, self.desired_depth, alpha * centroid, self.K, current,
                    self.margin_px, previous, has_previous,
                )
        elif status != _kernels.SOLVED:
            return None
        if count <= 0:
            return None
        candidates = tuple(HomographySolution(rotations[i], translations[i], normals[i]) for i in range(count))
        chosen = candidates[index]
        self.previous_rotation = chosen.rotation
        return Reconstruction(
            chosen.rotation, alpha, centroid, H, chosen, candidates, RULES[rule], tuple(residuals.tolist())
        )
