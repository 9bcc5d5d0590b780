"""Speed and memory of the engine on real data (issues: engine acceptance, 11).

Each measurement runs `gem-match` in a fresh process and reads its JSON report
(seconds per phase, peak RSS). "cold" starts from an empty eigenpair cache, "warm"
reuses the cache of the cold run. The pairs are held-out ones, not the consecutive
dev pairs, whose runs are cheaper than typical. `zoomout` times pyFM's ZoomOut (from
the SHOT map, as gem-bench runs it) on the SCAPE pair in a fresh process, the peer
2D-GEM is compared with. Also times the greedy matcher against the plain sort-everything
reference at n = 10k on SHOT scores.

    python benchmarks/bench_engine.py [--root ../shared/datasets] [--runs 3] [--only scape,scape-default,topkids,cat,zoomout,greedy]
                                     [--no-warm] [--out benchmarks/results/engine.md]

Prints each line as it is measured (with issue 11's target beside it) and puts them all at the
top of benchmarks/results/engine.md, above the earlier runs.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from results_file import write_newest_first

REPO = Path(__file__).resolve().parents[1]
LINES: list[str] = []
MEDIAN_COLD_WALL: dict[str, float] = {}
MEDIAN_COLD_ENGINE: dict[str, float] = {}  # preprocess + iterations: what ZoomOut's seconds count on its side


def report(line: str) -> None:
    print(line, flush=True)
    LINES.append(line)

CASES = {
    "scape": ("SCAPE/mesh004.off", "SCAPE/mesh027.off", ["--preset", "isometric", "--gt", "identity"]),
    "scape-default": ("SCAPE/mesh004.off", "SCAPE/mesh027.off", ["--gt", "identity"]),  # rigid-landmarks
    "topkids": ("TOPKIDS/kid07.off", "TOPKIDS/kid00.off", ["--preset", "non-isometric", "--gt-refs", "TOPKIDS/kid07_ref.txt"]),
    "cat": ("TOSCA/cat0.off", "TOSCA/cat3.off", ["--preset", "isometric", "--gt", "identity"]),
}
ZOOMOUT_CASE = "scape"
# Issue 11's targets for a cold run, seconds (the default preset's SCAPE pair has the same target).
TARGET_SECONDS = {"scape": 25, "scape-default": 25, "topkids": 8, "cat": 60}
ZOOMOUT_TARGET_RATIO = 15


def run_match(root: Path, case: str, cache: Path) -> dict:
    source, target, options = CASES[case]
    options = [str(root / o) if o.endswith("_ref.txt") else o for o in options]
    with tempfile.TemporaryDirectory() as scratch:
        report = Path(scratch) / "report.json"
        command = [sys.executable, "-m", "gem_viewer.cli.match", str(root / source), str(root / target),
                   "-o", str(Path(scratch) / "map.npy"), "--report", str(report), "--quiet", *options]
        started = time.perf_counter()
        subprocess.run(command, check=True, env={**os.environ, "GEM_VIEWER_CACHE": str(cache)})
        wall = time.perf_counter() - started
        data = json.loads(report.read_text())
    return {"wall": wall, **data["seconds"], "peak_mb": data["peak_memory_mb"],
            "accuracy": data["evaluation"]["accuracy_at_0"] if data["evaluation"] else None}


def bench_case(root: Path, case: str, runs: int, warm: bool) -> None:
    rows = {"cold": [], "warm": []} if warm else {"cold": []}
    for _ in range(runs):
        with tempfile.TemporaryDirectory() as cache:
            for results in rows.values():
                results.append(run_match(root, case, Path(cache)))
    source, target, _ = CASES[case]
    for mode, results in rows.items():
        median = {key: statistics.median(r[key] for r in results) for key in ("wall", "preprocess", "iterations", "peak_mb")}
        if mode == "cold":
            MEDIAN_COLD_WALL[case] = median["wall"]
            MEDIAN_COLD_ENGINE[case] = statistics.median(r["preprocess"] + r["iterations"] for r in results)
        report(f"{case:8s} {Path(source).stem}->{Path(target).stem} {mode:5s} wall {median['wall']:6.1f}s  preprocess {median['preprocess']:6.1f}s  "
              f"iterations {median['iterations']:5.1f}s  peak {median['peak_mb']:6.0f} MB  "
              f"target {'<= ' + str(TARGET_SECONDS[case]) + 's cold' if mode == 'cold' else '-'}  "
              f"accuracy@0 {results[0]['accuracy'] * 100:5.1f}%  (median of {len(results)}; "
              "walls " + ", ".join(f"{r['wall']:.1f}" for r in results) + ")")


def zoomout_once(root: Path) -> dict:
    """pyFM's ZoomOut on the SCAPE pair, in this process (run fresh by `bench_zoomout`)."""
    import numpy as np

    from gem_viewer.bench.methods import run_shot, run_zoomout
    from gem_viewer.engine.mesh import load_mesh
    from gem_viewer.engine.params import GemParameters
    from gem_viewer.engine.shape import Shape

    source, target, _ = CASES[ZOOMOUT_CASE]
    shapes = Shape(load_mesh(root / source), cache_dir=None), Shape(load_mesh(root / target), cache_dir=None)
    shot = run_shot(*shapes, GemParameters.preset("isometric"), False, lambda: 0.0)["shot"]
    output = run_zoomout(*shapes, shot.correspondence, shot.seconds, lambda: 0.0)
    return {"seconds": output.seconds,
            "accuracy": float(np.mean(output.correspondence == np.arange(shapes[0].n_vertices)))}


