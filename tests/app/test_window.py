"""The main window on the bundled sample pair, driven as a user would (pytest-qt, under Xvfb).

One window serves the module (its engine process keeps the operators between runs, as
in real use); small k and few iterations keep each run to a second or two.
"""

import time
from dataclasses import replace

import numpy as np
import pytest
from PyQt5 import QtCore, QtGui, QtWidgets

from gem_viewer.app import colors
from gem_viewer.app.display import PICKED
from gem_viewer.app.controls import ParameterPanel
from gem_viewer.app.engine_host import OperatorsReused
from gem_viewer.app.jobs import PairSpec
from gem_viewer.app.session import Job
from gem_viewer.app.window import STAGE_CLOCK_MS, MainWindow
from gem_viewer.engine.correspondence import read_correspondence, write_correspondence
from gem_viewer.engine.gem import Stage
from gem_viewer.engine.params import GemParameters
from gem_viewer.samples import sample_pair
from tests.catalogue import DEFAULT_PRESET_HANDLED, FILE_CASES, OUTPUT_CASES, REFUSED, case_ids, run_inputs

QUICK = GemParameters.preset("isometric", k=30, iterations=3)
RUN_TIMEOUT_MS = 60000


@pytest.fixture(scope="module")
def any_window(qapp):
    """The module's window, on whatever pair the previous test left open."""
    pair = sample_pair("creature")
    window = MainWindow()
    window.resize(1400, 860)
    window.show()
    window.parameters.set_parameters(QUICK)
    window.open_pair(PairSpec(pair.source, pair.target, "identity"))
    _wait(qapp, lambda: window.pair is not None and not window.busy, 30)
    yield window
    window.close()
    # Delete the widgets now, while the application is alive: a garbage collection at exit
    # would destroy the OpenGL widget out of order.
    window.deleteLater()
    qapp.sendPostedEvents(None, QtCore.QEvent.DeferredDelete)


def _wait(qapp, condition, seconds):
    deadline = time.perf_counter() + seconds
    while not condition():
        assert time.perf_counter() < deadline, "timed out"
        qapp.processEvents()
        time.sleep(0.005)


def _run(qtbot, window, params=QUICK) -> str:
    window.parameters.set_parameters(params)
    # A job that just announced its result (a loaded pair) may still be finishing: Run waits for it.
    qtbot.waitUntil(lambda: not window.busy and window.run_button.isEnabled())
    with qtbot.waitSignal(window.run_finished, timeout=RUN_TIMEOUT_MS) as finished:
        window.run_button.click()
    qtbot.waitUntil(lambda: not window.busy)
    return finished.args[0]


def _flush(window):
    window.redraw_now()


def _ensure_sample_pair(qtbot, window):
    """Tests that open other meshes leave them; the next test that needs the sample pair reopens it."""
    pair = sample_pair("creature")
    if window.pair.spec.source != pair.source or window.pair.spec.target != pair.target:
        with qtbot.waitSignal(window.pair_loaded, timeout=30000):
            window.open_pair(PairSpec(pair.source, pair.target, "identity"))
    window.parameters.set_parameters(QUICK)


@pytest.fixture()
def window(qtbot, any_window):
    """The module's window on the sample pair."""
    _ensure_sample_pair(qtbot, any_window)
    return any_window


@pytest.fixture()
def finished_run(qtbot, window):
    if not window.history or window.history_params != QUICK or window.session.map_label != "2D-GEM":
        assert _run(qtbot, window) == "finished"
    window.show_iteration(len(window.history) - 1)
    window.set_display("colour")
    # A geodesic error arriving later would redraw the views under a test that set their colours.
    qtbot.waitUntil(window.controller.measures_ready, timeout=30000)
    _flush(window)
    return window


def test_window_opens_on_the_sample_pair_ready_to_run(window):
    assert window.pair.source.n_vertices == window.views.source.surface.n_points == 3298
    assert window.views.target.surface.n_points == window.pair.target.n_vertices
    assert "creature_a" in window.source_label.text() and "creature_b" in window.target_label.text()
    assert window.run_button.isEnabled() and not window.cancel_button.isEnabled()
    assert window.pair.truth.description == "identity"
    target_colors = np.asarray(window.views.target.surface.point_data["rgb"])
    assert np.array_equal(target_colors, colors.position_colors(window.pair.target.vertices))


def test_a_run_completes_and_colours_the_source_by_its_matches(finished_run):
    window = finished_run
    assert [state.iteration for state in window.history] == [0, 1, 2, 3]
    final = window.history[-1]
    source_colors = np.asarray(window.views.source.surface.point_data["rgb"])
    assert np.array_equal(source_colors, window.pair.target_colors[final.correspondence])
    assert window.iteration_slider.maximum() == 3 and window.iteration_slider.value() == 3
    assert window.progress.value() == window.progress.maximum()
    assert "Iteration 3/3" in window.iteration_label.text()
    assert window.session.exact[-1] > window.session.exact[0]


