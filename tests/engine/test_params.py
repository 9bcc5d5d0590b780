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
    ({"k": 0}, "'k' parameter must be an int in \\[1, 100,000\\]. Got 0."),
    ({"k": 10**5000}, "Got an integer of about 5,000 digits"),
    ({"thresholds": "0.5"}, "'thresholds' parameter must be a list of numbers .* Got '0.5'"),
    ({"thresholds": (0.5,) * 10_001}, "holds 10,001 values; at most 10,000"),
    ({"shot_radius": 1e300}, "'shot_radius' parameter must be a finite number > 0 and at most 1. Got 1e\\+300"),
    ({"e": 1e4}, "'e' parameter .* at most 1000"),
    ({"iterations": 10**6}, "'iterations' parameter must be an int in \\[0, 10,000\\]"),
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


def test_numpy_numbers_are_accepted_as_plain_ones():
    import numpy as np

    params = GemParameters(k=np.int64(50), e=np.float32(2.5), thresholds=np.array([0.5, 0.25]))
    assert params.k == 50 and type(params.k) is int and params.e == 2.5 and params.thresholds == (0.5, 0.25)
    assert GemParameters.from_json(params.to_json()) == params


@pytest.mark.parametrize("iteration", [0, -1, 1.5, True])
def test_threshold_of_an_iteration_that_does_not_exist_is_refused(iteration):
    with pytest.raises(ParameterError, match="numbered from 1"):
        GemParameters().threshold(iteration)


@pytest.mark.parametrize("text, message", [
    ("[" * 100_000, "nested too deeply"),
    ('{"k": ' + "9" * 5000 + "}", "a number too long"),
    ('{"thresholds": "0.5"}', "Got '0.5'"),
])
def test_hostile_json_is_refused_with_one_line(text, message):
    with pytest.raises(ParameterError, match=message) as raised:
        GemParameters.from_json(text)
    assert "\n" not in str(raised.value)
