"""The memory guard's estimate against the measured peak (issue 10): no admitted run may use
more than 1.5x what `engine.gem.estimated_bytes` said before it started.

Each run is one fresh process: it loads the two meshes, resets the kernel's peak-RSS mark
(/proc/self/clear_refs, Linux), runs 2D-GEM to the end without any disk cache (so the
eigensolver runs), and reports its peak RSS above the RSS it had before the run. Runs: every
handled case of tests/catalogue.py (with its parameters), issue 10's 40 x 40 planar grid, a
sweep of geodesic-ball sizes on the creature (issue 23), and SCAPE and TOPKIDS pairs, each
under every preset (the ball size is the LMD's balls and the rigid test's ball alike; the
non-isometric preset uses neither). `--only tosca`: TOSCA's cat pair (28k vertices, ~10 min a run).

    python benchmarks/memory_guard.py [--root ../shared/datasets] [--only catalogue|balls|real|tosca] [--label TEXT]

Prints each row as it is measured and writes the table to benchmarks/results/memory_guard.md;
with --only or --label (the runs whose label holds TEXT) the file's other rows are kept.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ALLOWED_RATIO = 1.5
BALL_SWEEP = (120, 1000, 3000)  # geodesic neighbours per vertex, both shapes
PRESETS = ("rigid-landmarks", "isometric", "non-isometric")
REAL_PAIRS = {"real": [("SCAPE/mesh000.off", "SCAPE/mesh001.off"), ("TOPKIDS/kid01.off", "TOPKIDS/kid00.off")],
              "tosca": [("TOSCA/cat0.off", "TOSCA/cat1.off")]}  # (source, target), each under every preset


def _status_kb(field: str) -> int:
    with open("/proc/self/status") as stream:
        for line in stream:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise RuntimeError(f"no {field} in /proc/self/status")


def measure_one(source: str, target: str, params_json: str) -> dict:
    """In this process: estimate, then run, and measure the peak above the RSS before the run."""
    from gem_viewer.engine.gem import estimated_bytes, run_gem
    from gem_viewer.engine.mesh import load_mesh
    from gem_viewer.engine.params import GemParameters
    from gem_viewer.engine.shape import Shape

    params = GemParameters.from_json(params_json)
    meshes = load_mesh(source), load_mesh(target)
    small, large = sorted(mesh.n_vertices for mesh in meshes)
    estimate = estimated_bytes(small, large, params)
    with open("/proc/self/clear_refs", "w") as stream:
        stream.write("5")  # resets VmHWM to the current RSS
    before = _status_kb("VmRSS")
    started = time.perf_counter()
    for _ in run_gem(Shape(meshes[0], cache_dir=None), Shape(meshes[1], cache_dir=None), params):
        pass
    return {"estimate_mb": estimate / 2**20, "peak_mb": (_status_kb("VmHWM") - before) / 1024,
            "seconds": time.perf_counter() - started, "n_source": meshes[0].n_vertices,
            "n_target": meshes[1].n_vertices}


def _run_child(source: Path, target: Path, params) -> dict:
    result = subprocess.run([sys.executable, __file__, "--one", str(source), str(target), params.to_json()],
                            capture_output=True, text=True, cwd=REPO, env={**os.environ, "GEM_VIEWER_CACHE": ""})
    if result.returncode != 0:
        raise RuntimeError(f"{source} -> {target}: {result.stderr.strip().splitlines()[-1:]}")
    return json.loads(result.stdout)


def _runs(root: Path | None, only: str | None):
    """(label, source, target, params), the catalogue's first."""
    sys.path.insert(0, str(REPO))
    from gem_viewer.engine.params import GemParameters
    from gem_viewer.engine.samples import sample_pair
    from tests.catalogue import HANDLED, planar_grid, write_off

    if only in (None, "catalogue"):
        folder = Path(tempfile.mkdtemp(prefix="gem-guard-"))
        for index, case in enumerate(HANDLED):
            case_folder = folder / str(index)
            case_folder.mkdir()
            source, target = case.write(case_folder)
            yield f"catalogue: {case.name}", source, target, case.parameters()
        grid = planar_grid(40)  # issue 10's case: 4.6 GB asked for while the guard said 29 MB
        path = write_off(folder / "grid40.off", grid.vertices, grid.faces)
        yield "40 x 40 planar grid to itself (non-isometric)", path, path, GemParameters.preset("non-isometric")
    if only in (None, "balls"):  # issue 23: 1.23 GB measured against 381 MB estimated at 1000
        pair = sample_pair("creature")
        for size in BALL_SWEEP:
            for preset in PRESETS:
                yield (f"creature, geodesic balls of {size} ({preset})", pair.source, pair.target,
                       GemParameters.preset(preset, source_ball=size, target_ball=size, rigid_ball=size))
    for group in ("real", "tosca"):
        if only != group and (only is not None or group == "tosca"):
            continue
        if root is None:
            print("no dataset root: real pairs skipped", file=sys.stderr)
            return
        for source, target in REAL_PAIRS[group]:
            if not ((root / source).exists() and (root / target).exists()):
                print(f"{source} or {target} not under {root}: skipped", file=sys.stderr)
                continue
            for preset in PRESETS:
                yield f"{source} -> {target} ({preset})", root / source, root / target, GemParameters.preset(preset)


