"""A LocalCluster of two worker processes shared by the batch tests, and a pairs folder built
from the bundled samples."""

import logging
import shutil

import pytest

from gem_viewer.samples import ASSETS_DIR

SAMPLES = ("creature_a.off", "creature_b.off", "creature_glued.off", "creature_glued_to_a.txt")


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, silence_logs=logging.CRITICAL)
    with Client(cluster) as connected:
        yield connected
    cluster.close()


@pytest.fixture
def folder(tmp_path):
    """The samples in meshes/ and a pairs.csv beside it with relative paths: creature_a is in
    every pair (a template), once as the source."""
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    for name in SAMPLES:
        shutil.copy(ASSETS_DIR / name, meshes / name)
    (tmp_path / "pairs.csv").write_text(
        "source,target,gt\n"
        "meshes/creature_a.off,meshes/creature_b.off,identity\n"
        "meshes/creature_glued.off,meshes/creature_a.off,meshes/creature_glued_to_a.txt\n"
        "meshes/creature_b.off,meshes/creature_a.off,identity\n")
    return tmp_path
