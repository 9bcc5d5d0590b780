"""The 2D-GEM generator on the bundled sample pairs."""

import numpy as np
import pytest
import scipy.sparse as sp

from gem_viewer.engine.errors import Cancelled, ParameterError
from gem_viewer.engine.evaluate import ground_truth_from_file
from gem_viewer.engine.distortion import local_mapping_distortion
from gem_viewer.engine.gem import IterationState, Note, OperatorsReady, Stage, final_state, run_gem, two_hop_step
from gem_viewer.engine.matching import greedy_sparse
from gem_viewer.engine.mesh import load_mesh
from gem_viewer.engine.params import GemParameters
from gem_viewer.samples import sample_pair
from gem_viewer.engine.shape import Shape


def _states(source, target, params, **kwargs):
    events = list(run_gem(source, target, params, **kwargs))
    return [e for e in events if isinstance(e, IterationState)], [e for e in events if not isinstance(e, IterationState)]


def _names(events):
    return [event.name for event in events if isinstance(event, Stage)]


@pytest.fixture(scope="module")
def isometric_run(sample_shapes):
    return _states(*sample_shapes, GemParameters.preset("isometric"))


@pytest.fixture(scope="module")
def glued():
    pair = sample_pair("creature-glued")
    source, target = load_mesh(pair.source), load_mesh(pair.target)
    truth = ground_truth_from_file(pair.ground_truth, source.n_vertices, target.n_vertices)
    return Shape(source), Shape(target), truth


def test_isometric_preset_on_the_sample_pair(isometric_run, sample_shapes):
    states, stages = isometric_run
    assert [s.iteration for s in states] == list(range(11))
    assert _names(stages)[:2] == ["descriptors", "operators"]
    assert {"eigenvectors", "geodesics", "initial map"} <= set(_names(stages))
    n = sample_shapes[0].n_vertices
    accuracy = [np.mean(s.correspondence == np.arange(n)) for s in states]
    assert accuracy[-1] > 0.95 and accuracy[-1] > accuracy[0] + 0.2
    final = states[-1]
    assert final.correspondence.shape == (n,) and not final.filled.any()
    assert len(np.unique(final.correspondence)) == n  # injective
    assert 0 < final.n_landmarks <= n and np.all(np.isfinite(final.lmd))
    assert np.all(final.lmd[final.landmarks] < final.threshold)
    assert states[0].n_landmarks == 0 and np.all(np.isnan(states[0].lmd))
    computed = [s for s in states[1:] if s.timings]  # after a fixed point, states repeat without timings
    assert all(set(s.timings) in ({"2-hop", "LMD", "spectral"}, {"2-hop", "LMD"}) for s in computed)
    assert all(np.array_equal(s.correspondence, computed[-1].correspondence) for s in states[computed[-1].iteration:])
    with pytest.raises(ValueError):
        final.correspondence[0] = 1  # states are read-only snapshots


def test_two_hop_rounds_once_a_map_comes_back_are_the_rounds_it_would_compute(sample_shapes):
    source, target = sample_shapes  # as many vertices each: the internal direction is the caller's
    params = GemParameters(iterations=1)
    states, _ = _states(source, target, params)
    warm_up = states[1:params.two_hop_rounds + 1]
    assert [s.iteration for s in warm_up] == list(range(1, params.two_hop_rounds + 1))
    repeated = [s.iteration for s in warm_up if not s.timings]
    assert repeated and repeated == list(range(repeated[0], params.two_hop_rounds + 1))  # the creature's settle
    positions = target.mesh.vertices / target.mesh.mean_edge_length
    for round_ in repeated:
        computed = two_hop_step(target.two_ring, source.two_ring, states[round_ - 1].correspondence,
                                positions_n=positions)
        assert np.array_equal(computed, states[round_].correspondence)


def test_same_inputs_give_the_same_map(isometric_run):
    pair = sample_pair("creature")
    fresh = Shape(load_mesh(pair.source)), Shape(load_mesh(pair.target))
    again, _ = _states(*fresh, GemParameters.preset("isometric", iterations=3))
    assert all(np.array_equal(a.correspondence, b.correspondence) for a, b in zip(again, isometric_run[0][:4]))


