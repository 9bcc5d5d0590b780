"""SHOT descriptors (Tombari, Salti, Di Stefano, ECCV 2010), the 352-dimensional variant.

2D-GEM builds its initial map by greedy matching of SHOT dot products; its authors call the
`calc_shot` MEX of the functional-maps literature (the Bologna `unibo::SHOTComputer` code)
with 10 bins, a support radius of 5% of sqrt(surface area) and at least 3 neighbours. This is
a re-implementation (its per-vertex loops compiled: kernels.py), learned from that code
(`shot_descriptor.cpp`, `mesh.h`) and from PCL's `SHOTEstimation` (`shot.hpp`, `shot_lrf.hpp`),
which compute the same descriptor.
Hit rates quoted below are argmax matches on FAUST tr_reg_000/001, SCAPE mesh000/001 and
TOSCA wolf0/1 (46%, 29%, 92% with these conventions).

Conventions:

- Neighbours of vertex i: the vertices j with 0 < |p_j - p_i| <= R. The vertex itself and any
  other vertex at the same position are not neighbours (both references drop the query point).
  Vertices without a normal (no incident area, see `Mesh.vertex_normals`) are nobody's
  neighbours, as they are not on the surface (they still get a descriptor of their own
  neighbourhood).
- Normals are `mesh.vertex_normals` (area-weighted). `calc_shot` sums unit face normals
  instead; that changes the hit rates by at most 0.2 points.
- Local reference frame (PCL `getLocalRF`, paper Sec. 4): eigenvectors of the covariance
  sum_j (R - d_j) q_j q_j^T, q_j = p_j - p_i; x is the largest, z the smallest. Each of x and
  z points to the side holding most neighbours (q_j . axis >= 0 counts as positive); a tie
  is broken by the side of the weighted centroid sum_j (R - d_j) q_j, where PCL looks at the
  five neighbours of median distance and `calc_shot` keeps the eigensolver's arbitrary sign,
  neither of which is a cheap rotation-invariant rule. y = z x x. The weights are R - d as
  in the paper and PCL: `calc_shot` subtracts FLANN's *squared* distance, which makes its
  covariance almost unweighted and costs 4-6 points of hit rate.
- Grid: 32 volumes = 8 azimuth sectors (centred at -7pi/8 + k pi/4) x 2 elevations (z <= 0,
  z > 0) x 2 shells (d <= R/2, d > R/2), volume index 4 * sector + 2 * shell + elevation.
  Each volume holds a histogram of cos(n_j . z) over n_bins + 1 bins centred at
  -1 + 2k / n_bins, k = 0..n_bins (the "+1" of SHOT352: the end bins are half as wide).
- Interpolation, as both references do it: a neighbour gives 1 - |r| to its own bin and |r|
  to the adjacent one along each of the four dimensions (cosine, azimuth, elevation, shell),
  r being its offset from its bin centre in bin widths; the adjacent bins along the
  spatial dimensions keep the neighbour's own cosine bin. Along the shell and elevation
  dimensions a neighbour beyond the outermost centre has no adjacent bin and its |r| is
  simply lost; azimuth wraps around. Two deliberate departures from `calc_shot`:
  azimuth wraps modulo all 8 sectors (it wraps modulo 28 volumes, a bug PCL fixed), and
  the cosine does not wrap (both references send the upper share of the second-to-last
  bin, cos in (0.8, 0.9) for 10 bins, to the cos = -1 bin via `% n_bins`; fixing this gains
  about 0.1 point).
- Each descriptor is divided by its L2 norm (PCL and `calc_shot`; the paper's sum
  normalisation was dropped by its authors). A vertex with fewer than `min_neighbors`
  neighbours gets a zero row; that is the only threshold (both references also give up on
  the frame below 5 neighbours, which at the default radius never happens on real meshes).
"""

from __future__ import annotations

import math
from numbers import Integral, Real
from typing import Callable

import numpy as np
from scipy.spatial import cKDTree

from .errors import Cancelled, ParameterError
from .mesh import Mesh

N_VOLUMES = 32
# Neighbour pairs handled at once (a few MB of temporaries): this bounds memory whatever the
# sampling density (a chunk's size changes neither the descriptors nor, from 2^15 to 2^18, the time).
_PAIRS_PER_CHUNK = 1 << 15
# Volume offset to the adjacent azimuth sector, at 2 * sector + (towards increasing azimuth).
_AZIMUTH_STEP = np.array([[28, 4]] + [[-4, 4]] * 6 + [[-4, -28]]).ravel().astype(np.int64)


