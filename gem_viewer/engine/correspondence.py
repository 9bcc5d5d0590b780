"""Correspondence files: a map as `.txt`, `.csv`, `.npy` or `.mat`, written atomically, and
read from these and from other tools' files.

In memory a map is a 1-D int64 array indexed by source vertex holding the target
vertex, -1 where a source vertex has none.

Written:
- `.txt`: `#` header lines (meshes, parameters, `# indexing: 0-based`), then one
  `source target` pair per line.
- `.csv`: header `source,target`, then one pair per line.
- `.npy`: the array itself (0-based, -1 for none).
- `.mat`: variable `map`, a column of 1-based target indices (0 for none), for Matlab.
`one_based` writes `.txt`/`.csv` indices from 1; a `.txt` file records it in its header,
a `.csv` file must be read with `index_base=1`.

Read as well: one column of text (`np.savetxt` of pyFM's p2p array, Matlab's `dlmwrite`),
target per source vertex; two-column `.npy`/`.mat` pairs; any single numeric vector of a
`.mat` file (or the one named); SHREC'19's `.map` (one 1-based target per line); integers
stored as floats.
"""

from __future__ import annotations

import io
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from ..version import __version__
from .atomic import atomic_open, input_problem
from .errors import CorrespondenceFileError, OutputFileError

CORRESPONDENCE_EXTENSIONS = (".txt", ".csv", ".npy", ".mat")  # written (and read)
READ_EXTENSIONS = (*CORRESPONDENCE_EXTENSIONS, ".map")  # .map: SHREC'19's, one 1-based target per line
DEFAULT_INDEX_BASE = {".txt": 0, ".csv": 0, ".npy": 0, ".mat": 1, ".map": 1}
MAX_INDEX = 2**31 - 1  # far beyond any mesh (see mesh.MAX_VERTICES); larger ones would overflow int64 sums


@dataclass(frozen=True)
class MapReading:
    """How map files from other tools are read: read_correspondence's `index_base` and `variable`
    (None: the file's own), as the commands' --index-base and --map-var and the viewer's menu set them."""

    index_base: int | None = None
    variable: str | None = None

    def keywords(self) -> dict:
        return {"index_base": self.index_base, "variable": self.variable}


class MapVariableError(CorrespondenceFileError):
    """A .mat file with several variables that could be the map; `candidates` names them."""

    def __init__(self, path: str | os.PathLike, candidates: list[str]):
        self.candidates = candidates
        super().__init__(path, f"holds several variables that could be the map ({', '.join(candidates)}): "
                               "name one with --map-var NAME")

    def __reduce__(self):
        return type(self), (self.path, self.candidates)


def _extension(path: Path, extensions: tuple[str, ...] = CORRESPONDENCE_EXTENSIONS) -> str:
    suffix = path.suffix.lower()
    if suffix not in extensions:
        raise CorrespondenceFileError(path, f"unsupported correspondence format '{path.suffix}' "
                                            f"(expected one of {', '.join(extensions)})")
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


def read_correspondence(path: str | os.PathLike, *, n_source: int | None = None, n_target: int | None = None,
                        index_base: int | None = None, variable: str | None = None) -> np.ndarray:
    """Read a map written by `write_correspondence` or another tool (see the module's docstring).

    A file holds either pairs (two columns: source, target) or one target per source vertex
    (one column, a vector). `index_base` (0 or 1) overrides the file's own: a `.txt` header's
    `# indexing:`, else 0 for `.txt`/`.csv`/`.npy`, 1 for `.mat` and `.map`. In a vector the
    index before the first (-1, or 0 when 1-based) means none. `variable` names the `.mat`
    variable (default: `map`, else the file's only numeric vector or two-column matrix).
    Integers stored as floats are read, other numbers refused. `n_source`/`n_target` check the
    indices and size the result.
    """
    path = Path(path)
    suffix = _extension(path, READ_EXTENSIONS)
    if index_base not in (None, 0, 1):
        raise CorrespondenceFileError(path, f"index base must be 0 or 1, got {index_base!r}")
    problem = input_problem(path)
    if problem is not None:
        raise CorrespondenceFileError(path, problem)
    try:
        if suffix == ".npy":
            table, file_base = _read_npy(path), None
        elif suffix == ".mat":
            table, file_base = _read_mat(path, variable), None
        else:
            table, file_base = _read_text(path, suffix)
    except OSError as error:
        raise CorrespondenceFileError(path, f"cannot read: {error.strerror or error}") from error
    if table.size == 0:
        raise CorrespondenceFileError(path, "holds no correspondence pairs")
    base = next(value for value in (index_base, file_base, DEFAULT_INDEX_BASE[suffix]) if value is not None)
    if table.ndim == 1:
        mapping = _vector_to_mapping(path, table, base)
    else:
        mapping = _pairs_to_mapping(path, *_pairs_from_base(path, table, base).T, n_source, base)
    if n_source is not None and len(mapping) != n_source:
        if len(mapping) > n_source:
            raise CorrespondenceFileError(path, f"has {len(mapping)} source vertices, the source mesh has {n_source}")
        mapping = np.concatenate([mapping, np.full(n_source - len(mapping), -1, dtype=np.int64)])
    if n_target is not None and mapping.size and mapping.max() >= n_target:
        raise CorrespondenceFileError(path, f"refers to target vertex {int(mapping.max())}, the target mesh has only "
                                            f"0..{n_target - 1}" + _base_hint(base, mapping.max() == n_target))
    return mapping


