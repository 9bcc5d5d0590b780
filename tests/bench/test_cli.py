"""gem-bench as a user runs it, on fake dataset roots: the files it writes, and its one-line errors."""

import json
import os

import numpy as np
import pytest

from gem_viewer.bench.methods import METHODS, PYFM_METHODS, pyfm_available
from gem_viewer.cli.bench import main
from gem_viewer.engine.correspondence import read_correspondence
from gem_viewer.engine.gem import final_state, run_gem
from gem_viewer.engine.mesh import load_mesh
from gem_viewer.engine.params import GemParameters
from gem_viewer.engine.shape import Shape

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_every_method_end_to_end(small_root, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["--root", str(small_root), "--dataset", "faust", "--out", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    section = results["datasets"]["faust"]
    assert section["methods"] == list(METHODS)
    (pair,) = section["pairs"]
    assert (pair["source"], pair["target"], pair["ground_truth"]) == ("tr_reg_000", "tr_reg_001", "identity")
    assert not os.path.isabs(pair["source_file"]) and os.path.samefile(pair["source_file"],
                                                                         small_root / "FAUST" / "tr_reg_000.off")
    assert pair["baseline_memory_mb"] > 0
    for method in METHODS:
        entry = pair["methods"][method]
        if method in PYFM_METHODS and not pyfm_available():
            assert entry["status"] == "skipped" and "pyFM" in entry["reason"]
            continue
        assert entry["status"] == "ok", entry
        assert 0 <= entry["accuracy_at_0"] <= 1 and entry["mean_error"] >= 0
        assert len(entry["curve"]) == len(results["curve_thresholds"]) == 26
        assert entry["curve"] == sorted(entry["curve"]) and entry["curve"][0] == entry["accuracy_at_0"]
        assert entry["seconds"] > 0 and entry["peak_memory_mb"] >= pair["baseline_memory_mb"] * 0.9
        mapping = read_correspondence(out / entry["map"])
        assert entry["map"] == f"maps/tr_reg_000__tr_reg_001__{method}.txt" and len(mapping) == 642
        assert entry["accuracy_at_0"] == pytest.approx(np.mean(mapping == np.arange(642)))
    assert pair["methods"]["gem-released"]["notes"][0] == "eigenpairs read from the disk cache"
    assert "starts from the shared SHOT map" in pair["methods"]["gem"]["notes"][1]
    assert pair["methods"]["gem"]["seconds"] > pair["methods"]["shot"]["seconds"]
    # The default's 2-hop ties read the SHOT scores (nearest ties): it computes its own SHOT map,
    # so that its map is the one gem-match writes.
    assert not any("shared SHOT map" in note for note in pair["methods"]["gem-rigid"]["notes"])
    source, target = (Shape(load_mesh(small_root / "FAUST" / f"{name}.off")) for name in ("tr_reg_000", "tr_reg_001"))
    default_map = final_state(run_gem(source, target, GemParameters())).correspondence
    assert np.array_equal(read_correspondence(out / pair["methods"]["gem-rigid"]["map"]), default_map)
    table = (out / "results.md").read_text()
    for method in METHODS:
        assert f"| FAUST | {method} | " in table
    assert (out / "curves_faust.png").read_bytes().startswith(PNG_SIGNATURE)
    assert not list(out.glob(".gem-bench-*"))  # the scratch folder is gone
    assert "[1/1] faust tr_reg_000 -> tr_reg_001" in capsys.readouterr().err


@pytest.mark.slow  # GRAMPA's dense eigenproblem on 3.3k vertices twice: minutes on 2 cores
def test_topkids_references_pairs_and_datasets_in_one_folder(sample_root, tmp_path):
    out = tmp_path / "out"
    common = ["--root", str(sample_root), "--out", str(out), "--quiet"]
    assert main([*common, "--dataset", "topkids", "--methods", "shot,shot-2hop,gem", "--iterations", "3"]) == 0
    section = json.loads((out / "results.json").read_text())["datasets"]["topkids"]
    assert [(p["source"], p["target"]) for p in section["pairs"]] == [("kid01", "kid00"), ("kid02", "kid00")]
    assert section["pairs"][0]["ground_truth"] == "reference kid01_ref.txt"
    assert section["parameters"]["gem"]["k"] == 10 and section["parameters"]["gem"]["iterations"] == 3

    assert main([*common, "--dataset", "topkids", "--pairs", "kid02:kid01", "--methods", "shot,gem,grampa",
                 "--iterations", "3"]) == 0
    assert main([*common, "--dataset", "scape", "--methods", "shot", "--limit", "1"]) == 0
    results = json.loads((out / "results.json").read_text())
    assert sorted(results["datasets"]) == ["scape", "topkids"]
    (pair,) = results["datasets"]["topkids"]["pairs"]
    assert pair["ground_truth"] == "references kid02_ref.txt -> kid01_ref.txt"
    # The source (pose B, 3298 vertices) is the larger: each method maps the glued kid (3282) into it
    # and gives the 16 source vertices left over the target of their nearest matched vertex.
    for method in ("shot", "gem", "grampa"):
        entry = pair["methods"][method]
        assert entry["status"] == "ok" and any(note.startswith("16 source vertices") for note in entry["notes"])
    assert not any("shared SHOT map" in note for note in pair["methods"]["gem"]["notes"])
    # Unequal sizes as the authors' GRAMPA.m handles them (scores of the larger shape x the smaller,
    # rounded, then the 2-hop rounds): the glued creature's 16 missing vertices do not derail it.
    assert pair["methods"]["grampa"]["accuracy_at_0"] > 0.95
    table = (out / "results.md").read_text()
    assert "| TOPKIDS | grampa | 1/1 |" in table and "84.6" in table and "| SCAPE | shot | 1/1 |" in table
    assert (out / "curves_topkids.png").exists() and (out / "curves_scape.png").exists()


def test_protocol_keeps_one_2d_gem_and_parameters_reach_it(small_root, tmp_path):
    out = tmp_path / "out"
    assert main(["--root", str(small_root), "--dataset", "faust", "--out", str(out), "--quiet",
                 "--protocol", "released-code", "--methods", "gem-released,shot", "--k", "20", "--iterations", "2"]) == 0
    section = json.loads((out / "results.json").read_text())["datasets"]["faust"]
    assert section["parameters"] == {"gem-released": {**section["parameters"]["gem-released"], "k": 20,
                                                      "iterations": 2, "protocol": "released-code"}}
    assert [entry["status"] for entry in section["pairs"][0]["methods"].values()] == ["ok", "ok"]


def test_a_failing_method_is_recorded_and_the_run_goes_on(sample_root, tmp_path):
    out = tmp_path / "out"
    assert main(["--root", str(sample_root), "--dataset", "scape", "--out", str(out), "--quiet",
                 "--methods", "gem,shot", "--k", "5000"]) == 0
    (pair,) = json.loads((out / "results.json").read_text())["datasets"]["scape"]["pairs"]
    assert pair["methods"]["gem"]["status"] == "failed"
    assert "k = 5000 eigenvectors need meshes of more than 5000" in pair["methods"]["gem"]["reason"]
    assert pair["methods"]["shot"]["status"] == "ok"
    assert "failed, k = 5000" in (out / "results.md").read_text()


@pytest.mark.parametrize("arguments, message", [
    (["--dataset", "nope"], "invalid choice: 'nope'"),
    (["--dataset", "faust", "--pairs", "tr_reg_000"], "--pairs takes SOURCE:TARGET"),
    (["--dataset", "faust", "--pairs", "tr_reg_000:tr_reg_999"], "no mesh named 'tr_reg_999'"),
    (["--dataset", "faust", "--pairs", "tr_reg_000:tr_reg_000"], "source and target are the same mesh"),
    (["--dataset", "faust", "--limit", "0"], "--limit must be at least 1"),
    (["--dataset", "faust", "--methods", "gem,bogus"], "unknown method(s) bogus"),
    (["--dataset", "faust", "--methods", "gem-released", "--protocol", "honest"], "contradicts --protocol honest"),
    (["--dataset", "topkids", "--protocol", "released-code"], "needs the identity ground truth"),
    (["--dataset", "topkids", "--pairs", "kid00:kid01"], "kid00 is the TOPKIDS null shape"),
    (["--dataset", "tosca"], "TOSCA: not found"),
    (["--dataset", "faust", "--k", "0"], "'k' parameter must be an int"),
    (["--dataset", "faust", "--root", "{tmp}/nowhere"], "dataset root not found"),
    (["--dataset", "faust", "--out", "{tmp}/file.txt"], "is not a folder"),
    (["--root", "{root}", "--dataset", "faust"], "required: --out"),
    (["--dataset", "faust", "--out", "{root}/FAUST"], "is a dataset folder"),
    (["--dataset", "faust", "--out", "{root}/SCAPE/results"], "is a dataset folder"),
    (["--dataset", "faust", "--params", "{tmp}/out/results.json", "--out", "{tmp}/out"], "is also an input"),
])
def test_bad_arguments_end_with_one_line_and_code_2(sample_root, tmp_path, capsys, arguments, message):
    (tmp_path / "file.txt").write_text("")
    if "is also an input" in message:
        (tmp_path / "out").mkdir()
        (tmp_path / "out" / "results.json").write_text(GemParameters().to_json())
    (sample_root / "FAUST").mkdir()
    for name in ("tr_reg_000", "tr_reg_001"):
        (sample_root / "FAUST" / f"{name}.off").write_bytes((sample_root / "SCAPE" / "mesh000.off").read_bytes())
    values = {"tmp": tmp_path, "root": sample_root}
    defaults = [] if "--out" in arguments or "required" in message else ["--out", str(tmp_path / "out")]
    root = [] if "--root" in arguments else ["--root", str(sample_root)]
    assert main([*root, *[a.format(**values) for a in arguments], *defaults]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists() or "is also an input" in message


@pytest.mark.slow  # GRAMPA on the sample pairs: a minute on 2 cores
def test_baselines_limit_runs_grampa_on_the_smallest_pairs_only(sample_root, tmp_path):
    out = tmp_path / "out"
    assert main(["--root", str(sample_root), "--out", str(out), "--quiet", "--dataset", "topkids",
                 "--methods", "shot,grampa", "--baselines-limit", "1"]) == 0
    section = json.loads((out / "results.json").read_text())["datasets"]["topkids"]
    statuses = [p["methods"]["grampa"]["status"] for p in section["pairs"]]
    assert sorted(statuses) == ["ok", "skipped"]
    skipped = next(p for p in section["pairs"] if p["methods"]["grampa"]["status"] == "skipped")
    ran = next(p for p in section["pairs"] if p["methods"]["grampa"]["status"] == "ok")
    assert "smallest pairs only" in skipped["methods"]["grampa"]["reason"]
    assert ran["n_source"] + ran["n_target"] <= skipped["n_source"] + skipped["n_target"]
    table = (out / "results.md").read_text()
    assert "On the pairs where every method ran" in table and "| TOPKIDS | 1 |" in table


def test_a_new_method_joins_earlier_results_and_shuffled_targets_score_the_same(small_root, tmp_path):
    out, shuffled = tmp_path / "out", tmp_path / "shuffled"
    common = ["--root", str(small_root), "--dataset", "faust", "--quiet"]
    assert main([*common, "--out", str(out), "--methods", "shot"]) == 0
    assert main([*common, "--out", str(out), "--methods", "gem-rigid"]) == 0
    section = json.loads((out / "results.json").read_text())["datasets"]["faust"]
    assert section["methods"] == ["shot", "gem-rigid"]
    assert {name: entry["status"] for name, entry in section["pairs"][0]["methods"].items()} == \
        {"shot": "ok", "gem-rigid": "ok"}
    assert set(section["averages"]) == {"shot", "gem-rigid"} and section["earlier_runs"][0]["methods"] == ["shot"]
    table = (out / "results.md").read_text()
    assert "| FAUST | shot | " in table and "| FAUST | gem-rigid | 1/1 | " in table and "≥ 99.7" in table

    assert main([*common, "--out", str(shuffled), "--methods", "gem-rigid,gem-released", "--shuffle-target", "5"]) == 0
    moved = json.loads((shuffled / "results.json").read_text())["datasets"]["faust"]
    assert moved["shuffle_target"] == 5
    entry = moved["pairs"][0]["methods"]
    assert entry["gem-released"]["status"] == "skipped"  # a shuffled target's truth is no identity
    before = section["pairs"][0]["methods"]["gem-rigid"]["accuracy_at_0"]
    assert abs(entry["gem-rigid"]["accuracy_at_0"] - before) < 0.02 and before > 0.9
    assert "shuffled (seed 5)" in (shuffled / "results.md").read_text()


def test_a_method_process_ends_with_the_process_that_started_it(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    job = tmp_path / "job.json"
    os.mkfifo(job)  # the job waits for ever on reading it: a method that runs on
    starter = subprocess.Popen([sys.executable, "-c", f"""
import os, subprocess, sys, time
child = subprocess.Popen([sys.executable, "-m", "gem_viewer.bench.worker", {str(job)!r}, str(os.getpid())])
print(child.pid, flush=True)
time.sleep(600)
"""], stdout=subprocess.PIPE, text=True)
    child = int(starter.stdout.readline())
    time.sleep(3)  # the child is past its imports, waiting on the job
    starter.send_signal(signal.SIGTERM)  # as a stopped gem-bench's Dask worker
    starter.wait(timeout=30)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and os.path.exists(f"/proc/{child}") and \
            open(f"/proc/{child}/stat").read().rsplit(")", 1)[1].split()[0] != "Z":
        time.sleep(0.1)
    alive = os.path.exists(f"/proc/{child}") and open(f"/proc/{child}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"
    if alive:
        os.kill(child, signal.SIGKILL)  # leave nothing behind, then fail
    assert not alive  # before: it ran on with parent 1


def test_a_remeshed_dataset_scores_its_vts_points_with_the_mean_error(small_root, tmp_path):
    """FAUST_r's layout (corres/NAME.vts, dev_pairs.csv) on the small pair, target shuffled: the
    metrics count the .vts points (one source vertex listed twice), and the table gives the mean error."""
    from gem_viewer.engine.evaluate import Evaluator, ground_truth_from_vts, summarize
    from gem_viewer.engine.mesh import load_mesh
    from gem_viewer.bench.shuffle import shuffled_mesh, shuffled_truth

    remeshed = small_root / "FAUST_r"
    (small_root / "FAUST").rename(remeshed)
    (remeshed / "corres").mkdir()
    ids = [*range(1, 643, 3), 4]  # every third vertex, and vertex 4 (1-based) twice
    for name in ("tr_reg_000", "tr_reg_001"):
        (remeshed / "corres" / f"{name}.vts").write_text("".join(f"{i}\n" for i in ids))
    (remeshed / "dev_pairs.csv").write_text("tr_reg_000,tr_reg_001\n")
    out = tmp_path / "out"
    assert main(["--root", str(small_root), "--dataset", "faust_r", "--out", str(out), "--quiet",
                 "--methods", "shot,gem-rigid", "--shuffle-target", "2"]) == 0
    (pair,) = json.loads((out / "results.json").read_text())["datasets"]["faust_r"]["pairs"]
    assert pair["n_evaluated"] == len(ids) and "tr_reg_000.vts -> tr_reg_001.vts" in pair["ground_truth"]
    source, target = load_mesh(remeshed / "tr_reg_000.off"), load_mesh(remeshed / "tr_reg_001.off")
    shuffled, new_index = shuffled_mesh(target, 2)
    truth = shuffled_truth(ground_truth_from_vts(*(remeshed / "corres" / f"{name}.vts" for name in
                                                   ("tr_reg_000", "tr_reg_001")), 642, 642), new_index, 2)
    table = (out / "results.md").read_text()
    assert "mean error (x100)" in table
    # issue 21's target, beside the measured mean error
    assert "| FAUST_r | gem-rigid | 1/1 | " in table and "| error ≤ 1.2, no pair > 2.5, below pyfm's |" in table
    for method in ("shot", "gem-rigid"):
        entry = pair["methods"][method]
        expected = summarize(Evaluator(shuffled).errors(read_correspondence(out / entry["map"]), truth))
        assert entry["mean_error"] == pytest.approx(expected["mean_error"])
        assert entry["accuracy_at_0"] == pytest.approx(expected["accuracy_at_0"])
        assert f"{100 * entry['accuracy_at_0']:.1f} / {100 * entry['mean_error']:.2f}" in table
    assert pair["methods"]["gem-rigid"]["mean_error"] < pair["methods"]["shot"]["mean_error"]  # shot: wrong somewhere


def test_exact_geodesics_measure_the_benchmarks_mean_errors(small_root, tmp_path):
    pytest.importorskip("pygeodesic")
    from gem_viewer.engine.evaluate import Evaluator, identity_ground_truth
    from gem_viewer.engine.mesh import load_mesh

    out = tmp_path / "out"
    assert main(["--root", str(small_root), "--dataset", "faust", "--out", str(out), "--quiet", "--methods", "shot",
                 "--geodesics", "exact"]) == 0
    section = json.loads((out / "results.json").read_text())["datasets"]["faust"]
    (pair,) = section["pairs"]
    entry = pair["methods"]["shot"]
    target = load_mesh(small_root / "FAUST" / "tr_reg_001.off")
    errors = Evaluator(target, "exact").errors(read_correspondence(out / entry["map"]),
                                               identity_ground_truth(target.n_vertices, target.n_vertices))
    assert section["geodesics"] == "exact" and entry["mean_error"] == pytest.approx(errors.mean()) and errors.mean() > 0
    assert "Mean errors from exact geodesics (--geodesics exact)." in (out / "results.md").read_text()
