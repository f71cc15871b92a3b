"""ORB keypoints and orientations on an 8-bit image in Numba: the detector half of OpenCV's ORB as the MCE calls
it (one pyramid level, FAST score), so that the MCE needs neither OpenCV nor Python per keypoint.

For an image I (uint8, h x w) and FAST threshold t (grey levels), as OpenCV's ``cv2.ORB_create(nlevels=1,
scoreType=ORB_FAST_SCORE, edgeThreshold=e, patchSize=p, nfeatures=N, fastThreshold=t)`` then ``detect``:

1. FAST-9 on the 16-pixel Bresenham circle of radius 3 (Rosten & Drummond 2006; OpenCV ``FAST_t`` with
   ``TYPE_9_16``), over rows and columns 3 .. size-4: with d_k = I(c) - I(c + o_k), a corner has 9 contiguous
   k with d_k > t or 9 with d_k < -t; its score is OpenCV's ``cornerScore<16>``::

       score = max(t, max_arc min_{k in arc} d_k, max_arc min_{k in arc} -d_k) - 1      (arcs of 9 of 16)

2. non-maximum suppression: a corner is kept when its score is strictly above all 8 neighbours' (0 where no
   corner);
3. the border filter ``KeyPointsFilter::runByImageBorder``: e <= x < w - e and e <= y < h - e;
4. ``KeyPointsFilter::retainBest(N)``: when more than N remain, those with a score >= the N-th best score (ties
   at the boundary all kept);
5. the orientation, ORB's intensity centroid (Rublee et al. 2011) over the circular patch of radius
   r = p // 2 (row half-widths ``umax`` as OpenCV's ORB builds them)::

       m10 = sum u I(c + (u, v)),   m01 = sum v I(c + (u, v)),   angle = atan2(m01, m10) in degrees [0, 360)

OpenCV computes the angle with ``fastAtan2`` (a polynomial, error well under 0.01 degree); here it is ``atan2``
in double precision, so angles agree to that error (tests: against ``cv2.ORB`` on SAE patches).
"""

from __future__ import annotations

import numpy as np
from numba import njit

# OpenCV's offsets16 (x, y) of the FAST circle, in its order
FAST_DX = np.array([0, 1, 2, 3, 3, 3, 2, 1, 0, -1, -2, -3, -3, -3, -2, -1], np.int64)
FAST_DY = np.array([3, 3, 2, 1, 0, -1, -2, -3, -3, -3, -2, -1, 0, 1, 2, 3], np.int64)


def orb_umax(patch_size: int) -> np.ndarray:
    """int64[r + 2], r = patch_size // 2: the half-width of each row v = 0..r of ORB's circular orientation patch,
    built as OpenCV's ORB constructor does (a rounded circle, then mirrored about the diagonal for symmetry)."""
    hp = int(patch_size) // 2
    umax = np.zeros(hp + 2, np.int64)
    vmax = int(np.floor(hp * np.sqrt(2.0) / 2 + 1))
    vmin = int(np.ceil(hp * np.sqrt(2.0) / 2))
    for v in range(vmax + 1):
        umax[v] = int(np.round(np.sqrt(float(hp * hp - v * v))))
    v0 = 0
    for v in range(hp, vmin - 1, -1):
        while umax[v0] == umax[v0 + 1]:
            v0 += 1
        umax[v] = v0
        v0 += 1
    return umax


class OrbScratch:
    """Preallocated buffers of :func:`orb_detect` for ``size x size`` images (one per estimator)."""

    def __init__(self, size: int) -> None:
        n = size * size
        self.score = np.zeros((size, size), np.int32)
        self.cand = np.zeros(n, np.int64)       # flat positions of FAST corners
        self.kx = np.zeros(n, np.int64)
        self.ky = np.zeros(n, np.int64)
        self.kr = np.zeros(n, np.int64)          # FAST score (the keypoint's response)
        self.angle = np.zeros(n, np.float64)
        self.hist = np.zeros(257, np.int64)


@njit(cache=True, nogil=True)
def _fast_score(img, i, j, t, d, cls):
    """OpenCV's FAST-9 test and ``cornerScore<16>`` at pixel (row i, col j): the score, or 0 for no corner.
    ``d`` int64[16] is scratch; ``cls`` the classes (bit 0: darker, bit 1: brighter) that passed the pair test
    of :func:`orb_detect`."""
    v = np.int64(img[i, j])
    for k in range(16):
        d[k] = v - np.int64(img[i + FAST_DY[k], j + FAST_DX[k]])
    # OpenCV's corner test: 9 contiguous (on the circle) beyond the threshold, of the classes in ``cls``
    corner = False
    for bit in range(2):
        if not (cls >> bit) & 1:
            continue
        run = 0
        for q in range(25):
            e = d[q & 15] if bit == 0 else -d[q & 15]
            if e > t:
                run += 1
                if run >= 9:
                    corner = True
                    break
            else:
                run = 0
        if corner:
            break
    if not corner:
        return 0
    best_a = -1000
    best_b = -1000
    for k in range(16):
        mn = d[k]
        mx = d[k]
        for q in range(1, 9):
            e = d[(k + q) & 15]
            if e < mn:
                mn = e
            if e > mx:
                mx = e
        if mn > best_a:
            best_a = mn
        if -mx > best_b:
            best_b = -mx
    if best_a <= t and best_b <= t:
        return 0
    s = t
    if best_a > s:
        s = best_a
    if best_b > s:
        s = best_b
    return s - 1


