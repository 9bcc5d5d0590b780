"""gem-batch: match every pair of PAIRS.csv on Dask (a local cluster by default), resumably.

Exit status: 0 when every pair is done (or was already), 1 when some pair failed (each failure
is one line in DIR/summary.csv and on stderr), 2 with one line `error: ...` on bad input or
usage, 130 when interrupted (every finished map and its summary row are kept).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .. import __version__
from ..batch import read_pairs, run_batch
from ..batch.cluster import silence_exit
from ..batch.pairs import MAP_FORMATS
from ..arguments import (ErrorRaisingParser, add_geodesics_argument, add_map_reading_arguments,
                         add_parameter_arguments, check_output_path, geodesics_choice, map_reading, output_folder,
                         parameters_from_arguments)
from .common import run_command
from .plot import PLOT_EXTENSIONS, batch_curve_plot, require_matplotlib


def build_parser() -> argparse.ArgumentParser:
    parser = ErrorRaisingParser(prog="gem-batch", description="Match every pair of a CSV with 2D-GEM on a Dask "
                                "cluster. Writes DIR/<source stem>__<target stem>.txt per pair and DIR/summary.csv; "
                                "run it again to skip the pairs already done with the same meshes and parameters.")
    parser.add_argument("pairs", help="CSV with a header source,target[,gt][,gt_refs][,gt_vts]; paths relative to its "
                                      "folder; gt: 'identity' or a correspondence file; gt_refs: TOPKIDS reference "
                                      "files; gt_vts: two .vts files (remeshed FAUST / TOSCA)")
    parser.add_argument("--out-dir", required=True, help="folder of the maps and summary.csv (created if needed)")
    parser.add_argument("--format", choices=[suffix[1:] for suffix in MAP_FORMATS], default="txt",
                        help="the maps' format (default txt, with the provenance header; see README, "
                             "Correspondence files)")
    parser.add_argument("--plot", metavar="FILE", help="the accuracy curves of the pairs with ground truth and "
                        f"their mean ({', '.join(PLOT_EXTENSIONS)}; needs matplotlib)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="a running Dask scheduler, e.g. tcp://host:8786 (see README, Batch)")
    add_parameter_arguments(parser)
    add_map_reading_arguments(parser, "the CSV's gt files")
    add_geodesics_argument(parser)
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    parser.add_argument("--version", action="version", version=f"gem-batch {__version__}")
    return parser


def main(argv: list[str] | None = None) -> int:
    status = run_command(build_parser, _run, argv)
    if status == 130 and argv is None:  # a program's exit (tests call main with their arguments)
        silence_exit()  # the one line is out: nothing after it
    return status


def _run(args: argparse.Namespace) -> int:
    params = parameters_from_arguments(args)
    geodesics = geodesics_choice(args)
    pairs = read_pairs(args.pairs, map_reading(args), f".{args.format}")
    inputs = [args.pairs, args.params, *(path for pair in pairs for path in pair.input_files)]
    if args.plot:
        check_output_path(Path(args.plot), PLOT_EXTENSIONS, inputs)
        require_matplotlib()
    out = output_folder(Path(args.out_dir))
    say = None if args.quiet else (lambda text: print(text, file=sys.stderr, flush=True))
    rows = run_batch(pairs, params, out, workers=args.workers, scheduler=args.scheduler, say=say,
                     inputs=[args.pairs, args.params], geodesics=geodesics)
    count = {status: sum(row["status"] == status for row in rows) for status in ("done", "skipped", "failed")}
    failed = count["failed"]
    if say:
        say(f"wrote {out / 'summary.csv'}: {count['done']} done, {count['skipped']} skipped (done before), "
            f"{failed} failed")
    if args.plot:
        _plot(Path(args.plot), rows, Path(args.pairs).name, say or (lambda text: None))
    return 1 if failed else 0


def _plot(path: Path, rows: list[dict], label: str, say) -> None:
    """--plot: the curves of the finished pairs with ground truth (a pair done by a batch before curves
    were recorded has none: it is left out, and the line says so)."""
    measured = [row for row in rows if row["status"] != "failed" and row.get("curve")]
    unmeasured = sum(row["status"] != "failed" and not row.get("curve") for row in rows)
    if not measured:
        say(f"no {path}: no finished pair has ground truth")
        return
    batch_curve_plot(path, measured, label)
    say(f"wrote {path}: the curves of {len(measured)} pairs"
        + (f" ({unmeasured} finished pairs without ground truth or curve left out)" if unmeasured else ""))


if __name__ == "__main__":
    sys.exit(main())
