"""The parameters of 2D-GEM: one frozen, validated object shared by the CLI, the app and the benchmarks."""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

from .errors import ParameterError

ISOMETRIC_THRESHOLDS = (0.528, 0.456, 0.384, 0.312, 0.240, 0.168)
PROTOCOLS = ("honest", "released-code")
PRESETS = ("rigid-landmarks", "isometric", "non-isometric")
LANDMARK_TESTS = ("lmd", "rigid")
TWO_HOP_TIES = ("index", "nearest")
RIGID_THRESHOLDS = (0.3,)  # fit residual in mean edge lengths; on SCAPE tuning pairs 93-97% of the pairs under it are right
# What the paper's method is, against this project's defaults (the rigid-landmarks preset).
_PAPER = {"two_hop_rounds": 0, "landmark_test": "lmd", "rigid_passes": 0, "spectral": True, "two_hop_ties": "index",
          "face_propagation": 0.0, "refinement": 0.0}
# Bounds on what can be meant (the paper: k = 500, 10-60 iterations, balls of 30/120 vertices,
# e = 10, a SHOT radius of 0.05 sqrt(area)); beyond them a run only wastes hours or memory.
MAX_K = 100_000  # k x n eigenvector entries: 40 GB at 50k vertices
MAX_ITERATIONS = 10_000
MAX_BALL = 5000
MAX_SHOT_BINS = 100
MAX_E = 1000.0  # 2^e stays finite in float64
MAX_SHOT_RADIUS = 1.0  # a fraction of sqrt(area): 1 already reaches across most shapes


