"""gem-viewer: the desktop app. With no arguments it opens the bundled sample pair.

Exit status: 0 on success, 2 with one line `error: ...` on bad input or usage,
1 with one line for an internal failure.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import traceback
from dataclasses import dataclass
from pathlib import Path

from ..arguments import (ErrorRaisingParser, UsageError, add_map_reading_arguments, add_parameter_arguments,
                         check_output_path, map_reading, parameters_from_arguments)
from ..engine.atomic import check_distinct_outputs
from ..engine.correspondence import CORRESPONDENCE_EXTENSIONS
from ..engine.errors import GemError
from ..engine.memory import use_small_pages
from ..engine.params import DEFAULT_PRESET, GemParameters
from ..samples import sample_pair
from ..version import __version__
from .display import DISPLAYS
from .jobs import PairSpec
from .camera import CAMERAS, camera_from_file
from .display import MAX_MATCH_LINES
from .script import FIGURE_SIZE, ScriptOptions

SCREENSHOT_EXTENSIONS = (".png", ".jpg", ".jpeg")
WINDOW_SIZE = (1600, 960)
MAX_PIXELS = 8192  # a side of a window or figure (an OpenGL framebuffer's usual limit)


def build_parser() -> argparse.ArgumentParser:
    parser = ErrorRaisingParser(prog="gem-viewer", description="Desktop viewer for 2D-GEM shape correspondence: "
                     "opens SOURCE and TARGET (or the bundled sample pair), shows and compares maps "
                     "(--map, --compare), runs and replays the matching.")
    parser.add_argument("source", nargs="?", help="source mesh (.off, .ply, .obj, .stl)")
    parser.add_argument("target", nargs="?", help="target mesh")
    parser.add_argument("--gt", help="ground truth: 'identity' or a correspondence file (source -> target)")
    parser.add_argument("--gt-refs", nargs="+", metavar="REF",
                        help="SHREC'16 TOPKIDS reference files: SRC_REF [TGT_REF]")
    parser.add_argument("--gt-vts", nargs=2, metavar=("SRC_VTS", "TGT_VTS"),
                        help="remeshed FAUST / TOSCA ground truth: two .vts files, line i of each the same point")
    add_parameter_arguments(parser)
    parser.add_argument("--map", metavar="FILE", help="show this correspondence (source -> target; "
                        f"{', '.join(CORRESPONDENCE_EXTENSIONS)}); with --run, 2D-GEM starts from it")
    parser.add_argument("--compare", metavar="FILE", help="a second map, drawn beside the shown one")
    add_map_reading_arguments(parser, "--gt, --map, --compare; later: File > Map index base")
    parser.add_argument("--display", choices=sorted(DISPLAYS), help="what the surfaces show (default colour)")
    scripted = parser.add_argument_group("scripted runs (figures, tests)")
    scripted.add_argument("--run", action="store_true", help="start matching as soon as the pair is loaded")
    scripted.add_argument("--screenshot", metavar="PNG",
                          help="save the window once the map (--map or the run's) is shown, then quit")
    scripted.add_argument("--figure", metavar="PNG",
                          help="save the two views alone (no panel, plots or labels) once the map is shown, then quit")
    scripted.add_argument("--size", metavar="WxH", default=f"{FIGURE_SIZE[0]}x{FIGURE_SIZE[1]}",
                          help="the figure's size in pixels (default %(default)s: two square views)")
    scripted.add_argument("--background", choices=("white", "transparent"), default="white",
                          help="the figure's background (transparent: PNG only)")
    scripted.add_argument("--export", metavar="OUT",
                          help=f"write the shown map ({', '.join(CORRESPONDENCE_EXTENSIONS)}) as gem-match does, "
                               "then quit")
    scripted.add_argument("--exit-after-run", action="store_true",
                          help="quit when done; errors go to stderr (exit 2) instead of a message box")
    looks = parser.add_argument_group("views")
    looks.add_argument("--window-size", metavar="WxH", default=f"{WINDOW_SIZE[0]}x{WINDOW_SIZE[1]}",
                       help="the window's size in pixels (default %(default)s)")
    looks.add_argument("--camera", metavar="SIDE|FILE.json",
                       help=f"both views from {', '.join(CAMERAS)} (the meshes' axes, y up) or a camera saved by "
                            "File > Save camera (default: along the shapes' thinnest axis)")
    looks.add_argument("--lines", type=int, default=0, metavar="N",
                       help="lines from N source vertices spread over the mesh to their matches (default 0: none)")
    parser.add_argument("--engine", choices=("process", "thread"), default="process",
                        help="where the engine runs: a child process (default; keeps the window responsive) or "
                             "the worker thread")
    parser.add_argument("--version", action="version", version=f"gem-viewer {__version__}")
    return parser


def plan(args: argparse.Namespace) -> tuple[PairSpec, GemParameters, ScriptOptions | None]:
    """What to open, with which parameters, and what to do by itself; raises GemError on bad usage."""
    if bool(args.source) != bool(args.target):
        raise UsageError("give both SOURCE and TARGET meshes, or neither (the sample pair)")
    if args.source:
        source, target, truth = Path(args.source), Path(args.target), args.gt
        default_preset = DEFAULT_PRESET
    else:
        sample = sample_pair("creature")
        source, target = sample.source, sample.target
        truth = args.gt if (args.gt or args.gt_refs or args.gt_vts) else str(sample.ground_truth)
        default_preset = sample.preset
    spec = PairSpec(source, target, truth, tuple(args.gt_refs) if args.gt_refs else None,
                    vts=tuple(args.gt_vts) if args.gt_vts else None, map_reading=map_reading(args))
    params = parameters_from_arguments(args, default_preset)
    inputs = [spec.source, spec.target, *spec.truth_files, args.params, args.map, args.compare]
    if args.export:
        if not (args.run or args.map):
            raise UsageError("--export writes the map of a run: add --run (or --map)")
        check_output_path(Path(args.export), CORRESPONDENCE_EXTENSIONS, inputs)
    for image in (args.screenshot, args.figure):
        if image:
            check_output_path(Path(image), SCREENSHOT_EXTENSIONS, inputs)
    if args.background == "transparent" and args.figure and Path(args.figure).suffix.lower() != ".png":
        raise UsageError(f"{args.figure}: a transparent background needs a .png figure")
    check_distinct_outputs([args.export, args.screenshot, args.figure])
    if not 0 <= args.lines <= MAX_MATCH_LINES:
        raise UsageError(f"--lines must be 0 to {MAX_MATCH_LINES}, got {args.lines}")
    camera = args.camera
    if camera is not None and camera not in CAMERAS:
        camera = camera_from_file(camera) if camera.lower().endswith(".json") else None
        if camera is None:
            raise UsageError(f"--camera must be one of {', '.join(CAMERAS)} or a .json file, got {args.camera!r}")
    view = ViewOptions(pixel_size(args.window_size, "--window-size"), camera, args.lines)
    path = lambda text: Path(text) if text else None  # noqa: E731
    ends = args.screenshot or args.figure or args.export
    scripted = args.run or args.map or args.compare or args.display or ends or args.exit_after_run
    script = ScriptOptions(run=args.run, map=path(args.map), compare=path(args.compare), display=args.display,
                           screenshot=path(args.screenshot), figure=path(args.figure),
                           figure_size=pixel_size(args.size, "--size"),
                           transparent=args.background == "transparent", export=path(args.export),
                           exit_when_done=bool(args.exit_after_run or ends)) if scripted else None
    return spec, params, script, view


@dataclass(frozen=True)
class ViewOptions:
    window_size: tuple[int, int]
    camera: str | dict | None   # a views.CAMERAS name or a saved camera
    lines: int


def pixel_size(text: str, flag: str) -> tuple[int, int]:
    """'1600x800' -> (1600, 800); UsageError for anything else or a side outside 64..8192 pixels."""
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(part.strip().isdigit() for part in parts):
        raise UsageError(f"{flag} must be WIDTHxHEIGHT in pixels, e.g. 1600x800; got {text!r}")
    width, height = (int(part) for part in parts)
    if not (64 <= width <= MAX_PIXELS and 64 <= height <= MAX_PIXELS):
        raise UsageError(f"{flag}: each side must be 64 to {MAX_PIXELS} pixels, got {text}")
    return width, height


def display_problem() -> str | None:
    """Why Qt could not open a window here, or None. (Qt itself would abort the process.)"""
    platform = os.environ.get("QT_QPA_PLATFORM", "")
    if platform.startswith("offscreen"):
        return "QT_QPA_PLATFORM=offscreen cannot render the 3D views; unset it and run under a display (xvfb-run -a)"
    if sys.platform.startswith("linux") and not platform and not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "no display: run on a desktop, or under a virtual one: xvfb-run -a gem-viewer ..."
    if sys.platform.startswith("linux") and platform in ("", "xcb"):
        missing = missing_xcb_libraries()
        if missing:
            packages = sorted({XCB_PACKAGES.get(library, library) for library in missing})
            return (f"Qt's window needs system libraries that are missing ({', '.join(missing)}); on "
                    f"Debian/Ubuntu: sudo apt-get install {' '.join(packages)} (other systems: see README, "
                    "Installing the viewer)")
    return None


# Debian/Ubuntu packages of the libraries Qt's xcb platform plugin loads (those slim images lack).
XCB_PACKAGES = {
    "libxcb-icccm.so.4": "libxcb-icccm4", "libxcb-image.so.0": "libxcb-image0",
    "libxcb-keysyms.so.1": "libxcb-keysyms1", "libxcb-randr.so.0": "libxcb-randr0",
    "libxcb-render-util.so.0": "libxcb-render-util0", "libxcb-xinerama.so.0": "libxcb-xinerama0",
    "libxcb-xkb.so.1": "libxcb-xkb1", "libxkbcommon-x11.so.0": "libxkbcommon-x11-0",
    "libxkbcommon.so.0": "libxkbcommon0", "libxcb-shape.so.0": "libxcb-shape0",
    "libxcb-xfixes.so.0": "libxcb-xfixes0", "libxcb-render.so.0": "libxcb-render0", "libxcb-shm.so.0": "libxcb-shm0",
    "libxcb-sync.so.1": "libxcb-sync1", "libxcb-util.so.1": "libxcb-util1", "libxcb.so.1": "libxcb1",
    "libX11-xcb.so.1": "libx11-xcb1", "libX11.so.6": "libx11-6", "libfontconfig.so.1": "libfontconfig1",
    "libfreetype.so.6": "libfreetype6", "libdbus-1.so.3": "libdbus-1-3", "libGL.so.1": "libgl1",
    "libEGL.so.1": "libegl1", "libglib-2.0.so.0": "libglib2.0-0",
}


def missing_xcb_libraries() -> list[str]:
    """The shared libraries Qt's xcb platform plugin needs and this system lacks (Qt would print
    "could not load the Qt platform plugin xcb" and abort). Empty when all are there, or when
    it cannot tell (no ldd, a PyQt5 laid out otherwise): then Qt itself decides."""
    import importlib.util
    import subprocess

    spec = importlib.util.find_spec("PyQt5")
    if spec is None or not spec.submodule_search_locations:
        return []
    plugin = Path(next(iter(spec.submodule_search_locations))) / "Qt5" / "plugins" / "platforms" / "libqxcb.so"
    if not plugin.exists():
        return []
    try:
        listing = subprocess.run(["ldd", str(plugin)], capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return []
    return missing_from_ldd(listing)


def missing_from_ldd(listing: str) -> list[str]:
    """The `libname => not found` lines of ldd's output, each library once, in order."""
    missing = [line.split("=>")[0].strip() for line in listing.splitlines() if "=> not found" in line]
    return list(dict.fromkeys(missing))


