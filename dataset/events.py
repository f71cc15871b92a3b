"""Events in memory: a struct of contiguous arrays, never a Python object per event."""

from __future__ import annotations

from typing import Iterable, NamedTuple

import numpy as np

X_DTYPE = np.uint16
Y_DTYPE = np.uint16
T_DTYPE = np.int64
P_DTYPE = np.uint8


class Events(NamedTuple):
    """A chunk of events.

    Attributes:
        x: column, px, ``uint16[N]``.
        y: row, px, ``uint16[N]``.
        t: timestamp, us, ``int64[N]``.
        p: polarity, ``uint8[N]``, 1 = ON (positive), 0 = OFF.
    """

    x: np.ndarray
    y: np.ndarray
    t: np.ndarray
    p: np.ndarray

    def __len__(self) -> int:  # type: ignore[override]
        return int(self.t.shape[0])

    @property
    def size(self) -> int:
        return int(self.t.shape[0])

    @classmethod
    def empty(cls) -> "Events":
        return cls(
            np.empty(0, X_DTYPE), np.empty(0, Y_DTYPE), np.empty(0, T_DTYPE), np.empty(0, P_DTYPE)
        )

    @classmethod
    def from_arrays(cls, x, y, t, p) -> "Events":
        """Builds a chunk with the contract's dtypes, contiguous (copies only when needed)."""
        return cls(
            np.ascontiguousarray(x, dtype=X_DTYPE),
            np.ascontiguousarray(y, dtype=Y_DTYPE),
            np.ascontiguousarray(t, dtype=T_DTYPE),
            np.ascontiguousarray(p, dtype=P_DTYPE),
        )

    @classmethod
    def coerce(cls, chunk) -> "Events":
        """Any 4-sequence ``(x, y, t, p)`` as a contract chunk (copies only when needed).

        Unpacks by assignment: ``from_arrays(*chunk)`` would first build a tuple sized by ``len(chunk)``,
        which for :class:`Events` is the event count."""
        x, y, t, p = chunk
        return cls.from_arrays(x, y, t, p)

    def slice(self, start: int, stop: int) -> "Events":
        return Events(self.x[start:stop], self.y[start:stop], self.t[start:stop], self.p[start:stop])

    def take(self, index: np.ndarray) -> "Events":
        return Events(self.x[index], self.y[index], self.t[index], self.p[index])

    @staticmethod
    def concat(chunks: Iterable["Events"]) -> "Events":
        chunks = list(chunks)
        if not chunks:
            return Events.empty()
        return Events(*(np.concatenate([c[i] for c in chunks]) for i in range(4)))


def structured(events: Events) -> np.ndarray:
    """The same events as one structured array ``(x, y, t, p)`` (for interop only, not for hot paths)."""
    out = np.empty(events.size, dtype=[("x", X_DTYPE), ("y", Y_DTYPE), ("t", T_DTYPE), ("p", P_DTYPE)])
    out["x"], out["y"], out["t"], out["p"] = events
    return out
