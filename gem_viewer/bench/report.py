"""results.json (every pair and method), results.md (the table) and one PNG of curves per dataset.

A run covers one dataset; its section replaces that dataset's in an existing results.json
of the same folder, so that runs of several datasets into one folder make one table. A run
of other methods on the same pairs (same shuffling) adds its methods to the section instead,
so that a new method gets its column without running the others again.
"""

from __future__ import annotations

import io
import json
import platform
from pathlib import Path

import numpy as np

from ..engine.atomic import atomic_open
from ..engine.evaluate import CURVE_THRESHOLDS
from ..engine.workers import available_cpus
from ..version import __version__
from .datasets import DATASETS
from .methods import DESCRIPTIONS, GRAMPA_MAX_VERTICES

# Accuracy at geodesic error 0 (%) reported in the 2D-GEM paper (NeurIPS 2022). Its 2D-GEM
# numbers come from the authors' code: on SCAPE and TOSCA that is the released-code protocol.
PAPER = {
    ("topkids", "gem"): "90.5", ("scape", "gem"): "84.9", ("tosca", "gem"): "92.5",
    ("scape", "gem-released"): "84.9", ("tosca", "gem-released"): "92.5",
    ("topkids", "grampa"): "84.6", ("scape", "grampa"): "~10",
}
# What a method is held to, by (dataset, method, default pairs?): accuracy at error 0, or on
# remeshed shapes the mean error x100 (issue 21's targets; its SCAPE distant poses on --pairs).
TARGETS = {("scape", "gem-rigid", True): "≥ 85%", ("scape", "gem-rigid", False): "≥ 85% (distant poses)",
           ("tosca", "gem-rigid", True): "≥ 99.5%", ("faust", "gem-rigid", True): "≥ 99.7%",
           ("topkids", "gem", True): "≥ 97.4%", ("topkids", "gem-rigid", True): "≥ gem's (non-isometric preset)",
           ("topkids", "gem-rigid", False): "≥ gem's (non-isometric preset)",
           ("faust_r", "gem-rigid", True): "error ≤ 1.2, no pair > 2.5, below pyfm's",
           ("tosca_r", "gem-rigid", True): "error ≤ 2.0, no pair > 4, below pyfm's",
           ("faust_multires", "gem-rigid", True): "≥ 95%"}
COMMENTARY = "## What the numbers say"  # a section written by hand into results.md: a new run keeps it
MEMORY_NOTE = ("peak resident set size (ru_maxrss) of a fresh process that runs only that method; it includes "
               "the interpreter, numpy/scipy and both meshes, which alone take the pair's baseline_memory_mb")
SECONDS_NOTE = ("wall-clock seconds of the method in its process, from the loaded meshes to the map (mesh reading "
                "and evaluation excluded); zoomout's and 2D-GEM's include those of the shared SHOT map they start "
                "from, pyfm's its own eigenpairs and descriptors; 2D-GEM's include the eigenpairs its parameters "
                "need (none without the spectral step) unless "
                "read from the disk cache (see the notes)")


def load_results(path: Path) -> dict:
    """The results.json of an earlier run in the same folder, or a fresh one."""
    fresh = {"datasets": {}}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return fresh
    return data if isinstance(data, dict) and isinstance(data.get("datasets"), dict) else fresh


def update_results(results: dict, section: dict, machine: dict) -> dict:
    results.update({
        "gem_viewer": __version__, "machine": machine, "peak_memory": MEMORY_NOTE, "seconds": SECONDS_NOTE,
        "curve_thresholds": [float(t) for t in CURVE_THRESHOLDS], "method_descriptions": DESCRIPTIONS,
        "paper_accuracy_at_0_percent": {f"{d}/{m}": value for (d, m), value in PAPER.items()},
    })
    previous = results["datasets"].get(section["dataset"])
    results["datasets"][section["dataset"]] = _merged(previous, section) if previous else section
    return results


