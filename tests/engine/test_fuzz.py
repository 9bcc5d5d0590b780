"""Fuzzing the readers: random bytes and mutated valid files give a valid result or the documented error."""

import json
import os

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gem_viewer.engine.correspondence import read_correspondence, write_correspondence
from gem_viewer.engine.errors import CorrespondenceFileError, MeshError, ParameterError
from gem_viewer.engine.mesh import Mesh, load_mesh
from gem_viewer.engine.params import GemParameters

EXAMPLES = int(os.environ.get("GEM_VIEWER_FUZZ_EXAMPLES", "150"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _valid_mesh_files():
    sphere = trimesh.creation.icosphere(subdivisions=1)
    files = {name: sphere.export(file_type=name) for name in ("off", "obj", "stl")}
    files["ply"] = trimesh.exchange.ply.export_ply(sphere, encoding="ascii")
    files["ply-binary"] = trimesh.exchange.ply.export_ply(sphere, encoding="binary")
    files["stl-ascii"] = trimesh.exchange.stl.export_stl_ascii(sphere)
    return {name: data.encode() if isinstance(data, str) else data for name, data in files.items()}


VALID_MESHES = _valid_mesh_files()
TOKENS = [b"-1", b"nan", b"inf", b"999999999", b" ", b"\n", b"1e308", b"3", b"#", b"\x00", b"-0.5"]


@st.composite
def mutated(draw, originals):
    name = draw(st.sampled_from(sorted(originals)))
    data = bytearray(originals[name])
    for _ in range(draw(st.integers(1, 6))):
        action = draw(st.sampled_from(["flip", "truncate", "insert", "delete"]))
        position = draw(st.integers(0, len(data)))
        if action == "flip" and data:
            data[min(position, len(data) - 1)] = draw(st.integers(0, 255))
        elif action == "truncate":
            del data[position:]
        elif action == "insert":
            data[position:position] = draw(st.sampled_from(TOKENS))
        else:
            del data[position:position + draw(st.integers(1, 30))]
    return name.split("-")[0], bytes(data)


def _load(tmp_path, extension, data):
    path = tmp_path / f"fuzz.{extension}"
    path.write_bytes(data)
    try:
        mesh = load_mesh(path)
    except MeshError as error:
        assert str(path) in str(error) and "\n" not in str(error)
        return None
    assert isinstance(mesh, Mesh)
    assert np.isfinite(mesh.vertices).all() and mesh.n_faces > 0
    assert mesh.faces.min() >= 0 and mesh.faces.max() < mesh.n_vertices
    return mesh


@FUZZ
@given(case=mutated(VALID_MESHES))
def test_mutated_mesh_files(tmp_path, case):
    _load(tmp_path, *case)


@FUZZ
@given(extension=st.sampled_from(["off", "ply", "obj", "stl"]), data=st.binary(max_size=400))
def test_random_bytes_as_meshes(tmp_path, extension, data):
    _load(tmp_path, extension, data)


def _valid_map_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("maps")
    files = {}
    for suffix in (".txt", ".csv", ".npy", ".mat"):
        path = folder / f"map{suffix}"
        write_correspondence(path, np.array([3, 1, -1, 0, 2]), header={"source": "a.off"})
        files[suffix[1:]] = path.read_bytes()
    return files


@pytest.fixture(scope="module")
def valid_maps(tmp_path_factory):
    return _valid_map_files(tmp_path_factory)


@FUZZ
@given(data=st.data())
def test_mutated_and_random_correspondence_files(tmp_path, valid_maps, data):
    if data.draw(st.booleans()):
        extension, content = data.draw(mutated(valid_maps))
    else:
        extension, content = data.draw(st.sampled_from(sorted(valid_maps))), data.draw(st.binary(max_size=300))
    path = tmp_path / f"fuzz.{extension}"
    path.write_bytes(content)
    try:
        mapping = read_correspondence(path, n_source=10, n_target=10)
    except CorrespondenceFileError as error:
        assert str(path) in str(error) and "\n" not in str(error)
        return
    assert mapping.shape == (10,) and mapping.dtype == np.int64
    assert mapping.min() >= -1 and mapping.max() < 10


JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=8), children, max_size=5),
    max_leaves=20)
FIELD_NAMES = [name for name in GemParameters().to_dict()]


@st.composite
def parameters_json(draw):
    """A valid parameters file with fields replaced, removed or added, or its text mutated."""
    data = GemParameters().to_dict()
    for _ in range(draw(st.integers(0, 4))):
        name = draw(st.sampled_from(FIELD_NAMES + ["unknown"]))
        if draw(st.booleans()) and name in data:
            del data[name]
        else:
            data[name] = draw(JSON_VALUES)
    text = json.dumps(data)
    if draw(st.booleans()):
        position = draw(st.integers(0, len(text)))
        text = text[:position] + draw(st.sampled_from(["[", "]", "{", "1e400", "9" * 5000, '"', ",", ""])) + text[position:]
    return text


@FUZZ
@given(parameters_json())
def test_fuzzed_parameters_json_gives_parameters_or_one_line(text):
    try:
        params = GemParameters.from_json(text)
    except ParameterError as error:
        assert "\n" not in str(error) and len(str(error)) < 300
        return
    assert GemParameters.from_json(params.to_json()) == params  # what is accepted is valid and writable
