"""The benchmark datasets: where their files are, their ground truth and their pair lists.

Expected layout under the dataset root (point `--root` at your own copies; the files are
read in place, never copied):

    ROOT/TOPKIDS/kid00.off             the null shape (every kid's ground truth points into it)
    ROOT/TOPKIDS/kidNN.off, kidNN_ref.txt   SHREC'16 topology, low resolution; kidNN_ref.txt has
                                       two 1-based columns: kidNN vertex, kid00 vertex
    ROOT/SCAPE/meshNNN.off             ground truth: identity (same vertex ids)
    ROOT/TOSCA/<class><i>.off          e.g. cat0.off, wolf2.off; identity within a class
    ROOT/FAUST/tr_reg_NNN.off or .ply  registrations; identity
    ROOT/FAUST_r/NAME.off, ROOT/TOSCA_r/NAME.off   remeshed FAUST / TOSCA (Ren et al. 2018), each
                                       shape meshed on its own; ground truth corres/NAME.vts (one
                                       1-based vertex id per line: line i of the source's and of
                                       the target's file are the same surface point); dev_pairs.csv
                                       (lines SOURCE,TARGET) lists the default pairs
    ROOT/FAUST_multires/8000/tr_reg_NNN.off, 12000/tr_reg_NNN.off   FAUST remeshed to 8000 and
                                       12000 vertices whose first 6890 vertices are the
                                       registration's: ground truth i <-> i for those only

Default pairs (only those whose two meshes are present; `--pairs` replaces them):
- TOPKIDS: kidNN -> kid00 for every kidNN with its reference file.
- TOSCA: the 80 pairs of the 2D-GEM paper (the authors' release).
- SCAPE: mesh000 -> mesh001, mesh002 -> mesh003, ..., mesh018 -> mesh019 (10 pairs of
  different poses of the one subject).
- FAUST: 7 pairs among the 14 registrations this project's machines have: within a subject
  (000-001, 003-004, 017-018, 024-025) and across subjects (007-012, 019-020, 063-095).
- FAUST_r, TOSCA_r: the pairs of the folder's dev_pairs.csv.
- FAUST_multires: tr_reg_000 -> tr_reg_001, 002 -> 003, ..., 008 -> 009 (5 pairs of one
  subject's poses), source from 8000/, target from 12000/; the metrics count the 6890
  shared vertices only.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from ..engine.errors import GemError
from ..engine.evaluate import (GroundTruth, ground_truth_from_references, ground_truth_from_vts,
                               identity_ground_truth, shared_prefix_ground_truth)

MESH_SUFFIXES = (".off", ".ply", ".obj")
TOPKIDS_NULL_SHAPE = "kid00"

# The 2D-GEM paper's TOSCA evaluation, (source, target), from the authors' release.
PAPER_TOSCA_PAIRS = tuple(tuple(pair.split("-")) for pair in """
    cat0-cat6 cat1-cat10 cat2-cat6 cat3-cat2 cat4-cat1 cat5-cat4 cat6-cat3 cat7-cat1 cat8-cat7 cat9-cat5
    cat10-cat3 centaur0-centaur5 centaur1-centaur4 centaur2-centaur0 centaur3-centaur0 centaur4-centaur5
    centaur5-centaur2 david0-david12 david1-david6 david6-david12 david10-david12 david11-david13
    david12-david1 david13-david12 dog0-dog6 dog1-dog0 dog2-dog0 dog3-dog6 dog5-dog3 dog6-dog1 dog7-dog8
    dog8-dog5 dog10-dog8 gorilla1-gorilla5 gorilla5-gorilla14 gorilla8-gorilla1 gorilla14-gorilla8
    horse0-horse10 horse5-horse7 horse6-horse14 horse7-horse15 horse10-horse7 horse14-horse10
    horse15-horse10 horse17-horse5 michael0-michael2 michael1-michael10 michael2-michael16
    michael3-michael1 michael4-michael5 michael5-michael7 michael6-michael16 michael7-michael6
    michael8-michael9 michael9-michael13 michael10-michael17 michael11-michael4 michael12-michael15
    michael13-michael2 michael14-michael5 michael15-michael14 michael16-michael7 michael17-michael14
    michael18-michael4 michael19-michael3 victoria0-victoria2 victoria1-victoria17 victoria2-victoria21
    victoria4-victoria0 victoria7-victoria4 victoria10-victoria25 victoria12-victoria2
    victoria17-victoria0 victoria21-victoria0 victoria23-victoria21 victoria24-victoria0
    victoria25-victoria17 wolf0-wolf1 wolf1-wolf2 wolf2-wolf0
