"""How much a map distorts the shapes, without ground truth: the honest LMD of every source
vertex's pair, as the viewer's distortion display and `gem-match --plot` show it."""

from __future__ import annotations

from typing import Callable

import numpy as np

from .gem import lmd_scale, local_mapping_distortion  # the run's own LMD and its size correction
from .shape import Shape


def map_distortion(source: Shape, target: Shape, correspondence: np.ndarray, source_ball: int, target_ball: int,
                   cancel: Callable[[], bool] | None = None) -> np.ndarray:
    """The LMD of every (source vertex, its target) pair: how much the map changes the geodesic
    distances to its `source_ball` nearest neighbours, 0 for an isometry; nan where unmapped."""
    balls_source = source.geodesic_balls(source_ball, cancel=cancel)
    balls_target = target.geodesic_balls(target_ball, cancel=cancel)
    mapped = correspondence >= 0
    lmd = local_mapping_distortion(balls_source, balls_target, source.vertex_areas,
                                   np.where(mapped, correspondence, 0), target_scale=lmd_scale(source, target))
    return np.where(mapped, lmd, np.nan)
