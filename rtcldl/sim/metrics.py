"""The paper's performance measures for a trial (DESIGN.md §4, in our words).

* RMS of the error ``E`` over a trial.
* **Success**: the trailing moving average of ``|E|`` over ``window`` steps stays
  at or below ``fraction`` (25 %) of the mean ``|E|`` of the reflex-only trial
  on the same track for ``hold`` consecutive steps.  The success step is the
  first step of that stretch.  A moving average is defined from step
  ``window - 1`` on (full windows only).
  Success also requires the robot **on the line**: every step of that stretch
  (with the windows that lead into it) keeps the error sensors' midpoint within
  ``max_distance`` cm of the centreline (the study uses
  ``SimConfig.error_half_spacing``: the line's centre lies between the two
  error sensors).  ``|E|`` alone cannot tell a robot on the line from one
  several cm beside it, where neither sensor sees the line.  A trial that lost
  the line has no success step.  The earliest possible success step is
  ``window - 1`` (99): a floor of the metric, not of the learner.
* **Tail RMS**: the RMS of ``E`` over the last half of the trial, which does
  not depend on how long the trial ran once learning has settled (the
  whole-trial RMS does).
* **Distance from the line**: RMS and max (cm) of the distance of the error
  sensors' midpoint, ``error_ahead`` cm in front of the axle, from the centreline.
* **Band shares** (the study's "where the error goes"): the share of the tail's mean
  square ``E^2`` in each frequency band of :data:`BANDS` (Parseval: the shares sum to 1;
  the lowest band holds the mean).
* Per-layer normalised weight distance ``||W - W_0|| / ||W_0||`` (recorded by
  the trial runner from :meth:`rtcldl.Network.weight_distance`).
"""
from __future__ import annotations

import math

import numpy as np

from rtcldl._checks import as_float, as_int

__all__ = ["rms", "tail_rms", "mean_abs", "moving_average", "success_step", "sensor_midpoints",
           "BANDS", "band_shares"]

#: Band edges (cycles per tick) of :func:`band_shares`.  In the ``paper`` preset (30 Hz):
#: below 0.6 Hz the bends of the built-in tracks (a bend every few seconds at 40 cm/s) and the
#: mean; 0.6-1.5 Hz; 1.5-4.5 Hz, where a learner that steers on its own look-ahead sensors
#: rings (the loop it closes through them: 0.08-0.095 cycles/tick measured on a straight);
#: above 4.5 Hz sensor noise (the filter bank passes 0.1-0.33).
BANDS = (0.0, 0.02, 0.05, 0.15, 0.5)


def _as_1d(name: str, x: "np.typing.ArrayLike") -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
    return a


def rms(error: "np.typing.ArrayLike") -> float:
    """Root mean square of ``error`` (NaN for an empty trace)."""
    e = _as_1d("error", error)
    return float(np.sqrt(np.mean(e * e))) if e.size else float("nan")


def _tail(error: "np.typing.ArrayLike", fraction: float) -> np.ndarray:
    """The last ``fraction`` of ``error`` (rounded up to whole samples)."""
    e = _as_1d("error", error)
    if not (isinstance(fraction, (int, float)) and 0 < fraction <= 1):
        raise ValueError(f"fraction must be a number in (0, 1], got {fraction!r}")
    return e[e.size - int(math.ceil(fraction * e.size)):]


def tail_rms(error: "np.typing.ArrayLike", fraction: float = 0.5) -> float:
    """RMS of the last ``fraction`` of ``error`` (the last half by default; NaN if empty)."""
    return rms(_tail(error, fraction))


def band_shares(error: "np.typing.ArrayLike", edges: tuple[float, ...] = BANDS,
                fraction: float = 0.5) -> tuple[float, ...]:
    """Share of the mean square of the last ``fraction`` of ``error`` in each band
    ``[edges[i], edges[i+1])`` (cycles per tick; the last band includes ``edges[-1]``).

    The one-sided power spectrum is weighted so that the shares of bands covering
    ``0 .. 0.5`` sum to 1 (Parseval); a zero or empty trace gives NaNs.
    """
    e = _tail(error, fraction)
    ed = np.asarray(edges, dtype=np.float64)
    if ed.ndim != 1 or ed.size < 2 or np.any(np.diff(ed) <= 0) or ed[0] < 0 or ed[-1] > 0.5:
        raise ValueError(f"edges must rise strictly within [0, 0.5], got {edges!r}")
    n = e.size
    power = np.abs(np.fft.rfft(e)) ** 2
    w = np.full(power.size, 2.0)  # every bin but DC (and Nyquist, n even) stands for two
    w[0] = 1.0
    if n and n % 2 == 0:
        w[-1] = 1.0
    power *= w
    total = float(power.sum())
    if n == 0 or total == 0.0:
        return tuple(math.nan for _ in range(ed.size - 1))
    f = np.fft.rfftfreq(n)
    out = []
    for i, (lo, hi) in enumerate(zip(ed[:-1], ed[1:])):
        sel = (f >= lo) & ((f < hi) if i < ed.size - 2 else (f <= hi))
        out.append(float(power[sel].sum() / total))
    return tuple(out)


