"""gem-batch and run_batch on the bundled samples: a LocalCluster of two processes, a worker killed
mid-pair, resume, bad rows, Ctrl-C."""

import csv
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from gem_viewer.batch import BatchError, read_pairs, run_batch
from gem_viewer.batch.runner import COLUMNS
from gem_viewer.cli.batch import main
from gem_viewer.cli.match import main as gem_match
from gem_viewer.engine.correspondence import read_correspondence
from gem_viewer.engine.params import GemParameters

ISOMETRIC = GemParameters.preset("isometric", k=30, iterations=2)  # every operator, in seconds
FAST = GemParameters.preset("non-isometric", iterations=5)
NAMES = ["creature_a__creature_b.txt", "creature_glued__creature_a.txt", "creature_b__creature_a.txt"]


def summary(out):
    with open(out / "summary.csv", newline="") as stream:
        return list(csv.DictReader(stream))


def test_a_local_cluster_of_two_processes_matches_every_pair_as_gem_match_does(client, folder):
    from distributed import get_task_stream

    out = folder / "out"
    out.mkdir()
    with get_task_stream(client) as stream:
        rows = run_batch(read_pairs(folder / "pairs.csv"), ISOMETRIC, out, client=client)
    assert [row["map"] for row in rows] == NAMES and {row["status"] for row in rows} == {"done"}
    for row, n in zip(rows, (3298, 3282, 3298)):
        mapping = read_correspondence(out / row["map"])
        assert len(mapping) == row["n_source"] == n and row["n_target"] in (3298,)
        assert row["seconds"] > 0 and row["peak_memory_mb"] > 0 and 0 < row["landmarks"] <= n
        if row["map"] != "creature_glued__creature_a.txt":
            assert row["accuracy_at_0"] == pytest.approx(np.mean(mapping == np.arange(n)))
    # One shape task per distinct mesh: creature_a, in all three pairs, is preprocessed once.
    prefixes = [task["key"].split("-")[0] for task in stream.data]
    assert sorted(prefixes) == ["inspect"] * 3 + ["pair"] * 3 + ["shape"] * 3
    written = summary(out)
    assert list(written[0]) == list(COLUMNS)
    assert [(r["map"], r["status"]) for r in written] == [(name, "done") for name in NAMES]
    # The same map as gem-match writes for the pair.
    assert gem_match([str(folder / "meshes" / "creature_glued.off"), str(folder / "meshes" / "creature_a.off"),
                      "-o", str(folder / "single.txt"), "--preset", "isometric", "--k", "30", "--iterations", "2",
                      "--quiet"]) == 0
    np.testing.assert_array_equal(read_correspondence(folder / "single.txt"),
                                  read_correspondence(out / "creature_glued__creature_a.txt"))


def _executing(dask_worker):
    return [task.key for task in dask_worker.state.executing]


@pytest.mark.slow  # a second cluster and a killed worker's restart
def test_a_worker_killed_during_a_pair_has_the_pair_retried(client, folder):
    out = folder / "out"
    out.mkdir()
    reference = folder / "reference"
    reference.mkdir()
    rows = run_batch(read_pairs(folder / "pairs.csv"), FAST, reference, client=client)
    assert {row["status"] for row in rows} == {"done"}

    result, killed = {}, []
    runner = threading.Thread(target=lambda: result.update(
        rows=run_batch(read_pairs(folder / "pairs.csv"), FAST, out, client=client)))
    runner.start()
    deadline = time.monotonic() + 120
    while not killed and runner.is_alive() and time.monotonic() < deadline:
        for address, keys in client.run(_executing).items():
            if any(key.startswith("pair-") for key in keys):
                pid = client.run(os.getpid, workers=[address])[address]
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                break
        time.sleep(0.05)
    runner.join(180)
    assert killed, "no pair was seen running"
    assert [row["status"] for row in result["rows"]] == ["done"] * 3
    for name in NAMES:  # every map, identical to the undisturbed run's
        np.testing.assert_array_equal(read_correspondence(out / name), read_correspondence(reference / name))
    client.wait_for_workers(2, timeout=60)  # the nanny restarted the killed worker
    assert killed[0] not in client.run(os.getpid).values()


