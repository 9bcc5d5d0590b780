"""The parameter panel: one widget per row of the engine's parameter table, validated by GemParameters.

The widgets accept values outside the valid ranges on purpose: the panel then shows
the engine's ParameterError text and the window disables Run, instead of clamping
silently. Tooltips are the table's help, valid values and preset values.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
from PyQt5 import QtCore, QtWidgets

from ..arguments import parse_thresholds
from ..engine.errors import ParameterError
from ..engine.parameter_table import DEFAULT_PRESET, PARAMETERS, PRESETS, Parameter, Thresholds
from ..engine.params import GemParameters

THRESHOLD_DECIMALS = 9  # schedule values are rounded so that a preset's list round-trips exactly
SCHEDULE, LIST, OFF = "Schedule", "List", "LMD off"
INT_SPIN_MAX, FLOAT_SPIN_MAX = 1_000_000, 10_000.0  # beyond every bound: the panel explains, never clamps
SPECTRAL_FIELDS = ("k", "e")  # what only the spectral update uses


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


def _int_spin(low: int, high: int) -> QtWidgets.QSpinBox:
    spin = QtWidgets.QSpinBox()
    spin.setRange(low, high)
    spin.setKeyboardTracking(False)
    return spin


def _float_spin(low: float, high: float, decimals: int, step: float) -> QtWidgets.QDoubleSpinBox:
    spin = QtWidgets.QDoubleSpinBox()
    spin.setRange(low, high)
    spin.setDecimals(decimals)
    spin.setSingleStep(step)
    spin.setKeyboardTracking(False)
    return spin


def _slider_scale(parameter: Parameter) -> int:
    """Slider positions per unit: about a hundred positions over a float's usual range."""
    if parameter.constraint.kind is int:
        return 1
    low, high = parameter.usual
    return 10 ** math.ceil(math.log10(100 / (high - low)))


def _number_spin(parameter: Parameter) -> QtWidgets.QAbstractSpinBox:
    if parameter.widget == "fraction":  # 0 to 1 by 0.05, 0 shown as "off"
        spin = _float_spin(0.0, 1.0, 2, 0.05)
        spin.setSpecialValueText("off")
        return spin
    if parameter.constraint.kind is int:
        return _int_spin(0, INT_SPIN_MAX)
    scale = _slider_scale(parameter)
    return _float_spin(0.0, FLOAT_SPIN_MAX, max(2, round(math.log10(scale))), 5 / scale)


def field_widget(parameter: Parameter) -> QtWidgets.QWidget:
    """The widget of a parameter's kind (the thresholds' composite is the panel's own)."""
    tooltip = parameter.describe()
    if parameter.widget == "slider":
        return _SliderSpin(_number_spin(parameter), parameter.usual, _slider_scale(parameter), tooltip)
    if parameter.widget == "choice":
        widget = QtWidgets.QComboBox()
        widget.addItems(parameter.constraint.values)
    elif parameter.widget == "check":
        widget = QtWidgets.QCheckBox(parameter.label)
    else:
        widget = _number_spin(parameter)
    widget.setToolTip(tooltip)
    return widget


def panel_rows() -> list[tuple[str, tuple[Parameter, ...]]]:
    """The panel's form rows, (label, parameters): neighbours of one group share a row."""
    rows: list[tuple[str, tuple[Parameter, ...]]] = []
    for parameter in PARAMETERS:
        if parameter.group and rows and rows[-1][0] == parameter.group:
            rows[-1] = (parameter.group, rows[-1][1] + (parameter,))
        else:
            rows.append((parameter.group or ("" if parameter.widget == "check" else parameter.label), (parameter,)))
    return rows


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
        changed = sum(getattr(params, parameter.name) != getattr(preset, parameter.name) for parameter in PARAMETERS)
        return changed, name != shown

    return min(PRESETS, key=differences)


