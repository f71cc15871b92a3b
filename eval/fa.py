"""False-alarm rate Fa: 8-connected components of false-positive events, per pixel per time bin.

A false-positive (FP) event is a ground-truth background event (``label == 0``) that the prediction marks
positive. In each time bin the FP events are projected onto the sensor grid and the 8-connected components of
the touched pixels are counted. Three variants, chosen by name:

``evuav`` (default)
    The EV-UAV definition as its paper describes it, counted once per bin::

        Fa = sum_b C_b / (N_bins * W * H)

    with ``C_b`` the number of 8-connected components of the pixels hit by at least one FP event in bin ``b``,
    ``N_bins`` the number of bins of the sequences (see ``eval.detection`` for the bin convention) and ``W x H``
    the recording's own resolution. This is what the kamiertop/EV-UAV fork computes (it moved the
    component count out of the per-event loop), except that the fork still wraps its uint8 mask (a pixel with
    exactly 256 k FP events in one bin vanishes); we do not wrap.

``evuav-official``
    What ChenYichen9527/Ev-UAV ``utils/eval.py`` actually computes: the component count is indented inside the
    loop over false events, so after *every* FP event the components of the mask so far are added::

        Fa = sum_b sum_{j=1..F_b} C_b(j) / (N_frames * W * H)

    where ``C_b(j)`` is the component count after the first ``j`` FP events of bin ``b`` (in file order) and
    the mask is ``uint8`` (a pixel hit 256 times drops back to zero). This is the released evaluation code of
    the EV-UAV paper, so this variant is the one to compare against its tables (that the tables were made
    with exactly this code is an inference, not stated by the authors). Combine it with
    ``bins="evuav-official"`` to also reproduce the code's bin edges and its floor() frame count.

``event-rate``
    ``FP events / ground-truth background events``: a per-event false-positive rate, as some later tables
    report "Fa" (no spatial grouping, no bins).

The components are maintained incrementally with a union-find over pixel indices ``y * W + x``: adding a
pixel creates one component and merges it with each distinct component among its 8 neighbours. Only pixels
touched in the current bin are ever read or reset, so a bin costs O(its FP events), never O(W * H). The
official variant's uint8 wrap removes a pixel, which a union-find cannot undo: its structure is rebuilt from
the bin's touched pixels when that happens (at most once per 256 FP events on one pixel).
"""

from __future__ import annotations

import numpy as np
from numba import njit

FA_VARIANTS = ("evuav", "evuav-official", "event-rate")


def check_variant(name: str) -> str:
    from dataset.errors import EsuavError

    if name not in FA_VARIANTS:
        raise EsuavError(f"unknown Fa variant {name!r} (choose from {', '.join(FA_VARIANTS)})")
    return name


# FaState slots (one int64 array per sequence, plus per-pixel arrays)
FA_NT = 0  # touched pixels in the current bin
FA_COMPS = 1  # components of the default (no-wrap) mask
FA_COMPS_O = 2  # components of the official uint8 mask
FA_DIVERGED = 3  # 1 once a wrap made the official mask differ from the default one in this bin
FA_SUM = 4  # sum of per-bin component counts (evuav)
FA_SUM_O = 5  # sum over FP events of the component count (evuav-official)
FA_NFIELDS = 8


def new_fa_state(width: int, height: int) -> tuple:
    """Preallocated state: (scalars int64[8], count int32[W*H], parent int32[W*H], parent_o int32[W*H],
    touched int32[W*H])."""
    n = int(width) * int(height)
    return (
        np.zeros(FA_NFIELDS, np.int64),
        np.zeros(n, np.int32),
        np.zeros(n, np.int32),
        np.zeros(n, np.int32),
        np.zeros(n, np.int32),
    )


@njit(cache=True, nogil=True, inline="always")
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True, nogil=True, inline="always")
def _union(parent, a, b):
    ra = _find(parent, a)
    rb = _find(parent, b)
    if ra == rb:
        return 0
    if ra < rb:
        parent[rb] = ra
    else:
        parent[ra] = rb
    return 1


