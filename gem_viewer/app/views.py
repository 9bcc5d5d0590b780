"""The two 3D views (source left, target right) in one render window, and what is drawn in them.

Everything here runs on the GUI thread: VTK must never be touched from a worker.
Colours are written into the meshes' arrays in place, and only when they differ from
what is drawn. A view whose content changed is marked stale; a single-shot timer then
renders the stale views one per turn of the event loop (in software OpenGL one 50k-vertex
view takes tens of milliseconds, both at once would stall the window twice as long), so a
burst of updates costs one render of each view that changed, and none if nothing did.
"""

from __future__ import annotations

import numpy as np
import pyvista as pv
from PyQt5 import QtCore, QtWidgets
from pyvistaqt import QtInteractor
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from vtkmodules.vtkRenderingCore import vtkCellPicker

from ..engine.mesh import Mesh
from .camera import CAMERAS, fitted_camera

LINE_WIDTH = 1.5
KEPT_POINT_SIZE = 2.5
CLICK_SLOP = 4  # pixels the mouse may move between press and release for a click (not a rotation)
BACKGROUND = "white"


def display_points(vertices: np.ndarray) -> np.ndarray:
    """The mesh centred on its bounding box and scaled to unit radius, so that one camera fits both."""
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    centred = vertices - centre
    radius = float(np.linalg.norm(centred, axis=1).max()) or 1.0
    return centred / radius


def _surface(mesh: Mesh) -> pv.PolyData:
    cells = np.column_stack([np.full(mesh.n_faces, 3, dtype=np.int64), mesh.faces]).ravel()
    surface = pv.PolyData(display_points(mesh.vertices), cells)
    surface.point_data["rgb"] = np.zeros((mesh.n_vertices, 3), dtype=np.uint8)
    # Normals given once: pyvista's smooth_shading would recompute them at every colour change.
    surface.point_data.active_normals = mesh.vertex_normals
    return surface


def closed_and_outward(mesh: Mesh) -> bool:
    """True if every edge joins two faces that run along it in opposite directions and every
    connected part encloses a positive volume: then no back face can be seen from outside."""
    faces = mesh.faces.astype(np.int64)
    following = faces[:, [1, 2, 0]]
    edges = np.sort((faces * mesh.n_vertices + following).ravel())
    reversed_edges = np.sort((following * mesh.n_vertices + faces).ravel())
    if not np.array_equal(edges, reversed_edges) or (np.diff(edges) == 0).any():
        return False
    graph = coo_matrix((np.ones(faces.size), (faces.ravel(), following.ravel())),
                       shape=(mesh.n_vertices, mesh.n_vertices))
    _, part = connected_components(graph, directed=False)
    corners = mesh.vertices[faces]
    face_part = part[faces[:, 0]]
    signed_volumes = np.einsum("ij,ij->i", corners[:, 0], np.cross(corners[:, 1], corners[:, 2]))
    volumes = np.bincount(face_part, weights=signed_volumes)
    return bool((volumes[np.unique(face_part)] > 0).all())


