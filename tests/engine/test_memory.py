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



def test_the_geodesic_balls_peak_within_the_guards_count_of_them():
    import tracemalloc

    from gem_viewer.engine.geodesics import batch_workspace_bytes, local_geodesics
    from gem_viewer.engine.mesh import load_mesh
    from gem_viewer.samples import sample_pair
    from gem_viewer.engine.workers import WORKERS

    mesh = load_mesh(sample_pair("creature").source)
    size = 120  # issue 23: the balls' result alone was counted, ~9x too little per entry
    tracemalloc.start()
    try:
        local_geodesics(mesh, size)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    counted = 16 * size * mesh.n_vertices + WORKERS * batch_workspace_bytes(mesh.n_vertices)
    assert counted / 2 <= peak <= 1.5 * counted


@pytest.mark.slow
def test_the_rigid_tests_balls_peak_within_the_guards_estimate_of_the_run():
    import tracemalloc

    from gem_viewer.engine.plan import estimated_bytes
    from gem_viewer.engine.geodesics import local_geodesics
    from gem_viewer.engine.mesh import load_mesh
    from gem_viewer.engine.params import GemParameters
    from gem_viewer.samples import sample_pair

    mesh = load_mesh(sample_pair("creature").source)
    size = 1000  # the default preset's rigid_ball raised: issue 23's sweep (~70 s)
    tracemalloc.start()
    try:
        local_geodesics(mesh, size)  # what the rigid test computes, on the source alone
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    params = GemParameters.preset("rigid-landmarks", rigid_ball=size)
    assert peak <= estimated_bytes(mesh.n_vertices, mesh.n_vertices, params)  # before: 469 MB against 434 MB


def test_the_memory_limit_takes_units_and_refuses_what_is_not_an_amount():
    from gem_viewer.engine.errors import ParameterError
    from gem_viewer.engine.memory import memory_limit

    assert memory_limit("4GB") == memory_limit("4 GiB") == memory_limit("4g") == 4 * 2**30  # before: exit 1
    assert memory_limit("1500000000") == 1_500_000_000 and memory_limit("0.5M") == 2**19
    with pytest.raises(ParameterError, match="GEM_VIEWER_MEMORY_LIMIT='4 apples' is not an amount of memory"):
        memory_limit("4 apples")
