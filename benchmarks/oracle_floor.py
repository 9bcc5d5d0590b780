"""What a perfect map scores on remeshed FAUST: the floor under issue 21's mean-error target.

A remeshed FAUST shape (FAUST_r) is its registration (FAUST, 6890 vertices, one template in
every pose) meshed again on its own. The registrations' vertex i <-> i is the true continuous
map, so each remeshed source vertex can be carried exactly: onto its registration's surface
(closest point, barycentric in its triangle), across to the target's registration (the same
triangle, the same barycentric weights), then to the nearest remeshed target vertex. That
map is as right as a vertex-to-vertex map can be; its mean geodesic error against the .vts
ground truth is what the snapping to vertices alone costs. The remeshes are in their own
units (scaled to a unit box), so each registration is first fitted to its remesh by a
similarity (scale and offset from the boxes, then three Procrustes rounds on the closest points).

    python benchmarks/oracle_floor.py [--root ../shared/datasets] [--pairs 000:004 ...] [--maps DIR]

--maps: a folder of maps (gem-match output named SRC-TGT.npy, e.g. 000-004.npy) to score beside
the floor, with their error on the points they get within 0.05 (the floor's share of it).
Only pairs whose two registrations are in FAUST/ can be run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from gem_viewer.engine.evaluate import Evaluator, ground_truth_from_vts  # noqa: E402
from gem_viewer.engine.mesh import load_mesh  # noqa: E402

# FAUST_r dev pairs (dev_pairs.csv) whose registrations FAUST/ holds
PAIRS = ("000:004", "000:001", "001:004", "012:019", "017:019", "018:019")
CANDIDATE_VERTICES = 12  # registration vertices whose faces are searched for a point's closest point
TARGET = 1.2  # issue 21: FAUST_r mean geodesic error (x100)


def closest_on_surface(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(face, barycentric weights, distance) of each point's closest point on the surface, among the
    faces around its CANDIDATE_VERTICES nearest vertices."""
    _, nearest = cKDTree(vertices).query(points, k=CANDIDATE_VERTICES)
    incidence = trimesh.geometry.index_sparse(len(vertices), faces).tocsr()  # vertex x face
    rows = incidence[nearest.ravel()]  # the faces of each point's nearest vertices, a row per vertex
    point_of = np.repeat(np.arange(len(points)), CANDIDATE_VERTICES)[np.repeat(np.arange(rows.shape[0]),
                                                                               np.diff(rows.indptr))]
    pairs = np.unique(point_of * len(faces) + rows.indices)  # (point, face), each once
    point_of, face_of = pairs // len(faces), pairs % len(faces)
    closest = trimesh.triangles.closest_point(vertices[faces[face_of]], points[point_of])
    distance = np.linalg.norm(closest - points[point_of], axis=1)
    order = np.lexsort((distance, point_of))
    first = order[np.r_[True, point_of[order][1:] != point_of[order][:-1]]]
    face, on_surface = face_of[first], closest[first]
    weights = trimesh.triangles.points_to_barycentric(vertices[faces[face]], on_surface)
    return face, weights, distance[first]


def fitted_registration(registration: trimesh.Trimesh, remesh_vertices: np.ndarray, rounds: int = 3) -> np.ndarray:
    """The registration's vertices moved by the similarity that puts its surface on the remesh."""
    low, high = registration.bounds
    box = remesh_vertices.max(axis=0) - remesh_vertices.min(axis=0)
    vertices = (registration.vertices - low) * (box.max() / (high - low).max()) + remesh_vertices.min(axis=0)
    for _ in range(rounds):
        face, weights, _ = closest_on_surface(vertices, registration.faces, remesh_vertices)
        points = np.einsum("ij,ijk->ik", weights, vertices[registration.faces[face]])
        centre_p, centre_q = points.mean(axis=0), remesh_vertices.mean(axis=0)
        u, s, vt = np.linalg.svd((points - centre_p).T @ (remesh_vertices - centre_q))
        rotation = (u @ vt).T
        scale = s.sum() / ((points - centre_p) ** 2).sum()
        vertices = scale * (vertices - centre_p) @ rotation.T + centre_q
    return vertices


def oracle_map(root: Path, source: str, target: str):
    """(the perfect vertex map, source remesh, target remesh, the source's distance to its registration)."""
    meshes = [load_mesh(root / "FAUST_r" / f"tr_reg_{name}.off") for name in (source, target)]
    registrations = [trimesh.load(root / "FAUST" / f"tr_reg_{name}.off", process=False) for name in (source, target)]
    on_source = fitted_registration(registrations[0], meshes[0].vertices)
    on_target = fitted_registration(registrations[1], meshes[1].vertices)
    face, weights, distance = closest_on_surface(on_source, registrations[0].faces, meshes[0].vertices)
    carried = np.einsum("ij,ijk->ik", weights, on_target[registrations[1].faces[face]])
    return cKDTree(meshes[1].vertices).query(carried)[1], meshes[0], meshes[1], distance


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--root", type=Path, default=REPO.parent / "shared" / "datasets")
    parser.add_argument("--pairs", nargs="+", default=list(PAIRS))
    parser.add_argument("--maps", type=Path)
    args = parser.parse_args(argv)
    print(f"| pair | remesh off its registration (median, max; unit box) | perfect map: mean error x100 | exact % "
          f"| target |{' map: mean | map on its points within 0.05 | perfect map there |' if args.maps else ''}")
    print("|---|---|---|---|---|" + ("---|---|---|" if args.maps else ""))
    for pair in args.pairs:
        source, target = pair.split(":")
        mapping, mesh_m, mesh_n, distance = oracle_map(args.root, source, target)
        corres = args.root / "FAUST_r" / "corres"
        truth = ground_truth_from_vts(corres / f"tr_reg_{source}.vts", corres / f"tr_reg_{target}.vts",
                                      mesh_m.n_vertices, mesh_n.n_vertices)
        evaluator = Evaluator(mesh_n)
        errors = evaluator.errors(mapping, truth)
        row = (f"| {source} -> {target} | {np.median(distance):.1e}, {distance.max():.1e} | {100 * errors.mean():.2f} "
               f"| {100 * np.mean(errors == 0):.1f} | {TARGET} |")
        found = args.maps / f"{source}-{target}.npy" if args.maps else None
        if found is not None and found.exists():
            map_errors = evaluator.errors(np.load(found), truth)
            right = map_errors < 0.05
            row += f" {100 * map_errors.mean():.2f} | {100 * map_errors[right].mean():.2f} | {100 * errors[right].mean():.2f} |"
        print(row, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
