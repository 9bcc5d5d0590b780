"""The 2D-GEM loop (Algorithm 1 of the paper) as a generator of per-iteration states.

Direction: the method maps the shape with fewer vertices (M) into the other (N),
injectively, as the authors' demo does. When the source has more vertices than the
target, M is the target and the resulting map is inverted; the source vertices it
leaves out take the target of their nearest matched vertex along the mesh edges
(flagged in `IterationState.filled`).

Per iteration, with T the current map M -> N:
  1. 2-hop step: T <- greedy(W2_N P W2_M), P the matrix of T, W2 the strict 2-rings.
  2. LMD (eq. 11): D(i) = sum_j a_j |d_M(i,j) - d_N(T(i),T(j))| / r_i / sum_j a_j over
     the geodesic ball of i; d_N is the largest known distance around T(i) when T(j)
     is outside T(i)'s ball. Landmarks: D(i) < threshold.
  3. Spectral update (eqs. 9, 10): Z = w o (U[T(L)]^T V[L]); the non-landmarks p are
     re-matched among the targets landmarks do not use by greedy(U[free] Z V[p]^T).
Rows of every score matrix are targets (N), columns sources (M), as in the
reference, so ties go to the lowest source index, then the lowest target index.

This project's additions (GemParameters, docs/rigid-landmarks.md), all off in the paper's presets:
`two_hop_rounds` rounds of step 1 alone before iteration 1; the "rigid" landmark test
(rigid.py) in place of step 2; after step 3, `rigid_passes` passes that re-place the
non-landmarks by rigid fits of their landmark neighbours; step 1's ties by position
(`two_hop_ties = "nearest"`) instead of by index; at the end of each iteration, on shapes
of one triangulation, the map re-derived face by face (`face_propagation`, propagation.py);
after SAMPLING_CHECK iterations of the rigid test, on shapes sampled apart, the iterations stop and
the map is refined many-to-one (`refinement`, refine.py); on the others, after the last iteration,
SETTLING_PASSES rounds of the rigid test and re-placement without step 1 settle the map; the
settled map (and, on shapes that share their sampling, the map of iteration WARM_UP_CHECK) is
checked against the warm-up's by the mean LMD, and the warm-up's kept where it is less distorted;
a settled map kept goes through DISTORTION_ROUNDS rounds that let its locally distorted vertices go,
and the least distorted of those maps is the final one.
"""

from __future__ import annotations

import contextlib
import hashlib
import time
from dataclasses import dataclass, field, replace
from typing import Callable, Iterable, Iterator, Union

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from .distortion import lmd_scale, local_mapping_distortion, map_distortion
from .errors import Cancelled, ParameterError
from .geodesics import edge_graph
from .matching import exact_factors, fill_nearest_free, greedy_levels, greedy_lowrank
from .memory import require as require_memory
from .mesh import Mesh, require_area
from .params import GemParameters, eigenvector_problem, released_code_problem
from .plan import ROLES, estimated_bytes, preprocessing_plan
from .propagation import HalfEdges, propagate_faces
from .refine import refined_map
from .rigid import RigidFrame
from .shape import Shape
from .workers import WORKERS, SideBySide, ordered_map

