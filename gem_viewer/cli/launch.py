"""The installed commands' entry points. Light on purpose: importing a command's modules
(numpy, scipy, dask, Qt) takes a second or more, and a Ctrl-C then ends like one during the
run, with one line and exit 130, not an import traceback."""

from __future__ import annotations

import importlib
import signal
import sys


def _launch(module: str) -> int:
    try:
        main = importlib.import_module(module).main
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 128 + signal.SIGINT  # as run_command's interruption
    return main()


def gem_match() -> int:
    return _launch("gem_viewer.cli.match")


def gem_bench() -> int:
    return _launch("gem_viewer.cli.bench")


def gem_batch() -> int:
    return _launch("gem_viewer.cli.batch")


def gem_viewer() -> int:
    return _launch("gem_viewer.app.main")
