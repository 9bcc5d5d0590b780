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
Both run per source in compiled code (kernels.py), sources in batches side by side.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Callable

import numpy as np
import scipy.sparse as sp

from .errors import Cancelled, ParameterError
from .mesh import Mesh
from .workers import ordered_map

BATCH_SOURCES = 1024  # sources per batch: a cancel is seen between batches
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


def local_geodesics(mesh: Mesh, size: int, *, cancel: Callable[[], bool] | None = None) -> LocalGeodesics:
    """The `size` nearest geodesic neighbours of every vertex (the vertex itself included).

    Per source: Dijkstra on the edge graph settles its RANK_MARGIN * size nearest vertices (and
    any as near as the last of them), taken in order of distance, ties by vertex index; the
    wavefront pass refines their distances in that order, and the ball is their first `size`
    by refined distance, ties by vertex index. -1 / inf pad the balls of components with fewer
    vertices.
    """
    if size < 2:
        raise ParameterError(f"a geodesic ball needs at least 2 vertices, got {size}")
    from .kernels import nearest_geodesics  # numba: loaded only where it runs

    n = mesh.n_vertices
    size = min(size, n)
    graph = edge_graph(mesh)
    corners = _Corners(mesh)
    ranks = min(n, int(np.ceil(RANK_MARGIN * size)))
    indices = np.full((n, size), -1, dtype=np.int64)
    distances = np.full((n, size), np.inf)
    tables = (graph.indptr.astype(np.int64), graph.indices.astype(np.int64), graph.data, corners.a, corners.b,
              corners.length_a, corners.length_b, corners.base, corners.x, corners.y, corners.half_inverse_base)

    def fill(start: int) -> None:  # the rows of its own sources only: batches run side by side
        nearest_geodesics(*tables, np.arange(start, min(n, start + BATCH_SOURCES), dtype=np.int64), ranks, size,
                          indices, distances)

    for _ in ordered_map(fill, range(0, n, BATCH_SOURCES), cancel):
        pass
    return LocalGeodesics(indices, distances)


def batch_workspace_bytes(n_vertices: int) -> float:
    """Memory one batch of `local_geodesics` holds at its peak (WORKERS batches run at once):
    its per-vertex scratch (distances, flags, order: ~49 bytes per vertex) and its heap, two
    words per directed edge (~6 per vertex on a triangle mesh)."""
    return 49 * n_vertices + 16 * 6 * n_vertices
