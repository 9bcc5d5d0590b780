"""Shuffled copies of a mesh: the check that a matcher is blind to vertex order.

Benchmark shapes of one class come with the same vertex order (TOSCA, SCAPE, FAUST: the
ground truth is "vertex i <-> i"), so anything that favours equal or nearby indices
looks like accuracy. A copy whose vertices, faces and face corners come in a random order
(the same surface, orientation kept) takes that cue away; the ground truth is permuted
with it.
"""

from __future__ import annotations

import numpy as np

from ..engine.evaluate import GroundTruth
from ..engine.mesh import Mesh, mesh_from_arrays


def shuffled_mesh(mesh: Mesh, seed: int) -> tuple[Mesh, np.ndarray]:
    """The mesh with its vertices, faces and each face's corners (cyclically) in a random
    order drawn from `seed`; and `new_index`, the new index of each old vertex."""
    rng = np.random.default_rng(seed)
    new_index = rng.permutation(mesh.n_vertices)
    vertices = np.empty_like(mesh.vertices)
    vertices[new_index] = mesh.vertices
    faces = new_index[mesh.faces][rng.permutation(mesh.n_faces)]
    shift = rng.integers(0, 3, size=len(faces))
    faces = np.take_along_axis(faces, (np.arange(3)[None, :] + shift[:, None]) % 3, axis=1)
    copy = mesh_from_arrays(vertices, faces, name=f"{mesh.name} (shuffled, seed {seed})")
    return copy, new_index


def shuffled_truth(truth: GroundTruth, new_index: np.ndarray, seed: int) -> GroundTruth:
    """Ground truth into a target shuffled by `shuffled_mesh` (unknown entries stay -1)."""
    targets = np.where(truth.targets >= 0, new_index[np.maximum(truth.targets, 0)], -1)
    points = None if truth.points is None else (truth.points[0], new_index[truth.points[1]])
    return GroundTruth(targets, f"{truth.description}, target shuffled (seed {seed})", points)
