"""Maps and ground truth written by other tools, as those tools write them: pyFM (np.savetxt /
np.save of a 1-D point-to-point array), Matlab (save of a double column, dlmwrite of 1-based
text), SHREC'19 (.map); each must read back as the same target per source vertex."""

import numpy as np
import pytest
from scipy.io import savemat

from gem_viewer.engine.correspondence import read_correspondence, write_correspondence
from gem_viewer.engine.errors import CorrespondenceFileError
from gem_viewer.engine.evaluate import load_ground_truth
from gem_viewer.samples import sample_pair

N_SOURCE, N_TARGET = 3282, 3298  # the glued creature -> creature_a, whose ground truth is no identity


@pytest.fixture(scope="module")
def truth():
    pair = sample_pair("creature-glued")
    mapping = read_correspondence(pair.ground_truth, n_source=N_SOURCE, n_target=N_TARGET)
    assert (mapping >= 0).all() and not np.array_equal(mapping, np.arange(N_SOURCE))
    return mapping


def _pyfm_savetxt_default(path, p2p):
    np.savetxt(path, p2p)  # '%.18e': integers written as floats


def _pyfm_savetxt_int(path, p2p):
    np.savetxt(path, p2p, fmt="%d")


def _pyfm_save(path, p2p):
    np.save(path, p2p)


def _pyfm_save_float(path, p2p):
    np.save(path, p2p.astype(np.float64))


def _matlab_save_column(path, p2p):  # save('T.mat', 'T') with T a double column, beside the mesh
    savemat(path, {"T": (p2p + 1.0)[:, None], "X": np.random.default_rng(0).random((N_SOURCE, 3)),
                   "name": "kid01"})


def _matlab_save_pairs(path, p2p):  # [source target] 1-based rows
    savemat(path, {"corr": np.column_stack([np.arange(N_SOURCE), p2p]) + 1.0})


def _dlmwrite_column(path, p2p):  # dlmwrite('T.txt', T): 1-based, one per line
    path.write_text("".join(f"{value}\n" for value in p2p + 1))


def _dlmwrite_pairs(path, p2p):  # dlmwrite('corr.csv', [src tgt]): 1-based, comma-separated, no header
    path.write_text("".join(f"{s},{t}\n" for s, t in zip(range(1, N_SOURCE + 1), p2p + 1)))


def _shrec19_map(path, p2p):
    path.write_text("\n".join(str(value) for value in p2p + 1) + "\n")


@pytest.mark.parametrize("name, write, index_base", [
    ("p2p.txt", _pyfm_savetxt_default, None),
    ("p2p.txt", _pyfm_savetxt_int, None),
    ("p2p.npy", _pyfm_save, None),
    ("p2p.npy", _pyfm_save_float, None),
    ("T.mat", _matlab_save_column, None),
    ("corr.mat", _matlab_save_pairs, None),
    ("T.txt", _dlmwrite_column, 1),
    ("corr.csv", _dlmwrite_pairs, 1),
    ("shrec.map", _shrec19_map, None),
])
def test_other_tools_files_read_as_target_per_source(tmp_path, truth, name, write, index_base):
    path = tmp_path / name
    write(path, truth)
    read = read_correspondence(path, n_source=N_SOURCE, n_target=N_TARGET, index_base=index_base)
    assert read.dtype == np.int64 and np.array_equal(read, truth)
    loaded = load_ground_truth(str(path), None, N_SOURCE, N_TARGET, index_base=index_base)
    assert np.array_equal(loaded.targets, truth)


def test_a_one_based_csv_reads_back_with_index_base_1(tmp_path, truth):
    path = tmp_path / "map.csv"
    write_correspondence(path, truth, one_based=True)
    assert np.array_equal(read_correspondence(path, n_source=N_SOURCE, n_target=N_TARGET, index_base=1), truth)


def test_an_off_by_one_file_suggests_the_other_index_base(tmp_path):
    one_based = tmp_path / "T.txt"
    _dlmwrite_column(one_based, np.arange(N_TARGET))  # the identity, 1-based
    with pytest.raises(CorrespondenceFileError, match=r"refers to target vertex 3298, the target mesh has only "
                                                      r"0..3297 \(a 1-based file\? .*--index-base 1\)"):
        read_correspondence(one_based, n_source=N_TARGET, n_target=N_TARGET)
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("0,0\n1,1\n")
    with pytest.raises(CorrespondenceFileError, match=r"below the first .*--index-base 0"):
        read_correspondence(pairs, index_base=1)
    pairs.write_text("1,1\n2,2\n")  # dlmwrite's 1-based pairs read as 0-based
    with pytest.raises(CorrespondenceFileError, match=r"refers to source vertex 2, the source mesh has only 0..1 "
                                                      r"\(a 1-based file\? .*--index-base 1\)"):
        read_correspondence(pairs, n_source=2, n_target=3)
    assert np.array_equal(read_correspondence(one_based, index_base=1), np.arange(N_TARGET))


def test_no_hint_when_the_file_is_simply_too_large(tmp_path):
    path = tmp_path / "big.txt"
    path.write_text("0 9\n")
    with pytest.raises(CorrespondenceFileError) as raised:
        read_correspondence(path, n_source=1, n_target=5)
    assert "index-base" not in str(raised.value)


@pytest.mark.parametrize("content, message", [
    ({"T": np.array([[1.0], [2.5]])}, "holds target index 2.5, not an integer index"),
    ({"T": np.array([[1.0], [np.nan]])}, "holds target index nan, not an integer index"),
    ({"T": np.ones((3, 1)), "S": np.ones((3, 1))}, r"several variables that could be the map \(S, T\): "
                                                   "name one with --map-var NAME"),
    ({"X": np.ones((3, 3))}, "has no numeric vector or two-column matrix .*variables: X"),
])
def test_mat_files_that_cannot_be_read_say_why(tmp_path, content, message):
    path = tmp_path / "m.mat"
    savemat(path, content)
    with pytest.raises(CorrespondenceFileError, match=message):
        read_correspondence(path)


def test_a_named_mat_variable(tmp_path):
    path = tmp_path / "m.mat"
    savemat(path, {"T": np.array([[3.0], [1.0]]), "S": np.array([[1.0], [2.0]])})
    assert read_correspondence(path, variable="T").tolist() == [2, 0]
    assert read_correspondence(path, variable="S", index_base=0).tolist() == [1, 2]
    with pytest.raises(CorrespondenceFileError, match=r"has no variable 'U' \(it has S, T\)"):
        read_correspondence(path, variable="U")


def test_float_text_that_is_not_an_index_is_refused(tmp_path):
    path = tmp_path / "p2p.txt"
    np.savetxt(path, np.array([0.0, 1.5]))
    with pytest.raises(CorrespondenceFileError, match=r"line 2 holds 1.5\d*e\+00, not an integer index"):
        read_correspondence(path)


@pytest.mark.parametrize("values", [np.empty(0, dtype=np.int64), np.empty((0, 2))])
def test_an_empty_array_holds_no_map(tmp_path, values):
    np.save(tmp_path / "empty.npy", values)
    with pytest.raises(CorrespondenceFileError, match="holds no correspondence pairs"):
        read_correspondence(tmp_path / "empty.npy")