@dataclass(frozen=True)
class GemParameters:
    """Everything that decides a 2D-GEM run (defaults = the rigid-landmarks preset).

    The paper's presets (section 5.5) are `preset("isometric")` and
    `preset("non-isometric")`; the defaults change four things of the isometric preset's
    loop (this project's, docs/rigid-landmarks.md): a warm-up of 2-hop rounds, landmarks from local
    rigid fits instead of the LMD, rigid re-placement of the other vertices instead of
    the spectral update, and 2-hop ties broken by position instead of vertex index.

    k: eigenvectors of each shape's normalised graph Laplacian.
    e: exponent of the 2D filter 1 / ((l^e - m^e)^2 + 1).
    iterations: rounds of (2-hop step, landmark test, spectral update and/or rigid re-placement).
    thresholds: the landmark test's threshold of each iteration, the last one repeating;
        None turns the test off (every pair is a landmark, so the spectral step changes nothing).
    source_ball, target_ball: geodesic neighbours per vertex for the LMD on the shape
        mapped from (the one with fewer vertices) and the shape mapped to.
    protocol: "honest" (the LMD compares d_M(i, j) with d_N(T(i), T(j))) or
        "released-code" (with d_N(T(i), j), as the authors' code: that is the ground
        truth when it is the identity; for comparison with the paper only).
    shot_radius: SHOT support radius as a fraction of sqrt(surface area).
    shot_bins, shot_min_neighbors: SHOT cosine bins and minimum support.
    two_hop_rounds: rounds of the 2-hop step alone (no landmark test, no spectral step)
        between the initial map and the first iteration; each is yielded as a state.
    landmark_test: "lmd" (the paper's eq. 11, thresholds in LMD units) or "rigid" (the
        residual of a rigid fit of each vertex's `rigid_neighbours` nearest geodesic
        neighbours onto their images, thresholds in mean target edge lengths).
    rigid_neighbours: neighbours per rigid fit (the landmark test and the re-placement).
    rigid_passes: after the landmark test (and the spectral update), at most this many
        passes that re-place every non-landmark by the rigid fit of its landmark
        neighbours; each pass's surely placed vertices join the anchors of the next
        (0: none, as in the paper).
    rigid_ball: geodesic neighbours of each source vertex among which the fits look for
        their anchors.
    spectral: the spectral update (eqs. 9, 10) re-matches the non-landmarks (the paper);
        False leaves them to the rigid re-placement (no eigenpairs needed: k is then unused).
    two_hop_ties: how the 2-hop step orders pairs of equal witness count: "index" (the
        reference's: lowest source, then lowest target index; vertices left with no witness
        pair up in index order) or "nearest" (the target vertex nearest to the source
        vertex's current image first, and the leftovers take the free target nearest to it:
        blind to the target's vertex order).
    face_propagation: when at least this fraction of the source faces land on target faces
        of the same orientation (the shapes share their triangulation), each iteration ends
        by re-deriving the map from its largest such region, face by face (propagation.py);
        0: never, as in the paper.
    refinement: with the rigid test, when after 20 of its iterations (gem.SAMPLING_CHECK, or the
        last) the map's local fits carry the source vertices farther than this (the median, in
        mean target edge lengths) from the nearest target vertex, the shapes are sampled apart
        (most vertices have no exact counterpart): the iterations stop and the map is refined
        with the landmarks fixed (refine.py: spectral upsampling, then rigid smoothing),
        many-to-one, as a last state; 0: never, as in the paper.
    """

    k: int = 500
    e: float = 10.0
    iterations: int = 45
    thresholds: tuple[float, ...] | None = RIGID_THRESHOLDS
    source_ball: int = 30
    target_ball: int = 120
    protocol: str = "honest"
    shot_radius: float = 0.05
    shot_bins: int = 10
    shot_min_neighbors: int = 3
    two_hop_rounds: int = 60
    landmark_test: str = "rigid"
    rigid_neighbours: int = 8
    rigid_passes: int = 30
    rigid_ball: int = 120
    spectral: bool = False
    two_hop_ties: str = "nearest"
    face_propagation: float = 0.9
    refinement: float = 0.25

    def __post_init__(self):
        for name, value in _plain_numbers(self):
            object.__setattr__(self, name, value)
        self.validate()

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> "GemParameters":
        """The parameters of preset `name`, with overrides: "rigid-landmarks" (the defaults) or
        the paper's "isometric" and "non-isometric"."""
        if name == "rigid-landmarks":
            base = cls()
        elif name == "isometric":
            base = cls(iterations=10, thresholds=ISOMETRIC_THRESHOLDS, **_PAPER)
        elif name == "non-isometric":
            # The reference's threshold of 100 makes every pair a landmark (an LMD stays near 1):
            # that is the LMD off, which needs neither geodesics nor eigenvectors.
            base = cls(k=10, iterations=60, thresholds=None, **_PAPER)
        else:
            raise ParameterError(f"unknown preset '{name}' (expected one of {', '.join(PRESETS)})")
        return replace(base, **overrides) if overrides else base

    def validate(self) -> "GemParameters":
        _integer("k", self.k, 1, MAX_K)
        _integer("iterations", self.iterations, 0, MAX_ITERATIONS)
        _integer("source_ball", self.source_ball, 2, MAX_BALL)
        _integer("target_ball", self.target_ball, 2, MAX_BALL)
        _integer("shot_bins", self.shot_bins, 1, MAX_SHOT_BINS)
        _integer("shot_min_neighbors", self.shot_min_neighbors, 1, MAX_BALL)
        _integer("two_hop_rounds", self.two_hop_rounds, 0, MAX_ITERATIONS)
        _integer("rigid_neighbours", self.rigid_neighbours, 4, MAX_BALL)
        _integer("rigid_passes", self.rigid_passes, 0, MAX_ITERATIONS)
        _integer("rigid_ball", self.rigid_ball, 5, MAX_BALL)
        if self.rigid_neighbours >= self.rigid_ball:
            raise ParameterError(f"The 'rigid_neighbours' parameter must be below 'rigid_ball' ({self.rigid_ball}). "
                                 f"Got {self.rigid_neighbours}.")
        if not isinstance(self.spectral, bool):
            raise ParameterError(f"The 'spectral' parameter must be true or false. Got {_short(self.spectral)}.")
        if self.landmark_test not in LANDMARK_TESTS:
            raise ParameterError(f"The 'landmark_test' parameter must be one of {', '.join(LANDMARK_TESTS)}. "
                                 f"Got {_short(self.landmark_test)}.")
        if self.two_hop_ties not in TWO_HOP_TIES:
            raise ParameterError(f"The 'two_hop_ties' parameter must be one of {', '.join(TWO_HOP_TIES)}. "
                                 f"Got {_short(self.two_hop_ties)}.")
        if self.protocol == "released-code" and self.landmark_test != "lmd":
            raise ParameterError("The released-code protocol is a way of computing the LMD: it needs "
                                 "landmark_test 'lmd'.")
        _positive("e", self.e, MAX_E)
        _positive("shot_radius", self.shot_radius, MAX_SHOT_RADIUS)
        _fraction("face_propagation", self.face_propagation)
        _fraction("refinement", self.refinement)  # beyond half an edge no fit could land
        if self.thresholds is not None:
            if not isinstance(self.thresholds, tuple):
                raise ParameterError(f"The 'thresholds' parameter must be a list of numbers (or None for LMD off). "
                                     f"Got {_short(self.thresholds)}.")
            if len(self.thresholds) == 0:
                raise ParameterError("The 'thresholds' parameter needs at least one value (or None for LMD off).")
            if len(self.thresholds) > MAX_ITERATIONS:
                raise ParameterError(f"The 'thresholds' parameter holds {len(self.thresholds):,} values; at most "
                                     f"{MAX_ITERATIONS:,} can be used (one per iteration).")
            for value in self.thresholds:
                _positive("thresholds", value)
        if self.protocol not in PROTOCOLS:
            raise ParameterError(f"The 'protocol' parameter must be one of {', '.join(PROTOCOLS)}. Got {_short(self.protocol)}.")
        return self

    @property
    def spectral_step(self) -> bool:
        """The spectral update runs, and so needs the eigenpairs: a landmark test and `spectral`
        (with the test off every pair is a landmark, and the step would change nothing)."""
        return self.thresholds is not None and self.spectral

    def threshold(self, iteration: int) -> float | None:
        """Landmark threshold of iteration 1..iterations (the last value repeats); None = test off."""
        if isinstance(iteration, bool) or not isinstance(iteration, (int, np.integer)) or iteration < 1:
            raise ParameterError(f"iterations are numbered from 1; got {iteration!r}")
        if self.thresholds is None:
            return None
        return self.thresholds[min(iteration, len(self.thresholds)) - 1]

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["thresholds"] = list(self.thresholds) if self.thresholds is not None else None
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "GemParameters":
        known = {field.name for field in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            more = f" and {len(unknown) - 5} more" if len(unknown) > 5 else ""
            raise ParameterError(f"unknown parameter(s): {', '.join(_short(name) for name in unknown[:5])}{more}")
        return cls(**data)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    @classmethod
    def from_json(cls, text: str) -> "GemParameters":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as error:
            raise ParameterError(f"not valid JSON: {error.msg} (line {error.lineno})") from error
        except RecursionError as error:
            raise ParameterError("not parameters: nested too deeply") from error
        except ValueError as error:  # Python refuses integers of more than 4,300 digits
            raise ParameterError("not valid parameters JSON: it holds a number too long to be a parameter") from error
        if not isinstance(data, dict):
            raise ParameterError("parameters JSON must be an object")
        return cls.from_dict(data)


def _plain_numbers(params: "GemParameters"):
    """(field, value) to replace: numpy scalars as Python numbers (they fail JSON), a
    thresholds list as a tuple. A string stays as it is, for `validate` to refuse."""
    for item in fields(params):
        value = getattr(params, item.name)
        if isinstance(value, np.generic):
            yield item.name, value.item()
        elif item.name == "thresholds" and isinstance(value, (list, np.ndarray)):
            yield item.name, tuple(number.item() if isinstance(number, np.generic) else number for number in value)


def _integer(name: str, value: Any, minimum: int, maximum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not minimum <= value <= maximum:
        raise ParameterError(f"The '{name}' parameter must be an int in [{minimum}, {maximum:,}]. Got {_short(value)}.")


def _positive(name: str, value: Any, maximum: float = math.inf) -> None:
    if (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0
            or value > maximum):
        limit = "" if maximum == math.inf else f" and at most {maximum:g}"
        raise ParameterError(f"The '{name}' parameter must be a finite number > 0{limit}. Got {_short(value)}.")


def _fraction(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= 1:
        raise ParameterError(f"The '{name}' parameter must be a fraction from 0 (off) to 1. Got {_short(value)}.")


def _short(value: Any) -> str:
    """repr, cut to one readable line (a 5,000-digit integer, a long list)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 200:
        return f"an integer of about {int(value.bit_length() * math.log10(2)):,} digits"
    text = repr(value)
    return text if len(text) <= 60 else f"{text[:40]}... ({len(text):,} characters)"



MAX_PARAMETERS_BYTES = 2**20  # the app saves ~300 bytes; 10,000 thresholds take ~80 KB


def parameters_from_file(path: str | os.PathLike) -> GemParameters:
    """A parameters JSON file (as the app saves it); ParameterError naming the file otherwise.
    A FIFO or device is refused unopened, so reading never blocks."""
    from .atomic import input_problem

    problem = input_problem(path)
    if problem is None and os.stat(path).st_size > MAX_PARAMETERS_BYTES:
        problem = f"is {os.stat(path).st_size:,} bytes: too large for a parameters file"
    if problem is not None:
        raise ParameterError(f"{path}: {problem}")
    try:
        with open(path, "rb") as stream:
            return GemParameters.from_json(stream.read().decode("utf-8"))
    except OSError as error:
        raise ParameterError(f"{path}: cannot read ({error.strerror})") from error
    except UnicodeDecodeError as error:
        raise ParameterError(f"{path}: not a parameters file (not UTF-8 text)") from error
    except ParameterError as error:
        raise ParameterError(f"{path}: {error}") from error
