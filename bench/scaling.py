"""Section 2: time per tick against network size, beside a floor from this machine's FLOP rate.

The floor of a net is ``flops_per_tick / rate``, where ``rate`` is measured
in the same run: an ``@njit`` dot-product loop (rtcldl's fastmath set, so
LLVM vectorises it) over two 512-element float64 vectors, 8 KiB in all, so
they stay in the 32 KiB L1 cache.  NumPy's ``np.dot`` on the same vectors is
timed beside it for reference (it pays a Python call per dot).  The floor is
a lower bound: the update ``W += (eta delta) x`` reads and writes every
weight, which a dot product does not, and nets above ~4000 weights no longer
fit in L1.
"""
from __future__ import annotations

import time

import numpy as np

from ._timing import interleaved
from .nets import NetSpec, flops_per_tick, make, signals
from .sizes import Sizes
from .table import Table

DOT_N = 512


def _dot_kernel():
    from numba import njit

    from rtcldl.kernels import FASTMATH

    @njit(fastmath=set(FASTMATH))
    def dots(a, b, reps):
        s = 0.0
        for _ in range(reps):
            acc = 0.0
            for i in range(a.shape[0]):
                acc += a[i] * b[i]
            s += acc
            a[0] += acc * 1e-300  # a real dependency, so LLVM cannot hoist the loop-invariant dot
        return s

    return dots


def dot_entries(reps: int = 20000) -> tuple[dict, dict]:
    """Timed entries for the dot-product rate (one unit = one dot of ``DOT_N``): njit and ``np.dot``."""
    dots = _dot_kernel()
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=DOT_N) * 1e-3, rng.normal(size=DOT_N)
    npdot = np.dot

    def f_njit(n):
        dots(a, b, n)

    def f_numpy(n):
        for _ in range(n):
            npdot(a, b)

    return {"dot_njit": f_njit, "dot_numpy": f_numpy}, {"dot_njit": reps, "dot_numpy": reps // 20}


def scaling_nets(sizes: Sizes) -> list[tuple[str, int, NetSpec]]:
    """(series, x, net): inputs 40..2000 into [12, 6, 1]; depth 1..16 (240 inputs, 11 wide, 3 out)."""
    out = []
    for n in sizes.scaling_inputs:
        if n % 5:
            raise ValueError(f"scaling_inputs: {n} is not a multiple of the 5 filters")
        out.append(("inputs", n, NetSpec(f"inputs {n}", n // 5, 5, 3, 10, (12, 6, 1), (1.0,))))
    for d in sizes.scaling_depths:
        out.append(("depth", d, NetSpec(f"depth {d}", 48, 5, 5, 10, (11,) * (d - 1) + (3,), (1.0, 3.0, 5.0))))
    return out


def run(sizes: Sizes) -> tuple[Table, dict]:
    nets = scaling_nets(sizes)
    # the dot-product rate is timed in the same interleaved rounds as the nets it is the floor of
    fns, units = dot_entries()
    for series, x, spec in nets:
        T = sizes.scaling_ticks
        P, E = signals(spec, T)
        rows, errs = list(P), [float(e) for e in E]
        batch, step = make(spec), make(spec).step

        def f_batch(n, batch=batch, P=P, E=E):
            batch.run(P[:n], E[:n])

        def f_step(n, step=step, rows=rows, errs=errs, T=T):
            for t in range(n):
                step(rows[t % T], errs[t % T])

        fns[(spec.name, "batch")], fns[(spec.name, "step")] = f_batch, f_step
        units[(spec.name, "batch")] = units[(spec.name, "step")] = T
    times = interleaved(fns, units, sizes.repeats)
    rate = {"njit": 2 * DOT_N / times["dot_njit"].median, "numpy": 2 * DOT_N / times["dot_numpy"].median}
    tab = Table("Scaling: time per tick against network size",
                ["series", "net", "weights", "FLOP per tick", "floor µs", "batch µs", "% of floor",
                 "step from Python µs"])
    points = []
    for series, x, spec in nets:
        flops = flops_per_tick(spec)
        floor = flops / rate["njit"] * 1e6
        b, s = times[(spec.name, "batch")].median * 1e6, times[(spec.name, "step")].median * 1e6
        w = sum(o * i for o, i in spec.weights)
        tab.add(series, spec.label, w, flops, floor, b, 100 * floor / b, s)
        points.append({"series": series, "x": x, "net": spec.label, "weights": w, "flops": flops,
                       "floor_us": floor, "batch_us": b, "step_us": s, "pct_of_floor": 100 * floor / b})
    tab.notes.append(
        f"Floor = FLOP per tick / {rate['njit'] / 1e9:.2f} GFLOP/s, this machine's single-core rate for "
        f"L1-resident float64 dot products of length {DOT_N} measured in this run with an @njit loop "
        f"(np.dot on the same vectors, one Python call each: {rate['numpy'] / 1e9:.2f} GFLOP/s). "
        f"FLOP per tick: 9 per filter, 2 per weight forward, 2 per weight update, 2 per weight above "
        f"layer 0 for W^T delta. Medians of {sizes.repeats} interleaved repeats of {sizes.scaling_ticks} ticks.")
    slope = per_layer(points)
    if slope:
        tab.notes.append(f"Each 11 x 11 hidden layer adds {slope['batch_us']:.3f} µs to the batch tick and "
                         f"{slope['step_us']:.3f} µs to the step (least-squares slope over depths >= 2), "
                         f"against a floor of {slope['floor_us']:.3f} µs ({slope['flops']} FLOP).")
    return tab, {"dot_rate_flops": rate, "points": points, "per_layer": slope, "measured_at": time.time()}


def per_layer(points: list[dict]) -> dict | None:
    """Cost of one more 11 x 11 hidden layer: slopes over the depth series (depth >= 2)."""
    pts = [p for p in points if p["series"] == "depth" and p["x"] >= 2]
    if len(pts) < 2:
        return None
    x = np.array([p["x"] for p in pts], float)
    out = {k: float(np.polyfit(x, [p[k] for p in pts], 1)[0]) for k in ("batch_us", "step_us", "floor_us")}
    out["flops"] = 6 * 11 * 11  # forward, W^T delta and update of one 11 x 11 layer
    return out


def plot(data: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, series, xlabel in ((axes[0], "inputs", "inputs (into [12, 6, 1])"),
                               (axes[1], "depth", "layers (240 inputs, 11 wide, 3 outputs)")):
        pts = [p for p in data["points"] if p["series"] == series]
        if not pts:
            continue
        x = [p["x"] for p in pts]
        ax.plot(x, [p["step_us"] for p in pts], "o-", label="step from Python")
        ax.plot(x, [p["batch_us"] for p in pts], "s-", label="batch kernel")
        ax.plot(x, [p["floor_us"] for p in pts], "k--", label="floor (FLOP / dot rate)")
        ax.set_xscale("log" if series == "inputs" else "linear")
        ax.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("µs per tick")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    rate = data["dot_rate_flops"]["njit"] / 1e9
    fig.suptitle(f"rtcldl tick time against network size (floor at {rate:.1f} GFLOP/s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
