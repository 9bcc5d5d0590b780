"""The parameter panel: widgets for GemParameters, validated by GemParameters itself.

The widgets accept values outside the valid ranges on purpose: the panel then shows
the engine's ParameterError text and the window disables Run, instead of clamping
silently. Ranges in tooltips repeat what the engine checks, for reading only.
"""

from __future__ import annotations

from dataclasses import fields, replace
from typing import Callable

import numpy as np
from PyQt5 import QtCore, QtWidgets

from ..arguments import parse_thresholds
from ..engine.errors import ParameterError
from ..engine.params import LANDMARK_TESTS, PRESETS, PROTOCOLS, TWO_HOP_TIES, GemParameters

THRESHOLD_DECIMALS = 9  # schedule values are rounded so that a preset's list round-trips exactly
SCHEDULE, LIST, OFF = "Schedule", "List", "LMD off"


class _SliderSpin(QtWidgets.QWidget):
    """A slider for the usual range beside a spin box that also takes values beyond it."""

    valueChanged = QtCore.pyqtSignal()

    def __init__(self, spin: QtWidgets.QAbstractSpinBox, slider_range: tuple[float, float], slider_scale: float,
                 tooltip: str):
        super().__init__()
        self.spin = spin
        self._scale = slider_scale
        self.slider = QtWidgets.QSlider(QtCore.Qt.Horizontal)
        self.slider.setRange(round(slider_range[0] * slider_scale), round(slider_range[1] * slider_scale))
        for widget in (self, self.spin, self.slider):
            widget.setToolTip(tooltip)
        layout = QtWidgets.QHBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.slider, 3)
        layout.addWidget(self.spin, 2)
        self.slider.valueChanged.connect(self._from_slider)
        self.spin.valueChanged.connect(self._from_spin)

    def value(self):
        return self.spin.value()

    def setValue(self, value) -> None:
        self.spin.setValue(value)

    def _from_slider(self, position: int) -> None:
        value = position / self._scale
        self.spin.setValue(int(round(value)) if isinstance(self.spin, QtWidgets.QSpinBox) else value)

    def _from_spin(self, value) -> None:
        blocked = self.slider.blockSignals(True)
        self.slider.setValue(round(value * self._scale))  # beyond the slider's range it rests at an end
        self.slider.blockSignals(blocked)
        self.valueChanged.emit()


def _int_spin(low: int, high: int, prefix: str = "", tooltip: str = "") -> QtWidgets.QSpinBox:
    spin = QtWidgets.QSpinBox()
    spin.setRange(low, high)
    spin.setKeyboardTracking(False)
    spin.setPrefix(prefix)
    spin.setToolTip(tooltip)
    return spin


def _fraction_spin(tooltip: str) -> QtWidgets.QDoubleSpinBox:
    """0 to 1 by 0.05, 0 shown as "off"."""
    spin = _float_spin(0.0, 1.0, 2, 0.05)
    spin.setSpecialValueText("off")
    spin.setToolTip(tooltip)
    return spin


def _float_spin(low: float, high: float, decimals: int, step: float) -> QtWidgets.QDoubleSpinBox:
    spin = QtWidgets.QDoubleSpinBox()
    spin.setRange(low, high)
    spin.setDecimals(decimals)
    spin.setSingleStep(step)
    spin.setKeyboardTracking(False)
    return spin


def schedule(start: float, end: float, steps: int) -> tuple[float, ...]:
    """`steps` thresholds from `start` to `end`, evenly spaced (empty for 0 steps)."""
    return tuple(round(float(value), THRESHOLD_DECIMALS) for value in np.linspace(start, end, steps))


def format_thresholds(thresholds: tuple[float, ...]) -> str:
    return ", ".join(repr(value) for value in thresholds)


def nearest_preset(params: GemParameters, shown: str) -> str:
    """The preset these parameters differ from in the fewest fields (the one shown on a tie): the
    panel names it, "(modified)" when they are not exactly it, as `--preset isometric --iterations 3`."""
    def differences(name: str) -> tuple[int, bool]:
        preset = GemParameters.preset(name)
        return sum(getattr(params, field.name) != getattr(preset, field.name) for field in fields(GemParameters)), \
            name != shown

    return min(PRESETS, key=differences)


