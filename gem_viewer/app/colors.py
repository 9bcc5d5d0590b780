"""Per-vertex colours of the displays, as (n, 3) uint8 arrays (numpy only, no Qt)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .jobs import ERROR_CAP  # errors above it share the last colour
UNKNOWN = np.array([150, 150, 150], dtype=np.uint8)   # no ground truth for this vertex
SURFACE = np.array([205, 205, 200], dtype=np.uint8)   # a vertex that is no landmark
KEPT = np.array([40, 90, 200], dtype=np.uint8)        # landmark now and in the previous iteration
GAINED = np.array([30, 200, 60], dtype=np.uint8)      # landmark now, not in the previous iteration
LOST = np.array([235, 40, 160], dtype=np.uint8)       # landmark in the previous iteration, not now
# The points drawn over the coloured surfaces: kept ones dark, so that they read on any colour.
KEPT_POINT = np.array([25, 25, 25], dtype=np.uint8)


def position_colors(vertices: np.ndarray) -> np.ndarray:
    """A smooth colouring of a surface: each coordinate, normalised to the bounding box, as R, G, B.

    Kept inside [0.12, 0.92] so that no vertex is black or white (points drawn in those read).
    """
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    span = np.where(high > low, high - low, 1.0)
    unit = (vertices - low) / span
    return np.round(255 * (0.12 + 0.8 * unit)).astype(np.uint8)


def transferred_colors(target_colors: np.ndarray, correspondence: np.ndarray) -> np.ndarray:
    """Each source vertex takes the colour of its matched target vertex (grey where it has none:
    a map from a file may leave vertices out)."""
    colors = target_colors[np.maximum(correspondence, 0)]
    colors[correspondence < 0] = UNKNOWN
    return colors


TEXTURE_CELLS = 10  # checks (or stripes) along the longest side of the target's bounding box
TEXTURE_DARK = np.array([40, 40, 48], dtype=np.uint8)
TEXTURE_LIGHT = np.array([235, 232, 220], dtype=np.uint8)


def texture_colors(vertices: np.ndarray, stripes: bool = False) -> np.ndarray:
    """A solid checkerboard (or stripes across the longest side) on a surface. Carried through a
    map to the other shape, it shows slides, flips and stretches that smooth colours hide."""
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    cell = max(float((high - low).max()), 1e-12) / TEXTURE_CELLS
    index = np.floor((vertices - low) / cell).astype(np.int64)
    parity = index[:, int(np.argmax(high - low))] if stripes else index.sum(axis=1)
    return np.where((parity % 2 == 0)[:, None], TEXTURE_LIGHT, TEXTURE_DARK).astype(np.uint8)


def _heat_table() -> np.ndarray:
    from matplotlib import colormaps

    return np.round(255 * colormaps["inferno_r"](np.linspace(0.0, 0.92, 256))[:, :3]).astype(np.uint8)


HEAT_TABLE = _heat_table()  # 0: pale yellow (exact) .. 255: dark purple (error >= ERROR_CAP)


DISTORTION_CAP = 0.6  # LMDs above it share the last colour (the isometric thresholds run from 0.528 down)


def error_colors(errors: np.ndarray, cap: float = ERROR_CAP) -> np.ndarray:
    """Heat map of normalised geodesic errors (or of distortions, with their cap); unknown (nan)
    grey, beyond the cap (inf) the last colour."""
    known = ~np.isnan(errors)
    scaled = np.clip(np.where(known, errors, 0.0) / cap, 0.0, 1.0)
    colors = HEAT_TABLE[np.round(scaled * (len(HEAT_TABLE) - 1)).astype(np.int64)]
    colors[~known] = UNKNOWN
    return colors


def exactness_colors(correspondence: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Before the geodesic errors are known: exact matches in the error-0 colour, the others
    in the unknown grey."""
    colors = np.broadcast_to(UNKNOWN, (len(correspondence), 3)).copy()
    colors[(truth >= 0) & (correspondence == truth)] = HEAT_TABLE[0]
    return colors


DISAGREE = np.array([220, 30, 30], dtype=np.uint8)  # the two maps send the vertex to different targets


def disagreement_colors(disagree: np.ndarray) -> np.ndarray:
    return np.where(disagree[:, None], DISAGREE, SURFACE).astype(np.uint8)


@dataclass(frozen=True)
class LandmarkChange:
    """Landmarks of one iteration against the previous one (bool per source vertex)."""

    kept: np.ndarray
    gained: np.ndarray
    lost: np.ndarray

    @classmethod
    def between(cls, previous: np.ndarray | None, current: np.ndarray) -> "LandmarkChange":
        if previous is None:
            previous = np.zeros_like(current)
        return cls(current & previous, current & ~previous, previous & ~current)

    @property
    def counts(self) -> tuple[int, int, int]:
        return int(self.kept.sum()), int(self.gained.sum()), int(self.lost.sum())


def landmark_surface_colors(change: LandmarkChange) -> np.ndarray:
    colors = np.broadcast_to(SURFACE, (len(change.kept), 3)).copy()
    colors[change.kept] = KEPT
    colors[change.gained] = GAINED
    colors[change.lost] = LOST
    return colors


def landmark_image_colors(change: LandmarkChange, correspondence: np.ndarray,
                          previous_correspondence: np.ndarray | None, n_target: int) -> np.ndarray:
    """The target side of the landmark colouring: each landmark's image takes its category's colour
    (a lost landmark's image is where the previous iteration had it)."""
    colors = np.broadcast_to(SURFACE, (n_target, 3)).copy()
    colors[correspondence[change.kept]] = KEPT
    colors[correspondence[change.gained]] = GAINED
    if previous_correspondence is not None:
        colors[previous_correspondence[change.lost]] = LOST
    return colors
