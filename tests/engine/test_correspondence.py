"""Correspondence files round-trip in every format and are written atomically."""

import numpy as np
import pytest

from gem_viewer.engine.correspondence import read_correspondence, write_correspondence
from gem_viewer.engine.errors import CorrespondenceFileError

MAPPING = np.array([4, 0, -1, 2, 3], dtype=np.int64)


@pytest.mark.parametrize("suffix", [".txt", ".csv", ".npy", ".mat"])
@pytest.mark.parametrize("one_based", [False, True])
def test_round_trip(tmp_path, suffix, one_based):
    path = tmp_path / f"map{suffix}"
    write_correspondence(path, MAPPING, one_based=one_based, header={"source": "a.off"})
    index_base = int(one_based) if suffix == ".csv" else None  # a .txt header says it, .npy/.mat have their own
    assert np.array_equal(read_correspondence(path, n_source=5, index_base=index_base), MAPPING)


def test_text_layout(tmp_path):
    txt, csv = tmp_path / "map.txt", tmp_path / "map.csv"
    write_correspondence(txt, MAPPING, header={"source": "a.off", "target": "b.off"})
    write_correspondence(csv, MAPPING, one_based=True)
    lines = txt.read_text().splitlines()
    assert lines[:4] == ["# gem_viewer correspondence: source target", "# source: a.off", "# target: b.off",
                         "# indexing: 0-based"]
    assert lines[4:] == ["0 4", "1 0", "3 2", "4 3"]
    assert csv.read_text().splitlines() == ["# indexing: 1-based", "source,target", "1,5", "2,1", "4,3", "5,4"]


def test_failed_write_keeps_the_previous_file(tmp_path, monkeypatch):
    path = tmp_path / "map.txt"
    write_correspondence(path, MAPPING)
    before = path.read_bytes()

    def broken(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savetxt", broken)
    with pytest.raises(CorrespondenceFileError, match="No space left"):
        write_correspondence(path, np.zeros(5, dtype=np.int64))
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["map.txt"]


@pytest.mark.parametrize("content, message", [
    ("0 1\n0 2\n", "appears more than once"),
    ("0 1\nfoo bar\n", "line 2 is not integer indices"),
    ("0 1\n2\n", "line 2 is not 2 indices as line 1 of the data"),
    ("0 1.5\n", "line 1 holds 1.5, not an integer index"),
    ("", "holds no correspondence pairs"),
    ("0 1 2\n", "line 1"),
    ("# indexing: 1-based\n0 1\n", "below the first"),
])
def test_bad_text_files(tmp_path, content, message):
    path = tmp_path / "bad.txt"
    path.write_text(content)
    with pytest.raises(CorrespondenceFileError, match=message):
        read_correspondence(path)


def test_sizes_are_checked(tmp_path):
    path = tmp_path / "map.txt"
    write_correspondence(path, MAPPING)
    with pytest.raises(CorrespondenceFileError, match="source mesh has only"):
        read_correspondence(path, n_source=3)
    with pytest.raises(CorrespondenceFileError, match="target mesh has only"):
        read_correspondence(path, n_source=5, n_target=4)
    assert len(read_correspondence(path, n_source=8)) == 8


def test_unsupported_and_missing(tmp_path):
    with pytest.raises(CorrespondenceFileError, match="unsupported"):
        write_correspondence(tmp_path / "map.json", MAPPING)
    with pytest.raises(CorrespondenceFileError, match="does not exist"):
        write_correspondence(tmp_path / "nowhere" / "map.txt", MAPPING)
    with pytest.raises(CorrespondenceFileError, match="file not found"):
        read_correspondence(tmp_path / "absent.npy")
    (tmp_path / "junk.npy").write_bytes(b"\x93NUMPY junk")
    with pytest.raises(CorrespondenceFileError, match="not a valid .npy"):
        read_correspondence(tmp_path / "junk.npy")
