"""gem-viewer's command line: scripted runs, the same map as gem-match, one-line errors."""

import subprocess
import sys

import numpy as np
import pytest
from PyQt5 import QtGui

from gem_viewer.app.main import main
from gem_viewer.cli.match import main as gem_match
from gem_viewer.engine.correspondence import read_correspondence, write_correspondence
from gem_viewer.samples import sample_pair
from tests.catalogue import OUTPUT_CASES, case_ids, run_inputs

QUICK_FLAGS = ["--k", "30", "--iterations", "2"]


def _viewer(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gem_viewer", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_a_scripted_run_exports_the_map_gem_match_writes(display, tmp_path):
    shot, exported, expected = tmp_path / "shot.png", tmp_path / "viewer.txt", tmp_path / "cli.txt"
    result = _viewer("--run", "--display", "landmarks", "--screenshot", str(shot), "--export", str(exported),
                     *QUICK_FLAGS)
    assert result.returncode == 0, result.stderr
    assert gem_match(["--demo", "-o", str(expected), "--quiet", *QUICK_FLAGS]) == 0
    assert np.array_equal(read_correspondence(exported), read_correspondence(expected))
    image = QtGui.QImage(str(shot))
    assert not image.isNull() and image.width() > 800


def test_a_missing_mesh_exits_2_with_one_line(display, tmp_path):
    result = _viewer(str(tmp_path / "missing.off"), str(tmp_path / "other.off"), "--run", "--exit-after-run")
    assert result.returncode == 2
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert errors == [f"error: {tmp_path / 'missing.off'}: file not found"]


def test_bad_usage_exits_2_before_any_window(capsys, tmp_path):
    assert main(["--export", "/tmp/map.txt"]) == 2
    assert capsys.readouterr().err.strip() == "error: --export writes the map of a run: add --run (or --map)"
    assert main(["--k", "zero"]) == 2
    assert main(["--run", "--export", str(tmp_path / "no such folder" / "map.txt")]) == 2
    assert main(["only-one.off"]) == 2
    assert main(["--preset", "isometric", "--k", "0", "--run"]) == 2
    assert "'k' parameter must be an int" in capsys.readouterr().err


def test_a_map_file_is_shown_saved_and_exported_without_a_run(display, tmp_path):
    pair = sample_pair("creature")
    mapping = np.roll(np.arange(3298), 7)
    np.save(tmp_path / "map.npy", mapping)
    shot, exported = tmp_path / "texture.png", tmp_path / "out.txt"
    result = _viewer(str(pair.source), str(pair.target), "--map", str(tmp_path / "map.npy"), "--display", "texture",
                     "--screenshot", str(shot), "--export", str(exported))
    assert result.returncode == 0, result.stderr
    assert np.array_equal(read_correspondence(exported), mapping)
    header = exported.read_text().splitlines()[:6]
    assert "# opened_from: map.npy" in header and not any(line.startswith("# parameters") for line in header)
    image = QtGui.QImage(str(shot))
    assert not image.isNull() and image.width() > 800


def test_a_map_that_does_not_fit_exits_2_with_one_line(display, tmp_path):
    np.save(tmp_path / "far.npy", np.full(3298, 5000))
    result = _viewer("--map", str(tmp_path / "far.npy"), "--screenshot", str(tmp_path / "never.png"))
    assert result.returncode == 2 and not (tmp_path / "never.png").exists()
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert errors == [f"error: {tmp_path / 'far.npy'}: refers to target vertex 5000, the target mesh has only 0..3297"]


def test_a_display_that_needs_ground_truth_is_refused_without_it(display, tmp_path):
    pair = sample_pair("creature")
    np.save(tmp_path / "map.npy", np.arange(3298))
    result = _viewer(str(pair.source), str(pair.target), "--map", str(tmp_path / "map.npy"), "--display", "error",
                     "--screenshot", str(tmp_path / "never.png"))
    assert result.returncode == 2
    assert "error: the geodesic error display needs ground truth (--gt)" in result.stderr


@pytest.mark.parametrize("case", [case for case in OUTPUT_CASES if case.flag == "-o"],
                         ids=case_ids([case for case in OUTPUT_CASES if case.flag == "-o"]))
def test_an_export_that_would_destroy_or_fail_is_refused_before_any_window(tmp_path, capsys, case):
    inputs = run_inputs(tmp_path)
    output = case.write(tmp_path, inputs)
    before = {path: path.read_bytes() for path in tmp_path.iterdir() if path.is_file()}
    assert main([str(inputs["source"]), str(inputs["target"]), "--gt", str(inputs["gt"]), "--params",
                 str(inputs["params"]), "--run", "--export", str(output)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {output}: ") and case.problem in err and err.count("\n") == 1
    assert {path: path.read_bytes() for path in tmp_path.iterdir() if path.is_file()} == before


def test_the_screenshot_and_the_export_cannot_be_one_file(tmp_path, capsys):
    export, shot = tmp_path / "map.txt", tmp_path / "shot.png"
    shot.symlink_to(export.name)
    assert main(["--run", "--export", str(export), "--screenshot", str(shot)]) == 2
    assert capsys.readouterr().err == f"error: {shot}: is given as two different outputs of this run\n"


@pytest.mark.parametrize("flag", ["--map", "--compare"])
def test_the_export_cannot_replace_the_shown_or_compared_map(tmp_path, capsys, flag):
    shown = tmp_path / "s.txt"
    shown.write_text("".join(f"{i} {i}\n" for i in range(3298)))
    before = shown.read_bytes()
    assert main([flag, str(shown), "--run", "--export", str(shown)]) == 2  # before: the run replaced it
    err = capsys.readouterr().err
    assert err.startswith(f"error: {shown}: is also an input") and err.count("\n") == 1
    assert shown.read_bytes() == before


def test_gt_vts_shows_the_error_display_of_a_map(display, tmp_path):
    pair = sample_pair("creature")
    for name in ("a.vts", "b.vts"):
        (tmp_path / name).write_text("".join(f"{i}\n" for i in range(1, 3299, 2)))
    np.save(tmp_path / "map.npy", np.roll(np.arange(3298), 5))
    shot = tmp_path / "error.png"
    result = _viewer(str(pair.source), str(pair.target), "--gt-vts", str(tmp_path / "a.vts"), str(tmp_path / "b.vts"),
                     "--map", str(tmp_path / "map.npy"), "--display", "error", "--screenshot", str(shot))
    assert result.returncode == 0, result.stderr
    image = QtGui.QImage(str(shot))
    assert not image.isNull() and image.width() > 800


def test_index_base_and_map_var_read_the_maps_given_on_the_command_line(display, tmp_path):
    """A 1-based Matlab map and a --one-based CSV shown and compared as gem-match would read them."""
    from scipy.io import savemat

    pair = sample_pair("creature")
    mapping = np.roll(np.arange(3298), 3)
    savemat(tmp_path / "maps.mat", {"T": mapping[:, None] + 1.0, "X": np.ones((3298, 1))})
    exported = tmp_path / "out.npy"
    result = _viewer(str(pair.source), str(pair.target), "--map", str(tmp_path / "maps.mat"), "--map-var", "T",
                     "--export", str(exported))
    assert result.returncode == 0, result.stderr
    assert np.array_equal(np.load(exported), mapping)
    gem_match_csv = tmp_path / "one.csv"
    write_correspondence(gem_match_csv, mapping, one_based=True)
    result = _viewer(str(pair.source), str(pair.target), "--map", str(gem_match_csv), "--index-base", "1",
                     "--export", str(exported))
    assert result.returncode == 0, result.stderr
    assert np.array_equal(np.load(exported), mapping)


def test_a_figure_is_the_two_views_alone_at_the_size_asked(display, tmp_path, capsys):
    """--figure writes only the views (white or transparent around the shapes), as large as --size,
    from the --camera side, with --lines drawn; bad sizes and cameras exit 2 before any window."""
    pair = sample_pair("creature")
    mapping = np.arange(3298)
    np.save(tmp_path / "map.npy", mapping)
    common = [str(pair.source), str(pair.target), "--map", str(tmp_path / "map.npy")]
    figures = {}
    for name, extra in (("plain", []), ("lines", ["--lines", "80", "--background", "transparent"]),
                        ("top", ["--camera", "top"])):
        figures[name] = tmp_path / f"{name}.png"
        result = _viewer(*common, "--figure", str(figures[name]), "--size", "900x450", *extra)
        assert result.returncode == 0, result.stderr
    images = {name: QtGui.QImage(str(path)).convertToFormat(QtGui.QImage.Format_RGBA8888)
              for name, path in figures.items()}
    pixels = {name: np.frombuffer(image.constBits().asstring(image.sizeInBytes()), np.uint8).reshape(450, 900, 4)
              for name, image in images.items()}
    assert all(image.width() == 900 and image.height() == 450 for image in images.values())
    plain = pixels["plain"]
    assert (plain[0, 0] == 255).all() and (plain[..., 3] == 255).all()  # white, opaque
    shape = (plain[..., :3] < 250).any(axis=2)
    assert 0.05 < shape.mean() < 0.6 and shape[:, :450].any() and shape[:, 450:].any()  # a shape in each view
    lines = pixels["lines"]
    assert lines[0, 0, 3] == 0 and (lines[..., 3] == 0).mean() > 0.3  # transparent around the shapes
    # Lines cross the gap between the two shapes, where the plain figure is white.
    gap = slice(430, 470)
    assert (lines[:, gap, 3] > 0).sum() > (plain[:, gap, :3] < 250).any(axis=2).sum() + 50
    assert not np.array_equal(pixels["top"], plain)
    for flags, message in ((["--size", "10x10"], "--size: each side must be 64 to 8192 pixels"),
                           (["--size", "big"], "--size must be WIDTHxHEIGHT"),
                           (["--camera", "below"], "--camera must be one of front, back, left, right, top"),
                           (["--camera", str(tmp_path / "none.json")], "none.json: file not found")):
        assert main([*common, "--figure", str(tmp_path / "x.png"), *flags]) == 2
        assert message in capsys.readouterr().err


def test_missing_xcb_libraries_are_named_with_the_apt_line_before_qt_aborts(monkeypatch, capsys):
    """What ldd says of Qt's xcb plugin on a slim image; here (every library present) nothing is missing."""
    from gem_viewer.app import main as viewer_main

    assert viewer_main.missing_xcb_libraries() == []  # this machine has them (.ci/setup installed them)
    slim = ("\tlibQt5XcbQpa.so.5 => venv/PyQt5/Qt5/lib/libQt5XcbQpa.so.5 (0x7f)\n"
            "\tlibxcb-icccm.so.4 => not found\n\tlibxcb-keysyms.so.1 => not found\n"
            "\tlibxcb-icccm.so.4 => not found\n\tlibxcb-xinerama.so.0 => not found\n")
    real_run = subprocess.run
    monkeypatch.setattr(subprocess, "run", lambda command, **kwargs: subprocess.CompletedProcess(command, 0, slim, "")
                        if command[0] == "ldd" else real_run(command, **kwargs))
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.delenv("QT_QPA_PLATFORM", raising=False)
    assert main([]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: Qt's window needs system libraries that are missing "
                                                   "(libxcb-icccm.so.4, libxcb-keysyms.so.1, libxcb-xinerama.so.0)")
    assert "sudo apt-get install libxcb-icccm4 libxcb-keysyms1 libxcb-xinerama0 " in err