def _table_rows(path: Path) -> dict[str, str]:
    """{run label: its table line} of a written memory_guard.md."""
    lines = [line for line in path.read_text().splitlines() if line.startswith("| ")]
    return {line.split(" | ")[0].removeprefix("| "): line for line in lines[1:]}


def main() -> int:
    if len(sys.argv) == 5 and sys.argv[1] == "--one":
        print(json.dumps(measure_one(*sys.argv[2:])))
        return 0
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", help="dataset root (default: $GEM_VIEWER_DATASETS, else ../shared/datasets)")
    parser.add_argument("--only", choices=("catalogue", "balls", "real", "tosca"))
    parser.add_argument("--label", help="only the runs whose label holds this text")
    args = parser.parse_args()
    root = Path(args.root or os.environ.get("GEM_VIEWER_DATASETS") or REPO.parent / "shared" / "datasets")
    root = root if root.is_dir() else None

    header = ["| run | vertices (source, target) | estimate (MB) | measured peak (MB) | peak / estimate | seconds |",
              "|---|---|---|---|---|---|"]
    out = REPO / "benchmarks" / "results" / "memory_guard.md"
    measured = {}
    print("\n".join(header), flush=True)
    for label, source, target, params in _runs(root, args.only):
        if args.label and args.label not in label:
            continue
        row = _run_child(source, target, params)
        line = (f"| {label} | {row['n_source']}, {row['n_target']} | {row['estimate_mb']:.0f} | "
                f"{row['peak_mb']:.0f} | {row['peak_mb'] / row['estimate_mb']:.2f} | {row['seconds']:.1f} |")
        print(line, flush=True)
        measured[label] = line
    # A part of the runs: the others' rows stay as the file has them now (two parts may run at once).
    part = args.only or args.label
    rows = {**(_table_rows(out) if part and out.exists() else {}), **measured}
    worst = max(float(line.split("|")[5]) for line in rows.values())
    lines = header + list(rows.values())
    load = os.getloadavg()
    verdict = (f"Largest peak / estimate: {worst:.2f} (allowed: {ALLOWED_RATIO}). Machine: {os.cpu_count()} CPUs, "
               f"load average {load[0]:.1f} at the end.")
    print(verdict)
    out.write_text("# Memory guard: estimate vs measured peak\n\nWritten by `benchmarks/memory_guard.py`: "
                   "peak RSS of the run above the RSS before it (meshes loaded), in a fresh process, no disk "
                   "cache.\n\n" + "\n".join(lines) + f"\n\n{verdict}\n")
    return 0 if worst <= ALLOWED_RATIO else 1


if __name__ == "__main__":
    sys.exit(main())
