"""Ground truth (identity, map files, TOPKIDS references) and geodesic accuracy."""

import numpy as np
import pytest
import trimesh
from scipy.sparse.csgraph import dijkstra

from gem_viewer.engine.correspondence import write_correspondence
from gem_viewer.engine.evaluate import (CURVE_THRESHOLDS, Evaluator, GeodesicsError, GroundTruthError, accuracy_curve,
                                        ground_truth_from_references, identity_ground_truth, load_ground_truth,
                                        summarize, unfolded_edge_graph)
from gem_viewer.engine.geodesics import edge_graph
from gem_viewer.engine.mesh import mesh_from_arrays


def _sphere():
    sphere = trimesh.creation.icosphere(subdivisions=4)
    return mesh_from_arrays(np.asarray(sphere.vertices), np.asarray(sphere.faces))


def test_unfolded_graph_halves_the_edge_graph_overestimate_on_a_sphere():
    mesh = _sphere()
    unit = mesh.vertices / np.linalg.norm(mesh.vertices, axis=1, keepdims=True)
    sources = np.arange(0, mesh.n_vertices, 97)
    truth = np.arccos(np.clip(unit[sources] @ unit.T, -1, 1))
    far = truth > 0.3
    plain = dijkstra(edge_graph(mesh), indices=sources)
    unfolded = dijkstra(unfolded_edge_graph(mesh), indices=sources)
    plain_error = np.mean((plain[far] - truth[far]) / truth[far])
    unfolded_error = np.mean((unfolded[far] - truth[far]) / truth[far])
    assert unfolded_error < plain_error / 2
    assert unfolded_error < 0.04
    assert np.all(unfolded[far] >= truth[far] * 0.99)  # an inscribed mesh: only slightly shorter


