"""The accuracy curves and the 2D filter, painted with QPainter.

Not matplotlib: a matplotlib canvas takes ~40-110 ms to draw here (software rendering,
shared cores), and the accuracy plot changes every iteration; painting two polylines
takes about a millisecond, so a redraw never stalls the window.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from PyQt5 import QtCore, QtGui, QtWidgets

from ..engine.evaluate import CURVE_THRESHOLDS
from ..engine.gem import filter_weights

FLAT_FILTER = 0.999  # a filter whose every weight is above this filters nothing visible
MARGINS = QtCore.QMargins(46, 8, 12, 34)  # room for tick labels (left, bottom) and the axis labels


def source_by_target_filter(source_values: np.ndarray, target_values: np.ndarray, e: float) -> np.ndarray:
    """The engine's filter w(l_i, m_j), rows source eigenvalues, columns target ones (as plotted)."""
    return filter_weights(target_values, source_values, e).T


def filter_summary(source_values: np.ndarray, target_values: np.ndarray, e: float) -> str:
    """What the filter does at this e, in words (why a change of e may change nothing)."""
    weights = source_by_target_filter(source_values, target_values, e)
    largest = float(max(source_values.max(), target_values.max()))
    smallest = float(min(source_values.min(), target_values.min()))
    text = (f"k = {len(source_values)}, eigenvalues {max(smallest, 0.0):.2g} to {largest:.3g}; "
            f"w from {weights.min():.7f} to {weights.max():.7f}.")
    if weights.min() > FLAT_FILTER:
        gap = 1 - weights.min()
        closeness = f"within {gap:.0e} of 1" if gap > 0 else "1 to double precision"
        text += (f" The filter is flat: every eigenvalue is below 1, so at e = {e:g} all l^e and m^e are at most "
                 f"{largest ** e:.1e} and w is {closeness}. A larger e changes nothing; "
                 "a smaller e (around 1 or below) spreads the powers and filters.")
    return text


def _axis_labels(painter: QtGui.QPainter, rect: QtCore.QRectF, metrics: QtGui.QFontMetrics,
                 xlabel: str, ylabel: str) -> None:
    """The x label under the plot, the y label turned along its left side."""
    painter.drawText(QtCore.QRectF(rect.left(), rect.bottom() + metrics.height() + 2, rect.width(),
                                   metrics.height()), QtCore.Qt.AlignCenter, xlabel)
    painter.save()
    painter.translate(4, rect.center().y())
    painter.rotate(-90)
    painter.drawText(QtCore.QRectF(-rect.height() / 2, 0, rect.height(), metrics.height()),
                     QtCore.Qt.AlignCenter, ylabel)
    painter.restore()


def nice_ticks(low: float, high: float, count: int = 5, integer: bool = False) -> np.ndarray:
    """Round tick values covering [low, high], about `count` of them (whole numbers if `integer`)."""
    if high <= low:
        return np.array([low])
    raw = (high - low) / max(1, count)
    magnitude = 10 ** math.floor(math.log10(raw))
    factors = (1, 2, 5, 10) if integer else (1, 2, 2.5, 5, 10)
    step = next(factor * magnitude for factor in factors if factor * magnitude >= raw)
    step = max(step, 1) if integer else step
    first = math.ceil(low / step - 1e-9) * step
    return np.arange(first, high + step * 1e-6, step)


def _tick_text(value: float, step: float) -> str:
    decimals = max(0, -math.floor(math.log10(step) + 1e-9)) if step < 1 else 0
    return f"{value:.{decimals}f}"


@dataclass(frozen=True)
class Series:
    x: np.ndarray
    y: np.ndarray
    color: str
    width: float = 1.5
    dashed: bool = False
    markers: bool = False
    label: str = ""


