"""Ground truth and accuracy: the fraction of source vertices matched within a geodesic error.

error(i) = geodesic distance on the target between the found and the true target
vertex of source vertex i, divided by sqrt(target area) (as the authors' code does).
Accuracy at error 0 (exactly the right vertex) needs no geodesics; for the curve the
distances come from Dijkstra on the edge graph augmented with the straight segment
across every pair of adjacent triangles (unfolded into the plane), which cuts the
edge graph's overestimate several-fold (see tests/engine/test_evaluate.py).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from .correspondence import read_correspondence
from .errors import GemError
from .geodesics import shortest_edge_graph
from .mesh import Mesh

CURVE_THRESHOLDS = np.round(np.arange(0, 0.2501, 0.01), 2)
DISTANCE_BATCH = 256  # Dijkstra sources per call: its dense output is batch x n


class GroundTruthError(GemError, ValueError):
    """Ground truth that does not fit the meshes."""


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """True target vertex of each source vertex, -1 where unknown; `description` says where it came from."""

    targets: np.ndarray
    description: str

    @property
    def n_known(self) -> int:
        return int((self.targets >= 0).sum())


def identity_ground_truth(n_source: int, n_target: int) -> GroundTruth:
    if n_source != n_target:
        raise GroundTruthError(f"identity ground truth needs meshes with the same number of vertices "
                               f"(source {n_source}, target {n_target})")
    return GroundTruth(np.arange(n_source), "identity")


def ground_truth_from_file(path: str | os.PathLike, n_source: int, n_target: int, *,
                           index_base: int | None = None, variable: str | None = None) -> GroundTruth:
    """A correspondence file (any format `read_correspondence` reads, with its `index_base`
    and `variable`) from source to target.

    It must reach the source's last vertex (a pair file may leave vertices out before it):
    a shorter one is another mesh's, or truncated."""
    targets = read_correspondence(path, n_target=n_target, index_base=index_base, variable=variable)
    if len(targets) != n_source:
        raise GroundTruthError(f"{path}: covers source vertices 0..{len(targets) - 1}, the source mesh has "
                               f"{n_source} (another mesh's ground truth, or a truncated file?)")
    return GroundTruth(targets, f"file {path}")


def read_reference_file(path: str | os.PathLike, n_vertices: int) -> np.ndarray:
    """A SHREC'16 TOPKIDS `kidNN_ref.txt`: 1-based `kid_vertex null_vertex` rows -> (n,) null vertex, -1 unknown."""
    return read_correspondence(path, n_source=n_vertices, index_base=1)


def ground_truth_from_references(source_ref: str | os.PathLike, n_source: int, n_target: int,
                                 target_ref: str | os.PathLike | None = None) -> GroundTruth:
    """TOPKIDS ground truth: kid_i -> null shape directly (one reference file), or
    kid_i -> kid_j through the null shape (two): the true target of source vertex s is
    the lowest-indexed kid_j vertex with the same null-shape vertex (unknown if none)."""
    to_null = read_reference_file(source_ref, n_source)
    if target_ref is None:
        if to_null.max(initial=-1) >= n_target:
            raise GroundTruthError(f"{source_ref}: refers to vertex {int(to_null.max())}, "
                                   f"the target has only 0..{n_target - 1}")
        return GroundTruth(to_null, f"reference {Path(source_ref).name}")
    target_to_null = read_reference_file(target_ref, n_target)
    size = int(max(to_null.max(initial=-1), target_to_null.max(initial=-1))) + 1
    null_to_target = np.full(size, -1, dtype=np.int64)
    known = np.flatnonzero(target_to_null >= 0)
    # Reverse order so that the lowest kid_j index is written last and wins.
    null_to_target[target_to_null[known[::-1]]] = known[::-1]
    targets = np.where(to_null >= 0, null_to_target[np.maximum(to_null, 0)], -1)
    return GroundTruth(targets, f"references {Path(source_ref).name} -> {Path(target_ref).name}")


def unfolded_edge_graph(mesh: Mesh) -> sp.csr_matrix:
    """Edge lengths plus, for each edge shared by two triangles, the straight segment
    between the two opposite corners when it crosses the shared edge."""
    v, f = mesh.vertices, mesh.faces
    n = mesh.n_vertices
    half = np.concatenate([f[:, [0, 1, 2]], f[:, [1, 2, 0]], f[:, [2, 0, 1]]])  # (a, b, opposite c)
    key = np.sort(half[:, :2], axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    key, half = key[order], half[order]
    same = np.all(key[1:] == key[:-1], axis=1)
    # Only edges with exactly two triangles have a well-defined unfolding.
    first = np.flatnonzero(same & ~np.r_[False, same[:-1]] & ~np.r_[same[1:], False])
    a, b = key[first, 0], key[first, 1]
    c, d = half[first, 2], half[first + 1, 2]
    base = np.linalg.norm(v[b] - v[a], axis=1)

    def planar(p):
        la = np.linalg.norm(v[p] - v[a], axis=1)
        lb = np.linalg.norm(v[p] - v[b], axis=1)
        x = np.divide(la**2 - lb**2 + base**2, 2 * base, out=np.zeros_like(base), where=base > 0)
        return x, np.sqrt(np.maximum(la**2 - x**2, 0.0))

    xc, yc = planar(c)
    xd, yd = planar(d)
    with np.errstate(invalid="ignore", divide="ignore"):
        cross = xc + (xd - xc) * yc / (yc + yd)
    ok = (yc > 0) & (yd > 0) & (cross > 0) & (cross < base)
    length = np.hypot(xd - xc, yd + yc)
    edges = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    rows = np.concatenate([edges[:, 0], c[ok]])
    cols = np.concatenate([edges[:, 1], d[ok]])
    weights = np.concatenate([np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1), length[ok]])
    return shortest_edge_graph(rows, cols, weights, n)