# Rigid iterations after which the map's local fits tell shapes sampled apart (refined from there
# on) from shapes that share their sampling; by then the latter's fits land on vertices (median
# 0.22 edge lengths or less on SCAPE's distant pairs, 0.27-0.30 five iterations in).
SAMPLING_CHECK = 20
# The gap is also read after each earlier iteration while it is more than SAMPLING_MARGIN above the
# bound. Shapes that share their sampling bring it down there (SCAPE's distant pairs: 0.43 -> 0.25
# in seven iterations, its lowest by 0.037 or more every two); shapes meshed apart hold it level
# from the first (FAUST_r: +-0.01 an iteration). Where its lowest has not come down by
# SAMPLING_STALL in SAMPLING_LEVEL iterations, from iteration SAMPLING_EARLIEST on, the map is
# refined there: the later iterations would not bring it to vertices. Refined from iteration 8 the
# maps of the dev pairs were as good as from 20 (mean error x100: 22 FAUST_r rows 2.05 against 2.06,
# TOSCA_r cat0 -> 1 and david0 -> 1 1.94 against 1.92); from 4, FAUST_r's were better (1.95) but a
# cat's worse (cat0 -> 1 2.97 against 2.46: the rigid iterations still improve cats' maps).
SAMPLING_EARLIEST, SAMPLING_LEVEL, SAMPLING_STALL, SAMPLING_MARGIN = 8, 2, 0.01, 0.02
# Rounds of the rigid test and re-placement after the last iteration, without the 2-hop step that
# starts each iteration: it moves ~6% of the vertices and the test then passes fewer landmarks
# (multi-resolution FAUST: 2.5k of the 5.7k the final map would pass). Their thresholds, in multiples
# of the last iteration's: the landing test (rigid.py, residuals_and_landing) already refuses a
# vertex its neighbours do not carry onto its image, so a looser residual lets right vertices where
# the skin stretches anchor the rest (the true map of multi-resolution FAUST 006 -> 007 lands on 98%
# of the vertices of its worst region, but only 42% pass a residual of 0.3). On the development pairs
# (multi-resolution FAUST 001 -> 002, ..., 009 -> 000; SCAPE mesh004 -> 027, 006 -> 026, 008 -> 023)
# 1.5 and 2 with 20 rounds gave 92.0% exact on average where 1 and 1 with 5 gave 87.6; the maps
# gain for ~15 rounds, then jitter by +-0.2 points without settling into a cycle.
SETTLING_PASSES = 20
SETTLING_TEST, SETTLING_PLACEMENT = 1.5, 2.0
# The settled map is checked against the warm-up's (the map before any landmark test) by their
# mean LMD, which reads no ground truth: the warm-up's is kept when it is lower by more than
# SETTLING_CHECK_MARGIN. On TOPKIDS pairs of two kids, both with parts glued where they touch, the
# rigid fits reach across the glued regions: on the dev pairs kid07 -> kid11 and kid04 -> kid12 the
# warm-up's maps are 98.2% and 96.7% exact, the settled ones 93.8% and 91.4%, and the warm-up's mean
# LMD is 12-13% lower. On the other dev pairs (kid05 -> kid09, kid01 -> kid03, kid03, kid07, kid09 and
# kid12 -> kid00, SCAPE mesh004 -> 027 and 006 -> 026, multi-resolution FAUST 001 -> 002 and
# 003 -> 004) the settled map is as exact or more, and its mean LMD at most 2.5% above the warm-up's.
SETTLING_CHECK_MARGIN = 0.05
# The same check after WARM_UP_CHECK iterations ends the iterations there, on shapes whose rigid
# fits have come near the target's vertices (_SamplingWatch.near_vertices): on shapes meshed apart
# the warm-up's map is a worse start for the refinement but often less distorted. In the run's
# direction the iteration map's mean LMD is then 11% above the warm-up's on kid04 -> kid12, 3-4% on
# kid07 -> kid11 and kid05 -> kid09, 6% below on kid01 -> kid03, between 20% below and 1.3% above on
# the 12 committed kidNN -> kid00 and 26-63% below on SCAPE (after one iteration it is still above
# on SCAPE mesh004 -> 027 and kid03 -> kid00, whose maps the iterations then improve).
WARM_UP_CHECK = 3
# Its margin there, half the settled map's: on pairs of two kids whose map after iteration 3 is 2.6-5%
# more distorted than the warm-up's (kid07 -> kid11, kid03 -> kid09, kid08 -> kid12, kid09 -> kid12,
# kid05 -> kid09), all but the last keep the warm-up's map after the settling anyway, and the last's
# settled map is 0.1 point more exact (98.9% against 98.8%); the 42 iterations and the settling are
# saved. Every committed pair reads at most 1.3% above (kid11 -> kid00), SCAPE, FAUST, multi-resolution
# FAUST and TOSCA at most 0.0.
EARLY_CHECK_MARGIN = 0.025
# Where the settled map is kept, DISTORTION_ROUNDS more settling rounds in which a landmark must also
# be locally undistorted: its LMD at most DISTORTED times the map's median. The rigid test passes
# regions that slid by a vertex or two where the skin stretches (multi-resolution FAUST's shoulders:
# wrong vertices' LMD median 0.16-0.20, right ones' 0.04, balls of 30 and 120); let go, they are placed
# again from their undistorted neighbours. The map of lowest mean LMD among the settled one and the
# rounds' is kept, so a pair whose rounds only add distortion keeps its settled map. Chosen on the
# settling's dev pairs: multi-resolution FAUST 001 -> 002 91.8 -> 94.6% exact, 003 -> 004 87.4 -> 89.2;
# SCAPE mesh004 -> 027 95.4 -> 96.0, 006 -> 026 unchanged; TOPKIDS kid07 -> kid00 unchanged. An
# absolute bound (0.1) lets go 35-41% of SCAPE's vertices, whose LMD runs higher, hence the median's multiple.
DISTORTION_ROUNDS = 12
DISTORTED = 2.5
# The rounds stop once this many in a row bring no lower mean LMD: where the settled map is already the
# least distorted (TOPKIDS kid07 -> kid00) twelve rounds cost 1.5 s of a 7 s run for the same map.
DISTORTION_PATIENCE = 3
# The one state after the last iteration, by the step that made it (its timings' key), as the
# progress line and the viewer name it; the first key present names it (the warm-up's map kept
# after the settling has both of the first two).
STEPS_AFTER_ITERATIONS = {"warm-up check": "warm-up map", "settling": "settled map", "refinement": "refined map"}


@dataclass(frozen=True)
class Stage:
    """A stage without iterations is starting ("descriptors", "operators", "eigenvectors", "geodesics",
    "initial map"; after the iterations "refinement"); `elapsed`: seconds since the run started."""

    name: str
    detail: str
    elapsed: float


@dataclass(frozen=True)
class Note:
    """Something about the inputs the user should know (a cache not used, a swap, a rescale)."""

    text: str
    elapsed: float


@dataclass(frozen=True)
class OperatorsReady:
    """Every operator the iterations need is computed (the eigenpairs too, when the run has a
    spectral step): preprocessing is over, the initial map and the iterations follow."""

    elapsed: float


@dataclass(frozen=True, eq=False)
class IterationState:
    """The map after one iteration (0: the initial SHOT map), in the caller's direction.

    correspondence: (n_source,) target vertex of each source vertex.
    filled: (n_source,) True where the target comes from the nearest matched vertex
        (only when the source has more vertices than the target).
    landmarks: (n_source,) True where the source vertex's pair is a landmark.
    lmd: (n_source,) the landmark test's value for each source vertex's pair: its LMD, or under
        the rigid test its fit residual in mean edge lengths (nan where not computed).
    timings: seconds of each step of this iteration.
    """

    iteration: int
    n_iterations: int
    correspondence: np.ndarray
    filled: np.ndarray
    landmarks: np.ndarray
    lmd: np.ndarray
    threshold: float | None
    timings: dict[str, float] = field(default_factory=dict)
    elapsed: float = 0.0

    @property
    def n_landmarks(self) -> int:
        return int(self.landmarks.sum())

    @property
    def after_iterations(self) -> str | None:
        """The name of the step after the last iteration that made this state ("settled map",
        "refined map"), None for the initial map and the iterations."""
        return next((label for step, label in STEPS_AFTER_ITERATIONS.items() if step in self.timings), None)

    @property
    def last_iteration(self) -> int:
        """The last iteration this state comes from: its own number, or for the state after the
        iterations the one before it."""
        return self.iteration - 1 if self.after_iterations else self.iteration

    @property
    def name(self) -> str:
        """What the state is called where it is shown: "iteration 12", "settled map", "refined map"."""
        return self.after_iterations or f"iteration {self.iteration}"


Event = Union[Stage, Note, OperatorsReady, IterationState]


def final_state(events: Iterable[Event], on_note: Callable[[str], None] | None = None) -> IterationState:
    """Run `events` (run_gem's) to the end and return the last IterationState; `on_note` gets each
    Note's text as it comes."""
    final = None
    for event in events:
        if isinstance(event, IterationState):
            final = event
        elif isinstance(event, Note) and on_note is not None:
            on_note(event.text)
    if final is None:
        raise ValueError("the events hold no IterationState")
    return final


