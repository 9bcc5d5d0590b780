"""The viewer's Session and displays without Qt or a display: what the window observes and draws,
driven with the real engine on the bundled sample pair."""

import subprocess
import sys

import numpy as np
import pytest

from gem_viewer.app import colors, display
from gem_viewer.app.display import (DISPLAYS, colour_scale, describe_pick, iteration_text, landmark_points, legend,
                                    surface_colors, thinned)
from gem_viewer.app.engine_host import ProcessEngine, ThreadEngine
from gem_viewer.app.jobs import PairSpec, load_pair
from gem_viewer.app.session import Change, Job, JobState, Outcome, Session
from gem_viewer.engine.correspondence import write_correspondence
from gem_viewer.engine.errors import GemError, ParameterError
from gem_viewer.engine.evaluate import identity_ground_truth
from gem_viewer.engine.gem import IterationState, Stage
from gem_viewer.engine.params import GemParameters
from gem_viewer.samples import sample_pair

QUICK = GemParameters.preset("isometric", k=30, iterations=2)


def _drain(generator):
    """Run a job generator to its end: its yielded items and its return value."""
    items = []
    while True:
        try:
            items.append(next(generator))
        except StopIteration as stop:
            return items, stop.value


@pytest.fixture(scope="module")
def loaded():
    pair = sample_pair("creature")
    return _drain(load_pair(PairSpec(pair.source, pair.target, "identity"), lambda: False))[1]


@pytest.fixture(scope="module")
def run_states(loaded):
    engine = ThreadEngine()
    events, _ = _drain(engine.run(loaded.source, loaded.target, QUICK, True, None, lambda: False))
    return engine, [event for event in events if isinstance(event, IterationState)]


@pytest.fixture()
def session(loaded):
    session = Session()
    session.set_pair(loaded)
    return session


def _watch(session):
    changes = []
    session.observe(changes.append)
    return changes


