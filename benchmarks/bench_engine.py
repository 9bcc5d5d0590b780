"""Speed and memory of the engine on real data (issue: engine acceptance).

Each measurement runs `gem-match` in a fresh process and reads its JSON report
(seconds per phase, peak RSS). "cold" starts from an empty eigenpair cache, "warm"
reuses the cache of the cold run. Also times the greedy matcher against the plain
sort-everything reference at n = 10k on SHOT scores.

    python benchmarks/bench_engine.py [--root ../shared/datasets] [--runs 3] [--only scape,topkids,cat,greedy]

Prints each line as it is measured and writes them all to benchmarks/results/engine.md.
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

REPO = Path(__file__).resolve().parents[1]
LINES: list[str] = []


def report(line: str) -> None:
    print(line, flush=True)
    LINES.append(line)

CASES = {
    "scape": ("SCAPE/mesh000.off", "SCAPE/mesh001.off", ["--preset", "isometric", "--gt", "identity"]),
    "topkids": ("TOPKIDS/kid01.off", "TOPKIDS/kid00.off", ["--preset", "non-isometric", "--gt-refs", "TOPKIDS/kid01_ref.txt"]),
    "cat": ("TOSCA/cat0.off", "TOSCA/cat1.off", ["--preset", "isometric", "--gt", "identity"]),
}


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


def bench_case(root: Path, case: str, runs: int) -> None:
    rows = {"cold": [], "warm": []}
    for _ in range(runs):
        with tempfile.TemporaryDirectory() as cache:
            rows["cold"].append(run_match(root, case, Path(cache)))
            rows["warm"].append(run_match(root, case, Path(cache)))
    for mode, results in rows.items():
        median = {key: statistics.median(r[key] for r in results) for key in ("wall", "preprocess", "iterations", "peak_mb")}
        report(f"{case:8s} {mode:5s} wall {median['wall']:6.1f}s  preprocess {median['preprocess']:6.1f}s  "
              f"iterations {median['iterations']:5.1f}s  peak {median['peak_mb']:6.0f} MB  "
              f"accuracy@0 {results[0]['accuracy'] * 100:5.1f}%  (median of {len(results)}; "
              "walls " + ", ".join(f"{r['wall']:.1f}" for r in results) + ")")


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
    parser.add_argument("--only", default="scape,topkids,cat,greedy")
    args = parser.parse_args()
    report(f"{time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} CPUs, load average before: {os.getloadavg()[0]:.2f}")
    for name in args.only.split(","):
        if name == "greedy":
            bench_greedy(args.root, args.runs)
        else:
            bench_case(args.root, name, args.runs)
    report(f"load average after: {os.getloadavg()[0]:.2f}")
    out = REPO / "benchmarks" / "results" / "engine.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("# Engine speed (benchmarks/bench_engine.py)\n\n```\n" + "\n".join(LINES) + "\n```\n")


if __name__ == "__main__":
    main()
