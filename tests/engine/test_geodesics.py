"""Local geodesic distances against known distances: a plane and a sphere."""

import numpy as np
import pytest
import trimesh
from scipy.sparse.csgraph import dijkstra

from gem_viewer.engine.geodesics import edge_graph, local_geodesics
from gem_viewer.engine.mesh import mesh_from_arrays


def _jittered_plane(n=40, jitter=0.2, seed=0):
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


def _relative_errors(balls, truth, rows_mask):
    rows = np.repeat(np.arange(len(balls.indices)), balls.size).reshape(balls.indices.shape)
    ok = (balls.indices >= 0) & rows_mask[rows]
    true = truth(rows[ok], balls.indices[ok])
    nonzero = true > 1e-6
    return (balls.distances[ok][nonzero] - true[nonzero]) / true[nonzero]


def test_plane_distances_are_nearly_exact_and_much_better_than_dijkstra():
    mesh = _jittered_plane()
    vertices = mesh.vertices
    interior = np.all((vertices[:, :2] > 9) & (vertices[:, :2] < 30), axis=1)  # balls stay inside the square
    balls = local_geodesics(mesh, 120)
    euclidean = lambda a, b: np.linalg.norm(vertices[a] - vertices[b], axis=1)
    errors = _relative_errors(balls, euclidean, interior)
    assert errors.min() > -1e-9  # never shorter than the straight line
    assert np.mean(np.abs(errors)) < 0.01
    assert np.median(np.abs(errors)) < 0.002
    sources = np.flatnonzero(interior)[::23]
    table = dijkstra(edge_graph(mesh), indices=sources, limit=20.0)
    sub = balls.indices[sources]
    graph_distance = table[np.repeat(np.arange(len(sources)), balls.size).reshape(sub.shape), sub]
    true = euclidean(np.repeat(sources, balls.size), sub.ravel()).reshape(sub.shape)
    dijkstra_error = np.mean((graph_distance[true > 0] - true[true > 0]) / true[true > 0])
    assert dijkstra_error > 5 * np.mean(np.abs(errors))


def test_sphere_distances_match_great_circles():
    sphere = trimesh.creation.icosphere(subdivisions=4)
    mesh = mesh_from_arrays(np.asarray(sphere.vertices), np.asarray(sphere.faces))
    unit = mesh.vertices / np.linalg.norm(mesh.vertices, axis=1, keepdims=True)
    great_circle = lambda a, b: np.arccos(np.clip(np.sum(unit[a] * unit[b], axis=1), -1, 1))
    balls = local_geodesics(mesh, 30)
    errors = _relative_errors(balls, great_circle, np.ones(mesh.n_vertices, dtype=bool))
    # The mesh is inscribed in the sphere, so its geodesics are slightly shorter.
    assert np.mean(np.abs(errors)) < 0.005
    assert np.percentile(np.abs(errors), 99) < 0.02


def test_balls_are_sorted_start_with_the_vertex_and_hold_the_nearest(sample_shapes):
    source, _ = sample_shapes
    balls = local_geodesics(source.mesh, 30)
    assert balls.indices.shape == (source.n_vertices, 30)
    assert np.array_equal(balls.indices[:, 0], np.arange(source.n_vertices))
    assert np.all(balls.distances[:, 0] == 0)
    assert np.all(np.diff(balls.distances, axis=1) >= 0)
    assert np.array_equal(balls.radius, balls.distances[:, -1])
    looked_up = balls.lookup(np.arange(source.n_vertices), balls.indices[:, 7])
    assert np.array_equal(looked_up, balls.distances[:, 7])
    assert np.isnan(balls.lookup(np.array([0]), np.array([source.n_vertices - 1])))[0]


def test_small_components_give_padded_balls():
    sphere = trimesh.creation.icosphere(subdivisions=2)
    triangle_vertices = np.array([[5.0, 0, 0], [6.0, 0, 0], [5.0, 1.0, 0]])
    vertices = np.vstack([sphere.vertices, triangle_vertices])
    n = len(sphere.vertices)
    faces = np.vstack([sphere.faces, [[n, n + 1, n + 2]]])
    balls = local_geodesics(mesh_from_arrays(vertices, faces), 10)
    assert np.array_equal(np.sort(balls.indices[n, :3]), [n, n + 1, n + 2])
    assert np.all(balls.indices[n, 3:] == -1) and np.all(np.isinf(balls.distances[n, 3:]))
    assert np.all(balls.indices[:n] < n)


def test_ball_size_is_validated(sample_shapes):
    from gem_viewer.engine.errors import ParameterError

    with pytest.raises(ParameterError):
        local_geodesics(sample_shapes[0].mesh, 1)
