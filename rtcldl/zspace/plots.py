"""Bode and pole-zero plots of discrete transfer functions, written to PNG.

matplotlib is imported inside the functions and always with the Agg backend
(no display needed).
"""
from __future__ import annotations

import os
from typing import Any, Sequence

import numpy as np

from rtcldl.zspace.models import frequency_response
from rtcldl.zspace.systems import tf_coefficients


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _named(systems: Any, labels: Sequence[str] | None) -> list[tuple[str, Any]]:
    if not isinstance(systems, (list, tuple)):
        systems = [systems]
    if labels is None:
        labels = [f"sys {i}" for i in range(len(systems))]
    if len(labels) != len(systems):
        raise ValueError(f"labels must have one entry per system ({len(systems)}), got {len(labels)}")
    return list(zip(labels, systems))


def bode_plot(systems: Any, path: str | os.PathLike, labels: Sequence[str] | None = None,
              title: str = "Bode plot", n: int = 512) -> str:
    """Write a Bode plot (magnitude in dB, phase in degrees) of one or more
    discrete transfer functions to ``path`` (PNG). Returns the path.

    The frequency axis is in Hz up to Nyquist ``1/(2 dt)``.
    """
    plt = _pyplot()
    fig, (ax_m, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(6.4, 5.2))
    for label, sys in _named(systems, labels):
        fr = frequency_response(sys, n=n)
        f_hz = fr.omega / (2.0 * np.pi)
        ax_m.semilogx(f_hz, fr.magnitude_db, label=label)
        ax_p.semilogx(f_hz, np.degrees(fr.phase), label=label)
    ax_m.set_ylabel("|H| (dB)")
    ax_p.set_ylabel("phase (deg)")
    ax_p.set_xlabel("frequency (Hz)")
    ax_m.grid(True, which="both", alpha=0.3)
    ax_p.grid(True, which="both", alpha=0.3)
    ax_m.legend(fontsize="small")
    ax_m.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return os.fspath(path)


def pole_zero_plot(systems: Any, path: str | os.PathLike, labels: Sequence[str] | None = None,
                   title: str = "Poles (x) and zeros (o)") -> str:
    """Write a pole-zero map with the unit circle to ``path`` (PNG). Returns the path."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.2, 5.2))
    th = np.linspace(0.0, 2.0 * np.pi, 400)
    ax.plot(np.cos(th), np.sin(th), "k-", lw=0.8, alpha=0.6)
    for i, (label, sys) in enumerate(_named(systems, labels)):
        colour = f"C{i % 10}"
        b, a = tf_coefficients(sys)
        # b and a have equal length n+1: H = B(z)/A(z) with deg A = n. Leading zeros
        # of b (the delay) lower deg B; the delay's poles at z = 0 are roots of A.
        b = np.trim_zeros(b, "f")
        zeros = np.roots(b) if b.size > 1 else np.zeros(0)
        poles = np.roots(a) if a.size > 1 else np.zeros(0)
        ax.plot(poles.real, poles.imag, "x", color=colour, ms=9, mew=2, label=f"{label} poles")
        if zeros.size:
            ax.plot(zeros.real, zeros.imag, "o", color=colour, ms=8, mfc="none", mew=1.5, label=f"{label} zeros")
    lim = 1.25
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.axhline(0, color="k", lw=0.4)
    ax.axvline(0, color="k", lw=0.4)
    ax.set_xlabel("Re z")
    ax.set_ylabel("Im z")
    ax.set_title(title)
    ax.legend(fontsize="x-small", loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return os.fspath(path)