class LineChart(QtWidgets.QWidget):
    """Lines over fixed axes, with a grid, tick labels, axis labels and a legend."""

    def __init__(self, xlabel: str, ylabel: str, xlim: tuple[float, float], ylim: tuple[float, float],
                 integer_x: bool = False, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.xlabel, self.ylabel = xlabel, ylabel
        self.integer_x = integer_x
        self.xlim, self.ylim = xlim, ylim
        self.series: list[Series] = []
        self.message = ""  # said in the plot area instead of lines
        self.setMinimumSize(220, 160)

    def set_series(self, series: list[Series], xlim: tuple[float, float] | None = None) -> None:
        self.series = series
        if xlim is not None:
            self.xlim = xlim
        self.update()

    def _plot_rect(self) -> QtCore.QRectF:
        return QtCore.QRectF(self.rect().marginsRemoved(MARGINS))

    def _to_pixels(self, rect: QtCore.QRectF, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        (x0, x1), (y0, y1) = self.xlim, self.ylim
        px = rect.left() + (np.asarray(x, dtype=float) - x0) / (x1 - x0) * rect.width()
        py = rect.bottom() - (np.asarray(y, dtype=float) - y0) / (y1 - y0) * rect.height()
        return px, py

    def paintEvent(self, _event) -> None:
        painter = QtGui.QPainter(self)
        painter.setRenderHint(QtGui.QPainter.Antialiasing)
        font = painter.font()
        font.setPointSizeF(8)
        painter.setFont(font)
        painter.fillRect(self.rect(), QtCore.Qt.white)
        rect = self._plot_rect()
        self._paint_axes(painter, rect)
        painter.setClipRect(rect.adjusted(-4, -4, 4, 4))
        for series in self.series:
            self._paint_series(painter, rect, series)
        painter.setClipping(False)
        self._paint_legend(painter, rect)
        if self.message:
            painter.setPen(QtGui.QColor(90, 90, 90))
            painter.drawText(rect.adjusted(8, 8, -8, -8), QtCore.Qt.AlignCenter | QtCore.Qt.TextWordWrap, self.message)

    def _paint_axes(self, painter: QtGui.QPainter, rect: QtCore.QRectF) -> None:
        metrics = painter.fontMetrics()
        grid = QtGui.QPen(QtGui.QColor(225, 225, 225))
        text = QtGui.QPen(QtGui.QColor(60, 60, 60))
        for axis, (low, high) in (("x", self.xlim), ("y", self.ylim)):
            ticks = nice_ticks(low, high, 5 if axis == "x" else 4, integer=axis == "x" and self.integer_x)
            step = ticks[1] - ticks[0] if len(ticks) > 1 else 1.0
            for value in ticks:
                if axis == "x":
                    px, _ = self._to_pixels(rect, [value], [self.ylim[0]])
                    line = QtCore.QLineF(px[0], rect.top(), px[0], rect.bottom())
                    label_rect = QtCore.QRectF(px[0] - 30, rect.bottom() + 2, 60, metrics.height())
                    alignment = QtCore.Qt.AlignHCenter | QtCore.Qt.AlignTop
                else:
                    _, py = self._to_pixels(rect, [self.xlim[0]], [value])
                    line = QtCore.QLineF(rect.left(), py[0], rect.right(), py[0])
                    label_rect = QtCore.QRectF(0, py[0] - metrics.height() / 2, rect.left() - 4, metrics.height())
                    alignment = QtCore.Qt.AlignRight | QtCore.Qt.AlignVCenter
                painter.setPen(grid)
                painter.drawLine(line)
                painter.setPen(text)
                painter.drawText(label_rect, alignment, _tick_text(value, step))
        painter.setPen(QtGui.QPen(QtGui.QColor(120, 120, 120)))
        painter.drawRect(rect)
        painter.setPen(text)
        _axis_labels(painter, rect, metrics, self.xlabel, self.ylabel)

    def _paint_series(self, painter: QtGui.QPainter, rect: QtCore.QRectF, series: Series) -> None:
        if len(series.x) == 0:
            return
        px, py = self._to_pixels(rect, series.x, series.y)
        pen = QtGui.QPen(QtGui.QColor(series.color), series.width)
        if series.dashed:
            pen.setStyle(QtCore.Qt.DashLine)
        painter.setPen(pen)
        points = [QtCore.QPointF(x, y) for x, y in zip(px, py) if np.isfinite(y)]
        if len(points) > 1 and series.width > 0:
            painter.drawPolyline(QtGui.QPolygonF(points))
        if series.markers:
            painter.setBrush(QtGui.QColor(series.color))
            radius = 2.0 + series.width
            for point in points:
                painter.drawEllipse(point, radius, radius)
            painter.setBrush(QtCore.Qt.NoBrush)

    def _paint_legend(self, painter: QtGui.QPainter, rect: QtCore.QRectF) -> None:
        labelled = [series for series in self.series if series.label]
        if not labelled:
            return
        metrics = painter.fontMetrics()
        width = max(metrics.horizontalAdvance(series.label) for series in labelled) + 34
        height = len(labelled) * metrics.height() + 6
        box = QtCore.QRectF(rect.right() - width - 6, rect.bottom() - height - 6, width, height)
        painter.setPen(QtGui.QPen(QtGui.QColor(200, 200, 200)))
        painter.setBrush(QtGui.QColor(255, 255, 255, 230))
        painter.drawRect(box)
        painter.setBrush(QtCore.Qt.NoBrush)
        for row, series in enumerate(labelled):
            y = box.top() + 3 + (row + 0.5) * metrics.height()
            pen = QtGui.QPen(QtGui.QColor(series.color), max(series.width, 1.5))
            if series.dashed:
                pen.setStyle(QtCore.Qt.DashLine)
            painter.setPen(pen)
            painter.drawLine(QtCore.QPointF(box.left() + 4, y), QtCore.QPointF(box.left() + 24, y))
            painter.setPen(QtGui.QColor(40, 40, 40))
            painter.drawText(QtCore.QPointF(box.left() + 28, y + metrics.ascent() / 2 - 1), series.label)


def _title(text: str = "") -> QtWidgets.QLabel:
    """A bold heading that wraps, so that a long one never widens the window."""
    label = QtWidgets.QLabel(text)
    label.setStyleSheet("font-weight: bold;")
    label.setWordWrap(True)
    return label


class AccuracyPlot(QtWidgets.QWidget):
    """Left: % of vertices (or of `.vts` ground-truth points) within each geodesic error (iteration 0
    dashed, the shown one solid). Right: % exact (error 0) per iteration, the shown one marked."""

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.title = _title("no ground truth")
        self.curve = LineChart("geodesic error (fraction of sqrt(area))", "% of vertices within",
                               (0.0, float(CURVE_THRESHOLDS[-1])), (0.0, 100.0))
        self.by_iteration = LineChart("iteration", "% exact", (0.0, 1.0), (0.0, 100.0), integer_x=True)
        charts = QtWidgets.QHBoxLayout()
        charts.addWidget(self.curve, 3)
        charts.addWidget(self.by_iteration, 2)
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.title)
        layout.addLayout(charts, 1)

    def clear(self, message: str) -> None:
        self.title.setText(message)
        self.curve.set_series([])
        self.by_iteration.message = ""
        self.by_iteration.set_series([])

    def show_accuracy(self, exact_by_iteration: list[float], shown: int, shown_curve: list[float] | None,
                      initial_curve: list[float] | None, compared: tuple[str, list[float]] | None,
                      name: str, mean_error: str = "", counted: str = "vertices",
                      iterations: bool = True) -> None:
        """Fractions in [0, 1]; a curve is None while its geodesic errors are being computed;
        `compared`: the second map's label and curve; `name`: the shown map's ("iteration 12", "settled map");
        `mean_error`: what to say of its mean geodesic error; `counted`: what the fractions count
        ("vertices", or "ground-truth points" for .vts ground truth, where a vertex may have several);
        `iterations`: False for a map from a file, which has none to plot (the right chart says so)."""
        self.curve.ylabel = f"% of {counted} within"
        percent = 100 * np.asarray(exact_by_iteration, dtype=float)
        curves = []
        if initial_curve is not None and shown != 0:
            curves.append(Series(CURVE_THRESHOLDS, 100 * np.asarray(initial_curve), "#888888", 1.5, dashed=True,
                                 label="iteration 0"))
        if compared is not None:
            curves.append(Series(CURVE_THRESHOLDS, 100 * np.asarray(compared[1]), "#e07b00", 2.0,
                                 label=compared[0]))
        if shown_curve is not None:
            curves.append(Series(CURVE_THRESHOLDS, 100 * np.asarray(shown_curve), "#1f5fbf", 2.2,
                                 label=name))
        self.curve.set_series(curves)
        self.by_iteration.message = "" if iterations else (
            "a map from a file has no iterations: Refine shown map with 2D-GEM runs from it and plots them")
        steps = np.arange(len(percent))
        self.by_iteration.set_series(
            [Series(steps, percent, "#1f5fbf", 1.5, markers=len(percent) <= 40),
             Series(np.array([shown]), percent[[shown]], "#d62728", 2.5, markers=True)] if iterations else [],
            xlim=(-0.5, max(1, len(percent) - 1) + 0.5))
        pending = "" if shown_curve is not None else " (curve: computing geodesic errors…)"
        mean = f" · {mean_error}" if mean_error else ""
        self.title.setText(f"Accuracy of {name}: {percent[shown]:.1f}% of the {counted} exact{mean}{pending}")


def _viridis_table() -> np.ndarray:
    from matplotlib import colormaps

    return np.round(255 * colormaps["viridis"](np.linspace(0, 1, 256))[:, :3]).astype(np.uint8)


class Heatmap(QtWidgets.QWidget):
    """A matrix of values in [0, 1] as an image (row 0 at the bottom), with a colour bar."""

    TABLE = _viridis_table()

    def __init__(self, xlabel: str, ylabel: str, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.xlabel, self.ylabel = xlabel, ylabel
        self.image: QtGui.QImage | None = None
        self.shape = (0, 0)
        self.setMinimumSize(200, 160)

    def set_values(self, values: np.ndarray | None) -> None:
        if values is None:
            self.image, self.shape = None, (0, 0)
        else:
            indices = np.round(np.clip(values, 0, 1) * 255).astype(np.int64)
            pixels = self.TABLE[indices]
            pixels = np.ascontiguousarray(pixels[::-1])  # row 0 at the bottom
            height, width = values.shape
            self.image = QtGui.QImage(pixels.data, width, height, 3 * width, QtGui.QImage.Format_RGB888).copy()
            self.shape = values.shape
        self.update()

    def paintEvent(self, _event) -> None:
        painter = QtGui.QPainter(self)
        font = painter.font()
        font.setPointSizeF(8)
        painter.setFont(font)
        painter.fillRect(self.rect(), QtCore.Qt.white)
        metrics = painter.fontMetrics()
        bar_width = 12
        rect = QtCore.QRectF(self.rect().marginsRemoved(QtCore.QMargins(46, 8, 40 + bar_width, 34)))
        if self.image is not None:
            painter.drawImage(rect, self.image)
        else:
            painter.drawText(rect, QtCore.Qt.AlignCenter | QtCore.Qt.TextWordWrap, "no eigenvalues yet")
        painter.setPen(QtGui.QColor(120, 120, 120))
        painter.drawRect(rect)
        painter.setPen(QtGui.QColor(60, 60, 60))
        rows, cols = self.shape
        for count, horizontal in ((cols, True), (rows, False)):
            if not count:
                continue
            for value in nice_ticks(0, count - 1, 4, integer=True):
                fraction = (value + 0.5) / count
                if horizontal:
                    x = rect.left() + fraction * rect.width()
                    painter.drawText(QtCore.QRectF(x - 30, rect.bottom() + 2, 60, metrics.height()),
                                     QtCore.Qt.AlignHCenter | QtCore.Qt.AlignTop, f"{value:.0f}")
                else:
                    y = rect.bottom() - fraction * rect.height()
                    painter.drawText(QtCore.QRectF(0, y - metrics.height() / 2, rect.left() - 4, metrics.height()),
                                     QtCore.Qt.AlignRight | QtCore.Qt.AlignVCenter, f"{value:.0f}")
        _axis_labels(painter, rect, metrics, self.xlabel, self.ylabel)
        bar = QtCore.QRectF(rect.right() + 8, rect.top(), bar_width, rect.height())
        gradient = QtGui.QLinearGradient(bar.bottomLeft(), bar.topLeft())
        for stop in np.linspace(0, 1, 9):
            gradient.setColorAt(stop, QtGui.QColor(*self.TABLE[int(round(stop * 255))].tolist()))
        painter.fillRect(bar, gradient)
        painter.drawRect(bar)
        for value in (0.0, 0.5, 1.0):
            y = bar.bottom() - value * bar.height()
            painter.drawText(QtCore.QRectF(bar.right() + 3, y - metrics.height() / 2, 40, metrics.height()),
                             QtCore.Qt.AlignLeft | QtCore.Qt.AlignVCenter, f"{value:g}")


class FilterPlot(QtWidgets.QWidget):
    """The 2D filter w(l_i, m_j) for the current e and the loaded eigenvalues, with what it means."""

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.title = _title()
        self.heatmap = Heatmap("target eigenvalue j", "source eigenvalue i")
        self.caption = QtWidgets.QLabel()
        self.caption.setWordWrap(True)
        self.caption.setAlignment(QtCore.Qt.AlignTop | QtCore.Qt.AlignLeft)
        self.compute_button = QtWidgets.QPushButton("Compute eigenvalues")
        self.compute_button.setToolTip("Compute the k eigenpairs of both meshes now (a run reuses them).")
        # A long explanation scrolls rather than taking height from the 3D views.
        caption_area = QtWidgets.QScrollArea()
        caption_area.setWidget(self.caption)
        caption_area.setWidgetResizable(True)
        caption_area.setFrameShape(QtWidgets.QFrame.NoFrame)
        caption_area.setHorizontalScrollBarPolicy(QtCore.Qt.ScrollBarAlwaysOff)
        caption_area.setMinimumWidth(28 * self.caption.fontMetrics().averageCharWidth())  # ~28 characters a line
        side = QtWidgets.QVBoxLayout()
        side.addWidget(caption_area, 1)
        side.addWidget(self.compute_button)
        body = QtWidgets.QHBoxLayout()
        body.addWidget(self.heatmap, 1)
        body.addLayout(side, 1)
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.title)
        layout.addLayout(body, 1)
        self.show_missing(None)

    def show_missing(self, k: int | None) -> None:
        self.heatmap.set_values(None)
        self.title.setText("2D filter")
        self.caption.setText("w(l_i, m_j) = 1 / ((l_i^e - m_j^e)^2 + 1) needs the eigenvalues of both meshes"
                             + (f" for k = {k}" if k else "") + ": compute them (a run with the spectral "
                             "update does too).")
        self.compute_button.setVisible(k is not None)

    def show_unused(self, reason: str) -> None:
        """No spectral step: the filter plays no part (the window greys the button, with the reason)."""
        self.heatmap.set_values(None)
        self.title.setText("2D filter")
        self.caption.setText(f"The 2D filter w(l_i, m_j) is {reason}.")
        self.compute_button.setVisible(True)

    def show_filter(self, source_values: np.ndarray, target_values: np.ndarray, e: float) -> None:
        with np.errstate(invalid="ignore"):  # undefined entries are shown, and explained in the caption
            self.heatmap.set_values(source_by_target_filter(source_values, target_values, e))
        self.title.setText(f"2D filter w(l_i, m_j), e = {e:g}")
        self.caption.setText("w(l_i, m_j) = 1 / ((l_i^e - m_j^e)^2 + 1) weighs the landmarks' spectral "
                             "coefficients (eq. 9).\n\n" + filter_summary(source_values, target_values, e))
        self.compute_button.setVisible(False)
