"""The scripted mode (figures, tests): `gem-viewer ... [--map FILE] [--run] [--display D]
--screenshot PNG [--export OUT]` opens the pair, shows the map (a file's, or a run's), waits
for the measures the display and the accuracy plot need, saves, and quits.

While a script ends the app, an error is one line on stderr and the exit status (2 for bad
input), not a message box. The script follows the Controller's jobs and asks the window (a
`ScriptedViewer`: this module does not import window.py) for what is shown and saved.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from .session import Change

if TYPE_CHECKING:
    from .controller import Controller


FIGURE_SIZE = (1600, 800)  # --figure: the two views side by side, each square


@dataclass(frozen=True)
class ScriptOptions:
    run: bool = False
    map: Path | None = None          # shown as soon as the pair is loaded (and the start of --run)
    compare: Path | None = None      # the second map
    display: str | None = None       # a DISPLAYS key
    screenshot: Path | None = None
    figure: Path | None = None       # the two views alone, figure_size pixels
    figure_size: tuple[int, int] = FIGURE_SIZE
    transparent: bool = False        # the figure's background
    export: Path | None = None
    exit_when_done: bool = False


class Outputs(Protocol):
    def save_screenshot(self, path: Path) -> bool: ...
    def save_figure(self, path: Path, size: tuple[int, int], transparent: bool) -> bool: ...
    def export_correspondence(self, path: Path) -> bool: ...


class ScriptedViewer(Protocol):
    """What a script needs of the window."""

    files: Outputs

    def set_display(self, key: str) -> bool: ...
    def open_map(self, path: Path, header_parameters: bool = True) -> bool: ...
    def open_comparison(self, path: Path) -> bool: ...
    def start_run(self, start_map: bool = False) -> bool: ...
    def exit_with(self, status: int) -> None: ...


class Script:
    """Drives a window through one scripted session (see module docstring)."""

    def __init__(self, controller: Controller, window: ScriptedViewer, options: ScriptOptions):
        self.controller, self.window, self.options = controller, window, options
        self._waiting = False  # for the measures of the final map
        self._done = False
        controller.pair_loaded.connect(self._pair_loaded)
        controller.run_finished.connect(self._run_finished)
        controller.session.observe(self._changed)

    @property
    def reports_errors(self) -> bool:
        return self.options.exit_when_done

    def fail(self, message: str, status: int) -> None:
        print(f"error: {message}", file=sys.stderr)
        self._done = True
        self.window.exit_with(status)

    def _pair_loaded(self, _loaded) -> None:
        self.controller.after_job(self._pair_ready)  # the loading job is still finishing

    def _pair_ready(self) -> None:
        window, options = self.window, self.options
        if self._done:
            return
        if options.display is not None and not window.set_display(options.display):
            return
        if options.map is not None and not window.open_map(options.map, header_parameters=not options.run):
            return
        if options.compare is not None and not window.open_comparison(options.compare):
            return
        if options.run:
            window.start_run(start_map=options.map is not None)
        elif options.exit_when_done:
            self._finish()

    def _run_finished(self, outcome: str) -> None:
        if outcome == "finished" and not self._done:
            self._finish()

    def _changed(self, change: Change) -> None:
        if self._waiting and change is Change.MEASURES:
            self._finish()

    def _finish(self) -> None:
        window, controller = self.window, self.controller
        if not controller.measures_ready():
            self._waiting = True  # the screenshot shows the final curves and colours
            controller.request_measures()
            return
        self._waiting = False
        self._done = True
        options = self.options
        if options.screenshot is not None and not window.files.save_screenshot(options.screenshot):
            return
        if options.figure is not None and not window.files.save_figure(options.figure, options.figure_size,
                                                                       options.transparent):
            return
        if options.export is not None and not window.files.export_correspondence(options.export):
            return
        if options.exit_when_done:
            window.exit_with(0)
