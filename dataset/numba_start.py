"""Numba's start-up in the ``esuav info`` and ``esuav convert`` processes: without SciPy's linear algebra, and
kernels loaded from the on-disk cache without initialising the compiler's registries (``esuav detect`` uses the
second alone: its verifier multiplies with BLAS).

The first call of any ``@njit`` function, even one loaded from the on-disk cache, initialises Numba's CPU
target: it imports Numba's NumPy implementations, and one of them (``numba.np.arraymath``) probes for BLAS by
importing ``scipy.linalg.cython_blas``, which initialises all of ``scipy.linalg`` (its Python modules and
OpenBLAS), about a fifth of such a command's start-up CPU time (``python benchmarks/startup.py --stages``). The
kernels of these commands use no linear algebra. :func:`no_scipy_blas` makes that probe fail while a command
runs (``sys.modules`` entry ``None``, the documented way to make an import raise ``ImportError``) and removes
the entry afterwards, so a later import of ``scipy.linalg`` works as usual. What Numba makes of the failed
probe: ``np.correlate`` / ``np.convolve`` compiled afterwards in the same process use a plain loop instead
of BLAS (``numba.np.arraymath._get_inner_prod``); other linear algebra (``np.dot``, ``np.linalg``) checks for
BLAS again when it is compiled, after the block is lifted.

Loading a kernel from Numba's cache (``numba.core.caching.Cache.load_overload``) first refreshes the CPU target
context: that imports and installs every typing and lowering registry (NumPy, random, typed containers,
jitclass...), which a compiler needs and a cached object file does not; only the runtime (NRT, for arrays a
kernel allocates) must be up. :func:`lean_cache_loads` makes a cache load initialise the runtime and then
rebuild the cached kernel, for the block; a kernel that is not in the cache compiles as usual (the compiler
refreshes the context itself). About a tenth of those commands' start-up CPU time
(``python benchmarks/startup.py``). Where Numba's cache class lacks the methods this relies on, it changes
nothing.
"""

from __future__ import annotations

import contextlib
import sys
from typing import Iterator

BLAS_PROBE = "scipy.linalg.cython_blas"


@contextlib.contextmanager
def numba_start() -> Iterator[None]:
    """:func:`no_scipy_blas` and :func:`lean_cache_loads` together: what ``info`` and ``convert`` run under."""
    with no_scipy_blas(), lean_cache_loads():
        yield


@contextlib.contextmanager
def lean_cache_loads() -> Iterator[None]:
    """Kernels loaded from Numba's cache within the block skip the target context's registry refresh."""
    from numba.core import caching
    from numba.core.runtime import rtsys

    cls = caching.Cache
    plain = cls.__dict__.get("load_overload")
    if plain is None or not all(hasattr(cls, a) for a in ("_load_overload", "_guard_against_spurious_io_errors")):
        yield
        return

    def load_overload(self, sig, target_context):
        rtsys.initialize(target_context)  # what a cached kernel needs of the refresh: the runtime
        with self._guard_against_spurious_io_errors():
            return self._load_overload(sig, target_context)

    cls.load_overload = load_overload
    try:
        yield
    finally:
        cls.load_overload = plain


@contextlib.contextmanager
def no_scipy_blas() -> Iterator[None]:
    """Blocks the import of ``scipy.linalg.cython_blas`` for the block, when Numba's CPU target and
    ``scipy.linalg`` are not loaded yet (otherwise a no-op)."""
    if "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules or BLAS_PROBE in sys.modules:
        yield
        return
    sys.modules[BLAS_PROBE] = None  # type: ignore[assignment]
    try:
        yield
    finally:
        if BLAS_PROBE in sys.modules and sys.modules[BLAS_PROBE] is None:
            del sys.modules[BLAS_PROBE]
