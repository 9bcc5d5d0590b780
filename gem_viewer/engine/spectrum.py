"""Smallest eigenpairs of the normalised graph Laplacian of a triangle mesh.

2D-GEM needs the k smallest eigenpairs of L = I - D^-1/2 A D^-1/2 (k = 500 on meshes of
12k-50k vertices), the dominant cost of the whole method. ARPACK (`eigsh` in shift-invert
mode) spends most of its time re-orthogonalising one vector at a time against a basis of
ncv ~ 650-1000 vectors (BLAS-2, memory bound). This module instead runs **spectrum slicing
with shift-invert block Lanczos and locking**:

* The spectrum is swept upwards in slices of ~160 eigenvalues; a first pilot slice of 40,
  shifted just below 0, measures the eigenvalue density, which places each next shift
  inside the next slice (60 % of its predicted width), where shift-invert separates the
  wanted eigenvalues best. Each slice factors L - sigma I once (SuperLU, symmetric mode,
  minimum-degree ordering, light threshold pivoting) and runs block Lanczos (block 4) on
  (L - sigma I)^-1 restricted to the complement of the eigenvectors already found
  ("locked"). It stops once its Ritz pairs are converged from its lower end upwards past
  its target, and locks them.
* So a Krylov basis never exceeds ~700 vectors (usually 250-400); a new block is
  orthogonalised against the locked vectors and the basis in one BLAS-3 pass after the
  local three-term step (a second pass only if the first cancelled much); convergence is
  read off a small block-tridiagonal matrix.
* Completeness is checked, not assumed: an unpivoted factorisation just below the k-th
  eigenvalue gives, by Sylvester's inertia, the number of eigenvalues there; any that the
  slices missed (a multiplicity above the block size) are searched for until the count
  agrees. Every returned pair has ||L v - lambda v|| <~ 1e-11 ||L||; the vectors are
  orthonormal to ~1e-14.
* Connected components are solved separately (several zero eigenvalues; an isolated
  vertex is its own eigenvector); a component of at most 1500 vertices, or one with k above
  a quarter of its size, goes to dense `scipy.linalg.eigh` (which cannot be cancelled).

Inside the Lanczos loop BLAS is held to one thread (`workers.one_blas_thread`): the products are
thin and memory bound, and a second thread on shared cores only slowed them. The timings against
scipy's `eigsh` (benchmarks/bench_spectrum.py) are in benchmarks/results/notes.md.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import splu

from .errors import Cancelled, ParameterError
from .workers import one_blas_thread

_DENSE_MAX_N = 1500  # dense eigh up to this size (and when k > n / 4): faster than iterating
_BLOCK = 4  # Lanczos block size; a multiplicity above it is completed by the inertia recount
_FIRST_SLICE = 40  # eigenvalues of the pilot slice that measures the density
_SLICE = 160  # eigenvalues aimed at per later slice
_SHIFT_POSITION = 0.6  # shift at this fraction of the predicted slice width
_TOL = 1e-11  # bound on ||L v - lambda v|| / ||L|| for a pair to be accepted
_BELOW_FIRST = 1e-5  # first shift: this fraction of the spectrum's scale below zero
_RECOUNT_GAP = 1e-6  # the inertia count is taken this fraction of the spectrum's scale below the k-th value
# The spectrum's scale is ||L||, unless a few rows dominate it: at most this many times the median
# diagonal entry. A remeshed scan's sliver triangles (multi-resolution FAUST 8000/tr_reg_001: an
# angle of 1e-5 degrees) give a cotangent Laplacian a few rows ~1e6 times the median, and the
# first shift 1e-5 ||L|| below zero then lies ~15 median entries below the wanted eigenvalues,
# which shift-invert no longer separates (nor, in smaller bases, at -0.2 median entries: a first
# slice that converges nothing is retried closer to zero). The meshes of the datasets read 26 to
# 1.4e4 (the normalised graph Laplacian: 2): their shifts, and their eigenpairs, are what they were.
_SCALE_OVER_MEDIAN = 2e4
_MAX_RETRIES = 4  # slices that lock nothing, or recounts that disagree, before giving up
_SEED = 2022
# From this size on, SuperLU orders with COLAMD instead of minimum degree on A^T + A. On the
# 52.7k-vertex subdivided creature, MMD took 51 s per factorisation and 0.96 s per 4-column
# solve (the eigenpairs 390 s of their 790 s in factorisations), COLAMD 2.9 s and 0.16 s; at
# 13-28k vertices the two are within 2x of each other (MMD's solves the faster), and there
# the eigenpairs stay what they were.
_COLAMD_FROM = 40_000


def normalized_laplacian(adjacency: sp.spmatrix) -> sp.csr_matrix:
    """L = I - D^-1/2 A D^-1/2 of a symmetric non-negative adjacency matrix.

    A vertex of degree 0 gets D^-1/2 = 0, so its row of L is the identity row.
    """
    a = sp.csr_matrix(adjacency, dtype=np.float64)
    if a.shape[0] != a.shape[1]:
        raise ParameterError(f"the adjacency matrix must be square, not {a.shape[0]} x {a.shape[1]}")
    if a.nnz and a.data.min() < 0:
        raise ParameterError("the adjacency matrix has negative entries")
    if a.nnz and abs(a - a.T).max() > 1e-12 * a.data.max():
        raise ParameterError("the adjacency matrix is not symmetric")
    degree = np.asarray(a.sum(axis=1)).ravel()
    scale = np.zeros_like(degree)
    np.divide(1.0, np.sqrt(degree), out=scale, where=degree > 0)
    s = sp.diags(scale)
    lap = sp.identity(a.shape[0], format="csr") - s @ a @ s
    lap = sp.csr_matrix(lap)
    lap.sort_indices()
    return lap


def eigenpairs_look_right(laplacian: sp.csr_matrix, values: np.ndarray, vectors: np.ndarray,
                          tolerance: float = 1e-8) -> bool:
    """A cheap check of pairs read back from a cache: finite, ascending values in the
    Laplacian's range [0, 2], and four spread columns that are orthonormal eigenvectors
    (residual ||L v - lambda v|| within `tolerance` ||L||; this module's pairs are within 1e-11)."""
    if not (np.isfinite(values).all() and np.isfinite(vectors).all()):
        return False
    norm = _norm_bound(laplacian)
    slack = tolerance * norm
    if values.size and (np.any(np.diff(values) < -slack) or values[0] < -slack or values[-1] > 2 + slack):
        return False
    k = len(values)
    columns = np.unique([0, k // 3, 2 * k // 3, k - 1]) if k else np.empty(0, dtype=np.int64)
    sample = vectors[:, columns]
    residual = np.linalg.norm(laplacian @ sample - sample * values[columns], axis=0)
    gram = sample.T @ sample
    return bool(np.all(residual <= slack) and np.abs(gram - np.eye(len(columns))).max(initial=0) <= tolerance)


def smallest_eigenpairs(
    laplacian, k: int, *, cancel: Callable[[], bool] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(values (k,) ascending, vectors (n, k) orthonormal columns).

    `laplacian` is symmetric positive semi-definite (a normalised Laplacian: spectrum in
    [0, 2]). The result depends only on the input. `cancel` is polled at least every few
    tenths of a second; when it returns True, `Cancelled` is raised.
    """
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
        raise ParameterError(f"the number of eigenpairs must be an integer, not {k!r}")
    lap = sp.csr_matrix(laplacian, dtype=np.float64, copy=True)
    n = lap.shape[0]
    if lap.shape[1] != n:
        raise ParameterError(f"the Laplacian must be square, not {lap.shape[0]} x {lap.shape[1]}")
    if not 1 <= k < n:
        raise ParameterError(f"cannot compute {k} eigenpairs of a {n}-vertex mesh: k must be in 1..{n - 1}")
    if not np.isfinite(lap.data).all():
        raise ParameterError("the Laplacian has non-finite entries")
    lap.eliminate_zeros()
    norm = _norm_bound(lap)
    if lap.nnz and abs(lap - lap.T).max() > 1e-12 * norm:
        raise ParameterError("the Laplacian is not symmetric")
    check = _checker(cancel)
    check()

    n_comp, labels = connected_components(lap, directed=False)
    members = np.argsort(labels, kind="stable")
    sizes = np.bincount(labels, minlength=n_comp)
    groups = np.split(members, np.cumsum(sizes)[:-1])
    singles = np.concatenate([g for g in groups if len(g) == 1] or [np.empty(0, np.int64)])
    # Largest first: once k values are known, smaller components only need those below.
    groups = sorted((g for g in groups if len(g) > 1), key=len, reverse=True)

    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    found = np.empty(0)
    for idx in groups:
        check()
        sub = lap if len(idx) == n else lap[idx][:, idx]
        limit = np.partition(found, k - 1)[k - 1] if len(found) >= k else None
        values, rows = _component_pairs(sub, min(k, len(idx)), limit, check)
        parts.append((values, idx, rows))
        found = np.concatenate([found, values])

    # Each isolated vertex is its own eigenvector, with its diagonal entry as the value.
    all_values = np.concatenate([p[0] for p in parts] + [lap.diagonal()[singles]])
    order = np.argsort(all_values, kind="stable")[:k]
    vectors = np.zeros((n, k), order="F")
    offset = 0
    for values, idx, rows in parts:
        picked = np.flatnonzero((order >= offset) & (order < offset + len(values)))
        vectors[np.ix_(idx, picked)] = rows[order[picked] - offset].T
        offset += len(values)
    picked = np.flatnonzero(order >= offset)
    vectors[singles[order[picked] - offset], picked] = 1.0
    return all_values[order], vectors


def _checker(cancel: Callable[[], bool] | None) -> Callable[[], None]:
    def check() -> None:
        if cancel is not None and cancel():
            raise Cancelled("the eigen-decomposition was cancelled")

    return check


def _norm_bound(lap: sp.csr_matrix) -> float:
    """Largest absolute row sum: an upper bound of ||L||_2 for a symmetric L."""
    return float(max(abs(lap).sum(axis=1).max(), np.finfo(float).tiny))


def _component_pairs(lap, k, limit, check):
    """Smallest k eigenpairs (or fewer: those <= limit) of a connected component, vectors as rows."""
    n = lap.shape[0]
    if n <= _DENSE_MAX_N or 4 * k > n:
        values, vectors = scipy.linalg.eigh(lap.toarray(), subset_by_index=(0, k - 1), driver="evr")
        return values, vectors.T
    with one_blas_thread():
        return _Slicer(lap, k, limit, check).run()


class _Slicer:
    """Spectrum slicing by shift-invert block Lanczos with locking, for one connected component.

    Vectors are stored as rows of one array: rows [0, nlock) are the locked eigenvectors,
    the rows after them the Krylov basis of the running slice. Row storage makes every
    orthogonalisation a product of contiguous rows, and a block of rows is exactly the
    Fortran-ordered right-hand side that SuperLU wants.
    """

    def __init__(self, lap, k, limit, check):
        self.lap = lap
        self.n = lap.shape[0]
        self.k = k
        self.limit = limit
        self.check = check
        self.norm = _norm_bound(lap)  # the residuals' bound
        self.scale = min(self.norm, _SCALE_OVER_MEDIAN * float(np.median(np.abs(lap.diagonal())))) or self.norm
        self.rng = np.random.default_rng(_SEED)
        # A slice's basis: ~2-3x its eigenvalues converge them; tight gaps need more.
        self.max_basis = 4 * max(min(k, _SLICE), _FIRST_SLICE) + 8 * _BLOCK
        self.rows = np.empty((k + self.max_basis + 2 * _BLOCK, self.n))
        self.values = np.empty(0)
        self.nlock = 0

    def run(self):
        lo = None  # every eigenvalue <= lo is locked
        sigma = -_BELOW_FIRST * self.scale
        target = min(self.k, _FIRST_SLICE)
        failures = 0
        while self.nlock < self.k and (self.limit is None or lo is None or lo < self.limit):
            new = self._slice(sigma, target, lo, None)
            above = new if lo is None else new[new > lo]
            if not len(above):
                # Nothing converged above the locked range (in the first slice: nothing at all): bring
                # the shift closer to it (to zero).
                failures += 1
                if failures > _MAX_RETRIES:
                    raise RuntimeError("the Lanczos eigensolver did not converge")
                floor = 0.0 if lo is None else lo
                sigma = floor + (sigma - floor) / 4
                continue
            failures = 0
            start = above[0] if lo is None else lo
            width = max(above[-1] - start, 1e-9 * self.scale)
            lo = above[-1]
            target = min(_SLICE, self.k - self.nlock)
            # The measured density predicts where the next `target` eigenvalues end.
            sigma = lo + _SHIFT_POSITION * target * width / len(above)
        self._recount()
        order = np.argsort(self.values, kind="stable")
        return self.values[order], self.rows[order]

    def _keep_smallest(self):
        """Drop locked pairs beyond the k smallest: they are not returned."""
        if self.nlock > self.k:
            order = np.argsort(self.values, kind="stable")[: self.k]
            self.rows[: self.k] = self.rows[order]
            self.values = self.values[order]
            self.nlock = self.k

    def _recount(self):
        """Count the eigenvalues just below the k-th by inertia; search again for any missed."""
        for _ in range(_MAX_RETRIES):
            self._keep_smallest()
            if self.nlock < self.k:
                return  # stopped at `limit`: only values below it are used, all of them found
            kth = self.values.max()
            point = kth - _RECOUNT_GAP * self.scale
            _, below = self._factor(point, count=True)
            if below is None:
                return  # the factorisation pivoted, no inertia: keep what Lanczos found
            have = int(np.count_nonzero(self.values < point))
            if below == have:
                return
            if below < have:
                raise RuntimeError("the eigenvalue count disagrees with the computed eigenvalues")
            self._slice(point, min(below - have, self.k - have), None, point)
        raise RuntimeError("could not find every eigenvalue below the k-th")

    def _factor(self, sigma, count=False):
        """LU of L - sigma I; with `count`, also the number of eigenvalues below sigma (or None).

        Counting needs the factorisation without pivoting: then P A P^T = L U with
        U = D L^T, and the signs of diag(U) are A's inertia (Sylvester). Otherwise a little
        threshold pivoting keeps the solves accurate deep inside the spectrum.
        """
        self.check()
        shifted = (self.lap - sigma * sp.identity(self.n, format="csr")).tocsc()
        options = {"SymmetricMode": True}
        ordering = "COLAMD" if self.n >= _COLAMD_FROM else "MMD_AT_PLUS_A"
        below = None
        if count:
            lu = splu(shifted, permc_spec=ordering, diag_pivot_thresh=0.0, options=options)
            probe = self.rng.standard_normal(self.n)
            accurate = np.linalg.norm(shifted @ lu.solve(probe) - probe) <= 1e-9 * np.linalg.norm(probe)
            # The count is exact unless an eigenvalue is closer to sigma than the backward error.
            if accurate and np.array_equal(lu.perm_r, lu.perm_c):
                below = int(np.count_nonzero(lu.U.diagonal() < 0))
        if below is None:
            lu = splu(shifted, permc_spec=ordering, diag_pivot_thresh=0.01, options=options)
        self.check()
        return lu, below

    def _slice(self, sigma, target, lo, hi):
        """Block Lanczos on (L - sigma I)^-1 deflated by the locked rows; locks and returns new values.

        Without `hi`: locks the converged Ritz pairs above `lo` that are contiguous from the
        bottom, plus any converged below `lo` (missed earlier); stops when `target` are
        contiguous. With `hi`: locks converged pairs below `hi` until `target` are found.
        """
        lu, _ = self._factor(sigma)
        b = _BLOCK
        nlock = self.nlock
        room = min(self.n, len(self.rows)) - nlock - b
        cap = min(self.max_basis, room) // b * b
        locked = self.rows[:nlock]
        basis = self.rows[nlock:]
        proj = np.zeros((cap + b, cap + b))  # row block j: coefficients of Op(block j)

        start = self.rng.standard_normal((b, self.n))
        for _ in range(2):
            start -= (start @ locked.T) @ locked
        basis[:b] = np.linalg.qr(start.T)[0].T

        end = b
        next_check = -(-max(int(1.5 * target), 2 * b) // b) * b
        while True:
            self.check()
            w = np.ascontiguousarray(lu.solve(basis[end - b : end].T).T)
            coef, coupling, new = self._orthogonalise(w, nlock, end)
            proj[end - b : end, :end] = coef
            proj[end - b : end, end : end + b] = coupling
            basis[end : end + b] = new
            end += b
            m = end - b
            if m < next_check and m < cap:
                continue
            lam, bound, ritz = self._ritz(proj, m, sigma)
            ok = bound <= _TOL * self.norm
            if hi is None:
                above = lam > lo if lo is not None else np.ones(m, bool)
                run = int(np.argmin(ok[above])) if not ok[above].all() else int(above.sum())
                take = np.flatnonzero(ok & ~above)
                take = np.concatenate([take, np.flatnonzero(above)[:run]])
                done = run >= target
            else:
                take = np.flatnonzero(ok & (lam < hi))
                done = len(take) >= target
            if done or m >= cap:
                self.rows[nlock : nlock + len(take)] = ritz[:, take].T @ basis[:m]
                self.nlock += len(take)
                self.values = np.concatenate([self.values, lam[take]])
                return lam[take]
            next_check = m + -(-max(b, m // 16) // b) * b

    def _orthogonalise(self, w, nlock, end):
        """Orthogonalise the block w (rows) against the locked rows and the Krylov basis.

        Returns its coefficients on the basis, its coupling to the next block, and that block.
        """
        b = _BLOCK
        basis = self.rows[nlock : nlock + end]
        scale = np.linalg.norm(w, axis=1).max()
        # The three-term recurrence removes the large components; one full pass then takes
        # what rounding left along older vectors, a second only if that pass cancelled much.
        recent = basis[max(0, end - 2 * b) :]
        local = w @ recent.T
        w -= local @ recent
        full = self.rows[: nlock + end]
        before = np.linalg.norm(w, axis=1)
        coef = w @ full.T
        w -= coef @ full
        if np.any(np.linalg.norm(w, axis=1) < 0.7 * before):
            again = w @ full.T
            w -= again @ full
            coef += again
        coef = coef[:, nlock:]
        coef[:, max(0, end - 2 * b) :] += local
        u, s, new = np.linalg.svd(w, full_matrices=False)
        lost = s <= 1e-12 * scale
        if lost.any():
            # The Krylov space closed on these directions: continue with random ones.
            s[lost] = 0.0
            fresh = self.rng.standard_normal((int(lost.sum()), self.n))
            for kept in (full, new[~lost], full, new[~lost]):
                fresh -= (fresh @ kept.T) @ kept
            new[lost] = np.linalg.qr(fresh.T)[0].T
        return coef, u * s, new

    def _ritz(self, proj, m, sigma):
        """Ritz values of L (ascending), their residual bounds, and the Ritz vectors' coordinates."""
        b = _BLOCK
        lower = proj[:m, :m]
        theta, coords = np.linalg.eigh(np.tril(lower) + np.tril(lower, -1).T)
        resid = np.linalg.norm(proj[m - b : m, m : m + b].T @ coords[m - b :], axis=0)
        with np.errstate(divide="ignore"):
            lam = sigma + 1.0 / theta
        # (L - sigma) r / theta is the residual of L when r is that of the inverse.
        bound = (self.norm + abs(sigma)) * resid / np.abs(theta)
        order = np.argsort(lam, kind="stable")
        return lam[order], bound[order], coords[:, order]
