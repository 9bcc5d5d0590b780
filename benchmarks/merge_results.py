"""Fold the results of gem-bench runs made into other folders into one results folder.

Runs of one method on some of a dataset's pairs (into a folder of their own, so that
several can run side by side) join the dataset's section of the target folder as
gem-bench itself would have added them (gem_viewer.bench.report.update_results); their
maps are copied into its maps/, and results.md and the curves are written anew.

    python benchmarks/merge_results.py --into benchmarks/results benchmarks/results/part-*
    # a run that wrote into the folder itself, over the committed section:
    python benchmarks/merge_results.py --into benchmarks/results --base committed.json benchmarks/results
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from gem_viewer.bench.report import load_results, update_results, write_all


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--into", required=True, type=Path, help="the results folder to extend")
    parser.add_argument("--base", type=Path, help="results.json to start from (default: the folder's own)")
    parser.add_argument("sources", nargs="+", type=Path, help="folders of other gem-bench runs")
    args = parser.parse_args()
    results = load_results(args.base or args.into / "results.json")
    maps = args.into / "maps"
    maps.mkdir(parents=True, exist_ok=True)
    for source in args.sources:
        other = json.loads((source / "results.json").read_text())
        for section in other["datasets"].values():
            for record in section["pairs"]:
                for entry in record["methods"].values():
                    # Maps are not committed: an older run's may be gone, and then stays so.
                    found = "map" in entry and (source / entry["map"]).is_file()
                    if found and (source / entry["map"]).resolve() != (args.into / entry["map"]).resolve():
                        shutil.copyfile(source / entry["map"], args.into / entry["map"])
            results = update_results(results, section, results.get("machine") or other["machine"])
            print(f"{source}: {section['dataset']}, {len(section['pairs'])} pairs of {', '.join(section['methods'])}")
    write_all(args.into, results)


if __name__ == "__main__":
    main()
