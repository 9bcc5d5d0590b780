"""Why honest 2D-GEM is not exact on SCAPE, and what the rigid-landmarks preset changes.

For pairs whose ground truth is the identity, per iteration of each preset: the accuracy,
the landmarks' precision (the share of landmark pairs that are right) and recall (the
share of right pairs that are landmarks); then the anatomy of the final map's wrong
matches: how many edges (hops on the target) from the true vertex, and how often a wrong
vertex's 1-ring is wrong too (patches that slid as a whole).

    python benchmarks/diagnose_landmarks.py --root ../shared/datasets \
        --pairs mesh026:mesh030 mesh023:mesh010 --out benchmarks/results/landmarks.md
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from gem_viewer.engine.atomic import atomic_open
from gem_viewer.engine.gem import IterationState, run_gem
from gem_viewer.engine.mesh import load_mesh
from gem_viewer.engine.params import GemParameters
from gem_viewer.engine.shape import Shape

RUNS = (("isometric", "honest"), ("isometric", "released-code"), ("rigid-landmarks", "honest"))
MAX_HOPS = 5


def landmark_rows(source: Shape, target: Shape, preset: str, protocol: str) -> tuple[list[str], np.ndarray, float]:
    """Table rows of one run (iterations with a landmark test), its final map and its seconds."""
    truth = np.arange(source.n_vertices)
    params = GemParameters.preset(preset, protocol=protocol)
    rows, final, started = [], None, time.perf_counter()
    for event in run_gem(source, target, params, identity_ground_truth=protocol == "released-code"):
        if not isinstance(event, IterationState):
            continue
        final = event
        if event.threshold is None:
            continue
        right = event.correspondence == truth
        landmarks = event.landmarks
        precision = right[landmarks].mean() if landmarks.any() else float("nan")
        recall = landmarks[right].mean() if right.any() else float("nan")
        rows.append(f"| {preset} | {protocol} | {event.iteration} | {100 * right.mean():.1f} | "
                    f"{int(landmarks.sum())} | {100 * precision:.1f} | {100 * recall:.1f} |")
    return rows, np.asarray(final.correspondence), time.perf_counter() - started


def anatomy(source: Shape, target: Shape, mapping: np.ndarray) -> str:
    """Hop distances of the wrong matches to their true vertex, and how their 1-rings fare."""
    truth = np.arange(source.n_vertices)
    wrong = np.flatnonzero(mapping != truth)
    if not len(wrong):
        return "no wrong match"
    hops = np.full(len(wrong), MAX_HOPS + 1)
    reach = sp.identity(target.n_vertices, format="csr")
    reached = np.zeros(len(wrong), dtype=bool)
    for hop in range(1, MAX_HOPS + 1):
        reach = (reach @ target.adjacency).tocsr()
        reach.data[:] = 1.0
        hit = np.asarray(reach[mapping[wrong], wrong]).ravel() > 0
        hops[hit & ~reached] = hop
        reached |= hit
    shares = [f"{hop}: {100 * np.mean(hops == hop):.0f}%" for hop in range(1, MAX_HOPS + 1)]
    shares.append(f"more: {100 * np.mean(hops > MAX_HOPS):.0f}%")
    adjacency = source.adjacency
    is_wrong = mapping != truth
    ring_wrong = (adjacency @ is_wrong.astype(float))[wrong] / np.maximum(np.diff(adjacency.indptr)[wrong], 1)
    return (f"{100 * len(wrong) / len(truth):.1f}% wrong; hops from the true vertex: {', '.join(shares)}; "
            f"a wrong vertex's 1-ring is {100 * ring_wrong.mean():.0f}% wrong on average")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--root", required=True, help="dataset root (with SCAPE/)")
    parser.add_argument("--pairs", nargs="+", required=True, metavar="SRC:TGT")
    parser.add_argument("--out", required=True, help="markdown file to write")
    args = parser.parse_args()
    lines = ["# Landmarks against the truth, per iteration (SCAPE, identity ground truth)", "",
             "Made by `benchmarks/diagnose_landmarks.py`. Precision: landmark pairs that are right; recall: right "
             "pairs that are landmarks.", ""]
    for spec in args.pairs:
        source_name, target_name = spec.split(":")
        source = Shape(load_mesh(Path(args.root) / "SCAPE" / f"{source_name}.off"))
        target = Shape(load_mesh(Path(args.root) / "SCAPE" / f"{target_name}.off"))
        lines += [f"## {source_name} -> {target_name}", "",
                  "| preset | protocol | iteration | accuracy (%) | landmarks | precision (%) | recall (%) |",
                  "|---|---|---|---|---|---|---|"]
        finals = []
        for preset, protocol in RUNS:
            rows, mapping, seconds = landmark_rows(source, target, preset, protocol)
            lines += rows
            finals.append(f"- {preset}, {protocol} ({seconds:.0f} s): {anatomy(source, target, mapping)}")
            print(f"{spec} {preset} {protocol}: {seconds:.0f} s", flush=True)
        lines += ["", "Final maps:", "", *finals, ""]
        with atomic_open(args.out, "w") as stream:
            stream.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
