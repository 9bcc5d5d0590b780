"""gem-batch's shape task computes what the engine's plans of its roles say, no more."""

import pytest

from gem_viewer.batch import tasks
from gem_viewer.engine.params import GemParameters
from gem_viewer.engine.plan import preprocessing_plan
from gem_viewer.samples import ASSETS_DIR

from ..plan_recorder import Recorder, planned

PAIR_OPERATORS = {("rigid_frame", None), ("half_edges", None)}  # run_gem makes them from both shapes


@pytest.mark.parametrize("preset, roles", [("rigid-landmarks", ("m",)), ("rigid-landmarks", ("n",)),
                                           ("isometric", ("m", "n")), ("non-isometric", ("m", "n"))])
def test_a_shape_task_computes_its_roles_plans(monkeypatch, preset, roles):
    params = GemParameters.preset(preset, k=20, source_ball=10, target_ball=20, rigid_ball=30)
    recorder = Recorder(monkeypatch)
    shape = tasks.prepare_shape(ASSETS_DIR / "creature_a.off", params.to_dict(), roles)
    expected = set().union(*(planned(preprocessing_plan(params, role)) for role in roles)) - PAIR_OPERATORS
    assert recorder.of(shape) == expected
    eigenpairs = {size for name, size in recorder.of(shape) if name == "eigenpairs"}
    assert eigenpairs == ({20} if preset == "isometric" else set())  # only the spectral step needs them
