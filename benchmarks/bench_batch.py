"""gem-batch on real data: throughput with 1 and 2 workers, the scheduler's overhead per pair,
shipping a shape's operators between workers against recomputing them, and the gain from
sharing a template's operators.

    python benchmarks/bench_batch.py [--root ../shared/datasets] [--only ship,overhead,throughput,share]

Every run starts from an empty eigenpair cache. Prints each line as it is measured and
writes them all to benchmarks/results/batch.md.
"""

from __future__ import annotations

import argparse
import logging
import os
import pickle
import statistics
import tempfile
import time
from pathlib import Path

from gem_viewer.batch import BatchPair, run_batch
from gem_viewer.batch.tasks import prepare_shape
from gem_viewer.engine.params import GemParameters

REPO = Path(__file__).resolve().parents[1]

LINES: list[str] = []
ISOMETRIC, NON_ISOMETRIC = GemParameters.preset("isometric"), GemParameters.preset("non-isometric")
KIDS = ("kid02", "kid04", "kid05", "kid07")
SCAPE = (("mesh000", "mesh001"), ("mesh002", "mesh003"))


def report(line: str) -> None:
    print(line, flush=True)
    LINES.append(line)


def load() -> str:
    return " / ".join(f"{value:.1f}" for value in os.getloadavg())


def cluster(workers: int):
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
                           silence_logs=logging.CRITICAL)
    return cluster, Client(cluster)


def topkids_pairs(root: Path, template: Path | None = None) -> list[BatchPair]:
    """kid_i -> kid00; with `template`, kid00 through a distinct symlink per pair (no sharing)."""
    folder = root / "TOPKIDS"
    pairs = []
    for kid in KIDS:
        target = folder / "kid00.off"
        if template is not None:
            (template / kid).mkdir()
            (template / kid / "kid00.off").symlink_to(target)
            target = template / kid / "kid00.off"
        pairs.append(BatchPair(folder / f"{kid}.off", target, gt_refs=(folder / f"{kid}_ref.txt",)))
    return pairs


def scape_pairs(root: Path) -> list[BatchPair]:
    return [BatchPair(root / "SCAPE" / f"{a}.off", root / "SCAPE" / f"{b}.off", gt="identity") for a, b in SCAPE]


def timed_batch(pairs, params, workers: int) -> tuple[float, list[dict]]:
    """Wall seconds of run_batch on a fresh cluster (its start-up excluded) and the rows."""
    cluster_, client = cluster(workers)
    try:
        with tempfile.TemporaryDirectory() as out:
            started = time.perf_counter()
            rows = run_batch(pairs, params, out, client=client)
            return time.perf_counter() - started, rows
    finally:
        client.close()
        cluster_.close()


def bench_ship(root: Path) -> None:
    """Compute a shape's operators on worker A; time moving them to worker B against recomputing."""
    from distributed import wait

    for label, path, params, balls in (("SCAPE mesh000, isometric (k 500, 120-balls)", root / "SCAPE/mesh000.off",
                                        ISOMETRIC, (120,)),
                                       ("TOPKIDS kid00, non-isometric (SHOT only)", root / "TOPKIDS/kid00.off",
                                        NON_ISOMETRIC, ())):
        cluster_, client = cluster(2)
        try:
            a, b = list(client.scheduler_info()["workers"])
            started = time.perf_counter()
            shape = client.submit(prepare_shape, path, params.to_dict(), balls, workers=[a], pure=False)
            wait(shape)
            compute = time.perf_counter() - started
            size = client.submit(lambda s: len(pickle.dumps(s)), shape, workers=[a], pure=False).result()
            trips = []
            for _ in range(3):  # the scheduler's round trip with nothing to move, to subtract
                started = time.perf_counter()
                client.submit(lambda: 0, workers=[b], pure=False).result()
                trips.append(time.perf_counter() - started)
            started = time.perf_counter()
            client.submit(lambda s: s.n_vertices, shape, workers=[b], pure=False).result()
            move = time.perf_counter() - started - statistics.median(trips)
            report(f"ship    {label}: compute {compute:6.2f} s, move to another worker {move:5.2f} s "
                   f"({size / 1e6:.0f} MB pickled, {size / 1e6 / max(move, 1e-3):.0f} MB/s); load {load()}")
        finally:
            client.close()
            cluster_.close()


