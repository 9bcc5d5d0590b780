"""The catalogue of bad and awkward inputs, written by the tests themselves.

One list serves the library, CLI and app tests (tests/engine/test_reliability.py,
tests/cli/test_match.py, tests/app/test_window.py), and README.md's table says the same:
a case is either *refused* (MeshError or ParameterError in the library, exit 2 and one
`error: FILE: problem` line from gem-match, a message box in the app) or *handled* (the run
completes, with a note where something was repaired or is unusual).

Each case writes its source and target into a folder; the bundled creature pair is the
healthy partner and the base of the awkward variants.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from gem_viewer.engine.mesh import Mesh, load_mesh
from gem_viewer.engine.params import GemParameters
from gem_viewer.engine.samples import sample_pair

PLY_HEADER = ("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
              "element face 1\nproperty list uchar int vertex_indices\nend_header\n")
TRIANGLE_OFF = "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"
JUNK = bytes(range(256)) * 4
QUICK = {"k": 40, "iterations": 2}


@dataclass(frozen=True)
class Case:
    name: str
    write: Callable[[Path], tuple[Path, Path]]  # folder -> (source, target)
    problem: str | None = None  # refused: part of the one-line message; None: handled
    error: str = "MeshError"  # the library's exception for a refused case
    note: str | None = None  # handled: part of a note the loaded meshes or the run give
    overrides: dict = field(default_factory=lambda: dict(QUICK))  # of the isometric preset
    check: Callable[[Path, Path, np.ndarray], None] | None = field(default=None, repr=False)

    @property
    def refused(self) -> bool:
        return self.problem is not None

    def parameters(self) -> GemParameters:
        return GemParameters.preset("isometric", **self.overrides)

    def cli_arguments(self) -> list[str]:
        return ["--preset", "isometric",
                *(text for name, value in self.overrides.items() for text in (f"--{name}", str(value)))]


def creature() -> tuple[Path, Path]:
    pair = sample_pair("creature")
    return pair.source, pair.target


def _text_source(filename: str, content: str | bytes | None) -> Callable[[Path], tuple[Path, Path]]:
    """A bad source file beside the healthy target; None: the file is not there at all."""
    def write(folder: Path) -> tuple[Path, Path]:
        path = folder / filename
        if content is not None:
            path.write_bytes(content if isinstance(content, bytes) else content.encode())
        return path, creature()[1]
    return write


def _directory(folder: Path) -> tuple[Path, Path]:
    path = folder / "folder.off"
    path.mkdir()
    return path, creature()[1]


def write_off(path: Path, vertices: np.ndarray, faces: np.ndarray) -> Path:
    lines = ["OFF", f"{len(vertices)} {len(faces)} 0"]
    lines += [" ".join(f"{x:.6f}" for x in vertex) for vertex in vertices]
    lines += ["3 " + " ".join(map(str, face)) for face in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def planar_grid(side: int, width: int | None = None) -> Mesh:
    """A flat side x width (default: square) grid of unit squares, each split in two: every
    interior vertex looks alike."""
    from gem_viewer.engine.mesh import mesh_from_arrays

    width = width or side
    x, y = np.meshgrid(np.arange(side), np.arange(width), indexing="ij")
    vertices = np.column_stack([x.ravel(), y.ravel(), np.zeros(side * width)]).astype(float)
    index = np.arange(side * width).reshape(side, width)
    a, b, c, d = index[:-1, :-1].ravel(), index[1:, :-1].ravel(), index[1:, 1:].ravel(), index[:-1, 1:].ravel()
    faces = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return mesh_from_arrays(vertices, faces, name=f"grid{side}")


def _creature_arrays() -> tuple[Mesh, np.ndarray, np.ndarray]:
    mesh = load_mesh(creature()[0])
    return mesh, mesh.vertices.copy(), mesh.faces.copy()


def _variant(filename: str, change: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]):
    """The creature's source with `change(vertices, faces)` applied, against the healthy target."""
    def write(folder: Path) -> tuple[Path, Path]:
        _, vertices, faces = _creature_arrays()
        vertices, faces = change(vertices, faces)
        return write_off(folder / filename, vertices, faces), creature()[1]
    return write


def _with_flat_triangle(vertices, faces):
    # Two new vertices on a line through vertex 0 (only x differs, so the area is exactly 0).
    line = vertices[0] + np.array([[0.5, 0, 0], [1.0, 0, 0]])
    return np.vstack([vertices, line]), np.vstack([faces, [0, len(vertices), len(vertices) + 1]])


def _with_repeated_face(vertices, faces):
    return vertices, np.vstack([faces, faces[:5]])


def _with_fin(vertices, faces):
    a, b = faces[0, 0], faces[0, 1]  # a third triangle on an existing edge
    return np.vstack([vertices, vertices[a] + [0, 0, 0.05]]), np.vstack([faces, [a, b, len(vertices)]])


def _with_unreferenced(vertices, faces):
    return np.vstack([vertices, vertices.max(axis=0) + [[1.0, 0, 0], [2.0, 0, 0]]]), faces


def _with_island(vertices, faces):
    corner = vertices.max(axis=0) + 5.0  # a small far-away tetrahedron
    base = len(vertices)
    island = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]) + base
    return np.vstack([vertices, corner + 0.1 * np.vstack([np.zeros(3), np.eye(3)])]), np.vstack([faces, island])


def _scaled(folder: Path) -> tuple[Path, Path]:
    target = load_mesh(creature()[1])
    return creature()[0], write_off(folder / "millimetres.off", target.vertices * 1000.0, target.faces)


def _single_triangle(folder: Path) -> tuple[Path, Path]:
    path = folder / "triangle.off"
    path.write_text(TRIANGLE_OFF)
    return path, path