""".split())
SCAPE_PAIRS = tuple((f"mesh{i:03d}", f"mesh{i + 1:03d}") for i in range(0, 20, 2))
FAUST_PAIRS = (("tr_reg_000", "tr_reg_001"), ("tr_reg_003", "tr_reg_004"), ("tr_reg_017", "tr_reg_018"),
               ("tr_reg_024", "tr_reg_025"), ("tr_reg_007", "tr_reg_012"), ("tr_reg_019", "tr_reg_020"),
               ("tr_reg_063", "tr_reg_095"))
MULTIRES_PAIRS = tuple((f"tr_reg_{i:03d}", f"tr_reg_{i + 1:03d}") for i in range(0, 10, 2))
FAUST_VERTICES = 6890  # the registrations' vertices, first in every multi-resolution file
PAIRS_FILE = "dev_pairs.csv"


class DatasetError(GemError):
    """A dataset root, folder, shape or pair that cannot be used."""


@dataclass(frozen=True)
class Dataset:
    name: str
    folder: str
    preset: str  # the 2D-GEM preset of the paper for this dataset
    truth: str  # "identity" (vertex i <-> i), "references" (TOPKIDS), "vts" (corres/NAME.vts), "shared" (multires)
    pairs_note: str
    source_folder: str = ""  # subfolders of the sources and targets (multi-resolution FAUST)
    target_folder: str = ""

    @property
    def identity(self) -> bool:
        return self.truth == "identity"


DATASETS = {
    "topkids": Dataset("topkids", "TOPKIDS", "non-isometric", "references", "kidNN -> kid00 for every kid present"),
    "scape": Dataset("scape", "SCAPE", "isometric", "identity",
                     "mesh000->mesh001, mesh002->mesh003, ..., mesh018->mesh019"),
    "tosca": Dataset("tosca", "TOSCA", "isometric", "identity", "the paper's 80 pairs, filtered to the shapes present"),
    "faust": Dataset("faust", "FAUST", "isometric", "identity", "7 fixed pairs among 14 registrations"),
    "faust_r": Dataset("faust_r", "FAUST_r", "isometric", "vts", f"the pairs of {PAIRS_FILE}"),
    "tosca_r": Dataset("tosca_r", "TOSCA_r", "isometric", "vts", f"the pairs of {PAIRS_FILE}"),
    "faust_multires": Dataset("faust_multires", "FAUST_multires", "isometric", "shared",
                              "tr_reg_000->tr_reg_001, ..., tr_reg_008->tr_reg_009, 8000 -> 12000 vertices",
                              source_folder="8000", target_folder="12000"),
}


@dataclass(frozen=True)
class Pair:
    """A source and a target mesh of one dataset, with what their ground truth comes from."""

    dataset: str
    source: str
    target: str
    source_path: Path
    target_path: Path
    references: tuple[Path, ...] = ()  # TOPKIDS: source -> null shape [, target -> null shape]
    vts: tuple[Path, ...] = ()  # remeshed FAUST / TOSCA: source .vts, target .vts
    shared_vertices: int | None = None  # multi-resolution FAUST: vertex i <-> i below this

    @property
    def identity(self) -> bool:
        return not self.references and not self.vts and self.shared_vertices is None

    @property
    def label(self) -> str:
        return f"{self.source} -> {self.target}"

    def ground_truth(self, n_source: int, n_target: int) -> GroundTruth:
        if self.identity:
            return identity_ground_truth(n_source, n_target)
        if self.vts:
            return ground_truth_from_vts(*self.vts, n_source, n_target)
        if self.shared_vertices is not None:
            return shared_prefix_ground_truth(self.shared_vertices, n_source, n_target)
        return ground_truth_from_references(self.references[0], n_source, n_target,
                                            self.references[1] if len(self.references) > 1 else None)


def default_root() -> Path | None:
    """$GEM_VIEWER_DATASETS, else ../shared/datasets beside the source checkout."""
    configured = os.environ.get("GEM_VIEWER_DATASETS")
    if configured:
        return Path(configured)
    beside = Path(__file__).resolve().parents[3] / "shared" / "datasets"
    return beside if beside.is_dir() else None


def dataset_folder(root: Path, dataset: Dataset) -> Path:
    if not root.is_dir():
        raise DatasetError(f"{root}: dataset root not found (expected folders "
                           f"{', '.join(dataset.folder + '/' for dataset in DATASETS.values())})")
    folder = root / dataset.folder
    if not folder.is_dir():
        raise DatasetError(f"{folder}: not found (the {dataset.folder} meshes go in {dataset.folder}/ under the root)")
    return folder


def mesh_path(folder: Path, name: str) -> Path | None:
    for suffix in MESH_SUFFIXES:
        path = folder / f"{name}{suffix}"
        if path.is_file():
            return path
    return None


def default_pairs(root: Path, name: str) -> list[Pair]:
    dataset = DATASETS[name]
    folder = dataset_folder(root, dataset)
    if name == "topkids":
        kids = sorted(path.stem for path in folder.glob("kid*.off") if path.stem != TOPKIDS_NULL_SHAPE)
        wanted = [(kid, TOPKIDS_NULL_SHAPE) for kid in kids if (folder / f"{kid}_ref.txt").is_file()]
    elif dataset.truth == "vts":
        wanted = _listed_pairs(folder / PAIRS_FILE)
    else:
        wanted = {"scape": SCAPE_PAIRS, "tosca": PAPER_TOSCA_PAIRS, "faust": FAUST_PAIRS,
                  "faust_multires": MULTIRES_PAIRS}[name]
    pairs = [_pair(dataset, folder, source, target) for source, target in wanted
             if mesh_path(folder / dataset.source_folder, source) and mesh_path(folder / dataset.target_folder, target)]
    if not pairs:
        raise DatasetError(f"{folder}: none of the default {dataset.folder} pairs is present "
                           f"({dataset.pairs_note}; see gem-bench --help for the layout)")
    return pairs


def _listed_pairs(path: Path) -> list[tuple[str, str]]:
    """The `SOURCE,TARGET` lines of a dev_pairs.csv."""
    try:
        lines = path.read_text().splitlines()
    except OSError as error:
        raise DatasetError(f"{path}: cannot be read ({error.strerror or error}); it lists the default pairs") from error
    pairs = []
    for number, line in enumerate(lines, start=1):
        fields = [field.strip() for field in line.split(",")]
        if fields == [""]:
            continue
        if len(fields) != 2 or not all(fields):
            raise DatasetError(f"{path}: line {number} is not SOURCE,TARGET: {line[:60]!r}")
        pairs.append((fields[0], fields[1]))
    return pairs


def parse_pairs(root: Path, name: str, specs: list[str]) -> list[Pair]:
    """`SRC:TGT` shape names of the dataset (file names without their extension)."""
    dataset = DATASETS[name]
    folder = dataset_folder(root, dataset)
    pairs = []
    for spec in specs:
        source, colon, target = spec.partition(":")
        if not colon or not source or not target or ":" in target:
            raise DatasetError(f"--pairs takes SOURCE:TARGET shape names, e.g. {_example(name)}; got {spec!r}")
        for shape, subfolder in ((source, dataset.source_folder), (target, dataset.target_folder)):
            if mesh_path(folder / subfolder, shape) is None:
                raise DatasetError(f"{folder / subfolder}: no mesh named {shape!r} "
                                   f"(looked for {', '.join(shape + s for s in MESH_SUFFIXES)})")
        if source == target and dataset.source_folder == dataset.target_folder:
            raise DatasetError(f"--pairs {spec}: source and target are the same mesh")
        pairs.append(_pair(dataset, folder, source, target))
    return pairs


def _pair(dataset: Dataset, folder: Path, source: str, target: str) -> Pair:
    paths = mesh_path(folder / dataset.source_folder, source), mesh_path(folder / dataset.target_folder, target)
    if dataset.truth == "identity":
        return Pair(dataset.name, source, target, *paths)
    if dataset.truth == "shared":
        return Pair(dataset.name, source, target, *paths, shared_vertices=FAUST_VERTICES)
    if dataset.truth == "vts":
        vts = tuple(folder / "corres" / f"{shape}.vts" for shape in (source, target))
        for path in vts:
            if not path.is_file():
                raise DatasetError(f"{path}: ground truth not found ({dataset.folder}'s corres/NAME.vts)")
        return Pair(dataset.name, source, target, *paths, vts=vts)
    if source == TOPKIDS_NULL_SHAPE:
        raise DatasetError(f"{source} is the TOPKIDS null shape, which the ground truth maps into: "
                           f"use it as a target (kid_i -> kid_j goes through it)")
    references = tuple(folder / f"{shape}_ref.txt" for shape in (source, target) if shape != TOPKIDS_NULL_SHAPE)
    for reference in references:
        if not reference.is_file():
            raise DatasetError(f"{reference}: reference file not found (TOPKIDS ground truth)")
    return Pair(dataset.name, source, target, *paths, references=references)


def _example(name: str) -> str:
    return {"topkids": "kid03:kid07", "scape": "mesh040:mesh050", "tosca": "cat0:cat1",
            "tosca_r": "cat0:cat1"}.get(name, "tr_reg_000:tr_reg_001")
