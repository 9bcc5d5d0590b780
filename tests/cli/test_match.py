"""gem-match as a user runs it: outputs, report, and one-line errors with exit code 2."""

import errno
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gem_viewer.cli.match import main
from gem_viewer.engine.correspondence import read_correspondence
from gem_viewer.samples import sample_pair
from tests.catalogue import CASES, FILE_CASES, OUTPUT_CASES, PRESETS, case_ids, cli_options, creature, run_inputs


def test_demo_writes_the_map_and_a_report(tmp_path, capsys):
    output, report = tmp_path / "map.csv", tmp_path / "report.json"
    assert main(["--demo", "-o", str(output), "--report", str(report), "--iterations", "3",
                 "--two-hop-rounds", "2"]) == 0
    mapping = read_correspondence(output)
    data = json.loads(report.read_text())
    assert data["n_source"] == data["n_target"] == len(mapping)
    assert data["parameters"]["iterations"] == 3 and data["parameters"]["two_hop_rounds"] == 2
    assert data["parameters"]["landmark_test"] == "rigid"  # the default preset, rigid-landmarks
    assert set(data["seconds"]) >= {"preprocess", "iterations", "total"}
    assert data["peak_memory_mb"] > 0
    assert len(data["landmarks_per_iteration"]) == 7  # the SHOT map, 2 warm-up rounds, 3 iterations, settled
    assert data["evaluation"]["accuracy_at_0"] == pytest.approx(np.mean(mapping == np.arange(len(mapping))))
    assert len(data["evaluation"]["curve"]) == 26
    err = capsys.readouterr().err
    assert "warm-up round 2/2" in err and "iteration 3/3" in err and "accuracy at geodesic error 0" in err


def test_meshes_parameters_and_formats(tmp_path, capsys):
    pair = sample_pair("creature-glued")
    output = tmp_path / "map.mat"
    code = main([str(pair.source), str(pair.target), "-o", str(output), "--preset", "non-isometric",
                 "--iterations", "5", "--thresholds", "off", "--gt", str(pair.ground_truth), "--quiet"])
    assert code == 0
    assert capsys.readouterr().err == ""
    assert len(read_correspondence(output)) == 3282


