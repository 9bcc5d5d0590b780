"""How responsive gem-viewer stays on real meshes: per-iteration view update and longest GUI stall.

Pairs: SCAPE mesh000 -> mesh001 (12.5k vertices, identity ground truth) and the same two
meshes subdivided once by trimesh (same connectivity, so the same subdivision and the
identity still holds: ~50k vertices). The datasets are licensed: they are read in place
and the subdivided copies live in a temporary folder that is deleted afterwards.

Per run (the window as a user has it, under Xvfb):
- stall: a QTimer asks for a tick every 10 ms during the whole run (preprocessing
  included); the longest gap between two ticks, minus the 10 ms, is the longest time the
  event loop could not react. The stage running at that moment is recorded.
- update: after the run, each iteration is drawn again (colours, landmark points,
  labels) and rendered synchronously; the time of that, per iteration.
Medians over the runs are printed as a table (and per run with --verbose).

    xvfb-run -a -s "-screen 0 1600x1000x24" .venv/bin/python benchmarks/bench_app.py [--runs 3]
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

from results_file import write_newest_first

REPO = Path(__file__).resolve().parents[1]
DATASETS = Path(os.environ.get("GEM_VIEWER_DATASETS", REPO.parent / "shared" / "datasets"))
TICK_MS = 10


def subdivided_pair(folder: Path) -> tuple[Path, Path]:
    """Both SCAPE meshes subdivided once (midpoint subdivision depends on the faces only,
    which the two share, so vertex i still corresponds to vertex i)."""
    import trimesh

    from gem_viewer.engine.mesh import load_mesh

    paths = []
    for name in ("mesh000", "mesh001"):
        mesh = load_mesh(DATASETS / "SCAPE" / f"{name}.off")
        vertices, faces = trimesh.remesh.subdivide(mesh.vertices, mesh.faces)
        path = folder / f"{name}_subdivided.off"
        with open(path, "w") as stream:
            stream.write(f"OFF\n{len(vertices)} {len(faces)} 0\n")
            np.savetxt(stream, vertices, fmt="%.9g")
            np.savetxt(stream, np.column_stack([np.full(len(faces), 3), faces]), fmt="%d")
        paths.append(path)
    return paths[0], paths[1]


class StallMeter:
    """Records the gaps between ticks of a 10 ms QTimer, with what the window was doing."""

    def __init__(self, window):
        from PyQt5 import QtCore

        self.window = window
        self.timer = QtCore.QTimer(interval=TICK_MS)
        self.timer.timeout.connect(self._tick)
        self.longest = 0.0
        self.during = ""
        self._last = None

    def start(self) -> None:
        self._last = time.perf_counter()
        self.timer.start()

    def stop(self) -> None:
        self.timer.stop()

    def _tick(self) -> None:
        now = time.perf_counter()
        stall = now - self._last - TICK_MS / 1000
        if stall > self.longest:
            self.longest, self.during = stall, self.window.stage_label.text().split(" (")[0]
        self._last = now


def wait(app, condition, timeout: float) -> None:
    deadline = time.perf_counter() + timeout
    while not condition():
        if time.perf_counter() > deadline:
            raise TimeoutError("timed out")
        app.processEvents()
        time.sleep(0.002)


def timed_update(window, iteration: int) -> float:
    """Seconds to show, draw and render one iteration."""
    begin = time.perf_counter()
    window.show_iteration(iteration)
    window.redraw_timer.stop()
    window._redraw()
    window.views.render_now()
    return time.perf_counter() - begin


def cancel_latency(app, window, params) -> float:
    """Seconds from Cancel, pressed during iteration 2 of a run, to the window being idle again."""
    window.start_run(params)
    wait(app, lambda: len(window.history) >= 2 and window.session.run_has_state, 3600)
    started = time.perf_counter()
    window.cancel()
    wait(app, lambda: not window.busy, 600)
    return time.perf_counter() - started


def measure(app, source: Path, target: Path, params, runs: int, verbose: bool, engine: str) -> dict:
    from PyQt5 import QtCore

    from gem_viewer.app.jobs import PairSpec
    from gem_viewer.app.window import MainWindow

    window = MainWindow(engine=engine)
    window.resize(1600, 960)
    window.show()
    window.open_pair(PairSpec(source, target, "identity"))
    wait(app, lambda: window.pair is not None and not window.busy, 300)
    results = []
    for run in range(runs):
        meter = StallMeter(window)
        meter.start()
        started = time.perf_counter()
        window.start_run(params)
        wait(app, lambda: not window.busy, 3600)
        seconds = time.perf_counter() - started
        meter.stop()
        updates = [timed_update(window, iteration) for iteration in range(len(window.history))]
        accuracy = window.session.exact[-1]
        result = {"seconds": seconds, "stall_ms": 1000 * meter.longest, "stall_during": meter.during,
                  "update_ms": 1000 * statistics.median(updates), "update_max_ms": 1000 * max(updates),
                  "cancel_s": cancel_latency(app, window, params), "accuracy": accuracy}
        results.append(result)
        if verbose:
            print(f"  run {run + 1}: {result}", file=sys.stderr)
    window.close()
    # Deleted by Qt now: left to Python's garbage collector, its VTK views were freed in the
    # middle of the next pair's loading (a segmentation fault).
    window.deleteLater()
    QtCore.QCoreApplication.sendPostedEvents(None, QtCore.QEvent.DeferredDelete)
    worst = max(results, key=lambda r: r["stall_ms"])
    summary = {key: statistics.median(r[key] for r in results) for key in results[0] if key != "stall_during"}
    # The window keeps the pair's operators: only its first run computes them (the others are
    # a user's reruns with other parameters), so the seconds are given apart.
    reruns = [r["seconds"] for r in results[1:]]
    return {**summary, "first_run_s": results[0]["seconds"], "rerun_s": statistics.median(reruns) if reruns else None,
            "worst_stall_ms": worst["stall_ms"], "worst_stall_during": worst["stall_during"]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--pairs", default="scape,scape-50k", help="comma-separated: scape, scape-50k")
    parser.add_argument("--k", type=int, default=500)
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--engine", choices=("process", "thread"), default="process",
                        help="where the engine runs (the app's default: a child process)")
    parser.add_argument("--verbose", action="store_true")
    args = parser.parse_args(argv)
    if not (DATASETS / "SCAPE" / "mesh000.off").exists():
        print(f"SCAPE not found under {DATASETS}", file=sys.stderr)
        return 2

    from PyQt5 import QtWidgets

    from gem_viewer.engine.params import GemParameters

    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])
    params = GemParameters.preset("isometric", k=args.k, iterations=args.iterations)
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        os.environ.setdefault("GEM_VIEWER_CACHE", str(Path(folder) / "cache"))
        for name in args.pairs.split(","):
            if name == "scape":
                source, target = DATASETS / "SCAPE" / "mesh000.off", DATASETS / "SCAPE" / "mesh001.off"
            elif name == "scape-50k":
                source, target = subdivided_pair(Path(folder))
            else:
                parser.error(f"unknown pair {name}")
            from gem_viewer.engine.mesh import load_mesh

            n = load_mesh(source).n_vertices
            print(f"{name}: {n} vertices, {args.runs} runs", file=sys.stderr)
            rows.append((name, n, measure(app, source, target, params, args.runs, args.verbose, args.engine)))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines = [f"engine in a {args.engine}; k = {args.k}, {args.iterations} iterations; medians of {args.runs} runs; "
             f"load average {load:.1f} on {os.cpu_count()} cores at the end, {time.strftime('%Y-%m-%d %H:%M')}",
             f"(stall: longest gap of a {TICK_MS} ms QTimer during a run, beyond its period; update: one iteration "
             "redrawn and rendered; cancel: Cancel during iteration 2 until idle)", "",
             "| pair | vertices | first run s (cold) | rerun s | view update ms (median / max) "
             "| longest stall ms (median / worst run) | worst stall during | cancel s | exact |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, n, r in rows:
        rerun = "—" if r["rerun_s"] is None else f"{r['rerun_s']:.1f}"
        lines.append(f"| {name} | {n:,} | {r['first_run_s']:.1f} | {rerun} | {r['update_ms']:.0f} / {r['update_max_ms']:.0f} | "
                     f"{r['stall_ms']:.0f} / {r['worst_stall_ms']:.0f} | {r['worst_stall_during']} | "
                     f"{r['cancel_s']:.2f} | {100 * r['accuracy']:.1f}% |")
    print("\n" + "\n".join(lines))
    write_newest_first(REPO / "benchmarks" / "results" / "app.md", "# Viewer responsiveness (benchmarks/bench_app.py)\n",
                       "\n" + "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
