"""A mesh with its preprocessed operators, each computed once on first use and kept.

Changing e or the thresholds never recomputes anything here; eigenpairs, the costly
part, are also kept on disk, keyed by the mesh content and k, so that a second run
on the same mesh (another process, another day) skips them.
"""

from __future__ import annotations

import hashlib
import os
import threading
import time
from collections import OrderedDict
from functools import cached_property
from pathlib import Path
from typing import Callable

import numpy as np
import scipy.sparse as sp

from . import operators
from .atomic import atomic_open, input_problem
from .errors import ParameterError
from .geodesics import LocalGeodesics, local_geodesics
from .mesh import as_mesh
from .params import eigenvector_problem

EIGEN_CACHE_VERSION = 4  # bump when the eigensolver's output or the entry's layout changes (4: checksum, COLAMD from 40k)
# In memory, per operator, the results of this many parameter values (the current and the
# previous run's, so that going back is free); the disk keeps the eigenpairs of every k.
KEPT_IN_MEMORY = 2
STALE_PART_SECONDS = 3600


def default_cache_dir() -> Path | None:
    """$GEM_VIEWER_CACHE (empty: no disk cache), else $XDG_CACHE_HOME/gem_viewer, else ~/.cache/gem_viewer."""
    configured = os.environ.get("GEM_VIEWER_CACHE")
    if configured is not None:
        return Path(configured) if configured else None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "gem_viewer"