def test_resume_skips_what_is_done_and_redoes_what_changed(client, folder):
    out = folder / "out"
    out.mkdir()
    pairs = read_pairs(folder / "pairs.csv")
    first = run_batch(pairs, FAST, out, client=client)
    assert [row["status"] for row in first] == ["done"] * 3
    # Nothing to do: no cluster is contacted (this address has no scheduler).
    nowhere = "tcp://127.0.0.1:9"
    again = run_batch(pairs, FAST, out, scheduler=nowhere)
    assert [row["status"] for row in again] == ["skipped"] * 3
    assert [row["seconds"] for row in again] == [str(row["seconds"]) for row in first]  # the first run's numbers
    # creature_glued's geometry changes, and creature_a__creature_b's map is deleted: those two run again.
    mesh = folder / "meshes" / "creature_glued.off"
    lines = mesh.read_text().splitlines()
    x, y, z = map(float, lines[2].split())
    lines[2] = f"{x + 1e-3} {y} {z}"
    mesh.write_text("\n".join(lines) + "\n")
    (out / "creature_a__creature_b.txt").unlink()
    third = run_batch(pairs, FAST, out, client=client)
    assert [row["status"] for row in third] == ["done", "done", "skipped"]
    assert [row["status"] for row in run_batch(pairs, FAST, out, scheduler=nowhere)] == ["skipped"] * 3
    # Other parameters: every pair runs again.
    other = run_batch(pairs, GemParameters.preset("non-isometric", iterations=4), out, client=client)
    assert [row["status"] for row in other] == ["done"] * 3


def test_meshes_with_the_same_name_in_two_folders_are_two_shapes(client, folder):
    (folder / "other").mkdir()
    (folder / "other" / "creature_a.off").write_bytes((folder / "meshes" / "creature_glued.off").read_bytes())
    (folder / "pairs.csv").write_text("source,target\n"
                                      "meshes/creature_b.off,meshes/creature_a.off\n"
                                      "meshes/creature_glued.off,other/creature_a.off\n")
    out = folder / "out"
    out.mkdir()
    rows = run_batch(read_pairs(folder / "pairs.csv"), FAST, out, client=client)
    assert [(row["status"], row["n_target"]) for row in rows] == [("done", 3298), ("done", 3282)]
    # The glued creature matched to its own copy: the identity.
    np.testing.assert_array_equal(read_correspondence(out / "creature_glued__creature_a.txt"), np.arange(3282))


def test_bad_rows_fail_alone_with_one_line_each(folder, capsys):
    (folder / "meshes" / "garbage.off").write_text("OFF\n3 1 0\n0 0 0\n")
    (folder / "pairs.csv").write_text(
        "source,target,gt\n"
        "meshes/creature_a.off,meshes/creature_b.off,identity\n"
        "meshes/missing.off,meshes/creature_a.off,\n"
        "meshes/garbage.off,meshes/creature_a.off,\n"
        "meshes/creature_b.off,meshes/creature_glued.off,identity\n")
    out = folder / "out"
    assert main([str(folder / "pairs.csv"), "--out-dir", str(out), "--workers", "2", "--preset", "non-isometric",
                 "--iterations", "5"]) == 1
    rows = summary(out)
    assert [row["status"] for row in rows] == ["done", "failed", "failed", "failed"]
    assert rows[1]["error"] == f"{folder / 'meshes' / 'missing.off'}: file not found"
    assert rows[2]["error"].startswith(f"{folder / 'meshes' / 'garbage.off'}: cannot be read as OFF")
    assert "identity ground truth needs meshes with the same number of vertices" in rows[3]["error"]
    assert sorted(path.name for path in out.iterdir()) == ["creature_a__creature_b.txt", "summary.csv"]
    err = capsys.readouterr().err
    assert "Traceback" not in err and "1 done, 0 skipped (done before), 3 failed" in err
    assert "dashboard: " in err and "[1 done, 3 failed, 4 total" in err


