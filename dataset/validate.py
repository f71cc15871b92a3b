"""Checks every reader applies to what it reads, before anything is cast to the contract's dtypes.

A value that does not fit (not finite, not a whole number where one is needed, out of range, times going
back) is an :class:`~dataset.errors.EsuavError` that names the field and the row (0-based, in the file's
own order), never a silent cast: ``np.uint16(-65535)`` is 1, ``np.int64(1e30)`` is ``INT64_MIN``,
``np.uint8(nan > 0)`` is 0.

Limits:

* times: ``|t| <= T_LIMIT_US`` (2^53 us, 285 years): every such value is exact in float64 and leaves room
  for ``t_offset`` and millisecond arithmetic without int64 overflow;
* coordinates: ``0 <= x, y <= 65535`` (``uint16``), and inside the sensor where the geometry is known;
* polarity: ``-1``, ``0`` or ``1`` (``> 0`` is ON); labels ``0`` / ``1``; targets ``0 .. 2^31 - 1``.
"""

from __future__ import annotations

import numpy as np

from dataset.errors import EsuavError

T_LIMIT_US = 1 << 53
INT32_MAX = (1 << 31) - 1


def _fmt(v) -> str:
    v = v.item() if isinstance(v, np.generic) else v
    if isinstance(v, float) and v.is_integer() and abs(v) < 1e16:
        return str(int(v))
    return repr(v)


def _fail(field: str, row: int, value, problem: str, path) -> None:
    raise EsuavError(f"{field} row {row}: {_fmt(value)} {problem}", path=path)


def int_column(a, *, field: str, lo: int, hi: int, row0: int = 0, path=None) -> np.ndarray:
    """``a`` as ``int64`` after checking every value is a finite whole number in ``[lo, hi]``.

    Raises:
        EsuavError: naming ``field`` and the first bad row (``row0`` + position).
    """
    a = np.asarray(a)
    kind = a.dtype.kind
    if kind == "b":
        a = a.astype(np.int64)
        kind = "i"
    if kind == "f":
        with np.errstate(invalid="ignore"):
            bad = ~np.isfinite(a)
            if bad.any():
                i = int(np.argmax(bad))
                _fail(field, row0 + i, a[i], "is not a finite number", path)
            bad = a != np.floor(a)
            if bad.any():
                i = int(np.argmax(bad))
                _fail(field, row0 + i, a[i], "is not a whole number", path)
            bad = (a < lo) | (a > hi)
            if bad.any():
                i = int(np.argmax(bad))
                _fail(field, row0 + i, a[i], f"is outside [{lo}, {hi}]", path)
        return a.astype(np.int64)
    if kind not in "iu":
        raise EsuavError(f"{field} has dtype {a.dtype}; expected numbers", path=path)
    if a.size and (int(a.min()) < lo or int(a.max()) > hi):  # numpy 2 compares with Python ints exactly
        i = int(np.argmax((a < lo) | (a > hi)))
        _fail(field, row0 + i, a[i], f"is outside [{lo}, {hi}]", path)
    return a.astype(np.int64, copy=False)


def time_column(a, *, field: str = "t", scale: float = 1.0, row0: int = 0, path=None) -> np.ndarray:
    """Times in us (``a * scale``, rounded to the nearest microsecond) as ``int64``, checked finite and within
    ``+-T_LIMIT_US``."""
    a = np.asarray(a)
    if a.dtype.kind == "f" or scale != 1.0:
        v = a.astype(np.float64) * scale
        with np.errstate(invalid="ignore"):
            bad = ~np.isfinite(v)
            if bad.any():
                i = int(np.argmax(bad))
                _fail(field, row0 + i, a[i], "is not a finite time", path)
            bad = np.abs(v) > T_LIMIT_US
            if bad.any():
                i = int(np.argmax(bad))
                _fail(field, row0 + i, a[i], "is outside +-2^53 us (285 years)", path)
        return np.rint(v).astype(np.int64)
    return int_column(a, field=field, lo=-T_LIMIT_US, hi=T_LIMIT_US, row0=row0, path=path)


def non_decreasing(t: np.ndarray, *, prev: int | None, field: str = "t", row0: int = 0, path=None) -> None:
    """Raises when ``t`` (int64) goes back, within the chunk or from ``prev`` (the previous chunk's last t)."""
    if t.size == 0:
        return
    if prev is not None and int(t[0]) < prev:
        _fail(field, row0, int(t[0]), f"is below the previous row's {prev} us (times must not decrease)", path)
    if t.size > 1:
        back = t[1:] < t[:-1]
        if back.any():
            i = int(np.argmax(back)) + 1
            _fail(field, row0 + i, int(t[i]), f"is below the previous row's {int(t[i - 1])} us "
                                              "(times must not decrease)", path)


def polarity_column(a, *, field: str = "p", row0: int = 0, path=None) -> np.ndarray:
    """Polarity ``-1 / 0 / 1`` (``> 0`` is ON) as ``uint8`` 0 / 1."""
    v = int_column(a, field=field, lo=-1, hi=1, row0=row0, path=path)
    return (v > 0).astype(np.uint8)


def label_column(a, *, field: str = "label", row0: int = 0, path=None) -> np.ndarray:
    """A per-event 0 / 1 label as ``uint8``."""
    return int_column(a, field=field, lo=0, hi=1, row0=row0, path=path).astype(np.uint8)


def target_column(a, *, field: str = "target", row0: int = 0, path=None) -> np.ndarray:
    """A per-event identity ``0 .. 2^31 - 1`` as ``int32``."""
    return int_column(a, field=field, lo=0, hi=INT32_MAX, row0=row0, path=path).astype(np.int32)


def finite_column(a, *, field: str, row0: int = 0, path=None) -> np.ndarray:
    """A float column (scores) checked finite, as ``float32``."""
    a = np.asarray(a)
    if a.dtype.kind not in "fiub":
        raise EsuavError(f"{field} has dtype {a.dtype}; expected numbers", path=path)
    if a.dtype.kind == "f":
        bad = ~np.isfinite(a)
        if bad.any():
            i = int(np.argmax(bad))
            _fail(field, row0 + i, a[i], "is not a finite number", path)
    v = a.astype(np.float32)
    if a.dtype.kind == "f" and not np.isfinite(v).all():
        i = int(np.argmax(~np.isfinite(v)))
        _fail(field, row0 + i, a[i], "does not fit a float32", path)
    return v
