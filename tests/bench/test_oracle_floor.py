"""benchmarks/oracle_floor.py: the surface projection and the similarity fit it rests on, and the perfect
map it builds on a real remeshed pair."""

import importlib.util

import numpy as np
import pytest
import trimesh

from ..conftest import DATASETS, REPO, dataset

_SPEC = importlib.util.spec_from_file_location("oracle_floor", REPO / "benchmarks" / "oracle_floor.py")
oracle_floor = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(oracle_floor)


def test_points_off_the_surface_project_onto_their_face(sample_shapes):
    mesh = sample_shapes[0].mesh
    corners = mesh.vertices[mesh.faces[::7]]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    offset = 0.01 * mesh.mean_edge_length
    points = corners.mean(axis=1) + offset * normals
    face, weights, distance = oracle_floor.closest_on_surface(mesh.vertices, mesh.faces, points)
    assert np.mean(face == np.arange(len(mesh.faces))[::7]) > 0.99  # a coplanar neighbour may tie
    np.testing.assert_allclose(distance, offset, rtol=1e-6)
    np.testing.assert_allclose(weights[face == np.arange(len(mesh.faces))[::7]], 1 / 3, atol=1e-6)


def test_a_moved_and_scaled_copy_is_fitted_back(sample_shapes):
    """Scaled and moved (what the remeshes are): fitted exactly; turned a little as well: the Procrustes
    rounds take most of what the boxes alone leave."""
    mesh = sample_shapes[0].mesh
    registration = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    moved = 0.37 * mesh.vertices + np.array([0.2, -1.0, 3.0])
    extent = np.ptp(moved, axis=0).max()
    assert np.abs(oracle_floor.fitted_registration(registration, moved) - moved).max() < 1e-9 * extent
    angle = np.radians(1.0)
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    turned = moved @ rotation.T
    boxes_only = np.abs(oracle_floor.fitted_registration(registration, turned, rounds=0) - turned).max()
    fitted = np.abs(oracle_floor.fitted_registration(registration, turned) - turned).max()
    assert fitted < boxes_only / 3


@pytest.mark.dataset
def test_the_perfect_map_of_a_remeshed_pair_is_near_but_not_at_zero():
    dataset("FAUST", "tr_reg_000.off")
    dataset("FAUST_r", "tr_reg_004.off")
    from gem_viewer.engine.evaluate import Evaluator, ground_truth_from_vts

    mapping, mesh_m, mesh_n, distance = oracle_floor.oracle_map(DATASETS, "000", "004")
    assert np.median(distance) < 0.05 * mesh_m.mean_edge_length  # each remesh lies on its registration
    corres = DATASETS / "FAUST_r" / "corres"
    truth = ground_truth_from_vts(corres / "tr_reg_000.vts", corres / "tr_reg_004.vts", mesh_m.n_vertices,
                                  mesh_n.n_vertices)
    errors = Evaluator(mesh_n).errors(mapping, truth)
    assert 0.004 < errors.mean() < 0.01 and np.mean(errors == 0) > 0.5
