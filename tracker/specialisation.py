"""One compiled specialisation of a Numba kernel, called without Numba's per-call type dispatch.

A Numba dispatcher types every argument of every call to find the machine code for those types. For the core's
blob state (a named tuple of 24 arrays) that costs about 7 us per call (``python benchmarks/detect_dispatch.py``),
which the detector pays on every slice of events and every control step. A caller whose argument types are fixed
when it is built (the state's arrays, events in the contract's dtypes, numbers it converts itself) looks the
specialisation up once with :func:`specialisation` and calls the returned function directly: the arguments are
then only unboxed, in the types the lookup saw.

The returned function does not check types: passing an argument of another type (another dtype, a
non-contiguous array where a contiguous one was seen) is undefined behaviour. Use it only where the types cannot
change, and call the dispatcher itself everywhere else.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence


def specialisation(dispatcher: Any, args: Sequence[Any]) -> Callable:
    """The compiled function that ``dispatcher`` (an ``@njit`` function) runs for arguments typed as ``args``.

    Loads it from Numba's cache or compiles it when needed (without running it). ``args`` are example values of
    the types every later call will pass, in order."""
    key = tuple(dispatcher.typeof_pyval(a) for a in args)
    found = dispatcher.overloads.get(key)
    if found is not None:
        return found.entry_point
    return dispatcher.compile(key)
