"""Numba's start-up in the ``esuav info`` and ``esuav convert`` processes, without SciPy's linear algebra.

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
"""

from __future__ import annotations

import contextlib
import sys
from typing import Iterator

BLAS_PROBE = "scipy.linalg.cython_blas"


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
