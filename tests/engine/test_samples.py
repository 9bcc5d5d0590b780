"""The bundled sample meshes: reproducible, valid, and with the ground truth they claim."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from gem_viewer.engine.correspondence import read_correspondence
from gem_viewer.engine.mesh import load_mesh
from gem_viewer.samples.creature import build_creature, write_samples
from gem_viewer.samples import ASSETS_DIR, SAMPLE_PAIRS, sample_pair

FILES = ("README.md", "creature_a.off", "creature_b.off", "creature_glued.off", "creature_glued_to_a.txt")


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    out = tmp_path_factory.mktemp("samples")
    return out, write_samples(out)


@pytest.fixture(scope="module")
def creature():
    return build_creature()


@pytest.fixture(scope="module")
def meshes():
    return {name: load_mesh(ASSETS_DIR / f"creature_{name}.off") for name in ("a", "b", "glued")}


def closed_manifold_genus(faces: np.ndarray, n_vertices: int) -> int:
    """Genus by Euler's formula, after checking the mesh is a closed oriented manifold."""
    halves = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    keys = halves[:, 0] * n_vertices + halves[:, 1]
    assert len(np.unique(keys)) == len(keys), "an edge is used twice in the same direction"
    assert np.isin(halves[:, 1] * n_vertices + halves[:, 0], keys).all(), "the mesh has a boundary"
    assert np.bincount(faces.ravel(), minlength=n_vertices).min() > 0, "a vertex has no face"
    # At each corner, link the two edges leaving the corner's vertex (one of them runs
    # backwards in this face). On a manifold the edges leaving a vertex then form one
    # cycle, so there is one component per vertex.
    unique_keys = np.unique(keys)
    leaving = np.searchsorted(unique_keys, keys).reshape(-1, 3)
    arriving = np.searchsorted(unique_keys, halves[:, 1] * n_vertices + halves[:, 0]).reshape(-1, 3)
    around = np.concatenate([np.column_stack([leaving[:, k], arriving[:, k - 1]]) for k in range(3)])
    graph = coo_matrix((np.ones(len(around)), (around[:, 0], around[:, 1])), shape=(len(keys),) * 2)
    assert connected_components(graph, directed=False)[0] == n_vertices, "a vertex is not a manifold point"
    vertex_graph = coo_matrix((np.ones(len(halves)), (halves[:, 0], halves[:, 1])), shape=(n_vertices,) * 2)
    assert connected_components(vertex_graph, directed=False)[0] == 1, "several components"
    euler = n_vertices - len(halves) // 2 + len(faces)
    return (2 - euler) // 2


def edge_lengths(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    edges = np.unique(np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    return np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)


def smallest_angles(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    corners = vertices[faces]
    angles = []
    for k in range(3):
        u = corners[:, (k + 1) % 3] - corners[:, k]
        v = corners[:, (k + 2) % 3] - corners[:, k]
        cosine = (u * v).sum(axis=1) / np.linalg.norm(u, axis=1) / np.linalg.norm(v, axis=1)
        angles.append(np.degrees(np.arccos(np.clip(cosine, -1, 1))))
    return np.min(angles, axis=0)


def test_generation_is_deterministic_and_matches_the_committed_assets(generated, tmp_path):
    out, written = generated
    assert sorted(path.name for path in written) == sorted(FILES)
    write_samples(tmp_path)
    for name in FILES:
        assert (tmp_path / name).read_bytes() == (out / name).read_bytes(), f"{name} differs between runs"
        assert (ASSETS_DIR / name).read_bytes() == (out / name).read_bytes(), \
            f"assets/{name} is stale: run python -m gem_viewer.samples.creature"


def test_assets_are_small():
    assert sum(path.stat().st_size for path in ASSETS_DIR.iterdir() if path.is_file()) < 2_000_000


def test_meshes_load_without_notes(meshes):
    for mesh in meshes.values():
        assert mesh.notes == ()


def test_poses_a_and_b_are_the_same_closed_genus_0_mesh(meshes):
    a, b = meshes["a"], meshes["b"]
    assert 3000 <= a.n_vertices <= 5000
    assert np.array_equal(a.faces, b.faces)
    assert closed_manifold_genus(a.faces, a.n_vertices) == 0
    # Well-shaped triangles, as geodesics and Laplacians need.
    assert smallest_angles(a.vertices, a.faces).min() > 20
    lengths = edge_lengths(a.vertices, a.faces)
    assert lengths.max() / lengths.min() < 10


def test_poses_differ_clearly_but_nearly_isometrically(meshes):
    a, b = meshes["a"], meshes["b"]
    size = np.linalg.norm(a.vertices.max(axis=0) - a.vertices.min(axis=0))
    moved = np.linalg.norm(a.vertices - b.vertices, axis=1)
    assert moved.mean() > 0.01 * size and moved.max() > 0.08 * size
    change = np.abs(np.log(edge_lengths(b.vertices, b.faces) / edge_lengths(a.vertices, a.faces)))
    assert change.mean() < 0.02
    assert np.percentile(change, 99) < 0.08
    assert change.max() < 0.15


def test_files_hold_the_built_poses(meshes, creature):
    for name in ("a", "b"):
        assert np.abs(meshes[name].vertices - creature.poses[name]).max() <= 5.1e-6


def test_glued_mesh_is_closed_with_genus_1(meshes):
    glued = meshes["glued"]
    assert closed_manifold_genus(glued.faces, glued.n_vertices) == 1
    assert glued.n_vertices < meshes["a"].n_vertices
    assert smallest_angles(glued.vertices, glued.faces).min() > 10


def test_glued_ground_truth_is_exact(meshes, creature):
    glued, a = meshes["glued"], meshes["a"]
    pair = sample_pair("creature-glued")
    truth = read_correspondence(pair.ground_truth, n_source=glued.n_vertices, n_target=a.n_vertices)
    assert truth.min() >= 0 and np.all(np.diff(truth) > 0)
    assert np.array_equal(truth, creature.glued_vertices)
    # Each glued vertex sits where its template vertex is in the glued pose...
    assert np.abs(glued.vertices - creature.poses["glued"][truth]).max() <= 5.1e-6
    # ... and, away from the band that closes the contact, glued triangles are A's triangles.
    template = {tuple(face) for face in np.sort(a.faces, axis=1).tolist()}
    new = [tuple(face) not in template for face in np.sort(truth[glued.faces], axis=1).tolist()]
    assert 0 < sum(new) < 60


def test_sample_pairs():
    assert set(SAMPLE_PAIRS) == {"creature", "creature-glued"}
    pair = sample_pair()
    assert (pair.name, pair.ground_truth, pair.preset) == ("creature", "identity", "rigid-landmarks")
    assert (pair.source.name, pair.target.name) == ("creature_a.off", "creature_b.off")
    glued = sample_pair("creature-glued")
    assert (glued.source.name, glued.target.name, glued.preset) == \
        ("creature_glued.off", "creature_a.off", "non-isometric")
    for pair in SAMPLE_PAIRS.values():
        assert pair.source.is_file() and pair.target.is_file()
    with pytest.raises(KeyError, match="creature-glued"):
        sample_pair("horse")
