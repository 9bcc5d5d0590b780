"""Memory guard: refuse a step that would not fit, instead of being killed half-way."""

from __future__ import annotations

import os

from .errors import MemoryLimitError


def available_bytes() -> int | None:
    """MemAvailable from /proc/meminfo (Linux), else None (no guard)."""
    try:
        with open("/proc/meminfo") as stream:
            for line in stream:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def require(n_bytes: float, what: str) -> None:
    """Raise MemoryLimitError when `what` needs more than the memory available now.

    GEM_VIEWER_MEMORY_LIMIT (bytes) overrides the measured amount, for tests and for
    users who want to keep headroom.
    """
    limit = os.environ.get("GEM_VIEWER_MEMORY_LIMIT")
    available = int(limit) if limit else available_bytes()
    if available is not None and n_bytes > available:
        raise MemoryLimitError(f"{what} needs about {_readable(n_bytes)}, only {_readable(available)} is available")


def _readable(n_bytes: float) -> str:
    return f"{n_bytes / 2**30:.1f} GB" if n_bytes >= 2**30 else f"{n_bytes / 2**20:.0f} MB"
