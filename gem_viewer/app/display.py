"""What each display draws for a Session, without Qt: the surfaces' colours, the legend and its
scale, the iteration line and the picked vertex's description. The window passes the
results to the views and labels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..engine.evaluate import describe_mean_error
from . import colors
from .session import Session

PICKED = np.array([230, 20, 20], dtype=np.uint8)   # the clicked source vertex and its match
TRUE = np.array([0, 190, 255], dtype=np.uint8)     # where the ground truth says it should go
# Level of detail: landmark points drawn per view and kind (kept, gained, lost). Late in a run
# most vertices are landmarks, and in software OpenGL each point drawn costs about half a
# microsecond per frame (40 ms for the two views of a 50k-vertex pair); a few thousand show as much.
MAX_POINTS = 3000
MAX_MATCH_LINES = 500  # more lines than this hide the shapes
SPREAD = 2654435761  # Knuth's multiplicative hash: consecutive indices land far apart in its order


@dataclass(frozen=True)
class Display:
    key: str     # the name on the command line (--display)
    label: str   # the name in the window
    tip: str
    needs_truth: bool = False
    needs_comparison: bool = False


DISPLAYS = {display.key: display for display in (
    Display("colour", "Transferred colour", "each source vertex takes its match's colour on the target"),
    Display("error", "Geodesic error", "distance to the true match / sqrt(target area); needs ground truth",
            needs_truth=True),
    Display("landmarks", "Landmarks", "the LMD landmarks of the shown iteration"),
    Display("distortion", "Distortion (LMD)", "how much the map changes geodesic distances around each source "
            "vertex (the honest LMD, 0 for an isometry); needs no ground truth"),
    Display("texture", "Checkerboard texture", "a checkerboard on the target carried through the map to the source: "
            "slides, flips and stretches show as bent or broken checks"),
    Display("stripes", "Stripe texture", "stripes across the target's longest side, carried to the source"),
    Display("disagreement", "Disagreement", "red where the shown map and the compared map send a source vertex "
            "to different targets", needs_comparison=True),
)}
SWATCH = "<span style='color:rgb({},{},{}); font-size:16px'>●</span> {}".format


def surface_colors(session: Session, key: str) -> tuple[np.ndarray, np.ndarray]:
    """(source, target) colours of the shown map in display `key`."""
    pair, state, previous = session.pair, session.state(), session.state(-1)
    if key in ("texture", "stripes"):
        target = colors.texture_colors(pair.target.vertices, stripes=key == "stripes")
    else:
        target = pair.target_colors
    if state is None:
        return np.broadcast_to(colors.SURFACE, (pair.source.n_vertices, 3)), target
    if key == "error" and pair.truth is not None:
        errors = session.errors.get(session.shown)
        return (colors.error_colors(pair.truth.per_vertex(errors)) if errors is not None
                else colors.exactness_colors(state.correspondence, pair.truth.targets)), target
    if key == "distortion":
        distortion = session.distortion.get(session.shown)
        source = (colors.error_colors(distortion, cap=colors.DISTORTION_CAP) if distortion is not None
                  else np.broadcast_to(colors.UNKNOWN, (pair.source.n_vertices, 3)))
        return source, target
    if key == "landmarks":
        change = landmark_change(session)
        return (colors.landmark_surface_colors(change),
                colors.landmark_image_colors(change, state.correspondence,
                                             previous.correspondence if previous else None, pair.target.n_vertices))
    if key == "disagreement" and session.comparison is not None:
        return colors.disagreement_colors(session.disagreement()), target
    return colors.transferred_colors(target, state.correspondence), target


def landmark_change(session: Session) -> colors.LandmarkChange | None:
    state, previous = session.state(), session.state(-1)
    if state is None:
        return None
    return colors.LandmarkChange.between(previous.landmarks if previous else None, state.landmarks)


@dataclass(frozen=True)
class LandmarkPoints:
    """The landmark points drawn on each side: source vertices and their images on the target."""

    source_kept: np.ndarray
    target_kept: np.ndarray
    source_changed: np.ndarray  # the gained ones, then the lost ones
    target_changed: np.ndarray  # a lost landmark's image is where the previous iteration had it
    changed_colors: np.ndarray


def thinned(vertices: np.ndarray, limit: int) -> np.ndarray:
    """At most `limit` of the vertex indices (all if there are no more), in increasing order: the first
    ones in a fixed hash of the index, so that a landmark drawn in one iteration stays drawn in the
    next while it remains among those, and the ones drawn spread over the mesh."""
    if len(vertices) <= limit:
        return vertices
    order = (vertices.astype(np.int64) * SPREAD) % 2**32
    return np.sort(vertices[np.argpartition(order, limit - 1)[:limit]])


def landmark_points(session: Session) -> LandmarkPoints | None:
    """The shown iteration's landmarks as points, at most MAX_POINTS of each kind (None: no map)."""
    state, previous, change = session.state(), session.state(-1), landmark_change(session)
    if state is None:
        return None
    kept, gained, lost = (thinned(np.flatnonzero(mask), MAX_POINTS)
                          for mask in (change.kept, change.gained, change.lost))
    correspondence = state.correspondence
    lost_images = previous.correspondence[lost] if previous is not None else lost
    changed_colors = np.concatenate([np.broadcast_to(colors.GAINED, (len(gained), 3)),
                                     np.broadcast_to(colors.LOST, (len(lost), 3))])
    return LandmarkPoints(kept, correspondence[kept], np.concatenate([gained, lost]),
                          np.concatenate([correspondence[gained], lost_images]), changed_colors)


