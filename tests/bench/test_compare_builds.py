"""benchmarks/compare_builds.py run as a user would: HEAD against the work tree on the bundled pair."""

import subprocess
import sys

from ..conftest import REPO

SCRIPT = REPO / "benchmarks" / "compare_builds.py"


def _worktrees() -> set[str]:
    """The repository's worktrees (other sessions may add and remove theirs meanwhile)."""
    listing = subprocess.run(["git", "-C", str(REPO), "worktree", "list", "--porcelain"], check=True,
                             capture_output=True, text=True).stdout
    return {line.removeprefix("worktree ") for line in listing.splitlines() if line.startswith("worktree ")}


def test_head_against_the_work_tree_on_the_sample_pair(tmp_path):
    before = _worktrees()
    out = tmp_path / "compare.md"
    completed = subprocess.run([sys.executable, str(SCRIPT), "HEAD", "--pairs", "sample:creature@non-isometric",
                                "-n", "1", "--target", "1.5", "--out", str(out)], capture_output=True, text=True,
                               timeout=300)
    assert completed.returncode == 0, completed.stderr
    row = next(line for line in completed.stdout.splitlines() if line.startswith("| creature (non-isometric)"))
    cells = [cell.strip() for cell in row.strip("|").split("|")]
    ref_seconds, work_seconds = (float(cell.split()[0]) for cell in cells[1:3])
    assert ref_seconds > 0 and work_seconds > 0
    ratio = float(cells[3].strip("*x"))  # of the exact medians; those printed are rounded to 0.1 s
    assert abs(ratio - ref_seconds / work_seconds) <= 0.06 * ratio
    assert "| target >= 1.5x |" in completed.stdout
    assert cells[4] == ("met" if ratio >= 1.5 else "missed")  # judged beside the ratio it reads
    assert all(float(peak) > 50 for peak in cells[5].split(" / "))  # a real process's RSS, in MB
    # A build of the same code as the work tree's (the committed part of it) gives the same map.
    if not subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "gem_viewer"], capture_output=True,
                          text=True).stdout:
        assert cells[7] == "same map"
    assert row in out.read_text()
    assert not [path for path in _worktrees() - before if "compare_builds_" in path]  # the checkout is gone


def test_a_target_that_is_no_ratio_is_refused():
    completed = subprocess.run([sys.executable, str(SCRIPT), "HEAD", "--target", "0"], capture_output=True, text=True)
    assert completed.returncode == 2 and "--target must be a positive ratio" in completed.stderr


def test_a_bad_pair_is_one_line_and_exit_2(tmp_path):
    completed = subprocess.run([sys.executable, str(SCRIPT), "HEAD", "--pairs", "sample:nothing"],
                               capture_output=True, text=True)
    assert completed.returncode == 2
    assert completed.stderr.startswith("error: --pairs sample:nothing: no sample pair") and \
        len(completed.stderr.splitlines()) == 1