def run_gem(source: Shape, target: Shape, params: GemParameters, *, identity_ground_truth: bool = False,
            start_map: np.ndarray | None = None,
            cancel: Callable[[], bool] | None = None) -> Iterator[Event]:
    """Run 2D-GEM, yielding Stages and Notes while preprocessing, OperatorsReady when it is over,
    then an IterationState per iteration.

    `cancel` is polled inside long steps; when it returns True the generator raises
    Cancelled (the last IterationState yielded is the last complete one).
    `identity_ground_truth` must be True for the "released-code" protocol.
    `start_map` (target per source vertex, -1 for none) replaces the SHOT initial map.
    """
    _check_arguments(source, target, params)
    clock = time.perf_counter()
    swapped = source.n_vertices > target.n_vertices
    shape_m, shape_n = (target, source) if swapped else (source, target)
    check_run(params, source.n_vertices, target.n_vertices, identity_ground_truth=identity_ground_truth,
              smaller_label=shape_m.mesh.label)
    require_memory(estimated_bytes(shape_m.n_vertices, shape_n.n_vertices, params),
                   f"2D-GEM with k = {params.k} on {shape_m.n_vertices} and {shape_n.n_vertices} vertices")
    if start_map is not None:
        start_map = _internal_start(np.asarray(start_map), source.n_vertices, target.n_vertices, swapped)

    def check_cancel() -> bool:
        return cancel is not None and cancel()

    def stage(name: str, detail: str) -> Stage:
        if check_cancel():
            raise Cancelled("cancelled")
        return Stage(name, detail, time.perf_counter() - clock)

    def note(text: str) -> Note:
        return Note(text, time.perf_counter() - clock)

    plan_m, plan_n = (preprocessing_plan(params, role) for role in ROLES)
    lmd_on = params.thresholds is not None
    rigid, spectral = plan_m.rigid_frame, plan_m.eigenpairs is not None
    for problem in dict.fromkeys(shape.cache_problem for shape in (source, target) if shape.cache_problem):
        yield note(problem)
    if swapped:
        yield note(f"the source has more vertices than the target: the target is matched into it and the "
                   f"{source.n_vertices - target.n_vertices} source vertices left over are filled by the "
                   "target of their nearest matched vertex")
    # The two shapes' operators are independent: they are computed side by side, and each
    # stage waits for its own results only.
    with SideBySide(check_cancel) as workers:
        planned = ((shape_m, plan_m), (shape_n, plan_n))
        if start_map is None:
            yield stage("descriptors", "SHOT descriptors")
            shot = [workers.submit(lambda cancel, shape=shape, plan=plan: shape.descriptors(
                *plan.descriptors, cancel=cancel)) for shape, plan in planned]
        # Before the eigensolver reads the adjacency; in compressed columns, as each 2-hop step reads them.
        two_ring_m, two_ring_n = shape_m.two_ring.tocsc(), shape_n.two_ring.tocsc()
        eigen = [workers.submit(lambda cancel, shape=shape, plan=plan: shape.eigenpairs(plan.eigenpairs, cancel=cancel))
                 for shape, plan in planned if plan.eigenpairs]
        # The larger balls first (n's on a tie), so that the smaller ones fill the other core at the end.
        wanted = sorted(((shape, plan) for shape, plan in planned[::-1] if plan.geodesic_balls),
                        key=lambda item: -item[1].geodesic_balls)
        balls = {plan.role: workers.submit(lambda cancel, shape=shape, size=plan.geodesic_balls:
                                           shape.geodesic_balls(size, cancel=cancel)) for shape, plan in wanted}
        mapping, initial_seconds = start_map, 0.0
        from . import kernels  # the compiled loops: started here, while the workers compute

        kernels.start()
        if start_map is None:
            descriptor_m, descriptor_n = (workers.result(future) for future in shot)
            # The initial map needs only the descriptors: it is computed here, beside the workers.
            started = time.perf_counter()
            mapping = _targets(greedy_lowrank(descriptor_n, descriptor_m.T, cancel=check_cancel))
            initial_seconds = time.perf_counter() - started
        yield stage("operators", "adjacency and strict 2-rings")
        if spectral:
            for role, future in zip(("source", "target"), eigen):
                shape = shape_m if role == "source" else shape_n
                yield stage("eigenvectors", f"{plan_m.eigenpairs} eigenvectors of the "
                                            f"{role if not swapped else _other(role)} ({shape.n_vertices} vertices)")
                workers.result(future)
            values_n, vectors_n = shape_n.eigenpairs(plan_n.eigenpairs)
            values_m, vectors_m = shape_m.eigenpairs(plan_m.eigenpairs)
            weights = filter_weights(values_n, values_m, params.e)
        if lmd_on:
            target_scale = lmd_scale(shape_m, shape_n)
            if target_scale != 1.0:
                yield note(f"the shapes' sizes differ {max(target_scale, 1 / target_scale):.4g}-fold: "
                           "target distances are rescaled to the source's size for the LMD")
            yield stage("geodesics", "local geodesic distances")
            if rigid:
                frame = RigidFrame(shape_m.mesh, shape_n.mesh, workers.result(balls["m"]))
            else:
                balls_n, balls_m = workers.result(balls["n"]), workers.result(balls["m"])
                areas_m = shape_m.vertex_areas
    yield OperatorsReady(time.perf_counter() - clock)
    output = _Output(shape_m, shape_n, swapped, params.two_hop_rounds + params.iterations, clock)

    yield stage("initial map", "greedy matching of SHOT descriptors" if start_map is None else "the given start map")
    n_m = shape_m.n_vertices
    state = output.state(0, mapping, np.zeros(n_m, dtype=bool), np.full(n_m, np.nan), None,
                         {"initial map": initial_seconds})
    yield state

    all_landmarks, no_test = np.ones(n_m, dtype=bool), np.full(n_m, np.nan)
    tie_positions = None
    if params.two_hop_ties == "nearest":
        tie_positions = shape_n.mesh.vertices / shape_n.mesh.mean_edge_length
        if start_map is None:  # what the 2-hop step starts from (state 0 shows the whole greedy map)
            mapping = without_zero_scores(mapping, descriptor_n, descriptor_m)
    warm_up = _Recurrence(clock)
    for round_ in range(1, params.two_hop_rounds + 1):
        started = time.perf_counter()
        mapping = two_hop_step(two_ring_n, two_ring_m, mapping, cancel=check_cancel, positions_n=tie_positions)
        state = output.state(round_, mapping, all_landmarks, no_test, None, {"2-hop": time.perf_counter() - started})
        yield state
        # A round is a function of the map it starts from (SCAPE's settle into a cycle of
        # period 2 after ~50 of the 60 rounds).
        if warm_up.returns(state, mapping):
            for state, mapping in warm_up.continued(round_, params.two_hop_rounds):
                yield state
            break

    # The map before any landmark test: the refinement's start where its own result is mirrored,
    # and what the settled map is checked against.
    warm_up_state, warm_up_mapping = state, mapping
    checks = rigid and params.rigid_passes and params.two_hop_rounds  # the check against the warm-up's map may come
    beside = contextlib.ExitStack()  # the pool of check_beside's task, closed once its result is read
    warm_up_task = None  # (pool, its task computing the warm-up map's mean LMD)

    def check_beside() -> None:
        """Start computing the check's balls and the warm-up map's mean LMD (once), beside the
        iterations, whose rigid re-placements run on one core."""
        nonlocal warm_up_task
        if warm_up_task is None:
            side = beside.enter_context(SideBySide(check_cancel))
            warm_up_task = side, side.submit(lambda cancel: _mean_distortion(shape_m, shape_n, warm_up_mapping,
                                                                             params, cancel))
    read_distortion: list = []  # [map, its LMD per source vertex] of the last map `distortion` read

    def distortion(mapping: np.ndarray) -> np.ndarray:
        """`_distortion` of `mapping`; the last map read is not read again (the settled map: the check's,
        then the distortion rounds' first)."""
        if not read_distortion or not np.array_equal(read_distortion[0], mapping):
            read_distortion[:] = [mapping.copy(), _distortion(shape_m, shape_n, mapping, params, check_cancel)]
        return read_distortion[1]

    half_edges_n = HalfEdges(shape_n.mesh.faces, shape_n.n_vertices) if plan_n.half_edges else None
    last_threshold = _Recurrence(clock)  # the iterations once the threshold stops changing
    refined_basis = plan_m.may_need("surface_basis")  # the refinement's: the plan says whether it may come
    watch = (_SamplingWatch(params.refinement, min(SAMPLING_CHECK, params.iterations))
             if refined_basis is not None else None)

    def refinement(state: IterationState, mapping: np.ndarray, iteration: int) -> list[Event]:
        """The refinement's stage and state when the sampling watch finds, after `iteration`, that
        the map's local fits land between target vertices."""
        gap = watch.sampled_apart(iteration, lambda: frame.sampling_gap(mapping, params.rigid_neighbours,
                                                                         cancel=check_cancel))
        if gap is None:
            return []
        beside.close()  # the refinement's eigensolver uses every core
        return [stage("refinement", f"the local fits land {gap:.2f} edge lengths from the nearest target vertex "
                                    "(median): the shapes are sampled apart, the map is refined"),
                refined_state(source, target, state, params, refined_basis.size, clock, check_cancel,
                              before_landmarks=np.asarray(warm_up_state.correspondence))]

    def rigid_landmarks(mapping: np.ndarray, threshold: float, on_image: bool = False
                        ) -> tuple[np.ndarray, np.ndarray, int]:
        """The rigid landmark test: (fit residuals, landmarks, the map's winding); `on_image`: a
        landmark's own image must also be where its neighbours carry it."""
        if on_image:
            lmd, lands = frame.residuals_and_landing(mapping, params.rigid_neighbours, cancel=check_cancel)
        else:
            lmd, lands = frame.residuals(mapping, params.rigid_neighbours, cancel=check_cancel), True
        winding, folded = frame.folds(mapping)
        return lmd, (lmd < threshold) & ~folded & lands, winding

    def replaced(mapping: np.ndarray, landmarks: np.ndarray, threshold: float, winding: int,
                 timings: dict[str, float], let_go: np.ndarray | None = None) -> np.ndarray:
        """The rigid re-placement of the non-landmarks, then the face propagation where it applies;
        `let_go`: vertices re-placed even where the map keeps all their edges."""
        if params.rigid_passes and rigid and not landmarks.all() and landmarks.any():
            started = time.perf_counter()
            kept = keeps_every_edge(shape_m.adjacency, shape_n.adjacency, mapping) & ~landmarks
            if let_go is not None:
                kept &= ~let_go
            mapping = rigid_replacement(frame, mapping, landmarks, kept, params, threshold, winding, check_cancel)
            timings["rigid re-placement"] = time.perf_counter() - started
        if half_edges_n is not None:
            started = time.perf_counter()
            mapping = propagate_faces(shape_m.mesh.faces, half_edges_n, mapping, shape_n.mesh.vertices,
                                      params.face_propagation)
            timings["face propagation"] = time.perf_counter() - started
        return mapping

    def settled(state: IterationState, mapping: np.ndarray) -> list[Event]:
        """The last map settled: up to SETTLING_PASSES rounds of the rigid test (with `on_image`)
        and re-placement without the 2-hop step, at thresholds SETTLING_TEST and SETTLING_PLACEMENT
        times the last iteration's, until the map stops changing; one more state. A round is a
        function of the map it starts from: once a map comes back (a fixed point, or TOPKIDS's
        cycles of a few rounds) the map SETTLING_PASSES rounds would give is read off the cycle."""
        last = params.threshold(params.iterations)
        threshold = SETTLING_TEST * last
        timings = {}
        started = time.perf_counter()
        rounds = _Recurrence(clock)
        for _ in range(SETTLING_PASSES):
            lmd, landmarks, winding = rigid_landmarks(mapping, threshold, on_image=True)
            if rounds.returns((lmd, landmarks), mapping):
                mapping = rounds.step(SETTLING_PASSES)[1]
                break
            mapping = replaced(mapping, landmarks, SETTLING_PLACEMENT * last, winding, {})
        lmd, landmarks = rounds.step(SETTLING_PASSES - 1)[0]  # the test of the map before the last round
        timings["settling"] = time.perf_counter() - started
        events: list[Event] = [stage("settling", "the last map's landmarks re-placed without the 2-hop step")]
        kept = warm_up_kept(state.iteration + 1, mapping, "the settled map", SETTLING_CHECK_MARGIN, timings, timings)
        if kept:
            return events + kept
        if checks:
            started = time.perf_counter()
            undistorted = least_distorted(mapping, threshold, SETTLING_PLACEMENT * last)
            if not np.array_equal(undistorted, mapping):
                mapping = undistorted
                lmd, landmarks, _ = rigid_landmarks(mapping, threshold, on_image=True)
            timings["distortion rounds"] = time.perf_counter() - started
        return events + [output.state(state.iteration + 1, mapping, landmarks, lmd, threshold, timings,
                                      n_iterations=state.iteration + 1)]

    def least_distorted(mapping: np.ndarray, threshold: float, placement: float) -> np.ndarray:
        """Up to DISTORTION_ROUNDS settling rounds whose landmarks must also have an LMD within
        DISTORTED times the map's median (the others let go and re-placed), until DISTORTION_PATIENCE
        rounds in a row bring no lower mean LMD; of `mapping` and their maps the one of lowest mean
        LMD (the first of equals)."""
        best, lowest, since = mapping, np.inf, 0
        for round_ in range(DISTORTION_ROUNDS + 1):
            lmd = distortion(mapping)
            mean = float(np.nanmean(lmd))
            if mean < lowest:
                best, lowest, since = mapping.copy(), mean, 0  # a copy: the face propagation writes into its map
            else:
                since += 1
            if round_ == DISTORTION_ROUNDS or since == DISTORTION_PATIENCE:
                break
            _, landmarks, winding = rigid_landmarks(mapping, threshold, on_image=True)
            with np.errstate(invalid="ignore"):  # nan (unmapped): not distorted, not a landmark either way
                distorted = lmd > DISTORTED * np.nanmedian(lmd)
            mapping = replaced(mapping, landmarks & ~distorted, placement, winding, {}, let_go=distorted)
        return best

    def warm_up_kept(iteration: int, mapping: np.ndarray, what: str, margin: float, timings: dict[str, float],
                     kept_timings: dict[str, float]) -> list[Event] | None:
        """Where the warm-up's map is less distorted than `mapping` (`what`) by more than `margin` of
        the mean LMD: a note and the warm-up's map as the final state
        (numbered `iteration`, timed in `kept_timings`), with the settling test's landmarks.
        Otherwise None, and the check is timed in `timings`."""
        if not checks:  # no warm-up: its map would be the initial one
            return None
        started = time.perf_counter()
        check_beside()
        side, task = warm_up_task
        before = side.result(task)
        beside.close()
        after = float(np.nanmean(distortion(mapping)))
        if before >= (1 - margin) * after:
            timings["LMD check"] = time.perf_counter() - started
            return None
        threshold = SETTLING_TEST * params.threshold(params.iterations)
        lmd, landmarks, _ = rigid_landmarks(warm_up_mapping, threshold, on_image=True)
        kept_timings["warm-up check"] = time.perf_counter() - started
        return [note(f"the warm-up's map is kept: its mean LMD ({before:.4f}) is more than "
                     f"{margin:.1%} below {what}'s ({after:.4f})"),
                output.state(iteration, warm_up_mapping, landmarks, lmd, threshold, kept_timings,
                             n_iterations=iteration)]

    with beside:
        winding = 1  # the rigid test's reading of which way the map's faces turn (rigid.py, folds)
        for iteration in range(1, params.iterations + 1):
            timings = {}
            started = time.perf_counter()
            mapping = two_hop_step(two_ring_n, two_ring_m, mapping, cancel=check_cancel, positions_n=tie_positions)
            timings["2-hop"] = time.perf_counter() - started
            if check_cancel():
                raise Cancelled("cancelled")

            threshold = params.threshold(iteration)
            if lmd_on:
                started = time.perf_counter()
                if rigid:
                    lmd, landmarks, winding = rigid_landmarks(mapping, threshold)
                else:
                    lmd = local_mapping_distortion(balls_m, balls_n, areas_m, mapping, target_scale=target_scale,
                                                   released_code=params.protocol == "released-code")
                    landmarks = lmd < threshold
                timings["rigid test" if rigid else "LMD"] = time.perf_counter() - started
                if check_cancel():
                    raise Cancelled("cancelled")
            else:
                lmd, landmarks = no_test, all_landmarks

            if spectral and not landmarks.all() and landmarks.any():
                started = time.perf_counter()
                mapping = spectral_update(vectors_n, vectors_m, weights, mapping, landmarks, cancel=check_cancel)
                timings["spectral"] = time.perf_counter() - started
            mapping = replaced(mapping, landmarks, threshold, winding, timings)
            kept = None
            if checks and iteration == WARM_UP_CHECK < params.iterations and (watch is None or watch.near_vertices):
                kept = warm_up_kept(params.two_hop_rounds + iteration + 1, mapping, f"iteration {iteration}'s map",
                                    EARLY_CHECK_MARGIN, timings, {})
            state = output.state(params.two_hop_rounds + iteration, mapping, landmarks, lmd, threshold, timings)
            yield state
            if kept:  # the later iterations and the settling would start from a map more distorted than the warm-up's
                yield from kept
                return
            if watch is not None:
                refined = refinement(state, mapping, iteration)
                yield from refined
                if refined:  # more iterations would not make a map between surfaces sampled apart exact
                    return
            if checks and (watch is None or watch.near_vertices):  # the check will come: its work starts
                check_beside()
            # Once the threshold stops changing, an iteration is a function of the map it starts
            # from (TOPKIDS settles into a cycle of period 2, FAUST's maps after the face
            # propagation into a fixed point).
            if (params.thresholds is None or iteration >= len(params.thresholds)) and \
                    last_threshold.returns(state, mapping):
                for state, mapping in last_threshold.continued(params.two_hop_rounds + iteration,
                                                               params.two_hop_rounds + params.iterations):
                    yield state
                if watch is not None and iteration < watch.last:  # checked on the cycle's last map
                    refined = refinement(state, mapping, watch.last)
                    yield from refined
                    if refined:
                        return
                break
        if rigid and params.rigid_passes:
            yield from settled(state, mapping)


