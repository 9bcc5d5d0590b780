"""How much a map distorts the shapes, without ground truth: the honest LMD of every source
vertex's pair (eq. 11), as the run's landmark test, its settling check, the viewer's distortion
display and `gem-match --plot` read it."""

from __future__ import annotations

from typing import Callable

import numpy as np

from .geodesics import LocalGeodesics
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


def lmd_scale(shape_m: Shape, shape_n: Shape) -> float:
    """1, as in the paper, for shapes of similar size; when one is more than twice the
    other's size (other units, say), the factor that brings target distances to the
    source's scale, without which no pair could pass the LMD thresholds."""
    ratio = float(np.sqrt(shape_m.mesh.area / shape_n.mesh.area)) if shape_n.mesh.area > 0 else 1.0
    return ratio if not 0.5 <= ratio <= 2.0 else 1.0


def local_mapping_distortion(balls_m: LocalGeodesics, balls_n: LocalGeodesics, areas_m: np.ndarray,
                             mapping: np.ndarray, *, released_code: bool = False,
                             target_scale: float = 1.0) -> np.ndarray:
    """LMD of every pair (i, T(i)), eq. 11 (nan where i has no neighbours); target
    distances are multiplied by `target_scale` first."""
    neighbours = balls_m.indices
    valid = neighbours >= 0
    safe = np.where(valid, neighbours, 0)
    d_m = np.where(valid, balls_m.distances, 0.0)
    weights = np.where(valid, areas_m[safe], 0.0)
    image = np.broadcast_to(mapping[:, None], neighbours.shape)
    # The released code looks the neighbour up on N by its own index (oracle when the
    # ground truth is the identity); the method itself uses the neighbour's image.
    partner = safe if released_code else mapping[safe]
    d_n = balls_n.lookup(image.ravel(), partner.ravel()).reshape(neighbours.shape)
    d_n = np.where(np.isnan(d_n), balls_n.radius[mapping][:, None], d_n) * target_scale
    radius = balls_m.radius
    with np.errstate(invalid="ignore", divide="ignore"):
        distortion = (weights * np.abs(d_m - d_n)).sum(axis=1) / radius / weights.sum(axis=1)
    return np.where(radius > 0, distortion, np.nan)
