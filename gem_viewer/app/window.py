"""The main window: it builds the widgets and draws what a Session (session.py) holds.

What the viewer does is the Controller's (controller.py, no Qt): it runs the jobs (loading,
running, eigenvalues) one at a time in a GeneratorWorker, whose QThread drives a generator (for
a run, the relay of the engine's events from its process, engine_host.py), and has the measures
computed in a MeasureThread. The window gives it those threads and a timer, and draws on the
session's and the controller's announcements: a single-shot QTimer draws the newest state at most
every REDRAW_INTERVAL_MS (LIVE_REDRAW_INTERVAL_MS during a run), so a fast engine cannot flood the
event loop nor take the CPU from the engine. What each display draws is computed in display.py;
the dialogs, exports and dropped files are in files.py; the scripted mode is script.py.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from PyQt5 import QtCore, QtGui, QtWidgets

from ..engine.correspondence import MapReading, MapVariableError
from ..engine.errors import GemError, describe_error
from ..engine.evaluate import summarize
from ..engine.gem import check_run
from ..engine.params import GemParameters
from ..samples import SAMPLE_PAIRS
from .controls import ParameterPanel
from .colorbar import ColourBar
from .camera import CAMERAS
from .display import (DISPLAYS, MAX_MATCH_LINES, PICKED, colour_scale, describe_pick, iteration_text, landmark_points,
                      legend, match_line_pairs, mean_error_text, surface_colors)
from .controller import Controller
from .engine_host import ProcessEngine, ThreadEngine
from .files import FileActions
from .jobs import LoadedMeshes, PairSpec
from .plots import AccuracyPlot, FilterPlot
from .script import Script, ScriptOptions
from .session import Change, Session
from .views import PairView
from .worker import MeasureThread, start_worker
from . import colors

# During a run drawing must leave the CPU to the engine (benchmarks/results/notes.md): the views
# follow the newest state once a second, and the stage label counts seconds once a second in place
# of Qt's busy bar, which repaints ~30 times a second.
REDRAW_INTERVAL_MS = 40
LIVE_REDRAW_INTERVAL_MS = 1000
STAGE_CLOCK_MS = 1000
PLOT_ROW_HEIGHT = 260  # at most, the curves and the filter; the 3D views take the rest of the height


class MainWindow(QtWidgets.QMainWindow):
    run_finished = QtCore.pyqtSignal(str)  # "finished", "cancelled" or "failed"
    pair_loaded = QtCore.pyqtSignal()

    def __init__(self, script: ScriptOptions | None = None, engine: str = "process"):
        super().__init__()
        self.session = Session()
        self.files = FileActions(self)
        self.exit_code = 0
        self.message_box: QtWidgets.QMessageBox | None = None
        self.stage_clock = QtCore.QTimer(self, interval=STAGE_CLOCK_MS)
        measures = MeasureThread(self)
        self.controller = controller = Controller(
            self.session, ProcessEngine() if engine == "process" else ThreadEngine(), start_worker, measures,
            self.stage_clock, lambda: self.parameters.parameters())
        self.stage_clock.timeout.connect(controller.tick_stage)
        measures.evaluated.connect(controller.measured)
        controller.status_changed.connect(lambda text: self.stage_label.setText(text))
        controller.progress_changed.connect(self._set_progress)
        controller.spectrum_arrived.connect(lambda _: self._update_filter())
        controller.pair_loaded.connect(self._show_pair)
        controller.run_finished.connect(self.run_finished.emit)
        controller.error.connect(self.report_error)

        self.setWindowTitle("gem-viewer")
        self.setAcceptDrops(True)
        self._build_views()
        self._build_panel()
        self._build_menus()
        self.session.display = self.coloring.currentData()
        self.redraw_timer = QtCore.QTimer(self, singleShot=True, interval=REDRAW_INTERVAL_MS)
        self.redraw_timer.timeout.connect(self._redraw)
        self.session.observe(self._session_changed)
        self.script = Script(controller, self, script) if script is not None else None
        self._update_actions()

    # The session's state, under the names the window's users know.
    pair = property(lambda self: self.session.pair)
    history = property(lambda self: self.session.history)
    history_params = property(lambda self: self.session.history_params)
    busy = property(lambda self: self.session.busy)
    engine = property(lambda self: self.controller.engine)

    @property
    def display_key(self) -> str:
        return self.session.display

    # ================================================================== layout
    def _build_views(self) -> None:
        self.views = PairView()
        self.views.source_vertex_clicked.connect(self.pick)
        self.source_label = QtWidgets.QLabel("Source")
        self.target_label = QtWidgets.QLabel("Target")
        for label in (self.source_label, self.target_label):
            label.setAlignment(QtCore.Qt.AlignCenter)
            label.setStyleSheet("font-weight: bold; padding: 2px;")
        titles = QtWidgets.QHBoxLayout()
        titles.addWidget(self.source_label, 1)
        titles.addWidget(self.target_label, 1)
        self.legend = QtWidgets.QLabel()
        self.legend.setTextFormat(QtCore.Qt.RichText)
        self.iteration_slider = QtWidgets.QSlider(QtCore.Qt.Horizontal)
        self.iteration_slider.setRange(0, 0)
        self.iteration_slider.setToolTip("Replay the run: the map and landmarks of any iteration.")
        self.iteration_slider.valueChanged.connect(self._slider_moved)
        self.iteration_label = QtWidgets.QLabel("no run yet")
        # Fixed heights: a label that grew by a line would resize the 3D views, and every
        # resize of the OpenGL widget costs a full render.
        line = self.legend.fontMetrics().lineSpacing()
        self.legend.setFixedHeight(2 * line + 6)
        self.iteration_label.setFixedHeight(line + 6)
        for label in (self.source_label, self.target_label):
            label.setFixedHeight(line + 6)
        history = QtWidgets.QHBoxLayout()
        history.addWidget(QtWidgets.QLabel("Iteration"))
        history.addWidget(self.iteration_slider, 1)
        self.accuracy_plot = AccuracyPlot()
        self.filter_plot = FilterPlot()
        self.filter_plot.compute_button.clicked.connect(self.compute_eigenvalues)
        plot_row = QtWidgets.QWidget()
        plots = QtWidgets.QHBoxLayout(plot_row)
        plots.setContentsMargins(0, 0, 0, 0)
        plots.addWidget(self.accuracy_plot, 3)
        plots.addWidget(self.filter_plot, 2)
        # Fixed at its height with one-line titles: a title that wraps to a second line takes height
        # from the charts, not from the 3D views (each resize of the OpenGL widget costs a full render).
        plot_row.setFixedHeight(min(plot_row.sizeHint().height(), PLOT_ROW_HEIGHT))
        central = QtWidgets.QWidget()
        layout = QtWidgets.QVBoxLayout(central)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addLayout(titles)
        layout.addWidget(self.views, 1)
        legend_row = QtWidgets.QHBoxLayout()
        legend_row.addWidget(self.legend, 1)
        self.colour_bar = ColourBar()
        self.colour_bar.setFixedHeight(self.legend.height())
        legend_row.addWidget(self.colour_bar)
        layout.addLayout(legend_row)
        layout.addLayout(history)
        layout.addWidget(self.iteration_label)
        layout.addWidget(plot_row)
        self.setCentralWidget(central)

    def _build_panel(self) -> None:
        panel = QtWidgets.QWidget()
        layout = QtWidgets.QVBoxLayout(panel)

        parameters = QtWidgets.QGroupBox("Parameters")
        self.parameters = ParameterPanel()
        self.parameters.changed.connect(self._parameters_changed)
        box = QtWidgets.QVBoxLayout(parameters)
        box.addWidget(self.parameters)
        files = QtWidgets.QHBoxLayout()
        self.load_params_button = QtWidgets.QPushButton("Load…")
        self.save_params_button = QtWidgets.QPushButton("Save…")
        self.load_params_button.setToolTip("Load parameters from a JSON file (as gem-match --params reads).")
        self.save_params_button.setToolTip("Save these parameters as JSON (gem-match --params FILE takes it).")
        self.load_params_button.clicked.connect(lambda: self.files.load_parameters())
        self.save_params_button.clicked.connect(lambda: self.files.save_parameters())
        files.addWidget(self.load_params_button)
        files.addWidget(self.save_params_button)
        box.addLayout(files)
        layout.addWidget(parameters)

        run = QtWidgets.QGroupBox("Run")
        grid = QtWidgets.QGridLayout(run)
        self.run_button = QtWidgets.QPushButton("Run")
        self.run_button.setDefault(True)
        self.cancel_button = QtWidgets.QPushButton("Cancel")
        self.run_button.clicked.connect(lambda: self.start_run())
        self.cancel_button.clicked.connect(self.controller.cancel)
        self.progress = QtWidgets.QProgressBar()
        self.progress.setRange(0, 1)
        self.progress.setValue(0)
        self.progress.setFormat("")
        self.stage_label = QtWidgets.QLabel(self.controller.status)
        self.stage_label.setWordWrap(True)
        self.refine_button = QtWidgets.QPushButton("Refine shown map with 2D-GEM")
        self.refine_button.setToolTip("Run 2D-GEM from the shown map (a file's or an iteration's) instead of SHOT.")
        self.refine_button.clicked.connect(lambda: self.start_run(start_map=True))
        grid.addWidget(self.run_button, 0, 0)
        grid.addWidget(self.cancel_button, 0, 1)
        grid.addWidget(self.refine_button, 1, 0, 1, 2)
        grid.addWidget(self.progress, 2, 0, 1, 2)
        grid.addWidget(self.stage_label, 3, 0, 1, 2)
        layout.addWidget(run)

        display = QtWidgets.QGroupBox("Display")
        form = QtWidgets.QVBoxLayout(display)
        self.coloring = QtWidgets.QComboBox()
        for shown in DISPLAYS.values():
            self.coloring.addItem(shown.label, shown.key)
            self.coloring.setItemData(self.coloring.count() - 1, shown.tip, QtCore.Qt.ToolTipRole)
        self.coloring.setToolTip("What the surfaces show (each entry's tooltip says more).")
        self.coloring.currentIndexChanged.connect(self._display_changed)
        self.show_points = QtWidgets.QCheckBox("Landmark points")
        self.show_points.setChecked(True)
        self.show_points.setToolTip("Landmarks as points on the source, their images on the target.")
        self.show_points.toggled.connect(self._schedule_redraw)
        self.link_cameras = QtWidgets.QCheckBox("Link cameras")
        self.link_cameras.setChecked(True)
        self.link_cameras.toggled.connect(self.views.set_linked)
        reset_view = QtWidgets.QPushButton("Reset view")
        reset_view.clicked.connect(lambda: self.views.reset_cameras() if self.session.pair else None)
        row = QtWidgets.QHBoxLayout()
        row.addWidget(self.show_points)
        row.addWidget(self.link_cameras)
        row.addWidget(reset_view)
        self.view_from = QtWidgets.QComboBox()
        self.view_from.addItem("along the thinnest axis", None)
        for name in CAMERAS:
            self.view_from.addItem(name, name)
        self.view_from.setToolTip("Where both views look from, in the meshes' axes (y up); File > Load camera "
                                  "puts back a saved one.")
        self.view_from.activated.connect(lambda _: self.views.set_view(self.view_from.currentData()))
        self.line_count = QtWidgets.QSpinBox()
        self.line_count.setRange(0, MAX_MATCH_LINES)
        self.line_count.setSpecialValueText("none")
        self.line_count.setToolTip("Lines from source vertices spread over the mesh to their matches (and from the "
                                   "clicked vertex, in red); vertices facing away get none.")
        self.line_count.valueChanged.connect(self._schedule_redraw)
        camera_row = QtWidgets.QHBoxLayout()
        camera_row.addWidget(QtWidgets.QLabel("View from"))
        camera_row.addWidget(self.view_from, 1)
        camera_row.addWidget(QtWidgets.QLabel("Match lines"))
        camera_row.addWidget(self.line_count)
        form.addWidget(self.coloring)
        form.addLayout(row)
        form.addLayout(camera_row)
        self.pick_label = QtWidgets.QLabel("Click a source vertex to inspect its match.")
        self.pick_label.setWordWrap(True)
        self.pick_label.setAlignment(QtCore.Qt.AlignTop | QtCore.Qt.AlignLeft)
        # A word-wrapped label in a scroll area does not grow with its text: room for five lines.
        self.pick_label.setMinimumHeight(5 * self.pick_label.fontMetrics().lineSpacing() + 4)
        self.pick_label.setTextInteractionFlags(QtCore.Qt.TextSelectableByMouse)
        form.addWidget(self.pick_label)
        layout.addWidget(display)

        layout.addStretch(1)

        scroll = QtWidgets.QScrollArea()
        scroll.setWidget(panel)
        scroll.setWidgetResizable(True)
        scroll.setHorizontalScrollBarPolicy(QtCore.Qt.ScrollBarAlwaysOff)
        scroll.setMinimumWidth(panel.minimumSizeHint().width() + scroll.verticalScrollBar().sizeHint().width())
        dock = QtWidgets.QDockWidget("Controls", self)
        dock.setObjectName("controls")
        dock.setFeatures(QtWidgets.QDockWidget.DockWidgetMovable | QtWidgets.QDockWidget.DockWidgetFloatable)
        dock.setWidget(scroll)
        self.addDockWidget(QtCore.Qt.RightDockWidgetArea, dock)

    def _build_menus(self) -> None:
        menu = self.menuBar().addMenu("&File")
        do = self.files
        self.open_action = menu.addAction("&Open meshes…", lambda: do.open_meshes_dialog(), QtGui.QKeySequence.Open)
        samples = menu.addMenu("Open &sample pair")
        for name, sample in SAMPLE_PAIRS.items():
            samples.addAction(name, lambda sample=sample: self.open_pair(
                PairSpec(sample.source, sample.target, str(sample.ground_truth), preset=sample.preset)))
        self.truth_action = menu.addAction("Load &ground truth…", lambda: do.load_ground_truth_dialog())
        menu.addSeparator()
        self.open_map_action = menu.addAction("Open &correspondence…", lambda: do.open_map_dialog(), "Ctrl+M")
        self.compare_action = menu.addAction("Compare &with map…", lambda: do.open_comparison_dialog())
        self.keep_action = menu.addAction("&Keep shown map as comparison", lambda: self._compare_with_shown())
        self.clear_comparison_action = menu.addAction("Clear comparison", lambda: self.session.clear_comparison())
        self._build_index_base_menu(menu.addMenu("Map &index base"))
        self.export_action = menu.addAction("&Export correspondence…", lambda: do.export_dialog(), "Ctrl+E")
        self.screenshot_action = menu.addAction("Save scree&nshot…", lambda: do.screenshot_dialog(), "Ctrl+Shift+S")
        self.figure_action = menu.addAction("Save &figure (the two views)…", lambda: do.figure_dialog())
        menu.addAction("Save camera…", lambda: do.save_camera())
        menu.addAction("Load camera…", lambda: do.load_camera())
        menu.addSeparator()
        menu.addAction("Load parameters…", lambda: do.load_parameters())
        menu.addAction("Save parameters…", lambda: do.save_parameters())
        menu.addSeparator()
        menu.addAction("&Quit", self.close, QtGui.QKeySequence.Quit)

    def set_view(self, view: str | dict | None) -> None:
        """Both views from a side (a views.CAMERAS name), a saved camera, or along the thinnest axis (None)."""
        self.view_from.setCurrentIndex(-1 if isinstance(view, dict) else self.view_from.findData(view))
        self.views.set_view(view)

    def _build_index_base_menu(self, menu: QtWidgets.QMenu) -> None:
        """How map and ground-truth files are read (gem-match's --index-base): a 1-based file from
        Matlab or gem-match --one-based's CSV needs 1-based."""
        group = QtWidgets.QActionGroup(self)
        self.index_base_actions = {}
        for base, text in ((None, "As the file says (.txt header; else 0, .mat and .map 1)"), (0, "0-based"),
                           (1, "1-based")):
            action = menu.addAction(text, lambda base=base: self._set_index_base(base))
            action.setCheckable(True)
            group.addAction(action)
            self.index_base_actions[base] = action
        self.index_base_actions[None].setChecked(True)

    def _set_index_base(self, base: int | None) -> None:
        self.set_map_reading(replace(self.session.map_reading, index_base=base))

    def set_map_reading(self, reading: MapReading) -> None:
        """How the next map, comparison and ground-truth files are read (--index-base, --map-var)."""
        self.session.map_reading = reading
        self.index_base_actions[reading.index_base].setChecked(True)

    # ================================================================== the job's progress
    def _set_progress(self, maximum: int, value: int, text: str | None) -> None:
        """Set the progress bar (text None: keep it), repainted with the rest of the window:
        QProgressBar.setValue repaints at once, and beside the 3D views every repaint composes
        the whole window in software GL (17-34 ms at 50k vertices, once more per state)."""
        self.progress.setUpdatesEnabled(False)
        self.progress.setRange(0, maximum)
        self.progress.setValue(value)
        if text is not None:
            self.progress.setFormat(text)
        self.progress.setUpdatesEnabled(True)

    def _show_status(self) -> None:
        """The ground truth, then what is unusual about the meshes and the last run."""
        session = self.session
        truth = session.pair.truth if session.pair is not None else None
        parts = [f"ground truth: {truth.description}" if truth else "no ground truth", *session.mesh_notes,
                 *(f"note: {note}" for note in session.run_notes)]
        self.statusBar().showMessage("; ".join(parts))

    def _update_pair_check(self) -> None:
        pair = self.session.pair
        smaller = min((pair.source, pair.target), key=lambda mesh: mesh.n_vertices)
        self.parameters.set_pair_check(lambda params: check_run(
            params, pair.source.n_vertices, pair.target.n_vertices, identity_ground_truth=pair.identity_truth,
            smaller_label=smaller.label))

    def _update_actions(self) -> None:
        session = self.session
        problem = self.parameters.problem_text()
        can_start = self.controller.can_start and not problem
        self.run_button.setEnabled(can_start)
        self.run_button.setToolTip(problem or "Run 2D-GEM with these parameters (operators already computed "
                                              "for these meshes are reused).")
        self.refine_button.setEnabled(can_start and bool(session.history))
        self.cancel_button.setEnabled(session.busy)
        has_map = bool(session.history)
        self.export_action.setEnabled(has_map)
        self.keep_action.setEnabled(has_map)
        self.clear_comparison_action.setEnabled(session.comparison is not None)
        for action in (self.truth_action, self.open_map_action, self.compare_action):
            action.setEnabled(session.pair is not None and not session.busy)
        unused = self.parameters.unused_spectral_reason()
        self.filter_plot.compute_button.setEnabled(can_start and unused is None)
        self.filter_plot.compute_button.setToolTip(
            f"{unused}." if unused else "Compute the k eigenpairs of both meshes now (a run reuses them).")
        for index in range(self.coloring.count()):
            display = DISPLAYS[self.coloring.itemData(index)]
            self.coloring.model().item(index).setEnabled(
                (not display.needs_truth or (session.pair is not None and session.pair.truth is not None))
                and (not display.needs_comparison or session.comparison is not None))

    def _session_changed(self, change: Change) -> None:
        if change in (Change.PAIR, Change.TRUTH, Change.JOB):
            self._show_status()
        if change is Change.TRUTH:
            self._update_pair_check()
        if change in (Change.PAIR, Change.TRUTH, Change.MAP, Change.COMPARISON, Change.JOB):
            self._update_actions()
        if change is Change.MAP:
            blocked = self.iteration_slider.blockSignals(True)
            self.iteration_slider.setRange(0, max(0, len(self.session.history) - 1))
            self.iteration_slider.setValue(self.session.shown)
            self.iteration_slider.blockSignals(blocked)
        if change is not Change.JOB:
            self._schedule_redraw()

    # ================================================================== loading
    def open_pair(self, spec: PairSpec) -> None:
        self.controller.open_pair(spec)

    def _show_pair(self, loaded: LoadedMeshes) -> None:
        if loaded.spec.preset is not None:
            self.parameters.set_parameters(GemParameters.preset(loaded.spec.preset))
        self._update_pair_check()
        self.views.set_pair(loaded.source, loaded.target)
        self.source_label.setText(f"Source: {loaded.source.name} ({loaded.source.n_vertices:,} vertices)")
        self.target_label.setText(f"Target: {loaded.target.name} ({loaded.target.n_vertices:,} vertices)")
        self.setWindowTitle(f"gem-viewer: {loaded.source.name} → {loaded.target.name}")
        if loaded.truth is None and DISPLAYS[self.display_key].needs_truth:
            self.set_display("colour")
        self._update_actions()
        self._update_filter()
        self._redraw()
        self.pair_loaded.emit()

    def set_ground_truth(self, spec: str | None, references: list[str] | None = None,
                         vts: list[str] | None = None) -> bool:
        """Replace the pair's ground truth; on failure the previous one stays (and a message says why)."""
        try:
            return self._with_map_variable("Ground truth not loaded", lambda variable=None:
                                           self.session.set_ground_truth(spec, references, vts, variable))
        except GemError as error:
            self.report_error("Ground truth not loaded", str(error), 2)
            return False

    def open_map(self, path: str | Path, header_parameters: bool = True) -> bool:
        """Show a map from a file (as a run's result), and in the panel the parameters its header
        records unless `header_parameters` is False (a start map: the run's own are kept); on failure
        what was shown stays."""
        if not self._try("Correspondence not opened", lambda variable=None: self.session.open_map(path, variable)):
            return False
        if header_parameters and self.session.map_params is not None:
            self.parameters.set_parameters(self.session.map_params)
            self.statusBar().showMessage(f"{Path(path).name}: parameters from its header")
        return True

    def open_comparison(self, path: str | Path) -> bool:
        """A second map, drawn on the accuracy plot and in the disagreement display."""
        return self._try("Comparison not opened",
                         lambda variable=None: self.session.compare_with_file(path, variable))

    def _compare_with_shown(self) -> None:
        self.session.compare_with_shown()
        self.statusBar().showMessage(f"comparing with {self.session.comparison.label}")

    def _try(self, title: str, action) -> bool:
        if self.session.pair is None or self.session.busy:
            self.report_error(title, "open a pair first, and wait for the running job" if self.session.pair is None
                              else "wait for the running job (or cancel it)", 2)
            return False
        try:
            return self._with_map_variable(title, action)
        except GemError as error:
            self.report_error(title, str(error), 2)
            return False

    def _with_map_variable(self, title: str, read) -> bool:
        """`read()`, a map file's reading; when the file is a .mat with several variables that could be
        the map, `read(variable)` with the one the user picks (False if cancelled). A script has
        --map-var instead: there the error stands."""
        try:
            read()
        except MapVariableError as error:
            if self.script is not None and self.script.reports_errors:
                raise
            name, chosen = QtWidgets.QInputDialog.getItem(
                self, title, f"{Path(error.path).name} holds several variables that could be the map.\n"
                             "Which one holds the target vertex of each source vertex?", error.candidates, 0, False)
            if not chosen:
                return False
            read(name)
        return True

    # ================================================================== running
    def start_run(self, params: GemParameters | None = None, start_map: bool = False) -> bool:
        """Run 2D-GEM (with the panel's parameters unless `params`) from SHOT, or (start_map) from the shown map."""
        if not self.controller.can_start:
            return False
        params = params if params is not None else self._panel_parameters()
        return params is not None and self.controller.start_run(params, start_map)

    def compute_eigenvalues(self) -> None:
        params = self._panel_parameters() if self.controller.can_start else None
        if params is not None:
            self.controller.compute_eigenvalues(params.k)

    def _panel_parameters(self) -> GemParameters | None:
        try:
            return self.parameters.parameters()
        except GemError as error:
            self.report_error("Invalid parameters", str(error), 2)
            return None

    # ================================================================== drawing
    def _slider_moved(self, value: int) -> None:
        self.show_iteration(value)

    def show_iteration(self, iteration: int) -> None:
        self.session.show_iteration(iteration)
        if self.iteration_slider.value() != self.session.shown:
            self.iteration_slider.setValue(self.session.shown)

    def pick(self, vertex: int | None) -> None:
        """Mark a source vertex (None: clear), its match and its true match."""
        self.session.pick(vertex)

    def set_display(self, key: str) -> bool:
        """Show display `key` (a DISPLAYS key); False (with a message) if it cannot be shown now."""
        display = DISPLAYS[key]
        pair = self.session.pair
        if display.needs_truth and (pair is None or pair.truth is None):
            self.report_error("Display", f"the {display.label.lower()} display needs ground truth (--gt)", 2)
            return False
        if display.needs_comparison and self.session.comparison is None and (
                self.script is None or self.script.options.compare is None):
            self.report_error("Display", f"the {display.label.lower()} display needs a second map (--compare)", 2)
            return False
        self.coloring.setCurrentIndex(self.coloring.findData(key))
        return True

    def _display_changed(self) -> None:
        self.session.display = self.coloring.currentData()
        self.controller.request_measures()
        self._schedule_redraw()

    def _schedule_redraw(self, *_) -> None:
        if not self.redraw_timer.isActive():
            self.redraw_timer.setInterval(LIVE_REDRAW_INTERVAL_MS if self.session.busy else REDRAW_INTERVAL_MS)
            self.redraw_timer.start()

    def redraw_now(self) -> None:
        """Draw the shown map now (before a grab), not at the redraw timer's next tick."""
        self.redraw_timer.stop()
        self._redraw()

    def _redraw(self) -> None:
        """Draw the shown map: colours, landmarks, the picked vertex, labels and the accuracy plot."""
        session = self.session
        if session.pair is None:
            return
        self.controller.request_live_measures()
        self.views.set_colors(*surface_colors(session, self.display_key))
        self._draw_landmark_points()
        pick = describe_pick(session)
        if pick is None:
            self.views.set_markers([], [], [], [])
            self.pick_label.setText("Click a source vertex to inspect its match.")
        else:
            self.views.set_markers(pick.source_markers, [PICKED], pick.target_markers, pick.target_colors)
            self.pick_label.setText(pick.text)
        self.views.set_match_lines(*match_line_pairs(session, self.line_count.value()))
        self.legend.setText(legend(session, self.display_key, self.show_points.isChecked()))
        self.colour_bar.set_scale(colour_scale(self.display_key))
        self.iteration_label.setText(iteration_text(session))
        self._update_accuracy_plot()

    def _draw_landmark_points(self) -> None:
        points = landmark_points(self.session) if self.show_points.isChecked() else None
        if points is None:
            empty = np.empty(0, dtype=np.int64)
            self.views.set_landmark_points(empty, empty, empty, empty, np.empty((0, 3)), colors.KEPT_POINT)
            return
        self.views.set_landmark_points(points.source_kept, points.target_kept, points.source_changed,
                                       points.target_changed, points.changed_colors, colors.KEPT_POINT)

    def _update_accuracy_plot(self) -> None:
        session = self.session
        if session.pair.truth is None:
            self.accuracy_plot.clear("no ground truth: File > Load ground truth")
            return
        if not session.history:
            self.accuracy_plot.clear(f"ground truth: {session.pair.truth.description}; no map yet")
            return
        curve = lambda key: (summarize(session.errors[key])["curve"]  # noqa: E731
                             if key in session.errors else None)
        compared = curve("comparison")
        name = session.state().name if session.history_params is not None else session.map_label
        self.accuracy_plot.show_accuracy(
            session.exact, session.shown, curve(session.shown), curve(0),
            (session.comparison.label, compared) if compared is not None else None, name,
            mean_error_text(session), "ground-truth points" if session.pair.truth.points is not None else "vertices",
            iterations=session.history_params is not None)

    def _parameters_changed(self) -> None:
        self._update_actions()
        self._update_filter()

    def _update_filter(self) -> None:
        try:
            params = self.parameters.parameters()
        except GemError:
            return
        spectrum = self.controller.spectrum_for(params.k)
        reason = self.parameters.unused_spectral_reason()
        if reason is not None:
            self.filter_plot.show_unused(reason)
        elif spectrum is None:
            self.filter_plot.show_missing(params.k if self.session.pair is not None else None)
        else:
            self.filter_plot.show_filter(spectrum.source_values[:params.k], spectrum.target_values[:params.k], params.e)

    # ================================================================== files (files.py)
    def dragEnterEvent(self, event: QtGui.QDragEnterEvent) -> None:
        self.files.drag_enter(event)

    def dropEvent(self, event: QtGui.QDropEvent) -> None:
        self.files.drop(event)

    # ================================================================== errors and closing
    def report_internal_error(self, error: BaseException) -> None:
        self.report_error("Internal error", describe_error(error)[0], 1)

    def report_error(self, title: str, message: str, status: int) -> None:
        """A message box (the window stays usable); in a script that ends the app, one line on stderr."""
        if self.script is not None and self.script.reports_errors:
            self.script.fail(message, status)
            return
        self.message_box = QtWidgets.QMessageBox(QtWidgets.QMessageBox.Warning, title, message,
                                                 QtWidgets.QMessageBox.Ok, self)
        self.message_box.open()  # not exec_(): the window (and a running job) carries on

    def exit_with(self, status: int) -> None:
        self.exit_code = status
        QtCore.QTimer.singleShot(0, self.close)

    def closeEvent(self, event: QtGui.QCloseEvent) -> None:
        self.controller.close()
        self.redraw_timer.stop()
        self.views.close()
        super().closeEvent(event)
