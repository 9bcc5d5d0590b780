"""Local geodesic distances against known distances: a plane and a sphere."""

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from gem_viewer.engine.geodesics import edge_graph, local_geodesics
from gem_viewer.engine.mesh import mesh_from_arrays
from tests.known_geodesics import jittered_plane, relative_errors, sphere


def test_plane_distances_are_nearly_exact_and_much_better_than_dijkstra():
    mesh = jittered_plane()
    vertices = mesh.vertices
    interior = np.all((vertices[:, :2] > 9) & (vertices[:, :2] < 30), axis=1)  # balls stay inside the square
    balls = local_geodesics(mesh, 120)
    euclidean = lambda a, b: np.linalg.norm(vertices[a] - vertices[b], axis=1)
    errors = relative_errors(balls, euclidean, interior)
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
    mesh, great_circle = sphere()
    balls = local_geodesics(mesh, 30)
    errors = relative_errors(balls, great_circle, np.ones(mesh.n_vertices, dtype=bool))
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
    ball_mesh, _ = sphere(subdivisions=2)
    triangle_vertices = np.array([[5.0, 0, 0], [6.0, 0, 0], [5.0, 1.0, 0]])
    vertices = np.vstack([ball_mesh.vertices, triangle_vertices])
    n = ball_mesh.n_vertices
    faces = np.vstack([ball_mesh.faces, [[n, n + 1, n + 2]]])
    balls = local_geodesics(mesh_from_arrays(vertices, faces), 10)
    assert np.array_equal(np.sort(balls.indices[n, :3]), [n, n + 1, n + 2])
    assert np.all(balls.indices[n, 3:] == -1) and np.all(np.isinf(balls.distances[n, 3:]))
    assert np.all(balls.indices[:n] < n)


def test_ball_size_is_validated(sample_shapes):
    from gem_viewer.engine.errors import ParameterError

    with pytest.raises(ParameterError):
        local_geodesics(sample_shapes[0].mesh, 1)


def test_balls_do_not_depend_on_batching_and_ties_go_to_the_lower_index(monkeypatch):
    from gem_viewer.engine import geodesics

    # A regular grid: many vertices at exactly equal distances from a source.
    side = 24
    grid = np.stack(np.meshgrid(np.arange(side, dtype=float), np.arange(side, dtype=float)), axis=-1).reshape(-1, 2)
    vertices = np.column_stack([grid, np.zeros(len(grid))])
    corner = (np.arange(side - 1)[:, None] * side + np.arange(side - 1)[None, :]).ravel()
    faces = np.vstack([np.column_stack([corner, corner + 1, corner + side]),
                       np.column_stack([corner + 1, corner + side + 1, corner + side])])
    mesh = mesh_from_arrays(vertices, faces)
    whole = local_geodesics(mesh, 40)
    monkeypatch.setattr(geodesics, "BATCH_SOURCES", 7)
    batched = local_geodesics(mesh, 40)
    assert np.array_equal(whole.indices, batched.indices) and np.array_equal(whole.distances, batched.distances)
    tied = whole.distances[:, 1:] == whole.distances[:, :-1]
    assert tied.sum() > mesh.n_vertices  # the grid does tie
    assert np.all(whole.indices[:, 1:][tied] > whole.indices[:, :-1][tied])
