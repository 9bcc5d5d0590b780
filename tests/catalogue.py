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

import gzip
import os
from dataclasses import dataclass, field, replace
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
# Each handled case runs under every preset, the default first: short runs of each.
PRESETS = {"rigid-landmarks": {"two_hop_rounds": 2, "iterations": 2}, "isometric": QUICK,
           "non-isometric": {"iterations": 10}}  # 2-hop steps alone: a few more to converge


@dataclass(frozen=True)
class Case:
    name: str
    write: Callable[[Path], tuple[Path, Path]]  # folder -> (source, target)
    problem: str | None = None  # refused: part of the one-line message; None: handled
    error: str = "MeshError"  # the library's exception for a refused case
    note: str | None = None  # handled: part of a note the loaded meshes or the run give
    overrides: dict = field(default_factory=dict)  # over the preset's short run (PRESETS)
    check: Callable[[Path, Path, np.ndarray], None] | None = field(default=None, repr=False)
    preset: str = "isometric"
    landmark_note: bool = False  # the note comes from the landmark test: none when a preset has it off

    @property
    def refused(self) -> bool:
        return self.problem is not None

    @property
    def all_overrides(self) -> dict:
        return {**PRESETS[self.preset], **self.overrides}

    def parameters(self) -> GemParameters:
        return GemParameters.preset(self.preset, **self.all_overrides)

    def cli_arguments(self) -> list[str]:
        return ["--preset", self.preset, *cli_options(self.all_overrides)]


def cli_options(overrides: dict) -> list[str]:
    """gem-match's options for these parameter overrides."""
    return [text for name, value in overrides.items()
            for text in (f"--{name.replace('_', '-')}", "off" if value is None else str(value))]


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


def _fifo(folder: Path) -> tuple[Path, Path]:
    path = folder / "pipe.off"
    os.mkfifo(path)  # reading it would wait for a writer for ever
    return path, creature()[1]


def _link_to_zero(folder: Path) -> tuple[Path, Path]:
    path = folder / "zero.off"
    path.symlink_to("/dev/zero")  # reading it would never end
    return path, creature()[1]


def _many_loose_vertices(folder: Path) -> tuple[Path, Path]:
    path = folder / "loose.obj"  # 100,000 vertices, one face (the issue's 10^6 ran 72 s to an out-of-memory)
    path.write_text("v 0 0 0\n" * 99_997 + "v 1 0 0\nv 0 1 0\nv 0 0 1\nf 99998 99999 100000\n")
    return path, creature()[1]


def _latin1_comment(suffix: str) -> Callable[[Path], tuple[Path, Path]]:
    """The creature's source with a Latin-1 byte in a comment (trimesh alone needs charset_normalizer)."""
    def write(folder: Path) -> tuple[Path, Path]:
        mesh = load_mesh(creature()[0])
        if suffix == ".off":
            text = write_off(folder / "plain.off", mesh.vertices, mesh.faces).read_bytes()
            content = text.replace(b"OFF\n", b"OFF\n# mod\xe8le r\xe9vis\xe9\n", 1)
        else:
            lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in mesh.vertices]
            lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
            content = b"# mod\xe8le\n" + "\n".join(lines).encode() + b"\n"
        path = folder / f"latin1{suffix}"
        path.write_bytes(content)
        return path, creature()[1]
    return write


def _flat_grid(side: int) -> Callable[[Path], tuple[Path, Path]]:
    def write(folder: Path) -> tuple[Path, Path]:
        grid = planar_grid(side)
        path = write_off(folder / "flat.off", grid.vertices, grid.faces)
        return path, path
    return write


def _to_itself(name: str, make: Callable[[], "trimesh.Trimesh"]) -> Callable[[Path], tuple[Path, Path]]:
    """A trimesh-made shape matched to itself."""
    def write(folder: Path) -> tuple[Path, Path]:
        shape = make()
        path = write_off(folder / name, np.asarray(shape.vertices), np.asarray(shape.faces))
        return path, path
    return write


def _icosphere() -> "trimesh.Trimesh":
    import trimesh

    return trimesh.creation.icosphere(subdivisions=2)  # 162 vertices, every SHOT descriptor zero


def _tetrahedron() -> "trimesh.Trimesh":
    import trimesh

    return trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
                           process=False)


