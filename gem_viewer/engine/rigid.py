"""Local rigid fits: an extrinsic landmark test and re-placement for near-isometric pairs.

Not in the paper. A map that is right around a source vertex carries the vertex's
nearest geodesic neighbours onto the target by nearly a rigid motion: poses bend at
joints, but a handful of neighbours moves as one piece. A patch that slid by a vertex
or two, the typical error of the 2-hop step on shapes that share vertices but not
triangulations (SCAPE), keeps its distances, so the LMD (which compares the map with
itself) passes it; but a slid patch's images are the neighbours' *neighbours*, whose
offsets vary with the irregular triangulation, and no rigid motion fits them. The
residual of the fit, in mean target edge lengths, tells the two apart (the landmark
test). To put a vertex back, its well-placed neighbours are fitted again, the nearest
weighing most, with a small affine correction on top of the rigid motion (skin
stretches by up to a third between SCAPE poses); the vertex goes where that carries it,
snapped to the nearest target vertex: with its neighbours right, 98% of SCAPE vertices
land on their true vertex (97.6% with the rigid motion alone, measured on a tuning pair).

Everything here reads positions and geodesic neighbourhoods only, never vertex
indices as such: shuffling a mesh's vertices shuffles the result with them.
"""

from __future__ import annotations

import copy
from typing import Callable

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .errors import Cancelled
from .geodesics import LocalGeodesics
from .matching import fill_nearest_free, take_greedily
from .mesh import Mesh

MIN_ANCHORS = 4  # a rigid motion from fewer, nearly coplanar points is not determined well enough
DISTANCE_POWER = 2  # re-placement fits weigh each anchor by 1 / (geodesic distance)^2
AFFINE_RIDGE = 0.01  # pull of the affine correction towards none (per unit weight; edge-length units)
SNAP_CANDIDATES = 16  # nearest target vertices considered for a re-placed source vertex
# Edge lengths: a prediction this close to a vertex names it surely (on SCAPE dev pairs 0.3 kept 82% right
# of the sure vertices where 0.5 kept 73%, and ended 1.1 points higher; 0.2 reached too little).
SURE_LANDING = 0.3
# The first passes of an iteration whose fits the next iteration looks up (on SCAPE, the same pass
# of the next iteration takes over half the first pass's fits, 38% and 27% of the next two's, 12% of later ones').
MEMO_PASSES = 3


