"""What the viewer is looking at, without Qt: the pair and its ground truth, the shown map and
its history, a second map to compare with, the measures computed for them, the shown
iteration, the picked vertex and the state of the background job.

The window observes a Session (`observe`) and draws what it holds; the Session never
draws, and its tests need no display. Every change is announced as one `Change`, after the
Session is consistent again. A map is a history of IterationStates: a run's iterations, or
one state for a map opened from a file (iteration 0, no landmarks).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from ..engine.correspondence import MapReading, header_parameters, read_correspondence
from ..engine.errors import GemError
from ..engine.evaluate import GroundTruth, summarize
from ..engine.gem import IterationState
from ..engine.mesh import Mesh
from ..engine.params import GemParameters
from . import colors
from .jobs import ERROR_CAP, LoadedMeshes, PairSpec


class Signal:
    """Callbacks to call with an event's arguments, in the order they were connected (Qt-free, as
    the model's listeners must be)."""

    def __init__(self):
        self._slots: list[Callable[..., None]] = []

    def connect(self, slot: Callable[..., None]) -> None:
        self._slots.append(slot)

    def emit(self, *arguments) -> None:
        for slot in self._slots:
            slot(*arguments)


class Change(enum.Enum):
    PAIR = "pair"              # new meshes (and everything shown on them)
    TRUTH = "truth"            # the ground truth (and so the errors) changed
    MAP = "map"                # a map was replaced or grew by an iteration
    SHOWN = "shown"            # another iteration or picked vertex
    MEASURES = "measures"      # geodesic errors or distortions arrived
    COMPARISON = "comparison"  # the second map changed
    JOB = "job"                # a job started, is cancelling, or ended


class Job(enum.Enum):
    LOADING = "loading"
    RUN = "run"
    EIGENVALUES = "eigenvalues"


class JobState(enum.Enum):
    IDLE = "idle"
    WORKING = "working"
    CANCELLING = "cancelling"


class Outcome(enum.Enum):
    """How the last job ended."""

    RETURNED = "returned"
    ERRORED = "errored"
    CANCELLED = "cancelled"


@dataclass(eq=False)
class Pair:
    spec: PairSpec
    source: Mesh
    target: Mesh
    truth: GroundTruth | None
    target_colors: np.ndarray

    @property
    def identity_truth(self) -> bool:
        return self.truth is not None and self.truth.description == "identity"


@dataclass(frozen=True, eq=False)
class Comparison:
    """The second map: drawn on the accuracy plot beside the shown one, and where they differ."""

    label: str
    correspondence: np.ndarray


def opened_map_state(mapping: np.ndarray) -> IterationState:
    """A map from a file as a history of one state: iteration 0, no landmarks, no LMD."""
    n = len(mapping)
    arrays = [mapping.astype(np.int64), np.zeros(n, dtype=bool), np.zeros(n, dtype=bool), np.full(n, np.nan)]
    for array in arrays:
        array.setflags(write=False)
    return IterationState(0, 0, *arrays, threshold=None)


