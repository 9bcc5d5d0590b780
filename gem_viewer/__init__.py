"""gem_viewer: exact 3D shape correspondence with 2D-GEM (engine, CLI, desktop viewer).

The library in one import:

    import gem_viewer
    correspondence = gem_viewer.match("a.off", "b.off")      # target vertex per source vertex

    from gem_viewer import GemParameters, IterationState, Shape, load_mesh, run_gem   # step by step

The viewer (gem_viewer.app) and the commands (gem_viewer.cli) are not imported here; the
engine's modules load when one of these names is first used.
"""

__version__ = "0.1.0"

import importlib  # noqa: E402

# Imported on first use, so that the commands' entry points (cli/launch.py) start without
# numpy and scipy.
_EXPORTS = {
    "match": "engine.api", "read_correspondence": "engine.correspondence", "write_correspondence": "engine.correspondence",
    "CorrespondenceFileError": "engine.errors", "GemError": "engine.errors", "MeshError": "engine.errors",
    "ParameterError": "engine.errors", "Evaluator": "engine.evaluate", "GroundTruth": "engine.evaluate",
    "load_ground_truth": "engine.evaluate", "summarize": "engine.evaluate", "IterationState": "engine.gem",
    "StageEvent": "engine.gem", "run_gem": "engine.gem", "Mesh": "engine.mesh", "as_mesh": "engine.mesh",
    "load_mesh": "engine.mesh", "mesh_from_arrays": "engine.mesh", "GemParameters": "engine.params",
    "sample_pair": "engine.samples", "Shape": "engine.shape",
}
__all__ = [*sorted(_EXPORTS), "__version__"]


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'gem_viewer' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})

