"""What the viewer does, without Qt: starts, cancels and ends the background jobs (loading a pair,
a run, eigenvalues), counts the seconds of the stage under way, and asks for the measures
(geodesic errors, distortions) that the display and the accuracy plot need.

The Qt side passes in what needs Qt: `start_worker(work, controller)` runs a job in a thread and
calls the controller's `yielded`, `returned`, `errored`, `aborted` and `finished` in the GUI thread
(worker.start_worker); `measures` computes measures off that thread (`request`,
`discard_pending`, `stop`) and answers `measured`; `stage_clock` is a repeating timer (`start`,
`stop`) whose ticks call `tick_stage`. The window listens to the controller's Signals and draws.
"""

from __future__ import annotations

import functools
import time
from dataclasses import replace
from typing import Any, Callable, Protocol

from ..engine.errors import GemError, describe_error
from ..engine.gem import IterationState, Note, Stage
from ..engine.params import GemParameters
from .engine_host import OperatorsReused
from .jobs import LoadedMeshes, PairSpec, Spectrum, load_pair
from .session import Change, Job, Outcome, Session, Signal

LIVE_MEASURES_SECONDS = 5.0  # during a run, the shown map's errors follow it this often (the CPU is the engine's)


class Worker(Protocol):
    def quit(self) -> None: ...
    def wait(self, milliseconds: int) -> bool: ...


class Measures(Protocol):
    def request(self, slot: Any, kind: str, key: Any, *arguments) -> None: ...
    def discard_pending(self) -> None: ...
    def stop(self) -> None: ...


class Timer(Protocol):
    def start(self) -> None: ...
    def stop(self) -> None: ...


def _while_open(method: Callable) -> Callable:
    """A thread's answer queued before the window closed is delivered after it: dropped there."""
    @functools.wraps(method)
    def guarded(self: "Controller", *arguments) -> None:
        if not self._closed:
            method(self, *arguments)
    return guarded


