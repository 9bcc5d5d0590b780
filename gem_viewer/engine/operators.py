"""Sparse operators of a mesh: adjacency, strict 2-ring, vertex areas."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .mesh import Mesh


def adjacency(mesh: Mesh) -> sp.csr_matrix:
    """Symmetric 0/1 adjacency of the triangle edges (no self loops)."""
    n = mesh.n_vertices
    edges = mesh.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    matrix = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n)).tocsr()
    matrix = matrix + matrix.T
    matrix.data[:] = 1.0
    matrix.setdiag(0)
    matrix.eliminate_zeros()
    matrix.sort_indices()
    return matrix


def strict_two_ring(adjacency_matrix: sp.csr_matrix) -> sp.csr_matrix:
    """0/1 matrix of the vertices exactly two hops away: ((A A > 0) - A - I) > 0."""
    n = adjacency_matrix.shape[0]
    reach = (adjacency_matrix @ adjacency_matrix).tocsr()
    reach.data[:] = 1.0
    ring = reach - adjacency_matrix - sp.identity(n, format="csr")
    ring.data = (ring.data > 0).astype(np.float64)
    ring.eliminate_zeros()
    ring.sort_indices()
    return ring.tocsr()


def corner_cotangents(mesh: Mesh) -> list[np.ndarray]:
    """The cotangent of each face's angle at corner 0, 1, 2 (0 where a face has no area)."""
    v, f = mesh.vertices, mesh.faces
    corners = [v[f[:, i]] for i in range(3)]
    cot = []
    for i in range(3):
        a = corners[(i + 1) % 3] - corners[i]
        b = corners[(i + 2) % 3] - corners[i]
        cross = np.linalg.norm(np.cross(a, b), axis=1)
        cot.append(np.divide(np.sum(a * b, axis=1), cross, out=np.zeros(len(f)), where=cross > 0))
    return cot


def cotangent_stiffness(mesh: Mesh) -> sp.csr_matrix:
    """The cotangent Laplacian's stiffness matrix (symmetric positive semi-definite, scale-free):
    the weight of edge (j, k) is half the sum of the cotangents of the angles opposite it."""
    n, f = mesh.n_vertices, mesh.faces
    cot = corner_cotangents(mesh)
    rows = np.concatenate([f[:, (i + 1) % 3] for i in range(3)])
    cols = np.concatenate([f[:, (i + 2) % 3] for i in range(3)])
    weights = np.concatenate(cot) / 2.0
    off = sp.coo_matrix((weights, (rows, cols)), shape=(n, n)).tocsr()
    off = off + off.T
    return (sp.diags(np.asarray(off.sum(axis=1)).ravel()) - off).tocsr()


def vertex_areas(mesh: Mesh) -> np.ndarray:
    """Mixed Voronoi areas (Meyer et al. 2003): Voronoi cells in acute triangles,
    a half or quarter of the area in obtuse ones, so that they sum to the mesh area."""
    v, f = mesh.vertices, mesh.faces
    corners = [v[f[:, i]] for i in range(3)]
    areas = np.zeros(mesh.n_vertices)
    face_area = mesh.face_areas
    # Squared length of the edge opposite each corner, and each corner's cotangent.
    opposite = [np.sum((corners[(i + 2) % 3] - corners[(i + 1) % 3]) ** 2, axis=1) for i in range(3)]
    cot = corner_cotangents(mesh)
    obtuse_at = [np.sum((corners[(i + 1) % 3] - corners[i]) * (corners[(i + 2) % 3] - corners[i]), axis=1) < 0
                 for i in range(3)]
    any_obtuse = obtuse_at[0] | obtuse_at[1] | obtuse_at[2]
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        voronoi = (opposite[k] * cot[k] + opposite[j] * cot[j]) / 8.0
        share = np.where(any_obtuse, np.where(obtuse_at[i], face_area / 2.0, face_area / 4.0), voronoi)
        np.add.at(areas, f[:, i], share)
    return areas
