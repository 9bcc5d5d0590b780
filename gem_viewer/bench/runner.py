"""Run the methods on the pairs of one dataset as Dask tasks: each job in a fresh process of
its own (so that its peak memory is its own), then one evaluation task per pair.

Jobs per pair: `baseline` (a process that only loads the meshes: the floor of every
peak-memory figure), `shot` (the SHOT map and, when wanted, SHOT + 2-hop), `zoomout`, `gem`
and `gem-released` (from that SHOT map; gem-released after gem), `grampa` and `pyfm`. The tasks of
all pairs run on every worker of the cluster at once (gem_viewer.batch.connect: a LocalCluster
here, or `--scheduler`); the scratch folder of the jobs is in the output folder, which the
workers of a cluster must share.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from ..batch import connect, dashboard
from ..engine.correspondence import provenance_header, write_correspondence
from ..engine.evaluate import Evaluator, GroundTruth, summarize
from ..engine.mesh import load_mesh
from ..engine.params import DEFAULT_PRESET, GemParameters
from . import methods
from .datasets import Pair
from .shuffle import shuffled_mesh, shuffled_truth

Say = Callable[[str], None]


@dataclass(frozen=True)
class Plan:
    dataset: str
    pairs: tuple[Pair, ...]
    methods: tuple[str, ...]
    gem_params: GemParameters  # protocol set per method
    baseline_pairs: frozenset[int] | None = None  # pair indices where methods.EXPENSIVE run (None: all)
    shuffle_seed: int | None = None  # targets' vertices and faces shuffled with this seed (None: as read)
    default_pairs: bool = True  # the dataset's default pair list (not --pairs)
    geodesics: str = "graph"  # how the errors are measured (engine.evaluate.GEODESICS)

    def parameters(self, method: str) -> GemParameters:
        if method == "gem-rigid":
            return GemParameters.preset(DEFAULT_PRESET)
        return replace(self.gem_params, protocol="released-code" if method == "gem-released" else "honest")


def run_job(job: dict, scratch: Path) -> dict:
    """One job in a fresh process (`job["id"]` names its files in `scratch`): its result
    ({"outputs": ..., "peak_memory_mb": ...}), or {"error": one line}."""
    job_path = scratch / f"{job['id']}.json"
    job_path.write_text(json.dumps(job))
    completed = subprocess.run([sys.executable, "-m", "gem_viewer.bench.worker", str(job_path), str(os.getpid())],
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


def run_job_after(job: dict, scratch: Path, shot: dict | None, *waited: dict) -> dict:
    """A job that waits for others: ZoomOut and 2D-GEM start from the SHOT job's map (`shot`,
    its result, when given); `waited` are results it only waits for."""
    if shot is not None and "error" not in shot:
        output = shot["outputs"]["shot"]
        job = {**job, "shot_map": output["map"], "shot_seconds": output["seconds"]}
    elif job["job"] == "zoomout":
        return {"error": f"no SHOT map to start from ({shot['error'] if shot else 'not computed'})"}
    return run_job(job, scratch)


@dataclass(frozen=True)
class PairJobs:
    """What the client decided for one pair before submitting it: sizes, ground truth, the methods."""

    index: int
    identity: bool  # the ground truth is the identity (not after shuffling)
    target_mesh: object  # as the methods see it (shuffled with --shuffle-target)
    truth: GroundTruth
    record: dict
    skipped: dict[str, dict]
    wanted: tuple[str, ...]


def plan_pair(plan: Plan, index: int) -> PairJobs:
    pair = plan.pairs[index]
    source_mesh, target_mesh = load_mesh(pair.source_path), load_mesh(pair.target_path)
    truth = pair.ground_truth(source_mesh.n_vertices, target_mesh.n_vertices)
    identity = pair.identity and plan.shuffle_seed is None  # a shuffled target's truth is no identity
    if plan.shuffle_seed is not None:
        target_mesh, new_index = shuffled_mesh(target_mesh, plan.shuffle_seed)
        truth = shuffled_truth(truth, new_index, plan.shuffle_seed)
    record = {"source": pair.source, "target": pair.target,
              # relative to where gem-bench ran: results are committed, a machine's paths are not
              "source_file": os.path.relpath(pair.source_path), "target_file": os.path.relpath(pair.target_path),
              "n_source": source_mesh.n_vertices, "n_target": target_mesh.n_vertices,
              "ground_truth": truth.description, "n_evaluated": truth.n_known,
              "mesh_notes": [f"{mesh.name}: {note}" for mesh in (source_mesh, target_mesh) for note in mesh.notes]}
    skipped, wanted = {}, []
    for method in plan.methods:
        reason = methods.skip_reason(method, identity, source_mesh.n_vertices, target_mesh.n_vertices)
        if not reason and method in methods.EXPENSIVE and plan.baseline_pairs is not None \
                and index not in plan.baseline_pairs:
            reason = f"run on the {len(plan.baseline_pairs)} smallest pairs only (--baselines-limit)"
        if reason:
            skipped[method] = {"status": "skipped", "reason": reason}
        else:
            wanted.append(method)
    return PairJobs(index, identity, target_mesh, truth, record, skipped, tuple(wanted))


# Longest first, so that two workers overlap GRAMPA with SHOT -> ZoomOut (the longest chain);
# the pyFM pipeline needs nothing and fills the gap while SHOT runs.
JOB_PRIORITY = {"grampa": 7, "shot": 6, "pyfm": 5, "zoomout": 4, "gem": 3, "gem-rigid": 3, "gem-released": 2,
                "baseline": 1}


def submit_pair(client, plan: Plan, jobs: PairJobs, scratch: Path, maps_dir: Path, priority: int):
    """The pair's jobs as Dask tasks (shot before zoomout and gem; gem before gem-released, which
    then reads its eigenpairs from the disk cache), and the task that evaluates their maps."""
    pair = plan.pairs[jobs.index]
    base = {"source": str(pair.source_path), "target": str(pair.target_path), "identity": jobs.identity,
            "shuffle_target": plan.shuffle_seed, "shot_map": None, "shot_seconds": None}
    token = f"{jobs.index:03d}-{pair.source}__{pair.target}"
    wanted = set(jobs.wanted)

    def submit(name: str, function, *args, **job):
        return client.submit(function, {**base, **job, "job": name, "id": f"{token}-{name}"}, scratch, *args,
                             key=f"{name}-{token}-{uuid.uuid4().hex[:8]}", priority=priority + JOB_PRIORITY[name])

    futures = {"baseline": submit("baseline", run_job)}
    if {"shot", "shot-2hop", "zoomout"} & wanted:
        futures["shot"] = submit("shot", run_job, params=plan.gem_params.to_dict(), with_rounds="shot-2hop" in wanted)
    for name in ("grampa", "pyfm"):
        if name in wanted:
            futures[name] = submit(name, run_job)
    if "zoomout" in wanted:
        futures["zoomout"] = submit("zoomout", run_job_after, futures["shot"])
    # When the source is the larger shape, the SHOT map as stored (inverted, gaps filled) is
    # not the one 2D-GEM builds internally: 2D-GEM then computes its own.
    gem_shot = futures.get("shot") if jobs.record["n_source"] <= jobs.record["n_target"] else None
    for name in ("gem", "gem-rigid", "gem-released"):
        if name in wanted:
            waited = (futures["gem"],) if name == "gem-released" and "gem" in futures else ()
            params = plan.parameters(name)
            # With nearest ties the 2-hop step starts from the SHOT map without the pairs that score 0
            # (gem.without_zero_scores), which only the descriptors tell: that run computes its own, as
            # gem-match does (from the shared map TOSCA_r david0 -> 1 scored 1.44, gem-match's map 1.29).
            shot = gem_shot if params.two_hop_ties == "index" else None
            futures[name] = submit(name, run_job_after, shot, *waited, params=params.to_dict())
    return client.submit(finish_pair, plan, jobs, futures, maps_dir,
                         key=f"evaluate-{token}-{uuid.uuid4().hex[:8]}", priority=priority)


def finish_pair(plan: Plan, jobs: PairJobs, outputs: dict[str, dict], maps_dir: Path) -> dict:
    """The pair's record: each method's map written and evaluated, or why it failed or was skipped."""
    pair = plan.pairs[jobs.index]
    record = dict(jobs.record, baseline_memory_mb=outputs["baseline"].get("peak_memory_mb"))
    results: dict[str, dict] = dict(jobs.skipped)
    for name in jobs.wanted:
        result = outputs["shot" if name in ("shot", "shot-2hop") else name]
        if "error" in result:
            results[name] = {"status": "failed", "reason": result["error"]}
        else:
            output = result["outputs"][name]
            results[name] = {"status": "ok", **output, "map": np.load(output["map"])}
    evaluated = [name for name in plan.methods if results[name]["status"] == "ok"]
    maps = [results[name]["map"] for name in evaluated]
    for name, summary in zip(evaluated, evaluate_jointly(jobs.target_mesh, jobs.truth, maps, plan.geodesics)):
        entry = results[name]
        map_path = maps_dir / f"{pair.source}__{pair.target}__{name}.txt"
        write_correspondence(map_path, entry.pop("map"), header=provenance_header(
            pair.source_path, pair.target_path, plan.parameters(name) if name.startswith("gem") else None,
            method=name, description=methods.DESCRIPTIONS[name]))
        summary.pop("curve_thresholds")
        entry.update(summary, map=str(map_path.relative_to(maps_dir.parent)))
    record["methods"] = {name: results[name] for name in plan.methods}
    return record


def evaluate_jointly(target_mesh, truth: GroundTruth, correspondences: list[np.ndarray],
                     geodesics: str = "graph") -> list[dict]:
    """Summaries of several maps into one target, uncapped (so the mean error is complete), the
    distances measured with `geodesics`.

    One evaluator call on the maps laid end to end runs one Dijkstra per true target
    vertex that any map misses, instead of one per map.
    """
    if not correspondences:
        return []
    n, count = len(truth.targets), len(correspondences)
    sources, targets = truth.pairs
    stacked = GroundTruth(np.tile(truth.targets, count), truth.description,
                          (np.concatenate([sources + n * i for i in range(count)]), np.tile(targets, count)))
    errors = Evaluator(target_mesh, geodesics).errors(np.concatenate(correspondences), stacked)
    return [summarize(part) for part in np.split(errors, len(correspondences))]


def run_dataset(plan: Plan, out_dir: Path, on_pair: Callable[[dict], None], say: Say, *,
                workers: int | None = None, scheduler: str | None = None) -> dict:
    """All pairs of the plan, their methods as tasks on a Dask cluster (see gem_viewer.batch.connect);
    `on_pair(section)` after each pair, so partial results are kept."""
    from distributed import as_completed

    maps_dir = out_dir / "maps"
    maps_dir.mkdir(parents=True, exist_ok=True)
    section = {"dataset": plan.dataset, "methods": list(plan.methods),
               "parameters": {name: plan.parameters(name).to_dict() for name in ("gem", "gem-rigid", "gem-released")
                              if name in plan.methods},
               "shuffle_target": plan.shuffle_seed, "default_pairs": plan.default_pairs, "geodesics": plan.geodesics,
               "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "load_average_start": _load_average(),
               "pairs": []}
    started = time.perf_counter()
    records: dict[int, dict] = {}
    with tempfile.TemporaryDirectory(prefix=".gem-bench-", dir=out_dir) as scratch, \
            connect(workers, scheduler) as client:
        section["workers"] = len(client.scheduler_info()["workers"])
        say(f"{section['workers']} workers; dashboard: {dashboard(client) or 'not available'}")
        futures = {submit_pair(client, plan, plan_pair(plan, index), Path(scratch), maps_dir,
                               10 * (len(plan.pairs) - index)): index for index in range(len(plan.pairs))}
        for future in as_completed(futures):
            index = futures[future]
            record = records[index] = future.result()
            say(f"[{len(records)}/{len(plan.pairs)}] {plan.dataset} {plan.pairs[index].label}")
            for name, entry in record["methods"].items():
                if entry["status"] == "ok":
                    say(f"  {name}: {entry['seconds']:.1f} s, peak {entry['peak_memory_mb']:.0f} MB")
            section["pairs"] = [records[i] for i in sorted(records)]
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
