"""The colour bar under the views for the heat displays (geodesic error, distortion): the colour
table with ticks, the last one '≥ cap' (larger values share its colour)."""

from __future__ import annotations

from PyQt5 import QtCore, QtGui, QtWidgets

from . import colors
from .display import ColourScale

BAR_WIDTH = 420
TICK_LENGTH = 4


class ColourBar(QtWidgets.QWidget):
    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.scale: ColourScale | None = None
        self.setFixedWidth(BAR_WIDTH)
        self.setSizePolicy(QtWidgets.QSizePolicy.Fixed, QtWidgets.QSizePolicy.Expanding)
        self.hide()

    def set_scale(self, scale: ColourScale | None) -> None:
        if scale != self.scale:
            self.scale = scale
            self.update()
        self.setVisible(scale is not None)

    def paintEvent(self, event: QtGui.QPaintEvent) -> None:
        if self.scale is None:
            return
        painter = QtGui.QPainter(self)
        metrics = painter.fontMetrics()
        margin = metrics.horizontalAdvance("≥ 0.25") // 2 + 2  # room for the end labels
        left, right = margin, self.width() - margin
        bar_height = max(6, self.height() - metrics.height() - TICK_LENGTH - 4)
        gradient = QtGui.QLinearGradient(left, 0, right, 0)
        for index in range(0, len(colors.HEAT_TABLE), 15):
            gradient.setColorAt(index / (len(colors.HEAT_TABLE) - 1), QtGui.QColor(*colors.HEAT_TABLE[index]))
        gradient.setColorAt(1.0, QtGui.QColor(*colors.HEAT_TABLE[-1]))
        painter.fillRect(QtCore.QRect(left, 1, right - left, bar_height), gradient)
        painter.setPen(self.palette().color(QtGui.QPalette.WindowText))
        painter.drawRect(QtCore.QRect(left, 1, right - left, bar_height))
        for value, text in self.scale.ticks():
            x = round(left + (right - left) * value / self.scale.cap)
            painter.drawLine(x, 1 + bar_height, x, 1 + bar_height + TICK_LENGTH)
            width = metrics.horizontalAdvance(text)
            painter.drawText(x - width // 2, 1 + bar_height + TICK_LENGTH + metrics.ascent() + 1, text)
        painter.end()
