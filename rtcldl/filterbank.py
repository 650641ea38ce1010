"""FilterBank: K lowpass filters (or delay taps) on each of m predictor channels.

Each bank filter is a 2nd-order all-pole lowpass designed by impulse
invariance from an analogue resonator of normalised frequency ``f``
(cycles/sample) and damping ``Q > 0.5``::

    w = 2 pi f,  sigma = w / (2 Q),  w_d = sqrt(w^2 - sigma^2)
    a1 = -2 exp(-sigma) cos(w_d),  a2 = exp(-2 sigma),  b0 = 1 + a1 + a2
    H(z) = b0 / (1 + a1 z^-1 + a2 z^-2)          (unity gain at DC)

A bank of K filters spaces ``f`` linearly from ``1/max_period`` to
``1/min_period`` (periods in samples).  Coefficients are kept in scipy's SOS
layout, one row per filter, so ``scipy.signal.sosfilt(bank.sos[k], x)``
reproduces output ``k`` of a channel exactly.  Outputs are channel-major:
``[p0*f0 .. p0*f(K-1), p1*f0, ...]``.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import kernels as _k
from ._checks import as_float, as_float_array, as_int, as_sos, pole_magnitudes
from .kernels import layout as L

__all__ = ["FilterBank", "lowpass_sos", "bank_frequencies"]


def lowpass_sos(f: float, q: float = 0.51) -> np.ndarray:
    """SOS row ``[b0, 0, 0, 1, a1, a2]`` of one bank lowpass.

    Parameters
    ----------
    f : float
        Normalised resonance frequency in cycles per sample, ``0 < f <= 0.5``.
    q : float
        Damping (quality factor), ``q > 0.5`` (an underdamped resonator).
    """
    f = as_float(f, "f")
    q = as_float(q, "q")
    if not 0.0 < f <= 0.5:
        raise ValueError(f"f must be in (0, 0.5] cycles/sample, got {f}")
    if q <= 0.5:
        raise ValueError(f"q must be > 0.5, got {q}")
    w = 2.0 * math.pi * f
    sigma = w / (2.0 * q)
    wd = math.sqrt(w * w - sigma * sigma)
    a1 = -2.0 * math.exp(-sigma) * math.cos(wd)
    a2 = math.exp(-2.0 * sigma)
    return np.array([1.0 + a1 + a2, 0.0, 0.0, 1.0, a1, a2])


def bank_frequencies(n_filters: int, min_period: float, max_period: float) -> np.ndarray:
    """Frequencies ``1/max_period .. 1/min_period``, linearly spaced (one filter: ``1/max_period``)."""
    n_filters = as_int(n_filters, "n_filters", 1)
    tmin = as_float(min_period, "min_period")
    tmax = as_float(max_period, "max_period")
    if tmin < 2.0:
        raise ValueError(f"min_period must be >= 2 samples (Nyquist), got {tmin}")
    if tmax < tmin:
        raise ValueError(f"max_period ({tmax}) must be >= min_period ({tmin})")
    if n_filters == 1:
        return np.array([1.0 / tmax])
    return np.linspace(1.0 / tmax, 1.0 / tmin, n_filters)


class FilterBank:
    """A bank of K filters applied to each of ``n_channels`` predictor signals.

    Parameters
    ----------
    n_channels : int
        Number of predictor signals m.
    n_filters : int
        Number of filters K per channel.
    min_period, max_period : float
        Shortest and longest period in samples; filter frequencies are
        ``linspace(1/max_period, 1/min_period, K)``.
    q : float
        Damping of every filter (> 0.5).  With 0.51 an impulse response stays
        above 1 % of its peak for about 1.17 periods.

    See Also
    --------
    FilterBank.delay_line : taps ``x[t], x[t-1], ..., x[t-K+1]``.
    FilterBank.from_sos : any biquads, one SOS row per bank filter.
    """

    def __init__(self, n_channels: int, n_filters: int, min_period: float,
                 max_period: float, q: float = 0.51):
        n_channels = as_int(n_channels, "n_channels", 1)
        freqs = bank_frequencies(n_filters, min_period, max_period)
        q = as_float(q, "q")  # lowpass_sos checks its range
        sos = np.vstack([lowpass_sos(f, q) for f in freqs])
        self._setup(L.KIND_IIR, n_channels, sos,
                    {"type": "lowpass", "n_channels": n_channels, "n_filters": len(freqs),
                     "min_period": float(min_period), "max_period": float(max_period), "q": q})
        self._frequencies = freqs

    @classmethod
    def delay_line(cls, n_channels: int, n_taps: int) -> "FilterBank":
        """A tapped delay line: output ``k`` of a channel is its input ``k`` ticks ago."""
        n_channels = as_int(n_channels, "n_channels", 1)
        n_taps = as_int(n_taps, "n_taps", 1)
        self = cls.__new__(cls)
        self._setup(L.KIND_DELAY, n_channels, np.zeros((n_taps, 6)),
                    {"type": "delay", "n_channels": n_channels, "n_taps": n_taps})
        self._frequencies = None
        return self

    @classmethod
    def from_sos(cls, sos: Any, n_channels: int) -> "FilterBank":
        """A bank of arbitrary biquads: row ``k`` of ``sos`` (scipy layout) is filter ``k``.

        Rows are normalised so that ``a0 = 1``; a filter with a pole outside
        the unit circle is refused.
        """
        n_channels = as_int(n_channels, "n_channels", 1)
        sos = as_sos(sos, "sos")
        # Poles on the unit circle are allowed: a bank may integrate on purpose.
        for k, mag in enumerate(pole_magnitudes(sos)):
            if mag > 1.0:
                raise ValueError(f"sos row {k} is unstable (pole magnitude {mag:.6g} > 1)")
        self = cls.__new__(cls)
        self._setup(L.KIND_IIR, n_channels, sos,
                    {"type": "sos", "n_channels": n_channels, "sos": sos.tolist()})
        self._frequencies = None
        return self

    # -- internals -----------------------------------------------------------
    def _setup(self, kind: int, n_channels: int, sos: np.ndarray, config: dict) -> None:
        ints = {"kind": kind, "n_channels": n_channels, "n_filters": sos.shape[0], "size": 0}
        layout, size = L.BANK.build(ints, 0)
        layout[L.BANK_SIZE] = size
        self._layout = layout
        self._config = config
        self._owner = None
        self._bind(np.zeros(size))
        self._sos[:] = sos

    def _bind(self, state: np.ndarray) -> None:
        """Point this bank at ``state`` (its own array, or a slice of a learner's)."""
        self._state = state
        views = L.BANK.views(self._layout, state)
        self._sos, self._zi, self._out = views["coef"], views["zi"], views["out"]

    # -- public ----------------------------------------------------------------
    @property
    def n_channels(self) -> int:
        """Number of input channels m."""
        return int(self._layout[L.BANK_NCH])

    @property
    def n_filters(self) -> int:
        """Number of filters (or taps) K per channel."""
        return int(self._layout[L.BANK_NF])

    @property
    def n_outputs(self) -> int:
        """m * K, the length of ``step``'s result."""
        return self.n_channels * self.n_filters

    @property
    def kind(self) -> str:
        """``"iir"`` (biquads) or ``"delay"`` (tapped delay line)."""
        return "iir" if self._layout[L.BANK_KIND] == L.KIND_IIR else "delay"

    @property
    def sos(self) -> np.ndarray | None:
        """``(K, 6)`` coefficients in scipy's SOS layout (a copy); None for a delay line."""
        return self._sos.copy() if self.kind == "iir" else None

    @property
    def frequencies(self) -> np.ndarray | None:
        """Design frequencies in cycles/sample (None unless built from periods)."""
        return None if self._frequencies is None else self._frequencies.copy()

    @property
    def output(self) -> np.ndarray:
        """The last output (a copy)."""
        return self._out.copy()

    @property
    def kernel_args(self) -> tuple[np.ndarray, np.ndarray]:
        """``(state, layout)`` for ``rtcldl.kernels.bank_step`` / ``bank_run``."""
        return self._state, self._layout

    def step(self, x: Any) -> np.ndarray:
        """Filter one sample per channel; return the ``(m*K,)`` channel-major output."""
        x = as_float_array(x, "x", shape=(self.n_channels,))
        _k.bank_step(self._state, self._layout, x)
        return self._out.copy()

    def run(self, X: Any) -> np.ndarray:
        """Filter a ``(T, m)`` block; return ``(T, m*K)``.  State carries over."""
        X = as_float_array(X, "X", shape=(None, self.n_channels))
        Y = np.empty((X.shape[0], self.n_outputs))
        _k.bank_run(self._state, self._layout, X, Y)
        return Y

    def reset(self) -> None:
        """Zero the filter state and output."""
        self._zi[:] = 0.0
        self._out[:] = 0.0

    def _to_config(self) -> dict:
        return dict(self._config)

    @classmethod
    def _from_config(cls, config: dict) -> "FilterBank":
        kind = config.get("type")
        if kind == "lowpass":
            return cls(config["n_channels"], config["n_filters"], config["min_period"],
                       config["max_period"], config["q"])
        if kind == "delay":
            return cls.delay_line(config["n_channels"], config["n_taps"])
        if kind == "sos":
            return cls.from_sos(np.array(config["sos"]), config["n_channels"])
        raise ValueError(f"unknown filter bank type {kind!r}")

    def __repr__(self) -> str:
        return (f"FilterBank(kind={self.kind!r}, n_channels={self.n_channels}, "
                f"n_filters={self.n_filters})")
