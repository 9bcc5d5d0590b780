"""Greedy maximum-weight matching, exactly as the authors' `greedy_match.m`, without sorting n^2 scores.

The reference sorts all scores in descending order, equal scores in column-major
order (Matlab's stable sort of the column-major matrix), and takes a pair whenever
its row and its column are both still free, until min(rows, columns) pairs exist.
The k-th pair it takes is therefore the best pair among the free rows and free
columns under the strict order (score descending, column ascending, row ascending).
Every function here returns that same matching:

- `greedy_dense_reference`: the plain sort-everything version (tests, tiny inputs).
- `greedy_sparse`: non-negative sparse scores; implicit zeros take part exactly as in a
  dense matrix. `greedy_levels` is its integer case, for scores already in compressed
  columns by level (the 2-hop step's witness counts, gem.two_hop_step).
- `greedy_lowrank`: scores `left @ right` (SHOT dot products, the spectral step),
  computed block by block from exact integer factors, never held whole.

Rows are target vertices, columns source vertices (the reference's orientation);
the result gives, per column, its row, or -1 when there are more columns than rows.
"""

from __future__ import annotations

import heapq
from typing import Callable

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .errors import Cancelled
from .workers import ordered_map

BLOCK_BYTES = 16 * 2**20  # one block of float64 scores: bounds memory, and a cancel is seen between blocks
# The most one block's screening holds at once (its scores, the kept pairs' indices, their
# exact values and sort orders), reached when every score ties: the memory guard counts it.
WORKSPACE_BYTES = 12 * BLOCK_BYTES
CANDIDATES_PER_ROW = 32
REFRESH_ROWS = 256  # rows recomputed together when one runs out of candidates
SAMPLE_PER_CANDIDATE = 32  # sampled columns per candidate when estimating a row's threshold


def _check_cancel(cancel: Callable[[], bool] | None) -> None:
    if cancel is not None and cancel():
        raise Cancelled("cancelled")


def greedy_dense_reference(scores: np.ndarray) -> np.ndarray:
    """The reference algorithm, literally: O(n^2 log n) time, O(n^2) memory."""
    scores = np.asarray(scores, dtype=np.float64)
    n_rows, n_cols = scores.shape
    flat = scores.ravel(order="F")
    order = np.argsort(-flat, kind="stable")
    row_of_col = np.full(n_cols, -1, dtype=np.int64)
    row_free = np.ones(n_rows, dtype=bool)
    remaining = min(n_rows, n_cols)
    for index in order:
        if remaining == 0:
            break
        col, row = divmod(int(index), n_rows)
        if row_free[row] and row_of_col[col] < 0:
            row_of_col[col] = row
            row_free[row] = False
            remaining -= 1
    return row_of_col


def greedy_sparse(scores: sp.spmatrix, cancel: Callable[[], bool] | None = None, *,
                  tie_key: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
                  pair_zeros: bool = True) -> np.ndarray:
    """Greedy matching of a non-negative sparse score matrix, identical to the dense reference.

    The rows and columns the positive scores leave over only see zeros, which the reference
    pairs in column-major order: the i-th free column with the i-th free row (with
    `pair_zeros` False they stay -1, for the caller to pair). Small integer scores (2-hop
    witness counts) go level by level (`greedy_levels`); others are sorted whole, score
    descending then column-major, and scanned in that order.

    `tie_key(rows, cols)`, for integer scores, gives each entry a non-negative key that orders
    equal scores (the smaller key first; in single precision), before the column-major order.
    """
    csc = sp.csc_matrix(scores)
    csc.sum_duplicates()  # also sorts the rows within each column: column-major order
    if csc.nnz and csc.data.min() < 0:
        raise ValueError("greedy_sparse needs non-negative scores (implicit zeros must rank last)")
    values = csc.data
    # (No scores at all, as when no vertex has an image yet, count as small integers too.)
    if not values.size or (values.max() < 2**15 and np.array_equal(values, np.round(values))):
        from .kernels import by_level_in_columns  # numba: loaded only where it runs

        rows, levels = by_level_in_columns(csc.indptr, csc.indices, values.astype(np.int32))
        return greedy_levels(csc.indptr, rows, levels, csc.shape, cancel, tie_key=tie_key, pair_zeros=pair_zeros)
    if tie_key is not None:
        raise ValueError("a tie key orders integer scores below 2^15 only")
    order = np.argsort(-values, kind="stable")
    order = order[values[order] > 0]
    cols = np.repeat(np.arange(csc.shape[1], dtype=np.int64), np.diff(csc.indptr))
    row_of_col = np.full(csc.shape[1], -1, dtype=np.int64)
    col_of_row = np.full(csc.shape[0], -1, dtype=np.int64)
    take_greedily(csc.indices[order], cols[order], row_of_col, col_of_row)
    return _paired_zeros(row_of_col, col_of_row) if pair_zeros else row_of_col


