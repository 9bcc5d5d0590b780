"""The default distances against exact polyhedral geodesics (pygeodesic, MMP) on FAUST_r pairs.

1. Ground-truth errors: for a few FAUST_r pairs, maps of two qualities (the SHOT map, and a short
   non-isometric 2D-GEM run), their geodesic errors at a sample of the .vts points measured by the
   evaluator's default (Dijkstra on the edge graph with segments unfolded across triangles) and by
   `--geodesics exact`: mean error (x100), accuracy within 0.05 / 0.10, the per-point overestimate
   and the time of each.
2. The LMD's window-propagation balls (engine.geodesics.local_geodesics, 30 and 120 vertices) on
   each target against exact distances from a sample of vertices to their ball vertices.

    nice -n 10 python benchmarks/bench_exact_geodesics.py [--pairs tr_reg_000:tr_reg_001 ...] [--points 400]

Writes benchmarks/results/geodesics.md (newest run first).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.results_file import write_newest_first  # noqa: E402
from gem_viewer.engine.evaluate import Evaluator, GroundTruth, ground_truth_from_vts  # noqa: E402
from gem_viewer.engine.geodesics import local_geodesics  # noqa: E402
from gem_viewer.engine.gem import IterationState, run_gem  # noqa: E402
from gem_viewer.engine.mesh import load_mesh  # noqa: E402
from gem_viewer.engine.params import GemParameters  # noqa: E402
from gem_viewer.engine.shape import Shape  # noqa: E402

TITLE = "# Default distances against exact geodesics (pygeodesic)\n"
DEFAULT_PAIRS = ("tr_reg_000:tr_reg_001", "tr_reg_002:tr_reg_007", "tr_reg_000:tr_reg_004")


def maps(source: Shape, target: Shape) -> dict[str, np.ndarray]:
    """The SHOT map (iteration 0) and a short non-isometric run's final map."""
    params = GemParameters.preset("non-isometric", iterations=3)
    states = [event for event in run_gem(source, target, params) if isinstance(event, IterationState)]
    return {"SHOT": states[0].correspondence, "2D-GEM non-isometric, 3 iterations": states[-1].correspondence}


def sampled(truth: GroundTruth, count: int, seed: int) -> GroundTruth:
    """`count` of the ground-truth points, the same for both distances."""
    sources, targets = truth.pairs
    keep = np.sort(np.random.default_rng(seed).choice(len(sources), min(count, len(sources)), replace=False))
    return GroundTruth(truth.targets, f"{len(keep)} of {truth.description}", (sources[keep], targets[keep]))


def error_rows(name: str, target_mesh, truth: GroundTruth, correspondence: np.ndarray) -> list[str]:
    measured = {}
    for geodesics in ("graph", "exact"):
        started = time.perf_counter()
        errors = Evaluator(target_mesh, geodesics).errors(correspondence, truth)
        measured[geodesics] = (errors, time.perf_counter() - started)
    (graph, graph_s), (exact, exact_s) = measured["graph"], measured["exact"]
    wrong = exact > 0
    over = (graph[wrong] - exact[wrong]) / exact[wrong] * 100
    within = lambda errors, t: 100 * np.mean(errors <= t + 1e-12)  # noqa: E731
    return [f"| {name} | {len(exact)} | {100 * graph.mean():.3f} | {100 * exact.mean():.3f} | "
            f"{within(graph, 0.05):.1f} / {within(exact, 0.05):.1f} | {within(graph, 0.1):.1f} / {within(exact, 0.1):.1f} | "
            f"{np.median(over):.2f} | {np.percentile(over, 95):.2f} | {over.min():+.3f} | {graph_s:.1f} | {exact_s:.1f} |"]


def ball_rows(label: str, mesh, sources: int, seed: int) -> list[str]:
    from pygeodesic.geodesic import PyGeodesicAlgorithmExact

    exact = PyGeodesicAlgorithmExact(mesh.vertices.astype(np.float64), mesh.faces.astype(np.int32))
    chosen = np.random.default_rng(seed).choice(mesh.n_vertices, sources, replace=False)
    rows = []
    for size in (30, 120):
        balls = local_geodesics(mesh, size)
        relative = []
        for vertex in chosen:
            ok = balls.indices[vertex] >= 0
            ok[0] = False  # the vertex itself, at 0
            others, window = balls.indices[vertex][ok], balls.distances[vertex][ok]
            true, _ = exact.geodesicDistances(np.array([vertex], dtype=np.int32), others.astype(np.int32),
                                              float(window.max()) * 1.5)
            relative.append((window - true) / true * 100)
        relative = np.concatenate(relative)
        rows.append(f"| {label}, {size}-balls | {len(relative):,} | {np.mean(np.abs(relative)):.3f} | "
                    f"{np.median(relative):+.3f} | {np.percentile(np.abs(relative), 99):.2f} | "
                    f"{relative.min():+.2f} | {relative.max():+.2f} |")
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path(os.environ.get("GEM_VIEWER_DATASETS",
                                                                         REPO.parent / "shared" / "datasets")))
    parser.add_argument("--pairs", nargs="+", default=DEFAULT_PAIRS, metavar="SRC:TGT")
    parser.add_argument("--points", type=int, default=400, help="ground-truth points per map")
    parser.add_argument("--ball-sources", type=int, default=40, help="vertices whose balls are checked per target")
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "geodesics.md")
    args = parser.parse_args()
    folder = args.root / "FAUST_r"
    started = time.perf_counter()
    errors = ["| pair, map | points | graph mean (x100) | exact mean (x100) | within 0.05: graph / exact (%) | "
              "within 0.10 (%) | graph over exact, median (%) | p95 (%) | min (%) | graph (s) | exact (s) |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    balls = ["| target, balls | entries | mean abs error (%) | median (%) | p99 abs (%) | min (%) | max (%) |",
             "|---|---|---|---|---|---|---|"]
    for index, pair in enumerate(args.pairs):
        source_name, target_name = pair.split(":")
        source_mesh, target_mesh = (load_mesh(folder / f"{name}.off") for name in (source_name, target_name))
        truth = sampled(ground_truth_from_vts(folder / "corres" / f"{source_name}.vts",
                                              folder / "corres" / f"{target_name}.vts",
                                              source_mesh.n_vertices, target_mesh.n_vertices), args.points, index)
        for name, correspondence in maps(Shape(source_mesh), Shape(target_mesh)).items():
            errors += error_rows(f"{source_name} → {target_name}, {name}", target_mesh, truth, correspondence)
            print(errors[-1], flush=True)
        balls += ball_rows(target_name, target_mesh, args.ball_sources, index)
        print("\n".join(balls[-2:]), flush=True)
    text = "\n".join([
        "", f"{time.strftime('%Y-%m-%d')}, `{' '.join(['python benchmarks/bench_exact_geodesics.py', *sys.argv[1:]])}`, "
        f"{time.perf_counter() - started:.0f} s, load average {os.getloadavg()[0]:.1f} (2 shared cores).", "",
        "Ground-truth errors of each map at the same sampled .vts points, by the evaluator's default distances "
        "(graph) and by exact geodesics (`--geodesics exact`); 'over' is (graph - exact) / exact per point with "
        "an error:", "", *errors, "",
        "The LMD's window-propagation balls (engine.geodesics) against exact distances, (window - exact) / exact "
        "from sampled vertices to every vertex of their ball:", "", *balls, ""])
    write_newest_first(args.out, TITLE, text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
