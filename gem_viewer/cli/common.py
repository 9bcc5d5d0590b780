"""What gem-match and gem-bench share: one-line errors with exit codes. The parameter flags and
output-path checks, which gem-viewer uses too, are in gem_viewer/arguments.py."""

from __future__ import annotations

import argparse
import sys
from typing import Callable

from ..engine.errors import describe_error


def run_command(build_parser: Callable[[], argparse.ArgumentParser],
                run: Callable[[argparse.Namespace], int], argv: list[str] | None) -> int:
    """Parse and run; exit status 0, 2 with one line `error: ...` on bad input or usage,
    1 with one line for an internal failure, 130 when interrupted. Never a traceback."""
    try:
        return run(build_parser().parse_args(argv))
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except Exception as error:  # bad input or a bug: one line, not a traceback
        message, status = describe_error(error)
        print(f"error: {message}", file=sys.stderr)
        return status
