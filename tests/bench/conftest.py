"""Fake dataset roots in the layout gem-bench expects, built from meshes the project owns."""

import numpy as np
import pytest

from gem_viewer.engine.correspondence import read_correspondence
from gem_viewer.samples import sample_pair


def write_off(path, vertices, faces):
    lines = ["OFF", f"{len(vertices)} {len(faces)} 0"]
    lines += [f"{x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    lines += [f"3 {a} {b} {c}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


def small_pair():
    """A lumpy sphere (642 vertices, no symmetry) and the same mesh bent: identity ground truth.
    Small enough for every method, GRAMPA's dense eigendecompositions included, in seconds."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=3)
    v = np.asarray(sphere.vertices)
    lumpy = v * (1 + 0.25 * v[:, :1] + 0.15 * v[:, 1:2] ** 2 + 0.1 * v[:, 2:3] ** 3)
    angle = 0.5 * np.clip(lumpy[:, 2], 0, None)
    bent = lumpy.copy()
    bent[:, 0] = lumpy[:, 0] * np.cos(angle) - lumpy[:, 2] * np.sin(angle)
    bent[:, 2] = lumpy[:, 0] * np.sin(angle) + lumpy[:, 2] * np.cos(angle)
    return lumpy, bent, np.asarray(sphere.faces)


@pytest.fixture
def small_root(tmp_path):
    """FAUST/ with the small pair as tr_reg_000 -> tr_reg_001."""
    lumpy, bent, faces = small_pair()
    (tmp_path / "FAUST").mkdir()
    write_off(tmp_path / "FAUST" / "tr_reg_000.off", lumpy, faces)
    write_off(tmp_path / "FAUST" / "tr_reg_001.off", bent, faces)
    return tmp_path


@pytest.fixture
def sample_root(tmp_path):
    """The bundled creature as TOPKIDS (kid00 = pose A, kid01 = glued, kid02 = pose B, with
    their reference files) and as SCAPE (mesh000 = pose A, mesh001 = pose B)."""
    creature, glued = sample_pair("creature"), sample_pair("creature-glued")
    kids = tmp_path / "TOPKIDS"
    kids.mkdir()
    (kids / "kid00.off").write_bytes(creature.source.read_bytes())
    (kids / "kid01.off").write_bytes(glued.source.read_bytes())
    (kids / "kid02.off").write_bytes(creature.target.read_bytes())
    to_a = read_correspondence(glued.ground_truth)
    for name, mapping in (("kid01", to_a), ("kid02", np.arange(3298))):
        rows = [f"{i + 1:6d} {j + 1:6d}" for i, j in enumerate(mapping)]
        (kids / f"{name}_ref.txt").write_text("\n".join(rows) + "\n")
    (tmp_path / "SCAPE").mkdir()
    (tmp_path / "SCAPE" / "mesh000.off").write_bytes(creature.source.read_bytes())
    (tmp_path / "SCAPE" / "mesh001.off").write_bytes(creature.target.read_bytes())
    return tmp_path
