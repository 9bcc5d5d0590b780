"""Where a cold 2D-GEM run spends its time, stage by stage, on held-out pairs (issue 11).

Each pair runs in a fresh process with no eigenpair cache. The preprocessing stages are
timed one at a time, each shape on its own (what one core costs), then `run_gem` runs
on those preprocessed shapes, which gives the initial map and each iteration's steps;
"end to end" is a second, separate `run_gem` on fresh shapes in another fresh process,
which is what a user waits for (both cores, whatever runs side by side).

    python benchmarks/profile.py [--root ../shared/datasets] [--only scape,topkids,cat,scape-default,faust_r]

Prints the tables and writes them to --out (default benchmarks/results/profile.md).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "benchmarks" / "results" / "profile.md"
PAIRS = {  # held-out pairs: not the consecutive ones the older benchmarks used
    "scape": ("SCAPE/mesh004.off", "SCAPE/mesh027.off", "isometric"),
    "topkids": ("TOPKIDS/kid07.off", "TOPKIDS/kid00.off", "non-isometric"),
    "cat": ("TOSCA/cat0.off", "TOSCA/cat3.off", "isometric"),
    "scape-default": ("SCAPE/mesh004.off", "SCAPE/mesh027.off", "rigid-landmarks"),
    "faust_r": ("FAUST_r/tr_reg_000.off", "FAUST_r/tr_reg_001.off", "rigid-landmarks"),  # remeshed, 5k
}


def _shapes(root: Path, name: str):
    from gem_viewer.engine.mesh import load_mesh
    from gem_viewer.engine.params import GemParameters
    from gem_viewer.engine.shape import Shape

    source, target, preset = PAIRS[name]
    return (Shape(load_mesh(root / source), cache_dir=None), Shape(load_mesh(root / target), cache_dir=None),
            GemParameters.preset(preset))


def _iterations(source, target, params) -> tuple[dict, float, list]:
    """Seconds per step over all iterations of `run_gem`, its wall time, and its final map."""
    from gem_viewer.engine.gem import IterationState, run_gem

    steps: dict[str, float] = {}
    started = time.perf_counter()
    final = None
    for event in run_gem(source, target, params, identity_ground_truth=True):
        if isinstance(event, IterationState):
            final = event
            for step, seconds in event.timings.items():
                steps[step] = steps.get(step, 0.0) + seconds
    return steps, time.perf_counter() - started, final


def measure_stages(root: Path, name: str) -> dict:
    source, target, params = _shapes(root, name)
    stages: dict[str, float] = {}

    def timed(label: str, work) -> None:
        started = time.perf_counter()
        work()
        stages[label] = stages.get(label, 0.0) + time.perf_counter() - started

    smaller = source if source.n_vertices <= target.n_vertices else target  # run_gem's M: the smaller ball
    for role, shape in (("source", source), ("target", target)):
        timed(f"SHOT ({role})", lambda: shape.descriptors(params.shot_radius, params.shot_bins,
                                                           params.shot_min_neighbors))
        timed(f"2-ring ({role})", lambda: shape.two_ring)
        if params.spectral_step:
            timed(f"eigenpairs ({role})", lambda: shape.eigenpairs(params.k))
        if params.thresholds is not None and params.landmark_test == "rigid":  # the source's balls only
            if shape is smaller:
                timed(f"geodesic balls ({role})", lambda: shape.geodesic_balls(params.rigid_ball))
        elif params.thresholds is not None:
            ball = params.source_ball if shape is smaller else params.target_ball
            timed(f"geodesic balls ({role})", lambda: shape.geodesic_balls(ball))
            timed(f"areas ({role})", lambda: shape.vertex_areas)
    steps, wall, final = _iterations(source, target, params)
    stages.update({f"iterations: {step}" if step != "initial map" else "initial map (SHOT greedy)": seconds
                   for step, seconds in steps.items()})
    stages["run_gem rest"] = wall - sum(steps.values())
    return {"n_source": source.n_vertices, "n_target": target.n_vertices, "preset": PAIRS[name][2],
            "stages": stages, "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "landmarks": final.n_landmarks}


def measure_wall(root: Path, name: str) -> dict:
    source, target, params = _shapes(root, name)
    _, wall, _ = _iterations(source, target, params)
    return {"wall": wall, "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


MEASURES = {"stages": measure_stages, "wall": measure_wall}


def in_fresh_process(root: Path, kind: str, name: str) -> dict:
    command = [sys.executable, __file__, "--root", str(root), "--measure", kind, name]
    completed = subprocess.run(command, capture_output=True, text=True, check=True,
                               env={**os.environ, "GEM_VIEWER_CACHE": ""})
    return json.loads(completed.stdout)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, default=REPO.parent / "shared" / "datasets")
    parser.add_argument("--only", default=",".join(PAIRS))
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--measure", nargs=2, metavar=("KIND", "PAIR"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.measure:
        print(json.dumps(MEASURES[args.measure[0]](args.root, args.measure[1])))
        return 0
    lines = [f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} CPUs, "
             f"load average {os.getloadavg()[0]:.2f} at the start"]
    for name in args.only.split(","):
        profile = in_fresh_process(args.root, "stages", name)
        wall = in_fresh_process(args.root, "wall", name)
        source, target, _ = PAIRS[name]
        section = len(lines)
        lines += ["", f"## {name}: {source} -> {target} ({profile['n_source']} -> {profile['n_target']} vertices, "
                      f"{profile['preset']}, cold)", "", "| stage | seconds | share |", "|---|---|---|"]
        total = sum(profile["stages"].values())
        for stage, seconds in sorted(profile["stages"].items(), key=lambda item: -item[1]):
            lines.append(f"| {stage} | {seconds:.2f} | {100 * seconds / total:.0f}% |")
        lines += [f"| **sum, one stage at a time** | **{total:.1f}** | peak {profile['peak_mb']:.0f} MB |",
                  f"| **end to end, fresh shapes** | **{wall['wall']:.1f}** | peak {wall['peak_mb']:.0f} MB |",
                  "", f"Landmarks at the end: {profile['landmarks']}."]
        print("\n".join(lines[section:]), flush=True)
    lines += ["", f"Load average {os.getloadavg()[0]:.2f} at the end (the machine is shared: other work ran beside)."]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("# Cold 2D-GEM, per stage (benchmarks/profile.py)\n\n" + "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
