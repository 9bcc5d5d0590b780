"""The engine's compiled loops (numba): steps that are sequential by nature, which numpy could
only vectorise over many rows at the interpreter's pace.

- `nearest_geodesics` (geodesics.local_geodesics): per source, a bounded Dijkstra orders its
  nearest vertices, then the wavefront pass refines their distances. Numpy ran it over batches
  of sources with ~15 array operations per rank; here each source runs in its own small
  working set, and a batch releases the GIL, so two threads run side by side. Every distance is
  formed by the same floating-point operations in the same order as geodesics.py describes (no
  fast-math, no fused multiply-adds): the balls do not depend on batching or threads.
- `scan_in_order` (matching.take_greedily): the greedy's scan of pairs in order;
  `entries_at_least` and `pair_dots` (matching._row_prefixes): a block's float32 screen read
  in one pass, and the exact scores of the pairs it keeps, read in place (numpy's gathers wrote
  each pair's two factor rows out first: ~3.6 GB on TOPKIDS's SHOT greedy);
  `by_level_in_columns` and `open_entries_at` (matching.greedy_levels) find, level by level of
  integer scores, the entries still open, reading only the columns still free.
- `two_hop_scores` (gem.two_hop_step): the 2-hop scores straight from both 2-rings and the map,
  in the greedy's order of compressed columns (scipy formed the product, then its transpose);
  the step runs it on a range of columns per worker, side by side.
- `nearest_anchors` (rigid.RigidFrame.nearest_anchors): each vertex's nearest anchors in its ball.
- `faces_facing`, `folded_vertices` (rigid.RigidFrame's folds): which way each face's image turns.
- `third_vertices` (propagation.HalfEdges): the face on each half-edge, read in its start vertex's
  short row instead of a binary search over all half-edges (4.7 -> 0.5 ms for TOPKIDS's faces).
- `shot_frame_terms`, `shot_histograms` (shot.shot_descriptors): per neighbour pair the terms of
  its vertex's local frame, then per vertex its histogram, from its neighbours in place (numpy formed ~15 arrays a neighbour
  pair: 0.8 -> 0.35 s for TOPKIDS's kid07, 4.4 -> 3.7 s for TOSCA's cat0 and its 870 neighbours a
  vertex, where two arctangents a pair are most of the time). Every sum and product that
  decides a frame's sign or a bin is formed as numpy formed it (the same descriptors to 1e-15 on
  TOPKIDS kid07, SCAPE mesh004, FAUST_r tr_reg_000 and TOSCA cat0); the others differ in the last digits.
- `rigid_fits` (rigid.RigidFrame.fit): each vertex's rigid fit of its neighbours, its residual and
  where it carries the vertex. Numpy spent most of it in one LAPACK SVD and one solve per fit
  (microseconds each for 3x3 and 4x4 matrices); here a fit takes ~1.5 us. Its rotations
  differ from the SVD's in the last digits (residuals by 1e-13 relative, positions by 1e-11
  edge lengths on SCAPE), which moved no vertex in any state on the digest pairs.

The modules that call these import this one when they first need it, so that numba loads only
in runs that compute; a run starts it (`start`) while its workers compute the descriptors.
"""

from __future__ import annotations