def greedy_levels(indptr: np.ndarray, rows: np.ndarray, levels: np.ndarray, shape: tuple[int, int],
                  cancel: Callable[[], bool] | None = None, *,
                  tie_key: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
                  pair_zeros: bool = True) -> np.ndarray:
    """`greedy_sparse` of small non-negative integer scores in compressed columns (`indptr`,
    `rows`, integer `levels`), each column's entries by level descending (`by_level_in_columns`;
    any order within a level). Level by level, from the highest: the level's entries whose
    row and column are still free (the others can no longer be taken), read only in the
    columns still free, go in the reference's order (the tie key, then column-major) and are
    scanned. On a 2-hop step ~1% of the entries are still open at their level, and the
    columns matched early are never read again."""
    from .kernels import open_entries_at  # numba: loaded only where it runs

    n_rows, n_cols = shape
    indptr = indptr.astype(np.int64, copy=False)
    next_level = np.full(n_cols, -1, dtype=np.int64)  # each column's first level still to read
    filled = np.flatnonzero(np.diff(indptr) > 0)
    next_level[filled] = levels[indptr[filled]]
    passed = indptr[:-1].copy()
    row_of_col = np.full(n_cols, -1, dtype=np.int64)
    col_of_row = np.full(n_rows, -1, dtype=np.int64)
    for level in np.flatnonzero(np.bincount(levels, minlength=1)[1:])[::-1] + 1:
        entries = open_entries_at(level, indptr, rows, levels, passed, next_level, row_of_col, col_of_row)
        entry_rows, entry_cols = rows[entries], np.searchsorted(indptr, entries, side="right") - 1
        keys = (entry_rows, entry_cols) if tie_key is None else \
            (entry_rows, entry_cols, np.asarray(tie_key(entry_rows, entry_cols), dtype=np.float32))
        scan = np.lexsort(keys)
        take_greedily(entry_rows[scan], entry_cols[scan], row_of_col, col_of_row)
        _check_cancel(cancel)
    return _paired_zeros(row_of_col, col_of_row) if pair_zeros else row_of_col


def _paired_zeros(row_of_col: np.ndarray, col_of_row: np.ndarray) -> np.ndarray:
    """The reference's pairs of zero scores: the i-th free column with the i-th free row, in place."""
    free_cols = np.flatnonzero(row_of_col < 0)
    free_rows = np.flatnonzero(col_of_row < 0)
    count = min(len(free_cols), len(free_rows))
    row_of_col[free_cols[:count]] = free_rows[:count]
    return row_of_col


def take_greedily(rows: np.ndarray, cols: np.ndarray, row_of_col: np.ndarray, col_of_row: np.ndarray) -> None:
    """The reference's scan over pairs in order: take a pair when its row and its column are
    both still free (-1), in place (compiled: kernels.scan_in_order)."""
    from .kernels import scan_in_order  # numba: loaded only where it runs

    scan_in_order(np.ascontiguousarray(rows, dtype=np.int64), np.ascontiguousarray(cols, dtype=np.int64),
                  row_of_col, col_of_row)


def fill_nearest_free(row_of_col: np.ndarray, col_of_row: np.ndarray, wanted: np.ndarray,
                      positions: np.ndarray) -> None:
    """Give each unmatched column (-1 in `row_of_col`) the free row whose position is nearest
    to the column's `wanted` point, in place; a row wanted by several columns goes to the
    lowest column, and the others try again among the rows still free (rare: a few
    columns, so one k-d tree of the free rows per round)."""
    left = np.flatnonzero(row_of_col < 0)
    while len(left):
        free = np.flatnonzero(col_of_row < 0)
        _, nearest = cKDTree(positions[free]).query(wanted[left], k=1)
        rows = free[np.asarray(nearest).reshape(-1)]
        first = np.unique(rows, return_index=True)[1]
        row_of_col[left[first]] = rows[first]
        col_of_row[rows[first]] = left[first]
        left = np.flatnonzero(row_of_col < 0)


