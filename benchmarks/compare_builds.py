"""A speed claim as a ratio against a frozen build, both run alternately in one invocation (issue 22).

The machine's speed varies ~1.5x between slots (other work shares its two cores), so absolute
seconds measured at different times prove little. This checks REF out in a temporary git
worktree and runs `gem-match` of REF and of this work tree alternately (which one goes first
alternates too), each run cold (a fresh, empty eigenpair cache) in a fresh process on the same
venv, with the build's package first on PYTHONPATH, after one untimed run of the sample pair
per preset for each build (a build with compiled loops compiles them then, once). Per pair it
prints each build's median wall time, the ratio REF / work (above 1: the work tree is faster),
each build's peak RSS (the largest child's), the load average before and after, and whether
both builds give the same map, or, where they differ, each one's accuracy at error 0 when the
pair has ground truth.

    python benchmarks/compare_builds.py REF [--pairs DATASET:SRC-TGT[@PRESET] ...] [--preset P]
                                        [-n 3] [--target RATIO] [--data-dir ../shared/datasets] [--out FILE]

A pair is a dataset shape pair (`topkids:kid19-kid00`, `scape:mesh004-mesh027@isometric`,
`tosca:cat0-cat3`, `faust_r:tr_reg_000-tr_reg_001`, the datasets of gem-bench) or a bundled
sample pair (`sample:creature`); `@PRESET` overrides --preset (default: gem-match's,
rigid-landmarks) for that pair. The printed lines go to the top of --out when it is given.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this work tree's gem_viewer: the pair and ground-truth helpers

from gem_viewer.bench.datasets import DATASETS, DatasetError, default_root, parse_pairs  # noqa: E402
from gem_viewer.engine.errors import GemError  # noqa: E402
from gem_viewer.engine.evaluate import GroundTruth, load_ground_truth  # noqa: E402
from gem_viewer.engine.mesh import load_mesh  # noqa: E402
from gem_viewer.engine.params import DEFAULT_PRESET, PRESETS  # noqa: E402
from gem_viewer.samples import SAMPLE_PAIRS, sample_pair  # noqa: E402

from results_file import write_newest_first  # noqa: E402

DEFAULT_PAIRS = ["topkids:kid19-kid00@non-isometric", "scape:mesh004-mesh027@isometric", "scape:mesh004-mesh027",
                 "tosca:cat0-cat3@isometric", "faust_r:tr_reg_000-tr_reg_001"]
TITLE = "# Frozen build against the work tree (benchmarks/compare_builds.py)\n"


@dataclass(frozen=True)
class Case:
    label: str
    source: Path
    target: Path
    preset: str
    truth: object  # (n_source, n_target) -> GroundTruth | None


@dataclass(frozen=True)
class Run:
    seconds: float
    peak_mb: float
    correspondence: np.ndarray


def parse_case(spec: str, root: Path | None, default_preset: str) -> Case:
    """`DATASET:SRC-TGT[@PRESET]` or `sample:NAME[@PRESET]`."""
    body, _, preset = spec.partition("@")
    preset = preset or default_preset
    if preset not in PRESETS:
        raise DatasetError(f"--pairs {spec}: unknown preset {preset!r} (expected one of {', '.join(PRESETS)})")
    dataset, colon, shapes = body.partition(":")
    if dataset == "sample":
        if shapes not in SAMPLE_PAIRS:
            raise DatasetError(f"--pairs {spec}: no sample pair {shapes!r} (there are {', '.join(SAMPLE_PAIRS)})")
        sample = sample_pair(shapes)
        return Case(f"{shapes} ({preset})", sample.source, sample.target, preset,
                    lambda n_source, n_target: load_ground_truth(str(sample.ground_truth), None, n_source, n_target))
    names = shapes.split("-")
    if not colon or dataset not in DATASETS or len(names) != 2:
        raise DatasetError(f"--pairs takes DATASET:SRC-TGT[@PRESET] (datasets {', '.join(DATASETS)}) or "
                           f"sample:NAME, e.g. scape:mesh004-mesh027@isometric; got {spec!r}")
    if root is None:
        raise DatasetError(f"--pairs {spec}: no dataset root (give --data-dir or set GEM_VIEWER_DATASETS)")
    pair = parse_pairs(root, dataset, [":".join(names)])[0]
    return Case(f"{dataset} {pair.label} ({preset})", pair.source_path, pair.target_path, preset, pair.ground_truth)


def build_environment(package: Path, cache: str) -> dict:
    """The environment of a run of the build at `package`: its package first, eigenpairs cached in `cache`."""
    return {**os.environ, "GEM_VIEWER_CACHE": cache,
            "PYTHONPATH": os.pathsep.join([str(package), *filter(None, [os.environ.get("PYTHONPATH")])])}


def run_once(package: Path, case: Case, scratch: Path) -> Run:
    """One cold gem-match of the build at `package`, in a fresh process with an empty cache."""
    output = scratch / "map.npy"
    output.unlink(missing_ok=True)
    command = [sys.executable, "-m", "gem_viewer.cli.match", str(case.source), str(case.target), "-o", str(output),
               "--preset", case.preset, "--quiet"]
    with tempfile.TemporaryDirectory(dir=scratch) as cache:
        started = time.perf_counter()
        child = subprocess.Popen(command, env=build_environment(package, cache), cwd=package,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        _, status, usage = os.wait4(child.pid, 0)  # this child's own peak RSS, not the largest child's so far
        seconds = time.perf_counter() - started
    errors = child.stderr.read().decode(errors="replace")
    child.stderr.close()
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode != 0:
        raise RuntimeError(f"{package}: gem-match failed on {case.label} (exit {child.returncode}):\n{errors[-2000:]}")
    return Run(seconds, usage.ru_maxrss / 1024, np.load(output))


def warm_up(package: Path, presets: set[str], scratch: Path) -> None:
    """One untimed run of the bundled sample pair per preset: a build that compiles loops
    (numba, since 656f65e) compiles them on its first run in a checkout and reads them from its
    cache after, so the timed runs are those of a user's second run on, for both builds."""
    for preset in sorted(presets):
        subprocess.run([sys.executable, "-m", "gem_viewer.cli.match", "--demo", "--preset", preset, "-o",
                        str(scratch / "warm-up.npy"), "--quiet"], cwd=package, check=True, capture_output=True,
                       env=build_environment(package, cache=""))