class Shape:
    """Operators of one mesh for 2D-GEM; safe to share between runs with other parameters."""

    def __init__(self, mesh, cache_dir: Path | None | str = "default"):
        """`mesh`: a Mesh (load_mesh(path)), a trimesh.Trimesh, a pyvista.PolyData of triangles
        or a (vertices, faces) pair of arrays (see mesh.as_mesh)."""
        self.mesh = as_mesh(mesh)
        self.cache_dir = default_cache_dir() if cache_dir == "default" else (Path(cache_dir) if cache_dir else None)
        self._eigen = _Recent()
        self._descriptors = _Recent()
        self._balls = _Recent()
        self._surface_bases = _Recent()
        self._lock = threading.Lock()

    def __getstate__(self) -> dict:  # picklable with its operators (a lock is not), e.g. to a Dask worker
        state = self.__dict__.copy()
        del state["_lock"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    @property
    def n_vertices(self) -> int:
        return self.mesh.n_vertices

    @cached_property
    def adjacency(self) -> sp.csr_matrix:
        return operators.adjacency(self.mesh)

    @cached_property
    def two_ring(self) -> sp.csr_matrix:
        return operators.strict_two_ring(self.adjacency)

    @cached_property
    def vertex_areas(self) -> np.ndarray:
        return operators.vertex_areas(self.mesh)

    def has_eigenpairs(self, k: int) -> bool:
        return k in self._eigen or (self._cache_file(k) is not None and self._cache_file(k).exists())

    def eigenpairs(self, k: int, cancel: Callable[[], bool] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The k smallest eigenpairs of the normalised graph Laplacian (values ascending)."""
        from .spectrum import normalized_laplacian, smallest_eigenpairs

        problem = eigenvector_problem(k, self.n_vertices, self.mesh.label)
        if problem is not None:
            raise ParameterError(problem)

        def load_or_compute() -> tuple[np.ndarray, np.ndarray]:
            pair = self._load_eigen(k)
            if pair is None:
                pair = smallest_eigenpairs(normalized_laplacian(self.adjacency), k, cancel=cancel)
                self._store_eigen(k, pair)
            return pair

        with self._lock:
            return self._eigen.get_or_make(k, load_or_compute)

    def descriptors(self, radius: float, n_bins: int, min_neighbors: int,
                    cancel: Callable[[], bool] | None = None) -> np.ndarray:
        from .shot import shot_descriptors

        with self._lock:
            return self._descriptors.get_or_make(
                (radius, n_bins, min_neighbors),
                lambda: shot_descriptors(self.mesh, radius_fraction=radius, n_bins=n_bins,
                                         min_neighbors=min_neighbors, cancel=cancel))

    def surface_basis(self, k: int, cancel: Callable[[], bool] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(eigenfunctions (n, k), mass (n,)) of the cotangent Laplacian at unit area (refine.py)."""
        from .refine import surface_basis

        k = min(k, self.n_vertices - 1)
        with self._lock:
            return self._surface_bases.get_or_make(k, lambda: surface_basis(self.mesh, k, cancel=cancel))

    def geodesic_balls(self, size: int, cancel: Callable[[], bool] | None = None) -> LocalGeodesics:
        with self._lock:
            return self._balls.get_or_make(size, lambda: local_geodesics(self.mesh, size, cancel=cancel))

    @property
    def cache_problem(self) -> str | None:
        """Why the eigenpair cache is not used, or None: a folder other users can write to could
        hold their entries (verified, but a link planted there is worse)."""
        if self.cache_dir is None:
            return None
        for folder in (self.cache_dir, self.cache_dir / "eigen"):
            try:
                mode = folder.stat().st_mode
            except OSError:
                continue  # not there yet: made by this user, with the umask
            if mode & 0o022:
                return (f"the eigenpair cache {folder} is writable by other users, so it is not used "
                        "(chmod go-w it, or set GEM_VIEWER_CACHE to a folder of your own)")
        return None

    def _cache_file(self, k: int) -> Path | None:
        if self.cache_dir is None or self.cache_problem is not None:
            return None
        return self.cache_dir / "eigen" / f"{self.mesh.content_hash[:40]}-k{k}-v{EIGEN_CACHE_VERSION}.npz"

    def _load_eigen(self, k: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The cached eigenpairs if they are verified, else None (then they are recomputed and
        the entry replaced): a cache must never change a result, nor stop or hang a run."""
        path = self._cache_file(k)
        if path is None or not os.path.lexists(path) or input_problem(path) is not None:
            return None  # absent, or a FIFO, device or folder where the entry should be: never opened
        try:
            with np.load(path, allow_pickle=False) as data:
                values, vectors, checksum = data["values"], data["vectors"], str(data["checksum"])
        except Exception:
            return None  # damaged, truncated or of another layout
        if (values.shape != (k,) or vectors.shape != (self.n_vertices, k) or values.dtype != np.float64
                or vectors.dtype != np.float64 or checksum != _eigen_checksum(values, vectors)):
            return None
        from .spectrum import eigenpairs_look_right, normalized_laplacian

        if not eigenpairs_look_right(normalized_laplacian(self.adjacency), values, vectors):
            return None  # well-formed but not this mesh's eigenpairs
        return values, vectors

    def _store_eigen(self, k: int, pair: tuple[np.ndarray, np.ndarray]) -> None:
        path = self._cache_file(k)
        if path is None:
            return
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            if os.path.lexists(path) and not path.is_dir() and input_problem(path) is not None:
                path.unlink()  # a FIFO or device in the cache's own folder: not the user's file
            _remove_stale_parts(path.parent)
            # A link at the entry's name is replaced, never written through: the cache's folder
            # holds entries only, and a planted link must not make a run replace another file.
            with atomic_open(path, "wb", follow_links=False) as stream:
                np.savez(stream, values=pair[0], vectors=pair[1], checksum=_eigen_checksum(*pair))
        except OSError:
            pass  # the cache is an optimisation: a read-only or full disk must not stop a run


def _remove_stale_parts(folder: Path) -> None:
    """Temporary files of writes killed outright (SIGKILL, out of memory), which no handler
    could remove; an hour old, no write is still going on in them."""
    for part in folder.glob(".*.part"):
        try:
            if time.time() - part.lstat().st_mtime > STALE_PART_SECONDS:
                part.unlink()
        except OSError:
            pass  # removed by another process meanwhile


def _eigen_checksum(values: np.ndarray, vectors: np.ndarray) -> str:
    digest = hashlib.sha256(np.ascontiguousarray(values, dtype="<f8").tobytes())
    digest.update(np.ascontiguousarray(vectors, dtype="<f8").tobytes())
    return digest.hexdigest()


class _Recent(OrderedDict):
    """Results by parameter value, the KEPT_IN_MEMORY most recently used ones."""

    def get_or_make(self, key, make: Callable):
        if key in self:
            self.move_to_end(key)
            return self[key]
        value = make()  # a Cancelled or other error stores nothing
        self[key] = value
        while len(self) > KEPT_IN_MEMORY:
            self.popitem(last=False)
        return value
