"""Shared fixtures: the bundled sample pair, and the real datasets when they are present."""

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DATASETS = Path(os.environ.get("GEM_VIEWER_DATASETS", REPO.parent / "shared" / "datasets"))


@pytest.fixture(autouse=True, scope="session")
def _private_cache(tmp_path_factory):
    """Tests never read or write the user's eigenpair cache."""
    previous = os.environ.get("GEM_VIEWER_CACHE")
    os.environ["GEM_VIEWER_CACHE"] = str(tmp_path_factory.mktemp("cache"))
    yield
    if previous is None:
        os.environ.pop("GEM_VIEWER_CACHE", None)
    else:
        os.environ["GEM_VIEWER_CACHE"] = previous


@pytest.fixture(scope="session")
def sample_shapes():
    from gem_viewer.engine.mesh import load_mesh
    from gem_viewer.samples import sample_pair
    from gem_viewer.engine.shape import Shape

    pair = sample_pair("creature")
    return Shape(load_mesh(pair.source)), Shape(load_mesh(pair.target))


def dataset(*parts: str) -> Path:
    """A file of ../shared/datasets, or skip the test when the datasets are absent."""
    path = DATASETS.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"dataset file {path} is not available")
    return path