import heapq

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
def rigid_fits(source, images, neighbours, distances, rows, nearest, is_anchor, unit, place, distance_power,
               affine_ridge):
    """Per vertex of `rows`, the weighted rigid motion (weights: `is_anchor`) carrying its neighbours
    at positions `nearest` of its ball onto their `images`, and the fit's rms residual in `unit`s;
    with `place`, also where the vertex is carried by a second fit weighted by closeness
    (1 / distance^distance_power) with the affine correction on top (rigid.RigidFrame.fit)."""
    size = nearest.shape[1]
    residual = np.empty(len(rows))
    predicted = np.full((len(rows), 3), np.nan)
    points = np.empty((size, 3))
    targets = np.empty((size, 3))
    weights = np.empty(size)
    rotation = np.empty((3, 3))
    translation = np.empty(3)
    scratch = np.empty((3, 4, 4))  # a fit's small matrices, reused by each fit
    for at in range(len(rows)):
        vertex = rows[at]
        for k in range(size):
            neighbour = max(neighbours[vertex, nearest[at, k]], 0)
            for i in range(3):
                points[k, i] = source[neighbour, i]
                targets[k, i] = images[neighbour, i]
            weights[k] = 1.0 if is_anchor[at, k] else 0.0
        _rigid_motion(points, targets, weights, rotation, translation, scratch)
        squares = 0.0
        for k in range(size):
            for i in range(3):
                offset = (rotation[i, 0] * points[k, 0] + rotation[i, 1] * points[k, 1]
                          + rotation[i, 2] * points[k, 2] + translation[i] - targets[k, i])
                squares += weights[k] * offset * offset
        residual[at] = np.sqrt(squares / weights.sum()) / unit
        if place:
            for k in range(size):
                weights[k] /= max(distances[vertex, nearest[at, k]], 1e-12 * unit) ** distance_power
            _rigid_motion(points, targets, weights, rotation, translation, scratch)
            _carry(source[vertex], points, targets, weights, rotation, translation, unit, affine_ridge,
                   scratch, predicted[at])
    return residual, predicted


@njit(cache=True, nogil=True)
def _rigid_motion(points, targets, weights, rotation, translation, scratch):
    """The weighted least-squares proper rotation and translation carrying points onto targets
    (Horn's quaternion method: the rotation is the top eigenvector of a symmetric 4x4 matrix, so
    no reflection needs fixing and no LAPACK call costs microseconds per fit)."""
    total = weights.sum()
    centre_p = translation  # the centres, then the translation
    centre_q = rotation[0]
    centre_p[:] = 0.0
    centre_q[:] = 0.0
    for k in range(len(weights)):
        for i in range(3):
            centre_p[i] += weights[k] * points[k, i]
            centre_q[i] += weights[k] * targets[k, i]
    centre_p /= total
    centre_q /= total
    s = scratch[0, :3, :3]  # sum of w (p - centre_p)(q - centre_q)^T
    s[:] = 0.0
    for k in range(len(weights)):
        for i in range(3):
            for j in range(3):
                s[i, j] += weights[k] * (points[k, i] - centre_p[i]) * (targets[k, j] - centre_q[j])
    horn = scratch[1]
    horn[0, 0], horn[1, 1] = s[0, 0] + s[1, 1] + s[2, 2], s[0, 0] - s[1, 1] - s[2, 2]
    horn[2, 2], horn[3, 3] = s[1, 1] - s[0, 0] - s[2, 2], s[2, 2] - s[0, 0] - s[1, 1]
    horn[0, 1] = horn[1, 0] = s[1, 2] - s[2, 1]
    horn[0, 2] = horn[2, 0] = s[2, 0] - s[0, 2]
    horn[0, 3] = horn[3, 0] = s[0, 1] - s[1, 0]
    horn[1, 2] = horn[2, 1] = s[0, 1] + s[1, 0]
    horn[1, 3] = horn[3, 1] = s[2, 0] + s[0, 2]
    horn[2, 3] = horn[3, 2] = s[1, 2] + s[2, 1]
    px, py, pz = centre_p[0], centre_p[1], centre_p[2]
    qx, qy, qz = centre_q[0], centre_q[1], centre_q[2]
    w, x, y, z = _top_eigenvector(horn, scratch[0])
    rotation[0, 0], rotation[0, 1], rotation[0, 2] = w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)
    rotation[1, 0], rotation[1, 1], rotation[1, 2] = 2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)
    rotation[2, 0], rotation[2, 1], rotation[2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z
    translation[0] = qx - (rotation[0, 0] * px + rotation[0, 1] * py + rotation[0, 2] * pz)
    translation[1] = qy - (rotation[1, 0] * px + rotation[1, 1] * py + rotation[1, 2] * pz)
    translation[2] = qz - (rotation[2, 0] * px + rotation[2, 1] * py + rotation[2, 2] * pz)


@njit(cache=True, nogil=True)
def _top_eigenvector(matrix, vectors):
    """The unit eigenvector of the symmetric 4x4 `matrix`'s largest eigenvalue (cyclic Jacobi
    rotations until the off-diagonal part is negligible; `matrix` and `vectors` are overwritten)."""
    vectors[:] = 0.0
    for i in range(4):
        vectors[i, i] = 1.0
    scale = (matrix * matrix).sum()
    for _ in range(50):
        off = 0.0
        for p in range(3):
            for q in range(p + 1, 4):
                off += matrix[p, q] * matrix[p, q]
        if off <= 1e-32 * scale:
            break
        for p in range(3):
            for q in range(p + 1, 4):
                if matrix[p, q] == 0.0:
                    continue
                theta = (matrix[q, q] - matrix[p, p]) / (2.0 * matrix[p, q])
                tangent = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0)) if abs(theta) < 1e150 else 0.5 / abs(theta)
                if theta < 0:
                    tangent = -tangent
                cosine = 1.0 / np.sqrt(tangent * tangent + 1.0)
                sine = tangent * cosine
                matrix[p, p] -= tangent * matrix[p, q]
                matrix[q, q] += tangent * matrix[p, q]
                matrix[p, q] = matrix[q, p] = 0.0
                for r in range(4):
                    if r != p and r != q:
                        at_p, at_q = matrix[r, p], matrix[r, q]
                        matrix[r, p] = matrix[p, r] = cosine * at_p - sine * at_q
                        matrix[r, q] = matrix[q, r] = sine * at_p + cosine * at_q
                    at_p, at_q = vectors[r, p], vectors[r, q]
                    vectors[r, p] = cosine * at_p - sine * at_q
                    vectors[r, q] = sine * at_p + cosine * at_q
    top = 0
    for i in range(1, 4):
        if matrix[i, i] > matrix[top, top]:
            top = i
    return vectors[0, top], vectors[1, top], vectors[2, top], vectors[3, top]