def refined_state(source: Shape, target: Shape, final: IterationState, params: GemParameters, basis_size: int,
                  clock: float, cancel: Callable[[], bool] | None = None,
                  before_landmarks: np.ndarray | None = None) -> IterationState:
    """The final map refined with the landmarks it holds (refine.py) in bases of `basis_size`
    functions, in the caller's direction, many-to-one: numbered one after the last iteration.
    `before_landmarks` (the caller's direction): refine.refined_map's start where its result is
    mirrored in part."""
    started = time.perf_counter()
    with SideBySide(cancel or (lambda: False)) as workers:
        bases = [workers.submit(lambda cancel, shape=shape: shape.surface_basis(basis_size, cancel=cancel))
                 for shape in (source, target)]
        balls = workers.submit(lambda cancel: source.geodesic_balls(params.rigid_ball, cancel=cancel))
        frame = RigidFrame(source.mesh, target.mesh, workers.result(balls))

        def computed_bases() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            (basis_m, mass_m), (basis_n, _) = (workers.result(future) for future in bases)
            return basis_m, mass_m, basis_n

        mapping, held = refined_map(frame, source.mesh, target.mesh, computed_bases, target.adjacency,
                                    np.asarray(final.correspondence), final.landmarks & ~final.filled, cancel,
                                    before_landmarks)
    mapping.setflags(write=False)
    no_fill = np.zeros(len(mapping), dtype=bool)
    no_fill.setflags(write=False)
    held.setflags(write=False)
    return IterationState(final.iteration + 1, final.iteration + 1, mapping, no_fill, held, final.lmd,
                          None, {"refinement": time.perf_counter() - started}, time.perf_counter() - clock)


