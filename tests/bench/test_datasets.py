"""Pair lists and ground truth: on empty stand-in files, and on ../shared/datasets when it is there."""

import json
import os

import numpy as np
import pytest

from gem_viewer.bench import datasets
from gem_viewer.cli.bench import main
from ..conftest import DATASETS, dataset


def touch(folder, *names):
    folder.mkdir(parents=True, exist_ok=True)
    for name in names:
        (folder / name).write_text("")


def test_default_pairs_keep_only_the_shapes_present(tmp_path):
    touch(tmp_path / "TOSCA", "wolf0.off", "wolf1.off", "wolf2.off", "cat0.off", "cat1.off")
    touch(tmp_path / "FAUST", "tr_reg_000.off", "tr_reg_001.ply", "tr_reg_003.ply")
    touch(tmp_path / "SCAPE", "mesh000.off", "mesh001.off", "mesh003.off")
    touch(tmp_path / "TOPKIDS", "kid00.off", "kid01.off", "kid01_ref.txt", "kid02.off", "kid10.off", "kid10_ref.txt")
    labels = lambda name: [(p.source, p.target) for p in datasets.default_pairs(tmp_path, name)]  # noqa: E731
    assert labels("tosca") == [("wolf0", "wolf1"), ("wolf1", "wolf2"), ("wolf2", "wolf0")]
    assert labels("faust") == [("tr_reg_000", "tr_reg_001")]
    assert datasets.default_pairs(tmp_path, "faust")[0].target_path.suffix == ".ply"
    assert labels("scape") == [("mesh000", "mesh001")]
    assert labels("topkids") == [("kid01", "kid00"), ("kid10", "kid00")]  # kid02 has no reference file
    (kid,) = datasets.parse_pairs(tmp_path, "topkids", ["kid01:kid10"])
    assert [path.name for path in kid.references] == ["kid01_ref.txt", "kid10_ref.txt"] and not kid.identity


def test_the_paper_list_has_its_80_pairs():
    assert len(datasets.PAPER_TOSCA_PAIRS) == 80 and len(set(datasets.PAPER_TOSCA_PAIRS)) == 80
    assert datasets.PAPER_TOSCA_PAIRS[0] == ("cat0", "cat6") and datasets.PAPER_TOSCA_PAIRS[-1] == ("wolf2", "wolf0")
    assert len(datasets.SCAPE_PAIRS) == 10 and len(datasets.FAUST_PAIRS) == 7


def test_no_default_pair_present_is_an_error(tmp_path):
    touch(tmp_path / "SCAPE", "mesh040.off")
    with pytest.raises(datasets.DatasetError, match="none of the default SCAPE pairs"):
        datasets.default_pairs(tmp_path, "scape")


@pytest.mark.dataset
def test_the_real_pair_lists():
    root = dataset("TOPKIDS", "kid00.off").parents[1]
    counts = {name: len(datasets.default_pairs(root, name)) for name in datasets.DATASETS}
    assert counts == {"topkids": 12, "scape": 10, "tosca": 13, "faust": 7, "faust_r": 22, "tosca_r": 94,
                      "faust_multires": 5}
    for name in datasets.DATASETS:
        for pair in datasets.default_pairs(root, name):
            assert pair.source_path.is_file() and pair.target_path.is_file()


@pytest.mark.dataset
def test_kid_to_kid_ground_truth_goes_through_the_null_shape():
    from gem_viewer.engine.mesh import load_mesh

    root = dataset("TOPKIDS", "kid07_ref.txt").parents[1]
    (pair,) = datasets.parse_pairs(root, "topkids", ["kid03:kid07"])
    source, target = load_mesh(pair.source_path), load_mesh(pair.target_path)
    truth = pair.ground_truth(source.n_vertices, target.n_vertices)
    assert len(truth.targets) == source.n_vertices and truth.targets.max() < target.n_vertices
    assert truth.n_known > 0.5 * source.n_vertices


@pytest.mark.dataset
@pytest.mark.slow
def test_faust_acceptance_run(tmp_path):
    """The issue's acceptance check: one FAUST pair, every method, within 5 minutes on this machine."""
    dataset("FAUST", "tr_reg_000.off")
    out = tmp_path / "out"
    assert main(["--root", str(DATASETS), "--dataset", "faust", "--limit", "1", "--out", str(out), "--quiet"]) == 0
    section = json.loads((out / "results.json").read_text())["datasets"]["faust"]
    if section["load_average_start"][0] < os.cpu_count():  # the 5 minutes hold on a machine not busy elsewhere
        assert section["wall_seconds"] < 300
    entries = section["pairs"][0]["methods"]
    assert all(entry["status"] == "ok" for entry in entries.values())
    assert entries["gem"]["accuracy_at_0"] > 0.95 and entries["shot"]["accuracy_at_0"] < entries["gem"]["accuracy_at_0"]
    assert np.isfinite(entries["gem"]["mean_error"])


