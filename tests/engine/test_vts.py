""".vts ground truth (remeshed FAUST / TOSCA): the reader, points with repeated source vertices,
and the mean geodesic error against hand-computed values on the bundled creature."""

import numpy as np
import pytest

from gem_viewer.engine.errors import CorrespondenceFileError
from gem_viewer.engine.evaluate import (Evaluator, GroundTruthError, ground_truth_from_vts, load_ground_truth,
                                        read_vertex_ids, shared_prefix_ground_truth, summarize,
                                        unfolded_edge_graph)
from gem_viewer.engine.mesh import load_mesh
from gem_viewer.samples import sample_pair
from gem_viewer.bench.shuffle import shuffled_mesh, shuffled_truth


@pytest.fixture(scope="module")
def creature():
    return load_mesh(sample_pair("creature").source)


def write_ids(path, ids):
    path.write_text("".join(f"{value}\n" for value in ids))
    return path


def test_a_vts_pair_is_a_list_of_points_a_source_vertex_may_repeat(tmp_path):
    source = write_ids(tmp_path / "a.vts", [1, 3, 3, 5])
    target = write_ids(tmp_path / "b.vts", [2, 2, 4, 1])
    truth = ground_truth_from_vts(source, target, 5, 4)
    sources, targets = truth.pairs
    assert sources.tolist() == [0, 2, 2, 4] and targets.tolist() == [1, 1, 3, 0] and truth.n_known == 4
    assert truth.targets.tolist() == [1, -1, 1, -1, 0]  # the first point of each source vertex
    # acc@0 counts points: vertex 2 -> 1 hits its first point only.
    assert truth.exact_fraction(np.array([1, 0, 1, 0, 0])) == pytest.approx(3 / 4)
    per_vertex = truth.per_vertex(np.array([0.0, 1.0, 3.0, np.inf]))
    assert per_vertex[[0, 2, 4]].tolist() == [0.0, 2.0, np.inf] and np.isnan(per_vertex[[1, 3]]).all()
    assert load_ground_truth(None, None, 5, 4, [str(source), str(target)]).pairs[1].tolist() == [1, 1, 3, 0]


@pytest.mark.parametrize("content, problem", [
    ("1\n2\nthree\n", "entry 3 is not a vertex id"),
    ("1\n2.5\n", "entry 2 is not a vertex id"),
    ("1\n-2\n", "entry 2 is not a vertex id"),
    ("0\n1\n2\n", "vertex id 0: .vts ids are 1-based"),
    ("1\n2\n7\n", "refers to vertex 7, the mesh has only 1..6"),
    ("\n\n", "holds no vertex ids"),
])
def test_a_bad_vts_file_is_one_line_naming_it(tmp_path, content, problem):
    path = tmp_path / "bad.vts"
    path.write_text(content)
    with pytest.raises(CorrespondenceFileError) as raised:
        read_vertex_ids(path, 6)
    assert str(raised.value).startswith(f"{path}: ") and problem in str(raised.value)
    assert "\n" not in str(raised.value)


def test_vts_files_of_different_lengths_or_missing_are_refused(tmp_path):
    source = write_ids(tmp_path / "a.vts", [1, 2, 3])
    target = write_ids(tmp_path / "b.vts", [1, 2])
    with pytest.raises(CorrespondenceFileError, match=r"b\.vts: has 2 vertex ids, a\.vts has 3"):
        ground_truth_from_vts(source, target, 3, 3)
    with pytest.raises(CorrespondenceFileError, match="missing.vts: file not found"):
        ground_truth_from_vts(source, tmp_path / "missing.vts", 3, 3)
    with pytest.raises(GroundTruthError, match="takes two files"):
        load_ground_truth(None, None, 3, 3, [str(source)])
    with pytest.raises(GroundTruthError, match="give one ground truth"):
        load_ground_truth("identity", None, 3, 3, [str(source), str(target)])


def test_the_mean_error_by_hand_on_a_real_mesh(creature, tmp_path):
    """Points v->v (exact), v->u (one edge off) and w->w on the creature matched to itself by
    the identity: errors 0, |uv| / sqrt(area), 0."""
    v, u = (int(x) for x in creature.faces[100, :2])
    w = int(creature.faces[2000, 0])
    edge = float(np.linalg.norm(creature.vertices[v] - creature.vertices[u]))
    truth = ground_truth_from_vts(write_ids(tmp_path / "a.vts", [v + 1, v + 1, w + 1]),
                                  write_ids(tmp_path / "b.vts", [v + 1, u + 1, w + 1]),
                                  creature.n_vertices, creature.n_vertices)
    errors = Evaluator(creature).errors(np.arange(creature.n_vertices), truth)
    scale = np.sqrt(creature.area)
    assert errors.tolist() == pytest.approx([0.0, edge / scale, 0.0], rel=1e-12)
    summary = summarize(errors)
    assert summary["accuracy_at_0"] == pytest.approx(2 / 3)
    assert summary["mean_error"] == pytest.approx(edge / scale / 3, rel=1e-12)
    assert summary["n_evaluated"] == 3
    # An unmapped source vertex counts as wrong and leaves the mean unknown.
    unmapped = np.arange(creature.n_vertices)
    unmapped[w] = -1
    assert summarize(Evaluator(creature).errors(unmapped, truth))["mean_error"] is None


def test_uncapped_errors_are_the_full_dijkstra_distances(creature):
    """The two-pass search (first as far as the curve, then all the way) gives every distance exactly."""
    from scipy.sparse.csgraph import dijkstra

    rng = np.random.default_rng(4)
    n = creature.n_vertices
    truth = shared_prefix_ground_truth(n // 2, n, n)
    mapping = np.arange(n)
    wrong = rng.choice(n // 2, 200, replace=False)
    mapping[wrong] = rng.integers(0, n, 200)
    errors = Evaluator(creature).errors(mapping, truth)
    assert len(errors) == n // 2  # only the shared vertices have ground truth
    full = dijkstra(unfolded_edge_graph(creature), directed=False, indices=wrong)[np.arange(200), mapping[wrong]]
    np.testing.assert_allclose(errors[wrong], full / np.sqrt(creature.area), rtol=1e-12)
    assert (errors[wrong] > 0.25).any()  # some beyond the first pass's reach
    capped = Evaluator(creature).errors(mapping, truth, cap=0.25)
    assert np.isinf(capped[wrong][errors[wrong] > 0.25]).all()


def test_a_shuffled_target_renumbers_the_points(creature, tmp_path):
    truth = ground_truth_from_vts(write_ids(tmp_path / "a.vts", [1, 1, 9]), write_ids(tmp_path / "b.vts", [4, 5, 6]),
                                  creature.n_vertices, creature.n_vertices)
    shuffled, new_index = shuffled_mesh(creature, 3)
    moved = shuffled_truth(truth, new_index, 3)
    np.testing.assert_array_equal(moved.pairs[0], truth.pairs[0])
    np.testing.assert_array_equal(shuffled.vertices[moved.pairs[1]], creature.vertices[truth.pairs[1]])
    assert moved.targets[0] == new_index[3]
