"""The table of 2D-GEM's parameters (scikit-learn's `_parameter_constraints`, with more columns): per
GemParameters field its constraint, unit, value in each preset, one line of help, command-line flag
and widget. GemParameters' validation and JSON, the commands' flags and the app's panel are read
from it, so a field cannot exist in one of them and not in another."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from .errors import ParameterError

DEFAULT_PRESET = "rigid-landmarks"  # this project's method (docs/rigid-landmarks.md)
PRESETS = (DEFAULT_PRESET, "isometric", "non-isometric")  # then the paper's (section 5.5)
ISOMETRIC_THRESHOLDS = (0.528, 0.456, 0.384, 0.312, 0.240, 0.168)
RIGID_THRESHOLDS = (0.3,)  # fit residual in mean edge lengths; on SCAPE tuning pairs 93-97% of the pairs under it are right
# Bounds on what can be meant (the paper: k = 500, 10-60 iterations, balls of 30/120 vertices,
# e = 10, a SHOT radius of 0.05 sqrt(area)); beyond them a run only wastes hours or memory.
MAX_K = 100_000  # k x n eigenvector entries: 40 GB at 50k vertices
MAX_ITERATIONS = 10_000
MAX_BALL = 5000
MAX_SHOT_BINS = 100
MAX_E = 1000.0  # 2^e stays finite in float64
MAX_SHOT_RADIUS = 1.0  # a fraction of sqrt(area): 1 already reaches across most shapes


class Constraint:
    """What values a parameter may take: `describe()` for people, `check` raising ParameterError."""

    def accepts(self, value: Any) -> bool:
        raise NotImplementedError

    def describe(self) -> str:
        raise NotImplementedError

    def check(self, name: str, value: Any) -> None:
        if not self.accepts(value):
            raise ParameterError(f"The '{name}' parameter must be {self.describe()}. Got {short_repr(value)}.")

    def plain(self, value: Any) -> Any:
        """A numpy scalar as a Python one (numpy scalars fail JSON); anything else as it is, for `check`."""
        return value.item() if isinstance(value, np.generic) else value

    def jsonable(self, value: Any) -> Any:
        return value


@dataclass(frozen=True)
class Interval(Constraint):
    """An int or float from `low` to `high`; `low` itself excluded when `open_low`."""

    kind: type
    low: float
    high: float
    open_low: bool = False

    def accepts(self, value: Any) -> bool:
        if isinstance(value, bool) or not isinstance(value, int if self.kind is int else (int, float)):
            return False
        if isinstance(value, float) and not math.isfinite(value):
            return False
        return (value > self.low if self.open_low else value >= self.low) and value <= self.high

    def describe(self) -> str:
        if self.kind is int:
            return f"an int in [{self.low}, {self.high:,}]"
        if (self.low, self.high, self.open_low) == (0, 1, False):
            return "a fraction from 0 (off) to 1"
        return "a finite number > 0" + ("" if self.high == math.inf else f" and at most {self.high:g}")


@dataclass(frozen=True)
class Options(Constraint):
    values: tuple[str, ...]

    def accepts(self, value: Any) -> bool:
        return isinstance(value, str) and value in self.values

    def describe(self) -> str:
        return f"one of {', '.join(self.values)}"


class Boolean(Constraint):
    def accepts(self, value: Any) -> bool:
        return isinstance(value, bool)

    def describe(self) -> str:
        return "true or false"


class Thresholds(Constraint):
    """One positive number per iteration (the last repeating), or None: the landmark test off."""

    each = Interval(float, 0, math.inf, open_low=True)

    def describe(self) -> str:
        return f"up to {MAX_ITERATIONS:,} numbers > 0, or off"

    def check(self, name: str, value: Any) -> None:
        if value is None:
            return
        if not isinstance(value, tuple):
            raise ParameterError(f"The '{name}' parameter must be a list of numbers (or None for LMD off). "
                                 f"Got {short_repr(value)}.")
        if len(value) == 0:
            raise ParameterError(f"The '{name}' parameter needs at least one value (or None for LMD off).")
        if len(value) > MAX_ITERATIONS:
            raise ParameterError(f"The '{name}' parameter holds {len(value):,} values; at most "
                                 f"{MAX_ITERATIONS:,} can be used (one per iteration).")
        for number in value:
            self.each.check(name, number)

    def plain(self, value: Any) -> Any:
        if isinstance(value, (list, np.ndarray)):
            return tuple(Constraint.plain(self, number) for number in value)
        return value

    def jsonable(self, value: Any) -> Any:
        return list(value) if value is not None else None


WIDGETS = ("slider", "spin", "fraction", "choice", "check", "thresholds")


@dataclass(frozen=True)
class Parameter:
    """One row of the table. `presets`: its value in each of PRESETS; `usual`: its usual range (a
    slider's, a float's step); `label`, `group`: its name in the panel, and the row it shares."""

    name: str
    constraint: Constraint
    presets: tuple[Any, Any, Any]
    help: str
    unit: str = ""
    widget: str = "spin"
    usual: tuple[float, float] | None = None
    label: str = ""
    group: str = ""

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    @property
    def default(self) -> Any:
        return self.presets[0]

    def value_in(self, preset: str) -> Any:
        return self.presets[PRESETS.index(preset)]

    def describe(self) -> str:
        """Help, unit, valid values and the presets' values, in one paragraph (the panel's tooltips)."""
        unit = f" ({self.unit})" if self.unit else ""
        if len(set(self.presets)) == 1:
            values = f"every preset {format_value(self.default)}"
        else:
            values = "; ".join(f"{preset} {format_value(value)}" for preset, value in zip(PRESETS, self.presets))
        return f"{self.help[0].upper()}{self.help[1:]}{unit}. Valid: {self.constraint.describe()}. Presets: {values}."


def format_value(value: Any) -> str:
    if value is None or value is False:
        return "off"
    if value is True:
        return "on"
    if isinstance(value, tuple):
        return ", ".join(format_value(number) for number in value)
    return f"{value:g}" if isinstance(value, float) else str(value)


def _same(value: Any) -> tuple[Any, Any, Any]:
    return (value,) * len(PRESETS)


def _count(name: str, low: int, high: int, default: int, help: str, unit: str = "", **panel: str) -> Parameter:
    return Parameter(name, Interval(int, low, high), _same(default), help, unit, **panel)


# One row per GemParameters field, in its order; the panel shows them in this order too.
PARAMETERS = (
    Parameter("k", Interval(int, 1, MAX_K), (500, 500, 10), "Laplacian eigenvectors per shape, for the spectral "
              "update", unit="eigenvectors", widget="slider", usual=(1, 1000), label="k"),
    Parameter("e", Interval(float, 0, MAX_E, open_low=True), _same(10.0),
              "exponent of the 2D filter 1 / ((l^e - m^e)^2 + 1)", widget="slider", usual=(0.1, 40), label="e"),
    Parameter("iterations", Interval(int, 0, MAX_ITERATIONS), (45, 10, 60), "rounds of (2-hop step, landmark test, "
              "spectral update and/or rigid re-placement)", widget="slider", usual=(0, 100), label="Iterations"),
    # The reference's non-isometric threshold of 100 makes every pair a landmark (an LMD stays near 1):
    # that is the test off, which needs neither geodesics nor eigenvectors.
    Parameter("thresholds", Thresholds(), (RIGID_THRESHOLDS, ISOMETRIC_THRESHOLDS, None), "the landmark test's "
              "threshold per iteration, the last repeating; off: every pair is a landmark",
              unit="LMD units, or edge lengths for the rigid test", widget="thresholds", label="Thresholds"),
    _count("source_ball", 2, MAX_BALL, 30, "geodesic neighbours per vertex for the LMD on the shape mapped from "
           "(the one with fewer vertices)", "vertices", label="source", group="Balls"),
    _count("target_ball", 2, MAX_BALL, 120, "geodesic neighbours per vertex for the LMD on the shape mapped to",
           "vertices", label="target", group="Balls"),
    Parameter("protocol", Options(("honest", "released-code")), _same("honest"), "honest: the LMD compares "
              "d_M(i, j) with d_N(T(i), T(j)); released-code: with d_N(T(i), j), as the authors' code, which "
              "needs identity ground truth (for comparison with the paper only)", widget="choice", label="Protocol"),
    Parameter("shot_radius", Interval(float, 0, MAX_SHOT_RADIUS, open_low=True), _same(0.05), "SHOT support radius",
              unit="fraction of sqrt(area)", usual=(0.01, 0.2), label="radius", group="SHOT"),
    _count("shot_bins", 1, MAX_SHOT_BINS, 10, "SHOT cosine bins", label="bins", group="SHOT"),
    _count("shot_min_neighbors", 1, MAX_BALL, 3, "fewest vertices in a SHOT support", "vertices", label="support",
           group="SHOT"),
    Parameter("two_hop_rounds", Interval(int, 0, MAX_ITERATIONS), (60, 0, 0), "rounds of the 2-hop step alone "
              "between the SHOT map and iteration 1", label="Warm-up"),
    Parameter("landmark_test", Options(("lmd", "rigid")), ("rigid", "lmd", "lmd"), "lmd: the paper's local "
              "mapping distortion; rigid: the residual of a rigid fit of each vertex's neighbours onto their "
              "images", widget="choice", label="Landmark test"),
    _count("rigid_neighbours", 4, MAX_BALL, 8, "neighbours per rigid fit (the test and the re-placement), below "
           "rigid_ball", "vertices", label="neighbours", group="Rigid fits"),
    Parameter("rigid_passes", Interval(int, 0, MAX_ITERATIONS), (30, 0, 0), "re-placement passes per iteration: "
              "each non-landmark goes where the rigid fit of its landmark neighbours carries it", label="passes",
              group="Rigid fits"),
    _count("rigid_ball", 5, MAX_BALL, 120, "geodesic neighbours of each source vertex among which the rigid fits "
           "find their anchors", "vertices", label="ball", group="Rigid fits"),
    Parameter("spectral", Boolean(), (False, True, True), "the paper's spectral update (eqs. 9, 10) re-matches the "
              "non-landmarks; off: the rigid re-placement alone does (no eigenvectors needed)", widget="check",
              label="spectral update"),
    Parameter("two_hop_ties", Options(("index", "nearest")), ("nearest", "index", "index"), "how the 2-hop step "
              "orders equal witness counts: index (the paper's reference) or nearest (the target nearest to the "
              "current image first: blind to the target's vertex order)", widget="choice", label="2-hop ties"),
    Parameter("face_propagation", Interval(float, 0, 1), (0.9, 0.0, 0.0), "when this fraction of the faces land on "
              "faces (shapes of one triangulation), each iteration ends by re-deriving the map face by face",
              unit="fraction of faces", widget="fraction", label="Face propagation"),
    # At most 1: beyond half an edge no fit could land.
    Parameter("refinement", Interval(float, 0, 1), (0.25, 0.0, 0.0), "when, partway through the rigid "
              "iterations, the map's local fits land farther than this from the nearest target vertex (shapes "
              "meshed apart), the iterations stop and the map is refined with its landmarks fixed, many-to-one",
              unit="median, in mean edge lengths", widget="fraction", label="Refinement"),
)
BY_NAME = {parameter.name: parameter for parameter in PARAMETERS}


def check_values(values: Mapping[str, Any]) -> None:
    """Raise ParameterError for the first field outside its constraint, then for a contradiction."""
    for parameter in PARAMETERS:
        parameter.constraint.check(parameter.name, values[parameter.name])
    if values["rigid_neighbours"] >= values["rigid_ball"]:
        raise ParameterError(f"The 'rigid_neighbours' parameter must be below 'rigid_ball' "
                             f"({values['rigid_ball']}). Got {values['rigid_neighbours']}.")
    if values["protocol"] == "released-code" and values["landmark_test"] != "lmd":
        raise ParameterError("The released-code protocol is a way of computing the LMD: it needs landmark_test 'lmd'.")


def short_repr(value: Any) -> str:
    """repr, cut to one readable line (a 5,000-digit integer, a long list)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 200:
        return f"an integer of about {int(value.bit_length() * math.log10(2)):,} digits"
    text = repr(value)
    return text if len(text) <= 60 else f"{text[:40]}... ({len(text):,} characters)"
