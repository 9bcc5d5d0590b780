"""The rigid-landmarks preset and its parts (rigid.py): the gain where triangulations differ,
blindness to vertex order, and the paper's presets left as they were."""

import hashlib

import numpy as np
import pytest

import gem_viewer.engine.gem as gem
from gem_viewer.engine.gem import IterationState, Stage, final_state, keeps_every_edge, run_gem, two_hop_step
from gem_viewer.engine.geodesics import local_geodesics
from gem_viewer.engine.mesh import load_mesh, mesh_from_arrays
from gem_viewer.engine.params import GemParameters
from gem_viewer.engine.rigid import Placements, RigidFrame
from gem_viewer.samples import sample_pair
from gem_viewer.engine.shape import Shape
from gem_viewer.bench.shuffle import shuffled_mesh
from gem_viewer.engine.errors import ParameterError
from tests.conftest import dataset


def flip_edges(faces: np.ndarray, fraction: float, seed: int) -> np.ndarray:
    """The faces with about `fraction` of the interior edges flipped (orientation kept, no two
    flips in one triangle, no flip that would repeat an edge): the same vertices under another
    triangulation, as SCAPE's poses are."""
    faces = faces.copy()
    face_of_edge = {}
    for index, (a, b, c) in enumerate(faces.tolist()):
        face_of_edge.update({(a, b): index, (b, c): index, (c, a): index})
    present = {frozenset(edge) for edge in face_of_edge}
    interior = [edge for edge in face_of_edge if edge[0] < edge[1] and edge[::-1] in face_of_edge]
    touched = np.zeros(len(faces), dtype=bool)
    wanted = int(fraction * len(interior))
    for position in np.random.default_rng(seed).permutation(len(interior)):
        if wanted == 0:
            break
        a, b = interior[position]
        first, second = face_of_edge[(a, b)], face_of_edge[(b, a)]
        c = next(v for v in faces[first].tolist() if v not in (a, b))
        d = next(v for v in faces[second].tolist() if v not in (a, b))
        if touched[first] or touched[second] or frozenset((c, d)) in present:
            continue
        faces[first], faces[second] = (c, a, d), (d, b, c)  # (a, b, c) + (b, a, d) -> edge c-d
        present.discard(frozenset((a, b)))
        present.add(frozenset((c, d)))
        touched[first] = touched[second] = True
        wanted -= 1
    return faces


def final_map(source, target, params: GemParameters) -> np.ndarray:
    states = [event for event in run_gem(source, target, params) if isinstance(event, IterationState)]
    return np.asarray(states[-1].correspondence)


@pytest.fixture(scope="module")
def flipped_pair():
    """The sample pair with 15% of the target's edges flipped: ground truth still the identity."""
    pair = sample_pair("creature")
    source, target = load_mesh(pair.source), load_mesh(pair.target)
    return source, mesh_from_arrays(target.vertices, flip_edges(target.faces, 0.15, seed=0), name="flipped")


@pytest.fixture(scope="module")
def flipped_accuracy(flipped_pair):
    source, target = flipped_pair
    truth = np.arange(source.n_vertices)
    return {name: float(np.mean(final_map(Shape(source), Shape(target), GemParameters.preset(name)) == truth))
            for name in ("rigid-landmarks", "isometric", "non-isometric")}


def test_flip_edges_keeps_a_valid_surface(flipped_pair):
    source, target = flipped_pair
    edges = lambda mesh: {frozenset(e) for e in mesh.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2).tolist()}
    shared = len(edges(source) & edges(target)) / len(edges(source))
    assert 0.75 < shared < 0.9  # about SCAPE's 86% of edges in common
    assert np.isclose(source.area, load_mesh(sample_pair("creature").target).area, rtol=0.2)
    assert len(target.faces) == len(source.faces)


def test_rigid_iterations_gain_over_their_warm_up_where_triangulations_differ(flipped_accuracy):
    # Measured: rigid-landmarks 92.8%, its warm-up (the non-isometric preset) 88.6%. The paper's
    # isometric preset gets 95.0% on this smooth synthetic pose change; on SCAPE's real poses
    # it is far behind (see the dataset test below and benchmarks/results/results.md).
    assert flipped_accuracy["rigid-landmarks"] > flipped_accuracy["non-isometric"] + 0.03
    assert flipped_accuracy["rigid-landmarks"] > 0.9
    assert flipped_accuracy["isometric"] > 0.93