class ParameterPanel(QtWidgets.QWidget):
    """A widget per GemParameters field (`fields`, also attributes by name), and the thresholds' schedule."""

    changed = QtCore.pyqtSignal()

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.pair_check: Callable[[GemParameters], None] | None = None
        self._updating = False

        self.preset = QtWidgets.QComboBox()
        self.preset.addItems(PRESETS)
        self.preset.setToolTip(f"{DEFAULT_PRESET}: this project's method for near-isometric pairs (the default; "
                               f"docs/rigid-landmarks.md). {', '.join(PRESETS[1:])}: the paper's parameters "
                               "(section 5.5). Choosing one sets every field below.")
        self.preset_state = QtWidgets.QLabel()
        self.fields: dict[str, QtWidgets.QWidget] = {}
        for parameter in PARAMETERS:
            if parameter.widget == "thresholds":
                widget = self._threshold_widgets(parameter)
            else:
                widget = field_widget(parameter)
            self.fields[parameter.name] = widget
            setattr(self, parameter.name, widget)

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
        for label, parameters in panel_rows():
            if len(parameters) == 1:
                form.addRow(label, self.fields[parameters[0].name])
            else:
                row = QtWidgets.QHBoxLayout()
                for parameter in parameters:
                    self.fields[parameter.name].setPrefix(f"{parameter.label} ")
                    row.addWidget(self.fields[parameter.name], 1)
                form.addRow(label, row)
            if parameters[0].widget == "thresholds":
                schedule_row = QtWidgets.QHBoxLayout()
                for spin in (self.start, self.end, self.steps):
                    schedule_row.addWidget(spin, 1)
                form.addRow("", schedule_row)
                form.addRow("", self.threshold_list)
        form.addRow(self.problem)
        self._spectral_rows = [(form.labelForField(self.fields[name]), self.fields[name],
                                self.fields[name].toolTip()) for name in SPECTRAL_FIELDS]

        self.preset.activated.connect(lambda index: self.set_parameters(GemParameters.preset(PRESETS[index])))
        for parameter in PARAMETERS:
            widget = self.fields[parameter.name]
            if parameter.widget == "choice":
                widget.currentIndexChanged.connect(self._edited)
            elif parameter.widget == "check":
                widget.toggled.connect(self._edited)
            elif parameter.widget != "thresholds":
                widget.valueChanged.connect(self._edited)
        for spin in (self.start, self.end, self.steps):
            spin.valueChanged.connect(self._edited)
        self.lmd_mode.currentIndexChanged.connect(self._mode_changed)
        self.threshold_list.editingFinished.connect(self._list_edited)
        self.set_parameters(GemParameters.preset(DEFAULT_PRESET))
        self._mode_changed()

    def _threshold_widgets(self, parameter: Parameter) -> QtWidgets.QComboBox:
        """The thresholds as a schedule (start, end, steps), a list or off; returns the mode's combo box."""
        valid = f"Valid: each {Thresholds.each.describe()}."
        self.lmd_mode = QtWidgets.QComboBox()
        self.lmd_mode.addItems([SCHEDULE, LIST, OFF])
        self.lmd_mode.setToolTip(f"{parameter.describe()} Schedule: evenly spaced from start to end; List: any "
                                 "values; LMD off: no test.")
        self.start = _float_spin(0.0, FLOAT_SPIN_MAX, 3, 0.01)
        self.end = _float_spin(0.0, FLOAT_SPIN_MAX, 3, 0.01)
        self.steps = _int_spin(0, 1000)
        self.start.setPrefix("from ")
        self.end.setPrefix("to ")
        self.steps.setSuffix(" steps")
        for spin, text in ((self.start, "first threshold"), (self.end, "last threshold"),
                           (self.steps, "number of thresholds (the last repeats after them)")):
            spin.setToolTip(f"Schedule: {text}. {valid}")
        self.threshold_list = QtWidgets.QLineEdit()
        self.threshold_list.setToolTip(f"Thresholds separated by commas (the last repeats), or 'off'. {valid}")
        return self.lmd_mode

    # ---------------------------------------------------------------- reading
    def shown_thresholds(self) -> tuple[float, ...] | None:
        mode = self.lmd_mode.currentText()
        if mode == OFF:
            return None
        if mode == SCHEDULE:
            return schedule(self.start.value(), self.end.value(), self.steps.value())
        return parse_thresholds(self.threshold_list.text())

    def parameters(self) -> GemParameters:
        """The parameters the widgets show; raises ParameterError (the engine's message) if invalid."""
        return GemParameters(**{parameter.name: self._value(parameter) for parameter in PARAMETERS})

    def _value(self, parameter: Parameter):
        widget = self.fields[parameter.name]
        if parameter.widget == "thresholds":
            return self.shown_thresholds()
        if parameter.widget == "choice":
            return widget.currentText()
        if parameter.widget == "check":
            return widget.isChecked()
        return float(widget.value()) if parameter.constraint.kind is float else widget.value()

    def unused_spectral_reason(self) -> str | None:
        """Why k and e (and the eigenvalues) do nothing with these parameters, or None if they are used."""
        if self.lmd_mode.currentText() == OFF:
            return "unused: with the LMD off every pair is a landmark, so the spectral update never runs"
        if not self.spectral.isChecked():
            return (f"unused: these parameters have no spectral step (spectral update off; {DEFAULT_PRESET} "
                    "re-places the other vertices by rigid fits)")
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
            for parameter in PARAMETERS:
                widget, value = self.fields[parameter.name], getattr(params, parameter.name)
                if parameter.widget == "thresholds":
                    self._show_thresholds(value)
                elif parameter.widget == "choice":
                    widget.setCurrentText(value)
                elif parameter.widget == "check":
                    widget.setChecked(value)
                else:
                    widget.setValue(value)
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
            self.threshold_list.setText(format_thresholds(self.shown_thresholds()))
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
