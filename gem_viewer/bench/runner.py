"""Run the methods on the pairs of one dataset: a worker process per job, then one evaluation per pair.

Jobs per pair, in order: `baseline` (a process that only loads the meshes: the floor of
every peak-memory figure), `shot` (the SHOT map and, when wanted, SHOT + 2-hop), then
`zoomout`, `gem` and `gem-released` (all three from that SHOT map), `grampa`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from ..engine.correspondence import provenance_header, write_correspondence
from ..engine.evaluate import Evaluator, GroundTruth, summarize
from ..engine.mesh import load_mesh
from ..engine.params import GemParameters
from ..engine.shuffle import shuffled_mesh, shuffled_truth
from . import methods
from .datasets import Pair

Say = Callable[[str], None]


@dataclass(frozen=True)
class Plan:
    dataset: str
    pairs: tuple[Pair, ...]
    methods: tuple[str, ...]
    gem_params: GemParameters  # protocol set per method
    baseline_pairs: frozenset[int] | None = None  # pair indices where GRAMPA and ZoomOut run (None: all)
    shuffle_seed: int | None = None  # targets' vertices and faces shuffled with this seed (None: as read)
    default_pairs: bool = True  # the dataset's default pair list (not --pairs)

    def parameters(self, method: str) -> GemParameters:
        if method == "gem-rigid":
            return GemParameters.preset("rigid-landmarks")
        return replace(self.gem_params, protocol="released-code" if method == "gem-released" else "honest")


class Worker:
    """Runs jobs in fresh processes inside one scratch folder."""

    def __init__(self, scratch: Path):
        self.scratch = scratch
        self.count = 0

    def run(self, job: dict) -> dict:
        """The job's result ({"outputs": ..., "peak_memory_mb": ...}), or {"error": one line}."""
        self.count += 1
        job_path = self.scratch / f"job{self.count:04d}-{job['job']}.json"
        job_path.write_text(json.dumps(job))
        completed = subprocess.run([sys.executable, "-m", "gem_viewer.bench.worker", str(job_path)],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        if completed.returncode != 0:
            lines = [line for line in completed.stderr.splitlines() if line.startswith("error: ")]
            if lines:
                reason = lines[-1][len("error: "):]
            elif completed.returncode < 0:
                reason = f"worker killed by signal {-completed.returncode} (out of memory?)"
            else:
                reason = f"worker exited with status {completed.returncode}"
            return {"error": reason}
        return json.loads(job_path.with_suffix(".result.json").read_text())


def run_pair(plan: Plan, index: int, worker: Worker, maps_dir: Path, say: Say) -> dict:
    """Every method of the plan on pair `index`: maps written, each evaluated; the pair's record."""
    pair = plan.pairs[index]
    source_mesh, target_mesh = load_mesh(pair.source_path), load_mesh(pair.target_path)
    truth = pair.ground_truth(source_mesh.n_vertices, target_mesh.n_vertices)
    identity = pair.identity and plan.shuffle_seed is None  # a shuffled target's truth is no identity
    if plan.shuffle_seed is not None:
        target_mesh, new_index = shuffled_mesh(target_mesh, plan.shuffle_seed)
        truth = shuffled_truth(truth, new_index, plan.shuffle_seed)
    record = {"source": pair.source, "target": pair.target,
              "source_file": str(pair.source_path), "target_file": str(pair.target_path),
              "n_source": source_mesh.n_vertices, "n_target": target_mesh.n_vertices,
              "ground_truth": truth.description, "n_evaluated": truth.n_known,
              "mesh_notes": [f"{mesh.name}: {note}" for mesh in (source_mesh, target_mesh) for note in mesh.notes]}
    job_base = {"source": str(pair.source_path), "target": str(pair.target_path), "identity": identity,
                "shuffle_target": plan.shuffle_seed}
    results: dict[str, dict] = {}
    wanted = []
    for method in plan.methods:
        reason = methods.skip_reason(method, identity, source_mesh.n_vertices, target_mesh.n_vertices)
        if not reason and method in methods.EXPENSIVE and plan.baseline_pairs is not None \
                and index not in plan.baseline_pairs:
            reason = f"run on the {len(plan.baseline_pairs)} smallest pairs only (--baselines-limit)"
        if reason:
            results[method] = {"status": "skipped", "reason": reason}
        else:
            wanted.append(method)

    baseline = worker.run({**job_base, "job": "baseline"})
    record["baseline_memory_mb"] = baseline.get("peak_memory_mb")

    def collect(result: dict, names: list[str]) -> None:
        for name in names:
            if "error" in result:
                results[name] = {"status": "failed", "reason": result["error"]}
            else:
                output = result["outputs"][name]
                results[name] = {"status": "ok", **output, "map": np.load(output["map"])}
                say(f"  {name}: {output['seconds']:.1f} s, peak {output['peak_memory_mb']:.0f} MB")

    shot_map_file, shot_seconds = None, None
    if {"shot", "shot-2hop", "zoomout"} & set(wanted):
        shot = worker.run({**job_base, "job": "shot", "params": plan.gem_params.to_dict(),
                           "with_rounds": "shot-2hop" in wanted})
        collect(shot, [name for name in ("shot", "shot-2hop") if name in wanted])
        if "error" not in shot:
            shot_map_file = shot["outputs"]["shot"]["map"]
            shot_seconds = shot["outputs"]["shot"]["seconds"]
        elif "zoomout" in wanted:
            results["zoomout"] = {"status": "failed", "reason": f"no SHOT map to start from ({shot['error']})"}
            wanted.remove("zoomout")
    # When the source is the larger shape, the SHOT map as stored (inverted, gaps filled) is
    # not the one 2D-GEM builds internally: 2D-GEM then computes its own.
    gem_start = shot_map_file if source_mesh.n_vertices <= target_mesh.n_vertices else None
    for method in ("zoomout", "gem", "gem-rigid", "gem-released", "grampa"):
        if method not in wanted:
            continue
        job = {**job_base, "job": method, "shot_map": shot_map_file, "shot_seconds": shot_seconds}
        if method.startswith("gem"):
            job.update(params=plan.parameters(method).to_dict(), shot_map=gem_start)
        collect(worker.run(job), [method])

    evaluated = [name for name in plan.methods if results[name]["status"] == "ok"]
    say(f"  evaluating {len(evaluated)} maps")
    for name, summary in zip(evaluated, evaluate_jointly(target_mesh, truth, [results[n]["map"] for n in evaluated])):
        entry = results[name]
        map_path = maps_dir / f"{pair.source}__{pair.target}__{name}.txt"
        write_correspondence(map_path, entry.pop("map"), header=provenance_header(
            pair.source_path, pair.target_path, plan.parameters(name) if name.startswith("gem") else None,
            method=name, description=methods.DESCRIPTIONS[name]))
        summary.pop("curve_thresholds")
        entry.update(summary, map=str(map_path.relative_to(maps_dir.parent)))
    record["methods"] = {name: results[name] for name in plan.methods}
    return record


def evaluate_jointly(target_mesh, truth: GroundTruth, correspondences: list[np.ndarray]) -> list[dict]:
    """Summaries of several maps into one target, uncapped (so the mean error is exact).

    One evaluator call on the maps laid end to end runs one Dijkstra per true target
    vertex that any map misses, instead of one per map.
    """
    if not correspondences:
        return []
    stacked = GroundTruth(np.tile(truth.targets, len(correspondences)), truth.description)
    errors = Evaluator(target_mesh).errors(np.concatenate(correspondences), stacked)
    return [summarize(part) for part in np.split(errors, len(correspondences))]


def run_dataset(plan: Plan, out_dir: Path, on_pair: Callable[[dict], None], say: Say) -> dict:
    """All pairs of the plan; `on_pair(section)` after each, so partial results are kept."""
    maps_dir = out_dir / "maps"
    maps_dir.mkdir(parents=True, exist_ok=True)
    section = {"dataset": plan.dataset, "methods": list(plan.methods),
               "parameters": {name: plan.parameters(name).to_dict() for name in ("gem", "gem-rigid", "gem-released")
                              if name in plan.methods},
               "shuffle_target": plan.shuffle_seed, "default_pairs": plan.default_pairs,
               "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "load_average_start": _load_average(),
               "pairs": []}
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix=".gem-bench-", dir=out_dir) as scratch:
        worker = Worker(Path(scratch))
        for index, pair in enumerate(plan.pairs, 1):
            say(f"[{index}/{len(plan.pairs)}] {plan.dataset} {pair.label}")
            section["pairs"].append(run_pair(plan, index - 1, worker, maps_dir, say))
            section.update(wall_seconds=round(time.perf_counter() - started, 1), load_average_end=_load_average(),
                           averages=averages(section["pairs"], plan.methods))
            on_pair(section)
    return section


