"""A benchmark's results file keeps every run under one title, newest first."""

from __future__ import annotations

from pathlib import Path


def write_newest_first(path: Path, title: str, text: str) -> None:
    """Put `text` at the top of `path`, under `title`, above what earlier runs wrote there."""
    path.parent.mkdir(parents=True, exist_ok=True)
    earlier = path.read_text().removeprefix(title) if path.exists() else ""
    path.write_text(title + text + earlier)
