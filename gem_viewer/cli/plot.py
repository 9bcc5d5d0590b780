"""`gem-match --plot FILE`: the accuracy curve of the map when ground truth is given, else the
histogram of its distortion (the honest LMD per source vertex); `gem-batch --plot FILE`: the
curves of a batch's pairs and their mean. Written atomically."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from ..arguments import UsageError
from ..engine.atomic import atomic_open
from ..engine.evaluate import CURVE_THRESHOLDS, describe_mean_error

PLOT_EXTENSIONS = (".png", ".pdf", ".svg")
DISTORTION_BINS = np.linspace(0.0, 1.0, 41)  # LMDs beyond 1 (a torn map) are counted in the last bin


def require_matplotlib() -> None:
    """Before the run: --plot needs matplotlib, which the core install does not bring."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise UsageError("--plot needs matplotlib: pip install 'gem-viewer[plot]'") from None


def _figure():
    from matplotlib.figure import Figure

    figure = Figure(figsize=(5.0, 3.6), dpi=150, layout="constrained")
    return figure, figure.add_subplot()


def _save(figure, path: Path) -> None:
    buffer = io.BytesIO()
    figure.savefig(buffer, format=path.suffix[1:].lower())
    with atomic_open(path, "wb") as stream:
        stream.write(buffer.getvalue())


def accuracy_curve_plot(path: Path, evaluation: dict, label: str) -> None:
    """% of the ground-truth points within each geodesic error (0 .. 0.25 of sqrt(target area)), and
    the mean error."""
    figure, axes = _figure()
    thresholds, curve = np.asarray(evaluation["curve_thresholds"]), 100 * np.asarray(evaluation["curve"])
    axes.plot(thresholds, curve, color="#1f5fbf", linewidth=1.8, label=label)
    _accuracy_axes(axes, f"accuracy at error 0: {curve[0]:.1f}% ({evaluation['n_evaluated']:,} points)\n"
                         f"{describe_mean_error(evaluation['mean_error'])}")
    _save(figure, path)


def batch_curve_plot(path: Path, rows: list[dict], label: str) -> None:
    """Each pair's accuracy curve (thin) and their mean (each pair counts once), with the mean of the
    pairs' accuracies at 0 and mean errors. `rows`: summary rows with a `curve` (CURVE_THRESHOLDS)."""
    figure, axes = _figure()
    curves = 100 * np.array([row["curve"] for row in rows], dtype=float)
    for curve in curves:
        axes.plot(CURVE_THRESHOLDS, curve, color="#9db4d8", linewidth=0.6, alpha=0.7)
    mean = curves.mean(axis=0)
    axes.plot(CURVE_THRESHOLDS, mean, color="#1f5fbf", linewidth=2.0, label=f"{label}: mean of {len(rows)} pairs")
    errors = [row.get("mean_error") for row in rows]  # a float, or text from an earlier run's summary.csv
    mean_error = None if any(error in (None, "") for error in errors) else float(np.mean(np.array(errors, float)))
    _accuracy_axes(axes, f"accuracy at error 0: {mean[0]:.1f}% (mean over {len(rows)} pairs)\n"
                         f"{describe_mean_error(mean_error)}")
    _save(figure, path)


def _accuracy_axes(axes, title: str) -> None:
    axes.set(xlim=(0, CURVE_THRESHOLDS[-1]), ylim=(0, 100.5), xlabel="geodesic error (fraction of √(target area))",
             ylabel="% of ground-truth points within")
    axes.set_title(title, fontsize=10)
    axes.grid(alpha=0.3)
    axes.legend(loc="lower right")


def distortion_histogram(path: Path, distortion: np.ndarray, label: str) -> None:
    """How many source vertices have each LMD (0 for an isometry), with its median."""
    known = distortion[np.isfinite(distortion)]
    figure, axes = _figure()
    axes.hist(np.clip(known, 0.0, DISTORTION_BINS[-1]), bins=DISTORTION_BINS, color="#7a3b8f", label=label)
    median = float(np.median(known)) if len(known) else float("nan")
    axes.axvline(median, color="black", linestyle="--", linewidth=1, label=f"median {median:.3f}")
    axes.set(xlim=(0, DISTORTION_BINS[-1]), xlabel="distortion (LMD) of each source vertex; ≥ 1 in the last bin",
             ylabel="source vertices")
    axes.set_title(f"no ground truth: distortion of {len(known):,} mapped vertices", fontsize=10)
    axes.legend(loc="upper right")
    _save(figure, path)
