"""The parameters of 2D-GEM: one frozen, validated object shared by the CLI, the app and the benchmarks."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from .errors import ParameterError

ISOMETRIC_THRESHOLDS = (0.528, 0.456, 0.384, 0.312, 0.240, 0.168)
PROTOCOLS = ("honest", "released-code")
PRESETS = ("isometric", "non-isometric")


@dataclass(frozen=True)
class GemParameters:
    """Everything that decides a 2D-GEM run (paper section 5.5; defaults = isometric preset).

    k: eigenvectors of each shape's normalised graph Laplacian.
    e: exponent of the 2D filter 1 / ((l^e - m^e)^2 + 1).
    iterations: rounds of (2-hop step, LMD landmarks, spectral update).
    thresholds: LMD threshold of each iteration, the last one repeating; None turns the
        LMD off (every pair is a landmark, so the spectral step changes nothing).
    source_ball, target_ball: geodesic neighbours per vertex for the LMD on the shape
        mapped from (the one with fewer vertices) and the shape mapped to.
    protocol: "honest" (the LMD compares d_M(i, j) with d_N(T(i), T(j))) or
        "released-code" (with d_N(T(i), j), as the authors' code: that is the ground
        truth when it is the identity; for comparison with the paper only).
    shot_radius: SHOT support radius as a fraction of sqrt(surface area).
    shot_bins, shot_min_neighbors: SHOT cosine bins and minimum support.
    """

    k: int = 500
    e: float = 10.0
    iterations: int = 10
    thresholds: tuple[float, ...] | None = ISOMETRIC_THRESHOLDS
    source_ball: int = 30
    target_ball: int = 120
    protocol: str = "honest"
    shot_radius: float = 0.05
    shot_bins: int = 10
    shot_min_neighbors: int = 3

    def __post_init__(self):
        if self.thresholds is not None and not isinstance(self.thresholds, tuple):
            object.__setattr__(self, "thresholds", tuple(self.thresholds))
        self.validate()

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> "GemParameters":
        """The paper's parameters for `name` ("isometric" or "non-isometric"), with overrides."""
        if name == "isometric":
            base = cls()
        elif name == "non-isometric":
            # The reference's threshold of 100 makes every pair a landmark (an LMD stays near 1):
            # that is the LMD off, which needs neither geodesics nor eigenvectors.
            base = cls(k=10, iterations=60, thresholds=None)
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
        """LMD threshold of iteration 1..iterations (the last value repeats); None = LMD off."""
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
