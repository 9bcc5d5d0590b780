"""The parameters of 2D-GEM: one frozen, validated object shared by the CLI, the app and the benchmarks."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from .errors import ParameterError

ISOMETRIC_THRESHOLDS = (0.528, 0.456, 0.384, 0.312, 0.240, 0.168)
PROTOCOLS = ("honest", "released-code")
PRESETS = ("rigid-landmarks", "isometric", "non-isometric")
LANDMARK_TESTS = ("lmd", "rigid")
RIGID_THRESHOLDS = (0.3,)  # fit residual in mean edge lengths; on SCAPE tuning pairs 93-97% of the pairs under it are right
# What the paper's method is, against this project's defaults (the rigid-landmarks preset).
_PAPER = {"two_hop_rounds": 0, "landmark_test": "lmd", "rigid_passes": 0, "spectral": True}


@dataclass(frozen=True)
class GemParameters:
    """Everything that decides a 2D-GEM run (defaults = the rigid-landmarks preset).

    The paper's presets (section 5.5) are `preset("isometric")` and
    `preset("non-isometric")`; the defaults change three things of the isometric preset's
    loop (this project's, docs/rigid-landmarks.md): a warm-up of 2-hop rounds, landmarks from local
    rigid fits instead of the LMD, and rigid re-placement of the other vertices instead of
    the spectral update.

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
    """

    k: int = 500
    e: float = 10.0
    iterations: int = 30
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

    def __post_init__(self):
        if self.thresholds is not None and not isinstance(self.thresholds, tuple):
            object.__setattr__(self, "thresholds", tuple(self.thresholds))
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
        _integer("k", self.k, 1)
        _integer("iterations", self.iterations, 0)
        _integer("source_ball", self.source_ball, 2)
        _integer("target_ball", self.target_ball, 2)
        _integer("shot_bins", self.shot_bins, 1)
        _integer("shot_min_neighbors", self.shot_min_neighbors, 1)
        _integer("two_hop_rounds", self.two_hop_rounds, 0)
        _integer("rigid_neighbours", self.rigid_neighbours, 4)
        _integer("rigid_passes", self.rigid_passes, 0)
        _integer("rigid_ball", self.rigid_ball, 5)
        if self.rigid_neighbours >= self.rigid_ball:
            raise ParameterError(f"The 'rigid_neighbours' parameter must be below 'rigid_ball' ({self.rigid_ball}). "
                                 f"Got {self.rigid_neighbours}.")
        if not isinstance(self.spectral, bool):
            raise ParameterError(f"The 'spectral' parameter must be true or false. Got {self.spectral!r}.")
        if self.landmark_test not in LANDMARK_TESTS:
            raise ParameterError(f"The 'landmark_test' parameter must be one of {', '.join(LANDMARK_TESTS)}. "
                                 f"Got {self.landmark_test!r}.")
        if self.protocol == "released-code" and self.landmark_test != "lmd":
            raise ParameterError("The released-code protocol is a way of computing the LMD: it needs "
                                 "landmark_test 'lmd'.")
        _positive("e", self.e)
        _positive("shot_radius", self.shot_radius)
        if self.thresholds is not None:
            if len(self.thresholds) == 0:
                raise ParameterError("The 'thresholds' parameter needs at least one value (or None for LMD off).")
            for value in self.thresholds:
                _positive("thresholds", value)
        if self.protocol not in PROTOCOLS:
            raise ParameterError(f"The 'protocol' parameter must be one of {', '.join(PROTOCOLS)}. Got {self.protocol!r}.")
        return self

    def threshold(self, iteration: int) -> float | None:
        """Landmark threshold of iteration 1..iterations (the last value repeats); None = test off."""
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
            raise ParameterError(f"unknown parameter(s): {', '.join(unknown)}")
        return cls(**data)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    @classmethod
    def from_json(cls, text: str) -> "GemParameters":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as error:
            raise ParameterError(f"not valid JSON: {error.msg} (line {error.lineno})") from error
        if not isinstance(data, dict):
            raise ParameterError("parameters JSON must be an object")
        return cls.from_dict(data)


def _integer(name: str, value: Any, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ParameterError(f"The '{name}' parameter must be an int in [{minimum}, inf). Got {value!r}.")


def _positive(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ParameterError(f"The '{name}' parameter must be a finite number > 0. Got {value!r}.")
