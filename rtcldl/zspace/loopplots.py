"""Figures of ``rtcldl analyse --loop``: Bode, Nyquist and root locus of ``H_R Q_R``
(python-control's own plotting functions), the gain x delay sweep and the
T_R = 1 phase condition. matplotlib (Agg) is imported inside the functions."""
from __future__ import annotations

import os
from typing import Any

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _save(path: str) -> str:
    plt = _plt()
    fig = plt.gcf()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close("all")
    return path


def write_loop_figures(lf: Any, result: dict, out_dir: str) -> list[str]:
    """Write bode.png, nyquist.png, root_locus.png, sweep.png and (if stable) learning_phase.png."""
    import control

    plt = _plt()
    os.makedirs(out_dir, exist_ok=True)
    L = lf.loop.loop_gain
    made = []
    plt.figure(figsize=(7, 6))
    control.bode_plot(L, dB=True, Hz=True, display_margins=True, title="Bode: H_R Q_R")
    made.append(_save(os.path.join(out_dir, "bode.png")))
    plt.figure(figsize=(6, 6))
    control.nyquist_plot(L, title="Nyquist: H_R Q_R")
    made.append(_save(os.path.join(out_dir, "nyquist.png")))
    plt.figure(figsize=(6, 6))
    # the locus over the multiplier k of H_R: L = k H_R Q_R
    control.root_locus_plot(L, grid=False, title="Root locus: 1 + k H_R Q_R = 0")
    th = np.linspace(0, 2 * np.pi, 200)
    ax = plt.gca()
    ax.plot(np.cos(th), np.sin(th), "k--", lw=0.6)
    poles = lf.loop.stability().poles
    ax.plot(poles.real, poles.imag, "r*", ms=10, label="closed loop at k = 1")
    ax.legend(fontsize="small")
    made.append(_save(os.path.join(out_dir, "root_locus.png")))
    sw = result["sweep"]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True)
    for a, key, title in ((axes[0], "stable", "closed loop stable"),
                          (axes[1], "phase_ok", "T_R = 1 phase condition holds")):
        a.imshow(np.asarray(sw[key], dtype=float), origin="lower", cmap="RdYlGn", vmin=0, vmax=1, aspect="auto")
        a.set_xticks(range(len(sw["gains"])), [f"{g:g}" for g in sw["gains"]])
        a.set_yticks(range(len(sw["delays"])), [str(d) for d in sw["delays"]])
        a.set_xlabel("H_R multiplier k")
        a.set_title(title)
    axes[0].set_ylabel("extra delay (ticks)")
    made.append(_save(os.path.join(out_dir, "sweep.png")))
    if result["stable"]:
        from rtcldl.zspace.learnstab import bank_power, phase_condition

        sos = None
        if lf.bank is not None:
            from rtcldl import FilterBank

            sos = FilterBank(n_channels=1, **lf.bank).sos
        pc = phase_condition(lf.loop, sos, lag=lf.lag)
        fig, a = plt.subplots(figsize=(7, 3.8))
        f = pc.omega / (2 * np.pi * lf.dt)
        a.plot(f, pc.phase_deg, "C0", lw=1, label="angle(-T_R e^{jw lag})")
        a.axhspan(-90, 90, color="g", alpha=0.08)
        if sos is not None:
            p = bank_power(sos, pc.omega)
            a2 = a.twinx()
            a2.plot(f, 10 * np.log10(p / p.max()), "k", lw=0.8, alpha=0.6, label="bank power (dB)")
            a2.set_ylabel("bank power (dB)")
            a2.set_ylim(-60, 3)
        a.set_xlabel("frequency (Hz)")
        a.set_ylabel("deg")
        a.set_ylim(-185, 185)
        a.set_title("T_R = 1 learns where the phase stays within +-90 deg over the passband")
        a.legend(fontsize="small", loc="lower left")
        made.append(_save(os.path.join(out_dir, "learning_phase.png")))
    return made
