"""What a Dask worker runs: a mesh's inspection, a shape's operators, and one pair.

Plain functions of picklable arguments, so that any `dask worker` with gem_viewer installed
can run them. Each pins BLAS to one thread: a worker process has one core of its own.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..engine.correspondence import provenance_header, write_correspondence
from ..engine.errors import describe_error
from ..engine.evaluate import Evaluator, load_ground_truth, summarize
from ..engine.gem import final_state, run_gem
from ..engine.memory import use_small_pages
from ..engine.mesh import load_mesh
from ..engine.params import GemParameters
from ..engine.plan import prepare, preprocessing_plan
from ..engine.shape import Shape
from ..engine.workers import one_blas_thread
from .pairs import BatchPair


@dataclass(frozen=True)
class MeshInfo:
    n_vertices: int
    notes: tuple[str, ...]


def inspect_mesh(path: Path) -> MeshInfo | str:
    """Its size (which shape of a pair is mapped into the other) and its notes, or the one-line
    reason it cannot be used. Errors are returned, not raised: they are the user's, not the
    worker's, and a raised one would be logged with a traceback by the worker."""
    try:
        mesh = load_mesh(path)
    except Exception as error:
        return describe_error(error)[0]
    return MeshInfo(mesh.n_vertices, tuple(f"{mesh.label}: {note}" for note in mesh.notes))


def prepare_shape(path: Path, params: dict, roles: tuple[str, ...]) -> Shape:
    """The mesh with every operator its pairs' plans need (engine.plan; `roles`: "m" where a pair
    maps from it, "n" where one maps into it), computed once for all of them. What a plan may
    need only later (the refinement's) is left to the pair that needs it."""
    p = GemParameters.from_dict(params)
    use_small_pages()  # a worker process is the batch's: see memory.use_small_pages
    with one_blas_thread():
        shape = Shape(load_mesh(path))
        for role in roles:
            prepare(shape, preprocessing_plan(p, role))
    return shape


def match_pair(pair: BatchPair, source: Shape, target: Shape, params: dict, out_dir: Path,
               geodesics: str = "graph") -> dict:
    """2D-GEM on one pair, called as gem-match calls it; the map is written atomically to
    out_dir/pair.name, its errors measured with `geodesics`. Returns the pair's summary fields
    (with its accuracy curve), or {"error": one line}."""
    try:
        return _match(pair, source, target, params, out_dir, geodesics)
    except Exception as error:
        return {"error": describe_error(error)[0]}


def _match(pair: BatchPair, source: Shape, target: Shape, params: dict, out_dir: Path, geodesics: str) -> dict:
    started = time.perf_counter()
    measured = _reset_peak_memory()
    parameters = GemParameters.from_dict(params)
    truth = load_ground_truth(pair.gt, [str(path) for path in pair.gt_refs] or None,
                              source.n_vertices, target.n_vertices, [str(path) for path in pair.gt_vts] or None,
                              **pair.gt_reading.keywords())
    identity = truth is not None and truth.description == "identity"
    notes = []
    use_small_pages()
    with one_blas_thread():
        final = final_state(run_gem(source, target, parameters, identity_ground_truth=identity), notes.append)
    write_correspondence(out_dir / pair.name, final.correspondence,
                         header=provenance_header(source.mesh.label, target.mesh.label, parameters))
    summary = summarize(Evaluator(target.mesh, geodesics).errors(final.correspondence, truth)) if truth is not None else {}
    return {"seconds": round(time.perf_counter() - started, 3),
            "peak_memory_mb": round(_peak_memory_mb() or 0, 1) if measured else None,
            "landmarks": final.n_landmarks, "accuracy_at_0": summary.get("accuracy_at_0"),
            "mean_error": summary.get("mean_error"), "n_evaluated": summary.get("n_evaluated"),
            "curve": summary.get("curve"),
            "filled": int(np.count_nonzero(final.filled)), "notes": notes}


def _reset_peak_memory() -> bool:
    """Restart the process's peak-RSS count (Linux), so that the peak of a long-lived worker is
    the pair's own: one thread per worker runs one pair at a time. False where unsupported."""
    try:
        with open("/proc/self/clear_refs", "w") as stream:
            stream.write("5")
        return True
    except OSError:
        return False


def _peak_memory_mb() -> float | None:
    """VmHWM since the last reset, in MB (includes the worker itself and the shapes it holds)."""
    with open("/proc/self/status") as stream:
        for line in stream:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return None
