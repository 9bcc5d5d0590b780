"""Smallest eigenpairs of the normalised Laplacian against dense eigh, on small graphs."""

from functools import lru_cache

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp
import trimesh

from gem_viewer.engine import spectrum
from gem_viewer.engine.errors import Cancelled, ParameterError
from gem_viewer.engine.mesh import load_mesh
from gem_viewer.engine.operators import adjacency

from ..conftest import dataset


def face_adjacency(faces: np.ndarray, n: int) -> sp.csr_matrix:
    edges = np.asarray(faces)[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    a = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n)).tocsr()
    a = a + a.T
    a.data[:] = 1.0
    return a.tocsr()


def grid_faces(nx: int, ny: int) -> np.ndarray:
    idx = np.arange(nx * ny).reshape(ny, nx)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    return np.concatenate([np.c_[a, b, c], np.c_[b, d, c]])


@lru_cache(maxsize=None)
def graph(name: str) -> sp.csr_matrix:
    if name.startswith("icosphere"):
        sphere = trimesh.creation.icosphere(int(name[-1]))
        return face_adjacency(sphere.faces, len(sphere.vertices))
    if name == "grid":
        return face_adjacency(grid_faces(40, 30), 1200)
    if name == "components":  # two zero eigenvalues; the isolated vertices have eigenvalue 1
        parts = [graph("icosphere3"), face_adjacency(grid_faces(30, 20), 600), sp.csr_matrix((3, 3))]
        return sp.block_diag(parts, format="csr")
    if name == "star":  # eigenvalue 1 with multiplicity 999: far above the Lanczos block size
        m = 1001
        a = sp.coo_matrix((np.ones(m - 1), (np.zeros(m - 1, int), np.arange(1, m))), shape=(m, m))
        return (a + a.T).tocsr()
    raise KeyError(name)


@pytest.fixture
def lanczos(monkeypatch):
    """Small graphs take the Lanczos path too (normally dense below 1500 vertices)."""
    monkeypatch.setattr(spectrum, "_DENSE_MAX_N", 100)


@lru_cache(maxsize=None)
def dense_spectrum(name: str) -> tuple[np.ndarray, np.ndarray]:
    return scipy.linalg.eigh(spectrum.normalized_laplacian(graph(name)).toarray())


def assert_matches_dense(name: str, k: int) -> None:
    lap = spectrum.normalized_laplacian(graph(name))
    values, vectors = spectrum.smallest_eigenpairs(lap, k)
    true_values, true_vectors = dense_spectrum(name)
    assert values.shape == (k,) and vectors.shape == (lap.shape[0], k)
    assert np.all(np.diff(values) >= 0)
    np.testing.assert_allclose(values, true_values[:k], rtol=0, atol=1e-8)
    assert np.abs(vectors.T @ vectors - np.eye(k)).max() < 1e-10
    residuals = np.linalg.norm(lap @ vectors - vectors * values, axis=0)
    assert residuals.max() < 1e-8
    gap = true_values[k] - true_values[k - 1]
    if gap > 1e-6:
        # sine of the largest principal angle between the computed and the true subspace
        outside = true_vectors[:, :k] - vectors @ (vectors.T @ true_vectors[:, :k])
        assert np.linalg.norm(outside, 2) < 1e-9 / gap


def test_normalized_laplacian_formula_and_isolated_vertex():
    a = sp.csr_matrix(np.array([[0, 1, 1, 0], [1, 0, 1, 0], [1, 1, 0, 0], [0, 0, 0, 0]], float))
    lap = spectrum.normalized_laplacian(a)
    assert isinstance(lap, sp.csr_matrix)
    expected = np.eye(4)
    expected[:3, :3] -= a.toarray()[:3, :3] / 2.0  # every triangle vertex has degree 2
    np.testing.assert_allclose(lap.toarray(), expected, atol=1e-15)


@pytest.mark.parametrize("bad, message", [
    (sp.csr_matrix((2, 3)), "square"),
    (sp.csr_matrix(np.array([[0.0, 1.0], [0.0, 0.0]])), "symmetric"),
    (sp.csr_matrix(np.array([[0.0, -1.0], [-1.0, 0.0]])), "negative"),
])
def test_normalized_laplacian_refuses_bad_adjacency(bad, message):
    with pytest.raises(ParameterError, match=message):
        spectrum.normalized_laplacian(bad)


