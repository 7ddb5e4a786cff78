"""vsim.math.linear.least_squares against numpy's lstsq and pinv: full rank, badly scaled, rank deficient, square."""
import numpy as np

from vsim.math.linear import least_squares


def test_least_squares_is_the_minimum_norm_solution():
    rng = np.random.default_rng(5)
    for rows in (6, 8, 12):
        A, b = rng.normal(size=(3, rows, 6)), rng.normal(size=(3, rows))
        x, full_rank = least_squares(A, b)
        assert full_rank.all()
        assert np.allclose(x, [np.linalg.lstsq(a, y, rcond=None)[0] for a, y in zip(A, b)], atol=1e-12)
    badly_scaled = rng.normal(size=(1, 8, 6)) * [1e-4, 1e-4, 1e-4, 1.0, 1.0, 1.0]  # far points: small 1/Z columns
    b = rng.normal(size=(1, 8))
    expected = np.linalg.lstsq(badly_scaled[0], b[0], rcond=None)[0]
    assert np.allclose(least_squares(badly_scaled, b)[0][0], expected, rtol=1e-9, atol=0)
    deficient = rng.normal(size=(2, 8, 6))
    deficient[1, :, 5] = deficient[1, :, 0] - 2.0 * deficient[1, :, 3]
    b = rng.normal(size=(2, 8))
    x, full_rank = least_squares(deficient, b)
    assert full_rank.tolist() == [True, False]
    assert np.allclose(x, [np.linalg.pinv(a) @ y for a, y in zip(deficient, b)], atol=1e-10)


def test_square_systems_are_solved_and_singular_ones_marked():
    rng = np.random.default_rng(14)
    A, b = rng.normal(size=(5, 6, 6)), rng.normal(size=(5, 6))
    A[2, :, 5] = A[2, :, 0] - 2.0 * A[2, :, 3]  # rank 5
    A[4] = np.diag([1.0, 1.0, 1.0, 1.0, 1.0, 1e-12])  # numerically singular: cond 1e12
    x, full_rank = least_squares(A, b)
    assert full_rank.tolist() == [True, True, False, True, False]
    keep = full_rank
    assert np.allclose(x[keep], np.linalg.solve(A[keep], b[keep][..., None])[..., 0], atol=1e-10)
    assert np.allclose(least_squares(np.zeros((1, 6, 6)), np.ones((1, 6)))[0], 0.0)  # no information: x = 0


def test_a_nearly_singular_system_is_solved_as_the_rank_test_reads_it():
    """A singular value 1e-12 (1e-14) of the largest is under RANK_FLOOR: the row is rank deficient, and its solution
    the minimum-norm one of the system without it, V diag(1/s, s kept) U^T b (closed form, A built from its SVD);
    numpy's default pinv cutoff inverted it: |x| 1.6e12."""
    rng = np.random.default_rng(3)
    U, _ = np.linalg.qr(rng.normal(size=(8, 8)))
    V, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    for smallest in (1e-12, 1e-14):
        s = np.array([3.0, 2.0, 1.5, 1.0, 0.5, smallest])
        A = U[:, :6] * s @ V.T
        b = rng.normal(size=8)
        x, full_rank = least_squares(A[None], b[None])
        expected = V[:, :5] @ ((U[:, :5].T @ b) / s[:5])
        assert not full_rank[0] and np.allclose(x[0], expected, atol=1e-9) and np.linalg.norm(x[0]) < 10.0


def test_a_system_with_a_non_finite_entry_has_no_solution_and_leaves_the_others_alone():
    rng = np.random.default_rng(8)
    A, b = rng.normal(size=(3, 8, 6)), rng.normal(size=(3, 8))
    A[1, 2, 3] = np.nan
    b[2, 0] = np.inf
    x, full_rank = least_squares(A, b)
    assert np.isnan(x[1:]).all() and full_rank.tolist() == [True, False, False]
    assert np.array_equal(x[0], least_squares(A[:1], b[:1])[0][0])


def test_any_leading_shape_and_rows_alone():
    rng = np.random.default_rng(3)
    A, b = rng.normal(size=(2, 3, 8, 6)), rng.normal(size=(2, 3, 8))
    x, full_rank = least_squares(A, b)
    assert x.shape == (2, 3, 6) and full_rank.shape == (2, 3)
    assert np.array_equal(least_squares(A[1, 2], b[1, 2])[0], x[1, 2])