@njit(cache=True, nogil=True)
def _carry(vertex, points, targets, weights, rotation, translation, unit, affine_ridge, scratch, out):
    """Where the rigid motion, corrected by the weighted affine map that best fits what it leaves
    (ridge towards none), carries `vertex`: in `unit`s around the carried vertex, the targets
    ~ M (moved points) + b, and the vertex itself sits at 0, so only b moves it."""
    carried = out  # then the vertex's position
    for i in range(3):
        carried[i] = (rotation[i, 0] * vertex[0] + rotation[i, 1] * vertex[1] + rotation[i, 2] * vertex[2]
                      + translation[i])
    gram = scratch[0]  # then its Cholesky factor
    rhs = scratch[1, :, :3]  # then the solution
    design = scratch[2, 0]
    gram[:] = 0.0
    rhs[:] = 0.0
    design[3] = 1.0
    for k in range(len(weights)):
        for i in range(3):
            design[i] = (rotation[i, 0] * points[k, 0] + rotation[i, 1] * points[k, 1] + rotation[i, 2] * points[k, 2]
                         + translation[i] - carried[i]) / unit
        for i in range(4):
            for j in range(4):
                gram[i, j] += weights[k] * design[i] * design[j]
            for j in range(3):
                rhs[i, j] += weights[k] * design[i] * (targets[k, j] - carried[j]) / unit
    ridge = affine_ridge * weights.sum()
    for i in range(3):
        gram[i, i] += ridge
        rhs[i, i] += ridge
    # gram is positive definite (the ridge on M, the total weight on b): Cholesky, in place.
    for j in range(4):
        for k in range(j):
            gram[j, j] -= gram[j, k] * gram[j, k]
        gram[j, j] = np.sqrt(gram[j, j])
        for i in range(j + 1, 4):
            for k in range(j):
                gram[i, j] -= gram[i, k] * gram[j, k]
            gram[i, j] /= gram[j, j]
    for c in range(3):
        for i in range(4):  # forward: L y = rhs
            for k in range(i):
                rhs[i, c] -= gram[i, k] * rhs[k, c]
            rhs[i, c] /= gram[i, i]
        for i in range(3, -1, -1):  # backward: L^T x = y
            for k in range(i + 1, 4):
                rhs[i, c] -= gram[k, i] * rhs[k, c]
            rhs[i, c] /= gram[i, i]
        out[c] = carried[c] + rhs[3, c] * unit


