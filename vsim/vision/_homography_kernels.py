"""Compiled homography reconstruction: :func:`reconstruct_upper_face` does in one call what
HomographyReconstructor.reconstruct did with two OpenCV calls and a hundred numpy ones.

It is the arithmetic of vsim/vision/homography.py's readable reference functions (that module's
docstring derives the reconstruction and the rule), compiled, in their order:

* :func:`four_point_homography`: cv2.findHomography(desired, current, 0) on the 4 upper points.
  OpenCV (5.1 here) converts the points to float32 and, for exactly 4 pairs, returns its DLT
  kernel's solution without refinement: each point set centred and scaled per axis to unit mean
  absolute deviation, the null vector of the 8 x 9 system (the eigenvector of the 9 x 9 ``L^T L``
  for its least eigenvalue), then denormalized and scaled to h33 = 1. With 4 pairs the system has an exact null vector, so the
  same float32-rounded points and normalization, solved exactly as 8 equations in h11..h32 with
  h33 = 1, give the same H; the two differ only by the eigen solve's rounding (~eps cond(L)^2,
  1e-11 relative for a well-shaped quadrilateral, tests/test_homography.py).
* :func:`euclidean_homography`: H = K^-1 G K scaled by its middle singular value
  (:func:`middle_singular_value`), the sign giving a positive depth ratio at the desired centroid.
* :func:`diagonal_intersection` for the centroid's image, alpha = e3^T H y*.
* :func:`inria_decomposition`: cv2.decomposeHomographyMat(H, I) (Malis and Vargas' closed form, as
  OpenCV writes it, same solutions in the same order), and :func:`keep_front_side`, step 1 of the rule.
* :func:`choose_candidate`: steps 2-3 (:func:`reprojection_rms`, :func:`rotation_distance`).

Where OpenCV's closed form gives NaN (t parallel to R n), the caller falls back to Faugeras'
SVD form in Python (homography.decompose_homography) and finishes with :func:`keep_front_side`
and :func:`choose_candidate`.

Rounding: the results are the reference's to the last bits, not bit for bit. (1) The eigen solve
above. (2) OpenCV divides H by its own SVD's sigma_2 before the closed form; H is Euclidean
already, so that is left out (given OpenCV's divisor, :func:`inria_decomposition` is OpenCV's
bit for bit). (3) Products are summed in plain order, where numpy's BLAS may fuse them.
Two steps amplify such bits: the closed-form sigma_2 (3q minus two eigenvalues cancels: ~eps
(s1/s2)^2 relative) and the decomposition, as the square root where t is parallel to R n. On the
Sec. 4 runs (scenarios/paper002) the per-frame differences stay under ~1e-8 (rad, relative);
near t parallel to R n they reach ~1e-5 rad, and OpenCV's NaN branch (Faugeras' fallback) may be
taken by one and not the other, where both candidates nearly coincide.

Compiled with numba on first use and cached on disk (``cache=True``).
"""
from __future__ import annotations

import math

import numba
import numpy as np

from vsim._linalg import least_squares

# reconstruct_upper_face's status
SOLVED, UNSEEN, NO_HOMOGRAPHY, NO_CENTROID, NO_CANDIDATE, NOT_FINITE = range(6)
# choose_candidate's rule: which step of the rule chose (homography.RULES names them)
UNIQUE, MODEL, CONTINUITY, FIRST = range(4)
PURE_ROTATION_TOLERANCE = 1e-3  # cv2.decomposeHomographyMat's, on the largest entry of H^T H - I
DBL_EPSILON = 2.220446049250313e-16
FLT_EPSILON = 1.1920928955078125e-07
MAX_SOLUTIONS = 4


@numba.njit(cache=True, nogil=True)
def _dot3(a0, a1, a2, b0, b1, b2):  # pragma: no cover (compiled)
    return a0 * b0 + a1 * b1 + a2 * b2


