"""Every module the package imports is declared in pyproject.toml: an undeclared one works on
a developer's machine (some other package brought it) and fails on a user's."""

import ast
import sys
import tomllib
from importlib.metadata import packages_distributions
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _normalise(name: str) -> str:
    return name.lower().replace("_", "-").replace(".", "-")


def _declared() -> set[str]:
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    requirements = list(project["dependencies"])
    for extra in project.get("optional-dependencies", {}).values():
        requirements += extra
    names = set()
    for requirement in requirements:
        name = requirement
        for separator in "<>=!~[; ":
            name = name.split(separator)[0]
        names.add(_normalise(name))
    return names


def _imported_modules() -> dict[str, str]:
    """Top-level module -> a file of gem_viewer that imports it (absolute imports only)."""
    found = {}
    for path in sorted((REPO / "gem_viewer").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                found.setdefault(name.split(".")[0], str(path.relative_to(REPO)))
    return found


def test_every_imported_module_is_declared():
    declared = _declared()
    distributions = packages_distributions()
    missing = []
    for module, where in _imported_modules().items():
        if module in sys.stdlib_module_names or module == "gem_viewer":
            continue
        owners = {_normalise(name) for name in distributions.get(module, [])}
        if not owners & declared:
            missing.append(f"{module} (imported by {where}; from {sorted(owners) or 'no installed distribution'})")
    assert not missing, "modules imported but not declared in pyproject.toml: " + "; ".join(missing)


def test_the_check_sees_an_undeclared_import(tmp_path, monkeypatch):
    # The test above must be able to fail: a module no distribution declares is reported.
    monkeypatch.setattr(sys.modules[__name__], "_imported_modules", lambda: {"charset_normalizer": "mesh.py"})
    monkeypatch.setattr(sys.modules[__name__], "_declared", lambda: {"numpy"})
    with pytest.raises(AssertionError, match="charset_normalizer"):
        test_every_imported_module_is_declared()
