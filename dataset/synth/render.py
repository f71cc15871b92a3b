"""The event-camera pixel model, run only on the pixels that objects touch (Numba).

At render time ``t1`` each region (the union of an object's box now and at its previous render) is re-rendered:
background intensity, then the primitives that overlap it composited in painter's order
(:mod:`dataset.synth.prims`), then ``L = log(I + eps)``. Each pixel keeps its own state:

* ``lmem``: log intensity at its last render ``trend``; ``ref``: the log intensity of its last reset;
* ``con``, ``coff``: its ON / OFF contrast thresholds (drawn once, with pixel-to-pixel spread);
* ``tlast``: time of its last event (refractory period ``refr[y, x]`` us, per pixel).

Between the previous render (``tp = max(trend, t1 - dt_region)``) and ``t1`` the log intensity is taken as linear,
``L(t) = L_old + (L_new - L_old) (t - tp) / (t1 - tp)``. While ``L_new - ref >= con`` (ON) or
``ref - L_new >= coff`` (OFF), an event fires where ``L(t)`` crosses ``ref +- C``, at

    t_e = tp + (ref +- C - L_old) / (L_new - L_old) (t1 - tp),

the reference moves to that level, and the next crossing is looked for. An event that would fall inside the
refractory period is delayed to ``tlast + refr`` and the reference resets to ``L(t_e)`` there (what a real pixel
does: it resets to the present intensity); one that would be delayed past ``t1`` waits for the pixel's next render.
A pixel that no primitive covers, now or at its last render, shows the unchanged background and is skipped.

Each event carries the owner tag of the pixel (the primitive with the largest coverage now, or, when nothing
covers it now, the one that covered it at its previous render): that is the ground-truth label.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dataset.synth.prims import ALPHA, BX0, BX1, BY0, BY1, ELLIPSE, INT, KIND, NONE, P0, RECT, SEGMENT, TAG, TEXTURE


@njit(cache=True, nogil=True, inline="always")
def _clip01(v):
    return 0.0 if v < 0.0 else (1.0 if v > 1.0 else v)


@njit(cache=True, nogil=True, inline="always")
def _coverage(pr, s, j, x, y, tex):
    """Coverage in [0, 1] of pixel (x, y) by primitive ``pr[s, j]``, and the texture's intensity (else -1)."""
    kind = int(pr[s, j, KIND])
    if kind == ELLIPSE:
        cx, cy, a, b = pr[s, j, P0], pr[s, j, P0 + 1], pr[s, j, P0 + 2], pr[s, j, P0 + 3]
        c, sn = pr[s, j, P0 + 4], pr[s, j, P0 + 5]
        dx = x - cx
        dy = y - cy
        u = (dx * c + dy * sn) / a
        v = (-dx * sn + dy * c) / b
        d = math.sqrt(u * u + v * v)
        cov = _clip01((1.0 - d) * math.sqrt(a * b) + 0.5)
        area = math.pi * a * b
        if cov > area:
            cov = area
        return cov, -1.0
    if kind == SEGMENT:
        x0, y0, x1, y1, hw = pr[s, j, P0], pr[s, j, P0 + 1], pr[s, j, P0 + 2], pr[s, j, P0 + 3], pr[s, j, P0 + 4]
        ex = x1 - x0
        ey = y1 - y0
        ll = ex * ex + ey * ey
        f = 0.0
        if ll > 0.0:
            f = ((x - x0) * ex + (y - y0) * ey) / ll
            f = _clip01(f)
        qx = x0 + f * ex - x
        qy = y0 + f * ey - y
        d = math.sqrt(qx * qx + qy * qy)
        cov = _clip01(hw + 0.5 - d)
        if cov > 2.0 * hw:
            cov = 2.0 * hw
        return cov, -1.0
    if kind == RECT:
        x0, y0, x1, y1 = pr[s, j, P0], pr[s, j, P0 + 1], pr[s, j, P0 + 2], pr[s, j, P0 + 3]
        ox = min(x + 0.5, x1) - max(x - 0.5, x0)
        oy = min(y + 0.5, y1) - max(y - 0.5, y0)
        if ox <= 0.0 or oy <= 0.0:
            return 0.0, -1.0
        return min(ox, 1.0) * min(oy, 1.0), -1.0
    if kind == TEXTURE:
        x0, y0 = pr[s, j, P0], pr[s, j, P0 + 1]
        tw, th, off = int(pr[s, j, P0 + 2]), int(pr[s, j, P0 + 3]), int(pr[s, j, P0 + 4])
        dxt, dxb, dyy = pr[s, j, P0 + 5], pr[s, j, P0 + 6], pr[s, j, P0 + 7]
        h = (y - y0) / th
        sx = dxb + (dxt - dxb) * (1.0 - h)
        u = x - x0 - sx
        v = y - y0 - dyy
        if u < 0.0 or v < 0.0 or u > tw - 1.0 or v > th - 1.0:
            return 0.0, -1.0
        iu = int(u)
        iv = int(v)
        if iu > tw - 2:
            iu = tw - 2
        if iv > th - 2:
            iv = th - 2
        fu = u - iu
        fv = v - iv
        k = off + iv * tw + iu
        w00 = (1.0 - fu) * (1.0 - fv)
        w01 = fu * (1.0 - fv)
        w10 = (1.0 - fu) * fv
        w11 = fu * fv
        na = tw * th
        alpha = w00 * tex[na + k] + w01 * tex[na + k + 1] + w10 * tex[na + k + tw] + w11 * tex[na + k + tw + 1]
        if alpha <= 0.0:
            return 0.0, -1.0
        inten = w00 * tex[k] + w01 * tex[k + 1] + w10 * tex[k + tw] + w11 * tex[k + tw + 1]
        return _clip01(alpha), inten
    return 0.0, -1.0