def agreement(case: Case, ref: list[Run], work: list[Run]) -> str:
    """Whether every run of both builds gave one map, else each build's accuracy at error 0."""
    maps = [run.correspondence for run in ref + work]
    if all(np.array_equal(maps[0], other) for other in maps[1:]):
        return "same map"
    n_source, n_target = len(maps[0]), load_mesh(case.target).n_vertices
    truth: GroundTruth | None = case.truth(n_source, n_target)
    if truth is None:
        return "MAPS DIFFER (no ground truth)"
    accuracy = [", ".join(f"{100 * truth.exact_fraction(run.correspondence):.2f}%" for run in runs)
                for runs in (ref, work)]
    return f"MAPS DIFFER: accuracy@0 ref {accuracy[0]}, work {accuracy[1]}"


def compare(ref_package: Path, work_package: Path, case: Case, n: int, scratch: Path) -> dict:
    load_before = os.getloadavg()
    runs: dict[str, list[Run]] = {"ref": [], "work": []}
    for round_ in range(n):
        order = ("ref", "work") if round_ % 2 == 0 else ("work", "ref")
        for build in order:
            runs[build].append(run_once(ref_package if build == "ref" else work_package, case, scratch))
    load_after = os.getloadavg()
    median = {build: statistics.median(run.seconds for run in results) for build, results in runs.items()}
    return {"case": case, "runs": runs, "median": median, "ratio": median["ref"] / median["work"],
            "peak": {build: max(run.peak_mb for run in results) for build, results in runs.items()},
            "load": (load_before, load_after), "agreement": agreement(case, runs["ref"], runs["work"])}


