"""gem_viewer: exact 3D shape correspondence with 2D-GEM (engine, CLI, desktop viewer).

The library in one import:

    import gem_viewer
    correspondence = gem_viewer.match("a.off", "b.off")      # target vertex per source vertex

    from gem_viewer import GemParameters, IterationState, Shape, load_mesh, run_gem   # step by step

The viewer (gem_viewer.app) and the commands (gem_viewer.cli) are not imported here.
"""

__version__ = "0.1.0"  # first: the modules below read it

from .engine.api import match  # noqa: E402
from .engine.correspondence import read_correspondence, write_correspondence  # noqa: E402
from .engine.errors import (CorrespondenceFileError, GemError, MeshError, ParameterError)  # noqa: E402
from .engine.evaluate import Evaluator, GroundTruth, load_ground_truth, summarize  # noqa: E402
from .engine.gem import IterationState, StageEvent, run_gem  # noqa: E402
from .engine.mesh import Mesh, as_mesh, load_mesh, mesh_from_arrays  # noqa: E402
from .engine.params import GemParameters  # noqa: E402
from .engine.samples import sample_pair  # noqa: E402
from .engine.shape import Shape  # noqa: E402

__all__ = ["CorrespondenceFileError", "Evaluator", "GemError", "GemParameters", "GroundTruth", "IterationState",
           "Mesh", "MeshError", "ParameterError", "Shape", "StageEvent", "as_mesh", "load_ground_truth", "load_mesh",
           "match", "mesh_from_arrays", "read_correspondence", "run_gem", "sample_pair", "summarize", "write_correspondence", "__version__"]
