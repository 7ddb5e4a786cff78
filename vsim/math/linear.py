"""Least squares over a batch of small systems, by numpy's QR, with the rank test every law shares."""
from __future__ import annotations

import numpy as np

#: A system whose QR factor R has a diagonal entry below this fraction of its largest is rank deficient.
RANK_FLOOR = 1e-10


def least_squares(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The minimum-norm least-squares solutions x = A^+ b (..., k) of systems A (..., m, k), b (..., m), m >= k,
    and where A has full column rank (...).

    By QR where A has full column rank: the triangular factor of [A | b] is [[R, Q^T b], [0, r]], and
    x = R^-1 Q^T b; by the pseudo-inverse (SVD) in the rows where R's diagonal (RANK_FLOOR) says it has not, its
    singular values under RANK_FLOOR times the largest taken as zero, as the rank test takes them (numpy's default
    cutoff, ~1e-15, inverted a singular value of 1e-12: |x| 1.6e12 where the minimum-norm solution is 1.7). A
    system with a non-finite entry has no solution: x is NaN there (and full rank False).
    """
    A, b = np.asarray(A, dtype=float), np.asarray(b, dtype=float)
    k = A.shape[-1]
    finite = np.isfinite(A).all(axis=(-2, -1)) & np.isfinite(b).all(axis=-1)
    system = np.where(finite[..., None, None], np.concatenate([A, b[..., None]], axis=-1), 0.0)
    factor = np.linalg.qr(system, mode="r")
    R, Qt_b = factor[..., :k, :k], factor[..., :k, k]
    diagonal = np.abs(np.diagonal(R, axis1=-2, axis2=-1))
    full_rank = diagonal.min(axis=-1) > RANK_FLOOR * diagonal.max(axis=-1)
    x = np.linalg.solve(np.where(full_rank[..., None, None], R, np.eye(k)), Qt_b[..., None])[..., 0]
    deficient = ~full_rank & finite
    if deficient.any():
        x[deficient] = np.einsum("nkm,nm->nk", np.linalg.pinv(A[deficient], rtol=RANK_FLOOR), b[deficient])
    x[~finite] = np.nan
    return x, full_rank
