"""The engine's compiled loops (numba): steps that are sequential by nature, which numpy could
only vectorise over many rows at the interpreter's pace.

- `nearest_geodesics` (geodesics.local_geodesics): per source, a bounded Dijkstra orders its
  nearest vertices, then the wavefront pass refines their distances. Numpy ran it over batches
  of sources with ~15 array operations per rank; here each source runs in its own small
  working set, and a batch releases the GIL, so two threads run side by side. Every distance is
  formed by the same floating-point operations in the same order as geodesics.py describes (no
  fast-math, no fused multiply-adds): the balls do not depend on batching or threads.
- `scan_in_order` (matching.take_greedily): the greedy's scan of pairs in order.
- `nearest_anchors` (rigid.RigidFrame.nearest_anchors): each vertex's nearest anchors in its ball.

The modules that call these import this one when they first need it, so that numba loads only
in runs that compute; a run starts it (`start`) while its workers compute the descriptors.
"""

from __future__ import annotations

import heapq

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _sort_pairs(values, vertices, count):
    """Sort (values, vertices)[:count] by value, then vertex, in place (insertion sort: the
    values arrive nearly in order)."""
    for i in range(1, count):
        value, vertex = values[i], vertices[i]
        j = i - 1
        while j >= 0 and (values[j] > value or (values[j] == value and vertices[j] > vertex)):
            values[j + 1] = values[j]
            vertices[j + 1] = vertices[j]
            j -= 1
        values[j + 1] = value
        vertices[j + 1] = vertex


def start() -> None:
    """numba's start-up (0.3-0.7 s a process: its compiler's first use, whichever loop comes first;
    the loops' machine code is read from the cache after the first run): one call of the smallest loop."""
    empty = np.zeros(0, dtype=np.int64)
    scan_in_order(empty, empty, empty, empty)


@njit(cache=True, nogil=True)
def scan_in_order(rows, cols, row_of_col, col_of_row):
    """Take each pair (rows[i], cols[i]), in order, whose row and column are both still free
    (-1 in col_of_row, row_of_col), in place."""
    for at in range(len(rows)):
        row, col = rows[at], cols[at]
        if col_of_row[row] < 0 and row_of_col[col] < 0:
            row_of_col[col] = row
            col_of_row[row] = col


@njit(cache=True, nogil=True)
def nearest_anchors(neighbours, rows, anchors, size):
    """Per vertex of `rows`: the positions in its ball (a row of `neighbours`, -1 padded) of its
    first `size` anchors in ball order, then, where it has fewer, of its first other positions;
    and whether each is an anchor."""
    nearest = np.empty((len(rows), size), dtype=np.int64)
    is_anchor = np.zeros((len(rows), size), dtype=np.bool_)
    for at in range(len(rows)):
        ball = neighbours[rows[at]]
        filled = 0
        for position in range(len(ball)):
            if filled == size:
                break
            if ball[position] >= 0 and anchors[ball[position]]:
                nearest[at, filled] = position
                is_anchor[at, filled] = True
                filled += 1
        for position in range(len(ball)):
            if filled == size:
                break
            if not (ball[position] >= 0 and anchors[ball[position]]):
                nearest[at, filled] = position
                filled += 1
    return nearest, is_anchor


@njit(cache=True, nogil=True)
def nearest_geodesics(indptr, neighbours, lengths, corner_a, corner_b, length_a, length_b, base, x, y,
                      half_inverse_base, sources, ranks, size, indices, distances):
    """Fill rows `sources` of indices/distances ((n, size), preset to -1 / inf) with each source's
    `size` nearest vertices and refined distances (geodesics.local_geodesics)."""
    n = len(indptr) - 1
    tentative = np.full(n, np.inf)
    settled = np.zeros(n, dtype=np.bool_)
    known = np.full(n, np.inf)
    touched = np.empty(n, dtype=np.int64)
    order = np.empty(n, dtype=np.int64)
    order_distance = np.empty(n)
    refined = np.empty(n)
    for source in sources:
        # Dijkstra, until the `ranks` nearest are settled and every vertex as near as the last of them.
        tentative[source] = 0.0
        touched[0] = source
        n_touched = 1
        heap = [(0.0, source)]
        count = 0
        bound = np.inf
        while heap:
            distance, vertex = heapq.heappop(heap)
            if settled[vertex] or distance > tentative[vertex]:
                continue
            if count >= ranks and distance > bound:
                break
            settled[vertex] = True
            order[count] = vertex
            order_distance[count] = distance
            count += 1
            if count == ranks:
                bound = distance
            for edge in range(indptr[vertex], indptr[vertex + 1]):
                other = neighbours[edge]
                through = distance + lengths[edge]
                if through < tentative[other]:
                    if tentative[other] == np.inf:
                        touched[n_touched] = other
                        n_touched += 1
                    tentative[other] = through
                    heapq.heappush(heap, (through, other))
        _sort_pairs(order_distance, order, count)  # ties by vertex index
        count = min(count, ranks)

        # The wavefront pass, in that order, each vertex from its already-known neighbours.
        known[source] = 0.0
        refined[0] = 0.0
        for rank in range(1, count):
            vertex = order[rank]
            best = np.inf
            for slot in range(corner_a.shape[1]):
                a, b = corner_a[vertex, slot], corner_b[vertex, slot]
                if a < 0:  # padding: no triangle
                    continue
                distance_a, distance_b = known[a], known[b]
                best = min(best, min(distance_a + length_a[vertex, slot], distance_b + length_b[vertex, slot]))
                if distance_a == np.inf or distance_b == np.inf or not y[vertex, slot] > 0:
                    continue
                # The virtual source at distances distance_a, distance_b from the unfolded edge ab.
                edge = base[vertex, slot]
                px = (distance_a * distance_a - distance_b * distance_b + edge * edge) * half_inverse_base[vertex, slot]
                h2 = distance_a * distance_a - px * px
                if not h2 >= -1e-12 * distance_a * distance_a:
                    continue
                h = np.sqrt(max(h2, 0.0))
                # The straight ray from the source (px, -h) to the vertex (x, y) must cross the edge ab.
                dx = x[vertex, slot] - px
                cross = px + dx * h / (y[vertex, slot] + h)
                if not (cross >= 0 and cross <= edge):
                    continue
                dy = y[vertex, slot] + h
                best = min(best, np.sqrt(dx * dx + dy * dy))
            value = best if best < np.inf else order_distance[rank]
            known[vertex] = value
            refined[rank] = value

        _sort_pairs(refined, order, count)  # the ball by refined distance, ties by vertex index
        take = min(size, count)
        indices[source, :take] = order[:take]
        distances[source, :take] = refined[:take]
        for at in range(n_touched):
            tentative[touched[at]] = np.inf
            settled[touched[at]] = False
        for at in range(count):
            known[order[at]] = np.inf
