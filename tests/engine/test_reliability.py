"""The catalogue of awkward inputs the engine handles (the refused ones are in test_mesh.py and
tests/cli): each runs to a complete map, from the library and from gem-match."""

import subprocess
import sys

import numpy as np
import pytest

from gem_viewer.cli.match import main
from gem_viewer.engine.correspondence import read_correspondence
from gem_viewer.engine.gem import IterationState, run_gem
from gem_viewer.engine.mesh import load_mesh, mesh_from_arrays
from gem_viewer.engine.params import GemParameters
from gem_viewer.engine.samples import sample_pair
from gem_viewer.engine.shape import Shape

QUICK = GemParameters.preset("isometric", k=60, iterations=3)


@pytest.fixture(scope="module")
def creature():
    pair = sample_pair("creature")
    return load_mesh(pair.source), load_mesh(pair.target)


def _final(source_mesh, target_mesh, params=QUICK):
    states = [e for e in run_gem(Shape(source_mesh), Shape(target_mesh), params) if isinstance(e, IterationState)]
    final = states[-1]
    assert final.correspondence.shape == (source_mesh.n_vertices,)
    assert final.correspondence.min() >= 0 and final.correspondence.max() < target_mesh.n_vertices
    return final


def _write_off(path, mesh):
    lines = ["OFF", f"{mesh.n_vertices} {mesh.n_faces} 0"]
    lines += [" ".join(f"{x:.6f}" for x in vertex) for vertex in mesh.vertices]
    lines += ["3 " + " ".join(map(str, face)) for face in mesh.faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def _with_extras(mesh, *, unreferenced=0, island=False, zero_area=False, non_manifold=False):
    vertices, faces = mesh.vertices.copy(), mesh.faces.copy()
    n = len(vertices)
    extra_vertices, extra_faces = [], []
    if unreferenced:
        extra_vertices += [vertices.max(axis=0) + 1.0 + i for i in range(unreferenced)]
    if island:  # a small far-away tetrahedron: a second component
        base = len(vertices) + len(extra_vertices)
        corner = vertices.max(axis=0) + 5.0
        extra_vertices += [corner, corner + [0.1, 0, 0], corner + [0, 0.1, 0], corner + [0, 0, 0.1]]
        extra_faces += [[base, base + 2, base + 1], [base, base + 1, base + 3], [base, base + 3, base + 2],
                        [base + 1, base + 2, base + 3]]
    if zero_area:  # a vertex in the middle of an edge, joined by a flat triangle
        a, b = faces[0, 0], faces[0, 1]
        extra_vertices.append((vertices[a] + vertices[b]) / 2)
        extra_faces.append([a, n + len(extra_vertices) - 1, b])
    if non_manifold:  # a fin on an existing edge: that edge now has three triangles
        a, b = faces[0, 0], faces[0, 1]
        extra_vertices.append(vertices[a] + [0, 0, 0.05])
        extra_faces.append([a, b, n + len(extra_vertices) - 1])
    if extra_vertices:
        vertices = np.vstack([vertices, extra_vertices])
    if extra_faces:
        faces = np.vstack([faces, extra_faces])
    return mesh_from_arrays(vertices, faces, name="awkward")


@pytest.mark.parametrize("extras", [
    {"unreferenced": 3}, {"island": True}, {"zero_area": True}, {"non_manifold": True},
])
def test_awkward_meshes_still_match(creature, extras):
    source, target = creature
    awkward = _with_extras(source, **extras)
    final = _final(awkward, target)
    n = source.n_vertices
    # The creature's own vertices still find their true partners.
    assert np.mean(final.correspondence[:n] == np.arange(n)) > 0.9


def test_identical_meshes_give_the_identity(creature):
    source, _ = creature
    final = _final(source, source)
    assert np.array_equal(final.correspondence, np.arange(source.n_vertices))


def test_a_single_triangle(tmp_path):
    triangle = mesh_from_arrays(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]), np.array([[0, 1, 2]]))
    final = _final(triangle, triangle, GemParameters.preset("isometric", k=2, iterations=2))
    assert sorted(final.correspondence.tolist()) == [0, 1, 2]
    path = _write_off(tmp_path / "triangle.off", triangle)
    assert main([str(path), str(path), "-o", str(tmp_path / "m.txt"), "--quiet"]) == 2  # k = 500 cannot fit


def test_cli_on_awkward_files(tmp_path, creature, capsys):
    source, target = creature
    awkward = _write_off(tmp_path / "awkward.off", _with_extras(source, unreferenced=2, island=True))
    output = tmp_path / "map.txt"
    assert main([str(awkward), str(sample_pair("creature").target), "-o", str(output), "--k", "60",
                 "--iterations", "3"]) == 0
    err = capsys.readouterr().err
    assert "note: " in err and "belong to no face" in err and "connected components" in err
    assert len(read_correspondence(output)) == source.n_vertices + 6


def test_same_map_across_processes(tmp_path):
    outputs = []
    for run in range(2):
        output = tmp_path / f"map{run}.npy"
        subprocess.run([sys.executable, "-m", "gem_viewer.cli.match", "--demo", "creature-glued", "-o", str(output),
                        "--iterations", "15", "--quiet"], check=True)
        outputs.append(np.load(output))
    assert np.array_equal(outputs[0], outputs[1])
