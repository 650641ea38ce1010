"""Classical analysis of a reflex loop: margins, the stable gain interval, sweeps.

* :func:`loop_margins` - gain, phase and delay margins of the loop gain
  ``L = H_R Q_R`` (python-control's ``stability_margins``), with a verdict on
  whether they mean anything: margins assume a stable open loop and a single
  crossing; with poles on or outside the unit circle (the line follower's
  double integrator) a "gain margin" can be a lower limit or nothing at all.
* :func:`stable_gain_interval` - the intervals of the multiplier ``k`` of
  ``H_R`` for which the characteristic polynomial ``den(Q)den(H) + k num(Q)num(H)``
  has every root inside the unit circle, found from the boundary crossings
  (roots on the unit circle at ``z = e^{j theta}``, where ``k = -D/N`` is real).
  Always meaningful.
* :func:`gain_delay_sweep` - stability and the T_R = 1 phase condition over
  reflex-gain multipliers and extra ticks of computational delay.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from rtcldl.zspace.models import ReflexLoop
from rtcldl.zspace.systems import delay as _delay


@dataclass(frozen=True)
class Margins:
    """Margins of the loop gain ``L = H_R Q_R``.

    Attributes
    ----------
    gain_margin : float
        Factor (not dB) by which ``H_R`` can grow at the phase crossover (inf: none).
    phase_margin_deg : float
    delay_margin_ticks : float
        Extra pure delay (ticks) the loop tolerates at the gain crossover.
    gain_crossover, phase_crossover : float
        Frequencies (rad/s).
    meaningful : bool
        The open loop has no pole on or outside the unit circle (then the
        Nyquist margins are the distance to instability).
    reason : str
        Why not, when they are not.
    """

    gain_margin: float
    phase_margin_deg: float
    delay_margin_ticks: float
    gain_crossover: float
    phase_crossover: float
    meaningful: bool
    reason: str


def loop_margins(loop: ReflexLoop, interval: list[tuple[float, float]] | None = None) -> Margins:
    """Gain, phase and delay margins of ``H_R Q_R`` and whether they mean anything.

    They are called meaningful when the open loop has no pole outside the unit
    circle and the gain margin is the upper end of the stable interval of the
    reflex-gain multiplier that starts at 0 and contains 1 (the classical
    reading: stable for every gain up to GM times the present one).
    """
    import warnings

    import control

    L = loop.loop_gain
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # python-control's fallback notice
        gm, pm, wcg, wcp = control.margin(L)
    poles = control.poles(L)
    outside = int(np.sum(np.abs(poles) > 1.0 + 1e-9))
    on = int(np.sum(np.abs(np.abs(poles) - 1.0) <= 1e-9))
    ivals = stable_gain_interval(loop) if interval is None else interval
    here = [iv for iv in ivals if iv[0] <= 1.0 <= iv[1]]
    meaningful, reason = True, ""
    if outside:
        meaningful, reason = False, f"the open loop H_R Q_R has {outside} pole(s) outside the unit circle"
    elif not here:
        meaningful, reason = False, "the loop is unstable at the present gain"
    else:
        lo, hi = here[0]
        gm_ok = (np.isinf(gm) and hi >= 1e5) or (np.isfinite(gm) and abs(hi - gm) <= 1e-3 * max(1.0, abs(gm)))
        if lo > 1e-6 or not gm_ok:
            meaningful = False
            reason = (f"the stable gain interval containing k = 1 is [{lo:.4g}, {hi:.4g}] but the gain margin is "
                      f"{gm:.4g}" + (f" (the open loop has {on} pole(s) on the unit circle: with two integrators "
                                     "the phase crosses -180 deg near DC)" if on else "")
                      + "; read the stable gain interval instead")
    # delay margin: phase margin / crossover frequency, in ticks
    dm = float("inf")
    if np.isfinite(pm) and np.isfinite(wcp) and wcp > 0:
        dm = float(np.radians(pm) / (wcp * loop.dt))
    return Margins(gain_margin=float(gm), phase_margin_deg=float(pm), delay_margin_ticks=dm,
                   gain_crossover=float(wcp), phase_crossover=float(wcg), meaningful=meaningful, reason=reason)


def _polys(loop: ReflexLoop) -> tuple[np.ndarray, np.ndarray]:
    nq, dq = np.asarray(loop.q_r.num[0][0], float), np.asarray(loop.q_r.den[0][0], float)
    nh, dh = np.asarray(loop.h_r.num[0][0], float), np.asarray(loop.h_r.den[0][0], float)
    return np.polymul(dq, dh), np.polymul(nq, nh)


def _stable_at(D: np.ndarray, N: np.ndarray, k: float) -> bool:
    p = np.trim_zeros(np.polyadd(D, k * N), "f")
    if p.size <= 1:
        return True
    return bool(np.max(np.abs(np.roots(p))) < 1.0)


def stable_gain_interval(loop: ReflexLoop, k_max: float = 1e6, n_theta: int = 4096) -> list[tuple[float, float]]:
    """Intervals of the multiplier ``k`` (``H_R -> k H_R``, ``k`` in ``[-k_max, k_max]``) with a stable loop.

    Returns a sorted list of ``(k_lo, k_hi)``; the loop as given is ``k = 1``.
    """
    D, N = _polys(loop)
    th = np.linspace(0.0, np.pi, int(n_theta))
    z = np.exp(1j * th)
    Dz, Nz = np.polyval(D, z), np.polyval(N, z)
    cand = {0.0}
    with np.errstate(divide="ignore", invalid="ignore"):
        k = -Dz / Nz
    # k real where Im(k) changes sign (or at theta = 0, pi, where it is real for real polynomials)
    im = k.imag
    for i in range(th.size - 1):
        if np.isfinite(im[i]) and np.isfinite(im[i + 1]) and (im[i] == 0 or im[i] * im[i + 1] < 0):
            a, b = th[i], th[i + 1]
            for _ in range(60):  # refine by bisection
                m = 0.5 * (a + b)
                km = -np.polyval(D, np.exp(1j * m)) / np.polyval(N, np.exp(1j * m))
                ka = -np.polyval(D, np.exp(1j * a)) / np.polyval(N, np.exp(1j * a))
                if np.sign(km.imag) == np.sign(ka.imag):
                    a = m
                else:
                    b = m
            kk = -np.polyval(D, np.exp(1j * a)) / np.polyval(N, np.exp(1j * a))
            cand.add(float(kk.real))
    for end in (0, -1):
        if np.isfinite(k[end]):
            cand.add(float(k[end].real))
    # the leading coefficient can vanish (degree drop): those k bound intervals too
    if D.size == N.size and N[0] != 0:
        cand.add(float(-D[0] / N[0]))
    pts = sorted(c for c in cand if abs(c) <= k_max)
    pts = [-k_max] + pts + [k_max]
    out: list[tuple[float, float]] = []
    for a, b in zip(pts[:-1], pts[1:]):
        if b - a <= 1e-12 * max(1.0, abs(a)):
            continue
        if _stable_at(D, N, 0.5 * (a + b)):
            if out and abs(out[-1][1] - a) <= 1e-12 * max(1.0, abs(a)):
                out[-1] = (out[-1][0], b)
            else:
                out.append((a, b))
    return out


@dataclass(frozen=True)
class Sweep:
    """Stability and the T_R = 1 phase condition over ``gains`` x ``delays``."""

    gains: np.ndarray
    delays: np.ndarray
    stable: np.ndarray          # (n_delays, n_gains) bool
    phase_ok: np.ndarray        # (n_delays, n_gains) bool: the T_R = 1 phase condition holds
    spectral_radius: np.ndarray  # (n_delays, n_gains)


def gain_delay_sweep(loop: ReflexLoop, gains, delays, bank_sos: np.ndarray | None = None, lag: int = 1) -> Sweep:
    """Stability and the learning phase condition with ``H_R -> k H_R`` and ``d`` extra ticks of delay in Q_R."""
    from rtcldl.zspace.learnstab import phase_condition

    gains = np.asarray(list(gains), dtype=float)
    delays = np.asarray(list(delays), dtype=int)
    st = np.zeros((delays.size, gains.size), dtype=bool)
    ph = np.zeros_like(st)
    rad = np.zeros(st.shape)
    for i, d in enumerate(delays):
        q = loop.q_r * _delay(int(d), loop.dt) if d else loop.q_r
        for j, g in enumerate(gains):
            lp = ReflexLoop(q, loop.h_r * float(g), T=loop.T, dt=loop.dt)
            s = lp.stability()
            st[i, j], rad[i, j] = s.stable, s.spectral_radius
            ph[i, j] = s.stable and phase_condition(lp, bank_sos, lag=lag).holds
    return Sweep(gains=gains, delays=delays, stable=st, phase_ok=ph, spectral_radius=rad)


def analyse_loop_file(lf: Any) -> dict[str, Any]:
    """Everything ``rtcldl analyse --loop`` reports, as plain data (JSON-ready)."""
    from rtcldl.zspace.learnstab import phase_condition
    from rtcldl.zspace.response import loop_response

    loop = lf.loop
    st = loop.stability()
    ivals = stable_gain_interval(loop)
    m = loop_margins(loop, ivals)
    bank_sos = None
    if lf.bank is not None:
        from rtcldl import FilterBank

        bank_sos = FilterBank(n_channels=1, **lf.bank).sos
    pc = phase_condition(loop, bank_sos, lag=lf.lag) if st.stable else None
    sw = gain_delay_sweep(loop, lf.gains, lf.delays, bank_sos, lf.lag)
    h = loop_response(loop) if st.stable else None

    def f(x: float) -> float | str:
        return float(x) if np.isfinite(x) else ("inf" if x > 0 else "-inf")

    return {
        "plant": lf.plant_description, "dt": lf.dt, "T": loop.T, "lag": lf.lag,
        "Q_R": str(loop.q_r).strip(), "H_R": str(loop.h_r).strip(), "T_R": str(loop.T_R).strip(),
        "stable": st.stable, "closed_loop_poles": [[float(p.real), float(p.imag)] for p in st.poles],
        "spectral_radius": st.spectral_radius,
        "margins": {"gain_margin": f(m.gain_margin), "phase_margin_deg": f(m.phase_margin_deg),
                    "delay_margin_ticks": f(m.delay_margin_ticks), "gain_crossover_rad_s": f(m.gain_crossover),
                    "phase_crossover_rad_s": f(m.phase_crossover), "meaningful": m.meaningful, "reason": m.reason},
        "stable_gain_interval": [[f(a), f(b)] for a, b in ivals],
        "stable_gain_interval_note": "multipliers k of H_R (H_R -> k H_R) with every closed-loop pole inside the "
                                     "unit circle; the loop as given is k = 1",
        "learning_phase_condition": None if pc is None else {"holds": pc.holds, "worst_deg": pc.worst_deg,
                                                             "bank": lf.bank},
        "loop_response_K": None if h is None else int(h.size),
        "sweep": {"gains": sw.gains.tolist(), "delays": sw.delays.tolist(), "stable": sw.stable.tolist(),
                  "phase_ok": sw.phase_ok.tolist(), "spectral_radius": sw.spectral_radius.tolist()},
    }
