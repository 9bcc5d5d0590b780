"""Soak test: many random runs through the engine, then run/cancel/re-run cycles through the app.

    python benchmarks/soak.py engine [--runs 50] [--root ../shared/datasets]
    xvfb-run -a python benchmarks/soak.py app [--cycles 20]

engine: random pairs (the bundled samples, and dataset pairs when the datasets are there)
with random valid parameters, all in one process, so that a leak shows as growing memory;
reports failures (anything but a completed run), peak RSS and its growth.
app: one window on the sample pair; each cycle starts a run with random parameters and
either cancels it after a random delay or lets it finish, then checks that the window
holds a complete map; reports failures and the memory of the window's process and of
its engine process across the cycles.
"""

from __future__ import annotations

import argparse
import os
import random
import statistics
import sys
import time
import traceback
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def rss_mb(pid: int | str = "self") -> float:
    with open(f"/proc/{pid}/status") as stream:
        for line in stream:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def children(pid: int) -> list[int]:
    found = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        found += [int(child) for child in text]
    return found


def candidate_pairs(root: Path) -> list[tuple[Path, Path]]:
    from gem_viewer.samples import SAMPLE_PAIRS

    pairs = [(pair.source, pair.target) for pair in SAMPLE_PAIRS.values()]
    pairs.append((SAMPLE_PAIRS["creature"].target, SAMPLE_PAIRS["creature-glued"].source))  # larger source
    datasets = [("FAUST", "tr_reg_000.off", "tr_reg_001.off"), ("FAUST", "tr_reg_003.ply", "tr_reg_004.off"),
                ("TOSCA", "wolf0.off", "wolf2.off"), ("TOPKIDS", "kid05.off", "kid00.off"),
                ("SCAPE", "mesh004.off", "mesh005.off")]
    for folder, source, target in datasets:
        if (root / folder / source).exists() and (root / folder / target).exists():
            pairs.append((root / folder / source, root / folder / target))
    return pairs


def random_parameters(rng: random.Random, smaller: int):
    from gem_viewer.engine.params import GemParameters

    preset = rng.choice(["isometric", "non-isometric"])
    thresholds = rng.choice([None, (100.0,), tuple(sorted((round(rng.uniform(0.1, 0.6), 3) for _ in range(rng.randint(1, 6))),
                                                          reverse=True))])
    return GemParameters.preset(preset, k=rng.randint(2, min(300, smaller - 1)), e=round(rng.uniform(0.3, 12), 2),
                                iterations=rng.randint(0, 8), thresholds=thresholds,
                                source_ball=rng.randint(5, 40), target_ball=rng.randint(20, 150))


def soak_engine(runs: int, root: Path | None, seed: int) -> int:
    import numpy as np

    from gem_viewer.bench.datasets import default_root
    from gem_viewer.engine.gem import IterationState, run_gem
    from gem_viewer.engine.mesh import load_mesh
    from gem_viewer.engine.shape import Shape

    rng = random.Random(seed)
    pairs = candidate_pairs(root or default_root() or Path("absent"))
    print(f"{len(pairs)} candidate pairs: {', '.join(f'{a.stem}->{b.stem}' for a, b in pairs)}", flush=True)
    shapes: dict[Path, Shape] = {}
    failures, memory = [], []
    started = time.perf_counter()
    for run in range(runs):
        source_path, target_path = rng.choice(pairs)
        for path in (source_path, target_path):
            if path not in shapes:
                shapes[path] = Shape(load_mesh(path), cache_dir=None)
        source, target = shapes[source_path], shapes[target_path]
        params = random_parameters(rng, min(source.n_vertices, target.n_vertices))
        try:
            final = None
            for event in run_gem(source, target, params):
                if isinstance(event, IterationState):
                    final = event
            mapping = final.correspondence
            assert mapping.shape == (source.n_vertices,) and mapping.min() >= 0 and mapping.max() < target.n_vertices
            if source.n_vertices <= target.n_vertices:
                assert len(np.unique(mapping)) == len(mapping), "the map is not injective"
        except Exception as error:
            failures.append(f"run {run}: {source_path.name} -> {target_path.name} {params}: "
                            f"{type(error).__name__}: {error}\n{traceback.format_exc(limit=3)}")
        # Shapes keep their operators on purpose (that is the cache); forget them now and then
        # so that growth from a leak and growth from the cache can be told apart.
        if len(shapes) > 4:
            shapes.clear()
        memory.append(rss_mb())
        print(f"run {run + 1}/{runs}: {source_path.name} -> {target_path.name}, k={params.k}, "
              f"iterations={params.iterations}, rss {memory[-1]:.0f} MB", flush=True)
    print(f"\nengine soak: {runs} runs in {time.perf_counter() - started:.0f} s, {len(failures)} failures; "
          f"rss after run 5 {memory[min(4, len(memory) - 1)]:.0f} MB, peak {max(memory):.0f} MB, "
          f"last {memory[-1]:.0f} MB")
    for failure in failures:
        print(failure)
    return 1 if failures else 0