def _cloud(points: np.ndarray, colors: np.ndarray) -> pv.PolyData:
    """Points with a colour each (at least one: VTK arrays cannot be empty; an empty set is hidden instead)."""
    cloud = pv.PolyData(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    cloud.point_data["rgb"] = np.asarray(colors, dtype=np.uint8).reshape(-1, 3)
    return cloud


class _Points:
    """A set of coloured points, replaced wholesale when it changes."""

    def __init__(self, plotter: QtInteractor, size: float, spheres: bool):
        self.cloud = _cloud(np.zeros((1, 3)), np.zeros((1, 3)))
        self.actor = plotter.add_mesh(self.cloud, scalars="rgb", rgb=True, render_points_as_spheres=spheres,
                                      point_size=size, show_scalar_bar=False, reset_camera=False, pickable=False)
        self.actor.SetVisibility(False)

    def replace(self, points: np.ndarray, colors: np.ndarray) -> bool:
        """Show these points; False if they are the ones shown already."""
        visible, was_visible = len(points) > 0, bool(self.actor.GetVisibility())
        if visible == was_visible and (not visible or (np.array_equal(self.cloud.points, points) and
                                                       np.array_equal(self.cloud.point_data["rgb"], colors))):
            return False
        if len(points):
            self.cloud.shallow_copy(_cloud(points, colors))
        self.actor.SetVisibility(len(points) > 0)
        return True


class _Side:
    """What one view shows: a surface, landmark points (kept, changed) and the picked markers."""

    def __init__(self, plotter: QtInteractor, column: int, mesh: Mesh, point_size: float):
        plotter.subplot(0, column)
        self.renderer = plotter.renderers[column]
        self.surface = _surface(mesh)
        self.surface_actor = plotter.add_mesh(self.surface, scalars="rgb", rgb=True, smooth_shading=False,
                                              show_scalar_bar=False, reset_camera=False)
        self.surface_actor.prop.interpolation = "gouraud"
        # Back faces of a closed surface are hidden behind its front: not drawing them takes a
        # third off a software render. An open or inconsistently wound mesh shows them.
        self.surface_actor.prop.backface_culling = closed_and_outward(mesh)
        # Kept landmarks are most vertices late in a run: small dots, which leave the surface readable.
        # Flat points: shaded spheres cost ~70 ms more per frame for 12.5k points in software rendering.
        self.kept = _Points(plotter, KEPT_POINT_SIZE, spheres=False)
        self.changed = _Points(plotter, point_size, spheres=False)
        self.markers = _Points(plotter, 16.0, spheres=True)

    @property
    def points(self) -> np.ndarray:
        return self.surface.points

    def set_colors(self, colors: np.ndarray) -> bool:
        """Colour the surface; False if it has these colours already."""
        drawn = self.surface.point_data["rgb"]
        if np.array_equal(drawn, colors):
            return False
        drawn[:] = colors
        return True


class _MatchLines:
    """Straight lines across the two views from source vertices to their matches, on an overlay
    over the whole render window; their ends are projected again at each render, so that they
    follow the cameras. A vertex facing away from its view's camera gets no line (it is hidden)."""

    def __init__(self, render_window, source: "_Side", target: "_Side"):
        from vtkmodules.vtkRenderingCore import vtkActor2D, vtkPolyDataMapper2D, vtkRenderer

        self.source, self.target = source, target
        self.pairs = np.empty((0, 2), dtype=np.int64)
        self.colors = np.empty((0, 3), dtype=np.uint8)
        self.lines = pv.PolyData()
        self.overlay = vtkRenderer()
        self.overlay.SetLayer(1)
        self.overlay.SetInteractive(False)
        self.overlay.SetViewport(0, 0, 1, 1)
        mapper = vtkPolyDataMapper2D()
        mapper.SetInputData(self.lines)
        mapper.SetColorModeToDirectScalars()
        mapper.SetScalarModeToUseCellData()
        self.actor = vtkActor2D()
        self.actor.SetMapper(mapper)
        self.actor.GetProperty().SetLineWidth(LINE_WIDTH)
        self.overlay.AddActor(self.actor)
        render_window.SetNumberOfLayers(2)
        render_window.AddRenderer(self.overlay)
        self.window = render_window
        self._observer = render_window.AddObserver("StartEvent", lambda *_: self._project())

    def set(self, pairs: np.ndarray, colors: np.ndarray) -> bool:
        """Lines for these (source, target) vertex pairs, one colour each; False if they are drawn already."""
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        if np.array_equal(pairs, self.pairs) and np.array_equal(colors, self.colors):
            return False
        self.pairs, self.colors = pairs, np.asarray(colors, dtype=np.uint8).reshape(-1, 3)
        return True

    @property
    def shown(self) -> bool:
        return len(self.pairs) > 0

    def _project(self) -> None:
        if not self.shown:
            self.actor.SetVisibility(False)
            return
        ends, keep = [], np.ones(len(self.pairs), dtype=bool)
        for side, vertices in ((self.source, self.pairs[:, 0]), (self.target, self.pairs[:, 1])):
            points = side.points[vertices]
            camera = np.asarray(side.renderer.camera.position)
            normals = np.asarray(side.surface.point_data.active_normals)[vertices]
            keep &= np.einsum("ij,ij->i", normals, camera - points) > 0
            ends.append(np.array([_to_display(side.renderer, point) for point in points]).reshape(-1, 2))
        kept = np.flatnonzero(keep)
        points = np.zeros((2 * len(kept), 3))
        if len(kept):
            points[0::2, :2], points[1::2, :2] = ends[0][kept], ends[1][kept]
        cells = np.column_stack([np.full(len(kept), 2), np.arange(0, 2 * len(kept), 2),
                                 np.arange(1, 2 * len(kept), 2)]).ravel()
        lines = pv.PolyData(points, lines=cells) if len(kept) else pv.PolyData()
        if len(kept):
            lines.cell_data["rgb"] = self.colors[kept]
        self.lines.shallow_copy(lines)
        self.actor.SetVisibility(bool(len(kept)))

    def remove(self) -> None:
        self.window.RemoveObserver(self._observer)
        self.window.RemoveRenderer(self.overlay)


def _to_display(renderer, point) -> tuple[float, float]:
    renderer.SetWorldPoint(*point, 1.0)
    renderer.WorldToDisplay()
    x, y, _ = renderer.GetDisplayPoint()
    return x, y


class _FigureSide:
    """A view of a figure, with what _MatchLines needs of a _Side."""

    def __init__(self, renderer, surface: pv.PolyData):
        self.renderer, self.surface, self.points = renderer, surface, surface.points


class _Interactor(QtInteractor):
    """A QtInteractor whose paints show VTK's last frame unless the widget was resized or its GL
    context made anew.

    pyvistaqt (>= 0.14.1) renders the whole scene again at every paint Qt asks for, except the one
    that follows a render, because pyvista may change a scene without rendering it. Qt asks for
    more: one or two per state of a run at 50k vertices (a render of both views each, 40-60 ms in
    software GL, the window's longest stalls). Here every change is rendered (PairView.request_render,
    the interactor's own renders on mouse moves), so VTK's frame is up to date."""

    def __init__(self, *args, **kwargs):
        self._frame_current = False
        super().__init__(*args, **kwargs)
        self.ren_win.AddObserver("EndEvent", self._frame_rendered)

    def _frame_rendered(self, *_) -> None:
        self._frame_current = True

    def initializeGL(self) -> None:
        self._frame_current = False
        super().initializeGL()

    def resizeGL(self, width: int, height: int) -> None:
        self._frame_current = False
        super().resizeGL(width, height)

    def paintGL(self) -> None:
        if self._frame_current:
            self._frame_fresh = True  # pyvistaqt's flag: blit the frame without rendering it
        super().paintGL()


class PairView(QtWidgets.QWidget):
    """Source (left) and target (right) side by side, cameras linked unless unlinked."""

    source_vertex_clicked = QtCore.pyqtSignal(int)

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        # One headlight per view, not pyvista's kit of five lights: the colours read the same from
        # every side, and software GL shades each pixel once per light (a fifth off a 50k render).
        self.plotter = _Interactor(self, shape=(1, 2), border=False, auto_update=False, multi_samples=0,
                                   lighting="none")
        for renderer in self.plotter.renderers:
            renderer.add_light(pv.Light(light_type="headlight"))
        self.plotter.set_background(BACKGROUND)
        self.plotter.theme.allow_empty_mesh = True
        # The window takes dropped files itself (pyvistaqt would add them as new actors).
        self.plotter.setAcceptDrops(False)
        self.plotter.iren.clear_key_event_callbacks()  # pyvista's 'q' would close the render window
        self.plotter.iren.add_observer("LeftButtonPressEvent", self._on_press)
        self.plotter.iren.add_observer("LeftButtonReleaseEvent", self._on_release)
        for event in ("RightButtonPressEvent", "MiddleButtonPressEvent", "MouseWheelForwardEvent",
                      "MouseWheelBackwardEvent"):
            self.plotter.iren.add_observer(event, self._on_camera_moved)
        # Until the user moves the camera, a resized view is fitted again (the layout settles after loading).
        self._camera_fitted = False
        self.plotter.installEventFilter(self)
        self._press_position: tuple[int, int] | None = None
        self._picker = vtkCellPicker()
        self._picker.SetTolerance(0.0005)
        self.source: _Side | None = None
        self.target: _Side | None = None
        self.match_lines: _MatchLines | None = None
        self.view: str | dict | None = None  # None: along the shapes' thinnest axis; a CAMERAS name; a saved camera
        self.stale: list[_Side] = []  # views whose content changed since they were last rendered
        self._render_timer = QtCore.QTimer(self, singleShot=True, interval=0)
        self._render_timer.timeout.connect(self._render_next)
        self._linked = True
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.plotter)

    # ------------------------------------------------------------------ scene
    def set_pair(self, source: Mesh, target: Mesh) -> None:
        self.plotter.clear_actors()
        self.stale = []
        point_size = 4.5 if max(source.n_vertices, target.n_vertices) < 20000 else 3.5
        self.source = _Side(self.plotter, 0, source, point_size)
        self.target = _Side(self.plotter, 1, target, point_size)
        if self.match_lines is not None:
            self.match_lines.remove()
        self.match_lines = _MatchLines(self.plotter.ren_win, self.source, self.target)
        self._picker.InitializePickList()
        self._picker.AddPickList(self.source.surface_actor)
        self._picker.PickFromListOn()
        self.set_linked(self._linked)
        self.reset_cameras()

    def reset_cameras(self) -> None:
        """Fit both shapes in their views, seen from the chosen side (`view`), else along their
        thinnest axis; a saved camera is put back as it was."""
        camera = self.source.renderer.camera
        width, height = self.source.renderer.GetSize()
        aspect = width / height if width > 0 and height > 0 else 1.0
        self._place(camera, aspect)
        self._camera_fitted = not isinstance(self.view, dict)
        self.set_linked(self._linked)
        if not self._linked:
            self._place(self.target.renderer.camera, aspect)
        for renderer in self.plotter.renderers:
            renderer.ResetCameraClippingRange()
        self.request_render(self.source, self.target)

    def _place(self, camera, aspect: float) -> None:
        if isinstance(self.view, dict):
            camera.position, camera.focal_point = self.view["position"], self.view["focal_point"]
            camera.up, camera.view_angle = self.view["up"], self.view["view_angle"]
            return
        extents = np.maximum(np.ptp(self.source.points, axis=0), np.ptp(self.target.points, axis=0))
        if self.view is None:
            along = int(np.argmin(extents))
            up = min((axis for axis in range(3) if axis != along), key=lambda axis: extents[axis])
            direction, up = np.eye(3)[along], np.eye(3)[up]
        else:
            direction, up = CAMERAS[self.view]
        camera.position, camera.focal_point, camera.up = fitted_camera(extents, direction, up, aspect,
                                                                       camera.view_angle)

    def set_view(self, view: str | dict | None) -> None:
        """See the shapes from a side (a CAMERAS name), through a saved camera (camera_from_file), or
        along their thinnest axis (None): both views, now and at every Reset view."""
        self.view = view
        if self.source is not None:
            self.reset_cameras()

    def camera_state(self) -> dict:
        """The source view's camera, as File > Save camera writes it and --camera FILE.json reads it."""
        camera = self.source.renderer.camera
        return {"position": list(camera.position), "focal_point": list(camera.focal_point), "up": list(camera.up),
                "view_angle": camera.view_angle}

    def set_linked(self, linked: bool) -> None:
        self._linked = linked
        source_renderer, target_renderer = self.plotter.renderers
        if linked:
            target_renderer.camera = source_renderer.camera
        else:
            target_renderer.camera = source_renderer.camera.copy()
        if self.source is not None:
            self.request_render(self.target)

    def set_colors(self, source_colors: np.ndarray, target_colors: np.ndarray) -> None:
        for side, side_colors in ((self.source, source_colors), (self.target, target_colors)):
            if side.set_colors(side_colors):
                self.request_render(side)

    def set_landmark_points(self, source_kept: np.ndarray, target_kept: np.ndarray,
                            source_changed: np.ndarray, target_changed: np.ndarray,
                            changed_colors: np.ndarray, kept_color: np.ndarray) -> None:
        """Landmarks as points: indices into the source / target vertices, the changed ones with a colour each."""
        for side, kept, changed in ((self.source, source_kept, source_changed),
                                    (self.target, target_kept, target_changed)):
            kept_changed = side.kept.replace(side.points[kept], np.broadcast_to(kept_color, (len(kept), 3)))
            if side.changed.replace(side.points[changed], changed_colors) or kept_changed:
                self.request_render(side)

    def set_markers(self, source_vertices: list[int], source_colors: list,
                    target_vertices: list[int], target_colors: list) -> None:
        for side, vertices, colors in ((self.source, source_vertices, source_colors),
                                       (self.target, target_vertices, target_colors)):
            if side.markers.replace(side.points[np.asarray(vertices, dtype=np.int64)],
                                    np.asarray(colors, dtype=np.uint8).reshape(-1, 3)):
                self.request_render(side)

    def set_match_lines(self, pairs: np.ndarray, colors: np.ndarray) -> None:
        """Lines from source vertices to target vertices (an (m, 2) array of pairs), one colour each."""
        if self.match_lines.set(pairs, colors):
            self.request_render(self.source, self.target)

    def set_anti_aliasing(self, on: bool) -> None:
        if on:
            self.plotter.enable_anti_aliasing("fxaa")
        else:
            self.plotter.disable_anti_aliasing()
        if self.source is not None:
            self.request_render(self.source, self.target)

    def request_render(self, *sides: _Side) -> None:
        """Mark these views stale; they are rendered once the event loop runs again."""
        self.stale += [side for side in sides if side not in self.stale]
        if self.stale and not self._render_timer.isActive():
            self._render_timer.start()

    def _render_next(self) -> None:
        """Render the first stale view, and leave the others to the next turns of the event loop."""
        if self.stale:
            self._render(self.stale[:1])
        if self.stale:
            self._render_timer.start()

    def render_now(self) -> None:
        """Render the stale views synchronously, in one frame (before grabbing the window, which
        would show the last frame)."""
        self._render_timer.stop()
        if self.stale:
            self._render(self.stale)

    def _render(self, sides: list[_Side]) -> None:
        if self.match_lines.shown:
            sides = [self.source, self.target]  # the lines cross both views
        # A renderer left out keeps its pixels of the last frame (VTK draws into a framebuffer of its own).
        for side in (self.source, self.target):
            side.renderer.SetDraw(side in sides)
        try:
            self.plotter._render_now()
        finally:
            for side in (self.source, self.target):
                side.renderer.SetDraw(True)
        self.stale = [side for side in self.stale if side not in sides]

    # ------------------------------------------------------------------ picking
    def _event_position(self) -> tuple[int, int]:
        return tuple(self.plotter.iren.interactor.GetEventPosition())

    def eventFilter(self, watched, event) -> bool:
        if watched is self.plotter and event.type() == QtCore.QEvent.Resize and self._camera_fitted:
            QtCore.QTimer.singleShot(0, self._refit)
        return False

    def _refit(self) -> None:
        if self._camera_fitted and self.source is not None:
            self.reset_cameras()

    def _on_camera_moved(self, *_):
        self._camera_fitted = False

    def _on_press(self, *_):
        self._press_position = self._event_position()
        self._camera_fitted = False

    def _on_release(self, *_):
        if self._press_position is None or self.source is None:
            return
        x, y = self._event_position()
        x0, y0 = self._press_position
        self._press_position = None
        if abs(x - x0) > CLICK_SLOP or abs(y - y0) > CLICK_SLOP:
            return  # a rotation, not a click
        vertex = self.pick_source_vertex(x, y)
        if vertex is not None:
            self.source_vertex_clicked.emit(vertex)

    def pick_source_vertex(self, x: int, y: int) -> int | None:
        """The source vertex nearest to where the ray through display pixel (x, y) meets the source surface."""
        if not self._picker.Pick(x, y, 0, self.source.renderer) or self._picker.GetCellId() < 0:
            return None
        cell = self.source.surface.get_cell(self._picker.GetCellId())
        corners = np.asarray(cell.point_ids)
        position = np.asarray(self._picker.GetPickPosition())
        distances = np.linalg.norm(self.source.points[corners] - position, axis=1)
        return int(corners[np.argmin(distances)])

    def display_position_of_source_vertex(self, vertex: int) -> tuple[int, int]:
        """Display pixel of a source vertex (used by tests to click it)."""
        x, y = _to_display(self.source.renderer, self.source.points[vertex])
        return int(round(x)), int(round(y))

    # ------------------------------------------------------------------ figures
    def figure(self, size: tuple[int, int], transparent: bool) -> np.ndarray:
        """The two views alone as an (height, width, 4) RGBA image of `size` (width, height), drawn
        off screen as they are now (colours, points, markers, lines), the cameras fitted again to the
        figure's shape unless they were moved by hand or loaded from a file."""
        plotter = pv.Plotter(off_screen=True, shape=(1, 2), border=False, window_size=list(size), lighting="none")
        try:
            scale = size[1] / max(1, self.plotter.height())  # points keep their size relative to the view
            sides = []
            for column, side in enumerate((self.source, self.target)):
                plotter.subplot(0, column)
                plotter.renderer.add_light(pv.Light(light_type="headlight"))
                actor = plotter.add_mesh(side.surface.copy(), scalars="rgb", rgb=True, show_scalar_bar=False,
                                         reset_camera=False)
                actor.prop.interpolation = "gouraud"
                actor.GetProperty().SetBackfaceCulling(side.surface_actor.GetProperty().GetBackfaceCulling())
                for points, spheres in ((side.kept, False), (side.changed, False), (side.markers, True)):
                    if points.actor.GetVisibility():
                        plotter.add_mesh(points.cloud.copy(), scalars="rgb", rgb=True, show_scalar_bar=False,
                                         render_points_as_spheres=spheres, reset_camera=False,
                                         point_size=points.actor.prop.point_size * scale)
                camera = plotter.renderer.camera
                shown = side.renderer.camera
                camera.position, camera.focal_point = shown.position, shown.focal_point
                camera.up, camera.view_angle = shown.up, shown.view_angle
                sides.append(_FigureSide(plotter.renderer, side.surface))
            if self._camera_fitted:
                extents = np.maximum(np.ptp(self.source.points, axis=0), np.ptp(self.target.points, axis=0))
                for figure_side in sides:
                    camera = figure_side.renderer.camera
                    direction = np.subtract(camera.position, camera.focal_point)
                    camera.position, camera.focal_point, camera.up = fitted_camera(
                        extents, direction, camera.up, size[0] / 2 / size[1], camera.view_angle)
            for figure_side in sides:
                figure_side.renderer.ResetCameraClippingRange()
            if self.match_lines.shown:
                lines = _MatchLines(plotter.ren_win, *sides)
                lines.set(self.match_lines.pairs, self.match_lines.colors)
                lines.actor.GetProperty().SetLineWidth(LINE_WIDTH * scale)
            plotter.set_background(BACKGROUND)
            plotter.enable_anti_aliasing("ssaa")
            image = plotter.screenshot(transparent_background=transparent, return_img=True)
            if image.shape[2] == 3:  # opaque: VTK reads RGB
                image = np.dstack([image, np.full(image.shape[:2], 255, dtype=np.uint8)])
            return image
        finally:
            plotter.close()

    def close(self) -> None:
        self._render_timer.stop()
        self.plotter.close()