def main(argv: list[str] | None = None) -> int:
    use_small_pages()  # the viewer's process, where the thread engine runs: see memory.use_small_pages
    try:
        args = build_parser().parse_args(argv)
        spec, params, script, view = plan(args)
    except GemError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    problem = display_problem()
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2

    from PyQt5 import QtCore, QtWidgets

    from .window import MainWindow

    app = QtWidgets.QApplication.instance()
    if app is None:
        signal.signal(signal.SIGINT, signal.SIG_DFL)  # Ctrl+C in the terminal quits, as for any command
        app = QtWidgets.QApplication(sys.argv[:1])
    app.setApplicationName("gem-viewer")
    window = MainWindow(script, engine=args.engine)
    previous_hook = sys.excepthook
    sys.excepthook = _uncaught_error_reporter(window)
    try:
        window.resize(*view.window_size)
        window.set_view(view.camera)
        window.line_count.setValue(view.lines)
        window.parameters.set_parameters(params)
        window.set_map_reading(spec.map_reading)  # for --map and --compare, and the dialogs after
        window.show()
        window.open_pair(spec)
        app.exec_()
        return window.exit_code
    finally:
        sys.excepthook = previous_hook
        # Delete the widgets while Qt is up: left to the interpreter's exit, the OpenGL
        # widget can be destroyed after its context and crash.
        window.deleteLater()
        app.sendPostedEvents(None, QtCore.QEvent.DeferredDelete)


def _uncaught_error_reporter(window):
    """An exception in a Qt slot would abort the process (PyQt's default): print it and tell the user."""
    def hook(kind, error, trace):
        traceback.print_exception(kind, error, trace)
        window.report_internal_error(error)

    return hook


if __name__ == "__main__":
    sys.exit(main())
