"""Checks of command-line option values, called at the top of each command's handler.

argparse's ``type=float`` accepts ``nan``, ``inf`` and ``-0``; these functions turn every value that makes no
sense for its option into one :class:`~dataset.errors.EsuavError` line naming the option, so a command never
runs with (and never reports results of) an impossible setting.
"""

from __future__ import annotations

import math

from dataset.errors import EsuavError


def number(value, option: str, *, positive: bool = False, non_negative: bool = False,
           lo: float | None = None, hi: float | None = None, integer: bool = False, allow_none: bool = True):
    """Returns ``value`` after checking it is a finite number (and positive / within ``[lo, hi]`` / whole).

    Raises:
        EsuavError: ``--option must be ... (got value)``.
    """
    if value is None:
        if allow_none:
            return None
        raise EsuavError(f"{option} is required")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise EsuavError(f"{option} must be a number (got {value!r})") from None
    if not math.isfinite(v):
        raise EsuavError(f"{option} must be a finite number (got {value})")
    if integer and not v.is_integer():
        raise EsuavError(f"{option} must be a whole number (got {value})")
    if positive and not v > 0:
        raise EsuavError(f"{option} must be positive (got {value})")
    if non_negative and v < 0:
        raise EsuavError(f"{option} must not be negative (got {value})")
    if lo is not None and v < lo:
        raise EsuavError(f"{option} must be at least {lo:g} (got {value})")
    if hi is not None and v > hi:
        raise EsuavError(f"{option} must be at most {hi:g} (got {value})")
    return value


def count(value, option: str, *, minimum: int = 1, maximum: int | None = None):
    """A whole-number option (``--chunk``, ``--workers``) at least ``minimum`` (and at most ``maximum``)."""
    if value is None:
        return None
    if int(value) != value or value < minimum or (maximum is not None and value > maximum):
        bound = f"at least {minimum}" + (f" and at most {maximum}" if maximum is not None else "")
        raise EsuavError(f"{option} must be a whole number {bound} (got {value})")
    return int(value)


def max_gap_us(args) -> int | None:
    """The gap limit of ``--max-gap-s`` / ``--allow-gaps`` (see :func:`add_gap_options`), us; None: no limit."""
    number(args.max_gap_s, "--max-gap-s", positive=True, allow_none=False)
    if getattr(args, "allow_gaps", False):
        return None
    return int(round(float(args.max_gap_s) * 1e6))


def add_gap_options(p, default_s: float) -> None:
    """``--max-gap-s`` and ``--allow-gaps`` (``esuav convert`` and ``esuav info``)."""
    p.add_argument("--max-gap-s", type=float, default=default_s,
                   help=f"refuse a recording whose time jumps by more than this between two events, s "
                        f"(default {default_s:g}; a corrupt clock makes such jumps)")
    p.add_argument("--allow-gaps", action="store_true", help="accept longer time gaps (still reported)")
