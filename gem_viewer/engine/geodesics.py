"""Local geodesic distances: the nearest geodesic neighbours of every vertex.

The LMD needs, around every vertex, its ~30 (source) or ~120 (target) nearest
vertices with their geodesic distances. Edge-graph Dijkstra overestimates them
(up to 15% on regular triangulations), so Dijkstra only orders the vertices and
bounds the search; the distances come from a wavefront pass that, vertex by vertex
in that order, unfolds each incident triangle whose other two corners are already
known and places the virtual point source that has exactly those two distances
(the update of exact window-propagation methods restricted to one window per
triangle; a straight line on a planar patch comes out exact, where fast marching's
plane-wave update does not). Edge updates cover the triangles the ray misses.
The pass runs for a batch of sources at once, so every numpy call does the same
step for many sources.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Callable

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra, reverse_cuthill_mckee

from .errors import Cancelled, ParameterError
from .mesh import Mesh
from .workers import ordered_map

BATCH_SOURCES = 1024  # sources per wavefront batch: as fast as 2048 on SCAPE, and a cancel waits half as long
RANK_MARGIN = 1.45  # Dijkstra-ordered vertices refined per ball vertex (2.5 gives the same balls on SCAPE)


@dataclass(frozen=True, eq=False)
class LocalGeodesics:
    """Per vertex, its `size` geodesically nearest vertices (itself first), ascending.

    indices: (n, size) int64, -1 where a component has fewer vertices;
    distances: (n, size) float64, inf there.
    """

    indices: np.ndarray
    distances: np.ndarray

    @property
    def size(self) -> int:
        return self.indices.shape[1]

    @cached_property
    def radius(self) -> np.ndarray:
        """The largest known distance around each vertex (its ball's radius); the LMD reads it every iteration."""
        finite = np.where(np.isfinite(self.distances), self.distances, -np.inf)
        return finite.max(axis=1)

    def lookup(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """d(rows[i], cols[i]) where cols[i] is in the ball of rows[i], else nan."""
        # scipy's pairwise CSR lookup (a binary search per row) holds 1 + the position of
        # each distance, so that a missing pair reads as 0.
        position = np.asarray(self._positions[np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64)])
        position = position.ravel().astype(np.int64) - 1
        return np.where(position >= 0, self.distances.ravel()[np.maximum(position, 0)], np.nan)

    @cached_property
    def _positions(self) -> sp.csr_matrix:
        n = len(self.indices)
        valid = (self.indices >= 0).ravel()
        rows = np.repeat(np.arange(n), self.size)[valid]
        positions = np.arange(self.indices.size, dtype=np.float64)[valid] + 1
        matrix = sp.csr_matrix((positions, (rows, self.indices.ravel()[valid])), shape=(n, n))
        matrix.sort_indices()
        return matrix


def edge_graph(mesh: Mesh) -> sp.csr_matrix:
    """Symmetric sparse matrix of edge lengths."""
    edges = mesh.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    lengths = np.linalg.norm(mesh.vertices[edges[:, 0]] - mesh.vertices[edges[:, 1]], axis=1)
    return shortest_edge_graph(edges[:, 0], edges[:, 1], lengths, mesh.n_vertices)


def shortest_edge_graph(rows: np.ndarray, cols: np.ndarray, weights: np.ndarray, n: int) -> sp.csr_matrix:
    """Symmetric sparse graph keeping the shortest of repeated edges (a sparse sum would add them)."""
    rows, cols = np.concatenate([rows, cols]), np.concatenate([cols, rows])
    weights = np.maximum(np.concatenate([weights, weights]), np.finfo(float).tiny)  # zero-length edges would vanish
    order = np.lexsort((weights, cols, rows))
    rows, cols, weights = rows[order], cols[order], weights[order]
    first = np.r_[True, (rows[1:] != rows[:-1]) | (cols[1:] != cols[:-1])]
    keep = first & (rows != cols)
    return sp.csr_matrix((weights[keep], (rows[keep], cols[keep])), shape=(n, n))


class _Corners:
    """Each vertex's incident triangles, unfolded once: the two other corners a, b and
    the vertex's position (x, y) in the plane where a = (0, 0) and b = (|ab|, 0)."""

    def __init__(self, mesh: Mesh):
        f = mesh.faces
        v = mesh.vertices
        apex = f.ravel()
        other_a = f[:, [1, 2, 0]].ravel()
        other_b = f[:, [2, 0, 1]].ravel()
        order = np.argsort(apex, kind="stable")
        apex, other_a, other_b = apex[order], other_a[order], other_b[order]
        counts = np.bincount(apex, minlength=mesh.n_vertices)
        width = max(1, int(counts.max()))
        slot = np.arange(len(apex)) - np.repeat(np.cumsum(counts) - counts, counts)
        shape = (mesh.n_vertices, width)
        self.a = np.full(shape, -1, dtype=np.int64)
        self.b = np.full(shape, -1, dtype=np.int64)
        self.a[apex, slot] = other_a
        self.b[apex, slot] = other_b
        length_a = np.linalg.norm(v[apex] - v[other_a], axis=1)
        length_b = np.linalg.norm(v[apex] - v[other_b], axis=1)
        base = np.linalg.norm(v[other_b] - v[other_a], axis=1)
        x = np.divide(length_a**2 - length_b**2 + base**2, 2 * base, out=np.zeros_like(base), where=base > 0)
        y = np.sqrt(np.maximum(length_a**2 - x**2, 0.0))
        self.length_a = np.full(shape, np.inf)
        self.length_b = np.full(shape, np.inf)
        self.base = np.zeros(shape)
        self.x = np.zeros(shape)
        self.y = np.zeros(shape)
        for name, values in (("length_a", length_a), ("length_b", length_b), ("base", base), ("x", x), ("y", y)):
            getattr(self, name)[apex, slot] = values
        self.half_inverse_base = np.divide(0.5, self.base, out=np.zeros(shape), where=self.base > 0)

    def restricted(self, region: np.ndarray, to_local: np.ndarray) -> "_Corners":
        """The same tables for the vertices of `region`, corners renumbered locally.

        A missing corner (padding, or outside the region) points at the vertex itself,
        whose distance is still unknown when the vertex is being computed: it reads inf.
        """
        local = object.__new__(_Corners)
        for name in ("length_a", "length_b", "base", "x", "y", "half_inverse_base"):
            setattr(local, name, getattr(self, name)[region])
        itself = np.arange(len(region))[:, None]
        for name in ("a", "b"):
            ids = getattr(self, name)[region]
            renumbered = np.where(ids >= 0, to_local[np.maximum(ids, 0)], -1)
            setattr(local, name, np.where(renumbered >= 0, renumbered, itself))
        return local


def local_geodesics(mesh: Mesh, size: int, *, cancel: Callable[[], bool] | None = None) -> LocalGeodesics:
    """The `size` nearest geodesic neighbours of every vertex (the vertex itself included).

    Sources are taken in batches of neighbouring vertices (reverse Cuthill-McKee order),
    so that a batch's balls fit a small subgraph and its distance table stays small.
    """
    if size < 2:
        raise ParameterError(f"a geodesic ball needs at least 2 vertices, got {size}")
    n = mesh.n_vertices
    size = min(size, n)
    graph = edge_graph(mesh)
    corners = _Corners(mesh)
    ranks = min(n, int(np.ceil(RANK_MARGIN * size)))
    mean_edge = float(graph.data.mean()) if graph.nnz else 1.0
    # On a regular mesh `ranks` vertices fill a disc of radius ~0.53 h sqrt(ranks);
    # Dijkstra needs some 15% more and meshes are not regular: start generously,
    # double for the sources that fall short.
    limit = 0.6 * mean_edge * np.sqrt(ranks) + mean_edge
    component_size = _component_sizes(graph)
    sequence = reverse_cuthill_mckee(graph, symmetric_mode=True).astype(np.int64)
    indices = np.full((n, size), -1, dtype=np.int64)
    distances = np.full((n, size), np.inf)
    batch = max(1, min(n, BATCH_SOURCES))

    def fill(start: int) -> None:  # the rows of its own sources only: batches run side by side
        pending = sequence[start:start + batch]
        batch_limit = limit
        while len(pending):
            order, refined, counts = _batch(graph, corners, pending, ranks, batch_limit)
            short = (counts < ranks) & (counts < component_size[pending])
            done = pending[~short]
            take = min(size, ranks)
            rows = np.flatnonzero(~short)
            indices[done, :take] = order[rows, :take]
            distances[done, :take] = np.where(order[rows, :take] >= 0, refined[rows, :take], np.inf)
            pending = pending[short]
            batch_limit *= 2.0

    for _ in ordered_map(fill, range(0, n, batch), cancel):
        pass
    return LocalGeodesics(indices, distances)


def batch_workspace_bytes(n_vertices: int, size: int) -> float:
    """Memory one batch of `local_geodesics` holds at its peak (WORKERS batches run at once):
    the dense distance table of its sources over the region they reach; the finite entries'
    indices, padded rows and their sort, ~48 bytes per vertex each source reaches; and some
    eight (sources, ranks) arrays of the ordering and the wavefront. The region and reach are
    fitted to the creature, FAUST and SCAPE at balls of 30 to 1000 (the region: ~2.7 batches
    of vertices at 30, ~3.7 at 120, n at 1000 on FAUST)."""
    batch = min(n_vertices, BATCH_SOURCES)
    ranks = min(n_vertices, int(np.ceil(RANK_MARGIN * min(size, n_vertices))))
    region = min(n_vertices, batch + 8.4 * np.sqrt(batch * ranks))
    reach = min(region, 1.5 * ranks)
    return batch * (8 * region + 48 * reach + 64 * ranks)


def _component_sizes(graph: sp.csr_matrix) -> np.ndarray:
    _, labels = connected_components(graph, directed=False)
    return np.bincount(labels)[labels]


def _batch(graph: sp.csr_matrix, corners: "_Corners", sources: np.ndarray, ranks: int, limit: float):
    """Ordered balls of a batch of sources, computed on the subgraph they reach."""
    n = graph.shape[0]
    reach = dijkstra(graph, directed=False, indices=sources, limit=limit, min_only=True)
    region = np.flatnonzero(np.isfinite(reach))
    to_local = np.full(n, -1, dtype=np.int64)
    to_local[region] = np.arange(len(region))
    table = dijkstra(graph[region][:, region], directed=False, indices=to_local[sources], limit=limit)
    rows, cols = np.nonzero(np.isfinite(table))
    reached = np.bincount(rows, minlength=len(sources))
    counts = np.minimum(reached, ranks)
    # Per source, its reached vertices in Dijkstra order; ties by vertex index
    # (nonzero lists columns ascending and the sort is stable).
    width = int(reached.max())
    position = np.arange(len(rows)) - np.repeat(np.cumsum(reached) - reached, reached)
    padded = np.full((len(sources), width), np.inf)
    padded[rows, position] = table[rows, cols]
    local_cols = np.full((len(sources), width), -1, dtype=np.int64)
    local_cols[rows, position] = cols
    sort = np.argsort(padded, axis=1, kind="stable")[:, :ranks]
    order_local = np.take_along_axis(local_cols, sort, axis=1)
    order_dist = np.take_along_axis(padded, sort, axis=1)
    if order_local.shape[1] < ranks:
        grow = ranks - order_local.shape[1]
        order_local = np.pad(order_local, ((0, 0), (0, grow)), constant_values=-1)
        order_dist = np.pad(order_dist, ((0, 0), (0, grow)), constant_values=np.inf)
    # The distance table becomes the wavefront's "known distances" store: all unknown.
    table[rows, cols] = np.inf
    refined = _wavefront(corners.restricted(region, to_local), table, order_local, order_dist, counts)
    # The ball is ordered by the refined distances (ties by vertex index).
    order_global = np.where(order_local >= 0, region[np.maximum(order_local, 0)], -1)
    valid = np.arange(ranks) < counts[:, None]
    keyed = np.where(valid, refined, np.inf)
    resort = np.lexsort((np.where(valid, order_global, np.iinfo(np.int64).max), keyed), axis=1)
    return (np.take_along_axis(np.where(valid, order_global, -1), resort, axis=1),
            np.take_along_axis(keyed, resort, axis=1), counts)


def _wavefront(corners: "_Corners", known: np.ndarray, order: np.ndarray, order_dist: np.ndarray,
               counts: np.ndarray) -> np.ndarray:
    """Distances of the ordered vertices, each from its already-known neighbours.

    `known` is an all-inf (sources, region) table that the pass fills in.
    """
    n_rows, ranks = order.shape
    width = known.shape[1]
    flat = known.reshape(-1)
    row_base = np.arange(n_rows, dtype=np.int64) * width
    refined = np.full((n_rows, ranks), np.inf)
    flat[row_base + order[:, 0]] = 0.0
    refined[:, 0] = 0.0
    for rank in range(1, ranks):
        rows = np.flatnonzero(counts > rank)
        if len(rows) == 0:
            break
        vertex = order[rows, rank]
        base_index = row_base[rows][:, None]
        da = flat[base_index + corners.a[vertex]]
        db = flat[base_index + corners.b[vertex]]
        best = np.minimum(da + corners.length_a[vertex], db + corners.length_b[vertex]).min(axis=1)
        # Only triangles with both other corners known can be unfolded.
        row, slot = np.nonzero(np.isfinite(da) & np.isfinite(db))
        if len(row):
            through = _unfold(da[row, slot], db[row, slot], corners, vertex[row], slot)
            np.minimum.at(best, row, through)
        value = np.where(np.isfinite(best), best, order_dist[rows, rank])
        flat[row_base[rows] + vertex] = value
        refined[rows, rank] = value
    return refined


def _unfold(da, db, corners: "_Corners", vertex, slot):
    """Distance through each triangle from the virtual source at distances da, db from a, b."""
    base = corners.base[vertex, slot]
    x = corners.x[vertex, slot]
    y = corners.y[vertex, slot]
    with np.errstate(invalid="ignore", divide="ignore"):
        px = (da * da - db * db + base * base) * corners.half_inverse_base[vertex, slot]
        h2 = da * da - px * px
        ok = (y > 0) & (h2 >= -1e-12 * da * da)
        h = np.sqrt(np.maximum(h2, 0.0))
        # The straight ray from the source (px, -h) to the vertex (x, y) must cross the edge ab.
        cross = px + (x - px) * h / (y + h)
        ok &= (cross >= 0) & (cross <= base)
        distance = np.sqrt((x - px) ** 2 + (y + h) ** 2)
    return np.where(ok, distance, np.inf)