def test_errors_curve_and_summary():
    mesh = _sphere()
    evaluator = Evaluator(mesh)
    truth = identity_ground_truth(mesh.n_vertices, mesh.n_vertices)
    correspondence = np.arange(mesh.n_vertices)
    neighbour = mesh.faces[0, 1]
    correspondence[mesh.faces[0, 0]] = neighbour
    errors = evaluator.errors(correspondence, truth)
    assert np.count_nonzero(errors) == 1
    edge = np.linalg.norm(mesh.vertices[mesh.faces[0, 0]] - mesh.vertices[neighbour])
    assert errors[mesh.faces[0, 0]] == pytest.approx(edge / np.sqrt(mesh.area))
    summary = summarize(errors)
    assert summary["accuracy_at_0"] == pytest.approx(1 - 1 / mesh.n_vertices)
    assert summary["curve"][-1] == 1.0 and len(summary["curve"]) == len(CURVE_THRESHOLDS) == 26
    # Beyond the cap an error is only known to be large.
    far = evaluator.errors(np.roll(correspondence, mesh.n_vertices // 2), truth, cap=0.01)
    assert np.isinf(far).any()
    assert summarize(far)["mean_error"] is None
    assert accuracy_curve(np.array([np.nan, 0.0, 0.5]), np.array([0.0, 0.25])).tolist() == [0.5, 0.5]


def test_topkids_references_compose_through_the_null_shape(tmp_path):
    # kid_i vertex -> null vertex; kid_j vertex -> null vertex (1-based files).
    source_ref, target_ref = tmp_path / "kid01_ref.txt", tmp_path / "kid02_ref.txt"
    source_ref.write_text("     1      3 \n     2      2 \n     3      5 \n")
    target_ref.write_text("1 2\n2 3\n3 3\n4 1\n")
    direct = ground_truth_from_references(source_ref, 3, 5)
    assert direct.targets.tolist() == [2, 1, 4]
    through = ground_truth_from_references(source_ref, 3, 4, target_ref)
    # null 3 <- kid_j 2 and 3 (lowest wins: 1); null 2 <- kid_j 1 (0); null 5 <- none.
    assert through.targets.tolist() == [1, 0, -1]
    assert through.n_known == 2


def test_load_ground_truth_from_the_command_line_forms(tmp_path):
    assert load_ground_truth(None, None, 4, 4) is None
    assert load_ground_truth("identity", None, 4, 4).targets.tolist() == [0, 1, 2, 3]
    path = tmp_path / "gt.txt"
    write_correspondence(path, np.array([3, 2, 1, 0]))
    assert load_ground_truth(str(path), None, 4, 4).targets.tolist() == [3, 2, 1, 0]
    with pytest.raises(GroundTruthError, match="same number of vertices"):
        load_ground_truth("identity", None, 4, 5)
    with pytest.raises(GroundTruthError, match="not both"):
        load_ground_truth("identity", [str(path)], 4, 4)


def test_exact_geodesics_give_the_straight_line_on_a_plane_where_the_graph_overestimates():
    pytest.importorskip("pygeodesic")
    from tests.known_geodesics import jittered_plane

    mesh = jittered_plane(n=25, jitter=0.0)  # a convex square: the geodesic is the straight line
    truth = identity_ground_truth(mesh.n_vertices, mesh.n_vertices)
    correspondence = np.arange(mesh.n_vertices)
    wrong = np.random.default_rng(0).choice(mesh.n_vertices, 40, replace=False)
    correspondence[wrong] = (wrong + 37) % mesh.n_vertices  # sent 1.5 rows on, or back from the far side
    straight = np.linalg.norm(mesh.vertices[correspondence] - mesh.vertices, axis=1) / np.sqrt(mesh.area)
    exact = Evaluator(mesh, geodesics="exact").errors(correspondence, truth)
    graph = Evaluator(mesh).errors(correspondence, truth)
    np.testing.assert_allclose(exact, straight, rtol=1e-9, atol=1e-12)
    assert np.all(graph >= exact * (1 - 1e-12)) and np.mean(graph[wrong] - exact[wrong]) > 0.001 * np.mean(exact[wrong])
    # The capped first pass and the uncapped second give what one uncapped search gives.
    capped = Evaluator(mesh, geodesics="exact")
    within = capped.errors(correspondence, truth, cap=0.1)
    assert np.all(np.isinf(within[straight > 0.1 + 1e-9]))
    np.testing.assert_allclose(within[straight < 0.099], straight[straight < 0.099], rtol=1e-9)
    np.testing.assert_allclose(capped.errors(correspondence, truth), straight, rtol=1e-9, atol=1e-12)


def test_unknown_geodesics_are_refused_in_one_line():
    with pytest.raises(GeodesicsError, match="geodesics must be one of graph, exact, got 'fast'"):
        Evaluator(_sphere(), geodesics="fast")


def test_exact_geodesics_on_awkward_meshes_keep_the_graphs_distance_or_refuse_in_one_line():
    """A vertex in no face, two sheets touching at a vertex (pygeodesic finds no path across it):
    the graph's distance stands. A non-manifold edge (pygeodesic would crash the process): refused."""
    pytest.importorskip("pygeodesic")
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0], [5, 5, 5]], dtype=float)
    bowtie = mesh_from_arrays(vertices, np.array([[0, 1, 2], [0, 3, 4]]))
    truth = identity_ground_truth(6, 6)
    correspondence = np.array([1, 0, 3, 2, 0, 5])
    exact = Evaluator(bowtie, "exact").errors(correspondence, truth)
    np.testing.assert_allclose(exact, Evaluator(bowtie).errors(correspondence, truth), rtol=1e-12)
    fan = mesh_from_arrays(vertices[:5], np.array([[0, 1, 2], [0, 1, 3], [0, 1, 4]]))
    with pytest.raises(GeodesicsError, match="exact geodesics need a manifold mesh, 1 edges are shared by more "
                                             "than two faces"):
        Evaluator(fan, "exact")
