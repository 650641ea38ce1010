"""Figures of the verification report (matplotlib, Agg backend, imported lazily)."""
from __future__ import annotations

import os
from typing import Any

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, out_dir: str, name: str) -> str:
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, name), dpi=100)
    _plt().close(fig)
    return name


def make_all(figs: dict[str, Any], out_dir: str) -> list[tuple[str, str]]:
    """Draw every figure whose data is present; returns ``(title, file name)`` pairs."""
    made = []
    for key, fn, title in (
        ("1", _eq1, "Eq. 1: simulated E vs python-control forced_response"),
        ("2", _t_r, "T_R: change of E after an impulse in A_P"),
        ("3", _eq10, "Eq. 10: printed vs corrected relation between E and E_o"),
        ("4cos", _descent, "Cosine between the learner's update and the true descent direction"),
        ("5", _learning, "Learning goal: moving RMS of E (relative to reflex only)"),
        ("6", _lf_model, "Line follower: small-signal response, simulation vs derived model"),
        ("9", _stability, "When T_R = 1 learns: phase of -T_R e^{jw lag} over the filter bank's passband"),
    ):
        data = figs.get(key)
        if data:
            made.append((title, fn(data, figs, out_dir)))
    made += _bode_pz(out_dir, figs)
    return made


def _eq1(d, figs, out_dir):
    plt = _plt()
    fig, (a, b) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    a.plot(d["e_sim"], lw=0.8, label="time-domain simulation")
    a.plot(d["e_z"], "--", lw=0.8, label="forced_response of eq. 1")
    a.set_ylabel("E")
    a.set_title(d["label"])
    a.legend(fontsize="small")
    b.semilogy(np.abs(d["e_sim"] - d["e_z"]) + 1e-18, lw=0.6)
    b.axhline(1e-9, color="r", lw=0.8, label="tolerance 1e-9")
    b.set_ylabel("|dE|")
    b.set_xlabel("tick")
    b.legend(fontsize="small")
    return _save(fig, out_dir, "fig_eq1.png")


def _t_r(d, figs, out_dir):
    plt = _plt()
    lf = figs.get("2lf") or {}
    fig, axes = plt.subplots(1, 2 if lf else 1, figsize=(10 if lf else 6, 3.8), squeeze=False)
    a = axes[0, 0]
    t0 = d["t0"]
    k = np.arange(t0 - 5, t0 + 60)
    a.plot(k, d["dE"][k], "o", ms=3, label="dE (simulation)")
    a.plot(k, d["h"][k], "-", lw=1, label="T_R impulse (python-control)")
    a.set_title(d["label"])
    a.set_xlabel("tick")
    a.legend(fontsize="small")
    if lf:
        b = axes[0, 1]
        t = np.arange(lf["h"].size) * lf["dt"]
        b.plot(t, lf["dE"], "o", ms=3, label=f"dE/eps (simulation, eps={lf['amp']:g})")
        b.plot(t, lf["h"], "-", lw=1, label="beta T_R impulse (derived)")
        b.set_title("line follower (kinematic)")
        b.set_xlabel("time (s)")
        b.legend(fontsize="small")
    return _save(fig, out_dir, "fig_T_R.png")


def _eq10(d, figs, out_dir):
    plt = _plt()
    fig, a = plt.subplots(figsize=(7, 3.8))
    sl = slice(0, 200)
    a.plot(d["e"][sl], "k", lw=1.5, label="E (simulation)")
    a.plot(d["corrected"][sl], "--", lw=1, label="-T_R E_o (feedback kept)")
    a.plot(d["printed"][sl], lw=0.8, label="Q_R E_o (eq. 10 as printed)")
    a.set_title(d["label"])
    a.set_xlabel("tick")
    a.legend(fontsize="small")
    return _save(fig, out_dir, "fig_eq10.png")


def _descent(d, figs, out_dir):
    plt = _plt()
    rows = d["rows"]
    banks = sorted({r["bank"] for r in rows})
    fams = ("delay", "integrator")
    fig, axes = plt.subplots(len(banks), 2, figsize=(10, 3.6 * len(banks)), squeeze=False, sharey=True)
    for i, bank in enumerate(banks):
        for j, fam in enumerate(fams):
            a = axes[i, j]
            seed0 = min(r.get("seed", 0) for r in rows)  # one disturbance per curve; the table has all seeds
            sel = [r for r in rows if r["bank"] == bank and r["family"] == fam and r.get("seed", 0) == seed0]
            for c, dl in enumerate(sorted({r["delay"] for r in sel})):
                pts = sorted((r for r in sel if r["delay"] == dl), key=lambda r: r["fraction"])
                x = [r["fraction"] for r in pts]
                a.plot(x, [r["T_R=1"] for r in pts], "-o", color=f"C{c}", ms=3, label=f"d={dl}, T_R=1")
                a.plot(x, [r["T_R filter"] for r in pts], "--x", color=f"C{c}", ms=4, label=f"d={dl}, T_R filter")
                if "adjoint" in pts[0]:
                    a.plot(x, [r["adjoint"] for r in pts], ":", color=f"C{c}", lw=2, label=f"d={dl}, gradient")
            a.axhspan(-1.05, 0, color="r", alpha=0.08)
            a.axhline(0, color="k", lw=0.6)
            a.set_ylim(-1.05, 1.05)
            q = "z^-d" if fam == "delay" else "z^-d/(1-z^-1)"
            a.set_title(f"Q_R = {q}, {bank} bank")
            a.set_xlabel("H_R / stability limit")
            if j == 0:
                a.set_ylabel("cos(update, -dJ/dw)")
            a.legend(fontsize="x-small", ncol=2)
    return _save(fig, out_dir, "fig_descent.png")


