"""preprocessing_plan says what run_gem computes of each shape, and the memory estimate reads it."""

from __future__ import annotations

from dataclasses import replace

import pytest

from gem_viewer.engine import plan
from gem_viewer.engine.gem import OperatorsReady, run_gem
from gem_viewer.engine.mesh import load_mesh
from gem_viewer.engine.params import GemParameters
from gem_viewer.engine.plan import estimated_bytes, preprocessing_plan
from gem_viewer.engine.shape import Shape
from gem_viewer.samples import ASSETS_DIR

from ..plan_recorder import Recorder, planned

# (source, target, preset, overrides): each operator of the plans on the bundled meshes (small balls
# and k to stay quick); the last pair maps a larger source (the run is swapped) and is refined.
CASES = [
    ("creature_a", "creature_b", "isometric", {"k": 30, "iterations": 1, "source_ball": 10, "target_ball": 20}),
    ("creature_glued", "creature_a", "non-isometric", {"iterations": 2}),
    ("creature_a", "creature_b", "rigid-landmarks", {"two_hop_rounds": 1, "iterations": 1, "rigid_ball": 30}),
    ("creature_a", "creature_glued", "rigid-landmarks",
     {"two_hop_rounds": 1, "iterations": 1, "rigid_ball": 30, "refinement": 0.001}),
]


@pytest.mark.parametrize("source_name, target_name, preset, overrides", CASES)
def test_the_plan_is_what_run_gem_computes(monkeypatch, source_name, target_name, preset, overrides):
    source, target = (Shape(load_mesh(ASSETS_DIR / f"{name}.off"), None) for name in (source_name, target_name))
    params = GemParameters.preset(preset, **overrides)
    swapped = source.n_vertices > target.n_vertices
    shapes = dict(zip(plan.ROLES, (target, source) if swapped else (source, target)))
    plans = {role: preprocessing_plan(params, role) for role in plan.ROLES}
    recorder = Recorder(monkeypatch)
    for event in run_gem(source, target, params):
        if isinstance(event, OperatorsReady):  # the preprocessing: the plans, but the half edges made after the warm-up
            for role, shape in shapes.items():
                assert recorder.of(shape) == planned(plans[role]) - {("half_edges", None)}

    assert recorder.refining == ("refinement" in overrides)
    # What the plans say is known only once the run has started, as it happened on this pair.
    happened = {"edge_graph"} if swapped else set()
    if recorder.refining:
        happened |= {"surface_basis", "geodesic_balls"} if swapped else {"surface_basis"}
    checked = preset == "rigid-landmarks" and not recorder.refining  # the settled map's check
    for role, shape in shapes.items():
        later = {(entry.operator, entry.size) for entry in plans[role].later
                 if (checked if "settled map's check" in entry.reason else entry.operator in happened)}
        assert recorder.of(shape) == planned(plans[role]) | later
    assert plans["n"].may_need("edge_graph") is not None  # for any pair: it depends on the sizes


def test_no_spectral_step_needs_no_eigenpairs_and_the_estimate_counts_none():
    n = 5000
    for preset in ("rigid-landmarks", "non-isometric"):
        params = GemParameters.preset(preset)
        assert all(preprocessing_plan(params, role).eigenpairs is None for role in plan.ROLES)
        assert estimated_bytes(n, n, replace(params, k=5)) == estimated_bytes(n, n, replace(params, k=50_000))
    isometric = GemParameters.preset("isometric")
    assert [preprocessing_plan(isometric, role).eigenpairs for role in plan.ROLES] == [500, 500]
    assert estimated_bytes(n, n, isometric) > estimated_bytes(n, n, replace(isometric, spectral=False))


def test_the_memory_estimate_reads_the_plan(monkeypatch):
    n = 5000
    isometric = GemParameters.preset("isometric")
    without_spectral = estimated_bytes(n, n, replace(isometric, spectral=False))
    planned = plan.preprocessing_plan
    monkeypatch.setattr(plan, "preprocessing_plan",
                        lambda params, role: replace(planned(params, role), eigenpairs=None))
    assert estimated_bytes(n, n, isometric) == without_spectral


def test_what_may_be_needed_later_is_said_and_counted():
    rigid = GemParameters.preset("rigid-landmarks")
    plan_m, plan_n = (preprocessing_plan(rigid, role) for role in plan.ROLES)
    assert plan_m.rigid_frame and plan_m.geodesic_balls == rigid.rigid_ball and plan_n.geodesic_balls is None
    refinement = plan_m.may_need("surface_basis")
    assert refinement is not None and "after the first rigid iterations" in refinement.reason
    assert plan_n.may_need("geodesic_balls").size == rigid.rigid_ball  # on the caller's source, swapped
    checks = {role: [entry for entry in plans.later if "settled map's check" in entry.reason]
              for role, plans in zip(plan.ROLES, (plan_m, plan_n))}
    assert {(entry.operator, entry.size) for entry in checks["m"]} == {("geodesic_balls", rigid.source_ball),
                                                                      ("vertex_areas", None)}
    assert [(entry.operator, entry.size) for entry in checks["n"]] == [("geodesic_balls", rigid.target_ball)]
    never = replace(rigid, refinement=0.0)
    assert preprocessing_plan(never, "m").may_need("surface_basis") is None
    assert estimated_bytes(5000, 5000, rigid) > estimated_bytes(5000, 5000, never)
    with pytest.raises(ValueError, match="role"):
        preprocessing_plan(rigid, "source")