def describe(result: dict, target: float | None) -> str:
    seconds = {build: ", ".join(f"{run.seconds:.1f}" for run in runs) for build, runs in result["runs"].items()}
    before, after = result["load"]
    reached = "" if target is None else f" {'met' if result['ratio'] >= target else 'missed'} |"
    return (f"| {result['case'].label} | {result['median']['ref']:.1f} ({seconds['ref']}) | "
            f"{result['median']['work']:.1f} ({seconds['work']}) | **{result['ratio']:.2f}x** |{reached} "
            f"{result['peak']['ref']:.0f} / {result['peak']['work']:.0f} | "
            f"{before[0]:.2f} -> {after[0]:.2f} | {result['agreement']} |")


def checkout(ref: str, folder: Path) -> str:
    """REF checked out (detached) in `folder`; returns its short commit id."""
    subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "--quiet", str(folder), ref],
                   check=True, capture_output=True, text=True)
    return subprocess.run(["git", "-C", str(folder), "rev-parse", "--short", "HEAD"], check=True,
                          capture_output=True, text=True).stdout.strip()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog="\n".join(__doc__.splitlines()[1:]),
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("ref", metavar="REF", help="the frozen build: a commit, tag or branch")
    parser.add_argument("--pairs", nargs="+", default=DEFAULT_PAIRS, metavar="PAIR")
    parser.add_argument("--preset", default=DEFAULT_PRESET, choices=PRESETS, help="for pairs without @PRESET")
    parser.add_argument("-n", type=int, default=3, help="cold runs of each build per pair (default 3)")
    parser.add_argument("--data-dir", type=Path, default=None,
                        help="dataset root (default $GEM_VIEWER_DATASETS, else ../shared/datasets)")
    parser.add_argument("--target", type=float, metavar="RATIO",
                        help="the ratio to reach (issue 22: 2 against f0cf1fd), printed beside each measured one")
    parser.add_argument("--out", type=Path, help="put the table at the top of this markdown file")
    args = parser.parse_args(argv)
    if args.n < 1:
        parser.error("-n must be at least 1")
    if args.target is not None and not args.target > 0:
        parser.error("--target must be a positive ratio")
    root = args.data_dir or default_root()
    try:
        cases = [parse_case(spec, root, args.preset) for spec in args.pairs]
    except GemError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="compare_builds_") as scratch:
        folder = Path(scratch) / "ref"
        try:
            ref = checkout(args.ref, folder)
        except subprocess.CalledProcessError as error:
            print(f"error: {args.ref}: cannot be checked out ({error.stderr.strip().splitlines()[-1]})",
                  file=sys.stderr)
            return 2
        try:
            lines = [f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} CPUs, ref {ref} "
                     f"against the work tree, {args.n} cold run(s) each, alternately; load average (1 min) at the "
                     f"start {os.getloadavg()[0]:.2f}", "",
                     f"| pair (preset) | {ref} median s (runs) | work median s (runs) | ratio {ref}/work | "
                     + ("" if args.target is None else f"target >= {args.target:g}x | ")
                     + "peak MB ref / work | load before -> after | maps |",
                     "|---|---|---|---|" + ("" if args.target is None else "---|") + "---|---|---|"]
            print("\n".join(lines), flush=True)
            for package in (folder, REPO):
                warm_up(package, {case.preset for case in cases}, Path(scratch))
            for case in cases:
                lines.append(describe(compare(folder, REPO, case, args.n, Path(scratch)), args.target))
                print(lines[-1], flush=True)
            lines += ["", "Load average (1, 5, 15 min) at the end: " + ", ".join(f"{load:.2f}" for load in os.getloadavg())]
            print(lines[-1])
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(folder)],
                           check=False, capture_output=True)
    if args.out:
        write_newest_first(args.out, TITLE, "\n" + "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
