"""PNG plots of a bench run (matplotlib's Agg backend, imported only here)."""
from __future__ import annotations

from pathlib import Path

from . import scaling
from .learner_tick import LABEL


def tick_bars(data: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nets = list(data["tick"])
    fig, axes = plt.subplots(1, len(nets), figsize=(7 * len(nets), 4), squeeze=False, sharey=True)
    for ax, net in zip(axes[0], nets):
        ent = {k: v for k, v in data["tick"][net]["entries"].items() if "us" in v}
        names = [LABEL[k] for k in ent]
        ax.barh(names, [v["us"] for v in ent.values()], color="C0")
        for y, v in enumerate(ent.values()):
            ax.text(v["us"], y, f" {v['us']:.3g} µs ({v['ratio_to_step']:.3g}×)", va="center", fontsize=8)
        ax.set_xscale("log")
        ax.set_xlim(right=max(v["us"] for v in ent.values()) * 40)  # room for the labels
        if ax is axes[0][0]:
            ax.invert_yaxis()
        ax.set_xlabel("µs per tick (log)")
        ax.set_title(f"{net} net: {data['tick'][net]['net']}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_all(data: dict, out: Path) -> list[Path]:
    """Every plot the run has data for; returns the paths written."""
    written = []
    if data.get("tick"):
        tick_bars(data, out / "tick.png")
        written.append(out / "tick.png")
    if data.get("scaling"):
        scaling.plot(data["scaling"], out / "scaling.png")
        written.append(out / "scaling.png")
    return written
