"""Refinement of a map between shapes meshed apart, where most vertices have no exact counterpart.

Not in the paper. The 2-hop step and the rigid landmark test find exact pairs where both
shapes sample the same points (SCAPE, FAUST, TOSCA); on shapes remeshed on their own (a
user's scans, remeshed FAUST/TOSCA) a vertex's true image lies between target vertices, few
pairs pass the test and the rest of the map is coarse. There the map is refined in two steps,
the landmarks (the pairs the rigid test accepted) held fixed throughout:

1. Spectral upsampling (ZoomOut, Melzi et al. 2019): the functional map of the current
   point map in the first k eigenfunctions of each shape's cotangent Laplacian, then each
   source vertex's image as the target vertex nearest to it in that spectral embedding,
   for k growing from K_START to K_END. It repairs regions the map placed coarsely, since
   a few hundred low-frequency functions are carried along as a whole.
2. Rigid smoothing: each other vertex is carried by the rigid motion (with the affine
   correction) that fits its nearest geodesic neighbours onto their images, a few times, each
   pass from the points the last one carried them to; then snapped to the nearest target
   vertex. It removes the spectral step's jitter where the skin stretches, which isometric
   eigenfunctions do not follow.

Where the map placed whole regions wrongly (a limb on the other limb, a partial mirror flip),
ZoomOut keeps them: the landmarks there pass the local rigid test. Long-range geodesics tell
them: from ANCHORS landmarks spread over the source (farthest-point sampling), a landmark whose
distances disagree with its image's distances to the anchors' images (median over the anchors,
in units of sqrt(area)) by more than GLOBAL_TOLERANCE is let go. A second candidate is then
refined from a start in which every vertex but the consistent landmarks is placed at the target
vertex whose distances to the anchors' images are nearest its own (geodesic coordinates). Of
the two refined maps the one whose functional map is nearer orthogonal (an isometry's is
orthogonal; misplaced regions make it shrink some functions and double others) is kept.
An isometry does not see a mirror image, so neither test refuses a map that is mirrored in part
(a left-right flip of a region: its faces land turned over). Where more than MIRRORED of the kept
map's faces face against its winding, the map the 2-hop warm-up reached before any landmark test
is refined too, nothing held, and kept instead if fewer of its faces turn (remeshed FAUST 005 ->
015: the rigid iterations spread a flipped region, 36% of the faces turned, mean error 30; the
warm-up map refined: 3.5% turned, 1.8). A region mapped mirror-wise within a map that keeps its
orientation elsewhere turns too few of all faces for that test (remeshed FAUST 002 -> 003: the
upper body flipped left to right, 8.8% of all faces turned, as many as on right maps), but around
its vertices half the faces turn. So the vertices whose surroundings turn more than LOCALLY_MIRRORED
of their faces are let go with a margin, placed by geodesic coordinates from the rest of the map
and refined with the rest held; the new map is kept if fewer vertices read as mirrored, and the
round repeats on it (remeshed FAUST 002 -> 003: 7.27 -> 1.42, the 22 dev rows 1.94 -> 1.60).

The refined map is many-to-one, as a map between differently sampled surfaces is.
Everything reads positions, areas and neighbourhoods only, never vertex indices as such;
ties (equal distances) go to the lower index.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from .errors import Cancelled
from .geodesics import edge_graph
from .mesh import Mesh
from .operators import cotangent_stiffness, vertex_areas
from .rigid import RigidFrame
from .spectrum import smallest_eigenpairs
from .workers import SideBySide, one_blas_thread

K_START, K_END, K_STEP = 20, 150, 10  # the spectral upsampling's basis sizes
K_GLOBAL = 40  # up to this size the nearest target is searched among all vertices, then near the image
LOCAL_RINGS = 3
SMOOTHING_NEIGHBOURS = 16  # neighbours per rigid smoothing fit
SMOOTHING_PASSES = 6  # continuous passes (rigid_smoothing); three snapped ones left FAUST_r dev rows 4% higher
NEAREST_BLOCK = 2048  # source rows per block of the nearest-neighbour products
ANCHORS = 64  # landmarks whose geodesic distances test the others and place the rest
GLOBAL_TOLERANCE = 0.08  # median disagreement of those distances (x sqrt(area)) beyond which a landmark is let go
ORTHOGONALITY_SIZE = 30  # the functional map's size whose orthogonality ranks the two candidate maps
MIRRORED = 0.25  # faces turned against the winding beyond which a refined map is taken as mirrored in part
# Regions mapped mirror-wise (regions_unmirrored): a vertex's share of turned faces is read over itself and
# its MIRROR_BALL nearest neighbours; beyond LOCALLY_MIRRORED it is let go with its MIRROR_MARGIN nearest.
MIRROR_BALL = 30
LOCALLY_MIRRORED = 0.15
MIRROR_MARGIN = 10
MIRROR_ROUNDS = 4


def refined_map(frame: RigidFrame, mesh_m: Mesh, mesh_n: Mesh,
                bases: Callable[[], tuple[np.ndarray, np.ndarray, np.ndarray]], adjacency_n: sp.csr_matrix,
                mapping: np.ndarray, fixed: np.ndarray, cancel: Callable[[], bool] | None = None,
                before_landmarks: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(refined map, the landmarks it held): the better of the map refined from itself with
    `fixed` held and the map refined from geodesic coordinates with its consistent landmarks
    held; or, where that one is mirrored in part, `before_landmarks` refined with nothing held
    if it turns fewer faces (module docstring). `bases()` gives (basis_m, mass_m, basis_n) from
    surface_basis: it is called once the second start, which needs no eigenfunctions, is computed
    (so that the caller's workers can compute them meanwhile)."""
    starts = [(mapping, fixed)]
    graph_m, graph_n = edge_graph(mesh_m), edge_graph(mesh_n)
    consistent = fixed & (anchor_disagreement(graph_m, graph_n, mesh_m, mesh_n, mapping, fixed) <= GLOBAL_TOLERANCE)
    if consistent.sum() >= 3:  # fewer anchors do not fix a position on a surface
        starts.append((geodesic_start(graph_m, graph_n, mesh_m, mesh_n, mapping, consistent, cancel), consistent))
    basis_m, mass_m, basis_n = bases()

    def refined(start, held):
        return lambda cancel: rigid_smoothing(
            frame, spectral_upsampling(basis_m, mass_m, basis_n, start, held, adjacency_n, cancel), held, cancel)

    # The candidates are independent: refined side by side (each product on one BLAS thread, as
    # the workers hold it, whichever core runs it: the same maps as one after the other).
    with SideBySide(cancel or (lambda: False)) as workers:
        futures = [workers.submit(refined(start, held)) for start, held in starts]
        candidates = [(workers.result(future), held) for future, (_, held) in zip(futures, starts)]
    defects = [orthogonality_defect(basis_m, mass_m, basis_n, candidate) for candidate, _ in candidates]
    kept, held = candidates[int(np.argmin(defects))]  # equal defects: the map refined from itself
    turned = frame.turned_faces(kept)
    if before_landmarks is not None and turned > MIRRORED:
        nothing = np.zeros(len(mapping), dtype=bool)
        unflipped = refined(before_landmarks, nothing)(cancel)
        if frame.turned_faces(unflipped) < turned:
            kept, held = unflipped, nothing
    return regions_unmirrored(frame, graph_m, graph_n, mesh_m, mesh_n, kept, held,
                              lambda start, held: refined(start, held)(cancel), cancel)


