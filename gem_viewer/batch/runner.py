"""run_batch: pairs and parameters in, DIR/<source>__<target>.txt maps and DIR/summary.csv out.

The task graph on the Dask scheduler: one `inspect` task per distinct mesh (its size decides
which shape is mapped into the other, and so which geodesic balls it needs), one `shape` task
per distinct mesh for its operators (SHOT, 2-rings, eigenpairs, geodesic balls), and one
`pair` task per pair depending on its two shapes: a template matched to 100 shapes is
preprocessed once, and its operators travel to the workers that need them (moving them costs
a fraction of a second where computing them costs seconds: benchmarks/results/batch.md).

Faults: a pair that raises is recorded as failed with its one-line error and the batch goes
on; a pair whose worker dies is retried on another worker by the scheduler (up to
distributed.scheduler.allowed-failures times); maps and summary.csv are written atomically,
summary.csv at most once a second and on the way out, so Ctrl-C keeps every finished map and
its row (a crash of the client, the rows of its last second).
Resume: a pair whose row says done, whose map exists and whose inputs (the bytes of both
meshes and of the ground truth, and the parameters) are unchanged is skipped without
touching the cluster.
"""

from __future__ import annotations

import csv
import hashlib
import io
import os
import time
import uuid
from pathlib import Path
from typing import Callable, Iterable

from ..engine.atomic import atomic_open, check_output
from ..engine.errors import ParameterError, describe_error
from ..engine.gem import check_run
from ..engine.params import GemParameters
from . import tasks
from .cluster import connect, dashboard
from .pairs import BatchError, BatchPair, file_hash, inputs_key, parameters_hash

SUMMARY = "summary.csv"
COLUMNS = ("source", "target", "status", "error", "seconds", "peak_memory_mb", "landmarks", "accuracy_at_0",
           "mean_error", "n_evaluated", "map", "n_source", "n_target", "inputs", "curve")
FINISHED = ("done", "skipped")
SUMMARY_EVERY = 1.0  # seconds
Say = Callable[[str], None]


def run_batch(pairs: list[BatchPair], params: GemParameters, out_dir: str | Path, *, workers: int | None = None,
              scheduler: str | None = None, client=None, say: Say | None = None,
              inputs: Iterable[str | os.PathLike | None] = (), geodesics: str = "graph") -> list[dict]:
    """Match every pair; the summary rows in the pairs' order (status done, failed or skipped).

    `client`: a distributed.Client to use (else one is made from `workers` / `scheduler`,
    see cluster.connect). `say` gets the progress lines. `inputs`: files besides the pairs'
    that no output may replace (the pairs CSV). `geodesics`: how the errors against ground truth are
    measured (engine.evaluate.GEODESICS). A row's `curve` is its accuracy curve (CURVE_THRESHOLDS;
    in summary.csv space-separated). Outputs that cannot be written, or would
    replace an input, raise OutputFileError before any work.
    """
    say = say or (lambda text: None)
    out_dir = Path(out_dir).absolute()  # the workers (--scheduler: elsewhere) do not share the client's folder
    inputs = [*inputs, *(path for pair in pairs for path in pair.input_files)]
    check_output(out_dir / SUMMARY, inputs)  # before any work: a read-only folder or summary, or an input
    previous = read_summary(out_dir / SUMMARY)
    params_hash = parameters_hash(params)
    hashes = {path: file_hash(path) for pair in pairs for path in pair.input_files}
    keys = {pair.name: inputs_key(pair, hashes, params_hash, geodesics) for pair in pairs}
    rows: dict[str, dict] = {}
    for pair in pairs:
        old = previous.get(pair.name)
        if (old and old["status"] in FINISHED and keys[pair.name] and old["inputs"] == keys[pair.name]
                and (out_dir / pair.name).is_file()):
            rows[pair.name] = {**old, "status": "skipped"}
    todo = [pair for pair in pairs if pair.name not in rows]
    for pair in todo:
        if os.path.lexists(out_dir / pair.name):  # only an existing file can be an input (or a device)
            check_output(out_dir / pair.name, inputs)
    say(f"{len(pairs)} pairs: {len(rows)} already done with the same inputs, {len(todo)} to run")
    # A mesh that cannot even be read fails its pairs here, without a cluster (load_mesh says why at once).
    unreadable = {path: tasks.inspect_mesh(path) for pair in todo for path in (pair.source, pair.target)
                  if hashes[path] is None}
    batch = _Batch(todo, params, out_dir, keys, rows, pairs, say, geodesics)
    try:
        for pair in todo:
            error = next((unreadable[path] for path in (pair.source, pair.target) if path in unreadable), None)
            if isinstance(error, str):
                batch.finish(pair, {"status": "failed", "error": error})
        if batch.remaining():
            with _client(client, workers, scheduler) as active:
                batch.run(active)
    finally:  # also on Ctrl-C: every finished pair keeps its row
        batch.write()
    return [rows[pair.name] for pair in pairs if pair.name in rows]


