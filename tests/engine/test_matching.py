"""The fast greedy matchers give exactly the reference's matching, ties included."""

import numpy as np
import pytest
import scipy.sparse as sp

from gem_viewer.engine.matching import (exact_factors, greedy_dense, greedy_dense_reference, greedy_lowrank,
                                        greedy_sparse)


def _is_partial_permutation(row_of_col, n_rows, n_cols):
    matched = row_of_col[row_of_col >= 0]
    return len(matched) == min(n_rows, n_cols) and len(np.unique(matched)) == len(matched)


def test_reference_takes_ties_in_column_major_order():
    # All equal: column 0 takes row 0, column 1 row 1, ...; the extra column stays unmatched.
    assert greedy_dense_reference(np.ones((2, 3))).tolist() == [0, 1, -1]
    # Column-major among equals: (row 1, col 0) comes before (row 0, col 1).
    scores = np.array([[0.0, 5.0], [5.0, 0.0]])
    assert greedy_dense_reference(scores).tolist() == [1, 0]
    scores = np.array([[5.0, 5.0], [5.0, 1.0]])
    assert greedy_dense_reference(scores).tolist() == [0, 1]


@pytest.mark.parametrize("kind", ["ties", "uniform", "rounded", "zeros"])
def test_lowrank_and_dense_equal_reference_on_random_inputs(kind):
    rng = np.random.default_rng({"ties": 0, "uniform": 1, "rounded": 2, "zeros": 3}[kind])
    for _ in range(120):
        n_rows, n_cols = rng.integers(1, 45, 2)
        rank = int(rng.integers(1, 6))
        if kind == "ties":
            left, right = rng.integers(0, 3, (n_rows, rank)), rng.integers(0, 3, (rank, n_cols))
        elif kind == "uniform":
            left, right = rng.random((n_rows, rank)), rng.random((rank, n_cols))
        elif kind == "rounded":
            left, right = np.round(rng.standard_normal((n_rows, rank)), 1), np.round(rng.standard_normal((rank, n_cols)), 1)
        else:
            left, right = np.zeros((n_rows, rank)), rng.random((rank, n_cols))
        exact_left, exact_right = exact_factors(left.astype(float), right.astype(float))
        scores = exact_left @ exact_right
        expected = greedy_dense_reference(scores)
        assert _is_partial_permutation(expected, n_rows, n_cols)
        for candidates in (1, 3, 32):
            assert np.array_equal(greedy_lowrank(left, right, candidates=candidates), expected)
            assert np.array_equal(greedy_dense(scores, candidates=candidates), expected)


def test_exact_factors_make_every_grouping_give_the_same_scores():
    rng = np.random.default_rng(5)
    left, right = exact_factors(rng.standard_normal((300, 352)), rng.standard_normal((352, 2000)))
    whole = left @ right
    rows = rng.choice(300, 37, replace=False)
    cols = rng.choice(2000, 101, replace=False)
    assert np.array_equal(left[rows] @ right[:, cols], whole[np.ix_(rows, cols)])
    assert np.array_equal(left[7] @ right, whole[7])
    # Rounding keeps ~21 bits: the scores are the real products to ~1e-6.
    assert np.all(np.abs(left / np.abs(left).max() - np.round(left) / np.abs(left).max()) < 1e-6)



def test_the_compiled_screen_and_exact_scores_are_numpys():
    from gem_viewer.engine.kernels import entries_at_least, pair_dots

    rng = np.random.default_rng(6)
    left, right = exact_factors(rng.standard_normal((300, 353)), rng.standard_normal((353, 2000)))
    rows, cols = rng.integers(0, 300, 5000), rng.integers(0, 2000, 5000)  # 353: a width not a multiple of 4
    whole = left @ right
    assert np.array_equal(pair_dots(left, np.ascontiguousarray(right.T), rows, cols), whole[rows, cols])
    block = (left[:50] @ right).astype(np.float32)
    thresholds = np.quantile(block, 0.97, axis=1) - rng.random(50)
    kept_rows, kept_cols, values = entries_at_least(block, thresholds)
    assert np.array_equal(np.stack([kept_rows, kept_cols]), np.nonzero(block >= thresholds[:, None]))
    assert np.array_equal(values, block[kept_rows, kept_cols])

@pytest.mark.parametrize("step", [1.0, 0.25])  # integer counts sort by radix; quarters take the float sort, tied
def test_sparse_equals_reference_including_implicit_zeros(step):
    rng = np.random.default_rng(7)
    for _ in range(300):
        n_rows, n_cols = rng.integers(1, 40, 2)
        dense = rng.integers(0, 6, (n_rows, n_cols)) * step * (rng.random((n_rows, n_cols)) < 0.25)
        expected = greedy_dense_reference(dense)
        assert np.array_equal(greedy_sparse(sp.csr_matrix(dense)), expected)


