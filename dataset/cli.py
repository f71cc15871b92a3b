"""The ``esuav`` command line: one entry point, sub-commands registered by each part of the toolkit.

Each package that contributes commands has a ``cli`` module with ``register(subparsers)``; a command's
handler takes the parsed arguments and returns an exit code. Any :class:`EsuavError` becomes one line on
stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from dataset.errors import EsuavError, Terminated, terminate_like_interrupt

# (module, description) in the order shown by --help
COMMAND_MODULES = ("dataset.commands", "tracker.cli", "annotator.cli", "eval.cli", "eval.bench.cli")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="esuav", description="Event-camera anti-UAV toolkit (ES-UAV annotation, ASUMOT detection, evaluation)."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name == name:  # that part of the toolkit is not built yet
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return 2
    previous = terminate_like_interrupt()  # SIGTERM unwinds like Ctrl-C: no temporaries left
    try:
        return int(args.handler(args) or 0)
    except EsuavError as e:
        print(f"esuav {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        print(f"esuav {args.command}: {'terminated' if isinstance(e, Terminated) else 'interrupted'}",
              file=sys.stderr)
        return 143 if isinstance(e, Terminated) else 130
    finally:
        if previous is not None:
            import signal

            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