def test_sliders_and_spin_boxes_set_what_the_engine_receives(qtbot, window, monkeypatch):
    received = []
    original = window.engine.run

    def recording_run(source, target, params, identity, start_map, cancel):
        received.append(params)
        return original(source, target, params, identity, start_map, cancel)

    monkeypatch.setattr(window.engine, "run", recording_run)
    window.parameters.set_parameters(QUICK)
    window.parameters.e.slider.setValue(20)  # the e slider moves in steps of 0.1
    window.parameters.iterations.slider.setValue(1)
    qtbot.keyClick(window.parameters.iterations.slider, QtCore.Qt.Key_Right)
    window.parameters.k.spin.setValue(25)
    window.parameters.lmd_mode.setCurrentText("List")
    window.parameters.threshold_list.setText("0.5, 0.3")
    window.parameters.threshold_list.editingFinished.emit()
    with qtbot.waitSignal(window.run_finished, timeout=RUN_TIMEOUT_MS):
        window.run_button.click()
    qtbot.waitUntil(lambda: not window.busy)
    assert received == [GemParameters.preset("isometric", k=25, e=2.0, iterations=2, thresholds=(0.5, 0.3))]
    assert window.history_params == received[0]


def test_invalid_parameters_are_explained_with_the_engines_message(window):
    window.parameters.set_parameters(QUICK)
    window.parameters.e.spin.setValue(0.0)
    assert "'e' parameter must be a finite number > 0" in window.parameters.problem.text()
    assert window.parameters.problem.isVisible()
    assert not window.run_button.isEnabled()
    window.parameters.e.spin.setValue(10.0)
    window.parameters.steps.setValue(0)
    assert "at least one value" in window.parameters.problem.text()
    window.parameters.set_parameters(QUICK)
    assert window.parameters.problem.text() == "" and window.run_button.isEnabled()


def test_a_rerun_with_another_e_reuses_the_operators(qtbot, finished_run):
    window = finished_run
    assert _run(qtbot, window, GemParameters.preset("isometric", k=30, iterations=3, e=2.0)) == "finished"
    assert window.controller.operators_reused == OperatorsReused(source=True, target=True)


def test_cancel_stops_soon_and_keeps_the_last_complete_iteration(qtbot, window):
    window.parameters.set_parameters(GemParameters.preset("isometric", k=30, iterations=5000))
    window.run_button.click()
    qtbot.waitUntil(lambda: len(window.history) >= 3 and window.history_params.iterations == 5000,
                    timeout=RUN_TIMEOUT_MS)
    with qtbot.waitSignal(window.run_finished, timeout=5000) as outcome:
        started = time.perf_counter()
        window.cancel_button.click()
    qtbot.waitUntil(lambda: not window.busy, timeout=5000)
    stopped_after = time.perf_counter() - started
    assert outcome.args == ["cancelled"]
    assert stopped_after < 2.0  # typically ~0.1 s; generous for a loaded machine
    shown = window.history[-1]
    assert window.session.shown == len(window.history) - 1 and shown.iteration < 5000
    _flush(window)
    source_colors = np.asarray(window.views.source.surface.point_data["rgb"])
    assert np.array_equal(source_colors, window.pair.target_colors[shown.correspondence])
    assert "cancelled" in window.stage_label.text() and window.run_button.isEnabled()


def test_cancel_during_preprocessing_stops_soon_and_keeps_the_previous_result(qtbot, finished_run):
    window = finished_run
    history = list(window.history)
    window.parameters.set_parameters(GemParameters.preset("isometric", k=350, iterations=2))
    window.run_button.click()
    qtbot.waitUntil(lambda: window.stage_label.text().startswith("eigenvectors"), timeout=RUN_TIMEOUT_MS)
    with qtbot.waitSignal(window.run_finished, timeout=5000) as outcome:
        started = time.perf_counter()
        window.cancel_button.click()
    qtbot.waitUntil(lambda: not window.busy, timeout=5000)
    assert outcome.args == ["cancelled"] and time.perf_counter() - started < 2.0
    assert window.history == history and window.history_params == QUICK
    window.parameters.set_parameters(QUICK)


def test_landmarks_are_drawn_with_gained_and_lost_ones_apart(finished_run):
    window = finished_run
    for iteration in (1, 2):
        window.show_iteration(iteration)
        _flush(window)
        state, previous = window.history[iteration], window.history[iteration - 1]
        change = colors.LandmarkChange.between(previous.landmarks, state.landmarks)
        kept, gained, lost = change.counts
        assert state.n_landmarks > 0 and kept + gained == state.n_landmarks
        source = window.views.source
        assert source.kept.actor.GetVisibility() == (kept > 0)
        if kept:
            assert source.kept.cloud.n_points == kept
        if gained + lost:
            assert source.changed.cloud.n_points == gained + lost
            point_colors = np.asarray(source.changed.cloud.point_data["rgb"])
            assert (point_colors == colors.GAINED).all(axis=1).sum() == gained
            assert (point_colors == colors.LOST).all(axis=1).sum() == lost
        assert f"{state.n_landmarks:,} landmarks" in window.iteration_label.text()
    window.set_display("landmarks")
    _flush(window)
    surface = np.asarray(window.views.source.surface.point_data["rgb"])
    assert np.array_equal(surface, colors.landmark_surface_colors(change))
    window.show_points.setChecked(False)
    _flush(window)
    assert not window.views.source.kept.actor.GetVisibility()
    window.show_points.setChecked(True)


def test_the_iteration_slider_replays_the_history(finished_run):
    window = finished_run
    window.iteration_slider.setValue(1)
    _flush(window)
    source_colors = np.asarray(window.views.source.surface.point_data["rgb"])
    assert np.array_equal(source_colors, window.pair.target_colors[window.history[1].correspondence])
    assert "Iteration 1/3" in window.iteration_label.text()