@pytest.mark.parametrize("arguments, message", [
    (["missing.off", "{b}", "-o", "{out}"], "missing.off: file not found"),
    (["{a}", "{b}", "-o", "{tmp}/map.json"], "unsupported format"),
    (["{a}", "{b}", "-o", "{tmp}/nowhere/map.txt"], "does not exist"),
    (["{a}", "{b}", "-o", "{out}", "--thresholds", "0.5,x"], "--thresholds must be numbers"),
    (["{a}", "{b}", "-o", "{out}", "--k", "0"], "'k' parameter must be an int"),
    (["{a}", "{b}", "-o", "{out}", "--preset", "isometric", "--k", "4000"],
     "k = 4000 eigenvectors need meshes of more than 4000"),
    (["{a}", "{b}", "-o", "{out}", "--protocol", "released-code"], "released-code protocol"),
    (["{a}", "{b}", "-o", "{out}", "--gt", "{tmp}/absent.txt"], "absent.txt: file not found"),
    (["{a}", "{b}", "--demo", "-o", "{out}"], "--demo takes no SOURCE"),
    (["{a}", "-o", "{out}"], "give SOURCE and TARGET"),
    (["{a}", "{b}"], "required: -o/--output"),
    (["{a}", "{b}", "-o", "{out}", "--bogus"], "unrecognized arguments: --bogus"),
])
def test_bad_input_ends_with_one_line_and_code_2(tmp_path, capsys, arguments, message):
    pair = sample_pair("creature")
    values = {"a": pair.source, "b": pair.target, "out": tmp_path / "map.txt", "tmp": tmp_path}
    assert main([argument.format(**values) for argument in arguments]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1


def test_console_script_exit_code_and_no_traceback(tmp_path):
    bad = tmp_path / "bad.off"
    bad.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n")
    result = subprocess.run([sys.executable, "-m", "gem_viewer.cli.match", str(bad), str(bad), "-o",
                             str(tmp_path / "m.txt")], capture_output=True, text=True)
    assert result.returncode == 2
    assert result.stderr.startswith(f"error: {bad}: ") and "Traceback" not in result.stderr


@pytest.mark.parametrize("case", CASES, ids=case_ids(CASES))
def test_the_catalogue_of_bad_and_awkward_inputs(tmp_path, capsys, case):
    source, target = case.write(tmp_path)
    output = tmp_path / "map.txt"
    code = main([str(source), str(target), "-o", str(output), "--quiet", *case.cli_arguments()])
    err = capsys.readouterr().err
    if case.refused:
        assert code == 2 and err.startswith("error: ") and err.count("\n") == 1
        assert case.problem in err and str(source) in err and not output.exists()
        return
    assert code == 0
    # With --quiet only the notes about the input remain.
    assert all(line.startswith("note: ") for line in err.splitlines())
    assert (case.note is None and err == "") or (case.note is not None and case.note in err)
    case.check(source, target, read_correspondence(output))


def test_a_start_map_with_no_image_at_all_runs_to_a_map(tmp_path, capsys):
    start, output = tmp_path / "none.npy", tmp_path / "map.txt"
    np.save(start, np.full(3298, -1))
    assert main(["--demo", "--start-map", str(start), "-o", str(output), "--quiet",
                 *cli_options(PRESETS["rigid-landmarks"])]) == 0
    assert capsys.readouterr().err == "" and sorted(read_correspondence(output).tolist()) == list(range(3298))


@pytest.mark.parametrize("case", FILE_CASES, ids=case_ids(FILE_CASES))
def test_a_bad_input_file_exits_2_with_one_line_naming_it(tmp_path, capsys, case):
    path = case.write(tmp_path)
    source, target = creature()
    output = tmp_path / "map.txt"
    code = main([str(source), str(target), "-o", str(output), "--quiet", "--k", "40", "--iterations", "2",
                 f"--{case.kind}", str(path)])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: ") and err.count("\n") == 1
    assert case.problem in err and str(path) in err and not output.exists()


@pytest.mark.parametrize("case", OUTPUT_CASES, ids=case_ids(OUTPUT_CASES))
def test_an_output_that_would_destroy_or_fail_is_refused_before_the_run(tmp_path, capsys, case):
    inputs = run_inputs(tmp_path)
    output = case.write(tmp_path, inputs)
    before = {path: path.read_bytes() for path in tmp_path.iterdir() if path.is_file()}
    outputs = [case.flag, str(output)] if case.flag == "-o" else ["-o", str(tmp_path / "m.txt"), case.flag, str(output)]
    code = main([str(inputs["source"]), str(inputs["target"]), "--gt", str(inputs["gt"]), "--params",
                 str(inputs["params"]), "--quiet", *outputs])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"error: {output}: ") and case.problem in err and err.count("\n") == 1
    assert {path: path.read_bytes() for path in tmp_path.iterdir() if path.is_file()} == before


def test_a_report_that_cannot_be_written_is_one_line_and_exit_2_and_keeps_the_earlier_map(tmp_path, capsys,
                                                                                           monkeypatch):
    from gem_viewer.engine import atomic

    source, target = creature()
    report = tmp_path / "report.json"
    earlier = tmp_path / "m.txt"
    earlier.write_text("the earlier map\n")  # issue 23: it was replaced before the report failed
    real_fdopen = atomic.os.fdopen

    def full_disk_for_reports(handle, mode, **kwargs):
        stream = real_fdopen(handle, mode, **kwargs)
        if ".report.json." in os.readlink(f"/proc/self/fd/{handle}"):
            stream.close()
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return stream

    monkeypatch.setattr(atomic.os, "fdopen", full_disk_for_reports)
    code = main([str(source), str(target), "-o", str(tmp_path / "m.txt"), "--report", str(report), "--quiet",
                 "--k", "40", "--iterations", "1"])
    err = capsys.readouterr().err
    assert code == 2 and err == f"error: {report}: cannot write: No space left on device\n"
    assert sorted(path.name for path in tmp_path.iterdir()) == ["m.txt"]  # no report, no temporary file
    assert earlier.read_text() == "the earlier map\n"


# A Ctrl-C while numpy imports, as the import machinery raises it.
INTERRUPTED_IMPORT = """
import sys

class CtrlC:
    def find_spec(self, name, path=None, target=None):
        if name == "numpy":
            raise KeyboardInterrupt

sys.meta_path.insert(0, CtrlC())
from {module} import {function}
sys.exit({function}())
"""


def test_ctrl_c_while_a_command_imports_is_one_line_and_exit_130():
    import tomllib

    with open(Path(__file__).parents[2] / "pyproject.toml", "rb") as stream:
        scripts = tomllib.load(stream)["project"]["scripts"]
    assert sorted(scripts) == ["gem-batch", "gem-bench", "gem-match", "gem-viewer"]
    for script, entry in scripts.items():  # what the installed script runs (issue 23: a traceback)
        module, function = entry.split(":")
        result = subprocess.run([sys.executable, "-c", INTERRUPTED_IMPORT.format(module=module, function=function),
                                 "--help"], capture_output=True, text=True)
        assert (script, result.returncode, result.stderr) == (script, 130, "error: interrupted\n")


