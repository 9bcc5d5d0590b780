"""Time `smallest_eigenpairs` against ARPACK shift-invert (`eigsh`) on benchmark meshes.

    python benchmarks/bench_spectrum.py [--datasets DIR] [--runs 3] [--meshes scape,cat,faust,kid]
                                        [--methods slicing,eigsh,eigsh-1t]

Every run is a fresh subprocess (so each one's peak memory is its own), and the methods'
runs are interleaved mesh by mesh, round by round, so that both see the same machine load;
the table gives medians. "extra MB" is the peak resident memory of the call above what the
process held before it (mesh and Laplacian loaded). After the timed rounds, one untimed run
per mesh compares the two methods' eigenvalues and subspaces. "eigsh-1t" is eigsh with
OpenBLAS held to one thread (OPENBLAS_NUM_THREADS=1), which suffers less from a loaded machine.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
MESHES = {  # name: (file under the datasets folder, k)
    "scape": ("SCAPE/mesh000.off", 500),
    "cat": ("TOSCA/cat0.off", 500),
    "faust": ("FAUST/tr_reg_000.off", 500),
    "kid": ("TOPKIDS/kid00.off", 10),
}
METHODS = ("slicing", "eigsh", "eigsh-1t")


def laplacian(path: Path):
    from gem_viewer.engine.mesh import load_mesh
    from gem_viewer.engine.operators import adjacency
    from gem_viewer.engine.spectrum import normalized_laplacian

    return normalized_laplacian(adjacency(load_mesh(path)))


def solve(method: str, lap, k: int):
    if method == "slicing":
        from gem_viewer.engine.spectrum import smallest_eigenpairs

        return smallest_eigenpairs(lap, k)
    from scipy.sparse.linalg import eigsh

    # ncv ~ 1.4 k was the fastest setting measured for k = 500 (the default 2k + 1 is slower).
    values, vectors = eigsh(lap, k=k, sigma=-1e-3, ncv=max(2 * k + 1, 20) if k < 100 else int(1.4 * k))
    order = np.argsort(values)
    return values[order], vectors[:, order]


def child(method: str, path: str, k: int) -> None:
    """One timed run; prints a JSON line."""
    lap = laplacian(Path(path))
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    started = time.perf_counter()
    values, vectors = solve(method, lap, k)
    seconds = time.perf_counter() - started
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    residual = np.linalg.norm(lap @ vectors - vectors * values, axis=0).max()
    orth = np.abs(vectors.T @ vectors - np.eye(k)).max()
    print(json.dumps({"n": lap.shape[0], "seconds": seconds, "extra_mb": (peak - before) / 1024, "residual": float(residual),
                      "orth": float(orth), "sorted": bool(np.all(np.diff(values) >= 0))}))


def compare(path: Path, k: int) -> dict:
    """Untimed: eigenvalue difference and largest principal angle between the two methods."""
    lap = laplacian(path)
    ours, arpack = solve("slicing", lap, k), solve("eigsh", lap, k)
    next_value = solve("slicing", lap, k + 1)[0][k]
    outside = arpack[1] - ours[1] @ (ours[1].T @ arpack[1])
    return {"dlambda": float(np.abs(ours[0] - arpack[0]).max()), "sin_angle": float(np.linalg.norm(outside, 2)),
            "gap": float(next_value - arpack[0][-1])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--datasets", type=Path,
                        default=Path(os.environ.get("GEM_VIEWER_DATASETS", REPO.parent / "shared" / "datasets")))
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--meshes", default=",".join(MESHES))
    parser.add_argument("--methods", default="slicing,eigsh", help=f"some of {','.join(METHODS)}")
    parser.add_argument("--no-compare", action="store_true", help="skip the untimed accuracy comparison")
    parser.add_argument("--child", nargs=3, metavar=("METHOD", "PATH", "K"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child[0], args.child[1], int(args.child[2]))
        return

    names = args.meshes.split(",")
    methods = args.methods.split(",")
    try:
        import threadpoolctl  # noqa: F401

        print("threadpoolctl installed: the Lanczos loop runs BLAS on one thread")
    except ImportError:
        print("threadpoolctl not installed: BLAS keeps its default thread count")
    print(f"load average before: {os.getloadavg()}")
    results: dict[tuple[str, str], list[dict]] = {}
    for round_ in range(args.runs):
        for name in names:
            file, k = MESHES[name]
            for method in methods if round_ % 2 == 0 else methods[::-1]:
                env = dict(os.environ, OPENBLAS_NUM_THREADS="1") if method == "eigsh-1t" else None
                out = subprocess.run([sys.executable, __file__, "--child", method, str(args.datasets / file), str(k)],
                                     check=True, capture_output=True, text=True, env=env).stdout
                run = json.loads(out.strip().splitlines()[-1])
                run["load"] = os.getloadavg()[0]
                results.setdefault((name, method), []).append(run)
                print(f"  round {round_ + 1} {name:6s} {method:8s} {run['seconds']:7.2f} s  "
                      f"{run['extra_mb']:6.0f} MB  load {run['load']:.1f}", flush=True)
    print(f"load average after: {os.getloadavg()}")

    print(f"\n{'mesh':8s} {'n':>6s} {'k':>4s} {'method':8s} {'median s':>9s} {'min s':>7s} {'extra MB':>9s} "
          f"{'max resid':>10s} {'orth err':>9s}  speed-up")
    for name in names:
        file, k = MESHES[name]
        n = results[(name, methods[0])][0]["n"]
        medians = {m: float(np.median([r["seconds"] for r in results[(name, m)]])) for m in methods}
        for method in methods:
            runs = results[(name, method)]
            speed = "  ".join(f"{medians[m] / medians[method]:.1f}x vs {m}" for m in methods
                              if method == "slicing" and m != method)
            print(f"{name:8s} {n:6d} {k:4d} {method:8s} {medians[method]:9.2f} {min(r['seconds'] for r in runs):7.2f} "
                  f"{np.median([r['extra_mb'] for r in runs]):9.0f} {max(r['residual'] for r in runs):10.1e} "
                  f"{max(r['orth'] for r in runs):9.1e}  {speed}")
    if not args.no_compare and {"slicing", "eigsh"} <= set(methods):
        print("\nslicing vs eigsh (untimed): max |lambda difference|, sine of the largest principal angle")
        for name in names:
            file, k = MESHES[name]
            c = compare(args.datasets / file, k)
            print(f"  {name:6s} dlambda {c['dlambda']:.1e}  sin angle {c['sin_angle']:.1e}  "
                  f"(gap after the k-th eigenvalue {c['gap']:.1e})")


if __name__ == "__main__":
    main()
