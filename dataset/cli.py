"""The ``esuav`` command line: one entry point and the one registry of its commands.

Every part of the toolkit that contributes commands has one parser module, listed in :data:`PARSER_MODULES`
in the order ``esuav --help`` shows its commands. A parser module has ``register(subparsers)``, which declares
the commands' arguments and names each command's handler as a ``"module:function"`` string
(``set_defaults(handler=...)``). Parser modules import only the standard library and light constants (never
NumPy, Numba, h5py, PyTorch or viser), and a handler's module is imported only when its command runs, so
``esuav --help`` and ``esuav info`` start without loading the rest of the toolkit (benchmarks/startup.py
measures it). A module missing from the list is an import error, never a silently absent command.

A handler takes the parsed arguments and returns an exit status (:mod:`dataset.errors`); any
:class:`EsuavError` becomes one line on stderr and :data:`EXIT_BAD_INPUT`, Ctrl-C :data:`EXIT_INTERRUPTED`.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import Callable

from dataset.errors import (EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_OK, EXIT_TERMINATED, EsuavError, Terminated,
                            raise_if_terminated, terminate_like_interrupt)

PARSER_MODULES = (
    "dataset.cli_parser",  # info, convert, dataset build | check, synth
    "tracker.cli_parser",  # label
    "tracker.detector.cli_parser",  # detect, train-verifier
    "annotator.cli_parser",  # annotate, review
    "eval.cli_parser",  # eval
    "eval.bench.cli_parser",  # bench
)

Handler = Callable[[argparse.Namespace], int]


def _build() -> tuple[argparse.ArgumentParser, dict[str, argparse.ArgumentParser]]:
    parser = argparse.ArgumentParser(
        prog="esuav", description="Event-camera anti-UAV toolkit (ES-UAV annotation, ASUMOT detection, evaluation)."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in PARSER_MODULES:
        importlib.import_module(name).register(sub)
    return parser, dict(sub.choices)


def build_parser() -> argparse.ArgumentParser:
    """The ``esuav`` parser with every command of :data:`PARSER_MODULES` (imports no handler)."""
    return _build()[0]


def command_parsers() -> dict[str, argparse.ArgumentParser]:
    """Each command's own parser by name, in the order of ``esuav --help``; ``get_default("handler")`` of one
    is its handler's name."""
    return _build()[1]


def resolve_handler(ref: str | Handler) -> Handler:
    """The function a command's ``handler`` default names: ``"package.module:function"`` is imported now; a
    callable (a parser's own help printer) is returned as it is."""
    if callable(ref):
        return ref
    module, sep, func = ref.partition(":")
    if not sep or not module or not func:
        raise ValueError(f"a handler is named 'module:function', got {ref!r}")
    return getattr(importlib.import_module(module), func)


def one_blas_thread() -> None:
    """For a command that does no linear algebra (its parser sets ``no_linear_algebra``): OpenBLAS, loaded with
    NumPy, starts one thread instead of a pool of one per core, whose start-up costs 50-90 ms of CPU
    (``python benchmarks/startup.py``). Only before NumPy is imported, and only when the user has not chosen
    (``OPENBLAS_NUM_THREADS`` already set)."""
    if "numpy" not in sys.modules:
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    ref = getattr(args, "handler", None)
    if not ref:
        parser.print_help()
        return EXIT_BAD_INPUT
    if getattr(args, "no_linear_algebra", False):
        one_blas_thread()
    previous = terminate_like_interrupt()  # SIGTERM unwinds like Ctrl-C: no temporaries left
    try:
        status = int(resolve_handler(ref)(args) or EXIT_OK)
        raise_if_terminated()  # a SIGTERM whose raise was lost still ends as "terminated"
        return status
    except EsuavError as e:
        print(f"esuav {args.command}: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as e:
        print(f"esuav {args.command}: {'terminated' if isinstance(e, Terminated) else 'interrupted'}",
              file=sys.stderr)
        return EXIT_TERMINATED if isinstance(e, Terminated) else EXIT_INTERRUPTED
    finally:
        if previous is not None:
            import signal

            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