@njit(cache=True, nogil=True)
def render_steps(s_begin, times, prims, regions, margins, tex, ibg, lmem, ref, con, coff, tlast, trend, owner,
                 eps, refr, emit, ox, oy, ot, op, otag, n, cand):
    """Renders steps ``s_begin, s_begin+1, ...`` and appends their events to the output buffers.

    Args:
        times: int64 (S+1,) us; step s renders the scene at ``times[s+1]``.
        prims: float64 (S, P, K) primitive rows per step.
        regions: int64 (S, R, 5): x0, y0, x1, y1 (exclusive), region dt (us); empty when x1 <= x0.
        margins: int64 (S,): the most events step s can produce (buffer check before a step starts).
        ibg, lmem, ref, con, coff: float32 (H, W); tlast, trend: int64 (H, W); owner: int32 (H, W).
        refr: int64 (H, W) refractory period of each pixel, us.
        emit: False renders without events (the initial frame).
        ox, oy, ot, op, otag: output buffers; n: events already in them; cand: int64 (P,) scratch.

    Returns:
        (next step to render, events in the buffers). The next step is S when all were rendered, -1 if the
        buffers overflowed (a margin was too small; the state is then inconsistent).
    """
    S = prims.shape[0]
    P = prims.shape[1]
    R = regions.shape[1]
    cap = ot.shape[0]
    for s in range(s_begin, S):
        if n + margins[s] > cap:
            return s, n
        t1 = times[s + 1]
        for r in range(R):
            rx0 = regions[s, r, 0]
            ry0 = regions[s, r, 1]
            rx1 = regions[s, r, 2]
            ry1 = regions[s, r, 3]
            rdt = regions[s, r, 4]
            if rx1 <= rx0 or ry1 <= ry0:
                continue
            nc = 0
            for j in range(P):
                if prims[s, j, KIND] == NONE:
                    continue
                if (prims[s, j, BX1] < rx0 or prims[s, j, BX0] >= rx1
                        or prims[s, j, BY1] < ry0 or prims[s, j, BY0] >= ry1):
                    continue
                cand[nc] = j
                nc += 1
            for y in range(ry0, ry1):
                for x in range(rx0, rx1):
                    inten = ibg[y, x]
                    best = 0.0
                    own = 0
                    for q in range(nc):
                        j = cand[q]
                        if x < prims[s, j, BX0] or x > prims[s, j, BX1] or y < prims[s, j, BY0] or y > prims[s, j, BY1]:
                            continue
                        cov, ti = _coverage(prims, s, j, float(x), float(y), tex)
                        c = cov * prims[s, j, ALPHA]
                        if c <= 0.0:
                            continue
                        iv = prims[s, j, INT] if ti < 0.0 else ti
                        inten = inten * (1.0 - c) + iv * c
                        if c >= best:
                            best = c
                            own = int(prims[s, j, TAG])
                    if own == 0 and owner[y, x] == 0:
                        continue  # background now and at its last render: nothing changed
                    lnew = math.log(inten + eps)
                    if emit:
                        lold = lmem[y, x]
                        tp = trend[y, x]
                        if tp < t1 - rdt:
                            tp = t1 - rdt
                        span = t1 - tp
                        tag = own if own != 0 else owner[y, x]
                        rr = ref[y, x]
                        tl = tlast[y, x]
                        cn = con[y, x]
                        cf = coff[y, x]
                        dl = lnew - lold
                        while span > 0:
                            if lnew - rr >= cn:
                                level = rr + cn
                                pol = 1
                            elif rr - lnew >= cf:
                                level = rr - cf
                                pol = 0
                            else:
                                break
                            f = 0.0
                            if (pol == 1 and lold < level) or (pol == 0 and lold > level):
                                f = (level - lold) / dl
                            te = tp + np.int64(f * span)
                            delayed = False
                            if te < tl + refr[y, x]:
                                te = tl + refr[y, x]
                                delayed = True
                            if te >= t1:
                                break
                            if n >= cap:  # cannot happen while margins bound the events of a step
                                return -1, n
                            ox[n] = x
                            oy[n] = y
                            ot[n] = te
                            op[n] = pol
                            otag[n] = tag
                            n += 1
                            tl = te
                            if delayed:
                                rr = lold + dl * ((te - tp) / span)
                            else:
                                rr = level
                        ref[y, x] = rr
                        tlast[y, x] = tl
                    lmem[y, x] = lnew
                    trend[y, x] = t1
                    owner[y, x] = own
    return S, n
