"""The viewer's Controller without Qt or a display: the jobs' lifecycle, the stage clock and the
measures asked for, driven with the real engine (in this thread) on the bundled sample pair."""

import re
from dataclasses import replace

import numpy as np
import pytest

from gem_viewer.app.controller import LIVE_MEASURES_SECONDS, Controller
from gem_viewer.app.engine_host import ThreadEngine
from gem_viewer.app.jobs import PairSpec, drive
from gem_viewer.app.session import Job, Outcome, Session, opened_map_state
from gem_viewer.engine.gem import Stage
from gem_viewer.engine.params import GemParameters
from gem_viewer.samples import sample_pair

QUICK = GemParameters.preset("isometric", k=30, iterations=1)


class Workers:
    """Starts the controller's jobs as worker.start_worker does, but runs each one, in this
    thread, when the test calls `run()` (as the GUI thread receives a worker's signals later)."""

    def __init__(self):
        self.job = None
        self._stop = False

    def __call__(self, work, handlers):
        self.job, self._stop = (work, handlers), False
        return self

    def quit(self) -> None:
        self._stop = True

    def wait(self, milliseconds: int) -> bool:
        return True

    def run(self) -> None:
        (work, handlers), self.job = self.job, None
        drive(work, lambda: self._stop, handlers)


class Measures:
    def __init__(self):
        self.requests, self.discarded = [], 0

    def request(self, slot, kind, key, *arguments) -> None:
        self.requests.append((slot, kind, key))

    def discard_pending(self) -> None:
        self.discarded += 1

    def stop(self) -> None:
        pass


class Timer:
    active = False

    def start(self) -> None:
        self.active = True

    def stop(self) -> None:
        self.active = False


class Clock:
    now = 100.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture(scope="module")
def engine():
    """One engine for the module: it keeps the sample pair's operators between runs, as in the viewer."""
    engine = ThreadEngine()
    yield engine
    engine.close()


@pytest.fixture()
def viewer(engine):
    """A controller on a session, with what it records: statuses, runs finished, errors."""
    workers, measures, timer, clock = Workers(), Measures(), Timer(), Clock()
    controller = Controller(Session(), engine, workers, measures, timer, lambda: QUICK, clock)
    heard = {"status": [], "finished": [], "errors": [], "loaded": []}
    controller.status_changed.connect(heard["status"].append)
    controller.run_finished.connect(heard["finished"].append)
    controller.error.connect(lambda *error: heard["errors"].append(error))
    controller.pair_loaded.connect(heard["loaded"].append)
    return controller, workers, measures, timer, clock, heard


def _open_sample(controller, workers):
    pair = sample_pair("creature")
    controller.open_pair(PairSpec(pair.source, pair.target, "identity"))
    assert controller.session.job is Job.LOADING
    workers.run()


def test_a_run_that_settles_its_map_says_so_in_its_progress_and_at_its_end(viewer):
    controller, workers, _, _, _, heard = viewer
    _open_sample(controller, workers)
    params = GemParameters.preset("rigid-landmarks", two_hop_rounds=2, iterations=1)
    assert controller.start_run(params)
    workers.run()
    final = controller.session.history[-1]
    assert final.after_iterations == "settled map"
    assert any(text.startswith("settled map, ") for text in heard["status"])
    assert heard["status"][-1] == (f"done: 3 iterations and the settled map in {final.elapsed:.1f} s, "
                                   f"{final.n_landmarks:,} landmarks")


def test_a_loaded_pair_then_a_run_are_followed_to_their_end(viewer):
    controller, workers, measures, timer, _, heard = viewer
    _open_sample(controller, workers)
    session = controller.session
    assert session.pair.source.n_vertices == 3298 and not session.busy
    assert [loaded.source for loaded in heard["loaded"]] == [session.pair.source] and heard["status"][-1] == "ready"
    assert controller.start_run(QUICK) and session.job is Job.RUN and heard["status"][-1] == "starting…"
    assert not controller.start_run(QUICK)  # one job at a time
    workers.run()
    assert [state.iteration for state in session.history] == [0, 1] and not session.busy
    assert heard["finished"] == ["finished"] and not timer.active
    iterations = [text for text in heard["status"] if text.startswith(("initial map ready", "iteration"))]
    assert iterations[0] == "initial map ready; 1 iterations to go"
    assert re.fullmatch(r"iteration 1/1, [\d,]+ landmarks; ETA 0 s \(elapsed 0 s\)", iterations[-1])
    final = session.history[-1]
    assert heard["status"][-1] == (f"done: 1 iterations in {final.elapsed:.1f} s, "
                                   f"{final.n_landmarks:,} landmarks")
    # The run's end asks for the shown map's errors all the way (for its mean) and the initial map's.
    asked = {(slot, key[1], key[2]) for slot, kind, key in measures.requests if key[0] == session.generation}
    assert {(("errors", "shown"), 1, True), (("errors", "other"), 0, False)} <= asked
    # The run's spectral step sent its eigenvalues: the filter plot's for this k and any smaller one.
    spectrum = controller.spectrum_for(QUICK.k)
    assert spectrum.k == QUICK.k and len(spectrum.source_values) == QUICK.k
    assert controller.spectrum_for(QUICK.k - 10) is spectrum and controller.spectrum_for(QUICK.k + 1) is None