class ParameterPanel(QtWidgets.QWidget):
    """Every GemParameters field a user tunes; the others are kept as loaded."""

    changed = QtCore.pyqtSignal()

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.pair_check: Callable[[GemParameters], None] | None = None
        self._base = GemParameters.preset("rigid-landmarks")
        self._updating = False

        self.preset = QtWidgets.QComboBox()
        self.preset.addItems(PRESETS)
        self.preset.setToolTip("rigid-landmarks: this project's method for near-isometric pairs (the default; "
                               "docs/rigid-landmarks.md). isometric, non-isometric: the paper's parameters (section 5.5). "
                               "Choosing one sets every field below.")
        self.preset_state = QtWidgets.QLabel()
        self.k = _SliderSpin(_int_spin(0, 100000), (1, 1000), 1,
                             "k: Laplacian eigenvectors per shape. Valid: an integer >= 1 and below the number "
                             "of vertices of the smaller mesh. Isometric preset 500, non-isometric 10 (unused there: "
                             "with the LMD off the spectral step never runs; rigid-landmarks: unused, no spectral "
                             "step). "
                             "Changing k computes new eigenvectors (cached per k).")
        self.e = _SliderSpin(_float_spin(0.0, 1000.0, 2, 0.5), (0.1, 40.0), 10,
                             "e: exponent of the 2D filter w = 1 / ((l^e - m^e)^2 + 1). Valid: a number > 0. "
                             "See the Filter tab for what it does to the loaded eigenvalues. Changing e "
                             "recomputes nothing.")
        self.iterations = _SliderSpin(_int_spin(0, 100000), (0, 100), 1,
                                      "Iterations of (2-hop step, landmark test, spectral update and/or rigid "
                                      "re-placement), after the 2-hop warm-up. Valid: an integer >= 0.")
        self.two_hop_rounds = _int_spin(0, 100000)
        self.two_hop_rounds.setToolTip("Rounds of the 2-hop step alone between the SHOT map and iteration 1 "
                                       "(rigid-landmarks: 60; the paper's presets: 0). Valid: an integer >= 0.")
        self.landmark_test = QtWidgets.QComboBox()
        self.landmark_test.addItems(LANDMARK_TESTS)
        self.landmark_test.setToolTip("lmd: the paper's local mapping distortion (thresholds in LMD units). rigid: "
                                      "the residual of a rigid fit of each vertex's nearest neighbours onto their "
                                      "images, in mean edge lengths; a patch that slid by a vertex keeps its "
                                      "distances (the LMD passes it) but fits no rigid motion.")
        self.rigid_neighbours = _int_spin(0, 100000, "neighbours ", (
            "Neighbours per rigid fit (test and re-placement). Valid: an integer >= 4 and below the ball."))
        self.rigid_passes = _int_spin(0, 100000, "passes ", (
            "At most this many re-placement passes per iteration: each non-landmark goes where the rigid fit of "
            "its landmark neighbours carries it; surely placed vertices anchor the next pass. 0: none (the "
            "paper). Needs the rigid test."))
        self.rigid_ball = _int_spin(0, 100000, "ball ", (
            "Geodesic neighbours of each source vertex among which the fits find their anchors. Valid: an "
            "integer >= 5."))
        self.two_hop_ties = QtWidgets.QComboBox()
        self.two_hop_ties.addItems(TWO_HOP_TIES)
        self.two_hop_ties.setToolTip("How the 2-hop step orders pairs of equal witness count. index: the paper's "
                                     "reference (lowest source, then lowest target index). nearest: the target "
                                     "vertex nearest to the current image first, which makes the map blind to "
                                     "the target's vertex order (rigid-landmarks).")
        self.face_propagation = _fraction_spin(
            "Face propagation: when at least this fraction of the source's faces land on target faces (the shapes "
            "share their triangulation, as FAUST's registrations and TOSCA's classes do), each iteration ends by "
            "re-deriving the map from its largest such region, face by face, which puts back patches that slid by "
            "a vertex. Where triangulations differ (SCAPE: 66-68% of faces even under the true map) nothing is "
            "done. Valid: 0 (off, the paper's presets) to 1; rigid-landmarks: 0.9.")
        self.refinement = _fraction_spin(
            "Refinement of shapes meshed apart (edge lengths): when the final map's local rigid fits land farther "
            "than this from the nearest target vertex (median), the shapes do not share their sampling, and the map "
            "is refined with its landmarks fixed (ZoomOut, then rigid smoothing), many-to-one, as one more state. "
            "Shapes of one template (SCAPE, FAUST, TOSCA) stay below it and keep their exact map. Valid: 0 (off, the "
            "paper's presets) to 1; rigid-landmarks: 0.25.")
        self.spectral = QtWidgets.QCheckBox("spectral update")
        self.spectral.setToolTip("The paper's spectral update (eqs. 9, 10) re-matches the non-landmarks. Off: "
                                 "the rigid re-placement alone does (no eigenvectors needed; on SCAPE tuning "
                                 "pairs as accurate and several times faster).")

        self.lmd_mode = QtWidgets.QComboBox()
        self.lmd_mode.addItems([SCHEDULE, LIST, OFF])
        self.lmd_mode.setToolTip("Landmark-test thresholds (LMD units, or edge lengths for the rigid test), one "
                                 "per iteration, the last one repeating. Schedule: evenly spaced from start to "
                                 "end; List: any values; LMD off: no test, every pair is a landmark.")
        self.start = _float_spin(0.0, 1000.0, 3, 0.01)
        self.end = _float_spin(0.0, 1000.0, 3, 0.01)
        self.steps = _int_spin(0, 1000)
        self.start.setPrefix("from ")
        self.end.setPrefix("to ")
        self.steps.setSuffix(" steps")
        for spin, text in ((self.start, "first threshold"), (self.end, "last threshold"),
                           (self.steps, "number of thresholds (the last repeats after them)")):
            spin.setToolTip(f"LMD schedule: {text}. Valid thresholds: numbers > 0.")
        self.threshold_list = QtWidgets.QLineEdit()
        self.threshold_list.setToolTip("LMD thresholds separated by commas (the last repeats), or 'off'. "
                                       "Valid: numbers > 0.")

        self.source_ball = _int_spin(0, 100000, "source ", (
            "Geodesic neighbours per vertex for the LMD on the shape mapped from (the one with fewer vertices). "
            "Valid: an integer >= 2."))
        self.target_ball = _int_spin(0, 100000, "target ", (
            "Geodesic neighbours per vertex on the shape mapped to. Valid: an integer >= 2."))
        self.protocol = QtWidgets.QComboBox()
        self.protocol.addItems(PROTOCOLS)
        self.protocol.setToolTip("honest: the LMD compares d_M(i, j) with d_N(T(i), T(j)). released-code: with "
                                 "d_N(T(i), j) as the authors' code does, which uses the ground truth; it needs "
                                 "identity ground truth (for comparison with the paper only).")

        self.problem = QtWidgets.QLabel()
        self.problem.setWordWrap(True)
        self.problem.setStyleSheet("color: #b00020;")
        self.problem.setTextInteractionFlags(QtCore.Qt.TextSelectableByMouse)

        form = QtWidgets.QFormLayout(self)
        form.setContentsMargins(0, 0, 0, 0)
        preset_row = QtWidgets.QHBoxLayout()
        preset_row.addWidget(self.preset, 1)
        preset_row.addWidget(self.preset_state)
        form.addRow("Preset", preset_row)
        form.addRow("k", self.k)
        form.addRow("e", self.e)
        form.addRow("Warm-up", self.two_hop_rounds)
        form.addRow("2-hop ties", self.two_hop_ties)
        form.addRow("Iterations", self.iterations)
        form.addRow("Landmark test", self.landmark_test)
        form.addRow("Thresholds", self.lmd_mode)
        schedule_row = QtWidgets.QHBoxLayout()
        for spin in (self.start, self.end, self.steps):
            schedule_row.addWidget(spin, 1)
        form.addRow("", schedule_row)
        form.addRow("", self.threshold_list)
        balls = QtWidgets.QHBoxLayout()
        balls.addWidget(self.source_ball, 1)
        balls.addWidget(self.target_ball, 1)
        form.addRow("Balls", balls)
        rigid_row = QtWidgets.QHBoxLayout()
        for spin in (self.rigid_neighbours, self.rigid_passes, self.rigid_ball):
            rigid_row.addWidget(spin, 1)
        form.addRow("Rigid fits", rigid_row)
        form.addRow("Face propagation", self.face_propagation)
        form.addRow("Refinement", self.refinement)
        form.addRow("", self.spectral)
        form.addRow("Protocol", self.protocol)
        form.addRow(self.problem)
        self._spectral_rows = [(form.labelForField(widget), widget, widget.toolTip()) for widget in (self.k, self.e)]

        self.preset.activated.connect(lambda index: self.set_parameters(GemParameters.preset(PRESETS[index])))
        for widget in (self.k, self.e, self.iterations):
            widget.valueChanged.connect(self._edited)
        for spin in (self.start, self.end, self.steps, self.source_ball, self.target_ball, self.two_hop_rounds,
                     self.rigid_neighbours, self.rigid_passes, self.rigid_ball, self.face_propagation,
                     self.refinement):
            spin.valueChanged.connect(self._edited)
        self.protocol.currentIndexChanged.connect(self._edited)
        self.landmark_test.currentIndexChanged.connect(self._edited)
        self.two_hop_ties.currentIndexChanged.connect(self._edited)
        self.spectral.toggled.connect(self._edited)
        self.lmd_mode.currentIndexChanged.connect(self._mode_changed)
        self.threshold_list.editingFinished.connect(self._list_edited)
        self.set_parameters(self._base)
        self._mode_changed()

    # ---------------------------------------------------------------- reading
    def thresholds(self) -> tuple[float, ...] | None:
        mode = self.lmd_mode.currentText()
        if mode == OFF:
            return None
        if mode == SCHEDULE:
            return schedule(self.start.value(), self.end.value(), self.steps.value())
        return parse_thresholds(self.threshold_list.text())

    def parameters(self) -> GemParameters:
        """The parameters the widgets show; raises ParameterError (the engine's message) if invalid."""
        return replace(self._base, k=self.k.value(), e=float(self.e.value()), iterations=self.iterations.value(),
                       thresholds=self.thresholds(), source_ball=self.source_ball.value(),
                       target_ball=self.target_ball.value(), protocol=self.protocol.currentText(),
                       two_hop_rounds=self.two_hop_rounds.value(), landmark_test=self.landmark_test.currentText(),
                       rigid_neighbours=self.rigid_neighbours.value(), rigid_passes=self.rigid_passes.value(),
                       rigid_ball=self.rigid_ball.value(), spectral=self.spectral.isChecked(),
                       two_hop_ties=self.two_hop_ties.currentText(),
                       face_propagation=float(self.face_propagation.value()),
                       refinement=float(self.refinement.value()))

    def unused_spectral_reason(self) -> str | None:
        """Why k and e (and the eigenvalues) do nothing with these parameters, or None if they are used."""
        if self.lmd_mode.currentText() == OFF:
            return "unused: with the LMD off every pair is a landmark, so the spectral update never runs"
        if not self.spectral.isChecked():
            return "unused: these parameters have no spectral step (spectral update off; rigid-landmarks " \
                   "re-places the other vertices by rigid fits)"
        return None

    def problem_text(self) -> str:
        """Empty when the parameters are valid (for the loaded pair too, see `pair_check`),
        else the engine's explanation."""
        try:
            params = self.parameters()
            if self.pair_check is not None:
                self.pair_check(params)
        except ParameterError as error:
            return str(error)
        return ""

    def set_pair_check(self, check: Callable[[GemParameters], None] | None) -> None:
        """What the engine will check against the loaded meshes (k, protocol); re-evaluated now."""
        self.pair_check = check
        self._edited()

    # ---------------------------------------------------------------- writing
    def set_parameters(self, params: GemParameters) -> None:
        self._updating = True
        try:
            self._base = params
            for name in ("k", "e", "iterations", "source_ball", "target_ball", "two_hop_rounds", "rigid_neighbours",
                         "rigid_passes", "rigid_ball", "face_propagation", "refinement"):
                getattr(self, name).setValue(getattr(params, name))
            self.protocol.setCurrentText(params.protocol)
            self.landmark_test.setCurrentText(params.landmark_test)
            self.two_hop_ties.setCurrentText(params.two_hop_ties)
            self.spectral.setChecked(params.spectral)
            self._show_thresholds(params.thresholds)
        finally:
            self._updating = False
        self._edited()

    def _show_thresholds(self, thresholds: tuple[float, ...] | None) -> None:
        if thresholds is None:
            self.lmd_mode.setCurrentText(OFF)
            return
        self.threshold_list.setText(format_thresholds(thresholds))
        candidate = (thresholds[0], thresholds[-1], len(thresholds)) if thresholds else (0.0, 0.0, 0)
        as_schedule = schedule(*candidate) == tuple(thresholds) and all(
            round(value, 3) == value for value in candidate[:2])  # the spin boxes show 3 decimals
        if as_schedule:
            self.start.setValue(candidate[0])
            self.end.setValue(candidate[1])
            self.steps.setValue(candidate[2])
        self.lmd_mode.setCurrentText(SCHEDULE if as_schedule else LIST)

    # ---------------------------------------------------------------- reacting
    def _mode_changed(self) -> None:
        mode = self.lmd_mode.currentText()
        for spin in (self.start, self.end, self.steps):
            spin.setEnabled(mode == SCHEDULE)
        self.threshold_list.setEnabled(mode == LIST)
        self._edited()

    def _list_edited(self) -> None:
        if self.threshold_list.text().strip().lower() == "off":
            self.lmd_mode.setCurrentText(OFF)
        self._edited()

    def _edited(self) -> None:
        if self._updating:
            return
        if self.lmd_mode.currentText() == SCHEDULE:
            self.threshold_list.setText(format_thresholds(self.thresholds()))
        reason = self.unused_spectral_reason()
        for label, widget, tooltip in self._spectral_rows:
            for part in (label, widget):
                part.setEnabled(reason is None)
            for part in (widget, widget.spin, widget.slider):
                part.setToolTip(tooltip if reason is None else f"{reason}. {tooltip}")
        problem = self.problem_text()
        self.problem.setText(problem)
        self.problem.setVisible(bool(problem))
        modified = bool(problem)
        if not problem:
            params = self.parameters()
            nearest = nearest_preset(params, self.preset.currentText())
            self.preset.setCurrentText(nearest)
            modified = params != GemParameters.preset(nearest)
        self.preset_state.setText("(modified)" if modified else "")
        self.changed.emit()