@njit(cache=True, nogil=True)
def two_hop_scores(ring_n_indptr, ring_n_indices, ring_m_indptr, ring_m_indices, mapping, n_rows, first, last):
    """The 2-hop scores W2_N P W2_M of columns first..last-1 in compressed columns, each column's
    entries by score descending (as `by_level_in_columns` orders them), from the patterns of both
    0/1 2-rings in compressed columns and the map P (mapping[c]: the image of source vertex c, -1
    for none): entry (r, j) counts the vertices of source j's 2-ring whose image has r in its 2-ring."""
    n_cols = last - first
    bound = 0  # entries at most: one per (2-ring vertex, its image's 2-ring vertex)
    widest = 0
    for col in range(first, last):
        widest = max(widest, ring_m_indptr[col + 1] - ring_m_indptr[col])
        for edge in range(ring_m_indptr[col], ring_m_indptr[col + 1]):
            image = mapping[ring_m_indices[edge]]
            if image >= 0:
                bound += ring_n_indptr[image + 1] - ring_n_indptr[image]
    total = np.zeros(n_rows, dtype=np.int32)  # a score is at most the column's 2-ring size
    touched = np.empty(n_rows, dtype=np.int64)
    indptr = np.zeros(n_cols + 1, dtype=np.int64)
    indices = np.empty(bound, dtype=np.int32)
    data = np.empty(bound, dtype=np.int32)
    slots = np.zeros(widest + 2, dtype=np.int64)
    nnz = 0
    for col in range(n_cols):
        count = 0
        for edge in range(ring_m_indptr[first + col], ring_m_indptr[first + col + 1]):
            image = mapping[ring_m_indices[edge]]
            if image < 0:
                continue
            for entry in range(ring_n_indptr[image], ring_n_indptr[image + 1]):
                row = ring_n_indices[entry]
                if total[row] == 0:
                    touched[count] = row
                    count += 1
                total[row] += 1
        _place_by_level(touched[:count], total[touched[:count]], nnz, slots, indices, data)
        for at in range(count):
            total[touched[at]] = 0
        nnz += count
        indptr[col + 1] = nnz
    return indptr, indices[:nnz], data[:nnz]


@njit(cache=True, nogil=True)
def _place_by_level(items, levels, start, slots, items_out, levels_out):
    """Write `items` with their `levels` (non-negative integers below len(slots) - 1) to
    items_out / levels_out from `start` on, by level descending, in their order within a
    level (a counting sort; `slots` is zeros, and is left so)."""
    top = -1
    for level in levels:
        slots[level] += 1
        top = max(top, level)
    slot = start  # each level's first slot, from the top one down
    for level in range(top, -1, -1):
        slot, slots[level] = slot + slots[level], slot
    for at in range(len(items)):
        items_out[slots[levels[at]]] = items[at]
        levels_out[slots[levels[at]]] = levels[at]
        slots[levels[at]] += 1
    slots[:top + 1] = 0


@njit(cache=True, nogil=True)
def by_level_in_columns(indptr, rows, levels):
    """The entries of compressed columns (`rows`, non-negative integer `levels`) with each
    column's entries by level descending, in their given order within a level."""
    rows_out = np.empty_like(rows)
    levels_out = np.empty_like(levels)
    slots = np.zeros(levels.max() + 2 if len(levels) else 1, dtype=np.int64)
    for col in range(len(indptr) - 1):
        start, end = indptr[col], indptr[col + 1]
        _place_by_level(rows[start:end], levels[start:end], start, slots, rows_out, levels_out)
    return rows_out, levels_out