class Session:
    def __init__(self):
        self.pair: Pair | None = None
        self.history: list[IterationState] = []
        self.history_params: GemParameters | None = None  # None for a map opened from a file
        self.map_label = ""        # "2D-GEM" or the file a map came from
        self.map_params: GemParameters | None = None  # what a map file's header says made it
        self.exact: list[float] = []  # accuracy at error 0 per iteration (nan without ground truth)
        self.shown = 0
        self.picked: int | None = None
        self.follow_latest = True
        self.display = "colour"  # a display.DISPLAYS key: what the surfaces show
        self.comparison: Comparison | None = None
        self.map_reading = MapReading()  # how map and ground-truth files are read (File > Map index base)
        # Measures of the shown history by iteration, and of the comparison (key "comparison");
        # a generation number tells late answers for a replaced map or truth apart. Errors are per
        # ground-truth point (pair.truth.per_vertex gives them per source vertex), searched as far as
        # the curve reaches; the shown map's, once no job runs, all the way (`complete_errors`), for its mean.
        self.errors: dict[int | str, np.ndarray] = {}
        self.complete_errors: set[int | str] = set()
        self.distortion: dict[int, np.ndarray] = {}
        self.generation = 0
        self.mesh_notes: list[str] = []
        self.run_notes: list[str] = []
        self.job: Job | None = None
        self.job_state = JobState.IDLE
        self.outcome: Outcome | None = None
        self.run_params: GemParameters | None = None
        self.run_has_state = False
        self._changes = Signal()

    # ---------------------------------------------------------------- observing
    def observe(self, listener: Callable[[Change], None]) -> None:
        self._changes.connect(listener)

    def _changed(self, change: Change) -> None:
        self._changes.emit(change)

    # ---------------------------------------------------------------- the pair and its truth
    def set_pair(self, loaded: LoadedMeshes) -> bool:
        """Show new meshes (the history and comparison go); True if they are the same meshes as before."""
        same = self.pair is not None and (self.pair.source.content_hash, self.pair.target.content_hash) == (
            loaded.source.content_hash, loaded.target.content_hash)
        self.pair = Pair(loaded.spec, loaded.source, loaded.target, loaded.truth,
                         colors.position_colors(loaded.target.vertices))
        self.mesh_notes = [f"{mesh.name}: {note}" for mesh in (loaded.source, loaded.target) for note in mesh.notes]
        self.run_notes = []
        self.comparison = None
        self._clear_history()
        self._changed(Change.PAIR)
        return same

    def set_ground_truth(self, spec: str | None, references: list[str] | None = None,
                         vts: list[str] | None = None, variable: str | None = None) -> None:
        """Replace the ground truth (a .mat's `variable` if given); raises GemError (and keeps the
        previous one) if it does not fit."""
        pair = self.pair
        new_spec = replace(pair.spec, ground_truth=spec, references=tuple(references) if references else None,
                           vts=tuple(vts) if vts else None, map_reading=self._reading(variable))
        pair.truth = new_spec.load_truth(pair.source.n_vertices, pair.target.n_vertices)
        pair.spec = new_spec
        self._forget_measures(errors_only=True)
        self.exact = [self.exact_fraction(state.correspondence) for state in self.history]
        self._changed(Change.TRUTH)

    # ---------------------------------------------------------------- maps
    def open_map(self, path: str | Path, variable: str | None = None) -> None:
        """Show a map read from a file; raises GemError (and keeps what is shown) if it does not fit the pair."""
        mapping = self._read_map(path, variable)
        self._clear_history()
        self.map_params = header_parameters(path)
        self.history = [opened_map_state(mapping)]
        self.exact = [self.exact_fraction(mapping)]
        self.map_label = Path(path).name
        self._changed(Change.MAP)

    def compare_with_file(self, path: str | Path, variable: str | None = None) -> None:
        """The second map from a file; raises GemError (and keeps the previous one) if it does not fit."""
        self._set_comparison(Comparison(Path(path).name, self._read_map(path, variable)))

    def compare_with_shown(self) -> None:
        """Keep the shown map as the second one (to compare the next run or file with)."""
        state = self.state()
        if state is not None:
            label = self.map_label + (f", {state.name}" if self.history_params is not None else "")
            self._set_comparison(Comparison(label, state.correspondence))

    def clear_comparison(self) -> None:
        self._set_comparison(None)

    def _set_comparison(self, comparison: Comparison | None) -> None:
        self.comparison = comparison
        self.errors.pop("comparison", None)
        self.complete_errors.discard("comparison")
        # Answers still on their way (the old comparison's errors among them) are refused; the
        # window asks again for what is missing.
        self.generation += 1
        self._changed(Change.COMPARISON)

    def _read_map(self, path: str | Path, variable: str | None) -> np.ndarray:
        if self.pair is None:
            raise GemError("open a pair of meshes first")
        return read_correspondence(path, n_source=self.pair.source.n_vertices, n_target=self.pair.target.n_vertices,
                                   **self._reading(variable).keywords())

    def _reading(self, variable: str | None) -> MapReading:
        return replace(self.map_reading, variable=variable) if variable else self.map_reading

    def disagreement(self) -> np.ndarray | None:
        """True where the shown map and the comparison send a source vertex to different targets."""
        state = self.state()
        if state is None or self.comparison is None:
            return None
        return state.correspondence != self.comparison.correspondence

    # ---------------------------------------------------------------- runs
    def begin_run(self, params: GemParameters) -> None:
        """A run is starting: what is shown stays until its first state arrives (a failed run keeps it)."""
        self.run_params = params
        self.run_has_state = False
        self.run_notes = []

    def add_state(self, state: IterationState) -> None:
        if not self.run_has_state:
            self._clear_history()
            self.history_params = self.run_params
            self.map_label = "2D-GEM"
            self.run_has_state = True
        self.history.append(state)
        self.exact.append(self.exact_fraction(state.correspondence))
        if self.follow_latest:
            self.shown = len(self.history) - 1
        self._changed(Change.MAP)

    def add_note(self, note: str) -> None:
        self.run_notes.append(note)
        self._changed(Change.JOB)

    def _clear_history(self) -> None:
        self.history, self.exact = [], []
        self.history_params = None
        self.map_label = ""
        self.shown = 0
        self.picked = None
        self.follow_latest = True
        self._forget_measures()

    # ---------------------------------------------------------------- what is shown
    def state(self, offset: int = 0) -> IterationState | None:
        index = self.shown + offset
        return self.history[index] if self.history and 0 <= index < len(self.history) else None

    def show_iteration(self, iteration: int) -> None:
        if not self.history:
            return
        self.shown = int(np.clip(iteration, 0, len(self.history) - 1))
        self.follow_latest = self.shown == len(self.history) - 1
        self._changed(Change.SHOWN)

    def pick(self, vertex: int | None) -> None:
        self.picked = vertex
        self._changed(Change.SHOWN)

    # ---------------------------------------------------------------- measures
    def exact_fraction(self, correspondence: np.ndarray) -> float:
        if self.pair is None or self.pair.truth is None:
            return float("nan")
        return self.pair.truth.exact_fraction(correspondence)

    def missing_errors(self) -> list[tuple[int | str, np.ndarray, float | None]]:
        """The maps whose geodesic errors the display needs and does not have: (key, map, how far
        to search them: the curve's reach, or None for all the way)."""
        if self.pair is None or self.pair.truth is None or not self.history:
            return []
        # The shown map's mean error, once no run needs the CPU: a bad map's uncapped errors cost
        # a full Dijkstra per wrong point (seconds at 5-12k vertices), the capped ones a fraction.
        complete = not self.busy
        wanted = [(self.shown, self.state().correspondence, None if complete else ERROR_CAP)]
        if self.shown != 0:
            wanted.append((0, self.history[0].correspondence, ERROR_CAP))  # the reference curve
        if self.comparison is not None:
            wanted.append(("comparison", self.comparison.correspondence, ERROR_CAP))
        return [(key, mapping, cap) for key, mapping, cap in wanted
                if key not in self.errors or (cap is None and key not in self.complete_errors)]

    def missing_measures(self) -> list[tuple[str, int | str, np.ndarray, float | None]]:
        """What the display and the accuracy plot need and do not have: ("errors" or "distortion",
        key, map, how far to search the errors)."""
        wanted = [("errors", key, mapping, cap) for key, mapping, cap in self.missing_errors()]
        if self.display == "distortion" and self.history and self.shown not in self.distortion:
            wanted.append(("distortion", self.shown, self.state().correspondence, None))
        return wanted

    def set_measure(self, kind: str, generation: int, key, values: np.ndarray, complete: bool = False) -> bool:
        """Store an answer ("errors" or "distortion"; `complete`: errors searched all the way);
        False if it belongs to a map no longer shown."""
        if generation != self.generation:
            return False
        (self.errors if kind == "errors" else self.distortion)[key] = values
        if kind == "errors" and complete:
            self.complete_errors.add(key)
        self._changed(Change.MEASURES)
        return True

    def mean_error(self, key: int | str) -> float | None:
        """The mean geodesic error of a map whose errors were searched all the way, else None."""
        if key not in self.complete_errors or key not in self.errors:
            return None
        return summarize(self.errors[key])["mean_error"]

    def _forget_measures(self, errors_only: bool = False) -> None:
        self.errors = {}
        self.complete_errors = set()
        if not errors_only:
            self.distortion = {}
        self.generation += 1

    # ---------------------------------------------------------------- the job
    @property
    def busy(self) -> bool:
        return self.job is not None

    def begin_job(self, job: Job) -> None:
        self.job, self.job_state, self.outcome = job, JobState.WORKING, None
        self._changed(Change.JOB)

    def cancelling(self) -> None:
        if self.job is not None:
            self.job_state = JobState.CANCELLING
            self._changed(Change.JOB)

    def job_ended(self, outcome: Outcome) -> None:
        """Record how the job ended (announced by `end_job`, once its thread has stopped)."""
        self.outcome = outcome

    def end_job(self) -> Job | None:
        job = self.job
        self.job, self.job_state = None, JobState.IDLE
        self._changed(Change.JOB)
        return job

    @property
    def completed_run(self) -> bool:
        return self.outcome is Outcome.RETURNED and self.run_has_state