def _learning(d, figs, out_dir):
    plt = _plt()
    fig, a = plt.subplots(figsize=(7, 4))
    for i, ((rule, label), curve) in enumerate(sorted(d["curves"].items())):
        style = "-" if rule == "T_R=1" else "--"
        a.semilogy(np.maximum(curve, 1e-12), style, lw=0.9, label=f"{rule}: {label}")  # floor: the axis bottom
    a.axhline(0.01, color="k", lw=0.6)
    a.set_ylim(1e-12, 1e3)
    a.set_xlabel("tick")
    a.set_ylabel("moving RMS(E) / reflex RMS")
    a.legend(fontsize="x-small")
    return _save(fig, out_dir, "fig_learning.png")


def _lf_model(d, figs, out_dir):
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    dt = d["dt"]
    o, c = d["open"], d["closed"]
    t = np.arange(o["meas"].size) * dt
    a.plot(t, o["meas"], "o", ms=3, label="simulation")
    a.plot(t, o["pred"], "-", label="-Q_R x (derived)")
    a.set_title("open loop, steering doublet")
    a.set_xlabel("time (s)")
    a.set_ylabel("dE")
    a.legend(fontsize="small")
    n = min(100, c["meas"].size)
    t = np.arange(n) * dt
    b.plot(t, c["meas"][:n], "o", ms=3, label="simulation")
    b.plot(t, c["pred"][:n], "-", label="beta T_R A_P (derived)")
    b.set_title("closed loop, random A_P")
    b.set_xlabel("time (s)")
    b.legend(fontsize="small")
    return _save(fig, out_dir, "fig_linefollower_model.png")


def _bode_pz(out_dir, figs) -> list[tuple[str, str]]:
    """Bode and pole-zero plots of T_R: linear test loops and (if the sim loads) the line follower."""
    from rtcldl.zspace import design_error_filter
    from rtcldl.zspace.plots import bode_plot, pole_zero_plot

    from .linear_loop import LoopSpec

    made = []
    specs = [LoopSpec("delay", 1, 0.5), LoopSpec("delay", 2, 0.99), LoopSpec("integrator", 1, 1.0),
             LoopSpec("integrator", 2, 0.97)]
    sys_, labels = [s.zspace().T_R for s in specs], [s.label for s in specs]
    made.append(("Bode plot of T_R, linear test loops", os.path.basename(
        bode_plot(sys_, os.path.join(out_dir, "bode_linear.png"), labels, "T_R, linear test loops"))))
    made.append(("Poles and zeros of T_R, linear test loops", os.path.basename(
        pole_zero_plot(sys_, os.path.join(out_dir, "pz_linear.png"), labels, "T_R, linear test loops"))))
    try:
        from rtcldl.sim.config import SimConfig
        from rtcldl.zspace import line_follower_loop
    except ImportError:  # pragma: no cover - the sim is optional
        return made
    m = line_follower_loop(SimConfig())
    f = design_error_filter(m.loop).as_tf()
    made.append(("Bode plot, line follower", os.path.basename(bode_plot(
        [m.q_r, -m.T_R * (1.0 / abs(m.loop.dc_gain())), f], os.path.join(out_dir, "bode_linefollower.png"),
        ["Q_R", "-T_R / |T_R(1)|", "error filter F"], "line follower (dt = %g s)" % m.dt))))
    made.append(("Poles and zeros, line follower", os.path.basename(pole_zero_plot(
        [m.q_r, m.T_R], os.path.join(out_dir, "pz_linefollower.png"), ["Q_R", "T_R"], "line follower"))))
    return made


def _stability(d, figs, out_dir):
    """The filtered-x phase condition over frequency for a few loops, with the resonator bank's passband."""
    from rtcldl.zspace.learnstab import bank_power, phase_condition

    from .gradient import stability_limit
    from .linear_loop import LoopSpec, make_bank

    plt = _plt()
    fig, (a, b) = plt.subplots(2, 1, sharex=True, figsize=(7, 5.5), gridspec_kw={"height_ratios": [3, 1]})
    sos = make_bank(5, "resonator").sos
    for i, (fam, dl, fr) in enumerate((("delay", 1, 0.5), ("delay", 2, 0.5), ("integrator", 1, 0.5),
                                        ("integrator", 2, 0.5), ("delay", 1, 0.9))):
        spec = LoopSpec(fam, dl, fr * stability_limit(fam, dl))
        pc = phase_condition(spec.zspace(), sos, lag=1)
        a.plot(pc.omega / (2 * np.pi), pc.phase_deg, color=f"C{i}", lw=1, label=spec.label)
    a.axhspan(-90, 90, color="g", alpha=0.07)
    for y in (-90, 90):
        a.axhline(y, color="k", lw=0.6, ls="--")
    a.set_ylabel("angle(-T_R e^{jw lag}) (deg)")
    a.set_ylim(-185, 185)
    a.legend(fontsize="x-small")
    a.set_title("T_R = 1 descends where the phase stays within +-90 deg (lag 1)")
    om = np.linspace(0, np.pi, 1024)
    p = bank_power(sos, om)
    b.plot(om / (2 * np.pi), 10 * np.log10(p / p.max()), "k", lw=1)
    b.axhline(-20, color="r", lw=0.6, ls="--")
    b.set_ylabel("bank power (dB)")
    b.set_ylim(-60, 3)
    b.set_xlabel("frequency (cycles/tick)")
    return _save(fig, out_dir, "fig_stability.png")