class _SamplingWatch:
    """When the map is found to land between target vertices (the shapes sampled apart): after
    iteration `last` where the gap is above `bound`, or earlier where it stays level well above
    it (SAMPLING_EARLIEST, SAMPLING_LEVEL, SAMPLING_STALL, SAMPLING_MARGIN)."""

    def __init__(self, bound: float, last: int):
        self.bound, self.last = bound, last
        self.lowest: list[float] = []  # the lowest gap up to each iteration read, from the first
        self.watching = True

    @property
    def near_vertices(self) -> bool:
        """The gap has come near the bound, as it does where the shapes share their sampling
        (after one iteration: TOPKIDS 0.01-0.08, SCAPE mesh004 -> 027 0.26, multi-resolution FAUST
        0.17; FAUST_r 0.45, TOSCA_r 0.59)."""
        return not self.watching

    def sampled_apart(self, iteration: int, gap: Callable[[], float]) -> float | None:
        """The gap (`gap()` computes it) when the map is to be refined after `iteration`, else None."""
        if iteration > self.last:
            return None
        if iteration == self.last:
            value = gap()
            return value if value > self.bound else None
        if not self.watching:
            return None
        value = gap()
        if value <= self.bound + SAMPLING_MARGIN:
            self.watching = False  # near the bound: decided after `last`, as the level cannot tell
            return None
        self.lowest.append(min(value, self.lowest[-1]) if self.lowest else value)
        level = (len(self.lowest) > SAMPLING_LEVEL
                 and self.lowest[-1] > self.lowest[-1 - SAMPLING_LEVEL] - SAMPLING_STALL)
        return value if iteration >= SAMPLING_EARLIEST and level else None