@njit(cache=True, nogil=True)
def open_entries_at(level, indptr, rows, levels, passed, next_level, row_of_col, col_of_row):
    """The entries at `level` (positions in `rows`) whose column and row are both still free
    (-1 in row_of_col, col_of_row), column by column, each column's entries by level
    descending (`by_level_in_columns`); `passed[col]` is where a column's entries below the
    levels done start, `next_level[col]` their level (-1: none left), both advanced past this
    level. Only the free columns with entries at this level are read."""
    found = np.empty(0, dtype=np.int64)
    count = 0
    for col in range(len(indptr) - 1):
        if next_level[col] != level or row_of_col[col] >= 0:
            continue
        at, end = passed[col], indptr[col + 1]
        while at < end and levels[at] == level:
            if col_of_row[rows[at]] < 0:
                if count == len(found):
                    found = _grown(found, max(64, 2 * count), count)
                found[count] = at
                count += 1
            at += 1
        passed[col] = at
        next_level[col] = levels[at] if at < end else -1
    return found[:count]


@njit(cache=True, nogil=True)
def _grown(array, size, used):
    grown = np.empty(size, dtype=array.dtype)
    grown[:used] = array[:used]
    return grown


@njit(cache=True, nogil=True)
def _facing(face, faces, mapping, target, normals):
    """The image of source face `face`: its normal (b - a) x (c - a) dotted with the sum of the
    target's normals at its corners; nan where a corner is unmapped (rigid.RigidFrame)."""
    a, b, c = mapping[faces[face, 0]], mapping[faces[face, 1]], mapping[faces[face, 2]]
    if a < 0 or b < 0 or c < 0:
        return np.nan
    ux, uy, uz = target[b, 0] - target[a, 0], target[b, 1] - target[a, 1], target[b, 2] - target[a, 2]
    vx, vy, vz = target[c, 0] - target[a, 0], target[c, 1] - target[a, 1], target[c, 2] - target[a, 2]
    return ((uy * vz - uz * vy) * (normals[a, 0] + normals[b, 0] + normals[c, 0])
            + (uz * vx - ux * vz) * (normals[a, 1] + normals[b, 1] + normals[c, 1])
            + (ux * vy - uy * vx) * (normals[a, 2] + normals[b, 2] + normals[c, 2]))


@njit(cache=True, nogil=True)
def faces_facing(faces, mapping, target, normals):
    """`_facing` of every source face."""
    facing = np.empty(len(faces))
    for face in range(len(faces)):
        facing[face] = _facing(face, faces, mapping, target, normals)
    return facing


@njit(cache=True, nogil=True)
def folded_vertices(vertex_faces_indptr, vertex_faces, faces, mapping, target, normals, winding, vertices):
    """Per vertex of `vertices`: one of its faces (`vertex_faces` in compressed rows) faces
    against `winding` or is degenerate (winding * facing <= 0; a face with an unmapped corner
    folds nothing)."""
    folded = np.zeros(len(vertices), dtype=np.bool_)
    for at in range(len(vertices)):
        vertex = vertices[at]
        for slot in range(vertex_faces_indptr[vertex], vertex_faces_indptr[vertex + 1]):
            if winding * _facing(vertex_faces[slot], faces, mapping, target, normals) <= 0:
                folded[at] = True
                break
    return folded


@njit(cache=True, nogil=True)
def entries_at_least(block, thresholds):
    """(rows, columns, values) of the entries of `block` at least their row's threshold, row by
    row, columns ascending (np.nonzero's order)."""
    n_rows, n_cols = block.shape
    count = 0
    for row in range(n_rows):
        for col in range(n_cols):
            if block[row, col] >= thresholds[row]:
                count += 1
    rows = np.empty(count, dtype=np.int64)
    cols = np.empty(count, dtype=np.int64)
    values = np.empty(count, dtype=block.dtype)
    at = 0
    for row in range(n_rows):
        for col in range(n_cols):
            if block[row, col] >= thresholds[row]:
                rows[at], cols[at], values[at] = row, col, block[row, col]
                at += 1
    return rows, cols, values


