"""The work the window hands to its worker thread, as generators of progress (numpy only, no Qt).

Each job takes a `cancel()` callable last and yields engine events (Stage, Note,
OperatorsReady, IterationState) and `Spectrum`s; `GeneratorWorker` passes them to the GUI thread.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from ..engine.correspondence import MapReading
from ..engine.errors import Cancelled, GemError
from ..engine.evaluate import CURVE_THRESHOLDS, GroundTruth, ground_truth_files, load_ground_truth
from ..engine.gem import Event, OperatorsReady, Stage, run_gem
from ..engine.mesh import Mesh, load_mesh
from ..engine.params import GemParameters
from ..engine.shape import Shape


ERROR_CAP = float(CURVE_THRESHOLDS[-1])  # geodesic errors are searched this far (the accuracy curve's range)


@dataclass(frozen=True)
class PairSpec:
    """Two mesh files and where their ground truth comes from ("identity", a map file, TOPKIDS
    references, or two .vts files)."""

    source: Path
    target: Path
    ground_truth: str | None = None
    references: tuple[str, ...] | None = None
    preset: str | None = None  # set the parameters to this preset once loaded (the sample pairs)
    truth_optional: bool = False  # open the meshes without ground truth if it does not fit them
    vts: tuple[str, ...] | None = None
    map_reading: MapReading = MapReading()  # how a ground-truth file is read

    @property
    def truth_files(self) -> list[str]:
        return ground_truth_files(self.ground_truth, self.references, self.vts)

    def load_truth(self, n_source: int, n_target: int) -> GroundTruth | None:
        return load_ground_truth(self.ground_truth, list(self.references) if self.references else None,
                                 n_source, n_target, self.vts, **self.map_reading.keywords())


@dataclass(frozen=True)
class LoadedMeshes:
    spec: PairSpec
    source: Mesh
    target: Mesh
    truth: GroundTruth | None


@dataclass(frozen=True, eq=False)
class Spectrum:
    """The k smallest eigenvalues of both meshes (what the 2D filter is made of)."""

    k: int
    source_values: np.ndarray
    target_values: np.ndarray


def drive(job: Callable[[Callable[[], bool]], Iterator], cancel: Callable[[], bool], handlers) -> None:
    """Run `job(cancel)` to its end, handing `handlers` each yielded item (`yielded`), then the
    return value (`returned`), the error (`errored`) or the cancellation (`aborted`), and last
    `finished()`: a controller.Controller's methods, or the signals of worker.GeneratorWorker."""
    generator = None
    try:
        generator = job(cancel)
        while True:
            if cancel():
                raise Cancelled("cancelled")
            try:
                item = next(generator)
            except StopIteration as stop:
                handlers.returned(stop.value)
                break
            handlers.yielded(item)
    except Cancelled:
        handlers.aborted()
    except BaseException as error:  # reported to the handlers, which show it
        handlers.errored(error)
    finally:
        if generator is not None:
            generator.close()
        handlers.finished()


def load_pair(spec: PairSpec, cancel: Callable[[], bool]) -> Iterator[Stage]:
    started = time.perf_counter()
    meshes = []
    for path in (spec.source, spec.target):
        if cancel():
            raise Cancelled("cancelled")
        yield Stage("loading", f"reading {Path(path).name}", time.perf_counter() - started)
        mesh = load_mesh(path)
        _ = mesh.content_hash  # hashed here, off the GUI thread: the window looks its Shape up by it
        meshes.append(mesh)
    source, target = meshes
    try:
        truth = spec.load_truth(source.n_vertices, target.n_vertices)
    except GemError:
        if not spec.truth_optional:
            raise
        truth = None
    return LoadedMeshes(spec, source, target, truth)


def run_pair(source: Shape, target: Shape, params: GemParameters, identity_ground_truth: bool,
             start_map: np.ndarray | None, cancel: Callable[[], bool]
             ) -> Iterator[Event | Spectrum]:
    """`run_gem` (from `start_map` if given, else from SHOT), plus the eigenvalues (for the filter
    plot) once its operators are ready; a run without the spectral step computes none (the plot's
    button does, on request: they cost seconds the default preset does not need).

    The Shape is asked here, in the worker thread, between two of the engine's
    yields: its lock is free then, and the GUI thread never waits on it.
    """
    sent = not params.spectral_step
    for event in run_gem(source, target, params, identity_ground_truth=identity_ground_truth, start_map=start_map,
                         cancel=cancel):
        if isinstance(event, OperatorsReady) and not sent:
            yield Spectrum(params.k, source.eigenpairs(params.k)[0], target.eigenpairs(params.k)[0])
            sent = True
        yield event


def compute_spectrum(source: Shape, target: Shape, k: int, cancel: Callable[[], bool]
                     ) -> Iterator[Stage | Spectrum]:
    started = time.perf_counter()
    for role, shape in (("source", source), ("target", target)):
        yield Stage("eigenvectors", f"{k} eigenvectors of the {role} ({shape.n_vertices} vertices)",
                    time.perf_counter() - started)
        shape.eigenpairs(k, cancel=cancel)
    yield Spectrum(k, source.eigenpairs(k)[0], target.eigenpairs(k)[0])
