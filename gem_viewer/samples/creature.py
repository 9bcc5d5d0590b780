"""The creature of the bundled sample pairs, built procedurally (see samples.py for the pairs).

A four-legged animal box-modelled as a quad cage (body block with extruded legs, neck
and head, tail), smoothed by two Catmull-Clark steps and split into triangles. A
skeleton with linear blend skinning poses it; the skinning weights are set on the cage,
subdivided with the positions and smoothed on the surface, so that joints bend gently.

- pose A -> pose B: same connectivity and vertex order, ground truth is the identity.
- glued -> pose A: a pose where the left front leg presses against the right one and
  the contact is glued into a tube (genus 1), as in the SHREC'16 topology benchmark
  (TOPKIDS); every glued vertex is a template vertex, so the ground truth is exact.

Everything is deterministic: no random numbers, and products are written out
elementwise rather than left to BLAS, whose kernels round differently from CPU to CPU;
`write_samples` reproduces the committed files byte for byte.
Run `python -m gem_viewer.samples.creature [OUT_DIR]` to regenerate them.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..engine.atomic import atomic_open
from ..engine.correspondence import write_correspondence
from . import ASSETS_DIR

@dataclass(frozen=True)
class Creature:
    """The template in each pose, and the glued variant."""

    faces: np.ndarray              # template triangles, shared by every pose
    poses: dict[str, np.ndarray]   # "a", "b", "glued": template vertex positions
    glued_faces: np.ndarray        # triangles of the glued mesh, indexing its own vertices
    glued_vertices: np.ndarray     # template index of each glued-mesh vertex (increasing)


# ---------------------------------------------------------------- small exact linear algebra
# Products are written as elementwise multiply-and-sum: np.matmul may go through BLAS,
# whose kernels (and so the last bits) differ between CPUs.

def _rotation(axis, degrees: float) -> np.ndarray:
    x, y, z = np.asarray(axis, dtype=np.float64) / math.sqrt(sum(a * a for a in axis))
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    return np.array([[c + x * x * (1 - c), x * y * (1 - c) - z * s, x * z * (1 - c) + y * s],
                     [y * x * (1 - c) + z * s, c + y * y * (1 - c), y * z * (1 - c) - x * s],
                     [z * x * (1 - c) - y * s, z * y * (1 - c) + x * s, c + z * z * (1 - c)]])


def _apply(rotation: np.ndarray, points: np.ndarray) -> np.ndarray:
    return (points[..., None, :] * rotation).sum(axis=-1)


def _compose(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    return (first[:, :, None] * second[None, :, :]).sum(axis=1)


# ---------------------------------------------------------------- the cage

class _Cage:
    """A closed quad mesh grown by extruding faces, with skinning weights per point."""

    def __init__(self):
        self.points: list[np.ndarray] = []
        self.weights: list[dict[str, float]] = []
        self.quads: list[list[int]] = []

    def add_point(self, point, weights: dict[str, float]) -> int:
        self.points.append(np.asarray(point, dtype=np.float64))
        self.weights.append(weights)
        return len(self.points) - 1

    def corners(self, quad: int) -> np.ndarray:
        return np.array([self.points[i] for i in self.quads[quad]])

    def extrude(self, quad: int, ring: np.ndarray, weights: dict[str, float]) -> np.ndarray:
        """Replace face `quad` by a new face with corners `ring`, joined to it by four side quads.

        Returns the centre of the ring, a joint of the skeleton.
        """
        old = self.quads[quad]
        new = [self.add_point(corner, weights) for corner in ring]
        for k in range(4):
            self.quads.append([old[k], old[(k + 1) % 4], new[(k + 1) % 4], new[k]])
        self.quads[quad] = new
        return ring.mean(axis=0)


def _box(cage: _Cage, nodes: tuple[tuple[float, ...], ...]) -> dict[tuple[int, int, int, int], int]:
    """The surface of a box gridded at `nodes` (per axis), as outward quads.

    Returns the quad of each cell, keyed (axis, side 0 or 1, cell along u, cell along v)
    where u, v are the other two axes in increasing order.
    """
    cells = [len(axis_nodes) - 1 for axis_nodes in nodes]
    index = {}
    for lattice in np.ndindex(*(n + 1 for n in cells)):
        if any(c in (0, n) for c, n in zip(lattice, cells)):
            index[lattice] = cage.add_point([nodes[a][c] for a, c in enumerate(lattice)], {"body": 1.0})
    faces = {}
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        for side in (0, 1):
            for cu in range(cells[u]):
                for cv in range(cells[v]):
                    corners = []
                    for du, dv in ((0, 0), (1, 0), (1, 1), (0, 1)):
                        lattice = [0, 0, 0]
                        lattice[axis], lattice[u], lattice[v] = side * cells[axis], cu + du, cv + dv
                        corners.append(index[tuple(lattice)])
                    # This order faces +axis when (u, v, axis) is a cyclic order of (x, y, z).
                    faces_plus = axis != 1
                    faces[axis, side, cu, cv] = len(cage.quads)
                    cage.quads.append(corners if faces_plus == (side == 1) else corners[::-1])
    return faces


# ---------------------------------------------------------------- the creature

# The trunk: a block gridded so that its cells are about as large as the limbs are thick.
_BODY_NODES = (tuple(-0.875 + 0.25 * k for k in range(8)), (-0.3, -0.12, 0.12, 0.3), (0.85, 1.05, 1.35))
# Bottom cell (along x, along y) of the body grid where each leg grows; y cell 2 is the left.
_LEGS = {"fl": (5, 2), "fr": (5, 0), "hl": (1, 2), "hr": (1, 0)}
# Leg rings: height, scale of the cross-section, skinning weights. The last ring is the paw,
# a little forward. Weights ramp over several rings so that joints bend smoothly.
_LEG_RINGS = ((0.68, 0.95, {"body": 0.4, "upper": 0.6}),
              (0.5, 0.9, {"upper": 1.0}),
              (0.32, 0.85, {"upper": 0.4, "lower": 0.6}),
              (0.15, 0.8, {"lower": 1.0}),
              (0.02, 0.95, {"lower": 1.0}))
# Bones of a chain: name, parent, joint as a position along the chain (0: the face it grows
# from, k: the centre of ring k, fractions in between).
_LEG_BONES = (("upper", "body", 0.7), ("lower", "upper", 2.3))
# Neck and head rings, grown from the top middle cell of the front face: centre, scale of
# the cell (along y, along z), pitch of the ring (degrees, nose up), skinning weights.
_HEAD_RINGS = (((1.04, 0, 1.36), (1.0, 0.9), 30, {"body": 0.4, "neck": 0.6}),
               ((1.16, 0, 1.53), (0.95, 0.85), 40, {"neck": 0.6, "head": 0.4}),
               ((1.3, 0, 1.69), (1.3, 1.1), 25, {"head": 1.0}),
               ((1.5, 0, 1.75), (1.3, 1.05), 0, {"head": 1.0}),
               ((1.69, 0, 1.7), (0.9, 0.7), -10, {"head": 1.0}),
               ((1.84, 0, 1.65), (0.65, 0.5), -10, {"head": 1.0}))
_HEAD_BONES = (("neck", "body", 0.7), ("head", "neck", 1.8))
# Tail rings, grown from the top middle cell of the back face, likewise (pitch: tip up).
_TAIL_RINGS = (((-1.05, 0, 1.25), (0.7, 0.6), 10, {"body": 0.4, "tail1": 0.6}),
               ((-1.21, 0, 1.29), (0.58, 0.5), 15, {"tail1": 0.4, "tail2": 0.6}),
               ((-1.35, 0, 1.34), (0.48, 0.42), 20, {"tail2": 0.4, "tail3": 0.6}),
               ((-1.48, 0, 1.39), (0.41, 0.36), 20, {"tail3": 0.4, "tail4": 0.6}),
               ((-1.59, 0, 1.44), (0.36, 0.31), 20, {"tail4": 1.0}))
_TAIL_BONES = (("tail1", "body", 0.7), ("tail2", "tail1", 1.7), ("tail3", "tail2", 2.7), ("tail4", "tail3", 3.7))


def _creature_cage() -> tuple[_Cage, dict[str, tuple[str | None, np.ndarray]]]:
    """The quad cage and the skeleton: bone -> (parent, joint position), parents first."""
    cage = _Cage()
    faces = _box(cage, _BODY_NODES)
    # Pull the long edges of the block in, for a rounder trunk, and deepen the chest.
    for i, point in enumerate(cage.points):
        x, y, z = point
        u, v = y / 0.3, (z - 1.1) / 0.25
        corner = u * u * v * v
        chest = 0.08 * max(0.0, x / 0.875) * (v < 0)
        cage.points[i] = np.array([x, y * (1 - 0.12 * corner), 1.1 + (z - 1.1) * (1 - 0.12 * corner) - chest])
    bones: dict[str, tuple[str | None, np.ndarray]] = {"body": (None, np.zeros(3))}

    def grow(quad: int, rings: list[tuple[np.ndarray, dict[str, float]]], chain_bones, prefix: str = "") -> None:
        named = {"body": "body"} | {bone: prefix + bone for bone, _, _ in chain_bones}
        centers = [cage.corners(quad).mean(axis=0)]
        for ring, weights in rings:
            centers.append(cage.extrude(quad, ring, {named[bone]: w for bone, w in weights.items()}))
        for bone, parent, position in chain_bones:
            k = min(int(position), len(centers) - 2)
            joint = centers[k] + (position - k) * (centers[k + 1] - centers[k])
            bones[named[bone]] = (named[parent], joint)

    for leg, cell in _LEGS.items():
        quad = faces[2, 0, cell[0], cell[1]]
        corners = cage.corners(quad)
        root = corners.mean(axis=0)
        rings = []
        for k, (height, scale, weights) in enumerate(_LEG_RINGS):
            center = np.array([root[0] + (0.03 if k == len(_LEG_RINGS) - 1 else 0.0), root[1], height])
            rings.append((center + (corners - root) * (scale, scale, 1.0), weights))
        grow(quad, rings, _LEG_BONES, f"{leg}_")
    for quad, table, chain_bones, facing in ((faces[0, 1, 1, 1], _HEAD_RINGS, _HEAD_BONES, 1),
                                             (faces[0, 0, 1, 1], _TAIL_RINGS, _TAIL_BONES, -1)):
        corners = cage.corners(quad)
        profile = corners - corners.mean(axis=0)
        rings = []
        for center, (scale_y, scale_z), pitch, weights in table:
            # Turning about -y by `pitch` tips a ring facing +x upwards (one facing -x: about +y).
            tilt = _rotation((0, -facing, 0), pitch)
            rings.append((np.asarray(center) + _apply(tilt, profile * (1.0, scale_y, scale_z)), weights))
        grow(quad, rings, chain_bones)
    return cage, bones


def _catmull_clark(values: np.ndarray, quads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One Catmull-Clark step of a closed quad mesh; `values` holds any per-point columns."""
    n, m = len(values), len(quads)
    halves = np.stack([quads, np.roll(quads, -1, axis=1)], axis=-1).reshape(-1, 2)
    edges, edge_of = np.unique(np.sort(halves, axis=1), axis=0, return_inverse=True)
    edge_of = edge_of.reshape(m, 4)
    face_points = values[quads].mean(axis=1)
    around_edge = np.zeros((len(edges), values.shape[1]))
    np.add.at(around_edge, edge_of.ravel(), np.repeat(face_points, 4, axis=0))
    edge_points = (values[edges[:, 0]] + values[edges[:, 1]] + around_edge) / 4
    valence = np.bincount(edges.ravel(), minlength=n)[:, None].astype(np.float64)
    around_point = np.zeros_like(values)
    np.add.at(around_point, quads.ravel(), np.repeat(face_points, 4, axis=0))
    midpoints = (values[edges[:, 0]] + values[edges[:, 1]]) / 2
    edge_sum = np.zeros_like(values)
    np.add.at(edge_sum, edges[:, 0], midpoints)
    np.add.at(edge_sum, edges[:, 1], midpoints)
    moved = (around_point / valence + 2 * edge_sum / valence + (valence - 3) * values) / valence
    edge_index = n + edge_of
    face_index = n + len(edges) + np.arange(m)
    children = [np.column_stack([quads[:, k], edge_index[:, k], face_index, edge_index[:, k - 1]]) for k in range(4)]
    return np.concatenate([moved, edge_points, face_points]), np.stack(children, axis=1).reshape(-1, 4)