# A Ctrl-C inside a string exec (a namedtuple made while distributed imports), run as `python -m`.
INTERRUPTED_EXEC = """
import argparse, sys
from gem_viewer.cli.common import run_command

def run(args):
    exec("raise KeyboardInterrupt", {})

sys.exit(run_command(argparse.ArgumentParser, run, []))
"""


def test_ctrl_c_inside_a_string_exec_still_exits_130_under_python_m(tmp_path):
    """CPython ends a `python -m` run by SIGINT (-2) once a KeyboardInterrupt ended a string exec, caught or
    not; gem-batch's Ctrl-C test met it when the Ctrl-C landed in distributed's import."""
    (tmp_path / "interrupted_exec.py").write_text(INTERRUPTED_EXEC)
    result = subprocess.run([sys.executable, "-m", "interrupted_exec"], capture_output=True, text=True, cwd=tmp_path,
                            env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])}, timeout=60)
    assert (result.returncode, result.stderr) == (130, "error: interrupted\n")


def test_the_console_script_ends_without_teardown_but_with_its_outputs_and_lines(tmp_path):
    """gem-match ends by os._exit once its files are written (cli/launch.end_process): the map,
    the report, the lines on stderr and the exit status are all there, a handler registered at
    exit still runs, and a bad input still ends with its one line and 2."""
    script = ("import atexit, sys; atexit.register(lambda: print('exit handler ran', file=sys.stderr)); "
              "sys.argv = ['gem-match', *sys.argv[1:]]; from gem_viewer.cli.launch import gem_match; gem_match()")
    output, report = tmp_path / "m.txt", tmp_path / "r.json"
    result = subprocess.run([sys.executable, "-c", script, "--demo", "-o", str(output), "--report", str(report)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0
    assert result.stderr.splitlines()[-2:] == [f"wrote {report}", "exit handler ran"]
    assert f"wrote {output} (" in result.stderr
    assert json.loads(report.read_text())["n_source"] == len(read_correspondence(output))
    bad = tmp_path / "bad.off"
    bad.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n")
    result = subprocess.run([sys.executable, "-c", script, str(bad), str(bad), "-o", str(output)],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and len(result.stderr.splitlines()) == 2
    assert result.stderr.startswith(f"error: {bad}: ") and result.stderr.endswith("\nexit handler ran\n")


def test_sigterm_ends_with_one_line_no_temporary_files_and_the_earlier_map(tmp_path):
    source, target = creature()
    output = tmp_path / "map.txt"
    output.write_text("the earlier map\n")
    cache = tmp_path / "cache"
    process = subprocess.Popen([sys.executable, "-m", "gem_viewer.cli.match", str(source), str(target), "-o",
                                str(output), "--k", "40", "--iterations", "5000"],
                               stderr=subprocess.PIPE, text=True, env={**os.environ, "GEM_VIEWER_CACHE": str(cache)})
    for line in process.stderr:
        if "initial map" in line:
            break
    process.send_signal(signal.SIGTERM)
    err = process.stderr.read()
    assert process.wait(timeout=60) == 128 + signal.SIGTERM
    assert err.strip().splitlines()[-1] == "error: terminated (SIGTERM)" and "Traceback" not in err
    assert output.read_text() == "the earlier map\n"
    assert not [path for path in tmp_path.rglob("*.part")]


@pytest.mark.dataset
def test_a_remeshed_faust_pair_with_vts_ground_truth_end_to_end(tmp_path, capsys):
    """A FAUST_r pair as a user runs it: --gt-vts, the mean error on the line, in the report and on
    the --plot curve, as the evaluator gives it for the written map (a short non-isometric run keeps it to seconds)."""
    from gem_viewer.engine.evaluate import Evaluator, ground_truth_from_vts
    from gem_viewer.engine.mesh import load_mesh
    from tests.conftest import dataset

    source, target = dataset("FAUST_r", "tr_reg_000.off"), dataset("FAUST_r", "tr_reg_001.off")
    vts = [dataset("FAUST_r", "corres", f"{mesh.stem}.vts") for mesh in (source, target)]
    output, report, plot = tmp_path / "map.txt", tmp_path / "report.json", tmp_path / "curve.svg"
    assert main([str(source), str(target), "-o", str(output), "--report", str(report), "--gt-vts", *map(str, vts),
                 "--plot", str(plot), "--preset", "non-isometric", "--iterations", "1", "--two-hop-rounds", "1"]) == 0
    evaluation = json.loads(report.read_text())["evaluation"]
    source_mesh, target_mesh = load_mesh(source), load_mesh(target)
    truth = ground_truth_from_vts(*vts, source_mesh.n_vertices, target_mesh.n_vertices)
    errors = Evaluator(target_mesh).errors(read_correspondence(output), truth)
    assert evaluation["n_evaluated"] == 5000 and evaluation["mean_error"] == pytest.approx(errors.mean())
    assert 0 < evaluation["mean_error"] < 0.5 and 0 < evaluation["accuracy_at_0"] < 1
    assert evaluation["curve"][-1] == pytest.approx(np.mean(errors <= 0.25))
    err = capsys.readouterr().err
    assert f"mean geodesic error {100 * errors.mean():.2f} (x100)" in err and "5000 points with ground truth" in err
    assert f"mean geodesic error {100 * errors.mean():.2f} (x100)" in plot.read_text()  # the curve's title


@pytest.mark.parametrize("content, problem", [
    ("1\n2\n", "has 2 vertex ids, good.vts has 3"),
    ("0\n1\n2\n", "vertex id 0: .vts ids are 1-based"),
    ("1\n2\n999999\n", "refers to vertex 999999, the mesh has only 1..3298"),
    ("1\nx\n3\n", "entry 2 is not a vertex id"),
])
def test_a_bad_vts_file_exits_2_with_one_line_naming_it(tmp_path, capsys, content, problem):
    source, target = creature()
    good, bad = tmp_path / "good.vts", tmp_path / "bad.vts"
    good.write_text("1\n2\n3\n")
    bad.write_text(content)
    output = tmp_path / "map.txt"
    code = main([str(source), str(target), "-o", str(output), "--quiet", "--gt-vts", str(good), str(bad)])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"error: {bad}: ")
    assert err.count("\n") == 1 and problem in err and not output.exists()


def test_a_one_based_csv_and_matlab_files_are_read_with_their_index_base(tmp_path, capsys):
    """gem-match --one-based writes a CSV that --gt reads back with --index-base 1 (the off-by-one
    error says so); a Matlab .mat of several vectors is read with --map-var."""
    from scipy.io import savemat

    pair = sample_pair("creature-glued")
    fast = ["--preset", "non-isometric", "--iterations", "2", "--quiet"]
    written = tmp_path / "map.csv"
    assert main([str(pair.source), str(pair.target), "-o", str(written), "--one-based", *fast]) == 0
    again = tmp_path / "again.txt"
    # gem-match's own 1-based CSV says so in its first line: it reads back as written, with or without the flag.
    assert main([str(pair.source), str(pair.target), "-o", str(again), "--gt", str(written), *fast]) == 0
    capsys.readouterr()
    report = tmp_path / "report.json"
    assert main([str(pair.source), str(pair.target), "-o", str(again), "--gt", str(written), "--index-base", "1",
                 "--report", str(report), *fast]) == 0
    assert json.loads(report.read_text())["evaluation"]["accuracy_at_0"] == 1.0  # the same run, compared with itself
    truth = read_correspondence(pair.ground_truth)
    matlab = tmp_path / "T.mat"
    savemat(matlab, {"T": truth[:, None] + 1.0, "S": np.ones((len(truth), 1))})
    assert main([str(pair.source), str(pair.target), "-o", str(again), "--gt", str(matlab), *fast]) == 2
    assert "name one with --map-var NAME" in capsys.readouterr().err
    assert main([str(pair.source), str(pair.target), "-o", str(again), "--start-map", str(matlab), "--map-var", "T",
                 "--iterations", "0", "--preset", "non-isometric", "--quiet"]) == 0
    assert np.array_equal(read_correspondence(again), truth)  # no iteration: the start map itself


def test_exact_geodesics_measure_the_mean_error_and_are_refused_without_pygeodesic(tmp_path, capsys, monkeypatch):
    """--geodesics exact: the report's mean error is the exact evaluator's (at most the graph's, which
    overestimates); without pygeodesic one line says what to install, before any work."""
    pytest.importorskip("pygeodesic")
    from gem_viewer.engine.evaluate import Evaluator, ground_truth_from_file
    from gem_viewer.engine.mesh import load_mesh

    pair = sample_pair("creature-glued")
    truth = read_correspondence(pair.ground_truth)
    start = truth.copy()
    wrong = np.arange(0, len(truth), 97)
    start[wrong] = truth[wrong + 1]  # mostly a neighbour: what a good map gets wrong
    start_map = tmp_path / "start.npy"
    np.save(start_map, start)
    run = [str(pair.source), str(pair.target), "-o", str(tmp_path / "map.txt"), "--gt", str(pair.ground_truth),
           "--start-map", str(start_map), "--preset", "non-isometric", "--iterations", "0"]
    means = {}
    for geodesics in ("graph", "exact"):
        report = tmp_path / f"{geodesics}.json"
        assert main([*run, "--report", str(report), "--geodesics", geodesics]) == 0
        evaluation = json.loads(report.read_text())["evaluation"]
        assert evaluation["geodesics"] == geodesics
        means[geodesics] = evaluation["mean_error"]
        assert f"; {geodesics} geodesics)" in capsys.readouterr().err
    target = load_mesh(pair.target)
    exact = Evaluator(target, "exact").errors(start, ground_truth_from_file(pair.ground_truth, len(start),
                                                                             target.n_vertices))
    assert means["exact"] == pytest.approx(exact.mean()) and 0 < means["exact"] < means["graph"]

    real_find_spec = __import__("importlib.util").util.find_spec
    monkeypatch.setattr("importlib.util.find_spec",
                        lambda name, *rest: None if name == "pygeodesic" else real_find_spec(name, *rest))
    output = tmp_path / "refused.txt"
    assert main([*run[:2], "-o", str(output), "--gt", "identity", "--geodesics", "exact"]) == 2
    assert capsys.readouterr().err == "error: exact geodesics need pygeodesic: pip install 'gem-viewer[exact]'\n"
    assert not output.exists()


def test_progress_in_a_log_is_a_line_per_stage_and_per_tenth_of_the_run(tmp_path):
    """Not a terminal (stderr to a file): 60 warm-up rounds and 45 iterations give ten lines, not 105,
    the warm-up named apart from the iterations, then the settled map's."""
    with open(tmp_path / "log.txt", "w") as log:
        result = subprocess.run([sys.executable, "-m", "gem_viewer.cli.match", "--demo", "-o", str(tmp_path / "m.txt")],
                                stderr=log, timeout=300)
    assert result.returncode == 0
    lines = (tmp_path / "log.txt").read_text().splitlines()
    rounds = [line for line in lines if "warm-up round" in line]
    iterations = [line for line in lines if "] iteration " in line]
    assert len(rounds) + len(iterations) == 10 and "\r" not in "".join(lines)
    settled = [line for line in lines if "] settled map [" in line]
    assert len(settled) == 1 and lines.index(settled[0]) > lines.index(iterations[-1])
    assert rounds[0].split("] ", 1)[1].startswith("warm-up round 11/60") and "iteration 45/45" in iterations[-1]
    assert all("/45" in line for line in iterations) and all("/60" in line for line in rounds)
    assert any("SHOT descriptors" in line for line in lines)


def _image_size(path):
    from PIL import Image

    with Image.open(path) as image:
        return image.size


def test_plot_draws_the_accuracy_curve_with_ground_truth_and_the_distortion_without(tmp_path, capsys):
    pair = sample_pair("creature-glued")
    fast = ["--preset", "non-isometric", "--iterations", "3", "--source-ball", "10", "--target-ball", "20", "--quiet"]
    curve, histogram = tmp_path / "curve.png", tmp_path / "distortion.svg"
    assert main([str(pair.source), str(pair.target), "-o", str(tmp_path / "a.txt"), "--gt", str(pair.ground_truth),
                 "--plot", str(curve), *fast]) == 0
    assert main([str(pair.source), str(pair.target), "-o", str(tmp_path / "b.txt"), "--plot", str(histogram),
                 *fast]) == 0
    assert _image_size(curve)[0] > 500
    svg = histogram.read_text()  # matplotlib writes each text as a comment beside its outline
    assert "<!-- distortion (LMD) of each source vertex; ≥ 1 in the last bin -->" in svg
    assert "<!-- no ground truth: distortion of 3,282 mapped vertices -->" in svg and "median 0." in svg
    assert main([str(pair.source), str(pair.target), "-o", str(tmp_path / "c.txt"), "--plot",
                 str(tmp_path / "plot.gif"), *fast]) == 2
    assert "unsupported format '.gif'" in capsys.readouterr().err
    assert main([str(pair.source), str(pair.target), "-o", str(tmp_path / "c.txt"), "--plot",
                 str(tmp_path / "c.txt"), *fast]) == 2
    assert not (tmp_path / "c.txt").exists()  # refused before the run