@pytest.mark.parametrize("name, k", [
    ("icosphere3", 100),  # multiplicities up to 5
    ("grid", 250),  # three slices and the inertia recount
    ("grid", 400),  # k > n / 4: dense
    ("components", 120),  # components solved apart; the second only below the first's k-th value
    ("components", 2),
])
def test_matches_dense_eigh(lanczos, name, k):
    assert_matches_dense(name, k)


def test_small_mesh_takes_dense_eigh_and_matches():
    assert_matches_dense("icosphere2", 40)


def test_isolated_vertices_and_k_close_to_n():
    a = sp.block_diag([graph("icosphere1"), sp.csr_matrix((5, 5))], format="csr")
    lap = spectrum.normalized_laplacian(a)
    n = lap.shape[0]
    values, vectors = spectrum.smallest_eigenpairs(lap, n - 1)
    np.testing.assert_allclose(values, scipy.linalg.eigh(lap.toarray(), eigvals_only=True)[: n - 1], atol=1e-10)
    assert np.abs(vectors.T @ vectors - np.eye(n - 1)).max() < 1e-10


def test_multiplicity_far_above_the_block_size(lanczos):
    lap = spectrum.normalized_laplacian(graph("star"))
    for k in (10, 100):
        values, vectors = spectrum.smallest_eigenpairs(lap, k)
        np.testing.assert_allclose(values, [0.0] + [1.0] * (k - 1), atol=1e-10)
        assert np.linalg.norm(lap @ vectors - vectors * values, axis=0).max() < 1e-8
        assert np.abs(vectors.T @ vectors - np.eye(k)).max() < 1e-10


def test_recount_finds_a_pair_that_lanczos_missed(lanczos):
    lap = spectrum.normalized_laplacian(graph("grid"))
    solver = spectrum._Slicer(lap, 60, None, lambda: None)
    solver.run()
    # Forget the 20th pair, as if its slice had not seen it: the inertia count must notice.
    keep = solver.values != np.sort(solver.values)[19]
    solver.rows[:59] = solver.rows[:60][keep]
    solver.values = solver.values[keep]
    solver.nlock = solver.k = 59
    solver._recount()
    np.testing.assert_allclose(np.sort(solver.values), dense_spectrum("grid")[0][:59], atol=1e-10)


def test_same_input_same_bits(lanczos):
    lap = spectrum.normalized_laplacian(graph("grid"))
    first = spectrum.smallest_eigenpairs(lap, 50)
    second = spectrum.smallest_eigenpairs(lap.copy(), 50)
    assert np.array_equal(first[0], second[0]) and np.array_equal(first[1], second[1])


def test_cancel_is_polled_often_and_raises(lanczos):
    lap = spectrum.normalized_laplacian(graph("grid"))
    calls = []
    spectrum.smallest_eigenpairs(lap, 250, cancel=lambda: calls.append(1) or False)
    assert len(calls) > 50  # at every Lanczos block, a few milliseconds apart

    calls.clear()
    with pytest.raises(Cancelled):
        spectrum.smallest_eigenpairs(lap, 250, cancel=lambda: calls.append(1) or len(calls) > 20)
    assert len(calls) == 21
    with pytest.raises(Cancelled):
        spectrum.smallest_eigenpairs(lap, 3, cancel=lambda: True)


@pytest.mark.parametrize("k", [0, -1, 1200, 1201, 2.5, True])
def test_bad_k_is_refused(k):
    lap = spectrum.normalized_laplacian(graph("grid"))
    with pytest.raises(ParameterError, match="k must|integer"):
        spectrum.smallest_eigenpairs(lap, k)


def test_non_square_or_asymmetric_laplacian_is_refused():
    with pytest.raises(ParameterError, match="square"):
        spectrum.smallest_eigenpairs(sp.csr_matrix((3, 4)), 1)
    with pytest.raises(ParameterError, match="symmetric"):
        spectrum.smallest_eigenpairs(sp.csr_matrix(np.triu(np.ones((4, 4)))), 1)


@pytest.mark.dataset
def test_topkids_ten_pairs_match_arpack():
    from scipy.sparse.linalg import eigsh

    lap = spectrum.normalized_laplacian(adjacency(load_mesh(dataset("TOPKIDS", "kid00.off"))))
    values, vectors = spectrum.smallest_eigenpairs(lap, 10)
    reference = np.sort(eigsh(lap, k=10, sigma=-1e-3)[0])
    np.testing.assert_allclose(values, reference, atol=1e-10)
    assert np.linalg.norm(lap @ vectors - vectors * values, axis=0).max() < 1e-8