def smallest_pairs(pairs: tuple[Pair, ...], count: int) -> frozenset[int]:
    """Indices of the `count` pairs with the fewest vertices (ties: list order)."""
    sizes = [load_mesh(pair.source_path).n_vertices + load_mesh(pair.target_path).n_vertices for pair in pairs]
    return frozenset(sorted(range(len(pairs)), key=lambda i: (sizes[i], i))[:count])


def averages(records: list[dict], method_names: tuple[str, ...]) -> dict:
    """Per method, over the pairs it ran on: mean accuracy, curve, error and seconds; largest peak."""
    table = {}
    for name in method_names:
        done = [record["methods"][name] for record in records if record["methods"][name]["status"] == "ok"]
        errors = [entry["mean_error"] for entry in done]
        table[name] = {
            "n_pairs": len(done), "n_skipped": sum(r["methods"][name]["status"] == "skipped" for r in records),
            "n_failed": sum(r["methods"][name]["status"] == "failed" for r in records),
            "accuracy_at_0": float(np.mean([entry["accuracy_at_0"] for entry in done])) if done else None,
            "curve": np.mean([entry["curve"] for entry in done], axis=0).tolist() if done else None,
            "mean_error": float(np.mean(errors)) if done and None not in errors else None,
            "seconds": float(np.mean([entry["seconds"] for entry in done])) if done else None,
            "peak_memory_mb": max(entry["peak_memory_mb"] for entry in done) if done else None,
        }
    return table


def _load_average() -> list[float] | None:
    try:
        return [round(value, 2) for value in os.getloadavg()]
    except OSError:
        return None
