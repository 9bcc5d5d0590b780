"""Meshes whose geodesic distances are known, for the geodesics tests and benchmarks/bench_geodesics.py."""

import numpy as np
import trimesh

from gem_viewer.engine.mesh import mesh_from_arrays


def jittered_plane(n=40, jitter=0.2, seed=0):
    """An n x n grid in the plane z = 0, vertices moved by up to `jitter` edge lengths and each
    square split along a random diagonal: its geodesic distance is the straight line."""
    rng = np.random.default_rng(seed)
    xs, ys = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float))
    vertices = np.c_[xs.ravel(), ys.ravel(), np.zeros(n * n)]
    vertices[:, :2] += rng.uniform(-jitter, jitter, (n * n, 2))
    faces = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, i * n + j + 1, (i + 1) * n + j, (i + 1) * n + j + 1
            faces += [[a, b, d], [a, d, c]] if rng.random() < 0.5 else [[a, b, c], [b, d, c]]
    return mesh_from_arrays(vertices, np.array(faces))


def relative_errors(balls, truth, rows_mask):
    """(computed - true) / true over the ball entries of the rows in `rows_mask`."""
    rows = np.repeat(np.arange(len(balls.indices)), balls.size).reshape(balls.indices.shape)
    ok = (balls.indices >= 0) & rows_mask[rows]
    true = truth(rows[ok], balls.indices[ok])
    nonzero = true > 1e-6
    return (balls.distances[ok][nonzero] - true[nonzero]) / true[nonzero]


def sphere(subdivisions: int = 4):
    """A unit icosphere and its great-circle distance (the mesh is inscribed: its geodesics are slightly shorter)."""
    shape = trimesh.creation.icosphere(subdivisions=subdivisions)
    mesh = mesh_from_arrays(np.asarray(shape.vertices), np.asarray(shape.faces))
    unit = mesh.vertices / np.linalg.norm(mesh.vertices, axis=1, keepdims=True)
    return mesh, lambda a, b: np.arccos(np.clip(np.sum(unit[a] * unit[b], axis=1), -1, 1))
