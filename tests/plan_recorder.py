"""Which operators a run or a task computed of each mesh (engine.plan's tests)."""

from __future__ import annotations

from gem_viewer.engine import gem, plan
from gem_viewer.engine.shape import Shape

RECORDED_METHODS = ("descriptors", "eigenpairs", "geodesic_balls", "surface_basis")


class Recorder:
    """The operators computed of each mesh during a run, by monkeypatching their builders."""

    def __init__(self, monkeypatch):
        self.calls: set[tuple[int, str, object]] = set()  # (id of the mesh, operator, size)
        self.refining = False  # whether run_gem refined the map (its own frame is then not the plan's)
        for name in RECORDED_METHODS:
            monkeypatch.setattr(Shape, name, self._method(name, getattr(Shape, name)))
        frame, half_edges, edge_graph = gem.RigidFrame, gem.HalfEdges, gem.edge_graph

        def rigid_frame(mesh_m, mesh_n, balls):
            if not self.refining:  # the refinement's own frame is made of the balls it asks for
                self.calls.add((id(mesh_m), "rigid_frame", None))
            return frame(mesh_m, mesh_n, balls)

        def edges(faces, n_vertices):
            self.calls.add((id(faces), "half_edges", None))
            return half_edges(faces, n_vertices)

        def graph(mesh):
            self.calls.add((id(mesh), "edge_graph", None))
            return edge_graph(mesh)

        refined_state = gem.refined_state

        def refining(*args, **keywords):
            self.refining = True
            return refined_state(*args, **keywords)

        monkeypatch.setattr(gem, "refined_state", refining)
        monkeypatch.setattr(gem, "RigidFrame", rigid_frame)
        monkeypatch.setattr(gem, "HalfEdges", edges)
        monkeypatch.setattr(gem, "edge_graph", graph)

    def _method(self, name, method):
        def recording(shape, *args, **keywords):
            size = args if name == "descriptors" else args[0]
            self.calls.add((id(shape.mesh), name, size))
            return method(shape, *args, **keywords)
        return recording

    def of(self, shape: Shape) -> set[tuple[str, object]]:
        keys = {id(shape.mesh), id(shape.mesh.faces)}
        found = {(name, size) for key, name, size in self.calls if key in keys}
        # cached properties land in the instance's __dict__ when computed
        return found | {(name, None) for name in ("two_ring", "vertex_areas") if name in vars(shape)}


def planned(shape_plan: plan.PreprocessingPlan) -> set[tuple[str, object]]:
    needed = {("descriptors", shape_plan.descriptors), ("eigenpairs", shape_plan.eigenpairs),
              ("geodesic_balls", shape_plan.geodesic_balls)}
    needed = {(name, size) for name, size in needed if size is not None}
    flags = ("two_ring", "vertex_areas", "rigid_frame", "half_edges")
    return needed | {(name, None) for name in flags if getattr(shape_plan, name)}