class Evaluator:
    """Geodesic errors of maps into one target mesh, remembering the distances it computed."""

    def __init__(self, target: Mesh):
        self.target = target
        self.scale = float(np.sqrt(target.area))
        self._graph = None
        self._distance: dict[tuple[int, int], tuple[float, float]] = {}

    @property
    def graph(self) -> sp.csr_matrix:
        if self._graph is None:
            self._graph = unfolded_edge_graph(self.target)
        return self._graph

    def errors(self, correspondence: np.ndarray, truth: GroundTruth, cap: float | None = None) -> np.ndarray:
        """Normalised geodesic error per source vertex (nan where the truth is unknown,
        inf where it exceeds `cap` when a cap is given)."""
        correspondence = np.asarray(correspondence)
        if len(correspondence) != len(truth.targets):
            raise GroundTruthError(f"ground truth covers {len(truth.targets)} source vertices, "
                                   f"the map {len(correspondence)}")
        known = truth.targets >= 0
        result = np.full(len(correspondence), np.nan)
        result[known & (correspondence == truth.targets)] = 0.0
        wrong = np.flatnonzero(known & (correspondence != truth.targets))
        if len(wrong):
            result[wrong] = self._pair_distances(truth.targets[wrong], correspondence[wrong], cap) / self.scale
        return result

    def _pair_distances(self, sources: np.ndarray, targets: np.ndarray, cap: float | None) -> np.ndarray:
        limit = np.inf if cap is None else cap * self.scale
        pairs = list(zip(sources.tolist(), targets.tolist()))
        # A cached distance serves if it is finite, or if it was searched at least this far.
        missing = sorted({pair for pair in pairs
                          if pair not in self._distance or
                          (np.isinf(self._distance[pair][0]) and self._distance[pair][1] < limit)})
        wanted: dict[int, list[int]] = {}
        for s, t in missing:
            wanted.setdefault(s, []).append(t)
        chunks = np.array(sorted(wanted), dtype=np.int64)
        for start in range(0, len(chunks), DISTANCE_BATCH):
            chunk = chunks[start:start + DISTANCE_BATCH]
            table = dijkstra(self.graph, directed=False, indices=chunk, limit=limit)
            for row, s in enumerate(chunk.tolist()):
                for t in wanted[s]:
                    self._distance[(s, t)] = (float(table[row, t]), limit)
        values = np.array([self._distance[pair][0] for pair in pairs])
        return np.where(values <= limit, values, np.inf)


def accuracy_curve(errors: np.ndarray, thresholds: np.ndarray = CURVE_THRESHOLDS) -> np.ndarray:
    """Fraction of the source vertices with known truth whose error is <= each threshold."""
    known = errors[~np.isnan(errors)]
    if len(known) == 0:
        return np.full(len(thresholds), np.nan)
    return np.array([(known <= t + 1e-12).mean() for t in thresholds])


def summarize(errors: np.ndarray, thresholds: np.ndarray = CURVE_THRESHOLDS) -> dict:
    """Accuracy at 0, the curve, the mean error (when every error is known) and counts."""
    known = errors[~np.isnan(errors)]
    curve = accuracy_curve(errors, thresholds)
    return {
        "accuracy_at_0": float(curve[0]) if len(known) else None,
        "curve_thresholds": [float(t) for t in thresholds],
        "curve": [float(value) for value in curve],
        "mean_error": float(known.mean()) if len(known) and np.isfinite(known).all() else None,
        "n_evaluated": int(len(known)),
    }


def ground_truth_files(spec: str | None, references: list[str] | tuple[str, ...] | None) -> list[str]:
    """The files a ground truth named as for `load_ground_truth` reads (none for "identity")."""
    return [*([spec] if spec and spec != "identity" else []), *(references or ())]


def load_ground_truth(spec: str | None, references: list[str] | None, n_source: int, n_target: int, *,
                      index_base: int | None = None, variable: str | None = None) -> GroundTruth | None:
    """The ground truth named on a command line: "identity", a map file (read with `index_base`
    and `variable`, see read_correspondence), or TOPKIDS reference files."""
    if spec and references:
        raise GroundTruthError("give either a ground truth (--gt) or reference files (--gt-refs), not both")
    if references:
        if len(references) > 2:
            raise GroundTruthError("--gt-refs takes one file (source -> null shape) or two (source, target)")
        return ground_truth_from_references(references[0], n_source, n_target,
                                            references[1] if len(references) == 2 else None)
    if not spec:
        return None
    if spec == "identity":
        return identity_ground_truth(n_source, n_target)
    return ground_truth_from_file(spec, n_source, n_target, index_base=index_base, variable=variable)
