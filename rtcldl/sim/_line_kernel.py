"""The distance from a point to the track's centreline, inside njit, step by step.

:meth:`rtcldl.sim.track.Track.locate` finds the nearest centreline vertex with a k-d
tree and projects the point on the two segments beside it.  :func:`line_distance` does
the same arithmetic (bit for bit: strict IEEE, numpy's order of operations) but finds the
nearest vertex by searching a window of ``2 w + 1`` vertices around the last one (a small window, then a
larger one), which is exact under a bound checked every time:

every vertex more than ``w/2`` indices from the window's best vertex ``j`` lies at least
``C`` (the track's *clearance* for that index gap, :func:`clearance`) from vertex ``j``, so
at least ``C - d_j`` from the point; when ``d_j < C / 2`` no vertex outside the window
can be nearer.  Otherwise (the robot far off the line) every vertex is searched.
"""
from __future__ import annotations

import math

import numpy as np

from rtcldl.kernels._jit import kernel

#: Half-widths of the search windows (vertices), tried in turn: with the built-in tracks'
#: 0.5 cm spacing their clearances are about 1.5 and 6 cm, so the small window certifies
#: points within about 0.75 cm of the line, the large one within about 3 cm.
WINDOWS = (6, 24)


def clearances(points: np.ndarray, closed: bool, windows: tuple[int, ...] = WINDOWS) -> np.ndarray:
    """:func:`clearance` for each window."""
    return np.array([clearance(points, closed, w) for w in windows])


def clearance(points: np.ndarray, closed: bool, window: int = WINDOWS[-1]) -> float:
    """Smallest distance between two vertices more than ``window // 2`` indices apart
    (around the loop for a closed track); ``inf`` if no such pair exists."""
    p = np.ascontiguousarray(points, dtype=np.float64)
    return float(_clearance(p, bool(closed), int(window) // 2))


@kernel
def _clearance(p, closed, gap):
    n = p.shape[0]
    best = np.inf
    for i in range(n):
        for k in range(i + gap + 1, n):  # index gap k - i > gap
            if closed and n - (k - i) <= gap:
                continue
            dx = p[k, 0] - p[i, 0]
            dy = p[k, 1] - p[i, 1]
            best = min(best, dx * dx + dy * dy)
    return math.sqrt(best)


@kernel
def _window_nearest(pts, closed, window, clear, qx, qy, c):
    """The nearest vertex if a window of ``window`` around ``c`` (recentred on its best
    vertex up to 4 times) can certify it (``d < C / 2``), else -1."""
    n = pts.shape[0]
    if 2 * window + 1 >= n:
        return -1
    for _ in range(4):
        best = np.inf
        j = c
        lo = c - window
        hi = c + window + 1
        if not closed:
            lo = max(lo, 0)
            hi = min(hi, n)
        elif lo < 0:
            lo += n
            hi += n
        i = lo
        for _k in range(hi - lo):  # no modulo in the loop: it wraps by a compare
            if i >= n:
                i -= n
            dx = pts[i, 0] - qx
            dy = pts[i, 1] - qy
            d2 = dx * dx + dy * dy
            if d2 < best:
                best = d2
                j = i
            i += 1
        off = abs(j - c)
        if closed:
            off = min(off, n - off)
        if 2 * off <= window:
            return j if 4.0 * best < clear * clear else -1  # d_j < C / 2: certified
        c = j
    return -1


@kernel
def _nearest(pts, closed, windows, clears, qx, qy, hint):
    """Index of the nearest vertex to ``(qx, qy)``: the windows in turn, then every vertex."""
    for w in range(windows.shape[0]):
        j = _window_nearest(pts, closed, windows[w], clears[w], qx, qy, hint)
        if j >= 0:
            return j
    best = np.inf
    j = 0
    for i in range(pts.shape[0]):
        dx = pts[i, 0] - qx
        dy = pts[i, 1] - qy
        d2 = dx * dx + dy * dy
        if d2 < best:
            best = d2
            j = i
    return j


@kernel(strict=True)  # numpy's arithmetic in Track.locate, operation for operation
def line_distance(pts, closed, windows, clears, qx, qy, hint):
    """``(distance, nearest vertex)`` of the point from the centreline (as ``Track.locate``).

    ``windows`` (int64) are the search windows' half-widths, smallest first, ``clears``
    their clearances (:func:`clearances`); ``hint`` the last nearest vertex.
    """
    n = pts.shape[0]
    idx = _nearest(pts, closed, windows, clears, qx, qy, hint)
    ex0 = ey0 = ex1 = ey1 = np.inf
    for side in range(2):  # the segments (idx - 1, idx) and (idx, idx + 1)
        ia = idx - 1 + side
        ib = ia + 1
        if closed:  # ia in [-1, n - 1]: Python's % without a division
            if ia < 0:
                ia += n
            if ib >= n:
                ib -= n
        elif ia < 0 or ib >= n:
            continue
        ax = pts[ia, 0]
        ay = pts[ia, 1]
        dx = pts[ib, 0] - ax
        dy = pts[ib, 1] - ay
        dd = max(dx * dx + dy * dy, 1e-300)
        t = ((qx - ax) * dx + (qy - ay) * dy) / dd
        t = min(max(t, 0.0), 1.0)
        if side == 0:
            ex0 = qx - ax - t * dx
            ey0 = qy - ay - t * dy
        else:
            ex1 = qx - ax - t * dx
            ey1 = qy - ay - t * dy
    # one hypot when the squared lengths are far apart (their order is then hypot's order)
    s0 = ex0 * ex0 + ey0 * ey0
    s1 = ex1 * ex1 + ey1 * ey1
    if s0 < s1 * (1.0 - 1e-9):
        return math.hypot(ex0, ey0), idx
    if s1 < s0 * (1.0 - 1e-9):
        return math.hypot(ex1, ey1), idx
    return min(math.hypot(ex0, ey0), math.hypot(ex1, ey1)), idx