def _triangulate(points: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """Split every quad along its shorter diagonal."""
    a, b, c, d = quads.T
    first = ((points[a] - points[c]) ** 2).sum(axis=1) <= ((points[b] - points[d]) ** 2).sum(axis=1)
    return np.where(first[:, None, None],
                    np.stack([np.column_stack([a, b, c]), np.column_stack([a, c, d])], axis=1),
                    np.stack([np.column_stack([a, b, d]), np.column_stack([b, c, d])], axis=1)).reshape(-1, 3)


def _template() -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, tuple[str | None, np.ndarray]]]:
    """Rest positions, triangles, skinning weights (one column per bone) and skeleton."""
    cage, bones = _creature_cage()
    names = list(bones)
    weights = np.zeros((len(cage.points), len(names)))
    for i, point_weights in enumerate(cage.weights):
        for bone, weight in point_weights.items():
            weights[i, names.index(bone)] = weight
    values, quads = np.column_stack([np.array(cage.points), weights]), np.array(cage.quads)
    for _ in range(2):
        values, quads = _catmull_clark(values, quads)
    points = values[:, :3]
    faces = _triangulate(points, quads)
    return points, faces, _smooth(values[:, 3:], faces, 30), bones


def _smooth(values: np.ndarray, faces: np.ndarray, steps: int) -> np.ndarray:
    """`steps` rounds of moving each value halfway to the mean of its neighbours.

    Spreads the skinning weights over a longer stretch of each joint, where the
    surface then bends with less stretch.
    """
    from scipy.sparse import coo_matrix

    edges = np.unique(np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    n = len(values)
    rows, cols = np.concatenate([edges[:, 0], edges[:, 1]]), np.concatenate([edges[:, 1], edges[:, 0]])
    adjacency = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)).tocsr()
    degree = np.bincount(rows, minlength=n)[:, None].astype(np.float64)
    for _ in range(steps):
        values = (values + adjacency @ values / degree) / 2
    return values