def _larger_source(folder: Path) -> tuple[Path, Path]:
    glued = sample_pair("creature-glued").source  # 3,282 vertices: fewer than the creature's 3,298
    return creature()[1], glued


def _identical(folder: Path) -> tuple[Path, Path]:
    return creature()[0], creature()[0]


def _creature_vertices_keep_partners(source: Path, target: Path, correspondence: np.ndarray) -> None:
    n = load_mesh(creature()[0]).n_vertices
    assert np.mean(correspondence[:n] == np.arange(n)) > 0.9


def _is_identity(source: Path, target: Path, correspondence: np.ndarray) -> None:
    assert np.array_equal(correspondence, np.arange(len(correspondence)))


def _is_a_permutation(source: Path, target: Path, correspondence: np.ndarray) -> None:
    assert sorted(correspondence.tolist()) == list(range(len(correspondence)))


def _larger_source_is_filled(source: Path, target: Path, correspondence: np.ndarray) -> None:
    n_target = load_mesh(target).n_vertices
    assert len(correspondence) == load_mesh(source).n_vertices > n_target
    assert len(np.unique(correspondence)) == n_target  # the injective part covers the smaller shape


CASES = [
    # refused: the file, and what is wrong with it
    Case("missing file", _text_source("missing.off", None), "file not found"),
    Case("directory", _directory, "is a directory"),
    Case("empty file", _text_source("empty.off", ""), "file is empty"),
    Case("truncated OFF", _text_source("truncated.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n"), "cannot be read as OFF"),
    Case("garbage OFF", _text_source("garbage.off", "hello world\n"), "cannot be read as OFF"),
    Case("truncated PLY", _text_source("truncated.ply", PLY_HEADER + "0 0 0\n1 0 0\n"), "truncated?"),
    Case("garbage PLY", _text_source("garbage.ply", "hello world\n"), "cannot be read as PLY"),
    Case("truncated OBJ", _text_source("truncated.obj", "v 0 0 0\nv 1 0 0\nv 0 1"), "cannot be read as OBJ"),
    Case("garbage OBJ", _text_source("garbage.obj", "hello world\nnot a mesh\n"), "cannot be read as OBJ"),
    Case("binary junk .off", _text_source("junk.off", JUNK), "cannot be read as OFF"),
    Case("binary junk .ply", _text_source("junk.ply", JUNK), "cannot be read as PLY"),
    Case("binary junk .obj", _text_source("junk.obj", JUNK), "cannot be read as OBJ"),
    Case("binary junk .stl", _text_source("junk.stl", JUNK), "cannot be read as STL"),
    Case("NaN coordinates", _text_source("nan.off", TRIANGLE_OFF.replace("\n1 0 0", "\nnan 0 0")),
         "non-finite coordinates"),
    Case("infinite coordinates", _text_source("inf.off", TRIANGLE_OFF.replace("\n1 0 0", "\n1 inf 0")),
         "non-finite coordinates"),
    Case("face index out of range (OFF)", _text_source("range.off", TRIANGLE_OFF.replace("3 0 1 2", "3 0 1 3")),
         "face index outside the range"),
    Case("face index out of range (PLY)", _text_source("range.ply", PLY_HEADER + "0 0 0\n1 0 0\n0 1 0\n3 0 1 5\n"),
         "refers to vertex [0, 1, 5]"),
    Case("face index out of range (OBJ)", _text_source("range.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n"),
         "refers to a vertex that does not exist"),
    Case("negative face index (OFF)", _text_source("negative.off", TRIANGLE_OFF.replace("3 0 1 2", "3 0 1 -1")),
         "face index outside the range"),
    Case("negative face index (PLY)", _text_source("negative.ply", PLY_HEADER + "0 0 0\n1 0 0\n0 1 0\n3 0 1 -2\n"),
         "refers to vertex [0, 1, -2]"),
    Case("point cloud (no faces)", _text_source("cloud.off", "OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n"),
         "no faces (a point cloud)"),
    Case("only degenerate faces", _text_source("degenerate.off", TRIANGLE_OFF.replace("3 0 1 2", "3 0 0 1")),
         "no proper triangles"),
    Case("fewer vertices than k", _single_triangle, "k = 500", error="ParameterError", overrides={}),
    # handled: the run completes
    Case("degenerate (zero-area) faces", _variant("flat.off", _with_flat_triangle), note="zero area",
         check=_creature_vertices_keep_partners),
    Case("duplicate faces", _variant("repeated.off", _with_repeated_face), note="dropped 5 repeated faces",
         check=_creature_vertices_keep_partners),
    Case("non-manifold edges", _variant("fin.off", _with_fin), note="non-manifold",
         check=_creature_vertices_keep_partners),
    Case("unreferenced vertices", _variant("loose.off", _with_unreferenced), note="belong to no face",
         check=_creature_vertices_keep_partners),
    Case("several connected components", _variant("island.off", _with_island), note="connected components",
         check=_creature_vertices_keep_partners),
    Case("a single triangle (k = 2)", _single_triangle, overrides={"k": 2, "iterations": 2},
         check=_is_a_permutation),
    Case("wildly different scales (target x 1000)", _scaled, note="rescaled", check=_creature_vertices_keep_partners),
    Case("source larger than target", _larger_source, note="nearest matched vertex", check=_larger_source_is_filled),
    Case("two identical meshes", _identical, check=_is_identity),
]

REFUSED = [case for case in CASES if case.refused]
HANDLED = [case for case in CASES if not case.refused]


def case_ids(cases: list[Case]) -> list[str]:
    return [case.name for case in cases]
