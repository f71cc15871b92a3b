"""Checkpoints: the complete tracker state copied out at an event boundary, and restored from it.

A :class:`Checkpoint` holds a copy of every state array (:class:`tracker.state.BlobState`: states,
covariances, ring buffers, grid, lifecycle times, the trajectory clock; with the UAV layer also its
:class:`tracker.uav.state.UavState`) plus the direction, the packed parameters and the number of trajectory
samples taken so far. The kernels are deterministic and draw no random
numbers, so restoring a checkpoint and feeding the same remaining events reproduces an uninterrupted run bit for
bit (tests/test_tracker_checkpoint.py). Checkpoints can be saved to and loaded from ``.npz`` files.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from dataset.atomic import atomic_open
from dataset.errors import EsuavError
from tracker.state import BlobState, copy_state


@dataclass(frozen=True)
class Checkpoint:
    """A frozen copy of a tracker's state.

    Attributes:
        state: copied :class:`BlobState`.
        direction: +1 or -1. prm: packed parameters. width, height: sensor, px.
        n_samples: trajectory rows taken when the checkpoint was made.
        t_us: time of the last event processed before the checkpoint (None: none yet), us.
        uav: copied :class:`tracker.uav.state.UavState` of a tracker with the UAV layer (None: a plain tracker).
    """

    state: BlobState
    direction: int
    prm: np.ndarray
    width: int
    height: int
    n_samples: int
    t_us: int | None
    uav: object = None

    @property
    def nbytes(self) -> int:
        return int(sum(a.nbytes for a in self.state)) + (int(sum(a.nbytes for a in self.uav)) if self.uav else 0)


def make_checkpoint(state: BlobState, *, direction: int, prm: np.ndarray, width: int, height: int,
                    n_samples: int, t_us: int | None, uav=None) -> Checkpoint:
    return Checkpoint(copy_state(state), int(direction), prm.copy(), int(width), int(height), int(n_samples),
                      None if t_us is None else int(t_us), None if uav is None else type(uav)(*(a.copy() for a in uav)))


def save_checkpoint(path: str | os.PathLike, cp: Checkpoint) -> None:
    """Writes ``cp`` to an ``.npz`` file atomically (nothing, not even a temporary, is left when it fails).

    The archive is written through an open file, so numpy appends no ``.npz`` to any name: ``path`` is used as
    given.
    """
    path = os.fspath(path)
    arrays = {f"state_{k}": v for k, v in zip(BlobState._fields, cp.state)}
    if cp.uav is not None:
        arrays.update({f"uav_{k}": v for k, v in zip(cp.uav._fields, cp.uav)})
    with atomic_open(path, "wb") as f:
        np.savez(f, **arrays, direction=cp.direction, prm=cp.prm, width=cp.width, height=cp.height,
                 n_samples=cp.n_samples, t_us=np.int64(cp.t_us if cp.t_us is not None else np.iinfo(np.int64).min))


def load_checkpoint(path: str | os.PathLike) -> Checkpoint:
    """Reads a checkpoint written by :func:`save_checkpoint`."""
    path = os.fspath(path)
    try:
        with np.load(path) as z:
            state = BlobState(*(np.array(z[f"state_{k}"]) for k in BlobState._fields))
            t = int(z["t_us"])
            uav = None
            if "uav_target" in z.files:
                from tracker.uav.state import UavState

                uav = UavState(*(np.array(z[f"uav_{k}"]) for k in UavState._fields))
            return Checkpoint(state, int(z["direction"]), np.array(z["prm"]), int(z["width"]), int(z["height"]),
                              int(z["n_samples"]), None if t == np.iinfo(np.int64).min else t, uav)
    except (OSError, KeyError, ValueError) as e:
        raise EsuavError(f"not a tracker checkpoint ({e.__class__.__name__})", path=path) from None