def sensor_midpoints(pose: "np.typing.ArrayLike", ahead: float) -> np.ndarray:
    """World positions ``(n, 2)`` of the point ``ahead`` cm in front of each pose's axle
    (poses ``(n, 3)``: x, y, heading)."""
    p = np.asarray(pose, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"pose must have shape (n, 3), got {p.shape}")
    return p[:, :2] + ahead * np.column_stack((np.cos(p[:, 2]), np.sin(p[:, 2])))


def mean_abs(error: "np.typing.ArrayLike") -> float:
    """Mean of ``|error|`` (NaN for an empty trace)."""
    e = _as_1d("error", error)
    return float(np.mean(np.abs(e))) if e.size else float("nan")


def moving_average(x: "np.typing.ArrayLike", window: int) -> np.ndarray:
    """Trailing moving average over full windows: element ``k`` averages ``x[k : k+window]``,
    i.e. it belongs to step ``k + window - 1``; the result has ``len(x) - window + 1`` elements."""
    a = _as_1d("x", x)
    window = as_int(window, "window", 1)
    if a.size < window:
        return np.empty(0)
    c = np.concatenate(([0.0], np.cumsum(a)))
    return (c[window:] - c[:-window]) / window


def success_step(error: "np.typing.ArrayLike", reflex_mean_abs: float, *, window: int = 100,
                 hold: int = 100, fraction: float = 0.25,
                 distance: "np.typing.ArrayLike | None" = None, max_distance: float | None = None,
                 lost: bool = False) -> int | None:
    """First step of the first stretch of ``hold`` consecutive steps whose ``window``-step
    moving average of ``|E|`` is ``<= fraction * reflex_mean_abs`` (and, with ``distance``,
    whose windows stay within ``max_distance`` of the line); None if there is none or
    the trial lost the line.

    Parameters
    ----------
    error : array_like
        The trial's ``E`` per step.
    reflex_mean_abs : float
        Mean ``|E|`` of the reflex-only trial on the same track (> 0).
    window, hold : int
        Moving-average length and required run length (steps).
    fraction : float
        Threshold as a fraction of ``reflex_mean_abs``.
    distance : array_like, optional
        Distance (cm) from the line per step, same length as ``error``.
    max_distance : float, optional
        Required with ``distance``: the largest distance allowed in a success stretch.
    lost : bool
        The trial lost the line: no success step, whatever ``error`` shows.
    """
    if not as_float(reflex_mean_abs, "reflex_mean_abs") > 0:
        raise ValueError(f"reflex_mean_abs must be a finite number > 0, got {reflex_mean_abs!r}")
    if not as_float(fraction, "fraction") > 0:
        raise ValueError(f"fraction must be > 0, got {fraction!r}")
    hold = as_int(hold, "hold", 1)
    e = _as_1d("error", error)
    if distance is not None:
        dist = _as_1d("distance", distance)
        if dist.shape != e.shape:
            raise ValueError(f"distance must have the shape of error {e.shape}, got {dist.shape}")
        if max_distance is None or not (isinstance(max_distance, (int, float)) and max_distance > 0):
            raise ValueError(f"max_distance must be a number > 0 with distance, got {max_distance!r}")
    if lost:
        return None
    ma = moving_average(np.abs(e), window)
    ok = ma <= fraction * reflex_mean_abs
    if distance is not None and ok.size:
        # every step of each window within the distance (a sliding max over the window)
        far = (dist > max_distance).astype(np.int64)
        ok &= moving_average(far.astype(np.float64), window) == 0
    if ok.size < hold:
        return None
    # runs of True: a run of length >= hold starting at index k
    run = np.convolve(ok.astype(np.int64), np.ones(hold, dtype=np.int64), mode="valid")
    hits = np.flatnonzero(run == hold)
    if hits.size == 0:
        return None
    return int(hits[0]) + window - 1
