"""The one error type every command turns into a one-line message and a non-zero exit, and the exit statuses."""

from __future__ import annotations

import os
import sys

# The exit statuses of every ``esuav`` command.
EXIT_OK = 0
EXIT_PROBLEMS = 1  # the command ran and found problems: failed bench jobs, a dataset check's findings
EXIT_BAD_INPUT = 2  # an EsuavError (bad file, option or project) or a usage error (argparse exits 2 too)
EXIT_INTERRUPTED = 130  # Ctrl-C: 128 + SIGINT, the shell's convention
EXIT_TERMINATED = 143  # SIGTERM: 128 + 15, unwound like Ctrl-C (no temporaries left)


class EsuavError(Exception):
    """A problem with the user's input (file, parameter, project) that is reported in one line.

    The message names the file when there is one: ``str(EsuavError(...))`` is what the command line prints.
    """

    def __init__(self, message: str, *, path: str | os.PathLike | None = None) -> None:
        self.path = None if path is None else os.fspath(path)
        text = " ".join(str(message).split())  # one line, always
        super().__init__(f"{self.path}: {text}" if self.path else text)


class Terminated(KeyboardInterrupt):
    """Raised in the main thread on SIGTERM, so a terminated command unwinds like Ctrl-C (temporaries removed)."""


_terminated = False  # set by the SIGTERM handler; stays set for the rest of the process


def terminate_like_interrupt():
    """Makes SIGTERM raise :class:`Terminated` in the main thread; returns the previous handler (None when
    not in the main thread, where Python cannot install one).

    Python runs a signal handler between two bytecodes of whatever the main thread is doing; when that is a
    weak-reference callback or a ``__del__`` the handler's exception is printed and dropped. The handler
    therefore also sets a flag that :func:`raise_if_terminated` turns into the exception again at the
    next safe point (each chunk of a stream, each commit of an output, the end of a command).
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        global _terminated
        _terminated = True
        raise Terminated()

    return signal.signal(signal.SIGTERM, handler)


def raise_if_terminated() -> None:
    """Raises :class:`Terminated` when SIGTERM arrived earlier in this process (even if that raise was lost)."""
    if _terminated:
        raise Terminated()


def run_main(main) -> int:
    """The exit status of a script's ``main()`` (0 for None); an :class:`EsuavError` inside it is printed as one
    line, ``SCRIPT: error: MESSAGE`` on stderr, and gives ``EXIT_BAD_INPUT``, Ctrl-C gives ``EXIT_INTERRUPTED``.
    The entry point of the scripts in ``benchmarks/`` (``raise SystemExit(run_main(main))``)."""
    name = os.path.basename(sys.argv[0] or "script")
    try:
        return int(main() or 0)
    except EsuavError as e:
        print(f"{name}: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