@numba.njit(cache=True, nogil=True)
def _normalization(points):  # pragma: no cover (compiled)
    """OpenCV's DLT normalization of (4, 2) points: the mean (cx, cy) and the per-axis scales
    (sx, sy) = 4 / sum_i |p_i - c| (unit mean absolute deviation); scales of 0 where a spread is
    under DBL_EPSILON (the points on a line parallel to an axis, or coincident)."""
    cx, cy = 0.0, 0.0
    for i in range(4):
        cx += points[i, 0]
        cy += points[i, 1]
    cx /= 4
    cy /= 4
    spread_x, spread_y = 0.0, 0.0
    for i in range(4):
        spread_x += abs(points[i, 0] - cx)
        spread_y += abs(points[i, 1] - cy)
    if abs(spread_x) < DBL_EPSILON or abs(spread_y) < DBL_EPSILON:
        return cx, cy, 0.0, 0.0
    return cx, cy, 4 / spread_x, 4 / spread_y


@numba.njit(cache=True, nogil=True)
def four_point_homography(source, target, out):  # pragma: no cover (compiled)
    """G (3, 3) into ``out`` with target ~ G source for exactly 4 pairs of (4, 2) points, as
    cv2.findHomography(source, target, 0) computes it; False where it finds none.

    The points are rounded to float32 (OpenCV's input conversion). With the normalizations
    T = [[sx, 0, -sx cx], [0, sy, -sy cy], [0, 0, 1]] of the source (X, Y) and T' of the target
    (x, y) (:func:`_normalization`), the normalized homography Hn (h33 = 1) satisfies, per pair,
    ``x (h31 X + h32 Y + 1) = h11 X + h12 Y + h13`` and ``y (...) = h21 X + h22 Y + h23``: 8 linear
    equations in the other 8 entries (Householder QR; False where the system is rank deficient;
    three collinear points still give OpenCV's rank-1 G). Then G = T'^-1 Hn T, divided by g33
    where |g33| > FLT_EPSILON (OpenCV's scaleFor)."""
    src = np.empty((4, 2))
    dst = np.empty((4, 2))
    for i in range(4):
        for k in range(2):
            src[i, k] = np.float32(source[i, k])
            dst[i, k] = np.float32(target[i, k])
    scx, scy, ssx, ssy = _normalization(src)
    tcx, tcy, tsx, tsy = _normalization(dst)
    if ssx == 0.0 or tsx == 0.0:
        return False
    system = np.empty((8, 8))
    rhs = np.empty((8, 1))
    for i in range(4):
        X, Y = (src[i, 0] - scx) * ssx, (src[i, 1] - scy) * ssy
        x, y = (dst[i, 0] - tcx) * tsx, (dst[i, 1] - tcy) * tsy
        system[2 * i, :] = (X, Y, 1.0, 0.0, 0.0, 0.0, -x * X, -x * Y)
        system[2 * i + 1, :] = (0.0, 0.0, 0.0, X, Y, 1.0, -y * X, -y * Y)
        rhs[2 * i, 0], rhs[2 * i + 1, 0] = x, y
    h = np.empty(8)
    if not least_squares(system, rhs, h):
        return False
    # T'^-1 Hn: rows 0, 1 scaled by 1/t's and shifted by the target mean times row 2.
    rows = ((h[0], h[1], h[2]), (h[3], h[4], h[5]), (h[6], h[7], 1.0))
    for col in range(3):
        out[0, col] = rows[0][col] / tsx + tcx * rows[2][col]
        out[1, col] = rows[1][col] / tsy + tcy * rows[2][col]
        out[2, col] = rows[2][col]
    for row in range(3):  # (T'^-1 Hn) T
        first, second, third = out[row, 0], out[row, 1], out[row, 2]
        out[row, 0] = first * ssx
        out[row, 1] = second * ssy
        out[row, 2] = third - first * ssx * scx - second * ssy * scy
    scale = 1.0 / out[2, 2] if abs(out[2, 2]) > FLT_EPSILON else 1.0
    for row in range(3):
        for col in range(3):
            out[row, col] *= scale
    return True