def _two_materials(folder: Path) -> tuple[Path, Path]:
    """The tetrahedron as an OBJ whose faces are split between two materials (no .mtl file)."""
    shape = _tetrahedron()
    lines = [f"v {x:g} {y:g} {z:g}" for x, y, z in shape.vertices]
    for number, (a, b, c) in enumerate(shape.faces):
        if number in (0, 2):  # two faces each
            lines.append("usemtl red" if number == 0 else "usemtl blue")
        lines.append(f"f {a + 1} {b + 1} {c + 1}")
    path = folder / "coloured.obj"
    path.write_text("mtllib coloured.mtl\n" + "\n".join(lines) + "\n")
    return path, path


def _directory(folder: Path) -> tuple[Path, Path]:
    path = folder / "folder.off"
    path.mkdir()
    return path, creature()[1]


def write_off(path: Path, vertices: np.ndarray, faces: np.ndarray) -> Path:
    lines = ["OFF", f"{len(vertices)} {len(faces)} 0"]
    lines += [" ".join(f"{x:.9g}" for x in vertex) for vertex in vertices]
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


def _on_a_line(vertices, faces):
    # Every vertex but two on the x axis: the faces have (nearly) no area and 3,221 of the
    # 3,298 SHOT descriptors are zero (the greedy once took 95 s on them: issue 23).
    flat = vertices.copy()
    flat[2:, 1:] = 0.0
    return flat, faces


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


def _maps_into_the_target(source: Path, target: Path, correspondence: np.ndarray) -> None:
    assert len(correspondence) == load_mesh(source).n_vertices
    assert 0 <= correspondence.min() and correspondence.max() < load_mesh(target).n_vertices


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
    Case("fewer vertices than k", _single_triangle, "k = 500", error="ParameterError", overrides={"k": 500}),
    Case("a FIFO named .off", _fifo, "is not a regular file (a FIFO)"),
    Case("a link to /dev/zero", _link_to_zero, "is not a regular file (a device)"),
    Case("all vertices coincide", _text_source("point.off", "OFF\n3 1 0\n1 1 1\n1 1 1\n1 1 1\n3 0 1 2\n"),
         "has no surface area"),
    Case("coordinates of 1e308", _text_source("huge.off", TRIANGLE_OFF.replace("\n1 0 0", "\n1e308 0 0")),
         "coordinates beyond 1e+75"),
    # Between 1.2e77 and 1e100 the area once overflowed (nan-fold sizes, exit 1), below 1e-77
    # it was zero and the message blamed coincident vertices (issue 23).
    Case("the creature scaled by 1e90", _variant("huge.off", lambda vertices, faces: (vertices * 1e90, faces)),
         "coordinates beyond 1e+75, where areas overflow"),
    Case("the creature scaled by 1e-80", _variant("tiny.off", lambda vertices, faces: (vertices * 1e-80, faces)),
         "where areas underflow to zero; rescale it"),
    Case("an OFF face declaring 10^6 corners", _text_source("corners.off", TRIANGLE_OFF.replace("3 0 1 2", "1000000 0 1 2")),
         "face 0 declares 1,000,000 corners and lists 3"),
    # Issue 23: both gave a cryptic message from the parser.
    Case("a gzip-compressed OFF", _text_source("packed.off", gzip.compress(TRIANGLE_OFF.encode())),
         "is gzip-compressed: decompress it first"),
    Case("a UTF-16 OBJ", _text_source("wide.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n".encode("utf-16")),
         "is UTF-16 text: save it as UTF-8 or ASCII"),
    Case("PLY content named .off", _text_source("ply.off", PLY_HEADER + "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"),
         "holds PLY data, not OFF"),
    Case("10^5 vertices and one face", _many_loose_vertices, "only 3 of its 100,000 vertices belong to a face"),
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
    Case("a single triangle (k = 2)", _single_triangle, overrides={"k": 2},
         check=_is_a_permutation),
    Case("wildly different scales (target x 1000)", _scaled, note="rescaled", landmark_note=True,
         check=_creature_vertices_keep_partners),
    Case("source larger than target", _larger_source, note="nearest matched vertex", check=_larger_source_is_filled),
    Case("two identical meshes", _identical, check=_is_identity),
    Case("a Latin-1 byte in an OFF comment", _latin1_comment(".off"), check=_creature_vertices_keep_partners),
    Case("a Latin-1 byte in an OBJ comment", _latin1_comment(".obj"), check=_creature_vertices_keep_partners),
    # Every interior vertex has the same SHOT descriptor: nearly every score ties (issue 10's
    # 40 x 40 grid needed 4.6 GB; tests/engine/test_matching.py checks memory and exactness).
    Case("a flat grid matched to itself", _flat_grid(30), overrides={"k": 10}, check=_is_a_permutation),
    # Every SHOT descriptor is zero (too few neighbours in the support), so every 2-hop score
    # is zero too (the default preset once stopped on an empty score matrix: issue 23).
    Case("a 20 x 20 grid matched to itself", _flat_grid(20), overrides={"k": 10}, check=_is_a_permutation),
    Case("a 162-vertex icosphere matched to itself", _to_itself("ico2.off", _icosphere), overrides={"k": 10},
         check=_is_a_permutation),
    # No permutation asked: its fits land between vertices, so the default preset refines it many-to-one.
    Case("the creature squashed onto a line but for two vertices", _variant("line.off", _on_a_line),
         note="have zero area", check=_maps_into_the_target),
    Case("a tetrahedron matched to itself", _to_itself("tetrahedron.off", _tetrahedron), overrides={"k": 2},
         check=_is_a_permutation),
    # trimesh reads each material as a mesh of its own: once refused as "holds 2 separate meshes" (issue 23).
    Case("an OBJ surface split between two materials", _two_materials, overrides={"k": 2}, check=_is_a_permutation),
]