class _Recurrence:
    """The steps of a stretch each of which is a function of the map it starts from: once a map
    comes back (a fixed point, or a cycle), every later step repeats the cycle, so its results
    are read off the steps remembered instead of being recomputed."""

    def __init__(self, clock: float):
        self._clock = clock
        self._steps: list[tuple[object, np.ndarray]] = []
        self._step_of_digest: dict[bytes, int] = {}
        self._first: int | None = None

    def returns(self, item: object, mapping: np.ndarray) -> bool:
        """Remembers a step's map and what came with it; True when the map is that of an earlier step."""
        digest = hashlib.blake2b(np.ascontiguousarray(mapping).tobytes(), digest_size=16).digest()
        earlier = self._step_of_digest.setdefault(digest, len(self._steps))
        self._steps.append((item, mapping))
        if earlier < len(self._steps) - 1 and np.array_equal(self._steps[earlier][1], mapping):
            self._first = earlier
        return self._first is not None

    def step(self, index: int) -> tuple[object, np.ndarray]:
        """(item, map) of step `index` (0: the first remembered), past the last one by the cycle."""
        if index < len(self._steps):
            return self._steps[index]
        period = len(self._steps) - 1 - self._first
        return self._steps[self._first + (index - self._first) % period]

    def continued(self, done: int, last: int) -> Iterator[tuple[IterationState, np.ndarray]]:
        """The states (numbered `done` + 1 .. `last`) and maps of the steps after the one that returned,
        the last remembered step being state `done`."""
        current = len(self._steps) - 1
        for later in range(done + 1, last + 1):
            state, mapping = self.step(current + later - done)
            yield replace(state, iteration=later, timings={}, elapsed=time.perf_counter() - self._clock), mapping


def _distortion(shape_m: Shape, shape_n: Shape, mapping: np.ndarray, params: GemParameters,
                cancel: Callable[[], bool]) -> np.ndarray:
    """The map's LMD per source vertex, with the parameters' ball sizes."""
    return map_distortion(shape_m, shape_n, mapping, params.source_ball, params.target_ball, cancel=cancel)


def _mean_distortion(shape_m: Shape, shape_n: Shape, mapping: np.ndarray, params: GemParameters,
                     cancel: Callable[[], bool]) -> float:
    """The map's mean LMD over the source vertices, with the parameters' ball sizes."""
    return float(np.nanmean(_distortion(shape_m, shape_n, mapping, params, cancel)))


