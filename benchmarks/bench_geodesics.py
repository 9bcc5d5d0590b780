"""Local geodesic distances: error where the distances are known, and time on dataset meshes.

Error: relative error (computed - true) / true of every entry of every ball, on a jittered
plane (straight-line distances; balls of 120, sources away from the border) and a unit
icosphere (great circles; balls of 30 and 120), for the engine's method and for plain
Dijkstra on the edge graph (what fast marching is meant to beat). Time: median of --runs
of the 30- and 120-vertex balls of each mesh given (the LMD's two sizes).

    python benchmarks/bench_geodesics.py [--runs 3] [--meshes ../shared/datasets/SCAPE/mesh000.off ...]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy.sparse.csgraph import dijkstra

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from gem_viewer.engine.geodesics import LocalGeodesics, edge_graph, local_geodesics  # noqa: E402
from gem_viewer.engine.mesh import load_mesh  # noqa: E402
from tests.known_geodesics import jittered_plane, relative_errors, sphere  # noqa: E402


def dijkstra_balls(mesh, balls: LocalGeodesics) -> LocalGeodesics:
    """Edge-graph distances to the same ball vertices (so both methods are judged on the same pairs)."""
    table = dijkstra(edge_graph(mesh), directed=False, limit=np.nanmax(np.where(np.isinf(balls.distances), np.nan,
                                                                               balls.distances)) * 2)
    rows = np.repeat(np.arange(mesh.n_vertices), balls.size).reshape(balls.indices.shape)
    distances = np.where(balls.indices >= 0, table[rows, np.maximum(balls.indices, 0)], np.inf)
    return LocalGeodesics(balls.indices, distances)


def error_row(label: str, errors: np.ndarray) -> str:
    magnitude = np.abs(errors) * 100
    return (f"| {label} | {len(errors):,} | {magnitude.mean():.3f} | {np.median(magnitude):.3f} | "
            f"{np.percentile(magnitude, 99):.2f} | {magnitude.max():.2f} | {errors.min() * 100:+.3f} |")


def accuracy_table() -> list[str]:
    lines = ["| surface, method | ball entries | mean abs error (%) | median (%) | p99 (%) | max (%) | most negative (%) |",
             "|---|---|---|---|---|---|---|"]
    plane = jittered_plane()
    interior = np.all((plane.vertices[:, :2] > 9) & (plane.vertices[:, :2] < 30), axis=1)
    straight = lambda a, b: np.linalg.norm(plane.vertices[a] - plane.vertices[b], axis=1)
    cases = [("plane 40x40 jittered, 120", plane, 120, straight, interior)]
    ball_mesh, great_circle = sphere()
    everywhere = np.ones(ball_mesh.n_vertices, dtype=bool)
    cases += [(f"icosphere {ball_mesh.n_vertices} v, {size}", ball_mesh, size, great_circle, everywhere)
              for size in (30, 120)]
    for label, mesh, size, truth, rows in cases:
        balls = local_geodesics(mesh, size)
        lines.append(error_row(f"{label}: gem_viewer", relative_errors(balls, truth, rows)))
        lines.append(error_row(f"{label}: edge Dijkstra", relative_errors(dijkstra_balls(mesh, balls), truth, rows)))
    return lines


def timing_table(paths: list[Path], runs: int) -> list[str]:
    lines = ["| mesh | vertices | 30-ball (s) | 120-ball (s) |", "|---|---|---|---|"]
    for path in paths:
        mesh = load_mesh(path)
        medians = []
        for size in (30, 120):
            seconds = []
            for _ in range(runs):
                started = time.perf_counter()
                local_geodesics(mesh, size)
                seconds.append(time.perf_counter() - started)
            medians.append(statistics.median(seconds))
        lines.append(f"| {path.stem} | {mesh.n_vertices:,} | {medians[0]:.2f} | {medians[1]:.2f} |")
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    datasets = REPO.parent / "shared" / "datasets"
    parser.add_argument("--meshes", nargs="*", type=Path,
                        default=[datasets / "TOPKIDS" / "kid00.off", datasets / "SCAPE" / "mesh000.off",
                                 datasets / "TOSCA" / "cat0.off"])
    args = parser.parse_args()
    print("\n".join(accuracy_table()))
    present = [path for path in args.meshes if path.exists()]
    if present:
        print()
        print("\n".join(timing_table(present, args.runs)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