@numba.njit(cache=True, nogil=True)
def middle_singular_value(A):  # pragma: no cover (compiled)
    """sigma_2 of a 3x3 matrix: the middle eigenvalue of S = A^T A in closed form, square-rooted.

    Smith's trigonometric solution (Comm. ACM 4(4), 1961): with q = tr(S)/3,
    p = sqrt(tr((S - q I)^2)/6) and B = (S - q I)/p, the eigenvalues are
    q + 2 p cos(phi + 2 pi k/3), phi = acos(det(B)/2)/3; the middle one is 3q minus the other two."""
    s = np.empty((3, 3))
    for row in range(3):
        for col in range(3):
            s[row, col] = _dot3(A[0, row], A[1, row], A[2, row], A[0, col], A[1, col], A[2, col])
    s01, s02, s12 = s[0, 1], s[0, 2], s[1, 2]
    q = (s[0, 0] + s[1, 1] + s[2, 2]) / 3.0
    d0, d1, d2 = s[0, 0] - q, s[1, 1] - q, s[2, 2] - q
    p = math.sqrt((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * (s01 * s01 + s02 * s02 + s12 * s12)) / 6.0)
    if p < 1e-300:
        return math.sqrt(max(q, 0.0))
    det_b = d0 * (d1 * d2 - s12 * s12) - s01 * (s01 * d2 - s12 * s02) + s02 * (s01 * s12 - d1 * s02)
    det_b /= p**3.0
    phi = math.acos(max(-1.0, min(1.0, 0.5 * det_b))) / 3.0
    largest = q + 2.0 * p * math.cos(phi)
    smallest = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    return math.sqrt(max(3.0 * q - largest - smallest, 0.0))


@numba.njit(cache=True, nogil=True)
def _cross(a0, a1, a2, b0, b1, b2):  # pragma: no cover (compiled)
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@numba.njit(cache=True, nogil=True)
def diagonal_intersection(quad, out):  # pragma: no cover (compiled)
    """The crossing (x, y, 1) of the diagonals 0-2 and 1-3 of a quadrilateral (first two columns of
    ``quad``) into ``out``: with q_i = (x_i, y_i, 1), the lines l = q0 x q2, m = q1 x q3 meet at l x m.
    NaNs (and False) where the diagonals are parallel, |(l x m)_3| <= 1e-12 |l x m|."""
    l0, l1, l2 = _cross(quad[0, 0], quad[0, 1], 1.0, quad[2, 0], quad[2, 1], 1.0)
    m0, m1, m2 = _cross(quad[1, 0], quad[1, 1], 1.0, quad[3, 0], quad[3, 1], 1.0)
    c0, c1, c2 = _cross(l0, l1, l2, m0, m1, m2)
    if abs(c2) <= 1e-12 * math.sqrt(c0 * c0 + c1 * c1 + c2 * c2):
        out[:] = np.nan
        return False
    out[0], out[1], out[2] = c0 / c2, c1 / c2, 1.0
    return True


@numba.njit(cache=True, nogil=True)
def _product(A, B, out):  # pragma: no cover (compiled)
    """out = A B for 3x3 matrices (out distinct from A and B)."""
    for row in range(3):
        for col in range(3):
            out[row, col] = A[row, 0] * B[0, col] + A[row, 1] * B[1, col] + A[row, 2] * B[2, col]


@numba.njit(cache=True, nogil=True)
def euclidean_homography(desired_px, current_px, K, K_inv, desired_centroid, out):  # pragma: no cover (compiled)
    """H into ``out``, current ~ H desired in normalized coordinates, sigma_2(H) = 1, positive depth
    ratio z/z* = e3^T H y* at the desired centroid y*: H = K^-1 G K / (+-sigma_2(K^-1 G K)), G from
    :func:`four_point_homography` on the (4, 2) pixels. False where there is no homography or
    sigma_2 <= 1e-12."""
    G = np.empty((3, 3))
    if not four_point_homography(desired_px, current_px, G):
        return False
    left = np.empty((3, 3))
    _product(K_inv, G, left)
    _product(left, K, out)
    sigma_2 = middle_singular_value(out)
    if not sigma_2 > 1e-12:
        return False
    ratio = _dot3(out[2, 0], out[2, 1], out[2, 2], desired_centroid[0], desired_centroid[1], desired_centroid[2])
    if ratio < 0.0:
        sigma_2 = -sigma_2
    for row in range(3):
        for col in range(3):
            out[row, col] /= sigma_2
    return True


