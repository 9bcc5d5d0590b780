"""The parameter table is the one list of 2D-GEM's parameters: the dataclass, the presets, the
validator, every command's flags, the parameters JSON and a map file's header all hold exactly its
fields (the app's panel: tests/app/test_window.py). A field added to one of them and not the table fails here."""

import dataclasses
import json

import pytest

from gem_viewer.arguments import parameters_from_arguments
from gem_viewer.cli import batch, bench, match
from gem_viewer.engine.correspondence import header_parameters, provenance_header, write_correspondence
from gem_viewer.engine.errors import ParameterError
from gem_viewer.engine.parameter_table import PARAMETERS, PRESETS, WIDGETS, Interval
from gem_viewer.engine.params import GemParameters

NAMES = [parameter.name for parameter in PARAMETERS]
# Each command's parser, and what else it requires.
PARSERS = {"gem-match": (match.build_parser, ["a.off", "b.off", "-o", "map.txt"]),
           "gem-batch": (batch.build_parser, ["pairs.csv", "--out-dir", "out"]),
           "gem-bench": (bench.build_parser, ["--dataset", "scape", "--out", "out"])}


def flags(params: GemParameters) -> list[str]:
    """The command line that sets every field to its value in `params`."""
    words = []
    for parameter in PARAMETERS:
        value = getattr(params, parameter.name)
        if isinstance(value, bool):
            words.append(parameter.flag if value else f"--no-{parameter.flag[2:]}")
        else:
            text = "off" if value is None else ",".join(map(str, value)) if isinstance(value, tuple) else str(value)
            words += [parameter.flag, text]
    return words


def parameter_dests(parser) -> list[str]:
    group = next(group for group in parser._action_groups if group.title.startswith("2D-GEM parameters"))
    return [action.dest for action in group._group_actions if action.dest not in ("preset", "params")]


def test_the_dataclass_and_the_presets_are_the_tables():
    assert [field.name for field in dataclasses.fields(GemParameters)] == NAMES
    for preset in PRESETS:
        params = GemParameters.preset(preset)
        assert {name: getattr(params, name) for name in NAMES} == {p.name: p.value_in(preset) for p in PARAMETERS}
    assert GemParameters() == GemParameters.preset(PRESETS[0])
    assert all(parameter.widget in WIDGETS and parameter.label and parameter.help for parameter in PARAMETERS)


@pytest.mark.parametrize("command", PARSERS)
def test_every_command_has_a_flag_per_field_and_only_those(command):
    build, required = PARSERS[command]
    parser = build()
    assert parameter_dests(parser) == NAMES
    # Every preset's values given as flags over another preset's come back as that preset.
    for preset, base in zip(PRESETS, PRESETS[1:] + PRESETS[:1]):
        words = ["--preset", base, *flags(GemParameters.preset(preset))]
        args = parser.parse_args([*required, *words])
        assert parameters_from_arguments(args) == GemParameters.preset(preset)


def test_spectral_can_be_switched_from_the_command_line():
    parser = match.build_parser()
    args = parser.parse_args(["a.off", "b.off", "-o", "m.txt", "--preset", "isometric", "--no-spectral"])
    assert parameters_from_arguments(args).spectral is False
    args = parser.parse_args(["a.off", "b.off", "-o", "m.txt", "--spectral"])
    assert parameters_from_arguments(args).spectral is True


def test_the_json_and_the_map_header_hold_every_field(tmp_path):
    params = GemParameters.preset("isometric", k=77)
    assert list(json.loads(params.to_json())) == NAMES
    assert GemParameters.from_json(params.to_json()) == params
    path = tmp_path / "map.txt"
    write_correspondence(path, [0, 1, 2], header=provenance_header("a.off", "b.off", params, method="2D-GEM"))
    assert header_parameters(path) == params
    line = next(line for line in path.read_text().splitlines() if line.startswith("# parameters: "))
    assert list(json.loads(line[len("# parameters: "):])) == NAMES


@pytest.mark.parametrize("parameter", [p for p in PARAMETERS if isinstance(p.constraint, Interval)],
                         ids=lambda parameter: parameter.name)
def test_the_validator_names_the_field_and_its_range_at_each_bound(parameter):
    interval = parameter.constraint
    beyond = interval.high * 2 if interval.kind is int else interval.high + 0.5
    for value in (interval.low - 1 if not interval.open_low else interval.low, beyond):
        with pytest.raises(ParameterError, match=f"'{parameter.name}' parameter must be") as raised:
            GemParameters(**{parameter.name: value, **({"rigid_ball": 5000} if parameter.name == "rigid_neighbours"
                                                       else {})})
        assert interval.describe() in str(raised.value)