@njit(cache=True, nogil=True)
def pair_dots(left, right_t, rows, cols):
    """left[rows[i]] . right_t[cols[i]] for integer-valued factors whose every partial sum is
    exact (matching.exact_factors): four running sums, which give the bits of any other order."""
    values = np.empty(len(rows))
    width = left.shape[1]
    for at in range(len(rows)):
        a, b = left[rows[at]], right_t[cols[at]]
        s0 = s1 = s2 = s3 = 0.0
        j = 0
        while j + 4 <= width:
            s0 += a[j] * b[j]
            s1 += a[j + 1] * b[j + 1]
            s2 += a[j + 2] * b[j + 2]
            s3 += a[j + 3] * b[j + 3]
            j += 4
        while j < width:
            s0 += a[j] * b[j]
            j += 1
        values[at] = (s0 + s1) + (s2 + s3)
    return values


@njit(cache=True, nogil=True)
def third_vertices(first, ends, third, starts, wanted_ends):
    """Per half-edge (starts[i], wanted_ends[i]): the third vertex of its face, from each start
    vertex's half-edges in compressed rows (first, ends, third); -1 where there is none."""
    out = np.full(len(starts), -1, dtype=np.int64)
    for at in range(len(starts)):
        start = starts[at]
        if start < 0 or start >= len(first) - 1:
            continue
        for edge in range(first[start], first[start + 1]):
            if ends[edge] == wanted_ends[at]:
                out[at] = third[edge]
                break
    return out


@njit(cache=True, nogil=True)
def shot_frame_terms(points, centres, starts, neighbours, distances, support):
    """The terms of each centre vertex's SHOT frame, one column per neighbour pair (the pairs of
    centre k at starts[k]:starts[k + 1]): (R - d_j) q_j q_j^T as (xx, yy, zz, xy, yz, xz), then
    (R - d_j) q_j, in a (9, pairs) array, to be summed per centre by np.add.reduceat: a frame's sign
    rule is discontinuous, and a sum in another order turned ~0.3% of TOSCA cat0's frames."""
    terms = np.empty((9, len(neighbours)))
    for at in range(len(centres)):
        centre = centres[at]
        for slot in range(starts[at], starts[at + 1]):
            j = neighbours[slot]
            weight = support - distances[slot]
            qx = points[j, 0] - points[centre, 0]
            qy = points[j, 1] - points[centre, 1]
            qz = points[j, 2] - points[centre, 2]
            wx, wy, wz = qx * weight, qy * weight, qz * weight
            terms[0, slot], terms[1, slot], terms[2, slot] = wx * qx, wy * qy, wz * qz
            terms[3, slot], terms[4, slot], terms[5, slot] = wx * qy, wy * qz, wx * qz
            terms[6, slot], terms[7, slot], terms[8, slot] = wx, wy, wz
    return terms


@njit(cache=True, nogil=True)
def _dot_from_zero(ax, ay, az, bx, by, bz):
    """a . b as np.einsum sums it, from +0.0 in index order: on symmetric meshes the sign of a zero
    coordinate decides an azimuth of +-pi, so it must not depend on the order."""
    return ((0.0 + ax * bx) + ay * by) + az * bz


@njit(cache=True, nogil=True)
def _shot_axis_turns(points, centre, neighbours, first, last, axis, centroid):
    """Whether `axis` turns to point to the side holding most neighbours (q . axis >= 0 counts as
    positive; a tie: towards the weighted centroid)."""
    balance = 0
    for slot in range(first, last):
        j = neighbours[slot]
        along = _dot_from_zero(points[j, 0] - points[centre, 0], points[j, 1] - points[centre, 1],
                               points[j, 2] - points[centre, 2], axis[0], axis[1], axis[2])
        balance += 1 if along >= 0 else -1
    return balance < 0 or (balance == 0 and _dot_from_zero(centroid[0], centroid[1], centroid[2],
                                                            axis[0], axis[1], axis[2]) < 0)