@numba.njit(cache=True, nogil=True)
def _opposite_of_minor(S, row, col):  # pragma: no cover (compiled)
    """Minus the (row, col) minor of S, as OpenCV's oppositeOfMinor."""
    x1 = 1 if col == 0 else 0
    x2 = 1 if col == 2 else 2
    y1 = 1 if row == 0 else 0
    y2 = 1 if row == 2 else 2
    return S[y1, x2] * S[y2, x1] - S[y1, x1] * S[y2, x2]


@numba.njit(cache=True, nogil=True)
def _determinant(R):  # pragma: no cover (compiled)
    return (
        R[0, 0] * (R[1, 1] * R[2, 2] - R[2, 1] * R[1, 2])
        - R[0, 1] * (R[1, 0] * R[2, 2] - R[2, 0] * R[1, 2])
        + R[0, 2] * (R[1, 0] * R[2, 1] - R[2, 0] * R[1, 1])
    )


@numba.njit(cache=True, nogil=True)
def _inria_motion(H, t_star, n, v, rotation, translation, normal):  # pragma: no cover (compiled)
    """One solution of Malis and Vargas' closed form: R = H (I - (2/v) t* n^T) (times -1 where
    det < 0), t = R t*, the normal n."""
    factor = 2.0 / v
    reflection = np.empty((3, 3))
    for row in range(3):
        for col in range(3):
            reflection[row, col] = (1.0 if row == col else 0.0) - factor * t_star[row] * n[col]
    _product(H, reflection, rotation)
    if _determinant(rotation) < 0.0:
        for row in range(3):
            for col in range(3):
                rotation[row, col] *= -1.0
    for row in range(3):
        translation[row] = rotation[row, 0] * t_star[0] + rotation[row, 1] * t_star[1] + rotation[row, 2] * t_star[2]
        normal[row] = n[row]


@numba.njit(cache=True, nogil=True)
def _sign(x):  # pragma: no cover (compiled)
    return 1.0 if x >= 0.0 else -1.0


