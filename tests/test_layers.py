"""The import contracts of pyproject.toml ([tool.importlinter]) hold: the engine imports no Qt,
VTK, app, cli, bench or batch; the viewer never imports the command line; bench and batch never
import the viewer; no modules of a package import each other in a circle. A new import that
breaks one fails the suite, not only a lint run."""

import tomllib
from pathlib import Path

import pytest

pytest.importorskip("importlinter", reason="import-linter is in the test extras")
from importlinter.cli import lint_imports  # noqa: E402  (what the lint-imports command runs)

REPO = Path(__file__).resolve().parents[1]


def _lint(config: Path, capsys) -> tuple[int, str]:
    status = lint_imports(config_filename=str(config), no_cache=True, no_logo=True)
    return status, capsys.readouterr().out


def test_every_import_contract_is_kept(capsys):
    status, report = _lint(REPO / "pyproject.toml", capsys)
    contracts = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]
    assert status == 0 and f"{len(contracts)} kept, 0 broken" in report, report


def test_a_contract_the_code_breaks_is_reported(tmp_path, capsys):
    # The check must be able to fail: the engine does import numpy.
    settings = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["importlinter"]
    config = tmp_path / "importlinter.toml"
    config.write_text(f'[tool.importlinter]\nroot_package = "{settings["root_package"]}"\n'
                      'include_external_packages = true\n\n[[tool.importlinter.contracts]]\n'
                      'name = "engine without numpy"\ntype = "forbidden"\nsource_modules = ["gem_viewer.engine"]\n'
                      'forbidden_modules = ["numpy"]\n')
    status, report = _lint(config, capsys)
    assert status == 1 and "engine without numpy BROKEN" in report, report


def test_an_import_circle_is_reported(tmp_path, capsys, monkeypatch):
    # Three modules in a circle, as app/files.py, script.py and window.py were (their imports for
    # type annotations alone count too).
    package = tmp_path / "circle"
    package.mkdir()
    (package / "__init__.py").write_text("")
    for module, imported in (("window", "files"), ("files", "script"), ("script", "window")):
        (package / f"{module}.py").write_text(f"from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                                              f"    from . import {imported}\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    config = tmp_path / "importlinter.toml"
    config.write_text('[tool.importlinter]\nroot_package = "circle"\n\n[[tool.importlinter.contracts]]\n'
                      'name = "no circle"\ntype = "acyclic_siblings"\nancestors = ["circle"]\n')
    status, report = _lint(config, capsys)
    assert status == 1 and "No cycles are allowed in circle." in report, report
