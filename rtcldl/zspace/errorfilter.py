"""A causal IIR error filter that models the reflex-loop transfer function T_R.

The paper sets ``T_R = 1`` and feeds the raw closed-loop error ``E`` to the
network. :class:`rtcldl.ClosedLoopLearner` can instead filter ``E`` with a
causal IIR filter before back-propagating it (``error_filter=``); this module
designs that filter from a python-control model of the loop, so that learning
with the loop's real dynamics can be compared with ``T_R = 1``.

Sign and normalisation (the contract of :func:`design_error_filter`)
---------------------------------------------------------------------
* rtcldl's update is ``W += eta * delta (x) Lambda`` with ``delta = e f'``: it
  moves ``A_P`` *in the direction of* ``e``. Descending ``C = E^2`` needs
  ``dW ~ -E * T_R * dA_P/dW``, so the filter models **-T_R**, not T_R. For a
  plant with positive DC gain, ``-T_R(1) > 0``: the paper's "``T_R = 1``" with
  rtcldl's ``+`` sign is the special case ``F = 1`` of this filter.
* The pure delay ``z^-d`` of ``-T_R`` is removed by default: a causal filter on
  ``E`` can only add delay, while the gradient needs the error ``d`` ticks
  *after* the activations that caused it; that alignment is left to the
  learner's ``lag`` and to the filter bank, exactly as with ``T_R = 1``.
* ``normalise="dc"`` (default) divides by ``|F(1)|`` so that a slowly varying
  error passes with unit gain and the sign of ``-T_R(1)``: the learning rate
  means the same as with ``T_R = 1``. ``"none"`` keeps the true gain of
  ``-T_R`` (the exact gradient scale); ``"peak"`` divides by ``max |F|`` on the
  unit circle.

Phase behaviour (why this filter is not the gradient)
----------------------------------------------------
The gradient of ``sum E_t^2`` is ``sum_t E_t (T_R * dA_P/dw)_t``: in the
frequency domain it weights the cross-spectrum of ``E`` and ``dA_P/dw`` with
``conj(T_R)``. Filtering ``E`` causally with ``F ~ -T_R`` weights it with
``F`` itself, so the filter *adds* the closed-loop phase lag instead of
removing it: the update is a descent direction only where the phase of
``-T_R`` (plus the lag) stays small over the filter bank's passband, and
``rtcldl analyse`` (row 4) finds it ascending in about one loop in ten of its
sweep, as often as ``T_R = 1``. To follow the true gradient use
``ClosedLoopLearner(bank, net, loop_response=rtcldl.zspace.loop_response(loop))``
(the delayed adjoint: the regressor, not the error, goes through ``T_R``).
The filter is kept for comparison with earlier results.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from rtcldl.zspace.models import ReflexLoop, TimeResponse
from rtcldl.zspace.systems import _check_dt, tf_coefficients

_NORMALISATIONS = ("dc", "none", "peak")


@dataclass(frozen=True)
class ErrorFilter:
    """A causal, stable IIR error filter ``e = F * E``.

    Attributes
    ----------
    b, a : numpy.ndarray
        Coefficients in powers of ``z^-1`` (``a[0] = 1``), the layout of
        ``scipy.signal.lfilter``; pass ``(b, a)`` or :attr:`sos` to
        ``ClosedLoopLearner(error_filter=...)``.
    sos : numpy.ndarray
        The same filter as second-order sections ``(n, 6)``, scipy layout.
    delay_removed : int
        Ticks of pure delay stripped from ``-T_R``.
    scale : float
        ``F = -T_R * z^delay_removed / scale`` (``scale > 0``).
    dt : float
        Sample time of the model it was designed from.
    normalise : str
        The normalisation used (``"dc"``, ``"none"`` or ``"peak"``).
    """

    b: np.ndarray
    a: np.ndarray
    sos: np.ndarray
    delay_removed: int
    scale: float
    dt: float
    normalise: str

    def apply(self, e: Any) -> np.ndarray:
        """Filter a whole error sequence from zero state (``scipy.signal.sosfilt``)."""
        from scipy.signal import sosfilt

        x = np.asarray(e, dtype=float)
        if x.ndim != 1:
            raise ValueError(f"e must be a 1-D signal, got shape {x.shape}")
        return sosfilt(self.sos, x)

    def impulse_response(self, n: int) -> TimeResponse:
        """The filter's response to a unit pulse over ``n`` ticks."""
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        u = np.zeros(int(n))
        u[0] = 1.0
        return TimeResponse(t=np.arange(int(n)) * self.dt, y=self.apply(u))

    @property
    def dc_gain(self) -> float:
        """``F(1)``."""
        return float(np.sum(self.b) / np.sum(self.a))

    def as_tf(self):
        """The filter as a python-control transfer function (sample time ``dt``)."""
        import control

        # b, a are in z^-1; pad b to the length of a so both read as polynomials in z.
        n = max(self.b.size, self.a.size)
        num = np.r_[self.b, np.zeros(n - self.b.size)]
        den = np.r_[self.a, np.zeros(n - self.a.size)]
        return control.minreal(control.tf(num, den, dt=self.dt), verbose=False)