@dataclass(frozen=True)
class ColourScale:
    """What a heat display's colours mean: 0 .. `cap` (the table's ends), ticks every `step`."""

    cap: float
    step: float

    def ticks(self) -> list[tuple[float, str]]:
        values = np.round(np.arange(0.0, self.cap + self.step / 2, self.step), 6)
        return [(float(value), f"{value:g}" if value < self.cap else f"≥ {value:g}") for value in values]


def colour_scale(key: str) -> ColourScale | None:
    """The colour bar of a heat display (None for the others)."""
    if key == "error":
        return ColourScale(colors.ERROR_CAP, 0.05)
    if key == "distortion":
        return ColourScale(colors.DISTORTION_CAP, 0.1)
    return None


def match_line_pairs(session: Session, count: int) -> tuple[np.ndarray, np.ndarray]:
    """(source, target) pairs to join by lines, with the target's position colour each: `count`
    mapped source vertices spread over the mesh, and the picked vertex (in red) when lines are on."""
    state = session.state()
    if state is None or count <= 0:
        return np.empty((0, 2), dtype=np.int64), np.empty((0, 3), dtype=np.uint8)
    mapped = np.flatnonzero(state.correspondence >= 0)
    sources = thinned(mapped, count)
    line_colors = session.pair.target_colors[state.correspondence[sources]]
    if session.picked is not None and state.correspondence[session.picked] >= 0:
        sources = np.append(sources, session.picked)
        line_colors = np.vstack([line_colors, PICKED])
    return np.column_stack([sources, state.correspondence[sources]]), line_colors


def _gradient(what: str, unknown: str = "not known yet") -> str:
    return f"{what} (the colour bar); {SWATCH(*colors.UNKNOWN, unknown)}"


def legend(session: Session, key: str, with_points: bool) -> str:
    if key == "error":
        truth = session.pair.truth if session.pair is not None else None
        partial = truth is not None and len(np.unique(truth.pairs[0])) < len(truth.targets)
        text = _gradient("geodesic error of each source vertex, in units of √(target area)",
                         "no ground truth or not known yet" if partial else "not known yet")
    elif key == "distortion":
        state = session.state()
        threshold = f" (this iteration's threshold {state.threshold:g})" if state and state.threshold else ""
        text = _gradient(f"distortion (LMD, a ratio of geodesic distances: 0 for an isometry) of each source "
                         f"vertex{threshold}")
    elif key == "landmarks":
        text = " ".join([SWATCH(*colors.KEPT, "kept landmark"), SWATCH(*colors.GAINED, "gained"),
                         SWATCH(*colors.LOST, "lost"), SWATCH(*colors.SURFACE, "not a landmark")])
    elif key in ("texture", "stripes"):
        text = "the target's texture, carried through the map to the source (unbroken on the source: a good map)"
    elif key == "disagreement":
        comparison = session.comparison
        if comparison is None:
            text = "no second map: File > Compare with map…, or Keep as comparison"
        else:
            disagree = session.disagreement()
            count = int(disagree.sum()) if disagree is not None else 0
            text = (SWATCH(*colors.DISAGREE, f"{count:,} vertices mapped elsewhere by {comparison.label}") + " "
                    + SWATCH(*colors.SURFACE, "same target"))
    else:
        text = "source vertices take the colour of their match on the target (colour = position on the target)"
    if with_points and session.history_params is not None:  # a map from a file has no landmarks
        text += "<br>points: " + " ".join([SWATCH(*colors.KEPT_POINT, "landmark"),
                                           SWATCH(*colors.GAINED, "gained this iteration"),
                                           SWATCH(*colors.LOST, "lost this iteration")])
        counts = landmark_change(session).counts if session.state() is not None else (0, 0, 0)
        if max(counts) > MAX_POINTS:
            text += f" · {sum(min(count, MAX_POINTS) for count in counts):,} of {sum(counts):,} drawn"
    return text