def shot_descriptors(mesh: Mesh, *, radius: float | None = None, radius_fraction: float = 0.05,
                     n_bins: int = 10, min_neighbors: int = 3,
                     cancel: Callable[[], bool] | None = None) -> np.ndarray:
    """(n, 32 * (n_bins + 1)) float64, each row L2-normalised (zero row where there is too little support).

    The support radius is `radius` if given, else `radius_fraction * sqrt(mesh.area)`.
    `cancel` is polled between chunks of vertices; when it returns True, `Cancelled` is raised.
    """
    support = _support_radius(mesh, radius, radius_fraction)
    if isinstance(n_bins, bool) or not isinstance(n_bins, Integral) or n_bins < 1:
        raise ParameterError(f"SHOT needs n_bins >= 1 (an integer), got {n_bins!r}")
    if isinstance(min_neighbors, bool) or not isinstance(min_neighbors, Integral) or min_neighbors < 1:
        raise ParameterError(f"SHOT needs min_neighbors >= 1 (an integer), got {min_neighbors!r}")
    n_bins = int(n_bins)

    points = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    normals = np.ascontiguousarray(mesh.vertex_normals, dtype=np.float64)
    on_surface = np.any(normals != 0, axis=1)
    tree = cKDTree(points)
    descriptors = np.zeros((len(points), N_VOLUMES * (n_bins + 1)))
    # Chunks follow the tree's leaf order, so each is a compact patch of the surface, and
    # hold about _PAIRS_PER_CHUNK pairs each, which bounds memory whatever the sampling density.
    order = tree.indices
    found = tree.query_ball_point(points, support, return_length=True)  # self included: >= 1 each
    pairs_before = np.concatenate([[0], np.cumsum(found[order])])
    start = 0
    while start < len(order):
        if cancel is not None and cancel():
            raise Cancelled("SHOT descriptor computation cancelled")
        stop = int(np.searchsorted(pairs_before, pairs_before[start] + _PAIRS_PER_CHUNK, "right")) - 1
        stop = max(stop, start + 1)
        _describe_chunk(points, normals, on_surface, tree, order[start:stop], support, n_bins, min_neighbors,
                        descriptors)
        start = stop
    return descriptors


def _support_radius(mesh: Mesh, radius, radius_fraction) -> float:
    if radius is not None:
        if isinstance(radius, bool) or not isinstance(radius, Real) or not math.isfinite(radius) or radius <= 0:
            raise ParameterError(f"SHOT radius must be a positive finite number, got {radius!r}")
        return float(radius)
    if (isinstance(radius_fraction, bool) or not isinstance(radius_fraction, Real)
            or not math.isfinite(radius_fraction) or radius_fraction <= 0):
        raise ParameterError(f"SHOT radius_fraction must be a positive finite number, got {radius_fraction!r}")
    support = float(radius_fraction) * math.sqrt(mesh.area)
    if not support > 0:
        raise ParameterError(f"{mesh.label} has no surface area, so the SHOT radius cannot be "
                             "derived from it; pass radius explicitly")
    return support


def _describe_chunk(points, normals, on_surface, tree, chunk, support, n_bins, min_neighbors, out) -> None:
    """Write the descriptors of the vertices `chunk` into `out`: their neighbours from the tree,
    then per vertex its frame's sums, the frame (LAPACK, all at once), and its histogram
    (compiled loops, kernels.shot_frame_terms and kernels.shot_histograms)."""
    from . import kernels  # numba: loaded only where it runs

    pairs = cKDTree(points[chunk]).sparse_distance_matrix(tree, support, output_type="ndarray")
    keep = pairs["v"] > 0
    if not on_surface.all():
        keep &= on_surface[pairs["j"]]
    selected = np.flatnonzero(keep)
    if len(selected) == 0:
        return
    centre = pairs["i"][selected]
    # A chunk holds at most _PAIRS_PER_CHUNK vertices, so uint16 allows numpy's radix sort.
    selected = selected[np.argsort(centre.astype(np.uint16), kind="stable")]
    neighbours, distances = pairs["j"][selected].astype(np.int64), pairs["v"][selected]
    count = np.bincount(centre, minlength=len(chunk))
    starts = np.concatenate([[0], np.cumsum(count)])
    terms = kernels.shot_frame_terms(points, chunk, starts, neighbours, distances, support)
    # reduceat gives terms[start] for an empty run, and needs every start < length.
    sums = np.add.reduceat(terms, np.minimum(starts[:-1], terms.shape[1] - 1), axis=1).T
    sums[count == 0] = 0.0
    xx, yy, zz, xy, yz, xz = sums[:, :6].T
    covariance = np.stack([xx, xy, xz, xy, yy, yz, xz, yz, zz], axis=1).reshape(-1, 3, 3)
    vectors = np.linalg.eigh(covariance)[1]  # eigenvalues ascending: x the largest, z the smallest
    kernels.shot_histograms(points, normals, chunk, starts, neighbours, distances,
                            np.ascontiguousarray(vectors[:, :, 2]), np.ascontiguousarray(vectors[:, :, 0]),
                            np.ascontiguousarray(sums[:, 6:]), support, n_bins, min_neighbors, _AZIMUTH_STEP, out)