def test_accuracy_curve_and_error_colours_come_from_the_geodesic_errors(qtbot, finished_run):
    window = finished_run
    last = len(window.history) - 1
    qtbot.waitUntil(lambda: last in window.session.errors, timeout=30000)
    window.set_display("error")
    _flush(window)
    errors = window.session.errors[last]
    assert np.array_equal(np.asarray(window.views.source.surface.point_data["rgb"]), colors.error_colors(errors))
    exact = np.mean(window.history[last].correspondence == np.arange(window.pair.source.n_vertices))
    assert np.mean(errors == 0) == pytest.approx(exact)
    assert f"{100 * exact:.1f}% of the vertices exact" in window.accuracy_plot.title.text()
    assert window.accuracy_plot.curve.ylabel == "% of vertices within"
    by_iteration = window.accuracy_plot.by_iteration
    assert by_iteration.message == "" and len(by_iteration.series[0].x) == len(window.history)
    curve = window.accuracy_plot.curve.series[-1]
    assert curve.y[0] == pytest.approx(100 * exact) and np.all(np.diff(curve.y) >= 0)


def test_clicking_a_source_vertex_marks_its_match_and_true_vertex(qtbot, finished_run):
    window = finished_run
    window.views.reset_cameras()
    window.views.render_now()
    vertex = int(np.argmax(window.views.source.points[:, 1]))  # on the silhouette nearest the camera side
    x, y = window.views.display_position_of_source_vertex(vertex)
    picked = window.views.pick_source_vertex(x, y)
    assert picked is not None
    widget_point = QtCore.QPoint(x, window.views.plotter.height() - y)  # VTK counts y from the bottom
    with qtbot.waitSignal(window.views.source_vertex_clicked, timeout=2000) as clicked:
        qtbot.mouseClick(window.views.plotter, QtCore.Qt.LeftButton, pos=widget_point)
    assert clicked.args == [picked]
    _flush(window)
    match = int(window.history[-1].correspondence[picked])
    assert f"Source vertex {picked}" in window.pick_label.text()
    assert f"matched to target vertex {match}" in window.pick_label.text()
    assert f"true target vertex {picked}" in window.pick_label.text()
    assert window.views.target.markers.cloud.n_points == 2  # the match and the true vertex
    window.pick(None)


def test_the_2d_filter_is_shown_for_the_loaded_eigenvalues(finished_run):
    window = finished_run
    window.parameters.e.spin.setValue(10.0)
    assert window.filter_plot.heatmap.shape == (30, 30)
    assert "The filter is flat" in window.filter_plot.caption.text()
    window.parameters.e.spin.setValue(0.2)
    assert "The filter is flat" not in window.filter_plot.caption.text()
    # The smallest eigenvalue can be a rounding error below 0: the filter stays defined at fractional e.
    assert "nan" not in window.filter_plot.caption.text()
    window.parameters.set_parameters(QUICK)


@pytest.mark.parametrize("suffix", [".txt", ".csv", ".npy", ".mat"])
def test_export_writes_a_map_the_engine_reads_back(finished_run, tmp_path, suffix):
    window = finished_run
    path = tmp_path / f"map{suffix}"
    assert window.files.export_correspondence(path)
    assert np.array_equal(read_correspondence(path), window.history[-1].correspondence)


def _view_pixels(window) -> np.ndarray:
    image = window.views.grab().toImage().convertToFormat(QtGui.QImage.Format_RGB888)
    pixels = np.frombuffer(image.constBits().asstring(image.sizeInBytes()), dtype=np.uint8)
    return pixels.reshape(image.height(), image.bytesPerLine())[:, :3 * image.width()].reshape(
        image.height(), image.width(), 3)


def test_only_the_views_that_changed_are_rendered(finished_run, qtbot):
    window = finished_run
    views = window.views
    window.show_points.setChecked(False)
    window.show_iteration(1)
    _flush(window)
    views.render_now()
    _flush(window)
    assert views.stale == []  # drawn again as it is: nothing to render
    window.show_iteration(2)
    _flush(window)
    assert views.stale == [views.source]  # the target keeps its own colours
    qtbot.waitUntil(lambda: not views.stale, timeout=2000)
    window.show_points.setChecked(True)
    _flush(window)
    assert views.stale == [views.source, views.target]  # each has its landmark points
    qtbot.waitUntil(lambda: not views.stale, timeout=2000)


def test_a_view_rendered_alone_keeps_the_other_views_frame(finished_run, qtbot):
    window = finished_run
    views = window.views
    views.request_render(views.source, views.target)
    views.render_now()
    before = _view_pixels(window)
    half = before.shape[1] // 2
    source_colors = np.asarray(views.source.surface.point_data["rgb"]).copy()
    red = np.broadcast_to(np.array([255, 0, 0], dtype=np.uint8), (window.pair.target.n_vertices, 3))
    views.set_colors(source_colors, red)
    assert views.stale == [views.target]
    views.render_now()  # not the event loop: a late geodesic error would redraw the run's colours
    after = _view_pixels(window)
    assert np.array_equal(after[:, :half], before[:, :half])
    is_red = (after[..., 0] > 200) & (after[..., 1] < 60) & (after[..., 2] < 60)
    assert not is_red[:, :half].any() and is_red[:, half:].mean() > 0.02
    _flush(window)  # the run's colours again


