"""Parameters: presets from the paper, validation with clear messages, JSON round trip."""

import pytest

from gem_viewer.engine.errors import ParameterError
from gem_viewer.engine.params import GemParameters


def test_presets_are_the_papers():
    iso = GemParameters.preset("isometric")
    assert (iso.k, iso.e, iso.iterations) == (500, 10.0, 10)
    assert [iso.threshold(i) for i in range(1, 11)] == [0.528, 0.456, 0.384, 0.312, 0.24] + [0.168] * 5
    non = GemParameters.preset("non-isometric")
    assert (non.k, non.iterations, non.threshold(1), non.threshold(60)) == (10, 60, None, None)
    assert GemParameters.preset("isometric", k=50).k == 50


@pytest.mark.parametrize("overrides, message", [
    ({"k": 0}, "'k' parameter must be an int in \\[1, inf\\). Got 0."),
    ({"k": 2.5}, "'k'"),
    ({"e": -1.0}, "'e' parameter must be a finite number > 0"),
    ({"iterations": -1}, "'iterations'"),
    ({"thresholds": ()}, "at least one value"),
    ({"thresholds": (0.5, float("nan"))}, "'thresholds'"),
    ({"protocol": "oracle"}, "'protocol' parameter must be one of honest, released-code"),
    ({"source_ball": 1}, "'source_ball'"),
])
def test_invalid_parameters_are_explained(overrides, message):
    with pytest.raises(ParameterError, match=message):
        GemParameters(**overrides)


def test_lmd_off_and_json_round_trip():
    params = GemParameters(thresholds=None, k=20, e=3.0)
    assert params.threshold(4) is None
    assert GemParameters.from_json(params.to_json()) == params
    with pytest.raises(ParameterError, match="unknown parameter"):
        GemParameters.from_dict({"k": 10, "sigma": 1})
    with pytest.raises(ParameterError, match="not valid JSON"):
        GemParameters.from_json("{k: 1")
    with pytest.raises(ParameterError, match="unknown preset"):
        GemParameters.preset("fast")
