"""How 2D-GEM's time and memory grow with the vertex count (issue #4), and the exact greedy
against the plain sort-everything reference.

Pairs with one triangulation on both sides (the bundled creature A -> B, TOSCA wolf0 -> wolf1,
FAUST tr_reg_000 -> 001), as read and after 1 or 2 midpoint subdivisions (each triangle into
4, the same on source and target, so the ground truth stays the identity): 3.3k to 52.7k
vertices. Each measurement runs in a fresh process, so its peak resident memory
(ru_maxrss) is its own; eigenpairs are computed (empty cache), not read from disk.

- gem: 2D-GEM, isometric preset, honest protocol: seconds per stage, peak memory, accuracy.
- gem-rigid: 2D-GEM, rigid-landmarks preset (the default): seconds, peak memory, accuracy.
- greedy: the SHOT initial map's greedy (`greedy_lowrank` on the descriptors) alone.
- dense: `greedy_dense_reference` on the same SHOT scores held whole, where 4.5 n^2 doubles
  fit in 40% of the memory available; its output is asserted identical to `greedy_lowrank`'s.
- grampa: the GRAMPA baseline of gem-bench (two dense eigendecompositions, always two here
  so that the cost is that of two different triangulations), up to --grampa-max vertices.

    python benchmarks/scaling.py [--root ../shared/datasets] [--max-vertices 60000] [--grampa-max 7000] [--kinds gem,greedy,dense,grampa]

Writes benchmarks/results/scaling.{json,md,png}.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gem_viewer.engine.atomic import atomic_open

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
BASES = {  # name -> (source, target); None: the bundled sample pair
    "creature": None,
    "wolf": ("TOSCA/wolf0.off", "TOSCA/wolf1.off"),
    "faust": ("FAUST/tr_reg_000.off", "FAUST/tr_reg_001.off"),
}
CASES = [("creature", 0), ("wolf", 0), ("faust", 0), ("creature", 1), ("wolf", 1), ("faust", 1), ("creature", 2)]
DENSE_DOUBLES_PER_SQUARED_VERTEX = 4.5  # measured: the scores, a column-major copy, its negation, the sort order
DENSE_MEMORY_SHARE = 0.4


def case_meshes(root: Path, base: str, levels: int):
    import trimesh

    from gem_viewer.engine.mesh import load_mesh, mesh_from_arrays
    from gem_viewer.samples import sample_pair

    if BASES[base] is None:
        pair = sample_pair("creature")
        paths = (pair.source, pair.target)
    else:
        paths = tuple(root / part for part in BASES[base])
    meshes = []
    for path in paths:
        mesh = load_mesh(path)
        vertices, faces = mesh.vertices, mesh.faces
        for _ in range(levels):
            vertices, faces = trimesh.remesh.subdivide(vertices, faces)
        meshes.append(mesh_from_arrays(vertices, faces, name=f"{mesh.name}-x{4 ** levels}"))
    return meshes


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def measure_gem(source, target, preset: str = "isometric") -> dict:
    from gem_viewer.engine.gem import IterationState, Note, Stage, run_gem
    from gem_viewer.engine.params import GemParameters
    from gem_viewer.engine.shape import Shape

    stages, previous, final = {}, None, None
    for event in run_gem(Shape(source), Shape(target), GemParameters.preset(preset), identity_ground_truth=True):
        if isinstance(event, Note):  # said during a stage: the stage goes on
            continue
        if previous is not None:
            stages[previous.name] = stages.get(previous.name, 0.0) + event.elapsed - previous.elapsed
        previous = event if isinstance(event, Stage) else None
        if isinstance(event, IterationState):
            final = event
            for step, seconds in (event.timings.items() if event.iteration else ()):
                stages[step] = stages.get(step, 0.0) + seconds
    digest = hashlib.sha256(np.ascontiguousarray(final.correspondence, dtype=np.int64).tobytes()).hexdigest()[:16]
    return {"seconds": final.elapsed, "stages": stages, "peak_memory_mb": peak_mb(), "map_sha256": digest,
            "accuracy_at_0": float(np.mean(final.correspondence == np.arange(source.n_vertices)))}


def shot_descriptors(source, target):
    from gem_viewer.engine.params import GemParameters
    from gem_viewer.engine.shape import Shape

    params = GemParameters.preset("isometric")
    return [Shape(mesh).descriptors(params.shot_radius, params.shot_bins, params.shot_min_neighbors)
            for mesh in (target, source)]


def measure_greedy(source, target) -> dict:
    from gem_viewer.engine.matching import greedy_lowrank

    target_shot, source_shot = shot_descriptors(source, target)
    before = peak_mb()
    started = time.perf_counter()
    greedy_lowrank(target_shot, source_shot.T)
    return {"seconds": time.perf_counter() - started, "peak_memory_mb": peak_mb(), "peak_before_mb": before}


def measure_dense(source, target) -> dict:
    from gem_viewer.engine.matching import exact_factors, greedy_dense_reference, greedy_lowrank

    target_shot, source_shot = shot_descriptors(source, target)
    before = peak_mb()
    started = time.perf_counter()
    left, right = exact_factors(target_shot, source_shot.T)
    dense = greedy_dense_reference(left @ right)  # the exact scores greedy_lowrank ranks
    dense_seconds = time.perf_counter() - started
    dense_peak = peak_mb()
    started = time.perf_counter()
    fast = greedy_lowrank(target_shot, source_shot.T)
    fast_seconds = time.perf_counter() - started
    assert np.array_equal(dense, fast), "greedy_lowrank differs from the dense reference"
    return {"seconds": dense_seconds, "lowrank_seconds": fast_seconds, "peak_memory_mb": dense_peak,
            "peak_before_mb": before, "identical": True}


def measure_grampa(source, target) -> dict:
    from gem_viewer.bench.methods import run_grampa
    from gem_viewer.engine.shape import Shape

    output = run_grampa(Shape(source), Shape(target), peak_mb, share_decomposition=False)
    return {"seconds": output.seconds, "peak_memory_mb": output.peak_memory_mb,
            "accuracy_at_0": float(np.mean(output.correspondence == np.arange(source.n_vertices)))}


MEASURES = {"gem": measure_gem, "gem-rigid": functools.partial(measure_gem, preset="rigid-landmarks"),
            "greedy": measure_greedy, "dense": measure_dense, "grampa": measure_grampa}


def run_in_process(root: Path, kind: str, base: str, levels: int, cache: Path) -> dict:
    command = [sys.executable, __file__, "--root", str(root), "--measure", kind, base, str(levels)]
    env = {**os.environ, "GEM_VIEWER_CACHE": str(cache)}
    completed = subprocess.run(command, capture_output=True, text=True, env=env)
    if completed.returncode != 0:
        return {"error": (completed.stderr.strip().splitlines() or ["failed"])[-1]}
    return json.loads(completed.stdout)


def fitted_exponent(rows: list[dict], kind: str) -> float | None:
    points = [(row["n_vertices"], row[kind]["seconds"]) for row in rows if "seconds" in row.get(kind, {})]
    if len(points) < 2:
        return None
    n, seconds = np.log(np.array(points)).T
    return float(np.polyfit(n, seconds, 1)[0])


def plot(rows: list[dict], exponents: dict, stream) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(11, 4.5), dpi=120)
    FigureCanvasAgg(figure)
    time_axes, memory_axes = figure.subplots(1, 2)
    labels = {"gem": "2D-GEM (isometric)", "gem-rigid": "2D-GEM (rigid-landmarks)",
              "greedy": "greedy_lowrank (SHOT map)", "dense": "greedy_dense_reference",
              "grampa": "GRAMPA + 2-hop"}
    for kind, label in labels.items():
        points = [(row["n_vertices"], row[kind]) for row in rows if "seconds" in row.get(kind, {})]
        if not points:
            continue
        n = np.array([p[0] for p in points], dtype=float)
        seconds = np.array([p[1]["seconds"] for p in points])
        memory = np.array([p[1]["peak_memory_mb"] for p in points])
        exponent = exponents.get(kind)
        suffix = f", t ~ n^{exponent:.2f}" if exponent is not None else ""
        (line,) = time_axes.loglog(n, seconds, "o-", label=label + suffix)
        if exponent is not None:
            fit = np.exp(np.polyfit(np.log(n), np.log(seconds), 1)[1]) * n ** exponent
            time_axes.loglog(n, fit, ":", color=line.get_color())
        memory_axes.loglog(n, memory, "o-", color=line.get_color(), label=label)
    ticks = [3000, 5000, 10_000, 20_000, 50_000]
    for axes in (time_axes, memory_axes):
        axes.set_xticks(ticks, [f"{t // 1000}k" for t in ticks])
        axes.set_xticks([], minor=True)
    time_axes.set(xlabel="vertices", ylabel="seconds", title="time (dotted: fitted power law)")
    memory_axes.set(xlabel="vertices", ylabel="peak resident memory (MB)", title="peak memory of the process")
    for axes in (time_axes, memory_axes):
        axes.grid(alpha=0.3, which="both")
        axes.legend(fontsize="small")
    figure.tight_layout()
    figure.savefig(stream, format="png")


def markdown(data: dict) -> str:
    lines = ["# 2D-GEM scaling", "", f"Machine: {data['machine']}; load average {data['load_average_start']} at the "
             f"start, {data['load_average_end']} at the end; {data['wall_seconds']:.0f} s in all. "
             "Each cell: seconds / peak resident memory (MB) of a fresh process. \"x4\", \"x16\": after one or "
             "two midpoint subdivisions (4 or 16 times the triangles), the same on source and target.", "",
             "| pair | vertices | 2D-GEM | accuracy at 0 | 2D-GEM rigid-landmarks | accuracy at 0 | greedy_lowrank | "
             "greedy_dense_reference (identical) | GRAMPA + 2-hop |",
             "|---|---|---|---|---|---|---|---|---|"]
    for row in data["rows"]:
        def cell(kind):
            entry = row.get(kind)
            if entry is None:
                return "—"
            if "error" in entry:
                return f"failed: {entry['error']}"
            return f"{entry['seconds']:.1f} s / {entry['peak_memory_mb']:.0f}"
        def accuracy(kind):
            entry = row.get(kind, {})
            return f"{100 * entry['accuracy_at_0']:.1f}%" if "accuracy_at_0" in entry else "—"
        lines.append(f"| {row['case']} | {row['n_vertices']} | {cell('gem')} | {accuracy('gem')} | {cell('gem-rigid')} | "
                     f"{accuracy('gem-rigid')} | {cell('greedy')} | {cell('dense')} | {cell('grampa')} |")
    lines += ["", "Fitted exponents (least squares on log seconds against log vertices): " +
              ", ".join(f"{kind} {value:.2f}" for kind, value in data["exponents"].items() if value is not None) + ".",
              "", "2D-GEM seconds per stage:", "",
              "| vertices | " + " | ".join(data["stage_names"]) + " |", "|---|" + "---|" * len(data["stage_names"])]
    for row in data["rows"]:
        stages = row.get("gem", {}).get("stages", {})
        lines.append(f"| {row['n_vertices']} | " + " | ".join(f"{stages[s]:.1f}" if s in stages else "—"
                                                             for s in data["stage_names"]) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", default=str(REPO.parent / "shared" / "datasets"))
    parser.add_argument("--max-vertices", type=int, default=60_000)
    parser.add_argument("--grampa-max", type=int, default=7_000)
    parser.add_argument("--kinds", default=",".join(MEASURES), help="measurements to make (a busy machine: gem)")
    parser.add_argument("--measure", nargs=3, metavar=("KIND", "BASE", "LEVELS"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    root = Path(args.root)
    if args.measure:
        kind, base, levels = args.measure
        print(json.dumps(MEASURES[kind](*case_meshes(root, base, int(levels)))))
        return 0

    started = time.perf_counter()
    data = {"machine": f"{os.cpu_count()} CPUs", "load_average_start": [round(x, 2) for x in os.getloadavg()], "rows": []}
    available = _available_bytes()
    with tempfile.TemporaryDirectory() as scratch:
        for base, levels in CASES:
            if BASES[base] is not None and not (root / BASES[base][0]).is_file():
                print(f"skipping {base}: not under {root}", file=sys.stderr)
                continue
            n = len(case_meshes(root, base, levels)[0].vertices)
            if n > args.max_vertices:
                continue
            row = {"case": f"{base} x{4 ** levels}", "n_vertices": n}
            kinds = ["gem", "gem-rigid", "greedy"]
            if DENSE_DOUBLES_PER_SQUARED_VERTEX * 8 * n * n < DENSE_MEMORY_SHARE * available:
                kinds.append("dense")
            if n <= args.grampa_max:
                kinds.append("grampa")
            kinds = [kind for kind in kinds if kind in args.kinds.split(",")]
            for kind in kinds:
                # A fresh, empty eigenpair cache per measurement: eigenpairs are always computed.
                cache = Path(tempfile.mkdtemp(dir=scratch))
                row[kind] = run_in_process(root, kind, base, levels, cache)
                print(f"{row['case']} ({n}): {kind} {row[kind]}", file=sys.stderr, flush=True)
            data["rows"].append(row)
    data["exponents"] = {kind: fitted_exponent(data["rows"], kind) for kind in MEASURES}
    data["stage_names"] = sorted({s for row in data["rows"] for s in row.get("gem", {}).get("stages", {})},
                                 key=lambda s: max(row.get("gem", {}).get("stages", {}).get(s, 0) for row in data["rows"]),
                                 reverse=True)
    data["load_average_end"] = [round(x, 2) for x in os.getloadavg()]
    data["wall_seconds"] = time.perf_counter() - started
    RESULTS.mkdir(parents=True, exist_ok=True)
    with atomic_open(RESULTS / "scaling.json", "w") as stream:
        json.dump(data, stream, indent=1)
    with atomic_open(RESULTS / "scaling.md", "w") as stream:
        stream.write(markdown(data))
    with atomic_open(RESULTS / "scaling.png", "wb") as stream:
        plot(data["rows"], data["exponents"], stream)
    print(f"wrote {RESULTS}/scaling.json, scaling.md, scaling.png", file=sys.stderr)
    return 0


def _available_bytes() -> int:
    from gem_viewer.engine.memory import available_bytes

    return available_bytes() or 8 * 2**30


if __name__ == "__main__":
    sys.exit(main())