def test_rigid_landmarks_are_blind_to_the_targets_vertex_order(flipped_pair, flipped_accuracy):
    source, target = flipped_pair
    shuffled, new_index = shuffled_mesh(target, seed=3)
    accuracy = float(np.mean(final_map(Shape(source), Shape(shuffled), GemParameters()) == new_index))
    assert abs(accuracy - flipped_accuracy["rigid-landmarks"]) < 0.02


@pytest.mark.parametrize("ties", ["nearest", "index"])
def test_the_two_hop_steps_nearest_ties_follow_a_shuffled_target(flipped_pair, ties):
    """With ties by position the 2-hop step maps onto a shuffled target exactly as onto the
    original (the same map, renumbered); with the reference's index ties it does not."""
    source, target = flipped_pair
    shuffled, new_index = shuffled_mesh(target, seed=5)
    rng = np.random.default_rng(0)
    mapping = np.arange(source.n_vertices)
    moved = rng.choice(source.n_vertices, source.n_vertices // 3, replace=False)
    mapping[moved] = mapping[np.roll(moved, 1)]  # a third of the vertices wrong: many ties
    results = []
    for mesh, start in ((target, mapping), (shuffled, new_index[mapping])):
        positions = mesh.vertices / mesh.mean_edge_length if ties == "nearest" else None
        results.append(two_hop_step(Shape(mesh).two_ring, Shape(source).two_ring, start, positions_n=positions))
    same = np.mean(results[1] == new_index[results[0]])
    assert same == 1.0 if ties == "nearest" else same < 0.99


def test_the_default_parameters_are_the_rigid_landmarks_preset():
    params = GemParameters()
    assert params == GemParameters.preset("rigid-landmarks")
    assert (params.landmark_test, params.spectral, params.two_hop_rounds, params.two_hop_ties) == \
        ("rigid", False, 60, "nearest")
    for name in ("isometric", "non-isometric"):
        paper = GemParameters.preset(name)
        assert (paper.landmark_test, paper.spectral, paper.two_hop_rounds, paper.rigid_passes, paper.two_hop_ties) == \
            ("lmd", True, 0, 0, "index")


def test_the_released_code_protocol_needs_the_lmd():
    with pytest.raises(ParameterError, match="landmark_test 'lmd'"):
        GemParameters(protocol="released-code")


def test_no_eigenvectors_without_the_spectral_step(sample_shapes):
    source, target = (Shape(shape.mesh, None) for shape in sample_shapes)
    stages = [event.name for event in run_gem(source, target, GemParameters(iterations=1, two_hop_rounds=1))
              if isinstance(event, Stage)]
    assert "eigenvectors" not in stages and "geodesics" in stages


# Maps of main before the rigid-landmarks preset (commit 4a6c6cd), sha256 of the int64 map:
# the paper's presets must keep giving them.
PAPER_MAPS = {("creature", "isometric", "honest"): "0f398dd55d585046",
              ("creature", "isometric", "released-code"): "0f398dd55d585046",
              ("creature-glued", "non-isometric", "honest"): "104396ef400eb70d"}


@pytest.mark.parametrize("name, preset, protocol", sorted(PAPER_MAPS))
def test_the_papers_presets_give_the_maps_they_gave(name, preset, protocol):
    pair = sample_pair(name)
    source, target = Shape(load_mesh(pair.source)), Shape(load_mesh(pair.target))
    states = [event for event in run_gem(source, target, GemParameters.preset(preset, protocol=protocol),
                                         identity_ground_truth=protocol == "released-code")
              if isinstance(event, IterationState)]
    digest = hashlib.sha256(np.ascontiguousarray(states[-1].correspondence, dtype=np.int64).tobytes()).hexdigest()
    assert digest[:16] == PAPER_MAPS[(name, preset, protocol)]


def test_the_rigid_test_passes_a_rigid_motion_and_refuses_a_slid_patch(sample_shapes):
    mesh = sample_shapes[0].mesh
    angle = 0.7
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    moved = mesh_from_arrays(mesh.vertices @ rotation.T + [0.3, -1.0, 2.0], mesh.faces, name="moved")
    frame = RigidFrame(mesh, moved, local_geodesics(mesh, 30))
    identity = np.arange(mesh.n_vertices)
    assert frame.residuals(identity, 8).max() < 1e-6
    # Slide a patch: every vertex of a geodesic ball goes to a neighbour, all the same "way".
    ball = local_geodesics(mesh, 60).indices[0]
    slid = identity.copy()
    neighbours = sample_shapes[0].adjacency
    for vertex in ball:
        row = neighbours.indices[neighbours.indptr[vertex]:neighbours.indptr[vertex + 1]]
        slid[vertex] = row[np.argmax(mesh.vertices[row, 0])]  # the neighbour furthest along +x
    residual = frame.residuals(slid, 8)
    inside = ball[:20]  # vertices whose fits see only slid neighbours
    assert np.median(residual[inside]) > 0.3


def test_residuals_after_a_moved_map_are_those_of_a_fresh_fit(sample_shapes):
    """The landmark test refits only the vertices whose nearest mapped neighbours have a new image."""
    source, target = (shape.mesh for shape in sample_shapes)
    balls = local_geodesics(source, 30)
    frame = RigidFrame(source, target, balls)
    rng = np.random.default_rng(5)
    first = np.arange(source.n_vertices)
    moved = first.copy()
    swap = rng.choice(source.n_vertices, 200, replace=False)
    moved[swap] = moved[np.roll(swap, 1)]
    partial = moved.copy()
    partial[rng.choice(source.n_vertices, 300, replace=False)] = -1  # other vertices mapped: all refitted
    for mapping in (first, moved, partial, moved):
        assert np.array_equal(frame.residuals(mapping, 8), RigidFrame(source, target, balls).residuals(mapping, 8))


def test_rigid_replacement_puts_vertices_back_from_their_anchors(sample_shapes):
    mesh = sample_shapes[0].mesh
    frame = RigidFrame(mesh, mesh, local_geodesics(mesh, 120))
    identity = np.arange(mesh.n_vertices)
    scrambled = identity.copy()
    lost = local_geodesics(mesh, 40).indices[100]
    scrambled[lost] = scrambled[np.roll(lost, 7)]  # a patch whose vertices swapped places
    anchors = np.ones(mesh.n_vertices, dtype=bool)
    anchors[lost] = False
    updated, sure, _ = frame.replace(scrambled, anchors, np.zeros_like(anchors), 8, 0.3)
    assert np.array_equal(updated, identity)
    assert sure[lost].all() and not sure[anchors].any()
    assert len(np.unique(updated)) == len(updated)


def test_a_fold_is_seen_whichever_way_the_source_is_wound(sample_shapes):
    source, target = sample_shapes
    identity = np.arange(source.n_vertices)
    a = 10
    b = int(source.adjacency.indices[source.adjacency.indptr[a]])
    swapped = identity.copy()
    swapped[[a, b]] = swapped[[b, a]]  # the faces on edge a-b now land wound the other way
    for faces, winding in ((source.mesh.faces, 1), (source.mesh.faces[:, ::-1], -1)):
        frame = RigidFrame(mesh_from_arrays(source.mesh.vertices, faces), target.mesh,
                           local_geodesics(source.mesh, 30))
        assert frame.folds(swapped)[0] == winding
        assert not frame.folded(identity, winding).any()
        folded = frame.folded(swapped, winding)
        assert np.array_equal(frame.folds(swapped)[1], folded)
        assert folded[[a, b]].all() and folded.sum() < 10
        some = np.array([b, a, 200, 300])
        assert np.array_equal(frame.folded(swapped, winding, some), folded[some])
        partial = swapped.copy()
        partial[a] = -1  # faces with an unmapped corner fold nothing
        assert not frame.folded(partial, winding)[a]


def test_turned_faces_count_a_region_mapped_mirror_wise_whichever_way_the_source_is_wound(sample_shapes):
    """The identity onto a target whose faces in one region are wound the other way round: that
    region's images face against the target there, as a region mapped mirror-wise would."""
    source, target = sample_shapes
    identity = np.arange(source.n_vertices)
    faces = target.mesh.faces.copy()
    centres = target.mesh.vertices[faces].mean(axis=1)
    region = centres[:, 0] < np.quantile(centres[:, 0], 0.4)
    faces[region] = faces[region][:, ::-1]
    turned_target = mesh_from_arrays(target.mesh.vertices, faces)
    for source_faces in (source.mesh.faces, source.mesh.faces[:, ::-1]):
        source_mesh = mesh_from_arrays(source.mesh.vertices, source_faces)
        assert RigidFrame(source_mesh, target.mesh, local_geodesics(source.mesh, 30)).turned_faces(identity) == 0
        turned = RigidFrame(source_mesh, turned_target, local_geodesics(source.mesh, 30)).turned_faces(identity)
        assert 0.35 < turned < 0.45  # the region's 40% of the faces, give or take those on its border


def test_passes_that_reuse_the_previous_fits_place_as_a_full_refit(flipped_pair):
    """A pass refits only the vertices with a new anchor among their nearest (Placements); the
    passes must place every vertex exactly as passes that refit everything."""
    source, target = flipped_pair
    frame = RigidFrame(source, target, local_geodesics(source, 120))
    rng = np.random.default_rng(1)
    start = np.arange(source.n_vertices)
    for centre in rng.choice(source.n_vertices, 12, replace=False):  # a dozen scrambled patches
        patch = local_geodesics(source, 60).indices[centre]
        start[patch] = start[np.roll(patch, 5)]
    landmarks = frame.residuals(start, 8) < 0.3
    results = []
    for reuse in (False, True):
        mapping, anchors, fits = start, landmarks, None
        for _ in range(30):
            mapping, sure, fits = frame.replace(mapping, anchors, np.zeros_like(anchors), 8, 0.3,
                                                reuse=fits if reuse else None)
            if not (sure & ~anchors).any():
                break
            anchors = anchors | sure
        results.append(mapping)
    assert np.array_equal(*results)
    assert np.mean(results[0] == np.arange(source.n_vertices)) > np.mean(start == np.arange(source.n_vertices))


def test_fits_reused_after_new_anchors_are_the_fits_computed_afresh(flipped_pair):
    """Bit for bit, for every vertex: new anchors scattered over the shape fall among some vertices'
    nearest anchors, and only beyond them for others (whose fits are reused)."""
    source, target = flipped_pair
    frame = RigidFrame(source, target, local_geodesics(source, 60))
    rng = np.random.default_rng(2)
    mapping = np.arange(source.n_vertices)
    scrambled = rng.random(source.n_vertices) < 0.1
    mapping[scrambled] = rng.integers(0, source.n_vertices, scrambled.sum())  # fits with residuals
    anchors = rng.random(source.n_vertices) < 0.3
    movable = np.flatnonzero(~anchors)
    before = Placements.of(frame, movable, mapping, anchors, 8, None, None)
    more = anchors | (rng.random(source.n_vertices) < 0.05)
    movable = np.flatnonzero(~more)
    reused = Placements.of(frame, movable, mapping, more, 8, before, None)
    _assert_same_fits(reused, _fresh_fits(source, target, 60, movable, mapping, more), movable)


def _fresh_fits(source, target, ball, movable, mapping, anchors) -> Placements:
    """A first pass's fits on a frame that remembers no earlier pass."""
    return Placements.of(RigidFrame(source, target, local_geodesics(source, ball)), movable, mapping, anchors, 8,
                         None, None)


def _assert_same_fits(fits: Placements, fresh: Placements, movable: np.ndarray) -> None:
    assert np.array_equal(fits.fitted[movable], fresh.fitted[movable])
    assert np.array_equal(fits.reach[movable], fresh.reach[movable])
    fitted = movable[fresh.fitted[movable]]
    for name in ("residual", "predicted", "snap_candidates", "snap_distance"):
        assert np.array_equal(getattr(fits, name)[fitted], getattr(fresh, name)[fitted]), name


def test_fits_taken_over_from_the_last_iteration_are_the_fits_computed_afresh(flipped_pair):
    """An iteration's first pass takes the last iteration's fits over where they read the same anchors
    and images: bit for bit the fits of a frame with no memory, with only the others refitted."""
    source, target = flipped_pair
    frame = RigidFrame(source, target, local_geodesics(source, 60))
    rng = np.random.default_rng(3)
    mapping = np.arange(source.n_vertices)
    scrambled = rng.random(source.n_vertices) < 0.1
    mapping[scrambled] = rng.integers(0, source.n_vertices, scrambled.sum())
    anchors = rng.random(source.n_vertices) < 0.3
    Placements.of(frame, np.flatnonzero(~anchors), mapping, anchors, 8, None, None)
    moved = mapping.copy()  # the next iteration: a few images moved, a few anchors more and fewer
    shifted = rng.random(source.n_vertices) < 0.01
    moved[shifted] = rng.integers(0, source.n_vertices, shifted.sum())
    anchors = anchors ^ (rng.random(source.n_vertices) < 0.01)
    movable = np.flatnonzero(~anchors)
    refitted = []
    fit = frame.fit
    frame.fit = lambda vertices, *arguments, **keywords: (refitted.append(len(vertices)),
                                                          fit(vertices, *arguments, **keywords))[1]
    taken_over = Placements.of(frame, movable, moved, anchors, 8, None, None)
    assert 0 < refitted[0] < len(movable) * 0.8
    _assert_same_fits(taken_over, _fresh_fits(source, target, 60, movable, moved, anchors), movable)


@pytest.mark.slow  # a full default run on a 12.5k SCAPE pair
@pytest.mark.dataset
def test_rigid_landmarks_on_a_scape_tuning_pair():
    source = Shape(load_mesh(dataset("SCAPE", "mesh026.off")))
    target = Shape(load_mesh(dataset("SCAPE", "mesh030.off")))
    mapping = final_map(source, target, GemParameters())
    # Measured 94.0%, 91.1% without the rule on folded faces; the paper's isometric preset,
    # honest, 66.4% (benchmarks/results/landmarks.md).
    assert np.mean(mapping == np.arange(source.n_vertices)) > 0.92


def test_vertices_whose_edges_all_land_on_edges_stay_put(sample_shapes):
    source, target = sample_shapes
    identity = np.arange(source.n_vertices)
    kept = keeps_every_edge(source.adjacency, target.adjacency, identity)
    assert kept.all()  # one triangulation: the identity carries every edge
    swapped = identity.copy()
    a, b = 10, int(source.adjacency.indices[source.adjacency.indptr[10]])
    swapped[[a, b]] = swapped[[b, a]]  # two neighbours swapped: their other edges break
    kept = keeps_every_edge(source.adjacency, target.adjacency, swapped)
    assert not kept[[a, b]].any() and kept.sum() > source.n_vertices - 20
    frame = RigidFrame(source.mesh, target.mesh, local_geodesics(source.mesh, 120))
    anchors = np.zeros(source.n_vertices, dtype=bool)
    anchors[::2] = True
    updated, _, _ = frame.replace(swapped, anchors & kept, kept & ~anchors, 8, 0.3)
    assert np.array_equal(updated[kept], swapped[kept])  # never moved, right or not


@pytest.mark.dataset
@pytest.mark.slow
@pytest.mark.parametrize("source_name, target_name", [("mesh026", "mesh030"), ("mesh023", "mesh010")])
def test_shuffling_a_scape_target_moves_the_accuracy_by_under_two_points(source_name, target_name):
    source = load_mesh(dataset("SCAPE", f"{source_name}.off"))
    target = load_mesh(dataset("SCAPE", f"{target_name}.off"))
    plain = np.mean(final_map(Shape(source), Shape(target), GemParameters()) == np.arange(source.n_vertices))
    shuffled, new_index = shuffled_mesh(target, seed=7)
    moved = np.mean(final_map(Shape(source), Shape(shuffled), GemParameters()) == new_index)
    assert abs(plain - moved) < 0.02


def test_a_vertex_slid_off_right_neighbours_passes_the_residual_but_does_not_land_on_its_image(sample_shapes):
    """The residual reads a vertex's neighbours only; the landing also reads the vertex."""
    mesh = sample_shapes[0].mesh
    frame = RigidFrame(mesh, mesh, local_geodesics(mesh, 30))
    identity = np.arange(mesh.n_vertices)
    assert frame.residuals_and_landing(identity, 8)[1].all()
    slid, vertex = identity.copy(), 100
    slid[vertex] = sample_shapes[0].adjacency.indices[sample_shapes[0].adjacency.indptr[vertex]]
    assert frame.residuals(slid, 8)[vertex] < 1e-6
    residuals, lands = frame.residuals_and_landing(slid, 8)  # refits only around the slid vertex
    assert np.array_equal(residuals, frame.residuals(slid, 8))
    fresh = RigidFrame(mesh, mesh, local_geodesics(mesh, 30)).residuals_and_landing(slid, 8)
    assert np.array_equal(residuals, fresh[0]) and np.array_equal(lands, fresh[1])
    assert not lands[vertex]
    assert lands[frame.neighbours[vertex, 20:]].all()  # vertices further out fit around it


def test_the_last_state_settles_the_map_without_the_2_hop_step(flipped_pair):
    """After the iterations, rounds of the rigid test and re-placement alone: one more state, which
    puts back vertices the last iteration's 2-hop step had moved (15% of the edges flipped)."""
    source, target = flipped_pair
    params = GemParameters.preset("rigid-landmarks", two_hop_rounds=10, iterations=1)
    events = list(run_gem(Shape(source), Shape(target), params))
    states = [event for event in events if isinstance(event, IterationState)]
    assert [event.name for event in events if isinstance(event, Stage)][-1] == "settling"
    last_iteration, settled = states[-2:]
    assert (last_iteration.iteration, settled.iteration, settled.n_iterations) == (11, 12, 12)
    assert "settling" in settled.timings
    assert (last_iteration.after_iterations, settled.after_iterations) == (None, "settled map")
    truth = np.arange(source.n_vertices)
    accuracy = [100 * np.mean(state.correspondence == truth) for state in (last_iteration, settled)]
    assert accuracy[1] > accuracy[0] + 2


def test_the_distortion_rounds_keep_the_least_distorted_map(flipped_pair, monkeypatch):
    """The settled map goes through DISTORTION_ROUNDS more rounds whose landmarks must be locally
    undistorted; the state keeps the map of lowest mean LMD among the settled one and theirs, so it
    is never more distorted than the settled map alone (the rounds off)."""
    source, target = (Shape(mesh) for mesh in flipped_pair)
    params = GemParameters.preset("rigid-landmarks", two_hop_rounds=10, iterations=5)
    with_rounds = final_state(run_gem(source, target, params))
    monkeypatch.setattr(gem, "DISTORTION_ROUNDS", 0)
    without = final_state(run_gem(source, target, params))
    assert with_rounds.name == without.name == "settled map" and "distortion rounds" in with_rounds.timings
    means = [gem._mean_distortion(source, target, np.asarray(state.correspondence), params, None)
             for state in (with_rounds, without)]
    assert means[0] <= means[1]
    if means[0] < means[1]:  # another map: its landmarks are its own test's
        assert not np.array_equal(with_rounds.correspondence, without.correspondence)


@pytest.mark.dataset
@pytest.mark.slow  # two default runs on an 8000 -> 12000-vertex pair
def test_the_distortion_rounds_put_back_regions_that_slid(monkeypatch):
    """Multi-resolution FAUST 001 -> 002 (a settling dev pair): the settled map holds regions slid by a
    vertex or two at the shoulders, which pass the rigid test but not the LMD; let go and placed again
    from their undistorted neighbours, the map is more exact (91.8 -> 93.5% of the shared vertices)."""
    source = Shape(load_mesh(dataset("FAUST_multires", "8000", "tr_reg_001.off")))
    target = Shape(load_mesh(dataset("FAUST_multires", "12000", "tr_reg_002.off")))
    shared = np.arange(6890)
    with_rounds = final_state(run_gem(source, target, GemParameters()))
    monkeypatch.setattr(gem, "DISTORTION_ROUNDS", 0)
    without = final_state(run_gem(source, target, GemParameters()))
    exact = [np.mean(np.asarray(state.correspondence)[shared] == shared) for state in (with_rounds, without)]
    assert exact[0] > exact[1] + 0.01


@pytest.mark.parametrize("margin", [-9.0, 0.9])
def test_the_warm_ups_map_is_kept_where_the_check_finds_it_less_distorted(flipped_pair, monkeypatch, margin):
    """The check against the warm-up's map, with a margin that always passes it (-9: the
    warm-up's mean LMD below ten times the other's) and one that never does (0.9): kept after
    WARM_UP_CHECK iterations, with a note that gives both means, or the run goes on to settle."""
    source, target = (Shape(mesh) for mesh in flipped_pair)
    monkeypatch.setattr(gem, "SETTLING_CHECK_MARGIN", margin)
    monkeypatch.setattr(gem, "EARLY_CHECK_MARGIN", margin)
    params = GemParameters.preset("rigid-landmarks", two_hop_rounds=10, iterations=5)
    events = list(run_gem(source, target, params))
    states = [event for event in events if isinstance(event, IterationState)]
    notes = [event.text for event in events if isinstance(event, gem.Note) and "warm-up" in event.text]
    final = states[-1]
    if margin < 0:
        assert final.iteration == 10 + gem.WARM_UP_CHECK + 1 and final.name == "warm-up map"
        np.testing.assert_array_equal(final.correspondence, states[10].correspondence)
        before, after = (gem._mean_distortion(source, target, np.asarray(state.correspondence), params, None)
                         for state in (states[10], states[-2]))
        assert len(notes) == 1 and f"({before:.4f})" in notes[0] and f"({after:.4f})" in notes[0]
        assert "warm-up check" in final.timings and final.landmarks.any()
    else:
        assert final.iteration == 10 + 5 + 1 and final.name == "settled map" and not notes
        assert "LMD check" in final.timings and "LMD check" in states[10 + gem.WARM_UP_CHECK].timings


@pytest.mark.slow
def test_on_two_kids_with_glued_parts_the_warm_ups_map_is_kept_and_more_exact():
    """TOPKIDS kid04 -> kid12 (a dev pair): the rigid iterations reach across the parts glued
    where the kids touch themselves; the check keeps the warm-up's map, 2 points more exact
    than the settled map the run gives without the check."""
    from gem_viewer.engine.evaluate import ground_truth_from_references

    source, target = (Shape(load_mesh(dataset("TOPKIDS", f"{name}.off"))) for name in ("kid04", "kid12"))
    truth = ground_truth_from_references(dataset("TOPKIDS", "kid04_ref.txt"), source.n_vertices,
                                         target.n_vertices, dataset("TOPKIDS", "kid12_ref.txt"))
    kept = final_state(run_gem(source, target, GemParameters()))
    assert kept.name == "warm-up map"
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(gem, "SETTLING_CHECK_MARGIN", 1.0)  # never kept
        patch.setattr(gem, "EARLY_CHECK_MARGIN", 1.0)
        settled = final_state(run_gem(source, target, GemParameters()))
    assert settled.name == "settled map"
    assert truth.exact_fraction(kept.correspondence) > truth.exact_fraction(settled.correspondence) + 0.02


def test_a_recurrence_reads_later_steps_off_its_cycle():
    """Steps of a function with a cycle of period 3 after a tail of 2 (and of a fixed point):
    every later step read off the remembered ones is the step computed."""
    def step(value: int) -> int:
        return value + 1 if value < 4 else 2 + (value - 1) % 3  # 0 1 2 3 4 2 3 4 2 ...

    for start, period in ((0, 3), (7, 1)):
        def advance(value: int) -> int:
            return step(value) if start == 0 else 7  # the second: a fixed point from the first step

        recurrence, value = gem._Recurrence(0.0), start
        while not recurrence.returns(f"item {value}", np.array([value])):
            value = advance(value)
        later = [start]
        for _ in range(40):
            later.append(advance(later[-1]))
        assert [int(recurrence.step(index)[1][0]) for index in range(41)] == later
        assert [recurrence.step(index)[0] for index in range(41)] == [f"item {value}" for value in later]
        assert len(recurrence._steps) - 1 - recurrence._first == period


@pytest.mark.dataset
@pytest.mark.slow  # two default runs on a 12k TOPKIDS pair
def test_a_settling_cycle_gives_the_map_of_every_round_run(monkeypatch):
    """TOPKIDS kid07 -> kid00 settles into a cycle of rounds: the settled map read off it is the
    map (and the landmarks) of SETTLING_PASSES rounds computed one by one."""
    source, target = (Shape(load_mesh(dataset("TOPKIDS", name))) for name in ("kid07.off", "kid00.off"))
    rounds = []
    returns = gem._Recurrence.returns

    def remembered(self, item, mapping):
        rounds.append(isinstance(item, tuple) and returns(self, item, mapping))
        return rounds[-1]

    monkeypatch.setattr(gem._Recurrence, "returns", remembered)
    read_off = final_state(run_gem(source, target, GemParameters()))
    assert rounds[-1] and len(rounds) - rounds.index(True) < gem.SETTLING_PASSES  # it did cycle, early
    monkeypatch.setattr(gem._Recurrence, "returns", lambda self, item, mapping: returns(self, item, mapping)
                        and not isinstance(item, tuple))  # remembered, but the rounds never stop
    every_round = final_state(run_gem(source, target, GemParameters()))
    for field in ("correspondence", "landmarks", "lmd"):
        np.testing.assert_array_equal(getattr(read_off, field), getattr(every_round, field))


def _scrambled_frame(sample_shapes, ball: int, fraction: float, seed: int):
    """The sample pair's frame (balls of `ball`), a generator, and the identity map with about
    `fraction` of the vertices sent to random targets."""
    source, target = (shape.mesh for shape in sample_shapes)
    rng = np.random.default_rng(seed)
    mapping = np.arange(source.n_vertices)
    scrambled = rng.random(len(mapping)) < fraction
    mapping[scrambled] = rng.integers(0, target.n_vertices, scrambled.sum())
    return source, target, RigidFrame(source, target, local_geodesics(source, ball)), rng, mapping


def _reference_fit(points, images, weights):
    """Weighted Kabsch by SVD, the reflection fixed: (rotation, translation)."""
    centre_p, centre_q = weights @ points / weights.sum(), weights @ images / weights.sum()
    u, _, vt = np.linalg.svd(((points - centre_p) * weights[:, None]).T @ (images - centre_q))
    flip = np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T))])
    rotation = vt.T @ flip @ u.T
    return rotation, centre_q - rotation @ centre_p


