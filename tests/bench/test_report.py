"""results.md: a run rewrites its tables and keeps the section written into it by hand."""

import json
from pathlib import Path

from gem_viewer.bench.report import COMMENTARY, write_all

COMMITTED = Path(__file__).resolve().parents[2] / "benchmarks" / "results" / "results.json"


def test_a_new_run_keeps_the_hand_written_commentary(tmp_path):
    results = json.loads(COMMITTED.read_text())
    write_all(tmp_path, results)
    table = (tmp_path / "results.md").read_text()
    assert COMMENTARY not in table
    head, tail = table.split("\n## Methods\n")
    commentary = [COMMENTARY, "", "- SCAPE: the honest protocol is lower than the oracle (written by hand)."]
    # written with extra blank lines before the next heading: they are not part of it
    (tmp_path / "results.md").write_text(head + "\n" + "\n".join(commentary) + "\n\n\n\n## Methods\n" + tail)
    write_all(tmp_path, results)
    assert (tmp_path / "results.md").read_text() == head + "\n" + "\n".join(commentary) + "\n\n## Methods\n" + tail