def test_a_paint_qt_asks_for_shows_the_last_frame_without_rendering_it(finished_run, qtbot):
    """Qt repaints the views for reasons of its own (other widgets changing); rendering both views
    at each was 40-60 ms at 50k vertices. A resize still renders."""
    window = finished_run
    views = window.views
    views.request_render(views.source, views.target)
    views.render_now()
    qtbot.wait(50)
    renders = []
    observer = views.plotter.ren_win.AddObserver("EndEvent", lambda *_: renders.append(1))
    try:
        before = _view_pixels(window)
        QtWidgets.QOpenGLWidget.update(views.plotter)  # a paint asked for by Qt, not by a change
        qtbot.wait(100)
        assert renders == [] and np.array_equal(_view_pixels(window), before)
        views.plotter.iren.interactor.InvokeEvent("MouseWheelForwardEvent")  # the user zooms: no refit on resize
        renders.clear()
        width = views.plotter.width()
        window.resize(window.width() + 40, window.height())
        qtbot.waitUntil(lambda: views.plotter.width() != width and len(renders) > 0, timeout=2000)
    finally:
        views.plotter.ren_win.RemoveObserver(observer)
        window.resize(window.width() - 40, window.height())
        views.reset_cameras()


def test_a_screenshot_shows_both_meshes_in_colour(finished_run, tmp_path):
    window = finished_run
    path = tmp_path / "shot.png"
    assert window.files.save_screenshot(path)
    image = QtGui.QImage(str(path)).convertToFormat(QtGui.QImage.Format_RGB888)
    assert image.width() == window.width() and image.height() == window.height()
    pixels = np.frombuffer(image.constBits().asstring(image.sizeInBytes()), dtype=np.uint8)
    pixels = pixels.reshape(image.height(), image.bytesPerLine())[:, :3 * image.width()].reshape(
        image.height(), image.width(), 3)
    top_left = window.views.mapTo(window, QtCore.QPoint(0, 0))
    half = window.views.width() // 2
    for left in (top_left.x(), top_left.x() + half):
        view = pixels[top_left.y():top_left.y() + window.views.height(), left:left + half].astype(int)
        coloured = (view.max(axis=2) - view.min(axis=2)) > 40  # saturated: a mesh, not the white background
        assert coloured.mean() > 0.05, "a mesh is missing from its view"


def test_a_failed_screenshot_says_why_and_keeps_the_earlier_file(finished_run, tmp_path, monkeypatch):
    window = finished_run
    earlier = tmp_path / "shot.png"
    earlier.write_bytes(b"the earlier screenshot")

    def disk_full(_):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("gem_viewer.engine.atomic.os.fsync", disk_full)
    for path, problem in ((earlier, "No space left on device"), (tmp_path / "shot.tiff", "cannot save an image"),
                          (tmp_path / "missing" / "shot.png", "cannot write")):
        assert not window.files.save_screenshot(path)
        assert str(path) in window.message_box.text() and problem in window.message_box.text()
        window.message_box.close()
        window.message_box = None
    assert earlier.read_bytes() == b"the earlier screenshot" and sorted(tmp_path.iterdir()) == [earlier]


REFUSED_FILES = [case for case in REFUSED if case.error == "MeshError"]
REFUSED_RUNS = [case for case in REFUSED if case.error == "ParameterError"]


@pytest.mark.parametrize("case", REFUSED_FILES, ids=case_ids(REFUSED_FILES))
def test_a_bad_mesh_gives_a_message_and_keeps_the_result(qtbot, finished_run, tmp_path, case):
    window = finished_run
    history, pair = list(window.history), window.pair
    bad, target = case.write(tmp_path)
    window.open_pair(PairSpec(bad, target))
    qtbot.waitUntil(lambda: window.message_box is not None and window.message_box.isVisible(), timeout=10000)
    assert str(bad) in window.message_box.text() and case.problem in window.message_box.text()
    window.message_box.close()
    qtbot.waitUntil(lambda: not window.busy)
    assert window.pair is pair and window.history == history
    assert window.export_action.isEnabled() and window.run_button.isEnabled()
    window.message_box = None


@pytest.mark.parametrize("case", REFUSED_RUNS, ids=case_ids(REFUSED_RUNS))
def test_a_run_the_meshes_cannot_take_is_explained_before_run(qtbot, any_window, tmp_path, case):
    window = any_window
    source, target = case.write(tmp_path)
    with qtbot.waitSignal(window.pair_loaded, timeout=30000):
        window.open_pair(PairSpec(source, target))
    window.parameters.set_parameters(case.parameters())
    assert case.problem in window.parameters.problem.text() and str(source) in window.parameters.problem.text()
    assert not window.run_button.isEnabled()


@pytest.mark.parametrize("case", DEFAULT_PRESET_HANDLED, ids=case_ids(DEFAULT_PRESET_HANDLED))
def test_an_awkward_pair_opens_runs_and_says_what_is_unusual(qtbot, any_window, tmp_path, case):
    window = any_window
    source, target = case.write(tmp_path)
    with qtbot.waitSignal(window.pair_loaded, timeout=30000):
        window.open_pair(PairSpec(source, target))
    assert _run(qtbot, window, case.parameters()) == "finished"
    assert window.message_box is None
    case.check(source, target, window.history[-1].correspondence)
    if case.note is not None:
        assert case.note in window.statusBar().currentMessage()


