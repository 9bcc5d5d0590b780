"""The page size numpy asks for: the library leaves its host's setting alone, the programs
turn the huge-page advice off (memory.use_small_pages)."""

import os
import subprocess
import sys

import pytest

# numpy's huge-page advice after `STATEMENT`, in a fresh process.
_ADVICE_AFTER = """
{statement}
try:
    from numpy._core.multiarray import _set_madvise_hugepage
except ImportError:
    from numpy.core.multiarray import _set_madvise_hugepage
print(_set_madvise_hugepage(True))
"""
_GEM_MATCH_HELP = """
from gem_viewer.cli.match import main
try:
    main(["--help"])
except SystemExit:
    pass
"""

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="numpy advises huge pages on Linux only")


def _advice_after(statement: str, **env) -> str:
    environment = {key: value for key, value in os.environ.items() if key != "NUMPY_MADVISE_HUGEPAGE"}
    environment.update(env)
    result = subprocess.run([sys.executable, "-c", _ADVICE_AFTER.format(statement=statement)], env=environment,
                            capture_output=True, text=True, check=True)
    return result.stdout.strip().splitlines()[-1]


@linux_only
def test_importing_the_library_keeps_the_hosts_setting():
    assert _advice_after("import gem_viewer, gem_viewer.engine.gem") == "True"


@linux_only
def test_a_command_turns_the_advice_off_for_its_process():
    assert _advice_after(_GEM_MATCH_HELP) == "False"


@linux_only
def test_the_users_own_numpy_setting_is_kept():
    assert _advice_after(_GEM_MATCH_HELP, NUMPY_MADVISE_HUGEPAGE="1") == "True"