def test_non_isometric_preset_on_the_glued_pair(glued):
    source, target, truth = glued
    states, _ = _states(source, target, GemParameters.preset("non-isometric", iterations=30))
    known = truth.targets >= 0
    accuracy = [np.mean(s.correspondence[known] == truth.targets[known]) for s in states]
    assert accuracy[-1] > 0.8
    assert all(s.n_landmarks == source.n_vertices for s in states[1:])  # LMD off: all landmarks


def test_preprocessing_ends_with_one_operators_ready_before_the_initial_map(isometric_run):
    states, events = isometric_run
    assert {type(event) for event in events} == {Stage, OperatorsReady}  # the sample pair needs no note
    (ready,) = [i for i, event in enumerate(events) if isinstance(event, OperatorsReady)]
    assert _names(events[ready + 1:]) == ["initial map"] and "geodesics" in _names(events[:ready])
    assert events[ready].elapsed <= states[0].elapsed


def test_final_state_is_the_runs_last_state_and_passes_its_notes_on(glued):
    glued_shape, pose_a, _ = glued
    notes = []
    final = final_state(run_gem(pose_a, glued_shape, GemParameters.preset("non-isometric", iterations=3)), notes.append)
    assert final.iteration == final.n_iterations == 3
    assert len(notes) == 1 and notes[0].startswith("the source has more vertices than the target")
    with pytest.raises(ValueError, match="no IterationState"):
        final_state([Note("a note, and no run", 0.0)])


def test_the_references_threshold_of_100_is_the_lmd_off(glued):
    source, target, _ = glued
    off, off_stages = _states(source, target, GemParameters.preset("non-isometric", iterations=8))
    literal, _ = _states(source, target, GemParameters.preset("non-isometric", iterations=8, thresholds=(100.0,)))
    assert all(np.array_equal(a.correspondence, b.correspondence) for a, b in zip(off, literal, strict=True))
    assert all(state.landmarks.all() and np.nanmax(state.lmd) < 5 for state in literal[1:])
    assert "geodesics" not in _names(off_stages)


def test_larger_source_is_matched_through_the_smaller_shape(glued):
    glued_shape, pose_a, truth = glued
    params = GemParameters.preset("non-isometric", iterations=20)
    forward = _states(glued_shape, pose_a, params)[0][-1]
    backward = _states(pose_a, glued_shape, params)[0][-1]
    assert backward.correspondence.shape == (pose_a.n_vertices,)
    assert backward.filled.sum() == pose_a.n_vertices - glued_shape.n_vertices
    # The injective part is the inverse of the forward map.
    assert np.array_equal(backward.correspondence[forward.correspondence], np.arange(glued_shape.n_vertices))
    assert np.all(backward.correspondence >= 0)


def test_lmd_off_skips_geodesics_and_eigenvectors(sample_shapes):
    states, stages = _states(*sample_shapes, GemParameters.preset("isometric", thresholds=None, iterations=2, k=9999))
    assert not {"geodesics", "eigenvectors"} & set(_names(stages))
    assert all(s.landmarks.all() and s.threshold is None for s in states[1:])


def test_cancel_stops_and_keeps_the_last_state(sample_shapes):
    seen = []

    def cancel():
        return len(seen) >= 2

    with pytest.raises(Cancelled):
        for event in run_gem(*sample_shapes, GemParameters.preset("isometric"), cancel=cancel):
            if isinstance(event, IterationState):
                seen.append(event)
    assert [s.iteration for s in seen] == [0, 1]


def test_unrunnable_combinations_are_refused(sample_shapes):
    with pytest.raises(ParameterError, match="released-code protocol"):
        list(run_gem(*sample_shapes, GemParameters.preset("isometric", protocol="released-code")))
    with pytest.raises(ParameterError, match="k = 5000 eigenvectors need meshes of more than 5000 vertices"):
        list(run_gem(*sample_shapes, GemParameters.preset("isometric", k=5000)))