def test_a_failed_run_gives_a_message_and_keeps_the_previous_result(qtbot, finished_run):
    window = finished_run
    history = list(window.history)
    # The panel would disable Run for this k; a script (or a race) can still start it.
    with qtbot.waitSignal(window.run_finished, timeout=RUN_TIMEOUT_MS) as outcome:
        window.start_run(GemParameters.preset("isometric", k=5000, iterations=2))
    qtbot.waitUntil(lambda: not window.busy)
    assert outcome.args == ["failed"]
    assert "k = 5000" in window.message_box.text()
    window.message_box.close()
    window.message_box = None
    assert window.history == history and window.history_params == QUICK
    window.parameters.set_parameters(QUICK)


def test_parameters_round_trip_through_json(window, tmp_path):
    path = tmp_path / "params.json"
    for params, mode in ((GemParameters.preset("non-isometric", k=12), "LMD off"),
                         (GemParameters.preset("non-isometric", k=12, thresholds=(100.0,)), "Schedule")):
        window.parameters.set_parameters(params)
        assert window.files.save_parameters(path)
        window.parameters.set_parameters(QUICK)
        assert window.files.load_parameters(path)
        assert window.parameters.parameters() == params
        assert window.parameters.lmd_mode.currentText() == mode
    path.write_text('{"k": -1}')
    assert not window.files.load_parameters(path)
    assert "'k' parameter must be an int" in window.message_box.text()
    window.message_box.close()
    window.message_box = None
    window.parameters.set_parameters(QUICK)


