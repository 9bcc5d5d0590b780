"""The eigen cache never changes a result: what it reads is verified, and whatever fails
(damaged, wrong, NaN, not a regular file) is recomputed and replaced."""

import os
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gem_viewer.engine import spectrum
from gem_viewer.engine.shape import EIGEN_CACHE_VERSION, Shape
from tests.catalogue import planar_grid

K = 12


@pytest.fixture(scope="module")
def fresh():
    """The eigenpairs of a small mesh, computed without any cache."""
    return Shape(planar_grid(18), cache_dir=None).eigenpairs(K)


def _cached_shape(folder):
    return Shape(planar_grid(18), cache_dir=folder)


def _no_solver(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("the eigensolver ran although the cache held verified pairs")

    monkeypatch.setattr(spectrum, "smallest_eigenpairs", refuse)


def _rewrite(path, values, vectors, checksum=None):
    """An entry with a valid checksum (unless one is given) around the given arrays."""
    from gem_viewer.engine.shape import _eigen_checksum

    with open(path, "wb") as stream:
        np.savez(stream, values=values, vectors=vectors,
                 checksum=checksum if checksum is not None else _eigen_checksum(values, vectors))


def test_a_stored_entry_is_read_back_without_solving(tmp_path, fresh, monkeypatch):
    _cached_shape(tmp_path).eigenpairs(K)
    path = _cached_shape(tmp_path)._cache_file(K)
    assert path.is_file() and f"-v{EIGEN_CACHE_VERSION}." in path.name
    _no_solver(monkeypatch)
    values, vectors = _cached_shape(tmp_path).eigenpairs(K)
    assert np.array_equal(values, fresh[0]) and np.array_equal(vectors, fresh[1])


@pytest.mark.parametrize("damage", ["another mesh's pairs", "columns swapped", "NaN", "bad checksum", "zeros"])
def test_a_wrong_entry_is_recomputed_and_replaced(tmp_path, fresh, damage):
    shape = _cached_shape(tmp_path)
    path = shape._cache_file(K)
    path.parent.mkdir(parents=True)
    values, vectors = fresh[0].copy(), fresh[1].copy()
    if damage == "another mesh's pairs":  # as many vertices (324), another shape
        values, vectors = Shape(planar_grid(12, 27), cache_dir=None).eigenpairs(K)
    elif damage == "columns swapped":
        vectors[:, [0, K - 1]] = vectors[:, [K - 1, 0]]
    elif damage == "NaN":
        vectors[5, 3] = np.nan
    elif damage == "zeros":
        vectors[:] = 0.0
    _rewrite(path, values, vectors, checksum="0" * 64 if damage == "bad checksum" else None)
    got = shape.eigenpairs(K)
    assert np.array_equal(got[0], fresh[0]) and np.array_equal(got[1], fresh[1])
    with np.load(path) as data:  # replaced by the verified pairs
        assert np.array_equal(data["vectors"], fresh[1])


def test_a_fifo_in_place_of_the_entry_neither_hangs_nor_stays(tmp_path, fresh):
    shape = _cached_shape(tmp_path)
    path = shape._cache_file(K)
    path.parent.mkdir(parents=True)
    os.mkfifo(path)
    got = shape.eigenpairs(K)  # opening the FIFO would block here for ever
    assert np.array_equal(got[1], fresh[1])
    assert path.is_file()


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_fuzzed_entries_never_change_the_eigenpairs(tmp_path_factory, fresh, data):
    folder = tmp_path_factory.mktemp("cache")
    _cached_shape(folder).eigenpairs(K)
    path = _cached_shape(folder)._cache_file(K)
    content = bytearray(path.read_bytes())
    for _ in range(data.draw(st.integers(1, 8))):
        kind = data.draw(st.sampled_from(["flip", "truncate", "insert"]))
        position = data.draw(st.integers(0, len(content) - 1))
        if kind == "flip":
            content[position] ^= data.draw(st.integers(1, 255))
        elif kind == "truncate":
            del content[position:]
        else:
            content[position:position] = data.draw(st.binary(min_size=1, max_size=16))
        if not content:
            break
    path.write_bytes(bytes(content))
    got = _cached_shape(folder).eigenpairs(K)
    assert np.array_equal(got[0], fresh[0]) and np.array_equal(got[1], fresh[1])


def test_the_residual_check_accepts_the_solvers_pairs_and_refuses_a_perturbed_one(fresh):
    laplacian = spectrum.normalized_laplacian(Shape(planar_grid(18), cache_dir=None).adjacency)
    assert spectrum.eigenpairs_look_right(laplacian, *fresh)
    values = fresh[0].copy()
    values[-1] += 1e-4
    assert not spectrum.eigenpairs_look_right(laplacian, values, fresh[1])


def test_an_entry_of_an_older_layout_is_not_read(tmp_path, fresh):
    shape = _cached_shape(tmp_path)
    path = shape._cache_file(K)
    path.parent.mkdir(parents=True)
    with zipfile.ZipFile(path, "w"):
        pass  # an empty archive: no arrays at all
    assert np.array_equal(shape.eigenpairs(K)[1], fresh[1])


def test_temporary_files_of_killed_writes_are_removed_once_stale(tmp_path, fresh):
    shape = _cached_shape(tmp_path)
    folder = shape._cache_file(K).parent
    folder.mkdir(parents=True)
    stale, recent = folder / ".old-k12-v3.npz.abc.part", folder / ".new-k12-v3.npz.def.part"
    for path in (stale, recent):
        path.write_bytes(b"half an entry")
    os.utime(stale, (0, 0))
    shape.eigenpairs(K)
    assert not stale.exists() and recent.exists()  # a recent one may be another process's write


def test_a_link_planted_at_the_entry_is_replaced_not_written_through(tmp_path, fresh):
    shape = _cached_shape(tmp_path / "cache")
    path = shape._cache_file(K)
    path.parent.mkdir(parents=True)
    victim = tmp_path / "victim.txt"
    victim.write_text("another user's file\n")
    path.symlink_to(victim)  # before: the run replaced victim.txt with the entry
    assert np.array_equal(shape.eigenpairs(K)[1], fresh[1])
    assert victim.read_text() == "another user's file\n"
    assert path.is_file() and not path.is_symlink()


def test_a_cache_folder_others_can_write_to_is_not_used_and_said(tmp_path):
    from gem_viewer.engine.gem import Note, run_gem
    from gem_viewer.engine.params import GemParameters

    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    shape = _cached_shape(shared)
    assert "is writable by other users, so it is not used" in shape.cache_problem
    events = run_gem(shape, _cached_shape(shared), GemParameters.preset("isometric", k=K, iterations=1))
    notes = [event.text for event in events if isinstance(event, Note)]
    assert notes == [shape.cache_problem] and list(shared.iterdir()) == []