REFUSED = [case for case in CASES if case.refused]
HANDLED = [replace(case, name=f"{case.name} [{preset}]", preset=preset,
                   note=None if case.landmark_note and GemParameters.preset(preset).thresholds is None else case.note)
           for case in CASES if not case.refused for preset in PRESETS]
CASES = REFUSED + HANDLED
DEFAULT_PRESET_HANDLED = [case for case in HANDLED if case.preset == next(iter(PRESETS))]  # the viewer's


def case_ids(cases: list[Case]) -> list[str]:
    return [case.name for case in cases]


# ---------------------------------------------------------------- other input files
@dataclass(frozen=True)
class FileCase:
    """A bad ground-truth, start-map or parameters file for the healthy creature pair: refused
    with one line naming the file (GemError in the library, exit 2, a message box)."""

    name: str
    kind: str  # "gt", "start-map" or "params": the gem-match flag that reads it
    write: Callable[[Path], Path]
    problem: str


def _file(filename: str, content: str | bytes | Callable[[Path], None]) -> Callable[[Path], Path]:
    def write(folder: Path) -> Path:
        path = folder / filename
        if callable(content):
            content(path)
        else:
            path.write_bytes(content if isinstance(content, bytes) else content.encode())
        return path
    return write


def _mat(value) -> Callable[[Path], None]:
    def write(path: Path) -> None:
        from scipy.io import savemat

        savemat(path, {"map": value})
    return write


FILE_CASES = [
    FileCase("a ground-truth index of 10^26", "gt", _file("huge.txt", "0 100000000000000000000000000\n"),
             "line 1 holds an index beyond any mesh"),
    FileCase("a .mat map that is a string", "gt", _file("string.mat", _mat("abc")), "not a string"),
    FileCase("a .mat map that is a cell array", "gt", _file("cell.mat", _mat(np.array([[1], [2]], dtype=object))),
             "not a cell array"),
    FileCase("a .mat map that is a struct", "gt", _file("struct.mat", _mat({"a": 1})), "not a struct"),
    FileCase("a .mat value of 1e300", "gt", _file("big.mat", _mat(np.full((3298, 1), 1e300))),
             "holds target index 1e+300, beyond any mesh"),
    FileCase("a ground truth of 10 pairs for 3,298 vertices", "gt",
             _file("short.txt", "".join(f"{i} {i}\n" for i in range(10))),
             "covers source vertices 0..9, the source mesh has 3298"),
    FileCase("a FIFO as ground truth", "gt", _file("pipe.txt", os.mkfifo), "is not a regular file (a FIFO)"),
    # Issue 23: these ended in exit 1 (nan% and no report; int('+-5') and int('3²') raising).
    FileCase("a ground truth with no known vertex", "gt", _file("none.npy", lambda path: np.save(path, np.full(3298, -1))),
             "gives no source vertex a known target"),
    FileCase("a uint64 .npy value of 2^63 + 1", "gt",
             _file("huge.npy", lambda path: np.save(path, np.array([0, 2**63 + 1], dtype=np.uint64))),
             "holds target index 9.22337e+18, beyond any mesh"),  # issue 23: read as "none"
    FileCase("a map line '0 +-5'", "gt", _file("signs.txt", "0 +-5\n"), "line 1 is not integer indices"),
    FileCase("a map line '3²'", "start-map", _file("square.txt", "0 3\u00b2\n"), "line 1 is not integer indices"),
    FileCase("a start map index of 10^26", "start-map", _file("start.txt", "0 100000000000000000000000000\n"),
             "line 1 holds an index beyond any mesh"),
    FileCase("parameters nested 100,000 deep", "params", _file("deep.json", "[" * 100_000), "nested too deeply"),
    FileCase("a 5,000-digit integer in the parameters", "params", _file("digits.json", '{"k": ' + "9" * 5000 + "}"),
             "a number too long"),
    FileCase("thresholds given as a string", "params", _file("string.json", '{"thresholds": "0.5"}'),
             "must be a list of numbers (or None for LMD off). Got '0.5'"),
    FileCase("a SHOT radius of 1e300", "params", _file("radius.json", '{"shot_radius": 1e300}'),
             "'shot_radius' parameter must be a finite number > 0 and at most 1"),
    FileCase("25 million thresholds", "params", _file("many.json", '{"thresholds": [' + "0.5, " * 10_000 + "0.5]}"),
             "holds 10,001 values; at most 10,000"),
    FileCase("a FIFO as parameters", "params", _file("pipe.json", os.mkfifo), "is not a regular file (a FIFO)"),
]


