"""One call for scripts and notebooks: `match(source, target)` -> target vertex per source vertex."""

from __future__ import annotations

import os
import warnings
from dataclasses import fields

import numpy as np

from .errors import ParameterError
from .gem import final_state, run_gem
from .memory import small_pages
from .mesh import load_mesh
from .params import DEFAULT_PRESET, GemParameters
from .shape import Shape


def match(source, target, preset: str | None = None, **overrides) -> np.ndarray:
    """2D-GEM from `source` to `target`: an (n_source,) int64 array, `map[s]` the target vertex
    of source vertex s (the direction of gem-match's files; pyFM's `p2p_21` is the reverse).

    A mesh is a file path, a Shape (its operators are kept for the next call), a Mesh, a
    trimesh.Trimesh, a pyvista.PolyData of triangles or a (vertices, faces) pair of arrays.
    `preset`: "rigid-landmarks" (the default), "isometric" or "non-isometric"; `overrides`:
    GemParameters fields, e.g. `iterations=20`. The run's notes are issued as warnings.
    """
    known = {field.name for field in fields(GemParameters)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ParameterError(f"match() got unknown parameter {unknown[0]!r} (GemParameters has "
                             f"{', '.join(sorted(known))})")
    params = GemParameters.preset(preset or DEFAULT_PRESET, **overrides)
    with small_pages():
        # stacklevel 4: the warning points at match's caller (through the lambda and final_state)
        final = final_state(run_gem(_shape(source), _shape(target), params),
                            on_note=lambda text: warnings.warn(text, stacklevel=4))
    return np.array(final.correspondence, dtype=np.int64)


def _shape(mesh) -> Shape:
    if isinstance(mesh, Shape):
        return mesh
    if isinstance(mesh, (str, os.PathLike)):
        return Shape(load_mesh(mesh))
    return Shape(mesh)