@njit(cache=True, nogil=True)
def _add_pixel(parent, count, width, height, x, y, wrap):
    """Adds pixel (x, y) (already counted in ``count``) to the union-find; returns the change in components.

    ``wrap``: neighbours count as set when ``count % 256 != 0`` (the official uint8 mask), else ``count > 0``.
    """
    p = y * width + x
    parent[p] = p
    delta = 1
    for dy in range(-1, 2):
        yy = y + dy
        if yy < 0 or yy >= height:
            continue
        for dx in range(-1, 2):
            if dx == 0 and dy == 0:
                continue
            xx = x + dx
            if xx < 0 or xx >= width:
                continue
            q = yy * width + xx
            c = count[q]
            if (c % 256 != 0) if wrap else (c > 0):
                delta -= _union(parent, p, q)
    return delta


@njit(cache=True, nogil=True)
def _rebuild_official(sc, count, parent_o, touched, width, height):
    """Recomputes the official (uint8-wrapped) mask's union-find from the bin's touched pixels."""
    nt = sc[FA_NT]
    comps = 0
    for j in range(nt):
        p = touched[j]
        if count[p] % 256 != 0:
            parent_o[p] = p
            comps += 1
    for j in range(nt):
        p = touched[j]
        if count[p] % 256 == 0:
            continue
        y = p // width
        x = p - y * width
        # 4 of the 8 neighbours (left, up-left, up, up-right) visit every pair once
        if x > 0 and count[p - 1] % 256 != 0:
            comps -= _union(parent_o, p, p - 1)
        if y > 0:
            q0 = p - width
            for q in (q0 - 1, q0, q0 + 1):
                qx = q - q0 + x
                if qx < 0 or qx >= width:
                    continue
                if count[q] % 256 != 0:
                    comps -= _union(parent_o, p, q)
    sc[FA_COMPS_O] = comps


@njit(cache=True, nogil=True)
def fa_add_event(sc, count, parent, parent_o, touched, width, height, x, y):
    """Adds one false-positive event at (x, y) px to the current bin (both Fa variants)."""
    p = y * width + x
    c = count[p]
    if c == 0:
        touched[sc[FA_NT]] = p
        sc[FA_NT] += 1
    c += 1
    count[p] = c
    if c == 1:
        sc[FA_COMPS] += _add_pixel(parent, count, width, height, x, y, False)
    if sc[FA_DIVERGED] == 0:
        if c % 256 == 0:  # the uint8 mask wraps: the official mask loses this pixel
            sc[FA_DIVERGED] = 1
            _rebuild_official(sc, count, parent_o, touched, width, height)
        else:
            sc[FA_COMPS_O] = sc[FA_COMPS]
    else:
        co = c % 256
        if co == 1:
            sc[FA_COMPS_O] += _add_pixel(parent_o, count, width, height, x, y, True)
        elif co == 0:
            _rebuild_official(sc, count, parent_o, touched, width, height)
    sc[FA_SUM_O] += sc[FA_COMPS_O]


@njit(cache=True, nogil=True)
def fa_close_bin(sc, count, touched):
    """Ends the current bin: adds its component count (evuav) and clears the touched pixels."""
    sc[FA_SUM] += sc[FA_COMPS]
    for j in range(sc[FA_NT]):
        count[touched[j]] = 0
    sc[FA_NT] = 0
    sc[FA_COMPS] = 0
    sc[FA_COMPS_O] = 0
    sc[FA_DIVERGED] = 0


def fa_value(variant: str, *, components: int, components_official: int, pixel_bins: int, pixel_frames: int,
             fp_events: int, background_events: int) -> float:
    """Fa of the named variant from pooled counts (``pixel_bins = sum N_bins * W * H`` over sequences)."""
    if variant == "evuav":
        return components / pixel_bins if pixel_bins else float("nan")
    if variant == "evuav-official":
        return components_official / pixel_frames if pixel_frames else float("nan")
    if variant == "event-rate":
        return fp_events / background_events if background_events else float("nan")
    check_variant(variant)
    raise AssertionError
