"""Discrete-time models of the reflex loop (python-control transfer functions).

Conventions
-----------
* Every model is a SISO :class:`control.TransferFunction` with an explicit,
  positive sample time ``dt`` (seconds, or 1.0 for "one tick"); time vectors
  are ``t = n * dt``.
* The loop is the one of the paper's Fig. 1A: the plant ``Q_R`` maps the sum
  of the delayed disturbance, the reflex action ``A_R = H_R E`` and the
  predictive action ``A_P`` to the sensed state ``S_a``; ``E = S_d - S_a``.
  Hence ``E = S_d / (1 + H_R Q_R) + T_R z^-T D + T_R A_P`` with
  ``T_R = -Q_R / (1 + H_R Q_R)``; in python-control ``T_R = -feedback(Q, H)``.
* Stability is judged from the characteristic polynomial
  ``den(Q) den(H) + num(Q) num(H)`` (internal stability), not from the poles
  of a possibly cancelled ``T_R``.

The building blocks (``z_operator``, ``delay``, ``integrator``, ``as_tf``,
``tf_coefficients``) live in :mod:`rtcldl.zspace.systems` and are re-exported
here.

python-control is imported inside the functions that use it.
"""
from __future__ import annotations

import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np

from rtcldl.zspace.systems import (  # noqa: F401  (re-exported: the public building blocks)
    _check_dt,
    _control,
    as_tf,
    delay,
    integrator,
    tf_coefficients,
    z_operator,
)

# Loop signals that have a transfer function to E; names used by ``response``.
_RESPONSES = ("T_R", "disturbance", "setpoint", "action", "loop_gain", "Q_R", "H_R")


@dataclass(frozen=True)
class Stability:
    """Closed-loop poles and the verdict on (internal) stability.

    Attributes
    ----------
    poles : numpy.ndarray
        Roots of the characteristic polynomial ``den(Q)den(H) + num(Q)num(H)``.
    spectral_radius : float
        ``max |pole|`` (0 for a loop without poles, e.g. FIR).
    stable : bool
        ``spectral_radius < 1`` (all poles strictly inside the unit circle).
    margin : float
        ``1 - spectral_radius``: > 0 stable, <= 0 unstable or marginal.
    """

    poles: np.ndarray
    spectral_radius: float
    stable: bool
    margin: float


@dataclass(frozen=True)
class TimeResponse:
    """A sampled response: ``y[n]`` at ``t[n] = n * dt``."""

    t: np.ndarray
    y: np.ndarray


@dataclass(frozen=True)
class FrequencyResponse:
    """``H(e^{j omega dt})``: magnitude (absolute), phase (rad, unwrapped)."""

    omega: np.ndarray
    magnitude: np.ndarray
    phase: np.ndarray

    @property
    def magnitude_db(self) -> np.ndarray:
        """Magnitude in dB (``20 log10 |H|``)."""
        with np.errstate(divide="ignore"):
            return 20.0 * np.log10(self.magnitude)


def time_response(sys: Any, n: int, kind: str = "impulse") -> TimeResponse:
    """Unit-pulse (``kind="impulse"``) or unit-step response of ``sys`` over
    ``n`` samples, computed with ``control.forced_response``."""
    ct = _control()
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 1:
        raise ValueError(f"n must be a positive integer number of samples, got {n!r}")
    if kind not in ("impulse", "step"):
        raise ValueError(f"kind must be 'impulse' or 'step', got {kind!r}")
    dt = float(sys.dt)
    t = np.arange(int(n)) * dt
    u = np.zeros(int(n)) if kind == "impulse" else np.ones(int(n))
    if kind == "impulse":
        u[0] = 1.0  # a unit pulse: the discrete impulse
    y = np.asarray(ct.forced_response(sys, t, u).outputs, dtype=float).reshape(-1)
    return TimeResponse(t=t, y=y)