# ---------------------------------------------------------------- outputs
@dataclass(frozen=True)
class OutputCase:
    """An output the run must refuse before it starts, leaving every file as it was.
    `write(folder, inputs)` prepares the folder and returns the output path; `inputs` are the
    run's input files (source, target, a ground truth and a parameters file in `folder`)."""

    name: str
    write: Callable[[Path, dict], Path]
    problem: str
    flag: str = "-o"  # gem-match's option that names it ("--report": a JSON report)


def run_inputs(folder: Path) -> dict:
    """The creature pair with a ground-truth file and a parameters file beside it, in `folder`."""
    source, target = creature()
    truth = folder / "gt.txt"
    truth.write_text("".join(f"{i} {i}\n" for i in range(load_mesh(source).n_vertices)))
    params = folder / "p.json"
    params.write_text(GemParameters.preset("isometric", **QUICK).to_json())
    return {"source": source, "target": target, "gt": truth, "params": params}


def _symlink_to(target: str) -> Callable[[Path, dict], Path]:
    def write(folder: Path, inputs: dict) -> Path:
        path = folder / "linked.txt"
        path.symlink_to(target)
        return path
    return write


def _read_only(folder: Path, inputs: dict) -> Path:
    path = folder / "kept.txt"
    path.write_text("the user's own file\n")
    path.chmod(0o444)
    return path


def _link_to_input(folder: Path, inputs: dict) -> Path:
    path = folder / "alias.txt"
    path.symlink_to(inputs["gt"])
    return path


def _hard_link_to_input(folder: Path, inputs: dict) -> Path:
    path = folder / "hard.txt"
    os.link(inputs["gt"], path)  # the same file under another name
    return path


def _by_another_path(folder: Path, inputs: dict) -> Path:
    (folder / "sub").mkdir()
    return folder / "sub" / ".." / "gt.txt"  # resolves to the ground truth


OUTPUT_CASES = [
    OutputCase("the map over the ground truth", lambda folder, inputs: inputs["gt"], "is also an input"),
    OutputCase("the map over a link to the ground truth", _link_to_input, "is also an input"),
    OutputCase("the map over the ground truth by another path", _by_another_path, "is also an input"),
    OutputCase("the map over a hard link to the ground truth", _hard_link_to_input, "is also an input"),
    OutputCase("the report over the parameters file", lambda folder, inputs: inputs["params"], "is also an input",
               flag="--report"),
    OutputCase("a read-only output", _read_only, "is read-only"),
    OutputCase("a link to /dev/full", _symlink_to("/dev/full"), "is a device, not a regular file"),
    OutputCase("a folder that does not exist", lambda folder, inputs: folder / "missing" / "map.txt",
               "does not exist"),
    OutputCase("a 300-character name", lambda folder, inputs: folder / ("m" * 296 + ".txt"),
               "cannot be written: File name too long"),  # issue 23: an OSError, exit 1 (the viewer: a traceback)
]