def test_fits_are_the_weighted_kabsch_fits_with_their_affine_correction(sample_shapes):
    """The compiled fits against the textbook's: the SVD of the weighted cross-covariance for the
    rotation, then the ridge-regularised affine least squares for the carried position."""
    from gem_viewer.engine.rigid import AFFINE_RIDGE, DISTANCE_POWER, MIN_ANCHORS

    source, target, frame, rng, mapping = _scrambled_frame(sample_shapes, ball=30, fraction=0.2, seed=3)
    mapping[::7] = target.n_vertices - 1 - mapping[::7]  # whole reversed stretches: mirrored and scrambled fits
    anchors = rng.random(len(mapping)) < 0.7
    vertices = np.arange(source.n_vertices)
    fitted, residual, carried, _ = frame.fit(vertices, mapping, anchors, 8, place=True)
    nearest, is_anchor = frame.nearest_anchors(vertices, anchors, 8)
    assert np.array_equal(fitted, is_anchor.sum(axis=1) >= MIN_ANCHORS) and fitted.mean() > 0.9
    for at, vertex in enumerate(vertices[fitted][::25]):
        row = np.flatnonzero(fitted)[at * 25]
        chosen = frame.neighbours[vertex, nearest[row]]
        points, images = frame.source[chosen], frame.target[mapping[chosen]]
        weights = is_anchor[row].astype(float)
        rotation, translation = _reference_fit(points, images, weights)
        assert np.linalg.det(rotation) > 0
        moved = points @ rotation.T + translation
        expected = np.sqrt(weights @ ((moved - images) ** 2).sum(axis=1) / weights.sum()) / frame.unit
        assert residual[at * 25] == pytest.approx(expected, rel=1e-9, abs=1e-12)
        closeness = weights / frame.distances[vertex, nearest[row]] ** DISTANCE_POWER
        rotation, translation = _reference_fit(points, images, closeness)
        centre = rotation @ frame.source[vertex] + translation
        design = np.column_stack([(points @ rotation.T + translation - centre) / frame.unit, np.ones(len(points))])
        ridge = AFFINE_RIDGE * closeness.sum() * np.eye(4)[:, :3]
        affine = np.linalg.solve(design.T @ (closeness[:, None] * design) + np.diag(ridge.sum(axis=1)),
                                 design.T @ (closeness[:, None] * (images - centre) / frame.unit) + ridge)
        assert np.allclose(carried[at * 25], centre + affine[3] * frame.unit, rtol=0, atol=1e-9 * frame.unit)