@numba.njit(cache=True, nogil=True)
def inria_decomposition(H, rotations, translations, normals):  # pragma: no cover (compiled)
    """cv2.decomposeHomographyMat(H, I) for a Euclidean H (sigma_2 = 1) into (4, 3, 3), (4, 3),
    (4, 3): the number of solutions, 1 (R = H, t = n = 0) where every entry of S = H^T H - I is
    under PURE_ROTATION_TOLERANCE, else 4: (Ra, ta, na), (Ra, -ta, -na), (Rb, tb, nb), (Rb, -tb, -nb).

    Malis and Vargas (INRIA RR-6303, 2007), as OpenCV writes it: with M_ij the opposite minors of S
    and i the index of the largest |S_ii|, the normals n_a, n_b are row i of S with
    +-sqrt(M_kk) terms (signs e_ij = sign(M_ij)), normalized; v = 2 sqrt(1 + tr S - M00 - M11 - M22),
    r = sqrt(2 + tr S + v), n_t = sqrt(2 + tr S - v), t*_a = n_t/2 (sign(S_ii) r n_b - n_t n_a) (a and
    b swapped for t*_b), R = H (I - (2/v) t* n^T), t = R t*. Square roots of rounding-negative
    minors (t parallel to R n) give NaNs, as in OpenCV. OpenCV first divides H by its SVD's sigma_2;
    H is already Euclidean here, so that rescaling (1 +- a few ulps) is left out."""
    S = np.empty((3, 3))
    largest = 0.0
    for row in range(3):
        for col in range(3):
            S[row, col] = H[0, row] * H[0, col] + H[1, row] * H[1, col] + H[2, row] * H[2, col]
        S[row, row] -= 1.0
    for row in range(3):
        for col in range(3):
            largest = max(largest, abs(S[row, col]))
    if largest < PURE_ROTATION_TOLERANCE:
        rotations[0, :, :] = H
        translations[0, :] = 0.0
        normals[0, :] = 0.0
        return 1
    M00, M11, M22 = _opposite_of_minor(S, 0, 0), _opposite_of_minor(S, 1, 1), _opposite_of_minor(S, 2, 2)
    root00, root11, root22 = math.sqrt(M00), math.sqrt(M11), math.sqrt(M22)
    e12 = _sign(_opposite_of_minor(S, 1, 2))
    e02 = _sign(_opposite_of_minor(S, 0, 2))
    e01 = _sign(_opposite_of_minor(S, 0, 1))
    index = 0
    if abs(S[0, 0]) < abs(S[1, 1]):
        index = 1
        if abs(S[1, 1]) < abs(S[2, 2]):
            index = 2
    elif abs(S[0, 0]) < abs(S[2, 2]):
        index = 2
    npa, npb = np.empty(3), np.empty(3)
    if index == 0:
        npa[0], npb[0] = S[0, 0], S[0, 0]
        npa[1], npb[1] = S[0, 1] + root22, S[0, 1] - root22
        npa[2], npb[2] = S[0, 2] + e12 * root11, S[0, 2] - e12 * root11
    elif index == 1:
        npa[0], npb[0] = S[0, 1] + root22, S[0, 1] - root22
        npa[1], npb[1] = S[1, 1], S[1, 1]
        npa[2], npb[2] = S[1, 2] - e02 * root00, S[1, 2] + e02 * root00
    else:
        npa[0], npb[0] = S[0, 2] + e01 * root11, S[0, 2] - e01 * root11
        npa[1], npb[1] = S[1, 2] + root00, S[1, 2] - root00
        npa[2], npb[2] = S[2, 2], S[2, 2]
    trace = S[0, 0] + S[1, 1] + S[2, 2]
    v = 2.0 * math.sqrt(1 + trace - M00 - M11 - M22)
    esii_r = _sign(S[index, index]) * math.sqrt(2 + trace + v)
    n_t = math.sqrt(2 + trace - v)
    scale_a = 1.0 / math.sqrt(npa[0] * npa[0] + npa[1] * npa[1] + npa[2] * npa[2])
    scale_b = 1.0 / math.sqrt(npb[0] * npb[0] + npb[1] * npb[1] + npb[2] * npb[2])
    na, nb = np.empty(3), np.empty(3)
    for k in range(3):
        na[k] = npa[k] * scale_a
        nb[k] = npb[k] * scale_b
    half_nt = 0.5 * n_t
    ta_star, tb_star = np.empty(3), np.empty(3)
    for k in range(3):
        ta_star[k] = half_nt * (esii_r * nb[k] - n_t * na[k])
        tb_star[k] = half_nt * (esii_r * na[k] - n_t * nb[k])
    _inria_motion(H, ta_star, na, v, rotations[0], translations[0], normals[0])
    _inria_motion(H, tb_star, nb, v, rotations[2], translations[2], normals[2])
    for solution in (1, 3):
        rotations[solution, :, :] = rotations[solution - 1]
        for k in range(3):
            translations[solution, k] = -translations[solution - 1, k]
            normals[solution, k] = -normals[solution - 1, k]
    return 4


@numba.njit(cache=True, nogil=True)
def keep_front_side(rotations, translations, normals, count, ray_sum):  # pragma: no cover (compiled)
    """Step 1 of the rule, in place: of ``count`` solutions keep, in order, those with the desired
    upper points on the camera side of the plane, n^T sum_j y_j* > 0 (``ray_sum``); a single solution
    (pure rotation) is kept as it is. The number kept, or -1 where a side is not finite (OpenCV's
    NaN case)."""
    if count == 1:
        return 1
    sides = np.empty(count)
    total = 0.0
    for i in range(count):
        sides[i] = normals[i, 0] * ray_sum[0] + normals[i, 1] * ray_sum[1] + normals[i, 2] * ray_sum[2]
        total += sides[i]
    if not math.isfinite(total):
        return -1
    kept = 0
    for i in range(count):
        if sides[i] > 0.0:
            if kept != i:
                rotations[kept, :, :] = rotations[i]
                translations[kept, :] = translations[i]
                normals[kept, :] = normals[i]
            kept += 1
    return kept