def frequency_response(sys: Any, omega: np.ndarray | None = None, n: int = 512) -> FrequencyResponse:
    """Evaluate ``sys`` on the unit circle, ``z = exp(j omega dt)``.

    ``omega`` (rad/s) defaults to ``n`` log-spaced points up to Nyquist
    ``pi/dt``.
    """
    dt = float(sys.dt)
    if omega is None:
        omega = np.logspace(np.log10(np.pi / dt) - 3.0, np.log10(np.pi / dt), int(n))
    omega = np.asarray(omega, dtype=float).reshape(-1)
    if omega.size == 0 or not np.all(np.isfinite(omega)) or np.any(omega < 0):
        raise ValueError("omega must be a non-empty array of finite frequencies >= 0")
    b, a = tf_coefficients(sys)
    zinv = np.exp(-1j * omega * dt)
    # Polynomials in z^-1, evaluated directly (avoids python-control's squeeze rules).
    h = np.polyval(b[::-1], zinv) / np.polyval(a[::-1], zinv)
    return FrequencyResponse(omega=omega, magnitude=np.abs(h), phase=np.unwrap(np.angle(h)))


class ReflexLoop:
    """The reflex loop of closed-loop deep learning in z-space.

    Parameters
    ----------
    q_r : transfer function, (num, den) or float
        The reflex environment: from the loop input (disturbance + reflex
        action + predictive action) to the sensed state ``S_a``.
    h_r : transfer function, (num, den) or float
        The reflex controller ``A_R = H_R E`` (e.g. a P gain).
    T : int
        Delay of the disturbance at the reflex input, in ticks (``D z^-T``).
    dt : float, optional
        Sample time; taken from ``q_r`` if it is a discrete LTI system.

    Notes
    -----
    The time-domain loop is causal only if the loop gain ``H_R Q_R`` is
    strictly proper (at least one tick of delay round the loop);
    ``1 + H_R Q_R`` must not vanish at ``z = inf`` (well-posedness) or a
    ``ValueError`` is raised.

    Examples
    --------
    >>> from rtcldl.zspace import ReflexLoop, integrator
    >>> loop = ReflexLoop(integrator(delay=1), 0.5, T=3)
    >>> loop.stability().stable
    True
    """

    def __init__(self, q_r: Any, h_r: Any, T: int = 0, dt: float | None = None):
        ct = _control()
        if dt is None and isinstance(q_r, (ct.TransferFunction, ct.StateSpace)):
            qdt = q_r.dt
            # dt may be None (continuous), True (unspecified) or a number; 1.0 == True, so test the type.
            if qdt is not None and not isinstance(qdt, bool) and qdt > 0:
                dt = float(qdt)
        if dt is None:
            raise ValueError("dt is required unless q_r is a discrete system with a numeric dt")
        self.dt = _check_dt(dt)
        self.q_r = as_tf(q_r, self.dt, "q_r")
        self.h_r = as_tf(h_r, self.dt, "h_r")
        if isinstance(T, bool) or not isinstance(T, numbers.Integral):
            raise TypeError(f"T must be an integer number of ticks, got {T!r}")
        if T < 0:
            raise ValueError(f"T must be >= 0, got {T}")
        self.T = int(T)
        bq, aq = tf_coefficients(self.q_r)
        bh, ah = tf_coefficients(self.h_r)
        if np.isclose(1.0 + bq[0] * bh[0], 0.0, atol=1e-14):
            raise ValueError("the loop is ill-posed: 1 + H_R Q_R vanishes at z = inf")

    # -- transfer functions -------------------------------------------------
    @property
    def loop_gain(self):
        """Open-loop gain ``H_R Q_R``."""
        return self._minreal(self.h_r * self.q_r)

    @property
    def T_R(self):
        """Reflex-loop transfer function ``T_R = dE/dA_P = -Q_R / (1 + H_R Q_R)``."""
        return self._minreal(-_control().feedback(self.q_r, self.h_r))

    @property
    def sensitivity(self):
        """``E/S_d = 1 / (1 + H_R Q_R)``."""
        ct = _control()
        one = ct.tf([1.0], [1.0], dt=self.dt)
        return self._minreal(ct.feedback(one, self.loop_gain))

    @property
    def error_from_disturbance(self):
        """``E/D = T_R z^-T``: the disturbance reaches the reflex ``T`` ticks late."""
        return self._minreal(self.T_R * delay(self.T, self.dt))

    @property
    def error_from_action(self):
        """``E/A_P = T_R``."""
        return self.T_R

    def response(self, which: str = "T_R"):
        """The transfer function named ``which``: one of ``"T_R"``,
        ``"disturbance"``, ``"setpoint"``, ``"action"``, ``"loop_gain"``,
        ``"Q_R"``, ``"H_R"``."""
        table = {
            "T_R": lambda: self.T_R,
            "action": lambda: self.error_from_action,
            "disturbance": lambda: self.error_from_disturbance,
            "setpoint": lambda: self.sensitivity,
            "loop_gain": lambda: self.loop_gain,
            "Q_R": lambda: self.q_r,
            "H_R": lambda: self.h_r,
        }
        if which not in table:
            raise ValueError(f"which must be one of {_RESPONSES}, got {which!r}")
        return table[which]()

    @staticmethod
    def _minreal(sys):
        # Hand algebra on transfer functions leaves cancelling pole/zero pairs.
        return _control().minreal(sys, verbose=False)

    # -- analysis -----------------------------------------------------------
    def characteristic_polynomial(self) -> np.ndarray:
        """``den(Q)den(H) + num(Q)num(H)`` in descending powers of ``z``."""
        nq, dq = np.asarray(self.q_r.num[0][0], float), np.asarray(self.q_r.den[0][0], float)
        nh, dh = np.asarray(self.h_r.num[0][0], float), np.asarray(self.h_r.den[0][0], float)
        return np.trim_zeros(np.polyadd(np.polymul(dq, dh), np.polymul(nq, nh)), "f")

    def stability(self) -> Stability:
        """Closed-loop poles and internal stability (all poles inside |z| < 1)."""
        poles = np.roots(self.characteristic_polynomial())
        # Poles at z = 0 from pure delays are exactly representable; keep them.
        radius = float(np.max(np.abs(poles))) if poles.size else 0.0
        return Stability(poles=poles, spectral_radius=radius, stable=bool(radius < 1.0), margin=1.0 - radius)

    def poles(self) -> np.ndarray:
        """Closed-loop poles (see :meth:`stability`)."""
        return self.stability().poles

    def dc_gain(self, which: str = "T_R") -> float:
        """Gain at ``z = 1`` of the response ``which`` (inf for a pole at 1)."""
        b, a = tf_coefficients(self.response(which))
        den = float(np.sum(a))
        num = float(np.sum(b))
        if abs(den) < 1e-14 * max(1.0, float(np.sum(np.abs(a)))):
            return float(np.copysign(np.inf, num)) if num != 0 else float("nan")
        return num / den

    def impulse_response(self, n: int, which: str = "T_R") -> TimeResponse:
        """Unit-pulse response of ``which`` over ``n`` ticks."""
        return time_response(self.response(which), n, "impulse")

    def step_response(self, n: int, which: str = "T_R") -> TimeResponse:
        """Unit-step response of ``which`` over ``n`` ticks."""
        return time_response(self.response(which), n, "step")

    def frequency_response(self, omega: np.ndarray | None = None, which: str = "T_R",
                           n: int = 512) -> FrequencyResponse:
        """Frequency response of ``which`` (``omega`` in rad/s up to ``pi/dt``)."""
        return frequency_response(self.response(which), omega, n)

    def closed_loop_error(self, d: Any, a_p: Any, s_d: Any = 0.0) -> TimeResponse:
        """E from eq. 1 by python-control's ``forced_response``.

        ``E = S_d/(1 + H_R Q_R) + T_R z^-T D + T_R A_P``, zero initial state.

        Parameters
        ----------
        d, a_p : array_like
            Disturbance and predictive action, one value per tick (same length).
        s_d : array_like or float
            Desired state (scalar broadcast).
        """
        ct = _control()
        d = _signal(d, "d")
        a_p = _signal(a_p, "a_p", d.size)
        s_d = _signal(np.broadcast_to(np.asarray(s_d, dtype=float), d.shape), "s_d", d.size)
        t = np.arange(d.size) * self.dt
        e = np.zeros(d.size)
        for sys, u in ((self.sensitivity, s_d), (self.error_from_disturbance, d), (self.T_R, a_p)):
            if np.any(u):
                e += np.asarray(ct.forced_response(sys, t, u).outputs, dtype=float).reshape(-1)
        return TimeResponse(t=t, y=e)

    def __repr__(self) -> str:
        s = self.stability()
        return f"ReflexLoop(T={self.T}, dt={self.dt}, stable={s.stable}, spectral_radius={s.spectral_radius:.4g})"


def _signal(x: Any, name: str, n: int | None = None) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D signal, got shape {arr.shape}")
    if n is not None and arr.size != n:
        raise ValueError(f"{name} must have {n} samples, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return np.ascontiguousarray(arr)
