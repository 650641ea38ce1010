"""The simulated line follower's reflex loop, linearised around driving straight.

Derivation (every number is read from the simulation's ``SimConfig``)
--------------------------------------------------------------------
Signals, in the simulation's units (cm, s; see ``rtcldl.sim.config``):

* loop input ``x`` = the half steering difference ``(V_R - V_L)/2`` in cm/s.
  The wheels get ``V_R,L = V0 +/- (alpha E + beta A_P)``, so the reflex action
  is ``A_R = H_R E`` with ``H_R = alpha`` and the network's action enters the
  loop as ``beta * A_P``.
* heading error ``psi`` (rad) and lateral offset ``y`` (cm, positive: robot to
  the left of the line). The differential drive gives
  ``psi' = (V_R - V_L)/b = 2 x / b`` (``b`` = wheel base) and
  ``y' = V0 sin(psi) ~ V0 psi``.
* the error sensors sit ``L = error_ahead`` in front of the axle, so they see
  the line at offset ``y + L psi``; linearised, ``E = -k_E (y + L psi)`` with
  ``k_E`` the slope of ``G_L - G_R`` (per cm) at the centre. Hence the sensed
  state is ``S_a = k_E (y + L psi)`` and ``E = S_d - S_a`` with ``S_d = 0``.

In Laplace terms ``Q_R(s) = k_E (2/b) (L s + V0) / s^2``: a double integrator
with a zero from the sensor's lead. The simulation holds the wheel speeds for
one step of ``dt`` and integrates the unicycle exactly, which is a zero-order
hold, so the discrete ``Q_R(z)`` is the ZOH discretisation at ``dt``
(strictly proper: the speeds chosen at tick ``t`` change ``E`` from ``t+1``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from rtcldl.zspace.models import ReflexLoop

_REQUIRED = ("dt", "v0", "alpha", "beta", "wheel_base", "error_ahead", "error_half_spacing")


def error_slope_from_config(config: Any) -> tuple[float, str]:
    """Slope ``k_E = -d(G_L - G_R)/dy`` at ``y = 0`` (per cm), and its source.

    Uses ``config.error_slope()`` when the simulation provides it (measured on
    the simulation's own raster). Otherwise the continuum model of the
    simulation's sensor: a line of width ``line_width`` blurred by
    ``blur_sigma`` and seen through a Gaussian footprint ``sensor_sigma``, so
    the darkness profile is ``g [Phi((u + w/2)/s) - Phi((u - w/2)/s)]`` with
    ``s^2 = blur_sigma^2 + sensor_sigma^2`` and ``g = error_gain``, and
    ``k_E = 2 |profile'(error_half_spacing)|``.
    """
    if hasattr(config, "error_slope") and callable(config.error_slope):
        k = float(config.error_slope())
        source = "SimConfig.error_slope()"
    else:
        for name in ("line_width", "blur_sigma", "sensor_sigma", "error_gain"):
            if not hasattr(config, name):
                raise TypeError(f"config has no error_slope() and no {name!r} for the sensor model")
        s = math.hypot(float(config.blur_sigma), float(config.sensor_sigma))
        w2 = 0.5 * float(config.line_width)
        h = float(config.error_half_spacing)
        phi = lambda u: math.exp(-0.5 * u * u) / math.sqrt(2.0 * math.pi)  # noqa: E731
        slope = float(config.error_gain) / s * (phi((h + w2) / s) - phi((h - w2) / s))
        k = 2.0 * abs(slope)
        source = "continuum sensor model (line_width, blur_sigma, sensor_sigma, error_gain)"
    if not math.isfinite(k) or k <= 0.0:
        raise ValueError(f"error slope must be finite and > 0, got {k!r}")
    return k, source


@dataclass(frozen=True)
class LineFollowerModel:
    """The line follower's linearised reflex loop.

    Attributes
    ----------
    loop : ReflexLoop
        ``Q_R`` (half steering difference, cm/s -> sensed state) with
        ``H_R = alpha``, at the simulation's ``dt``.
    beta : float
        Gain from the network's action to the loop input (cm/s per unit A_P).
    k_e : float
        Error slope (per cm); ``k_e_source`` says where it came from.
    lead : float
        Error-sensor distance ahead of the axle (cm).
    v0, wheel_base, dt : float
        Copied from the configuration for reference.
    """

    loop: ReflexLoop
    beta: float
    k_e: float
    k_e_source: str
    lead: float
    v0: float
    wheel_base: float
    dt: float

    @property
    def q_r(self):
        """``Q_R(z)``."""
        return self.loop.q_r

    @property
    def h_r(self):
        """``H_R = alpha``."""
        return self.loop.h_r

    @property
    def T_R(self):
        """``T_R = dE/dx`` (per cm/s of half steering difference)."""
        return self.loop.T_R

    @property
    def T_R_action(self):
        """``dE/dA_P = beta * T_R``: the reflex-loop TF seen by the network's output."""
        return self.loop.T_R * self.beta

    def preview_ticks(self, ahead: float) -> float:
        """Ticks between a predictor ``ahead`` cm in front of the axle and the error sensors."""
        return (float(ahead) - self.lead) / (self.v0 * self.dt)


def line_follower_loop(config: Any, T: int = 0) -> LineFollowerModel:
    """Derive the line follower's ``Q_R``, ``H_R`` and ``T_R`` from its configuration.

    Parameters
    ----------
    config : rtcldl.sim.config.SimConfig (or any object with its fields)
        Read: ``dt, v0, alpha, beta, wheel_base, error_ahead,
        error_half_spacing`` and the sensor model (see
        :func:`error_slope_from_config`).
    T : int
        Disturbance delay for the returned :class:`ReflexLoop` (ticks).

    Returns
    -------
    LineFollowerModel
    """
    import control

    for name in _REQUIRED:
        if not hasattr(config, name):
            raise TypeError(f"config must provide {name!r} (a SimConfig)")
    dt = float(config.dt)
    v0 = float(config.v0)
    b = float(config.wheel_base)
    lead = float(config.error_ahead)
    if not all(math.isfinite(v) and v > 0 for v in (dt, v0, b, lead)):
        raise ValueError("config: dt, v0, wheel_base and error_ahead must be finite and > 0")
    k_e, source = error_slope_from_config(config)
    # States [psi, y]; input x = (V_R - V_L)/2; output S_a = k_E (y + L psi).
    a = np.array([[0.0, 0.0], [v0, 0.0]])
    bm = np.array([[2.0 / b], [0.0]])
    c = np.array([[k_e * lead, k_e]])
    cont = control.ss(a, bm, c, np.zeros((1, 1)))
    q_r = control.minreal(control.ss2tf(control.c2d(cont, dt, method="zoh")), verbose=False)
    loop = ReflexLoop(q_r, float(config.alpha), T=T, dt=dt)
    return LineFollowerModel(loop=loop, beta=float(config.beta), k_e=k_e, k_e_source=source,
                             lead=lead, v0=v0, wheel_base=b, dt=dt)