def read_summary(path: Path) -> dict[str, dict]:
    """The rows of an earlier summary.csv by map name ({} when there is none or it is unreadable);
    BatchError when it is some other CSV, which the batch would replace."""
    try:
        with open(path, newline="") as stream:
            reader = csv.DictReader(stream)
            missing = [name for name in ("map", "status", "inputs") if name not in (reader.fieldnames or ())]
            if missing:
                raise BatchError(f"{path}: is not a gem-batch summary (no {', '.join(missing)} column), and the "
                                 "batch would replace it: move it or choose another --out-dir")
            return {row["map"]: {**row, "curve": _read_curve(row.get("curve"))} for row in reader if row.get("map")}
    except (OSError, csv.Error):
        return {}


def write_summary(path: Path, rows: list[dict]) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, COLUMNS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({name: "" if row.get(name) is None else row[name] for name in COLUMNS}
                        | {"curve": " ".join(repr(float(value)) for value in row.get("curve") or ())})  # round-trips
    with atomic_open(path, "w", newline="") as stream:
        stream.write(buffer.getvalue())


def _read_curve(text: str | None) -> list[float] | None:
    """A summary row's curve column (written by write_summary); None when absent or not numbers."""
    try:
        values = [float(value) for value in (text or "").split()]
    except ValueError:
        return None
    return values or None


def _client(client, workers: int | None, scheduler: str | None):
    if client is not None:
        from contextlib import nullcontext

        return nullcontext(client)
    return connect(workers, scheduler)


