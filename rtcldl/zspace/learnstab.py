"""When the T_R = 1 rule learns: the filtered-x phase condition and a learning-rate bound.

With ``T_R = 1`` and ``lag`` ticks between a forward pass and the error it is
learnt from, a linear-in-parameters learner (the last layer of any network,
or a one-layer net over the filter bank) updates ``w += eta E_t u(t-lag)``
while ``E_t = E0_t + sum_k h_k w.u(t-k)`` (``h`` the impulse response of
``T_R``). Averaged over the data (``eta`` small) the weights follow

    w <- w + eta (r + M w),     M = E[u(t-lag) v(t)^T],  v(t) = sum_k h_k u(t-k)

so learning converges iff every eigenvalue ``lambda`` of ``M`` has
``|1 + eta lambda| < 1``: ``Re lambda < 0`` (a sign condition, independent of
``eta``) and ``eta < eta_max = min(-2 Re lambda / |lambda|^2)``.

For a signal ``z = x.u`` with spectrum ``S_z``, ``x^T M x = int S_z(w)
Re[T_R(e^{jw}) e^{jw lag}] dw / 2 pi``: if the phase of ``-T_R(e^{jw})``
stays within +-90 deg of the lag's ``e^{-jw lag}`` at every frequency where the
filter bank passes signal, the symmetric part of ``M`` is negative definite
and the sign condition holds for any input (the filtered-x phase condition).
Outside the passband the phase does not matter; where it is violated inside,
some inputs make the rule climb the cost.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from rtcldl.zspace.models import frequency_response


@dataclass(frozen=True)
class PhaseCondition:
    """The filtered-x phase condition of the T_R = 1 rule over a frequency grid.

    Attributes
    ----------
    omega : numpy.ndarray
        Frequencies (rad/sample, 0..pi).
    phase_deg : numpy.ndarray
        ``angle(-T_R(e^{jw}) e^{jw lag})`` in degrees, wrapped to (-180, 180].
    passband : numpy.ndarray of bool
        Where the bank passes signal (power within ``level_db`` of its peak).
    holds : bool
        ``|phase| < 90`` everywhere in the passband.
    worst_deg : float
        Largest ``|phase|`` in the passband.
    """

    omega: np.ndarray
    phase_deg: np.ndarray
    passband: np.ndarray
    holds: bool
    worst_deg: float


def bank_power(sos: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """``sum_k |F_k(e^{jw})|^2`` of a filter bank given as SOS rows ``(K, 6)`` (one section per filter)."""
    sos = np.atleast_2d(np.asarray(sos, dtype=float))
    zi = np.exp(-1j * np.asarray(omega, dtype=float))
    p = np.zeros(zi.shape)
    for row in sos:
        num = row[0] + row[1] * zi + row[2] * zi ** 2
        den = row[3] + row[4] * zi + row[5] * zi ** 2
        p += np.abs(num / den) ** 2
    return p


def phase_condition(loop: Any, bank_sos: np.ndarray | None = None, lag: int = 1, n: int = 1024,
                    level_db: float = -20.0) -> PhaseCondition:
    """Evaluate the phase condition of the T_R = 1 rule for ``loop`` (a ReflexLoop or T_R itself).

    Parameters
    ----------
    loop : ReflexLoop or control.TransferFunction
    bank_sos : (K, 6) array, optional
        The filter bank (``FilterBank.sos``); None: every frequency counts.
    lag : int
        The learner's lag (1: learn from E_t against the pass of t-1).
    level_db : float
        The passband: where the bank's power is within this many dB of its peak.
    """
    sys = loop.T_R if hasattr(loop, "T_R") and not hasattr(loop, "T_R_action") else getattr(loop, "T_R_action", loop)
    dt = float(sys.dt)
    omega = np.linspace(0.0, np.pi, int(n))
    fr = frequency_response(sys, omega / dt)
    resp = -fr.magnitude * np.exp(1j * fr.phase) * np.exp(1j * omega * int(lag))
    phase = np.degrees(np.angle(resp))
    if bank_sos is None:
        passband = np.ones(omega.shape, dtype=bool)
    else:
        p = bank_power(bank_sos, omega)
        passband = 10.0 * np.log10(np.maximum(p, 1e-300) / np.max(p)) >= level_db
    worst = float(np.max(np.abs(phase[passband]))) if np.any(passband) else 0.0
    return PhaseCondition(omega=omega, phase_deg=phase, passband=passband, holds=bool(worst < 90.0),
                          worst_deg=worst)


@dataclass(frozen=True)
class LearningRateBound:
    """The averaged learning dynamics of the T_R = 1 rule (see the module notes).

    Attributes
    ----------
    eigenvalues : numpy.ndarray
        Eigenvalues of ``M``.
    sign_ok : bool
        Every ``Re lambda < 0``: some learning rate converges.
    eta_max : float
        ``min(-2 Re lambda / |lambda|^2)`` if ``sign_ok``, else 0.
    fixed_point : numpy.ndarray
        ``w* = -M^{-1} r``, where learning settles.
    matrix : numpy.ndarray
        ``M``.
    """

    eigenvalues: np.ndarray
    sign_ok: bool
    eta_max: float
    fixed_point: np.ndarray
    matrix: np.ndarray


def learning_rate_bound(h: np.ndarray, u: np.ndarray, e0: np.ndarray, lag: int = 1) -> LearningRateBound:
    """The eigenvalue test and ``eta_max`` from data.

    Parameters
    ----------
    h : (K,) array
        ``dE_t/dA_P(t-k)`` (``loop_response``).
    u : (T, n) array
        The regressor of the learning layer (e.g. the filter bank's outputs).
    e0 : (T,) array
        E with the learner's output at zero (the reflex-only error).
    lag : int
    """
    h = np.asarray(h, dtype=float)
    u = np.asarray(u, dtype=float)
    e0 = np.asarray(e0, dtype=float)
    if u.ndim != 2 or e0.shape != (u.shape[0],):
        raise ValueError(f"u must be (T, n) and e0 (T,), got {u.shape} and {e0.shape}")
    T = u.shape[0]
    v = np.zeros_like(u)
    for k, hk in enumerate(h):
        if hk != 0.0 and k < T:
            v[k:] += hk * u[:T - k]
    ul = np.zeros_like(u)
    ul[lag:] = u[:T - lag] if lag else u
    M = ul.T @ v / T
    r = ul.T @ e0 / T
    lam = np.linalg.eigvals(M)
    ok = bool(np.all(lam.real < 0.0))
    eta = float(np.min(-2.0 * lam.real / np.abs(lam) ** 2)) if ok else 0.0
    try:
        w = -np.linalg.solve(M, r)
    except np.linalg.LinAlgError:
        w = np.full(u.shape[1], np.nan)
    return LearningRateBound(eigenvalues=lam, sign_ok=ok, eta_max=eta, fixed_point=w, matrix=M)
