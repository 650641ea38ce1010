"""Non-predictive baselines: a discrete PID on the error ``E`` alone.

The steering of a trial is ``u = alpha * r_t + beta * A_P(t)`` (wheels
``V0 -/+ u``).  The paper's reflex is ``r_t = E_t``; :class:`PID` makes it

``r_t = kp * E_t + ki * I_t + kd * D_t``, with ``I_t = dt * sum_{k <= t} E_k``
(rectangular, the current sample included) and ``D_t = (E_t - E_(t-1)) / dt``,
``D_0 = 0`` (no derivative kick from the state before the trial).

It sees no look-ahead sensor, so it can only react: it is the baseline that
the learnt *predictive* action has to beat.  ``PID(1, 0, 0)`` is the reflex
(bit for bit: ``1 * E + 0 + 0 = E``).
"""
from __future__ import annotations

import math

__all__ = ["PID"]


def _gain(name: str, v: object) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise TypeError(f"{name} must be a real number, got {type(v).__name__}")
    f = float(v)
    if not math.isfinite(f):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return f


class PID:
    """A discrete PID on ``E`` (see the module docstring).

    Parameters
    ----------
    kp, ki, kd : float
        Proportional, integral (per s) and derivative (s) gains, in units of the
        reflex gain ``alpha``: ``kp = 1, ki = kd = 0`` is the paper's reflex.
    dt : float
        Tick period (s), ``SimConfig.dt``.
    """

    def __init__(self, kp: float = 1.0, ki: float = 0.0, kd: float = 0.0, dt: float = 0.05) -> None:
        self.kp, self.ki, self.kd = _gain("kp", kp), _gain("ki", ki), _gain("kd", kd)
        self.dt = _gain("dt", dt)
        if self.dt <= 0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        self.reset()

    def reset(self) -> None:
        """Clear the integral and the previous error."""
        self.integral = 0.0
        self._prev: float | None = None

    def step(self, error: float) -> float:
        """One tick: the steering ``r_t`` (in units of ``E``) for error ``E_t``."""
        e = float(error)
        self.integral += e * self.dt
        d = 0.0 if self._prev is None else (e - self._prev) / self.dt
        self._prev = e
        return self.kp * e + self.ki * self.integral + self.kd * d

    def __repr__(self) -> str:
        return f"PID(kp={self.kp:g}, ki={self.ki:g}, kd={self.kd:g}, dt={self.dt:g})"