def test_lmd_is_zero_for_the_identity_between_identical_meshes(sample_shapes):
    source, _ = sample_shapes
    balls_m, balls_n = source.geodesic_balls(30), source.geodesic_balls(120)
    identity = np.arange(source.n_vertices)
    for released in (False, True):
        lmd = local_mapping_distortion(balls_m, balls_n, source.vertex_areas, identity, released_code=released)
        assert np.allclose(lmd, 0.0)
    shifted = identity.copy()
    shifted[:50] = shifted[50:100]
    assert (local_mapping_distortion(balls_m, balls_n, source.vertex_areas, shifted)[:50] > 0).all()


def test_two_hop_step_keeps_the_identity_on_identical_connectivity(sample_shapes):
    source, target = sample_shapes
    identity = np.arange(source.n_vertices)
    assert np.array_equal(two_hop_step(target.two_ring, source.two_ring, identity), identity)


def test_a_start_map_replaces_the_shot_map(sample_shapes):
    source, target = sample_shapes
    n = source.n_vertices
    start = np.arange(n)
    start[::3] = -1  # a partial map is fine: the first 2-hop step completes it
    states, stages = _states(source, target, GemParameters.preset("isometric", iterations=2), start_map=start)
    assert "descriptors" not in _names(stages)
    assert np.array_equal(states[0].correspondence, start)
    assert np.mean(states[-1].correspondence == np.arange(n)) > 0.99
    with pytest.raises(ParameterError, match="one target index per source vertex"):
        list(run_gem(source, target, GemParameters.preset("isometric"), start_map=start[:10]))


def test_a_target_at_another_scale_matches_as_well(sample_shapes):
    from gem_viewer.engine.mesh import mesh_from_arrays

    source, target = sample_shapes
    scaled = Shape(mesh_from_arrays(target.mesh.vertices * 1000.0, target.mesh.faces, name="in millimetres"))
    params = GemParameters.preset("isometric", iterations=3)
    plain, _ = _states(source, target, params)
    states, stages = _states(source, scaled, params)
    assert any(isinstance(s, Note) and "999.5-fold" in s.text for s in stages)  # the poses' areas differ a little
    truth = np.arange(source.n_vertices)
    assert states[-1].n_landmarks > 0.9 * plain[-1].n_landmarks
    assert np.mean(states[-1].correspondence == truth) > np.mean(plain[-1].correspondence == truth) - 0.01