def iteration_text(session: Session) -> str:
    state = session.state()
    if state is None:
        return "no map yet: press Run, or File > Open correspondence"
    exact = session.exact[session.shown]
    accuracy = f" · {100 * exact:.1f}% exact" if not np.isnan(exact) else ""
    if session.history_params is None:
        mapped = int((state.correspondence >= 0).sum())
        return f"<b>Map from {session.map_label}</b> · {mapped:,} source vertices mapped{accuracy}"
    kept, gained, lost = landmark_change(session).counts
    threshold = "LMD off" if session.history_params.thresholds is None else (
        f"threshold {state.threshold:g}" if state.threshold is not None else "initial map")
    step = (f"<b>{state.after_iterations.capitalize()}</b> (after iteration {state.last_iteration})"
            if state.after_iterations else f"<b>Iteration {state.iteration}/{state.n_iterations}</b>")
    return (f"{step} · {threshold} · "
            f"<b>{state.n_landmarks:,} landmarks</b> ({kept:,} kept, +{gained:,} gained, −{lost:,} lost){accuracy}")


def mean_error_text(session: Session) -> str:
    """The shown map's mean geodesic error for the accuracy plot's title ("" without ground truth or map)."""
    if session.pair is None or session.pair.truth is None or session.state() is None:
        return ""
    if session.shown not in session.complete_errors:
        return "mean geodesic error: computing…" if not session.busy else "mean geodesic error: after the run"
    return describe_mean_error(session.mean_error(session.shown))


@dataclass(frozen=True)
class Pick:
    source_markers: list[int]
    target_markers: list[int]
    target_colors: list[np.ndarray]
    text: str


def describe_pick(session: Session) -> Pick | None:
    """The picked source vertex, its match and its true match, with what is known about them."""
    vertex = session.picked
    if vertex is None:
        return None
    state, truth = session.state(), session.pair.truth
    target_markers, target_colors = [], []
    lines = [f"<b>Source vertex {vertex}</b>"]
    if state is not None:
        match = int(state.correspondence[vertex])
        if match >= 0:
            target_markers.append(match)
            target_colors.append(PICKED)
            filled = " (filled from its nearest matched vertex)" if state.filled[vertex] else ""
            landmark = "a landmark" if state.landmarks[vertex] else "not a landmark"
            lmd = ""
            if np.isfinite(state.lmd[vertex]):  # a run's landmark test (a map from a file has none)
                test = "rigid residual" if session.history_params.landmark_test == "rigid" else "LMD"
                lmd = f" ({test} {state.lmd[vertex]:.3g})"
            lines.append(f"<span style='color:#e61414'>●</span> matched to target vertex {match}{filled}; "
                         f"{landmark}{lmd}")
        else:
            lines.append("not mapped by this map")
        distortion = session.distortion.get(session.shown)
        if distortion is not None and np.isfinite(distortion[vertex]):
            lines.append(f"distortion (LMD) {distortion[vertex]:.3g}")
    if truth is not None and truth.targets[vertex] >= 0:
        true_vertex = int(truth.targets[vertex])
        target_markers.append(true_vertex)
        target_colors.append(TRUE)
        lines.append(f"<span style='color:#00bfff'>●</span> true target vertex {true_vertex}")
        if state is not None:
            errors = session.errors.get(session.shown)
            error = None if errors is None else truth.per_vertex(errors)[vertex]
            several = "mean over its ground-truth points " if int(np.sum(truth.pairs[0] == vertex)) > 1 else ""
            if error is None:
                lines.append("geodesic error: computing…")
            elif error == 0:
                lines.append(f"geodesic error {several}0 (exact)")
            elif np.isinf(error):
                lines.append(f"geodesic error {several}> {colors.ERROR_CAP} (beyond the accuracy curve)")
            else:
                lines.append(f"geodesic error {several}{error:.4f} (of sqrt(target area))")
    return Pick([vertex], target_markers, target_colors, "<br>".join(lines))
