"""The parameters of 2D-GEM: one frozen, validated object shared by the CLI, the app and the benchmarks."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .errors import ParameterError
from .parameter_table import (BY_NAME, DEFAULT_PRESET, ISOMETRIC_THRESHOLDS, PARAMETERS, PRESETS, check_values,
                              short_repr)

__all__ = ["DEFAULT_PRESET", "GemParameters", "ISOMETRIC_THRESHOLDS", "PRESETS", "parameters_from_file"]
_DEFAULT = {parameter.name: parameter.default for parameter in PARAMETERS}


@dataclass(frozen=True)
class GemParameters:
    """Everything that decides a 2D-GEM run (defaults = the rigid-landmarks preset; each field's
    constraint, unit and preset values: parameter_table.PARAMETERS).

    The paper's presets (section 5.5) are `preset("isometric")` and `preset("non-isometric")`; the
    defaults change four things of the isometric preset's loop (docs/rigid-landmarks.md): a warm-up
    of 2-hop rounds, landmarks from local rigid fits instead of the LMD, rigid re-placement of the
    other vertices instead of the spectral update, and 2-hop ties broken by position instead of
    vertex index; face propagation and refinement act only on shapes of one triangulation
    (propagation.py) and on shapes meshed apart (refine.py).
    """

    k: int = _DEFAULT["k"]
    e: float = _DEFAULT["e"]
    iterations: int = _DEFAULT["iterations"]
    thresholds: tuple[float, ...] | None = _DEFAULT["thresholds"]
    source_ball: int = _DEFAULT["source_ball"]
    target_ball: int = _DEFAULT["target_ball"]
    protocol: str = _DEFAULT["protocol"]
    shot_radius: float = _DEFAULT["shot_radius"]
    shot_bins: int = _DEFAULT["shot_bins"]
    shot_min_neighbors: int = _DEFAULT["shot_min_neighbors"]
    two_hop_rounds: int = _DEFAULT["two_hop_rounds"]
    landmark_test: str = _DEFAULT["landmark_test"]
    rigid_neighbours: int = _DEFAULT["rigid_neighbours"]
    rigid_passes: int = _DEFAULT["rigid_passes"]
    rigid_ball: int = _DEFAULT["rigid_ball"]
    spectral: bool = _DEFAULT["spectral"]
    two_hop_ties: str = _DEFAULT["two_hop_ties"]
    face_propagation: float = _DEFAULT["face_propagation"]
    refinement: float = _DEFAULT["refinement"]

    def __post_init__(self):
        for parameter in PARAMETERS:  # numpy numbers as Python ones, a thresholds list as a tuple
            object.__setattr__(self, parameter.name, parameter.constraint.plain(getattr(self, parameter.name)))
        self.validate()

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> "GemParameters":
        """The parameters of preset `name` (one of PRESETS), with overrides."""
        if name not in PRESETS:
            raise ParameterError(f"unknown preset '{name}' (expected one of {', '.join(PRESETS)})")
        base = cls(**{parameter.name: parameter.value_in(name) for parameter in PARAMETERS})
        return replace(base, **overrides) if overrides else base

    def validate(self) -> "GemParameters":
        check_values({parameter.name: getattr(self, parameter.name) for parameter in PARAMETERS})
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
        return {parameter.name: parameter.constraint.jsonable(getattr(self, parameter.name))
                for parameter in PARAMETERS}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "GemParameters":
        unknown = sorted(set(data) - set(BY_NAME))
        if unknown:
            more = f" and {len(unknown) - 5} more" if len(unknown) > 5 else ""
            raise ParameterError(f"unknown parameter(s): {', '.join(short_repr(name) for name in unknown[:5])}{more}")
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


GemParameters.__doc__ += "".join(f"\n    {parameter.name}: {parameter.help}." for parameter in PARAMETERS)


def eigenvector_problem(k: int, n_vertices: int, label: str) -> str | None:
    """Why k eigenvectors cannot be computed on the mesh `label` of n_vertices, or None."""
    if k < n_vertices:
        return None
    return f"k = {k} eigenvectors need meshes of more than {k} vertices; {label} has {n_vertices}"


def released_code_problem(identity_ground_truth: bool, n_source: int, n_target: int) -> str | None:
    """Why the released-code protocol cannot run on a pair, or None."""
    if identity_ground_truth and n_source == n_target:
        return None
    return ("the released-code protocol looks neighbours up by vertex index, which is the ground truth only when "
            "it is the identity: it needs '--gt identity' and two meshes with the same number of vertices")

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