def regions_unmirrored(frame: RigidFrame, graph_m: sp.csr_matrix, graph_n: sp.csr_matrix, mesh_m: Mesh,
                       mesh_n: Mesh, mapping: np.ndarray, held: np.ndarray,
                       refine_from: Callable[[np.ndarray, np.ndarray], np.ndarray],
                       cancel: Callable[[], bool] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(map, the landmarks still held): the regions of `mapping` mapped mirror-wise let go and refined
    again, for up to MIRROR_ROUNDS rounds (module docstring). A round lets go the vertices whose
    surroundings turn more than LOCALLY_MIRRORED of their faces, with their MIRROR_MARGIN nearest
    neighbours, places them by geodesic coordinates from the rest and refines with the rest held
    (`refine_from(start, held)`); its map is kept while fewer vertices read as mirrored."""
    mirrored = frame.turned_around(mapping, MIRROR_BALL) > LOCALLY_MIRRORED
    for _ in range(MIRROR_ROUNDS):
        region = mirrored | frame.in_ball(mirrored, MIRROR_MARGIN, False).any(axis=1)
        if not region.any() or np.count_nonzero(~region) < 3:  # as in refined_map: too few anchors
            break
        candidate = refine_from(geodesic_start(graph_m, graph_n, mesh_m, mesh_n, mapping, ~region, cancel), ~region)
        candidate_mirrored = frame.turned_around(candidate, MIRROR_BALL) > LOCALLY_MIRRORED
        if np.count_nonzero(candidate_mirrored) >= np.count_nonzero(mirrored):
            break
        mapping, mirrored, held = candidate, candidate_mirrored, held & ~region
    return mapping, held


def geodesic_start(graph_m: sp.csr_matrix, graph_n: sp.csr_matrix, mesh_m: Mesh, mesh_n: Mesh,
                   mapping: np.ndarray, anchored: np.ndarray, cancel: Callable[[], bool] | None = None) -> np.ndarray:
    """`mapping` with every vertex but the `anchored` ones placed at the target vertex whose distances
    to ANCHORS of the anchored vertices' images (farthest-point sampled) are nearest its own."""
    anchors, coordinates_m = farthest_landmarks(graph_m, mesh_m, anchored)
    coordinates_n = anchor_distances(graph_n, mapping[anchors], mesh_n)
    start = mapping.copy()
    start[~anchored] = nearest_rows(coordinates_m[~anchored], coordinates_n, cancel)
    return start


def farthest_landmarks(graph: sp.csr_matrix, mesh: Mesh, landmarks: np.ndarray,
                       count: int = ANCHORS) -> tuple[np.ndarray, np.ndarray]:
    """(anchors, their anchor_distances): up to `count` landmarks by farthest-point sampling of
    graph geodesics, from the landmark nearest the centroid (a start that does not depend on
    the vertex order); the sampling's own searches are the distances."""
    candidates = np.flatnonzero(landmarks)
    chosen = [candidates[np.argmin(np.linalg.norm(mesh.vertices[candidates] - mesh.vertices.mean(axis=0), axis=1))]]
    rows = [dijkstra(graph, directed=False, indices=chosen[0])]
    nearest = rows[0]
    for _ in range(min(count, len(candidates)) - 1):
        chosen.append(candidates[np.argmax(nearest[candidates])])
        rows.append(dijkstra(graph, directed=False, indices=chosen[-1]))
        nearest = np.minimum(nearest, rows[-1])
    return np.array(chosen), _in_area_units(np.array(rows).T, mesh)


def anchor_distances(graph: sp.csr_matrix, anchors: np.ndarray, mesh: Mesh) -> np.ndarray:
    """(n, anchors) graph geodesic distances of every vertex to the anchors (_in_area_units)."""
    return _in_area_units(dijkstra(graph, directed=False, indices=anchors).T, mesh)


def _in_area_units(distances: np.ndarray, mesh: Mesh) -> np.ndarray:
    """Distances in units of sqrt(area); unreachable vertices get a large finite distance (they
    match nothing near)."""
    distances = distances / np.sqrt(mesh.area)
    return np.where(np.isfinite(distances), distances, 1e3)


def anchor_disagreement(graph_m: sp.csr_matrix, graph_n: sp.csr_matrix, mesh_m: Mesh, mesh_n: Mesh,
                        mapping: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """Per source vertex, the median over ANCHORS landmarks a of |d_M(v, a) - d_N(T v, T a)|."""
    if not landmarks.any():
        return np.full(len(mapping), np.inf)
    anchors, distances_m = farthest_landmarks(graph_m, mesh_m, landmarks)
    gaps = np.abs(distances_m - anchor_distances(graph_n, mapping[anchors], mesh_n)[mapping])
    return np.median(gaps, axis=1)


def orthogonality_defect(basis_m: np.ndarray, mass_m: np.ndarray, basis_n: np.ndarray, mapping: np.ndarray,
                         k: int = ORTHOGONALITY_SIZE) -> float:
    """||C C^T - I|| / sqrt(k) for the map's k x k functional map C = Phi_M^T A_M Phi_N[T]."""
    k = min(k, basis_m.shape[1], basis_n.shape[1])
    functional = (basis_m[:, :k] * mass_m[:, None]).T @ basis_n[mapping, :k]
    return float(np.linalg.norm(functional @ functional.T - np.eye(k)) / np.sqrt(k))


def surface_basis(mesh, k: int, cancel: Callable[[], bool] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(vectors (n, k), mass (n,)): the k smallest eigenfunctions of the cotangent Laplacian,
    W phi = lambda M phi with M the lumped mixed-Voronoi areas, the shape scaled to unit area
    (so that both shapes' embeddings are comparable); orthonormal in that mass."""
    mass = vertex_areas(mesh) / mesh.area
    # An unreferenced vertex has no area: a tiny one keeps the problem definite.
    mass = np.maximum(mass, 1e-9 / mesh.n_vertices)
    scale = 1.0 / np.sqrt(mass)
    symmetric = sp.diags(scale) @ (cotangent_stiffness(mesh) / mesh.area) @ sp.diags(scale)
    norm = float(abs(symmetric).sum(axis=1).max()) or 1.0
    _, vectors = smallest_eigenpairs((symmetric + symmetric.T) / (2.0 * norm), k, cancel=cancel)
    return vectors * scale[:, None], mass


def nearest_rows(query: np.ndarray, points: np.ndarray, cancel: Callable[[], bool] | None = None) -> np.ndarray:
    """For each row of `query`, the index of the nearest row of `points` (Euclidean, by
    blocks of matrix products; an exact tie goes to the lower index)."""
    squared = np.einsum("ij,ij->i", points, points)
    nearest = np.empty(len(query), dtype=np.int64)
    for start in range(0, len(query), NEAREST_BLOCK):
        if cancel is not None and cancel():
            raise Cancelled("cancelled")
        # |p|^2 - 2 q.p formed in place, as (-2 q.p) + |p|^2: the same bits as |p|^2 - 2 (q.p) (scaling by
        # a power of two is exact, a - b is a + (-b)), without two temporaries of the block's size.
        scores = query[start:start + NEAREST_BLOCK] @ points.T
        scores *= -2.0
        scores += squared
        nearest[start:start + NEAREST_BLOCK] = np.argmin(scores, axis=1)
    return nearest


def spectral_upsampling(basis_m: np.ndarray, mass_m: np.ndarray, basis_n: np.ndarray, mapping: np.ndarray,
                        fixed: np.ndarray, adjacency_n: sp.csr_matrix,
                        cancel: Callable[[], bool] | None = None) -> np.ndarray:
    """ZoomOut from `mapping` (target per source vertex), the `fixed` vertices keeping their images.

    At each size k: C = Phi_M^T A_M Phi_N[T] (k x k, the map's pull-back of the target's
    functions), then T(i) = the target vertex j nearest Phi_M[i] among the rows Phi_N[j] C^T:
    among all target vertices up to K_GLOBAL functions, where whole regions still move, then
    among the LOCAL_RINGS-ring of the current image (each step moves an image by a few
    vertices at most there), which keeps the cost linear in the vertices."""
    with one_blas_thread():  # thin products: a second BLAS thread only contends with the other core
        return _upsampled(basis_m.astype(np.float32), mass_m.astype(np.float32), basis_n.astype(np.float32),
                          mapping.copy(), np.flatnonzero(~fixed), adjacency_n, cancel)


def _upsampled(basis_m, mass_m, basis_n, mapping, movable, adjacency_n, cancel):
    weighted = basis_m * mass_m[:, None]
    rings = None
    for k in range(K_START, min(K_END, basis_m.shape[1], basis_n.shape[1]) + 1, K_STEP):
        functional = weighted[:, :k].T @ basis_n[mapping, :k]
        embedded = basis_n[:, :k] @ functional.T
        if k <= K_GLOBAL:
            mapping[movable] = nearest_rows(basis_m[movable, :k], embedded, cancel)
            continue
        if rings is None:
            rings = _rings(adjacency_n, LOCAL_RINGS)
        mapping[movable] = _nearest_in_rings(basis_m[movable, :k], embedded, rings, mapping[movable], cancel)
    return mapping


def _rings(adjacency: sp.csr_matrix, count: int) -> np.ndarray:
    """(n, width) the vertices within `count` edges of each vertex (itself included), in index
    order, padded with -1."""
    reach = (adjacency + sp.identity(adjacency.shape[0], format="csr")).tocsr()
    rings = reach
    for _ in range(count - 1):
        rings = (rings @ reach).tocsr()
    rings.sort_indices()
    sizes = np.diff(rings.indptr)
    padded = np.full((len(sizes), sizes.max(initial=1)), -1, dtype=np.int64)
    padded[np.repeat(np.arange(len(sizes)), sizes), np.arange(rings.nnz) - np.repeat(rings.indptr[:-1], sizes)] = \
        rings.indices
    return padded


def _nearest_in_rings(query: np.ndarray, points: np.ndarray, rings: np.ndarray, images: np.ndarray,
                      cancel: Callable[[], bool] | None = None) -> np.ndarray:
    """For each query row, the nearest row of `points` among the ring of its current image
    (an exact tie to the lower index)."""
    nearest = np.empty(len(query), dtype=np.int64)
    block_rows = max(1, NEAREST_BLOCK * 16 // rings.shape[1])
    for start in range(0, len(query), block_rows):
        if cancel is not None and cancel():
            raise Cancelled("cancelled")
        candidates = rings[images[start:start + block_rows]]
        offset = points[np.maximum(candidates, 0)]
        offset -= query[start:start + block_rows, None, :]  # in place: the gathered rows are a copy
        distance = np.einsum("ijk,ijk->ij", offset, offset)
        distance[candidates < 0] = np.inf
        nearest[start:start + block_rows] = candidates[np.arange(len(candidates)), np.argmin(distance, axis=1)]
    return nearest


def rigid_smoothing(frame: RigidFrame, mapping: np.ndarray, fixed: np.ndarray,
                    cancel: Callable[[], bool] | None = None) -> np.ndarray:
    """SMOOTHING_PASSES passes carrying every vertex but the `fixed` ones by the fit of its
    nearest neighbours' images, then each snapped to the nearest target vertex. The passes fit
    the points the previous pass carried the neighbours to, not their snapped vertices: a
    snap between passes would feed each pass's rounding (up to half an edge) into the next."""
    movable = np.flatnonzero(~fixed)
    everyone = np.ones(len(mapping), dtype=bool)
    reads = frame.nearest_anchors(movable, everyone, SMOOTHING_NEIGHBOURS)  # the same in every pass
    positions = frame.target[mapping]
    for _ in range(SMOOTHING_PASSES):
        fitted, _, carried, _ = frame.fit(movable, mapping, everyone, SMOOTHING_NEIGHBOURS, place=True,
                                          cancel=cancel, reads=reads, positions=positions)
        positions[movable[fitted]] = carried  # after the pass: it read the previous positions
    mapping = mapping.copy()
    mapping[movable[fitted]] = frame.tree.query(positions[movable[fitted]])[1]
    return mapping
