"""Which operators a 2D-GEM run needs of each shape, and the memory they take: the one answer
run_gem, the memory guard, gem-batch's shape tasks and gem-bench read."""

from __future__ import annotations

from dataclasses import dataclass

from .params import GemParameters
from .refine import K_END
from .shape import Shape

# "m": the shape 2D-GEM maps from (the one with fewer vertices, the caller's source unless the
# source has more vertices than the target); "n": the shape it maps into.
ROLES = ("m", "n")
SWAPPED = "the caller's source has more vertices than its target (this shape is then that source)"


@dataclass(frozen=True)
class Later:
    """An operator a run may need once it has started, and what decides it: something the
    parameters alone do not say (the pair's sizes, the final map)."""

    operator: str  # the Shape method (or engine function) that computes it
    size: int | None
    reason: str


@dataclass(frozen=True)
class PreprocessingPlan:
    """What one shape needs before the iterations (None or False: not needed) and what it may need later."""

    role: str
    descriptors: tuple[float, int, int]  # SHOT (radius, bins, min neighbours): the initial map, unless a start map is given
    two_ring: bool  # the 2-hop step's strict 2-rings: every run
    eigenpairs: int | None  # k: the spectral update's
    geodesic_balls: int | None  # vertices per ball: the LMD's (source_ball on m, target_ball on n) or the rigid fits' (m)
    vertex_areas: bool  # the LMD's weights (m)
    rigid_frame: bool  # m's balls indexed for the rigid fits, with n's positions and normals (rigid.RigidFrame)
    half_edges: bool  # n's, for the face propagation
    later: tuple[Later, ...]

    def may_need(self, operator: str) -> Later | None:
        """The entry of `later` for `operator`, or None when the run never needs it."""
        return next((later for later in self.later if later.operator == operator), None)


def preprocessing_plan(params: GemParameters, role: str) -> PreprocessingPlan:
    """The operators shape `role` ("m" or "n", see ROLES) of a run with `params` needs."""
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    on_m = role == "m"
    lmd = params.thresholds is not None and params.landmark_test == "lmd"
    rigid = params.thresholds is not None and params.landmark_test == "rigid"
    if lmd:
        balls = params.source_ball if on_m else params.target_ball
    else:
        balls = params.rigid_ball if rigid and on_m else None
    later = []
    if not on_m:
        later.append(Later("edge_graph", None, f"to fill the source vertices left over, when {SWAPPED}"))
    if rigid and params.refinement:
        refined = (f"the refinement, if the map's rigid fits land more than {params.refinement:g} edge lengths (median) "
                   "from the nearest target vertex (shapes sampled apart): known after the first rigid iterations "
                   "(gem.SAMPLING_CHECK)")
        later.append(Later("surface_basis", K_END, refined))
        if not on_m:  # m's own balls are the ones the refinement reads when m is the caller's source
            later.append(Later("geodesic_balls", params.rigid_ball, f"{refined}, on the caller's source, when {SWAPPED}"))
    if rigid and params.rigid_passes:
        checked = ("the settled map's check against the warm-up's (gem.SETTLING_CHECK_MARGIN): on pairs that are not "
                   "refined, from the first iteration whose rigid fits land near the target's vertices")
        later.append(Later("geodesic_balls", params.source_ball if on_m else params.target_ball, checked))
        if on_m:
            later.append(Later("vertex_areas", None, checked))
    return PreprocessingPlan(
        role=role, descriptors=(params.shot_radius, params.shot_bins, params.shot_min_neighbors), two_ring=True,
        eigenpairs=params.k if params.spectral_step else None, geodesic_balls=balls, vertex_areas=lmd and on_m,
        rigid_frame=rigid and on_m, half_edges=bool(params.face_propagation) and not on_m, later=tuple(later))


def prepare(shape: Shape, plan: PreprocessingPlan) -> None:
    """Compute, one after the other, the operators of `plan` that are `shape`'s own (the rigid frame
    and the half edges are the pair's: run_gem makes them)."""
    shape.descriptors(*plan.descriptors)
    if plan.two_ring:
        shape.two_ring
    if plan.eigenpairs:
        shape.eigenpairs(plan.eigenpairs)
    if plan.geodesic_balls:
        shape.geodesic_balls(plan.geodesic_balls)
    if plan.vertex_areas:
        shape.vertex_areas


def estimated_bytes(n_m: int, n_n: int, params: GemParameters) -> float:
    """Peak memory of a run, from what each step keeps per vertex (all linear in n: no step
    holds an n x n matrix): what the two shapes' plans need, held throughout, plus the larger of
    the iterations' 2-hop scores and greedy candidates and what the plans may need after them
    (the refinement), plus the largest workspace."""
    from .geodesics import batch_workspace_bytes
    from .matching import BLOCK_BYTES, WORKSPACE_BYTES
    from .workers import WORKERS

    held, iterations, after = 0.0, (2400 + 512) * max(n_m, n_n), 0.0  # 2-hop scores: ~150 per column
    # Workspaces that are never held at once: the geodesic balls' batches (WORKERS per shape, the
    # shapes side by side) while preprocessing, the greedy's later, the later balls' batches.
    batches, later_batches = 0.0, 0.0
    for role, n in zip(ROLES, (n_m, n_n)):
        plan = preprocessing_plan(params, role)
        held += 8 * 32 * (plan.descriptors[1] + 1) * n
        if plan.eigenpairs:
            held += _eigensolver_bytes(plan.eigenpairs, n)
        if plan.rigid_frame:
            held += _rigid_frame_bytes(n_m, n_n, params)
        elif plan.geodesic_balls:
            held += 16 * plan.geodesic_balls * n
        if plan.geodesic_balls:
            batches += batch_workspace_bytes(n)
        for later in plan.later:  # an edge graph is a few entries per vertex: within the iterations' allowance
            if later.operator == "surface_basis":
                after += _eigensolver_bytes(later.size, n)
            elif later.operator == "geodesic_balls":  # with the refinement's rigid frame on them
                after += 24 * later.size * n
                later_batches = max(later_batches, batch_workspace_bytes(n))
    workspace = max(WORKSPACE_BYTES + WORKERS * BLOCK_BYTES, WORKERS * batches, WORKERS * later_batches)
    return held + max(iterations, after) + workspace


def _eigensolver_bytes(k: int, n: int) -> float:
    """The eigenvectors and the eigensolver's basis (both shapes' are held at once: they are solved side by side)."""
    return 8 * (2 * k + 500) * n


def _rigid_frame_bytes(n_m: int, n_n: int, params: GemParameters) -> float:
    """The source's balls and where each vertex is in them, both shapes' positions, the target's
    k-d tree, one fit of every vertex (what it reads, the images, its results), snap candidates,
    and the fits of a pass, of the pass before and of the first passes kept for the next iteration."""
    from .rigid import MEMO_PASSES, SNAP_CANDIDATES, Placements

    return (24 * params.rigid_ball * n_m + 64 * (n_m + n_n)
            + (9 * params.rigid_neighbours + 56) * n_m + 24 * SNAP_CANDIDATES * n_m
            + (2 + MEMO_PASSES) * Placements.bytes_per_vertex(params.rigid_neighbours) * n_m)
