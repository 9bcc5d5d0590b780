"""The refinement of maps between shapes meshed apart (engine/refine.py) and where run_gem uses it."""

from __future__ import annotations

import numpy as np
import pytest

from gem_viewer.engine.gem import SAMPLING_CHECK, SAMPLING_EARLIEST, IterationState, Stage, _SamplingWatch, run_gem
from gem_viewer.engine.mesh import load_mesh
from gem_viewer.engine.operators import cotangent_stiffness
from gem_viewer.engine.params import GemParameters
from gem_viewer.engine.geodesics import edge_graph
from gem_viewer.engine import refine
from gem_viewer.engine.refine import (GLOBAL_TOLERANCE, anchor_disagreement, orthogonality_defect, refined_map,
                                     rigid_smoothing, spectral_upsampling, surface_basis)
from gem_viewer.engine.rigid import RigidFrame
from gem_viewer.engine.shape import Shape

from ..conftest import dataset


def _solved_generalised_problem(mesh, k: int, residual_tolerance: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """surface_basis(mesh, k) checked as W phi = lambda M phi: mass-orthonormal, ascending from the
    constant function, residuals within `residual_tolerance` of the largest |W phi|; (its eigenvalues,
    the mass)."""
    vectors, mass = surface_basis(mesh, k)
    assert mass.sum() == pytest.approx(1.0, rel=1e-9)
    np.testing.assert_allclose(vectors.T @ (mass[:, None] * vectors), np.eye(k), atol=1e-8)
    stiffness = cotangent_stiffness(mesh) / mesh.area
    values = np.einsum("ij,ij->j", vectors, stiffness @ vectors)
    assert np.all(np.diff(values) >= -1e-9) and abs(values[0]) < 1e-8
    residual = stiffness @ vectors - (mass[:, None] * vectors) * values
    assert np.abs(residual).max() < residual_tolerance * np.abs(stiffness @ vectors).max()
    assert np.ptp(vectors[:, 0]) < 1e-8  # the constant function first
    return values, mass


def test_surface_basis_solves_the_generalised_problem(sample_shapes):
    _solved_generalised_problem(sample_shapes[0].mesh, 30)


def test_surface_basis_of_a_remesh_with_sliver_triangles():
    """Multi-resolution FAUST 8000/tr_reg_001 has a face of 7e-7 times the mean area: a few rows of its
    cotangent Laplacian are ~1e6 times the median one. The eigensolver's shifts, scaled by the norm,
    found nothing there ("did not converge", and gem-match onto it failed); its eigenvalues are
    scipy's. Pairs are accepted within 1e-11 ||L||, and ||L|| is ~1e6 typical rows here: a looser
    residual than on a mesh without slivers."""
    from scipy.sparse.linalg import eigsh
    import scipy.sparse as sp

    mesh = load_mesh(dataset("FAUST_multires", "8000", "tr_reg_001.off"))
    values, mass = _solved_generalised_problem(mesh, 60, residual_tolerance=1e-3)
    reference = eigsh((cotangent_stiffness(mesh) / mesh.area).tocsc(), k=60, M=sp.diags(mass).tocsc(), sigma=-1e-2,
                      return_eigenvectors=False)
    np.testing.assert_allclose(values[1:], np.sort(reference)[1:], rtol=1e-6)


def test_spectral_upsampling_smooths_a_jittered_map_and_keeps_fixed_pairs(sample_shapes):
    source, target = sample_shapes  # the creature in two poses, vertex i <-> i
    truth = np.arange(source.n_vertices)
    rng = np.random.default_rng(3)
    jittered = truth.copy()
    moved = rng.choice(source.n_vertices, source.n_vertices // 2, replace=False)
    rings = source.two_ring[moved].tolil().rows
    jittered[moved] = [row[rng.integers(len(row))] for row in rings]  # two edges off
    fixed = np.zeros(source.n_vertices, dtype=bool)
    fixed[moved[:20]] = True
    basis_m, mass_m = source.surface_basis(60)
    basis_n, _ = target.surface_basis(60)
    refined = spectral_upsampling(basis_m, mass_m, basis_n, jittered, fixed, target.adjacency)
    assert np.array_equal(refined[fixed], jittered[fixed])

    def error(mapping):
        return np.linalg.norm(target.mesh.vertices[mapping] - target.mesh.vertices[truth], axis=1).mean()

    assert error(refined) < 0.5 * error(jittered)


def test_rigid_smoothing_puts_back_vertices_slid_off_their_image(sample_shapes):
    source, target = sample_shapes
    frame = RigidFrame(source.mesh, target.mesh, source.geodesic_balls(120))
    truth = np.arange(source.n_vertices)
    slid = truth.copy()
    rng = np.random.default_rng(5)
    moved = rng.choice(source.n_vertices, 200, replace=False)
    neighbours = source.adjacency[moved].tolil().rows
    slid[moved] = [row[0] for row in neighbours]  # each one edge off
    fixed = np.ones(source.n_vertices, dtype=bool)
    fixed[moved] = False
    smoothed = rigid_smoothing(frame, slid, fixed)
    assert np.array_equal(smoothed[fixed], slid[fixed])
    assert np.mean(smoothed[moved] == truth[moved]) > 0.9


def test_exact_pairs_are_not_refined(sample_shapes):
    states = [event for event in run_gem(*sample_shapes, GemParameters()) if isinstance(event, IterationState)]
    assert "refinement" not in states[-1].timings
    assert states[-1].iteration == states[-1].n_iterations


# Gaps read after the first rigid iterations (edge lengths, median), measured: SCAPE mesh007 -> mesh033
# (sharing its sampling, one of the slowest distant pairs) and FAUST_r tr_reg_000 -> tr_reg_001 (meshed apart).
FALLING = [0.433, 0.388, 0.339, 0.304, 0.271, 0.259, 0.249, 0.241, 0.235, 0.234, 0.232, 0.230, 0.225]
LEVEL = [0.328, 0.316, 0.307, 0.295, 0.296, 0.294, 0.299, 0.299, 0.302, 0.300, 0.296, 0.295, 0.301]


def _decisions(gaps, bound=0.25, last=SAMPLING_CHECK):
    """(iteration, gap) where the watch finds the shapes sampled apart, for a run whose gap after
    each iteration is gaps[iteration - 1] (held at the last value), and the iterations it read."""
    watch, read = _SamplingWatch(bound, last), []

    def gap_after(iteration):
        read.append(iteration)
        return gaps[min(iteration, len(gaps)) - 1]

    for iteration in range(1, last + 6):
        found = watch.sampled_apart(iteration, lambda: gap_after(iteration))
        if found is not None:
            return (iteration, found), read
    return None, read


def test_a_level_gap_is_refined_early_and_a_falling_one_is_left_to_the_iterations():
    # Its lowest fell by 0.021, 0.021, 0.012, 0.001 ... in two iterations: level, refined at the earliest.
    assert _decisions(LEVEL)[0] == (SAMPLING_EARLIEST, LEVEL[SAMPLING_EARLIEST - 1])
    found, read = _decisions(FALLING)
    assert found is None and read == list(range(1, 7)) + [SAMPLING_CHECK]  # near the bound: read once more at the end
    # A gap that falls until the end but stays above the bound is decided at the last iteration, as before.
    steady = [0.6 - 0.012 * i for i in range(25)]
    assert _decisions(steady)[0] == (SAMPLING_CHECK, steady[SAMPLING_CHECK - 1])
    assert _decisions([0.2] * 5, bound=0.25)[0] is None


@pytest.mark.dataset
def test_a_remeshed_pair_is_refined_below_the_coarse_map():
    """FAUST_r tr_reg_000 -> tr_reg_001 (remeshed apart), a short warm-up to stay quick: refined as soon
    as the sampling gap is level, before the iteration of the last check."""
    folder = dataset("FAUST_r")
    source, target = (Shape(load_mesh(folder / f"{name}.off")) for name in ("tr_reg_000", "tr_reg_001"))
    points = [np.loadtxt(folder / "corres" / f"{name}.vts", dtype=np.int64) - 1 for name in ("tr_reg_000", "tr_reg_001")]
    events = list(run_gem(source, target, GemParameters(two_hop_rounds=15, iterations=SAMPLING_CHECK)))
    states = [event for event in events if isinstance(event, IterationState)]
    assert "refinement" in [event.name for event in events if isinstance(event, Stage)]
    coarse, refined = states[-2], states[-1]
    assert refined.timings.keys() == {"refinement"} and refined.iteration == coarse.iteration + 1
    assert coarse.iteration < 15 + SAMPLING_CHECK
    # The landmarks it held kept their images (the consistent ones among the coarse map's).
    assert np.array_equal(refined.correspondence[refined.landmarks], coarse.correspondence[refined.landmarks])
    assert not (refined.landmarks & ~coarse.landmarks).any()

    def mean_distance(state):  # Euclidean, in units of sqrt(area): enough to rank two maps
        found = target.mesh.vertices[state.correspondence[points[0]]]
        return np.linalg.norm(found - target.mesh.vertices[points[1]], axis=1).mean() / np.sqrt(target.mesh.area)

    assert mean_distance(refined) < 0.6 * mean_distance(coarse)
    assert mean_distance(refined) < 0.02


def test_a_misplaced_region_is_let_go_and_placed_by_geodesic_coordinates(sample_shapes):
    """The creature in two poses (vertex i <-> i), every vertex a landmark, but the tenth of the
    source nearest one vertex carried onto the region around the farthest vertex from it: those
    pairs pass any local test; their distances to the rest of the shape do not."""
    source, target = sample_shapes
    truth = np.arange(source.n_vertices)
    positions = source.mesh.vertices
    region = np.argsort(np.linalg.norm(positions - positions[0], axis=1))[:source.n_vertices // 10]
    far = int(np.argmax(np.linalg.norm(positions - positions[0], axis=1)))
    elsewhere = np.argsort(np.linalg.norm(positions - positions[far], axis=1))[:len(region)]
    misplaced = truth.copy()
    misplaced[region] = elsewhere
    landmarks = np.ones(source.n_vertices, dtype=bool)
    graph_m, graph_n = edge_graph(source.mesh), edge_graph(target.mesh)
    disagreement = anchor_disagreement(graph_m, graph_n, source.mesh, target.mesh, misplaced, landmarks)
    rest = np.setdiff1d(truth, region)
    assert np.all(disagreement[region] > GLOBAL_TOLERANCE)
    assert np.mean(disagreement[rest] <= GLOBAL_TOLERANCE) > 0.95

    basis_m, mass_m = source.surface_basis(60)
    basis_n, _ = target.surface_basis(60)
    frame = RigidFrame(source.mesh, target.mesh, source.geodesic_balls(120))
    refined, held = refined_map(frame, source.mesh, target.mesh, lambda: (basis_m, mass_m, basis_n), target.adjacency,
                                misplaced, landmarks)
    assert not held[region].any() and held[rest].mean() > 0.95
    distance = np.linalg.norm(target.mesh.vertices[refined[region]] - target.mesh.vertices[region], axis=1)
    assert np.median(distance) < 2 * target.mesh.mean_edge_length
    assert orthogonality_defect(basis_m, mass_m, basis_n, refined) < orthogonality_defect(basis_m, mass_m, basis_n,
                                                                                          misplaced)


def test_a_mirrored_result_is_refined_again_from_the_map_before_the_landmarks(sample_shapes, monkeypatch):
    """A scrambled map with nothing held refines to a map whose faces land every which way (about
    a quarter turned against its winding, 0.246-0.254 over five scrambles, the others facing its
    way or collapsed: a bound of 0.2 here, as the real bound sits at that level); the map before
    the landmark tests (here the truth) is then refined as well and kept, holding nothing. The
    regional rounds, which would re-place the scrambled map's turned regions, are off here (their
    own test follows)."""
    monkeypatch.setattr(refine, "MIRRORED", 0.2)
    monkeypatch.setattr(refine, "MIRROR_ROUNDS", 0)
    source, target = sample_shapes
    truth = np.arange(source.n_vertices)
    scrambled = np.random.default_rng(0).permutation(source.n_vertices)
    nothing = np.zeros(source.n_vertices, dtype=bool)
    basis_m, mass_m = source.surface_basis(60)
    basis_n, _ = target.surface_basis(60)
    frame = RigidFrame(source.mesh, target.mesh, source.geodesic_balls(120))

    def refined(**before):
        return refined_map(frame, source.mesh, target.mesh, lambda: (basis_m, mass_m, basis_n), target.adjacency,
                           scrambled, nothing, **before)

    def median_distance(mapping):
        return np.median(np.linalg.norm(target.mesh.vertices[mapping] - target.mesh.vertices, axis=1))

    alone, _ = refined()
    assert frame.turned_faces(alone) > refine.MIRRORED and median_distance(alone) > 10 * target.mesh.mean_edge_length
    again, held = refined(before_landmarks=truth)
    assert not held.any() and frame.turned_faces(again) < refine.MIRRORED
    assert median_distance(again) < target.mesh.mean_edge_length


def _mirrored_patch(source, target, truth):
    """The truth with the tenth of the source nearest its vertex 0 mapped mirror-wise: each of those
    vertices to the target vertex nearest its true image reflected across the plane through the
    patch's centre normal to its widest direction (the patch lies on the surface, so the
    reflection stays near it; its faces land turned over)."""
    positions = target.mesh.vertices
    patch = np.argsort(np.linalg.norm(source.mesh.vertices - source.mesh.vertices[0], axis=1))[:source.n_vertices // 10]
    centre = positions[patch].mean(axis=0)
    widest = np.linalg.svd(positions[patch] - centre)[2][0]
    reflected = positions[patch] - 2 * ((positions[patch] - centre) @ widest)[:, None] * widest
    mirrored = truth.copy()
    mirrored[patch] = np.argmin(np.linalg.norm(positions[None, :, :] - reflected[:, None, :], axis=2), axis=1)
    return patch, mirrored


def test_a_region_mapped_mirror_wise_is_let_go_and_refined_again(sample_shapes):
    """Every vertex a landmark and a patch mapped mirror-wise: the patch passes the long-range test (a
    mirror keeps distances), so both candidates hold it; its faces turn over, few of all faces but
    most of those around it. The regional rounds let it go and place it back near its true images."""
    source, target = sample_shapes
    truth = np.arange(source.n_vertices)
    patch, mirrored = _mirrored_patch(source, target, truth)
    frame = RigidFrame(source.mesh, target.mesh, source.geodesic_balls(120))
    around = frame.turned_around(mirrored, refine.MIRROR_BALL)
    assert frame.turned_faces(mirrored) < refine.MIRRORED  # the test of the whole map does not see it
    assert np.median(around[patch]) > 2 * refine.LOCALLY_MIRRORED
    assert np.mean(np.delete(around, patch) > refine.LOCALLY_MIRRORED) < 0.05
    assert np.all(frame.turned_around(truth, refine.MIRROR_BALL) <= refine.LOCALLY_MIRRORED)

    basis_m, mass_m = source.surface_basis(60)
    basis_n, _ = target.surface_basis(60)
    landmarks = np.ones(source.n_vertices, dtype=bool)
    refined, held = refined_map(frame, source.mesh, target.mesh, lambda: (basis_m, mass_m, basis_n), target.adjacency,
                                mirrored, landmarks)
    distance = np.linalg.norm(target.mesh.vertices[refined[patch]] - target.mesh.vertices[patch], axis=1)
    before = np.linalg.norm(target.mesh.vertices[mirrored[patch]] - target.mesh.vertices[patch], axis=1)
    assert np.median(distance) < 2 * target.mesh.mean_edge_length < np.median(before)
    assert np.count_nonzero(frame.turned_around(refined, refine.MIRROR_BALL) > refine.LOCALLY_MIRRORED) < \
        np.count_nonzero(around > refine.LOCALLY_MIRRORED)
    assert not held[patch].any() and held.mean() > 0.8


def test_a_map_without_mirrored_regions_is_left_as_refined(sample_shapes):
    """The regional rounds change nothing where no vertex's surroundings turn (the truth)."""
    source, target = sample_shapes
    truth = np.arange(source.n_vertices)
    frame = RigidFrame(source.mesh, target.mesh, source.geodesic_balls(120))
    graph_m, graph_n = edge_graph(source.mesh), edge_graph(target.mesh)
    landmarks = np.zeros(source.n_vertices, dtype=bool)
    landmarks[::7] = True

    def never(start, held):
        raise AssertionError("refined although nothing reads as mirrored")

    mapping, held = refine.regions_unmirrored(frame, graph_m, graph_n, source.mesh, target.mesh, truth, landmarks, never)
    assert np.array_equal(mapping, truth) and np.array_equal(held, landmarks)