class _Batch:
    """One submission of the task graph and the collection of its results."""

    def __init__(self, todo: list[BatchPair], params: GemParameters, out_dir: Path, keys: dict,
                 rows: dict[str, dict], order: list[BatchPair], say: Say, geodesics: str):
        self.client, self.todo, self.params, self.out_dir = None, todo, params, out_dir
        self.geodesics = geodesics
        self.keys, self.rows, self.order, self.say = keys, rows, order, say
        self.token = uuid.uuid4().hex[:8]  # keys unique per run: a shared scheduler may hold an earlier one's
        self.done = self.failed = 0
        self.started = time.perf_counter()
        self.written = 0.0

    def _key(self, kind: str, path: Path) -> str:
        """A task's name: readable on the dashboard, and unique per file (two meshes may share a stem)."""
        digest = hashlib.sha1(str(path).encode()).hexdigest()[:8]
        return f"{kind}-{path.stem}-{digest}-{self.token}"

    def remaining(self) -> list[BatchPair]:
        return [pair for pair in self.todo if pair.name not in self.rows]

    def run(self, client) -> None:
        self.client = client
        link = dashboard(client)
        self.say(f"{len(self.client.scheduler_info()['workers'])} workers; dashboard: "
                 f"{link or 'not available (pip install bokeh)'}")
        self._match(self._inspect())

    def _inspect(self) -> list[tuple[BatchPair, tasks.MeshInfo, tasks.MeshInfo]]:
        pending = self.remaining()
        paths = list(dict.fromkeys(path for pair in pending for path in (pair.source, pair.target)))
        futures = {path: self.client.submit(tasks.inspect_mesh, path, key=self._key("inspect", path))
                   for path in paths}
        infos, errors = {}, {}
        for path, future in futures.items():
            try:
                result = future.result()
            except Exception as error:
                result = _one_line(error)
            if isinstance(result, str):  # a bad mesh fails its pairs only
                errors[path] = result
            else:
                infos[path] = result
        runnable = []
        for pair in pending:
            bad = next((errors[path] for path in (pair.source, pair.target) if path in errors), None)
            if bad is None:
                source, target = infos[pair.source], infos[pair.target]
                smaller = pair.source if source.n_vertices <= target.n_vertices else pair.target
                try:
                    check_run(self.params, source.n_vertices, target.n_vertices,
                              identity_ground_truth=pair.gt == "identity", smaller_label=str(smaller))
                except ParameterError as error:
                    bad = str(error)
            if bad is None:
                runnable.append((pair, infos[pair.source], infos[pair.target]))
            else:
                self.finish(pair, {"status": "failed", "error": bad})
        return runnable

    def _match(self, runnable) -> None:
        from distributed import as_completed

        params = self.params.to_dict()
        roles: dict[Path, set[str]] = {}
        for pair, source, target in runnable:
            smaller, larger = (pair.source, pair.target) if source.n_vertices <= target.n_vertices \
                else (pair.target, pair.source)
            roles.setdefault(smaller, set()).add("m")  # the roles of engine.plan
            roles.setdefault(larger, set()).add("n")
        shapes, users, futures = {}, {}, {}
        # Earlier pairs first, each with its shapes, so that workers finish pairs (and free
        # their shapes) instead of preprocessing every mesh before the first pair.
        for index, (pair, source, target) in enumerate(runnable):
            priority = len(runnable) - index
            for path in (pair.source, pair.target):
                if path not in shapes:
                    shapes[path] = self.client.submit(tasks.prepare_shape, path, params, tuple(sorted(roles[path])),
                                                      key=self._key("shape", path), priority=priority)
                users[path] = users.get(path, 0) + 1
            future = self.client.submit(tasks.match_pair, pair, shapes[pair.source], shapes[pair.target], params,
                                        self.out_dir, self.geodesics, key=f"pair-{pair.name}-{self.token}", priority=priority)
            futures[future] = (pair, source, target)
        try:
            for future in as_completed(futures):
                pair, source, target = futures.pop(future)
                try:
                    result = future.result()
                except Exception as error:  # the worker died each time, or its shapes failed
                    result = {"error": _one_line(error)}
                row = {"status": "failed" if "error" in result else "done", **result}
                row.update(n_source=source.n_vertices, n_target=target.n_vertices)
                self.finish(pair, row)
                for path in (pair.source, pair.target):  # the last pair of a shape frees its operators
                    users[path] -= 1
                    if users[path] == 0:
                        del shapes[path]
        finally:
            for future in futures:
                future.cancel()

    def finish(self, pair: BatchPair, row: dict) -> None:
        self.rows[pair.name] = {"source": str(pair.source), "target": str(pair.target), "map": pair.name,
                                "inputs": self.keys[pair.name] or "", **row}
        if row["status"] == "done":
            self.done += 1
        else:
            self.failed += 1
        # Rewritten at most once a second (10,000 rows take ~20 ms): a crash loses at most
        # that second's rows, whose maps are there and are redone on resume.
        if time.perf_counter() - self.written >= SUMMARY_EVERY:
            self.write()
        finished = self.done + self.failed
        elapsed = time.perf_counter() - self.started
        eta = elapsed / finished * (len(self.todo) - finished)
        outcome = (f"done in {row['seconds']:.1f} s" if row["status"] == "done" else f"failed: {row['error']}")
        self.say(f"[{self.done} done, {self.failed} failed, {len(self.todo)} total; ETA {_duration(eta)}] "
                 f"{pair.name} {outcome}")

    def write(self) -> None:
        self.written = time.perf_counter()
        write_summary(self.out_dir / SUMMARY, [self.rows[pair.name] for pair in self.order if pair.name in self.rows])


def _one_line(error: BaseException) -> str:
    from distributed import KilledWorker

    if isinstance(error, KilledWorker):
        return "its worker died every time it ran this pair (out of memory, or the node was lost)"
    return describe_error(error)[0]


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds}s"
    if seconds < 3600:
        return f"{seconds // 60}m{seconds % 60:02d}s"
    return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m"
