"""Cameras of the two views, without Qt or VTK: the named sides, the fit of both shapes in a
view, and the JSON of a saved camera (File > Save camera, --camera FILE.json)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..engine.atomic import input_problem
from ..engine.errors import GemError

FIT_MARGIN = 1.08  # room around the shapes when a view is reset
# Named cameras in the meshes' own axes (y up): where the camera is seen from the shapes' centre, and its up.
CAMERAS = {"front": ((0, 0, 1), (0, 1, 0)), "back": ((0, 0, -1), (0, 1, 0)), "left": ((-1, 0, 0), (0, 1, 0)),
           "right": ((1, 0, 0), (0, 1, 0)), "top": ((0, 1, 0), (0, 0, -1))}


def fitted_camera(extents: np.ndarray, direction, up, aspect: float, view_angle: float
                  ) -> tuple[tuple, tuple, tuple]:
    """(position, focal point, up) of a camera looking at the origin from `direction`, just far
    enough for a box of `extents` around the origin to fill a view of this aspect (width / height)."""
    direction = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    up = np.asarray(up, dtype=float)
    up = up - (up @ direction) * direction
    up /= np.linalg.norm(up)
    across = np.cross(direction, up)
    half = np.asarray(extents) / 2
    reach = lambda axis: float(np.abs(axis) @ half)  # noqa: E731  (the box's half-extent along an axis)
    spread = max(reach(up), reach(across) / aspect) / np.tan(np.radians(view_angle / 2))
    return tuple(direction * (reach(direction) + FIT_MARGIN * spread)), (0.0, 0.0, 0.0), tuple(up)


def camera_from_file(path) -> dict:
    """A camera saved by the viewer (File > Save camera): position, focal_point, up, view_angle."""
    problem = input_problem(path)
    if problem is not None:
        raise GemError(f"{path}: {problem}")
    try:
        data = json.loads(Path(path).read_text())
        camera = {key: [float(value) for value in data[key]] for key in ("position", "focal_point", "up")}
        camera["view_angle"] = float(data.get("view_angle", 30.0))
    except OSError as error:
        raise GemError(f"{path}: cannot read ({error.strerror})") from error
    except (ValueError, KeyError, TypeError) as error:
        raise GemError(f"{path}: not a camera file (position, focal_point, up, view_angle as File > Save camera "
                       "writes them)") from error
    if not all(len(camera[key]) == 3 for key in ("position", "focal_point", "up")):
        raise GemError(f"{path}: position, focal_point and up must have three coordinates each")
    return camera