@numba.njit(cache=True, nogil=True)
def reprojection_rms(rotations, count, model_in_desired, position, K, pixels, out):  # pragma: no cover (compiled)
    """Step 2 into ``out[:count]``: per candidate R_e, the RMS pixel error of the model points seen in
    ``pixels`` (rows with a finite u) under the implied current pose, P_j = R_e X_j R*^T + p
    (``model_in_desired`` holds X_j R*^T, ``position`` is p = alpha z* y), projected by K (skew
    included); infinity where a point has z <= 1e-9."""
    fx, skew, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    p0, p1, p2 = position[0], position[1], position[2]
    rows = min(pixels.shape[0], model_in_desired.shape[0])
    seen = 0
    for j in range(rows):
        if math.isfinite(pixels[j, 0]):
            seen += 1
    for c in range(count):
        R = rotations[c]
        total = 0.0
        for j in range(rows):
            u, v = pixels[j, 0], pixels[j, 1]
            if not math.isfinite(u):
                continue
            a, b, d = model_in_desired[j, 0], model_in_desired[j, 1], model_in_desired[j, 2]
            z = R[2, 0] * a + R[2, 1] * b + R[2, 2] * d + p2
            if z <= 1e-9:  # a model point behind the camera: this candidate is impossible
                total = math.inf
                break
            x = (R[0, 0] * a + R[0, 1] * b + R[0, 2] * d + p0) / z
            y = (R[1, 0] * a + R[1, 1] * b + R[1, 2] * d + p1) / z
            du = fx * x + skew * y + cx - u
            dv = fy * y + cy - v
            total += du * du + dv * dv
        out[c] = math.sqrt(total / seen)


@numba.njit(cache=True, nogil=True)
def rotation_distance(a, b):  # pragma: no cover (compiled)
    """Geodesic angle between two rotations (rad): acos((tr(a^T b) - 1) / 2)."""
    trace = 0.0  # tr(a^T b)
    for row in range(3):
        for col in range(3):
            trace += a[row, col] * b[row, col]
    return math.acos(max(-1.0, min(1.0, 0.5 * (trace - 1.0))))


@numba.njit(cache=True, nogil=True)
def _argmin(values, count):  # pragma: no cover (compiled)
    """The index of the smallest of values[:count] as Python's min finds it: a later value wins only
    when strictly smaller (the first of equal values stays, and so does a leading NaN)."""
    best = 0
    for i in range(1, count):
        if values[i] < values[best]:
            best = i
    return best


@numba.njit(cache=True, nogil=True)
def choose_candidate(
    rotations, count, model_in_desired, desired_depth, alpha_centroid, K, pixels, margin, previous, has_previous
):  # pragma: no cover (compiled)
    """Steps 2-3 of the rule among ``count`` >= 1 candidates: the chosen index, the deciding step
    (UNIQUE, MODEL, CONTINUITY, FIRST) and step 2's RMS errors (``count`` of them, none without a
    model: ``model_in_desired`` with 0 rows).

    One candidate: UNIQUE. Else, with a model, the errors under p = z* (alpha y) (:func:`reprojection_rms`):
    MODEL, the smaller, if the first two differ by more than ``margin``; else with a ``previous``
    rotation, CONTINUITY, the nearest to it (:func:`rotation_distance`); else FIRST, the smaller error
    (the first candidate without a model)."""
    residuals = np.empty(0)
    if count == 1:
        return 0, UNIQUE, residuals
    if model_in_desired.shape[0] > 0:
        position = np.empty(3)
        for k in range(3):
            position[k] = desired_depth * alpha_centroid[k]
        residuals = np.empty(count)
        reprojection_rms(rotations, count, model_in_desired, position, K, pixels, residuals)
        if abs(residuals[0] - residuals[1]) > margin:
            return _argmin(residuals, count), MODEL, residuals
    if has_previous:
        distances = np.empty(count)
        for i in range(count):
            distances[i] = rotation_distance(rotations[i], previous)
        return _argmin(distances, count), CONTINUITY, residuals
    if residuals.shape[0] > 0:
        return _argmin(residuals, count), FIRST, residuals
    return 0, FIRST, residuals