def _base_hint(base: int, off_by_one: bool) -> str:
    """What an index one past the end (read 0-based) or one before the first (1-based) suggests."""
    if not off_by_one:
        return ""
    return f" (a {1 - base}-based file? read it with index base {1 - base}: --index-base {1 - base})"


def _integers(path: Path, values: np.ndarray, what: str) -> np.ndarray:
    """Numeric `values` as int64: integers, or floats that hold integers (Matlab's doubles,
    np.savetxt's default format); 1.5, NaN and indices beyond any mesh are refused."""
    if values.dtype.kind == "f":
        bad = ~np.isfinite(values) | (values != np.round(values))
        if bad.any():
            raise CorrespondenceFileError(path, f"holds {what} {values.flat[np.flatnonzero(bad)[0]]:g}, "
                                                "not an integer index")
    magnitude = np.abs(values.astype(np.float64))
    if values.size and magnitude.max() > MAX_INDEX:
        raise CorrespondenceFileError(path, f"holds {what} {values.flat[magnitude.argmax()]:g}, beyond any mesh")
    return values.astype(np.int64)


def _table_shape(path: Path, values: np.ndarray, where: str) -> np.ndarray:
    """A vector (n,) or (n, 1) / (1, n) as 1-D, a two-column matrix as (n, 2) pairs; else refused."""
    if values.ndim == 1 or (values.ndim == 2 and min(values.shape) == 1 and values.shape != (1, 2)):
        return values.ravel()
    if values.ndim == 2 and values.shape[1] == 2:
        return values
    raise CorrespondenceFileError(path, f"{where} must be a vector (target per source vertex) or two columns "
                                        f"(source, target pairs), not of shape {values.shape}")


def _read_npy(path: Path) -> np.ndarray:
    try:
        with warnings.catch_warnings():  # a garbled header makes numpy's parser warn before failing
            warnings.simplefilter("ignore")
            values = np.load(path, allow_pickle=False)
    except Exception as error:
        raise CorrespondenceFileError(path, f"not a valid .npy array ({error})") from error
    if values.dtype.kind not in "biuf":
        raise CorrespondenceFileError(path, f"must hold integer indices, holds {values.dtype} {values.shape}")
    return _integers(path, _table_shape(path, values, "the array"), "target index")


def _read_mat(path: Path, variable: str | None) -> np.ndarray:
    from scipy.io import loadmat

    try:
        content = {name: value for name, value in loadmat(path).items() if not name.startswith("__")}
    except Exception as error:
        raise CorrespondenceFileError(path, f"not a readable .mat file ({error})") from error
    name = variable or ("map" if "map" in content else _only_map_variable(path, content))
    if name not in content:
        raise CorrespondenceFileError(path, f"has no variable '{name}' (it has {', '.join(sorted(content)) or 'none'})")
    values = np.asarray(content[name])
    if values.dtype.kind not in "biuf":  # a string, cell array, struct or complex values
        raise CorrespondenceFileError(path, f"variable '{name}' must be a vector of integer indices, "
                                            f"not {_matlab_kind(values)}")
    return _integers(path, _table_shape(path, values, f"variable '{name}'"), "target index")


def _only_map_variable(path: Path, content: dict) -> str:
    """The one numeric vector or two-column matrix of a .mat file (a map saved as T, p2p, ...)."""
    candidates = sorted(name for name, value in content.items()
                        if isinstance(value, np.ndarray) and value.dtype.kind in "biuf" and value.ndim == 2
                        and (min(value.shape) == 1 or value.shape[1] == 2))
    if len(candidates) == 1:
        return candidates[0]
    if not candidates:
        raise CorrespondenceFileError(path, f"has no numeric vector or two-column matrix to read as a map "
                                            f"(variables: {', '.join(sorted(content)) or 'none'})")
    raise MapVariableError(path, candidates)


def _matlab_kind(values: np.ndarray) -> str:
    if values.dtype.kind == "U":
        return "a string"
    if values.dtype.names:
        return "a struct"
    return "a cell array" if values.dtype.kind == "O" else f"{values.dtype} values"