def design_error_filter(model: Any, normalise: str = "dc", strip_delay: bool = True) -> ErrorFilter:
    """Design the error filter ``F ~ -T_R`` for ``ClosedLoopLearner``.

    Parameters
    ----------
    model : ReflexLoop or control.TransferFunction
        The loop (its ``T_R`` is used) or a model of ``T_R`` itself.
    normalise : {"dc", "none", "peak"}
        Scale of the filter (see the module notes): ``"dc"`` makes
        ``|F(1)| = 1``.
    strip_delay : bool
        Remove the leading pure delay of ``-T_R`` (default ``True``).

    Returns
    -------
    ErrorFilter

    Raises
    ------
    ValueError
        If the model is unstable or marginally stable (its filter would
        diverge), zero, or has no finite non-zero DC gain under
        ``normalise="dc"``.
    """
    import control
    from scipy.signal import tf2sos

    if normalise not in _NORMALISATIONS:
        raise ValueError(f"normalise must be one of {_NORMALISATIONS}, got {normalise!r}")
    if not isinstance(strip_delay, (bool, np.bool_)):
        raise TypeError(f"strip_delay must be a bool, got {strip_delay!r}")
    if isinstance(model, ReflexLoop):
        if not model.stability().stable:
            raise ValueError("model: the reflex loop is not stable, so T_R has no causal stable realisation")
        t_r = model.T_R
    elif isinstance(model, control.TransferFunction):
        t_r = model
    else:
        raise TypeError(f"model must be a ReflexLoop or a python-control TransferFunction, got {type(model).__name__}")
    dt = _check_dt(t_r.dt, "model.dt") if t_r.dt is not True else 1.0
    b, a = tf_coefficients(control.minreal(t_r, verbose=False))
    b = -b  # model -T_R: rtcldl's update moves A_P towards +e
    if not np.any(b):
        raise ValueError("model: T_R is identically zero")
    poles = np.roots(a) if a.size > 1 else np.zeros(0)
    if poles.size and np.max(np.abs(poles)) >= 1.0:
        raise ValueError(f"model: T_R has poles on or outside the unit circle (max |p| = {np.max(np.abs(poles)):.6g})")
    lead = int(np.argmax(np.abs(b) > 0))
    delay_removed = 0
    if strip_delay and lead > 0:
        b = b[lead:]
        delay_removed = lead
    if normalise == "dc":
        dc = float(np.sum(b) / np.sum(a))
        if not np.isfinite(dc) or abs(dc) < 1e-12:
            raise ValueError("model: -T_R has no finite non-zero DC gain; use normalise='peak' or 'none'")
        scale = abs(dc)
    elif normalise == "peak":
        w = np.linspace(0.0, np.pi, 2049)
        zinv = np.exp(-1j * w)
        scale = float(np.max(np.abs(np.polyval(b[::-1], zinv) / np.polyval(a[::-1], zinv))))
    else:
        scale = 1.0
    b = b / scale
    sos = _to_sos(b, a, tf2sos)
    return ErrorFilter(
        b=np.ascontiguousarray(np.trim_zeros(b, "b") if np.any(b) else b),
        a=np.ascontiguousarray(np.trim_zeros(a, "b")),
        sos=np.ascontiguousarray(sos, dtype=float),
        delay_removed=delay_removed,
        scale=float(scale),
        dt=dt,
        normalise=normalise,
    )


def _to_sos(b: np.ndarray, a: np.ndarray, tf2sos) -> np.ndarray:
    """SOS of ``b/a`` (powers of z^-1) that keeps a leading delay.

    ``scipy.signal.tf2sos`` reads leading zeros of ``b`` as a lower-degree
    polynomial and drops them, so the delay gets its own sections.
    """
    lead = int(np.argmax(np.abs(b) > 0))
    core = b[lead:]
    n = max(core.size, a.size)
    bp, ap = np.r_[core, np.zeros(n - core.size)], np.r_[a, np.zeros(n - a.size)]
    sos = tf2sos(bp, ap) if n > 1 else np.array([[bp[0] / ap[0], 0.0, 0.0, 1.0, 0.0, 0.0]])
    delays = []
    while lead > 0:
        step = min(2, lead)  # z^-1 -> [0,1,0], z^-2 -> [0,0,1]
        num = np.zeros(3)
        num[step] = 1.0
        delays.append(np.r_[num, 1.0, 0.0, 0.0])
        lead -= step
    return np.vstack([sos] + delays) if delays else sos