class Controller:
    def __init__(self, session: Session, engine, start_worker: Callable[[Callable, Controller], Worker],
                 measures: Measures, stage_clock: Timer, distortion_parameters: Callable[[], GemParameters],
                 clock: Callable[[], float] = time.perf_counter):
        self.session, self.engine = session, engine
        self._start_worker, self._measures, self._stage_clock = start_worker, measures, stage_clock
        self._distortion_parameters, self._clock = distortion_parameters, clock
        self.status_changed = Signal()    # (text): the job's stage, progress or outcome, in a line
        self.progress_changed = Signal()  # (maximum, value, text or None to keep the bar's)
        self.spectrum_arrived = Signal()  # (Spectrum)
        self.pair_loaded = Signal()       # (LoadedMeshes), once the session shows them
        self.run_finished = Signal()      # ("finished", "cancelled" or "failed")
        self.error = Signal()             # (title, message, exit status)
        self.status = "ready"
        self.operators_reused: OperatorsReused | None = None  # of the last run
        self._spectra: dict[int, Spectrum] = {}
        self._worker: Worker | None = None
        self._after_job: Callable[[], None] | None = None
        self._run_started = 0.0
        self._first_iteration_at: float | None = None
        self._measured_at = 0.0  # when the live measures were last asked for
        self._stage: tuple[str, float] | None = None  # the stage under way and when its job started
        self._closed = False
        session.observe(self._session_changed)

    @property
    def can_start(self) -> bool:
        return self.session.pair is not None and not self.session.busy

    # ---------------------------------------------------------------- starting and ending jobs
    def open_pair(self, spec: PairSpec) -> None:
        """Load two meshes (in the background); the current pair stays until they are read."""
        spec = replace(spec, map_reading=self.session.map_reading)
        self._when_idle(lambda: self._start_job(Job.LOADING, lambda cancel: load_pair(spec, cancel)))

    def start_run(self, params: GemParameters, start_map: bool = False) -> bool:
        """Run 2D-GEM from SHOT, or (start_map) from the shown map."""
        session = self.session
        if not self.can_start:
            return False
        pair = session.pair
        start = session.state().correspondence if start_map and session.history else None
        session.begin_run(params)
        self._run_started = self._clock()
        self._first_iteration_at = None
        self._measures.discard_pending()
        self.operators_reused = None
        self._start_job(Job.RUN, lambda cancel: self.engine.run(pair.source, pair.target, params,
                                                                pair.identity_truth, start, cancel))
        self._set_status("starting…")
        return True

    def compute_eigenvalues(self, k: int) -> None:
        if self.can_start:
            pair = self.session.pair
            self._start_job(Job.EIGENVALUES, lambda cancel: self.engine.spectrum(pair.source, pair.target, k, cancel))

    def _start_job(self, job: Job, work: Callable) -> None:
        self._worker = self._start_worker(work, self)
        self.session.begin_job(job)

    def cancel(self) -> None:
        if self._worker is not None:
            self._worker.quit()
            self.session.cancelling()
            self._set_status("cancelling…")

    def after_job(self, action: Callable[[], None]) -> None:
        """Do `action` once the running job has ended (now if there is none)."""
        if self._worker is None:
            action()
        else:
            self._after_job = action

    def _when_idle(self, action: Callable[[], None]) -> None:
        """Do `action` now, or after the running job (which is cancelled) has stopped."""
        running = self._worker is not None
        self.after_job(action)
        if running:
            self.cancel()

    def close(self) -> None:
        self._closed = True
        if self._worker is not None:
            self._worker.quit()
            self._worker.wait(10000)
        self._measures.stop()
        self.engine.close()
        self._stage_clock.stop()

    # ---------------------------------------------------------------- what the job's thread sends
    @_while_open
    def yielded(self, item) -> None:
        if isinstance(item, Stage):
            self._show_stage(item)
        elif isinstance(item, Note):  # about the input: kept in the status bar, not overwritten by the next stage
            self.session.add_note(item.text)
        elif isinstance(item, Spectrum):
            self._spectra[item.k] = item
            self.spectrum_arrived.emit(item)
        elif isinstance(item, IterationState):
            self._add_state(item)
        elif isinstance(item, OperatorsReused):
            self.operators_reused = item

    @_while_open
    def returned(self, value) -> None:
        self.session.job_ended(Outcome.RETURNED)
        if isinstance(value, LoadedMeshes):
            if not self.session.set_pair(value):
                self._spectra.clear()
            self._set_status("ready")
            self.pair_loaded.emit(value)

    @_while_open
    def errored(self, error: BaseException) -> None:
        self.session.job_ended(Outcome.ERRORED)
        job = self.session.job
        message, status = describe_error(error)
        self._set_status(f"{job.value} failed")
        self.error.emit(f"{job.value.capitalize()} failed", message, status)
        if job is Job.RUN:
            self.run_finished.emit("failed")

    @_while_open
    def aborted(self) -> None:
        session = self.session
        session.job_ended(Outcome.CANCELLED)
        if session.job is Job.RUN:
            self._set_status(f"cancelled; showing iteration {session.history[-1].iteration}"
                             if session.run_has_state else "cancelled")
            self.run_finished.emit("cancelled")
        else:
            self._set_status("cancelled")

    @_while_open
    def finished(self) -> None:
        self._worker.wait(5000)  # its thread is quitting: let it end before the worker is dropped
        self._worker = None
        self._stop_stage_clock()  # a job that ends in a stage (the filter plot's eigenvalues) keeps its status
        completed_run = self.session.job is Job.RUN and self.session.completed_run
        self.session.end_job()
        self.progress_changed.emit(1, 1 if completed_run else 0, None if completed_run else "")
        if completed_run:
            final = self.session.history[-1]
            then = f" and the {final.after_iterations}" if final.after_iterations else ""
            self._set_status(f"done: {final.last_iteration} iterations{then} in {final.elapsed:.1f} s, "
                             f"{final.n_landmarks:,} landmarks")
            self.request_measures()
            self.run_finished.emit("finished")
        action, self._after_job = self._after_job, None
        if action is not None:
            action()

    def _add_state(self, state: IterationState) -> None:
        now = self._clock()
        if state.iteration == 0:
            self._first_iteration_at = now
        step = state.after_iterations or f"iteration {state.iteration}/{state.n_iterations}"
        self.progress_changed.emit(max(1, state.n_iterations), state.iteration, step)
        remaining = state.n_iterations - state.iteration
        if state.iteration > 0 and self._first_iteration_at is not None:
            eta = (now - self._first_iteration_at) / state.iteration * remaining
            self._set_status(f"{step}, "
                             f"{state.n_landmarks:,} landmarks; ETA {eta:.0f} s "
                             f"(elapsed {now - self._run_started:.0f} s)")
        else:
            self._set_status(f"initial map ready; {state.n_iterations} iterations to go")
        self.session.add_state(state)

    def spectrum_for(self, k: int) -> Spectrum | None:
        """The eigenvalues for k, or the first k of a larger set already computed."""
        larger = [other for other in self._spectra if other >= k]
        return self._spectra[min(larger)] if larger else None

    # ---------------------------------------------------------------- the status line and its clock
    def _set_status(self, text: str) -> None:
        """A status that is not the stage's own tick stops the stage clock (the first iteration, a
        cancel, a failure: the seconds counted would overwrite them)."""
        self._stop_stage_clock()
        self._announce_status(text)

    def _announce_status(self, text: str) -> None:
        self.status = text
        self.status_changed.emit(text)

    def _show_stage(self, event: Stage) -> None:
        self.progress_changed.emit(1, 0, event.name)  # preprocessing has no measurable fraction
        self._stage = (f"{event.name}: {event.detail}", self._clock() - event.elapsed)
        self.tick_stage()
        self._stage_clock.start()

    def tick_stage(self) -> None:
        """The stage and the job's seconds so far."""
        if self._stage is not None:
            text, started = self._stage
            self._announce_status(f"{text} ({self._clock() - started:.0f} s)")

    def _stop_stage_clock(self) -> None:
        self._stage = None
        self._stage_clock.stop()

    # ---------------------------------------------------------------- measures (errors, distortion)
    def measures_ready(self) -> bool:
        return not self.session.missing_measures()

    def request_measures(self) -> None:
        """Ask for what the display and the accuracy plot need. During a run too: the shown map's,
        and once the initial map's (the reference curve), so that only the last map's are left
        when the run ends."""
        session = self.session
        pair = session.pair
        for kind, key, mapping, cap in session.missing_measures():
            slot = (kind, "comparison" if key == "comparison" else "shown" if key == session.shown else "other")
            if kind == "errors":
                self._measures.request(slot, kind, (session.generation, key, cap is None), pair.target, mapping,
                                       pair.truth, cap)
            else:
                try:
                    params = self._distortion_parameters()
                except GemError:
                    params = GemParameters()
                self._measures.request(slot, kind, (session.generation, key, False), pair.source, pair.target,
                                       mapping, params)

    def request_live_measures(self) -> None:
        """During a job, the measures at most every LIVE_MEASURES_SECONDS (each redraw asks)."""
        if self.session.busy and self._clock() - self._measured_at >= LIVE_MEASURES_SECONDS:
            self._measured_at = self._clock()
            self.request_measures()

    @_while_open
    def measured(self, kind: str, key, values) -> None:
        generation, index, complete = key
        if isinstance(values, BaseException):
            if generation == self.session.generation:
                self.error.emit(f"{kind.capitalize()} not computed", describe_error(values)[0], 2)
            return
        self.session.set_measure(kind, generation, index, values, complete)

    def _session_changed(self, change: Change) -> None:
        if change is Change.TRUTH:
            self._measures.discard_pending()  # errors still being computed belong to the old truth
        if not self.session.busy:  # during a run the redraws ask for them; when a job ends, for its last map
            self.request_measures()