@numba.njit(cache=True, nogil=True)
def reconstruct_upper_face(
    pixels, desired_px, K, K_inv, desired_centroid, ray_sum, model_in_desired, desired_depth, margin, previous,
    has_previous,
):  # pragma: no cover (compiled)
    """HomographyReconstructor.reconstruct's arithmetic from the current (8, 2) ``pixels``: status
    (SOLVED, or why not: UNSEEN, NO_HOMOGRAPHY, NO_CENTROID, NO_CANDIDATE, NOT_FINITE where the caller
    must decompose H itself), H, the centroid's image y, alpha, the candidates after step 1
    (rotations, translations, normals, count), the chosen index, the rule, step 2's errors.

    H from :func:`euclidean_homography`; y = K^-1 (crossing of the image diagonals) / its third
    entry (K^-1 maps lines to lines); alpha = e3^T H y* must be positive; the candidates from
    :func:`inria_decomposition` and :func:`keep_front_side`; the choice from :func:`choose_candidate`."""
    H = np.full((3, 3), np.nan)
    centroid = np.full(3, np.nan)
    rotations = np.zeros((MAX_SOLUTIONS, 3, 3))
    translations = np.zeros((MAX_SOLUTIONS, 3))
    normals = np.zeros((MAX_SOLUTIONS, 3))
    residuals = np.empty(0)
    upper_sum = 0.0
    for i in range(4):
        upper_sum += pixels[i, 0] + pixels[i, 1]
    if not math.isfinite(upper_sum):
        return UNSEEN, H, centroid, math.nan, rotations, translations, normals, 0, 0, FIRST, residuals
    if not euclidean_homography(desired_px, pixels[:4], K, K_inv, desired_centroid, H):
        return NO_HOMOGRAPHY, H, centroid, math.nan, rotations, translations, normals, 0, 0, FIRST, residuals
    crossing = np.empty(3)
    diagonal_intersection(pixels, crossing)
    for row in range(3):  # K^-1 crossing
        centroid[row] = _dot3(K_inv[row, 0], K_inv[row, 1], K_inv[row, 2], crossing[0], crossing[1], crossing[2])
    third = centroid[2]
    for row in range(3):
        centroid[row] /= third
    alpha = _dot3(H[2, 0], H[2, 1], H[2, 2], desired_centroid[0], desired_centroid[1], desired_centroid[2])
    if not (math.isfinite(centroid[0]) and alpha > 0.0):
        return NO_CENTROID, H, centroid, alpha, rotations, translations, normals, 0, 0, FIRST, residuals
    solutions = inria_decomposition(H, rotations, translations, normals)
    count = keep_front_side(rotations, translations, normals, solutions, ray_sum)
    if count < 0:
        return NOT_FINITE, H, centroid, alpha, rotations, translations, normals, 0, 0, FIRST, residuals
    if count == 0:
        return NO_CANDIDATE, H, centroid, alpha, rotations, translations, normals, 0, 0, FIRST, residuals
    alpha_centroid = np.empty(3)
    for k in range(3):
        alpha_centroid[k] = alpha * centroid[k]
    index, rule, residuals = choose_candidate(
        rotations, count, model_in_desired, desired_depth, alpha_centroid, K, pixels, margin, previous, has_previous
    )
    return SOLVED, H, centroid, alpha, rotations, translations, normals, count, index, rule, residuals
