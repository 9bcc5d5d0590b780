"""What the commands (gem-match, gem-bench) and the viewer share on the command line: the
2D-GEM parameter flags, threshold lists, usage errors and output-path checks. It sits
outside cli/ and app/ so that the app does not import the CLI."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import Iterable

from .engine.atomic import check_output
from .engine.correspondence import MapReading
from .engine.errors import GemError, ParameterError
from .engine.evaluate import GEODESICS, require_exact_geodesics
from .engine.parameter_table import DEFAULT_PRESET, PARAMETERS, PRESETS, Boolean, Constraint, Interval, Options
from .engine.params import GemParameters, parameters_from_file


class UsageError(GemError):
    """A command line that cannot be run."""


class ErrorRaisingParser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse would print usage and exit itself
        raise UsageError(message)


def add_parameter_arguments(parser: argparse.ArgumentParser) -> None:
    """The 2D-GEM parameters, one flag per row of the parameter table (gem-match, gem-batch,
    gem-bench and gem-viewer)."""
    group = parser.add_argument_group("2D-GEM parameters (defaults: the preset's)")
    group.add_argument("--preset", choices=PRESETS,
                       help=f"{DEFAULT_PRESET} (the default: this project's method for near-isometric pairs, "
                            f"docs/rigid-landmarks.md), or the paper's {' and '.join(PRESETS[1:])} (section 5.5)")
    group.add_argument("--params", help="a parameters JSON file (as the app saves them); flags override it")
    for parameter in PARAMETERS:
        unit = f" ({parameter.unit})" if parameter.unit else ""
        group.add_argument(parameter.flag, help=parameter.help + unit, **_flag_options(parameter.constraint))


def _flag_options(constraint: Constraint) -> dict:
    if isinstance(constraint, Interval):
        return {"type": constraint.kind, "metavar": "N" if constraint.kind is int else "X"}
    if isinstance(constraint, Options):
        return {"choices": constraint.values}
    if isinstance(constraint, Boolean):
        return {"action": argparse.BooleanOptionalAction}
    return {"metavar": "A,B,...|off"}  # thresholds, parsed by parse_thresholds


def add_map_reading_arguments(parser: argparse.ArgumentParser, files: str) -> None:
    """How map files from other tools are read (`files`: the options they apply to), shared
    with gem-viewer and gem-batch."""
    group = parser.add_argument_group(f"reading map files ({files})")
    group.add_argument("--index-base", type=int, choices=(0, 1),
                       help="the files' first vertex index; default: what a .txt header says, else 0 for "
                            ".txt/.csv/.npy, 1 for .mat/.map (a gem-match --one-based .csv needs 1)")
    group.add_argument("--map-var", metavar="NAME",
                       help="the .mat variable holding the map (default: 'map', else the file's only numeric "
                            "vector or two-column matrix)")


def add_geodesics_argument(parser: argparse.ArgumentParser) -> None:
    """How the geodesic errors against ground truth are measured (gem-match, gem-bench, gem-batch)."""
    parser.add_argument("--geodesics", choices=GEODESICS, default="graph",
                        help="distances of the geodesic error: 'graph' (the default: Dijkstra on the edge graph "
                             "with segments unfolded across triangles, fast, slightly long) or 'exact' (the "
                             "polyhedral geodesics, for published numbers; slower; pip install 'gem-viewer[exact]')")


def geodesics_choice(args: argparse.Namespace) -> str:
    """--geodesics, checked before any work (exact needs pygeodesic)."""
    if args.geodesics == "exact":
        require_exact_geodesics()
    return args.geodesics


def map_reading(args: argparse.Namespace) -> MapReading:
    """How the map-reading flags say to read map files."""
    return MapReading(args.index_base, args.map_var)


def parameters_from_arguments(args: argparse.Namespace, default_preset: str = DEFAULT_PRESET) -> GemParameters:
    if args.params:
        params = parameters_from_file(args.params)
        if args.preset:
            raise UsageError("give either --preset or --params, not both")
    else:
        params = GemParameters.preset(args.preset or default_preset)
    overrides = {parameter.name: getattr(args, parameter.name) for parameter in PARAMETERS
                 if getattr(args, parameter.name) is not None}
    if "thresholds" in overrides:
        overrides["thresholds"] = parse_thresholds(overrides["thresholds"])
    return replace(params, **overrides)  # validated again by GemParameters.__post_init__


def parse_thresholds(text: str) -> tuple[float, ...] | None:
    if text.strip().lower() == "off":
        return None
    try:
        return tuple(float(part) for part in text.split(",") if part.strip())
    except ValueError as error:
        raise ParameterError(f"--thresholds must be numbers separated by commas, or 'off'; got {text!r}") from error


def check_output_path(path: Path, extensions: tuple[str, ...], inputs: Iterable[str | Path | None] = ()) -> None:
    """Refuse a bad output path before the run, not after it: its format, and what
    engine.atomic.check_output refuses (an unwritable place, or one of the run's `inputs`)."""
    if path.suffix.lower() not in extensions:
        raise UsageError(f"{path}: unsupported format '{path.suffix}' (expected {', '.join(extensions)})")
    check_output(path, inputs)


def output_folder(path: Path) -> Path:
    """Create an output folder (and its parents) unless it exists; refuse a file in its place."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{path}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise UsageError(f"{path}: cannot create the folder ({error.strerror})") from error
    return path
