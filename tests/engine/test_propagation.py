"""Face propagation (propagation.py): wrong patches put back on shapes of one triangulation,
blind to the target's vertex order, and nothing done where the triangulations differ."""

import numpy as np
import pytest

from gem_viewer.engine.gem import IterationState, run_gem
from gem_viewer.engine.geodesics import local_geodesics
from gem_viewer.engine.mesh import load_mesh, mesh_from_arrays
from gem_viewer.engine.params import GemParameters
from gem_viewer.engine.propagation import HalfEdges, kept_faces, propagate_faces
from gem_viewer.samples import sample_pair
from gem_viewer.engine.shape import Shape
from gem_viewer.bench.shuffle import shuffled_mesh
from tests.conftest import dataset
from tests.engine.test_rigid import flip_edges


@pytest.fixture(scope="module")
def pair_and_scrambled_map():
    """The sample pair (one triangulation, the identity is the truth) and the identity with
    two patches of 40 vertices whose images swapped places among themselves."""
    pair = sample_pair("creature")
    source, target = load_mesh(pair.source), load_mesh(pair.target)
    balls = local_geodesics(source, 40).indices
    scrambled = np.arange(source.n_vertices)
    for centre in (100, 2000):
        patch = balls[centre]
        scrambled[patch] = scrambled[np.roll(patch, 7)]
    return source, target, scrambled


def test_wrong_patches_are_put_back(pair_and_scrambled_map):
    source, target, scrambled = pair_and_scrambled_map
    half_edges = HalfEdges(target.faces, target.n_vertices)
    assert kept_faces(source.faces, half_edges, np.arange(source.n_vertices)).all()
    assert 0.9 < kept_faces(source.faces, half_edges, scrambled).mean() < 1
    repaired = propagate_faces(source.faces, half_edges, scrambled, target.vertices, 0.9)
    assert np.array_equal(repaired, np.arange(source.n_vertices))


def test_propagation_onto_a_shuffled_target_gives_the_same_map_renumbered(pair_and_scrambled_map):
    source, target, scrambled = pair_and_scrambled_map
    shuffled, new_index = shuffled_mesh(target, seed=2)
    repaired = propagate_faces(source.faces, HalfEdges(shuffled.faces, shuffled.n_vertices), new_index[scrambled],
                               shuffled.vertices, 0.9)
    assert np.array_equal(repaired, new_index)


def test_nothing_is_propagated_where_the_triangulations_differ(pair_and_scrambled_map):
    source, target, scrambled = pair_and_scrambled_map
    flipped = mesh_from_arrays(target.vertices, flip_edges(target.faces, 0.15, seed=0), name="flipped")
    half_edges = HalfEdges(flipped.faces, flipped.n_vertices)
    assert kept_faces(source.faces, half_edges, np.arange(source.n_vertices)).mean() < 0.7  # even the truth
    assert propagate_faces(source.faces, half_edges, scrambled, flipped.vertices, 0.9) is scrambled


def test_faces_of_opposite_orientation_determine_nothing():
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    assert list(HalfEdges(faces, 4).third_vertex(np.array([0, 2, 1]), np.array([1, 3, 0]))) == [2, 0, -1]
    clashing = np.array([[0, 1, 2], [0, 1, 3]])  # two faces on the half-edge 0 -> 1
    assert list(HalfEdges(clashing, 4).third_vertex(np.array([0]), np.array([1]))) == [-1]



def test_each_half_edge_reads_the_third_vertex_of_its_face(pair_and_scrambled_map):
    """On a real mesh, every half-edge of every face gives that face's third vertex, and any other
    pair of vertices (the reversed half-edges of a boundary, vertex pairs far apart, -1) none."""
    _, target, _ = pair_and_scrambled_map
    half_edges = HalfEdges(target.faces, target.n_vertices)
    faces = target.faces
    for shift in range(3):
        rolled = np.roll(faces, -shift, axis=1)
        assert np.array_equal(half_edges.third_vertex(rolled[:, 0], rolled[:, 1]), rolled[:, 2])
    directed = set(zip(faces.ravel(), np.roll(faces, -1, axis=1).ravel()))
    rng = np.random.default_rng(0)
    starts, ends = rng.integers(-1, target.n_vertices, 5000), rng.integers(-1, target.n_vertices, 5000)
    lookup = half_edges.third_vertex(starts, ends)
    assert all((lookup[i] >= 0) == ((starts[i], ends[i]) in directed) for i in range(len(starts)))

def test_the_paper_presets_propagate_nothing():
    assert all(GemParameters.preset(name).face_propagation == 0 for name in ("isometric", "non-isometric"))
    assert GemParameters().face_propagation == 0.9


@pytest.mark.dataset
def test_faust_pair_is_exact_and_the_loop_stops_at_its_fixed_point():
    source = Shape(load_mesh(dataset("FAUST", "tr_reg_018.off")))
    target = Shape(load_mesh(dataset("FAUST", "tr_reg_063.off")))
    states = [event for event in run_gem(source, target, GemParameters()) if isinstance(event, IterationState)]
    # Measured: 100% (93.4% after the warm-up, 97.7% at the end without the propagation).
    assert np.mean(states[-1].correspondence == np.arange(source.n_vertices)) > 0.995
    iterations, settled = states[:-1], states[-1]
    recomputed = [state.iteration for state in iterations if state.timings]
    assert recomputed[-1] < iterations[-1].iteration  # the fixed point's repeats are not recomputed
    assert all(np.array_equal(state.correspondence, settled.correspondence)  # and settling keeps it
               for state in states[recomputed[-1]:])