def test_remeshed_and_multiresolution_layouts(tmp_path):
    touch(tmp_path / "FAUST_r", "tr_reg_000.off", "tr_reg_001.off", "tr_reg_002.off")
    touch(tmp_path / "FAUST_r" / "corres", "tr_reg_000.vts", "tr_reg_001.vts", "tr_reg_002.vts")
    (tmp_path / "FAUST_r" / "dev_pairs.csv").write_text("tr_reg_000,tr_reg_001\ntr_reg_002,tr_reg_009\n"
                                                        "tr_reg_001,tr_reg_002\n")
    touch(tmp_path / "TOSCA_r", "cat0.off", "cat1.off")
    (tmp_path / "TOSCA_r" / "dev_pairs.csv").write_text("cat0,cat1\n")  # cat1's .vts is missing
    touch(tmp_path / "TOSCA_r" / "corres", "cat0.vts")
    touch(tmp_path / "FAUST_multires" / "8000", "tr_reg_000.off", "tr_reg_002.off", "tr_reg_004.off")
    touch(tmp_path / "FAUST_multires" / "12000", "tr_reg_001.off", "tr_reg_003.off")
    pairs = datasets.default_pairs(tmp_path, "faust_r")
    assert [(p.source, p.target) for p in pairs] == [("tr_reg_000", "tr_reg_001"), ("tr_reg_001", "tr_reg_002")]
    assert [path.name for path in pairs[0].vts] == ["tr_reg_000.vts", "tr_reg_001.vts"] and not pairs[0].identity
    with pytest.raises(datasets.DatasetError, match=r"cat1\.vts: ground truth not found"):
        datasets.default_pairs(tmp_path, "tosca_r")
    multires = datasets.default_pairs(tmp_path, "faust_multires")
    assert [(p.source_path.parent.name, p.source, p.target_path.parent.name, p.target) for p in multires] == [
        ("8000", "tr_reg_000", "12000", "tr_reg_001"), ("8000", "tr_reg_002", "12000", "tr_reg_003")]
    assert multires[0].shared_vertices == 6890 and not multires[0].identity
    (same,) = datasets.parse_pairs(tmp_path, "faust_multires", ["tr_reg_004:tr_reg_003"])
    assert same.source_path.parent.name == "8000"
    with pytest.raises(datasets.DatasetError, match="12000: no mesh named 'tr_reg_000'"):
        datasets.parse_pairs(tmp_path, "faust_multires", ["tr_reg_002:tr_reg_000"])
    (tmp_path / "FAUST_r" / "dev_pairs.csv").write_text("tr_reg_000;tr_reg_001\n")
    with pytest.raises(datasets.DatasetError, match="line 1 is not SOURCE,TARGET"):
        datasets.default_pairs(tmp_path, "faust_r")


@pytest.mark.dataset
def test_the_real_remeshed_pair_lists_and_their_ground_truth():
    from gem_viewer.engine.mesh import load_mesh

    root = dataset("FAUST_r", "dev_pairs.csv").parents[1]
    counts = {name: len(datasets.default_pairs(root, name)) for name in ("faust_r", "tosca_r", "faust_multires")}
    assert counts == {"faust_r": 22, "tosca_r": 94, "faust_multires": 5}
    (pair,) = datasets.default_pairs(root, "faust_r")[:1]
    source, target = load_mesh(pair.source_path), load_mesh(pair.target_path)
    truth = pair.ground_truth(source.n_vertices, target.n_vertices)
    assert truth.n_known == 5000 and truth.pairs[1].max() < target.n_vertices
    multires = datasets.default_pairs(root, "faust_multires")[0]
    source, target = load_mesh(multires.source_path), load_mesh(multires.target_path)
    assert (source.n_vertices, target.n_vertices) == (8000, 12000)
    truth = multires.ground_truth(source.n_vertices, target.n_vertices)
    assert truth.n_known == 6890 and (truth.targets[:6890] == np.arange(6890)).all()


@pytest.mark.dataset
@pytest.mark.parametrize("name", ["faust_r", "faust_multires"])
def test_a_shuffled_target_keeps_the_remeshed_ground_truth_on_the_same_points(name):
    """--shuffle-target: the ground truth follows the target's vertices to their new numbers."""
    from gem_viewer.bench.runner import Plan, plan_pair
    from gem_viewer.engine.mesh import load_mesh
    from gem_viewer.engine.params import GemParameters

    root = dataset("FAUST_r", "dev_pairs.csv").parents[1]
    pairs = tuple(datasets.default_pairs(root, name)[:1])
    plain = plan_pair(Plan(name, pairs, ("shot",), GemParameters()), 0)
    shuffled = plan_pair(Plan(name, pairs, ("shot",), GemParameters(), shuffle_seed=7), 0)
    original = load_mesh(pairs[0].target_path)
    assert not np.array_equal(shuffled.truth.pairs[1], plain.truth.pairs[1])
    np.testing.assert_array_equal(shuffled.truth.pairs[0], plain.truth.pairs[0])
    np.testing.assert_array_equal(shuffled.target_mesh.vertices[shuffled.truth.pairs[1]],
                                  original.vertices[plain.truth.pairs[1]])
    assert "target shuffled (seed 7)" in shuffled.record["ground_truth"] and not shuffled.identity
