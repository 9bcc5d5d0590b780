"""Face propagation: a map re-derived from its largest face-keeping region, for meshes of one triangulation.

Shapes that share their triangulation (FAUST's registrations, TOSCA's classes) have a map
that carries every face onto a target face of the same orientation. The 2-hop step and the
rigid re-placement can leave a patch slid by one vertex: on a regular triangulation its inner
faces still land on faces, only its border does not, and neither test sees it. Beside a
region of faces that land on faces, a source face with two placed vertices has its third one
determined: the third vertex of the target face on the image of that half-edge. Wave after
wave from the largest such region this re-derives the map through the slid patches.

It is only done when most faces already land on faces: on SCAPE, whose poses share vertices
but not the triangulation, even the true map carries 66-68% of them, and a face propagated
across a differing edge would place its vertex wrong.
Nothing here reads vertex indices as such: the region, the waves and their conflicts are
sets, and the vertices left over go to the free target nearest to their former image.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .matching import fill_nearest_free


class HalfEdges:
    """The third vertex of the face on each directed edge of a mesh (-1: none, or several:
    a non-manifold edge or faces of opposite orientations, where nothing is determined)."""

    def __init__(self, faces: np.ndarray, n_vertices: int):
        keys = (faces.astype(np.int64) * n_vertices + faces[:, [1, 2, 0]]).ravel()
        order = np.argsort(keys, kind="stable")
        keys, self.third = keys[order], faces[:, [2, 0, 1]].ravel()[order].astype(np.int64)
        repeated = np.flatnonzero(keys[1:] == keys[:-1])
        self.third[np.concatenate([repeated, repeated + 1])] = -1
        # Each vertex's half-edges (sorted by their end) in compressed rows: a lookup reads one short row.
        self.ends = keys % max(1, n_vertices)
        self.first = np.searchsorted(keys, np.arange(n_vertices + 1, dtype=np.int64) * n_vertices)

    def third_vertex(self, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
        from .kernels import third_vertices  # numba: loaded only where it runs

        return third_vertices(self.first, self.ends, self.third, np.ascontiguousarray(starts, dtype=np.int64),
                              np.ascontiguousarray(ends, dtype=np.int64))


def kept_faces(faces_m: np.ndarray, half_edges_n: HalfEdges, mapping: np.ndarray) -> np.ndarray:
    """Per source face: the map carries it onto a target face of the same orientation."""
    images = mapping[faces_m]
    return half_edges_n.third_vertex(images[:, 0], images[:, 1]) == images[:, 2]


def propagate_faces(faces_m: np.ndarray, half_edges_n: HalfEdges, mapping: np.ndarray, positions_n: np.ndarray,
                    min_kept: float) -> np.ndarray:
    """The map re-derived by face propagation from its largest region of kept faces, when
    at least `min_kept` of the source faces are kept, and the propagation keeps more;
    otherwise `mapping` itself. `mapping` is injective M -> N (the internal direction)."""
    kept = kept_faces(faces_m, half_edges_n, mapping)
    if not len(kept) or kept.mean() < min_kept:
        return mapping
    placed = np.zeros(len(mapping), dtype=bool)
    placed[faces_m[_largest_region(faces_m, kept, len(mapping))].ravel()] = True
    image = np.where(placed, mapping, -1)
    taken = np.zeros(len(positions_n), dtype=bool)
    taken[image[placed]] = True
    # Each face in its three rotations: (a, b) a half-edge, c the vertex it determines.
    corners = np.concatenate([faces_m, faces_m[:, [1, 2, 0]], faces_m[:, [2, 0, 1]]])
    while True:
        a, b, c = corners.T
        ready = placed[a] & placed[b] & ~placed[c]
        if not ready.any():
            break
        vertex = c[ready]
        proposed = half_edges_n.third_vertex(image[a[ready]], image[b[ready]])
        # A vertex is placed when every face that determines it agrees, on a target vertex
        # that is free and that no other vertex of this wave wants.
        order = np.lexsort((proposed, vertex))
        vertex, proposed = vertex[order], proposed[order]
        starts = np.flatnonzero(np.r_[True, vertex[1:] != vertex[:-1]])
        lowest, highest = proposed[starts], np.maximum.reduceat(proposed, starts)
        candidates, wanted = vertex[starts], lowest
        agreed = (lowest == highest) & (lowest >= 0)
        agreed[agreed] = ~taken[wanted[agreed]]
        targets, counts = np.unique(wanted[agreed], return_counts=True)
        agreed[agreed] = np.isin(wanted[agreed], targets[counts == 1])
        if not agreed.any():
            break
        placed[candidates[agreed]] = True
        image[candidates[agreed]] = wanted[agreed]
        taken[wanted[agreed]] = True
    # The rest keep their image where it is free, else take the free target nearest to it.
    rest = np.flatnonzero(~placed)
    keeps = ~taken[mapping[rest]]
    image[rest[keeps]] = mapping[rest[keeps]]
    col_of_row = np.full(len(positions_n), -1, dtype=np.int64)
    col_of_row[image[image >= 0]] = np.flatnonzero(image >= 0)
    fill_nearest_free(image, col_of_row, positions_n[mapping], positions_n)
    return image if kept_faces(faces_m, half_edges_n, image).sum() > kept.sum() else mapping


def _largest_region(faces: np.ndarray, kept: np.ndarray, n_vertices: int) -> np.ndarray:
    """Mask of the kept faces in the largest set connected through shared edges."""
    edges = np.sort(np.stack([faces, faces[:, [1, 2, 0]]], axis=-1), axis=-1).reshape(-1, 2)
    face_of_edge = np.repeat(np.arange(len(faces)), 3)
    keys = edges[:, 0].astype(np.int64) * n_vertices + edges[:, 1]
    order = np.argsort(keys, kind="stable")
    keys, face_of_edge = keys[order], face_of_edge[order]
    shared = np.flatnonzero(keys[1:] == keys[:-1])
    first, second = face_of_edge[shared], face_of_edge[shared + 1]
    both = kept[first] & kept[second]
    graph = sp.coo_matrix((np.ones(both.sum()), (first[both], second[both])), shape=(len(faces),) * 2)
    _, label = connected_components(graph, directed=False)
    sizes = np.bincount(label[kept], minlength=label.max() + 1)
    return kept & (label == np.argmax(sizes))
