"""The distance from a point to the track's centreline, inside njit, step by step.

:meth:`rtcldl.sim.track.Track.locate` finds the nearest centreline vertex with a k-d
tree and projects the point on the two segments beside it.  :func:`line_distance` does
the same arithmetic (bit for bit: strict IEEE, numpy's order of operations) but finds the
nearest vertex by searching a window of ``2 w + 1`` vertices around the last one, which is
exact under a bound checked every time:

every vertex more than ``w/2`` indices from the window's best vertex ``j`` lies at least
``C`` (the track's *clearance* for that index gap, :func:`clearance`) from vertex ``j``, so
at least ``C - d_j`` from the point; when ``d_j < C / 2`` no vertex outside the window
can be nearer.  Otherwise (the robot far off the line) every vertex is searched.
"""
from __future__ import annotations

import math

import numpy as np

from rtcldl.kernels._jit import kernel

#: Half-width of the search window (vertices); the built-in tracks' 0.5 cm spacing gives
#: a clearance of about 6 cm, so the window suffices within about 3 cm of the line.
WINDOW = 24


def clearance(points: np.ndarray, closed: bool, window: int = WINDOW) -> float:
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
def _nearest(pts, closed, window, clear, qx, qy, hint):
    """Index of the nearest vertex to ``(qx, qy)``, searching from ``hint``."""
    n = pts.shape[0]
    c = hint
    if 2 * window + 1 < n:
        for _ in range(n // window + 1):  # follow the best vertex while it drifts off-centre
            best = np.inf
            j = c
            for k in range(-window, window + 1):
                i = c + k
                if closed:
                    i = i % n
                elif i < 0 or i >= n:
                    continue
                dx = pts[i, 0] - qx
                dy = pts[i, 1] - qy
                d2 = dx * dx + dy * dy
                if d2 < best:
                    best = d2
                    j = i
            off = abs(j - c)
            if closed:
                off = min(off, n - off)
            if 2 * off <= window:
                if 4.0 * best < clear * clear:  # d_j < C / 2: the window holds the nearest
                    return j
                break
            c = j
    best = np.inf
    j = 0
    for i in range(n):
        dx = pts[i, 0] - qx
        dy = pts[i, 1] - qy
        d2 = dx * dx + dy * dy
        if d2 < best:
            best = d2
            j = i
    return j


@kernel(strict=True)  # numpy's arithmetic in Track.locate, operation for operation
def line_distance(pts, closed, window, clear, qx, qy, hint):
    """``(distance, nearest vertex)`` of the point from the centreline (as ``Track.locate``)."""
    n = pts.shape[0]
    idx = _nearest(pts, closed, window, clear, qx, qy, hint)
    best = np.inf
    for j0 in (idx - 1, idx):
        if closed:
            ia = j0 % n
            ib = (j0 + 1) % n
        else:
            if j0 < 0 or j0 + 1 >= n:
                continue
            ia = j0
            ib = j0 + 1
        ax = pts[ia, 0]
        ay = pts[ia, 1]
        dx = pts[ib, 0] - ax
        dy = pts[ib, 1] - ay
        dd = max(dx * dx + dy * dy, 1e-300)
        t = ((qx - ax) * dx + (qy - ay) * dy) / dd
        t = min(max(t, 0.0), 1.0)
        dist = math.hypot(qx - ax - t * dx, qy - ay - t * dy)
        if dist < best:
            best = dist
    return best, idx
