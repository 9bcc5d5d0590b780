"""SHOT descriptors: invariances, stability, normalisation, parameters, and a real-data check."""

import numpy as np
import pytest
import trimesh

from gem_viewer.engine import shot
from gem_viewer.engine.errors import Cancelled, ParameterError
from gem_viewer.engine.mesh import load_mesh, mesh_from_arrays
from gem_viewer.engine.shot import shot_descriptors
from tests.conftest import dataset

# A bigger support than the 5% default, so that these small meshes give ~80 neighbours a vertex.
FRACTION = 0.1


def bumpy_surface(subdivisions: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """A closed, smooth surface without symmetries: a radially displaced, squashed sphere."""
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = np.asarray(sphere.vertices)
    x, y, z = v.T
    bumps = (1 + 0.15 * np.sin(3 * x + 1) * np.cos(2 * y + 0.5) + 0.1 * np.sin(5 * z + 0.3)
             + 0.08 * np.cos(4 * x - 3 * y + 2 * z + 0.2))
    return v * bumps[:, None] * [1.0, 0.8, 0.6], np.asarray(sphere.faces)


@pytest.fixture(scope="module")
def bumpy():
    vertices, faces = bumpy_surface()
    return mesh_from_arrays(vertices, faces, name="bumpy")


@pytest.fixture(scope="module")
def bumpy_descriptors(bumpy):
    return shot_descriptors(bumpy, radius_fraction=FRACTION)


def random_rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def test_shape_and_unit_rows(bumpy, bumpy_descriptors):
    assert bumpy_descriptors.shape == (bumpy.n_vertices, 352)
    assert bumpy_descriptors.dtype == np.float64
    np.testing.assert_allclose(np.linalg.norm(bumpy_descriptors, axis=1), 1.0, atol=1e-12)
    assert (bumpy_descriptors >= 0).all()
    assert shot_descriptors(bumpy, radius_fraction=FRACTION, n_bins=4).shape == (bumpy.n_vertices, 32 * 5)


def test_deterministic(bumpy, bumpy_descriptors):
    again = shot_descriptors(bumpy, radius_fraction=FRACTION)
    assert again.tobytes() == bumpy_descriptors.tobytes()


def test_chunking_does_not_change_the_result(bumpy, bumpy_descriptors, monkeypatch):
    monkeypatch.setattr(shot, "_PAIRS_PER_CHUNK", 500)
    np.testing.assert_allclose(shot_descriptors(bumpy, radius_fraction=FRACTION), bumpy_descriptors,
                               rtol=0, atol=1e-10)


def test_invariant_to_rigid_motion(bumpy, bumpy_descriptors):
    rng = np.random.default_rng(1)
    moved = bumpy.vertices @ random_rotation(rng).T + rng.normal(size=3) * 5
    descriptors = shot_descriptors(mesh_from_arrays(moved, bumpy.faces), radius_fraction=FRACTION)
    np.testing.assert_allclose(descriptors, bumpy_descriptors, rtol=0, atol=1e-8)


def test_equivariant_to_vertex_order(bumpy, bumpy_descriptors):
    rng = np.random.default_rng(2)
    perm = rng.permutation(bumpy.n_vertices)  # new vertex k is old vertex perm[k]
    new_index = np.argsort(perm)
    permuted = mesh_from_arrays(bumpy.vertices[perm], new_index[bumpy.faces])
    descriptors = shot_descriptors(permuted, radius_fraction=FRACTION)
    np.testing.assert_allclose(descriptors, bumpy_descriptors[perm], rtol=0, atol=1e-8)


def test_stable_under_small_noise(bumpy, bumpy_descriptors):
    rng = np.random.default_rng(3)
    size = np.linalg.norm(np.ptp(bumpy.vertices, axis=0))
    noisy = mesh_from_arrays(bumpy.vertices + rng.normal(scale=1e-3 * size, size=bumpy.vertices.shape),
                             bumpy.faces)
    descriptors = shot_descriptors(noisy, radius_fraction=FRACTION)
    similarity = np.sum(descriptors * bumpy_descriptors, axis=1)
    # Measured: mean 0.93, median 0.98 (the rest: vertices whose x axis flips, SHOT's weak spot).
    assert similarity.mean() > 0.9 and np.median(similarity) > 0.95
    matched = np.argmax(descriptors @ bumpy_descriptors.T, axis=1)
    assert np.mean(matched == np.arange(bumpy.n_vertices)) > 0.5  # measured 0.65


def test_scale_invariant_with_the_default_radius(bumpy, bumpy_descriptors):
    scaled = mesh_from_arrays(bumpy.vertices * 7.5, bumpy.faces)
    np.testing.assert_allclose(shot_descriptors(scaled, radius_fraction=FRACTION), bumpy_descriptors,
                               rtol=0, atol=1e-8)


def test_zero_rows_exactly_below_min_neighbors(bumpy, bumpy_descriptors):
    # A small triangle far away: each of its corners has 2 neighbours.
    n = bumpy.n_vertices
    far = np.array([[10.0, 0, 0], [10.01, 0, 0], [10.0, 0.01, 0]])
    mesh = mesh_from_arrays(np.vstack([bumpy.vertices, far]), np.vstack([bumpy.faces, [[n, n + 1, n + 2]]]))
    radius = FRACTION * np.sqrt(bumpy.area)
    descriptors = shot_descriptors(mesh, radius=radius)
    norms = np.linalg.norm(descriptors, axis=1)
    assert (norms[n:] == 0).all()
    np.testing.assert_allclose(norms[:n], 1.0, atol=1e-12)
    np.testing.assert_allclose(descriptors[:n], bumpy_descriptors, rtol=0, atol=1e-12)

    lenient = shot_descriptors(mesh, radius=radius, min_neighbors=2)
    np.testing.assert_allclose(np.linalg.norm(lenient, axis=1), 1.0, atol=1e-12)
    strict = shot_descriptors(mesh, radius=radius, min_neighbors=10**6)
    assert not strict.any()


def test_vertices_without_area_are_nobodys_neighbours(bumpy, bumpy_descriptors):
    # An unreferenced vertex near the surface has no normal: it must not change the others.
    n = bumpy.n_vertices
    stray = bumpy.vertices[0] * 1.01
    mesh = mesh_from_arrays(np.vstack([bumpy.vertices, stray]), bumpy.faces)
    descriptors = shot_descriptors(mesh, radius=FRACTION * np.sqrt(bumpy.area))
    np.testing.assert_allclose(descriptors[:n], bumpy_descriptors, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(descriptors[n]), 1.0)  # it still has a neighbourhood


def test_cancel(bumpy, monkeypatch):
    monkeypatch.setattr(shot, "_PAIRS_PER_CHUNK", 2000)
    calls = []

    def cancel():
        calls.append(None)
        return len(calls) == 3

    with pytest.raises(Cancelled):
        shot_descriptors(bumpy, radius_fraction=FRACTION, cancel=cancel)
    assert len(calls) == 3
    assert shot_descriptors(bumpy, radius_fraction=FRACTION, cancel=lambda: False).any()


@pytest.mark.parametrize("kwargs", [
    {"radius": 0.0}, {"radius": -1.0}, {"radius": float("nan")}, {"radius": float("inf")},
    {"radius": "big"}, {"radius": True},
    {"radius_fraction": 0.0}, {"radius_fraction": -0.05}, {"radius_fraction": float("nan")},
    {"n_bins": 0}, {"n_bins": 2.5}, {"n_bins": True},
    {"min_neighbors": 0}, {"min_neighbors": 3.0},
])
def test_parameter_errors(bumpy, kwargs):
    with pytest.raises(ParameterError) as error:
        shot_descriptors(bumpy, **kwargs)
    assert "\n" not in str(error.value)


def test_zero_area_mesh_needs_an_explicit_radius():
    flat = mesh_from_arrays([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]], name="line")
    with pytest.raises(ParameterError, match="line"):
        shot_descriptors(flat)
    assert not shot_descriptors(flat, radius=5.0).any()  # no vertex has a normal


@pytest.mark.dataset
@pytest.mark.parametrize("source, target, lower_bound", [
    ("FAUST/tr_reg_000.off", "FAUST/tr_reg_001.off", 0.3),  # measured 46%
    ("TOSCA/wolf0.off", "TOSCA/wolf1.off", 0.75),  # measured 92%
])
def test_real_pair_argmax_hits_the_right_vertex(source, target, lower_bound):
    x_source = shot_descriptors(load_mesh(dataset(*source.split("/"))))
    x_target = shot_descriptors(load_mesh(dataset(*target.split("/"))))
    best = np.concatenate([np.argmax(x_target @ x_source[start:start + 1000].T, axis=0)
                           for start in range(0, len(x_source), 1000)])
    assert np.mean(best == np.arange(len(x_source))) > lower_bound