# ---------------------------------------------------------------- skeleton and poses

# Local rotations per bone, (axis, degrees) about the bone's joint in the rest frame.
# Legs swing about -y (positive: paw forward). Neck, head and tail turn about z
# (positive: anticlockwise seen from above, so the head goes left and the tail tip
# right) and pitch about y (positive: the head down, the tail tip up).
_FORWARD, _TURN, _PITCH = (0, -1, 0), (0, 0, 1), (0, 1, 0)
_INWARDS, _INWARDS_BACK = (-1, 0, 0), (-1, 0.6, 0)  # for the left legs; _INWARDS_BACK also lifts the paw
_POSES: dict[str, dict[str, tuple[tuple[float, float, float], float]]] = {
    "a": {"fl_upper": (_FORWARD, 5), "fr_upper": (_FORWARD, -5), "hl_upper": (_FORWARD, -5),
          "hr_upper": (_FORWARD, 5), "neck": (_PITCH, 5), "head": (_PITCH, 5),
          "tail1": (_PITCH, -5), "tail2": (_PITCH, -5), "tail3": (_PITCH, -5)},
    "b": {"fl_upper": (_FORWARD, -8), "fr_upper": (_FORWARD, 9), "fr_lower": (_FORWARD, -10),
          "hl_upper": (_FORWARD, 9), "hl_lower": (_FORWARD, -10), "hr_upper": (_FORWARD, -8),
          "neck": (_TURN, 14), "head": (_TURN, 16),
          "tail1": (_TURN, -10), "tail2": (_TURN, -10), "tail3": (_TURN, -10),
          "tail4": (_TURN, -10)},
    # Pose B's head and tail; the left foreleg is lifted inwards until its paw all but
    # touches the right foreleg, where the two are glued.
    "glued": {"fl_upper": (_INWARDS, 8), "fl_lower": (_INWARDS_BACK, 40), "fr_upper": (_FORWARD, 4),
              "hl_upper": (_FORWARD, 9), "hl_lower": (_FORWARD, -10), "hr_upper": (_FORWARD, -8),
              "neck": (_TURN, 14), "head": (_TURN, 16),
              "tail1": (_TURN, -10), "tail2": (_TURN, -10), "tail3": (_TURN, -10),
              "tail4": (_TURN, -10)},
}
# The glued parts (a vertex belongs to the part of its heaviest bone) and the radius of the hole
# opened in each, about a mean edge length: larger holes are far apart at their rims
# and need long, thin band triangles.
_GLUED_PARTS, _GLUE_RADIUS = ("fl", "fr"), 0.045