def test_a_cancelled_run_keeps_its_last_iteration_and_says_so(viewer):
    controller, workers, _, _, _, heard = viewer
    _open_sample(controller, workers)
    controller.status_changed.connect(lambda text: controller.cancel() if text.startswith("iteration 1/") else None)
    controller.start_run(replace(QUICK, iterations=50))
    workers.run()
    session = controller.session
    assert [state.iteration for state in session.history] == [0, 1]
    assert session.outcome is Outcome.CANCELLED and not session.busy
    assert heard["finished"] == ["cancelled"] and heard["status"][-1] == "cancelled; showing iteration 1"


def test_a_failed_run_is_reported_and_leaves_the_shown_map(viewer):
    controller, workers, _, _, _, heard = viewer
    _open_sample(controller, workers)
    controller.start_run(replace(QUICK, k=5000))
    workers.run()
    assert heard["finished"] == ["failed"] and heard["status"][-1] == "run failed"
    [(title, message, status)] = heard["errors"]
    assert title == "Run failed" and "5000" in message and status == 2
    assert controller.session.history == []


def test_a_pair_opened_during_a_job_waits_for_it_to_stop(viewer):
    controller, workers, _, _, _, heard = viewer
    _open_sample(controller, workers)
    controller.start_run(replace(QUICK, iterations=50))
    pair = sample_pair("creature")
    controller.open_pair(PairSpec(pair.source, pair.target))  # no ground truth this time
    assert heard["status"][-1] == "cancelling…" and controller.session.job is Job.RUN
    workers.run()  # the run stops at once, and the loading starts
    assert heard["finished"] == ["cancelled"] and controller.session.job is Job.LOADING
    workers.run()
    assert len(heard["loaded"]) == 2 and controller.session.pair.truth is None


def test_the_stage_clock_counts_a_stages_seconds_until_another_status_comes(viewer):
    controller, _, _, timer, clock, heard = viewer
    controller.yielded(Stage("eigenvectors", "30 eigenvectors of the source", 2.0))
    assert heard["status"][-1] == "eigenvectors: 30 eigenvectors of the source (2 s)" and timer.active
    clock.now += 3.4
    controller.tick_stage()
    assert heard["status"][-1] == "eigenvectors: 30 eigenvectors of the source (5 s)"
    controller.yielded(opened_map_state(np.arange(5)))  # the first iteration takes the label
    assert heard["status"][-1] == "initial map ready; 0 iterations to go" and not timer.active
    controller.tick_stage()  # a tick already on its way changes nothing
    assert heard["status"][-1] == "initial map ready; 0 iterations to go"


def test_measures_follow_the_display_a_run_and_the_answers_generation(viewer):
    controller, workers, measures, _, clock, heard = viewer
    _open_sample(controller, workers)
    session = controller.session
    controller.start_run(QUICK)
    workers.run()
    assert controller.measures_ready() is False  # asked for, not answered yet
    kinds = lambda: {kind for _, kind, _ in measures.requests}  # noqa: E731
    assert kinds() == {"errors"}
    session.display = "distortion"
    controller.request_measures()
    assert kinds() == {"errors", "distortion"}
    for kind, key, mapping, _ in session.missing_measures():
        controller.measured(kind, (session.generation, key, True), np.zeros(len(mapping)))
    assert controller.measures_ready()
    controller.measured("errors", (session.generation - 1, 0, True), ValueError("late"))
    assert heard["errors"] == []  # a failure about a map no longer shown is not reported
    controller.measured("distortion", (session.generation, 1, False), ValueError("no memory"))
    assert heard["errors"] == [("Distortion not computed", "internal error (ValueError: no memory); please report it",
                                2)]
    # During a run, each redraw asks again at most every LIVE_MEASURES_SECONDS.
    session.begin_job(Job.RUN)
    asked = len(measures.requests)
    session.errors.clear()
    controller.request_live_measures()
    controller.request_live_measures()
    clock.now += LIVE_MEASURES_SECONDS
    controller.request_live_measures()
    assert len(measures.requests) - asked == 2 * len(session.missing_measures())
    session.end_job()


def test_answers_queued_before_the_window_closed_change_nothing_after(viewer):
    """The measure thread's and the worker's last signals can be delivered after closeEvent: once
    closed, the controller drops them (the window's timers are gone by then)."""
    controller, workers, measures, timer, _, heard = viewer
    _open_sample(controller, workers)
    session = controller.session
    changes = []
    session.observe(changes.append)
    controller.close()
    controller.measured("errors", (session.generation, "shown", True), np.zeros(session.pair.source.n_vertices))
    controller.errored(ValueError("late"))
    assert changes == [] and session.errors == {} and heard["errors"] == []