def keeps_every_edge(adjacency_m: sp.csr_matrix, adjacency_n: sp.csr_matrix, mapping: np.ndarray) -> np.ndarray:
    """Per source vertex: the map carries each of its edges onto an edge of the target."""
    rows = np.repeat(np.arange(len(mapping)), np.diff(adjacency_m.indptr))
    carried = np.asarray(adjacency_n[mapping[rows], mapping[adjacency_m.indices]]).ravel() > 0
    return np.bincount(rows, weights=~carried, minlength=len(mapping)) == 0


def rigid_replacement(frame: RigidFrame, mapping: np.ndarray, landmarks: np.ndarray, kept: np.ndarray,
                      params: GemParameters, threshold: float, winding: int,
                      cancel: Callable[[], bool] | None = None) -> np.ndarray:
    """Up to `params.rigid_passes` passes of RigidFrame.replace: the first anchored on the
    landmarks, each next one also on the vertices the previous passes placed surely, so that
    each pass reaches a ring further into a patch the landmark test refused; they stop when
    a pass adds no anchor. The `kept` vertices stay where they are without anchoring: a
    vertex whose every edge lands on an edge is right on a shape of the same triangulation
    (FAUST, TOSCA), even where the skin stretches too much for a rigid fit, and a slid patch
    loses that property from its border inwards as the right region grows into it."""
    anchors, fits = landmarks, None
    for _ in range(params.rigid_passes):
        mapping, sure, fits = frame.replace(mapping, anchors, kept, params.rigid_neighbours, threshold,
                                            cancel=cancel, reuse=fits, winding=winding)
        if not (sure & ~anchors).any():
            break
        anchors = anchors | sure
    return mapping


def _check_arguments(source, target, params) -> None:
    """Say what run_gem expected, rather than fail inside it."""
    for role, shape in (("source", source), ("target", target)):
        if not isinstance(shape, Shape):
            hint = f" (wrap it: Shape({role}))" if isinstance(shape, Mesh) else ""
            raise ParameterError(f"run_gem needs the {role} as a Shape, got {type(shape).__name__}{hint}")
        require_area(shape.mesh)
    if not isinstance(params, GemParameters):
        hint = " (GemParameters.from_dict(params))" if isinstance(params, dict) else " (e.g. GemParameters())"
        raise ParameterError(f"run_gem needs GemParameters, got {type(params).__name__}{hint}")


def _other(role: str) -> str:
    return "target" if role == "source" else "source"


def check_run(params: GemParameters, n_source: int, n_target: int, *, identity_ground_truth: bool = False,
              smaller_label: str = "the smaller mesh") -> None:
    """Raise ParameterError if these parameters cannot run on meshes of these sizes
    (what `run_gem` checks first; the app calls it before offering Run)."""
    params.validate()
    smaller = min(n_source, n_target)
    problem = eigenvector_problem(params.k, smaller, smaller_label) if params.spectral_step else None
    if problem is None and params.protocol == "released-code":
        problem = released_code_problem(identity_ground_truth, n_source, n_target)
    if problem is not None:
        raise ParameterError(problem)


def _internal_start(start_map: np.ndarray, n_source: int, n_target: int, swapped: bool) -> np.ndarray:
    """The start map as M -> N (-1: no image), whichever shape is M."""
    if start_map.shape != (n_source,) or not np.issubdtype(start_map.dtype, np.integer):
        raise ParameterError(f"a start map needs one target index per source vertex ({n_source}), "
                             f"got {start_map.dtype} {start_map.shape}")
    if start_map.size and (start_map.min() < -1 or start_map.max() >= n_target):
        raise ParameterError(f"the start map refers to target vertices outside 0..{n_target - 1}")
    if not swapped:
        return start_map.astype(np.int64)
    internal = np.full(n_target, -1, dtype=np.int64)
    sources = np.flatnonzero(start_map >= 0)[::-1]  # reversed: the lowest source index wins
    internal[start_map[sources]] = sources
    return internal


def _targets(row_of_col: np.ndarray) -> np.ndarray:
    if (row_of_col < 0).any():
        raise AssertionError("every vertex of the smaller shape must be matched")
    return row_of_col