def test_a_run_that_cannot_fit_in_memory_is_refused_before_it_starts(sample_shapes, monkeypatch):
    from gem_viewer.engine.errors import MemoryLimitError
    from gem_viewer.engine.plan import estimated_bytes

    params = GemParameters.preset("isometric")
    needed = estimated_bytes(sample_shapes[0].n_vertices, sample_shapes[1].n_vertices, params)
    assert 50e6 < needed < 500e6  # linear in n: tens of MB at 3.3k vertices
    monkeypatch.setenv("GEM_VIEWER_MEMORY_LIMIT", str(int(needed // 2)))
    with pytest.raises(MemoryLimitError, match=r"needs about \d+ MB, only \d+ MB is available"):
        next(run_gem(*sample_shapes, params))


def test_fractional_e_and_the_filter(sample_shapes):
    from gem_viewer.engine.gem import filter_weights

    weights = filter_weights(np.array([-1e-16, 0.5]), np.array([0.0, 0.5, 0.25]), 2.6)
    assert weights.shape == (2, 3) and np.isfinite(weights).all() and weights[1, 1] == 1.0
    assert np.all(filter_weights(np.array([0.1, 0.14]), np.array([0.12]), 10.0) == 1.0)  # numerically flat
    states, _ = _states(*sample_shapes, GemParameters.preset("isometric", k=25, e=2.6, iterations=2))
    assert len(states) == 3


def test_check_run_is_what_run_gem_checks():
    from gem_viewer.engine.gem import check_run

    check_run(GemParameters.preset("isometric"), 3000, 3000)
    with pytest.raises(ParameterError, match="k = 500 .* tiny.off has 400"):
        check_run(GemParameters.preset("isometric"), 400, 3000, smaller_label="tiny.off")
    check_run(GemParameters.preset("isometric", thresholds=None), 400, 3000)  # no eigenvectors needed
    with pytest.raises(ParameterError, match="released-code"):
        check_run(GemParameters.preset("isometric", protocol="released-code"), 3000, 3000)


def _recurring(glued_shape, pose_a, iterations):
    """The glued -> pose A run, and the 2-hop rounds run one by one from its initial map."""
    states, _ = _states(glued_shape, pose_a, GemParameters.preset("non-isometric", iterations=iterations))
    rounds = [states[0].correspondence]
    for _ in range(iterations):
        rounds.append(two_hop_step(pose_a.two_ring, glued_shape.two_ring, rounds[-1]))
    return states, rounds


def test_lmd_off_loop_stops_where_the_maps_recur_and_reports_the_same_states(glued):
    glued_shape, pose_a, _ = glued
    states, rounds = _recurring(glued_shape, pose_a, 60)
    assert [s.iteration for s in states] == list(range(61))
    assert all(np.array_equal(s.correspondence, r) for s, r in zip(states, rounds, strict=True))
    computed = [s.iteration for s in states if s.timings]
    assert computed[-1] < 60 and all(not s.timings for s in states[computed[-1] + 1:])  # the stop happened
    assert all(s.landmarks.all() and s.threshold is None for s in states[1:])


def test_cancel_during_preprocessing_leaves_no_worker_running():
    import threading

    pair = sample_pair("creature")
    shapes = Shape(load_mesh(pair.source), cache_dir=None), Shape(load_mesh(pair.target), cache_dir=None)
    stages = []
    with pytest.raises(Cancelled):
        for event in run_gem(*shapes, GemParameters.preset("isometric"), cancel=lambda: "eigenvectors" in stages):
            stages.append(getattr(event, "name", None))
    assert stages[-1] == "eigenvectors"
    assert not [thread for thread in threading.enumerate() if thread.name.startswith("gem-")]


def test_the_two_hop_step_scores_w2n_p_w2m_also_for_a_partial_map(sample_shapes):
    """The step forms W2_N P W2_M straight from the rings and the map (kernels.two_hop_scores, on
    any range of columns: the step scores two halves side by side), each column by score
    descending: the same scores and the same matching, also where a partial start map leaves
    vertices unmapped (their columns of P are zero)."""
    from gem_viewer.engine.kernels import two_hop_scores

    source, target = sample_shapes
    rng = np.random.default_rng(4)
    mapping = rng.permutation(target.n_vertices)[:source.n_vertices]
    mapping[rng.choice(source.n_vertices, source.n_vertices // 4, replace=False)] = -1
    mapped = np.flatnonzero(mapping >= 0)
    permutation = sp.csr_matrix((np.ones(len(mapped)), (mapping[mapped], mapped)),
                                shape=(target.n_vertices, source.n_vertices))
    product = (target.two_ring @ permutation @ source.two_ring).toarray()
    ring_n, ring_m = sp.csc_matrix(target.two_ring), sp.csc_matrix(source.two_ring)
    for first, last in ((0, source.n_vertices), (0, 217), (217, source.n_vertices)):  # all, and the step's halves
        indptr, rows, counts = two_hop_scores(ring_n.indptr, ring_n.indices, ring_m.indptr, ring_m.indices, mapping,
                                              target.n_vertices, first, last)
        assert np.array_equal(sp.csc_matrix((counts, rows, indptr), shape=(target.n_vertices, last - first)).toarray(),
                              product[:, first:last])
        assert all((np.diff(counts[start:end]) <= 0).all() for start, end in zip(indptr[:-1], indptr[1:]))
    expected = greedy_sparse(sp.csr_matrix(product))
    assert np.array_equal(two_hop_step(target.two_ring, source.two_ring, mapping), expected)


def test_the_largest_e_gives_exact_weights_without_a_warning():
    import warnings

    from gem_viewer.engine.gem import filter_weights

    values = np.linspace(0.0, 2.0, 5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # issue 23: e = 1000 printed numpy's overflow warning
        weights = filter_weights(values, values, 1000.0)
    assert np.array_equal(weights.diagonal(), np.ones(5)) and weights[4, 0] == 0.0