def _pose(points: np.ndarray, weights: np.ndarray, bones: dict[str, tuple[str | None, np.ndarray]],
          rotations: dict[str, tuple[tuple[float, float, float], float]]) -> np.ndarray:
    """Linear blend skinning: each point moves by the weighted mean of its bones' rigid motions."""
    world: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    posed = np.zeros_like(points)
    for column, (bone, (parent, joint)) in enumerate(bones.items()):
        axis, degrees = rotations.get(bone, ((0, 0, 1), 0.0))
        local = _rotation(axis, degrees)
        rotation, shift = local, joint - _apply(local, joint)
        if parent is not None:
            parent_rotation, parent_shift = world[parent]
            rotation, shift = _compose(parent_rotation, local), _apply(parent_rotation, shift) + parent_shift
        world[bone] = rotation, shift
        posed += weights[:, column:column + 1] * (_apply(rotation, points) + shift)
    return posed


# ---------------------------------------------------------------- gluing a contact

def _glue(points: np.ndarray, faces: np.ndarray, first: np.ndarray, second: np.ndarray,
          radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Glue two parts (vertex masks) where they come closest, like the SHREC'16 topology shapes.

    The vertices of each part within `radius` of the closest pair lose their faces,
    which opens one hole in each part; a band of triangles between the two holes
    makes a tube (the genus grows by one). Returns the faces and the template index
    of each vertex that keeps a face, in increasing order; faces index into that list.
    """
    in_first, in_second = np.flatnonzero(first), np.flatnonzero(second)
    gaps = ((points[in_first, None, :] - points[None, in_second, :]) ** 2).sum(axis=-1)
    i, j = np.unravel_index(np.argmin(gaps), gaps.shape)
    removed = np.zeros(len(points), dtype=bool)
    for part, centre in ((in_first, points[in_first[i]]), (in_second, points[in_second[j]])):
        removed[part[((points[part] - centre) ** 2).sum(axis=1) < radius * radius]] = True
    faces = faces[~removed[faces].any(axis=1)]
    # A hole's rim vertex left with a single face is a spike; trimming spikes until
    # there are none gives smooth rims, which the band then joins with good triangles.
    while True:
        rim = np.unique(_open_edges(faces))
        spikes = rim[np.bincount(faces.ravel(), minlength=len(points))[rim] == 1]
        if len(spikes) == 0:
            break
        faces = faces[~np.isin(faces, spikes).any(axis=1)]
    first_loop, second_loop = _boundary_loops(faces)
    band = _zip(points, first_loop, second_loop)
    faces = np.concatenate([faces, band])
    kept = np.unique(faces)
    renumber = np.full(len(points), -1, dtype=np.int64)
    renumber[kept] = np.arange(len(kept))
    return renumber[faces], kept


def _open_edges(faces: np.ndarray) -> np.ndarray:
    """The directed edges of `faces` that no face crosses the other way."""
    halves = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    scale = int(faces.max()) + 1
    return halves[~np.isin(halves[:, 1] * scale + halves[:, 0], halves[:, 0] * scale + halves[:, 1])]


def _boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """The boundary of a mesh that must be two simple loops, each in its faces' direction."""
    open_edges = _open_edges(faces)
    following = dict(zip(open_edges[:, 0].tolist(), open_edges[:, 1].tolist()))
    if len(following) != len(open_edges):
        raise RuntimeError("gluing: a hole's boundary passes a vertex twice")
    loops = []
    while following:
        start = min(following)
        loop = [start]
        while following[loop[-1]] != start:
            loop.append(following.pop(loop[-1]))
        following.pop(loop[-1])
        loops.append(np.array(loop))
    if len(loops) != 2:
        raise RuntimeError(f"gluing: expected two holes, got {len(loops)}")
    return loops


def _zip(points: np.ndarray, first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """Triangles joining two boundary loops into a tube.

    Both loops run along their faces, so seen from the tube they turn opposite ways:
    the first is walked forwards and the second backwards, from its point nearest the
    first's start, each step taking the shorter of the two possible new edges.
    """
    start = np.argmin(((points[second] - points[first[0]]) ** 2).sum(axis=1))
    second = np.roll(second[::-1], -(len(second) - 1 - start))

    def length(u, v):
        return float(((points[u] - points[v]) ** 2).sum())

    triangles = []
    i = j = 0
    while i < len(first) or j < len(second):
        a, a_next = first[i % len(first)], first[(i + 1) % len(first)]
        b, b_next = second[j % len(second)], second[(j + 1) % len(second)]
        if j == len(second) or (i < len(first) and length(a_next, b) <= length(a, b_next)):
            triangles.append((a_next, a, b))
            i += 1
        else:
            triangles.append((a, b, b_next))
            j += 1
    return np.array(triangles, dtype=np.int64)


# ---------------------------------------------------------------- building and writing

def build_creature() -> Creature:
    """The creature in poses A, B and glued, and the glued mesh (the same on every call)."""
    points, faces, weights, bones = _template()
    poses = {name: _pose(points, weights, bones, rotations) for name, rotations in _POSES.items()}
    heaviest = weights.argmax(axis=1)
    first, second = (np.array([bone.startswith(f"{part}_") for bone in bones])[heaviest] for part in _GLUED_PARTS)
    glued_faces, glued_vertices = _glue(poses["glued"], faces, first, second, _GLUE_RADIUS)
    return Creature(faces, poses, glued_faces, glued_vertices)


def _genus(faces: np.ndarray, n_vertices: int) -> int:
    """Genus of a closed, connected, consistently oriented manifold; RuntimeError otherwise."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    halves = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    keys = halves[:, 0] * n_vertices + halves[:, 1]
    if len(np.unique(keys)) != len(keys):
        raise RuntimeError("an edge has more than two faces, or faces disagree on orientation")
    if not np.isin(halves[:, 1] * n_vertices + halves[:, 0], keys).all():
        raise RuntimeError("the mesh has a boundary")
    counts = np.bincount(faces.ravel(), minlength=n_vertices)
    if (counts == 0).any():
        raise RuntimeError("a vertex belongs to no face")
    # Around a manifold vertex the faces form one fan: walking from face to face across
    # the edges at the vertex must come back after visiting all of them.
    third = {}
    for a, b, c in faces.tolist():
        third[a, b], third[b, c], third[c, a] = c, a, b
    seen = {}
    for (v, a) in third:
        if v in seen:
            continue
        steps, current = 1, third[v, a]
        while current != a:
            steps, current = steps + 1, third[v, current]
        seen[v] = steps
    if any(seen[v] != counts[v] for v in seen):
        raise RuntimeError("a vertex's faces do not form a single fan")
    graph = coo_matrix((np.ones(len(halves)), (halves[:, 0], halves[:, 1])), shape=(n_vertices, n_vertices))
    if connected_components(graph, directed=False)[0] != 1:
        raise RuntimeError("the mesh has several connected components")
    euler = n_vertices - len(halves) // 2 + len(faces)
    return (2 - euler) // 2


def _write_off(path: Path, points: np.ndarray, faces: np.ndarray) -> None:
    # Five decimals on a shape about 3.5 long: 6 significant digits, no exponents, no "-0".
    rounded = np.round(points, 5) + 0.0
    lines = ["OFF", f"{len(points)} {len(faces)} 0"]
    lines += [f"{x:.5f} {y:.5f} {z:.5f}" for x, y, z in rounded.tolist()]
    lines += [f"3 {a} {b} {c}" for a, b, c in faces.tolist()]
    with atomic_open(path, "w", newline="\n") as stream:
        stream.write("\n".join(lines) + "\n")


def _edge_change(first: np.ndarray, second: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """|log(length in `second` / length in `first`)| for every edge."""
    edges = np.unique(np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    lengths = [np.sqrt(((p[edges[:, 0]] - p[edges[:, 1]]) ** 2).sum(axis=1)) for p in (first, second)]
    return np.abs(np.log(lengths[1] / lengths[0]))


def write_samples(out_dir: str | Path) -> list[Path]:
    """Build the creature and write the sample meshes, the glued ground truth and README.md."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    creature = build_creature()
    n = len(creature.poses["a"])
    genus = {"template": _genus(creature.faces, n),
             "glued": _genus(creature.glued_faces, len(creature.glued_vertices))}
    if genus != {"template": 0, "glued": 1}:
        raise RuntimeError(f"unexpected genus {genus}")
    names = {"a": "creature_a.off", "b": "creature_b.off", "glued": "creature_glued.off"}
    written = []
    for pose in ("a", "b"):
        written.append(out_dir / names[pose])
        _write_off(written[-1], creature.poses[pose], creature.faces)
    written.append(out_dir / names["glued"])
    _write_off(written[-1], creature.poses["glued"][creature.glued_vertices], creature.glued_faces)
    written.append(out_dir / "creature_glued_to_a.txt")
    write_correspondence(written[-1], creature.glued_vertices,
                         header={"source": names["glued"], "target": names["a"],
                                 "made by": "python -m gem_viewer.samples.creature"})
    change = _edge_change(creature.poses["a"], creature.poses["b"], creature.faces)
    written.append(out_dir / "README.md")
    with atomic_open(written[-1], "w", newline="\n") as stream:
        stream.write(_README.format(
            n=n, f=len(creature.faces), n_glued=len(creature.glued_vertices), f_glued=len(creature.glued_faces),
            mean=100 * float(change.mean()), p99=100 * float(np.percentile(change, 99)),
            max=100 * float(change.max()), radius=_GLUE_RADIUS,
            length=float(np.ptp(creature.poses["a"][:, 0]))))
    return written


_README = """\
# Sample meshes

Generated by gem_viewer itself (`gem_viewer/samples/creature.py`), not taken from any
data set; the licence is the project's, MIT. Benchmark meshes (TOSCA, SCAPE, TOPKIDS,
FAUST) cannot be redistributed, so the app, `gem-match --demo` and the fast tests use
these. Regenerate them, byte for byte, with

    python -m gem_viewer.samples.creature [OUT_DIR]    # default: this folder

- `creature_a.off`: a four-legged creature (trunk, legs, neck and head, tail) in pose A;
  {n} vertices, {f} triangles, closed, genus 0.
- `creature_b.off`: the same mesh in pose B (a stride, head turned and tail swung to
  its left): same triangles and vertex order, so the ground truth A -> B is the identity.
- `creature_glued.off`: pose B's head and tail, with the left front paw lifted against
  the right foreleg and glued to it, as in the SHREC'16 topology benchmark (TOPKIDS);
  {n_glued} vertices, {f_glued} triangles, closed, genus 1.
- `creature_glued_to_a.txt`: ground truth glued -> A, for each glued vertex (0-based)
  the same vertex of `creature_a.off`; exact, as every glued vertex is a template vertex.

How they are made: a quad cage is box-modelled (a trunk block with legs, neck and
head, and tail extruded from its faces), smoothed by two Catmull-Clark steps and each
quad split along its shorter diagonal. Skinning weights are set on the cage, subdivided
with it and smoothed on the surface; a skeleton of 15 bones poses the mesh by linear
blend skinning. From A to B edge lengths change by {mean:.1f}% on average, at most
{p99:.1f}% for 99% of the edges and {max:.1f}% at worst (at the joints). For the glued
mesh (the creature is {length:.1f} long), the vertices of each leg within {radius} of
the contact lose their faces, the two holes are joined by a band of triangles, and
vertices left without faces are dropped.
Coordinates have five decimals; the ground-truth file is written by
`gem_viewer.engine.correspondence.write_correspondence`.
"""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m gem_viewer.samples.creature",
                                     description="Regenerate the bundled sample meshes and ground truth.")
    parser.add_argument("out_dir", nargs="?", type=Path, default=ASSETS_DIR,
                        help="folder to write to (default: the repository's assets/)")
    for path in write_samples(parser.parse_args(argv).out_dir):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