def _merged(previous: dict, section: dict) -> dict:
    """`section` with the methods of `previous` it did not run, when its pairs are some of
    `previous`'s (with the same shuffling): the pairs it has not run keep `previous`'s
    results, its own methods marked as not run there; `previous`'s order of pairs stays."""
    def key(record: dict) -> tuple[str, str]:
        return record["source"], record["target"]

    new = {key(record): record for record in section["pairs"]}
    if not set(new) <= {key(record) for record in previous["pairs"]} \
            or previous.get("shuffle_target") != section.get("shuffle_target"):
        return section
    from .runner import averages

    kept = [name for name in previous["methods"] if name not in section["methods"]]
    not_run = {name: {"status": "skipped", "reason": "not run on this pair by the run that added the method"}
               for name in section["methods"]}
    pairs = []
    for old in previous["pairs"]:
        record = new.get(key(old), {**old, "methods": not_run})
        pairs.append({**record, "methods": {**{name: old["methods"][name] for name in kept}, **record["methods"]}})
    merged = {**section, "methods": [*kept, *section["methods"]], "pairs": pairs,
              "parameters": {**previous.get("parameters", {}), **section["parameters"]},
              "default_pairs": previous.get("default_pairs", True),
              "earlier_runs": previous.get("earlier_runs", [])}
    if previous.get("started") != section.get("started"):  # not an earlier pair of this same run
        merged["earlier_runs"] = [*merged["earlier_runs"], {
            **{name: previous.get(name) for name in ("started", "wall_seconds", "load_average_start",
                                                     "load_average_end")},
            "methods": kept}]
    merged["averages"] = averages(merged["pairs"], tuple(merged["methods"]))
    return merged


def machine_description() -> dict:
    return {"platform": platform.platform(), "python": platform.python_version(), "cpus": available_cpus()}


def write_all(out_dir: Path, results: dict) -> None:
    with atomic_open(out_dir / "results.json", "w") as stream:
        json.dump(results, stream, indent=1)
    for name, section in results["datasets"].items():
        plot_curves(out_dir / f"curves_{name}.png", section)
    commentary = _commentary(out_dir / "results.md")
    with atomic_open(out_dir / "results.md", "w") as stream:
        stream.write(markdown(results, commentary))


