"""Per-slot detector state: what the detector keeps about each blob beside the core's
:class:`tracker.state.BlobState`, as one NamedTuple of preallocated arrays indexed by the same slots.

Every array has the core's capacity ``C`` as its first axis; a slot's entries are meaningful while the core's
``status`` of that slot is CANDIDATE or VALID and are reset when a candidate takes the slot
(:func:`tracker.detector.initiation.reset_slot`). ``R`` = ``ring_len`` (events kept per blob for the verifier
patch), ``B`` = ``verify_buffer``.

Fields:
    ring_x, ring_y  float32[C, R]  px, the blob's latest events (patch ring, storage order)
    ring_t          int64[C, R]    us
    ring_s          float32[C, R]  signed polarity, +-1
    ring_head       int32[C]       next ring slot; ``ring_n`` int32[C] entries used
    conf            float64[C, 2B] verifier confidences y, a ring of 2B (the promotion buffer)
    n_conf          int64[C]       verifications so far
    y_hat           float64[C]     latest verifier confidence (1 with ``use_mt=False`` once promoted)
    c_score         float64[C]     C_k of the MCE evaluation that spawned the blob (1 with ``use_mce=False``)
    spawn_speed     float64[C]     px/s, plane-fit speed at the spawn (the s_i of the velocity initialisation)
    verified_at     int64[C]       the core's ``n_events`` at the last verification
    verified_t      int64[C]       us, time of the last verification
    dir_set         bool[C]        the velocity direction was set from the verifier's phi_hat
    uav_of          int64[C]       the UAV identity of the blob (0: none)
    spawn_cell      int64[C]       flat index of the MCE cell that spawned the candidate, until the clutter map
                                   has settled it (promoted or failed, :mod:`tracker.detector.clutter`); -1: none
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class DetectorState(NamedTuple):
    ring_x: np.ndarray
    ring_y: np.ndarray
    ring_t: np.ndarray
    ring_s: np.ndarray
    ring_head: np.ndarray
    ring_n: np.ndarray
    conf: np.ndarray
    n_conf: np.ndarray
    y_hat: np.ndarray
    c_score: np.ndarray
    spawn_speed: np.ndarray
    verified_at: np.ndarray
    verified_t: np.ndarray
    dir_set: np.ndarray
    uav_of: np.ndarray
    spawn_cell: np.ndarray


def new_detector_state(capacity: int, *, ring_len: int, verify_buffer: int) -> DetectorState:
    """Zeroed per-slot state for ``capacity`` slots, a patch ring of ``ring_len`` events and a promotion buffer
    of ``verify_buffer`` (at least 1) confidences."""
    c, r = int(capacity), int(ring_len)
    b = max(1, int(verify_buffer))
    return DetectorState(
        ring_x=np.zeros((c, r), np.float32),
        ring_y=np.zeros((c, r), np.float32),
        ring_t=np.zeros((c, r), np.int64),
        ring_s=np.zeros((c, r), np.float32),
        ring_head=np.zeros(c, np.int32),
        ring_n=np.zeros(c, np.int32),
        conf=np.zeros((c, 2 * b)),
        n_conf=np.zeros(c, np.int64),
        y_hat=np.zeros(c),
        c_score=np.zeros(c),
        spawn_speed=np.zeros(c),
        verified_at=np.zeros(c, np.int64),
        verified_t=np.zeros(c, np.int64),
        dir_set=np.zeros(c, bool),
        uav_of=np.zeros(c, np.int64),
        spawn_cell=np.full(c, -1, np.int64),
    )
