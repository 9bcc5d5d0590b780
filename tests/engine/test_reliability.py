"""The catalogue of bad and awkward inputs (tests/catalogue.py) through the library: a refused
input raises its documented exception naming the file; a handled one gives a complete map."""

import subprocess
import sys

import numpy as np
import pytest

from gem_viewer.engine import errors
from gem_viewer.engine.gem import IterationState, StageEvent, run_gem
from gem_viewer.engine.mesh import load_mesh
from gem_viewer.engine.shape import Shape
from tests.catalogue import HANDLED, REFUSED, case_ids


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
             *(event.detail for event in events if isinstance(event, StageEvent) and event.stage == "note")]
    if case.note is None:
        assert notes == []
    else:
        assert any(case.note in note for note in notes), notes
    case.check(source, target, final.correspondence)


def test_same_map_across_processes(tmp_path):
    outputs = []
    for run in range(2):
        output = tmp_path / f"map{run}.npy"
        subprocess.run([sys.executable, "-m", "gem_viewer.cli.match", "--demo", "creature-glued", "-o", str(output),
                        "--iterations", "15", "--quiet"], check=True)
        outputs.append(np.load(output))
    assert np.array_equal(outputs[0], outputs[1])