def soak_app(cycles: int, seed: int) -> int:
    from PyQt5 import QtCore, QtWidgets

    from gem_viewer.app.jobs import PairSpec
    from gem_viewer.app.window import MainWindow
    from gem_viewer.engine.params import GemParameters
    from gem_viewer.samples import sample_pair

    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication(sys.argv[:1])
    rng = random.Random(seed)
    window = MainWindow()
    window.resize(1400, 860)
    window.show()
    pair = sample_pair("creature")
    window.open_pair(PairSpec(pair.source, pair.target, "identity"))
    outcome: list[str] = []
    window.run_finished.connect(outcome.append)

    def wait(condition, seconds: float) -> bool:
        deadline = time.perf_counter() + seconds
        while not condition():
            if time.perf_counter() > deadline:
                return False
            app.processEvents()
            time.sleep(0.005)
        return True

    failures, memory, cancel_seconds = [], [], []
    wait(lambda: window.pair is not None and not window.busy, 60)
    for cycle in range(cycles):
        params = GemParameters.preset("isometric", k=rng.choice([20, 50, 100, 200]), iterations=rng.randint(2, 8),
                                      e=rng.choice([10.0, 2.0, 0.7]))
        outcome.clear()
        cancel_after = rng.choice([None, 0.2, 1.0, 3.0])
        if not window.start_run(params):
            failures.append(f"cycle {cycle + 1}: the window refused to start a run")
            continue
        if cancel_after is not None:
            wait(lambda: False, cancel_after)
            window.cancel()
        cancel_started = time.perf_counter()
        if not wait(lambda: bool(outcome) and not window.busy, 120):
            failures.append(f"cycle {cycle + 1}: the run did not end")
            continue
        ended = outcome[-1]
        if cancel_after is not None and ended == "cancelled":
            cancel_seconds.append(time.perf_counter() - cancel_started)
            if cancel_seconds[-1] > 1.0:
                failures.append(f"cycle {cycle + 1}: cancel took {cancel_seconds[-1]:.2f} s")
        if ended == "failed" or (cancel_after is None and ended != "finished"):
            failures.append(f"cycle {cycle + 1}: run ended '{ended}'")
        if window.history and window.history[-1].correspondence.shape != (window.pair.source.n_vertices,):
            failures.append(f"cycle {cycle + 1}: the shown map is incomplete")
        engine = sum(rss_mb(child) for child in children(os.getpid()))
        memory.append((rss_mb(), engine))
        print(f"cycle {cycle + 1}/{cycles}: {ended}{'' if cancel_after is None else f' (cancel at {cancel_after} s)'}"
              f", window {memory[-1][0]:.0f} MB, engine processes {memory[-1][1]:.0f} MB", flush=True)
    window.close()
    app.processEvents()
    first, last = memory[min(2, len(memory) - 1)], memory[-1]
    print(f"\napp soak: {cycles} cycles, {len(failures)} failures; window process {first[0]:.0f} -> {last[0]:.0f} MB "
          f"(from cycle 3), engine processes {first[1]:.0f} -> {last[1]:.0f} MB, peak window "
          f"{max(m[0] for m in memory):.0f} MB")
    if cancel_seconds:
        print(f"cancel to idle: median {statistics.median(cancel_seconds):.2f} s, longest {max(cancel_seconds):.2f} s "
              f"over {len(cancel_seconds)} cancels")
    for failure in failures:
        print(failure)
    return 1 if failures else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("part", choices=["engine", "app"])
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--cycles", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--root", type=Path, default=None, help="dataset root (default: as gem-bench finds it)")
    args = parser.parse_args()
    print(f"load average at the start: {os.getloadavg()[0]:.2f}", flush=True)
    code = soak_engine(args.runs, args.root, args.seed) if args.part == "engine" else soak_app(args.cycles, args.seed)
    print(f"load average at the end: {os.getloadavg()[0]:.2f}")
    return code


if __name__ == "__main__":
    # The app runs its engine in a child process (multiprocessing, spawn): keep the guard.
    sys.exit(main())
