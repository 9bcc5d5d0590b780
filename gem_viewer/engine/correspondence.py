"""Correspondence files: a map as `.txt`, `.csv`, `.npy` or `.mat`, written atomically.

In memory a map is a 1-D int64 array indexed by source vertex holding the target
vertex, -1 where a source vertex has none.

- `.txt`: `#` header lines (meshes, parameters, `# indexing: 0-based`), then one
  `source target` pair per line.
- `.csv`: header `source,target`, then one pair per line.
- `.npy`: the array itself (0-based, -1 for none).
- `.mat`: variable `map`, a column of 1-based target indices (0 for none), for Matlab.
`one_based` writes `.txt`/`.csv` indices from 1; a `.txt` file records it in its header,
a `.csv` file must be read with the same `one_based` it was written with.
"""

from __future__ import annotations

import io
import os
import warnings
from pathlib import Path
from typing import Mapping

import numpy as np

from .atomic import atomic_open, input_problem
from .errors import CorrespondenceFileError, OutputFileError

CORRESPONDENCE_EXTENSIONS = (".txt", ".csv", ".npy", ".mat")
MAX_INDEX = 2**31 - 1  # far beyond any mesh (see mesh.MAX_VERTICES); larger ones would overflow int64 sums


def _extension(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in CORRESPONDENCE_EXTENSIONS:
        raise CorrespondenceFileError(path, f"unsupported correspondence format '{path.suffix}' "
                                            f"(expected one of {', '.join(CORRESPONDENCE_EXTENSIONS)})")
    return suffix


def write_correspondence(path: str | os.PathLike, mapping: np.ndarray, *, one_based: bool = False,
                         header: Mapping[str, str] | None = None) -> None:
    """Write `mapping` (target per source vertex, -1 for none) atomically in the format of the extension."""
    path = Path(path)
    suffix = _extension(path)
    mapping = np.asarray(mapping)
    if mapping.ndim != 1 or not np.issubdtype(mapping.dtype, np.integer):
        raise CorrespondenceFileError(path, "a map must be a 1-D integer array indexed by source vertex")
    sources = np.flatnonzero(mapping >= 0)
    offset = 1 if one_based else 0
    pairs = np.column_stack([sources, mapping[sources]]) + offset
    try:
        if suffix == ".npy":
            with atomic_open(path, "wb") as stream:
                np.save(stream, mapping.astype(np.int64), allow_pickle=False)
        elif suffix == ".mat":
            from scipy.io import savemat

            buffer = io.BytesIO()
            savemat(buffer, {"map": (mapping.astype(np.float64) + 1)[:, None]}, do_compression=True)
            with atomic_open(path, "wb") as stream:
                stream.write(buffer.getvalue())
        else:
            lines = []
            if suffix == ".txt":
                lines.append("# gem_viewer correspondence: source target")
                lines.extend(f"# {key}: {' '.join(str(value).split())}" for key, value in (header or {}).items())
                lines.append(f"# indexing: {'1' if one_based else '0'}-based")
            else:  # the indexing, where it is not the default, as a comment the reader honours
                lines.extend([*(["# indexing: 1-based"] if one_based else []), "source,target"])
            separator = " " if suffix == ".txt" else ","
            body = io.StringIO()
            np.savetxt(body, pairs, fmt="%d", delimiter=separator)
            with atomic_open(path, "w", newline="\n") as stream:
                stream.write("\n".join(lines) + "\n")
                stream.write(body.getvalue())
    except OutputFileError as error:
        raise CorrespondenceFileError(path, error.problem) from error
    except OSError as error:
        raise CorrespondenceFileError(path, f"cannot write: {error.strerror or error}") from error


def read_correspondence(path: str | os.PathLike, *, n_source: int | None = None,
                        n_target: int | None = None, one_based: bool | None = None) -> np.ndarray:
    """Read a map written by `write_correspondence` (or any two-column index file).

    `one_based=None` takes the indexing from a `.txt` header and assumes 0-based
    otherwise. `n_source`/`n_target` check the indices and size the result.
    """
    path = Path(path)
    suffix = _extension(path)
    problem = input_problem(path)
    if problem is not None:
        raise CorrespondenceFileError(path, problem)
    try:
        if suffix == ".npy":
            mapping = _read_npy(path)
        elif suffix == ".mat":
            mapping = _read_mat(path)
        else:
            mapping = _pairs_to_mapping(path, *_read_pairs(path, suffix, one_based), n_source)
    except OSError as error:
        raise CorrespondenceFileError(path, f"cannot read: {error.strerror or error}") from error
    if n_source is not None and len(mapping) != n_source:
        if len(mapping) > n_source:
            raise CorrespondenceFileError(path, f"has {len(mapping)} source vertices, the source mesh has {n_source}")
        mapping = np.concatenate([mapping, np.full(n_source - len(mapping), -1, dtype=np.int64)])
    if n_target is not None and mapping.size and mapping.max() >= n_target:
        raise CorrespondenceFileError(path, f"refers to target vertex {int(mapping.max())}, "
                                            f"the target mesh has only 0..{n_target - 1}")
    return mapping


def _read_npy(path: Path) -> np.ndarray:
    try:
        with warnings.catch_warnings():  # a garbled header makes numpy's parser warn before failing
            warnings.simplefilter("ignore")
            mapping = np.load(path, allow_pickle=False)
    except Exception as error:
        raise CorrespondenceFileError(path, f"not a valid .npy array ({error})") from error
    if mapping.ndim != 1 or not np.issubdtype(mapping.dtype, np.integer):
        raise CorrespondenceFileError(path, f"must hold a 1-D integer array, holds {mapping.dtype} {mapping.shape}")
    if mapping.size and mapping.min() < -1:
        raise CorrespondenceFileError(path, f"holds target index {int(mapping.min())} (only -1 means none)")
    if mapping.size and int(mapping.max()) > np.iinfo(np.int64).max:  # uint64: would wrap to negative, "none"
        raise CorrespondenceFileError(path, f"holds target index {int(mapping.max())}, beyond any mesh")
    return mapping.astype(np.int64)


def _read_mat(path: Path) -> np.ndarray:
    from scipy.io import loadmat

    try:
        content = loadmat(path)
    except Exception as error:
        raise CorrespondenceFileError(path, f"not a readable .mat file ({error})") from error
    if "map" not in content:
        raise CorrespondenceFileError(path, "has no variable 'map'")
    values = np.asarray(content["map"])
    if values.dtype.kind not in "biuf":  # a string, cell array, struct or complex values
        raise CorrespondenceFileError(path, f"variable 'map' must be a vector of integer indices, "
                                            f"not {_matlab_kind(values)}")
    values = values.astype(np.float64)
    if values.ndim != 2 or min(values.shape) != 1 or not np.isfinite(values).all() or np.any(values != np.round(values)):
        raise CorrespondenceFileError(path, "variable 'map' must be a vector of integer indices")
    values = values.ravel()
    if values.size and values.min() < 0:
        raise CorrespondenceFileError(path, f"holds target index {values.min():.0f} (1-based, 0 means none)")
    if values.size and values.max() > MAX_INDEX:
        raise CorrespondenceFileError(path, f"holds target index {values.max():g}, beyond any mesh")
    return values.astype(np.int64) - 1


def _matlab_kind(values: np.ndarray) -> str:
    if values.dtype.kind == "U":
        return "a string"
    if values.dtype.names:
        return "a struct"
    return "a cell array" if values.dtype.kind == "O" else f"{values.dtype} values"


def _read_pairs(path: Path, suffix: str, one_based: bool | None) -> tuple[np.ndarray, np.ndarray]:
    text = path.read_bytes().decode("utf-8", errors="replace")
    rows = []
    header_one_based = None
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if stripped.startswith("#"):
            if stripped.replace(" ", "").lower() == "#indexing:1-based":
                header_one_based = True
            elif stripped.replace(" ", "").lower() == "#indexing:0-based":
                header_one_based = False
            continue
        if not stripped:
            continue
        fields = stripped.replace(",", " ").split()
        if suffix == ".csv" and not rows and fields == ["source", "target"]:
            continue
        if len(fields) != 2 or not all(_is_int(field) for field in fields):
            raise CorrespondenceFileError(path, f"line {number} is not two integer indices: {stripped[:60]!r}")
        if any(len(field.lstrip("+-")) > len(str(MAX_INDEX)) or abs(int(field)) > MAX_INDEX for field in fields):
            raise CorrespondenceFileError(path, f"line {number} holds an index beyond any mesh: {stripped[:60]!r}")
        rows.append((int(fields[0]), int(fields[1])))
    if not rows:
        raise CorrespondenceFileError(path, "holds no correspondence pairs")
    pairs = np.array(rows, dtype=np.int64)
    offset = 1 if (one_based if one_based is not None else bool(header_one_based)) else 0
    pairs -= offset
    if pairs.min() < 0:
        raise CorrespondenceFileError(path, f"holds index {int(pairs.min()) + offset} below the first "
                                            f"({offset}, {'1' if offset else '0'}-based indexing)")
    return pairs[:, 0], pairs[:, 1]


def _is_int(text: str) -> bool:
    """An optional sign and ASCII digits ('3²' and '+-5' are not integers, though isdigit passes '²')."""
    digits = text[1:] if text[:1] in ("+", "-") else text
    return digits.isascii() and digits.isdigit()


def _pairs_to_mapping(path: Path, sources: np.ndarray, targets: np.ndarray, n_source: int | None) -> np.ndarray:
    unique, counts = np.unique(sources, return_counts=True)
    if (counts > 1).any():
        raise CorrespondenceFileError(path, f"source vertex {int(unique[counts > 1][0])} appears more than once")
    size = int(sources.max()) + 1
    if n_source is not None and size > n_source:
        raise CorrespondenceFileError(path, f"refers to source vertex {size - 1}, the source mesh has only 0..{n_source - 1}")
    mapping = np.full(max(size, n_source or 0), -1, dtype=np.int64)
    mapping[sources] = targets
    return mapping


def provenance_header(source: str, target: str, params=None, **fields: str) -> dict[str, str]:
    """The header of a written map: its meshes, what made it (`fields`), the 2D-GEM parameters
    (a GemParameters, or None for another method) and the version that wrote it."""
    import json

    from .. import __version__

    header = {"source": str(source), "target": str(target), **fields}
    if params is not None:
        header["parameters"] = json.dumps(params.to_dict())
    return {**header, "gem_viewer": __version__}
