"""The viewer's per-iteration cost on the 50k-vertex pair, without running the engine (issue 11).

bench_app.py measures a whole run, minutes of engine work at 50k vertices; this measures
only what the window does with each state, so that a change to the drawing can be timed
in seconds. The pair is bench_app's subdivided SCAPE mesh000/001; the states are made up,
deterministically: landmarks grow from 10% to 85% of the vertices (what a real run shows),
each map is the identity with a shrinking fraction of vertices sent elsewhere.

- update: one state shown, drawn and rendered synchronously (as bench_app's update);
- render: one synchronous render of both views, unchanged;
- stall: the states arrive as a run's do (through the window's `_add_state`, STATE_GAP_MS
  apart) while a 10 ms QTimer ticks; the longest gap beyond its period.

    xvfb-run -a -s "-screen 0 1600x1000x24" .venv/bin/python benchmarks/bench_view_update.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_app import StallMeter, subdivided_pair, timed_update, wait  # noqa: E402

N_STATES = 8
STATE_GAP_MS = 300


def made_up_states(n: int, n_states: int) -> list:
    from gem_viewer.engine.gem import IterationState

    rng = np.random.default_rng(0)
    order = rng.permutation(n)  # landmarks join in this order, so that each iteration keeps most of the last
    states = []
    for iteration in range(n_states):
        landmarks = np.zeros(n, dtype=bool)
        landmarks[order[:int(n * (0.10 + 0.75 * iteration / (n_states - 1)))]] = True
        correspondence = np.arange(n)
        wrong = rng.random(n) < 0.5 * (1 - iteration / n_states)
        correspondence[wrong] = rng.integers(0, n, int(wrong.sum()))
        states.append(IterationState(iteration, n_states - 1, correspondence, np.zeros(n, dtype=bool), landmarks,
                                     np.full(n, np.nan), threshold=0.5 if iteration else None))
    return states


def feed(window, states) -> None:
    window.session.begin_run(window.parameters.parameters())
    for state in states:
        window._add_state(state)


def timed_updates(app, window, repeats: int) -> tuple[list[float], list[float]]:
    updates, renders = [], []
    for _ in range(repeats):
        for iteration in range(len(window.history)):
            updates.append(timed_update(window, iteration))
            app.processEvents()
            begin = time.perf_counter()
            window.views.request_render(window.views.source, window.views.target)
            window.views.render_now()
            renders.append(time.perf_counter() - begin)
    return updates, renders


def live_stall(app, window, states) -> float:
    """Longest event-loop stall while the states arrive one by one, as during a run."""
    from PyQt5 import QtCore

    window.session.begin_run(window.parameters.parameters())
    pending = list(states)
    meter = StallMeter(window)
    arrivals = QtCore.QTimer(interval=STATE_GAP_MS)
    arrivals.timeout.connect(lambda: window._add_state(pending.pop(0)) if pending else arrivals.stop())
    meter.start()
    arrivals.start()
    wait(app, lambda: not pending and not window.redraw_timer.isActive(), 60)
    deadline = time.perf_counter() + 0.5  # the last redraw's render
    wait(app, lambda: time.perf_counter() > deadline, 5)
    meter.stop()
    return meter.longest


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--display", default="colour", help="the display shown (a DISPLAYS key)")
    args = parser.parse_args(argv)

    from PyQt5 import QtWidgets

    from gem_viewer.app.jobs import PairSpec
    from gem_viewer.app.window import MainWindow

    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])
    with tempfile.TemporaryDirectory() as folder:
        source, target = subdivided_pair(Path(folder))
        window = MainWindow(engine="thread")
        window.resize(1600, 960)
        window.show()
        window.open_pair(PairSpec(source, target, "identity"))
        wait(app, lambda: window.pair is not None and not window.busy, 300)
    states = made_up_states(window.pair.source.n_vertices, N_STATES)
    window.set_display(args.display)
    feed(window, states)
    updates, renders = timed_updates(app, window, args.repeats)
    stalls = [live_stall(app, window, states) for _ in range(args.repeats)]
    window.close()
    ms = lambda values: f"{1000 * statistics.median(values):.0f} / {1000 * max(values):.0f}"  # noqa: E731
    load = os.getloadavg()[0]
    print(f"{window.pair.source.n_vertices:,} vertices, display {args.display}, {args.repeats} repeats of "
          f"{N_STATES} states; load average {load:.1f} on {os.cpu_count()} cores")
    print(f"update ms (median / max): {ms(updates)}; render ms: {ms(renders)}; "
          f"live stall ms (median / max of repeats): {ms(stalls)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