def test_the_session_and_displays_import_no_qt():
    code = ("import sys, gem_viewer.app.session, gem_viewer.app.controller, gem_viewer.app.display, "
            "gem_viewer.app.script, "
            "gem_viewer.app.engine_host, gem_viewer.app.main; "
            "print(sorted(m for m in sys.modules if m.startswith(('PyQt5', 'vtk', 'pyvista'))))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "[]"


def test_a_run_fills_the_history_and_the_shown_iteration_follows_it(session, run_states):
    _, states = run_states
    changes = _watch(session)
    session.begin_run(QUICK)
    for state in states:
        session.add_state(state)
    assert changes == [Change.MAP] * len(states)
    assert [state.iteration for state in session.history] == [0, 1, 2]
    assert session.history_params == QUICK and session.shown == 2
    truth = session.pair.truth.targets
    assert session.exact == [float(np.mean(state.correspondence == truth)) for state in states]
    session.show_iteration(7)  # clamped to the last one
    assert session.shown == 2 and session.follow_latest
    session.show_iteration(0)
    assert session.shown == 0 and not session.follow_latest and changes[-1] is Change.SHOWN
    assert "Iteration 0/2" in iteration_text(session)


def test_the_state_after_the_iterations_is_named_by_its_step(session, loaded):
    """The default's last state settles the map after the iterations: the line names it, not "Iteration 4/4"."""
    params = GemParameters.preset("rigid-landmarks", two_hop_rounds=2, iterations=1)
    events, _ = _drain(ThreadEngine().run(loaded.source, loaded.target, params, True, None, lambda: False))
    session.begin_run(params)
    for state in (event for event in events if isinstance(event, IterationState)):
        session.add_state(state)
    assert iteration_text(session).startswith("<b>Settled map</b> (after iteration 3)")
    session.show_iteration(3)
    assert iteration_text(session).startswith("<b>Iteration 3/3</b>")


def test_a_new_run_replaces_the_map_only_when_its_first_state_arrives(session, run_states):
    _, states = run_states
    session.begin_run(QUICK)
    for state in states:
        session.add_state(state)
    session.begin_run(QUICK)  # a second run that fails before any state: the first one stays
    assert len(session.history) == 3 and session.history_params == QUICK
    session.add_state(states[0])
    assert len(session.history) == 1


@pytest.mark.parametrize("suffix", [".txt", ".csv", ".npy", ".mat"])
def test_a_map_file_is_shown_like_a_run(session, run_states, tmp_path, suffix):
    final = run_states[1][-1].correspondence
    path = tmp_path / f"map{suffix}"
    write_correspondence(path, final)
    session.open_map(path)
    (state,) = session.history
    assert np.array_equal(state.correspondence, final) and session.history_params is None
    assert session.exact == [float(np.mean(final == session.pair.truth.targets))]
    assert f"Map from map{suffix}" in iteration_text(session)
    source, target = surface_colors(session, "colour")
    assert np.array_equal(source, session.pair.target_colors[final])


def test_a_one_based_text_map_is_read_as_its_header_says(session, tmp_path):
    mapping = np.arange(session.pair.source.n_vertices)[::-1].copy()
    write_correspondence(tmp_path / "one.txt", mapping, one_based=True)
    session.open_map(tmp_path / "one.txt")
    assert np.array_equal(session.history[0].correspondence, mapping)


@pytest.mark.parametrize("problem", ["too long", "out of range", "not a map"])
def test_a_wrong_map_file_is_refused_in_one_line_and_the_shown_map_stays(session, run_states, tmp_path, problem):
    states = run_states[1]
    session.begin_run(QUICK)
    for state in states:
        session.add_state(state)
    n_source, n_target = session.pair.source.n_vertices, session.pair.target.n_vertices
    path = tmp_path / "bad.txt"
    if problem == "too long":
        write_correspondence(path, np.zeros(n_source + 5, dtype=np.int64))
    elif problem == "out of range":
        write_correspondence(path, np.full(n_source, n_target, dtype=np.int64))
    else:
        path.write_text("this is not a map\n")
    changes = _watch(session)
    with pytest.raises(GemError) as raised:
        session.open_map(path)
    message = str(raised.value)
    assert message.startswith(str(path)) and "\n" not in message
    assert len(session.history) == 3 and changes == []


def test_a_partial_map_leaves_unmapped_vertices_grey_and_counts_them_wrong(session, loaded, tmp_path):
    mapping = np.arange(loaded.source.n_vertices)
    mapping[::3] = -1
    session.open_map(_saved(mapping, tmp_path))
    source, _ = surface_colors(session, "colour")
    assert np.array_equal(source[0], colors.UNKNOWN) and not np.array_equal(source[1], colors.UNKNOWN)
    errors = next(ThreadEngine().errors(loaded.target, mapping, session.pair.truth, colors.ERROR_CAP, lambda: False))
    assert np.isinf(errors[::3]).all() and (errors[1::3] == 0).all()
    assert "mapped" in iteration_text(session) and session.exact[0] == pytest.approx(np.mean(mapping >= 0))


def _saved(mapping, folder, name="map.npy"):
    path = folder / name
    np.save(path, mapping)
    return path


def test_two_maps_are_compared_where_they_disagree(session, run_states, tmp_path):
    initial, final = run_states[1][0].correspondence, run_states[1][-1].correspondence
    session.open_map(_saved(final, tmp_path, "final.npy"))
    session.compare_with_file(_saved(initial, tmp_path, "initial.npy"))
    assert session.comparison.label == "initial.npy"
    disagree = session.disagreement()
    assert np.array_equal(disagree, initial != final) and disagree.any()
    source, _ = surface_colors(session, "disagreement")
    assert np.array_equal(source[disagree], np.broadcast_to(colors.DISAGREE, (disagree.sum(), 3)))
    assert f"{disagree.sum():,} vertices mapped elsewhere by initial.npy" in legend(session, "disagreement", False)
    wanted = {key: (mapping, cap) for key, mapping, cap in session.missing_errors()}
    assert set(wanted) == {0, "comparison"} and np.array_equal(wanted["comparison"][0], initial)
    # The shown map's errors are searched all the way (its mean error), the comparison's as far as the curve.
    assert wanted[0][1] is None and wanted["comparison"][1] == colors.ERROR_CAP
    session.compare_with_shown()
    assert not session.disagreement().any()


def test_a_ground_truth_that_does_not_fit_keeps_the_previous_one(session, tmp_path):
    before = session.pair.truth
    write_correspondence(tmp_path / "far.txt", np.full(session.pair.source.n_vertices, 10 ** 6))
    with pytest.raises(GemError, match="far.txt"):
        session.set_ground_truth(str(tmp_path / "far.txt"))
    assert session.pair.truth is before and session.pair.spec.ground_truth == "identity"


def test_late_measures_of_a_replaced_truth_are_dropped(session, run_states, tmp_path):
    session.open_map(_saved(run_states[1][-1].correspondence, tmp_path))
    generation = session.generation
    session.set_ground_truth(None)  # no truth now
    assert session.pair.truth is None and np.isnan(session.exact[0])
    assert not session.set_measure("errors", generation, 0, np.zeros(3))
    assert session.set_measure("distortion", session.generation, 0, np.zeros(3)) and 0 in session.distortion


def test_the_job_is_an_explicit_state(session):
    changes = _watch(session)
    assert session.job_state is JobState.IDLE and not session.busy
    session.begin_job(Job.RUN)
    assert session.busy and session.job is Job.RUN and session.job_state is JobState.WORKING
    session.cancelling()
    assert session.job_state is JobState.CANCELLING
    session.job_ended(Outcome.CANCELLED)
    assert session.end_job() is Job.RUN and session.job_state is JobState.IDLE
    assert session.outcome is Outcome.CANCELLED and not session.completed_run
    assert changes == [Change.JOB] * 3


def test_the_picked_vertex_is_described_with_its_match_and_truth(session, run_states, tmp_path):
    final = run_states[1][-1].correspondence
    session.open_map(_saved(final, tmp_path))
    session.errors[0] = np.zeros(len(final))
    vertex = int(np.flatnonzero(final == np.arange(len(final)))[0])
    session.pick(vertex)
    pick = describe_pick(session)
    assert pick.source_markers == [vertex] and pick.target_markers == [vertex, vertex]
    assert "geodesic error 0 (exact)" in pick.text and "LMD" not in pick.text  # a file's map has no test
    session.begin_run(QUICK)
    for state in run_states[1]:
        session.add_state(state)
    session.pick(vertex)
    final = session.state()
    assert f"(LMD {final.lmd[vertex]:.3g})" in describe_pick(session).text


def test_the_distortion_is_zero_for_an_isometry_and_grows_with_a_shuffle(loaded):
    engine = ThreadEngine()
    mesh = loaded.source
    identity = np.arange(mesh.n_vertices)
    exact = next(engine.distortion(mesh, mesh, identity, QUICK, lambda: False))
    assert np.allclose(exact[np.isfinite(exact)], 0) and np.isfinite(exact).mean() > 0.99
    shuffled = identity.copy()
    rows = np.random.default_rng(0).choice(mesh.n_vertices, 300, replace=False)
    shuffled[rows] = shuffled[np.random.default_rng(1).permutation(rows)]
    noisy = next(engine.distortion(mesh, mesh, shuffled, QUICK, lambda: False))
    assert np.nanmean(noisy[rows]) > 0.2 > np.nanmean(exact)


def test_the_distortion_display_has_its_scale(session, run_states, tmp_path):
    session.open_map(_saved(run_states[1][-1].correspondence, tmp_path))
    grey, _ = surface_colors(session, "distortion")  # not computed yet
    assert (grey == colors.UNKNOWN).all()
    values = np.linspace(0, 1, session.pair.source.n_vertices)
    session.set_measure("distortion", session.generation, 0, values)
    source, _ = surface_colors(session, "distortion")
    assert np.array_equal(source[0], colors.HEAT_TABLE[0]) and np.array_equal(source[-1], colors.HEAT_TABLE[-1])
    assert "colour bar" in legend(session, "distortion", False)
    ticks = colour_scale("distortion").ticks()
    assert ticks[0] == (0.0, "0") and ticks[-1] == (colors.DISTORTION_CAP, f"≥ {colors.DISTORTION_CAP:g}")
    assert [text for _, text in colour_scale("error").ticks()] == ["0", "0.05", "0.1", "0.15", "0.2", "≥ 0.25"]
    assert colour_scale("colour") is None


def test_the_texture_is_carried_through_the_map(session, run_states, tmp_path):
    final = run_states[1][-1].correspondence
    session.open_map(_saved(final, tmp_path))
    for key, stripes in (("texture", False), ("stripes", True)):
        source, target = surface_colors(session, key)
        assert np.array_equal(target, colors.texture_colors(session.pair.target.vertices, stripes))
        assert np.array_equal(source, target[final])
        assert len(np.unique(target, axis=0)) == 2
        assert 0.3 < (target == colors.TEXTURE_DARK).all(axis=1).mean() < 0.7


def test_every_display_draws_without_a_map(session):
    for key in DISPLAYS:
        source, target = surface_colors(session, key)
        assert source.shape == (session.pair.source.n_vertices, 3)
        assert target.shape == (session.pair.target.n_vertices, 3)


def test_errors_cross_the_process_pipe_with_their_type(loaded):
    engine = ProcessEngine()
    try:
        bad_start = np.zeros(5, dtype=np.int64)
        with pytest.raises(ParameterError, match="a start map needs one target index per source vertex"):
            list(engine.run(loaded.source, loaded.target, QUICK, True, bad_start, lambda: False))
        truth = identity_ground_truth(10, 10)
        with pytest.raises(GemError) as raised:
            list(engine.errors(loaded.target, np.arange(loaded.source.n_vertices), truth, None, lambda: False))
        assert type(raised.value).__name__ == "GroundTruthError"
    finally:
        engine.close()


def test_a_start_map_is_where_the_run_begins(loaded, run_states):
    engine, states = run_states
    start = states[-1].correspondence
    events, _ = _drain(engine.run(loaded.source, loaded.target, QUICK, True, start, lambda: False))
    refined = [event for event in events if isinstance(event, IterationState)]
    assert np.array_equal(refined[0].correspondence, start)
    assert "descriptors" not in [event.name for event in events if isinstance(event, Stage)]


def test_landmark_points_are_thinned_to_the_same_landmarks_on_both_sides(session, run_states, monkeypatch):
    _, states = run_states
    session.begin_run(QUICK)
    for state in states:
        session.add_state(state)
    previous, state = states[-2], states[-1]
    change = colors.LandmarkChange.between(previous.landmarks, state.landmarks)
    kept, gained, lost = (np.flatnonzero(mask) for mask in (change.kept, change.gained, change.lost))
    monkeypatch.setattr(display, "MAX_POINTS", max(len(kept), len(gained), len(lost)))
    every = landmark_points(session)
    assert np.array_equal(every.source_kept, kept) and np.array_equal(every.target_kept, state.correspondence[kept])
    assert np.array_equal(every.source_changed, np.concatenate([gained, lost]))
    assert "drawn" not in legend(session, "colour", True)

    limit = len(kept) // 10
    assert limit > 20 and len(lost) > 0
    monkeypatch.setattr(display, "MAX_POINTS", limit)
    points = landmark_points(session)
    assert len(points.source_kept) == limit and np.isin(points.source_kept, kept).all()
    assert np.array_equal(points.target_kept, state.correspondence[points.source_kept])
    n_gained = min(len(gained), limit)
    shown_gained, shown_lost = points.source_changed[:n_gained], points.source_changed[n_gained:]
    assert np.isin(shown_gained, gained).all() and np.isin(shown_lost, lost).all()
    assert len(shown_lost) == min(len(lost), limit)
    assert np.array_equal(points.target_changed, np.concatenate([state.correspondence[shown_gained],
                                                                 previous.correspondence[shown_lost]]))
    assert (points.changed_colors[:n_gained] == colors.GAINED).all()
    assert (points.changed_colors[n_gained:] == colors.LOST).all()
    drawn = sum(min(count, limit) for count in change.counts)
    assert f"{drawn:,} of {sum(change.counts):,} drawn" in legend(session, "colour", True)
    # Spread over the shape, not a run of neighbouring vertex indices.
    vertices = session.pair.source.vertices
    assert (np.ptp(vertices[points.source_kept], axis=0) > 0.8 * np.ptp(vertices[kept], axis=0)).all()


def test_a_thinned_landmark_stays_drawn_among_fewer_landmarks(run_states):
    _, states = run_states
    every, fewer = np.flatnonzero(states[-1].landmarks), np.flatnonzero(states[-1].landmarks & states[-2].landmarks)
    limit = len(fewer) // 5
    assert np.isin(np.intersect1d(thinned(every, limit), fewer), thinned(fewer, limit)).all()
    assert np.array_equal(thinned(fewer, len(fewer)), fewer)
