"""Identify the reflex environment Q_R from logged signals (least squares).

Two model structures, both linear in their parameters and fitted by
``numpy.linalg.lstsq``:

* FIR: ``y[t] = sum_{k=0}^{n-1} g_k u[t-d-k]``
* ARX: ``y[t] + a_1 y[t-1] + ... + a_na y[t-na] = b_1 u[t-d] + ... + b_nb u[t-d-nb+1]``

``u`` is the loop input (reflex action plus predictive action plus anything
injected), ``y`` the sensed state ``S_a`` (``-E`` when ``S_d = 0``). Feedback
makes ``u`` correlated with any disturbance that enters the loop, which biases
the fit: identify from a log where the loop is excited by a signal that does
not depend on the disturbance (a dither in ``A_P``), as
:func:`trace_from_csv`'s caller in ``analysis/`` does.
"""
from __future__ import annotations

import csv
import numbers
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from rtcldl.zspace.systems import _check_dt


@dataclass(frozen=True)
class IdentifiedModel:
    """A fitted model of Q_R.

    Attributes
    ----------
    tf : control.TransferFunction
        The model at sample time ``dt``.
    b, a : numpy.ndarray
        Coefficients in powers of ``z^-1`` (``a[0] = 1``), ``scipy.signal.lfilter`` layout.
    structure : str
        ``"fir"`` or ``"arx"``.
    nrmse : float
        ``RMS(y - y_fit) / RMS(y)`` of the one-step-ahead fit on the data.
    n_samples : int
        Rows of the regression.
    """

    tf: Any
    b: np.ndarray
    a: np.ndarray
    structure: str
    nrmse: float
    n_samples: int


def _int(v: Any, name: str, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
    return int(v)


def _signals(u: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if u.ndim != 1 or y.ndim != 1:
        raise ValueError(f"u and y must be 1-D, got shapes {u.shape} and {y.shape}")
    if u.size != y.size:
        raise ValueError(f"u and y must have the same length, got {u.size} and {y.size}")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise ValueError("u and y must be finite")
    return u, y


def _tf(b: np.ndarray, a: np.ndarray, dt: float):
    import control

    n = max(b.size, a.size)
    return control.tf(np.r_[b, np.zeros(n - b.size)], np.r_[a, np.zeros(n - a.size)], dt=dt)


def fit_arx(u: Any, y: Any, na: int = 2, nb: int = 2, delay: int = 1, dt: float = 1.0) -> IdentifiedModel:
    """Least-squares ARX fit (see the module notes); ``na = 0`` is an FIR of ``nb`` taps."""
    u, y = _signals(u, y)
    na, nb, delay = _int(na, "na", 0), _int(nb, "nb", 1), _int(delay, "delay", 0)
    dt = _check_dt(dt)
    start = max(na, delay + nb - 1)
    rows = u.size - start
    if rows < 2 * (na + nb):
        raise ValueError(f"need at least {start + 2 * (na + nb)} samples for na={na}, nb={nb}, delay={delay}; "
                         f"got {u.size}")
    t = np.arange(start, u.size)
    cols = [-y[t - k] for k in range(1, na + 1)] + [u[t - delay - k] for k in range(nb)]
    X = np.column_stack(cols)
    theta, *_ = np.linalg.lstsq(X, y[t], rcond=None)
    fit = X @ theta
    scale = float(np.sqrt(np.mean(y[t] ** 2)))
    nrmse = float(np.sqrt(np.mean((y[t] - fit) ** 2)) / scale) if scale > 0 else float("inf")
    a = np.r_[1.0, theta[:na]]
    b = np.r_[np.zeros(delay), theta[na:]]
    return IdentifiedModel(tf=_tf(b, a, dt), b=b, a=a, structure="arx" if na else "fir", nrmse=nrmse,
                           n_samples=int(rows))


def fit_fir(u: Any, y: Any, n: int = 30, delay: int = 1, dt: float = 1.0) -> IdentifiedModel:
    """Least-squares FIR fit of ``n`` taps starting at ``delay``."""
    return fit_arx(u, y, na=0, nb=n, delay=delay, dt=dt)


def trace_from_csv(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a trace written by ``rtcldl sim`` (``TrialResult.write_csv``) or any CSV with a
    header row; every column that parses as numbers becomes an array (blank cells: NaN)."""
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise ValueError(f"{path}: empty file") from None
        data = [row for row in reader if row]
    out = {}
    for j, name in enumerate(header):
        try:
            out[name] = np.array([float(r[j]) if r[j] != "" else np.nan for r in data])
        except (ValueError, IndexError):
            continue
    return out


def q_r_from_trace(trace: dict[str, np.ndarray], na: int = 2, nb: int = 2, delay: int = 1,
                   dt: float | None = None, structure: str = "arx") -> IdentifiedModel:
    """Fit Q_R of the line follower from a trace: ``u = (v_right - v_left)/2`` (the half steering
    difference, which holds the reflex and the predictive action), ``y = -E`` (``S_d = 0``).

    ``dt`` defaults to the spacing of the ``t_s`` column.
    """
    for name in ("E", "v_left", "v_right"):
        if name not in trace:
            raise ValueError(f"trace has no column {name!r} (columns: {sorted(trace)})")
    if dt is None:
        if "t_s" not in trace or trace["t_s"].size < 2:
            raise ValueError("trace has no t_s column: pass dt")
        dt = float(np.median(np.diff(trace["t_s"])))
    u = 0.5 * (trace["v_right"] - trace["v_left"])
    y = -trace["E"]
    if structure == "fir":
        return fit_fir(u, y, n=nb, delay=delay, dt=dt)
    if structure != "arx":
        raise ValueError(f"structure must be 'arx' or 'fir', got {structure!r}")
    return fit_arx(u, y, na=na, nb=nb, delay=delay, dt=dt)