@njit(cache=True, nogil=True)
def shot_histograms(points, normals, centres, starts, neighbours, distances, x_axes, z_axes, centroids,
                    support, n_bins, min_neighbors, azimuth_step, out):
    """Write the L2-normalised SHOT histogram of each centre vertex into out[centre] (shot.py's
    conventions: each axis turned by `_shot_axis_turns`, quadrilinear interpolation over cosine,
    azimuth, elevation and shell); a centre with fewer than `min_neighbors` neighbours keeps its
    zero row. A coordinate along a turned axis is the negated one along the axis as given."""
    stride = n_bins + 1
    x_axis, y_axis, z_axis = np.empty(3), np.empty(3), np.empty(3)
    for at in range(len(centres)):
        first, last = starts[at], starts[at + 1]
        if last - first < min_neighbors:
            continue
        centre = centres[at]
        x_turns = _shot_axis_turns(points, centre, neighbours, first, last, x_axes[at], centroids[at])
        z_turns = _shot_axis_turns(points, centre, neighbours, first, last, z_axes[at], centroids[at])
        for i in range(3):
            x_axis[i] = -x_axes[at, i] if x_turns else x_axes[at, i]
            z_axis[i] = -z_axes[at, i] if z_turns else z_axes[at, i]
        y_axis[0] = z_axis[1] * x_axis[2] - z_axis[2] * x_axis[1]
        y_axis[1] = z_axis[2] * x_axis[0] - z_axis[0] * x_axis[2]
        y_axis[2] = z_axis[0] * x_axis[1] - z_axis[1] * x_axis[0]
        row = out[centre]
        for slot in range(first, last):
            j = neighbours[slot]
            distance = distances[slot]
            qx = points[j, 0] - points[centre, 0]
            qy = points[j, 1] - points[centre, 1]
            qz = points[j, 2] - points[centre, 2]
            lx = _dot_from_zero(qx, qy, qz, x_axes[at, 0], x_axes[at, 1], x_axes[at, 2])
            lz = _dot_from_zero(qx, qy, qz, z_axes[at, 0], z_axes[at, 1], z_axes[at, 2])
            lx, lz = -lx if x_turns else lx, -lz if z_turns else lz
            ly = _dot_from_zero(qx, qy, qz, y_axis[0], y_axis[1], y_axis[2])
            cosine = _dot_from_zero(normals[j, 0], normals[j, 1], normals[j, 2], z_axis[0], z_axis[1], z_axis[2])
            cosine = min(max(cosine, -1.0), 1.0)
            # Offsets from the bin centres, in bin widths; each in [-0.5, 0.5].
            outer = 1 if distance > 0.5 * support else 0
            r_shell = 2.0 * distance / support - 0.5 - outer
            upper = 1 if lz > 0 else 0
            r_elevation = np.arctan2(lz, np.sqrt(lx * lx + ly * ly)) / (0.5 * np.pi) + 0.5 - upper
            azimuth = (np.arctan2(ly, lx) + np.pi) / (0.25 * np.pi)
            sector = min(int(azimuth), 7)  # azimuth = pi belongs to the last sector
            r_azimuth = azimuth - 0.5 - sector
            level = (1.0 + cosine) * (0.5 * n_bins)
            step = int(level + 0.5)
            r_cosine = level - step
            own = (4 * sector + 2 * outer + upper) * stride + step
            # Each shell hands over towards the other one, and each elevation towards the other
            # one; a pair beyond the outermost centre hands over nothing.
            to_shell = -r_shell if outer else r_shell
            to_elevation = -r_elevation if upper else r_elevation
            row[own] += 4.0 - abs(r_cosine) - abs(r_shell) - abs(r_elevation) - abs(r_azimuth)
            if r_cosine != 0:
                row[own + (1 if r_cosine > 0 else -1)] += abs(r_cosine)
            if to_shell > 0:
                row[own + (-2 * stride if outer else 2 * stride)] += to_shell
            if to_elevation > 0:
                row[own + (-stride if upper else stride)] += to_elevation
            row[own + azimuth_step[2 * sector + (1 if r_azimuth > 0 else 0)] * stride] += abs(r_azimuth)
        norm = np.sqrt(np.sum(row * row))
        for k in range(len(row)):
            row[k] /= norm
