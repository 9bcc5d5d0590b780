"""What gem-match and gem-bench share: one-line errors with exit codes. The parameter flags and
output-path checks, which gem-viewer uses too, are in gem_viewer/arguments.py."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from typing import Callable

from ..engine.errors import describe_error
from ..engine.memory import use_small_pages


def run_command(build_parser: Callable[[], argparse.ArgumentParser],
                run: Callable[[argparse.Namespace], int], argv: list[str] | None) -> int:
    """Parse and run; exit status 0, 2 with one line `error: ...` on bad input or usage,
    1 with one line for an internal failure, 130 when interrupted (Ctrl-C), 143 when
    terminated (SIGTERM: a closed terminal, a batch system). Never a traceback; an
    interruption unwinds like an error, so temporary files go and earlier outputs stay."""
    use_small_pages()  # the command's own process: see memory.use_small_pages
    previous = _raise_on_sigterm()
    try:
        return run(build_parser().parse_args(argv))
    except KeyboardInterrupt:
        _forget_the_interruption()
        print("error: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print("error: terminated (SIGTERM)", file=sys.stderr)
        return 128 + signal.SIGTERM
    except Exception as error:  # bad input or a bug: one line, not a traceback
        message, status = describe_error(error)
        print(f"error: {message}", file=sys.stderr)
        return status
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _forget_the_interruption() -> None:
    """CPython marks a KeyboardInterrupt that ends a string `exec` (a namedtuple or a dataclass made
    while a module imports: a Ctrl-C as gem-batch imports distributed) as unhandled, even once caught;
    under `python -m` the process then ends by SIGINT (status -2), not with the status returned. Each
    string `exec` clears the mark as it starts: this one, which runs nothing, does."""
    exec("", {})


class Terminated(BaseException):
    """SIGTERM arrived: raised where the program is, like KeyboardInterrupt for Ctrl-C."""


def _raise_on_sigterm():
    """Install the SIGTERM handler (only the main thread can); the previous one, or None."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        raise Terminated()

    return signal.signal(signal.SIGTERM, handler)
