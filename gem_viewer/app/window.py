"""The main window: a pair of meshes, a run of 2D-GEM and its history, and what the views show.

Flow: jobs (loading, running, eigenvalues) run one at a time in a GeneratorWorker,
whose QThread drives a generator: for a run, the relay of the engine's events from
its process (engine_host.py). Each IterationState is appended to the history and
marks a redraw; a single-shot QTimer draws the newest state at most every
REDRAW_INTERVAL_MS, so a fast engine cannot flood the event loop. Geodesic errors
come from their own thread (ErrorThread). A run that fails or is cancelled leaves
the last complete iteration on screen (and exportable).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from PyQt5 import QtCore, QtGui, QtWidgets

from .. import __version__
from ..engine.atomic import atomic_open
from ..engine.correspondence import CORRESPONDENCE_EXTENSIONS, write_correspondence
from ..engine.errors import GemError, describe_error
from ..engine.evaluate import GroundTruth, load_ground_truth, summarize
from ..engine.gem import IterationState, StageEvent, check_run
from ..engine.mesh import MESH_EXTENSIONS, Mesh
from ..engine.params import GemParameters
from ..engine.samples import SAMPLE_PAIRS
from . import colors
from .controls import ParameterPanel
from .engine_host import OperatorsReused, ProcessEngine, ThreadEngine
from .jobs import LoadedMeshes, PairSpec, Spectrum, load_pair
from .plots import AccuracyPlot, FilterPlot
from .views import PairView
from .worker import ErrorThread, GeneratorWorker

if TYPE_CHECKING:
    from .main import ScriptOptions

REDRAW_INTERVAL_MS = 40
PLOT_ROW_HEIGHT = 260  # the curves and the filter; the 3D views take the rest of the height
IMAGE_FORMATS = {".png": "PNG", ".jpg": "JPG", ".jpeg": "JPG"}
PICKED = np.array([230, 20, 20], dtype=np.uint8)   # the clicked source vertex and its match
TRUE = np.array([0, 190, 255], dtype=np.uint8)     # where the ground truth says it should go
TRANSFERRED, ERROR, LANDMARKS = "Transferred colour", "Geodesic error", "Landmarks"
MESH_FILTER = "Meshes ({})".format(" ".join(f"*{ext}" for ext in MESH_EXTENSIONS))
MAP_FILTERS = {".txt": "Text (*.txt)", ".csv": "CSV (*.csv)", ".npy": "NumPy (*.npy)", ".mat": "MATLAB (*.mat)"}


@dataclass(eq=False)
class Pair:
    spec: PairSpec
    source: Mesh
    target: Mesh
    truth: GroundTruth | None
    target_colors: np.ndarray

    @property
    def identity_truth(self) -> bool:
        return self.truth is not None and self.truth.description == "identity"


class MainWindow(QtWidgets.QMainWindow):
    run_finished = QtCore.pyqtSignal(str)  # "finished", "cancelled" or "failed"
    pair_loaded = QtCore.pyqtSignal()

    def __init__(self, script: ScriptOptions | None = None, engine: str = "process"):
        super().__init__()
        self.script = script
        self.engine = ProcessEngine() if engine == "process" else ThreadEngine()
        self.operators_reused: OperatorsReused | None = None  # of the last run
        self.exit_code = 0
        self.pair: Pair | None = None
        self.history: list[IterationState] = []
        self.history_params: GemParameters | None = None
        self.exact: list[float] = []  # accuracy at error 0 per iteration (with ground truth)
        self.mesh_notes: list[str] = []  # shown in the status bar (see _show_status)
        self.run_notes: list[str] = []
        self.errors: dict[int, np.ndarray] = {}
        self.shown = 0
        self.picked: int | None = None
        self.message_box: QtWidgets.QMessageBox | None = None
        self._spectra: dict[int, Spectrum] = {}
        self._job: GeneratorWorker | None = None
        self._job_kind = ""
        self._job_outcome = ""  # "returned", "errored" or "aborted"
        self._after_job = None
        self._run_params: GemParameters | None = None
        self._run_id = 0
        self._run_started = 0.0
        self._first_iteration_at: float | None = None
        self._run_has_state = False
        self._follow_latest = True
        self._waiting_for_final_errors = False

        self.setWindowTitle("gem-viewer")
        self.setAcceptDrops(True)
        self._build_views()
        self._build_panel()
        self._build_menus()
        self.redraw_timer = QtCore.QTimer(self, singleShot=True, interval=REDRAW_INTERVAL_MS)
        self.redraw_timer.timeout.connect(self._redraw)
        self.error_thread = ErrorThread(self)
        self.error_thread.evaluated.connect(self._on_errors)
        self._update_actions()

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
        plot_row.setMaximumHeight(PLOT_ROW_HEIGHT)
        plots = QtWidgets.QHBoxLayout(plot_row)
        plots.setContentsMargins(0, 0, 0, 0)
        plots.addWidget(self.accuracy_plot, 3)
        plots.addWidget(self.filter_plot, 2)
        central = QtWidgets.QWidget()
        layout = QtWidgets.QVBoxLayout(central)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addLayout(titles)
        layout.addWidget(self.views, 1)
        layout.addWidget(self.legend)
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
        self.load_params_button.clicked.connect(lambda: self.load_parameters())
        self.save_params_button.clicked.connect(lambda: self.save_parameters())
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
        self.cancel_button.clicked.connect(self.cancel)
        self.progress = QtWidgets.QProgressBar()
        self.progress.setRange(0, 1)
        self.progress.setValue(0)
        self.progress.setFormat("")
        self.stage_label = QtWidgets.QLabel("ready")
        self.stage_label.setWordWrap(True)
        grid.addWidget(self.run_button, 0, 0)
        grid.addWidget(self.cancel_button, 0, 1)
        grid.addWidget(self.progress, 1, 0, 1, 2)
        grid.addWidget(self.stage_label, 2, 0, 1, 2)
        layout.addWidget(run)

        display = QtWidgets.QGroupBox("Display")
        form = QtWidgets.QVBoxLayout(display)
        self.coloring = QtWidgets.QComboBox()
        self.coloring.addItems([TRANSFERRED, ERROR, LANDMARKS])
        self.coloring.setToolTip("Transferred colour: each source vertex takes its match's colour on the target.\n"
                                 "Geodesic error: distance to the true match / sqrt(target area), needs ground "
                                 "truth.\nLandmarks: the LMD landmarks of the shown iteration.")
        self.coloring.currentIndexChanged.connect(self._schedule_redraw)
        self.show_points = QtWidgets.QCheckBox("Landmark points")
        self.show_points.setChecked(True)
        self.show_points.setToolTip("Landmarks as points on the source, their images on the target.")
        self.show_points.toggled.connect(self._schedule_redraw)
        self.link_cameras = QtWidgets.QCheckBox("Link cameras")
        self.link_cameras.setChecked(True)
        self.link_cameras.toggled.connect(self.views.set_linked)
        reset_view = QtWidgets.QPushButton("Reset view")
        reset_view.clicked.connect(lambda: self.views.reset_cameras() if self.pair else None)
        row = QtWidgets.QHBoxLayout()
        row.addWidget(self.show_points)
        row.addWidget(self.link_cameras)
        row.addWidget(reset_view)
        form.addWidget(self.coloring)
        form.addLayout(row)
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
        self.open_action = menu.addAction("&Open meshes…", lambda: self.open_meshes_dialog(), QtGui.QKeySequence.Open)
        samples = menu.addMenu("Open &sample pair")
        for name, sample in SAMPLE_PAIRS.items():
            samples.addAction(name, lambda sample=sample: self.open_pair(
                PairSpec(sample.source, sample.target, str(sample.ground_truth), preset=sample.preset)))
        self.truth_action = menu.addAction("Load &ground truth…", lambda: self.load_ground_truth_dialog())
        menu.addSeparator()
        self.export_action = menu.addAction("&Export correspondence…", lambda: self.export_dialog(), "Ctrl+E")
        self.screenshot_action = menu.addAction("Save scree&nshot…", lambda: self.screenshot_dialog(), "Ctrl+Shift+S")
        menu.addSeparator()
        menu.addAction("Load parameters…", lambda: self.load_parameters())
        menu.addAction("Save parameters…", lambda: self.save_parameters())
        menu.addSeparator()
        menu.addAction("&Quit", self.close, QtGui.QKeySequence.Quit)

    # ================================================================== jobs
    def _start_job(self, kind: str, job) -> None:
        worker = GeneratorWorker(job)
        worker.yielded.connect(self._on_yielded)
        worker.returned.connect(self._on_returned)
        worker.errored.connect(self._on_errored)
        worker.aborted.connect(self._on_aborted)
        worker.finished.connect(self._on_job_finished)
        self._job, self._job_kind, self._job_outcome = worker, kind, ""
        self._update_actions()
        worker.start()

    @property
    def busy(self) -> bool:
        return self._job is not None

    def cancel(self) -> None:
        if self._job is not None:
            self._job.quit()
            self.stage_label.setText("cancelling…")
            self.cancel_button.setEnabled(False)

    def _when_idle(self, action) -> None:
        """Do `action` now, or after the running job (which is cancelled) has stopped."""
        if self._job is None:
            action()
        else:
            self._after_job = action
            self.cancel()

    def _on_yielded(self, item) -> None:
        if isinstance(item, StageEvent):
            self._show_stage(item)
        elif isinstance(item, Spectrum):
            self._spectra[item.k] = item
            self._update_filter()
        elif isinstance(item, IterationState):
            self._add_state(item)
        elif isinstance(item, OperatorsReused):
            self.operators_reused = item

    def _on_returned(self, value) -> None:
        self._job_outcome = "returned"
        if isinstance(value, LoadedMeshes):
            self._set_pair(value)

    def _on_errored(self, error: BaseException) -> None:
        self._job_outcome = "errored"
        kind = self._job_kind
        message, status = describe_error(error)
        self.stage_label.setText(f"{kind} failed")
        self._report_error(f"{kind.capitalize()} failed", message, status)
        if kind == "run":
            self.run_finished.emit("failed")

    def _on_aborted(self) -> None:
        self._job_outcome = "aborted"
        if self._job_kind == "run":
            self.stage_label.setText(f"cancelled; showing iteration {self.history[-1].iteration}"
                                     if self._run_has_state else "cancelled")
            self.run_finished.emit("cancelled")
        else:
            self.stage_label.setText("cancelled")

    def _on_job_finished(self) -> None:
        worker, kind = self._job, self._job_kind
        worker.wait(5000)  # its thread is quitting: let it end before the worker is dropped
        self._job, self._job_kind = None, ""
        completed_run = kind == "run" and self._job_outcome == "returned" and self._run_has_state
        self.progress.setRange(0, 1)
        self.progress.setValue(1 if completed_run else 0)
        if not completed_run:
            self.progress.setFormat("")
        self._update_actions()
        if completed_run:
            self._run_completed()
        action, self._after_job = self._after_job, None
        if action is not None:
            action()

    def _show_stage(self, event: StageEvent) -> None:
        if event.stage == "note":  # about the input: kept in the status bar, not overwritten by the next stage
            self.run_notes.append(event.detail)
            self._show_status()
            return
        self.progress.setRange(0, 0)  # busy: preprocessing has no measurable fraction
        self.stage_label.setText(f"{event.stage}: {event.detail} ({event.elapsed:.1f} s)")

    def _show_status(self) -> None:
        """The ground truth, then what is unusual about the meshes and the last run."""
        truth = self.pair.truth if self.pair is not None else None
        parts = [f"ground truth: {truth.description}" if truth else "no ground truth", *self.mesh_notes,
                 *(f"note: {note}" for note in self.run_notes)]
        self.statusBar().showMessage("; ".join(parts))

    def _update_pair_check(self) -> None:
        pair = self.pair
        smaller = min((pair.source, pair.target), key=lambda mesh: mesh.n_vertices)
        self.parameters.set_pair_check(lambda params: check_run(
            params, pair.source.n_vertices, pair.target.n_vertices, identity_ground_truth=pair.identity_truth,
            smaller_label=smaller.label))

    def _update_actions(self) -> None:
        problem = self.parameters.problem_text()
        self.run_button.setEnabled(self.pair is not None and not self.busy and not problem)
        self.run_button.setToolTip(problem or "Run 2D-GEM with these parameters (operators already computed "
                                              "for these meshes are reused).")
        self.cancel_button.setEnabled(self.busy)
        has_map = bool(self.history)
        self.export_action.setEnabled(has_map)
        self.truth_action.setEnabled(self.pair is not None and not self.busy)
        self.filter_plot.compute_button.setEnabled(self.pair is not None and not self.busy and not problem)
        error_item = self.coloring.model().item(self.coloring.findText(ERROR))
        error_item.setEnabled(self.pair is not None and self.pair.truth is not None)

    # ================================================================== loading
    def open_pair(self, spec: PairSpec) -> None:
        """Load two meshes (in the background); the current pair stays until they are read."""
        self._when_idle(lambda: self._start_job("loading", lambda cancel: load_pair(spec, cancel)))

    def _set_pair(self, loaded: LoadedMeshes) -> None:
        same_meshes = self.pair is not None and (
            (self.pair.source.content_hash, self.pair.target.content_hash)
            == (loaded.source.content_hash, loaded.target.content_hash))
        if not same_meshes:
            self._spectra.clear()
        self.pair = Pair(loaded.spec, loaded.source, loaded.target, loaded.truth,
                         colors.position_colors(loaded.target.vertices))
        if loaded.spec.preset is not None:
            self.parameters.set_parameters(GemParameters.preset(loaded.spec.preset))
        self._update_pair_check()
        self._clear_history()
        self.views.set_pair(loaded.source, loaded.target)
        self.source_label.setText(f"Source: {loaded.source.name} ({loaded.source.n_vertices:,} vertices)")
        self.target_label.setText(f"Target: {loaded.target.name} ({loaded.target.n_vertices:,} vertices)")
        self.setWindowTitle(f"gem-viewer: {loaded.source.name} → {loaded.target.name}")
        self.mesh_notes = [f"{mesh.name}: {note}" for mesh in (loaded.source, loaded.target) for note in mesh.notes]
        self.run_notes = []
        self._show_status()
        self.stage_label.setText("ready")
        if loaded.truth is None and self.coloring.currentText() == ERROR:
            self.coloring.setCurrentText(TRANSFERRED)
        self._update_actions()
        self._update_filter()
        self._redraw()
        self.pair_loaded.emit()
        if self.script is not None:
            if self.script.run:
                self._after_job = self.start_run  # the loading job is still finishing
            elif self.script.exit_after_run:
                self._finish_script()

    def set_ground_truth(self, spec: str | None, references: list[str] | None = None) -> bool:
        """Replace the pair's ground truth; on failure the previous one stays (and a message says why)."""
        try:
            truth = load_ground_truth(spec, references, self.pair.source.n_vertices, self.pair.target.n_vertices)
        except GemError as error:
            self._report_error("Ground truth not loaded", str(error), 2)
            return False
        self.pair.truth = truth
        self._update_pair_check()
        self.pair.spec = replace(self.pair.spec, ground_truth=spec,
                                 references=tuple(references) if references else None)
        self.errors.clear()
        self.error_thread.discard_pending()
        self._run_id += 1  # errors still being computed belong to the old truth
        self.exact = [self._exact_fraction(state) for state in self.history]
        self._show_status()
        self._update_actions()
        self._redraw()
        return True

    # ================================================================== running
    def start_run(self, params: GemParameters | None = None) -> bool:
        if self.pair is None or self.busy:
            return False
        if params is None:
            try:
                params = self.parameters.parameters()
            except GemError as error:
                self._report_error("Invalid parameters", str(error), 2)
                return False
        pair = self.pair
        self._run_id += 1
        self._run_params = params
        self._run_has_state = False
        self._run_started = time.perf_counter()
        self._first_iteration_at = None
        self.error_thread.discard_pending()
        self.operators_reused = None
        self.run_notes = []
        self._start_job("run", lambda cancel: self.engine.run(pair.source, pair.target, params,
                                                              pair.identity_truth, cancel))
        self.stage_label.setText("starting…")
        return True

    def _add_state(self, state: IterationState) -> None:
        if not self._run_has_state:
            # The first state of a new run replaces the previous result (kept until now, in case this run failed).
            self._clear_history()
            self.history_params = self._run_params
            self._run_has_state = True
            self._follow_latest = True
        now = time.perf_counter()
        if state.iteration == 0:
            self._first_iteration_at = now
        self.history.append(state)
        self.exact.append(self._exact_fraction(state))
        self.progress.setRange(0, max(1, state.n_iterations))
        self.progress.setValue(state.iteration)
        self.progress.setFormat(f"iteration {state.iteration}/{state.n_iterations}")
        remaining = state.n_iterations - state.iteration
        if state.iteration > 0 and self._first_iteration_at is not None:
            eta = (now - self._first_iteration_at) / state.iteration * remaining
            self.stage_label.setText(f"iteration {state.iteration}/{state.n_iterations}, "
                                     f"{state.n_landmarks:,} landmarks; ETA {eta:.0f} s "
                                     f"(elapsed {now - self._run_started:.0f} s)")
        else:
            self.stage_label.setText(f"initial map ready; {state.n_iterations} iterations to go")
        blocked = self.iteration_slider.blockSignals(True)
        self.iteration_slider.setRange(0, len(self.history) - 1)
        if self._follow_latest:
            self.iteration_slider.setValue(len(self.history) - 1)
            self.shown = len(self.history) - 1
        self.iteration_slider.blockSignals(blocked)
        self._request_errors(self.shown)
        self._schedule_redraw()

    def _run_completed(self) -> None:
        final = self.history[-1]
        self.stage_label.setText(f"done: {final.n_iterations} iterations in {final.elapsed:.1f} s, "
                                 f"{final.n_landmarks:,} landmarks")
        self._request_errors(self.shown)
        self.run_finished.emit("finished")
        if self.script is not None:
            self._finish_script()

    def compute_eigenvalues(self) -> None:
        if self.pair is None or self.busy:
            return
        try:
            k = self.parameters.parameters().k
        except GemError as error:
            self._report_error("Invalid parameters", str(error), 2)
            return
        pair = self.pair
        self._start_job("eigenvalues", lambda cancel: self.engine.spectrum(pair.source, pair.target, k, cancel))

    def _clear_history(self) -> None:
        self.history, self.exact, self.errors = [], [], {}
        self.history_params = None
        self.shown = 0
        self.picked = None
        blocked = self.iteration_slider.blockSignals(True)
        self.iteration_slider.setRange(0, 0)
        self.iteration_slider.blockSignals(blocked)
        self._update_actions()

    # ================================================================== errors (ground truth)
    def _exact_fraction(self, state: IterationState) -> float:
        if self.pair is None or self.pair.truth is None:
            return float("nan")
        targets = self.pair.truth.targets
        known = targets >= 0
        return float(np.mean(state.correspondence[known] == targets[known])) if known.any() else float("nan")

    def _request_errors(self, iteration: int) -> None:
        if self.pair is None or self.pair.truth is None or not self.history or iteration in self.errors:
            return
        self.error_thread.request((self._run_id, iteration), self.pair.target,
                                  self.history[iteration].correspondence, self.pair.truth)

    def _on_errors(self, key, errors: np.ndarray) -> None:
        run_id, iteration = key
        if run_id != self._run_id:
            return
        self.errors[iteration] = errors
        if 0 not in self.errors and iteration != 0 and not self.busy:
            self._request_errors(0)  # the reference curve
        if iteration == self.shown:
            # The 3D views show errors only in the error colouring and for a picked vertex;
            # otherwise the plot alone changes, and a render (the costly part) is spared.
            if self.coloring.currentText() == ERROR or self.picked is not None:
                self._schedule_redraw()
            else:
                self._update_accuracy_plot()
        if self._waiting_for_final_errors and iteration == len(self.history) - 1:
            self._waiting_for_final_errors = False
            self._finish_script()

    # ================================================================== drawing
    def _slider_moved(self, value: int) -> None:
        self.show_iteration(value)

    def show_iteration(self, iteration: int) -> None:
        if not self.history:
            return
        self.shown = int(np.clip(iteration, 0, len(self.history) - 1))
        self._follow_latest = self.shown == len(self.history) - 1
        if self.iteration_slider.value() != self.shown:
            self.iteration_slider.setValue(self.shown)
        self._request_errors(self.shown)
        self._schedule_redraw()

    def _schedule_redraw(self, *_) -> None:
        if not self.redraw_timer.isActive():
            self.redraw_timer.start()

    def _state(self, offset: int = 0) -> IterationState | None:
        index = self.shown + offset
        return self.history[index] if self.history and 0 <= index < len(self.history) else None

    def _redraw(self) -> None:
        """Draw the shown iteration: colours, landmarks, the picked vertex, labels and the accuracy plot."""
        if self.pair is None:
            return
        state, previous = self._state(), self._state(-1)
        change = (colors.LandmarkChange.between(previous.landmarks if previous else None, state.landmarks)
                  if state is not None else None)
        self.views.set_colors(*self._colors(state, previous, change))
        self._draw_landmark_points(state, previous, change)
        self._draw_pick(state)
        self.views.request_render()
        self._update_labels(state, change)
        self._update_accuracy_plot()

    def _colors(self, state, previous, change) -> tuple[np.ndarray, np.ndarray]:
        pair = self.pair
        target = pair.target_colors
        if state is None:
            return np.broadcast_to(colors.SURFACE, (pair.source.n_vertices, 3)), target
        mode = self.coloring.currentText()
        if mode == ERROR and pair.truth is not None:
            errors = self.errors.get(self.shown)
            source = (colors.error_colors(errors) if errors is not None
                      else colors.exactness_colors(state.correspondence, pair.truth.targets))
            return source, target
        if mode == LANDMARKS:
            return (colors.landmark_surface_colors(change),
                    colors.landmark_image_colors(change, state.correspondence,
                                                 previous.correspondence if previous else None,
                                                 pair.target.n_vertices))
        return colors.transferred_colors(target, state.correspondence), target

    def _draw_landmark_points(self, state, previous, change) -> None:
        if state is None or not self.show_points.isChecked():
            empty = np.empty(0, dtype=np.int64)
            self.views.set_landmark_points(empty, empty, empty, empty, np.empty((0, 3)), colors.KEPT_POINT)
            return
        kept, gained, lost = (np.flatnonzero(mask) for mask in (change.kept, change.gained, change.lost))
        correspondence = state.correspondence
        lost_images = previous.correspondence[lost] if previous is not None else lost[:0]
        changed_colors = np.concatenate([np.broadcast_to(colors.GAINED, (len(gained), 3)),
                                         np.broadcast_to(colors.LOST, (len(lost), 3))])
        self.views.set_landmark_points(kept, correspondence[kept], np.concatenate([gained, lost]),
                                       np.concatenate([correspondence[gained], lost_images]),
                                       changed_colors, colors.KEPT_POINT)

    def _draw_pick(self, state) -> None:
        if self.picked is None:
            self.views.set_markers([], [], [], [])
            self.pick_label.setText("Click a source vertex to inspect its match.")
            return
        vertex = self.picked
        source_markers, target_markers, target_colors = [vertex], [], []
        lines = [f"<b>Source vertex {vertex}</b>"]
        if state is not None:
            match = int(state.correspondence[vertex])
            target_markers.append(match)
            target_colors.append(PICKED)
            filled = " (filled from its nearest matched vertex)" if state.filled[vertex] else ""
            landmark = "a landmark" if state.landmarks[vertex] else "not a landmark"
            lmd = f" (LMD {state.lmd[vertex]:.3g})" if np.isfinite(state.lmd[vertex]) else ""
            lines.append(f"<span style='color:#e61414'>●</span> matched to target vertex {match}{filled}; "
                         f"{landmark}{lmd}")
        truth = self.pair.truth
        if truth is not None and truth.targets[vertex] >= 0:
            true_vertex = int(truth.targets[vertex])
            target_markers.append(true_vertex)
            target_colors.append(TRUE)
            lines.append(f"<span style='color:#00bfff'>●</span> true target vertex {true_vertex}")
            if state is not None:
                errors = self.errors.get(self.shown)
                if state.correspondence[vertex] == true_vertex:
                    lines.append("geodesic error 0 (exact)")
                elif errors is None:
                    lines.append("geodesic error: computing…")
                elif np.isinf(errors[vertex]):
                    lines.append(f"geodesic error > {colors.ERROR_CAP} (beyond the accuracy curve)")
                else:
                    lines.append(f"geodesic error {errors[vertex]:.4f} (of sqrt(target area))")
        self.views.set_markers(source_markers, [PICKED], target_markers, target_colors)
        self.pick_label.setText("<br>".join(lines))

    def pick(self, vertex: int | None) -> None:
        """Mark a source vertex (None: clear), its match and its true match."""
        self.picked = vertex
        self._schedule_redraw()

    def _update_labels(self, state, change) -> None:
        mode = self.coloring.currentText()
        swatch = "<span style='color:rgb({},{},{}); font-size:16px'>●</span> {}".format
        if mode == ERROR:
            stops = colors.HEAT_TABLE[[0, 64, 128, 192, 255]]
            gradient = "".join(swatch(*rgb, "") for rgb in stops)
            legend = (f"geodesic error of each source vertex: {gradient} 0 … ≥ {colors.ERROR_CAP}"
                      f"; {swatch(*colors.UNKNOWN, 'not known yet / no truth')}")
        elif mode == LANDMARKS:
            legend = " ".join([swatch(*colors.KEPT, "kept landmark"), swatch(*colors.GAINED, "gained"),
                               swatch(*colors.LOST, "lost"), swatch(*colors.SURFACE, "not a landmark")])
        else:
            legend = "source vertices take the colour of their match on the target (colour = position on the target)"
        if self.show_points.isChecked():
            legend += "<br>points: " + " ".join([swatch(*colors.KEPT_POINT, "landmark"),
                                                 swatch(*colors.GAINED, "gained this iteration"),
                                                 swatch(*colors.LOST, "lost this iteration")])
        self.legend.setText(legend)
        if state is None:
            self.iteration_label.setText("no run yet: press Run")
            return
        kept, gained, lost = change.counts
        threshold = "LMD off" if self.history_params and self.history_params.thresholds is None else (
            f"threshold {state.threshold:g}" if state.threshold is not None else "initial SHOT map")
        exact = self.exact[self.shown]
        accuracy = f" · {100 * exact:.1f}% exact" if not np.isnan(exact) else ""
        self.iteration_label.setText(
            f"<b>Iteration {state.iteration}/{state.n_iterations}</b> · {threshold} · "
            f"<b>{state.n_landmarks:,} landmarks</b> ({kept:,} kept, +{gained:,} gained, −{lost:,} lost){accuracy}")

    def _update_accuracy_plot(self) -> None:
        if self.pair is None or self.pair.truth is None:
            self.accuracy_plot.clear("no ground truth: File > Load ground truth")
            return
        if not self.history:
            self.accuracy_plot.clear(f"ground truth: {self.pair.truth.description}; no run yet")
            return
        curve = lambda iteration: (summarize(self.errors[iteration])["curve"]  # noqa: E731
                                   if iteration in self.errors else None)
        self.accuracy_plot.show_accuracy(self.exact, self.shown, curve(self.shown), curve(0))

    def _parameters_changed(self) -> None:
        self._update_actions()
        self._update_filter()

    def _update_filter(self) -> None:
        try:
            params = self.parameters.parameters()
        except GemError:
            return
        spectrum = self._spectrum_for(params.k)
        if spectrum is None:
            self.filter_plot.show_missing(params.k if self.pair is not None else None)
        else:
            self.filter_plot.show_filter(spectrum.source_values[:params.k], spectrum.target_values[:params.k], params.e)

    def _spectrum_for(self, k: int) -> Spectrum | None:
        """The eigenvalues for k, or the first k of a larger set already computed."""
        larger = [other for other in self._spectra if other >= k]
        return self._spectra[min(larger)] if larger else None

    # ================================================================== files
    def open_meshes_dialog(self) -> None:
        paths, _ = QtWidgets.QFileDialog.getOpenFileNames(
            self, "Open the source and target meshes (two files, source first by name)", "", MESH_FILTER)
        if len(paths) == 2:
            self.open_pair(PairSpec(*sorted(Path(path) for path in paths)))
        elif paths:
            self._report_error("Open meshes", f"select two meshes (source and target); got {len(paths)}. "
                                              "To replace one side, drop a mesh on its view.", 2)

    def open_one_side(self, path: Path, side: str) -> None:
        """Replace the source or the target mesh; the ground truth is kept if it still fits."""
        if self.pair is None:
            self._report_error("Open mesh", "open a pair first (File > Open meshes)", 2)
            return
        spec = self.pair.spec
        source, target = (path, spec.target) if side == "source" else (spec.source, path)
        self.open_pair(PairSpec(source, target, spec.ground_truth, spec.references, truth_optional=True))

    def load_ground_truth_dialog(self) -> None:
        paths, _ = QtWidgets.QFileDialog.getOpenFileNames(
            self, "Ground truth: a map file (source → target), or TOPKIDS reference files (source ref, then target "
                  "ref)", "", "Correspondences (*.txt *.csv *.npy *.mat);;All files (*)")
        if not paths:
            return
        if all(Path(path).name.endswith("_ref.txt") for path in paths):
            self.set_ground_truth(None, sorted(paths))
        elif len(paths) == 1:
            self.set_ground_truth(paths[0])
        else:
            self._report_error("Ground truth", "choose one map file, or one or two TOPKIDS *_ref.txt files", 2)

    def export_correspondence(self, path: str | Path) -> bool:
        """Write the shown iteration's map (the format follows the extension, as gem-match writes it)."""
        state = self._state()
        if state is None:
            self._report_error("Export", "nothing to export yet: run first", 2)
            return False
        header = {"source": self.pair.source.label, "target": self.pair.target.label,
                  "parameters": json.dumps(self.history_params.to_dict()), "gem_viewer": __version__,
                  "iteration": f"{state.iteration} of {state.n_iterations}"}
        try:
            write_correspondence(path, state.correspondence, header=header)
        except GemError as error:
            self._report_error("Export failed", str(error), 2)
            return False
        self.statusBar().showMessage(f"wrote {path} (iteration {state.iteration})")
        return True

    def export_dialog(self) -> None:
        state = self._state()
        if state is None:
            return
        filters = ";;".join(MAP_FILTERS.values())
        path, chosen = QtWidgets.QFileDialog.getSaveFileName(
            self, f"Export the map of iteration {state.iteration}", "correspondence.txt", filters)
        if path:
            if Path(path).suffix.lower() not in CORRESPONDENCE_EXTENSIONS:
                path += next(ext for ext, text in MAP_FILTERS.items() if text == chosen)
            self.export_correspondence(path)

    def grab_window(self) -> QtGui.QPixmap:
        """The window as it is now, with the 3D views rendered first (a grab alone shows the last frame),
        anti-aliased (too slow in software rendering to keep on while interacting)."""
        self.redraw_timer.stop()
        self._redraw()
        self.views.set_anti_aliasing(True)
        try:
            self.views.render_now()
            QtWidgets.QApplication.processEvents()
            return self.grab()
        finally:
            self.views.set_anti_aliasing(False)

    def save_screenshot(self, path: str | Path) -> bool:
        """Encode in memory, then write atomically (a failed save leaves an earlier file whole)."""
        image_format = IMAGE_FORMATS.get(Path(path).suffix.lower())
        encoded = QtCore.QByteArray()
        buffer = QtCore.QBuffer(encoded)
        buffer.open(QtCore.QIODevice.WriteOnly)
        if image_format is None or not self.grab_window().save(buffer, image_format):
            self._report_error("Screenshot", f"{path}: cannot save an image of this type (use .png or .jpg)", 2)
            return False
        try:
            with atomic_open(path, "wb") as stream:
                stream.write(bytes(encoded))
        except OSError as error:
            self._report_error("Screenshot", f"{path}: cannot write ({error.strerror})", 2)
            return False
        self.statusBar().showMessage(f"saved {path}")
        return True

    def screenshot_dialog(self) -> None:
        path, _ = QtWidgets.QFileDialog.getSaveFileName(self, "Save a screenshot", "gem-viewer.png",
                                                        "PNG (*.png);;JPEG (*.jpg)")
        if path:
            self.save_screenshot(path if Path(path).suffix else path + ".png")

    def load_parameters(self, path: str | Path | None = None) -> bool:
        if path is None:
            path, _ = QtWidgets.QFileDialog.getOpenFileName(self, "Load parameters", "", "JSON (*.json)")
            if not path:
                return False
        try:
            params = GemParameters.from_json(Path(path).read_text())
        except OSError as error:
            self._report_error("Parameters not loaded", f"{path}: cannot read ({error.strerror})", 2)
            return False
        except GemError as error:
            self._report_error("Parameters not loaded", f"{path}: {error}", 2)
            return False
        self.parameters.set_parameters(params)
        return True

    def save_parameters(self, path: str | Path | None = None) -> bool:
        try:
            params = self.parameters.parameters()
        except GemError as error:
            self._report_error("Parameters not saved", str(error), 2)
            return False
        if path is None:
            path, _ = QtWidgets.QFileDialog.getSaveFileName(self, "Save parameters", "parameters.json", "JSON (*.json)")
            if not path:
                return False
        try:
            with atomic_open(path, "w") as stream:
                stream.write(params.to_json() + "\n")
        except OSError as error:
            self._report_error("Parameters not saved", f"{path}: cannot write ({error.strerror})", 2)
            return False
        return True

    # ---------------------------------------------------------------- drag and drop
    def dragEnterEvent(self, event: QtGui.QDragEnterEvent) -> None:
        if any(Path(url.toLocalFile()).suffix.lower() in MESH_EXTENSIONS + CORRESPONDENCE_EXTENSIONS
               for url in event.mimeData().urls()):
            event.acceptProposedAction()

    def dropEvent(self, event: QtGui.QDropEvent) -> None:
        paths = [Path(url.toLocalFile()) for url in event.mimeData().urls() if url.isLocalFile()]
        meshes = [path for path in paths if path.suffix.lower() in MESH_EXTENSIONS]
        maps = [path for path in paths if path.suffix.lower() in CORRESPONDENCE_EXTENSIONS]
        event.acceptProposedAction()
        if len(meshes) >= 2:
            self.open_pair(PairSpec(meshes[0], meshes[1]))
        elif len(meshes) == 1:
            position = self.views.mapFrom(self, event.pos())
            self.open_one_side(meshes[0], "source" if position.x() < self.views.width() / 2 else "target")
        elif maps and self.pair is not None:
            references = [str(path) for path in maps if path.name.endswith("_ref.txt")]
            if references and len(references) == len(maps):
                self.set_ground_truth(None, references)
            else:
                self.set_ground_truth(str(maps[0]))

    # ================================================================== errors and the scripted mode
    def report_internal_error(self, error: BaseException) -> None:
        self._report_error("Internal error", describe_error(error)[0], 1)

    def _report_error(self, title: str, message: str, status: int) -> None:
        """A message box (the window stays usable); in scripted mode one line on stderr and exit `status`."""
        if self.script is not None and self.script.exit_after_run:
            print(f"error: {message}", file=sys.stderr)
            self._exit(status)
            return
        self.message_box = QtWidgets.QMessageBox(QtWidgets.QMessageBox.Warning, title, message,
                                                 QtWidgets.QMessageBox.Ok, self)
        self.message_box.open()  # not exec_(): the window (and a running job) carries on

    def _finish_script(self) -> None:
        if self.history and self.pair.truth is not None and len(self.history) - 1 not in self.errors:
            self._waiting_for_final_errors = True  # the screenshot shows the final accuracy curve
            self._request_errors(len(self.history) - 1)
            return
        script = self.script
        if script.screenshot is not None and not self.save_screenshot(script.screenshot):
            return
        if script.export is not None and not self.export_correspondence(script.export):
            return
        if script.exit_after_run:
            self._exit(0)

    def _exit(self, status: int) -> None:
        self.exit_code = status
        QtCore.QTimer.singleShot(0, self.close)

    def closeEvent(self, event: QtGui.QCloseEvent) -> None:
        if self._job is not None:
            self._job.quit()
            self._job.wait(10000)
        self.error_thread.stop()
        self.engine.close()
        self.redraw_timer.stop()
        self.views.close()
        super().closeEvent(event)
