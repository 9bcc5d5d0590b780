"""PAIRS.csv: the pairs of a batch, their output names and the hashes that decide a resume.

Header `source,target` and optionally `gt` (`identity` or a correspondence file),
`gt_refs` (SHREC'16 TOPKIDS reference files, `SRC_REF [TGT_REF]` separated by a space) and
`gt_vts` (remeshed FAUST / TOSCA ground truth, `SRC.vts TGT.vts` separated by a space);
relative paths are taken from the CSV's folder (and sent to the workers as absolute paths).
A row whose mesh is missing is not refused here: that pair fails alone when the batch runs.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

from ..engine.atomic import input_problem
from ..engine.correspondence import MapReading
from ..engine.errors import GemError
from ..engine.params import GemParameters

MAP_FORMATS = (".txt", ".csv", ".npy", ".mat")  # the maps' format (gem-batch --format); .txt keeps the provenance header


class BatchError(GemError):
    """A pairs file or output folder that cannot be used."""


@dataclass(frozen=True)
class BatchPair:
    """One row of PAIRS.csv with its paths resolved. `row` is its line in the file (header: 1)."""

    source: Path
    target: Path
    gt: str | None = None  # "identity" or a resolved path
    gt_refs: tuple[Path, ...] = ()
    row: int = 0
    gt_vts: tuple[Path, ...] = ()
    gt_reading: MapReading = MapReading()  # how the gt file is read (gem-batch --index-base, --map-var)
    map_format: str = MAP_FORMATS[0]

    @property
    def name(self) -> str:
        """The map's file name: `<source stem>__<target stem>.txt` (or the pair's other `map_format`)."""
        return f"{self.source.stem}__{self.target.stem}{self.map_format}"

    @property
    def ground_truth_files(self) -> tuple[Path, ...]:
        return ((Path(self.gt),) if self.gt and self.gt != "identity" else ()) + self.gt_refs + self.gt_vts

    @property
    def input_files(self) -> tuple[Path, ...]:
        """The files the pair reads: its meshes and its ground truth's."""
        return self.source, self.target, *self.ground_truth_files


def read_pairs(path: str | os.PathLike, gt_reading: MapReading = MapReading(),
               map_format: str = MAP_FORMATS[0]) -> list[BatchPair]:
    """The pairs of a PAIRS.csv, their gt files to be read as `gt_reading` says, their maps to be
    written as `map_format` (MAP_FORMATS); BatchError names the file, the line and the problem."""
    if map_format not in MAP_FORMATS:
        raise BatchError(f"maps are written as {', '.join(MAP_FORMATS)}, not {map_format!r}")
    path = Path(path)
    problem = input_problem(path)  # a FIFO or a device would be waited on or read for ever
    if problem is not None:
        raise BatchError(f"{path}: {problem}")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as error:
        raise BatchError(f"{path}: cannot be read ({getattr(error, 'strerror', None) or error})") from error
    reader = csv.DictReader(text.splitlines())
    columns = [name.strip() for name in reader.fieldnames or []]
    if "source" not in columns or "target" not in columns:
        raise BatchError(f"{path}: the first line must be a header with columns source,target[,gt][,gt_refs][,gt_vts]; "
                         f"got {','.join(columns) or 'nothing'}")
    unknown = sorted(set(columns) - {"source", "target", "gt", "gt_refs", "gt_vts"})
    if unknown:
        raise BatchError(f"{path}: unknown column(s) {', '.join(unknown)} (expected source,target,gt,gt_refs,gt_vts)")
    folder = path.absolute().parent  # absolute: the workers of a cluster do not share the client's folder
    pairs, names = [], {}
    for line, raw in enumerate(reader, start=2):
        if None in raw:  # csv.DictReader's key for fields beyond the header's
            raise BatchError(f"{path}: line {line} has more fields than the header ({', '.join(columns)})")
        row = {key.strip(): (value or "").strip() for key, value in raw.items()}
        if not any(row.values()):
            continue
        if not row.get("source") or not row.get("target"):
            raise BatchError(f"{path}: line {line}: needs both a source and a target")
        if any("\0" in value for value in row.values()):
            raise BatchError(f"{path}: line {line}: a path holds a NUL byte")
        gt = row.get("gt") or None
        refs = tuple(folder / part for part in (row.get("gt_refs") or "").split())
        vts = tuple(folder / part for part in (row.get("gt_vts") or "").split())
        given = [name for name, value in (("gt", gt), ("gt_refs", refs), ("gt_vts", vts)) if value]
        if len(given) > 1:
            raise BatchError(f"{path}: line {line}: give one of {', '.join(given)}, not several")
        if len(refs) > 2:
            raise BatchError(f"{path}: line {line}: gt_refs takes one or two reference files")
        if vts and len(vts) != 2:
            raise BatchError(f"{path}: line {line}: gt_vts takes two .vts files (source, target)")
        pair = BatchPair(folder / row["source"], folder / row["target"],
                         gt if gt in (None, "identity") else str(folder / gt), refs, line, vts, gt_reading, map_format)
        if pair.name in names:
            raise BatchError(f"{path}: lines {names[pair.name]} and {line} would both write {pair.name}")
        names[pair.name] = line
        pairs.append(pair)
    if not pairs:
        raise BatchError(f"{path}: no pairs (only a header)")
    return pairs


def file_hash(path: Path) -> str | None:
    """SHA-256 of the file's bytes, None when it cannot be read (the pair then fails when run,
    saying why): a FIFO or a device is never opened."""
    if input_problem(path) is not None:
        return None
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as stream:
            for block in iter(lambda: stream.read(1 << 20), b""):
                digest.update(block)
    except OSError:
        return None
    return digest.hexdigest()


def parameters_hash(params: GemParameters) -> str:
    return hashlib.sha256(json.dumps(params.to_dict(), sort_keys=True).encode()).hexdigest()


def inputs_key(pair: BatchPair, hashes: dict[Path, str | None], params_hash: str,
               geodesics: str = "graph") -> str | None:
    """What a finished map and its row depend on: both meshes' and the ground truth's bytes (and how
    it is read), the parameters and the geodesics of its errors. None when a file cannot be read
    (such a pair is never taken as done)."""
    parts = [hashes[pair.source], hashes[pair.target], *(hashes[path] for path in pair.ground_truth_files)]
    if any(part is None for part in parts):
        return None
    # The default reading adds nothing, so that the keys of earlier batches still hold; it reads
    # only a gt map file (.vts and TOPKIDS references have their own fixed base).
    gt_file = pair.gt not in (None, "identity")
    reading = [repr(pair.gt_reading)] if pair.gt_reading != MapReading() and gt_file else []
    measured = [geodesics] if geodesics != "graph" and (pair.gt or pair.ground_truth_files) else []
    return hashlib.sha256("|".join([*parts, pair.gt or "", params_hash, *reading, *measured]).encode()).hexdigest()