def _commentary(path: Path) -> list[str]:
    """The hand-written section of an earlier results.md (COMMENTARY to the next heading), or none."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return []
    if COMMENTARY not in lines:
        return []
    start = lines.index(COMMENTARY)
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
    while end > start + 1 and not lines[end - 1].strip():
        end -= 1
    return lines[start:end]


def _percent(value: float | None) -> str:
    return "—" if value is None else f"{100 * value:.1f}"


def _error(value: float | None) -> str:
    """A mean geodesic error as the field quotes it: x100."""
    return "—" if value is None else f"{100 * value:.2f}"


def markdown(results: dict, commentary: list[str] = ()) -> str:
    """The tables, with `commentary` (a section of lines written by hand) after the summary."""
    sections = [results["datasets"][name] for name in DATASETS if name in results["datasets"]]
    lines = ["# gem-bench results", "",
             "Accuracy: % of source vertices matched to exactly the right vertex (geodesic error 0), "
             "averaged over the pairs a method ran on. Mean error: geodesic distance on the target from the "
             "found to the true vertex / sqrt(target area), x100 (the field's convention), averaged over the "
             "ground-truth points (remeshed shapes: the .vts points; multi-resolution FAUST: the 6890 shared "
             "vertices) and the pairs. Seconds: mean per pair. Peak memory: largest per pair.", "",
             "| dataset | method | pairs | accuracy at 0 (%) | paper (%) | target | mean error (x100) | seconds | "
             "peak memory (MB) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for section in sections:
        n_pairs = len(section["pairs"])
        for method in section["methods"]:
            row = section["averages"][method]
            seconds = "—" if row["seconds"] is None else f"{row['seconds']:.1f}"
            memory = "—" if row["peak_memory_mb"] is None else f"{row['peak_memory_mb']:.0f}"
            lines.append(f"| {DATASETS[section['dataset']].folder} | {method} | {row['n_pairs']}/{n_pairs} | "
                         f"{_percent(row['accuracy_at_0'])} | {PAPER.get((section['dataset'], method), '—')} | "
                         f"{TARGETS.get((section['dataset'], method, section.get('default_pairs', True)), '—')} | "
                         f"{_error(row['mean_error'])} | {seconds} | {memory} |")
    common = [(section, *_common_pairs(section)) for section in sections]
    if any(methods_ for _, methods_, records in common if records):
        lines += ["", "On the pairs where every method ran (the fair comparison when some skipped pairs):", "",
                  "| dataset | pairs | " + " | ".join(DESCRIPTIONS) + " |", "|---|---|" + "---|" * len(DESCRIPTIONS)]
        for section, methods_, records in common:
            if records:
                cells = [_percent(np.mean([r["methods"][m]["accuracy_at_0"] for r in records])) if m in methods_
                         else "—" for m in DESCRIPTIONS]
                lines.append(f"| {DATASETS[section['dataset']].folder} | {len(records)} | " + " | ".join(cells) + " |")
    if commentary:
        lines += ["", *commentary]
    lines += ["", "## Methods", ""]
    lines += [f"- `{name}`: {text}." for name, text in DESCRIPTIONS.items()]
    lines += ["", "## How it was measured", "",
              "- Paper: the 2D-GEM paper's accuracy at error 0; its 2D-GEM numbers come from the authors' "
              "code, which on SCAPE and TOSCA is the released-code protocol (compare with `gem-released`).",
              f"- Peak memory: {MEMORY_NOTE}.", f"- Seconds: {SECONDS_NOTE}.",
              f"- GRAMPA is skipped above {GRAMPA_MAX_VERTICES} vertices (see gem_viewer/bench/methods.py).",
              f"- Machine: {results['machine']['platform']}, Python {results['machine']['python']}, "
              f"{results['machine']['cpus']} CPUs; gem_viewer {results['gem_viewer']}."]
    for section in sections:
        lines += ["", f"## {DATASETS[section['dataset']].folder}", "",
                  f"Run {section['started']}, {section['wall_seconds']:.0f} s; load average "
                  f"{_load(section['load_average_start'])} at the start, {_load(section['load_average_end'])} "
                  f"at the end." + "".join(f" Earlier run {run['started']} ({', '.join(run['methods'])}), "
                                           f"{run.get('wall_seconds') or 0:.0f} s." for run in section.get("earlier_runs", []))
                  + (f" Every target's vertices and faces shuffled (seed {section['shuffle_target']})."
                     if section.get("shuffle_target") is not None else "")
                  + (" Mean errors from exact geodesics (--geodesics exact)."
                     if section.get("geodesics") == "exact" else ""),
                  "", f"![accuracy curves](curves_{section['dataset']}.png)", "",
                  "Per pair: accuracy at 0 (%) / mean error (x100).", "",
                  "| pair | vertices | " + " | ".join(section["methods"]) + " |",
                  "|---|---|" + "---|" * len(section["methods"])]
        notes = []
        for record in section["pairs"]:
            cells = []
            for method in section["methods"]:
                entry = record["methods"][method]
                cells.append(f"{_percent(entry.get('accuracy_at_0'))} / {_error(entry.get('mean_error'))}"
                             if entry["status"] == "ok" else entry["status"])
                if entry["status"] != "ok":
                    notes.append(f"- {method} on {record['source']} -> {record['target']}: {entry['status']}, "
                                 f"{entry['reason']}")
                notes += [f"- {method} on {record['source']} -> {record['target']}: {note}"
                          for note in entry.get("notes", [])]
            lines.append(f"| {record['source']} -> {record['target']} | {record['n_source']} -> "
                         f"{record['n_target']} | " + " | ".join(cells) + " |")
        if notes:
            lines += ["", "Notes:", "", *notes]
    return "\n".join(lines) + "\n"


def _common_pairs(section: dict) -> tuple[list[str], list[dict]]:
    """The methods that ran somewhere, and the pairs on which all of them ran."""
    ran = [m for m in section["methods"] if any(r["methods"][m]["status"] == "ok" for r in section["pairs"])]
    return ran, [r for r in section["pairs"] if all(r["methods"][m]["status"] == "ok" for m in ran)]


def _count(number: int, noun: str) -> str:
    return f"{number} {noun}{'' if number == 1 else 's'}"


def _load(values: list[float] | None) -> str:
    return "unknown" if values is None else " / ".join(f"{value:.2f}" for value in values)


def plot_curves(path: Path, section: dict) -> None:
    """Mean accuracy curve of each method over the pairs it ran on."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(7, 4.5), dpi=120)
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    thresholds = [float(t) for t in CURVE_THRESHOLDS]
    for index, method in enumerate(section["methods"]):
        row = section["averages"][method]
        if row["curve"] is not None:
            # Styles vary as well as colours: curves at 100% lie on top of each other.
            axes.plot(thresholds, [100 * value for value in row["curve"]], marker=".",
                      linestyle=("-", "--", "-.", ":")[index % 4], linewidth=2.5 - 0.3 * index,
                      label=f"{method} ({_count(row['n_pairs'], 'pair')}, mean error x100 {_error(row['mean_error'])})")
    axes.set_xlabel("geodesic error / sqrt(area)")
    axes.set_ylabel("% correspondences within the error")
    axes.set_xlim(0, thresholds[-1])
    axes.set_ylim(0, 101)
    axes.grid(alpha=0.3)
    axes.set_title(f"{DATASETS[section['dataset']].folder}: {_count(len(section['pairs']), 'pair')}")
    axes.legend(loc="lower right", fontsize="small")
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    with atomic_open(path, "wb") as stream:
        stream.write(buffer.getvalue())