@njit(cache=True, nogil=True)
def orb_detect(img, fast_t, edge, max_kp, umax, half_k, score, cand, kx, ky, kr, angle, hist):
    """ORB keypoints of ``img`` (uint8[h, w]; the module's steps 1-5) into ``kx, ky`` (px), ``kr`` (FAST score)
    and ``angle`` (degrees); returns their number. Scratch: ``score`` int32[h, w], ``cand`` int64[h w],
    ``hist`` int64[257]."""
    h, w = img.shape
    # bounding box of the non-zero pixels: a flat zero neighbourhood has no corner
    r_lo = h
    r_hi = -1
    c_lo = w
    c_hi = -1
    for i in range(h):
        row = img[i]
        for j in range(w):
            if row[j] != 0:
                if i < r_lo:
                    r_lo = i
                r_hi = i
                if j < c_lo:
                    c_lo = j
                if j > c_hi:
                    c_hi = j
    if r_hi < 0:
        return 0
    i0 = max(3, r_lo - 3)
    i1 = min(h - 3, r_hi + 4)
    j0 = max(3, c_lo - 3)
    j1 = min(w - 3, c_hi + 4)
    t = np.int32(min(max(fast_t, 0), 255))
    # step 1: scores (the buffer is zero outside the corners of this call: cleared below after use). First a
    # branch-free pass over each row (vectorisable): the class mask AND-ed over the 8 opposite pairs (a corner
    # of one class has that class in every pair, OpenCV's early rejection); the full score where it is non-zero
    nc = 0
    d = np.empty(16, np.int64)
    mask = np.empty(w, np.int32)
    f = img.ravel()
    uw = np.uint64(w)
    o = np.uint64(3) * uw + np.uint64(3)   # flat index of (i - 3, j - 3) is base; every offset below >= 0
    pair_a = np.empty(8, np.uint64)        # the 8 opposite circle pairs (k, k + 8) as such offsets
    pair_b = np.empty(8, np.uint64)
    for k in range(8):
        pair_a[k] = np.uint64((3 + FAST_DY[k]) * w + 3 + FAST_DX[k])
        pair_b[k] = np.uint64((3 + FAST_DY[k + 8]) * w + 3 + FAST_DX[k + 8])
    lo = np.empty(w, np.int32)
    hi = np.empty(w, np.int32)
    nj = j1 - j0
    for i in range(i0, i1):
        # per row, pair by pair over contiguous columns (constant offsets: vectorisable loops)
        row0 = np.uint64(i) * uw + np.uint64(j0)
        for jj in range(nj):
            c = np.int32(f[row0 + np.uint64(jj)])
            lo[jj] = c - t
            hi[jj] = c + t
            mask[j0 + jj] = 3
        start = row0 - o
        for q in range(8):
            sa = start + pair_a[q]
            sb = start + pair_b[q]
            for jj in range(nj):
                a = np.int32(f[sa + np.uint64(jj)])
                b = np.int32(f[sb + np.uint64(jj)])
                vl = lo[jj]
                vh = hi[jj]
                mask[j0 + jj] &= np.int32((a < vl) | (b < vl)) | (np.int32((a > vh) | (b > vh)) << 1)
        for j in range(j0, j1):
            if mask[j] == 0:
                continue
            s = _fast_score(img, i, j, np.int64(t), d, mask[j])
            if s > 0:
                score[i, j] = s
                cand[nc] = i * w + j
                nc += 1
    # steps 2-3: non-maximum suppression (3x3, strict) and the border filter
    n = 0
    for q in range(nc):
        i = cand[q] // w
        j = cand[q] - i * w
        s = score[i, j]
        keep = True
        for di in range(-1, 2):
            for dj in range(-1, 2):
                if (di != 0 or dj != 0) and score[i + di, j + dj] >= s:
                    keep = False
        if keep and edge <= j < w - edge and edge <= i < h - edge:
            kx[n] = j
            ky[n] = i
            kr[n] = s
            n += 1
    for q in range(nc):
        i = cand[q] // w
        score[i, cand[q] - i * w] = 0
    # step 4: retainBest(max_kp) with the boundary ties, on the integer scores
    if max_kp >= 0 and n > max_kp:
        if max_kp == 0:
            return 0
        hist[:] = 0
        for q in range(n):
            hist[kr[q]] += 1
        cum = 0
        thr = 256
        while thr > 0:
            cum += hist[thr]
            if cum >= max_kp:
                break
            thr -= 1
        m = 0
        for q in range(n):
            if kr[q] >= thr:
                kx[m] = kx[q]
                ky[m] = ky[q]
                kr[m] = kr[q]
                m += 1
        n = m
    # step 5: intensity-centroid orientation
    for q in range(n):
        cy = ky[q]
        cx = kx[q]
        m10 = 0
        m01 = 0
        for u in range(-half_k, half_k + 1):
            m10 += u * np.int64(img[cy, cx + u])
        for v in range(1, half_k + 1):
            vs = 0
            dd = umax[v]
            for u in range(-dd, dd + 1):
                a = np.int64(img[cy + v, cx + u])
                b = np.int64(img[cy - v, cx + u])
                vs += a - b
                m10 += u * (a + b)
            m01 += v * vs
        ang = np.arctan2(np.float64(m01), np.float64(m10)) * (180.0 / np.pi)
        if ang < 0.0:
            ang += 360.0
        angle[q] = ang
    return n