def exact_factors(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both factors rounded to integers (held as float64), scaled so that every sum of
    products is exact: then a score has the same bits whatever rows, columns or BLAS
    kernel compute it. Each factor keeps 21 bits or more relative to its largest entry
    (~5e-7), finer than the eigensolver's or the descriptor's own accuracy."""
    inner = max(1, left.shape[1])
    bits = (52 - int(np.ceil(np.log2(inner)))) // 2

    def integral(matrix: np.ndarray) -> np.ndarray:
        # No temporaries beyond the result: these are factors of tens of MB, each new one is
        # page faults (a spectral step's arrays are a SCAPE run's ~3 GB of them).
        largest = max(float(matrix.max()), -float(matrix.min())) if matrix.size else 0.0
        if largest == 0.0 or not np.isfinite(largest):
            if not np.isfinite(largest):
                raise ValueError("greedy matching needs finite scores")
            return np.zeros_like(matrix, dtype=np.float64)
        scaled = np.ldexp(matrix, bits - int(np.ceil(np.log2(largest))))
        return np.rint(scaled, out=scaled)

    return integral(np.asarray(left, dtype=np.float64)), integral(np.asarray(right, dtype=np.float64))


def greedy_lowrank(left: np.ndarray, right: np.ndarray, *, candidates: int = CANDIDATES_PER_ROW,
                   cancel: Callable[[], bool] | None = None) -> np.ndarray:
    """Greedy matching of the scores `left @ right` ((n_rows, r) @ (r, n_cols)), never held whole.

    The factors are first made exact (`exact_factors`); the result is identical to
    `greedy_dense_reference` on the matrix of those exact scores.
    """
    left, right = exact_factors(left, right)
    _check_cancel(cancel)  # each step here takes ~0.3 s at 50k vertices and k = 500
    n_rows, n_cols = left.shape[0], right.shape[1]
    rows, cols = np.flatnonzero(left.any(axis=1)), np.flatnonzero(right.any(axis=0))
    if (len(rows) == n_rows and len(cols) == n_cols) or left.min(initial=0) < 0 or right.min(initial=0) < 0:
        scores = _ScreenedProduct(left, right)
        _check_cancel(cancel)
        return _greedy_candidates(scores, n_rows, n_cols, candidates=candidates, cancel=cancel)
    # Non-negative scores (SHOT's) with zero rows or columns (vertices without a descriptor):
    # the reference takes every positive pair first, among the other rows and columns, then
    # pairs what is left, all of it scoring 0, in column-major order: the i-th free column
    # with the i-th free row. Zero rows and columns would otherwise all tie in the candidate
    # heap (a few hundred times slower).
    taken = _greedy_candidates(_ScreenedProduct(left[rows], right[:, cols]), len(rows), len(cols),
                               candidates=candidates, cancel=cancel, positive_only=True)
    row_of_col = np.full(n_cols, -1, dtype=np.int64)
    row_of_col[cols[taken >= 0]] = rows[taken[taken >= 0]]
    row_used = np.zeros(n_rows, dtype=bool)
    row_used[row_of_col[row_of_col >= 0]] = True
    free_cols, free_rows = np.flatnonzero(row_of_col < 0), np.flatnonzero(~row_used)
    count = min(len(free_cols), len(free_rows))
    row_of_col[free_cols[:count]] = free_rows[:count]
    return row_of_col


class _ScreenedProduct:
    """Scores of exact integer factors, screened in float32 (twice the speed of float64).

    The float32 product is within `bound` of the exact scores (the rounding bound of a
    dot product of length r, gamma_r |x| |y|, with the integer factors themselves exact
    in float32), so every column whose float32 score is within twice the bound of a
    row's threshold is a candidate, and the candidates are then scored exactly.
    """

    def __init__(self, left: np.ndarray, right: np.ndarray):
        self.left = np.ascontiguousarray(left)
        self.right_t = np.ascontiguousarray(right.T)
        self.left32 = self.left.astype(np.float32)  # integers below 2^24: exact in float32
        self.right32 = np.ascontiguousarray(right, dtype=np.float32)
        inner = left.shape[1] + 2
        unit = 2.0**-24
        gamma = inner * unit / (1 - inner * unit)
        self.bound = gamma * np.linalg.norm(self.left, axis=1) * float(np.linalg.norm(right, axis=0).max(initial=0))
        # Flat, regular or symmetric meshes repeat descriptors: their scores tie, nearly every
        # pair of a block comes to `exact`, and each distinct pair of factor rows is scored once.
        self.left_groups = _duplicate_rows(self.left)
        self.right_groups = _duplicate_rows(self.right_t)
        self.row_groups = None if self.left_groups is None else self.left_groups[1]

    def approximate(self, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # All columns (the first pass): no copy of the right factor.
        right = self.right32 if len(cols) == self.right32.shape[1] else self.right32[:, cols]
        return self.left32[rows] @ right, self.bound[rows]

    def exact(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Exact scores of the pairs (rows[i], cols[i]); memory linear in the number of pairs."""
        if self.left_groups is None and self.right_groups is None:
            return _pair_dots(self.left, self.right_t, rows, cols)
        left, row_ids = self.left_groups or (self.left, np.arange(len(self.left)))
        right_t, col_ids = self.right_groups or (self.right_t, np.arange(len(self.right_t)))
        keys, inverse = np.unique(row_ids[rows] * len(right_t) + col_ids[cols], return_inverse=True)
        return _pair_dots(left, right_t, keys // len(right_t), keys % len(right_t))[inverse]


def _pair_dots(left: np.ndarray, right_t: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """left[rows[i]] . right_t[cols[i]]: sums of exact integer products (compiled:
    kernels.pair_dots), the same bits in any order."""
    from .kernels import pair_dots  # numba: loaded only where it runs

    return pair_dots(left, right_t, np.ascontiguousarray(rows, dtype=np.int64),
                     np.ascontiguousarray(cols, dtype=np.int64))


def _duplicate_rows(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(distinct rows, index of each row among them) when rows repeat, else None.

    Rows are grouped by a random projection, then each is compared with its group's first
    row; a collision of projections (never seen) only turns the shortcut off."""
    if len(matrix) < 2:
        return None
    projection = matrix @ np.random.default_rng(0).standard_normal(matrix.shape[1])
    _, first, ids = np.unique(projection, return_index=True, return_inverse=True)
    if len(first) == len(matrix):
        return None
    chunk = max(1, BLOCK_BYTES // (8 * max(1, matrix.shape[1])))
    for start in range(0, len(matrix), chunk):
        part = slice(start, start + chunk)
        if not np.array_equal(matrix[part], matrix[first[ids[part]]]):
            return None
    return matrix[first], ids.ravel()


def greedy_dense(scores: np.ndarray, *, candidates: int = CANDIDATES_PER_ROW,
                 cancel: Callable[[], bool] | None = None) -> np.ndarray:
    """The candidate-based greedy on a dense matrix already in memory."""
    scores = np.asarray(scores, dtype=np.float64)
    if not np.isfinite(scores).all():
        raise ValueError("greedy matching needs finite scores")
    return _greedy_candidates(_DenseScores(scores), *scores.shape, candidates=candidates, cancel=cancel)


class _DenseScores:
    """A matrix in memory, seen through the screened interface with a zero bound."""

    def __init__(self, scores: np.ndarray):
        self.scores = scores

    def approximate(self, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.scores[np.ix_(rows, cols)], np.zeros(len(rows))

    def exact(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        return self.scores[rows, cols]


def _greedy_candidates(scores, n_rows: int, n_cols: int, *, candidates: int,
                       cancel: Callable[[], bool] | None, positive_only: bool = False) -> np.ndarray:
    """Each row keeps the first `candidates` columns of its own order; a heap holds each
    free row's best free candidate, which is the best pair overall when it comes out
    of the heap still free. A row whose candidates are all taken enters the heap with
    the key of its last candidate, a bound on everything it has left; when that bound
    comes out, the row and the most depleted others are recomputed over the free columns.
    With `positive_only` the matching stops before the first pair scoring 0 or less.
    `scores` is a _ScreenedProduct or _DenseScores: `exact` must give the same value for
    a pair whatever else it computes, `approximate` be within `bound` of it.

    Rows with equal scores everywhere (equal factor rows, `scores.row_groups`: zero SHOT
    descriptors on coarse or flat meshes) rank in index order on every column, so only the
    lowest free row of each group is in play: it alone is in the heap, and when it is matched
    the next one takes over its candidates. Otherwise every row of a large group would
    re-enter the heap after each column taken (minutes on 3,298 vertices).
    """
    row_of_col = np.full(n_cols, -1, dtype=np.int64)
    n_pairs = min(n_rows, n_cols)
    if n_pairs == 0:
        return row_of_col
    group_of_row = getattr(scores, "row_groups", None)
    if group_of_row is None:
        group_of_row = np.arange(n_rows)
    # Each group's rows in index order; the first one in play, the others waiting.
    members = np.argsort(group_of_row, kind="stable")
    next_member = np.full(n_rows, -1, dtype=np.int64)
    same_group = group_of_row[members[1:]] == group_of_row[members[:-1]]
    next_member[members[:-1][same_group]] = members[1:][same_group]
    waiting = np.zeros(n_rows, dtype=bool)
    waiting[members[1:][same_group]] = True
    candidates = max(1, min(candidates, n_cols))
    cand_cols = np.zeros((n_rows, candidates), dtype=np.int64)
    cand_vals = np.zeros((n_rows, candidates), dtype=np.float64)
    cand_count = np.zeros(n_rows, dtype=np.int64)
    pointer = np.zeros(n_rows, dtype=np.int64)
    version = np.zeros(n_rows, dtype=np.int64)
    col_taken = np.zeros(n_cols, dtype=bool)
    row_done = np.zeros(n_rows, dtype=bool)
    heap: list[tuple[float, int, int, int]] = []

    def refresh(rows: np.ndarray) -> None:
        free = np.flatnonzero(~col_taken)
        count = min(candidates, len(free))
        # Rows in blocks of at most BLOCK_BYTES of scores: rows are independent, so this only
        # bounds memory (and lets a cancel be seen between blocks).
        per_block = max(1, BLOCK_BYTES // (8 * len(free)))
        local = np.empty((len(rows), count), dtype=np.int64)
        vals = np.empty((len(rows), count))
        for start in range(0, len(rows), per_block):
            _check_cancel(cancel)
            part = slice(start, start + per_block)
            local[part], vals[part] = _row_prefixes(scores, rows[part], free, count)
        install(rows, free, local, vals)

    def install(rows: np.ndarray, free: np.ndarray, local: np.ndarray, vals: np.ndarray) -> None:
        count = local.shape[1]
        cand_cols[rows, :count] = free[local]
        cand_vals[rows, :count] = vals
        cand_count[rows] = count
        pointer[rows] = 0
        version[rows] += 1
        heads = zip((-vals[:, 0]).tolist(), free[local[:, 0]].tolist(), rows.tolist(), version[rows].tolist())
        for entry in heads:
            heapq.heappush(heap, entry)

    def push_next_free(row: int, ver: int) -> None:
        """Push the row's first candidate from its pointer on whose column is free (its last
        candidate when none is: every free column ranks after it)."""
        position = int(pointer[row])
        while position < cand_count[row] and col_taken[cand_cols[row, position]]:
            position += 1
        pointer[row] = position
        last = min(position, int(cand_count[row]) - 1)
        heapq.heappush(heap, (-float(cand_vals[row, last]), int(cand_cols[row, last]), row, ver))

    in_play = np.flatnonzero(~waiting)
    block_rows = max(1, min(len(in_play), BLOCK_BYTES // (8 * n_cols)))
    blocks = [in_play[start:start + block_rows] for start in range(0, len(in_play), block_rows)]
    every_col = np.arange(n_cols)
    # The first pass sees every column free, so its blocks are independent: side by side.
    first_pass = ordered_map(lambda rows: _row_prefixes(scores, rows, every_col, candidates), blocks, cancel)
    for rows, prefixes in zip(blocks, first_pass):
        install(rows, every_col, *prefixes)

    matched = 0
    while matched < n_pairs:
        neg_value, col, row, ver = heapq.heappop(heap)
        if positive_only and neg_value >= 0:
            break  # the heap's top bounds every pair left: none is positive
        if ver != version[row]:
            continue
        if pointer[row] == cand_count[row]:
            refresh(_most_depleted(row, row_done | waiting, cand_cols, cand_count, col_taken))
            continue
        if col_taken[col]:
            pointer[row] += 1
            push_next_free(row, ver)
            continue
        row_of_col[col] = row
        col_taken[col] = True
        row_done[row] = True
        matched += 1
        successor = int(next_member[row])
        if successor >= 0:  # the next row of the group: the same scores, so the same candidates
            waiting[successor] = False
            cand_cols[successor], cand_vals[successor] = cand_cols[row], cand_vals[row]
            cand_count[successor], pointer[successor] = cand_count[row], pointer[row]
            version[successor] += 1
            push_next_free(successor, int(version[successor]))
    return row_of_col


def _most_depleted(row: int, row_done: np.ndarray, cand_cols: np.ndarray, cand_count: np.ndarray,
                   col_taken: np.ndarray) -> np.ndarray:
    """`row` and the free rows that lost most of their candidates: they would need
    recomputing soon, and one product for many rows costs little more than for one."""
    open_rows = np.flatnonzero(~row_done)
    taken = col_taken[cand_cols[open_rows]].sum(axis=1)
    depleted = open_rows[taken * 2 >= cand_count[open_rows]]
    if len(depleted) > REFRESH_ROWS:
        depleted = depleted[np.argsort(-taken[taken * 2 >= cand_count[open_rows]], kind="stable")[:REFRESH_ROWS]]
    return np.union1d(depleted, [row])


def _row_prefixes(scores, rows: np.ndarray, free: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Per row, its first `count` free columns under (score descending, column ascending),
    as positions in `free`, with their exact scores."""
    from .kernels import entries_at_least  # numba: loaded only where it runs

    approximate, bound = scores.approximate(rows, free)
    threshold = _lower_threshold(approximate, count)
    keep_rows, keep_cols, rough = entries_at_least(approximate, threshold - 2 * bound)
    # Among those, the count-th largest approximate score is the row's own; only the
    # columns within twice the bound of it can be among its first `count` exactly.
    order = np.lexsort((-rough, keep_rows))
    kept = np.bincount(keep_rows, minlength=len(rows))
    starts = np.cumsum(kept) - kept
    own_threshold = rough[order[starts + count - 1]]
    close = rough >= (own_threshold - 2 * bound)[keep_rows]
    keep_rows, keep_cols = keep_rows[close], keep_cols[close]
    values = scores.exact(rows[keep_rows], free[keep_cols])
    order = np.lexsort((keep_cols, -values, keep_rows))
    keep_rows, keep_cols, values = keep_rows[order], keep_cols[order], values[order]
    kept = np.bincount(keep_rows, minlength=len(rows))
    first = np.arange(len(keep_rows)) - np.repeat(np.cumsum(kept) - kept, kept) < count
    return keep_cols[first].reshape(-1, count), values[first].reshape(-1, count)


def _lower_threshold(block: np.ndarray, count: int) -> np.ndarray:
    """Per row a value at most its count-th largest entry, with few entries above it.

    A threshold from every stride-th column usually leaves a few times `count` entries,
    found in one pass instead of a selection over the whole row; where it leaves fewer
    than `count`, the row's exact count-th largest entry is taken instead.
    """
    n_block, n_cols = block.shape
    stride = n_cols // (SAMPLE_PER_CANDIDATE * count)
    short = np.ones(n_block, dtype=bool)
    threshold = np.empty(n_block, dtype=block.dtype)
    if stride >= 2:
        sample = block[:, ::stride]
        rank = min(sample.shape[1], 2 * count // stride + 2)
        threshold = np.partition(sample, sample.shape[1] - rank, axis=1)[:, sample.shape[1] - rank]
        short = (block >= threshold[:, None]).sum(axis=1) < count
    if short.any():
        threshold[short] = np.partition(block[short], n_cols - count, axis=1)[:, n_cols - count]
    return threshold