def bench_overhead() -> None:
    """The runner's graph (inspect, 2 shapes, pair) with tasks that do nothing: seconds per pair."""
    from distributed import as_completed

    n_pairs = 200
    for workers in (1, 2):
        cluster_, client = cluster(workers)
        try:
            started = time.perf_counter()
            futures = []
            for index in range(n_pairs):
                shapes = [client.submit(lambda i: i, client.submit(lambda i: i, (index, side), pure=False),
                                        pure=False) for side in (0, 1)]
                futures.append(client.submit(lambda s, t: 0, *shapes, pure=False))
            for _ in as_completed(futures):
                pass
            wall = time.perf_counter() - started
            report(f"overhead {workers} workers: {n_pairs} empty pairs (5 tasks each) in {wall:.2f} s: "
                   f"{wall / n_pairs * 1000:.1f} ms per pair wall, {wall * workers / n_pairs * 1000:.1f} ms of a "
                   f"worker per pair; load {load()}")
        finally:
            client.close()
            cluster_.close()


def bench_throughput(root: Path) -> None:
    for label, pairs, params in (("TOPKIDS kid_i -> kid00, non-isometric", topkids_pairs(root), NON_ISOMETRIC),
                                 ("SCAPE, isometric", scape_pairs(root), ISOMETRIC)):
        for workers in (1, 2):
            with tempfile.TemporaryDirectory() as cache:
                os.environ["GEM_VIEWER_CACHE"] = cache  # the workers inherit it: cold eigenpairs
                wall, rows = timed_batch(pairs, params, workers)
            statuses = {row["status"] for row in rows}
            accuracy = statistics.mean(row["accuracy_at_0"] for row in rows) * 100
            report(f"throughput {label}, {workers} worker(s): {len(pairs)} pairs in {wall:6.1f} s = "
                   f"{len(pairs) / wall * 3600:5.0f} pairs/hour; per pair {statistics.mean(r['seconds'] for r in rows):.1f} s "
                   f"in its task, peak {max(r['peak_memory_mb'] for r in rows):.0f} MB; accuracy {accuracy:.1f}%; "
                   f"{statuses}; load {load()}")


def bench_share(root: Path) -> None:
    """The same TOPKIDS pairs with kid00 as one shape, then through a symlink per pair (so one
    kid00 shape task per pair): the worker time in shape tasks, from the task stream (the wall
    time on this loaded machine moves more than the gain)."""
    from distributed import get_task_stream

    for label, params, kids in (("non-isometric", NON_ISOMETRIC, 2), ("isometric", ISOMETRIC, 2)):
        seconds = {}
        for mode in ("shared", "one per pair"):
            with tempfile.TemporaryDirectory() as scratch, tempfile.TemporaryDirectory() as cache, \
                    tempfile.TemporaryDirectory() as out:
                os.environ["GEM_VIEWER_CACHE"] = cache
                pairs = topkids_pairs(root, None if mode == "shared" else Path(scratch))[:kids]
                cluster_, client = cluster(2)
                try:
                    with get_task_stream(client) as stream:
                        rows = run_batch(pairs, params, out, client=client)
                finally:
                    client.close()
                    cluster_.close()
            assert {row["status"] for row in rows} == {"done"}, rows
            spans = [(task["key"].split("-")[0], sum(part["stop"] - part["start"] for part in task["startstops"]
                                                      if part["action"] == "compute")) for task in stream.data]
            seconds[mode] = {kind: sum(t for k, t in spans if k == kind) for kind in ("shape", "pair")}
        saved = seconds["one per pair"]["shape"] - seconds["shared"]["shape"]
        total = sum(seconds["one per pair"].values())
        report(f"share   TOPKIDS {kids} kids -> kid00, {label}: worker seconds in shape tasks "
               f"{seconds['shared']['shape']:.1f} shared, {seconds['one per pair']['shape']:.1f} with kid00 once per "
               f"pair (pair tasks {seconds['shared']['pair']:.1f} / {seconds['one per pair']['pair']:.1f}): sharing "
               f"saves {saved:.1f} s, {saved / total * 100:.0f}% of the batch's worker time; load {load()}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default=str(REPO.parent / "shared" / "datasets"))
    parser.add_argument("--only", default="ship,overhead,throughput,share")
    args = parser.parse_args()
    root = Path(args.root).absolute()  # symlinks to its meshes must not be relative
    report(f"{time.strftime('%Y-%m-%d %H:%M')}, {len(os.sched_getaffinity(0))} CPUs, load before: {load()}")
    for name in args.only.split(","):
        {"ship": lambda: bench_ship(root), "overhead": bench_overhead,
         "throughput": lambda: bench_throughput(root), "share": lambda: bench_share(root)}[name]()
    report(f"load after: {load()}")
    output = REPO / "benchmarks" / "results" / "batch.md"
    previous = output.read_text() if output.exists() else "# gem-batch on real data (benchmarks/bench_batch.py)\n"
    output.write_text(previous + "\n```\n" + "\n".join(LINES) + "\n```\n")


if __name__ == "__main__":
    main()
