"""gem_viewer.match and the meshes Python users hold: trimesh, pyvista, (vertices, faces) arrays."""

import warnings

import numpy as np
import pytest
import trimesh

import gem_viewer
from gem_viewer import GemParameters, IterationState, MeshError, ParameterError, Shape, load_mesh, run_gem
from gem_viewer.engine.memory import small_pages
from gem_viewer.samples import sample_pair
from gem_viewer.bench.shuffle import shuffled_mesh

FAST = {"preset": "non-isometric", "iterations": 5}  # SHOT + the 2-hop step: seconds on the sample pair


@pytest.fixture(scope="module")
def pair():
    return sample_pair("creature")


@pytest.fixture(scope="module")
def reference_map(pair):
    """The step-by-step library's map, which match() must give from every kind of mesh."""
    states = run_gem(Shape(load_mesh(pair.source)), Shape(load_mesh(pair.target)),
                     GemParameters.preset(FAST["preset"], iterations=FAST["iterations"]))
    return [state for state in states if isinstance(state, IterationState)][-1].correspondence


def _pyvista_from_file(path):
    pyvista = pytest.importorskip("pyvista")
    return pyvista.wrap(trimesh.load(path, process=False))  # pyvista.read takes no OFF (and keeps float32)


@pytest.mark.parametrize("kind", ["path", "trimesh", "pyvista", "arrays", "mesh"])
def test_match_takes_every_kind_of_mesh(pair, reference_map, kind):
    def as_kind(path):
        if kind == "path":
            return str(path)
        if kind == "trimesh":
            return trimesh.load(path, process=False)
        if kind == "pyvista":
            return _pyvista_from_file(path)
        if kind == "arrays":
            loaded = trimesh.load(path, process=False)
            return np.asarray(loaded.vertices), np.asarray(loaded.faces)
        return load_mesh(path)

    result = gem_viewer.match(as_kind(pair.source), as_kind(pair.target), **FAST)
    assert result.dtype == np.int64 and result.shape == (3298,)
    assert np.array_equal(result, reference_map)


def test_the_default_preset_matches_the_sample_pair_source_to_target(pair):
    """map[source vertex] = target vertex, also when the target's vertices are renumbered
    (a reversed map would be the inverse permutation)."""
    target, new_index = shuffled_mesh(load_mesh(pair.target), seed=3)
    result = gem_viewer.match(pair.source, target)
    assert np.mean(result == new_index) > 0.99
    assert np.mean(np.argsort(new_index) == result) < 0.01


def test_a_shape_keeps_its_operators_between_calls(pair, reference_map):
    source, target = Shape(load_mesh(pair.source)), Shape(load_mesh(pair.target))
    gem_viewer.match(source, target, **FAST)
    descriptors = source._descriptors.copy()
    assert np.array_equal(gem_viewer.match(source, target, **FAST), reference_map)
    assert all(source._descriptors[key] is value for key, value in descriptors.items())


def test_shape_takes_a_trimesh_and_keeps_its_vertex_order(pair):
    loaded = trimesh.load(pair.source, process=False)
    shape = Shape(loaded)
    assert np.array_equal(shape.mesh.vertices, loaded.vertices)
    assert np.array_equal(shape.mesh.faces, loaded.faces)
    assert shape.mesh.label == "trimesh.Trimesh"


def test_the_runs_notes_are_warnings(pair):
    larger = load_mesh(pair.source)
    smaller = trimesh.load(pair.target, process=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gem_viewer.match(larger, smaller.subdivide(), **FAST)  # the source smaller: no note
        gem_viewer.match(smaller.subdivide(), larger, **FAST)
    assert any("the source has more vertices than the target" in str(w.message) for w in caught)


def test_what_is_not_a_triangle_mesh_is_refused():
    pyvista = pytest.importorskip("pyvista")
    with pytest.raises(MeshError, match="not triangles: call .triangulate"):
        Shape(pyvista.Cube())
    assert Shape(pyvista.Cube().triangulate()).n_vertices == 8
    with pytest.raises(MeshError, match="a point cloud"):
        Shape(pyvista.PolyData(np.random.default_rng(0).random((10, 3))))
    with pytest.raises(ParameterError, match="a mesh must be a Mesh .* got Scene"):
        Shape(trimesh.Scene())
    with pytest.raises(MeshError, match=r"^\(vertices, faces\): face 0 refers to vertex"):
        Shape((np.eye(3), [[0, 1, 7]]))


def test_unknown_parameters_are_refused_by_name(pair):
    with pytest.raises(ParameterError, match="unknown parameter 'iteration' .*iterations"):
        gem_viewer.match(pair.source, pair.target, iteration=3)
    with pytest.raises(ParameterError, match="unknown preset 'paper'"):
        gem_viewer.match(pair.source, pair.target, preset="paper")


def _advice(value: bool) -> bool:
    """Set numpy's huge-page advice; the previous value."""
    try:
        from numpy._core.multiarray import _set_madvise_hugepage
    except ImportError:
        from numpy.core.multiarray import _set_madvise_hugepage
    return _set_madvise_hugepage(value)


@pytest.mark.parametrize("host_setting", [True, False])
def test_small_pages_hold_for_the_block_only(monkeypatch, host_setting):
    monkeypatch.delenv("NUMPY_MADVISE_HUGEPAGE", raising=False)
    before = _advice(host_setting)
    try:
        with small_pages():
            assert _advice(False) is False  # off inside
        assert _advice(host_setting) is host_setting  # the host's again after
    finally:
        _advice(before)
