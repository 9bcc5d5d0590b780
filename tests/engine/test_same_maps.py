"""The engine's speed-ups change no map: every state's map against those of the code before them.

Each reference is the first 16 hex digits of the SHA-256 of the maps of all states, in
order (int64, the caller's direction: the initial SHOT map, each iteration's, the final
one; a final map alone is the identity on several of these pairs), with the number of
states, as printed by

    python -m tests.engine.test_same_maps

run on main at 4a6c6cd (before issue 11's speed work), cold (empty eigenpair cache); the
rigid-landmarks preset's on main at a8a8236 (the maps of the benchmark tables).
A change that moves any vertex in any state of these runs fails here.
"""

from __future__ import annotations

import hashlib
import sys

import numpy as np
import pytest

from gem_viewer.engine.gem import IterationState, run_gem
from gem_viewer.engine.mesh import load_mesh
from gem_viewer.engine.params import GemParameters
from gem_viewer.engine.samples import sample_pair
from gem_viewer.engine.shape import Shape

# (name, source, target, preset): a source under "sample:" is a bundled pair, else a dataset file.
SAMPLES = [
    ("creature isometric", "sample:creature", None, "isometric"),
    ("creature-glued non-isometric", "sample:creature-glued", None, "non-isometric"),
    ("creature rigid-landmarks", "sample:creature", None, "rigid-landmarks"),
]
DATASET_PAIRS = [
    ("wolf0->wolf2 isometric", "TOSCA/wolf0.off", "TOSCA/wolf2.off", "isometric"),
    ("tr_reg_000->tr_reg_012 isometric", "FAUST/tr_reg_000.off", "FAUST/tr_reg_012.off", "isometric"),
    ("kid03->kid00 non-isometric", "TOPKIDS/kid03.off", "TOPKIDS/kid00.off", "non-isometric"),
    ("kid07->kid00 non-isometric", "TOPKIDS/kid07.off", "TOPKIDS/kid00.off", "non-isometric"),
    ("mesh004->mesh027 rigid-landmarks", "SCAPE/mesh004.off", "SCAPE/mesh027.off", "rigid-landmarks"),
]
REFERENCE = {  # name: (digest of every state's map, number of states), from main at 4a6c6cd
    'creature isometric': ('ff98fff5b4e64e06', 11),
    'creature-glued non-isometric': ('a0cdd2cc782d9124', 61),
    'wolf0->wolf2 isometric': ('de64654d033d9f7e', 11),
    'tr_reg_000->tr_reg_012 isometric': ('30c406945eac32ef', 11),
    'kid03->kid00 non-isometric': ('22ba64b80caa300a', 61),
    'kid07->kid00 non-isometric': ('3e7275cf359456c9', 61),
    'creature rigid-landmarks': ('545402c3f417cabd', 106),  # from main at a8a8236
    'mesh004->mesh027 rigid-landmarks': ('08e69ab39285a86c', 106),  # from main at a8a8236
}


def map_digest(source_path, target_path, preset: str, cache_dir=None) -> tuple[str, int]:
    """The digest of every state's map and the number of IterationStates of a run from scratch."""
    states = [event for event in run_gem(Shape(load_mesh(source_path), cache_dir=cache_dir),
                                         Shape(load_mesh(target_path), cache_dir=cache_dir),
                                         GemParameters.preset(preset))
              if isinstance(event, IterationState)]
    digest = hashlib.sha256()
    for state in states:
        digest.update(np.ascontiguousarray(state.correspondence, dtype=np.int64).tobytes())
    return digest.hexdigest()[:16], len(states)


def _paths(source: str, target: str | None, root):
    if source.startswith("sample:"):
        pair = sample_pair(source.removeprefix("sample:"))
        return pair.source, pair.target
    return root(*source.split("/")), root(*target.split("/"))


@pytest.mark.parametrize("name, source, target, preset", SAMPLES, ids=[case[0] for case in SAMPLES])
def test_sample_maps_are_unchanged(name, source, target, preset, tmp_path):
    assert map_digest(*_paths(source, target, None), preset, cache_dir=tmp_path) == REFERENCE[name]


@pytest.mark.dataset
@pytest.mark.slow
@pytest.mark.parametrize("name, source, target, preset", DATASET_PAIRS, ids=[case[0] for case in DATASET_PAIRS])
def test_dataset_maps_are_unchanged(name, source, target, preset, tmp_path):
    from ..conftest import dataset

    assert map_digest(*_paths(source, target, dataset), preset, cache_dir=tmp_path) == REFERENCE[name]


if __name__ == "__main__":
    from tests.conftest import DATASETS  # run as a module from the checkout

    for name, source, target, preset in SAMPLES + DATASET_PAIRS:
        paths = _paths(source, target, lambda *parts: DATASETS.joinpath(*parts))
        print(f"    {name!r}: {map_digest(*paths, preset)},", flush=True)
    sys.exit(0)
