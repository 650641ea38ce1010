"""The issue's targets, each with the figure measured in this run and whether it was met.

A target is never loosened here: when a figure is missing (peer not
installed, engine absent, section skipped) the row says so instead of a verdict.
"""
from __future__ import annotations

from typing import Any

from .nets import NETS, flops_per_tick
from .table import Table


def _get(d: Any, *keys: str) -> Any:
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def _absent(d: Any, *keys: str) -> str:
    for i in range(len(keys), 0, -1):
        why = _get(d, *keys[:i], "absent")
        if why:
            return str(why)
    return "not measured"


def _row(tab: Table, what: str, value: float | None, shown: str, target: str, met: bool | None, why: str):
    if value is None:
        tab.add(what, why, target, "-")
    else:
        tab.add(what, shown, target, "met" if met else "MISSED")


def floor_ratio(data: dict, net: str) -> tuple[float | None, str]:
    """batch time / floor for a paper net, from the scaling run (same interleaved rounds) if there."""
    spec = NETS[net]
    for p in _get(data, "scaling", "points") or []:
        if p["net"] == spec.label and p["flops"] == flops_per_tick(spec):
            return p["batch_us"] / p["floor_us"], "scaling run"
    rate = _get(data, "scaling", "dot_rate_flops", "njit")
    batch = _get(data, "tick", net, "entries", "batch", "us")
    if rate and batch:
        return batch / (flops_per_tick(spec) / rate * 1e6), "tick section"
    return None, ""


def episode_rate(data: dict) -> tuple[float | None, str]:
    """Steps/s of the njit engine: a trial on a prebuilt world (noise, kernel, metrics) if
    ``bench/episode.py`` measured it, else the trial's own loop time; building the world is
    a per-trial cost outside the kernel (shown in the throughput table)."""
    v = _get(data, "sim_parts", "wall_steps_per_s", "njit") or _get(data, "sim_parts", "steps_per_s", "njit")
    if v:
        return v, "run_episode on a prebuilt world: noise, kernel, metrics"
    v = _get(data, "sim", "njit", "loop_steps_per_s")
    if v:
        return v, "trial loop: noise and kernel"
    return None, ""


def build(data: dict) -> Table:
    tab = Table("Targets (this 2-core machine; ratios measured side by side)",
                ["what", "measured", "target", "verdict"])
    for net, tgt in (("simulation", 1.0), ("robot", 3.0)):
        v = _get(data, "tick", net, "entries", "step", "us")
        _row(tab, f"fused tick from Python, {net} net", v, v is not None and f"{v:.2f} µs",
             f"≤ {tgt:g} µs", v is not None and v <= tgt, _absent(data, "tick", net, "entries", "step"))
    for key, label, goals in (("fcl_off", "vs FCL threads off", {"simulation": 4, "robot": 8}),
                              ("fcl_threads", "vs FCL default threading", {"simulation": 1000, "robot": 1000}),
                              ("torch_autograd", "vs PyTorch CPU autograd + SGD",
                               {"simulation": 100, "robot": 100})):
        for net, goal in goals.items():
            r = _get(data, "tick", net, "entries", key, "ratio_to_step")
            shown = r is not None and (f"{r:,.0f}×" if r >= 100 else f"{r:.1f}×")
            _row(tab, f"{label}, {net} net", r, shown, f"≥ {goal:g}×", r is not None and r >= goal,
                 _absent(data, "tick", net, "entries", key))
    for net in NETS:
        r, src = floor_ratio(data, net)
        _row(tab, f"batch kernel per tick vs floor, {net} net", r,
             r is not None and f"{r:.2f}× the floor ({src})", "≤ 2× the floor", r is not None and r <= 2,
             "scaling not measured")
    sps, how = episode_rate(data)
    _row(tab, "whole-episode kernel, simulation net", sps, sps is not None and f"{sps:,.0f} steps/s ({how})",
         "≥ 500,000 steps/s per core", sps is not None and sps >= 5e5, _absent(data, "sim", "njit"))
    s = _get(data, "sweep", "seconds")
    n = _get(data, "sweep", "trials")
    _row(tab, f"{n[0] if n else 1005}-trial sweep (5 η × 67 seeds × 3 tracks, 5000 steps), njit, --jobs 2", s,
         s is not None and f"{s:.1f} s", "≤ 10 s (1000 trials)", s is not None and s <= 10,
         _absent(data, "sweep"))
    return tab
