"""The catalogue of bad and awkward inputs (tests/catalogue.py) through the library: a refused
input raises its documented exception naming the file; a handled one gives a complete map."""

import errno
import os
import re
import stat
import subprocess
import sys

import numpy as np
import pytest

from gem_viewer.engine import errors
from gem_viewer.engine.atomic import check_output
from gem_viewer.engine.correspondence import read_correspondence, write_correspondence
from gem_viewer.engine.evaluate import ground_truth_from_file
from gem_viewer.engine.gem import IterationState, Note, run_gem
from gem_viewer.engine.mesh import load_mesh
from gem_viewer.engine.params import GemParameters, parameters_from_file
from gem_viewer.engine.shape import Shape
from tests.catalogue import FILE_CASES, HANDLED, OUTPUT_CASES, PRESETS, REFUSED, case_ids, creature, run_inputs


@pytest.mark.parametrize("case", REFUSED, ids=case_ids(REFUSED))
def test_a_refused_input_raises_its_error_naming_the_file(tmp_path, case):
    source, target = case.write(tmp_path)
    with pytest.raises(getattr(errors, case.error)) as raised:
        next(run_gem(Shape(load_mesh(source)), Shape(load_mesh(target)), case.parameters()))
    message = str(raised.value)
    assert case.problem in message and str(source) in message and "\n" not in message


@pytest.mark.parametrize("case", HANDLED, ids=case_ids(HANDLED))
def test_a_handled_input_gives_a_complete_map_and_its_notes(tmp_path, case):
    source, target = case.write(tmp_path)
    meshes = load_mesh(source), load_mesh(target)
    events = list(run_gem(Shape(meshes[0]), Shape(meshes[1]), case.parameters()))
    final = events[-1]
    assert isinstance(final, IterationState) and final.correspondence.shape == (meshes[0].n_vertices,)
    assert final.correspondence.min() >= 0 and final.correspondence.max() < meshes[1].n_vertices
    notes = [*meshes[0].notes, *meshes[1].notes,
             *(event.text for event in events if isinstance(event, Note))]
    if case.note is None:
        assert notes == []
    else:
        assert any(case.note in note for note in notes), notes
    case.check(source, target, final.correspondence)


@pytest.mark.parametrize("preset", PRESETS)
def test_a_start_map_with_no_image_at_all_gives_a_complete_map(preset):
    # Every 2-hop score is then zero (the default preset stopped on that empty matrix: issue 23).
    source, target = (load_mesh(path) for path in creature())
    states = [event for event in run_gem(Shape(source), Shape(target), GemParameters.preset(preset, **PRESETS[preset]),
                                         start_map=np.full(source.n_vertices, -1))
              if isinstance(event, IterationState)]
    assert sorted(states[-1].correspondence.tolist()) == list(range(target.n_vertices))


def test_same_map_across_processes(tmp_path):
    outputs = []
    for run in range(2):
        output = tmp_path / f"map{run}.npy"
        subprocess.run([sys.executable, "-m", "gem_viewer.cli.match", "--demo", "creature-glued", "-o", str(output),
                        "--iterations", "15", "--quiet"], check=True)
        outputs.append(np.load(output))
    assert np.array_equal(outputs[0], outputs[1])


@pytest.mark.parametrize("case", FILE_CASES, ids=case_ids(FILE_CASES))
def test_a_bad_input_file_raises_one_line_naming_it(tmp_path, case):
    path = case.write(tmp_path)
    n_source, n_target = (load_mesh(mesh).n_vertices for mesh in creature())
    read = {"gt": lambda: ground_truth_from_file(path, n_source, n_target),
            "start-map": lambda: read_correspondence(path, n_source=n_source, n_target=n_target),
            "params": lambda: parameters_from_file(path)}[case.kind]
    with pytest.raises(errors.GemError) as raised:
        read()
    message = str(raised.value)
    assert case.problem in message and str(path) in message and "\n" not in message


@pytest.mark.parametrize("case", OUTPUT_CASES, ids=case_ids(OUTPUT_CASES))
def test_an_output_that_would_destroy_or_fail_is_refused_before_writing(tmp_path, case):
    inputs = run_inputs(tmp_path)
    output = case.write(tmp_path, inputs)
    before = {path: path.read_bytes() for path in tmp_path.iterdir() if path.is_file()}
    with pytest.raises(errors.OutputFileError, match=case.problem):
        check_output(output, inputs.values())
    if case.flag == "-o":  # the writer itself refuses too (without the inputs, which only the run knows)
        if "input" not in case.problem:
            with pytest.raises(errors.GemError, match=case.problem):
                write_correspondence(output, np.arange(5))
    assert {path: path.read_bytes() for path in tmp_path.iterdir() if path.is_file()} == before


def test_a_symlinked_output_is_written_through_keeping_the_files_mode(tmp_path):
    real = tmp_path / "real.txt"
    real.write_text("old\n")
    real.chmod(0o600)
    link = tmp_path / "link.txt"
    link.symlink_to(real.name)
    write_correspondence(link, np.array([2, 0, 1]))
    assert link.is_symlink() and np.array_equal(read_correspondence(real), [2, 0, 1])
    assert stat.S_IMODE(real.stat().st_mode) == 0o600
    fresh = tmp_path / "new.txt"
    write_correspondence(fresh, np.array([0]))
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(fresh.stat().st_mode) == 0o666 & ~umask
    assert sorted(path.name for path in tmp_path.iterdir()) == ["link.txt", "new.txt", "real.txt"]


def test_a_write_that_fails_half_way_names_the_file_and_keeps_the_earlier_one(tmp_path, monkeypatch):
    output = tmp_path / "map.txt"
    output.write_text("the earlier map\n")

    def full_disk(descriptor):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full_disk)
    with pytest.raises(errors.GemError, match="No space left on device") as raised:
        write_correspondence(output, np.arange(5))
    assert str(output) in str(raised.value)
    assert output.read_text() == "the earlier map\n" and [path.name for path in tmp_path.iterdir()] == ["map.txt"]


@pytest.mark.parametrize("source, target, params, message", [
    ("mesh", "mesh", "default", "run_gem needs the source as a Shape, got Mesh (wrap it: Shape(source))"),
    ("shape", "shape", {}, "run_gem needs GemParameters, got dict (GemParameters.from_dict(params))"),
    ("shape", "shape", None, "run_gem needs GemParameters, got NoneType"),
])
def test_run_gem_says_what_it_expected(sample_shapes, source, target, params, message):
    shape = sample_shapes[0]
    arguments = [shape.mesh if role == "mesh" else shape for role in (source, target)]
    with pytest.raises(errors.ParameterError, match=re.escape(message)):
        next(run_gem(*arguments, GemParameters() if params == "default" else params))


def test_a_shape_needs_a_mesh():
    with pytest.raises(errors.ParameterError, match="a mesh must be a Mesh .* got NoneType"):
        Shape(None)
