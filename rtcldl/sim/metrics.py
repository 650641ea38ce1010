"""The paper's performance measures for a trial (DESIGN.md §4, in our words).

* RMS of the error ``E`` over a trial.
* **Success**: the trailing moving average of ``|E|`` over ``window`` steps stays
  at or below ``fraction`` (25 %) of the mean ``|E|`` of the reflex-only trial
  on the same track for ``hold`` consecutive steps.  The success step is the
  first step of that stretch.  A moving average is defined from step
  ``window - 1`` on (full windows only).
* Per-layer normalised weight distance ``||W - W_0|| / ||W_0||`` (recorded by
  the trial runner from :meth:`rtcldl.Network.weight_distance`).
"""
from __future__ import annotations

import numpy as np

from rtcldl._checks import as_float, as_int

__all__ = ["rms", "mean_abs", "moving_average", "success_step"]


def _as_1d(name: str, x: "np.typing.ArrayLike") -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
    return a


def rms(error: "np.typing.ArrayLike") -> float:
    """Root mean square of ``error`` (NaN for an empty trace)."""
    e = _as_1d("error", error)
    return float(np.sqrt(np.mean(e * e))) if e.size else float("nan")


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
                 hold: int = 100, fraction: float = 0.25) -> int | None:
    """First step of the first stretch of ``hold`` consecutive steps whose ``window``-step
    moving average of ``|E|`` is ``<= fraction * reflex_mean_abs``; None if there is none.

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
    """
    if not as_float(reflex_mean_abs, "reflex_mean_abs") > 0:
        raise ValueError(f"reflex_mean_abs must be a finite number > 0, got {reflex_mean_abs!r}")
    if not as_float(fraction, "fraction") > 0:
        raise ValueError(f"fraction must be > 0, got {fraction!r}")
    hold = as_int(hold, "hold", 1)
    ma = moving_average(np.abs(_as_1d("error", error)), window)
    ok = ma <= fraction * reflex_mean_abs
    if ok.size < hold:
        return None
    # runs of True: a run of length >= hold starting at index k
    run = np.convolve(ok.astype(np.int64), np.ones(hold, dtype=np.int64), mode="valid")
    hits = np.flatnonzero(run == hold)
    if hits.size == 0:
        return None
    return int(hits[0]) + window - 1
