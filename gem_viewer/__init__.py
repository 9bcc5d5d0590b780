"""gem_viewer: exact 3D shape correspondence with 2D-GEM (engine, CLI, desktop viewer).

The library in one import:

    import gem_viewer
    correspondence = gem_viewer.match("a.off", "b.off")      # target vertex per source vertex

    from gem_viewer import GemParameters, IterationState, Shape, load_mesh, run_gem   # step by step

The viewer (gem_viewer.app) and the commands (gem_viewer.cli) are not imported here.
"""

from .engine.api import match
from .engine.correspondence import read_correspondence, write_correspondence
from .engine.errors import (CorrespondenceFileError, GemError, MeshError, ParameterError)
from .engine.evaluate import Evaluator, GroundTruth, load_ground_truth, summarize
from .engine.gem import IterationState, Note, OperatorsReady, Stage, final_state, run_gem
from .engine.mesh import Mesh, as_mesh, load_mesh, mesh_from_arrays
from .engine.params import GemParameters
from .samples import sample_pair
from .engine.shape import Shape
from .version import __version__

__all__ = ["CorrespondenceFileError", "Evaluator", "GemError", "GemParameters", "GroundTruth", "IterationState",
           "Mesh", "MeshError", "Note", "OperatorsReady", "ParameterError", "Shape", "Stage", "as_mesh", "load_ground_truth", "load_mesh",
           "final_state", "match", "mesh_from_arrays", "read_correspondence", "run_gem", "sample_pair", "summarize", "write_correspondence", "__version__"]