def _read_text(path: Path, suffix: str) -> tuple[np.ndarray, int | None]:
    """The rows of a text map (one or two columns, the same on every line) and the base its
    `# indexing:` header states (None without one)."""
    text = path.read_bytes().decode("utf-8", errors="replace")
    rows = []
    header_base = None
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if stripped.startswith("#"):
            declared = stripped.replace(" ", "").lower()
            if declared in ("#indexing:0-based", "#indexing:1-based"):
                header_base = int(declared[len("#indexing:")])
            continue
        if not stripped:
            continue
        fields = stripped.replace(",", " ").split()
        if suffix == ".csv" and not rows and fields in (["source", "target"], ["target"]):
            continue
        if len(fields) not in (1, 2) or (rows and len(fields) != len(rows[0])):
            columns = "one or two integer indices" if not rows else f"{len(rows[0])} indices as line 1 of the data"
            raise CorrespondenceFileError(path, f"line {number} is not {columns}: {stripped[:60]!r}")
        rows.append([_text_index(path, number, field, stripped) for field in fields])
    if not rows:
        raise CorrespondenceFileError(path, "holds no correspondence pairs")
    table = np.array(rows, dtype=np.int64)
    return (table[:, 0] if table.shape[1] == 1 else table), header_base


def _text_index(path: Path, number: int, field: str, line: str) -> int:
    if len(field.lstrip("+-")) > len(str(MAX_INDEX)) and _is_int(field):
        raise CorrespondenceFileError(path, f"line {number} holds an index beyond any mesh: {line[:60]!r}")
    if _is_int(field):
        value = int(field)
    else:
        try:
            value = float(field)  # np.savetxt's default '%.18e' writes integers this way
        except ValueError:
            raise CorrespondenceFileError(path, f"line {number} is not integer indices: {line[:60]!r}") from None
        if not np.isfinite(value) or value != round(value):
            raise CorrespondenceFileError(path, f"line {number} holds {field}, not an integer index")
    if abs(value) > MAX_INDEX:
        raise CorrespondenceFileError(path, f"line {number} holds an index beyond any mesh: {line[:60]!r}")
    return int(value)


def _is_int(text: str) -> bool:
    """An optional sign and ASCII digits ('3²' and '+-5' are not integers, though isdigit passes '²')."""
    digits = text[1:] if text[:1] in ("+", "-") else text
    return digits.isascii() and digits.isdigit()


def _vector_to_mapping(path: Path, targets: np.ndarray, base: int) -> np.ndarray:
    mapping = targets - base
    if mapping.size and mapping.min() < -1:
        raise CorrespondenceFileError(path, f"holds target index {int(mapping.min()) + base} ({base}-based, "
                                            f"{base - 1} means none)" + _base_hint(base, mapping.min() == -2))
    return mapping


def _pairs_from_base(path: Path, pairs: np.ndarray, base: int) -> np.ndarray:
    pairs = pairs - base
    if pairs.min() < 0:
        raise CorrespondenceFileError(path, f"holds index {int(pairs.min()) + base} below the first ({base}, "
                                            f"{base}-based indexing)" + _base_hint(base, pairs.min() == -1))
    return pairs


def _pairs_to_mapping(path: Path, sources: np.ndarray, targets: np.ndarray, n_source: int | None,
                      base: int) -> np.ndarray:
    unique, counts = np.unique(sources, return_counts=True)
    if (counts > 1).any():
        raise CorrespondenceFileError(path, f"source vertex {int(unique[counts > 1][0])} appears more than once")
    size = int(sources.max()) + 1
    if n_source is not None and size > n_source:
        raise CorrespondenceFileError(path, f"refers to source vertex {size - 1}, the source mesh has only "
                                            f"0..{n_source - 1}" + _base_hint(base, size == n_source + 1))
    mapping = np.full(max(size, n_source or 0), -1, dtype=np.int64)
    mapping[sources] = targets
    return mapping


def header_parameters(path: str | os.PathLike):
    """The 2D-GEM parameters a `.txt` map's header records (`# parameters: {...}`, as
    write_correspondence writes them), or None: another format, another tool's file, or a
    header that does not parse (the map itself is still readable)."""
    import json

    from .errors import GemError
    from .params import GemParameters

    path = Path(path)
    if path.suffix.lower() != ".txt" or input_problem(path) is not None:
        return None
    try:
        with open(path, encoding="utf-8", errors="replace") as stream:
            for line in stream:
                if not line.startswith("#"):
                    return None  # the header ends at the first pair
                if line.startswith("# parameters: "):
                    return GemParameters.from_dict(json.loads(line[len("# parameters: "):]))
    except (OSError, ValueError, TypeError, GemError):
        return None
    return None


def provenance_header(source: str, target: str, params=None, **fields: str) -> dict[str, str]:
    """The header of a written map: its meshes, what made it (`fields`), the 2D-GEM parameters
    (a GemParameters, or None for another method) and the version that wrote it."""
    import json

    header = {"source": str(source), "target": str(target), **fields}
    if params is not None:
        header["parameters"] = json.dumps(params.to_dict())
    return {**header, "gem_viewer": __version__}