def test_dropping_two_meshes_opens_them_as_a_pair(qtbot, window):
    glued = sample_pair("creature-glued")
    data = QtCore.QMimeData()
    data.setUrls([QtCore.QUrl.fromLocalFile(str(glued.source)), QtCore.QUrl.fromLocalFile(str(glued.target))])
    drop = QtGui.QDropEvent(QtCore.QPointF(100, 100), QtCore.Qt.CopyAction, data, QtCore.Qt.LeftButton,
                            QtCore.Qt.NoModifier)
    with qtbot.waitSignal(window.pair_loaded, timeout=30000):
        window.dropEvent(drop)
    assert window.pair.source.name == "creature_glued" and window.history == []
    assert window.pair.truth is None and not window.export_action.isEnabled()
    original = sample_pair("creature")
    with qtbot.waitSignal(window.pair_loaded, timeout=30000):
        window.open_pair(PairSpec(original.source, original.target, "identity"))
    # One mesh dropped on the right half replaces the target; identity no longer fits, so it is dropped.
    data.setUrls([QtCore.QUrl.fromLocalFile(str(glued.source))])
    right = window.views.mapTo(window, QtCore.QPoint(3 * window.views.width() // 4, window.views.height() // 2))
    drop = QtGui.QDropEvent(QtCore.QPointF(right), QtCore.Qt.CopyAction, data, QtCore.Qt.LeftButton,
                            QtCore.Qt.NoModifier)
    with qtbot.waitSignal(window.pair_loaded, timeout=30000):
        window.dropEvent(drop)
    assert (window.pair.source.name, window.pair.target.name) == ("creature_a", "creature_glued")
    assert window.pair.truth is None


def test_a_k_the_meshes_cannot_take_is_explained_before_run(window):
    window.parameters.set_parameters(replace(QUICK, k=5000))
    assert "k = 5000 eigenvectors need meshes of more than 5000 vertices" in window.parameters.problem.text()
    assert not window.run_button.isEnabled()
    window.parameters.set_parameters(QUICK)
    assert window.parameters.problem.text() == "" and window.run_button.isEnabled()


def _source_colors(window):
    _flush(window)
    return np.asarray(window.views.source.surface.point_data["rgb"])


def test_preprocessing_shows_its_stage_and_counts_seconds_without_a_busy_animation(qtbot, window):
    window.controller.yielded(Stage("eigenvectors", "500 eigenvectors of the source", 0.0))
    assert window.progress.maximum() == 1 and window.progress.format() == "eigenvectors"  # no animated busy bar
    assert window.stage_label.text() == "eigenvectors: 500 eigenvectors of the source (0 s)"
    qtbot.waitUntil(lambda: window.stage_label.text().endswith("(1 s)"), timeout=3 * STAGE_CLOCK_MS)
    window.controller._set_status("cancelling…")  # something else takes the label: the clock stops
    qtbot.wait(int(1.5 * STAGE_CLOCK_MS))
    assert window.stage_label.text() == "cancelling…" and not window.stage_clock.isActive()
    window.controller._set_status("ready")


def test_a_job_that_ends_in_a_stage_stops_the_stage_clock(qtbot, window):
    window.parameters.set_parameters(replace(QUICK, k=12))
    qtbot.waitUntil(lambda: not window.busy)
    window.compute_eigenvalues()  # its only stages: "eigenvectors"
    qtbot.waitUntil(lambda: window.stage_clock.isActive(), timeout=60000)
    qtbot.waitUntil(lambda: not window.busy, timeout=60000)
    label = window.stage_label.text()
    qtbot.wait(int(1.5 * STAGE_CLOCK_MS))
    assert not window.stage_clock.isActive() and window.stage_label.text() == label


def test_the_initial_maps_errors_are_asked_for_while_a_run_goes_on(qtbot, finished_run):
    """The reference curve's map does not change during a run: its errors are computed then,
    not left for after the last map."""
    window = finished_run
    qtbot.waitUntil(lambda: 0 in window.session.errors, timeout=30000)
    window.session.errors.pop(0)
    window.session.begin_job(Job.RUN)  # as while a run goes on
    try:
        window.controller.request_measures()
        qtbot.waitUntil(lambda: 0 in window.session.errors, timeout=30000)
    finally:
        window.session.end_job()


def test_an_opened_map_is_shown_like_a_run_and_a_wrong_one_keeps_it(qtbot, finished_run, tmp_path):
    window = finished_run
    initial = window.history[0].correspondence
    write_correspondence(tmp_path / "shot.csv", initial)
    assert window.open_map(tmp_path / "shot.csv")
    assert len(window.history) == 1 and window.history_params is None
    assert np.array_equal(_source_colors(window), window.pair.target_colors[initial])
    assert "Map from shot.csv" in window.iteration_label.text()
    qtbot.waitUntil(lambda: 0 in window.session.errors, timeout=30000)
    _flush(window)
    assert "shot.csv" in window.accuracy_plot.title.text()
    bad = tmp_path / "long.npy"
    np.save(bad, np.zeros(window.pair.source.n_vertices + 1, dtype=np.int64))
    assert not window.open_map(bad)
    assert str(bad) in window.message_box.text() and "source vertices" in window.message_box.text()
    window.message_box.close()
    window.message_box = None
    assert np.array_equal(window.history[0].correspondence, initial)
    data = QtCore.QMimeData()  # a dropped map file is opened too
    data.setUrls([QtCore.QUrl.fromLocalFile(str(tmp_path / "shot.csv"))])
    before = window.history[0]
    window.dropEvent(QtGui.QDropEvent(QtCore.QPointF(100, 100), QtCore.Qt.CopyAction, data, QtCore.Qt.LeftButton,
                                      QtCore.Qt.NoModifier))
    assert window.history[0] is not before and np.array_equal(window.history[0].correspondence, initial)


def test_refine_runs_2d_gem_from_the_shown_map(qtbot, finished_run, tmp_path):
    window = finished_run
    start = window.history[1].correspondence
    write_correspondence(tmp_path / "start.txt", start, one_based=True)
    assert window.open_map(tmp_path / "start.txt") and window.refine_button.isEnabled()
    with qtbot.waitSignal(window.run_finished, timeout=RUN_TIMEOUT_MS) as finished:
        window.refine_button.click()
    qtbot.waitUntil(lambda: not window.busy)
    assert finished.args == ["finished"] and window.history_params == QUICK
    assert np.array_equal(window.history[0].correspondence, start) and len(window.history) == 4


def test_a_second_map_is_a_second_curve_and_a_disagreement_display(qtbot, finished_run, tmp_path):
    window = finished_run
    initial, final = window.history[0].correspondence, window.history[-1].correspondence
    write_correspondence(tmp_path / "initial.npy", initial)
    assert window.open_comparison(tmp_path / "initial.npy")
    qtbot.waitUntil(lambda: "comparison" in window.session.errors and len(window.history) - 1 in window.session.errors,
                    timeout=30000)
    _flush(window)
    assert [series.label for series in window.accuracy_plot.curve.series][-2:] == ["initial.npy", "iteration 3"]
    assert window.set_display("disagreement")
    differ = initial != final
    rgb = _source_colors(window)
    assert differ.any() and (rgb[differ] == colors.DISAGREE).all() and (rgb[~differ] == colors.SURFACE).all()
    window.session.clear_comparison()
    assert not window.clear_comparison_action.isEnabled()
    window.set_display("colour")


def test_the_distortion_display_shows_the_lmd_of_the_shown_map(qtbot, finished_run):
    window = finished_run
    assert window.set_display("distortion")
    shown = window.session.shown
    qtbot.waitUntil(lambda: shown in window.session.distortion, timeout=60000)
    distortion = window.session.distortion[shown]
    # The run's last iteration computed the same honest LMD with the same balls.
    assert np.allclose(distortion, window.history[-1].lmd, equal_nan=True)
    assert np.array_equal(_source_colors(window), colors.error_colors(distortion, cap=colors.DISTORTION_CAP))
    assert "distortion (LMD" in window.legend.text() and window.colour_bar.isVisible()
    assert window.colour_bar.scale.cap == colors.DISTORTION_CAP
    bar = window.colour_bar.grab().toImage()  # the table's ends drawn left and right
    middle = bar.height() // 4
    assert QtGui.QColor(bar.pixel(bar.width() // 8, middle)).getRgb()[:3] != \
        QtGui.QColor(bar.pixel(7 * bar.width() // 8, middle)).getRgb()[:3]
    window.set_display("colour")
    _flush(window)
    assert not window.colour_bar.isVisible()


VIEWER_FILE_CASES = [case for case in FILE_CASES if case.kind in ("gt", "params")]


@pytest.mark.parametrize("case", VIEWER_FILE_CASES, ids=case_ids(VIEWER_FILE_CASES))
def test_a_bad_ground_truth_or_parameters_file_gives_a_message_and_keeps_the_state(finished_run, tmp_path, case):
    window = finished_run
    path = case.write(tmp_path)
    truth, params = window.pair.truth, window.parameters.parameters()
    loaded = window.set_ground_truth(str(path)) if case.kind == "gt" else window.files.load_parameters(path)
    assert not loaded
    assert str(path) in window.message_box.text() and case.problem in window.message_box.text()
    window.message_box.close()
    window.message_box = None
    assert window.pair.truth is truth and window.parameters.parameters() == params


EXPORT_CASES = [case for case in OUTPUT_CASES if case.flag == "-o"]


@pytest.mark.parametrize("case", EXPORT_CASES, ids=case_ids(EXPORT_CASES))
def test_an_export_that_would_destroy_or_fail_is_refused(finished_run, tmp_path, case):
    window = finished_run
    inputs = run_inputs(tmp_path)
    assert window.set_ground_truth(str(inputs["gt"]))  # the pair's ground truth is now one of its files
    try:
        output = case.write(tmp_path, inputs)
        before = {path: path.read_bytes() for path in tmp_path.iterdir() if path.is_file()}
        assert not window.files.export_correspondence(output)
        assert str(output) in window.message_box.text() and case.problem in window.message_box.text()
        assert {path: path.read_bytes() for path in tmp_path.iterdir() if path.is_file()} == before
    finally:
        if window.message_box is not None:
            window.message_box.close()
            window.message_box = None
        assert window.set_ground_truth("identity")


@pytest.mark.parametrize("params", [GemParameters(), GemParameters.preset("isometric"),
                                    GemParameters.preset("non-isometric"),
                                    GemParameters(face_propagation=0.5, two_hop_ties="index", rigid_passes=3)],
                         ids=["rigid-landmarks", "isometric", "non-isometric", "edited"])
def test_the_parameter_panel_shows_every_parameter_and_gives_it_back(qapp, params):
    panel = ParameterPanel()
    panel.set_parameters(params)
    assert panel.parameters() == params
    assert panel.problem_text() == ""
    if params.face_propagation == 0:
        assert panel.face_propagation.text() == "off"


@pytest.mark.parametrize("params, shown", [
    (GemParameters.preset("isometric", iterations=3), "isometric"),  # --preset isometric --iterations 3
    (GemParameters.preset("non-isometric", k=80), "non-isometric"),
    (GemParameters(rigid_passes=5), "rigid-landmarks"),
    (GemParameters.preset("isometric"), "isometric")])
def test_the_panel_names_the_preset_the_parameters_come_nearest(qapp, params, shown):
    panel = ParameterPanel()
    panel.set_parameters(params)
    assert panel.preset.currentText() == shown
    assert panel.preset_state.text() == ("" if params == GemParameters.preset(shown) else "(modified)")
    panel.k.setValue(params.k + 1)  # an edit keeps the preset it started from
    assert panel.preset.currentText() == shown and panel.preset_state.text() == "(modified)"


def test_vts_ground_truth_colours_its_points_and_shows_the_mean_error(qtbot, any_window, tmp_path):
    """Two .vts files chosen in either order (the source mesh's by name first); the error display
    colours the source vertices with points, the rest grey; the title gives the mean error."""
    from gem_viewer.engine.evaluate import Evaluator, describe_mean_error, summarize

    window = any_window
    _ensure_sample_pair(qtbot, window)
    qtbot.waitUntil(lambda: not window.busy)
    n = window.pair.source.n_vertices
    neighbour = int(window.pair.target.faces[np.flatnonzero((window.pair.target.faces == 1).any(axis=1))[0]].max())
    sources, targets = [*range(0, n, 4), 1, 1], [*range(0, n, 4), 1, neighbour]  # vertex 1: two points
    for name, ids in (("creature_a.vts", sources), ("creature_b.vts", targets)):
        (tmp_path / name).write_text("".join(f"{i + 1}\n" for i in ids))
    assert window.files.set_ground_truth_files([tmp_path / "creature_b.vts", tmp_path / "creature_a.vts"])
    truth = window.pair.truth
    assert truth.description == "points creature_a.vts -> creature_b.vts" and truth.n_known == len(sources)
    mapping = np.arange(n)
    mapping[::8] = np.roll(mapping[::8], 3)  # every other point wrong, some far
    np.save(tmp_path / "map.npy", mapping)
    assert window.open_map(tmp_path / "map.npy")
    window.set_display("error")
    qtbot.waitUntil(lambda: window.session.shown in window.session.complete_errors, timeout=30000)
    _flush(window)
    expected = Evaluator(window.pair.target).errors(mapping, truth)
    summary = summarize(expected)
    rgb = np.asarray(window.views.source.surface.point_data["rgb"])
    covered = np.zeros(n, dtype=bool)
    covered[sources] = True
    assert (rgb[~covered] == colors.UNKNOWN).all() and not (rgb[covered] == colors.UNKNOWN).all(axis=1).any()
    assert np.array_equal(rgb, colors.error_colors(truth.per_vertex(expected)))
    assert describe_mean_error(summary["mean_error"]) in window.accuracy_plot.title.text()
    assert summary["mean_error"] > 0.01 and np.isfinite(expected).all()
    assert window.accuracy_plot.curve.series[-1].y[0] == pytest.approx(100 * summary["accuracy_at_0"])
    # The fractions count the points (vertex 1 twice, most vertices not at all), and say so.
    assert f"{100 * summary['accuracy_at_0']:.1f}% of the ground-truth points exact" in window.accuracy_plot.title.text()
    assert window.accuracy_plot.curve.ylabel == "% of ground-truth points within"
    # A map from a file has no iterations: the right chart says so instead of drawing one dot.
    assert window.accuracy_plot.by_iteration.series == []
    assert window.accuracy_plot.by_iteration.message.startswith("a map from a file has no iterations")
    assert "no ground truth" in window.legend.text()
    window.pick(1)
    _flush(window)
    assert "geodesic error mean over its ground-truth points" in window.pick_label.text()
    assert window.set_ground_truth("identity")


def test_one_based_files_and_a_matlab_map_open_through_the_menus(qtbot, window, tmp_path, monkeypatch):
    """File > Map index base reads a 1-based CSV that does not say so; a .mat of several vectors asks which."""
    from scipy.io import savemat

    mapping = np.roll(np.arange(3298), 5)
    csv = tmp_path / "one.csv"
    write_correspondence(csv, mapping, one_based=True)
    # Without the line that says it is 1-based, as another tool would write it.
    csv.write_text("".join(line for line in csv.read_text().splitlines(keepends=True) if not line.startswith("#")))
    assert not window.open_map(csv)  # read 0-based: one past the target's last vertex
    assert "--index-base 1" in window.message_box.text()
    window.message_box.close()
    window.index_base_actions[1].trigger()
    assert window.session.map_reading.index_base == 1
    assert window.open_map(csv) and np.array_equal(window.history[-1].correspondence, mapping)
    window.index_base_actions[None].trigger()

    matlab = tmp_path / "maps.mat"
    savemat(matlab, {"T": np.arange(3298)[:, None] + 1.0, "p2p": mapping[:, None] + 1.0})
    asked = []

    def pick(parent, title, label, items, current, editable):
        asked.append(list(items))
        return "p2p", True

    monkeypatch.setattr(QtWidgets.QInputDialog, "getItem", pick)
    assert window.open_comparison(matlab)
    assert asked == [["T", "p2p"]] and np.array_equal(window.session.comparison.correspondence, mapping)
    monkeypatch.setattr(QtWidgets.QInputDialog, "getItem", lambda *args: ("", False))
    assert not window.set_ground_truth(str(matlab))  # cancelled: the truth stays
    assert window.pair.truth.description == "identity"
    window.session.clear_comparison()


def test_cameras_from_a_side_saved_and_loaded_hold_for_both_views(qtbot, window, tmp_path):
    window.set_view("left")
    source_camera, target_camera = (renderer.camera for renderer in window.views.plotter.renderers)
    direction = np.subtract(source_camera.position, source_camera.focal_point)
    assert direction[0] < 0 and np.allclose(direction[1:], 0) and np.allclose(source_camera.up, (0, 1, 0))
    assert np.allclose(target_camera.position, source_camera.position)
    window.views.reset_cameras()  # Reset view keeps the chosen side
    assert np.allclose(np.subtract(source_camera.position, source_camera.focal_point), direction)
    source_camera.Azimuth(30)  # moved by hand, then saved
    saved = window.views.camera_state()
    assert window.files.save_camera(tmp_path / "camera.json")
    window.set_view(None)
    assert not np.allclose(window.views.camera_state()["position"], saved["position"])
    assert window.files.load_camera(tmp_path / "camera.json")
    assert np.allclose(window.views.camera_state()["position"], saved["position"])
    (tmp_path / "bad.json").write_text('{"position": [1, 2]}')
    assert not window.files.load_camera(tmp_path / "bad.json")
    assert "not a camera file" in window.message_box.text() or "three coordinates" in window.message_box.text()
    window.message_box.close()
    window.set_view(None)


def test_match_lines_join_sampled_and_picked_vertices_to_their_matches(qtbot, finished_run):
    window = finished_run
    window.line_count.setValue(25)
    window.pick(17)
    _flush(window)
    lines = window.views.match_lines
    correspondence = window.history[-1].correspondence
    assert len(lines.pairs) == 26 and lines.pairs[-1].tolist() == [17, int(correspondence[17])]
    assert np.array_equal(lines.pairs[:, 1], correspondence[lines.pairs[:, 0]])
    assert np.array_equal(lines.colors[-1], PICKED)
    window.views.render_now()
    window.views.plotter._render_now()
    drawn = lines.lines.n_cells
    assert 0 < drawn <= 26  # those facing away from the camera are left out
    window.line_count.setValue(0)
    window.pick(None)
    _flush(window)
    assert not lines.shown


def test_a_map_file_shows_the_parameters_of_its_header_and_unused_ones_are_grey(qtbot, window, tmp_path):
    from gem_viewer.engine.correspondence import provenance_header

    made_by = GemParameters.preset("isometric", k=40, iterations=4)
    path = tmp_path / "isometric.txt"
    write_correspondence(path, np.arange(3298), header=provenance_header("a.off", "b.off", made_by))
    window.parameters.set_parameters(GemParameters.preset("rigid-landmarks"))
    qtbot.waitUntil(lambda: not window.busy)
    assert not window.parameters.k.isEnabled() and not window.parameters.e.isEnabled()
    assert "no spectral step" in window.parameters.k.spin.toolTip()
    assert not window.filter_plot.compute_button.isEnabled()
    assert "no spectral step" in window.filter_plot.compute_button.toolTip()
    assert window.open_map(path)
    assert window.parameters.parameters() == made_by and window.parameters.preset.currentText() == "isometric"
    assert window.parameters.k.isEnabled() and window.filter_plot.compute_button.isEnabled()
    window.parameters.set_parameters(GemParameters.preset("non-isometric"))
    assert "LMD off" in window.parameters.e.toolTip() and not window.parameters.e.isEnabled()
    np.save(tmp_path / "plain.npy", np.arange(3298))  # no header: the panel stays as it is
    assert window.open_map(tmp_path / "plain.npy")
    assert window.parameters.parameters() == GemParameters.preset("non-isometric")
    window.parameters.set_parameters(QUICK)
