"""The app's numpy-only pieces: colours, schedules, ticks, the filter's explanation, the errors service."""

import numpy as np
import pytest

from gem_viewer.app import colors
from gem_viewer.app.controls import format_thresholds, schedule
from gem_viewer.app.engine_host import ProcessEngine
from gem_viewer.app.jobs import Spectrum, run_pair
from gem_viewer.app.plots import filter_summary, nice_ticks
from gem_viewer.app.views import closed_and_outward, display_points
from gem_viewer.engine.evaluate import Evaluator, identity_ground_truth
from gem_viewer.engine.mesh import load_mesh, mesh_from_arrays
from gem_viewer.engine.params import ISOMETRIC_THRESHOLDS, GemParameters
from gem_viewer.samples import sample_pair
from gem_viewer.engine.shape import Shape


def test_the_isometric_schedule_is_an_exact_linear_schedule():
    assert schedule(0.528, 0.168, 6) == ISOMETRIC_THRESHOLDS
    assert schedule(100.0, 100.0, 1) == (100.0,)
    assert schedule(0.5, 0.1, 0) == ()
    assert tuple(float(v) for v in format_thresholds((0.1, 0.25)).split(",")) == (0.1, 0.25)


def test_position_colours_are_smooth_and_never_black_or_white():
    vertices = np.random.default_rng(0).normal(size=(500, 3))
    rgb = colors.position_colors(vertices)
    assert rgb.dtype == np.uint8 and rgb.min() >= 30 and rgb.max() <= 235
    order = np.argsort(vertices[:, 0])
    assert np.all(np.diff(rgb[order, 0].astype(int)) >= 0)  # red follows x


def test_error_colours_mark_unknown_and_capped_errors():
    rgb = colors.error_colors(np.array([0.0, 0.125, np.inf, np.nan]))
    assert np.array_equal(rgb[0], colors.HEAT_TABLE[0]) and np.array_equal(rgb[2], colors.HEAT_TABLE[-1])
    assert np.array_equal(rgb[3], colors.UNKNOWN)


def test_landmark_changes_split_kept_gained_and_lost():
    change = colors.LandmarkChange.between(np.array([1, 1, 0, 0], bool), np.array([1, 0, 1, 0], bool))
    assert change.counts == (1, 1, 1)
    assert colors.LandmarkChange.between(None, np.array([1, 0], bool)).counts == (0, 1, 0)


def test_display_points_fit_the_unit_ball():
    points = display_points(np.array([[10.0, 0, 0], [14.0, 2, 0], [12.0, 1, 3]]))
    assert np.linalg.norm(points, axis=1).max() == pytest.approx(1.0)


def test_nice_ticks():
    assert list(nice_ticks(0, 0.25, 5)) == pytest.approx([0, 0.05, 0.1, 0.15, 0.2, 0.25])
    assert list(nice_ticks(0, 10, 5, integer=True)) == [0, 2, 4, 6, 8, 10]
    assert list(nice_ticks(0, 3, 5, integer=True)) == [0, 1, 2, 3]


def test_the_filter_summary_says_why_e_changes_nothing():
    values = np.linspace(0, 0.4, 50)
    assert "The filter is flat" in filter_summary(values, values, 10.0)
    assert "The filter is flat" not in filter_summary(values, values, 0.1)
    negative = np.r_[-1e-16, values[1:]]  # the engine takes a rounding error below 0 as 0
    assert "w from" in filter_summary(negative, negative, 2.5) and "nan" not in filter_summary(negative, negative, 2.5)


def test_the_errors_service_gives_the_evaluators_errors(sample_shapes):
    target = sample_shapes[1].mesh
    n = target.n_vertices
    rng = np.random.default_rng(1)
    correspondence = np.arange(n)
    wrong = rng.choice(n, 300, replace=False)
    correspondence[wrong] = rng.integers(0, n, 300)
    truth = identity_ground_truth(n, n)
    service = ProcessEngine()
    try:
        served = next(iter(service.errors(target, correspondence, truth, colors.ERROR_CAP, lambda: False)))
    finally:
        service.close()
    whole = Evaluator(target).errors(correspondence, truth, cap=colors.ERROR_CAP)
    assert np.array_equal(np.nan_to_num(served, posinf=9), np.nan_to_num(whole, posinf=9))
    assert not served.flags.writeable


def test_only_closed_outward_wound_meshes_have_their_back_faces_culled():
    mesh = load_mesh(sample_pair("creature").source)
    vertices, faces = mesh.vertices, mesh.faces
    assert closed_and_outward(mesh)
    assert not closed_and_outward(mesh_from_arrays(vertices, faces[1:]))  # a hole
    assert not closed_and_outward(mesh_from_arrays(vertices, faces[:, ::-1]))  # wound inward
    one_flipped = faces.copy()
    one_flipped[0] = one_flipped[0, ::-1]
    assert not closed_and_outward(mesh_from_arrays(vertices, one_flipped))
    moved = vertices + np.ptp(vertices, axis=0)  # a second copy beside the first
    two = np.vstack([vertices, moved])
    assert closed_and_outward(mesh_from_arrays(two, np.vstack([faces, faces + len(vertices)])))
    assert not closed_and_outward(mesh_from_arrays(two, np.vstack([faces, faces[:, ::-1] + len(vertices)])))


@pytest.mark.parametrize("params, spectra", [(GemParameters(iterations=1, two_hop_rounds=1), 0),
                                             (GemParameters.preset("isometric", k=20, iterations=1), 1)])
def test_a_run_sends_the_eigenvalues_only_when_its_spectral_step_has_them(params, spectra):
    pair = sample_pair("creature")
    source, target = (Shape(load_mesh(path), None) for path in (pair.source, pair.target))  # no disk cache
    events = list(run_pair(source, target, params, False, None, lambda: False))
    assert sum(isinstance(event, Spectrum) for event in events) == spectra
    assert source.has_eigenpairs(params.k) == bool(spectra)  # the default preset never computes them


def test_the_engine_process_keeps_its_callers_niceness():
    # Run in a child of its own so that this test's nice value is not the suite's.
    script = """
import os, sys
import numpy as np
from gem_viewer.app.engine_host import ProcessEngine
from gem_viewer.engine.evaluate import identity_ground_truth
from gem_viewer.engine.mesh import load_mesh
from gem_viewer.samples import sample_pair
os.nice(7)
target = load_mesh(sample_pair("creature").target)
service = ProcessEngine()
try:  # one request answered: the child has set its priority
    next(iter(service.errors(target, np.arange(target.n_vertices), identity_ground_truth(3298, 3298), None,
                            lambda: False)))
    tasks = f"/proc/{service._process.pid}/task"
    print(os.getpriority(os.PRIO_PROCESS, 0),
          min(int(open(f"{tasks}/{task}/stat").read().rsplit(")", 1)[1].split()[16]) for task in os.listdir(tasks)))
finally:
    service.close()
"""
    import subprocess
    import sys

    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True)
    caller, engine = map(int, result.stdout.split())
    assert caller >= 7 and engine == caller  # before: 0, a raised priority (as root)