def test_sparse_with_a_tie_key_equals_the_scan_in_its_order():
    """Scores descending, then the key (single precision) ascending, then column-major: the
    scan of a reference sort, level by level of equal scores."""
    rng = np.random.default_rng(11)
    for _ in range(60):
        n_rows, n_cols = rng.integers(20, 120, 2)
        dense = rng.integers(0, 9, (n_rows, n_cols)) * (rng.random((n_rows, n_cols)) < 0.4)
        key_table = np.round(rng.random((n_rows, n_cols)) * 8) / 8  # ties of the key too
        rows, cols = np.nonzero(dense.T)[::-1]  # positive entries in column-major order
        order = np.lexsort((np.arange(len(rows)), key_table[rows, cols].astype(np.float32), -dense[rows, cols]))
        expected = np.full(n_cols, -1, dtype=np.int64)
        row_free = np.ones(n_rows, dtype=bool)
        for row, col in zip(rows[order], cols[order]):  # the reference's scan, written out
            if row_free[row] and expected[col] < 0:
                row_free[row], expected[col] = False, row
        got = greedy_sparse(sp.csr_matrix(dense), tie_key=lambda r, c: key_table[r, c], pair_zeros=False)
        assert np.array_equal(got, expected)


def test_sparse_refuses_negative_scores():
    with pytest.raises(ValueError):
        greedy_sparse(sp.csr_matrix(np.array([[1.0, -1.0]])))


def test_lowrank_equals_reference_on_real_descriptors(sample_shapes):
    from gem_viewer.engine.shot import shot_descriptors

    source, target = sample_shapes
    x_source = shot_descriptors(source.mesh)[:1500]
    x_target = shot_descriptors(target.mesh)[:1700]
    exact_target, exact_source = exact_factors(x_target, x_source.T)
    expected = greedy_dense_reference(exact_target @ exact_source)
    assert np.array_equal(greedy_lowrank(x_target, x_source.T), expected)


def test_sparse_equals_reference_on_a_real_two_hop_matrix(sample_shapes):
    source, target = sample_shapes
    n = source.n_vertices
    rng = np.random.default_rng(3)
    mapping = np.arange(n)
    swap = rng.choice(n, 400, replace=False)
    mapping[swap] = mapping[np.roll(swap, 1)]
    permutation = sp.csr_matrix((np.ones(n), (mapping, np.arange(n))), shape=(target.n_vertices, n))
    scores = target.two_ring @ permutation @ source.two_ring
    assert np.array_equal(greedy_sparse(scores), greedy_dense_reference(scores.toarray()))


@pytest.mark.parametrize("integers", [False, True])
def test_wide_rows_take_the_sampled_threshold_path_exactly(integers):
    rng = np.random.default_rng(11 + integers)
    n_rows, n_cols, rank = 300, 2500, 3
    if integers:  # heavy ties: many rows hold the same value far more than 32 times
        left, right = rng.integers(0, 3, (n_rows, rank)).astype(float), rng.integers(0, 3, (rank, n_cols)).astype(float)
    else:
        left, right = rng.random((n_rows, rank)), rng.random((rank, n_cols))
    exact_left, exact_right = exact_factors(left, right)
    expected = greedy_dense_reference(exact_left @ exact_right)
    assert np.array_equal(greedy_lowrank(left, right), expected)
    assert np.array_equal(greedy_lowrank(right.T, left.T), greedy_dense_reference((exact_left @ exact_right).T))


def _grid_descriptors(side: int) -> np.ndarray:
    from gem_viewer.engine.shape import Shape
    from tests.catalogue import planar_grid

    return Shape(planar_grid(side), cache_dir=None).descriptors(0.05, 10, 3)


def test_a_planar_grid_ties_almost_every_score_and_still_equals_the_reference():
    # 40 x 40 vertices with 4 distinct SHOT descriptors: nearly every pair ties (issue 10).
    descriptors = _grid_descriptors(40)
    assert len(np.unique(descriptors, axis=0)) < 10
    left, right = exact_factors(descriptors, descriptors.T)
    assert np.array_equal(greedy_lowrank(descriptors, descriptors.T), greedy_dense_reference(left @ right))


def test_rows_of_equal_scores_take_their_turns_without_crowding_the_heap():
    import time

    # 1,600 vertices, all but 5 with a zero SHOT descriptor (a coarse mesh): every zero row
    # once re-entered the heap after each column taken, 16 s here (111 s at 3,298); now ~0.4 s.
    def mostly_zero(n: int) -> tuple[np.ndarray, np.ndarray]:
        left, right = np.zeros((n, 352)), np.zeros((352, n))
        rng = np.random.default_rng(7)
        left[:5], right[:, :5] = rng.random((5, 352)), rng.random((352, 5))
        return left, right

    started = time.perf_counter()
    greedy_lowrank(*mostly_zero(1600))
    assert time.perf_counter() - started < 10.0
    left, right = mostly_zero(400)  # the reference's scan is a Python loop over n^2 pairs
    exact_left, exact_right = exact_factors(left, right)
    assert np.array_equal(greedy_lowrank(left, right), greedy_dense_reference(exact_left @ exact_right))


def test_the_exact_tie_break_stays_within_the_guarded_workspace():
    import tracemalloc

    from gem_viewer.engine.matching import WORKSPACE_BYTES

    descriptors = _grid_descriptors(25)  # one block: before the fix, 625^2 pairs x 352 values (1.2 GB) at once
    tracemalloc.start()
    try:
        greedy_lowrank(descriptors, descriptors.T)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < WORKSPACE_BYTES