def bench_zoomout(root: Path, runs: int) -> None:
    command = [sys.executable, __file__, "--root", str(root), "--zoomout-once"]
    results = [json.loads(subprocess.run(command, check=True, capture_output=True, text=True).stdout)
               for _ in range(runs)]
    seconds = statistics.median(r["seconds"] for r in results)
    source, target, _ = CASES[ZOOMOUT_CASE]
    # ZoomOut's seconds are the SHOT map's and its own: no process start, mesh loading or
    # evaluation, which a cold wall includes; both ratios are given.
    ratio = "".join(f", {seconds / wall:.1f}x the cold wall of {case} and {seconds / MEDIAN_COLD_ENGINE[case]:.1f}x "
                    f"its preprocessing + iterations (target >= {ZOOMOUT_TARGET_RATIO}x)"
                    for case, wall in MEDIAN_COLD_WALL.items() if CASES[case][:2] == (source, target))
    report(f"zoomout  {Path(source).stem}->{Path(target).stem}: {seconds:6.1f}s (SHOT map included), accuracy@0 "
           f"{results[0]['accuracy'] * 100:5.1f}%  (median of {len(results)}; "
           + ", ".join(f"{r['seconds']:.1f}" for r in results) + f"){ratio}")


def bench_greedy(root: Path, runs: int) -> None:
    import numpy as np

    from gem_viewer.engine.matching import exact_factors, greedy_dense_reference, greedy_lowrank
    from gem_viewer.engine.mesh import load_mesh
    from gem_viewer.engine.shot import shot_descriptors

    source = shot_descriptors(load_mesh(root / "SCAPE/mesh000.off"))[:10000]
    target = shot_descriptors(load_mesh(root / "SCAPE/mesh001.off"))[:10000]
    fast, dense = [], []
    for _ in range(runs):
        started = time.perf_counter()
        result = greedy_lowrank(target, source.T)
        fast.append(time.perf_counter() - started)
        left, right = exact_factors(target, source.T)
        started = time.perf_counter()
        reference = greedy_dense_reference(left @ right)
        dense.append(time.perf_counter() - started)
        assert np.array_equal(result, reference), "fast greedy differs from the reference"
    report(f"greedy n=10000 SHOT scores: fast {statistics.median(fast):.2f}s, dense sort-all "
          f"{statistics.median(dense):.1f}s, speed-up {statistics.median(dense) / statistics.median(fast):.0f}x, "
          "identical output")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=REPO.parent / "shared" / "datasets")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--only", default="scape,scape-default,topkids,cat,zoomout,greedy")
    parser.add_argument("--no-warm", action="store_true", help="cold runs only (a busy machine)")
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "engine.md")
    parser.add_argument("--zoomout-once", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.zoomout_once:
        print(json.dumps(zoomout_once(args.root)))
        return
    report(f"{time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} CPUs, load average before: {os.getloadavg()[0]:.2f}")
    for name in args.only.split(","):
        if name == "greedy":
            bench_greedy(args.root, args.runs)
        elif name == "zoomout":
            bench_zoomout(args.root, args.runs)
        else:
            bench_case(args.root, name, args.runs, not args.no_warm)
    report(f"load average after: {os.getloadavg()[0]:.2f}")
    write_newest_first(args.out, "# Engine speed (benchmarks/bench_engine.py)\n", "\n```\n" + "\n".join(LINES) + "\n```\n")


if __name__ == "__main__":
    main()
