"""What a Dask worker runs: a mesh's inspection, a shape's operators, and one pair.

Plain functions of picklable arguments, so that any `dask worker` with gem_viewer installed
can run them. Each pins BLAS to one thread: a worker process has one core of its own, and
the engine's thin products were 5-15x slower with two threads on a busy machine.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from ..engine.correspondence import provenance_header, write_correspondence
from ..engine.errors import describe_error
from ..engine.evaluate import Evaluator, load_ground_truth, summarize
from ..engine.gem import IterationState, StageEvent, run_gem
from ..engine.memory import use_small_pages
from ..engine.mesh import load_mesh
from ..engine.params import GemParameters
from ..engine.shape import Shape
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
    """The mesh with every operator its pairs need, computed once for all of them. `roles`:
    "smaller" (the shape a pair maps from) and/or "larger". Mirrors run_gem's preprocessing;
    an operator missed here is computed by the pair itself, which costs time, not correctness."""
    p = GemParameters.from_dict(params)
    test_on = p.thresholds is not None
    use_small_pages()  # a worker process is the batch's: see memory.use_small_pages
    with threadpool_limits(limits=1, user_api="blas"):
        shape = Shape(load_mesh(path))
        shape.descriptors(p.shot_radius, p.shot_bins, p.shot_min_neighbors)
        shape.two_ring
        if test_on and p.spectral:
            shape.eigenpairs(p.k)
        if test_on and p.landmark_test == "rigid":
            if "smaller" in roles:  # the rigid fits use the source's neighbourhoods only
                shape.geodesic_balls(p.rigid_ball)
        elif test_on:
            if "smaller" in roles:
                shape.geodesic_balls(p.source_ball)
                shape.vertex_areas
            if "larger" in roles:
                shape.geodesic_balls(p.target_ball)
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
    notes, final = [], None
    use_small_pages()
    with threadpool_limits(limits=1, user_api="blas"):
        for event in run_gem(source, target, parameters, identity_ground_truth=identity):
            if isinstance(event, StageEvent):
                if event.stage == "note":
                    notes.append(event.detail)
            else:
                final = event
    assert isinstance(final, IterationState)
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
