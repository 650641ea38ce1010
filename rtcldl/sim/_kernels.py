"""Numba kernels of the simulator's hot path: sensor sampling.

The sensors' Gaussian footprint is folded into the raster once
(:attr:`rtcldl.sim.track.Raster.sensed`), so that each sensor reading is a
single bilinear look-up; this is exact because the footprint is isotropic
and the same for every sensor (a convolution commutes with the look-up's
translation).
"""
from __future__ import annotations

import math

from rtcldl.kernels._jit import kernel  # the package's one decorator and fastmath set

#: Layout of the kernel's output buffer: ``out[OUT_E]`` is E, ``out[OUT_DARKEST]``
#: the largest noise-free darkness, then the readings, then the predictors.
OUT_E = 0
OUT_DARKEST = 1
OUT_READINGS = 2


@kernel
def bilinear(img, u, v):
    """Bilinear value of ``img`` at pixel coordinates ``(u=col, v=row)`` with pixel centres
    at integers; outside the image (or at a NaN coordinate) the ground is bare (1.0)."""
    rows, cols = img.shape
    if not (u >= 0.0 and v >= 0.0 and u <= cols - 1.0 and v <= rows - 1.0):
        return 1.0
    c0 = int(u)
    r0 = int(v)
    if c0 > cols - 2:
        c0 = cols - 2
    if r0 > rows - 2:
        r0 = rows - 2
    fu = u - c0
    fv = v - r0
    a = img[r0, c0] * (1.0 - fu) + img[r0, c0 + 1] * fu
    b = img[r0 + 1, c0] * (1.0 - fu) + img[r0 + 1, c0 + 1] * fu
    return a * (1.0 - fv) + b * fv


@kernel
def sense(img, local, par, x, y, theta, noise, row, out):
    """Read every ground sensor at pose ``(x, y, theta)``.

    Parameters
    ----------
    img : float64 (rows, cols)
        Footprint-convolved brightness raster (1 ground, 0 line).
    local : float64 (n, 3)
        Per sensor: body-frame position ``(ahead, left)`` (cm) and gain; rows
        0/1 are the left/right error sensors, then mirror pairs (left, right).
    par : float64 (3,)
        ``[x0, y0, px_per_cm]``.
    noise : float64 (m, n)
        Pre-drawn additive sensor noise; row ``row`` is used (all zeros: no noise).
    row : int
        Row of ``noise`` to add.
    out : float64 (2 + n + (n-2)//2,)
        Output buffer: ``[E, darkest, readings..., predictors...]`` with
        ``reading = gain * (1 - brightness) + noise``,
        ``P_i = reading[2+2i] - reading[3+2i]`` and ``darkest`` the largest
        noise-free darkness (0..1) over all sensors.

    Returns
    -------
    float
        The error ``E = reading[0] - reading[1]``.
    """
    c = math.cos(theta)
    s = math.sin(theta)
    x0 = par[0]
    y0 = par[1]
    ppu = par[2]
    n = local.shape[0]
    darkest = 0.0
    for i in range(n):
        a = local[i, 0]
        lat = local[i, 1]
        u = (x + a * c - lat * s - x0) * ppu - 0.5
        v = (y + a * s + lat * c - y0) * ppu - 0.5
        d = 1.0 - bilinear(img, u, v)
        if d > darkest:
            darkest = d
        out[OUT_READINGS + i] = local[i, 2] * d + noise[row, i]
    base = OUT_READINGS + n
    for i in range((n - 2) // 2):
        out[base + i] = out[OUT_READINGS + 2 + 2 * i] - out[OUT_READINGS + 3 + 2 * i]
    e = out[OUT_READINGS] - out[OUT_READINGS + 1]
    out[OUT_E] = e
    out[OUT_DARKEST] = darkest
    return e
