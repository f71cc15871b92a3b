"""Blob-to-event projection: the label of an event from the supports of the annotated blobs.

ES-UAV (seed paper, eq. of the blob-to-event strategy) labels an event ``y_k = 1`` when it lies in the union of
the spatio-temporal supports of the annotated UAV blob trajectories. Here the support of a blob at time ``t`` is
the ellipse of its event likelihood::

    B(t) = { e : e~^T Sigma(t)^-1 e~ < support_gate },   e~ = e - s delta(t) - p(t)

with the state predicted to the event's own timestamp (before that event's update) and the polarity-shifted
centre of the likelihood. Only VALID blobs with ``target >= 1`` label events; when several supports hold an
event, the blob with the smallest distance gives the target. The value of ``support_gate`` (default 9.21, the
chi^2_2 99 % quantile) was chosen by measurement on synthetic scenes: see docs/tracker.md.
"""

from __future__ import annotations

from numba import njit

from tracker.params import I_SUPPORT_GATE
from tracker.state import VALID


@njit(cache=True, nogil=True, inline="always")
def support_target_a(status, target, prm, slots, dist, n):
    """:func:`support_target` on the state's ``status`` and ``target`` arrays."""
    gate = prm[I_SUPPORT_GATE]
    best = gate
    tgt = 0
    for j in range(n):
        i = slots[j]
        if dist[j] < best and status[i] == VALID and target[i] >= 1:
            best = dist[j]
            tgt = target[i]
    return tgt


@njit(cache=True, nogil=True)
def support_target(s, prm, slots, dist, n):
    """Target of the annotated VALID blob whose support holds the event (0: none), from the ``n`` blobs that
    :func:`tracker.associate.gather` kept (``dist`` their squared Mahalanobis distances)."""
    return support_target_a(s.status, s.target, prm, slots, dist, n)