class RigidFrame:
    """The two shapes' positions in common units and what the fits need of them.

    Source positions are scaled by sqrt(target area / source area), so that shapes of
    one class in other units still fit rigidly; residuals are in mean target edge lengths.
    """

    def __init__(self, mesh_m: Mesh, mesh_n: Mesh, balls_m: LocalGeodesics):
        scale = float(np.sqrt(mesh_n.area / mesh_m.area)) if mesh_m.area > 0 and mesh_n.area > 0 else 1.0
        self.source = mesh_m.vertices * scale
        self.target = mesh_n.vertices
        self.neighbours = balls_m.indices[:, 1:]  # the ball without the vertex itself, nearest first
        self.distances = balls_m.distances[:, 1:] * scale
        self.tree = cKDTree(self.target)
        self.unit = mesh_n.mean_edge_length
        self.faces = mesh_m.faces
        self.normals = mesh_n.vertex_normals
        # Per `place`: (size, map, residuals, carried positions, nearest mapped neighbours) of the last call.
        self._last_fits: dict[bool, tuple] = {}
        self.placements: dict[int, Placements] = {}  # the last Placements of each of the first MEMO_PASSES passes
        self.incidence = sp.csr_matrix((np.ones(self.faces.size), (self.faces.ravel(), np.repeat(
            np.arange(len(self.faces)), 3))), shape=(len(self.source), len(self.faces)))  # vertex x face
        self._faces_per_vertex = np.diff(self.incidence.indptr)
        # Every place a vertex holds in the balls, grouped by vertex: (ball's vertex, position in it).
        width, held = self.neighbours.shape[1], self.neighbours.ravel()
        places = np.argsort(held, kind="stable")[np.count_nonzero(held < 0):]  # the padding (-1) sorts first
        self._held_from = np.concatenate([[0], np.cumsum(np.bincount(held[places], minlength=len(self.source)))])
        self._held_in, self._held_at = (places // width).astype(np.int32), (places % width).astype(np.int32)

    def fit(self, vertices: np.ndarray, mapping: np.ndarray, anchors: np.ndarray, size: int, *,
            place: bool = False, cancel: Callable[[], bool] | None = None,
            reads: tuple[np.ndarray, np.ndarray] | None = None, positions: np.ndarray | None = None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Fit, for each of `vertices`, the rigid motion that carries its `size` nearest anchor
        neighbours onto their images. Returns (fitted: bool per vertex, residual of each fit in
        edge lengths, with `place` the position each fitted vertex is carried to: from a fit
        weighted by closeness, with the affine correction; and per vertex the position in its
        ball of the farthest anchor it read, the ball's width where it has fewer than `size`).
        `reads`: the vertices' nearest anchors as `nearest_anchors` gives them, when known.
        `positions`: (n_source, 3) where each source vertex's image is, in place of its target vertex."""
        from .kernels import rigid_fits  # numba: loaded only where it runs

        if cancel is not None and cancel():
            raise Cancelled("cancelled")
        nearest, weights = self.nearest_anchors(vertices, anchors, size) if reads is None else reads
        reach = np.where(weights[:, -1], nearest[:, -1], self.neighbours.shape[1])
        fitted = weights.sum(axis=1) >= MIN_ANCHORS
        images = self.target[mapping] if positions is None else positions
        residual, predicted = rigid_fits(self.source, np.ascontiguousarray(images), self.neighbours, self.distances,
                                         np.ascontiguousarray(vertices[fitted], dtype=np.int64), nearest[fitted],
                                         weights[fitted], self.unit, place, DISTANCE_POWER, AFFINE_RIDGE)
        return fitted, residual, predicted, reach

    def residuals(self, mapping: np.ndarray, size: int, cancel: Callable[[], bool] | None = None) -> np.ndarray:
        """The landmark test: each source vertex's fit residual under the map (inf where too
        few neighbours are mapped to fit).

        A residual reads the images of the vertex's `size` nearest mapped neighbours only; as
        long as the same vertices are mapped, those neighbours stay the same, and the next call
        refits only the vertices one of whose neighbours has a new image (the 2-hop step moves
        ~6% of SCAPE's vertices per iteration: about half the vertices are refitted)."""
        return self._mapped_fits(mapping, size, False, cancel)[0]

    def _mapped_fits(self, mapping: np.ndarray, size: int, place: bool, cancel: Callable[[], bool] | None
                     ) -> tuple[np.ndarray, np.ndarray | None]:
        """(residuals, with `place` where each fit carries its vertex: nan where not fitted) of every
        source vertex's fit of its `size` nearest mapped neighbours, refitting only the vertices
        whose neighbours' images changed since the last call with the same `place` (`residuals`)."""
        mapped = mapping >= 0
        vertices = np.arange(len(mapping))
        last = self._last_fits.get(place)
        if last is not None and last[0] == size and np.array_equal(last[1] >= 0, mapped):
            _, last_mapping, last_residuals, last_carried, chosen = last
            vertices = vertices[(mapping != last_mapping)[chosen].any(axis=1)]
            residuals = last_residuals.copy()
            residuals[vertices] = np.inf
            carried = None if last_carried is None else last_carried.copy()
        else:
            chosen = self._nearest_mapped(mapped, size)
            residuals = np.full(len(mapping), np.inf)
            carried = np.full((len(mapping), 3), np.nan) if place else None
        fitted, residual, placed, _ = self.fit(vertices, mapping, mapped, size, place=place, cancel=cancel)
        residuals[vertices[fitted]] = residual
        if place:
            carried[vertices] = np.nan
            carried[vertices[fitted]] = placed
        self._last_fits[place] = (size, mapping.copy(), residuals.copy(), None if carried is None else carried.copy(),
                                  chosen)
        return residuals, carried

    def nearest_anchors(self, vertices: np.ndarray, anchors: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
        """Per vertex of `vertices`, the positions in its ball of its `size` nearest anchor neighbours
        (then, where it has fewer, its nearest other positions), and whether each is an anchor."""
        from .kernels import nearest_anchors  # numba: loaded only where it runs

        return nearest_anchors(self.neighbours, np.ascontiguousarray(vertices, dtype=np.int64),
                               np.ascontiguousarray(anchors, dtype=np.bool_), min(size, self.neighbours.shape[1]))

    def balls_holding(self, vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where `vertices` are in the balls: (the ball's vertex, the position in its ball), one per place."""
        starts = self._held_from[vertices]
        counts = self._held_from[vertices + 1] - starts
        index = np.repeat(starts - np.cumsum(counts) + counts, counts) + np.arange(counts.sum())
        return self._held_in[index], self._held_at[index]

    def _nearest_mapped(self, mapped: np.ndarray, size: int) -> np.ndarray:
        """Per source vertex, its `size` nearest mapped neighbours (itself where there are fewer)."""
        vertices = np.arange(len(mapped))
        nearest, usable = self.nearest_anchors(vertices, mapped, size)
        return np.where(usable, np.take_along_axis(self.neighbours, nearest, axis=1), vertices[:, None])

    def replace(self, mapping: np.ndarray, anchors: np.ndarray, kept: np.ndarray, size: int, threshold: float,
                cancel: Callable[[], bool] | None = None, reuse: "Placements | None" = None, winding: int = 1
                ) -> tuple[np.ndarray, np.ndarray, "Placements"]:
        """Re-place the vertices that are neither anchors nor `kept`: each goes to the target vertex nearest
        to where its anchor neighbours' rigid motion carries it, in order of that distance
        plus the fit's residual (the surest first), among the targets anchors do not use.
        Vertices with too few anchor neighbours, and those whose candidates are all taken,
        keep their target when it is still free; the rest share the free targets left, nearest first.

        Also returns which vertices were placed surely: a fit within `threshold` that lands
        within SURE_LANDING of the chosen vertex and folds none of its faces (read with
        `winding`, see `folds`), which anchor a next pass; and the fits, for `reuse` by a next
        pass whose anchors include these with their images (which may take them over in place)."""
        fixed = anchors | kept
        movable = np.flatnonzero(~fixed)
        fits = Placements.of(self, movable, mapping, anchors, size, reuse, cancel)
        fitted, residual, predicted = fits.fitted[movable], fits.residual[movable], fits.predicted[movable]
        residual, predicted = residual[fitted], predicted[fitted]
        taken = np.zeros(len(self.target), dtype=bool)
        taken[mapping[fixed]] = True
        sources = movable[fitted]
        cost = fits.snap_distance[sources] / self.unit + residual[:, None]
        candidates = fits.snap_candidates[sources]
        rows, cols = candidates.ravel(), np.repeat(sources, candidates.shape[1])
        open_rows = ~taken[rows]
        rows, cols, cost = rows[open_rows], cols[open_rows], cost.ravel()[open_rows]
        order = np.argsort(cost)
        if (np.diff(cost[order]) == 0).any():  # exact ties (measure zero) by target index
            order = np.lexsort((rows, cost))
        updated = np.full(len(mapping), -1, dtype=np.int64)
        updated[fixed] = mapping[fixed]
        col_of_row = np.full(len(self.target), -1, dtype=np.int64)
        col_of_row[mapping[fixed]] = np.flatnonzero(fixed)
        take_greedily(rows[order], cols[order], updated, col_of_row)
        placed = updated[sources] >= 0
        landing = np.linalg.norm(self.target[updated[sources[placed]]] - predicted[placed], axis=1) / self.unit
        sure = np.zeros(len(mapping), dtype=bool)
        sure[sources[placed]] = (landing < SURE_LANDING) & (residual[placed] < threshold)
        # Left over: keep the old target if nobody took it, else the nearest free one.
        left = np.flatnonzero(updated < 0)
        keep = left[col_of_row[mapping[left]] < 0]
        keep = keep[np.unique(mapping[keep], return_index=True)[1]]
        updated[keep] = mapping[keep]
        col_of_row[mapping[keep]] = keep
        fill_nearest_free(updated, col_of_row, self.target[mapping], self.target)
        candidates = np.flatnonzero(sure)
        sure[candidates[self.folded(updated, winding, candidates)]] = False
        return updated, sure, fits

    def sampling_gap(self, mapping: np.ndarray, size: int, cancel: Callable[[], bool] | None = None) -> float:
        """The median distance, in edge lengths, from where the fit of each source vertex's `size`
        nearest neighbours carries it to the nearest target vertex. Shapes that share their
        sampling (one template in two poses, or a mesh and its refinement) put those points on
        vertices wherever the map is right; shapes meshed apart put them between vertices."""
        carried = self._mapped_fits(mapping, size, True, cancel)[1]
        carried = carried[~np.isnan(carried[:, 0])]
        return float(np.median(self.tree.query(carried)[0]) / self.unit) if len(carried) else 0.0

    def residuals_and_landing(self, mapping: np.ndarray, size: int, cancel: Callable[[], bool] | None = None
                              ) -> tuple[np.ndarray, np.ndarray]:
        """`residuals`, and per source vertex whether the same fit of its neighbours carries it
        within SURE_LANDING of its own image, from one fit (refitted as `residuals` is). The
        residual reads the neighbours only; a vertex slid off a right neighbourhood (a
        re-placement snapped to the wrong one of two close target vertices) passes it but does
        not land on its image."""
        residuals, carried = self._mapped_fits(mapping, size, True, cancel)
        with np.errstate(invalid="ignore"):  # nan where not fitted: does not land
            lands = np.linalg.norm(self.target[mapping] - carried, axis=1) < SURE_LANDING * self.unit
        return residuals, lands & (mapping >= 0)

    def folds(self, mapping: np.ndarray) -> tuple[int, np.ndarray]:
        """The map's winding and the source vertices it folds (`folded`), every face read once.
        The winding is 1 when most faces land facing the way the target's surface does (their
        normal with the target's normals at their corners), -1 when most face into it: a source
        wound the other way round than the target, which `folded` then reads the other way round."""
        facing = self._facing(mapping)
        winding = _winding(facing)
        return winding, self.incidence @ (winding * facing <= 0) > 0  # nan (an unmapped corner): not <= 0

    def turned_faces(self, mapping: np.ndarray) -> float:
        """The fraction of the mapped faces whose image faces against most of the others (the
        map's winding, as `folds` reads it; a degenerate image, two corners on one vertex, faces
        neither way): a few percent where the map keeps the surface's orientation (either way
        round), a third and more where a part of the shape is mapped mirror-wise, its faces
        turned over."""
        facing = self._facing(mapping)
        facing = facing[np.isfinite(facing)]
        return min(np.count_nonzero(facing < 0), np.count_nonzero(facing > 0)) / max(1, len(facing))

    def turned_around(self, mapping: np.ndarray, size: int) -> np.ndarray:
        """Per source vertex, the share of turned faces (facing against the map's winding) around it:
        each vertex's share of its own faces, averaged over the vertex and its `size` nearest
        neighbours. A few percent where the map keeps the surface's orientation; near half and more
        where a region is mapped mirror-wise, even where its faces' share over the whole map is low."""
        facing = self._facing(mapping)
        turned = self.incidence @ (_winding(facing) * facing < 0) / np.maximum(self._faces_per_vertex, 1)
        return (turned + self.in_ball(turned, size, 0.0).sum(axis=1)) / (
            1 + np.count_nonzero(self.neighbours[:, :size] >= 0, axis=1))

    def in_ball(self, values: np.ndarray, size: int, padding) -> np.ndarray:
        """(n, size) the `values` of each source vertex's `size` nearest neighbours, `padding` where its
        ball has fewer."""
        around = self.neighbours[:, :size]
        return np.where(around >= 0, values[np.maximum(around, 0)], padding)

    def folded(self, mapping: np.ndarray, winding: int, vertices: np.ndarray | None = None) -> np.ndarray:
        """Per source vertex (of `vertices`, default all): the map folds one of its faces, i.e.
        carries it onto a triangle that faces into the target (or onto a degenerate one). A right
        map folds almost none (0.2-0.3% of the faces on SCAPE dev pairs), a scrambled patch a
        third of them. Faces with an unmapped corner fold nothing."""
        from .kernels import folded_vertices  # numba: loaded only where it runs

        vertices = np.arange(len(self.source)) if vertices is None else vertices
        return folded_vertices(self.incidence.indptr, self.incidence.indices, self.faces,
                               np.ascontiguousarray(mapping, dtype=np.int64), self.target, self.normals, winding,
                               np.ascontiguousarray(vertices, dtype=np.int64))

    def _facing(self, mapping: np.ndarray) -> np.ndarray:
        """Per source face: its image's normal dotted with the target's normals at the image's
        corners (nan where a corner is unmapped)."""
        from .kernels import faces_facing  # numba: loaded only where it runs

        return faces_facing(self.faces, np.ascontiguousarray(mapping, dtype=np.int64), self.target, self.normals)


def _winding(facing: np.ndarray) -> int:
    """1 when most mapped faces land facing the way the target's surface does, else -1."""
    return -1 if 2 * np.count_nonzero(facing < 0) > np.count_nonzero(np.isfinite(facing)) else 1


class Placements:
    """The re-placement fits of a pass, per source vertex: whether it could be fitted, the
    residual, where it is carried, and the target vertices nearest to that (SNAP_CANDIDATES,
    nearest first, with their distances; rows of vertices not fitted are not read). A fit
    reads only the `size` nearest anchors in the vertex's ball and their images, so a next
    pass, whose anchors are these plus the vertices placed surely (their images fixed from
    then on), refits only the vertices with a new anchor nearer than the farthest they read
    (`reach`; a third of the refits on SCAPE had a new anchor in the ball beyond it).

    Each row also keeps what its fit read (`read_at`, `read_weights`: the positions in the
    ball and which are anchors; `read_images`: their images): the same pass of the next
    iteration takes a fit over wherever it would read the same, as the 2-hop step and the
    landmark test move only part of the map (on SCAPE, half the first passes' fits)."""

    _ARRAYS = ("fitted", "residual", "predicted", "snap_candidates", "snap_distance", "reach",
               "recorded", "read_at", "read_weights", "read_images")

    def __init__(self, anchors: np.ndarray, n_vertices: int, n_targets: int, size: int, pass_index: int):
        self.anchors = anchors.copy()
        self.pass_index = pass_index
        self.fitted = np.zeros(n_vertices, dtype=bool)
        self.residual = np.full(n_vertices, np.inf)
        self.predicted = np.zeros((n_vertices, 3))
        count = min(SNAP_CANDIDATES, n_targets)
        self.snap_candidates = np.zeros((n_vertices, count), dtype=np.int64)
        self.snap_distance = np.zeros((n_vertices, count))
        self.reach = np.zeros(n_vertices, dtype=np.int64)
        self.recorded = np.zeros(n_vertices, dtype=bool)  # the row holds a fit and what it read
        self.read_at = np.zeros((n_vertices, size), dtype=np.int64)
        self.read_weights = np.zeros((n_vertices, size), dtype=bool)
        self.read_images = np.zeros((n_vertices, size), dtype=np.int64)

    @staticmethod
    def bytes_per_vertex(size: int) -> int:
        return 1 + 8 + 24 + 16 * SNAP_CANDIDATES + 8 + 1 + 17 * size

    def continued(self, anchors: np.ndarray, pass_index: int) -> "Placements":
        """These fits as the start of pass `pass_index`'s, on `anchors`: taken over in place when
        no next iteration looks them up (MEMO_PASSES), else copied."""
        fits = self if self.pass_index >= MEMO_PASSES else copy.copy(self)
        if fits is not self:
            for name in self._ARRAYS:
                setattr(fits, name, getattr(self, name).copy())
        fits.anchors, fits.pass_index = anchors.copy(), pass_index
        return fits

    @classmethod
    def of(cls, frame: RigidFrame, movable: np.ndarray, mapping: np.ndarray, anchors: np.ndarray, size: int,
           reuse: "Placements | None", cancel: Callable[[], bool] | None) -> "Placements":
        pass_index = 0 if reuse is None else reuse.pass_index + 1
        stale = movable
        if reuse is not None and not (reuse.anchors & ~anchors).any():
            ball, position = frame.balls_holding(np.flatnonzero(anchors & ~reuse.anchors))
            changed = np.zeros(len(mapping), dtype=bool)
            changed[ball[position < reuse.reach[ball]]] = True
            stale = movable[changed[movable]]
            fits = reuse.continued(anchors, pass_index)
        else:
            fits = cls(anchors, len(mapping), len(frame.target), size, pass_index)
        nearest, weights = frame.nearest_anchors(stale, anchors, size)
        images = mapping[np.maximum(frame.neighbours[stale[:, None], nearest], 0)]
        earlier = frame.placements.get(fits.pass_index)
        if earlier is not None:
            same = earlier.recorded[stale] & (earlier.read_at[stale] == nearest).all(axis=1) & \
                (earlier.read_weights[stale] == weights).all(axis=1) & (earlier.read_images[stale] == images).all(axis=1)
            for name in cls._ARRAYS:
                getattr(fits, name)[stale[same]] = getattr(earlier, name)[stale[same]]
            stale, nearest, weights, images = stale[~same], nearest[~same], weights[~same], images[~same]
        fitted, residual, predicted, reach = frame.fit(stale, mapping, anchors, size, place=True, cancel=cancel,
                                                       reads=(nearest, weights))
        fits.reach[stale], fits.fitted[stale] = reach, fitted
        fits.recorded[stale], fits.read_at[stale], fits.read_weights[stale], fits.read_images[stale] = \
            True, nearest, weights, images
        done = stale[fitted]
        fits.residual[done], fits.predicted[done] = residual, predicted
        count = fits.snap_candidates.shape[1]
        distance, candidates = frame.tree.query(predicted, k=count)
        fits.snap_distance[done], fits.snap_candidates[done] = distance.reshape(-1, count), candidates.reshape(-1, count)
        if fits.pass_index < MEMO_PASSES:
            frame.placements[fits.pass_index] = fits
        return fits
