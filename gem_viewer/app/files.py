"""The window's files: the open and save dialogs, exports, screenshots, parameter files and
dropped files. Every failure goes to the window's `report_error` (a message box, or one
line in a script) and leaves what is shown as it was; every write is atomic. The window is
passed in as a `Viewer` (this module does not import window.py).
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Protocol

import numpy as np
from PyQt5 import QtCore, QtGui, QtWidgets

from ..engine.atomic import atomic_open, check_output
from ..engine.correspondence import (CORRESPONDENCE_EXTENSIONS, READ_EXTENSIONS, provenance_header,
                                     write_correspondence)
from ..engine.errors import GemError
from ..engine.mesh import MESH_EXTENSIONS
from ..engine.params import parameters_from_file
from .jobs import PairSpec
from .camera import camera_from_file
from .script import FIGURE_SIZE

if TYPE_CHECKING:
    from .controls import ParameterPanel
    from .session import Session
    from .views import PairView

IMAGE_FORMATS = {".png": "PNG", ".jpg": "JPG", ".jpeg": "JPG"}
MESH_FILTER = "Meshes ({})".format(" ".join(f"*{ext}" for ext in MESH_EXTENSIONS))
MAP_FILTERS = {".txt": "Text (*.txt)", ".csv": "CSV (*.csv)", ".npy": "NumPy (*.npy)", ".mat": "MATLAB (*.mat)"}
MAP_FILES = "Correspondences (*.txt *.csv *.npy *.mat *.map);;All files (*)"
TRUTH_FILES = "Ground truth (*.txt *.csv *.npy *.mat *.map *.vts);;All files (*)"


class Viewer(Protocol):
    """What the file actions need of the window (a QWidget: also their dialogs' parent)."""

    session: Session
    views: PairView
    parameters: ParameterPanel

    def open_pair(self, spec: PairSpec) -> None: ...
    def open_map(self, path: str | Path) -> bool: ...
    def open_comparison(self, path: str | Path) -> bool: ...
    def set_ground_truth(self, spec: str | None, references: list[str] | None = None,
                         vts: list[str] | None = None) -> bool: ...
    def set_view(self, view: str | dict | None) -> None: ...
    def redraw_now(self) -> None: ...
    def report_error(self, title: str, message: str, status: int) -> None: ...
    def statusBar(self) -> QtWidgets.QStatusBar: ...
    def grab(self) -> QtGui.QPixmap: ...


class FileActions:
    def __init__(self, window: Viewer):
        self.window = window

    def open_meshes_dialog(self) -> None:
        paths, _ = QtWidgets.QFileDialog.getOpenFileNames(
            self.window, "Open the source and target meshes (two files, source first by name)", "", MESH_FILTER)
        if len(paths) == 2:
            self.window.open_pair(PairSpec(*sorted(Path(path) for path in paths)))
        elif paths:
            self.window.report_error("Open meshes", f"select two meshes (source and target); got {len(paths)}. "
                                              "To replace one side, drop a mesh on its view.", 2)

    def open_one_side(self, path: Path, side: str) -> None:
        """Replace the source or the target mesh; the ground truth is kept if it still fits."""
        if self.window.session.pair is None:
            self.window.report_error("Open mesh", "open a pair first (File > Open meshes)", 2)
            return
        spec = self.window.session.pair.spec
        source, target = (path, spec.target) if side == "source" else (spec.source, path)
        self.window.open_pair(replace(spec, source=source, target=target, preset=None, truth_optional=True))

    def load_ground_truth_dialog(self) -> None:
        paths, _ = QtWidgets.QFileDialog.getOpenFileNames(
            self.window, "Ground truth: a map file (source → target), TOPKIDS reference files (source ref, "
                         "then target ref), or the two meshes' .vts files", "", TRUTH_FILES)
        if paths:
            self.set_ground_truth_files([Path(path) for path in paths])

    def set_ground_truth_files(self, paths: list[Path]) -> bool:
        """Chosen or dropped ground-truth files: one map file, one or two TOPKIDS *_ref.txt files, or two .vts files."""
        if all(path.suffix.lower() == ".vts" for path in paths) and len(paths) == 2:
            return self.window.set_ground_truth(None, None, [str(path) for path in self._source_first(paths)])
        if all(path.name.endswith("_ref.txt") for path in paths):
            return self.window.set_ground_truth(None, sorted(str(path) for path in paths))
        if len(paths) == 1 and paths[0].suffix.lower() != ".vts":
            return self.window.set_ground_truth(str(paths[0]))
        self.window.report_error("Ground truth", "choose one map file, one or two TOPKIDS *_ref.txt files, or two "
                                                 ".vts files (one per mesh)", 2)
        return False

    def _source_first(self, paths: list[Path]) -> list[Path]:
        """Two .vts files, the source mesh's first: the one named as the source mesh (corres/NAME.vts),
        else the first by name."""
        source_name = Path(self.window.session.pair.spec.source).stem
        return sorted(paths, key=lambda path: (path.stem != source_name, path.name))

    def open_map_dialog(self) -> None:
        path, _ = QtWidgets.QFileDialog.getOpenFileName(self.window, "Open a correspondence (source → target)", "",
                                                        MAP_FILES)
        if path:
            self.window.open_map(path)

    def open_comparison_dialog(self) -> None:
        path, _ = QtWidgets.QFileDialog.getOpenFileName(self.window, "A second map to compare with", "", MAP_FILES)
        if path:
            self.window.open_comparison(path)

    def export_correspondence(self, path: str | Path) -> bool:
        """Write the shown iteration's map (the format follows the extension, as gem-match writes it)."""
        session = self.window.session
        state = session.state()
        if state is None:
            self.window.report_error("Export", "nothing to export yet: run first", 2)
            return False
        made_by = ({"iteration": f"{state.iteration} of {state.n_iterations}"} if session.history_params is not None
                   else {"opened_from": session.map_label})
        header = provenance_header(session.pair.source.label, session.pair.target.label, session.history_params,
                                   **made_by)
        spec = session.pair.spec
        try:  # never over one of the pair's own files
            check_output(path, [spec.source, spec.target, *spec.truth_files])
            write_correspondence(path, state.correspondence, header=header)
        except GemError as error:
            self.window.report_error("Export failed", str(error), 2)
            return False
        self.window.statusBar().showMessage(f"wrote {path} ({state.name})")
        return True

    def export_dialog(self) -> None:
        state = self.window.session.state()
        if state is None:
            return
        filters = ";;".join(MAP_FILTERS.values())
        path, chosen = QtWidgets.QFileDialog.getSaveFileName(
            self.window, f"Export the map of {state.name}", "correspondence.txt", filters)
        if path:
            if Path(path).suffix.lower() not in CORRESPONDENCE_EXTENSIONS:
                path += next(ext for ext, text in MAP_FILTERS.items() if text == chosen)
            self.export_correspondence(path)

    def grab_window(self) -> QtGui.QPixmap:
        """The window as it is now, with the 3D views rendered first (a grab alone shows the last frame),
        anti-aliased (too slow in software rendering to keep on while interacting)."""
        self.window.redraw_now()
        self.window.views.set_anti_aliasing(True)
        try:
            self.window.views.render_now()
            QtWidgets.QApplication.processEvents()
            return self.window.grab()
        finally:
            self.window.views.set_anti_aliasing(False)

    def save_screenshot(self, path: str | Path) -> bool:
        """The whole window (see save_figure for the views alone)."""
        return self._save_image(path, self.grab_window().toImage(), "Screenshot")

    def save_figure(self, path: str | Path, size: tuple[int, int] = FIGURE_SIZE, transparent: bool = False) -> bool:
        """The two views alone, `size` (width, height) pixels, on white or transparent: for papers."""
        if self.window.session.pair is None:
            self.window.report_error("Figure", "open a pair first", 2)
            return False
        self.window.redraw_now()  # the shown map's colours, points and lines, not the last drawn ones
        pixels = np.ascontiguousarray(self.window.views.figure(size, transparent), dtype=np.uint8)
        image = QtGui.QImage(pixels.data, pixels.shape[1], pixels.shape[0], 4 * pixels.shape[1],
                             QtGui.QImage.Format_RGBA8888).copy()  # a copy: Qt does not own numpy's buffer
        return self._save_image(path, image, "Figure")

    def _save_image(self, path: str | Path, image: QtGui.QImage, title: str) -> bool:
        """Encode in memory, then write atomically (a failed save leaves an earlier file whole)."""
        image_format = IMAGE_FORMATS.get(Path(path).suffix.lower())
        encoded = QtCore.QByteArray()
        buffer = QtCore.QBuffer(encoded)
        buffer.open(QtCore.QIODevice.WriteOnly)
        if image_format is None or not image.save(buffer, image_format):
            self.window.report_error(title, f"{path}: cannot save an image of this type (use .png or .jpg)", 2)
            return False
        try:
            with atomic_open(path, "wb") as stream:
                stream.write(bytes(encoded))
        except OSError as error:
            self.window.report_error(title, f"{path}: cannot write ({error.strerror})", 2)
            return False
        self.window.statusBar().showMessage(f"saved {path}")
        return True

    def figure_dialog(self) -> None:
        self._image_dialog("Save the two views as a figure", "figure.png", self.save_figure)

    def _image_dialog(self, title: str, default: str, save: Callable[[str], object]) -> None:
        """Ask for an image file (PNG unless the name says otherwise) and save it there."""
        path, _ = QtWidgets.QFileDialog.getSaveFileName(self.window, title, default, "PNG (*.png);;JPEG (*.jpg)")
        if path:
            save(path if Path(path).suffix else path + ".png")

    def save_camera(self, path: str | Path | None = None) -> bool:
        """The source view's camera as JSON, for gem-viewer --camera FILE.json."""
        if self.window.session.pair is None:
            return False
        if path is None:
            path, _ = QtWidgets.QFileDialog.getSaveFileName(self.window, "Save camera", "camera.json", "JSON (*.json)")
            if not path:
                return False
        try:
            with atomic_open(path, "w") as stream:
                stream.write(json.dumps(self.window.views.camera_state(), indent=2) + "\n")
        except OSError as error:
            self.window.report_error("Camera not saved", f"{path}: cannot write ({error.strerror})", 2)
            return False
        return True

    def load_camera(self, path: str | Path | None = None) -> bool:
        if path is None:
            path, _ = QtWidgets.QFileDialog.getOpenFileName(self.window, "Load camera", "", "JSON (*.json)")
            if not path:
                return False
        try:
            self.window.set_view(camera_from_file(path))
        except GemError as error:
            self.window.report_error("Camera not loaded", str(error), 2)
            return False
        return True

    def screenshot_dialog(self) -> None:
        self._image_dialog("Save a screenshot", "gem-viewer.png", self.save_screenshot)

    def load_parameters(self, path: str | Path | None = None) -> bool:
        if path is None:
            path, _ = QtWidgets.QFileDialog.getOpenFileName(self.window, "Load parameters", "", "JSON (*.json)")
            if not path:
                return False
        try:
            params = parameters_from_file(path)
        except GemError as error:
            self.window.report_error("Parameters not loaded", str(error), 2)
            return False
        self.window.parameters.set_parameters(params)
        return True

    def save_parameters(self, path: str | Path | None = None) -> bool:
        try:
            params = self.window.parameters.parameters()
        except GemError as error:
            self.window.report_error("Parameters not saved", str(error), 2)
            return False
        if path is None:
            path, _ = QtWidgets.QFileDialog.getSaveFileName(self.window, "Save parameters", "parameters.json",
                                                            "JSON (*.json)")
            if not path:
                return False
        try:
            with atomic_open(path, "w") as stream:
                stream.write(params.to_json() + "\n")
        except OSError as error:
            self.window.report_error("Parameters not saved", f"{path}: cannot write ({error.strerror})", 2)
            return False
        return True

    def drag_enter(self, event: QtGui.QDragEnterEvent) -> None:
        if any(Path(url.toLocalFile()).suffix.lower() in MESH_EXTENSIONS + READ_EXTENSIONS
               for url in event.mimeData().urls()):
            event.acceptProposedAction()

    def drop(self, event: QtGui.QDropEvent) -> None:
        paths = [Path(url.toLocalFile()) for url in event.mimeData().urls() if url.isLocalFile()]
        meshes = [path for path in paths if path.suffix.lower() in MESH_EXTENSIONS]
        maps = [path for path in paths if path.suffix.lower() in (*READ_EXTENSIONS, ".vts")]
        event.acceptProposedAction()
        if len(meshes) >= 2:
            self.window.open_pair(PairSpec(meshes[0], meshes[1]))
        elif len(meshes) == 1:
            position = self.window.views.mapFrom(self.window, event.pos())
            self.open_one_side(meshes[0], "source" if position.x() < self.window.views.width() / 2 else "target")
        elif maps and self.window.session.pair is not None:
            if all(path.name.endswith("_ref.txt") or path.suffix.lower() == ".vts" for path in maps):
                self.set_ground_truth_files(maps)
            # A dropped map is looked at (File > Load ground truth makes one the truth); a second is compared.
            elif self.window.open_map(maps[0]) and len(maps) > 1:
                self.window.open_comparison(maps[1])