def two_hop_step(two_ring_n: sp.spmatrix, two_ring_m: sp.spmatrix, mapping: np.ndarray,
                 cancel: Callable[[], bool] | None = None, positions_n: np.ndarray | None = None) -> np.ndarray:
    """One round of the 2-hop algorithm: greedy(W2_N P W2_M).

    Ties of witness counts go by vertex index (the reference), or, given the target's
    `positions_n` (in mean edge lengths), to the target vertex nearest to where the column
    points (the distance, in single precision), and the columns left with no
    witness take the free target nearest to that point. A column points at its image, or
    without one (-1: a partial map) at the mean image of its mapped 2-ring: nothing then
    depends on the target's vertex order but exact ties of distance, which go by index."""
    from .kernels import two_hop_scores  # numba: loaded only where it runs

    n_n = two_ring_n.shape[0]
    mapped = mapping >= 0
    ring_n, ring_m = sp.csc_matrix(two_ring_n), sp.csc_matrix(two_ring_m)  # no copy when given so
    # Straight to the compressed columns the greedy reads, without scipy's product and its transpose;
    # a range of columns per worker, side by side (each column is scored alone: the same entries).
    images = np.ascontiguousarray(mapping, dtype=np.int64)
    bounds = np.linspace(0, len(mapping), WORKERS + 1).astype(np.int64)
    indptrs, rows, counts = zip(*ordered_map(lambda part: two_hop_scores(
        ring_n.indptr, ring_n.indices, ring_m.indptr, ring_m.indices, images, n_n, bounds[part], bounds[part + 1]),
        range(WORKERS)))
    offsets = np.cumsum([0] + [len(part) for part in rows])
    scores = (np.concatenate([[0]] + [indptr[1:] + offset for indptr, offset in zip(indptrs, offsets)]),
              np.concatenate(rows), np.concatenate(counts))
    shape = (n_n, len(mapping))
    if positions_n is None:
        return _targets(greedy_levels(*scores, shape, cancel))

    pointed = np.where(mapped[:, None], positions_n[np.maximum(mapping, 0)], 0.0)
    if not mapped.all():
        ring_images = two_ring_m @ mapped.astype(np.float64)
        sums = two_ring_m @ pointed
        pointed[~mapped] = sums[~mapped] / np.maximum(ring_images[~mapped], 1.0)[:, None]
        points = mapped | (ring_images > 0)
    else:
        points = mapped

    coordinates_n, coordinates_pointed = np.ascontiguousarray(positions_n.T), np.ascontiguousarray(pointed.T)

    def distance(rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        # Squared (the same order), one coordinate at a time: half the time of gathering rows of
        # 3; summed as (x^2 + z^2) + y^2, the order numpy's einsum summed them in before, so that
        # no tie changes.
        squares = []
        for axis in range(3):
            offset = coordinates_n[axis][rows] - coordinates_pointed[axis][cols]
            squares.append(offset * offset)
        squared = (squares[0] + squares[2]) + squares[1]
        squared[~points[cols]] = np.inf
        return squared

    row_of_col = greedy_levels(*scores, shape, cancel, tie_key=distance, pair_zeros=False)
    col_of_row = np.full(n_n, -1, dtype=np.int64)
    col_of_row[row_of_col[row_of_col >= 0]] = np.flatnonzero(row_of_col >= 0)
    # A column pointing nowhere (an unmapped vertex among unmapped ones) that is left over
    # takes a free target in index order, as in the reference.
    nowhere = (row_of_col < 0) & ~points
    row_of_col[nowhere] = n_n  # set aside while the others are filled
    fill_nearest_free(row_of_col, col_of_row, pointed, positions_n)
    row_of_col[nowhere] = np.flatnonzero(col_of_row < 0)[:nowhere.sum()]
    return _targets(row_of_col)


def without_zero_scores(mapping: np.ndarray, descriptor_n: np.ndarray, descriptor_m: np.ndarray) -> np.ndarray:
    """The SHOT map with -1 where a source vertex's match scores 0: the greedy pairs those
    last, in index order, which is no evidence (for the nearest-image ties)."""
    left, right = exact_factors(descriptor_n, descriptor_m.T)  # the greedy's own integer scores
    return np.where(np.einsum("ij,ji->i", left[mapping], right) > 0, mapping, -1)


def filter_weights(values_n: np.ndarray, values_m: np.ndarray, e: float) -> np.ndarray:
    """The 2D filter w(l_i, m_j) = 1 / ((l_i^e - m_j^e)^2 + 1), (k target values) x (k source values).

    The Laplacian is positive semi-definite: eigenvalues a rounding error below zero are
    taken as zero, so that a fractional e stays defined."""
    target_powers = np.maximum(values_n, 0.0) ** e
    source_powers = np.maximum(values_m, 0.0) ** e
    with np.errstate(over="ignore"):  # e near 1000: a square beyond float64 is inf, its weight exactly 0
        return 1.0 / ((target_powers[:, None] - source_powers[None, :]) ** 2 + 1.0)


def spectral_update(vectors_n: np.ndarray, vectors_m: np.ndarray, filter_2d: np.ndarray, mapping: np.ndarray,
                    landmarks: np.ndarray, cancel: Callable[[], bool] | None = None) -> np.ndarray:
    """Re-match the non-landmarks through the filtered spectrum of the landmark pairs (eqs. 9, 10)."""
    landmark_sources = np.flatnonzero(landmarks)
    others = np.flatnonzero(~landmarks)
    used = np.zeros(len(vectors_n), dtype=bool)
    used[mapping[landmark_sources]] = True
    free_targets = np.flatnonzero(~used)
    spectrum = filter_2d * (vectors_n[mapping[landmark_sources]].T @ vectors_m[landmark_sources])
    if cancel is not None and cancel():
        raise Cancelled("cancelled")
    row_of_col = greedy_lowrank(vectors_n[free_targets], spectrum @ vectors_m[others].T, cancel=cancel)
    updated = mapping.copy()
    updated[others] = free_targets[_targets(row_of_col)]
    return updated


class _Output:
    """Turns the internal map M -> N into IterationStates in the caller's direction."""

    def __init__(self, shape_m: Shape, shape_n: Shape, swapped: bool, n_iterations: int, clock: float):
        self.swapped = swapped
        self.n_iterations = n_iterations
        self.clock = clock
        if swapped:
            self.graph = edge_graph(shape_n.mesh)

    def state(self, iteration: int, mapping: np.ndarray, landmarks: np.ndarray, lmd: np.ndarray,
              threshold: float | None, timings: dict[str, float], n_iterations: int | None = None
              ) -> IterationState:
        if not self.swapped:
            correspondence, filled = mapping.copy(), np.zeros(len(mapping), dtype=bool)
            landmarks_out, lmd_out = landmarks.copy(), lmd.copy()
        else:
            correspondence, filled, landmarks_out, lmd_out = self._invert(mapping, landmarks, lmd)
        for array in (correspondence, filled, landmarks_out, lmd_out):
            array.setflags(write=False)
        return IterationState(iteration, n_iterations or self.n_iterations, correspondence, filled, landmarks_out, lmd_out,
                              threshold, timings, time.perf_counter() - self.clock)

    def _invert(self, mapping, landmarks, lmd):
        n_source = self.graph.shape[0]
        mapped = np.flatnonzero(mapping >= 0)
        correspondence = np.full(n_source, -1, dtype=np.int64)
        correspondence[mapping[mapped]] = mapped
        landmarks_out = np.zeros(n_source, dtype=bool)
        landmarks_out[mapping[mapped]] = landmarks[mapped]
        lmd_out = np.full(n_source, np.nan)
        lmd_out[mapping[mapped]] = lmd[mapped]
        filled = correspondence < 0
        matched = np.flatnonzero(~filled)
        if len(matched):
            _, _, nearest = dijkstra(self.graph, directed=False, indices=matched, min_only=True,
                                     return_predecessors=True)
            reachable = filled & (nearest >= 0)
            correspondence[reachable] = correspondence[nearest[reachable]]
        # A component with no matched vertex at all: take the first target vertex, flagged.
        correspondence[correspondence < 0] = 0
        return correspondence, filled, landmarks_out, lmd_out
