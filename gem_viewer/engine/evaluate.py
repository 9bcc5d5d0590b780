"""Ground truth and accuracy: the fraction of source vertices matched within a geodesic error.

error(i) = geodesic distance on the target between the found and the true target
vertex of source vertex i, divided by sqrt(target area) (as the authors' code does).
Accuracy at error 0 (exactly the right vertex) needs no geodesics; for the curve the
distances come from Dijkstra on the edge graph augmented with the straight segment
across every pair of adjacent triangles (unfolded into the plane), which cuts the
edge graph's overestimate several-fold (see tests/engine/test_evaluate.py), run from
each distinct true target vertex of a wrong match. The mean error needs them uncapped:
a first pass searches every source only as far as the curve reaches (0.25), a second
one searches further only from the sources with a match beyond it. `geodesics="exact"`
takes the exact polyhedral distances instead (MMP, from pygeodesic, an optional extra), for
numbers to publish: benchmarks/results/geodesics.md compares the two.

Ground truth is a list of points: source vertex -> true target vertex. From a map file,
the identity or TOPKIDS references it has at most one point per source vertex; from a pair
of `.vts` files (remeshed FAUST / TOSCA: `A.vts[i]` on the source and `B.vts[i]` on the
target are the same surface point) a source vertex can carry several points, and every
metric counts each point once, as the field does.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from .atomic import input_problem
from .correspondence import MAX_INDEX, read_correspondence
from .errors import CorrespondenceFileError, GemError
from .geodesics import shortest_edge_graph
from .mesh import Mesh

GEODESICS = ("graph", "exact")  # the unfolded edge graph (default, fast), or exact polyhedral distances
CURVE_THRESHOLDS = np.round(np.arange(0, 0.2501, 0.01), 2)
DISTANCE_BATCH = 256  # Dijkstra sources per call: its dense output is batch x n


class GroundTruthError(GemError, ValueError):
    """Ground truth that does not fit the meshes."""


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """True target vertex of each source vertex, -1 where unknown; `description` says where it came from.

    `points` (source vertices, target vertices), when given, are the ground-truth points
    themselves (a source vertex may appear more than once); `targets` then holds the
    first point of each source vertex (what the viewer marks as its true match)."""

    targets: np.ndarray
    description: str
    points: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """(source vertex, true target vertex) of every ground-truth point."""
        if self.points is not None:
            return self.points
        known = np.flatnonzero(self.targets >= 0)
        return known, self.targets[known]

    @property
    def n_known(self) -> int:
        return len(self.pairs[0])

    def exact_fraction(self, correspondence: np.ndarray) -> float:
        """Accuracy at error 0: the fraction of the points whose source vertex the map sends to the true target."""
        sources, targets = self.pairs
        return float(np.mean(np.asarray(correspondence)[sources] == targets)) if len(sources) else float("nan")

    def per_vertex(self, values: np.ndarray) -> np.ndarray:
        """Values per point (e.g. errors) -> per source vertex: the mean of its points, nan where it has none."""
        sources = self.pairs[0]
        if self.points is None:
            result = np.full(len(self.targets), np.nan)
            result[sources] = values
            return result
        counts = np.bincount(sources, minlength=len(self.targets))
        with np.errstate(invalid="ignore"):  # inf + inf is inf; a vertex without points is 0 / 0
            sums = np.bincount(sources, weights=values, minlength=len(self.targets))
            return np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)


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
    return _with_a_known_vertex(GroundTruth(targets, f"file {path}"), [path])


def read_vertex_ids(path: str | os.PathLike, n_vertices: int) -> np.ndarray:
    """A `.vts` file: one 1-based vertex id per line (remeshed FAUST / TOSCA) -> 0-based ids."""
    path = Path(path)
    problem = input_problem(path)
    if problem is not None:
        raise CorrespondenceFileError(path, problem)
    try:
        lines = path.read_bytes().decode("utf-8", errors="replace").split()
    except OSError as error:
        raise CorrespondenceFileError(path, f"cannot read: {error.strerror or error}") from error
    for number, field in enumerate(lines, start=1):
        if not field.isdigit() or len(field) > len(str(MAX_INDEX)):
            raise CorrespondenceFileError(path, f"entry {number} is not a vertex id (a positive integer): "
                                                f"{field[:40]!r}")
    if not lines:
        raise CorrespondenceFileError(path, "holds no vertex ids")
    ids = np.array(lines, dtype=np.int64)
    if ids.min() == 0:
        raise CorrespondenceFileError(path, "holds vertex id 0: .vts ids are 1-based (is it a 0-based file?)")
    if ids.max() > n_vertices:
        raise CorrespondenceFileError(path, f"refers to vertex {int(ids.max())}, the mesh has only 1..{n_vertices} "
                                            f"(another mesh's file?)")
    return ids - 1


def ground_truth_from_vts(source_vts: str | os.PathLike, target_vts: str | os.PathLike,
                          n_source: int, n_target: int) -> GroundTruth:
    """`.vts` ground truth: entry i of the source's file and entry i of the target's are the same point."""
    sources = read_vertex_ids(source_vts, n_source)
    targets = read_vertex_ids(target_vts, n_target)
    if len(sources) != len(targets):
        raise CorrespondenceFileError(target_vts, f"has {len(targets)} vertex ids, {Path(source_vts).name} has "
                                                  f"{len(sources)} (the two files must list the same points)")
    first = np.full(n_source, -1, dtype=np.int64)
    first[sources[::-1]] = targets[::-1]  # reversed: the first point of a source vertex is written last and wins
    return GroundTruth(first, f"points {Path(source_vts).name} -> {Path(target_vts).name}", (sources, targets))


def shared_prefix_ground_truth(n_shared: int, n_source: int, n_target: int) -> GroundTruth:
    """Vertex i <-> i for i < n_shared only (multi-resolution FAUST keeps the registration's vertices first)."""
    if n_shared > min(n_source, n_target):
        raise GroundTruthError(f"the first {n_shared} vertices are shared, but the meshes have "
                               f"{n_source} and {n_target}")
    targets = np.full(n_source, -1, dtype=np.int64)
    targets[:n_shared] = np.arange(n_shared)
    return GroundTruth(targets, f"identity on the first {n_shared} vertices")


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
        return _with_a_known_vertex(GroundTruth(to_null, f"reference {Path(source_ref).name}"), [source_ref])
    target_to_null = read_reference_file(target_ref, n_target)
    size = int(max(to_null.max(initial=-1), target_to_null.max(initial=-1))) + 1
    null_to_target = np.full(size, -1, dtype=np.int64)
    known = np.flatnonzero(target_to_null >= 0)
    # Reverse order so that the lowest kid_j index is written last and wins.
    null_to_target[target_to_null[known[::-1]]] = known[::-1]
    targets = np.where(to_null >= 0, null_to_target[np.maximum(to_null, 0)], -1)
    # References without a shared null-shape vertex know no pair.
    return _with_a_known_vertex(GroundTruth(targets, f"references {Path(source_ref).name} -> "
                                                     f"{Path(target_ref).name}"), [source_ref, target_ref])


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


def require_exact_geodesics() -> None:
    """GeodesicsError unless pygeodesic (the exact geodesics) is installed."""
    import importlib.util

    if importlib.util.find_spec("pygeodesic") is None:
        raise GeodesicsError("exact geodesics need pygeodesic: pip install 'gem-viewer[exact]'")


class GeodesicsError(GemError, ValueError):
    """An unknown geodesics choice, or exact geodesics without pygeodesic."""


class Evaluator:
    """Geodesic errors of maps into one target mesh, remembering the distances it computed;
    `geodesics` (GEODESICS) says how the distances are computed."""

    def __init__(self, target: Mesh, geodesics: str = "graph"):
        if geodesics not in GEODESICS:
            raise GeodesicsError(f"geodesics must be one of {', '.join(GEODESICS)}, got {geodesics!r}")
        if geodesics == "exact":
            require_exact_geodesics()
            _check_manifold(target)  # before a run whose evaluation would fail
        self.target = target
        self.geodesics = geodesics
        self.scale = float(np.sqrt(target.area))
        self._graph = None
        self._exact = None
        self._distance: dict[tuple[int, int], tuple[float, float]] = {}

    @property
    def graph(self) -> sp.csr_matrix:
        if self._graph is None:
            self._graph = unfolded_edge_graph(self.target)
        return self._graph

    def errors(self, correspondence: np.ndarray, truth: GroundTruth, cap: float | None = None) -> np.ndarray:
        """Normalised geodesic error per ground-truth point (in `truth.pairs` order; `truth.per_vertex`
        gives them per source vertex): inf where it exceeds `cap` when a cap is given, and where the
        map leaves the point's source vertex unmapped (-1)."""
        correspondence = np.asarray(correspondence)
        if len(correspondence) != len(truth.targets):
            raise GroundTruthError(f"ground truth covers {len(truth.targets)} source vertices, "
                                   f"the map {len(correspondence)}")
        sources, targets = truth.pairs
        found = correspondence[sources]
        result = np.where(found == targets, 0.0, np.inf)
        wrong = np.flatnonzero((found != targets) & (found >= 0))
        if len(wrong):
            if cap is None and self.geodesics == "graph":  # most wrong matches lie within the curve's reach:
                # a short search finds them (an exact search stops at its farthest target anyway)
                self._pair_distances(targets[wrong], found[wrong], float(CURVE_THRESHOLDS[-1]))
            result[wrong] = self._pair_distances(targets[wrong], found[wrong], cap) / self.scale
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
        found = self._graph_distances(wanted, limit)
        if self.geodesics == "exact":
            found = self._exact_distances(wanted, limit, found)
        for pair, value in found.items():
            self._distance[pair] = (value, limit)
        values = np.array([self._distance[pair][0] for pair in pairs])
        return np.where(values <= limit, values, np.inf)

    def _graph_distances(self, wanted: dict[int, list[int]], limit: float) -> dict[tuple[int, int], float]:
        found = {}
        chunks = np.array(sorted(wanted), dtype=np.int64)
        for start in range(0, len(chunks), DISTANCE_BATCH):
            chunk = chunks[start:start + DISTANCE_BATCH]
            table = dijkstra(self.graph, directed=False, indices=chunk, limit=limit)
            for row, s in enumerate(chunk.tolist()):
                for t in wanted[s]:
                    found[(s, t)] = float(table[row, t])
        return found

    def _exact_distances(self, wanted: dict[int, list[int]], limit: float,
                         graph: dict[tuple[int, int], float]) -> dict[tuple[int, int], float]:
        """The exact distances; the graph's, paths on the surface, bound them from above, which bounds each
        propagation (unbounded, one takes ~0.3 s on a 5k-vertex mesh; bounded by a near match's, ~3 ms).
        Where pygeodesic finds no path or a longer one (through a vertex where two sheets touch, which
        it does not cross), the graph's stands."""
        algorithm, index = self._exact_algorithm()
        found = {}
        for s in sorted(wanted):
            reach = max(min(graph[(s, t)], limit) for t in wanted[s])
            reach = reach * (1 + 1e-9) + 1e-12 * self.scale if np.isfinite(reach) else 1e100  # float rounding
            on_surface = [t for t in wanted[s] if index[t] >= 0]
            values = {}
            if index[s] >= 0 and on_surface:
                try:
                    distances, _ = algorithm.geodesicDistances(np.array([index[s]], dtype=np.int32),
                                                               index[on_surface].astype(np.int32), reach)
                except OverflowError:  # its "best source" of a target it cannot reach is garbage
                    distances = np.full(len(on_surface), np.inf)
                values = dict(zip(on_surface, np.asarray(distances, dtype=np.float64).tolist()))
            for t in wanted[s]:
                value = min(values.get(t, np.inf), graph[(s, t)])
                # Beyond the limit a value may be an overestimate of a stopped search: inf, as Dijkstra's.
                found[(s, t)] = value if value <= limit else np.inf
        return found

    def _exact_algorithm(self):
        """pygeodesic's exact algorithm on the target's faces and the vertices they use (it refuses
        others), and each vertex's index in it (-1: in no face)."""
        if self._exact is None:
            from pygeodesic.geodesic import PyGeodesicAlgorithmExact

            faces = self.target.faces
            used = np.unique(faces)
            index = np.full(self.target.n_vertices, -1, dtype=np.int64)
            index[used] = np.arange(len(used))
            self._exact = (PyGeodesicAlgorithmExact(np.ascontiguousarray(self.target.vertices[used], dtype=np.float64),
                                                    np.ascontiguousarray(index[faces], dtype=np.int32)), index)
        return self._exact


def _check_manifold(mesh: Mesh) -> None:
    """GeodesicsError for a mesh with an edge of more than two faces: pygeodesic crashes the process on it."""
    _, per_edge = np.unique(np.sort(mesh.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0,
                            return_counts=True)
    if (per_edge > 2).any():
        raise GeodesicsError(f"{mesh.label}: exact geodesics need a manifold mesh, {int((per_edge > 2).sum())} "
                             "edges are shared by more than two faces (use the default geodesics)")


def accuracy_curve(errors: np.ndarray, thresholds: np.ndarray = CURVE_THRESHOLDS) -> np.ndarray:
    """Fraction of the ground-truth points (nan: none) whose error is <= each threshold."""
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


def describe_mean_error(mean_error: float | None) -> str:
    """The mean error as the field quotes it: x100 (of sqrt(target area))."""
    if mean_error is None:
        return "mean geodesic error unknown (source vertices unmapped)"
    return f"mean geodesic error {100 * mean_error:.2f} (x100)"


def ground_truth_files(spec: str | None, references: Sequence[str] | None,
                       vts: Sequence[str] | None = None) -> list[str]:
    """The files a ground truth named as for `load_ground_truth` reads (none for "identity")."""
    return [*([spec] if spec and spec != "identity" else []), *(references or ()), *(vts or ())]


def load_ground_truth(spec: str | None, references: Sequence[str] | None, n_source: int, n_target: int,
                      vts: Sequence[str] | None = None, *, index_base: int | None = None,
                      variable: str | None = None) -> GroundTruth | None:
    """The ground truth named on a command line: "identity", a map file (--gt, read with `index_base`
    and `variable`, see read_correspondence), TOPKIDS reference files (--gt-refs) or a pair of .vts
    files (--gt-vts)."""
    given = [flag for flag, value in (("--gt", spec), ("--gt-refs", references), ("--gt-vts", vts)) if value]
    if len(given) > 1:
        raise GroundTruthError(f"give one ground truth: {' or '.join(given)}, not both")
    if vts:
        if len(vts) != 2:
            raise GroundTruthError(f"--gt-vts takes two files (SRC.vts TGT.vts), got {len(vts)}")
        return ground_truth_from_vts(vts[0], vts[1], n_source, n_target)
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


def _with_a_known_vertex(truth: GroundTruth, files: list[str]) -> GroundTruth:
    """The ground truth, or GroundTruthError naming its files when it knows no vertex's target
    (an accuracy of nothing: nan%, and a report that could not be written)."""
    if truth.n_known == 0:
        raise GroundTruthError(f"{', '.join(map(str, files))}: gives no source vertex a known target "
                               "(every entry is -1, 'none')")
    return truth
