"""Building blocks: discrete transfer functions with an explicit sample time.

``z_operator``, ``delay``, ``integrator`` build the usual pieces of a reflex
loop; ``as_tf`` turns gains, ``(num, den)`` pairs and python-control systems
into a discrete SISO transfer function; ``tf_coefficients`` gives the
``scipy.signal.lfilter`` layout. python-control is imported inside the
functions.
"""
from __future__ import annotations

import numbers
from typing import Any

import numpy as np

from rtcldl._checks import as_float, as_int


def _control():
    import control  # lazy: ~1 s import, kept out of ``import rtcldl``

    return control


def _check_dt(dt: Any, name: str = "dt") -> float:
    dt = as_float(dt, name)
    if dt <= 0.0:
        raise ValueError(f"{name} must be a positive finite sample time, got {dt!r}")
    return dt


def z_operator(dt: float = 1.0):
    """The shift operator ``z`` as a discrete transfer function.

    Parameters
    ----------
    dt : float
        Sample time (> 0).

    Returns
    -------
    control.TransferFunction
        ``z = tf([1, 0], [1], dt)``; ``1/z`` is a one-tick delay.
    """
    ct = _control()
    return ct.tf([1.0, 0.0], [1.0], dt=_check_dt(dt))


def delay(n: int, dt: float = 1.0, gain: float = 1.0):
    """A pure delay ``gain * z^-n``.

    Parameters
    ----------
    n : int
        Delay in ticks (>= 0).
    dt : float
        Sample time (> 0).
    gain : float
        Static gain.

    Returns
    -------
    control.TransferFunction
    """
    n = as_int(n, "n (a causal delay in ticks)", 0)
    gain = _check_gain(gain, "gain")
    den = np.zeros(int(n) + 1)
    den[0] = 1.0
    return _control().tf([gain], den, dt=_check_dt(dt))


def integrator(delay: int = 1, gain: float = 1.0, dt: float = 1.0):
    """An accumulator with a delay: ``y[t] = y[t-1] + gain * x[t-delay]``.

    Its transfer function is ``gain * z^-delay / (1 - z^-1)``; with
    ``delay = 1`` this is ``gain / (z - 1)`` (forward Euler). ``gain`` may
    carry a ``dt`` factor if the accumulator models a continuous integrator.

    Parameters
    ----------
    delay : int
        Input delay in ticks (>= 0; >= 1 makes it strictly proper).
    gain : float
        Gain per tick.
    dt : float
        Sample time (> 0).

    Returns
    -------
    control.TransferFunction
    """
    delay = as_int(delay, "delay (in ticks)", 0)
    gain = _check_gain(gain, "gain")
    # gain z^-d / (1 - z^-1) = gain z / (z^d (z - 1)); keep it as polynomials in z.
    den = np.polymul([1.0, -1.0], np.r_[1.0, np.zeros(int(delay))])
    num = np.r_[gain, 0.0]
    ct = _control()
    return ct.minreal(ct.tf(num, den, dt=_check_dt(dt)), verbose=False)


def _check_gain(g: Any, name: str) -> float:
    return as_float(g, name)


def as_tf(sys: Any, dt: float | None = None, name: str = "sys"):
    """Convert a gain, a python-control LTI system or a ``(num, den)`` pair to a
    discrete SISO transfer function with sample time ``dt``.

    Parameters
    ----------
    sys : float, control.TransferFunction, control.StateSpace or tuple
        A real number is a static gain; ``(num, den)`` are coefficient
        sequences in descending powers of ``z``.
    dt : float, optional
        Required sample time. If ``sys`` is an LTI system with a numeric
        ``dt`` the two must agree.
    name : str
        Argument name used in error messages.

    Returns
    -------
    control.TransferFunction
    """
    ct = _control()
    if isinstance(sys, numbers.Real) and not isinstance(sys, bool):
        if dt is None:
            raise ValueError(f"{name}: a static gain needs an explicit dt")
        return ct.tf([_check_gain(sys, name)], [1.0], dt=_check_dt(dt))
    if isinstance(sys, tuple) and len(sys) == 2:
        if dt is None:
            raise ValueError(f"{name}: a (num, den) pair needs an explicit dt")
        num = np.atleast_1d(np.asarray(sys[0], dtype=float))
        den = np.atleast_1d(np.asarray(sys[1], dtype=float))
        if num.ndim != 1 or den.ndim != 1 or not np.all(np.isfinite(num)) or not np.all(np.isfinite(den)):
            raise ValueError(f"{name}: num and den must be finite 1-D coefficient arrays")
        if not np.any(den):
            raise ValueError(f"{name}: den must not be all zeros")
        return ct.tf(num, den, dt=_check_dt(dt))
    if isinstance(sys, ct.StateSpace):
        sys = ct.ss2tf(sys)
    if not isinstance(sys, ct.TransferFunction):
        raise TypeError(
            f"{name} must be a real gain, a (num, den) pair or a python-control "
            f"TransferFunction/StateSpace, got {type(sys).__name__}"
        )
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise ValueError(f"{name} must be SISO, got {sys.noutputs}x{sys.ninputs}")
    sdt = sys.dt
    if sdt is None or sdt is False or sdt == 0:
        raise ValueError(f"{name} must be a discrete-time system (dt > 0); discretise it first")
    if sdt is True:  # unspecified discrete time: adopt the requested dt
        if dt is None:
            raise ValueError(f"{name} has dt=True (unspecified); pass an explicit dt")
        return ct.tf(sys.num[0][0], sys.den[0][0], dt=_check_dt(dt))
    sdt = _check_dt(sdt, f"{name}.dt")
    if dt is not None and not np.isclose(sdt, _check_dt(dt), rtol=1e-12, atol=0.0):
        raise ValueError(f"{name}.dt = {sdt} does not match dt = {dt}")
    return sys


def tf_coefficients(sys: Any) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients ``(b, a)`` of a discrete SISO TF in powers of ``z^-1``,
    normalised to ``a[0] = 1`` — the layout of ``scipy.signal.lfilter``.

    Leading zeros of ``b`` are the pure delay. Raises ``ValueError`` for an
    improper (non-causal) system.
    """
    ct = _control()
    if not isinstance(sys, ct.TransferFunction):
        raise TypeError(f"sys must be a python-control TransferFunction, got {type(sys).__name__}")
    num = np.trim_zeros(np.asarray(sys.num[0][0], dtype=float), "f")
    den = np.trim_zeros(np.asarray(sys.den[0][0], dtype=float), "f")
    if num.size == 0:
        num = np.zeros(1)
    if num.size > den.size:
        raise ValueError("sys is improper (more zeros than poles): not causal")
    # Dividing num and den by z^n (n = deg den) pads num with deg(den)-deg(num) leading zeros.
    b = np.r_[np.zeros(den.size - num.size), num] / den[0]
    a = den / den[0]
    return b, a