@pytest.mark.parametrize("content, message", [
    (None, "pairs.csv: file not found"),
    ("a,b\nx.off,y.off\n", "must be a header with columns source,target"),
    ("source,target,extra\nx.off,y.off,1\n", "unknown column(s) extra"),
    ("source,target\nx.off,\n", "line 2: needs both a source and a target"),
    ("source,target\n", "no pairs (only a header)"),
    ("source,target\na/x.off,y.off\nb/x.off,y.off\n", "lines 2 and 3 would both write x__y.txt"),
    ("source,target\nx\0.off,y.off\n", "line 2: a path holds a NUL byte"),  # issue 23: exit 1 (ValueError)
    ("source,target\nx.off,y.off,z.off\n", "line 2 has more fields than the header (source, target)"),
    ("source,target,gt_vts\nx.off,y.off,x.vts\n", "line 2: gt_vts takes two .vts files"),
    ("source,target,gt,gt_vts\nx.off,y.off,identity,x.vts y.vts\n", "line 2: give one of gt, gt_vts, not several"),
])
def test_a_bad_pairs_file_is_refused_with_one_line(tmp_path, capsys, content, message):
    if content is not None:
        (tmp_path / "pairs.csv").write_text(content)
    assert main([str(tmp_path / "pairs.csv"), "--out-dir", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1, err


def test_vts_ground_truth_gives_the_mean_error_in_the_summary(client, folder):
    """A gt_vts row (two .vts files, relative to the CSV): summary.csv's accuracy and mean error are
    over the listed points, as the evaluator gives them for the written map; the batch's index base
    does not touch them."""
    from gem_viewer.engine.correspondence import MapReading
    from gem_viewer.engine.evaluate import Evaluator, ground_truth_from_vts, summarize
    from gem_viewer.engine.mesh import load_mesh

    ids = "".join(f"{i}\n" for i in [*range(1, 3299, 5), 7])  # vertex 7 listed twice
    for name in ("a.vts", "b.vts"):
        (folder / "meshes" / name).write_text(ids)
    (folder / "pairs.csv").write_text("source,target,gt_vts\n"
                                      "meshes/creature_a.off,meshes/creature_b.off,meshes/a.vts meshes/b.vts\n")
    out = folder / "out"
    out.mkdir()
    (row,) = run_batch(read_pairs(folder / "pairs.csv"), FAST, out, client=client)
    target = load_mesh(folder / "meshes" / "creature_b.off")
    truth = ground_truth_from_vts(folder / "meshes" / "a.vts", folder / "meshes" / "b.vts", 3298, 3298)
    expected = summarize(Evaluator(target).errors(read_correspondence(out / row["map"]), truth))
    assert row["n_evaluated"] == truth.n_known == 661
    assert row["mean_error"] == pytest.approx(expected["mean_error"]) and row["mean_error"] is not None
    assert row["accuracy_at_0"] == pytest.approx(expected["accuracy_at_0"])
    (written,) = summary(out)
    assert float(written["mean_error"]) == pytest.approx(row["mean_error"]) and written["n_evaluated"] == "661"
    # .vts ids are 1-based whatever --index-base says (it reads gt map files): the pair stays done.
    again = run_batch(read_pairs(folder / "pairs.csv", MapReading(index_base=1)), FAST, out,
                      scheduler="tcp://127.0.0.1:9")
    assert again[0]["status"] == "skipped"


def _started_as_from_a_terminal(command: list[str]) -> subprocess.Popen:
    """The command in a session of its own, with Ctrl-C's SIGINT delivered as a terminal's is. A
    suite started in the background (`cmd &`, nohup) inherits SIGINT ignored, and so would the
    command: an exec keeps an ignored signal, and resets a handled one to its default."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return subprocess.Popen(command, stderr=subprocess.PIPE, text=True, start_new_session=True)
    finally:
        signal.signal(signal.SIGINT, previous)


def test_ctrl_c_keeps_every_finished_map(folder):
    out = folder / "out"
    command = [sys.executable, "-m", "gem_viewer.cli.batch", str(folder / "pairs.csv"), "--out-dir", str(out),
               "--workers", "1", "--preset", "non-isometric", "--iterations", "5"]
    # Ctrl-C in a terminal interrupts the whole foreground process group: the workers too.
    process = _started_as_from_a_terminal(command)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None:
        if (out / "summary.csv").exists() and any(row["status"] == "done" for row in summary(out)):
            break
        time.sleep(0.1)
    os.killpg(process.pid, signal.SIGINT)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130 and err.rstrip().endswith("error: interrupted"), err
    rows = summary(out)
    assert rows and all(row["status"] == "done" for row in rows) and len(rows) < 3
    for row in rows:
        assert len(read_correspondence(out / row["map"])) == int(row["n_source"])
    # A pair may have finished on its worker after the client stopped collecting: its map is
    # whole (written atomically) but has no row yet, so the next run redoes it.
    assert not list(out.glob(".*.part")) and {r["map"] for r in rows} <= {p.name for p in out.glob("*.txt")}


def _batch(folder, *extra) -> int:
    return main([str(folder / "pairs.csv"), "--out-dir", str(folder / "out"), "--workers", "1", "--quiet",
                 "--preset", "non-isometric", "--iterations", "3", *extra])


def test_a_fifo_is_never_opened_as_pairs_file_mesh_or_ground_truth(folder, capsys):
    os.mkfifo(folder / "fifo.csv")
    assert main([str(folder / "fifo.csv"), "--out-dir", str(folder / "out")]) == 2
    assert capsys.readouterr().err == f"error: {folder / 'fifo.csv'}: is not a regular file (a FIFO)\n"
    os.mkfifo(folder / "meshes" / "pipe.off")
    os.mkfifo(folder / "meshes" / "pipe.txt")
    (folder / "pairs.csv").write_text("source,target,gt\nmeshes/pipe.off,meshes/creature_a.off,\n"
                                      "meshes/creature_a.off,meshes/creature_b.off,meshes/pipe.txt\n")
    assert _batch(folder) == 1  # before: hashing the FIFO waited for a writer for ever
    errors = [row["error"] for row in summary(folder / "out")]
    assert all("is not a regular file (a FIFO)" in error for error in errors), errors


@pytest.mark.parametrize("where", ["a ground truth named like the map", "the pairs file as summary.csv"])
def test_an_input_inside_the_out_dir_is_never_replaced(folder, capsys, where):
    out = folder / "out"
    out.mkdir()
    truth = out / "creature_a__creature_b.txt"
    truth.write_text("".join(f"{i} {i}\n" for i in range(3298)))
    (folder / "pairs.csv").write_text("source,target,gt\nmeshes/creature_a.off,meshes/creature_b.off,"
                                      "out/creature_a__creature_b.txt\n")
    if where == "the pairs file as summary.csv":
        truth.unlink()
        (folder / "pairs.csv").replace(out / "summary.csv")
        (folder / "pairs.csv").write_text("source,target\nmeshes/creature_a.off,meshes/creature_b.off\n")
        (out / "summary.csv").write_text((folder / "pairs.csv").read_text().replace("meshes/", "../meshes/"))
        pairs, before = out / "summary.csv", (out / "summary.csv").read_bytes()
        code = main([str(pairs), "--out-dir", str(out), "--workers", "1", "--quiet"])
    else:
        pairs, before = truth, truth.read_bytes()
        code = _batch(folder)
    err = capsys.readouterr().err
    assert code == 2 and "is also an input" in err and err.count("\n") == 1, err
    assert pairs.read_bytes() == before


@pytest.mark.parametrize("summary_file, problem", [
    ("folder", "is a directory"), ("read-only", "is read-only"),
    ("another CSV", "is not a gem-batch summary (no map, status, inputs column)"),
])
def test_an_output_that_cannot_be_written_is_refused_before_the_cluster_starts(folder, capsys, summary_file,
                                                                               problem):
    out = folder / "out"
    out.mkdir()
    path = out / "summary.csv"
    if summary_file == "folder":
        path.mkdir()
    else:
        path.write_text("name,score\nx,1\n")
        path.chmod(0o444 if summary_file == "read-only" else 0o644)
    started = time.perf_counter()
    assert _batch(folder) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path}: ") and problem in err and err.count("\n") == 1, err
    assert sorted(p.name for p in out.iterdir()) == ["summary.csv"]  # no pair ran
    assert time.perf_counter() - started < 5  # no cluster was started either


def test_a_relative_out_dir_is_the_clients_folder_not_the_workers(client, folder, monkeypatch):
    monkeypatch.chdir(folder)  # the workers stay in the folder pytest started in
    out = f"out-{os.getpid()}"
    (folder / out).mkdir()
    rows = run_batch(read_pairs(folder / "pairs.csv")[:1], FAST, out, client=client)
    assert rows[0]["status"] == "done", rows[0]["error"]
    assert (folder / out / NAMES[0]).is_file() and (folder / out / "summary.csv").is_file()


def test_ctrl_c_while_the_cluster_starts_prints_one_line(folder):
    command = [sys.executable, "-m", "gem_viewer.cli.batch", str(folder / "pairs.csv"), "--out-dir",
               str(folder / "out"), "--workers", "2", "--preset", "non-isometric", "--iterations", "3"]
    process = _started_as_from_a_terminal(command)
    first = process.stderr.readline()  # "3 pairs: ... 3 to run": the cluster starts next
    time.sleep(0.5)
    os.killpg(process.pid, signal.SIGINT)
    _, rest = process.communicate(timeout=60)
    assert first.endswith("to run\n") and process.returncode == 130, rest
    assert rest.strip().splitlines()[-1] == "error: interrupted" and "Traceback" not in rest, rest


def test_a_one_based_ground_truth_is_read_with_the_batchs_index_base(client, folder):
    """gt written 1-based by Matlab (dlmwrite, no header): refused as off by one, read with index base 1;
    the reading is part of what a finished pair depends on."""
    from gem_viewer.engine.correspondence import MapReading

    truth = read_correspondence(folder / "meshes" / "creature_glued_to_a.txt")
    (folder / "meshes" / "T.txt").write_text("".join(f"{value}\n" for value in truth + 1))
    (folder / "one.csv").write_text("source,target,gt\nmeshes/creature_glued.off,meshes/creature_a.off,meshes/T.txt\n")
    out = folder / "out"
    out.mkdir()
    refused = run_batch(read_pairs(folder / "one.csv"), FAST, out, client=client)
    assert refused[0]["status"] == "failed" and "--index-base 1" in refused[0]["error"]
    done = run_batch(read_pairs(folder / "one.csv", MapReading(index_base=1)), FAST, out, client=client)
    mapping = read_correspondence(out / "creature_glued__creature_a.txt")
    assert done[0]["status"] == "done" and done[0]["accuracy_at_0"] == pytest.approx(np.mean(mapping == truth))
    again = run_batch(read_pairs(folder / "one.csv", MapReading(index_base=1)), FAST, out, scheduler="tcp://127.0.0.1:9")
    assert again[0]["status"] == "skipped"


def test_maps_in_another_format_and_the_batchs_curve_from_a_run_and_its_resume(folder, capsys):
    """--format mat writes Matlab maps that read back as the pairs' maps; --plot draws the curves of the
    pairs with ground truth, from summary.csv's curves when the pairs were done before (a resume)."""
    from gem_viewer.engine.evaluate import CURVE_THRESHOLDS

    (folder / "pairs.csv").write_text("source,target,gt\n"
                                      "meshes/creature_a.off,meshes/creature_b.off,identity\n"
                                      "meshes/creature_b.off,meshes/creature_a.off,\n")
    out, plot = folder / "out", folder / "curve.png"
    run = [str(folder / "pairs.csv"), "--out-dir", str(out), "--workers", "1", "--preset", "non-isometric",
           "--iterations", "2", "--format", "mat", "--plot", str(plot)]
    assert main(run) == 0
    rows = summary(out)
    assert [row["map"] for row in rows] == ["creature_a__creature_b.mat", "creature_b__creature_a.mat"]
    mapping = read_correspondence(out / rows[0]["map"])
    curve = [float(value) for value in rows[0]["curve"].split()]
    assert len(curve) == len(CURVE_THRESHOLDS) and curve[0] == pytest.approx(np.mean(mapping == np.arange(3298)),
                                                                             abs=1e-6)
    assert curve == sorted(curve) and rows[1]["curve"] == ""  # no ground truth, no curve
    err = capsys.readouterr().err
    assert f"wrote {plot}: the curves of 1 pairs (1 finished pairs without ground truth or curve left out)" in err
    first = plot.read_bytes()
    assert first[:8] == b"\x89PNG\r\n\x1a\n"
    plot.unlink()
    assert main(run) == 0  # every pair skipped: the curve comes from summary.csv
    assert "0 done, 2 skipped" in capsys.readouterr().err and plot.read_bytes() == first


def test_exact_geodesics_give_the_summarys_mean_error(client, folder):
    pytest.importorskip("pygeodesic")
    from gem_viewer.engine.evaluate import Evaluator, identity_ground_truth
    from gem_viewer.engine.mesh import load_mesh

    (folder / "pairs.csv").write_text("source,target,gt\nmeshes/creature_a.off,meshes/creature_b.off,identity\n")
    out = folder / "out"
    out.mkdir()
    (graph,) = run_batch(read_pairs(folder / "pairs.csv"), FAST, out, client=client)
    (exact,) = run_batch(read_pairs(folder / "pairs.csv"), FAST, out, client=client, geodesics="exact")
    assert exact["status"] == "done"  # not skipped: the errors are measured otherwise
    mapping = read_correspondence(out / exact["map"])
    expected = Evaluator(load_mesh(folder / "meshes" / "creature_b.off"), "exact").errors(
        mapping, identity_ground_truth(3298, 3298))
    assert exact["mean_error"] == pytest.approx(expected.mean()) and exact["mean_error"] <= graph["mean_error"]