def test_folds_read_each_faces_image_against_the_targets_normals(sample_shapes):
    """The compiled folds against the textbook's: per face, (b - a) x (c - a) of its image dotted
    with the target's normals at the image's corners; a vertex folds where one of its mapped
    faces reads <= 0 under the winding."""
    source, target, frame, rng, mapping = _scrambled_frame(sample_shapes, ball=10, fraction=0.1, seed=8)
    mapping[rng.random(len(mapping)) < 0.05] = -1
    corners = mapping[source.faces]
    mapped = (corners >= 0).all(axis=1)
    a, b, c = (target.vertices[corners[mapped, i]] for i in range(3))
    expected = np.full(len(source.faces), np.nan)
    expected[mapped] = np.sum(np.cross(b - a, c - a) * target.vertex_normals[corners[mapped]].sum(axis=1), axis=1)
    winding, folded = frame.folds(mapping)
    assert winding == 1
    facing_against = np.zeros(len(source.faces), dtype=bool)
    facing_against[mapped] = expected[mapped] <= 0
    assert 0.01 < facing_against.mean() < 0.5  # scrambled faces turn, the others do not
    folded_expected = np.zeros(source.n_vertices, dtype=bool)
    folded_expected[source.faces[facing_against].ravel()] = True
    assert np.array_equal(folded, folded_expected)
    some = rng.choice(source.n_vertices, 200, replace=False)
    assert np.array_equal(frame.folded(mapping, -1, some), np.isin(some, source.faces[mapped & ~facing_against]) |
                          np.isin(some, source.faces[mapped & (expected == 0)]))
